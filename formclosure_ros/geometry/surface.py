"""The object's surface, from the triangles of a file: clean-up, bodies, and their union.

What a manipulation stack sends is rarely one clean closed surface: convex decompositions (V-HACD,
CoACD) hold several touching or overlapping pieces, exports repeat triangles or whole shells, and some
triangles are degenerate.  :func:`object_surface` turns such a mesh into the surface fingertips can touch:

1. vertices closer than trimesh's merge tolerance are merged;
2. degenerate triangles (a repeated vertex, or no area) are dropped;
3. exact duplicate triangles (the same three vertices, in either winding) are dropped, which also removes
   a shell saved twice; the first occurrence stays, so face numbering follows the file;
4. the bodies are found: sets of triangles connected through edges that exactly two triangles share (an
   edge or a vertex where two pieces touch does not join them) or, when pieces touch along a plane, the
   file's own vertex lists.  Several bodies that are all closed are replaced
   by the boundary of their union, computed by manifold3d (through :func:`trimesh.boolean.union`): the
   faces inside the solid, where one piece enters another, are gone, and the centre of mass is that of
   the union.  Bodies that do not touch remain separate after the union: that is an error naming them,
   never a grasp across two objects.  The part of the union a fingertip can touch leaves out the seams
   where pieces touch (a piece on both sides, by the pieces' winding number);
5. several bodies of which some are open bound the solid of their generalized winding number
   (:mod:`formclosure_ros.geometry.solid`): its boundary, wound outward, is the surface; internal faces
   are dropped, and pieces that enclose nothing or lie inside are left out, named in the report.  Parts
   that do not come within ``TOUCH_TOLERANCE`` of each other are refused as bodies that do not touch.

The work of step 4 is per body (a mesh, a watertightness test, a hull each), so the bodies are counted
first, in one pass over the triangle adjacency: a mesh of more than ``max_pieces`` is refused before any
of it.  The per-body loops ask a :class:`~formclosure_ros.common.budget.Budget`, when one is given, after
each body and raise :class:`~formclosure_ros.common.exceptions.PlanningStopped` when it has expired
(cancelled, or past its deadline); manifold3d's union is one call, not interrupted.

Nothing of the input mesh is modified; the report (:class:`SurfaceReport`) says what was found and done.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import breadth_first_order, connected_components
from scipy.spatial import ConvexHull, QhullError, cKDTree

from formclosure_ros.common.budget import Budget
from formclosure_ros.common.exceptions import InvalidInputError, PlanningStopped
from formclosure_ros.common.outcomes import Termination
from formclosure_ros.geometry.solid import (INSIDE, PROBE, Side, WindingSolid, exposure, near_other_pieces,
                                            solid_center_of_mass)

__all__ = ["SurfaceReport", "object_surface"]

#: Bodies listed by name in an error message, at most.
_LISTED_BODIES = 4
#: Points along one open edge, at most, when parts of a soup are tested for touching.
_EDGE_SAMPLES = 64
#: Convex pieces closer than this, relative to the object's size, rest on each other (the parts of a
#: convex decomposition are computed one by one and meet with gaps of about 1e-5 of the size; the CoACD
#: test meshes are still one object at 3e-5).
TOUCH_TOLERANCE = 1e-4


@dataclass(frozen=True)
class SurfaceReport:
    """What :func:`object_surface` found in a mesh and what it did.

    Attributes
    ----------
    triangles_in_file, triangles
        Triangles read, and triangles of the surface used.
    degenerate_removed, duplicates_removed
        Triangles dropped as degenerate, and as exact duplicates of an earlier one.
    bodies_in_file
        Connected bodies after the clean-up (1 for an ordinary mesh).
    union
        True when several closed bodies were replaced by the boundary of their union.
    watertight
        The surface used is closed in the strict sense (every edge shared by two triangles).
    solid
        How the solid is defined: ``"closed"`` (one closed surface), ``"union"`` (the union of closed
        bodies), ``"winding"`` (the generalized winding number of several surfaces, some open:
        :mod:`formclosure_ros.geometry.solid`) or ``"open"`` (one open surface: no solid; torques are
        about its surface centroid).
    not_graspable
        Triangles of the surface no fingertip can touch, left out of the faces: in a seam where pieces
        touch, or inside the solid (internal faces).
    partly_graspable
        Triangles partly covered by another piece: only their exposed part is in the faces.
    flipped
        Triangles whose file winding was inward (turned outward).
    left_out
        The pieces of the file that are not part of the object, each named (triangles and bounding box)
        with the reason.
    center_of_mass, center_of_mass_source
        For a winding solid: its centre of mass and how it was found
        (:func:`~formclosure_ros.geometry.solid.solid_center_of_mass`); empty otherwise.
    """

    triangles_in_file: int
    triangles: int
    degenerate_removed: int
    duplicates_removed: int
    bodies_in_file: int
    union: bool
    watertight: bool
    solid: str = "closed"
    not_graspable: int = 0
    partly_graspable: int = 0
    flipped: int = 0
    left_out: tuple[str, ...] = ()
    center_of_mass: tuple[float, ...] = ()
    center_of_mass_source: str = ""

    @property
    def bounds_solid(self) -> bool:
        """The surface bounds a solid (torques are about its centre of mass)."""
        return self.solid != "open"

    def summary(self) -> str:
        """One line for messages, ``--list-faces`` and ``~/list_faces``."""
        parts = [f"{self.triangles} triangles"]
        if self.solid == "winding":
            parts.append(f"the solid of {self.bodies_in_file} surfaces (some open) by their winding number")
        elif self.bodies_in_file > 1:
            parts.append(f"the union of {self.bodies_in_file} closed bodies" if self.union
                         else f"{self.bodies_in_file} bodies")
        if self.solid != "winding":
            parts.append("closed" if self.watertight else "open (not watertight)")
        if self.flipped:
            parts.append(f"{self.flipped} triangle(s) turned outward")
        if self.not_graspable or self.partly_graspable:
            parts.append(f"{self.not_graspable} triangle(s) not graspable (seams, internal faces)"
                         + (f", {self.partly_graspable} partly" if self.partly_graspable else ""))
        if self.left_out:
            parts.append(f"{len(self.left_out)} piece(s) left out")
        removed = [f"{n} {what}" for n, what in ((self.duplicates_removed, "duplicate"),
                                                 (self.degenerate_removed, "degenerate")) if n]
        if removed:
            parts.append(" and ".join(removed) + f" triangle(s) dropped of {self.triangles_in_file}")
        return ", ".join(parts)

    def notes(self) -> list[str]:
        """What a reply must say about the object, one short sentence each (empty for a plain closed
        surface): an open surface, pieces joined, parts not graspable, pieces left out."""
        notes = []
        but = ", but for those left out" if self.left_out else ""
        if self.solid == "open":
            notes.append("the surface is open: torques are about its surface centroid, not a centre of mass")
        elif self.solid == "union":
            notes.append(f"{self.bodies_in_file} closed pieces were joined (their union){but}")
        elif self.solid == "winding":
            notes.append(f"{self.bodies_in_file} surfaces, some open, were joined by their winding "
                         f"number{but}")
        if self.not_graspable or self.partly_graspable:
            notes.append(f"{self.not_graspable + self.partly_graspable} triangle(s) in seams or inside the "
                         "solid are not graspable")
        notes += [f"left out: {what}" for what in self.left_out]
        return notes

    def to_dict(self) -> dict:
        return {**self.__dict__, "left_out": list(self.left_out), "summary": self.summary(),
                "notes": self.notes()}


def object_surface(mesh: trimesh.Trimesh, where: str = "", max_pieces: int | None = None,
                   budget: Budget | None = None, largest_body: bool = False
                   ) -> tuple[trimesh.Trimesh, trimesh.Trimesh | None, SurfaceReport]:
    """The surface of the object a mesh holds, the part of it a fingertip can touch, and what was done
    to get them (see the module docstring).

    Returns
    -------
    surface : trimesh.Trimesh
        The boundary of the solid (or the one open surface), wound outward where a solid is defined.
    graspable : trimesh.Trimesh or None
        The part of ``surface`` a fingertip can touch, where it is not all of it (None): seams between
        touching pieces and faces inside the solid are left out, partly covered triangles clipped.
    report : SurfaceReport

    Parameters
    ----------
    mesh
        Triangle mesh with finite vertices (as :func:`formclosure_ros.geometry.faces.check_mesh` checks).
    where
        Text appended to error messages, e.g. ``" (part.stl)"``.
    max_pieces
        Most separate pieces (bodies) the mesh may hold; None: any number.  The bodies are counted
        before any per-body work; when the file's own vertex lists hold at most ``max_pieces`` pieces,
        those are used as the pieces (pieces touching along a plane), as below the limit.
    budget
        Asked after each body of the per-body work; None: never stopped.
    largest_body
        For bodies that do not touch: keep the largest (by volume, or by area for open surfaces) and
        name the others in ``report.left_out``, instead of refusing the mesh.

    Raises
    ------
    InvalidInputError
        For a mesh with nothing but degenerate triangles, more than ``max_pieces`` pieces, closed bodies
        that do not touch, or surfaces that enclose no solid.
    PlanningStopped
        When ``budget`` expires during the per-body work.
    """
    surface, degenerate, duplicates = _cleaned(mesh, where)
    labels = _bodies(surface)
    count = int(labels.max()) + 1
    closed = False  # the pieces, more than one, all closed
    if count == 1:
        pieces = [surface]
    else:
        file_labels = _vertex_pieces(np.asarray(mesh.faces))
        in_file = int(file_labels.max()) + 1
        by_file = 1 < in_file and (max_pieces is None or in_file <= max_pieces)
        if max_pieces is not None and count > max_pieces:
            in_file_closed = _closed_file_pieces(mesh, file_labels, where, budget) if by_file else None
            if in_file_closed is None:
                shown = min(count, in_file) if in_file > max_pieces else count  # the fewer, if over the limit
                raise InvalidInputError(f"mesh holds {shown} separate pieces, more than max_pieces = "
                                        f"{max_pieces}{where}: give one object, or fewer pieces of it")
            pieces, closed = in_file_closed, True
        else:
            pieces = _pieces(surface, labels, budget)
            closed = _all_closed(pieces, budget)
            if not closed and by_file:
                # Pieces that touch along a plane, triangulated differently on each side (as the parts of
                # a convex decomposition are), share edges of three or more triangles; the file's own
                # vertex lists (OBJ, PLY, OFF: one per piece) may still tell them apart.
                in_file_closed = _closed_file_pieces(mesh, file_labels, where, budget)
                pieces, closed = (in_file_closed, True) if in_file_closed else (pieces, False)
    graspable, found = None, {"solid": "closed" if surface.is_watertight else "open"}
    if closed:
        surface, apart = _union(pieces, where, budget, largest_body)  # which winds each piece outward
        boxes = np.array([p.bounds for p in pieces])
        graspable, found = _graspable(surface, _concatenated(pieces), boxes, budget)
        found.update(solid="union", left_out=tuple(apart))
    elif len(pieces) > 1:
        surface, found = _winding_surface(surface, labels, where, budget, largest_body)
    report = SurfaceReport(
        triangles_in_file=len(mesh.faces), triangles=len(surface.faces), degenerate_removed=degenerate,
        duplicates_removed=duplicates, bodies_in_file=len(pieces), union=found["solid"] == "union",
        watertight=bool(surface.is_watertight), **found)
    return surface, graspable, report


def _size(mesh: trimesh.Trimesh) -> float:
    """The largest extent of the mesh's bounding box."""
    return float(np.ptp(mesh.vertices.view(np.ndarray)[mesh.faces.ravel()], axis=0).max())


def _concatenated(pieces: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    """One triangle soup of all the pieces (their vertices not merged)."""
    offsets = np.cumsum([0] + [len(p.vertices) for p in pieces[:-1]])
    return trimesh.Trimesh(np.concatenate([p.vertices for p in pieces]),
                           np.concatenate([p.faces + o for p, o in zip(pieces, offsets)]), process=False)


def _graspable(surface: trimesh.Trimesh, soup: trimesh.Trimesh, boxes: np.ndarray,
               budget: Budget | None) -> tuple[trimesh.Trimesh | None, dict]:
    """The part of a union's ``surface`` a fingertip can touch, seen from the pieces' own winding number
    (``soup``; ``boxes``: their bounding boxes): a seam where two pieces touch has a piece on both sides.
    None when it is all of it."""
    _go_on(budget)
    size = _size(surface)
    near = near_other_pieces(surface.triangles, boxes, None, 2 * PROBE * size)
    exposed, _ = exposure(surface.vertices, surface.faces, WindingSolid(soup.vertices, soup.faces), size,
                          budget, near)
    found = {"not_graspable": exposed.inside + exposed.outside, "partly_graspable": exposed.mixed}
    if exposed.kept_all and exposed.flipped == 0:
        return None, found
    return _welded(exposed.vertices, exposed.triangles), found


def _welded(vertices: np.ndarray, triangles: np.ndarray) -> trimesh.Trimesh:
    """A mesh of the triangles with coincident vertices merged and degenerate ones dropped."""
    mesh = trimesh.Trimesh(vertices, triangles, process=False)
    _merge_vertices(mesh)
    mesh = trimesh.Trimesh(mesh.vertices, np.asarray(mesh.faces)[~_degenerate(mesh)], process=False)
    mesh.remove_unreferenced_vertices()
    return mesh


def _winding_surface(soup: trimesh.Trimesh, labels: np.ndarray, where: str, budget: Budget | None,
                     largest_body: bool = False) -> tuple[trimesh.Trimesh, dict]:
    """The boundary of the solid of several surfaces, some open, by their generalized winding number
    (:mod:`formclosure_ros.geometry.solid`), wound outward; what was left out of it."""
    size = _size(soup)
    bodies = int(labels.max()) + 1
    oriented = _oriented(soup, labels, bodies, budget)
    _go_on(budget)
    corners = soup.vertices.view(np.ndarray)[oriented]
    order = np.argsort(labels, kind="stable")
    starts = np.searchsorted(labels[order], np.arange(bodies))
    boxes = np.stack([np.minimum.reduceat(corners.min(axis=1)[order], starts),
                      np.maximum.reduceat(corners.max(axis=1)[order], starts)], axis=1)
    near = near_other_pieces(corners, boxes, labels, 2 * PROBE * size)
    defined = WindingSolid(soup.vertices, oriented)  # the solid: its winding number above 1/2
    exposed, sides = exposure(soup.vertices, oriented, defined, size, budget, near)
    turned = int(np.any(oriented != soup.faces, axis=1).sum())
    if len(exposed.triangles) == 0:
        raise InvalidInputError(f"mesh holds {bodies} separate surfaces that enclose no solid{where} "
                                "(their winding number is nowhere above 1/2): give a closed surface, or one "
                                "open surface")
    boundary = _welded(exposed.vertices, exposed.triangles)
    # the parts of the boundary are apart by no more than what the clipping of partly covered triangles
    # removed: the last split's triangles
    split = exposed.removed_size
    boundary, apart = _one_object(boundary, max(TOUCH_TOLERANCE * size, split), where, budget, largest_body)
    left_out = list(apart)
    solid = None  # the boundary's winding number, for the pieces left out (if any)
    for body in range(bodies):
        side = sides[labels == body]
        if ((side == Side.OUTSIDE) | (side == Side.INSIDE)).all():
            part = _pieces(soup, (labels != body).astype(np.int64), count=1)[0]
            solid = solid or WindingSolid(boundary.vertices, boundary.faces)
            inside = np.median(solid.winding(part.triangles_center)) > INSIDE
            left_out.append(f"a piece of {len(part.faces)} triangles within {_bounds(part)} "
                            + ("is inside the solid" if inside else "encloses nothing"))
    _go_on(budget)
    center, source = solid_center_of_mass(boundary.vertices, boundary.faces, where, defined)
    found = {"solid": "winding", "not_graspable": exposed.inside + exposed.outside,
             "partly_graspable": exposed.mixed, "flipped": turned + exposed.flipped,
             "left_out": tuple(left_out), "center_of_mass": tuple(float(x) for x in center),
             "center_of_mass_source": source}
    return boundary, found


def _consistently_wound(triangles: np.ndarray) -> np.ndarray:
    """The triangles of one body (connected through edges two triangles share) wound consistently: each
    turned, if need be, to agree with the one it is reached from in a breadth-first walk from the first
    (the orientation of the whole is decided by the caller)."""
    T = np.asarray(triangles, dtype=np.int64)
    if len(T) < 2:
        return T
    directed = np.stack([T, np.roll(T, -1, axis=1)], axis=2).reshape(-1, 2)  # (3t, 2): u -> v
    key = np.sort(directed, axis=1)
    order = np.lexsort((key[:, 1], key[:, 0]))
    key = key[order]
    same = np.all(key[1:] == key[:-1], axis=1)
    if len(key) > 2:  # edges of three or more triangles join nothing here
        same &= ~np.r_[same[1:], False] & ~np.r_[False, same[:-1]]
    first, second = order[:-1][same], order[1:][same]
    a, b = first // 3, second // 3
    agree = directed[first, 0] != directed[second, 0]  # a shared edge runs both ways when consistent
    n = len(T)
    graph = coo_matrix((np.where(agree, 1, 2), (a, b)), shape=(n, n)).tocsr()
    graph = graph + graph.T
    flip = np.zeros(n, dtype=bool)
    up = np.arange(n)
    seen = np.zeros(n, dtype=bool)
    for start in range(n):
        if seen[start]:
            continue
        visit, parent = breadth_first_order(graph, start, directed=False, return_predecessors=True)
        seen[visit] = True
        children = visit[1:]
        up[children] = parent[children]
        flip[children] = np.asarray(graph[parent[children], children]).ravel() == 2
    # the parity of the flips on the path to the walk's start, by pointer jumping (log of the depth)
    while np.any(up != up[up]):
        flip, up = flip ^ flip[up], up[up]
    flip ^= flip[up]
    sign = np.where(flip, -1, 1)
    out = T.copy()
    out[sign < 0] = out[sign < 0][:, ::-1]
    return out


def _oriented(soup: trimesh.Trimesh, labels: np.ndarray, bodies: int, budget: Budget | None) -> np.ndarray:
    """The soup's triangles, each body's winding made consistent and turned outward, so that their
    winding numbers add up: a closed body by its volume, an open one away from the soup's centroid."""
    V = soup.vertices.view(np.ndarray)
    triangles = soup.faces.view(np.ndarray).copy()
    center = soup.area_faces @ soup.triangles_center / soup.area_faces.sum()
    order = np.argsort(labels, kind="stable")
    ends = np.searchsorted(labels[order], np.arange(bodies + 1))
    for begin, end in zip(ends[:-1], ends[1:]):
        _go_on(budget)
        rows = order[begin:end]
        faces = _consistently_wound(triangles[rows])
        a, b, c = V[faces[:, 0]], V[faces[:, 1]], V[faces[:, 2]]
        if _closed(faces, len(V)):
            outward = np.einsum("ij,ij->", a - center, np.cross(b - center, c - center)) > 0  # 6 x volume
        else:  # the area-weighted normals point away from the soup's centroid
            outward = np.einsum("ij,ij->", np.cross(b - a, c - a), (a + b + c) / 3 - center) >= 0
        triangles[rows] = faces if outward else faces[:, ::-1]
    return triangles


def _closed(triangles: np.ndarray, vertices: int) -> bool:
    """Every edge of the consistently wound ``(t, 3)`` triangles is used twice, once each way."""
    directed = np.stack([triangles, np.roll(triangles, -1, axis=1)], axis=2).reshape(-1, 2)
    keys = np.sort(directed[:, 0].astype(np.int64) * vertices + directed[:, 1])
    reverse = directed[:, 1].astype(np.int64) * vertices + directed[:, 0]
    return bool(np.all(keys[1:] != keys[:-1]) and np.isin(reverse, keys, assume_unique=True).all())


def _one_object(boundary: trimesh.Trimesh, tol: float, where: str, budget: Budget | None,
                largest_body: bool = False) -> tuple[trimesh.Trimesh, list[str]]:
    """The boundary, refused when its parts do not touch (or, with ``largest_body``, its largest body and
    the others named): parts (triangles connected through vertices) are one object when one comes within
    ``tol`` of another, along its open edges (a cap on a tube, with T-junctions) or at its vertices."""
    labels = _vertex_pieces(boundary.faces.view(np.ndarray))
    count = int(labels.max()) + 1
    if count == 1:
        return boundary, []
    group = list(range(count))

    def root(k):
        while group[k] != k:
            group[k] = group[group[k]]
            k = group[k]
        return k

    # Each part's vertices and points along its open edges; two parts touch where a point of one is
    # within tol of a point of the other, give or take the samples' spacing (a cap's rim on a tube's).
    points, owner, spacing = _edge_samples(boundary, labels, tol)
    _go_on(budget)
    pairs = owner[cKDTree(points).query_pairs(tol + spacing / 2, output_type="ndarray")].reshape(-1, 2)
    for a, b in np.unique(np.sort(pairs[pairs[:, 0] != pairs[:, 1]], axis=1), axis=0):
        group[root(int(a))] = root(int(b))
    roots = sorted({root(k) for k in range(count)})
    if len(roots) == 1:
        return boundary, []
    parts = _pieces(boundary, labels, budget)
    members = [[k for k in range(count) if root(k) == r] for r in roots]
    if largest_body:
        areas = [sum(parts[k].area for k in m) for m in members]
        keep = int(np.argmax(areas))
        apart = [f"a body of {sum(len(parts[k].faces) for k in m)} triangles within "
                 f"{_bounds(_concatenated([parts[k] for k in m]))} does not touch the largest"
                 for i, m in enumerate(members) if i != keep]
        return _concatenated([parts[k] for k in members[keep]]), apart
    listed = "; ".join(f"{sum(len(parts[k].faces) for k in m)} triangles within "
                       f"{_bounds(_concatenated([parts[k] for k in m]))}"
                       for m in members[:_LISTED_BODIES])
    more = f"; and {len(members) - _LISTED_BODIES} more" if len(members) > _LISTED_BODIES else ""
    raise InvalidInputError(f"mesh holds {len(members)} bodies that do not touch{where}: {listed}{more}; "
                            "a grasp must be on one object: give one body per request, or ask for "
                            "the largest body (largest_body)")


def _edge_samples(mesh: trimesh.Trimesh, labels: np.ndarray,
                  spacing: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Each part's vertices and points along its open edges (used by one triangle), at most ``spacing``
    apart and at most :data:`_EDGE_SAMPLES` to an edge: ``(n, 3)`` points, ``(n,)`` the part (``labels``
    of the triangles) of each, and the largest spacing they have (0 without open edges)."""
    V, T = mesh.vertices.view(np.ndarray), mesh.faces.view(np.ndarray)
    used = np.unique(T)
    part = np.zeros(len(V), dtype=labels.dtype)
    part[T.ravel()] = np.repeat(labels, 3)  # parts share no vertex
    points, owner = [V[used]], [part[used]]
    edges = mesh.edges_sorted  # row i belongs to triangle i // 3
    _, first, counts = np.unique(edges[:, 0].astype(np.int64) * len(V) + edges[:, 1], return_index=True,
                                 return_counts=True)
    rows = first[counts == 1]
    if len(rows) == 0:
        return points[0], owner[0], 0.0
    open_edges = V[edges[rows]]  # (e, 2, 3)
    lengths = np.linalg.norm(open_edges[:, 1] - open_edges[:, 0], axis=1)
    steps = np.clip(np.ceil(lengths / spacing).astype(int), 1, _EDGE_SAMPLES)
    edge = np.repeat(np.arange(len(open_edges)), steps - 1)
    start = np.repeat(np.cumsum(steps - 1) - (steps - 1), steps - 1)  # each edge's first sample
    along = (np.arange(len(edge)) - start + 1) / steps[edge]
    a, b = open_edges[edge, 0], open_edges[edge, 1]
    points.append(a + along[:, None] * (b - a))
    owner.append(labels[rows // 3][edge])
    return np.concatenate(points), np.concatenate(owner), float((lengths / steps).max())


def _closed_file_pieces(mesh: trimesh.Trimesh, file_labels: np.ndarray, where: str,
                        budget: Budget | None) -> list[trimesh.Trimesh] | None:
    """The pieces of the file's own vertex lists, each cleaned, if all are closed; else None."""
    if np.bincount(file_labels).min() < 4:  # a closed surface has 4 triangles at least (an STL's have 1)
        return None
    closed = []
    for piece in _pieces(mesh, file_labels, budget):
        closed.append(_cleaned(piece, where)[0])
        if not closed[-1].is_watertight:
            return None
    return closed


def _all_closed(pieces: list[trimesh.Trimesh], budget: Budget | None) -> bool:
    """Every piece is watertight."""
    for piece in pieces:
        _go_on(budget)
        if not piece.is_watertight:
            return False
    return True


def _go_on(budget: Budget | None) -> None:
    """Raise PlanningStopped if ``budget`` has expired."""
    if budget is not None and budget.expired():
        why = budget.why()
        hint = "" if why is Termination.CANCELLED else (
            "; nothing of it is kept, so a request with the same time limit stops here again: give this "
            "mesh a larger max_planning_time")
        raise PlanningStopped(f"the mesh clean-up was stopped ({why.replace('_', ' ')}) before the "
                              f"union of its pieces{hint}", why)


def _cleaned(mesh: trimesh.Trimesh, where: str) -> tuple[trimesh.Trimesh, int, int]:
    """The mesh with vertices merged and degenerate and duplicate triangles dropped; how many of each."""
    surface = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    _merge_vertices(surface)  # new arrays: the input's are only read
    T = np.asarray(surface.faces)
    degenerate = _degenerate(surface)
    if degenerate.all():
        raise InvalidInputError(f"mesh has only degenerate triangles{where}")
    kept = np.flatnonzero(~degenerate)
    _, first = np.unique(_row_keys(np.sort(T[kept], axis=1)), return_index=True)
    unique = kept[np.sort(first)]  # first occurrences, in file order
    surface = trimesh.Trimesh(surface.vertices, T[unique], process=False)
    surface.remove_unreferenced_vertices()
    return surface, int(degenerate.sum()), len(kept) - len(unique)


def _degenerate(mesh: trimesh.Trimesh) -> np.ndarray:
    """``(t,)`` bool: the mesh's degenerate triangles (a vertex named twice, or no area)."""
    T = np.asarray(mesh.faces)
    return (T[:, 0] == T[:, 1]) | (T[:, 1] == T[:, 2]) | (T[:, 0] == T[:, 2]) | ~(mesh.area_faces > 0)


def _merge_vertices(mesh: trimesh.Trimesh) -> None:
    """``mesh.merge_vertices()`` of a mesh made of positions and triangles only, by one sort of 64-bit keys.

    As in trimesh, referenced vertices whose coordinates round to the same multiples of ``tol.merge`` are
    one vertex, the first of them kept, numbered in the order of first occurrence; trimesh finds the
    groups by sorting 24-byte rows, slow for a million triangles.  Here the rows are sorted by a hash;
    should two different rows share a hash, trimesh's own merge runs instead.
    """
    if mesh.visual.defined:
        mesh.merge_vertices()
        return
    referenced = np.zeros(len(mesh.vertices), dtype=bool)
    referenced[mesh.faces] = True
    scale = 10**trimesh.util.decimal_to_digits(trimesh.tol.merge)
    vertices = mesh.vertices.view(np.ndarray)
    rows = np.empty(vertices.shape, dtype=np.int64)  # trimesh's (vertices * scale).round().astype(int64)
    scaled = np.empty(len(vertices))
    for j in range(3):
        rows[:, j] = np.round(np.multiply(vertices[:, j], scale, out=scaled), out=scaled)
    del scaled
    if not referenced.all():
        rows = rows[referenced]
    key = np.zeros(len(rows), dtype=np.uint64)
    for column in rows.T.view(np.uint64):
        key ^= column
        _mix(key)
    order = np.argsort(key, kind="stable")
    key = key[order]
    first = np.empty(len(key), dtype=bool)
    first[:1] = True
    np.not_equal(key[1:], key[:-1], out=first[1:])
    del key
    same_key = ~first[1:]
    ordered = np.empty(len(order), dtype=np.int64)
    for column in rows.T:
        np.take(column, order, out=ordered)
        if np.any((ordered[1:] != ordered[:-1]) & same_key):  # two rows with one hash
            mesh.merge_vertices()
            return
    del rows, ordered, same_key
    group_first = order[first]                  # first occurrence of each group (the sort is stable)
    rank = np.empty(len(group_first), dtype=np.int64)
    rank[np.argsort(group_first)] = np.arange(len(group_first))
    new_index = np.empty(len(order), dtype=np.int64)
    new_index[order] = rank[np.cumsum(first) - 1]
    inverse = np.zeros(len(mesh.vertices), dtype=np.int64)
    inverse[referenced] = new_index
    mesh.update_vertices(mask=np.nonzero(referenced)[0][np.sort(group_first)], inverse=inverse)


def _mix(key: np.ndarray) -> None:
    """The splitmix64 finalizer, in place on uint64 keys."""
    key ^= key >> np.uint64(30)
    key *= np.uint64(0xBF58476D1CE4E5B9)
    key ^= key >> np.uint64(27)
    key *= np.uint64(0x94D049BB133111EB)
    key ^= key >> np.uint64(31)


def _row_keys(rows: np.ndarray) -> np.ndarray:
    """One int64 per row of small non-negative integers (vertex indices), equal exactly for equal rows."""
    rows = np.asarray(rows, dtype=np.int64)
    bits = max(int(rows.max(initial=0)).bit_length(), 1)
    if bits * rows.shape[1] > 63:  # too many vertices to pack: compare whole rows
        return np.unique(rows, axis=0, return_inverse=True)[1].ravel()
    key = np.zeros(len(rows), dtype=np.int64)
    for column in rows.T:
        key = (key << bits) | column
    return key


def _pieces(mesh: trimesh.Trimesh, labels: np.ndarray, budget: Budget | None = None,
            count: int | None = None) -> list[trimesh.Trimesh]:
    """One mesh per label of the triangles (labels ``0 .. k - 1``; the first ``count`` of them), each with
    its triangles in the mesh's order and its vertices in the mesh's order (as ``mesh.submesh`` makes
    them, without its per-piece copies of normals, visuals and metadata)."""
    V, T = mesh.vertices.view(np.ndarray), mesh.faces.view(np.ndarray)
    order = np.argsort(labels, kind="stable")
    ends = np.searchsorted(labels[order], np.arange(int(labels.max()) + 2 if count is None else count + 1))
    pieces = []
    for begin, end in zip(ends[:-1], ends[1:]):
        _go_on(budget)
        used, faces = np.unique(T[order[begin:end]], return_inverse=True)
        pieces.append(trimesh.Trimesh(V[used], faces.reshape(-1, 3), process=False))
    return pieces


def _vertex_pieces(T: np.ndarray) -> np.ndarray:
    """Piece label of each triangle: components of the triangles sharing a vertex index (the file's own
    indices, before welding, or a welded surface's)."""
    n = int(T.max()) + 1
    rows = np.repeat(np.arange(len(T)), 3)
    graph = coo_matrix((np.ones(rows.size), (rows, T.ravel() + len(T))), shape=(len(T) + n, len(T) + n))
    return np.unique(connected_components(graph, directed=False)[1][:len(T)], return_inverse=True)[1]


def _bodies(mesh: trimesh.Trimesh) -> np.ndarray:
    """Body label of each triangle: components of the graph of triangles sharing an edge that exactly two
    triangles have (trimesh's ``face_adjacency``, kept in the mesh's cache for the faces)."""
    pairs = np.asarray(mesh.face_adjacency, dtype=np.int64).reshape(-1, 2)
    n = len(mesh.faces)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return connected_components(graph, directed=False)[1]


def _union(pieces: list[trimesh.Trimesh], where: str, budget: Budget | None = None,
           largest_body: bool = False) -> tuple[trimesh.Trimesh, list[str]]:
    """The boundary of the union of closed pieces; an error when they are not one object (or, with
    ``largest_body``, its largest body by volume, and the others named)."""
    for k, piece in enumerate(pieces):
        _go_on(budget)
        trimesh.repair.fix_normals(piece)
        if not piece.is_volume:
            raise InvalidInputError(f"piece {k} of the mesh ({len(piece.faces)} triangles within "
                                    f"{_bounds(piece)}) is closed but bounds no volume{where}")
    union = trimesh.boolean.union(pieces, engine="manifold")
    if union.body_count > 1:  # pieces that rest on each other across a small gap (a decomposition's)
        union = trimesh.boolean.union(_closed_gaps(pieces, budget), engine="manifold")
    if union.body_count > 1 and largest_body:
        parts = _pieces(union, _bodies(union), budget)
        keep = int(np.argmax([abs(p.volume) for p in parts]))
        return parts[keep], [f"a body of {len(p.faces)} triangles within {_bounds(p)} does not touch the "
                             "largest" for k, p in enumerate(parts) if k != keep]
    if union.body_count > 1:
        labels = _bodies(union)
        bodies = int(labels.max()) + 1
        parts = _pieces(union, labels, count=min(bodies, _LISTED_BODIES))  # only those listed are made
        listed = "; ".join(f"{len(p.faces)} triangles within {_bounds(p)}" for p in parts)
        more = f"; and {bodies - _LISTED_BODIES} more" if bodies > _LISTED_BODIES else ""
        raise InvalidInputError(
            f"mesh holds {bodies} bodies that do not touch{where}: {listed}{more}; "
            "a grasp must be on one object: give one body per request, or ask for the largest body "
            "(largest_body)")
    return union, []


def _bounds(mesh: trimesh.Trimesh) -> str:
    low, high = mesh.bounds
    return "[" + ", ".join(f"{a:.4g}..{b:.4g}" for a, b in zip(low, high)) + "]"


def _closed_gaps(pieces: list[trimesh.Trimesh], budget: Budget | None = None) -> list[trimesh.Trimesh]:
    """The pieces, each convex one extended across the gap where another piece rests against it.

    A facet plane of a convex piece is a contact plane for another piece when that piece lies beyond the
    plane and at least three of its vertices, not on one line, lie on the facet within ``TOUCH_TOLERANCE``
    of the object's size (the cut planes of a convex decomposition; pieces that meet at a point or along
    an edge do not rest on each other).  The piece is extended out of that facet by the gap measured
    there and a hair more, so that the two overlap and their union is one body; the facets that nothing
    rests on stay where they are, and the extended facet moves by the gap only (about 1e-5 of the size
    for CoACD's pieces).
    """
    bounds = np.array([p.bounds for p in pieces])  # (piece, low / high, axis)
    scale = float(np.ptp(bounds.reshape(-1, 3), axis=0).max())
    tol = TOUCH_TOLERANCE * scale
    # piece j is near piece k when their boxes, k's grown by tol, overlap
    near_pairs = np.all((bounds[None, :, 0] <= bounds[:, None, 1] + tol)
                        & (bounds[:, None, 0] - tol <= bounds[None, :, 1]), axis=2)
    np.fill_diagonal(near_pairs, False)
    out = []
    for k, piece in enumerate(pieces):
        _go_on(budget)
        near = [pieces[j].vertices for j in np.flatnonzero(near_pairs[k])]
        grown = _grown_at_contacts(piece, near, tol, 1e-7 * scale) if near and piece.is_convex else None
        out.append(piece if grown is None else grown)
    return out


def _grown_at_contacts(piece: trimesh.Trimesh, others: list[np.ndarray], tol: float,
                       overlap: float) -> trimesh.Trimesh | None:
    """The convex ``piece`` extended out of its contact facets by their gaps; None if it has none."""
    try:
        planes = ConvexHull(piece.vertices).equations  # n . x + c <= 0 inside, unit n
    except QhullError:
        return None
    push = np.zeros(len(planes))
    for vertices in others:
        outside = vertices @ planes[:, :3].T + planes[:, 3]  # (vertex, plane)
        beyond = outside.min(axis=0) >= -tol                  # the other piece is past the plane
        on_facet = (np.abs(outside) <= tol) & (outside.max(axis=1, keepdims=True) <= tol)
        for plane in np.flatnonzero(beyond & on_facet.any(axis=0)):
            resting = vertices[on_facet[:, plane]]
            if len(resting) >= 3 and np.linalg.matrix_rank(resting - resting[0], tol=1e-3 * tol) >= 2:
                push[plane] = max(push[plane], outside[on_facet[:, plane], plane].max() + overlap)
    contact = push > 0
    if not contact.any():
        return None
    V = piece.vertices
    on_plane = np.abs(V @ planes[contact, :3].T + planes[contact, 3]) <= tol  # (vertex, contact plane)
    vertex, plane = np.nonzero(on_plane)
    moved = V[vertex] + push[contact][plane, None] * planes[contact][plane, :3]
    return _hull(np.vstack([V, moved]))


def _hull(points: np.ndarray) -> trimesh.Trimesh:
    """The convex hull as a closed, outward-wound mesh, straight from qhull (no vertex merging)."""
    hull = ConvexHull(points, qhull_options="Qt")
    faces = hull.simplices.copy()
    tri = hull.points[faces]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    inward = np.einsum("ij,ij->i", normals, hull.equations[:, :3]) < 0
    faces[inward] = faces[inward][:, ::-1]
    used, faces = np.unique(faces, return_inverse=True)
    return trimesh.Trimesh(hull.points[used], faces.reshape(-1, 3), process=False)
