"""The node's parameters: the library's plan options plus the node's own, from one declaration each.

Every parameter comes from an :class:`~formclosure_ros.common.options.Option`: the plan options of
:class:`~formclosure_ros.common.options.PlanOptions` and the node's own of :class:`NodeSettings` below.  From
them: the declared defaults, the descriptors (type, description, range, ``additional_constraints``) and
the check of every set (:func:`settings_with`), which is the library's own check.  On the node,
:class:`NodeParameters` declares them and keeps the checked snapshot every request reads.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import threading
from dataclasses import dataclass, field
from typing import Callable

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType,
                                SetParametersResult)
from rclpy.node import Node
from rclpy.parameter import Parameter

from formclosure_ros.common.exceptions import InvalidInputError
from formclosure_ros.common.options import (PLAN_OPTIONS, Floats, Option, PlanOptions, Strings,
                                            declared_options, markdown_table, option)
from formclosure_ros.geometry.mesh import check_scale
from formclosure_ros.ros.meshes import resolve_mesh_uri
from formclosure_ros.ros.placement import check_frame_id
from formclosure_ros.solver.planner import check_finger_count

DEFAULT_MESH_URI = 'package://formclosure_ros/meshes/example1_cube.obj'


@dataclass(frozen=True)
class NodeSettings:
    """All parameters of the node, as one immutable, checked snapshot.

    The node's own parameters are fields here; the plan options are ``plan``.  The defaults are those
    of ``config/grasp_planner.yaml`` (a test checks it).
    """

    mesh_path: str = option(
        DEFAULT_MESH_URI, 'Mesh file (STL, OBJ, PLY, OFF, ...): a path, a file:// URI or '
        'package://<package>/<path in its share directory>.', cli='`MESH` (positional)',
        allowed='not empty; a package:// URI must name a package of the ament index')
    face_indices: tuple = option(
        (), 'One face index per finger (at least 3, as ~/list_faces numbers them); empty chooses '
        'finger_count faces automatically.', cli='`--faces`', allowed='empty, or at least 3 integers >= 0')
    mesh_scale: Floats = option(
        Floats((1.0,)), "Factors of the mesh's coordinates, as a URDF <mesh scale>: one for all axes or "
        'x y z (0.001 for a mesh in millimetres); every answer is in the scaled units.',
        cli='`--mesh-scale`', low=0.0, low_open=True, allowed='1 or 3 numbers > 0')
    largest_body: bool = option(
        False, 'For a mesh of bodies that do not touch: plan on the largest (the others named in the '
        'reply) instead of refusing it.', cli='`--largest-body`')
    frame_id: str = option(
        'grasped_object', "header.frame_id of the published and returned poses (the mesh file's frame).",
        cli=None)
    max_mesh_bytes: int = option(
        64 * 2 ** 20, 'Largest mesh file read, checked before reading it (compressed files are never read).',
        unit='bytes', low=84, high=2 ** 40, cli=None)
    max_triangles: int = option(
        200_000, 'Most triangles of a mesh, checked before parsing a binary STL, after parsing other formats '
        '(it bounds the memory and the uninterruptible work of one load).', low=1,
        high=100_000_000, cli=None)
    max_pieces: int = option(
        256, 'Most separate pieces (bodies) of a mesh, counted before its clean-up, whose work is per piece: '
        'the union of a convex decomposition (V-HACD, CoACD) and the closing of its gaps; that work counts '
        'in max_planning_time and stops on cancel.', low=1, high=100_000_000, cli=None)
    mesh_directories: str = option(
        '', "Directories meshes may be read from, separated by ':' (checked on the file's real path); "
        "empty: any.", cli=None, allowed="':'-separated directories, or empty")
    mesh_cache_bytes: int = option(
        128 * 2 ** 20, 'Memory the cache of loaded meshes may hold (estimated: 350 bytes a triangle and '
        '270 bytes a face, as measured); 0 = no cache.',
        unit='bytes', low=0, high=2 ** 40, cli=None)
    grasp_database: str = option(
        '', 'Grasp database written by formclosure-batch (a folder of Parquet files): a request for '
        "automatic faces on a mesh file whose content and plan options are in it is answered from it (the "
        "message says so); read again when its files change. Empty: off.", cli=None,
        allowed='a folder, or empty')
    max_concurrent_goals: int = option(
        1, 'Goals of ~/compute_grasp planned at once; more wait in the goal queue. Read-only: set at '
        'start-up, it sizes the executor.', low=1, high=8, cli=None)
    goal_queue_size: int = option(
        4, 'Goals of ~/compute_grasp accepted while max_concurrent_goals plan, waiting in order (their '
        'feedback gives queue_position; a cancel ends one at once); a goal sent when the queue is full is '
        'rejected. Read-only: set at start-up.', low=0, high=64, cli=None)
    goal_result_timeout: float = option(
        60.0, 'How long the result of a finished ~/compute_grasp goal is kept for a client that asks for it '
        'late; the goal is forgotten after it. Read-only: set at start-up, it is the action server\'s.',
        unit='s', low=1.0, high=86400.0, cli=None)
    managed: bool = option(
        False, 'A managed (lifecycle) node: it starts unconfigured and serves only once ~/change_state has '
        'configured it (mesh and database loaded) and activated it; deactivate refuses requests (status '
        'UNAVAILABLE). false: the plain node, active from the start. Read-only: set at start-up.', cli=None)
    hand_description: str = option(
        '', "The hand that takes the grasps, as robot_description is passed: the URDF's text, a path, a "
        "file:// or a package:// URI; with it, only grasps the hand can take are returned, with its wrist "
        "pose and joint positions (fingertip spheres of radius fingertip_radius). Empty: point fingertips.",
        cli='`--hand`', allowed='URDF text, a path or URI of one, or empty')
    fingertip_links: Strings = option(
        Strings(()), "The hand's fingertip links, one per finger, in finger order (with hand_description).",
        cli='`--fingertip-links`', allowed='link names of the hand, or empty')
    fingertip_offset: Floats = option(
        Floats((0.0, 0.0, 0.0)), "Centre of each fingertip sphere in its link's frame.", unit='m',
        cli='`--fingertip-offset`', allowed='3 finite numbers')
    palm_link: str = option(
        '', "The hand's link it approaches with; empty: the URDF's root link.", cli='`--palm-link`',
        allowed='a link of the hand, or empty')
    max_frame_id_length: int = option(
        256, "Longest object_pose.header.frame_id accepted (a frame id is letters, digits, '_', '-', '.' "
        "and '/').", low=1, high=4096, cli=None)
    plan: PlanOptions = field(default_factory=PlanOptions)

    def __post_init__(self) -> None:
        for opt in NODE_OPTIONS:
            object.__setattr__(self, opt.name, opt.check(getattr(self, opt.name)))
        if self.face_indices:
            check_finger_count(len(self.face_indices))
        check_frame_id(self.frame_id, self.max_frame_id_length, 'frame_id')
        check_scale(self.mesh_scale)

    def hand(self):
        """The :class:`~formclosure_ros.hand.model.HandModel` of the hand parameters (None without
        ``hand_description``), with fingertip spheres of ``fingertip_radius``."""
        if not self.hand_description:
            if self.fingertip_links or self.palm_link:
                raise InvalidInputError('fingertip_links and palm_link need hand_description (a URDF)')
            return None
        if len(self.fingertip_offset) != 3:
            raise InvalidInputError(f'fingertip_offset must be 3 numbers, got {list(self.fingertip_offset)}')
        return _hand(self.hand_description, self.fingertip_links, tuple(self.fingertip_offset),
                     self.palm_link, _modified(self.hand_description)).with_radius(self.plan.fingertip_radius)


def _modified(description: str) -> int | None:
    """When the file a hand description names was last changed (None for the URDF's text, or no file):
    part of the cache's key, so that an edited file is read again."""
    if description.lstrip().startswith('<'):
        return None
    try:
        return os.stat(resolve_mesh_uri(description)).st_mtime_ns
    except (InvalidInputError, OSError):
        return None


@functools.lru_cache(maxsize=4)
def _hand(description: str, links: tuple, offset: tuple, palm: str, modified: int | None):
    from formclosure_ros.hand.model import HandModel   # Pinocchio: imported only with a hand
    if not links:
        raise InvalidInputError('hand_description needs fingertip_links: one link per finger, in finger '
                                'order')
    prefixes = os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
    shares = [os.path.join(p, 'share') for p in prefixes if p]
    return HandModel.load(description, links, resolve=resolve_mesh_uri, fingertip_offset=offset,
                          palm_link=palm or None, package_dirs=shares)


#: The node's own parameters, then the plan options: every parameter the node declares, in order.
NODE_OPTIONS: tuple[Option, ...] = declared_options(NodeSettings)
PARAMETERS: tuple[Option, ...] = NODE_OPTIONS + PLAN_OPTIONS
_NODE_NAMES = frozenset(o.name for o in NODE_OPTIONS)
_BY_NAME = {o.name: o for o in PARAMETERS}
PARAMETER_NAMES = frozenset(_BY_NAME)

#: Parameters set at start-up only (-p, a params file): they size the executor and choose the node's kind.
READ_ONLY = frozenset({'max_concurrent_goals', 'goal_queue_size', 'goal_result_timeout', 'managed'})

#: Names of the parameters declared as doubles (an integer given for one is accepted as a double).
DOUBLE_PARAMETERS = frozenset(o.name for o in PARAMETERS if o.type is float)
DOUBLE_ARRAY_PARAMETERS = frozenset(o.name for o in PARAMETERS if o.type is Floats)

_TYPES = {
    str: ParameterType.PARAMETER_STRING,
    float: ParameterType.PARAMETER_DOUBLE,
    int: ParameterType.PARAMETER_INTEGER,
    bool: ParameterType.PARAMETER_BOOL,
    tuple: ParameterType.PARAMETER_INTEGER_ARRAY,
    Floats: ParameterType.PARAMETER_DOUBLE_ARRAY,
    Strings: ParameterType.PARAMETER_STRING_ARRAY,
}


def parameter_defaults() -> dict:
    """Parameter name -> default value as rclpy declares it (lists for arrays)."""
    return {o.name: list(o.default) if isinstance(o.default, tuple) else o.default for o in PARAMETERS}


def parameter_descriptor(name: str) -> ParameterDescriptor:
    """The descriptor of a parameter: type, description (with its unit), range where one fits."""
    opt = _BY_NAME[name]
    description = opt.doc + (f' Unit: {opt.unit}.' if opt.unit else '')
    descriptor = ParameterDescriptor(name=name, type=_TYPES[opt.type], description=description,
                                     additional_constraints=opt.range_text(), read_only=name in READ_ONLY)
    if opt.low is not None and opt.high is not None:
        if opt.type is float:
            descriptor.floating_point_range = [FloatingPointRange(from_value=float(opt.low),
                                                                  to_value=float(opt.high), step=0.0)]
        else:
            descriptor.integer_range = [IntegerRange(from_value=int(opt.low), to_value=int(opt.high), step=1)]
    return descriptor


def settings_with(settings: NodeSettings, changes: dict) -> NodeSettings:
    """A copy of ``settings`` with parameter values (as rclpy gives them) replaced, checked.

    Raises InvalidInputError naming the first unusable parameter.
    """
    node = {k: v for k, v in changes.items() if k in _NODE_NAMES}
    plan = {k: v for k, v in changes.items() if k not in _NODE_NAMES}
    return dataclasses.replace(settings, **node, plan=PlanOptions.from_mapping(plan, base=settings.plan))


#: The array parameters whose default is empty, and their types (an empty list is declared without a value).
_EMPTY_TYPES = {'face_indices': Parameter.Type.INTEGER_ARRAY, 'fingertip_links': Parameter.Type.STRING_ARRAY}

#: Array types an empty list may arrive as (an empty list carries no element type).
EMPTY_ARRAY_TYPES = (Parameter.Type.BYTE_ARRAY, Parameter.Type.BOOL_ARRAY, Parameter.Type.DOUBLE_ARRAY,
                     Parameter.Type.STRING_ARRAY)


class NodeParameters:
    """Declares every parameter on ``node`` with its descriptor and keeps one checked snapshot of them.

    Every set, overrides at start-up (``--params-file``, ``-p``) included, is coerced (an integer for a
    double, any empty array for ``face_indices``), checked as the library checks its options, and
    refused with the reason when unusable.

    Parameters
    ----------
    node
        The node to declare them on.
    file_problems
        ``file_problems(settings, changed_names)``: what is wrong with the files and folders the changed
        parameters name (:meth:`~formclosure_ros.ros.objects.ObjectSource.file_problems`); a set at run
        time is refused with them, at start-up each is logged as a warning (requests may name a mesh).
    on_database
        Called with the new ``grasp_database`` folder when it is set (to start reading it).
    """

    def __init__(self, node: Node, file_problems: Callable[[NodeSettings, frozenset[str]], list[str]],
                 on_database: Callable[[str], object]) -> None:
        self._node = node
        self._file_problems = file_problems
        self._on_database = on_database
        self._settings = NodeSettings()
        self._lock = threading.Lock()
        self._declaring = False
        self._untyped_empty_faces = False
        node.add_pre_set_parameters_callback(self._coerce)
        node.add_on_set_parameters_callback(self._validate)
        node.add_post_set_parameters_callback(self._store)
        self._declare()

    def settings(self) -> NodeSettings:
        """One consistent snapshot of all parameters (an immutable object)."""
        with self._lock:
            return self._settings

    def _declare(self) -> None:
        self._declaring = True
        self._untyped_empty: set[str] = set()
        try:
            for name, default in parameter_defaults().items():
                descriptor = parameter_descriptor(name)
                # An empty list has no element type: declare the array's type, the value follows below.
                typed = Parameter.Type(descriptor.type) if default == [] else default
                self._node.declare_parameter(name, typed, descriptor)
        finally:
            self._declaring = False
        # No value yet, or an empty YAML list (face_indices: []), which arrives untyped: store [].
        empty = [Parameter(name, _EMPTY_TYPES[name], []) for name in sorted(self._untyped_empty)]
        if empty:
            self._node.set_parameters(empty)
        try:   # at start-up: said, and the node starts (a request is then refused with the reason)
            self.settings().hand()
        except InvalidInputError as exc:
            self._node.get_logger().warning(f'the hand parameters: {exc}')

    def _coerce(self, parameters: list[Parameter]) -> list[Parameter]:
        """``ros2 param set /grasp_planner step_size 1`` sends an integer, and ``... face_indices "[]"``
        an empty bool array."""
        return [coerced(p) for p in parameters]

    def _validate(self, parameters: list[Parameter]) -> SetParametersResult:
        """Refuse, with the reason, a set of values that would make the settings unusable."""
        changes = {p.name: p.value for p in parameters if p.name in PARAMETER_NAMES}
        for name in _EMPTY_TYPES:
            if self._declaring and name in changes and changes[name] is None:
                self._untyped_empty.add(name)
                changes[name] = ()
        try:
            candidate = settings_with(self.settings(), changes)
            if not self._declaring and candidate.hand_description and candidate.fingertip_links:
                candidate.hand()   # a hand that cannot be loaded is refused when set
        except (InvalidInputError, TypeError, ValueError) as exc:  # never let a set take the node down
            return SetParametersResult(successful=False, reason=f'{", ".join(changes)}: {exc}')
        problems = self._file_problems(candidate, frozenset(changes))
        if problems and not self._declaring:
            return SetParametersResult(successful=False, reason='; '.join(problems))
        for problem in problems:  # at start-up: said, and the node starts (a request may name another)
            self._node.get_logger().warning(problem)
        return SetParametersResult(successful=True)

    def _store(self, parameters: list[Parameter]) -> None:
        changes = {p.name: p.value for p in parameters if p.name in PARAMETER_NAMES}
        for name in _EMPTY_TYPES:
            if name in changes and changes[name] is None:
                changes[name] = ()  # the untyped empty list of a YAML file, retyped just after
        with self._lock:
            self._settings = settings_with(self._settings, changes)
        if changes.get('grasp_database'):
            self._on_database(changes['grasp_database'])  # read in the background from now


def coerced(p: Parameter) -> Parameter:
    """A parameter as a set coerces it: an integer for a double (or its array), any empty array for
    ``face_indices``."""
    if p.name in DOUBLE_PARAMETERS and p.type_ == Parameter.Type.INTEGER:
        return Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
    if p.name in DOUBLE_ARRAY_PARAMETERS and p.type_ == Parameter.Type.INTEGER_ARRAY:
        return Parameter(p.name, Parameter.Type.DOUBLE_ARRAY, [float(x) for x in p.value])
    if p.name == 'face_indices' and p.type_ in EMPTY_ARRAY_TYPES and len(p.value) == 0:
        return Parameter(p.name, Parameter.Type.INTEGER_ARRAY, [])
    if p.name == 'fingertip_links' and p.type_ in EMPTY_ARRAY_TYPES + (Parameter.Type.INTEGER_ARRAY,) \
            and len(p.value) == 0:
        return Parameter(p.name, Parameter.Type.STRING_ARRAY, [])
    return p


def readme_table() -> str:
    """The README's parameter table: every parameter, its CLI flags, type, default, range, unit, doc."""
    return markdown_table(PARAMETERS)


if __name__ == '__main__':  # python -m formclosure_ros.ros.parameters > the table for README.md
    print(readme_table(), end='')
