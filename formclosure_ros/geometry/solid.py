"""The solid a triangle soup bounds, from its generalized winding number: where a fingertip can touch it.

The generalized winding number (Jacobson, Kavan and Sorkine-Hornung, "Robust inside-outside segmentation
using generalized winding numbers", SIGGRAPH 2013) of a triangle soup is 1 inside a closed surface and 0
outside, and stays meaningful for several open surfaces, seams with T-junctions, holes, internal faces,
overlapping pieces and flipped triangles: the solid is where it is above 1/2.  libigl evaluates it (its
fast, hierarchical evaluation).

A point of a triangle is on the solid's boundary, where a fingertip can touch it, when just outside it
along one normal (at :data:`PROBE` of the object's size) the winding number is below 1/2 and just inside
it is above 1/2; that side decides which way is out, whatever the file's triangle order.  Each triangle is
probed at its centroid and, where another piece comes near, near its corners and edges (:data:`SAMPLES`;
a sliver, whose normal is not to be
trusted, and a triangle smaller than the probe's distance are taken as wound): a triangle whose probes
agree is kept
whole (flipped if its outside is behind it) or dropped whole (inside the solid: an internal face or a
seam between two pieces; or with the solid on neither side: a sheet that encloses nothing); a triangle
whose probes disagree is split in four, up to :data:`SPLITS` times, and what still disagrees is dropped,
so that a face partly covered keeps its exposed part (to the split's resolution) and no kept point is
covered.
"""

from __future__ import annotations

import enum
import functools
from dataclasses import dataclass

import igl
import numpy as np
from scipy.spatial import cKDTree

from formclosure_ros.common.budget import Budget
from formclosure_ros.common.exceptions import InvalidInputError

__all__ = ["PROBE", "Exposure", "Side", "SignedDistance", "WindingSolid", "exposure", "near_other_pieces",
           "solid_center_of_mass"]

#: Distance of the probes from the surface, relative to the object's size: a crack narrower than this
#: is no place for a fingertip.
PROBE = 1e-3
#: Barycentric coordinates of each triangle's probes: the centroid, and points near each corner and each
#: edge's midpoint (a triangle that reaches past another piece's edge is told by them).
SAMPLES = np.array([[1 / 3, 1 / 3, 1 / 3], [0.96, 0.02, 0.02], [0.02, 0.96, 0.02], [0.02, 0.02, 0.96],
                    [0.49, 0.49, 0.02], [0.02, 0.49, 0.49], [0.49, 0.02, 0.49]])
#: Times a triangle whose probes disagree is split in four before what still disagrees is dropped.
SPLITS = 2
#: Winding number above which a point is inside the solid.
INSIDE = 0.5
#: A probe is inside when its winding number is above ``INSIDE + MARGIN``, outside when below
#: ``INSIDE - MARGIN``; in between (near an opening, or a lone sheet, where it tends to 1/2) it is
#: neither, and no fingertip is placed there.
MARGIN = 0.1
#: Twice a triangle's area over its longest edge squared below which its normal is not trusted (a
#: sliver, as a union's cuts leave): it is taken as wound, not probed; so is a triangle smaller than the
#: probe's distance (probed, it would see the features around it, not itself).
SLIVER = 1e-3
#: Largest defect of a boundary's closure for which the boundary integral gives the centre of mass: a
#: closed boundary (whatever its T-junctions) has ``sum of area * centroid * normal^T`` equal to its volume
#: times the identity; the defect is the largest entry of the difference over ``area * size``.
CLOSURE_TOLERANCE = 1e-9
#: Largest disagreement, relative to the size, of a nearly closed boundary's centre of mass taken about
#: two origins for which it is used.
NEARLY_CLOSED = 1e-5
#: libigl's accuracy scale of the fast winding number's far field (its default is 2; larger is more
#: accurate and slower).  At 1.5 the winding number is within about 0.015 of the exact one at the
#: probes (measured against ``igl.winding_number`` on the benchmark's soups), well inside
#: :data:`MARGIN`, in half the time.
ACCURACY = 1.5
#: The winding number's hierarchy is built on the soup's triangles cut into pieces no longer than about
#: the bounding box's largest extent over this: long slivers (a CAD cylinder's sides, a cap's fan) would
#: give every node of the hierarchy a radius near the object's, and every query an exact sum over all of
#: them (a 6,000-triangle can of three surfaces loaded in 10 s).
PIECES = 32
#: Most pieces the hierarchy is built on (longer pieces beyond it).
MAX_PIECES = 1_000_000
#: Points per axis of the grid the centre of mass is taken over when the boundary is not closed.
GRID = 64


class Side(enum.IntEnum):
    """Where the solid is, seen from a triangle."""

    #: Outside in front (along the triangle's normal), inside behind: a boundary triangle as wound.
    BOUNDARY = 0
    #: Outside behind, inside in front: a boundary triangle wound inward.
    FLIPPED = 1
    #: Inside on both sides: an internal face, or a seam between two pieces.
    INSIDE = 2
    #: Outside on both sides (or undecided): a sheet that encloses nothing.
    OUTSIDE = 3
    #: The probes disagree: the triangle is partly covered.
    MIXED = 4


class WindingSolid:
    """The generalized winding number of a triangle soup, with its hierarchy built once.

    Parameters
    ----------
    vertices : (v, 3) float array
    triangles : (t, 3) int array
    """

    def __init__(self, vertices: np.ndarray, triangles: np.ndarray) -> None:
        V = np.ascontiguousarray(vertices, dtype=float)
        T = np.ascontiguousarray(triangles, dtype=np.int64)
        corners = _subdivided(V[T])
        if corners is not None:  # the same surface in shorter pieces
            V, T = corners.reshape(-1, 3), np.arange(3 * len(corners), dtype=np.int64).reshape(-1, 3)
        self._bvh = igl.FastWindingNumberBVH()
        self._bvh.init(V, T)

    def winding(self, points: np.ndarray) -> np.ndarray:
        """``(n,)`` winding numbers at ``(n, 3)`` points."""
        points = np.ascontiguousarray(np.asarray(points, dtype=float).reshape(-1, 3))
        if len(points) == 0:
            return np.zeros(0)
        return np.asarray(self._bvh.winding_number(points, ACCURACY), dtype=float)

    def sides(self, corners: np.ndarray, step: float, full: np.ndarray | None = None) -> np.ndarray:
        """:class:`Side` of each triangle of ``(t, 3, 3)`` corners, probed ``step`` off its surface: at
        every one of :data:`SAMPLES` where ``full`` (default: all), at its centroid elsewhere (a
        triangle no other piece comes near cannot be partly covered)."""
        full = np.ones(len(corners), dtype=bool) if full is None else np.asarray(full, dtype=bool)
        normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
        lengths = np.linalg.norm(normals, axis=1)
        normals = normals / np.where(lengths > 0, lengths, 1.0)[:, None]
        side = self._probed(corners, normals, SAMPLES[:1], step)[:, 0]
        if full.any():
            at = self._probed(corners[full], normals[full], SAMPLES[1:], step)
            agree = (at == side[full][:, None]).all(axis=1)
            side[full] = np.where(agree, side[full], Side.MIXED)
        edges = _longest_edges(corners)
        sliver = (lengths < SLIVER * edges**2) | (edges < step)
        return np.where(sliver, Side.BOUNDARY, side)

    def _probed(self, corners: np.ndarray, normals: np.ndarray, samples: np.ndarray,
                step: float) -> np.ndarray:
        """``(t, s)`` :class:`Side` seen at each sample of each triangle (``(t, 3, 3)`` corners, ``(t, 3)``
        unit normals)."""
        points = np.einsum("sk,tkd->tsd", samples, corners)
        offset = step * normals[:, None]
        w = self.winding(np.concatenate([points + offset, points - offset]).reshape(-1, 3))
        front, back = w.reshape(2, len(points), len(samples))
        front_in, back_in = front > INSIDE + MARGIN, back > INSIDE + MARGIN
        front_out, back_out = front < INSIDE - MARGIN, back < INSIDE - MARGIN
        return np.where(front_out & back_in, Side.BOUNDARY, np.where(front_in & back_out, Side.FLIPPED,
                        np.where(front_in & back_in, Side.INSIDE, Side.OUTSIDE)))


class SignedDistance:
    """The signed distance to a triangle soup: libigl's exact distance to its triangles (an AABB tree
    built once), negative where its generalized winding number is above 1/2 (so a soup need not be
    closed).

    Parameters
    ----------
    vertices : (v, 3) float array
    triangles : (t, 3) int array
    """

    def __init__(self, vertices: np.ndarray, triangles: np.ndarray) -> None:
        self._V = np.ascontiguousarray(vertices, dtype=float)
        self._T = np.ascontiguousarray(triangles, dtype=np.int64)
        self._tree = igl.AABB()
        self._tree.init(self._V, self._T)
        self._solid = WindingSolid(self._V, self._T)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """``(n,)`` signed distances of ``(n, 3)`` points."""
        points = np.ascontiguousarray(points, dtype=float).reshape(-1, 3)
        if len(points) == 0:
            return np.zeros(0)
        squared, _, _ = self._tree.squared_distance(self._V, self._T, points)
        d = np.sqrt(np.maximum(np.asarray(squared, dtype=float), 0.0))
        return np.where(self._solid.winding(points) > INSIDE, -d, d)


@dataclass(frozen=True)
class Exposure:
    """What a fingertip can touch of a surface: the triangles on the solid's boundary, wound outward.

    Attributes
    ----------
    vertices, triangles
        The boundary triangles (the kept ones whole, split ones in pieces), wound outward.
    inside, outside, mixed
        Surface triangles dropped: inside the solid (internal faces, seams), with the solid on neither
        side (sheets that enclose nothing), and partly covered ones split (their exposed parts kept).
    flipped
        Surface triangles kept whose winding was inward.
    removed_size
        Longest edge of the pieces of partly covered triangles dropped at the last split (0 if none):
        the kept boundary has gaps no wider than this where they were.
    """

    vertices: np.ndarray
    triangles: np.ndarray
    inside: int
    outside: int
    mixed: int
    flipped: int
    removed_size: float = 0.0

    @property
    def kept_all(self) -> bool:
        """Every triangle of the surface is on the boundary, whole."""
        return self.inside == self.outside == self.mixed == 0


def exposure(vertices: np.ndarray, triangles: np.ndarray, solid: WindingSolid, size: float,
             budget: Budget | None = None, near: np.ndarray | None = None) -> tuple[Exposure, np.ndarray]:
    """The part of a surface on the boundary of ``solid``, and the :class:`Side` of each surface triangle.

    Parameters
    ----------
    vertices, triangles
        The surface: ``(v, 3)`` and ``(t, 3)``.
    solid
        The winding number whose solid the surface bounds (the surface's own, or the file's soup).
    size
        The object's size: the probes are :data:`PROBE` times it off the surface.
    budget
        Asked between two rounds of splitting; None: never stopped.
    near
        ``(t,)`` bool: the triangles another piece may come near (probed at every sample; the others at
        their centroid only).  None: all.
    """
    V = np.asarray(vertices, dtype=float)
    T = np.asarray(triangles, dtype=np.int64)
    step = PROBE * size
    sides = solid.sides(V[T], step, near)
    keep = (sides == Side.BOUNDARY) | (sides == Side.FLIPPED)
    kept_T = np.where((sides[keep] == Side.FLIPPED)[:, None], T[keep][:, ::-1], T[keep])
    pieces_V, pieces_T = [V], [kept_T]
    mixed = int((sides == Side.MIXED).sum())
    corners = V[T[sides == Side.MIXED]]
    count = len(V)
    for _ in range(SPLITS):
        if len(corners) == 0 or (budget is not None and budget.expired()):
            break
        corners = _split(corners)
        side = solid.sides(corners, step)
        whole = (side == Side.BOUNDARY) | (side == Side.FLIPPED)
        if whole.any():
            done = corners[whole]
            flip = side[whole] == Side.FLIPPED
            done[flip] = done[flip][:, ::-1]
            pieces_V.append(done.reshape(-1, 3))
            pieces_T.append(count + np.arange(3 * len(done)).reshape(-1, 3))
            count += 3 * len(done)
        corners = corners[side == Side.MIXED]
    removed = float(_longest_edges(corners).max()) if len(corners) else 0.0
    result = Exposure(
        vertices=np.concatenate(pieces_V), triangles=np.concatenate(pieces_T).astype(np.int64),
        inside=int((sides == Side.INSIDE).sum()), outside=int((sides == Side.OUTSIDE).sum()), mixed=mixed,
        flipped=int((sides == Side.FLIPPED).sum()), removed_size=removed)
    return result, sides


def _subdivided(corners: np.ndarray) -> np.ndarray | None:
    """``(t, 3, 3)`` triangles cut into pieces no longer than about the bounding box's largest extent over
    :data:`PIECES` (at most :data:`MAX_PIECES` of them), or None when none is longer: each is cut
    uniformly until its shortest edge is short enough, then each piece in strips across its longest
    edges from the corner opposite its shortest.  The pieces tile the triangles, wound as they are."""
    if len(corners) == 0:
        return None
    edges = np.linalg.norm(np.roll(corners, -1, axis=1) - corners, axis=2)  # edge i: corner i to i + 1
    longest = float(np.ptp(corners.reshape(-1, 3), axis=0).max()) / PIECES
    if longest <= 0 or edges.max() <= longest:
        return None
    while True:
        uniform = np.maximum(1, np.ceil(edges.min(axis=1) / longest)).astype(int)
        strips = np.maximum(1, np.ceil(edges.max(axis=1) / (uniform * longest))).astype(int)
        if np.sum(uniform**2 * (2 * strips - 1)) <= MAX_PIECES:
            break
        longest *= 1.5
    corners = _by_template(corners, uniform, _uniform_template)
    edges = np.linalg.norm(np.roll(corners, -1, axis=1) - corners, axis=2)
    shortest = edges.argmin(axis=1)  # corners s -> s + 1; the apex is corner s + 2
    order = (shortest[:, None] + np.array([2, 0, 1])) % 3  # (apex, a, b), in the triangle's cyclic order
    corners = corners[np.arange(len(corners))[:, None], order]
    strips = np.maximum(1, np.ceil(edges.max(axis=1) / longest)).astype(int)
    return _by_template(corners, strips, _strip_template)


@functools.lru_cache(maxsize=None)
def _uniform_template(k: int) -> np.ndarray:
    """``(k^2, 3, 3)`` barycentric corners of a triangle cut into ``k^2`` similar ones, wound as it is."""
    def at(i, j):
        return (k - i - j) / k, i / k, j / k
    out = []
    for i in range(k):
        for j in range(k - i):
            out.append((at(i, j), at(i + 1, j), at(i, j + 1)))
            if j < k - i - 1:
                out.append((at(i + 1, j), at(i + 1, j + 1), at(i, j + 1)))
    return np.array(out)


@functools.lru_cache(maxsize=None)
def _strip_template(k: int) -> np.ndarray:
    """``(2k - 1, 3, 3)`` barycentric corners (of apex, a, b) of a triangle cut in ``k`` strips parallel
    to the edge ``a b``, wound as it is."""
    def on_a(i):
        return 1 - i / k, i / k, 0.0

    def on_b(i):
        return 1 - i / k, 0.0, i / k
    out = [(on_a(0), on_a(1), on_b(1))]
    for i in range(1, k):
        out += [(on_a(i), on_a(i + 1), on_b(i + 1)), (on_a(i), on_b(i + 1), on_b(i))]
    return np.array(out)


def _by_template(corners: np.ndarray, k: np.ndarray, template) -> np.ndarray:
    """Each of ``(t, 3, 3)`` triangles cut by ``template(k)`` for its ``k``."""
    return np.concatenate([np.einsum("psc,tcd->tpsd", template(int(value)), corners[k == value])
                           .reshape(-1, 3, 3)
                           for value in np.unique(k)])


def _longest_edges(corners: np.ndarray) -> np.ndarray:
    """``(t,)`` longest edge of each triangle of ``(t, 3, 3)`` corners."""
    return np.linalg.norm(corners - np.roll(corners, 1, axis=1), axis=2).max(axis=1)


def _split(corners: np.ndarray) -> np.ndarray:
    """Each triangle of ``(t, 3, 3)`` corners split in four at its edge midpoints (same winding)."""
    a, b, c = corners[:, 0], corners[:, 1], corners[:, 2]
    ab, bc, ca = (a + b) / 2, (b + c) / 2, (c + a) / 2
    return np.stack([np.stack([a, ab, ca], 1), np.stack([ab, b, bc], 1), np.stack([ca, bc, c], 1),
                     np.stack([ab, bc, ca], 1)], axis=1).reshape(-1, 3, 3)


def near_other_pieces(corners: np.ndarray, boxes: np.ndarray, owner: np.ndarray | None,
                      reach: float) -> np.ndarray:
    """``(t,)`` bool: the triangles of ``(t, 3, 3)`` corners another piece may come within ``reach`` of.

    ``boxes`` are the pieces' bounding boxes (``(p, 2, 3)``: low, high) and ``owner`` (``(t,)``) the piece
    of each triangle; with ``owner`` None (a surface made of all the pieces) a triangle is near when it
    meets the boxes of two pieces or more.  With owners, a triangle whose box meets another piece's box is
    near only if a vertex of that piece is within its circumradius, ``reach`` and the piece's longest
    edge of its centroid (a bound: no piece within ``reach`` is missed).
    """
    low, high = corners.min(axis=1) - reach, corners.max(axis=1) + reach
    near = np.zeros(len(corners), dtype=bool)
    block = max(1, 4_000_000 // max(1, len(boxes)))  # triangle x piece pairs at a time
    for start in range(0, len(corners), block):
        lo, hi = low[start:start + block], high[start:start + block]
        meets = np.all((lo[:, None] <= boxes[None, :, 1]) & (hi[:, None] >= boxes[None, :, 0]), axis=2)
        if owner is None:
            near[start:start + block] = meets.sum(axis=1) >= 2
        else:
            meets[np.arange(len(lo)), owner[start:start + block]] = False
            near[start:start + block] = meets.any(axis=1)
    if owner is None or not near.any():
        return near
    centroid = corners.mean(axis=1)
    radius = np.linalg.norm(corners - centroid[:, None], axis=2).max(axis=1)
    refined = np.zeros(len(corners), dtype=bool)
    for piece in range(len(boxes)):
        mine = owner == piece
        meets = np.all((low <= boxes[piece, 1]) & (high >= boxes[piece, 0]), axis=1)
        candidates = np.flatnonzero(near & ~mine & meets)
        if len(candidates) == 0:
            continue
        edge = float(_longest_edges(corners[mine]).max())
        bound = radius[candidates] + reach + edge
        # the piece's vertices within the bound of a candidate are those of its triangles that meet
        # the candidates' box grown by the bound
        region_low = centroid[candidates].min(axis=0) - bound.max()
        region_high = centroid[candidates].max(axis=0) + bound.max()
        theirs = corners[mine & np.all((low <= region_high) & (high >= region_low), axis=1)]
        distance, _ = cKDTree(theirs.reshape(-1, 3)).query(centroid[candidates],
                                                           distance_upper_bound=bound.max())
        refined[candidates] |= distance <= bound
    return refined


def _boundary_center(a: np.ndarray, b: np.ndarray, c: np.ndarray, origin: np.ndarray) -> np.ndarray | None:
    """The centre of mass by the divergence theorem over triangles ``a, b, c`` (``(t, 3)`` corners),
    taken about ``origin``; None when the volume found is not positive."""
    a, b, c = a - origin, b - origin, c - origin
    volume = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0   # signed tetrahedra with the origin
    if not volume.sum() > 0:
        return None
    return origin + (volume @ ((a + b + c) / 4.0)) / volume.sum()


def solid_center_of_mass(vertices: np.ndarray, triangles: np.ndarray, where: str = "",
                         solid: WindingSolid | None = None) -> tuple[np.ndarray, str]:
    """The centre of mass of the solid an outward-wound boundary encloses, and how it was found.

    A boundary that closes (within :data:`CLOSURE_TOLERANCE`; seams with T-junctions do, holes do not)
    gives it exactly by the divergence theorem (``"winding solid"``).  One with small holes (a crack
    between two pieces) gives it by the same integral when taken about the two far corners of the
    bounding box it agrees within :data:`NEARLY_CLOSED` of the size (a hole's error depends on the
    origin; ``"winding solid, nearly closed"``).  Otherwise it is the mean of the points of a
    :data:`GRID`-cubed grid over the bounding box whose winding number is above 1/2 (``"winding solid,
    grid"``: within about one grid step), the winding number being ``solid``'s (the soup that defines the
    solid) or, by default, the boundary's.

    Raises
    ------
    InvalidInputError
        When the boundary encloses no volume.
    """
    V = np.asarray(vertices, dtype=float)
    T = np.asarray(triangles, dtype=np.int64)
    a, b, c = V[T[:, 0]], V[T[:, 1]], V[T[:, 2]]
    cross = np.cross(b - a, c - a)  # twice the area times the unit normal
    area = 0.5 * np.linalg.norm(cross, axis=1).sum()
    size = float(np.ptp(V[T].reshape(-1, 3), axis=0).max())
    moment = 0.5 * np.einsum("ti,tj->ij", (a + b + c) / 3.0, cross)  # the integral of x n^T
    defect = np.abs(moment - np.trace(moment) / 3.0 * np.eye(3)).max()
    low, high = V[T].reshape(-1, 3).min(axis=0), V[T].reshape(-1, 3).max(axis=0)
    if defect <= CLOSURE_TOLERANCE * max(area * size, np.finfo(float).tiny):
        center = _boundary_center(a, b, c, (low + high) / 2)
        if center is not None:
            return center, "winding solid"
    about_low, about_high = _boundary_center(a, b, c, low), _boundary_center(a, b, c, high)
    if about_low is not None and about_high is not None and \
            np.linalg.norm(about_low - about_high) <= NEARLY_CLOSED * size:
        return (about_low + about_high) / 2, "winding solid, nearly closed"
    axes = [low[k] + (np.arange(GRID) + 0.5) * (high[k] - low[k]) / GRID for k in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    solid = WindingSolid(V, T) if solid is None else solid
    inside = grid[solid.winding(grid) > INSIDE]
    if len(inside) == 0:
        raise InvalidInputError(f"the mesh's surfaces enclose no volume{where}")
    return inside.mean(axis=0), "winding solid, grid"
