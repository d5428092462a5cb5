"""Polyhedral grasp objects: mesh loading, frame and size.

A :class:`GraspObject` is a triangle mesh with its planar faces
(:mod:`formclosure_ros.geometry.faces`), the point torques are taken about and the
object's size.

Loading
    :func:`load_object` reads any file trimesh reads as a mesh (STL, OBJ,
    PLY, OFF, ...), as it is in the file (trimesh's own processing would drop
    a NaN vertex and the triangles that use it without a word);
    :func:`object_from_mesh` takes a mesh already in memory.  A missing,
    unreadable, unparsable or truncated file, and a mesh without triangles,
    with non-finite vertices or with zero extent, raise
    :class:`~formclosure_ros.common.exceptions.InvalidInputError` with a one-line
    message.

The surface
    :func:`formclosure_ros.geometry.surface.object_surface` cleans the triangles
    (merged vertices, no degenerate or duplicate triangles) and replaces
    several closed bodies by the boundary of their union; bodies that do not
    touch are refused.  ``GraspObject.report`` says what was found and done.
    Its work is per body: a mesh of more than ``max_pieces`` bodies is refused
    before it, and a ``budget`` (:class:`~formclosure_ros.common.budget.Budget`)
    stops it with :class:`~formclosure_ros.common.exceptions.PlanningStopped`.

Outward normals
    For a watertight mesh the winding is made consistent and outward
    (:func:`trimesh.repair.fix_normals`, on a copy) before the faces are
    extracted.  A mesh that is not watertight is used with the winding of its
    file: the normal of a face is the right-hand normal of its triangles.

Frame
    Everything is in the mesh file's own frame and units.  Torques are taken
    about the centre of mass: the centre of mass of the solid for a watertight
    mesh with positive volume, else the area-weighted centroid of the surface.
    The characteristic length, the largest distance of a mesh vertex from that
    point, is the object's size: the face tolerances are relative to it.
"""

from __future__ import annotations

import gc
import io
import operator
import os
from dataclasses import dataclass, field

import numpy as np
import trimesh
from trimesh.exchange.stl import load_stl_binary

from formclosure_ros.common.budget import Budget
from formclosure_ros.common.exceptions import InvalidInputError
from formclosure_ros.common.files import NotRegularFileError, one_line, open_regular
from formclosure_ros.geometry.faces import Face, FaceList, check_mesh, frozen_array, segment_faces
from formclosure_ros.geometry.surface import SurfaceReport, object_surface

#: Characteristic length (in mesh units) above which the object is implausible in metres.
PLAUSIBLE_LENGTH = 2.0

__all__ = [
    "GraspObject",
    "load_object",
    "object_from_arrays",
    "object_from_mesh",
    "check_scale",
]


@dataclass(frozen=True, eq=False)
class GraspObject:
    """A polyhedral object to grasp: its mesh, faces and reference point.

    Attributes
    ----------
    mesh : trimesh.Trimesh
        The mesh (outward winding for a watertight mesh).
    faces : FaceList
        Planar faces, ``faces[i].index == i``: a read-only sequence that builds each
        :class:`~formclosure_ros.geometry.faces.Face` when first asked for, with the per-face
        arrays (normals, offsets, areas, centroids) at hand without building any.
    center_of_mass : numpy.ndarray
        (3,) point about which torques are taken.
    center_of_mass_source : str
        ``"volume"``: centre of mass of the solid (watertight mesh with
        positive volume); ``"surface"``: area-weighted centroid of the
        surface, used for any other mesh.
    characteristic_length : float
        Largest distance of a mesh vertex from ``center_of_mass``; rotation
        invariant and proportional to the object's size.
    path : str or None
        File the mesh was loaded from.
    report : SurfaceReport or None
        What the clean-up found and did (bodies, union, triangles dropped, watertightness).
    """

    mesh: trimesh.Trimesh = field(repr=False)
    faces: FaceList = field(repr=False)
    center_of_mass: np.ndarray
    center_of_mass_source: str
    characteristic_length: float
    path: str | None = None
    report: SurfaceReport | None = None

    def notes(self) -> list[str]:
        """What a reply must say about the object, one sentence each: the report's
        (:meth:`~formclosure_ros.geometry.surface.SurfaceReport.notes`) and a size implausible for metres
        (a characteristic length over :data:`PLAUSIBLE_LENGTH`)."""
        notes = self.report.notes() if self.report is not None else []
        if self.characteristic_length > PLAUSIBLE_LENGTH:
            notes.append(f"its characteristic length is {self.characteristic_length:.4g} units, implausible "
                         "in metres: for a mesh in millimetres give mesh_scale 0.001")
        return notes

    def summary(self) -> str:
        """One line: faces, surface, centre of mass and size (for ``--list-faces`` and ``~/list_faces``)."""
        c = ", ".join(f"{x:.6g}" for x in self.center_of_mass)
        surface = f"{self.report.summary()}; " if self.report is not None else ""
        return (f"{len(self.faces)} planar faces; {surface}centre of mass ({c}) from the "
                f"{self.center_of_mass_source}; characteristic length {self.characteristic_length:.6g}")

    def face(self, index: int) -> Face:
        """Return the face with the given index.

        Parameters
        ----------
        index : int
            Face index, ``0 <= index < len(faces)``.

        Returns
        -------
        Face
            ``faces[index]``.

        Raises
        ------
        InvalidInputError
            If ``index`` is not an integer or out of range.
        """
        try:
            if isinstance(index, bool):
                raise TypeError
            i = operator.index(index)
        except TypeError:
            raise InvalidInputError(f"face index must be an integer, got {index!r}") from None
        n = len(self.faces)
        if not 0 <= i < n:
            raise InvalidInputError(
                f"face index {i} out of range: the object has {n} faces (indices 0 to {n - 1})"
            )
        return self.faces[i]


#: From this many triangles on, the cycle collector runs before the faces are made: a trimesh mesh refers
#: to itself (through its visuals), so the file's mesh and the clean-up's intermediate meshes (hundreds of
#: megabytes for a million triangles) are freed only when it next runs, which numpy's allocations do not
#: bring about.
COLLECT_TRIANGLES = 100_000
#: Compressed and archive formats are refused: a few kilobytes can hold gigabytes.
COMPRESSED_SUFFIXES = (".zip", ".gz", ".bz2", ".xz", ".lzma", ".zst", ".7z", ".tar", ".tgz", ".tbz2")


def load_object(path: str | os.PathLike[str], max_bytes: int | None = None,
                max_triangles: int | None = None, *, max_pieces: int | None = None,
                budget: Budget | None = None, scale=1.0, largest_body: bool = False) -> GraspObject:
    """Load a mesh file (STL, OBJ, PLY, OFF, ...) as a grasp object.

    Only a regular file is read (a FIFO, a device or a socket is refused without blocking on it), in one
    read of at most ``max_bytes``; compressed and archive files are refused.

    Parameters
    ----------
    path : str or os.PathLike
        Mesh file, parsed with ``trimesh.load(..., file_type=<its suffix>, process=False)`` (a binary STL
        by trimesh's binary STL reader alone, which gives the same vertices and triangles).
    max_bytes, max_triangles : int, optional
        Limits (the node's ``max_mesh_bytes`` and ``max_triangles``): a larger file, or a mesh with more
        triangles, is refused before it is parsed where the format says how many (binary STL), else
        after.
    max_pieces : int, optional
        Most separate pieces (the node's ``max_pieces``): a mesh of more is refused before the per-piece
        work of its clean-up (:func:`formclosure_ros.geometry.surface.object_surface`).
    budget : Budget, optional
        The request's deadline and cancel flag, asked after each piece of the clean-up.
    scale : float or (3,) floats
        Factors of the mesh's coordinates, as a URDF ``<mesh scale>`` (0.001 for a mesh in millimetres):
        the object and every answer are in the scaled units.
    largest_body : bool
        A mesh of bodies that do not touch is the largest of them (the others named in
        ``report.left_out``) instead of an error.

    Returns
    -------
    GraspObject
        The object with its faces.

    Raises
    ------
    InvalidInputError
        If the file is missing, not a regular file, unreadable, compressed, over a limit, not a mesh, has
        no triangles or has zero extent, or ``scale`` is not 1 or 3 positive numbers.
    PlanningStopped
        If ``budget`` expires during the clean-up of several pieces.
    """
    try:
        name = os.fspath(path)
    except TypeError:
        raise InvalidInputError(f"mesh path must be a string or path, got {path!r}") from None
    if name.lower().endswith(COMPRESSED_SUFFIXES):
        raise InvalidInputError(f"compressed and archive mesh files are not read: {name}")
    data = _read_regular_file(name, max_bytes)
    binary_stl = _check_binary_stl(name, data, max_triangles)
    suffix = os.path.splitext(name)[1].lower().lstrip(".")
    try:
        mesh = _parse_binary_stl(data) if binary_stl else None
        if mesh is None:
            mesh = trimesh.load(io.BytesIO(data), file_type=suffix, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for bad files
        raise InvalidInputError(f"cannot parse mesh file {name}: {one_line(exc)}") from None
    del data
    if not isinstance(mesh, trimesh.Trimesh):
        raise InvalidInputError(f"mesh file {name} does not contain a triangle mesh")
    if max_triangles is not None and len(mesh.faces) > max_triangles:
        raise InvalidInputError(f"mesh file {name} has {len(mesh.faces)} triangles, more than "
                                f"max_triangles = {max_triangles}")
    where = f" ({name})"
    surface = _surface(_scaled(mesh, scale), where, max_pieces, budget, largest_body)  # the file's mesh goes
    del mesh
    return _object_from_surface(*surface, where, name)


def object_from_arrays(vertices, triangles, max_triangles: int | None = None,
                       name: str = "inline mesh", *, max_pieces: int | None = None,
                       budget: Budget | None = None, scale=1.0, largest_body: bool = False) -> GraspObject:
    """Build a grasp object from vertex and triangle arrays (e.g. a ``shape_msgs/Mesh``), as a file is.

    Parameters
    ----------
    vertices : array_like
        ``(v, 3)`` vertex coordinates.
    triangles : array_like
        ``(t, 3)`` vertex indices of each triangle, in the order that numbers the faces.
    max_triangles, max_pieces : int, optional
        The limits a file is held to.
    name : str
        How messages name the mesh.
    budget, scale, largest_body : optional
        As for :func:`load_object`.

    Raises
    ------
    InvalidInputError
        For arrays of the wrong shape, indices out of range, more than ``max_triangles`` triangles, and
        everything :func:`object_from_mesh` refuses.
    PlanningStopped
        If ``budget`` expires during the clean-up of several pieces.
    """
    try:
        V = np.asarray(vertices, dtype=float).reshape(-1, 3)
        T = np.asarray(triangles).reshape(-1, 3)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name}: vertices must be x, y, z triples and triangles index "
                                "triples") from None
    if max_triangles is not None and len(T) > max_triangles:
        raise InvalidInputError(f"{name} has {len(T)} triangles, more than max_triangles = {max_triangles}")
    if len(T) == 0:
        raise InvalidInputError(f"mesh has no triangles ({name})")
    if not np.issubdtype(T.dtype, np.integer) or T.min() < 0 or T.max() >= len(V):
        raise InvalidInputError(f"{name}: triangle vertex indices must be integers in [0, {len(V) - 1}]")
    return object_from_mesh(trimesh.Trimesh(V, T.astype(np.int64), process=False), name=name,
                            max_pieces=max_pieces, budget=budget, scale=scale, largest_body=largest_body)


def _read_regular_file(name: str, max_bytes: int | None) -> bytes:
    """The bytes of a regular file, opened without blocking (:func:`~formclosure_ros.common.files.
    open_regular`: a FIFO, even one swapped in, is refused, not waited on)."""
    try:
        f = open_regular(name)
    except FileNotFoundError:
        raise InvalidInputError(f"mesh file not found: {name}") from None
    except NotRegularFileError as exc:
        if exc.kind == "a directory":
            raise InvalidInputError(f"mesh path is a directory, not a file: {name}") from None
        raise InvalidInputError(f"mesh path is not a regular file ({exc.kind}): {name}") from None
    except OSError as exc:
        raise InvalidInputError(f"cannot read mesh file {name}: {exc.strerror or exc}") from None
    with f:
        size = os.fstat(f.fileno()).st_size
        if max_bytes is not None and size > max_bytes:
            raise InvalidInputError(f"mesh file {name} has {size} bytes, more than max_mesh_bytes = "
                                    f"{max_bytes}")
        data = f.read(-1 if max_bytes is None else max_bytes + 1)
    if max_bytes is not None and len(data) > max_bytes:
        raise InvalidInputError(f"mesh file {name} has more than max_mesh_bytes = {max_bytes} bytes")
    return data


def object_from_mesh(mesh: trimesh.Trimesh, path: str | None = None, name: str | None = None, *,
                     max_pieces: int | None = None, budget: Budget | None = None, scale=1.0,
                     largest_body: bool = False) -> GraspObject:
    """Build a grasp object from a triangle mesh.

    A watertight mesh whose winding is inconsistent or inward is corrected
    on a copy; the given mesh is never modified.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Triangle mesh of the object.
    path : str, optional
        File the mesh came from, used in messages and stored.
    name : str, optional
        How messages name a mesh that is not a file (default: ``path``).
    max_pieces, budget, scale, largest_body : optional
        As for :func:`load_object`.

    Returns
    -------
    GraspObject
        The object with its faces.

    Raises
    ------
    InvalidInputError
        If the mesh is not a triangle mesh, is empty, has non-finite vertices,
        has zero extent or more than ``max_pieces`` pieces.
    PlanningStopped
        If ``budget`` expires during the clean-up of several pieces.
    """
    where = f" ({name or path})" if (name or path) else ""
    return _object_from_surface(*_surface(_scaled(mesh, scale), where, max_pieces, budget, largest_body),
                                where, path)


def check_scale(scale) -> np.ndarray:
    """``(3,)`` factors of a mesh scale given as 1 or 3 positive finite numbers (InvalidInputError else)."""
    try:
        factors = np.asarray(scale, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        factors = np.zeros(0)
    if factors.size not in (1, 3) or not np.all(np.isfinite(factors) & (factors > 0)):
        raise InvalidInputError(f"mesh_scale must be 1 or 3 positive numbers (x y z factors, as a URDF "
                                f"<mesh scale>), got {scale!r}")
    return np.broadcast_to(factors, (3,)).copy()


def _scaled(mesh: trimesh.Trimesh, scale) -> trimesh.Trimesh:
    """The mesh with its coordinates multiplied by ``scale`` (the mesh itself for 1)."""
    factors = check_scale(scale)
    if np.all(factors == 1.0) or not isinstance(mesh, trimesh.Trimesh):
        return mesh
    return trimesh.Trimesh(np.asarray(mesh.vertices, dtype=float) * factors, mesh.faces, process=False)


def _surface(mesh: trimesh.Trimesh, where: str, max_pieces: int | None = None,
             budget: Budget | None = None, largest_body: bool = False
             ) -> tuple[trimesh.Trimesh, trimesh.Trimesh | None, SurfaceReport]:
    """The checked mesh's surface (a new mesh), the part of it a fingertip can touch, and its report."""
    check_mesh(mesh, where)
    return object_surface(mesh, where, max_pieces, budget, largest_body)


def _object_from_surface(mesh: trimesh.Trimesh, graspable: trimesh.Trimesh | None,
                         report: SurfaceReport, where: str, path: str | None) -> GraspObject:
    """The grasp object of a surface made by :func:`_surface` (outward winding, frame, size and faces,
    the faces from the part a fingertip can touch)."""
    if mesh.is_watertight and (
        not mesh.is_winding_consistent or mesh.body_count > 1 or mesh.volume < 0
    ):
        mesh = mesh.copy()
        trimesh.repair.fix_normals(mesh, multibody=True)
    if len(mesh.faces) >= COLLECT_TRIANGLES:
        gc.collect()
    center, source = _center_of_mass(mesh, report, where)
    length = _characteristic_length(mesh, center)
    # check_mesh of the input holds for its surface
    faces = segment_faces(mesh if graspable is None else graspable, length, where, copy=False)
    return GraspObject(mesh, faces, frozen_array(center), source, length, path, report)


# --------------------------------------------------------------------------- #
# validation and object properties


def _check_binary_stl(name: str, data: bytes, max_triangles: int | None) -> bool:
    """Refuse a binary STL whose size does not match its triangle count (a truncated download, say), or
    that holds more than ``max_triangles``, before parsing it.  True for a complete binary STL."""
    if not name.lower().endswith(".stl") or len(data) < 84:
        return False  # too short for a binary STL: trimesh's parser reports it
    count = int.from_bytes(data[80:84], "little")
    text = data[:4096].lower()
    if text.startswith(b"solid") and b"facet" in text and all(b < 128 for b in text):
        return False  # ASCII (some binary STLs begin their header with "solid" too, hence the other tests)
    if len(data) != 84 + 50 * count:
        raise InvalidInputError(f"mesh file {name} is not a complete binary STL: its header says {count} "
                                f"triangles ({84 + 50 * count} bytes), the file has {len(data)} bytes")
    if max_triangles is not None and count > max_triangles:
        raise InvalidInputError(f"mesh file {name} has {count} triangles, more than "
                                f"max_triangles = {max_triangles}")
    return True


def _parse_binary_stl(data: bytes) -> trimesh.Trimesh | None:
    """The vertices and triangles of a complete binary STL, as ``trimesh.load(..., process=False)`` gives
    them without its scene and copies; None for a file without triangles (left to ``trimesh.load``)."""
    loaded = load_stl_binary(io.BytesIO(data))
    if "faces" not in loaded:
        return None
    return trimesh.Trimesh(vertices=loaded["vertices"], faces=loaded["faces"], process=False)


def _center_of_mass(mesh: trimesh.Trimesh, report: SurfaceReport | None,
                    where: str) -> tuple[np.ndarray, str]:
    """Volume centre of mass if the mesh bounds a solid, else the surface centroid."""
    if report is not None and report.solid == "winding":
        return np.array(report.center_of_mass, dtype=float), report.center_of_mass_source
    if mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 1e-12 * mesh.scale**3:
        return np.asarray(mesh.center_mass, dtype=float), "volume"
    areas = mesh.area_faces
    if not areas.sum() > 0:
        raise InvalidInputError(f"mesh has only degenerate triangles{where}")
    return areas @ mesh.triangles_center / areas.sum(), "surface"


def _characteristic_length(mesh: trimesh.Trimesh, center: np.ndarray) -> float:
    referenced = np.zeros(len(mesh.vertices), dtype=bool)
    referenced[mesh.faces.ravel()] = True
    return float(np.linalg.norm(mesh.vertices[referenced] - center, axis=1).max())
