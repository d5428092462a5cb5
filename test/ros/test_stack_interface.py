"""What a manipulation stack uses: the ComputeGrasp action (feedback, cancel, concurrency), ranked grasps,
RViz markers, inline meshes, the object pose and the fingertip radius.  Real rclpy, one private Context
per test (``planner_graph``), no mocks; every wait is bounded.
"""

import dataclasses
import math

import numpy as np
import pytest
import trimesh
from action_msgs.msg import GoalStatus
from formclosure_interfaces.action import ComputeGrasp
from formclosure_interfaces.srv import PlanGrasp
from geometry_msgs.msg import Point
from rclpy.executors import MultiThreadedExecutor
from rclpy.parameter import Parameter
from scipy.spatial.transform import Rotation
from shape_msgs.msg import Mesh, MeshTriangle
from visualization_msgs.msg import Marker

from formclosure_ros.common.options import PlanOptions
from formclosure_ros.common.result import PlanResult
from formclosure_ros.planning.ranked import distinct
from formclosure_ros.ros.publishers import DIAGNOSTICS_QOS
from formclosure_ros.solver.verification import grasp_problems

from node_testing import FORM_CLOSURE, INVALID_REQUEST, PAPER_FACES, PAPER_PARAMETERS, TIMEOUT, positions, xyz

#: A plan that runs to its time limit: the paper's random start with a tiny fixed step.
LONG_PLAN = dict(face_indices=PAPER_FACES, step_size=1e-4, max_iterations=1_000_000)


def _quaternions(pose_array):
    return np.array([(p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w)
                     for p in pose_array.poses])


def _same_rotation(q1, q2):
    return np.allclose(np.abs(np.sum(np.asarray(q1) * np.asarray(q2), axis=1)), 1.0, atol=1e-9)


# -- the action ------------------------------------------------------------------------------------------

def _feedback_topic(graph):
    """Every feedback message of the node's goals, read from the action's feedback topic with a deep
    queue (rclpy's ActionClient drops the feedback it takes after the goal's result, which a 10 ms plan
    delivers at once)."""
    messages = []
    graph.client_node.create_subscription(ComputeGrasp.Impl.FeedbackMessage,
                                          '/grasp_planner/compute_grasp/_action/feedback',
                                          lambda msg: messages.append(msg.feedback), DIAGNOSTICS_QOS)
    return messages


def test_a_goal_gets_feedback_each_iteration_and_the_result_of_the_service(planner_graph, paper_random_start):
    graph = planner_graph(overrides=PAPER_PARAMETERS)
    feedback = _feedback_topic(graph)
    handle = graph.send_goal(face_indices=PAPER_FACES, points=paper_random_start)
    assert handle.accepted
    status, result = graph.goal_result(handle)
    assert status == GoalStatus.STATUS_SUCCEEDED and result.status == FORM_CLOSURE, result.message
    assert graph.spin_until(lambda: len(feedback) == len(result.distance_history))
    # one message per iteration, carrying that iteration's figures and poses
    assert [f.iteration for f in feedback] == list(range(len(feedback)))
    np.testing.assert_allclose([f.distance_difference for f in feedback], result.distance_history)
    assert all(f.face_indices.tolist() == PAPER_FACES for f in feedback)
    assert all(f.fingertip_poses.header.frame_id == 'grasped_object' for f in feedback)
    assert feedback[-1].closure_status == 'form_closure'
    assert all(f.closure_status in ('outside', 'near_boundary', 'degenerate') for f in feedback[:-1])
    np.testing.assert_allclose(positions(feedback[-1].fingertip_poses), positions(result.fingertip_poses))
    assert all(math.isclose(f.po - f.pq, f.distance_difference, abs_tol=1e-9) for f in feedback)
    # the result is what the service answers to the same request
    answer = graph.plan(face_indices=PAPER_FACES, points=paper_random_start)
    assert answer.status == result.status and answer.iterations == result.iterations
    assert answer.epsilon == result.epsilon
    np.testing.assert_allclose(positions(answer.fingertip_poses), positions(result.fingertip_poses))


def test_best_epsilon_in_the_feedback_grows_with_the_grasps_found(planner_graph):
    graph = planner_graph()
    feedback = _feedback_topic(graph)
    handle = graph.send_goal(face_indices=PAPER_FACES, max_grasps=3)
    status, result = graph.goal_result(handle)
    assert status == GoalStatus.STATUS_SUCCEEDED and len(result.grasps) == 3
    graph.spin_until(lambda: False, timeout=0.3)
    best = [f.best_epsilon for f in feedback]
    assert best == sorted(best) and best[0] == 0.0  # nothing found before the first search ends
    epsilons = [g.epsilon for g in result.grasps]
    assert 0.0 < best[-1] <= max(epsilons) and any(math.isclose(best[-1], e) for e in epsilons)


def test_cancel_stops_a_long_goal_with_its_best_grasp(planner_graph, paper_random_start):
    graph = planner_graph(_threads(4), overrides=[
        *PAPER_PARAMETERS, Parameter('max_planning_time', value=60.0)], subscribe=False)
    feedback = []
    handle = graph.send_goal(feedback=lambda msg: feedback.append(msg.feedback), points=paper_random_start,
                             **LONG_PLAN)
    assert handle.accepted
    assert graph.spin_until(lambda: len(feedback) >= 5, timeout=TIMEOUT)
    # a second goal while one runs: rejected (max_concurrent_goals = 1)
    assert not graph.send_goal(face_indices=PAPER_FACES).accepted
    cancel = handle.cancel_goal_async()
    graph.executor.spin_until_future_complete(cancel, timeout_sec=TIMEOUT)
    assert cancel.done() and len(cancel.result().goals_canceling) == 1
    status, result = graph.goal_result(handle, timeout=5.0)  # within an iteration, not after 60 s
    assert status == GoalStatus.STATUS_CANCELED
    assert result.termination_reason == 'cancelled' and result.status == PlanGrasp.Response.NOT_FOUND
    assert len(result.fingertip_poses.poses) == 4 and len(result.contact_points) == 4  # the best so far
    assert 'cancelled' in result.message
    assert graph.node.plans_in_flight() == 0
    # the node serves the next goal and request
    status, result = graph.goal_result(graph.send_goal(face_indices=PAPER_FACES))
    assert status == GoalStatus.STATUS_SUCCEEDED and result.success
    assert graph.plan(face_indices=PAPER_FACES).success


def _threads(count):
    """An executor type with ``count`` threads (the node's main() sizes its own for its goals)."""
    return lambda context: MultiThreadedExecutor(num_threads=count, context=context)


def test_two_goals_at_once_when_the_parameter_allows(planner_graph, paper_random_start):
    overrides = [*PAPER_PARAMETERS, Parameter('max_planning_time', value=60.0),
                 Parameter('max_concurrent_goals', value=2)]
    graph = planner_graph(_threads(6), overrides=overrides, subscribe=False)
    first = graph.send_goal(points=paper_random_start, **LONG_PLAN)
    second = graph.send_goal(points=paper_random_start, **LONG_PLAN)
    assert first.accepted and second.accepted
    assert not graph.send_goal(face_indices=PAPER_FACES).accepted  # a third: rejected
    assert graph.spin_until(lambda: graph.node.plans_in_flight() == 2, timeout=TIMEOUT)
    for handle in (first, second):
        graph.executor.spin_until_future_complete(handle.cancel_goal_async(), timeout_sec=TIMEOUT)
    assert [graph.goal_result(h, timeout=5.0)[0] for h in (first, second)] == [GoalStatus.STATUS_CANCELED] * 2


# -- ranked grasps ----------------------------------------------------------------------------------------

def test_max_grasps_gives_distinct_ranked_independently_verified_grasps(ros, cube, cube_path):
    response = ros.plan(max_grasps=4)
    assert response.status == FORM_CLOSURE and len(response.grasps) == 4, response.message
    epsilons = [g.epsilon for g in response.grasps]
    assert epsilons == sorted(epsilons, reverse=True) and '4 of 4 grasps asked' in response.message
    best = response.grasps[0]
    assert best.face_indices.tolist() == response.face_indices.tolist() and best.epsilon == response.epsilon
    np.testing.assert_allclose(xyz(best.contact_points), xyz(response.contact_points))
    options = PlanOptions()
    as_results = [PlanResult('form_closure', '', 'form_closure', face_indices=g.face_indices,
                             contact_points=xyz(g.contact_points), epsilon=g.epsilon,
                             torque_scale=response.torque_scale) for g in response.grasps]
    for k, a in enumerate(as_results):
        assert grasp_problems(cube, a, options) == [], k
        for b in as_results[k + 1:]:
            assert distinct(a, b, options.min_contact_distance * cube.characteristic_length)
    assert all(g.fingertip_poses.header.frame_id == 'grasped_object' for g in response.grasps)
    assert len(ros.plan().grasps) == 1  # the parameter: one


# -- markers ----------------------------------------------------------------------------------------------

def test_markers_show_the_object_and_the_grasp_after_a_deleteall(ros, cube):
    response = ros.plan(face_indices=PAPER_FACES)
    assert response.success
    assert ros.spin_until(lambda: len(ros.markers) >= 1)
    markers = ros.markers[-1].markers
    assert markers[0].action == Marker.DELETEALL
    by_ns = {}
    for m in markers[1:]:
        assert m.action == Marker.ADD and m.header.frame_id == response.fingertip_poses.header.frame_id
        by_ns.setdefault(m.ns, []).append(m)
    assert sorted(by_ns) == ['contacts', 'friction_cones', 'labels', 'normals', 'object']
    (shape,) = by_ns['object']
    assert shape.type == Marker.TRIANGLE_LIST and len(shape.points) == 3 * len(cube.mesh.faces)
    contacts = xyz([m.pose.position for m in by_ns['contacts']])
    np.testing.assert_allclose(contacts, xyz(response.contact_points))
    assert [m.id for m in by_ns['contacts']] == [0, 1, 2, 3]
    assert len({(m.color.r, m.color.g, m.color.b) for m in by_ns['contacts']}) == 4  # a colour per finger
    for j, cone in enumerate(by_ns['friction_cones']):
        assert cone.type == Marker.LINE_LIST and len(cone.points) == 2 * 8  # m = 8 edges from the contact
        ends = xyz(cone.points)
        np.testing.assert_allclose(ends[0::2], np.repeat(contacts[j:j + 1], 8, axis=0))
        outward = ends[1::2] - contacts[j]
        normal = np.asarray(cube.face(PAPER_FACES[j]).normal)
        cosines = outward @ normal / np.linalg.norm(outward, axis=1)
        np.testing.assert_allclose(cosines, 1 / math.sqrt(1 + 0.1 ** 2))  # the cone of mu = 0.1, outside
    for j, arrow in enumerate(by_ns['normals']):
        tail, tip = xyz(arrow.points)
        np.testing.assert_allclose(tip, contacts[j])  # pointing inward, ending at the contact
        np.testing.assert_allclose((tip - tail) / np.linalg.norm(tip - tail), -np.asarray(
            cube.face(PAPER_FACES[j]).normal), atol=1e-12)
    assert [m.text for m in by_ns['labels']] == [f'finger {j}: face {f}' for j, f in enumerate(PAPER_FACES)]
    # the next plan's markers replace them: a refused request leaves the object and no grasp, a missing
    # mesh nothing
    assert ros.plan(face_indices=[0, 1, 2, 9]).status == INVALID_REQUEST
    assert ros.spin_until(lambda: len(ros.markers) >= 2)
    refused = [(m.action, m.ns) for m in ros.markers[-1].markers]
    assert refused == [(Marker.DELETEALL, ''), (Marker.ADD, 'object')]
    assert ros.plan(mesh_path='/no/such/mesh.obj').status == INVALID_REQUEST
    assert ros.spin_until(lambda: len(ros.markers) >= 3)
    assert [m.action for m in ros.markers[-1].markers] == [Marker.DELETEALL]


# -- object pose ------------------------------------------------------------------------------------------

def _pose_stamped(frame, quaternion, translation):
    from geometry_msgs.msg import PoseStamped
    msg = PoseStamped()
    msg.header.frame_id = frame
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = map(float, translation)
    (msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z,
     msg.pose.orientation.w) = map(float, quaternion)
    return msg


def test_an_object_pose_moves_a_known_grasp_exactly(ros, paper_points, paper_random_start):
    rotation = Rotation.from_euler('zyx', [90, 30, -45], degrees=True)
    translation = np.array([0.5, -1.25, 2.0])
    pose = _pose_stamped('world', rotation.as_quat(), translation)
    plain = ros.plan(face_indices=PAPER_FACES)
    placed = ros.plan(face_indices=PAPER_FACES, object_pose=pose)
    assert plain.success and placed.success and placed.epsilon == plain.epsilon
    expected = rotation.apply(np.asarray(paper_points, dtype=float)) + translation
    np.testing.assert_allclose(xyz(placed.contact_points), expected, atol=1e-12)
    np.testing.assert_allclose(positions(placed.fingertip_poses), expected, atol=1e-12)
    assert placed.fingertip_poses.header.frame_id == 'world'
    assert _same_rotation(_quaternions(placed.fingertip_poses),
                          (rotation * Rotation.from_quat(_quaternions(plain.fingertip_poses))).as_quat())
    assert all(g.fingertip_poses.header.frame_id == 'world' for g in placed.grasps)
    # initial points are given in the same frame: the paper's random start, placed, gives the same grasp
    start = rotation.apply(np.asarray(paper_random_start, dtype=float)) + translation
    unplaced = ros.plan(face_indices=PAPER_FACES, points=paper_random_start)
    from_start = ros.plan(face_indices=PAPER_FACES, points=start, object_pose=pose)
    assert from_start.success and from_start.iterations == unplaced.iterations
    np.testing.assert_allclose(xyz(from_start.contact_points),
                               rotation.apply(xyz(unplaced.contact_points)) + translation, atol=1e-9)
    ros.drain()
    assert ros.markers[-1].markers[1].header.frame_id == 'world'


@pytest.mark.parametrize('quaternion, translation, words', [
    ((0.0, 0.0, 0.0, 0.0), (0, 0, 0), 'unit quaternion'),
    ((0.0, 0.0, 0.0, 1.0), (math.nan, 0, 0), 'finite'),
])
def test_a_bad_object_pose_is_refused(ros, quaternion, translation, words):
    response = ros.plan(face_indices=PAPER_FACES, object_pose=_pose_stamped('world', quaternion, translation))
    assert response.status == INVALID_REQUEST and words in response.message
    assert ros.plan(face_indices=PAPER_FACES).success


# -- fingertip radius -------------------------------------------------------------------------------------

def test_fingertip_poses_are_the_centres_of_round_fingertips(planner_graph, cube, paper_points):
    graph = planner_graph(overrides=[Parameter('fingertip_radius', value=0.3)])
    response = graph.plan(face_indices=PAPER_FACES)
    assert response.success
    np.testing.assert_allclose(xyz(response.contact_points), paper_points, atol=1e-12)  # closure: surface
    normals = np.array([cube.face(i).normal for i in PAPER_FACES])
    np.testing.assert_allclose(positions(response.fingertip_poses), np.asarray(paper_points) + 0.3 * normals,
                               atol=1e-12)
    graph.drain()
    tips = [m for m in graph.markers[-1].markers if m.ns == 'contacts']
    assert [m.scale.x for m in tips] == [pytest.approx(0.6)] * 4  # the fingertip, on its centre
    centres = np.asarray(paper_points) + 0.3 * normals
    np.testing.assert_allclose(xyz([m.pose.position for m in tips]), centres, atol=1e-12)
    iteration_poses = graph.poses[-1]  # the topic's poses are centres too
    np.testing.assert_allclose(positions(iteration_poses), np.asarray(paper_points) + 0.3 * normals,
                               atol=1e-12)


# -- inline meshes ----------------------------------------------------------------------------------------

def _mesh_msg(vertices, triangles) -> Mesh:
    return Mesh(vertices=[Point(x=float(x), y=float(y), z=float(z)) for x, y, z in vertices],
                triangles=[MeshTriangle(vertex_indices=[int(i) for i in t]) for t in triangles])


def test_an_inline_mesh_answers_as_its_file_does(ros, cube_path, tmp_path):
    mesh = trimesh.load(cube_path, process=False, force='mesh')
    inline = _mesh_msg(mesh.vertices, mesh.faces)
    for fields in (dict(face_indices=PAPER_FACES), dict(), dict(max_grasps=3)):
        from_file = ros.plan(mesh_path=str(cube_path), **fields)
        from_message = ros.plan(mesh=inline, **fields)
        assert from_file.success and from_message.success, from_message.message
        assert from_message.face_indices.tolist() == from_file.face_indices.tolist()
        assert from_message.epsilon == from_file.epsilon and from_message.iterations == from_file.iterations
        np.testing.assert_array_equal(xyz(from_message.contact_points), xyz(from_file.contact_points))
        assert len(from_message.grasps) == len(from_file.grasps)
    loads = ros.node.meshes.loads
    again = _mesh_msg(mesh.vertices, mesh.faces)  # the same content in a new message: from the cache
    assert ros.plan(mesh=again).success and ros.node.meshes.loads == loads
    # a mesh_path wins over the inline mesh
    assert ros.plan(mesh_path=str(tmp_path / 'missing.obj'), mesh=inline).status == INVALID_REQUEST


@pytest.mark.parametrize('case, words', [
    ('index out of range', 'indices must be integers in [0, 7]'),
    ('nan vertex', 'non-finite'),
    ('flat', 'zero extent'),
    ('too many triangles', '48 triangles, more than max_triangles = 12'),
])
def test_a_bad_inline_mesh_is_refused_like_a_bad_file(planner_graph, cube_path, case, words):
    graph = planner_graph(overrides=[Parameter('max_triangles', value=12)])  # the cube's own count
    mesh = trimesh.load(cube_path, process=False, force='mesh')
    if 'many' in case:
        mesh = mesh.subdivide()
    vertices, triangles = np.array(mesh.vertices), np.array(mesh.faces)
    if case == 'index out of range':
        triangles[3, 1] = 8
    elif case == 'nan vertex':
        vertices[2, 0] = math.nan
    elif case == 'flat':
        vertices[:] = 1.0
    response = graph.plan(mesh=_mesh_msg(vertices, triangles))
    assert response.status == INVALID_REQUEST and words in response.message, response.message
    assert graph.plan().success


def test_goal_and_request_share_fields_and_answers():
    """The goal is the request and the result the response, field for field (the .action is built from
    the .srv's text)."""
    assert ComputeGrasp.Goal.get_fields_and_field_types() == PlanGrasp.Request.get_fields_and_field_types()
    assert ComputeGrasp.Result.get_fields_and_field_types() == PlanGrasp.Response.get_fields_and_field_types()
    assert dataclasses.is_dataclass(PlanOptions) and 'max_grasps' in PlanOptions.__dataclass_fields__


def test_a_late_markers_subscriber_gets_the_latest_plan(planner_graph):
    """Without a subscriber the markers are not built; one that comes later gets the last plan's."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from visualization_msgs.msg import MarkerArray
    graph = planner_graph(subscribe=False)
    assert graph.plan(face_indices=[0, 1, 2, 3]).success
    latest = graph.plan(face_indices=[0, 2, 4, 5])
    assert latest.success
    received = []
    qos = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
    graph.client_node.create_subscription(MarkerArray, '/grasp_planner/markers', received.append, qos)
    assert graph.spin_until(lambda: received, timeout=TIMEOUT)
    graph.spin_until(lambda: False, timeout=0.5)
    assert len(received) == 1  # the latest plan's only
    labels = [m.text for m in received[0].markers if m.ns == 'labels']
    assert labels == [f'finger {j}: face {f}' for j, f in enumerate(latest.face_indices)]


def test_destroying_the_node_takes_its_action_server_and_may_be_repeated(planner_graph):
    graph = planner_graph(subscribe=False)
    client = graph.action_client()
    assert client.server_is_ready()
    graph.node.destroy_node()
    graph.node.destroy_node()  # a second time: nothing left to destroy, no error
    graph.nodes.remove(graph.node)
    assert not graph.spin_until(client.server_is_ready, timeout=1.0)


# -- what a goal keeps ------------------------------------------------------------------------------------

def test_a_goal_keeps_no_inline_mesh_and_is_forgotten_after_goal_result_timeout(planner_graph, cube_path):
    """The action server keeps each goal's request until its result expires: the inline mesh is
    dropped once converted, and the goal itself after ``goal_result_timeout``."""
    graph = planner_graph(overrides=[Parameter('goal_result_timeout', value=1.0)])
    mesh = trimesh.load(cube_path, process=False, force='mesh').subdivide()
    goal = graph.send_goal(face_indices=PAPER_FACES, mesh=_mesh_msg(mesh.vertices, mesh.faces))
    assert goal.accepted
    status, result = graph.goal_result(goal)
    assert status == GoalStatus.STATUS_SUCCEEDED and result.success, result.message
    kept = graph.node._action._goal_handles  # rclpy's own table of the goals it keeps
    request = kept[bytes(goal.goal_id.uuid)].request
    assert len(request.mesh.vertices) == 0 and len(request.mesh.triangles) == 0
    assert graph.spin_until(lambda: not kept, timeout=5.0), 'the goal outlived goal_result_timeout'
    late = goal.get_result_async()
    graph.executor.spin_until_future_complete(late, timeout_sec=5.0)
    assert late.done() and late.result().status == GoalStatus.STATUS_UNKNOWN


@pytest.mark.parametrize('frame, words', [
    ('w' * 100_000, '100000 characters, more than max_frame_id_length = 256'),
    ('/world', 'not a frame id'),
    ('my frame', 'not a frame id'),
    ('wörld', 'not a frame id'),
])
def test_an_object_pose_frame_id_that_is_not_one_is_refused(ros, frame, words):
    response = ros.plan(face_indices=PAPER_FACES, object_pose=_pose_stamped(frame, (0, 0, 0, 1), (0, 0, 0)))
    assert response.status == INVALID_REQUEST and words in response.message, response.message
    assert len(response.message) < 400
    frame_ok = 'robot_1/base_link.x-2'
    placed = ros.plan(face_indices=PAPER_FACES, object_pose=_pose_stamped(frame_ok, (0, 0, 0, 1), (0, 0, 0)))
    assert placed.success and placed.fingertip_poses.header.frame_id == frame_ok


def test_a_frame_id_parameter_that_is_not_one_is_refused(ros):
    assert not ros.set_parameter('frame_id', '/grasped object').successful
    assert ros.set_parameter('frame_id', 'grasped_object_2').successful
