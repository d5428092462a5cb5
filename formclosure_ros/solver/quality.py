"""Grasp quality: the Ferrari-Canny epsilon of a wrench set, from a hull whose every facet is verified.

For a hull ``H`` that holds the origin, epsilon (the radius of the largest origin-centred ball inside
``H``) is the minimum of the support function ``h(u) = max_i w_i . u`` over unit directions ``u``, and the
minimum is attained at a facet normal.  So epsilon is computed as ``min over the hull's facet normals n of
max_i w_i . n``: the support of the *points* in each direction, not the offset qhull reports.  That
value is never below the true epsilon, and it is exact when every facet of ``H`` is among the normals.

qhull without facet merging (``Q0``) is faster than its defaults on these sets, but it can
return facets that some points lie beyond (measured: 0.044 beyond, on a real mesh).  Every hull is
therefore checked (no point beyond any facet by more than ``1e-10`` of the set's size); a hull that
fails is recomputed with qhull's defaults (exact pre-merging), then with joggled input (``QJ``, whose
facets are valid by construction, to about 1e-9 relative).

A hull's facets grow about as N^3 (30,000 at 4 fingers x 32 cone edges), but only
the facet nearest the origin matters.  Above ``SUBSETS_ABOVE`` wrenches, epsilon is therefore found on a
growing subset ``S``: ``epsilon(S)`` (the minimum over the facets of hull(S)) never exceeds epsilon(W),
because hull(S) lies in hull(W), and ``min over those normals of max_{w in W} w . n`` is never below it.
While a facet of hull(S) lies nearer than that upper bound, it is not a facet of hull(W), so the point of W
farthest beyond it is added and the hull recomputed.  When no such facet is left the two bounds agree (to
``1e-12`` of the set's size) and the value is the full hull's.  The loop must add a point each round, so
it ends; past ``SUBSET_LIMIT`` of the set it stops and the whole hull is computed instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError

#: Points may lie beyond a facet by this much, relative to the largest coordinate of the set.
FACET_TOLERANCE = 1e-10
#: qhull options, fastest first; each result is verified before it is used.
_ATTEMPTS = ("Q0", None, "QJ")
#: Sets larger than this are solved on a growing subset (see the module docstring) ...
SUBSETS_ABOVE = 28
#: ... of this many points at first (chosen on the medians of random form-closure sets of 4 x 8 and
#: 5 x 8 wrenches, where the subset beats the whole hull; at 24 the whole hull is faster: see
#: docs/benchmarks.md).
SUBSET_SIZE = 16
#: Past this fraction of the set, the subset is dropped for the whole hull (cheaper than more rounds).
SUBSET_LIMIT = 0.75
#: The subset's bounds agree to this, relative to the largest coordinate of the set.
BOUND_TOLERANCE = 1e-12


def ferrari_canny_epsilon(W: np.ndarray) -> float:
    """Radius of the largest origin-centred ball inside the hull of the wrenches.

    Parameters
    ----------
    W
        ``(N, 6)`` primitive wrenches, torques already multiplied by the
        torque scale (so the figure is in the units that scale implies).

    Returns
    -------
    float
        The smallest support ``max_i w_i . n`` over the facet normals ``n`` of
        a verified convex hull (see the module docstring); 0 when the origin
        is not strictly inside or the hull is not six-dimensional.
    """
    W = np.asarray(W, dtype=float)
    if not _full_dimensional(W):
        return 0.0  # a hull of lower dimension holds no ball (joggling would invent one)
    normals = _nearest_facet_normals(W) if len(W) > SUBSETS_ABOVE else None
    if normals is None:
        normals = _verified_facet_normals(W)
    if normals is None:
        return 0.0
    support = (W @ normals.T).max(axis=0)
    return float(max(support.min(), 0.0))


def _full_dimensional(W: np.ndarray) -> bool:
    """True when the points span their space (a hull of lower dimension holds no ball)."""
    if W.ndim != 2 or len(W) <= W.shape[1] or np.abs(W).max(initial=0.0) == 0.0:
        return False
    sv = np.linalg.svd(W - W.mean(axis=0), compute_uv=False)
    return bool(sv[-1] > 1e-9 * sv[0])


def _nearest_facet_normals(W: np.ndarray) -> np.ndarray | None:
    """Facet normals of the hull of a subset of ``W`` that holds W's facet nearest the origin.

    None when the subset grows past ``SUBSET_LIMIT`` of ``W`` or its hull is degenerate (then the whole
    hull is used).
    """
    tolerance = BOUND_TOLERANCE * np.abs(W).max()
    chosen = np.zeros(len(W), dtype=bool)
    chosen[np.linspace(0, len(W) - 1, SUBSET_SIZE).round().astype(int)] = True
    while chosen.sum() <= SUBSET_LIMIT * len(W):
        S = W[chosen]
        if not _full_dimensional(S):
            return None
        normals = _verified_facet_normals(S)
        if normals is None:
            return None
        support_S = (S @ normals.T).max(axis=0)
        along = W @ normals.T
        upper = along.max(axis=0).min()              # epsilon(W) <= this
        nearer = support_S < upper - tolerance      # not facets of hull(W): the bound is not yet met
        if upper <= tolerance or not nearer.any():  # the origin is not strictly inside, or epsilon is met
            return normals
        beyond = np.unique(along[:, nearer].argmax(axis=0))
        chosen[beyond] = True                        # outside S: each is beyond a facet of hull(S)
    return None


def _verified_facet_normals(W: np.ndarray) -> np.ndarray | None:
    """Unit facet normals of a hull of ``W`` that no point lies beyond; None if qhull finds none."""
    hull = _hull(W)
    # No attempt verified (not seen on any tested set): the support over the last normals found is
    # still an upper bound of epsilon, never a value below it.
    return None if hull is None else hull[0]


def _hull(W: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool] | None:
    """Unit facet normals, simplices and whether they are verified (no point beyond a facet) of the first
    of ``_ATTEMPTS`` that verifies, else of the last that qhull finished; None if none did."""
    scale = np.abs(W).max()
    last = None
    for options in _ATTEMPTS:
        try:
            hull = ConvexHull(W, qhull_options=options)
        except (QhullError, ValueError):
            continue
        normals, offsets = hull.equations[:, :-1], hull.equations[:, -1]
        if (W @ normals.T + offsets).max() <= FACET_TOLERANCE * scale:
            return normals, hull.simplices, True
        last = normals, hull.simplices, False
    return last


@dataclass(frozen=True)
class NearestFacets:
    """The facets of a wrench set's hull nearest the origin: what a local ascent of epsilon needs.

    Attributes
    ----------
    epsilon : float
        The Ferrari-Canny epsilon (as :func:`ferrari_canny_epsilon`).
    normals : numpy.ndarray
        ``(K, 6)`` unit outward normals of the verified facets whose offset is at most ``window`` times
        epsilon, nearest first.
    offsets : numpy.ndarray
        ``(K,)`` their distances from the origin (``offsets[0] == epsilon``).
    vertices : numpy.ndarray
        ``(K, 6)`` the rows of ``W`` spanning each facet.
    """

    epsilon: float
    normals: np.ndarray
    offsets: np.ndarray
    vertices: np.ndarray


def nearest_facets(W: np.ndarray, window: float = 1.5,
                   hint: np.ndarray | None = None) -> NearestFacets | None:
    """The epsilon of ``W`` and its hull's facets within ``window`` times it; None when the origin is not
    strictly inside a six-dimensional hull.

    The hull is that of a growing subset, as :func:`ferrari_canny_epsilon`'s, started from ``hint`` (the
    rows spanning the nearest facets of a nearby wrench set: an ascent's previous step) when given:
    epsilon is exact when no facet of the subset's hull is nearer than the support of ``W`` bounds it, and
    a facet is listed only when no row of ``W`` lies beyond it, so each listed facet is one of ``W``'s hull.
    """
    W = np.asarray(W, dtype=float)
    if not _full_dimensional(W):
        return None
    tolerance = BOUND_TOLERANCE * np.abs(W).max()
    chosen = np.zeros(len(W), dtype=bool)
    if hint is not None and len(hint) > W.shape[1]:
        chosen[np.asarray(hint)] = True
    else:
        chosen[np.linspace(0, len(W) - 1, min(SUBSET_SIZE, len(W))).round().astype(int)] = True
    while True:
        rows = np.flatnonzero(chosen)
        hull = _hull(W[rows]) if _full_dimensional(W[rows]) else None
        if hull is None or not hull[2]:
            if chosen.all():
                return None
            chosen[:] = True
            continue
        normals, simplices, _ = hull
        along = W @ normals.T                                  # (N, facets)
        support = along.max(axis=0)
        offsets = (W[rows[simplices[:, 0]]] * normals).sum(axis=1)
        upper = support.min()
        if upper <= tolerance:
            return None
        nearer = offsets < upper - tolerance                   # not facets of hull(W)
        if not nearer.any():
            break
        chosen[np.unique(along[:, nearer].argmax(axis=0))] = True
    true = support <= offsets + tolerance
    keep = np.flatnonzero(true & (offsets <= window * upper + tolerance))
    keep = keep[np.argsort(offsets[keep])]
    return NearestFacets(float(upper), normals[keep], offsets[keep], rows[simplices[keep]])
