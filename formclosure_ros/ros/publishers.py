"""The node's topics: fingertip poses, iteration diagnostics and markers, as each plan publishes them."""

from __future__ import annotations

import threading
import weakref

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from visualization_msgs.msg import MarkerArray

from formclosure_ros.common.result import IterationRecord, PlanResult
from formclosure_ros.geometry.mesh import GraspObject
from formclosure_ros.ros import convert, diagnostics, markers
from formclosure_ros.ros.parameters import NodeSettings
from formclosure_ros.ros.placement import Placement
from formclosure_ros.ros.plans import PlanRegister
from formclosure_ros.scene.model import Scene
from formclosure_ros.solver.planner import fingertip_pose

#: The last grasp stays available to late subscribers.
POSES_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: Deep enough that a subscriber keeping up sees every iteration of a plan.
DIAGNOSTICS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                             reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
#: ``DiagnosticStatus.name`` of every diagnostics message.
DIAGNOSTIC_NAME = 'grasp_planner: plan_grasp'


class Publishers:
    """``~/fingertip_poses``, ``~/iteration_diagnostics`` and ``~/markers``, created on ``node``.

    Each message is built only for a reader: the diagnostics are volatile, and the markers of a plan
    nobody subscribes to wait (the latest plan's) until a subscriber comes (:meth:`markers_for_late`).
    Nothing is published once ``plans`` is stopping.
    """

    def __init__(self, node: Node, plans: PlanRegister) -> None:
        self.poses = node.create_publisher(PoseArray, '~/fingertip_poses', POSES_QOS)
        self.diagnostics = node.create_publisher(DiagnosticArray, '~/iteration_diagnostics',
                                                 DIAGNOSTICS_QOS)
        self.markers = node.create_publisher(MarkerArray, '~/markers', POSES_QOS)
        self._node = node
        self._plans = plans
        self._pending_markers = None  # the latest plan's markers while nobody subscribes (one object kept)
        self._markers_lock = threading.Lock()
        # Fingertip orientation of each face of each cached object: {GraspObject: {face index: xyzw}}.
        self.face_orientations: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()

    def now(self):
        """The node's clock, as a ``builtin_interfaces/Time``."""
        return self._node.get_clock().now().to_msg()

    def ok(self) -> bool:
        """The node's context is still up (a publish that fails otherwise is a shutdown, not a bug)."""
        return rclpy.ok(context=self._node.context)

    def iterations(self, obj: GraspObject, placement: Placement, radius: float, hardware_id: str,
                   cancel: threading.Event, feedback=None, goal_handle=None) -> 'IterationPublisher':
        """The per-iteration callback of one plan (see :class:`IterationPublisher`)."""
        return IterationPublisher(self, obj, placement, radius, hardware_id, cancel, feedback, goal_handle)

    def result(self, result: PlanResult, placement: Placement, hardware_id: str, planning_time: float,
               obj: GraspObject | None, settings: NodeSettings, stamp, poses: PoseArray,
               scene: Scene | None = None) -> None:
        """A plan's final messages: its poses, its final diagnostics, its markers (after the answer)."""
        if result.fingertip_poses:
            self.poses.publish(poses)
        if self.diagnostics.get_subscription_count() > 0:  # volatile: nobody would get it
            self.diagnostics.publish(diagnostics.result_diagnostics(result, DIAGNOSTIC_NAME, hardware_id,
                                                                    stamp, planning_time))
        hand = settings.hand() if result.hand is not None else None
        markers_of_plan = (obj, result, placement, stamp, settings.plan, scene, hand)
        executor = self._node.executor
        with self._markers_lock:
            if self.markers.get_subscription_count() == 0:
                self._pending_markers = markers_of_plan
                return
            self._pending_markers = None
        if executor is None:
            self._publish_markers(*markers_of_plan)
        else:  # built by the executor once the answer is sent
            executor.create_task(self._publish_markers, *markers_of_plan)

    def markers_for_late(self) -> None:
        """Publish the latest plan's markers once a subscriber has come (transient local then keeps
        them for later ones); the node's timer calls it."""
        with self._markers_lock:
            pending = self._pending_markers
            if pending is None or self.markers.get_subscription_count() == 0:
                return
            self._pending_markers = None
        self._publish_markers(*pending)

    def _publish_markers(self, obj, result: PlanResult, placement: Placement, stamp, plan,
                         scene: Scene | None = None, hand=None) -> None:
        if self._plans.stopping:
            return
        try:
            self.markers.publish(markers.plan_markers(obj, result, placement, stamp,
                                                      plan.friction_coefficient, plan.cone_edges,
                                                      plan.fingertip_radius, plan.approach_distance, scene,
                                                      hand))
        except Exception:  # the context is shutting down
            if self.ok():
                raise


class IterationPublisher:
    """The solver's per-iteration callback: one PoseArray and one DiagnosticArray per record, and the
    goal's feedback when the request is a goal.

    Parameters
    ----------
    publishers
        The node's topics.
    obj, placement, radius
        The object, where it is, and the fingertip radius (the poses are the fingertip centres).
    hardware_id
        How the diagnostics name the object.
    cancel
        The plan's cancel flag: set when the goal's cancel came early or the context shut down.
    feedback, goal_handle
        A goal's ``publish_feedback`` and handle (None for a service request).
    """

    def __init__(self, publishers: Publishers, obj: GraspObject, placement: Placement, radius: float,
                 hardware_id: str, cancel: threading.Event, feedback=None, goal_handle=None) -> None:
        self.publishers, self.obj, self.placement, self.radius = publishers, obj, placement, radius
        self.hardware_id, self.cancel, self.feedback = hardware_id, cancel, feedback
        self.goal_handle = goal_handle
        self.count = 0
        self.best_epsilon = 0.0
        self._orientations = publishers.face_orientations.setdefault(obj, {})

    def found(self, result: PlanResult) -> None:
        """A form-closure grasp was found (its epsilon is the feedback's best so far)."""
        self.best_epsilon = max(self.best_epsilon, float(result.epsilon))

    def __call__(self, record: IterationRecord) -> None:
        if self.goal_handle is not None and self.goal_handle.is_cancel_requested:
            self.cancel.set()  # a cancel that came before the goal was registered
        if self.cancel.is_set():
            return
        out = self.publishers
        # Messages only for readers: the poses topic keeps the final result for late ones anyway, and
        # the diagnostics are volatile.
        to_poses = out.poses.get_subscription_count() > 0
        to_diagnostics = out.diagnostics.get_subscription_count() > 0
        stamp = out.now()
        try:
            if to_poses or self.feedback is not None:
                poses = self._poses(record, stamp)
                if to_poses:
                    out.poses.publish(poses)
            if to_diagnostics:
                out.diagnostics.publish(diagnostics.iteration_diagnostics(
                    record, self.count, DIAGNOSTIC_NAME, self.hardware_id, stamp))
            if self.feedback is not None:
                self.feedback(convert.feedback_msg(record, self.best_epsilon, poses))
        except Exception:  # the context is shutting down (SIGINT): stop the plan, print nothing
            if out.ok():
                raise
            self.cancel.set()
        self.count += 1

    def _poses(self, record: IterationRecord, stamp) -> PoseArray:
        faces = [self.obj.face(i) for i in record.face_indices]
        centres = record.points + self.radius * np.array([f.normal for f in faces])
        orientations = [self._orientation(f) for f in faces]
        placed = self.placement
        return convert.pose_array_msg(placed.points(centres), placed.orientations(orientations),
                                      placed.frame_id, stamp)

    def _orientation(self, face):
        if face.index not in self._orientations:
            self._orientations[face.index] = fingertip_pose(face, face.centroid).orientation
        return self._orientations[face.index]
