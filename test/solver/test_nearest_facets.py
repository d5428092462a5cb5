"""The hull's nearest facets (solver.quality.nearest_facets), as the epsilon ascent uses them."""

import numpy as np
import pytest
import trimesh

from formclosure_ros.common.options import PlanOptions
from formclosure_ros.geometry.mesh import object_from_mesh
from formclosure_ros.planning.sampling import SurfaceSampler
from formclosure_ros.solver.closure import shared_test
from formclosure_ros.solver.quality import ferrari_canny_epsilon, nearest_facets


@pytest.fixture(scope="module")
def wrench_sets():
    obj = object_from_mesh(trimesh.creation.torus(0.1, 0.03, major_sections=24, minor_sections=12))
    sampler = SurfaceSampler(obj, PlanOptions(friction_coefficient=0.5, finger_count=4))
    faces, points = sampler.draw(np.random.default_rng(1), 120, 4)
    return list(sampler.wrenches(faces, points))


def test_epsilon_is_ferrari_cannys_and_every_listed_facet_is_one_of_the_hull(wrench_sets):
    test = shared_test(1e-6)
    closed = 0
    for W in wrench_sets:
        facets = nearest_facets(W, window=1.5)
        if facets is None:   # the origin outside, or on the hull's boundary to rounding
            assert ferrari_canny_epsilon(W) <= 1e-12 * np.abs(W).max()
            continue
        closed += 1
        assert test(W).form_closure
        assert facets.epsilon == pytest.approx(ferrari_canny_epsilon(W), rel=1e-12)
        assert facets.offsets[0] == pytest.approx(facets.epsilon, rel=1e-12)
        assert np.all(np.diff(facets.offsets) >= 0)
        assert facets.offsets[-1] <= 1.5 * facets.epsilon * (1 + 1e-9)
        tolerance = 1e-9 * np.abs(W).max()
        for normal, offset, rows in zip(facets.normals, facets.offsets, facets.vertices):
            assert (W @ normal).max() <= offset + tolerance                  # no point beyond
            assert np.allclose(W[rows] @ normal, offset, atol=tolerance)     # spanned by its rows
    assert closed >= 20


def test_a_hint_from_a_nearby_set_gives_the_same_epsilon(wrench_sets):
    rng = np.random.default_rng(2)
    for W in wrench_sets[:40]:
        facets = nearest_facets(W)
        if facets is None:
            continue
        moved = W + 1e-3 * rng.normal(size=W.shape)
        hinted = nearest_facets(moved, hint=np.unique(facets.vertices))
        assert hinted is not None
        assert hinted.epsilon == pytest.approx(ferrari_canny_epsilon(moved), rel=1e-12)


def test_a_flat_set_has_none():
    W = np.random.default_rng(0).normal(size=(20, 6))
    W[:, 5] = 0.0
    assert nearest_facets(W) is None
