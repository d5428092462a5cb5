"""The anytime epsilon ascent over the surface (planning.ascent) and contacts robust to the normal
(planning.robust), checked by independent means (solver.verification)."""

import time

import numpy as np
import pytest
import trimesh

from formclosure_ros.common.budget import Budget
from formclosure_ros.common.options import PlanOptions
from formclosure_ros.geometry.mesh import object_from_mesh
from formclosure_ros.planning.ascent import ascend_over_surface
from formclosure_ros.planning.auto_faces import choose_and_plan
from formclosure_ros.planning.request import plan_grasp
from formclosure_ros.planning.robust import robust_only
from formclosure_ros.solver.quality import ferrari_canny_epsilon
from formclosure_ros.solver.verification import contact_problems, normal_problems
from formclosure_ros.solver.wrenches import ContactWrenchModel

OPTIONS = dict(friction_coefficient=0.5, finger_count=4)


@pytest.fixture(scope="module")
def torus():
    return object_from_mesh(trimesh.creation.torus(0.1, 0.03, major_sections=32, minor_sections=16))


def _epsilon(obj, faces, points, options):
    model = ContactWrenchModel([obj.face(int(i)) for i in faces], options.friction_coefficient,
                               options.cone_edges, obj.center_of_mass,
                               options.torque_scale_for(obj.characteristic_length))
    return ferrari_canny_epsilon(model.primitive_wrenches(points))


def test_ascents_climb_from_their_starts_to_verified_robust_optima(torus):
    options = PlanOptions(**OPTIONS, ascent_patience=10)
    first, found = choose_and_plan(torus, options=options)
    starts = [(r.face_indices, r.contact_points) for r, _ in found]
    optima, made = ascend_over_surface(torus, options, starts, 4, Budget(3.0), np.random.default_rng(0))
    assert made >= len(starts) and optima
    assert optima[0].epsilon > 1.1 * first.epsilon      # the search's best, well beaten
    scale = options.torque_scale_for(torus.characteristic_length)
    for o in optima[:5]:
        assert len(set(o.face_indices)) == 4
        rebuilt = _epsilon(torus, o.face_indices, o.contact_points, options)
        assert o.epsilon == pytest.approx(rebuilt, rel=1e-9)
        assert 0 < o.robust_epsilon <= o.epsilon * (1 + 1e-12)
        assert contact_problems(torus, o.face_indices, o.contact_points, scale, options) == []
        assert normal_problems(torus, o.face_indices, o.contact_points, options) == []
    assert [o.epsilon for o in optima] == sorted((o.epsilon for o in optima), reverse=True)


def test_a_plan_with_automatic_faces_ascends_within_its_time_and_ranks_the_optima(torus):
    options = PlanOptions(**OPTIONS, max_planning_time=1.0, max_grasps=3)
    searched = PlanOptions(**OPTIONS, max_planning_time=1.0, max_grasps=3, ascent_patience=0)
    t0 = time.perf_counter()
    result = plan_grasp(torus, options=options)
    elapsed = time.perf_counter() - t0
    before = plan_grasp(torus, options=searched)
    assert result.success and elapsed < 1.5
    assert "epsilon ascent over the surface" in result.message
    assert "epsilon ascent" not in before.message
    assert result.epsilon > before.epsilon
    assert len(result.grasps) == 3
    assert [g.epsilon for g in result.grasps] == sorted((g.epsilon for g in result.grasps), reverse=True)
    assert result.epsilon == result.grasps[0].epsilon
    for g in result.grasps:
        rebuilt = _epsilon(torus, g.face_indices, g.contact_points, options)
        assert g.epsilon == pytest.approx(rebuilt, rel=1e-9)
        assert normal_problems(torus, g.face_indices, g.contact_points, options) == []
    assert any(r.qp_status == "epsilon ascent" for r in result.history)


def test_the_same_request_gives_the_same_ascended_grasp(torus):
    options = PlanOptions(**OPTIONS, max_planning_time=5.0, ascent_patience=3)
    a, b = plan_grasp(torus, options=options), plan_grasp(torus, options=options)
    assert a.face_indices == b.face_indices
    np.testing.assert_array_equal(a.contact_points, b.contact_points)


def test_given_faces_are_not_left():
    obj = object_from_mesh(trimesh.creation.box(extents=(0.1, 0.08, 0.06)))
    normals = np.asarray(obj.faces.normals)
    faces = [int(np.argmax(normals @ d)) for d in ([1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0])]
    result = plan_grasp(obj, faces, PlanOptions(**OPTIONS))
    assert result.success and list(result.face_indices) == faces
    assert "ascent" not in result.message


def test_a_grasp_on_edges_is_moved_off_them_or_not_returned():
    obj = object_from_mesh(trimesh.creation.box(extents=(2.0, 2.0, 2.0)))
    normals = np.asarray(obj.faces.normals)
    faces = [int(np.argmax(normals @ d)) for d in ([1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0])]
    # each contact on an edge of its face with the top face, where the top's normal removes the friction
    # that holds the grasp up
    start = np.array([[1.0, 0.3, 1.0], [-1.0, -0.3, 1.0], [0.2, 1.0, 1.0], [-0.2, -1.0, 1.0]])
    on_edges = PlanOptions(**OPTIONS, max_iterations=0, edge_margin=0.0, max_restarts=0)
    planned = plan_grasp(obj, faces, on_edges, initial_points=start)
    assert planned.success
    np.testing.assert_allclose(planned.contact_points, start)
    assert normal_problems(obj, faces, start, PlanOptions(**OPTIONS, edge_margin=0.0)) != []
    options = PlanOptions(**OPTIONS, max_iterations=0, max_restarts=0)
    for result in (robust_only(planned, obj, options), plan_grasp(obj, faces, options, initial_points=start)):
        assert result.success and "1 grasp(s) moved off edges" in result.message
        assert np.abs(result.contact_points[:, 2]).max() < 1.0 - options.edge_margin
        assert normal_problems(obj, result.face_indices, result.contact_points, options) == []
