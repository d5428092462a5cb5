"""The solver end to end (no ROS): the paper's Example 1, invariance, options, bad input."""

from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from formclosure_ros.core.closure import QualitativeTest, positive_combination_margin
from formclosure_ros.core.exceptions import InvalidInputError
from formclosure_ros.core.mesh import load_object, object_from_mesh
from formclosure_ros.core.planner import GraspPlanner, PlanOptions, plan_grasp
from formclosure_ros.core.quality import ferrari_canny_epsilon
from formclosure_ros.core.result import PlanStatus
from formclosure_ros.core.wrenches import ContactWrenchModel

CUBE = Path(__file__).resolve().parents[1] / "meshes" / "example1_cube.obj"
PAPER_FACES = [0, 1, 2, 3]  # x = +2, y = +2, z = +2, y = -2
PAPER_POINTS = np.array([(2.0, 0, 0), (0, 2.0, 0), (0, 0, 2.0), (0, -2.0, 0)])
PAPER_RANDOM_START = [(2.0, 1.9, -1.8), (-1.9, 2.0, -1.8), (1.5, 1.8, 2.0), (1.9, -2.0, 1.9)]


@pytest.fixture(scope="module")
def cube():
    return load_object(CUBE)


def _independently_form_closure(obj, result, options):
    """Rebuild the wrenches from the returned points and check with the margin LP."""
    ts = 1.0 / obj.characteristic_length if options.torque_scale == "auto" else options.torque_scale
    faces = [obj.face(i) for i in result.face_indices]
    model = ContactWrenchModel(faces, options.friction_coefficient, options.cone_edges,
                               obj.center_of_mass, ts)
    W = model.primitive_wrenches(result.contact_points)
    return positive_combination_margin(W) > 0 and np.linalg.matrix_rank(W - W.mean(0)) == 6


def _on_faces(obj, result, tol):
    for i, p in zip(result.face_indices, result.contact_points):
        face = obj.face(i)
        assert abs(face.normal @ p - face.offset) <= tol
        assert face.distance(p) <= tol


def test_example1_good_initial_grasp_is_the_papers(cube):
    for method in ("paper", "adaptive"):
        options = PlanOptions(friction_coefficient=0.1, cone_edges=8, method=method)
        result = plan_grasp(cube, PAPER_FACES, options)
        assert result.status is PlanStatus.FORM_CLOSURE and result.success
        assert result.iterations == 0
        np.testing.assert_allclose(result.contact_points, PAPER_POINTS, atol=1e-3)
        assert result.distance_difference < 0
        assert result.epsilon > 0
        assert _independently_form_closure(cube, result, options)


def test_example1_from_the_papers_random_grasp_paper_method(cube):
    options = PlanOptions(step_size=0.5, method="paper")
    seen = []
    result = plan_grasp(cube, PAPER_FACES, options, initial_points=PAPER_RANDOM_START, callback=seen.append)
    assert result.success
    assert 1 <= result.iterations <= 12
    assert result.history[0].distance_difference > 0          # the start is not form closure
    assert [r.k for r in seen] == list(range(result.iterations + 1))
    assert seen[-1].form_closure and not any(r.form_closure for r in seen[:-1])
    np.testing.assert_array_equal(seen[-1].points, result.contact_points)  # the points tested
    assert _independently_form_closure(cube, result, options)
    _on_faces(cube, result, 1e-9)


def test_adaptive_search_needs_fewer_iterations_than_the_paper(cube):
    paper = plan_grasp(cube, PAPER_FACES, PlanOptions(method="paper"), PAPER_RANDOM_START)
    adaptive = plan_grasp(cube, PAPER_FACES, PlanOptions(method="adaptive"), PAPER_RANDOM_START)
    assert adaptive.success and adaptive.iterations < 7 < paper.iterations + 1
    # Its distance difference decreases at every accepted step.
    d = adaptive.distance_history
    assert all(b < a for a, b in zip(d, d[1:]))


def test_adaptive_search_needs_no_step_tuning(cube):
    for step in (0.01, 0.1, 1.0, 5.0, 50.0):
        result = plan_grasp(cube, PAPER_FACES, PlanOptions(step_size=step), PAPER_RANDOM_START)
        assert result.success, (step, result.message)
        assert result.iterations <= 8


def test_literal_constraint11_reading_is_available(cube):
    result = plan_grasp(cube, PAPER_FACES, PlanOptions(method="paper", constraint11="literal"),
                        PAPER_RANDOM_START)
    # Whatever happens, it ends with a stated reason and the points tested are on their faces.
    assert result.termination in ("form_closure", "qp_infeasible", "stagnation", "oscillation",
                                  "iteration_limit")
    assert result.history[-1].step_size < 0.5 or result.termination != "qp_infeasible"
    _on_faces(cube, result, 1e-9)


def _rigid(mesh, seed):
    rng = np.random.default_rng(seed)
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=seed).as_matrix()
    T[:3, 3] = rng.normal(size=3) * 10
    moved = mesh.copy()
    moved.apply_transform(T)
    return moved, T


@pytest.mark.parametrize("torque_scale", [1.0, "auto"])
def test_rigid_motion_moves_the_grasp_with_the_object(cube, torque_scale):
    moved_mesh, T = _rigid(cube.mesh, 5)
    moved = object_from_mesh(moved_mesh)
    # Faces keep their indices under a rigid motion.
    for f, g in zip(cube.faces, moved.faces):
        np.testing.assert_allclose(T[:3, :3] @ f.normal, g.normal, atol=1e-9)
    start = np.array(PAPER_RANDOM_START)
    moved_start = start @ T[:3, :3].T + T[:3, 3]
    options = PlanOptions(torque_scale=torque_scale)
    a = plan_grasp(cube, PAPER_FACES, options, start)
    b = plan_grasp(moved, PAPER_FACES, options, moved_start)
    assert a.success and b.success and a.iterations == b.iterations
    np.testing.assert_allclose(a.contact_points @ T[:3, :3].T + T[:3, 3], b.contact_points, atol=1e-5)
    # The fingertip frames move with the object too.
    for pa, pb in zip(a.fingertip_poses, b.fingertip_poses):
        Ra = Rotation.from_quat(pa.orientation).as_matrix()
        Rb = Rotation.from_quat(pb.orientation).as_matrix()
        np.testing.assert_allclose(T[:3, :3] @ Ra, Rb, atol=1e-9)


def test_auto_torque_scale_makes_the_grasp_scale_with_the_mesh(cube):
    scaled_mesh = cube.mesh.copy()
    scaled_mesh.apply_scale(1000.0)  # metres -> millimetres
    scaled = object_from_mesh(scaled_mesh)
    options = PlanOptions(torque_scale="auto")
    a = plan_grasp(cube, PAPER_FACES, options, PAPER_RANDOM_START)
    b = plan_grasp(scaled, PAPER_FACES, options, np.array(PAPER_RANDOM_START) * 1000.0)
    assert a.success and b.success and a.iterations == b.iterations
    np.testing.assert_allclose(a.contact_points * 1000.0, b.contact_points, rtol=1e-6, atol=1e-3)
    np.testing.assert_allclose(a.distance_history, b.distance_history, rtol=1e-6, atol=1e-9)
    assert b.torque_scale == pytest.approx(a.torque_scale / 1000.0)


def test_fingertip_pose_z_axis_is_the_inward_normal(cube):
    result = plan_grasp(cube, PAPER_FACES)
    for i, pose in zip(result.face_indices, result.fingertip_poses):
        R = Rotation.from_quat(pose.orientation).as_matrix()
        np.testing.assert_allclose(R[:, 2], -cube.face(i).normal, atol=1e-12)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)


def test_result_points_lie_on_the_mesh_surface():
    box = trimesh.creation.box(extents=(0.3, 0.2, 0.1))
    box.apply_transform(trimesh.transformations.random_rotation_matrix(np.random.default_rng(1).random(3)))
    obj = object_from_mesh(box)
    faces = [f.index for f in obj.faces][:6]
    result = plan_grasp(obj, faces[:4] + faces[5:], PlanOptions(torque_scale="auto", max_restarts=4))
    closest, distance, _ = trimesh.proximity.closest_point(box, result.contact_points)
    assert np.max(distance) <= 1e-6 * obj.characteristic_length


def test_search_always_terminates_with_a_reason(cube):
    # Three faces meeting at a corner cannot give form closure at low friction; without
    # the certificate the search must still stop, and say why.
    options = PlanOptions(friction_coefficient=0.5, certificates=False, max_iterations=500, method="paper")
    result = plan_grasp(cube, [0, 1, 2], options)
    assert result.status is PlanStatus.NOT_FOUND
    # Like the paper's Fig. 8: the distance difference goes down, then up and down, never below 0.
    assert result.termination == "oscillation" and result.iterations < 500
    d = np.diff(result.distance_history[-options.stall_window:])
    assert np.sum(d[1:] * d[:-1] < 0) >= options.stall_window // 3
    assert min(result.distance_history) > 0
    adaptive = plan_grasp(cube, [0, 1, 2], PlanOptions(certificates=False))
    assert adaptive.status is PlanStatus.NOT_FOUND and adaptive.termination in ("stagnation", "oscillation")


def test_time_limit_is_honoured(cube):
    options = PlanOptions(certificates=False, max_time=0.02, max_iterations=10**6, max_restarts=10**4,
                          stall_window=10**6, method="paper", step_size=1e-4)
    result = plan_grasp(cube, [0, 1, 2], options)
    assert result.termination == "time_limit"
    assert result.timings["solve"] < 1.0


def test_restarts_are_deterministic_and_counted(cube):
    options = PlanOptions(max_restarts=3, seed=42, certificates=False, max_iterations=20)
    a = plan_grasp(cube, [0, 1, 2], options)
    b = plan_grasp(cube, [0, 1, 2], options)
    assert a.starts_used == b.starts_used == 4
    np.testing.assert_array_equal(a.contact_points, b.contact_points)
    assert a.distance_history == b.distance_history
    assert sorted({r.start for r in a.history}) == [0, 1, 2, 3]


def test_a_restart_rescues_a_bad_start(cube):
    # Start the paper's fixed-step search where it fails (tiny step, few iterations) and
    # let restarts from other "good" initial grasps finish the job.
    options = PlanOptions(method="paper", step_size=0.01, max_iterations=5, max_restarts=0)
    alone = plan_grasp(cube, PAPER_FACES, options, PAPER_RANDOM_START)
    assert not alone.success
    rescued = plan_grasp(cube, PAPER_FACES, PlanOptions(method="paper", step_size=0.01, max_iterations=5,
                                                        max_restarts=2), PAPER_RANDOM_START)
    assert rescued.success and rescued.starts_used >= 2


def test_planner_is_reusable_and_gives_the_same_answer(cube):
    planner = GraspPlanner(cube, PAPER_FACES, PlanOptions())
    first = planner.plan(PAPER_RANDOM_START)
    second = planner.plan(PAPER_RANDOM_START)
    np.testing.assert_array_equal(first.contact_points, second.contact_points)
    assert planner.plan().success


def test_closure_is_checked_on_the_returned_points(cube):
    result = plan_grasp(cube, PAPER_FACES, PlanOptions(), PAPER_RANDOM_START)
    model = ContactWrenchModel([cube.face(i) for i in PAPER_FACES], 0.1, 8, cube.center_of_mass, 1.0)
    again = QualitativeTest()(model.primitive_wrenches(result.contact_points))
    assert again.form_closure
    assert again.distance_difference == pytest.approx(result.distance_difference, abs=1e-12)


@pytest.mark.parametrize("options, match", [
    (PlanOptions(friction_coefficient=0.0), "friction"),
    (PlanOptions(friction_coefficient=-1.0), "friction"),
    (PlanOptions(friction_coefficient=float("nan")), "friction"),
    (PlanOptions(friction_coefficient=float("inf")), "friction"),
    (PlanOptions(cone_edges=2), "cone_edges"),
    (PlanOptions(step_size=0.0), "step"),
    (PlanOptions(step_size=-0.5), "step"),
    (PlanOptions(torque_scale=0.0), "torque scale"),
    (PlanOptions(torque_scale="metres"), "torque scale"),
    (PlanOptions(method="newton"), "method"),
    (PlanOptions(constraint11="maybe"), "constraint11"),
    (PlanOptions(max_time=0.0), "max_time"),
    (PlanOptions(seed=-1), "seed"),
    (PlanOptions(seed=1.5), "seed"),
    (PlanOptions(max_restarts=-1), "max_restarts"),
    (PlanOptions(refine_evaluations=-5), "refine_evaluations"),
])
def test_bad_options_raise_the_documented_error(cube, options, match):
    with pytest.raises(InvalidInputError, match=match):
        GraspPlanner(cube, PAPER_FACES, options)


def test_bad_faces_and_points_raise_the_documented_error(cube):
    with pytest.raises(InvalidInputError, match="fewer than 3"):
        GraspPlanner(cube, [0, 1])
    with pytest.raises(InvalidInputError):
        GraspPlanner(cube, [0, 1, 6])
    with pytest.raises(InvalidInputError):
        GraspPlanner(cube, [0, 1, -1])
    planner = GraspPlanner(cube, PAPER_FACES)
    with pytest.raises(InvalidInputError, match="one x,y,z point per face"):
        planner.plan(PAPER_RANDOM_START[:3])
    with pytest.raises(InvalidInputError, match="off face"):
        planner.plan([(2.0, 0, 0), (0, 2.0, 0), (0, 0, 2.0), (0, -1.0, 0)])
    with pytest.raises(InvalidInputError, match="off face"):
        planner.plan([(2.0, 0, 0), (0, 2.0, 0), (0, 0, 2.0), (0, -2.0, 2.5)])  # on the plane, off the face
    with pytest.raises(InvalidInputError, match="finite"):
        planner.plan([(2.0, 0, 0), (0, 2.0, 0), (0, 0, 2.0), (0, -2.0, np.nan)])
    assert planner.plan().success  # nothing was broken by the bad calls


def test_epsilon_refinement_raises_quality_and_keeps_form_closure(cube):
    plain = plan_grasp(cube, PAPER_FACES, PlanOptions(), PAPER_RANDOM_START)
    options = PlanOptions(refine_evaluations=60, seed=3)
    refined = plan_grasp(cube, PAPER_FACES, options, PAPER_RANDOM_START)
    assert refined.success and refined.epsilon > 2 * plain.epsilon
    assert _independently_form_closure(cube, refined, options)
    _on_faces(cube, refined, 1e-9)
    # The epsilon reported is that of the returned points, which were tested last.
    model = ContactWrenchModel([cube.face(i) for i in PAPER_FACES], 0.1, 8, cube.center_of_mass, 1.0)
    W = model.primitive_wrenches(refined.contact_points)
    assert refined.epsilon == pytest.approx(ferrari_canny_epsilon(W))
    last = refined.history[-1]
    assert last.qp_status == "epsilon refinement" and last.form_closure
    np.testing.assert_array_equal(last.points, refined.contact_points)
    assert refined.iterations == plain.iterations  # refinement is not search iterations
    again = plan_grasp(cube, PAPER_FACES, options, PAPER_RANDOM_START)
    np.testing.assert_array_equal(again.contact_points, refined.contact_points)  # seeded
