"""The qualitative test (Sec. 3.2) against independent criteria, corner cases included.  (The epsilon
against qhull and the support function is in test_quality.py.)"""

import numpy as np
import pytest
from scipy.spatial import ConvexHull, QhullError

from formclosure_ros.solver.closure import QualitativeTest, positive_combination_margin, positively_spans


def _qhull_contains_origin(W):
    """Second independent criterion: every qhull facet has the origin strictly inside."""
    try:
        hull = ConvexHull(W)
    except QhullError:
        return False  # lower-dimensional hull
    return bool(np.all(hull.equations[:, -1] < -1e-9))


def _random_sets(rng, count):
    """Random wrench sets: general, shifted off the origin, and degenerate (rank < 6)."""
    for k in range(count):
        N = int(rng.integers(7, 48))
        W = rng.normal(size=(N, 6)) + rng.normal(size=6) * rng.uniform(0.0, 1.5)
        kind = k % 6
        if kind == 0:  # a 5-dimensional hull through or near the origin
            W[:, 5] = W[:, :5] @ rng.normal(size=5)
        elif kind == 1:  # a 4-dimensional hull, exactly through the origin
            basis = rng.normal(size=(4, 6))
            W = (rng.normal(size=(N, 4)) + 0.1) @ basis
        elif kind == 2:  # few points: a simplex or less
            W = W[: int(rng.integers(2, 8))]
        yield W


def test_agrees_with_two_independent_criteria_on_random_sets():
    rng = np.random.default_rng(2001)
    test = QualitativeTest()
    outcomes = {True: 0, False: 0}
    for W in _random_sets(rng, 600):
        result = test(W)
        margin = positive_combination_margin(W)
        lp_says = margin > 1e-9 and np.linalg.matrix_rank(W - W.mean(axis=0)) == 6
        if result.status == "near_boundary":
            continue
        assert result.form_closure == lp_says, (result, margin)
        assert result.form_closure == _qhull_contains_origin(W)
        assert (result.distance_difference < 0) == result.form_closure or result.status == "degenerate"
        outcomes[result.form_closure] += 1
    # The sample must exercise both answers, or the comparison proves little.
    assert outcomes[True] > 60 and outcomes[False] > 200


def test_distance_difference_matches_geometry():
    """|PQ| is where the ray P->O leaves the hull: check it with qhull's facets."""
    rng = np.random.default_rng(7)
    test = QualitativeTest()
    for _ in range(50):
        W = rng.normal(size=(30, 6)) + rng.normal(size=6)
        r = test(W)
        P = W.mean(axis=0)
        t = -P / np.linalg.norm(P)
        hull = ConvexHull(W)
        normals, offsets = hull.equations[:, :-1], hull.equations[:, -1]
        # P + s t leaves the hull at the smallest s > 0 with normals.(P + s t) + offsets = 0.
        rates = normals @ t
        s = -(normals @ P + offsets)[rates > 0] / rates[rates > 0]
        assert r.pq == pytest.approx(s.min(), rel=1e-6)
        assert r.po == pytest.approx(np.linalg.norm(P))
        # e is the normal of the facet crossed: e.(w - P) <= 1 with equality on that facet.
        e_full = r.direction * r.lp_value / (r.direction @ t)
        assert np.max((W - P) @ e_full) == pytest.approx(1.0, abs=1e-6)


def test_rank_deficient_hull_is_never_form_closure():
    rng = np.random.default_rng(3)
    # Symmetric set about the origin inside a 5-dimensional subspace: the origin is in its
    # relative interior, and the LP would be unbounded without the rank check.
    V = rng.normal(size=(20, 5))
    W = np.hstack([np.vstack([V, -V]), np.zeros((40, 1))])
    r = QualitativeTest()(W)
    assert not r.form_closure
    assert r.status == "degenerate" and r.rank == 5
    assert positive_combination_margin(W) > 0  # what a test blind to the dimension would accept


def test_centroid_at_origin_full_rank_is_form_closure():
    rng = np.random.default_rng(4)
    V = rng.normal(size=(10, 6))
    W = np.vstack([V, -V])  # centroid exactly at the origin
    r = QualitativeTest()(W)
    assert r.form_closure and r.po < 1e-12 and r.distance_difference < 0


def test_centroid_at_origin_degenerate_is_not_form_closure():
    V = np.random.default_rng(5).normal(size=(10, 6))
    V[:, 0] = 0.0
    r = QualitativeTest()(np.vstack([V, -V]))
    assert not r.form_closure and r.status == "degenerate"


def test_origin_on_a_facet_is_near_boundary_not_form_closure():
    # The 6-cube [0, 2]^6 shifted so that the origin lies on its facet x1 = 0.
    corners = np.array(np.meshgrid(*[[0.0, 2.0]] * 6)).reshape(6, -1).T
    W = corners - np.array([0.0, 1, 1, 1, 1, 1])
    r = QualitativeTest()(W)
    assert r.status == "near_boundary" and not r.form_closure
    inside = QualitativeTest()(W - np.array([1e-3, 0, 0, 0, 0, 0]))
    assert inside.form_closure
    outside = QualitativeTest()(W + np.array([1e-3, 0, 0, 0, 0, 0]))
    assert outside.status == "outside"


def test_all_zero_and_single_point_sets():
    assert QualitativeTest()(np.zeros((8, 6))).status == "degenerate"
    assert not QualitativeTest()(np.ones((1, 6))).form_closure


def test_positively_spans_in_three_dimensions():
    axes = np.vstack([np.eye(3), -np.eye(3)])
    assert positively_spans(axes)
    assert not positively_spans(axes[:5])          # -z missing
    assert not positively_spans(np.vstack([np.eye(3), -np.ones((1, 3))])[:3])
    assert positively_spans(np.vstack([np.eye(3), -np.ones((1, 3))]))  # a simplex around 0
