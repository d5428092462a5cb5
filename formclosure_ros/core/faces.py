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
    right-hand normal of its triangles.  :func:`formclosure_ros.core.mesh.object_from_mesh`
    makes the winding of a watertight mesh consistent and outward first.

Contact regions
    For a convex face the contact region is the face polygon itself, exactly.
    A non-convex face (non-convex outline or holes) is restricted to the
    largest convex piece of a Hertel-Mehlhorn style decomposition: triangles
    are greedily merged into convex polygons, longest shared edges first
    (:mod:`formclosure_ros.core.polygons`).  The triangles are an ear-clipping
    triangulation of the simplified outline for a face without holes (so the
    result does not depend on how finely the face is meshed), else the mesh
    triangles of the face.  The region is a union of triangles of the face,
    so it lies on the face.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import trimesh
from numpy.typing import ArrayLike
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from formclosure_ros.core.exceptions import InvalidInputError
from formclosure_ros.core.polygons import (
    chain_loops,
    ear_clip,
    halfspaces,
    is_convex,
    largest_convex_piece,
    plane_basis,
    remove_collinear,
    signed_area,
)

__all__ = [
    "ANGLE_TOLERANCE",
    "DISTANCE_TOLERANCE",
    "Face",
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


def extract_faces(mesh: trimesh.Trimesh, scale: float, where: str = "") -> tuple[Face, ...]:
    """Split a triangle mesh into its planar faces.

    The mesh's winding is used as it is (see
    :func:`formclosure_ros.core.mesh.object_from_mesh` for the correction of
    watertight meshes).

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Triangle mesh.
    scale : float
        Length the distance tolerance is relative to: the characteristic
        length of the object (:class:`formclosure_ros.core.mesh.GraspObject`).
    where : str, optional
        Text appended to error messages, e.g. ``" (part.stl)"``.

    Returns
    -------
    tuple of Face
        Faces numbered in the order of their first triangle.

    Raises
    ------
    InvalidInputError
        If the mesh is unusable or ``scale`` is not a positive number.
    """
    check_mesh(mesh, where)
    if not (isinstance(scale, (int, float, np.floating, np.integer)) and 0 < scale < math.inf):
        raise InvalidInputError(f"scale must be a positive number, got {scale!r}")
    return _extract(mesh, float(scale), where)


def check_mesh(mesh: object, where: str = "") -> None:
    """Raise InvalidInputError unless ``mesh`` is a non-empty triangle mesh with finite, distinct vertices."""
    if not isinstance(mesh, trimesh.Trimesh):
        raise InvalidInputError(f"expected a triangle mesh{where}, got {type(mesh).__name__}")
    if len(mesh.faces) == 0:
        raise InvalidInputError(f"mesh has no triangles{where}")
    corners = mesh.vertices[mesh.faces.ravel()]
    if not np.all(np.isfinite(corners)):
        raise InvalidInputError(f"mesh has non-finite vertex coordinates{where}")
    if np.abs(corners).max() > MAX_COORDINATE:
        raise InvalidInputError(f"mesh has vertex coordinates beyond {MAX_COORDINATE:g} (mesh units){where}: "
                                "not a mesh of an object to grasp, or in the wrong units")
    if np.ptp(corners, axis=0).max() == 0:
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


def _frozen(array: np.ndarray) -> np.ndarray:
    array = np.ascontiguousarray(array, dtype=float)
    array.flags.writeable = False
    return array


# --------------------------------------------------------------------------- #
# segmentation of the triangles into planar faces


def _extract(mesh: trimesh.Trimesh, length: float, where: str) -> tuple[Face, ...]:
    """Segment the mesh into planar faces and build them (see the module notes)."""
    tol = DISTANCE_TOLERANCE * length
    V = np.asarray(mesh.vertices, dtype=float)
    T = np.asarray(mesh.faces, dtype=np.int64)
    tri = V[T]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    double_area = np.linalg.norm(cross, axis=1)
    longest = np.linalg.norm(tri - np.roll(tri, -1, axis=1), axis=2).max(axis=1)
    valid = double_area > tol * longest  # smallest height above the tolerance
    if not valid.any():
        raise InvalidInputError(f"mesh has only degenerate triangles{where}")
    unit = np.zeros_like(cross)
    unit[valid] = cross[valid] / double_area[valid, None]

    pairs, pair_edges = _coplanar_pairs(mesh, V, T, unit, valid, tol)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(T), len(T)))
    labels = _renumber(np.where(valid, connected_components(graph, directed=False)[1], -1))
    planes = _fit_planes(V, T, cross, double_area, labels)
    if np.any(planes[-1] > tol):  # some group curves: split it against seed planes
        labels = _renumber(_regrow(labels, planes[-1] > tol, pairs, unit, V, T, double_area, tol))
        planes = _fit_planes(V, T, cross, double_area, labels)
    normals, offsets, areas, centroids, _ = planes
    for array in (normals, offsets, areas, centroids):
        array.flags.writeable = False
    n_faces = len(normals)
    boundary = _boundary_edges(T, valid, labels, pairs, pair_edges, n_faces)
    starts, ends, first, counts, successor, pinched = boundary
    tri_order = np.argsort(labels, kind="stable")[np.count_nonzero(labels < 0):]
    tri_order.flags.writeable = False
    tri_groups = np.split(tri_order, np.cumsum(np.bincount(labels[labels >= 0]))[:-1])

    faces: list[Face | None] = [None] * n_faces
    batchable = ~pinched & (counts >= 3) & (counts <= _BATCH_MAX_EDGES)
    for k in np.unique(counts[batchable]):
        ids = np.nonzero(batchable & (counts == k))[0]
        batch = _batch_polygons(ids, k, first, successor, starts, V, normals, offsets, tol)
        for f, poly, rows, bounds in zip(*batch):
            faces[f] = Face(
                index=int(f), normal=normals[f], offset=float(offsets[f]), vertices=poly,
                centroid=centroids[f], area=float(areas[f]), triangles=tri_groups[f], convex=True,
                inequality_matrix=rows, inequality_offsets=bounds, region_vertices=poly,
            )
    for f in range(n_faces):
        if faces[f] is None:
            edges = slice(first[f], first[f] + counts[f])
            faces[f] = _general_face(
                f, T[tri_groups[f]], starts[edges], ends[edges], V, normals[f], float(offsets[f]),
                centroids[f], float(areas[f]), tri_groups[f], tol,
            )
    return tuple(faces)  # type: ignore[arg-type]


def _coplanar_pairs(mesh, V, T, unit, valid, tol):
    """Adjacent triangle pairs to merge, and the index (0-2) of the shared edge in each.

    Edge ``k`` of a triangle joins its corners ``k`` and ``k + 1``.  A pair is
    merged if the edge is properly shared (opposite directions), the normals
    differ by at most the angle tolerance and each free vertex lies within
    ``tol`` of the other triangle's plane.
    """
    adjacency = np.asarray(mesh.face_adjacency, dtype=np.int64).reshape(-1, 2)
    free = np.asarray(mesh.face_adjacency_unshared, dtype=np.int64).reshape(-1, 2)
    t0, t1 = adjacency.T
    hit0, hit1 = T[t0] == free[:, :1], T[t1] == free[:, 1:]
    edge0, edge1 = (np.argmax(hit0, axis=1) + 1) % 3, (np.argmax(hit1, axis=1) + 1) % 3
    gap0 = np.abs(np.einsum("ij,ij->i", unit[t0], V[free[:, 1]] - V[T[t0, 0]]))
    gap1 = np.abs(np.einsum("ij,ij->i", unit[t1], V[free[:, 0]] - V[T[t1, 0]]))
    merged = (
        (hit0.sum(axis=1) == 1)
        & (hit1.sum(axis=1) == 1)
        & (T[t0, edge0] == T[t1, (edge1 + 1) % 3])
        & (T[t0, (edge0 + 1) % 3] == T[t1, edge1])
        & valid[t0]
        & valid[t1]
        & (np.einsum("ij,ij->i", unit[t0], unit[t1]) >= math.cos(ANGLE_TOLERANCE))
        & (gap0 <= tol)
        & (gap1 <= tol)
    )
    return adjacency[merged], np.stack([edge0, edge1], axis=1)[merged]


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


def _fit_planes(V, T, cross, double_area, labels):
    """Per face: unit normal (area weighted), offset (mean vertex), area,
    centroid (projected on the plane) and largest vertex distance from the plane."""
    ok = labels >= 0
    lab, n_faces = labels[ok], labels.max() + 1
    sums = np.stack([np.bincount(lab, cross[ok, j], n_faces) for j in range(3)], axis=1)
    normals = sums / np.linalg.norm(sums, axis=1)[:, None]
    corner_key = np.unique(lab[:, None] * len(V) + T[ok])
    corner_face, corner_vertex = corner_key // len(V), corner_key % len(V)
    count = np.bincount(corner_face, minlength=n_faces)
    mean = np.stack([np.bincount(corner_face, V[corner_vertex, j], n_faces) for j in range(3)], 1)
    offsets = np.einsum("ij,ij->i", normals, mean / count[:, None])
    area_t = 0.5 * double_area[ok]
    areas = np.bincount(lab, area_t, n_faces)
    centers = V[T[ok]].mean(axis=1)
    centroids = np.stack([np.bincount(lab, area_t * centers[:, j], n_faces) for j in range(3)], 1)
    centroids /= areas[:, None]
    centroids -= (np.einsum("ij,ij->i", normals, centroids) - offsets)[:, None] * normals
    dev = np.abs(np.einsum("tkj,tj->tk", V[T[ok]], normals[lab]) - offsets[lab, None]).max(axis=1)
    deviation = np.zeros(n_faces)
    np.maximum.at(deviation, lab, dev)
    return normals, offsets, areas, centroids, deviation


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
    poly -= (np.einsum("ikj,ij->ik", poly, n) - d[:, None])[..., None] * n[:, None, :]
    before, after = np.roll(poly, 1, axis=1), np.roll(poly, -1, axis=1)
    e1, e2 = poly - before, after - poly
    turn = np.einsum("ikj,ij->ik", np.cross(e1, e2), n)
    chord = np.linalg.norm(after - before, axis=2)
    ok &= np.all(turn > tol * chord, axis=1)  # every vertex a real, convex corner
    turning = np.arctan2(turn, np.einsum("ikj,ikj->ik", e1, e2)).sum(axis=1)
    ok &= np.abs(turning - 2 * np.pi) < 1e-6  # winds once: simple and convex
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
        return _frozen(origin + xy[:, :1] * u + xy[:, 1:] * v)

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
        area=area, triangles=triangles, convex=convex, inequality_matrix=_frozen(rows),
        inequality_offsets=_frozen(bounds), region_vertices=region,
    )
