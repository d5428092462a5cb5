"""What the ROS tests share: the repository's root, the names, statuses and Example 1's data, the client side
of a node under test (:class:`Graph`), and small conversions between messages and arrays.

The fixtures that make a :class:`Graph` on a private rclpy Context are in ``conftest.py``.
"""

import os
import pathlib
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from formclosure_interfaces.action import ComputeGrasp
from formclosure_interfaces.srv import ListFaces, PlanGrasp
from geometry_msgs.msg import Point, PoseArray
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.action import ActionClient
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from shape_msgs.msg import Mesh, MeshTriangle
from visualization_msgs.msg import MarkerArray

from formclosure_ros.common.options import PRESETS
from formclosure_ros.ros.diagnostics import key_values_dict
from formclosure_ros.ros.node import GraspPlannerNode
from formclosure_ros.ros.publishers import DIAGNOSTICS_QOS
from formclosure_ros.solver import example1

#: The repository's root.
ROOT = pathlib.Path(__file__).resolve().parents[2]
#: A domain of this test process only (the process tests derive another one).
DOMAIN_ID = 1 + os.getpid() % 100
SERVICE = '/grasp_planner/'
TIMEOUT = 10.0
#: Deeper than the node's depth 1, so that a burst of iterations is not overwritten on the reader's side.
POSES_READER_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.TRANSIENT_LOCAL)

FORM_CLOSURE = PlanGrasp.Response.FORM_CLOSURE
NOT_FOUND = PlanGrasp.Response.NOT_FOUND
INVALID_REQUEST = PlanGrasp.Response.INVALID_REQUEST
INFEASIBLE = PlanGrasp.Response.INFEASIBLE

#: Example 1: its faces, the paper's random start, the grasp the paper reports, its settings as parameters.
PAPER_FACES = list(example1.FACES)
PAPER_RANDOM_START = [tuple(p) for p in example1.RANDOM_START]
PAPER_POINTS = [(2.0, 0.0, 0.0), (0.0, 2.0, 0.0), (0.0, 0.0, 2.0), (0.0, -2.0, 0.0)]
PAPER_PARAMETERS = [Parameter(name, value=value) for name, value in PRESETS['paper'].items()]
#: A plan that runs to its time limit: Example 1 with a tiny fixed step (from the paper's random start).
LONG_PLAN = dict(face_indices=PAPER_FACES, step_size=1e-4, max_iterations=1_000_000)


def xyz(points):
    """``(n, 3)`` array of geometry_msgs Points (or anything with x, y, z)."""
    return np.array([(p.x, p.y, p.z) for p in points]).reshape(-1, 3)


def positions(pose_array):
    """``(n, 3)`` array of a PoseArray's positions."""
    return xyz([p.position for p in pose_array.poses])


def mesh_msg(vertices, triangles) -> Mesh:
    """An inline mesh (``shape_msgs/Mesh``) of these vertices and triangles."""
    return Mesh(vertices=[Point(x=float(x), y=float(y), z=float(z)) for x, y, z in vertices],
                triangles=[MeshTriangle(vertex_indices=[int(i) for i in t]) for t in triangles])


def plan_request(points=None, type_=PlanGrasp.Request, **fields):
    """A PlanGrasp request (or, with ``type_=ComputeGrasp.Goal``, a goal) of these fields."""
    request = type_(**fields)
    if points is not None:
        request.initial_points = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in points]
    return request


class Graph:
    """The node under test, a client node and what the client received, on one executor."""

    def __init__(self, context, executor, overrides=(), subscribe=True):
        self.context, self.executor = context, executor
        # the node's mechanics, not the epsilon ascent (seconds a plan on curved objects), unless asked
        given = {p.name for p in overrides}
        quick = [] if 'ascent_patience' in given else [Parameter('ascent_patience', value=0)]
        self.node = GraspPlannerNode(context=context, parameter_overrides=quick + list(overrides))
        self.client_node = rclpy.create_node('test_client', context=context)
        self.nodes = [self.node, self.client_node]
        for node in self.nodes:
            executor.add_node(node)
        self.poses, self.diagnostics, self.markers = [], [], []
        self.clients = {}
        self._action = None
        if subscribe:
            self.client_node.create_subscription(MarkerArray, SERVICE + 'markers', self.markers.append,
                                                 POSES_READER_QOS)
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
        """Call ~/plan_grasp with a request of these fields (``points``: the initial points)."""
        return self.call(PlanGrasp, 'plan_grasp', plan_request(**fields))

    def plan_async(self, **fields):
        return self.client(PlanGrasp, 'plan_grasp').call_async(plan_request(**fields))

    def action_client(self) -> ActionClient:
        if self._action is None:
            self._action = ActionClient(self.client_node, ComputeGrasp, SERVICE + 'compute_grasp')
            assert self._action.wait_for_server(timeout_sec=TIMEOUT), 'no compute_grasp action server'
        return self._action

    def send_goal(self, feedback=None, **fields):
        """Send a ComputeGrasp goal of these fields; returns its goal handle (accepted or not)."""
        future = self.action_client().send_goal_async(plan_request(type_=ComputeGrasp.Goal, **fields),
                                                      feedback_callback=feedback)
        self.executor.spin_until_future_complete(future, timeout_sec=TIMEOUT)
        assert future.done(), 'the goal was neither accepted nor rejected in time'
        return future.result()

    def goal_result(self, goal_handle, timeout=TIMEOUT):
        """(status, result) of an accepted goal, waited for."""
        future = goal_handle.get_result_async()
        self.executor.spin_until_future_complete(future, timeout_sec=timeout)
        assert future.done(), f'no goal result within {timeout} s'
        return future.result().status, future.result().result

    def list_faces(self, mesh_path=''):
        return self.call(ListFaces, 'list_faces', ListFaces.Request(mesh_path=mesh_path))

    def set_parameter(self, name, value, type_=None):
        """Set one parameter through the node's set_parameters service (as ``ros2 param set`` does)."""
        param = Parameter(name, type_, value) if type_ is not None else Parameter(name, value=value)
        request = SetParameters.Request(parameters=[param.to_parameter_msg()])
        return self.call(SetParameters, 'set_parameters', request).results[0]

    def get_parameter(self, name):
        response = self.call(GetParameters, 'get_parameters', GetParameters.Request(names=[name]))
        return Parameter.from_parameter_msg(ParameterMsg(name=name, value=response.values[0])).value

    def spin_until(self, predicate, timeout=2.0):
        deadline = time.monotonic() + timeout
        while not predicate() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)
        return predicate()

    def drain(self):
        """Spin until the final diagnostics message of the last plan has arrived."""
        def final_seen():
            return any(key_values_dict(a.status[0]).get('final') == 'true' for a in self.diagnostics)
        assert self.spin_until(final_seen), f'no final diagnostics message among {len(self.diagnostics)}'
        self.executor.spin_once(timeout_sec=0.05)  # nothing more should come

    def clear(self):
        self.poses.clear()
        self.diagnostics.clear()

    def destroy(self):
        try:
            self.node.cancel_plans()  # goals and plans still running stop within an iteration
            self.executor.shutdown(timeout_sec=TIMEOUT)  # first: no callback runs on a destroyed node
            if self._action is not None:
                self._action.destroy()
            for node in self.nodes:
                node.destroy_node()
        finally:
            rclpy.shutdown(context=self.context)
