"""The Ferrari-Canny epsilon against an independent computation: every facet of the hull, by brute force."""

import itertools

import numpy as np
import pytest
import trimesh
from scipy.spatial import ConvexHull as QhullConvexHull
from scipy.spatial import QhullError

from formclosure_ros.geometry.mesh import object_from_mesh
from formclosure_ros.solver import quality
from formclosure_ros.solver.closure import QualitativeTest
from formclosure_ros.solver.planner import random_points_on_faces
from formclosure_ros.solver.quality import ferrari_canny_epsilon
from formclosure_ros.solver.wrenches import ContactWrenchModel


def brute_force_epsilon(W):
    """Every hyperplane through 6 of the points that has all points on one side is a facet (or lies in
    one); epsilon is the smallest distance from the origin to such a hyperplane.  No qhull involved."""
    N, d = W.shape
    subsets = np.array(list(itertools.combinations(range(N), d)))
    A = np.concatenate([W[subsets], np.ones((len(subsets), d, 1))], axis=2)  # n . x + c = 0 on the d points
    _, s, vt = np.linalg.svd(A)
    independent = s[:, -2] > 1e-9 * s[:, 0]  # a one-dimensional null space: a unique hyperplane
    plane = vt[independent, -1, :]
    n, c = plane[:, :d], plane[:, d]
    norm = np.linalg.norm(n, axis=1)
    keep = norm > 1e-12
    n, c = n[keep] / norm[keep, None], c[keep] / norm[keep]
    side = W @ n.T + c
    tol = 1e-9 * np.abs(W).max()
    supporting = (side <= tol).all(axis=0) | (side >= -tol).all(axis=0)
    return float(np.abs(c[supporting]).min())


def _wrench_sets(seed, count):
    """Form-closure wrench sets of 4 or 5 fingers on a cube, a cylinder and a sphere (N <= 24)."""
    rng = np.random.default_rng(seed)
    objects = [object_from_mesh(trimesh.creation.box(extents=(4, 4, 4))),
               object_from_mesh(trimesh.creation.cylinder(0.05, 0.2, sections=24)),   # metres
               object_from_mesh(trimesh.creation.icosphere(2, radius=30.0))]          # millimetres
    test = QualitativeTest()
    found = []
    while len(found) < count:
        obj = objects[len(found) % len(objects)]
        n = 4 + len(found) % 2
        faces = [obj.face(int(i)) for i in rng.choice(len(obj.faces), n, replace=False)]
        model = ContactWrenchModel(faces, 0.8, 4, obj.center_of_mass, 1.0 / obj.characteristic_length)
        W = model.primitive_wrenches(random_points_on_faces(faces, rng))
        if test(W).form_closure:
            found.append(W)
    return found


@pytest.mark.parametrize('seed', [0, 1])
def test_epsilon_equals_the_brute_force_hull(seed):
    for W in _wrench_sets(seed, 8):
        assert ferrari_canny_epsilon(W) == pytest.approx(brute_force_epsilon(W), rel=1e-9)


def test_near_degenerate_sets_duplicates_and_a_flat_set():
    W = _wrench_sets(5, 1)[0]
    near_duplicates = np.vstack([W, W[:4] + 1e-13])          # qhull's Q0 refuses these
    assert ferrari_canny_epsilon(near_duplicates) == pytest.approx(brute_force_epsilon(W), rel=1e-9)
    flat = W.copy()
    flat[:, 5] = 0.0                                          # a 5-dimensional hull: no ball in 6-D
    assert ferrari_canny_epsilon(flat) == 0.0
    assert ferrari_canny_epsilon(W + np.array([10.0, 0, 0, 0, 0, 0])) == 0.0  # origin outside


def test_a_hull_with_an_invalid_facet_is_not_used(monkeypatch):
    """A facet that points lie beyond (as qhull's Q0 can return) makes the hull be recomputed."""
    W = _wrench_sets(3, 1)[0]
    calls = []

    class CorruptedQ0:
        def __init__(self, points, qhull_options=None):
            hull = QhullConvexHull(points, qhull_options=qhull_options)
            self.equations, self.simplices = hull.equations.copy(), hull.simplices
            calls.append(qhull_options)
            if qhull_options == 'Q0':
                self.equations[0, -1] += 0.05 * np.abs(points).max()   # pulled in: points beyond it

    monkeypatch.setattr(quality, 'ConvexHull', CorruptedQ0)
    assert ferrari_canny_epsilon(W) == pytest.approx(brute_force_epsilon(W), rel=1e-9)
    assert calls == ['Q0', None]


def _largest_sets(seed, count, cone_edges):
    """Form-closure sets of 4 fingers on a box and a sphere with many cone edges (N = 4 * cone_edges)."""
    rng = np.random.default_rng(seed)
    objects = [object_from_mesh(trimesh.creation.box(extents=(4, 3, 2))),
               object_from_mesh(trimesh.creation.icosphere(2, radius=30.0))]
    test = QualitativeTest()
    found = []
    while len(found) < count:
        obj = objects[len(found) % 2]
        faces = [obj.face(int(i)) for i in rng.choice(len(obj.faces), 4, replace=False)]
        model = ContactWrenchModel(faces, 0.6, cone_edges, obj.center_of_mass,
                                   1.0 / obj.characteristic_length)
        W = model.primitive_wrenches(random_points_on_faces(faces, rng))
        if test(W).form_closure:
            found.append(W)
    return found


def _hull_sizes(monkeypatch):
    """Record the number of points of every hull computed."""
    sizes = []
    original = quality._verified_facet_normals

    def recorded(W):
        sizes.append(len(W))
        return original(W)

    monkeypatch.setattr(quality, '_verified_facet_normals', recorded)
    return sizes


def test_the_growing_subset_equals_the_brute_force_hull(monkeypatch):
    """From a first subset of 8 points, grown as far as needed, sets of 16-24 wrenches: same epsilon."""
    monkeypatch.setattr(quality, 'SUBSET_SIZE', 8)
    monkeypatch.setattr(quality, 'SUBSETS_ABOVE', 8)
    monkeypatch.setattr(quality, 'SUBSET_LIMIT', 1.0)
    sizes = _hull_sizes(monkeypatch)
    solved_on_subsets = 0
    for W in _wrench_sets(2, 10):
        sizes.clear()
        assert ferrari_canny_epsilon(W) == pytest.approx(brute_force_epsilon(W), rel=1e-9)
        solved_on_subsets += max(sizes) < len(W)
    assert solved_on_subsets >= 1


@pytest.mark.parametrize('cone_edges', [16, 32])
def test_the_growing_subset_equals_the_whole_hull_at_many_cone_edges(monkeypatch, cone_edges):
    sizes = _hull_sizes(monkeypatch)
    for W in _largest_sets(cone_edges, 4, cone_edges):
        sizes.clear()
        eps = ferrari_canny_epsilon(W)
        assert max(sizes) < len(W)                         # never the whole hull
        whole = QhullConvexHull(W).equations[:, :-1]       # qhull's defaults on every point
        assert eps == pytest.approx((W @ whole.T).max(axis=0).min(), rel=1e-12)
        assert eps > 0.0


def test_the_growing_subset_certifies_an_origin_outside():
    """Moving the set just past its nearest facet (from qhull's whole hull) puts the origin outside."""
    W = _largest_sets(4, 1, 32)[0]
    whole = QhullConvexHull(W).equations[:, :-1]
    support = (W @ whole.T).max(axis=0)
    eps, nearest = support.min(), whole[support.argmin()]
    assert ferrari_canny_epsilon(W - 1.001 * eps * nearest) == 0.0
    assert ferrari_canny_epsilon(W - 0.999 * eps * nearest) == pytest.approx(0.001 * eps, rel=1e-6)
    assert ferrari_canny_epsilon(W[:, [0, 1, 2, 3, 4, 4]]) == 0.0           # flat: 5-dimensional


def test_epsilon_against_support_function():
    """Ferrari-Canny epsilon = min over unit u of max_i u.w_i; check both bounds."""
    rng = np.random.default_rng(11)
    for _ in range(20):
        W = rng.normal(size=(40, 6))
        eps = ferrari_canny_epsilon(W)
        assert eps > 0
        u = rng.normal(size=(20000, 6))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        support = (u @ W.T).max(axis=1)
        assert eps <= support.min() + 1e-12       # the ball fits under every supporting plane
        hull = QhullConvexHull(W)
        k = np.argmin(-hull.equations[:, -1])
        assert (W @ hull.equations[k, :-1]).max() == pytest.approx(eps)  # and touches one
    assert ferrari_canny_epsilon(rng.normal(size=(40, 6)) + 10.0) == 0.0


def test_epsilon_matches_qhull_with_default_options_on_degenerate_sets():
    """The unmerged fast path gives qhull's default answer, ties and duplicates included."""
    rng = np.random.default_rng(12)
    for k in range(120):
        W = rng.normal(size=(int(rng.integers(8, 60)), 6)) + rng.normal(size=6) * rng.uniform(0, 0.8)
        if k % 3 == 0:
            W = np.vstack([W, -W])      # symmetric: many facets at the same distance
        if k % 4 == 0:
            W = np.round(W, 1)          # duplicated and coplanar points
        try:
            hull = QhullConvexHull(W)
            expected = max((-hull.equations[:, -1]).min(), 0.0)
        except QhullError:
            expected = 0.0
        assert ferrari_canny_epsilon(W) == pytest.approx(expected, abs=1e-12)
