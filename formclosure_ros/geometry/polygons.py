"""Planar polygon helpers used to build the faces of a mesh.

Pure geometry on vertex lists and numpy arrays, with no mesh types:
chaining directed boundary edges into loops, signed area, removal of
collinear vertices, a convexity test, ear clipping, and the largest convex
piece of a Hertel-Mehlhorn style decomposition (triangles greedily merged
into convex polygons, longest shared edges first).  Polygons in the plane
are counter-clockwise (CCW) vertex cycles, given as ``(k, 2)`` arrays,
lists of ``[x, y]`` or indices into such a list.  :func:`plane_basis` and
:func:`halfspaces` relate a plane in space (its unit normal) to these
2D coordinates and to the half-space form ``A x <= b`` of a convex polygon.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

__all__ = [
    "chain_loops",
    "cross",
    "ear_clip",
    "halfspaces",
    "is_convex",
    "largest_convex_piece",
    "norm",
    "plane_basis",
    "points_on_triangles",
    "remove_collinear",
    "signed_area",
]

#: Polygons with more vertices are not ear-clipped (:func:`ear_clip` returns None).
_EAR_CLIP_MAX_VERTICES = 200


def halfspaces(poly: np.ndarray, normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Outward unit edge normals ``A`` and offsets ``b`` (``A x <= b`` inside) of CCW polygons.

    Works on one polygon (k, 3) with normal (3,) or a batch (n, k, 3) with (n, 3).
    """
    edges = np.roll(poly, -1, axis=-2) - poly
    rows = cross(edges, normal[..., None, :])
    rows /= norm(rows)[..., None]
    return rows, np.einsum("...j,...j->...", rows, poly)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross(a, b)`` of float arrays of 3-vectors (broadcast): the same products and differences,
    hence the same floats, without the copies of both inputs ``np.cross`` makes."""
    out = np.empty(np.broadcast_shapes(np.shape(a), np.shape(b)))
    product = np.empty(out.shape[:-1])
    for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        np.multiply(a[..., j], b[..., k], out=out[..., i])
        np.multiply(a[..., k], b[..., j], out=product)
        out[..., i] -= product
    return out


def norm(x: np.ndarray) -> np.ndarray:
    """``np.linalg.norm(x, axis=-1)`` of float 3-vectors: the same floats (squares summed left to right,
    as numpy's reduction does), several times faster than numpy's reduction over a short axis."""
    squares = np.square(x)
    total = squares[..., 0] + squares[..., 1]
    total += squares[..., 2]
    return np.sqrt(total, out=total)


def points_on_triangles(corners: np.ndarray, uniform: np.ndarray) -> np.ndarray:
    """``(..., 3)`` points of triangles ``(..., 3, 3)``, one per pair of uniform numbers ``(..., 2)`` in
    [0, 1): the pair folded into the triangle's half of the unit square, so that points drawn uniformly
    there are uniform over the triangle."""
    ab = np.array(uniform, dtype=float)
    flip = ab.sum(axis=-1) > 1.0
    ab[flip] = 1.0 - ab[flip]
    a = corners[..., 0, :]
    return a + ab[..., :1] * (corners[..., 1, :] - a) + ab[..., 1:] * (corners[..., 2, :] - a)


def plane_basis(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Orthonormal ``u, v`` in the plane with ``u x v == normal``."""
    axis = np.zeros(3)
    axis[np.argmin(np.abs(normal))] = 1.0
    u = np.cross(normal, axis)
    u /= np.linalg.norm(u)
    return u, np.cross(normal, u)


def signed_area(xy: np.ndarray) -> float:
    """Shoelace area of a 2D polygon, positive if counter-clockwise."""
    return 0.5 * float(np.sum(xy[:, 0] * np.roll(xy[:, 1], -1) - np.roll(xy[:, 0], -1) * xy[:, 1]))


def chain_loops(starts: list[int], ends: list[int]) -> tuple[list[list[int]], bool]:
    """Chain directed boundary edges into vertex loops.

    Returns the loops and whether the boundary was regular (every vertex
    starts at most one edge and every chain closed).
    """
    outgoing: dict[int, list[int]] = {}
    for s, e in zip(starts, ends):
        outgoing.setdefault(s, []).append(e)
    regular = all(len(targets) == 1 for targets in outgoing.values())
    loops = []
    while outgoing:
        start = next(iter(outgoing))
        loop, current = [], start
        while True:
            loop.append(current)
            targets = outgoing.get(current)
            if not targets:
                regular = False  # open chain
                break
            nxt = targets.pop()
            if not targets:
                del outgoing[current]
            if nxt == start:
                break
            current = nxt
        loops.append(loop)
    return loops, regular


def _line_distance(a: Sequence[float], b: Sequence[float], c: Sequence[float]) -> float:
    """Signed distance of ``b`` from the line ``a -> c`` (positive: left turn at ``b``)."""
    cx, cy = c[0] - a[0], c[1] - a[1]
    chord = math.hypot(cx, cy)
    if chord == 0.0:
        return -math.hypot(b[0] - a[0], b[1] - a[1])  # a spike: never collinear, never convex
    return ((b[0] - a[0]) * cy - (b[1] - a[1]) * cx) / chord


def remove_collinear(xy: np.ndarray, tol: float) -> np.ndarray:
    """Drop vertices within ``tol`` of the line from the last kept vertex to the next one."""
    if len(xy) <= 3:
        return xy
    start = int(np.argmax(np.linalg.norm(xy - xy.mean(axis=0), axis=1)))  # a hull corner
    pts = np.roll(xy, -start, axis=0).tolist()
    kept = [0]
    for i in range(1, len(pts)):
        if abs(_line_distance(pts[kept[-1]], pts[i], pts[(i + 1) % len(pts)])) > tol:
            kept.append(i)
    return np.roll(xy, -start, axis=0)[kept] if len(kept) >= 3 else xy


def is_convex(pts: list[list[float]], tol: float) -> bool:
    """CCW polygon with no reflex vertex beyond ``tol`` that winds exactly once."""
    k, turning = len(pts), 0.0
    for i in range(k):
        a, b, c = pts[i - 1], pts[i], pts[(i + 1) % k]
        if _line_distance(a, b, c) < -tol:
            return False
        e1x, e1y, e2x, e2y = b[0] - a[0], b[1] - a[1], c[0] - b[0], c[1] - b[1]
        turning += math.atan2(e1x * e2y - e1y * e2x, e1x * e2x + e1y * e2y)
    return abs(turning - 2 * math.pi) < 1e-6


def ear_clip(pts: list[list[float]]) -> list[list[int]] | None:
    """Triangulate a simple CCW polygon by ear clipping, as CCW index triples.

    Returns None if the polygon is not simple or too large (more than
    :data:`_EAR_CLIP_MAX_VERTICES` vertices).
    """
    if len(pts) > _EAR_CLIP_MAX_VERTICES:
        return None
    remaining, triangles = list(range(len(pts))), []
    while len(remaining) > 3:
        for j in range(len(remaining)):
            a, b, c = remaining[j - 1], remaining[j], remaining[(j + 1) % len(remaining)]
            if _line_distance(pts[a], pts[b], pts[c]) <= 0:
                continue  # reflex corner: not an ear
            if any(_in_triangle(pts[i], pts[a], pts[b], pts[c]) for i in remaining if i not in (a, b, c)):
                continue
            triangles.append([a, b, c])
            del remaining[j]
            break
        else:
            return None
    return triangles + [remaining]


def _in_triangle(p: Sequence[float], a: Sequence[float], b: Sequence[float], c: Sequence[float]) -> bool:
    """Whether ``p`` is inside or on the CCW triangle ``a b c``."""
    def left(u: Sequence[float], v: Sequence[float]) -> float:
        return (v[0] - u[0]) * (p[1] - u[1]) - (v[1] - u[1]) * (p[0] - u[0])

    return left(a, b) >= 0 and left(b, c) >= 0 and left(c, a) >= 0


def largest_convex_piece(triangles: list[list[int]], xy_array: np.ndarray, tol: float) -> np.ndarray:
    """Merge triangles greedily into convex polygons; return the largest (2D, CCW).

    ``triangles`` index the CCW points ``xy_array`` and tile the face.
    Shared edges are tried longest first; two polygons are merged when they
    share one contiguous chain of edges and their union is convex (collinear
    vertices allowed).  Every piece is a union of the triangles, so it lies on
    the face.
    """
    xy = xy_array.tolist()
    polygons = {t: corners for t, corners in enumerate(triangles)}
    parent = list(range(len(triangles)))
    owner = {}
    for t, (a, b, c) in enumerate(triangles):
        owner[a, b] = owner[b, c] = owner[c, a] = t
    shared = [(a, b) for (a, b) in owner if a < b and (b, a) in owner]
    shared.sort(key=lambda e: -math.dist(xy[e[0]], xy[e[1]]))

    def find(t: int) -> int:
        while parent[t] != t:
            parent[t] = parent[parent[t]]
            t = parent[t]
        return t

    for a, b in shared:
        p, q = find(owner[a, b]), find(owner[b, a])
        if p == q:
            continue
        union = _merge_polygons(polygons[p], polygons[q])
        if union is not None and is_convex([xy[i] for i in union], tol):
            parent[q] = p
            polygons[p] = union
            del polygons[q]

    def area(poly: list[int]) -> float:
        pts = [xy[i] for i in poly]
        return sum(a[0] * b[1] - a[1] * b[0] for a, b in zip(pts, pts[1:] + pts[:1]))

    best = max(polygons.values(), key=area)
    return remove_collinear(xy_array[best], tol)


def _merge_polygons(p: list[int], q: list[int]) -> list[int] | None:
    """Union of two CCW vertex cycles that share one contiguous chain of edges, else None."""
    q_edges = set(zip(q, q[1:] + q[:1]))
    n = len(p)
    shared = [(p[(i + 1) % n], p[i]) in q_edges for i in range(n)]
    run_starts = [i for i in range(n) if shared[i] and not shared[i - 1]]
    if len(run_starts) != 1:
        return None
    s = run_starts[0]
    run = 1
    while shared[(s + run) % n]:
        run += 1
    a, b = p[s], p[(s + run) % n]
    union = [p[(s + run + j) % n] for j in range(n - run + 1)]  # b ... a along p
    m, j = len(q), (q.index(a) + 1) % len(q)
    while q[j] != b:  # a ... b along q, exclusive
        union.append(q[j])
        j = (j + 1) % m
    return union if len(set(union)) == len(union) else None
