"""The compiled ray-shooting LP (``solver/_ray_lp.c``) against HiGHS, and its hand-backs to HiGHS."""

import numpy as np
import pytest
import trimesh

from formclosure_ros.geometry.mesh import object_from_mesh
from formclosure_ros.solver import closure
from formclosure_ros.solver.closure import QualitativeTest
from formclosure_ros.solver.planner import random_points_on_faces
from formclosure_ros.solver.wrenches import ContactWrenchModel


def test_the_package_builds_the_compiled_solver():
    assert closure.COMPILED_LP, "solver/_ray_lp*.so is missing: the build skipped the C solver"


def _ray_lps(seed, count):
    """(D, t) of the qualitative test on random grasps of 3-5 fingers, as the planner builds them."""
    rng = np.random.default_rng(seed)
    objects = [object_from_mesh(trimesh.creation.box(extents=(4, 3, 2))),
               object_from_mesh(trimesh.creation.icosphere(1, radius=0.05)),
               object_from_mesh(trimesh.creation.cylinder(0.05, 0.2, sections=12))]
    lps = []
    while len(lps) < count:
        obj = objects[len(lps) % 3]
        n, m = [(3, 4), (4, 8), (5, 6)][len(lps) % 3]
        faces = [obj.face(int(i)) for i in rng.choice(len(obj.faces), n, replace=False)]
        model = ContactWrenchModel(faces, float(rng.uniform(0.2, 1.0)), m, obj.center_of_mass,
                                   1.0 / obj.characteristic_length)
        W = model.primitive_wrenches(random_points_on_faces(faces, rng))
        P = W.mean(axis=0)
        if np.linalg.matrix_rank(W - P) == 6:
            lps.append((W - P, -P / np.linalg.norm(P)))
    return lps


@pytest.mark.skipif(not closure.COMPILED_LP, reason="no compiled solver")
def test_the_compiled_vertex_is_highs_vertex():
    test = QualitativeTest()
    solver = closure._CompiledRayLP()
    answered = 0
    for D, t in _ray_lps(0, 400):
        status, x_highs, z_highs = test._highs_ray_lp(D, t)
        assert status == "optimal"
        x, tied = solver(D, t)
        if x is None:
            continue                              # handed to HiGHS (a hard LP)
        answered += 1
        assert (D @ x).max() <= 1.0 + 1e-9
        assert t @ x == pytest.approx(z_highs, rel=1e-10)   # optimal, tie or not
        if not tied:
            assert np.abs(x - x_highs).max() <= 1e-8 * np.abs(x_highs).max()
    assert answered >= 390


@pytest.mark.skipif(not closure.COMPILED_LP, reason="no compiled solver")
def test_ties_and_unbounded_lps_go_to_highs():
    solver = closure._CompiledRayLP()
    box = np.vstack([np.eye(6), -np.eye(6)])          # |x_i| <= 1
    t = np.array([0.6, 0.8, 0, 0, 0, 0])
    x, tied = solver(box, t)                           # a face of optimal vertices: a tie
    assert tied and t @ x == pytest.approx(1.4, rel=1e-14) and np.abs(x).max() <= 1.0 + 1e-14
    x, tied = solver(box, np.array([1, 2, 3, 4, 5, 6]) / 9.5)
    assert not tied
    np.testing.assert_allclose(x, np.ones(6), atol=1e-14)
    half = np.vstack([np.eye(6), -np.eye(6)[:5]])     # x_6 unbounded below
    assert solver(half, -np.eye(6)[5]) == (None, False)
    status, _, z, _ = QualitativeTest()._ray_lp(half, -np.eye(6)[5])
    assert status == "unbounded" and z == np.inf


def test_qualitative_test_gives_the_same_verdicts_without_the_compiled_solver(monkeypatch):
    compiled = QualitativeTest()
    monkeypatch.setattr(closure, "COMPILED_LP", False)
    highs = QualitativeTest()
    assert highs._compiled is None
    for D, t in _ray_lps(1, 150):
        W = D + 0.3 * t                              # centroid moved along the ray: either verdict
        a, b = compiled(W), highs(W)
        assert a.status is b.status
        assert a.distance_difference == pytest.approx(b.distance_difference, rel=1e-9, abs=1e-12)
        np.testing.assert_allclose(a.direction, b.direction, atol=1e-8)


@pytest.mark.skipif(not closure.COMPILED_LP, reason="no compiled solver")
def test_a_tie_keeps_the_optimal_value_and_takes_highs_direction_when_asked(cube, paper_faces):
    """Example 1's good grasp is a tie (its centroid has no torque): the verdict needs no HiGHS, the
    direction is HiGHS's."""
    from formclosure_ros.common.options import PlanOptions
    from formclosure_ros.solver.planner import GraspPlanner
    planner = GraspPlanner(cube, paper_faces, PlanOptions.preset("paper"))
    W = planner.model.primitive_wrenches(planner.snap(planner.initial_qp.solve().points))
    test = QualitativeTest()
    result = test(W)
    assert result._tie is not None                    # the compiled solver found a tie
    monkey = QualitativeTest()
    monkey._compiled = None                           # HiGHS alone, as before the compiled solver
    reference = monkey(W)
    assert result.status is reference.status
    assert result.lp_value == pytest.approx(reference.lp_value, rel=1e-12)
    np.testing.assert_array_equal(result.direction, reference.direction)
    assert result._tie is None                        # resolved once
