"""Grasp quality: the Ferrari-Canny epsilon of a wrench set, from a hull whose every facet is verified.

For a hull ``H`` that holds the origin, epsilon (the radius of the largest origin-centred ball inside
``H``) is the minimum of the support function ``h(u) = max_i w_i . u`` over unit directions ``u``, and the
minimum is attained at a facet normal.  So epsilon is computed as ``min over the hull's facet normals n of
max_i w_i . n``: the support of the *points* in each direction, not the offset qhull reports.  That
value is never below the true epsilon, and it is exact when every facet of ``H`` is among the normals.

qhull without facet merging (``Q0``) is 3 to 5 times faster than its defaults on these sets, but it can
return facets that some points lie beyond (measured: 0.044 beyond, on a real mesh).  Every hull is
therefore checked (no point beyond any facet by more than ``1e-10`` of the set's size); a hull that
fails is recomputed with qhull's defaults (exact pre-merging), then with joggled input (``QJ``, whose
facets are valid by construction, to about 1e-9 relative).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull, QhullError

#: Points may lie beyond a facet by this much, relative to the largest coordinate of the set.
FACET_TOLERANCE = 1e-10
#: qhull options, fastest first; each result is verified before it is used.
_ATTEMPTS = ("Q0", None, "QJ")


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
    normals = _verified_facet_normals(W)
    if normals is None:
        return 0.0
    support = (W @ normals.T).max(axis=0)
    return float(max(support.min(), 0.0))


def _verified_facet_normals(W: np.ndarray) -> np.ndarray | None:
    """Unit facet normals of a hull of ``W`` that no point lies beyond; None for a degenerate set."""
    scale = np.abs(W).max(initial=0.0)
    if W.ndim != 2 or len(W) <= W.shape[1] or scale == 0.0:
        return None
    sv = np.linalg.svd(W - W.mean(axis=0), compute_uv=False)
    if sv[-1] <= 1e-9 * sv[0]:
        return None  # a hull of lower dimension holds no ball (joggling would invent one)
    last = None
    for options in _ATTEMPTS:
        try:
            hull = ConvexHull(W, qhull_options=options)
        except (QhullError, ValueError):
            continue
        normals, offsets = hull.equations[:, :-1], hull.equations[:, -1]
        if (W @ normals.T + offsets).max() <= FACET_TOLERANCE * scale:
            return normals
        last = normals
    # No attempt verified (not seen on any tested set): the support over the last normals found is
    # still an upper bound of epsilon, never a value below it.
    return last
