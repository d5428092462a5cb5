"""Planar faces of a triangle mesh: extraction, tolerances and contact regions.

Ding, Liu and Wang (ICRA 2001) put one fingertip on each of ``n`` chosen faces
of a polyhedron.  Each position vector ``r_j`` has to satisfy the plane
equation of its face (constraint (12) of the paper) and stay inside it
(constraint (13)).  This module turns a triangle mesh into those faces.

Faces
    A face is a maximal set of edge-adjacent triangles that lie in one plane.
    Two adjacent triangles are merged when their normals differ by at most
    :data:`ANGLE_TOLERANCE` *and* the free vertex of each one lies within
    ``DISTANCE_TOLERANCE * characteristic_length`` of the other's plane.
    Connected groups that curve by more than that distance over their extent
    (many tiny steps, e.g. a finely tessellated cylinder) are split again by
    region growing against a seed plane.  Triangles with a height below the
    distance tolerance are slivers; they belong to no face.

    The merge is implemented here (vectorized over ``mesh.face_adjacency``,
    components with :mod:`scipy.sparse.csgraph`) rather than taken from
    ``mesh.facets``, whose tolerance merges visibly creased triangles.

Face numbering
    Faces are numbered in the order of their first triangle in the mesh,
    which is the order of the triangles in the file.  A file can therefore
    choose the face indices by ordering its triangles.

Tolerances
    Float32 vertices (binary STL) carry a rounding error of about
    ``6e-8 * |coordinate|``, so a box centred near the origin has its face
    vertices up to about ``1e-7 * characteristic_length`` out of plane and its
    triangle normals a few ``1e-7`` rad apart (``~1e-5`` rad for triangles a
    hundred times smaller than the object).  ``DISTANCE_TOLERANCE = 5e-7``
    and ``ANGLE_TOLERANCE = 2e-4`` rad (0.011 degree) are above that noise,
    while a visible crease of 0.1 degree (1.7e-3 rad) is ~9 times the angle
    tolerance.  The distance tolerance is also below the 1e-6 relative
    accuracy with which contact points must lie on the surface: every face
    vertex is within it of the fitted plane, and the same length is used to
    drop collinear boundary vertices.  An object far from the coordinate
    origin relative to its size has larger float32 noise; its faces may then
    split into several coplanar faces (each one still exact).

Normals
    The winding of the mesh is used as it is: the normal of a face is the
    right-hand normal of its triangles.  :func:`formclosure_ros.geometry.mesh.object_from_mesh`
    makes the winding of a watertight mesh consistent and outward first.

Built on demand
    :func:`extract_faces` returns a :class:`FaceList`: the segmentation, the face
    planes and, in vectorized batches, the polygons and halfspaces of convex faces of
    up to 16 edges are computed at once; each :class:`Face` object is made the first
    time it is asked for (a large curved mesh has hundreds of thousands of faces,
    most of which a request never looks at).

Contact regions
    For a convex face the contact region is the face polygon itself, exactly.
    A non-convex face (non-convex outline or holes) is restricted to the
    largest convex piece of a Hertel-Mehlhorn style decomposition: triangles
    are greedily merged into convex polygons, longest shared edges first
    (:mod:`formclosure_ros.geometry.polygons`).  The triangles are an ear-clipping
    triangulation of the simplified outline for a face without holes (so the
    result does not depend on how finely the face is meshed), else the mesh
    triangles of the face.  The region is a union of triangles of the face,
    so it lies on the face.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import trimesh
from numpy.typing import ArrayLike
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from formclosure_ros.common.exceptions import InvalidInputError
from formclosure_ros.geometry.polygons import (chain_loops, cross, ear_clip, halfspaces, is_convex,
                                               largest_convex_piece, norm, plane_basis, remove_collinear,
                                               signed_area)

__all__ = [
    "ANGLE_TOLERANCE",
    "DISTANCE_TOLERANCE",
    "Face",
    "FaceList",
    "extract_faces",
]

#: Largest angle (rad) between the normals of two adjacent coplanar triangles.
ANGLE_TOLERANCE: float = 2e-4
#: Largest out-of-plane distance of a face vertex, relative to the object size.
DISTANCE_TOLERANCE: float = 5e-7
#: Largest vertex coordinate accepted, in mesh units (1e9 um = 1 km): beyond it float64 geometry and
#: trimesh's vertex merging lose the object.
MAX_COORDINATE: float = 1e9
#: Faces with at most this many boundary edges are built in vectorized batches.
_BATCH_MAX_EDGES = 16


@dataclass(frozen=True, eq=False)
class Face:
    """A planar face of a polyhedral object.

    Attributes
    ----------
    index : int
        Stable face index: faces are numbered in the order of their first
        triangle in the mesh (the file).
    normal : numpy.ndarray
        (3,) outward unit normal.
    offset : float
        Plane offset: ``normal @ x == offset`` on the face.
    vertices : numpy.ndarray
        (k, 3) outer boundary polygon, counter-clockwise seen from outside,
        collinear vertices removed, projected onto the plane (holes of a
        non-convex face are not listed).
    centroid : numpy.ndarray
        (3,) area centroid of the face.
    area : float
        Area of the face (holes excluded).
    triangles : numpy.ndarray
        Indices of the mesh triangles that make up the face.
    convex : bool
        Whether the face is a convex polygon without holes.
    inequality_matrix : numpy.ndarray
        (m, 3) one row per edge of the contact region: the unit outward
        normal of the edge, lying in the face plane.
    inequality_offsets : numpy.ndarray
        (m,) a point ``x`` of the plane is in the contact region iff
        ``inequality_matrix @ x <= inequality_offsets`` (constraint (13) of
        the paper, written in the face plane).
    region_vertices : numpy.ndarray
        (m, 3) convex contact region, counter-clockwise seen from outside;
        the same array as ``vertices`` for a convex face, else the largest
        convex piece of the face.
    """

    index: int
    normal: np.ndarray
    offset: float
    vertices: np.ndarray
    centroid: np.ndarray
    area: float
    triangles: np.ndarray
    convex: bool
    inequality_matrix: np.ndarray
    inequality_offsets: np.ndarray
    region_vertices: np.ndarray

    def project(self, point: ArrayLike) -> np.ndarray:
        """Return the point of the contact region nearest to ``point``.

        Parameters
        ----------
        point : array_like
            (3,) point in the object frame.

        Returns
        -------
        numpy.ndarray
            (3,) nearest point: the projection onto the plane if it is inside
            the region, else the nearest point of the region's boundary.
        """
        p = _as_point(point)
        q = p - (self.normal @ p - self.offset) * self.normal
        if np.all(self.inequality_matrix @ q <= self.inequality_offsets):
            return q
        a = self.region_vertices
        d = np.roll(a, -1, axis=0) - a
        t = np.clip(np.einsum("ij,ij->i", q - a, d) / np.einsum("ij,ij->i", d, d), 0.0, 1.0)
        c = a + t[:, None] * d
        return c[np.argmin(np.einsum("ij,ij->i", c - q, c - q))]

    def distance(self, point: ArrayLike) -> float:
        """Return the Euclidean distance from ``point`` to the contact region.

        Parameters
        ----------
        point : array_like
            (3,) point in the object frame.

        Returns
        -------
        float
            Distance to :meth:`project` of the point.
        """
        p = _as_point(point)
        return float(np.linalg.norm(p - self.project(p)))

    def contains(self, point: ArrayLike, tol: float) -> bool:
        """Tell whether ``point`` lies on the contact region within ``tol``.

        Parameters
        ----------
        point : array_like
            (3,) point in the object frame.
        tol : float
            Non-negative absolute distance tolerance.

        Returns
        -------
        bool
            ``distance(point) <= tol``.
        """
        if not (isinstance(tol, (int, float, np.floating, np.integer)) and tol >= 0):
            raise InvalidInputError(f"tolerance must be a non-negative number, got {tol!r}")
        return self.distance(point) <= tol


class FaceList(Sequence):
    """The planar faces of a mesh, a read-only sequence of :class:`Face` built on demand.

    ``len``, indexing (negative indices too), slicing (a tuple of faces), iteration and
    ``in`` work as on a tuple of the faces, with ``faces[i].index == i``.  The
    segmentation, the face planes and the polygons of the faces that a vectorized pass
    settles (convex faces of up to ``_BATCH_MAX_EDGES`` edges) are computed when the list
    is made; a :class:`Face` is built from them, or from the face's boundary edges and
    triangles, the first time it is asked for, and kept: later accesses return the same
    object.  :attr:`normals`, :attr:`offsets`, :attr:`areas`, :attr:`centroids` and
    :attr:`region_vertex_counts` give per-face arrays without building the faces.

    Made by :func:`extract_faces` and :func:`formclosure_ros.geometry.mesh.object_from_mesh`
    (which keeps read-only views of the object's own mesh arrays); not meant to be
    constructed directly.
    """

    def __init__(self, normals, offsets, areas, centroids, triangle_order, triangle_starts, batch_corners,
                 rows, batches, edge_starts, edge_ends, edge_offsets, vertices, triangles, tol):
        """Hold the arrays the faces are built from (the arguments are kept, not copied).

        Parameters
        ----------
        normals, offsets, areas, centroids
            Per-face plane, area and centroid arrays.
        triangle_order, triangle_starts
            The triangles of face ``i`` are ``triangle_order[triangle_starts[i]:triangle_starts[i + 1]]``.
        batch_corners
            Corners of the polygon of a face built in a vectorized batch, 0 for the other faces.
        rows
            Row of each face in its batch's arrays, or in the edge table of the other faces.
        batches
            ``{corners: (polygons, inequality_matrices, inequality_offsets)}`` of the batches.
        edge_starts, edge_ends, edge_offsets
            Boundary edges of the other faces: row ``r`` has edges ``edge_offsets[r]:edge_offsets[r + 1]``.
        vertices, triangles, tol
            The mesh's vertex and triangle arrays and the distance tolerance.
        """
        for array in (normals, offsets, areas, centroids, triangle_order, vertices, triangles):
            array.flags.writeable = False
        self._normals, self._offsets, self._areas, self._centroids = normals, offsets, areas, centroids
        self._triangle_order, self._triangle_starts = triangle_order, triangle_starts
        self._batch_corners, self._rows, self._batches = batch_corners, rows, batches
        self._edge_starts, self._edge_ends, self._edge_offsets = edge_starts, edge_ends, edge_offsets
        self._vertices, self._triangles, self._tol = vertices, triangles, tol
        self._built: dict[int, Face] = {}
        self._region_counts: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self._normals)

    def __getitem__(self, key):
        if isinstance(key, slice):
            return tuple(self._face(i) for i in range(*key.indices(len(self))))
        try:
            i = operator.index(key)
        except TypeError:
            raise TypeError(f"face indices must be integers or slices, not {type(key).__name__}") from None
        n = len(self)
        if not -n <= i < n:
            raise IndexError(f"face index {i} out of range for {n} faces")
        return self._face(i + n if i < 0 else i)

    def __iter__(self):
        return (self._face(i) for i in range(len(self)))

    def __repr__(self) -> str:
        return f"FaceList({len(self)} faces)"

    @property
    def normals(self) -> np.ndarray:
        """(n, 3) read-only outward unit normals, ``normals[i]`` equal to ``faces[i].normal``."""
        return self._normals

    @property
    def offsets(self) -> np.ndarray:
        """(n,) read-only plane offsets, ``offsets[i] == faces[i].offset``."""
        return self._offsets

    @property
    def areas(self) -> np.ndarray:
        """(n,) read-only face areas, ``areas[i] == faces[i].area``."""
        return self._areas

    @property
    def centroids(self) -> np.ndarray:
        """(n, 3) read-only area centroids, ``centroids[i]`` equal to ``faces[i].centroid``."""
        return self._centroids

    def usable(self, index: int) -> bool:
        """Whether a contact may be planned on face ``index``: always, here (see
        :class:`formclosure_ros.scene.admissible.AdmissibleFaces`)."""
        return 0 <= index < len(self)

    @property
    def region_vertex_counts(self) -> np.ndarray:
        """(n,) read-only ``len(faces[i].region_vertices)``.

        Builds only the faces that the vectorized pass at extraction left (non-convex
        faces, faces with holes or many edges), usually few.
        """
        if self._region_counts is None:
            counts = self._batch_corners.copy()
            for i in np.flatnonzero(counts == 0).tolist():
                counts[i] = len(self._face(i).region_vertices)
            counts.flags.writeable = False
            self._region_counts = counts
        return self._region_counts

    def regions_by_corners(self):
        """``(ids, regions)`` of the faces' contact regions grouped by their number of corners ``k``:
        ``ids`` ``(f,)`` and ``regions`` ``(f, k, 3)``, counter-clockwise seen from outside; the faces of
        the vectorized batches come from their arrays, without building them."""
        counts = self.region_vertex_counts
        batch = np.asarray(self._batch_corners)
        for k in np.unique(counts).tolist():
            ids = np.flatnonzero(counts == k)
            regions = np.empty((len(ids), k, 3))
            built = batch[ids] != k
            if (~built).any():
                polygons = self._batches[k][0]
                regions[~built] = polygons[np.asarray(self._rows)[ids[~built]]]
            for row in np.flatnonzero(built).tolist():
                regions[row] = self._face(int(ids[row])).region_vertices
            yield ids, regions

    def _face(self, i: int) -> Face:
        face = self._built.get(i)
        if face is None:
            face = self._built.setdefault(i, self._build(i))
        return face

    def _build(self, i: int) -> Face:
        """Face ``i``: from the arrays of its vectorized batch, or by :func:`_general_face`."""
        triangles = self._triangle_order[self._triangle_starts[i]:self._triangle_starts[i + 1]]
        corners, row = int(self._batch_corners[i]), int(self._rows[i])
        if corners:
            polygons, matrices, bounds = self._batches[corners]
            polygon = polygons[row]
            return Face(
                index=i, normal=self._normals[i], offset=float(self._offsets[i]), vertices=polygon,
                centroid=self._centroids[i], area=float(self._areas[i]), triangles=triangles, convex=True,
                inequality_matrix=matrices[row], inequality_offsets=bounds[row], region_vertices=polygon,
            )
        edges = slice(self._edge_offsets[row], self._edge_offsets[row + 1])
        return _general_face(
            i, self._triangles[triangles], self._edge_starts[edges], self._edge_ends[edges], self._vertices,
            self._normals[i], float(self._offsets[i]), self._centroids[i], float(self._areas[i]), triangles,
            self._tol,
        )


def extract_faces(mesh: trimesh.Trimesh, scale: float, where: str = "") -> FaceList:
    """Split a triangle mesh into its planar faces.

    The mesh's winding is used as it is (see
    :func:`formclosure_ros.geometry.mesh.object_from_mesh` for the correction of
    watertight meshes).

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Triangle mesh.
    scale : float
        Length the distance tolerance is relative to: the characteristic
        length of the object (:class:`formclosure_ros.geometry.mesh.GraspObject`).
    where : str, optional
        Text appended to error messages, e.g. ``" (part.stl)"``.

    Returns
    -------
    FaceList
        Faces numbered in the order of their first triangle, built when first accessed (from copies
        of the mesh's arrays: later edits of the mesh do not change them).

    Raises
    ------
    InvalidInputError
        If the mesh is unusable or ``scale`` is not a positive number.
    """
    check_mesh(mesh, where)
    if not (isinstance(scale, (int, float, np.floating, np.integer)) and 0 < scale < math.inf):
        raise InvalidInputError(f"scale must be a positive number, got {scale!r}")
    return segment_faces(mesh, float(scale), where)


def check_mesh(mesh: object, where: str = "") -> None:
    """Raise InvalidInputError unless ``mesh`` is a non-empty triangle mesh with finite, distinct vertices."""
    if not isinstance(mesh, trimesh.Trimesh):
        raise InvalidInputError(f"expected a triangle mesh{where}, got {type(mesh).__name__}")
    if len(mesh.faces) == 0:
        raise InvalidInputError(f"mesh has no triangles{where}")
    V = np.asarray(mesh.vertices)
    referenced = np.zeros(len(V), dtype=bool)
    referenced[np.asarray(mesh.faces).ravel()] = True
    corners = V if referenced.all() else V[referenced]
    low, high = corners.min(axis=0), corners.max(axis=0)  # NaN and infinities propagate
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
        raise InvalidInputError(f"mesh has non-finite vertex coordinates{where}")
    if max(high.max(), -low.min()) > MAX_COORDINATE:
        raise InvalidInputError(f"mesh has vertex coordinates beyond {MAX_COORDINATE:g} (mesh units){where}: "
                                "not a mesh of an object to grasp, or in the wrong units")
    if (high - low).max() == 0:
        raise InvalidInputError(f"mesh has zero extent (all vertices coincide){where}")


# --------------------------------------------------------------------------- #
# points and arrays


def _as_point(point: ArrayLike) -> np.ndarray:
    try:
        p = np.asarray(point, dtype=float)
    except (TypeError, ValueError):
        raise InvalidInputError(f"point must be 3 numbers, got {point!r}") from None
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise InvalidInputError(f"point must be 3 finite numbers, got {np.asarray(point).tolist()!r}")
    return p


def frozen_array(array: np.ndarray) -> np.ndarray:
    """A read-only C-contiguous float copy (or view) of ``array``."""
    array = np.ascontiguousarray(array, dtype=float)
    array.flags.writeable = False
    return array


# --------------------------------------------------------------------------- #
# segmentation of the triangles into planar faces


def segment_faces(mesh: trimesh.Trimesh, length: float, where: str, copy: bool = True) -> FaceList:
    """Segment the mesh into planar faces (see the module notes); the faces are built on demand.

    With ``copy=False`` the face list keeps read-only views of the mesh's vertex and triangle arrays
    instead of copies (for a mesh nobody else edits: the object's own).
    """
    tol = DISTANCE_TOLERANCE * length
    V = np.asarray(mesh.vertices, dtype=float)
    T = np.asarray(mesh.faces, dtype=np.int64)
    labels, valid, pairs, pair_edges, planes = _segment(mesh, V, T, tol, where)
    normals, offsets, areas, centroids, _ = planes
    n_faces = len(normals)
    boundary = _boundary_edges(T, valid, labels, pairs, pair_edges, n_faces)
    del valid, pairs, pair_edges
    starts, ends, first, counts, successor, pinched = boundary
    tri_order = np.argsort(labels, kind="stable")[np.count_nonzero(labels < 0):]
    tri_starts = np.concatenate(([0], np.cumsum(np.bincount(labels[labels >= 0]))))

    batch_corners = np.zeros(n_faces, dtype=np.int64)
    rows = np.zeros(n_faces, dtype=np.int64)
    batches = {}
    batchable = ~pinched & (counts >= 3) & (counts <= _BATCH_MAX_EDGES)
    for k in np.unique(counts[batchable]):
        ids = np.nonzero(batchable & (counts == k))[0]
        done, poly, matrices, bounds = _batch_polygons(ids, k, first, successor, starts, V, normals, offsets,
                                                       tol)
        batch_corners[done] = k
        rows[done] = np.arange(len(done))
        batches[int(k)] = (poly, matrices, bounds)
    general = np.flatnonzero(batch_corners == 0)
    rows[general] = np.arange(len(general))
    edges = _ranges(first[general], counts[general])
    if copy:
        V, T = V.copy(), T.copy()
    return FaceList(
        normals, offsets, areas, centroids, tri_order, tri_starts, batch_corners, rows, batches,
        starts[edges], ends[edges], np.concatenate(([0], np.cumsum(counts[general]))), V, T, tol,
    )


def _segment(mesh, V, T, tol, where):
    """Face label of every triangle (-1: a sliver), which triangles are not slivers, the merged pairs
    with their shared edges (:func:`_coplanar_pairs`) and the planes of the faces (:func:`_fit_planes`)."""
    tri = V[T]
    area_vectors = cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    double_area = norm(area_vectors)
    side = np.empty((len(T), 3))
    longest = np.zeros(len(T))
    for k in range(3):
        np.subtract(tri[:, k], tri[:, (k + 1) % 3], out=side)
        np.maximum(longest, norm(side), out=longest)
    del side
    valid = double_area > tol * longest  # smallest height above the tolerance
    if not valid.any():
        raise InvalidInputError(f"mesh has only degenerate triangles{where}")
    unit = np.zeros_like(area_vectors)
    unit[valid] = area_vectors[valid] / double_area[valid, None]

    pairs, pair_edges = _coplanar_pairs(mesh, V, T, unit, valid, tol)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(T), len(T)))
    labels = _renumber(np.where(valid, connected_components(graph, directed=False)[1], -1))
    del graph
    planes = _fit_planes(V, T, tri, area_vectors, double_area, labels)
    if np.any(planes[-1] > tol):  # some group curves: split it against seed planes
        labels = _renumber(_regrow(labels, planes[-1] > tol, pairs, unit, V, T, double_area, tol))
        planes = _fit_planes(V, T, tri, area_vectors, double_area, labels)
    return labels, valid, pairs, pair_edges, planes


def _ranges(first: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """The concatenated index ranges ``first[i] : first[i] + counts[i]``."""
    total = int(counts.sum())
    group_start = np.cumsum(counts) - counts
    return np.arange(total) + np.repeat(first - group_start, counts)


def _coplanar_pairs(mesh, V, T, unit, valid, tol):
    """Adjacent triangle pairs to merge, and the index (0-2) of the shared edge in each.

    Edge ``k`` of a triangle joins its corners ``k`` and ``k + 1``.  A pair is
    merged if the edge is properly shared (opposite directions), the normals
    differ by at most the angle tolerance and each free vertex lies within
    ``tol`` of the other triangle's plane.
    """
    adjacency = np.asarray(mesh.face_adjacency, dtype=np.int64).reshape(-1, 2)
    shared = np.asarray(mesh.face_adjacency_edges, dtype=np.int64).reshape(-1, 2)
    t0, t1 = adjacency.T
    T0, T1 = T[t0], T[t1]
    rows = np.arange(len(adjacency))
    free0, free1 = _unshared(T0, shared, rows), _unshared(T1, shared, rows)
    hit0, hit1 = T0 == free0[:, None], T1 == free1[:, None]
    edge0, edge1 = _after(np.argmax(hit0, axis=1)), _after(np.argmax(hit1, axis=1))
    unit0, unit1 = unit[t0], unit[t1]
    gap0 = np.abs(np.einsum("ij,ij->i", unit0, _difference(V, free1, T0[:, 0])))
    gap1 = np.abs(np.einsum("ij,ij->i", unit1, _difference(V, free0, T1[:, 0])))
    merged = (
        _exactly_one(hit0)
        & _exactly_one(hit1)
        & (T0[rows, edge0] == T1[rows, (edge1 + 1) % 3])
        & (T0[rows, (edge0 + 1) % 3] == T1[rows, edge1])
        & valid[t0]
        & valid[t1]
        & (np.einsum("ij,ij->i", unit0, unit1) >= math.cos(ANGLE_TOLERANCE))
        & (gap0 <= tol)
        & (gap1 <= tol)
    )
    return adjacency[merged], np.stack([edge0, edge1], axis=1)[merged]


def _after(corner: np.ndarray) -> np.ndarray:
    """``(corner + 1) % 3``, in place."""
    corner += 1
    corner %= 3
    return corner


def _difference(V: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``V[a] - V[b]`` with one temporary."""
    out = V[a]
    out -= V[b]
    return out


def _unshared(corners: np.ndarray, edges: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """The corner of each triangle not on its shared edge, -1 where not exactly one is: a column of
    trimesh's ``face_adjacency_unshared``, from the triangles' corners at hand."""
    off_edge = (corners != edges[:, :1]) & (corners != edges[:, 1:])
    return np.where(_exactly_one(off_edge), corners[rows, np.argmax(off_edge, axis=1)], -1)


def _exactly_one(flags: np.ndarray) -> np.ndarray:
    """Rows of an (n, 3) boolean array with exactly one True."""
    a, b, c = flags.T
    return (a ^ b ^ c) & ~(a & b & c)


def _boundary_edges(T, valid, labels, pairs, pair_edges, n_faces):
    """Directed boundary edges of all faces, grouped by face and sorted by start vertex.

    Returns ``starts, ends`` (vertex ids), ``first, counts`` (the edges of
    face ``f`` are ``first[f] : first[f] + counts[f]``), ``successor`` (the
    next edge of the same face starting where an edge ends, or -1) and
    ``pinched`` (faces where a vertex starts several boundary edges).
    """
    interior = np.zeros(T.shape, dtype=bool)
    same = labels[pairs[:, 0]] == labels[pairs[:, 1]]
    for side in (0, 1):
        interior[pairs[same, side], pair_edges[same, side]] = True
    t_idx, k_idx = np.nonzero(~interior & valid[:, None])
    n_vert = int(T.max()) + 1
    key = labels[t_idx] * n_vert + T[t_idx, k_idx]
    order = np.argsort(key, kind="stable")
    t_idx, k_idx, key = t_idx[order], k_idx[order], key[order]
    starts, ends, edge_label = T[t_idx, k_idx], T[t_idx, (k_idx + 1) % 3], labels[t_idx]
    counts = np.bincount(edge_label, minlength=n_faces)
    first = np.concatenate(([0], np.cumsum(counts)[:-1]))
    wanted = edge_label * n_vert + ends
    position = np.minimum(np.searchsorted(key, wanted), len(key) - 1)
    successor = np.where(key[position] == wanted, position, -1)
    pinched = np.zeros(n_faces, dtype=bool)
    pinched[edge_label[1:][key[1:] == key[:-1]]] = True
    return starts, ends, first, counts, successor, pinched


def _renumber(labels: np.ndarray) -> np.ndarray:
    """Number groups by their first triangle; -1 (no face) stays -1."""
    ok = labels >= 0
    groups, first = np.unique(labels[ok], return_index=True)
    rank = np.empty(len(groups), dtype=np.int64)
    rank[np.argsort(first)] = np.arange(len(groups))
    out = np.full(len(labels), -1, dtype=np.int64)
    out[ok] = rank[np.searchsorted(groups, labels[ok])]
    return out


def _fit_planes(V, T, tri, area_vectors, double_area, labels):
    """Per face: unit normal (area weighted), offset (mean vertex), area,
    centroid (projected on the plane) and largest vertex distance from the plane.

    ``tri`` is ``V[T]``; sums over the three corners of a triangle are taken left
    to right, as ``mean`` and ``max`` over that axis do.
    """
    ok = slice(None) if np.all(labels >= 0) else labels >= 0
    lab, n_faces = labels[ok], labels.max() + 1
    sums = np.stack([np.bincount(lab, area_vectors[ok, j], n_faces) for j in range(3)], axis=1)
    normals = sums / norm(sums)[:, None]
    corner_key = _sorted_unique(lab[:, None] * len(V) + T[ok])
    corner_face, corner_vertex = corner_key // len(V), corner_key % len(V)
    count = np.bincount(corner_face, minlength=n_faces)
    mean = np.stack([np.bincount(corner_face, V[corner_vertex, j], n_faces) for j in range(3)], 1)
    offsets = np.einsum("ij,ij->i", normals, mean / count[:, None])
    area_t = 0.5 * double_area[ok]
    areas = np.bincount(lab, area_t, n_faces)
    corners = tri[ok]
    centers = (corners[:, 0] + corners[:, 1]) + corners[:, 2]
    centers /= 3
    centroids = np.stack([np.bincount(lab, area_t * centers[:, j], n_faces) for j in range(3)], 1)
    centroids /= areas[:, None]
    centroids -= (np.einsum("ij,ij->i", normals, centroids) - offsets)[:, None] * normals
    heights = np.abs(np.einsum("tkj,tj->tk", corners, normals[lab]) - offsets[lab, None])
    dev = np.maximum(np.maximum(heights[:, 0], heights[:, 1]), heights[:, 2])
    deviation = np.zeros(n_faces)
    np.maximum.at(deviation, lab, dev)
    return normals, offsets, areas, centroids, deviation


def _sorted_unique(values: np.ndarray) -> np.ndarray:
    """``np.unique(values)`` of integers by one sort (numpy 2's hashing ``unique`` is far slower on
    millions of distinct keys)."""
    ordered = np.sort(values, axis=None)
    first = np.empty(len(ordered), dtype=bool)
    first[:1] = True
    np.not_equal(ordered[1:], ordered[:-1], out=first[1:])
    return ordered[first]


def _regrow(labels, bad, pairs, unit, V, T, double_area, tol):
    """Split non-planar groups by growing regions from their largest triangles.

    A triangle joins a region if it is adjacent to it (through a merged
    pair), within the angle tolerance of the seed normal and has all
    vertices within half the distance tolerance of the seed plane.
    """
    labels = labels.copy()
    in_bad = (labels >= 0) & bad[np.maximum(labels, 0)]
    neighbours: dict[int, list[int]] = {}
    for a, b in pairs[in_bad[pairs[:, 0]] & in_bad[pairs[:, 1]]].tolist():
        neighbours.setdefault(a, []).append(b)
        neighbours.setdefault(b, []).append(a)
    free = set(np.nonzero(in_bad)[0].tolist())
    next_label = labels.max() + 1
    cos_tol = math.cos(ANGLE_TOLERANCE)
    for seed in sorted(free, key=lambda t: -double_area[t]):
        if seed not in free:
            continue
        free.discard(seed)
        normal = unit[seed]
        level = normal @ V[T[seed]].mean(axis=0)
        region = [seed]
        for t in region:
            for u in neighbours.get(t, ()):
                if u not in free or unit[u] @ normal < cos_tol:
                    continue
                if np.abs(V[T[u]] @ normal - level).max() <= 0.5 * tol:
                    free.discard(u)
                    region.append(u)
        labels[region] = next_label
        next_label += 1
    return labels


# --------------------------------------------------------------------------- #
# face polygons


def _batch_polygons(ids, k, first, successor, starts, V, normals, offsets, tol):
    """Vectorized polygons of faces with ``k`` boundary edges forming one strictly convex loop.

    Returns the faces that qualify with their polygons and halfspaces; the
    others are left to :func:`_general_face`.
    """
    walk = np.empty((len(ids), k), dtype=np.int64)
    walk[:, 0] = first[ids]
    ok = np.ones(len(ids), dtype=bool)
    for step in range(1, k + 1):
        nxt = successor[walk[:, step - 1]]
        ok &= nxt >= 0
        nxt = np.where(nxt >= 0, nxt, walk[:, 0])
        if step < k:
            ok &= nxt != walk[:, 0]  # a shorter loop: the face has several loops
            walk[:, step] = nxt
        else:
            ok &= nxt == walk[:, 0]
    n, d = normals[ids], offsets[ids]
    poly = V[starts[walk]]
    del walk
    poly -= (np.einsum("ikj,ij->ik", poly, n) - d[:, None])[..., None] * n[:, None, :]
    before, after = np.roll(poly, 1, axis=1), np.roll(poly, -1, axis=1)
    chord = norm(after - before)
    e1 = np.subtract(poly, before, out=before)
    e2 = np.subtract(after, poly, out=after)
    turn = np.einsum("ikj,ij->ik", cross(e1, e2), n)
    ok &= np.all(turn > tol * chord, axis=1)  # every vertex a real, convex corner
    turning = np.arctan2(turn, np.einsum("ikj,ikj->ik", e1, e2)).sum(axis=1)
    del e1, e2, before, after
    ok &= np.abs(turning - 2 * np.pi) < 1e-6  # winds once: simple and convex
    if not ok.all():
        poly = poly[ok]
    poly.flags.writeable = False
    rows, bounds = halfspaces(poly, n[ok])
    rows.flags.writeable = False
    bounds.flags.writeable = False
    return ids[ok], poly, rows, bounds


def _general_face(index, tris, starts, ends, V, normal, offset, centroid, area, triangles, tol) -> Face:
    """Face with any boundary: loops, holes, collinear vertices, non-convex outline."""
    u, v = plane_basis(normal)
    origin = offset * normal

    def to_2d(points: np.ndarray) -> np.ndarray:
        return np.stack([(points - origin) @ u, (points - origin) @ v], axis=1)

    def to_3d(xy: np.ndarray) -> np.ndarray:
        return frozen_array(origin + xy[:, :1] * u + xy[:, 1:] * v)

    loops, regular = chain_loops(starts.tolist(), ends.tolist())
    polygons = []
    for loop in loops:
        xy = to_2d(V[loop])
        signed = signed_area(xy)
        perimeter = np.linalg.norm(np.roll(xy, -1, axis=0) - xy, axis=1).sum()
        if abs(signed) > tol * perimeter:  # else a zero-area loop left by dropped slivers
            polygons.append((signed, xy))
    if not polygons:  # a face narrower than the tolerance: keep its longest loop
        xy = to_2d(V[max(loops, key=len)])
        polygons.append((signed_area(xy), xy))
    signed, outline = max(polygons, key=lambda item: item[0])
    if signed < 0:
        outline = outline[::-1]
    outline = remove_collinear(outline, tol)
    convex = regular and len(polygons) == 1 and is_convex(outline.tolist(), tol)
    vertices = to_3d(outline)
    if convex:
        region = vertices
    else:
        # triangulate the simplified outline (no interior vertices) when it is a
        # simple polygon without holes; else use the mesh triangles of the face
        ears = ear_clip(outline.tolist()) if regular and len(polygons) == 1 else None
        if ears is not None:
            piece = largest_convex_piece(ears, outline, tol)
        else:
            ids, local = np.unique(tris, return_inverse=True)
            piece = largest_convex_piece(local.reshape(-1, 3).tolist(), to_2d(V[ids]), tol)
        region = to_3d(piece)
    rows, bounds = halfspaces(region, normal)
    return Face(
        index=int(index), normal=normal, offset=offset, vertices=vertices, centroid=centroid,
        area=area, triangles=triangles, convex=convex, inequality_matrix=frozen_array(rows),
        inequality_offsets=frozen_array(bounds), region_vertices=region,
    )
