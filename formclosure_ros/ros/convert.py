"""Translation between the ROS 2 messages of ``grasp_planner`` and the solver's arrays and results.

Everything here is a pure function of its arguments, so the node stays a thin shell and these helpers
can be tested without a running graph.  The outcome vocabulary is mapped to the ``.srv`` constants
here and nowhere else.

Frames and units (REP 103): the solver works in the mesh file's own frame and units (metres for a REP
103 mesh, right-handed); a :class:`~formclosure_ros.ros.placement.Placement` (the request's
``object_pose``, or none) takes every point and pose of an answer to the answer's frame, which stamps
them.  A fingertip pose's position is the fingertip's centre (the contact when ``fingertip_radius`` is
0) and its orientation's z axis is the inward surface normal (see
:class:`formclosure_ros.common.result.FingertipPose`).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from formclosure_interfaces.action import ComputeGrasp
from formclosure_interfaces.msg import Grasp as GraspMsg
from formclosure_interfaces.msg import GripperTranslation
from formclosure_interfaces.srv import PlanGrasp
from geometry_msgs.msg import Point, Pose, PoseArray, PoseStamped, Quaternion, Vector3, Vector3Stamped
from rclpy.parameter import Parameter
from shape_msgs.msg import SolidPrimitive
from std_msgs.msg import Header
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from formclosure_ros.common.exceptions import InvalidInputError
from formclosure_ros.common.options import PLAN_OPTIONS
from formclosure_ros.common.outcomes import PlanStatus, Termination
from formclosure_ros.common.result import FingertipPose, HandPosture, IterationRecord, PlanResult
from formclosure_ros.geometry.mesh import GraspObject
from formclosure_ros.ros.parameters import PARAMETER_NAMES, NodeSettings, coerced, settings_with
from formclosure_ros.ros.placement import Placement
from formclosure_ros.scene.model import CollisionObject, Plane, Scene, pose_matrix

#: PlanGrasp.Response.status of each plan status.
STATUS_CODES = {
    PlanStatus.FORM_CLOSURE: PlanGrasp.Response.FORM_CLOSURE,
    PlanStatus.NOT_FOUND: PlanGrasp.Response.NOT_FOUND,
    PlanStatus.INVALID_INPUT: PlanGrasp.Response.INVALID_REQUEST,
    PlanStatus.INFEASIBLE: PlanGrasp.Response.INFEASIBLE,
    PlanStatus.UNAVAILABLE: PlanGrasp.Response.UNAVAILABLE,
}
#: PlanGrasp.Response.termination_reason where the .srv spells a termination otherwise.
SRV_TERMINATION = {Termination.INVALID_INPUT: 'invalid_request'}


def termination_reason(result: PlanResult) -> str:
    """The result's termination as the .srv spells it."""
    return SRV_TERMINATION.get(result.termination, str(result.termination))


# -- requests ---------------------------------------------------------------------------------------------

def load_changes(request) -> dict:
    """The parameters a PlanGrasp, ComputeGrasp or ListFaces request sets for loading its mesh: a
    non-empty ``mesh_scale``, and ``largest_body`` when true."""
    changes = {}
    if len(request.mesh_scale):
        changes['mesh_scale'] = tuple(float(x) for x in request.mesh_scale)
    if request.largest_body:
        changes['largest_body'] = True
    return changes


#: The plan options that bound a request's work (the epsilon hull is not interruptible): the node's to
#: set, not a request's.
LIMITS = frozenset({'max_fingers', 'max_wrenches'})
#: The parameters a request's ``options`` may set: the plan options but the limits, and how the mesh is
#: loaded (not the node's own: its frame, database, limits).
REQUEST_OPTIONS = frozenset([*(o.name for o in PLAN_OPTIONS if o.name not in LIMITS), 'mesh_scale',
                             'largest_body'])


def request_options(request) -> dict:
    """The request's ``options`` (``rcl_interfaces/Parameter[]``) as parameter values by name, coerced as
    a parameter set is (an integer for a double); a name given twice, unknown, or not a plan option is
    refused."""
    changes = {}
    for message in request.options:
        name = message.name
        if name not in REQUEST_OPTIONS:
            known = name in PARAMETER_NAMES
            raise InvalidInputError(f"options: {name!r} is " + (
                "a limit of the node's, not set per request" if name in LIMITS else
                "a node parameter, not a plan option: set it on the node" if known else
                "not an option (see the node's parameters)"))
        if name in changes:
            raise InvalidInputError(f"options: {name!r} given twice")
        changes[name] = coerced(Parameter.from_parameter_msg(message)).value
    return changes


def apply_plan_request(settings: NodeSettings, request) -> NodeSettings:
    """The settings of one PlanGrasp request: its non-empty, non-zero fields override the parameters, and
    its ``options`` override those (checked by the option spec: a friction coefficient of 0 given there
    is refused, not "the parameter").

    A NaN ``friction_coefficient`` or ``step_size`` is not zero: it overrides and is refused.
    """
    changes = load_changes(request)
    if request.mesh_path:
        changes['mesh_path'] = request.mesh_path
    if len(request.face_indices):
        changes['face_indices'] = tuple(int(i) for i in request.face_indices)
    for name in ('friction_coefficient', 'step_size'):
        value = float(getattr(request, name))
        if value != 0.0:
            changes[name] = value
    for name in ('cone_edges', 'max_iterations', 'max_grasps'):
        value = int(getattr(request, name))
        if value != 0:
            changes[name] = value
    try:
        return settings_with(settings, {**changes, **request_options(request)})
    except (TypeError, ValueError) as exc:   # a value of the wrong type (a string for a double)
        raise InvalidInputError(f"options: {exc}") from None


def _pose_matrix(pose: Pose) -> np.ndarray:
    """The ``(4, 4)`` transform of a ``geometry_msgs/Pose`` (checked: finite, a unit quaternion)."""
    o = pose.orientation
    return pose_matrix((pose.position.x, pose.position.y, pose.position.z), (o.x, o.y, o.z, o.w))


#: shape_msgs/SolidPrimitive's types the scene has.
PRIMITIVE_KINDS = {SolidPrimitive.BOX: 'box', SolidPrimitive.SPHERE: 'sphere',
                   SolidPrimitive.CYLINDER: 'cylinder', SolidPrimitive.CONE: 'cone'}


def _primitive_kind(message) -> str:
    if message.type not in PRIMITIVE_KINDS:
        raise InvalidInputError(f"primitive type {message.type} is not one of BOX, SPHERE, CYLINDER, CONE")
    return PRIMITIVE_KINDS[message.type]


def request_scene(request, placement: Placement, max_triangles: int | None = None) -> Scene | None:
    """The request's ``collision_objects`` and ``support_planes`` as a :class:`Scene` in the mesh frame
    (they are given in the answer's frame, ``object_pose``'s); None when it has neither.  Their meshes
    together may have at most ``max_triangles`` triangles (the object's own limit)."""
    if not len(request.collision_objects) and not len(request.support_planes):
        return None
    triangles = sum(len(m.triangles) for o in request.collision_objects for m in o.meshes)
    limit = max_triangles if max_triangles is not None else 1 << 62
    if triangles > limit:
        raise InvalidInputError(f"collision_objects: their meshes have {triangles} triangles, more than "
                                f"max_triangles = {max_triangles}")
    to_mesh = np.linalg.inv(pose_matrix(placement.translation, placement.quaternion))
    objects = []
    for k, obstacle in enumerate(request.collision_objects):
        what = f"collision_objects[{k}] ({obstacle.id!r})"
        try:
            objects.append(CollisionObject.placed(
                obstacle.id or str(k), to_mesh @ _pose_matrix(obstacle.pose),
                [(_primitive_kind(p), p.dimensions) for p in obstacle.primitives],
                [_pose_matrix(p) for p in obstacle.primitive_poses],
                [mesh_arrays(m, limit) for m in obstacle.meshes],
                [_pose_matrix(p) for p in obstacle.mesh_poses],
                [p.coef for p in obstacle.planes], [_pose_matrix(p) for p in obstacle.plane_poses]))
        except InvalidInputError as exc:
            raise InvalidInputError(f"{what}: {exc}") from None
    supports = []
    for k, plane in enumerate(request.support_planes):
        try:
            supports.append(Plane.of(plane.coef, to_mesh))
        except InvalidInputError as exc:
            raise InvalidInputError(f"support_planes[{k}]: {exc}") from None
    return Scene(tuple(objects), tuple(supports))


def points_to_array(points: Sequence[Point]) -> np.ndarray:
    """``geometry_msgs/Point[]`` -> ``(n, 3)`` float array (mesh frame and units)."""
    return np.array([(p.x, p.y, p.z) for p in points], dtype=float).reshape(-1, 3)


def initial_points(request, placement: Placement) -> np.ndarray | None:
    """The request's initial points as ``(n, 3)`` in the mesh frame (they are given in the answer's
    frame), or None when empty (the QP initial grasp)."""
    if not len(request.initial_points):
        return None
    return placement.to_mesh(points_to_array(request.initial_points))


def has_inline_mesh(request) -> bool:
    """Whether the request's object is its inline ``mesh`` (given, and no ``mesh_path``)."""
    return not request.mesh_path and len(request.mesh.triangles) > 0


def mesh_arrays(mesh, max_triangles: int) -> tuple[np.ndarray, np.ndarray]:
    """A ``shape_msgs/Mesh`` as ``(v, 3)`` vertices and ``(t, 3)`` triangles, its size checked first."""
    triangles, vertices = len(mesh.triangles), len(mesh.vertices)
    if triangles > max_triangles:
        raise InvalidInputError(f"inline mesh has {triangles} triangles, more than max_triangles = "
                                f"{max_triangles}")
    if vertices > 3 * max_triangles:
        raise InvalidInputError(f"inline mesh has {vertices} vertices, more than 3 x max_triangles = "
                                f"{3 * max_triangles}")
    V = points_to_array(mesh.vertices)
    T = np.array([t.vertex_indices for t in mesh.triangles], dtype=np.int64).reshape(-1, 3)
    return V, T


# -- messages ---------------------------------------------------------------------------------------------

def point_msg(p) -> Point:
    return Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))


def vector3_msg(v) -> Vector3:
    return Vector3(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def quaternion_msg(q) -> Quaternion:
    """``(x, y, z, w)`` -> Quaternion."""
    return Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))


def pose_array_msg(positions, orientations, frame_id: str, stamp) -> PoseArray:
    """PoseArray of ``(n, 3)`` positions and ``(n, 4)`` ``(x, y, z, w)`` quaternions."""
    msg = PoseArray()
    msg.header.frame_id = frame_id
    msg.header.stamp = stamp
    msg.poses = [Pose(position=point_msg(p), orientation=quaternion_msg(q))
                 for p, q in zip(positions, orientations)]
    return msg


def placed_pose_array(poses: Sequence[FingertipPose], placement: Placement, stamp) -> PoseArray:
    """Fingertip poses (mesh frame) as a PoseArray in the placement's frame."""
    positions = placement.points([p.position for p in poses])
    orientations = placement.orientations([p.orientation for p in poses])
    return pose_array_msg(positions, orientations, placement.frame_id, stamp)


def placed_points(points, placement: Placement) -> list[Point]:
    return [point_msg(p) for p in placement.points(points)]


def result_pose_array(result: PlanResult, placement: Placement, stamp) -> PoseArray:
    """The fingertip poses of a result in the answer's frame (empty when it has none)."""
    return placed_pose_array(result.fingertip_poses, placement, stamp)


def finite(x, default: float = 0.0) -> float:
    """``float(x)`` if finite, else ``default`` (no NaN or inf in response fields)."""
    try:
        value = float(x)
    except (TypeError, ValueError):
        return default
    return value if math.isfinite(value) else default


def fill_plan_response(response, result: PlanResult, placement: Placement, stamp,
                       planning_time: float = 0.0, poses: PoseArray | None = None,
                       obj: GraspObject | None = None):
    """Fill every field of a PlanGrasp response (or ComputeGrasp result) from a result, every point and
    pose in the placement's frame; non-finite floats become 0.0.

    ``planning_time`` is the wall-clock time of the request as the node measured it, from its arrival;
    ``poses`` the result's :func:`result_pose_array` if it was built already; ``obj`` the object planned
    on (None when none was loaded: the object fields stay empty).
    """
    fill_object_fields(response, obj, result.object_notes)
    response.success = bool(result.success)
    response.status = STATUS_CODES[result.status]
    response.message = result.message
    response.termination_reason = termination_reason(result)
    response.fingertip_poses = poses if poses is not None else result_pose_array(result, placement, stamp)
    response.contact_points = placed_points(result.contact_points, placement)

    def grasp_msg(g) -> GraspMsg:
        if _same_grasp(g, result):  # grasps[0] is the result's own grasp: its messages once
            points, placed = response.contact_points, response.fingertip_poses
        else:
            points = placed_points(g.contact_points, placement)
            placed = placed_pose_array(g.fingertip_poses, placement, stamp)
        msg = GraspMsg(face_indices=[int(i) for i in g.face_indices], contact_points=points,
                       fingertip_poses=placed, epsilon=finite(g.epsilon),
                       distance_difference=finite(g.distance_difference))
        if g.hand is not None:
            fill_hand_fields(msg, g.hand, placement, stamp)
        return msg

    response.grasps = [grasp_msg(g) for g in result.grasps]
    response.rejected_reasons = list(result.hand_rejections)
    response.rejected_counts = [int(v) for v in result.hand_rejections.values()]
    response.face_indices = [int(i) for i in result.face_indices]
    response.iterations = int(result.iterations)
    response.distance_difference = finite(result.distance_difference)
    response.distance_history = [finite(d) for d in result.distance_history]
    response.epsilon = finite(result.epsilon)
    response.torque_scale = finite(result.torque_scale)
    response.starts_used = int(result.starts_used)
    response.planning_time = finite(planning_time)
    return response


def fill_hand_fields(msg: GraspMsg, hand: HandPosture, placement: Placement, stamp) -> None:
    """The moveit_msgs/Grasp fields of a Grasp message, in the placement's frame: ``grasp_pose`` (the
    root link's pose), ``grasp_posture`` and ``pre_grasp_posture`` (one point each),
    ``pre_grasp_approach`` and ``finger_links``."""
    header = Header(frame_id=placement.frame_id, stamp=stamp)
    position = placement.points([hand.position])[0]
    orientation = placement.orientations([hand.orientation])[0]
    msg.grasp_pose = PoseStamped(header=header, pose=Pose(position=point_msg(position),
                                                          orientation=quaternion_msg(orientation)))
    postures = (('grasp_posture', hand.positions), ('pre_grasp_posture', hand.pre_grasp_positions))
    for field, positions in postures:
        point = JointTrajectoryPoint(positions=[float(p) for p in positions])
        setattr(msg, field, JointTrajectory(header=header, joint_names=list(hand.joint_names),
                                            points=[point]))
    direction = placement.points([hand.approach_direction])[0] - placement.points([np.zeros(3)])[0]
    msg.pre_grasp_approach = GripperTranslation(
        direction=Vector3Stamped(header=header, vector=vector3_msg(direction)),
        desired_distance=float(hand.approach_distance), min_distance=float(hand.approach_distance))
    msg.finger_links = list(hand.fingers)


def _same_grasp(grasp, result: PlanResult) -> bool:
    return (grasp.face_indices == result.face_indices
            and np.array_equal(grasp.contact_points, result.contact_points)
            and len(grasp.fingertip_poses) == len(result.fingertip_poses)
            and all(np.array_equal(a.position, b.position) and np.array_equal(a.orientation, b.orientation)
                    for a, b in zip(grasp.fingertip_poses, result.fingertip_poses)))


def feedback_msg(record: IterationRecord, best_epsilon: float, poses: PoseArray) -> ComputeGrasp.Feedback:
    """The ComputeGrasp feedback of one iteration (``poses``: its fingertip poses, already placed)."""
    return ComputeGrasp.Feedback(
        start=int(record.start), iteration=int(record.k), face_indices=[int(i) for i in record.face_indices],
        distance_difference=finite(record.distance_difference), po=finite(record.po), pq=finite(record.pq),
        step=finite(record.step_size), closure_status=str(record.closure_status),
        best_epsilon=finite(best_epsilon), fingertip_poses=poses)


class Answer:
    """A request's outcome, ready to fill a PlanGrasp response or a ComputeGrasp result."""

    __slots__ = ('result', 'placement', 'stamp', 'planning_time', 'poses', 'obj')

    def __init__(self, result: PlanResult, placement: Placement, stamp, planning_time: float,
                 poses: PoseArray | None = None, obj: GraspObject | None = None) -> None:
        self.result, self.placement, self.stamp, self.planning_time = result, placement, stamp, planning_time
        self.poses, self.obj = poses, obj

    def fill(self, message):
        """``message`` (a PlanGrasp response or a ComputeGrasp result), filled."""
        return fill_plan_response(message, self.result, self.placement, self.stamp, self.planning_time,
                                  self.poses, self.obj)


def fill_object_fields(message, obj: GraspObject | None, notes=None) -> None:
    """The fields saying what the object is: ``object_solid``, ``triangles_not_graspable``, ``left_out``
    and ``object_notes`` (``notes``, default the object's own)."""
    report = obj.report if obj is not None else None
    message.object_solid = report.solid if report is not None else ''
    message.triangles_not_graspable = int(report.not_graspable + report.partly_graspable) if report else 0
    message.left_out = list(report.left_out) if report is not None else []
    message.object_notes = list(notes if notes is not None else (obj.notes() if obj is not None else []))


def fill_faces_response(response, obj: GraspObject):
    """Fill a ListFaces response from an object: its faces and what the clean-up found and did."""
    faces = list(obj.faces)
    report = obj.report
    response.surface_summary = report.summary()
    response.triangles_in_file = report.triangles_in_file
    response.triangles = report.triangles
    response.bodies_in_file = report.bodies_in_file
    response.bodies_merged = report.union
    response.watertight = report.watertight
    response.triangles_dropped = report.degenerate_removed + report.duplicates_removed
    response.center_of_mass = point_msg(obj.center_of_mass)
    response.center_of_mass_source = obj.center_of_mass_source
    fill_object_fields(response, obj)
    response.characteristic_length = float(obj.characteristic_length)
    response.indices = [int(f.index) for f in faces]
    response.normals = [vector3_msg(f.normal) for f in faces]
    response.centroids = [point_msg(f.centroid) for f in faces]
    response.areas = [float(f.area) for f in faces]
    response.vertex_counts = [len(f.vertices) for f in faces]
    return response
