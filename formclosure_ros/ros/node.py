"""The ROS 2 node ``grasp_planner``: form-closure fingertip positions as a service.

Interfaces (all names relative to the node, ``~/``):

* service ``~/plan_grasp`` (``formclosure_interfaces/srv/PlanGrasp``);
* action ``~/compute_grasp`` (``formclosure_interfaces/action/ComputeGrasp``): the same request as a goal,
  feedback once per iteration, cancellable; up to ``max_concurrent_goals`` at once, more are rejected;
* service ``~/list_faces`` (``formclosure_interfaces/srv/ListFaces``);
* topic ``~/fingertip_poses`` (``geometry_msgs/PoseArray``; reliable, transient local, depth 1): the
  fingertip poses of each iteration, then the final grasp;
* topic ``~/iteration_diagnostics`` (``diagnostic_msgs/DiagnosticArray``; reliable, volatile, depth 100):
  one message per iteration (KeyValue ``final`` = ``false``), then one final message (``final`` = ``true``);
* topic ``~/markers`` (``visualization_msgs/MarkerArray``; reliable, transient local, depth 1): the
  object and the grasp of each plan, after a DELETEALL (:mod:`formclosure_ros.ros.markers`).

Frames and units (REP 103): the mesh file's frame and units (metres for a REP 103 mesh, right-handed),
stamped with the ``frame_id`` parameter; or, when a request's ``object_pose`` names a frame, that frame,
the mesh placed at the pose (:mod:`formclosure_ros.ros.placement`).  The node only translates between
messages and the solver (:mod:`formclosure_ros.ros.convert`); the solver does the planning.
"""

from __future__ import annotations

import math
import sys
import threading
import time
import traceback
import weakref

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from formclosure_interfaces.action import ComputeGrasp
from formclosure_interfaces.srv import ListFaces, PlanGrasp
from geometry_msgs.msg import PoseArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from visualization_msgs.msg import MarkerArray

from formclosure_ros.common.budget import Budget
from formclosure_ros.common.exceptions import InvalidInputError, PlanningStopped
from formclosure_ros.common.outcomes import PlanStatus
from formclosure_ros.common.result import PlanResult
from formclosure_ros.geometry.mesh import GraspObject
from formclosure_ros.planning.request import plan_grasp
from formclosure_ros.ros import convert, diagnostics, markers
from formclosure_ros.ros.database_source import DatabaseSource
from formclosure_ros.ros.memory import limit_malloc_arenas, release_free_memory
from formclosure_ros.ros.meshes import MeshCache, check_allowed, resolve_mesh_uri
from formclosure_ros.ros.parameters import (DOUBLE_PARAMETERS, PARAMETER_NAMES, NodeSettings,
                                            parameter_defaults, parameter_descriptor, settings_with)
from formclosure_ros.ros.placement import Placement
from formclosure_ros.ros.signals import ShutdownSignals
from formclosure_ros.solver import qp
from formclosure_ros.solver.planner import fingertip_pose

NODE_NAME = 'grasp_planner'
DIAGNOSTIC_NAME = 'grasp_planner: plan_grasp'

#: The last grasp stays available to late subscribers.
POSES_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: Deep enough that a subscriber keeping up sees every iteration of a plan.
DIAGNOSTICS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                             reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

#: Requests of the services and of the action's goal, cancel and result services: every request a client
#: sends is kept until it is taken (rclpy's default, the last 10, drops the rest of a burst unanswered).
REQUEST_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)

#: Vertices and triangles of an inline mesh above which the memory its message held is handed back to
#: the system once converted (``malloc_trim`` costs milliseconds; a small mesh frees little).
TRIM_ELEMENTS = 10_000

#: Executor threads besides one per goal: the service plan, list_faces, parameters, the client watch and
#: the action's goal and cancel requests.
EXECUTOR_THREADS = 4
#: Seconds between two checks that a plan's client may still be there (see ``_stop_orphaned_plans``).
CLIENT_WATCH_PERIOD = 0.25
#: Seconds an accepted goal holds its slot until it starts (a goal whose acceptance could not be sent
#: never starts: its slot is free again after this).
ACCEPT_WINDOW = 2.0
#: Seconds a goal whose cancel was accepted waits for rclpy to mark it canceling, so that it ends
#: CANCELED even when its plan ended at once.
CANCEL_STATE_WAIT = 0.2
#: Seconds the executor keeps spinning at shutdown once nothing is in flight, to send the last answers
#: (a goal's result goes out in a task after its execute callback).
ANSWER_GRACE = 0.15
#: Seconds the plans in flight get to answer at shutdown (they are cancelled first), and then the
#: executor's threads to finish.
SHUTDOWN_TIMEOUT = 1.0
EMPTY_ARRAY_TYPES = (Parameter.Type.BYTE_ARRAY, Parameter.Type.BOOL_ARRAY, Parameter.Type.DOUBLE_ARRAY,
                     Parameter.Type.STRING_ARRAY)


class GraspPlannerNode(Node):
    """The ``grasp_planner`` node (see the module docstring for its interfaces).

    Keyword arguments go to :class:`rclpy.node.Node` (e.g. ``context``, ``parameter_overrides``).
    """

    def __init__(self, **kwargs) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self.meshes = MeshCache()
        # The plans in flight: shutdown cancels them all (cancel_plans), the client watch those whose
        # clients have all gone.
        self._in_flight: set[_InFlight] = set()
        self._stopping = False
        self._in_flight_lock = threading.RLock()  # RLock: the signal handler takes it on the main thread
        # Fingertip orientation of each face of each cached object: {GraspObject: {face index: xyzw}}.
        self.face_orientations: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
        self._settings = NodeSettings()
        self._settings_lock = threading.Lock()
        self._grasp_database: DatabaseSource | None = None
        self._declaring = False
        self._untyped_empty_faces = False
        self.add_pre_set_parameters_callback(self._coerce_parameters)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._store_parameters)
        self._declare_parameters()

        self._poses_pub = self.create_publisher(PoseArray, '~/fingertip_poses', POSES_QOS)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, '~/iteration_diagnostics',
                                                      DIAGNOSTICS_QOS)
        self._markers_pub = self.create_publisher(MarkerArray, '~/markers', POSES_QOS)
        # Own groups: a long plan does not hold up list_faces nor the parameter services.
        self._plan_group = MutuallyExclusiveCallbackGroup()
        self._faces_group = MutuallyExclusiveCallbackGroup()
        plan_service = self.create_service(PlanGrasp, '~/plan_grasp', self._on_plan_grasp,
                                           qos_profile=REQUEST_QOS, callback_group=self._plan_group)
        self.create_service(ListFaces, '~/list_faces', self._on_list_faces, qos_profile=REQUEST_QOS,
                            callback_group=self._faces_group)
        # The DDS topic a client writes its requests on (the rmw's name mangling, the same in Fast DDS
        # and Cyclone DDS): each client of ~/plan_grasp is one writer of it.
        self._request_topic = f'rq{plan_service.service_name}Request'
        watch_group = MutuallyExclusiveCallbackGroup()
        self.create_timer(CLIENT_WATCH_PERIOD, self._stop_orphaned_plans, callback_group=watch_group)
        self._pending_markers = None  # the latest plan's markers while nobody subscribes (one object kept)
        self._markers_lock = threading.Lock()
        self.create_timer(CLIENT_WATCH_PERIOD, self._markers_for_late, callback_group=watch_group)
        # Goals: reentrant, so that a cancel request is taken while its goal plans.  The capacity is the
        # parameter at start-up (the executor's threads are sized for it; the parameter is read-only).
        self.goal_capacity = self.settings().max_concurrent_goals
        self._goals: dict[bytes, _InFlight] = {}  # accepted goals, until their result is set
        self._accepting: list[float] = []  # goals accepted, not yet handed over (monotonic times)
        self._action = ActionServer(self, ComputeGrasp, '~/compute_grasp', self._execute_goal,
                                    goal_callback=self._on_goal, cancel_callback=self._on_cancel,
                                    handle_accepted_callback=self._on_accepted,
                                    callback_group=ReentrantCallbackGroup(),
                                    goal_service_qos_profile=REQUEST_QOS,
                                    result_service_qos_profile=REQUEST_QOS,
                                    cancel_service_qos_profile=REQUEST_QOS,
                                    feedback_pub_qos_profile=DIAGNOSTICS_QOS,
                                    result_timeout=self.settings().goal_result_timeout)
        self.get_logger().info(f'ready: mesh {self.settings().mesh_path}, faces '
                               f'{list(self.settings().face_indices) or "automatic"}')

    # -- parameters ------------------------------------------------------------------------------------
    def _declare_parameters(self) -> None:
        """Declare every parameter with its descriptor; overrides (--params-file, -p) are validated too."""
        self._declaring = True
        self._untyped_empty_faces = False
        try:
            for name, default in parameter_defaults().items():
                descriptor = parameter_descriptor(name)
                # An empty list has no element type: declare the array's type, the value follows below.
                typed = Parameter.Type(descriptor.type) if default == [] else default
                self.declare_parameter(name, typed, descriptor)
        finally:
            self._declaring = False
        if self._untyped_empty_faces:
            # No value yet, or an empty YAML list (face_indices: []), which arrives untyped: store [].
            self.set_parameters([Parameter('face_indices', Parameter.Type.INTEGER_ARRAY, [])])

    def settings(self) -> NodeSettings:
        """One consistent snapshot of all parameters (an immutable object)."""
        with self._settings_lock:
            return self._settings

    def _coerce_parameters(self, parameters: list[Parameter]) -> list[Parameter]:
        """Accept an integer for a double parameter and any empty array for ``face_indices``.

        ``ros2 param set /grasp_planner step_size 1`` sends an integer, and ``... face_indices "[]"`` an
        empty bool array (an empty list carries no element type).
        """
        return [self._coerced(p) for p in parameters]

    @staticmethod
    def _coerced(p: Parameter) -> Parameter:
        if p.name in DOUBLE_PARAMETERS and p.type_ == Parameter.Type.INTEGER:
            return Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
        if p.name == 'face_indices' and p.type_ in EMPTY_ARRAY_TYPES and len(p.value) == 0:
            return Parameter(p.name, Parameter.Type.INTEGER_ARRAY, [])
        return p

    def _validate_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """Refuse, with the reason, a set of values that would make the settings unusable."""
        changes = {p.name: p.value for p in parameters if p.name in PARAMETER_NAMES}
        if self._declaring and changes.get('face_indices', ()) is None:
            self._untyped_empty_faces = True
            changes['face_indices'] = ()
        try:
            candidate = settings_with(self.settings(), changes)
            # At start-up an unresolvable mesh_path is reported, not fatal: requests may name a mesh.
            if 'mesh_path' in changes:
                if self._declaring:
                    self._warn_unresolvable(candidate.mesh_path)
                else:
                    resolve_mesh_uri(candidate.mesh_path)
        except (InvalidInputError, TypeError, ValueError) as exc:  # never let a set take the node down
            return SetParametersResult(successful=False, reason=f'{", ".join(changes)}: {exc}')
        return SetParametersResult(successful=True)

    def _warn_unresolvable(self, uri: str) -> None:
        try:
            resolve_mesh_uri(uri)
        except InvalidInputError as exc:
            self.get_logger().warning(f'mesh_path: {exc}')

    def _store_parameters(self, parameters: list[Parameter]) -> None:
        changes = {p.name: p.value for p in parameters if p.name in PARAMETER_NAMES}
        if changes.get('face_indices', ()) is None:
            changes['face_indices'] = ()  # the untyped empty list of a YAML file, retyped just after
        with self._settings_lock:
            self._settings = settings_with(self._settings, changes)
        if changes.get('grasp_database'):
            self._database(changes['grasp_database'])  # read in the background from now, not on first use

    # -- services --------------------------------------------------------------------------------------
    def _on_plan_grasp(self, request: PlanGrasp.Request, response: PlanGrasp.Response) -> PlanGrasp.Response:
        return self._serve(request, _InFlight(self._plan_clients())).fill(response)

    def _serve(self, request, in_flight: '_InFlight', feedback=None, goal_handle=None) -> '_Answer':
        """Plan one request (a PlanGrasp request or a ComputeGrasp goal) and publish its outcome."""
        settings = self.settings()
        hardware_id = request.mesh_path or settings.mesh_path
        placement = Placement(settings.frame_id)
        obj = None
        started = time.perf_counter()  # the time limit covers loading the mesh too
        with self._in_flight_lock:
            self._in_flight.add(in_flight)
            if self._stopping:  # came in as the node stops: answered at once, cancelled
                in_flight.cancel.set()
        try:
            settings = convert.apply_plan_request(settings, request)
            placement = Placement.of_request(request.object_pose, settings.frame_id,
                                             settings.max_frame_id_length)
            inline = convert.has_inline_mesh(request)
            budget = Budget(settings.plan.max_planning_time, in_flight.cancel, started)  # plan_grasp's
            hardware_id, obj = self._object_of(request, inline, settings, budget)
            initial_points = convert.initial_points(request, placement)
            result = None
            if settings.grasp_database and not settings.face_indices and initial_points is None \
                    and not inline:
                database = self._database(settings.grasp_database)
                result = database.answer(hardware_id, obj, settings.plan, budget)
            if result is None:
                publisher = _IterationPublisher(self, obj, placement, settings.plan.fingertip_radius,
                                                hardware_id, in_flight.cancel, feedback, goal_handle)
                result = plan_grasp(obj, settings.face_indices, settings.plan, initial_points=initial_points,
                                    budget=budget, callback=publisher, on_grasp=publisher.found)
        except InvalidInputError as exc:
            result = PlanResult.invalid(' '.join(str(exc).split()))
        except PlanningStopped as exc:  # the mesh's clean-up, cancelled or out of time: nothing planned
            result = PlanResult(PlanStatus.NOT_FOUND, str(exc), exc.termination)
        except Exception as exc:  # never let a request take the executor down
            result = PlanResult.internal_error(self._internal_error('plan_grasp', exc))
        finally:
            planning_time = time.perf_counter() - started
            with self._in_flight_lock:
                self._in_flight.discard(in_flight)
        if not self._stopping:  # shutting down: nothing more is published
            if in_flight.orphaned:
                self.get_logger().info('plan_grasp: stopped, every client that could have sent the request '
                                       'has gone')
            stamp = self._now()
            poses = convert.result_pose_array(result, placement, stamp)  # published and answered: one message
            self._publish_result(result, placement, hardware_id, planning_time, obj, settings, stamp, poses)
            self._log_outcome(result)
            return _Answer(result, placement, stamp, planning_time, poses)
        return _Answer(result, placement, self._now(), planning_time)

    def _database(self, path: str) -> DatabaseSource:
        """The grasp database at ``path`` (a new source when the parameter names another folder)."""
        with self._settings_lock:
            if self._grasp_database is None or self._grasp_database.path != path:
                if self._grasp_database is not None:
                    self._grasp_database.close(timeout=0)  # its reader stops between two slices
                self._grasp_database = DatabaseSource(path, warn=self.get_logger().warning)
                self._grasp_database.refresh()
            return self._grasp_database

    def _object_of(self, request, inline: bool, settings: NodeSettings,
                   budget: Budget) -> tuple[str, GraspObject]:
        """The request's object and how diagnostics name it: its ``inline`` mesh, or the mesh file."""
        if not inline:
            return self._load(settings.mesh_path, settings, budget)
        large = len(request.mesh.vertices) + len(request.mesh.triangles) > TRIM_ELEMENTS
        loads = self.meshes.loads
        try:
            vertices, triangles = convert.mesh_arrays(request.mesh, settings.max_triangles)
            # A goal's request lives as long as its result (goal_result_timeout): its mesh, one Python
            # object a point, goes now.
            request.mesh.vertices, request.mesh.triangles = [], []
            self.meshes.capacity_bytes = settings.mesh_cache_bytes
            return 'inline mesh', self.meshes.get_inline(vertices, triangles, settings.max_triangles,
                                                         max_pieces=settings.max_pieces, budget=budget)
        finally:
            request.mesh.vertices, request.mesh.triangles = [], []
            if large and self.meshes.loads == loads:  # the memory it held back to the system (a load
                release_free_memory()                 # by the cache has done so already)

    # -- action ----------------------------------------------------------------------------------------
    def goals_in_flight(self) -> int:
        """Goals accepted whose result is not set yet."""
        with self._in_flight_lock:
            return len(self._goals)

    def _on_goal(self, goal_request) -> GoalResponse:
        """Accept a goal while fewer than ``max_concurrent_goals`` are accepted and unfinished; reject it
        otherwise (the client may send it again)."""
        limit = self.goal_capacity
        with self._in_flight_lock:
            now = time.monotonic()
            self._accepting = [t for t in self._accepting if now - t < ACCEPT_WINDOW]
            busy = len(self._goals) + len(self._accepting)
            if self._stopping or busy >= limit:
                self.get_logger().info(f'compute_grasp: goal rejected, {busy} of max_concurrent_goals = '
                                       f'{limit} running')
                return GoalResponse.REJECT
            self._accepting.append(now)
        return GoalResponse.ACCEPT

    def _on_accepted(self, goal_handle) -> None:
        """Register an accepted goal (so that a cancel finds it), then start it."""
        with self._in_flight_lock:
            if self._accepting:
                self._accepting.pop(0)
            self._goals[bytes(goal_handle.goal_id.uuid)] = _InFlight(watched=False)
        goal_handle.execute()

    def _on_cancel(self, goal_handle) -> CancelResponse:
        """Accept every cancel request: the goal's search stops within an iteration."""
        with self._in_flight_lock:
            in_flight = self._goals.get(bytes(goal_handle.goal_id.uuid))
        if in_flight is not None:
            in_flight.cancel_requested = True
            in_flight.cancel.set()
        return CancelResponse.ACCEPT

    def _execute_goal(self, goal_handle) -> ComputeGrasp.Result:
        """Plan a goal with feedback; succeeded (form closure), canceled (on request) or aborted."""
        key = bytes(goal_handle.goal_id.uuid)
        with self._in_flight_lock:
            in_flight = self._goals.setdefault(key, _InFlight(watched=False))
            if self._stopping:
                in_flight.cancel.set()
        try:
            answer = self._serve(goal_handle.request, in_flight, feedback=goal_handle.publish_feedback,
                                 goal_handle=goal_handle)
            if in_flight.cancel_requested:  # rclpy marks the goal canceling just after our callback
                end = time.monotonic() + CANCEL_STATE_WAIT
                while not goal_handle.is_cancel_requested and time.monotonic() < end:
                    time.sleep(0.005)
            return self._finish_goal(goal_handle, answer)
        finally:
            with self._in_flight_lock:
                self._goals.pop(key, None)

    def _finish_goal(self, goal_handle, answer: '_Answer') -> ComputeGrasp.Result:
        result = answer.fill(ComputeGrasp.Result())
        try:
            if goal_handle.is_cancel_requested:
                goal_handle.canceled()
            elif answer.result.success:
                goal_handle.succeed()
            else:
                goal_handle.abort()
        except Exception:  # the node is being destroyed or the context shut down: the goal is abandoned
            if not self._stopping and rclpy.ok(context=self.context):
                raise
        return result

    def _on_list_faces(self, request: ListFaces.Request, response: ListFaces.Response) -> ListFaces.Response:
        uri = request.mesh_path or self.settings().mesh_path
        in_flight = _InFlight(watched=False)  # shutdown's cancel reaches the mesh's clean-up too
        with self._in_flight_lock:
            self._in_flight.add(in_flight)
            if self._stopping:
                in_flight.cancel.set()
        try:
            _, obj = self._load(uri, self.settings(), Budget(math.inf, in_flight.cancel))
        except (InvalidInputError, PlanningStopped) as exc:
            response.success, response.message = False, ' '.join(str(exc).split())
            return response
        except Exception as exc:
            response.success, response.message = False, self._internal_error('list_faces', exc)
            return response
        finally:
            with self._in_flight_lock:
                self._in_flight.discard(in_flight)
        convert.fill_faces_response(response, obj)
        response.success, response.message = True, f'{uri}: {obj.summary()}'
        return response

    def _load(self, uri: str, settings: NodeSettings,
              budget: Budget | None = None) -> tuple[str, GraspObject]:
        """The file path of a mesh URI and its object, within the loading limits (and ``budget``, a
        request's); the messages name the URI as the request gave it, not the path it resolved to (no
        install paths in answers)."""
        path = resolve_mesh_uri(uri)
        check_allowed(path, uri, settings.mesh_directories)
        self.meshes.capacity_bytes = settings.mesh_cache_bytes
        try:
            return path, self.meshes.get(path, max_bytes=settings.max_mesh_bytes,
                                         max_triangles=settings.max_triangles,
                                         max_pieces=settings.max_pieces, budget=budget)
        except InvalidInputError as exc:
            raise InvalidInputError(str(exc).replace(path, uri)) from None

    def _internal_error(self, service: str, exc: Exception) -> str:
        """Log an unexpected exception with its traceback; return the text for the response."""
        self.get_logger().error(f'{service} failed unexpectedly:\n{traceback.format_exc()}')
        return f'internal error ({type(exc).__name__}): {exc}'

    # -- planning --------------------------------------------------------------------------------------
    def plans_in_flight(self) -> int:
        """Plans running now."""
        with self._in_flight_lock:
            return len(self._in_flight)

    def cancel_plans(self) -> int:
        """Stop every plan in flight within an iteration (on shutdown); returns how many there were."""
        with self._in_flight_lock:
            self._stopping = True
            plans = self._in_flight | set(self._goals.values())  # goals registered, not yet planning too
            for plan in plans:
                plan.cancel.set()
            return len(plans)

    def destroy_node(self) -> None:
        """Cancel the plans in flight (they answer within an iteration), then destroy the node and its
        action server (which rclpy's destroy_node leaves)."""
        self.cancel_plans()
        if self._grasp_database is not None:
            self._grasp_database.close(SHUTDOWN_TIMEOUT)
        if self._action is not None:
            self._action.destroy()
            self._action = None
        super().destroy_node()

    def _plan_clients(self) -> frozenset[bytes]:
        """The endpoint ids of the clients of ``~/plan_grasp`` now (empty if the graph does not say)."""
        try:
            writers = self.get_publishers_info_by_topic(self._request_topic, no_mangle=True)
        except Exception:  # noqa: BLE001 - no graph information: nothing is watched, nothing stopped
            return frozenset()
        return frozenset(bytes(w.endpoint_gid) for w in writers)

    def _stop_orphaned_plans(self) -> None:
        """Cancel each plan none of whose possible senders is still a client.

        A service callback is not told which client sent its request, but the sender was among the
        clients present when the request was taken; once all of those are gone, nobody can receive the
        answer.  With other clients that stay, a plan whose own client left runs to its end.
        """
        with self._in_flight_lock:
            watched = [p for p in self._in_flight if p.watched and not p.cancel.is_set()
                       and (p.clients or not p.settled)]
        if not watched:
            return
        present = self._plan_clients()
        for plan in watched:
            if not plan.settled:
                # The graph may learn of a new client after its first request: the clients of the first
                # check count as possible senders too.  Still none: no information, never stopped.
                plan.clients |= present
                plan.settled = True
            elif not plan.clients & present:
                plan.orphaned = True
                plan.cancel.set()

    def _log_outcome(self, result: PlanResult) -> None:
        # A success is logged at debug level only: an INFO line costs ~0.7 ms of a ~10 ms round trip.
        text = f'plan_grasp: {result.status}: {result.message}'
        if result.status is PlanStatus.FORM_CLOSURE:
            self.get_logger().debug(text)
        elif result.status is PlanStatus.INVALID_INPUT:
            self.get_logger().warning(text)
        else:
            self.get_logger().info(text)

    def _publish_result(self, result: PlanResult, placement: Placement, hardware_id: str,
                        planning_time: float, obj: GraspObject | None, settings: NodeSettings, stamp,
                        poses: PoseArray) -> None:
        if result.fingertip_poses:
            self._poses_pub.publish(poses)
        if self._diagnostics_pub.get_subscription_count() > 0:  # volatile: nobody would get it
            self._diagnostics_pub.publish(diagnostics.result_diagnostics(result, DIAGNOSTIC_NAME, hardware_id,
                                                                         stamp, planning_time))
        # The markers cost about 1.5 ms: built by the executor after the answer is sent, and only for a
        # subscriber; without one they wait (the latest plan's) until one comes (see _markers_for_late).
        markers_of_plan = (obj, result, placement, stamp, settings.plan)
        executor = self.executor
        with self._markers_lock:
            if self._markers_pub.get_subscription_count() == 0:
                self._pending_markers = markers_of_plan
                return
            self._pending_markers = None
        if executor is None:
            self._publish_markers(*markers_of_plan)
        else:
            executor.create_task(self._publish_markers, *markers_of_plan)

    def _markers_for_late(self) -> None:
        """Publish the latest plan's markers once a subscriber has come (transient local then keeps
        them for later ones)."""
        with self._markers_lock:
            pending = self._pending_markers
            if pending is None or self._markers_pub.get_subscription_count() == 0:
                return
            self._pending_markers = None
        self._publish_markers(*pending)

    def _publish_markers(self, obj, result: PlanResult, placement: Placement, stamp, plan) -> None:
        if self._stopping:
            return
        try:
            self._markers_pub.publish(markers.plan_markers(obj, result, placement, stamp,
                                                           plan.friction_coefficient, plan.cone_edges,
                                                           plan.fingertip_radius))
        except Exception:  # the context is shutting down
            if rclpy.ok(context=self.context):
                raise

    def _now(self):
        return self.get_clock().now().to_msg()


class _InFlight:
    """A plan being served: its cancel flag and the clients that could have sent it."""

    __slots__ = ('cancel', 'clients', 'orphaned', 'settled', 'watched', 'cancel_requested')

    def __init__(self, clients: frozenset[bytes] = frozenset(), watched: bool = True) -> None:
        self.cancel = threading.Event()
        self.clients = clients  # the service clients that may have sent it
        self.watched = watched  # False for a goal: its action client cancels it itself
        self.orphaned = False
        self.settled = False  # the clients of the first watch check were added
        self.cancel_requested = False  # a goal's client asked to cancel it


class _Answer:
    """A request's outcome, ready to fill a PlanGrasp response or a ComputeGrasp result."""

    __slots__ = ('result', 'placement', 'stamp', 'planning_time', 'poses')

    def __init__(self, result: PlanResult, placement: Placement, stamp, planning_time: float,
                 poses: PoseArray | None = None) -> None:
        self.result, self.placement, self.stamp, self.planning_time = result, placement, stamp, planning_time
        self.poses = poses

    def fill(self, message):
        return convert.fill_plan_response(message, self.result, self.placement, self.stamp,
                                          self.planning_time, self.poses)


class _IterationPublisher:
    """The solver's per-iteration callback: one PoseArray and one DiagnosticArray per record, and the
    goal's feedback when the request is a goal."""

    def __init__(self, node: GraspPlannerNode, obj: GraspObject, placement: Placement, radius: float,
                 hardware_id: str, cancel: threading.Event, feedback=None, goal_handle=None) -> None:
        self.node, self.obj, self.placement, self.radius = node, obj, placement, radius
        self.hardware_id, self.cancel, self.feedback = hardware_id, cancel, feedback
        self.goal_handle = goal_handle
        self.count = 0
        self.best_epsilon = 0.0
        self._orientations = node.face_orientations.setdefault(obj, {})

    def found(self, result: PlanResult) -> None:
        """A form-closure grasp was found (its epsilon is the feedback's best so far)."""
        self.best_epsilon = max(self.best_epsilon, float(result.epsilon))

    def __call__(self, record) -> None:
        if self.goal_handle is not None and self.goal_handle.is_cancel_requested:
            self.cancel.set()  # a cancel that came before the goal was registered
        if self.cancel.is_set():
            return
        node = self.node
        # Messages only for readers: the poses topic keeps the final result for late ones anyway, and
        # the diagnostics are volatile (0.3 ms a record otherwise).
        to_poses = node._poses_pub.get_subscription_count() > 0
        to_diagnostics = node._diagnostics_pub.get_subscription_count() > 0
        stamp = node._now()
        try:
            if to_poses or self.feedback is not None:
                poses = self._poses(record, stamp)
                if to_poses:
                    node._poses_pub.publish(poses)
            if to_diagnostics:
                node._diagnostics_pub.publish(diagnostics.iteration_diagnostics(
                    record, self.count, DIAGNOSTIC_NAME, self.hardware_id, stamp))
            if self.feedback is not None:
                self.feedback(convert.feedback_msg(record, self.best_epsilon, poses))
        except Exception:  # the context is shutting down (SIGINT): stop the plan, print nothing
            if rclpy.ok(context=self.node.context):
                raise
            self.cancel.set()
        self.count += 1

    def _poses(self, record, stamp) -> PoseArray:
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


def main(args=None) -> int:
    """Run the node until SIGINT / SIGTERM (console script ``grasp_planner_node``).

    The node handles the two signals itself: it cancels the plans in flight (each stops within an
    iteration), answers their requests (status NOT_FOUND, termination ``cancelled``, or the grasp found so
    far), then shuts down, within :data:`SHUTDOWN_TIMEOUT` seconds, and exits 0.
    """
    limit_malloc_arenas()  # before the executor's threads start
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    node = None
    executor = None

    def on_signal(signum, frame):
        stop.set()
        if node is not None:
            node.cancel_plans()

    signals = ShutdownSignals(on_signal, borrowed=qp.SOLVE_LOCK)
    try:
        node = GraspPlannerNode()
        executor = MultiThreadedExecutor(num_threads=EXECUTOR_THREADS + node.goal_capacity)
        executor.add_node(node)
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)  # the signal handler runs between two waits
            if signals.keep():
                node.get_logger().warning('a library had replaced the SIGINT/SIGTERM handler: installed '
                                          'again')
        end = time.monotonic() + SHUTDOWN_TIMEOUT
        while (node.plans_in_flight() or node.goals_in_flight()) and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.02)  # let them answer
        end = min(end, time.monotonic() + ANSWER_GRACE)
        while time.monotonic() < end:  # the answers still queued in the executor go out
            executor.spin_once(timeout_sec=0.02)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (InvalidParameterValueException, InvalidParameterTypeException) as exc:
        print(f'{NODE_NAME}: error: {exc}', file=sys.stderr)
        return 1
    finally:
        if executor is not None:
            executor.shutdown(timeout_sec=SHUTDOWN_TIMEOUT)  # waits for the answers being sent
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        signals.restore()
    return 0


if __name__ == '__main__':
    sys.exit(main())
