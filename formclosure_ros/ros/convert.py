"""Translation between the ROS 2 interface of ``grasp_planner`` and the solver's arrays and options.

Everything here is a pure function of its arguments (no node, no I/O except
the ament index lookup of a ``package://`` URI), so the node stays a thin
shell and these helpers can be tested without a running graph.

Frames and units (REP 103): every point and vector is in the mesh file's own
frame and units (metres for a REP 103 mesh, right-handed).  Poses carry
``header.frame_id`` = the node's ``frame_id`` parameter; a fingertip pose's
position is the contact point and its orientation's z axis is the inward
surface normal (see :class:`formclosure_ros.core.result.FingertipPose`).
"""

from __future__ import annotations

import dataclasses
import math
import os
import urllib.parse
from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np
from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, Pose, PoseArray, Quaternion, Vector3
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType

from formclosure_ros.core.exceptions import InvalidInputError
from formclosure_ros.core.planner import METHODS, PlanOptions
from formclosure_ros.core.result import IterationRecord, PlanResult, PlanStatus

# -- parameters ------------------------------------------------------------------------------------------

DEFAULT_MESH_URI = 'package://formclosure_ros/meshes/example1_cube.obj'


@dataclass(frozen=True)
class NodeSettings:
    """The node's parameters, as one immutable snapshot.

    The defaults are those of ``config/grasp_planner.yaml`` (a test checks it).
    ``torque_scale == 0.0`` stands for the solver's unit-invariant ``'auto'``;
    an empty ``face_indices`` means automatic faces (``finger_count`` of them).
    """

    mesh_path: str = DEFAULT_MESH_URI
    face_indices: tuple[int, ...] = (0, 1, 2, 3)
    friction_coefficient: float = 0.1
    cone_edges: int = 8
    step_size: float = 0.5
    max_iterations: int = 100
    max_planning_time: float = 5.0
    torque_scale: float = 1.0
    frame_id: str = 'grasped_object'
    finger_count: int = 4
    search_method: str = 'adaptive'
    max_restarts: int = 8
    seed: int = 0
    refine_evaluations: int = 0


#: Inclusive bounds of the numeric parameters (also enforced on request overrides).
#: ``step_size`` and ``torque_scale`` depend on the mesh's units and have none.
LIMITS = {
    'friction_coefficient': (0.0, 10.0),
    'cone_edges': (3, 256),
    'max_iterations': (1, 1_000_000),
    'max_planning_time': (0.0, 3600.0),
    'finger_count': (3, 32),
    'max_restarts': (0, 1000),
    'seed': (0, 2 ** 31 - 1),
    'refine_evaluations': (0, 100_000),
}

DESCRIPTIONS = {
    'mesh_path': 'Mesh file (STL, OBJ, PLY, OFF, ...): a plain path, a file:// URI or '
                 'package://<package>/<path in its share directory>.',
    'face_indices': 'One face index per finger (at least 3, as ~/list_faces numbers them); '
                    'an empty array chooses finger_count faces automatically.',
    'friction_coefficient': 'Coulomb friction coefficient mu, > 0.',
    'cone_edges': 'Edges of the linearized friction cone, >= 3.',
    'step_size': 'Search step alpha of eq. (9), a distance in the wrench space (e is a unit vector), > 0 '
                 '(the initial step of the adaptive method).',
    'max_iterations': 'Search steps allowed per start, >= 1.',
    'max_planning_time': 'Wall-clock limit of one plan, seconds, > 0.',
    'torque_scale': 'Torque scale lambda (1 / length unit): > 0 fixed, 0.0 = auto '
                    '(1 / characteristic length, unit invariant); < 0 is refused.',
    'frame_id': 'header.frame_id of the published and returned poses (the mesh file\'s frame).',
    'finger_count': 'Number of fingers when the faces are chosen automatically, >= 3.',
    'search_method': 'Search method: "adaptive" (accepted steps only, step halves/doubles) or '
                     '"paper" (the fixed step of the paper).',
    'max_restarts': 'Further starts from other initial grasps after a failed one, >= 0.',
    'seed': 'Seed of the restarts\' random initial grasps, >= 0 (the same request gives the same answer).',
    'refine_evaluations': 'After form closure, epsilon evaluations allowed to raise the grasp\'s '
                          'Ferrari-Canny epsilon (0 = return the first form-closure grasp).',
}

#: What the ranges cannot say (shown by ``ros2 param describe``).
CONSTRAINTS = {
    'mesh_path': 'not empty; a package:// URI must name a package of the ament index',
    'face_indices': 'empty, or at least 3 indices >= 0',
    'friction_coefficient': '> 0',
    'step_size': '> 0, finite',
    'max_planning_time': '> 0',
    'torque_scale': '>= 0, finite (0 = auto)',
    'frame_id': 'not empty',
    'search_method': 'one of: ' + ', '.join(METHODS),
}

_TYPES = {
    str: ParameterType.PARAMETER_STRING,
    float: ParameterType.PARAMETER_DOUBLE,
    int: ParameterType.PARAMETER_INTEGER,
    tuple: ParameterType.PARAMETER_INTEGER_ARRAY,
}

#: Names of the parameters declared as doubles (an integer given for one is accepted as a double).
DOUBLE_PARAMETERS = tuple(name for name, value in dataclasses.asdict(NodeSettings()).items()
                          if isinstance(value, float))


def parameter_defaults() -> dict:
    """Parameter name -> default value as rclpy declares it (lists for arrays)."""
    return {name: list(value) if isinstance(value, tuple) else value
            for name, value in dataclasses.asdict(NodeSettings()).items()}


def parameter_descriptor(name: str) -> ParameterDescriptor:
    """The descriptor of a parameter: type, description and range where one fits."""
    default = getattr(NodeSettings(), name)
    descriptor = ParameterDescriptor(name=name, type=_TYPES[type(default)],
                                     description=DESCRIPTIONS[name], read_only=False)
    if name in LIMITS:
        low, high = LIMITS[name]
        if isinstance(default, float):
            descriptor.floating_point_range = [FloatingPointRange(from_value=low, to_value=high, step=0.0)]
        else:
            descriptor.integer_range = [IntegerRange(from_value=low, to_value=high, step=1)]
    descriptor.additional_constraints = CONSTRAINTS.get(name, '')
    return descriptor


def settings_with(settings: NodeSettings, changes: dict) -> NodeSettings:
    """A copy of ``settings`` with parameter values (as rclpy gives them) replaced."""
    typed = {}
    for name, value in changes.items():
        if name == 'face_indices':
            typed[name] = tuple(int(i) for i in value)
        elif name in DOUBLE_PARAMETERS:
            typed[name] = float(value)
        else:
            typed[name] = value
    return dataclasses.replace(settings, **typed)


def plan_options(settings: NodeSettings) -> PlanOptions:
    """The solver options of a settings snapshot (``torque_scale`` 0.0 -> ``'auto'``)."""
    return PlanOptions(
        friction_coefficient=settings.friction_coefficient,
        cone_edges=settings.cone_edges,
        step_size=settings.step_size,
        max_iterations=settings.max_iterations,
        max_time=settings.max_planning_time,
        torque_scale='auto' if settings.torque_scale == 0.0 else settings.torque_scale,
        method=settings.search_method,
        max_restarts=settings.max_restarts,
        seed=settings.seed,
        refine_evaluations=settings.refine_evaluations,
    )


def check_settings(settings: NodeSettings, resolve_mesh: bool = True) -> None:
    """Raise InvalidInputError, naming the parameter, unless every setting is usable.

    The mesh file's existence is not checked here (a file may appear later;
    a request for a missing file is refused then), but its URI must not be
    empty and, with ``resolve_mesh``, must resolve (a ``package://`` URI's
    package must be in the ament index).
    """
    if not (math.isfinite(settings.torque_scale) and settings.torque_scale >= 0):
        raise InvalidInputError(f'torque_scale must be 0 (auto) or a finite number > 0, got '
                                f'{settings.torque_scale!r}')
    plan_options(settings).validated()
    for name, (low, high) in LIMITS.items():
        value = getattr(settings, name)
        if not low <= value <= high:
            raise InvalidInputError(f'{name} must be in [{low}, {high}], got {value!r}')
    if not settings.frame_id:
        raise InvalidInputError('frame_id must not be empty')
    check_face_indices(settings.face_indices)
    if not settings.mesh_path.strip():
        raise InvalidInputError('mesh_path is empty: give a file path, file:// or package:// URI')
    if resolve_mesh:
        resolve_mesh_uri(settings.mesh_path)


def check_face_indices(indices: Sequence[int]) -> None:
    """Refuse 1 or 2 faces and negative indices (the range is checked against the mesh later)."""
    if 0 < len(indices) < 3:
        raise InvalidInputError(f'{len(indices)} face index(es) given: give at least 3 (one per finger), '
                                'or none for automatic faces')
    negative = [i for i in indices if i < 0]
    if negative:
        raise InvalidInputError(f'face indices must be >= 0, got {negative}')


def resolve_mesh_uri(uri: str) -> str:
    """The file path of a mesh URI: a plain path, ``file://`` or ``package://pkg/rel``.

    ``package://`` resolves through the ament index (the package's share
    directory).  Raises InvalidInputError for an empty string, another URI
    scheme, an unknown package or a URI without a file part.
    """
    if not isinstance(uri, str) or not uri.strip():
        raise InvalidInputError('mesh path is empty: give a file path, file:// or package:// URI')
    parsed = urllib.parse.urlparse(uri)
    if parsed.scheme == 'package':
        package, rel = parsed.netloc, urllib.parse.unquote(parsed.path).lstrip('/')
        if not package or not rel:
            raise InvalidInputError(f'package URI must be package://<package>/<path>, got {uri!r}')
        try:
            share = get_package_share_directory(package)
        except (PackageNotFoundError, ValueError):
            raise InvalidInputError(f'cannot resolve {uri!r}: package {package!r} not found in the ament '
                                    'index (is its install space sourced?)') from None
        return os.path.join(share, rel)
    if parsed.scheme == 'file':
        if parsed.netloc not in ('', 'localhost'):
            raise InvalidInputError(f'file URI must name a local file (file:///path), got {uri!r}')
        if not parsed.path:
            raise InvalidInputError(f'file URI has no path: {uri!r}')
        return urllib.parse.unquote(parsed.path)
    if '://' in uri:
        raise InvalidInputError(f'unsupported mesh URI scheme {parsed.scheme!r} in {uri!r}: use a path, '
                                'file:// or package://')
    return os.path.expanduser(uri)


# -- requests ---------------------------------------------------------------------------------------------

def apply_plan_request(settings: NodeSettings, request) -> NodeSettings:
    """The settings of one PlanGrasp request: its non-empty, non-zero fields override the parameters.

    A NaN ``friction_coefficient`` or ``step_size`` is not zero: it overrides
    and is then refused by :func:`check_settings`.
    """
    changes = {}
    if request.mesh_path:
        changes['mesh_path'] = request.mesh_path
    if len(request.face_indices):
        changes['face_indices'] = tuple(int(i) for i in request.face_indices)
    for name in ('friction_coefficient', 'step_size'):
        value = float(getattr(request, name))
        if value != 0.0:
            changes[name] = value
    for name in ('cone_edges', 'max_iterations'):
        value = int(getattr(request, name))
        if value != 0:
            changes[name] = value
    return dataclasses.replace(settings, **changes)


def points_to_array(points: Sequence[Point]) -> np.ndarray:
    """``geometry_msgs/Point[]`` -> ``(n, 3)`` float array (mesh frame and units)."""
    return np.array([(p.x, p.y, p.z) for p in points], dtype=float).reshape(-1, 3)


def initial_points(request) -> np.ndarray | None:
    """The request's initial points as ``(n, 3)``, or None when empty (the QP initial grasp)."""
    return points_to_array(request.initial_points) if len(request.initial_points) else None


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


def result_pose_array(result: PlanResult, frame_id: str, stamp) -> PoseArray:
    """The fingertip poses of a result (empty when it has none)."""
    poses = result.fingertip_poses
    return pose_array_msg([p.position for p in poses], [p.orientation for p in poses], frame_id, stamp)


def finite(x, default: float = 0.0) -> float:
    """``float(x)`` if finite, else ``default`` (no NaN or inf in response fields)."""
    try:
        value = float(x)
    except (TypeError, ValueError):
        return default
    return value if math.isfinite(value) else default


STATUS_CODES = {
    PlanStatus.FORM_CLOSURE: 1,
    PlanStatus.NOT_FOUND: 2,
    PlanStatus.INVALID_INPUT: 3,
    PlanStatus.INFEASIBLE: 4,
}


def termination_reason(result: PlanResult) -> str:
    """The solver's termination, with ``invalid_input`` spelled as the .srv does (``invalid_request``)."""
    return 'invalid_request' if result.termination == 'invalid_input' else result.termination


def fill_plan_response(response, result: PlanResult, frame_id: str, stamp, planning_time: float = 0.0):
    """Fill every field of a PlanGrasp response from a result; non-finite floats become 0.0.

    ``planning_time`` is the wall-clock time of the solver call as the node measured it (everything
    after the mesh was loaded: setup, search, certificates, the epsilon of the result).
    """
    response.success = bool(result.success)
    response.status = STATUS_CODES[result.status]
    response.message = result.message
    response.termination_reason = termination_reason(result)
    response.fingertip_poses = result_pose_array(result, frame_id, stamp)
    response.face_indices = [int(i) for i in result.face_indices]
    response.iterations = int(result.iterations)
    response.distance_difference = finite(result.distance_difference)
    response.distance_history = [finite(d) for d in result.distance_history]
    response.epsilon = finite(result.epsilon)
    response.torque_scale = finite(result.torque_scale)
    response.starts_used = int(result.starts_used)
    response.planning_time = finite(planning_time)
    return response


def fill_faces_response(response, faces: Iterable):
    """Fill the arrays of a ListFaces response from :class:`formclosure_ros.core.faces.Face` objects."""
    faces = list(faces)
    response.indices = [int(f.index) for f in faces]
    response.normals = [vector3_msg(f.normal) for f in faces]
    response.centroids = [point_msg(f.centroid) for f in faces]
    response.areas = [float(f.area) for f in faces]
    response.vertex_counts = [len(f.vertices) for f in faces]
    return response


# -- diagnostics ------------------------------------------------------------------------------------------

ITERATION_KEYS = ('k', 'start', 'distance_difference', 'po', 'pq', 'lp_value', 'step_size', 'qp_status',
                  'closure_status', 'form_closure')


def _text(value) -> str:
    if isinstance(value, (bool, np.bool_)):
        return 'true' if value else 'false'
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    return str(value)


def _key_values(pairs) -> list[KeyValue]:
    return [KeyValue(key=k, value=_text(v)) for k, v in pairs]


def diagnostic_array(name: str, hardware_id: str, level, message: str, pairs, stamp) -> DiagnosticArray:
    """A DiagnosticArray with one DiagnosticStatus."""
    status = DiagnosticStatus(level=level, name=name, message=message, hardware_id=hardware_id,
                              values=_key_values(pairs))
    array = DiagnosticArray(status=[status])
    array.header.stamp = stamp
    return array


def iteration_diagnostics(record: IterationRecord, iteration: int, face_indices: Sequence[int], name: str,
                          hardware_id: str, stamp) -> DiagnosticArray:
    """The OK message of one search iteration.

    ``iteration`` counts the records of this plan from 0 (over all starts and,
    for automatic faces, all face sets tried); ``k`` is the step within start
    ``start`` as the solver counts it; ``face_indices`` are the faces of the
    record's points.
    """
    pairs = [('final', False), ('iteration', iteration)]
    pairs += [(key, getattr(record, key)) for key in ITERATION_KEYS]
    pairs.append(('face_indices', [int(i) for i in face_indices]))
    message = (f'iteration {iteration} (start {record.start}, k {record.k}): |PO| - |PQ| = '
               f'{record.distance_difference:.6g}' + (', form closure' if record.form_closure else ''))
    return diagnostic_array(name, hardware_id, DiagnosticStatus.OK, message, pairs, stamp)


def result_diagnostics(result: PlanResult, name: str, hardware_id: str, stamp,
                       planning_time: float = 0.0) -> DiagnosticArray:
    """The final message of a plan: OK on form closure, WARN when none was found, ERROR when invalid."""
    if result.status is PlanStatus.FORM_CLOSURE:
        level = DiagnosticStatus.OK
    elif result.status is PlanStatus.INVALID_INPUT or result.termination == 'error':
        level = DiagnosticStatus.ERROR
    else:
        level = DiagnosticStatus.WARN
    pairs = [('final', True), ('status', result.status.value), ('termination', termination_reason(result)),
             ('iterations', result.iterations), ('history_length', len(result.history)),
             ('distance_difference', result.distance_difference), ('epsilon', result.epsilon),
             ('starts_used', result.starts_used), ('face_indices', list(map(int, result.face_indices))),
             ('planning_time', planning_time)]
    return diagnostic_array(name, hardware_id, level, result.message, pairs, stamp)


def key_values_dict(status: DiagnosticStatus) -> dict:
    """A DiagnosticStatus's KeyValues as a dict (for clients and tests)."""
    return {kv.key: kv.value for kv in status.values}
