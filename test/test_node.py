"""The grasp_planner node in this process: services, topics, parameters, bad requests, concurrency, cache.

Launch-free and mock-free on the ROS side (shaped like rclpy's own test_client.py): each test gets a private
rclpy.Context, the node and a client node on one executor, ``call_async`` then
``spin_until_future_complete``, and everything is destroyed in ``finally``.
"""

import math
import os
import pathlib
import shutil
import time

# Before rclpy creates any participant: a domain of this test process only, discovery on loopback only.
DOMAIN_ID = 1 + os.getpid() % 100
os.environ['ROS_DOMAIN_ID'] = str(DOMAIN_ID)
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import rclpy  # noqa: E402
import yaml  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from formclosure_interfaces.srv import ListFaces, PlanGrasp  # noqa: E402
from geometry_msgs.msg import Point, PoseArray  # noqa: E402
from rcl_interfaces.msg import ParameterType  # noqa: E402
from rcl_interfaces.srv import DescribeParameters, GetParameters, SetParameters  # noqa: E402
from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from formclosure_ros.ros import convert as ros_convert  # noqa: E402
from formclosure_ros.core.exceptions import InvalidInputError  # noqa: E402
from formclosure_ros.core.mesh import load_object  # noqa: E402
from formclosure_ros.ros.node import DIAGNOSTICS_QOS, POSES_QOS, GraspPlannerNode, MeshCache  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
CUBE = ROOT / 'meshes' / 'example1_cube.obj'
PAPER_POINTS = [(2.0, 0.0, 0.0), (0.0, 2.0, 0.0), (0.0, 0.0, 2.0), (0.0, -2.0, 0.0)]
PAPER_RANDOM_START = [(2.0, 1.9, -1.8), (-1.9, 2.0, -1.8), (1.5, 1.8, 2.0), (1.9, -2.0, 1.9)]
CUBE_NORMALS = [(1, 0, 0), (0, 1, 0), (0, 0, 1), (0, -1, 0), (-1, 0, 0), (0, 0, -1)]
SERVICE = '/grasp_planner/'
TIMEOUT = 10.0
POSES_READER_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.TRANSIENT_LOCAL)

FORM_CLOSURE = PlanGrasp.Response.FORM_CLOSURE
NOT_FOUND = PlanGrasp.Response.NOT_FOUND
INVALID_REQUEST = PlanGrasp.Response.INVALID_REQUEST
INFEASIBLE = PlanGrasp.Response.INFEASIBLE


class Harness:
    """The node under test, a client node and what the client received, on one executor."""

    def __init__(self, context, executor, overrides=(), subscribe=True):
        self.context, self.executor = context, executor
        self.node = GraspPlannerNode(context=context, parameter_overrides=list(overrides))
        self.client_node = rclpy.create_node('test_client', context=context)
        self.nodes = [self.node, self.client_node]
        for node in self.nodes:
            executor.add_node(node)
        self.poses, self.diagnostics = [], []
        self.clients = {}
        if not subscribe:
            return
        # A reader deeper than the writer's depth 1, so that a burst of iterations is not overwritten here.
        self.client_node.create_subscription(PoseArray, SERVICE + 'fingertip_poses', self.poses.append,
                                             POSES_READER_QOS)
        self.client_node.create_subscription(DiagnosticArray, SERVICE + 'iteration_diagnostics',
                                             self.diagnostics.append, DIAGNOSTICS_QOS)

    def client(self, srv_type, name):
        if name not in self.clients:
            self.clients[name] = self.client_node.create_client(srv_type, SERVICE + name)
            assert self.clients[name].wait_for_service(timeout_sec=TIMEOUT), name
        return self.clients[name]

    def call(self, srv_type, name, request, timeout=TIMEOUT):
        future = self.client(srv_type, name).call_async(request)
        self.executor.spin_until_future_complete(future, timeout_sec=timeout)
        assert future.done(), f'{name} did not answer within {timeout} s'
        return future.result()

    def plan(self, **fields):
        return self.call(PlanGrasp, 'plan_grasp', plan_request(**fields))

    def list_faces(self, mesh_path=''):
        return self.call(ListFaces, 'list_faces', ListFaces.Request(mesh_path=mesh_path))

    def set_parameter(self, name, value, type_=None):
        """Set one parameter through the node's set_parameters service (as ``ros2 param set`` does)."""
        param = Parameter(name, type_, value) if type_ is not None else Parameter(name, value=value)
        request = SetParameters.Request(parameters=[param.to_parameter_msg()])
        return self.call(SetParameters, 'set_parameters', request).results[0]

    def get_parameter(self, name):
        response = self.call(GetParameters, 'get_parameters', GetParameters.Request(names=[name]))
        return Parameter.from_parameter_msg(_named(name, response.values[0])).value

    def spin_until(self, predicate, timeout=2.0):
        deadline = time.monotonic() + timeout
        while not predicate() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)
        return predicate()

    def drain(self):
        """Spin until the final diagnostics message of the last plan has arrived."""
        def final_seen():
            return any(ros_convert.key_values_dict(a.status[0]).get('final') == 'true'
                       for a in self.diagnostics)
        assert self.spin_until(final_seen), f'no final diagnostics message among {len(self.diagnostics)}'
        self.executor.spin_once(timeout_sec=0.05)  # nothing more should come

    def clear(self):
        self.poses.clear()
        self.diagnostics.clear()


def _named(name, value):
    from rcl_interfaces.msg import Parameter as ParameterMsg
    return ParameterMsg(name=name, value=value)


def plan_request(points=None, **fields):
    request = PlanGrasp.Request(**fields)
    if points is not None:
        request.initial_points = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in points]
    return request


def _start(executor_type=SingleThreadedExecutor, overrides=(), subscribe=True):
    context = rclpy.Context()
    rclpy.init(context=context)
    executor = executor_type(context=context)
    try:
        return Harness(context, executor, overrides, subscribe)
    except BaseException:
        executor.shutdown()
        rclpy.shutdown(context=context)
        raise


def _stop(harness):
    try:
        harness.executor.shutdown(timeout_sec=TIMEOUT)  # first: no callback runs on a destroyed node
        for node in harness.nodes:
            node.destroy_node()
    finally:
        rclpy.shutdown(context=harness.context)


@pytest.fixture
def ros():
    harness = _start()
    try:
        yield harness
    finally:
        _stop(harness)


def _statuses(diagnostics):
    assert all(len(array.status) == 1 for array in diagnostics)
    return [array.status[0] for array in diagnostics]


def _iteration_and_final(harness):
    statuses = _statuses(harness.diagnostics)
    values = [ros_convert.key_values_dict(s) for s in statuses]
    iterations = [(s, v) for s, v in zip(statuses, values) if v['final'] == 'false']
    finals = [(s, v) for s, v in zip(statuses, values) if v['final'] == 'true']
    return iterations, finals


def _positions(pose_array):
    return np.array([(p.position.x, p.position.y, p.position.z) for p in pose_array.poses])


# -- the paper's Example 1 ---------------------------------------------------------------------------------

def test_example1_with_the_parameters_defaults(ros):
    response = ros.plan()
    assert response.success and response.status == FORM_CLOSURE, response.message
    assert response.termination_reason == 'form_closure'
    np.testing.assert_allclose(_positions(response.fingertip_poses), PAPER_POINTS, atol=1e-3)
    assert response.fingertip_poses.header.frame_id == 'grasped_object'
    assert list(response.face_indices) == [0, 1, 2, 3]
    assert response.iterations == 0 and response.starts_used == 1
    assert len(response.distance_history) == 1 and response.distance_difference < 0
    assert response.epsilon > 0 and response.torque_scale == 1.0
    assert 0 < response.planning_time < 5.0
    stamp = response.fingertip_poses.header.stamp
    assert stamp.sec > 0
    for pose, face in zip(response.fingertip_poses.poses, response.face_indices):
        q = pose.orientation
        z_axis = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()[:, 2]
        np.testing.assert_allclose(z_axis, -np.array(CUBE_NORMALS[face]), atol=1e-9)  # inward normal

    ros.drain()
    iterations, finals = _iteration_and_final(ros)
    assert len(iterations) == len(response.distance_history)
    assert len(finals) == 1 and finals[0][0].level == DiagnosticStatus.OK
    assert finals[0][0].name == 'grasp_planner: plan_grasp'
    assert finals[0][0].hardware_id.endswith('share/formclosure_ros/meshes/example1_cube.obj')
    assert ros.spin_until(lambda: len(ros.poses) == len(response.distance_history) + 1)
    np.testing.assert_allclose(_positions(ros.poses[-1]), _positions(response.fingertip_poses))

    # Transient local: a subscriber created after the plan still receives the last grasp.
    late = []
    ros.client_node.create_subscription(PoseArray, SERVICE + 'fingertip_poses', late.append, POSES_QOS)
    assert ros.spin_until(lambda: len(late) == 1)
    np.testing.assert_allclose(_positions(late[0]), _positions(response.fingertip_poses))
    assert late[0].header.frame_id == 'grasped_object'


def test_example1_from_the_papers_random_points_paper_method():
    harness = _start(overrides=[Parameter('search_method', value='paper'),
                                Parameter('frame_id', value='cube_link')])
    try:
        response = harness.plan(mesh_path=str(CUBE), step_size=0.5, points=PAPER_RANDOM_START)
        assert response.success and response.status == FORM_CLOSURE, response.message
        assert 1 <= response.iterations <= 12
        assert response.fingertip_poses.header.frame_id == 'cube_link'
        assert response.distance_history[0] > 0 > response.distance_history[-1]
        assert response.distance_difference == response.distance_history[-1]

        harness.drain()
        iterations, finals = _iteration_and_final(harness)
        assert len(iterations) == len(response.distance_history) == response.iterations + 1
        for n, (status, values) in enumerate(iterations):
            assert status.level == DiagnosticStatus.OK
            assert status.hardware_id == str(CUBE)
            for key in ('iteration', 'start', 'distance_difference', 'po', 'pq', 'lp_value', 'step_size',
                        'qp_status', 'closure_status', 'form_closure'):
                assert key in values, key
            assert int(values['iteration']) == n
            assert float(values['distance_difference']) == pytest.approx(response.distance_history[n])
        assert [v['form_closure'] for _, v in iterations] == ['false'] * response.iterations + ['true']
        assert float(iterations[1][1]['step_size']) == 0.5
        assert finals[0][0].level == DiagnosticStatus.OK
        # One PoseArray per iteration, then the final grasp; the first is the given start.
        assert harness.spin_until(lambda: len(harness.poses) == len(response.distance_history) + 1)
        np.testing.assert_allclose(_positions(harness.poses[0]), PAPER_RANDOM_START, atol=1e-9)
        assert all(p.header.frame_id == 'cube_link' for p in harness.poses)
    finally:
        _stop(harness)


def test_request_fields_override_the_parameters(ros):
    assert ros.set_parameter('face_indices', [0, 1, 2]).successful
    assert ros.plan().status == INFEASIBLE                        # the parameter's faces
    assert ros.plan(face_indices=[0, 1, 2, 3]).status == FORM_CLOSURE  # the request's faces

    assert ros.set_parameter('face_indices', [0, 1, 2, 3]).successful
    default_mu = ros.plan()
    request_mu = ros.plan(friction_coefficient=0.3, cone_edges=6)
    assert request_mu.success and request_mu.epsilon != pytest.approx(default_mu.epsilon)
    assert ros.set_parameter('friction_coefficient', 0.3).successful
    assert ros.set_parameter('cone_edges', 6).successful
    assert ros.plan().epsilon == pytest.approx(request_mu.epsilon)  # the same mu, from the parameters

    assert ros.set_parameter('search_method', 'paper').successful
    assert ros.set_parameter('max_restarts', 0).successful
    ros.clear()
    capped = ros.plan(max_iterations=2, step_size=0.25, friction_coefficient=0.1, cone_edges=8,
                      points=PAPER_RANDOM_START)
    assert capped.status == NOT_FOUND and not capped.success
    assert capped.termination_reason == 'iteration_limit' and capped.iterations == 2
    assert len(capped.fingertip_poses.poses) == 4  # the best grasp found
    ros.drain()
    _, finals = _iteration_and_final(ros)
    assert finals[-1][0].level == DiagnosticStatus.WARN


def test_parameters_good_values_are_accepted_and_used(ros):
    assert ros.set_parameter('torque_scale', 0.0).successful       # 0 = auto: 1 / characteristic length
    response = ros.plan()
    assert response.success
    assert response.torque_scale == pytest.approx(1.0 / load_object(CUBE).characteristic_length)
    assert ros.set_parameter('torque_scale', 2.0).successful
    assert ros.plan().torque_scale == 2.0
    assert ros.set_parameter('torque_scale', 1.0).successful

    first = ros.plan(points=PAPER_RANDOM_START)
    assert ros.set_parameter('refine_evaluations', 40).successful   # raise epsilon after form closure
    refined = ros.plan(points=PAPER_RANDOM_START)
    assert refined.success and refined.epsilon > first.epsilon > 0
    assert ros.set_parameter('refine_evaluations', 0).successful

    assert ros.set_parameter('step_size', 1, Parameter.Type.INTEGER).successful  # an integer for a double
    assert ros.get_parameter('step_size') == 1.0
    assert ros.set_parameter('mesh_path', 'file://' + str(CUBE)).successful
    assert ros.set_parameter('frame_id', 'object').successful
    response = ros.plan()
    assert response.success and response.fingertip_poses.header.frame_id == 'object'
    assert ros.node.settings().mesh_path == 'file://' + str(CUBE)

    # An empty integer array keeps its type over the wire (automatic faces).
    assert ros.set_parameter('face_indices', [], Parameter.Type.INTEGER_ARRAY).successful
    assert list(ros.get_parameter('face_indices')) == []
    assert ros.node.settings().face_indices == ()
    # `ros2 param set /grasp_planner face_indices "[]"` sends an empty *bool* array: accepted as well.
    assert ros.set_parameter('face_indices', [0, 1, 2, 3]).successful
    assert ros.set_parameter('face_indices', [], Parameter.Type.BOOL_ARRAY).successful
    assert ros.node.settings().face_indices == ()
    response = ros.call(GetParameters, 'get_parameters', GetParameters.Request(names=['face_indices']))
    assert response.values[0].type == ParameterType.PARAMETER_INTEGER_ARRAY
    assert not ros.set_parameter('face_indices', [True], Parameter.Type.BOOL_ARRAY).successful


@pytest.mark.parametrize('name, value, words', [
    ('friction_coefficient', -1.0, 'friction'),
    ('friction_coefficient', 0.0, 'friction'),
    ('friction_coefficient', math.nan, 'friction'),
    ('cone_edges', 2, 'cone_edges'),
    ('step_size', 0.0, 'step'),
    ('step_size', math.inf, 'step'),
    ('max_iterations', 0, 'max_iterations'),
    ('max_planning_time', 0.0, 'max'),
    ('torque_scale', -1.0, 'torque'),
    ('search_method', 'x', 'method'),
    ('mesh_path', '', 'mesh'),
    ('mesh_path', 'package://no_such_package_here/cube.obj', 'no_such_package_here'),
    ('mesh_path', 'http://example.com/cube.obj', 'scheme'),
    ('face_indices', [0, 1], 'at least 3'),
    ('face_indices', [0, 1, -2], '>= 0'),
    ('finger_count', 2, 'finger_count'),
    ('max_restarts', -1, 'max_restarts'),
    ('seed', -1, 'seed'),
    ('refine_evaluations', -1, 'refine_evaluations'),
    ('frame_id', '', 'frame_id'),
    ('cone_edges', 'eight', 'type'),
])
def test_parameters_bad_values_are_refused_and_the_old_value_stays(ros, name, value, words):
    before = ros.get_parameter(name)
    result = ros.set_parameter(name, value)
    assert not result.successful
    assert words in result.reason, result.reason
    assert ros.get_parameter(name) == before
    assert ros.plan().success  # the node still plans with its old settings


def test_parameter_descriptors_and_defaults_match_the_yaml(ros):
    with open(ROOT / 'config' / 'grasp_planner.yaml') as f:
        yaml_values = yaml.safe_load(f)['grasp_planner']['ros__parameters']
    assert yaml_values == ros_convert.parameter_defaults()
    names = list(yaml_values)
    response = ros.call(DescribeParameters, 'describe_parameters', DescribeParameters.Request(names=names))
    for name, descriptor in zip(names, response.descriptors):
        assert descriptor.description and not descriptor.read_only, name
        assert descriptor.type != ParameterType.PARAMETER_NOT_SET
        value = ros.get_parameter(name)
        assert (list(value) if name == 'face_indices' else value) == yaml_values[name], name
    by_name = dict(zip(names, response.descriptors))
    assert by_name['face_indices'].type == ParameterType.PARAMETER_INTEGER_ARRAY
    assert by_name['friction_coefficient'].floating_point_range[0].from_value == 0.0
    assert by_name['cone_edges'].integer_range[0].from_value == 3


# -- bad requests ------------------------------------------------------------------------------------------

def test_every_bad_request_is_answered_and_the_next_one_served(ros, tmp_path):
    not_a_mesh = tmp_path / 'notes.stl'
    not_a_mesh.write_text('this is not a mesh\n')
    bad = [
        (dict(mesh_path=str(tmp_path / 'missing.obj')), 'not found'),
        (dict(mesh_path=str(not_a_mesh)), 'notes.stl'),
        (dict(mesh_path=str(tmp_path)), 'directory'),
        (dict(mesh_path='package://no_such_package_here/cube.obj'), 'no_such_package_here'),
        (dict(face_indices=[0, 1, 2, 9]), 'face index 9 out of range'),
        (dict(face_indices=[0, 1, -1]), '>= 0'),
        (dict(face_indices=[0, 1]), 'at least 3'),
        (dict(friction_coefficient=-1.0), 'friction'),
        (dict(friction_coefficient=math.nan), 'friction'),
        (dict(step_size=-0.5), 'step'),
        (dict(cone_edges=2), 'cone_edges'),
        (dict(points=PAPER_RANDOM_START[:3]), '3 initial point(s) given for 4 faces'),
        (dict(points=[(5.0, 0, 0), (0, 2.0, 0), (0, 0, 2.0), (0, -2.0, 0)]), 'off face 0'),
        (dict(points=[(math.nan, 0, 0), (0, 2.0, 0), (0, 0, 2.0), (0, -2.0, 0)]), 'finite'),
    ]
    for fields, words in bad:
        ros.clear()
        response = ros.plan(**fields)
        assert response.status == INVALID_REQUEST and not response.success, (fields, response.message)
        assert words in response.message, (fields, response.message)
        assert response.termination_reason == 'invalid_request'
        assert response.iterations == 0 and len(response.fingertip_poses.poses) == 0
        assert all(math.isfinite(x) for x in (response.distance_difference, response.epsilon,
                                              response.torque_scale, response.planning_time))
        ros.drain()
        statuses = _statuses(ros.diagnostics)
        assert len(statuses) == 1 and statuses[0].level == DiagnosticStatus.ERROR, fields
        assert words in statuses[0].message
        assert ros.poses == []
    assert ros.plan().status == FORM_CLOSURE


def test_automatic_faces_need_no_initial_points(ros):
    assert ros.set_parameter('face_indices', [], Parameter.Type.INTEGER_ARRAY).successful
    response = ros.plan(points=PAPER_RANDOM_START)
    assert response.status == INVALID_REQUEST and 'face_indices' in response.message
    assert ros.plan(face_indices=[0, 1, 2, 3]).success


def test_an_empty_yaml_list_means_automatic_faces():
    # rcl's YAML parser gives an empty list ("face_indices: []") as an untyped, unset value.
    harness = _start(overrides=[Parameter('face_indices', Parameter.Type.NOT_SET)])
    try:
        assert harness.node.settings().face_indices == ()
        response = harness.call(GetParameters, 'get_parameters',
                                GetParameters.Request(names=['face_indices']))
        assert response.values[0].type == ParameterType.PARAMETER_INTEGER_ARRAY
        assert list(response.values[0].integer_array_value) == []
    finally:
        _stop(harness)


def test_automatic_faces(ros):
    assert ros.set_parameter('face_indices', [], Parameter.Type.INTEGER_ARRAY).successful
    assert ros.set_parameter('finger_count', 4).successful
    response = ros.plan()
    assert response.success, response.message
    assert len(response.face_indices) == 4 and len(response.fingertip_poses.poses) == 4
    ros.drain()
    iterations, finals = _iteration_and_final(ros)
    # The history covers every face set tried, one diagnostics message per record, each naming its faces.
    assert len(iterations) == len(response.distance_history) and len(finals) == 1
    assert finals[0][1]['face_indices'] == str(list(response.face_indices))
    tried = {v['face_indices'] for _, v in iterations}
    assert str(list(response.face_indices)) in tried and len(tried) > 1


def test_an_unexpected_exception_is_answered_and_logged(ros):
    def broken_loader(path):
        raise RuntimeError('disk on fire')

    ros.node.meshes = MeshCache(loader=broken_loader)
    response = ros.plan()
    assert response.status == NOT_FOUND and not response.success
    assert 'disk on fire' in response.message and response.termination_reason == 'error'
    ros.drain()
    assert _statuses(ros.diagnostics)[0].level == DiagnosticStatus.ERROR
    faces = ros.list_faces()
    assert not faces.success and 'disk on fire' in faces.message
    ros.node.meshes = MeshCache()
    assert ros.plan().success


def test_infeasible_faces(ros):
    response = ros.plan(face_indices=[0, 1, 2], friction_coefficient=0.1)
    assert response.status == INFEASIBLE and not response.success
    assert response.termination_reason == 'infeasible' and 'infeasible' in response.message
    assert response.iterations == 0 and len(response.distance_history) <= 1  # at most the initial grasp
    assert all(math.isfinite(d) for d in response.distance_history)
    assert math.isfinite(response.distance_difference)  # 0.0 when nothing was tested, never NaN
    assert list(response.face_indices) == [0, 1, 2] and len(response.fingertip_poses.poses) == 0
    ros.drain()
    iterations, finals = _iteration_and_final(ros)
    assert len(iterations) == len(response.distance_history)
    assert len(finals) == 1 and finals[0][0].level == DiagnosticStatus.WARN
    assert len(ros.poses) == len(response.distance_history)  # no final PoseArray: no grasp


# -- list_faces --------------------------------------------------------------------------------------------

def test_list_faces_of_the_cube(ros):
    for mesh_path in ('', str(CUBE)):
        response = ros.list_faces(mesh_path)
        assert response.success, response.message
        assert list(response.indices) == list(range(6))
        normals = [(n.x, n.y, n.z) for n in response.normals]
        np.testing.assert_allclose(normals, CUBE_NORMALS, atol=1e-12)
        centroids = [(c.x, c.y, c.z) for c in response.centroids]
        np.testing.assert_allclose(centroids, 2.0 * np.array(CUBE_NORMALS), atol=1e-12)
        np.testing.assert_allclose(response.areas, [16.0] * 6)
        assert list(response.vertex_counts) == [4] * 6


def test_list_faces_of_a_missing_file(ros, tmp_path):
    response = ros.list_faces(str(tmp_path / 'missing.stl'))
    assert not response.success and 'not found' in response.message
    assert list(response.indices) == []
    assert ros.list_faces().success


# -- concurrency -------------------------------------------------------------------------------------------

def test_a_long_plan_does_not_freeze_the_node():
    harness = _start(MultiThreadedExecutor, overrides=[
        Parameter('search_method', value='paper'), Parameter('max_restarts', value=0),
        Parameter('max_planning_time', value=2.0)], subscribe=False)
    try:
        plan_client = harness.client(PlanGrasp, 'plan_grasp')
        harness.client(ListFaces, 'list_faces')
        harness.client(GetParameters, 'get_parameters')
        started = time.monotonic()
        plan = plan_client.call_async(plan_request(points=PAPER_RANDOM_START, step_size=1e-4,
                                                   max_iterations=100000))
        harness.spin_until(lambda: harness.node.meshes.hits + harness.node.meshes.loads > 0, timeout=1.0)
        latencies = []
        for _ in range(3):
            t0 = time.monotonic()
            assert harness.list_faces().success
            assert harness.get_parameter('search_method') == 'paper'
            latencies.append(time.monotonic() - t0)
        # A parameter set during the plan does not change it: the request took a snapshot.
        assert harness.set_parameter('frame_id', 'changed_during_the_plan').successful
        assert not plan.done(), 'the plan ended before the other services were tried'
        assert max(latencies) < 0.5, latencies
        harness.executor.spin_until_future_complete(plan, timeout_sec=TIMEOUT)
        response = plan.result()
        assert response.status == NOT_FOUND and response.termination_reason == 'time_limit'
        assert response.fingertip_poses.header.frame_id == 'grasped_object'
        assert time.monotonic() - started >= 1.9 and response.planning_time == pytest.approx(2.0, abs=0.3)
    finally:
        _stop(harness)


# -- mesh cache --------------------------------------------------------------------------------------------

def test_a_mesh_used_again_is_not_loaded_again(ros, tmp_path):
    mesh = tmp_path / 'cube.obj'
    shutil.copy(CUBE, mesh)
    cache = ros.node.meshes
    loads = cache.loads
    assert ros.plan(mesh_path=str(mesh)).success
    assert ros.plan(mesh_path=str(mesh)).success
    assert ros.list_faces(str(mesh)).success
    assert cache.loads == loads + 1 and cache.hits >= 2
    st = mesh.stat()
    os.utime(mesh, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))  # "touched": a new mtime
    assert ros.plan(mesh_path=str(mesh)).success
    assert cache.loads == loads + 2
    assert sum(1 for key in cache._entries if key[0] == os.path.realpath(mesh)) == 1  # old version dropped


def test_the_mesh_cache_is_a_bounded_lru(tmp_path):
    loaded = []

    def loader(path):
        loaded.append(path)
        return object()

    cache = MeshCache(capacity=3, loader=loader)
    paths = []
    for i in range(5):
        paths.append(str(tmp_path / f'm{i}.obj'))
        pathlib.Path(paths[-1]).write_text(f'# {i}\n')
    for p in paths[:3]:
        cache.get(p)
    cache.get(paths[0])          # most recently used now
    cache.get(paths[3])          # evicts paths[1]
    assert len(cache) == 3 and cache.loads == 4
    cache.get(paths[0])
    cache.get(paths[1])          # reloaded
    assert cache.loads == 5 and loaded[-1] == paths[1]
    with pytest.raises(InvalidInputError, match='not found'):
        MeshCache().get(str(tmp_path / 'nothing.obj'))


# -- conversions -------------------------------------------------------------------------------------------

def test_mesh_uris_resolve():
    share = ros_convert.resolve_mesh_uri('package://formclosure_ros/meshes/example1_cube.obj')
    assert os.path.isfile(share)
    assert ros_convert.resolve_mesh_uri('file:///tmp/a%20b.obj') == '/tmp/a b.obj'
    assert ros_convert.resolve_mesh_uri('file://localhost/tmp/x.obj') == '/tmp/x.obj'
    assert ros_convert.resolve_mesh_uri('meshes/x.obj') == 'meshes/x.obj'
    for bad in ('', '  ', 'package://formclosure_ros', 'package://no_such_package_here/x.obj',
                'ftp://host/x.obj', 'file://otherhost/x.obj'):
        with pytest.raises(InvalidInputError):
            ros_convert.resolve_mesh_uri(bad)


def test_non_finite_floats_do_not_reach_the_response():
    assert ros_convert.finite(math.nan) == 0.0 and ros_convert.finite(-math.inf) == 0.0
    assert ros_convert.finite(1.5) == 1.5
