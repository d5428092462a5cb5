"""The solver end to end (no ROS): the paper's Example 1, invariance, options, bad input."""

import dataclasses
import time

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from formclosure_ros.common.budget import Budget
from formclosure_ros.common.exceptions import InvalidInputError
from formclosure_ros.common.options import PlanOptions
from formclosure_ros.common.outcomes import PlanStatus, Termination
from formclosure_ros.geometry.mesh import object_from_mesh
from formclosure_ros.planning.request import plan_grasp
from formclosure_ros.solver.closure import QualitativeTest, positive_combination_margin
from formclosure_ros.solver.planner import GraspPlanner
from formclosure_ros.solver.quality import ferrari_canny_epsilon
from formclosure_ros.solver.wrenches import ContactWrenchModel


@pytest.fixture
def example1(paper_options):
    """The paper's Example 1 settings with the adaptive search (what the figures below were measured with)."""
    return paper_options(search_method="adaptive")


def _independently_form_closure(obj, result, options):
    """Rebuild the wrenches from the returned points and check with the margin LP."""
    ts = options.torque_scale_for(obj.characteristic_length)
    assert result.torque_scale == ts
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


def test_example1_good_initial_grasp_is_the_papers(cube, paper_faces, paper_points, paper_options):
    # The paper's settings with either search, and the library's defaults (auto torque scale, restarts).
    for options in (paper_options(), paper_options(search_method="adaptive"), PlanOptions()):
        result = plan_grasp(cube, paper_faces, options)
        assert result.status is PlanStatus.FORM_CLOSURE and result.success
        assert result.iterations == 0
        np.testing.assert_allclose(result.contact_points, paper_points, atol=1e-3)
        assert result.distance_difference < 0
        assert result.epsilon > 0
        assert _independently_form_closure(cube, result, options)


def test_example1_from_the_papers_random_grasp_paper_method(cube, paper_faces, paper_random_start,
                                                            paper_options):
    options = paper_options()
    seen = []
    result = plan_grasp(cube, paper_faces, options, initial_points=paper_random_start, callback=seen.append)
    assert result.success
    assert result.iterations == 9  # the paper reports 7; see the README
    assert result.history[0].distance_difference > 0          # the start is not form closure
    assert [r.k for r in seen] == list(range(result.iterations + 1))
    assert seen[-1].form_closure and not any(r.form_closure for r in seen[:-1])
    np.testing.assert_array_equal(seen[-1].points, result.contact_points)  # the points tested
    assert _independently_form_closure(cube, result, options)
    _on_faces(cube, result, 1e-9)


def test_adaptive_search_needs_fewer_iterations_than_the_paper(cube, paper_faces, paper_random_start,
                                                               paper_options, example1):
    paper = plan_grasp(cube, paper_faces, paper_options(), initial_points=paper_random_start)
    adaptive = plan_grasp(cube, paper_faces, example1, initial_points=paper_random_start)
    assert adaptive.success and adaptive.iterations < 7 < paper.iterations + 1
    # Its distance difference decreases at every accepted step.
    d = adaptive.distance_history
    assert all(b < a for a, b in zip(d, d[1:]))


def test_adaptive_search_needs_no_step_tuning(cube, paper_faces, paper_random_start, example1):
    for step in (0.01, 0.1, 1.0, 5.0, 50.0):
        options = dataclasses.replace(example1, step_size=step)
        result = plan_grasp(cube, paper_faces, options, initial_points=paper_random_start)
        assert result.success, (step, result.message)
        assert result.iterations <= 8


def test_literal_constraint11_reading_is_available(cube, paper_faces, paper_random_start, paper_options):
    result = plan_grasp(cube, paper_faces, paper_options(constraint11="literal"),
                        initial_points=paper_random_start)
    # Whatever happens, it ends with a stated reason and the points tested are on their faces.
    assert result.termination in (Termination.FORM_CLOSURE, Termination.QP_INFEASIBLE, Termination.STAGNATION,
                                  Termination.OSCILLATION, Termination.ITERATION_LIMIT)
    assert result.history[-1].step_size < 0.5 or result.termination is not Termination.QP_INFEASIBLE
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
def test_rigid_motion_moves_the_grasp_with_the_object(cube, paper_faces, paper_random_start, example1,
                                                      torque_scale):
    moved_mesh, T = _rigid(cube.mesh, 5)
    moved = object_from_mesh(moved_mesh)
    # Faces keep their indices under a rigid motion.
    for f, g in zip(cube.faces, moved.faces):
        np.testing.assert_allclose(T[:3, :3] @ f.normal, g.normal, atol=1e-9)
    start = np.array(paper_random_start)
    moved_start = start @ T[:3, :3].T + T[:3, 3]
    options = dataclasses.replace(example1, torque_scale=torque_scale)
    a = plan_grasp(cube, paper_faces, options, initial_points=start)
    b = plan_grasp(moved, paper_faces, options, initial_points=moved_start)
    assert a.success and b.success and a.iterations == b.iterations
    np.testing.assert_allclose(a.contact_points @ T[:3, :3].T + T[:3, 3], b.contact_points, atol=1e-5)
    # The fingertip frames move with the object too.
    for pa, pb in zip(a.fingertip_poses, b.fingertip_poses):
        Ra = Rotation.from_quat(pa.orientation).as_matrix()
        Rb = Rotation.from_quat(pb.orientation).as_matrix()
        np.testing.assert_allclose(T[:3, :3] @ Ra, Rb, atol=1e-9)


def test_the_default_torque_scale_makes_the_grasp_scale_with_the_mesh(cube, paper_faces, paper_random_start):
    scaled_mesh = cube.mesh.copy()
    scaled_mesh.apply_scale(1000.0)  # metres -> millimetres
    scaled = object_from_mesh(scaled_mesh)
    options = PlanOptions()  # torque_scale 0: auto
    a = plan_grasp(cube, paper_faces, options, initial_points=paper_random_start)
    b = plan_grasp(scaled, paper_faces, options, initial_points=np.array(paper_random_start) * 1000.0)
    assert a.success and b.success and a.iterations == b.iterations
    np.testing.assert_allclose(a.contact_points * 1000.0, b.contact_points, rtol=1e-6, atol=1e-3)
    np.testing.assert_allclose(a.distance_history, b.distance_history, rtol=1e-6, atol=1e-9)
    assert b.torque_scale == pytest.approx(a.torque_scale / 1000.0)


def test_planner_poses_are_fingertip_pose_exactly():
    """The planner keeps each face's quaternion; the poses are fingertip_pose's, bit for bit."""
    from formclosure_ros.solver.planner import fingertip_pose
    obj = object_from_mesh(trimesh.creation.icosphere(subdivisions=2))
    planner = GraspPlanner(obj, [3, 40, 77, 150, 301], PlanOptions(fingertip_radius=0.013))
    points = planner.snap(np.array([f.centroid for f in planner.faces]) + 0.01)
    for pose, face, point in zip(planner.poses(points), planner.faces, points, strict=True):
        expected = fingertip_pose(face, point, 0.013)
        np.testing.assert_array_equal(pose.position, expected.position)
        np.testing.assert_array_equal(pose.orientation, expected.orientation)


def test_fingertip_pose_z_axis_is_the_inward_normal(cube, paper_faces):
    result = plan_grasp(cube, paper_faces)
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


def test_search_always_terminates_with_a_reason(cube, paper_options, example1):
    # Three faces meeting at a corner cannot give form closure at low friction; without
    # the certificate the search must still stop, and say why.
    options = paper_options(friction_coefficient=0.5, certificates=False, max_iterations=500)
    result = plan_grasp(cube, [0, 1, 2], options)
    assert result.status is PlanStatus.NOT_FOUND
    # Like the paper's Fig. 8: the distance difference goes down, then up and down, never below 0.
    assert result.termination is Termination.OSCILLATION and result.iterations < 500
    d = np.diff(result.distance_history[-options.stall_window:])
    assert np.sum(d[1:] * d[:-1] < 0) >= options.stall_window // 3
    assert min(result.distance_history) > 0
    adaptive = plan_grasp(cube, [0, 1, 2], dataclasses.replace(example1, certificates=False))
    assert adaptive.status is PlanStatus.NOT_FOUND
    assert adaptive.termination in (Termination.STAGNATION, Termination.OSCILLATION)


def test_time_limit_is_honoured(cube):
    options = PlanOptions(certificates=False, max_planning_time=0.02, max_iterations=10**6,
                          max_restarts=10**4, stall_window=10**4, search_method="paper", step_size=1e-4)
    result = plan_grasp(cube, [0, 1, 2], options)
    assert result.termination is Termination.TIME_LIMIT
    assert result.timings["solve"] < 1.0


def test_restarts_are_deterministic_and_counted(cube):
    options = PlanOptions(max_restarts=3, seed=42, certificates=False, max_iterations=20)
    a = plan_grasp(cube, [0, 1, 2], options)
    b = plan_grasp(cube, [0, 1, 2], options)
    assert a.starts_used == b.starts_used == 4
    np.testing.assert_array_equal(a.contact_points, b.contact_points)
    assert a.distance_history == b.distance_history
    assert sorted({r.start for r in a.history}) == [0, 1, 2, 3]


def test_a_reused_planner_answers_as_a_fresh_one(cube, paper_faces, paper_random_start):
    """A planner planned on again, by hand or from the cache, answers as a new one does whatever ran on it
    before: the kept eq.-(14) solution and its replay before a restart's eq.-(14) solve change nothing."""
    from formclosure_ros.solver.planner import cached_planner
    # With restarts: every plan of a reused planner replays a fresh one's history exactly.
    options = PlanOptions(max_restarts=3, seed=42, certificates=False, max_iterations=20)
    fresh = [GraspPlanner(cube, [0, 1, 2], options).plan() for _ in range(2)]
    reused = GraspPlanner(cube, [0, 1, 2], options)
    for result in fresh + [reused.plan() for _ in range(3)]:
        assert result.starts_used == 4
        assert [r.qp_status for r in result.history] == [r.qp_status for r in fresh[0].history]
        for mine, theirs in zip(result.history, fresh[0].history, strict=True):
            np.testing.assert_array_equal(mine.points, theirs.points)
    # The library's defaults from a given start: the same answer twice, then a plan from its own start.
    planner = GraspPlanner(cube, paper_faces, PlanOptions())
    first = planner.plan(paper_random_start)
    second = planner.plan(paper_random_start)
    np.testing.assert_array_equal(first.contact_points, second.contact_points)
    assert planner.plan().success
    # From the cache: one planner per object, faces and options; its set-up is reported once.
    options = PlanOptions(search_method="paper", torque_scale=1.0)
    fresh = GraspPlanner(cube, paper_faces, options).plan(paper_random_start)
    first = cached_planner(cube, paper_faces, options)
    assert cached_planner(cube, paper_faces, options) is first
    assert cached_planner(cube, paper_faces, dataclasses.replace(options, seed=1)) is not first
    for _ in range(3):  # whatever ran on it before
        first.plan()
        again = first.plan(paper_random_start)
        assert again.distance_history == fresh.distance_history and again.epsilon == fresh.epsilon
        np.testing.assert_array_equal(again.contact_points, fresh.contact_points)
        assert again.timings["setup"] == 0.0  # the set-up was reported once
    with pytest.raises(InvalidInputError, match="integer"):
        cached_planner(cube, [0, 1, 2, True], options)


def test_a_restart_rescues_a_bad_start(cube, paper_faces, paper_random_start, paper_options):
    # Start the paper's fixed-step search where it fails (tiny step, few iterations) and
    # let restarts from other "good" initial grasps finish the job.
    options = paper_options(step_size=0.01, max_iterations=5)
    alone = plan_grasp(cube, paper_faces, options, initial_points=paper_random_start)
    assert not alone.success
    rescued = plan_grasp(cube, paper_faces, dataclasses.replace(options, max_restarts=2),
                         initial_points=paper_random_start)
    assert rescued.success and rescued.starts_used >= 2


def test_closure_is_checked_on_the_returned_points(cube, paper_faces, paper_random_start, example1):
    result = plan_grasp(cube, paper_faces, example1, initial_points=paper_random_start)
    model = ContactWrenchModel([cube.face(i) for i in paper_faces], 0.1, 8, cube.center_of_mass, 1.0)
    again = QualitativeTest()(model.primitive_wrenches(result.contact_points))
    assert again.form_closure
    assert again.distance_difference == pytest.approx(result.distance_difference, abs=1e-12)


def test_bad_faces_and_points_raise_the_documented_error(cube, paper_faces, paper_random_start):
    with pytest.raises(InvalidInputError, match="fewer than 3"):
        GraspPlanner(cube, [0, 1])
    with pytest.raises(InvalidInputError):
        GraspPlanner(cube, [0, 1, 6])
    with pytest.raises(InvalidInputError):
        GraspPlanner(cube, [0, 1, -1])
    planner = GraspPlanner(cube, paper_faces)
    with pytest.raises(InvalidInputError, match="one x,y,z point per face"):
        planner.plan(paper_random_start[:3])
    with pytest.raises(InvalidInputError, match="off face"):
        planner.plan([(2.0, 0, 0), (0, 2.0, 0), (0, 0, 2.0), (0, -1.0, 0)])
    with pytest.raises(InvalidInputError, match="off face"):
        planner.plan([(2.0, 0, 0), (0, 2.0, 0), (0, 0, 2.0), (0, -2.0, 2.5)])  # on the plane, off the face
    with pytest.raises(InvalidInputError, match="finite"):
        planner.plan([(2.0, 0, 0), (0, 2.0, 0), (0, 0, 2.0), (0, -2.0, np.nan)])
    assert planner.plan().success  # nothing was broken by the bad calls


def test_epsilon_refinement_raises_quality_and_keeps_form_closure(cube, paper_faces, paper_random_start,
                                                                  example1):
    plain = plan_grasp(cube, paper_faces, example1, initial_points=paper_random_start)
    options = dataclasses.replace(example1, refine_evaluations=60, seed=3)
    refined = plan_grasp(cube, paper_faces, options, initial_points=paper_random_start)
    assert refined.success and refined.epsilon > 2 * plain.epsilon
    assert _independently_form_closure(cube, refined, options)
    _on_faces(cube, refined, 1e-9)
    # The epsilon reported is that of the returned points, which were tested last.
    model = ContactWrenchModel([cube.face(i) for i in paper_faces], 0.1, 8, cube.center_of_mass, 1.0)
    W = model.primitive_wrenches(refined.contact_points)
    assert refined.epsilon == pytest.approx(ferrari_canny_epsilon(W))
    last = refined.history[-1]
    assert last.qp_status == "epsilon refinement" and last.form_closure
    np.testing.assert_array_equal(last.points, refined.contact_points)
    assert refined.iterations == plain.iterations  # refinement is not search iterations
    again = plan_grasp(cube, paper_faces, options, initial_points=paper_random_start)
    np.testing.assert_array_equal(again.contact_points, refined.contact_points)  # seeded
    # Refinement built a new result: the plain one, planned the same way, is what it was.
    assert plain.history[-1].qp_status != "epsilon refinement"
    assert len(refined.history) == len(plain.history) + 1


def test_two_fingers_on_one_face_are_kept_apart(cube):
    def closest(result):
        gaps = np.linalg.norm(result.contact_points[:, None] - result.contact_points[None], axis=2)
        return gaps[np.triu_indices(len(gaps), 1)].min()

    faces = [0, 0, 1, 3, 4]  # two fingers on face 0: eq. (14) puts both at its centre
    together = plan_grasp(cube, faces, PlanOptions(min_contact_distance=0.0))
    assert together.success and closest(together) < 1e-9
    apart = plan_grasp(cube, faces, PlanOptions())  # the default: 0.02 of the characteristic length
    assert apart.success and closest(apart) >= 0.02 * cube.characteristic_length
    assert apart.history[0].form_closure and apart.starts_used >= 2  # the first start was refused
    refused = plan_grasp(cube, faces, PlanOptions(max_restarts=0))
    assert refused.status is PlanStatus.NOT_FOUND and refused.termination is Termination.CONTACTS_TOO_CLOSE
    assert 'min_contact_distance' in refused.message and refused.epsilon == 0.0


def test_a_wrench_set_above_the_limit_is_refused_before_any_work(cube, paper_faces):
    with pytest.raises(InvalidInputError, match='4 fingers x 40 cone edges = 160 primitive wrenches'):
        plan_grasp(cube, paper_faces, PlanOptions(cone_edges=40))
    with pytest.raises(InvalidInputError, match='max_wrenches'):
        plan_grasp(cube, None, PlanOptions(cone_edges=40))          # automatic faces too
    raised = plan_grasp(cube, paper_faces, PlanOptions(cone_edges=40, max_wrenches=160))
    assert raised.success and raised.epsilon > 0


def test_refinement_keeps_the_contacts_apart():
    box = object_from_mesh(trimesh.creation.box(extents=(1.0, 0.6, 0.3)))
    options = PlanOptions(friction_coefficient=0.6, min_contact_distance=0.6, refine_evaluations=300, seed=8)
    result = plan_grasp(box, [3, 4, 1, 5], options)
    assert result.success and 'epsilon raised' in result.message
    gaps = np.linalg.norm(result.contact_points[:, None] - result.contact_points[None], axis=2)
    assert gaps[np.triu_indices(4, 1)].min() >= 0.6 * box.characteristic_length


def test_a_cancelled_plan_stops_within_an_iteration(cube, paper_faces, paper_random_start, paper_options):
    import threading
    cancel = threading.Event()
    options = paper_options(step_size=1e-4, max_iterations=10 ** 6, max_planning_time=60.0,
                            stall_window=10 ** 4, certificates=False)
    timer = threading.Timer(0.3, cancel.set)
    timer.start()
    t0 = time.perf_counter()
    result = plan_grasp(cube, paper_faces, options, initial_points=paper_random_start,
                        budget=Budget(options.max_planning_time, cancel))
    elapsed = time.perf_counter() - t0
    timer.cancel()
    assert result.status is PlanStatus.NOT_FOUND and result.termination is Termination.CANCELLED
    assert len(result.contact_points) == 4   # the best grasp found so far comes back
    assert elapsed < 10.0                    # far below the 60 s limit (a generous bound)


def test_a_budget_spent_before_the_plan_says_so(cube, paper_faces):
    """The time limit counts from the request's start: a plan that begins past it tests nothing."""
    late = time.perf_counter() - 1.0
    result = plan_grasp(cube, paper_faces, PlanOptions(max_planning_time=0.5), budget=Budget(0.5, start=late))
    assert result.status is PlanStatus.NOT_FOUND and result.termination is Termination.TIME_LIMIT
    plan, _, about_the_object = result.detail.partition('the object: ')
    assert plan == 'time limit before any grasp was tested; ' and not result.history
    assert result.message == 'no form-closure grasp found (time limit): ' + result.detail
    assert about_the_object == '; '.join(result.object_notes)


def test_the_closed_form_quaternion_is_scipys():
    from scipy.spatial.transform import Rotation

    from formclosure_ros.solver.planner import matrix_quaternion
    matrices = np.concatenate([Rotation.random(2000, random_state=7).as_matrix(),
                               Rotation.create_group('O').as_matrix()])  # the cube's frames: every branch
    for m in matrices:
        np.testing.assert_allclose(matrix_quaternion(m), Rotation.from_matrix(m).as_quat(), atol=1e-15)


def test_the_planner_cache_does_not_keep_an_object_alive(cube_path):
    import gc
    import weakref

    from formclosure_ros.geometry.mesh import load_object
    from formclosure_ros.planning.request import plan_grasp
    obj = load_object(cube_path)
    assert plan_grasp(obj, [0, 1, 2, 3]).success and plan_grasp(obj).success  # cached planners made
    alive = weakref.ref(obj)
    del obj
    gc.collect()
    assert alive() is None
