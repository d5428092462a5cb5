"""The ROS 2 node ``grasp_planner``: form-closure fingertip positions as a service.

Interfaces (all names relative to the node, ``~/``):

* service ``~/plan_grasp`` (``formclosure_interfaces/srv/PlanGrasp``);
* action ``~/compute_grasp`` (``formclosure_interfaces/action/ComputeGrasp``): the same request as a goal,
  feedback once per iteration, cancellable; up to ``max_concurrent_goals`` at once, up to
  ``goal_queue_size`` more waiting (feedback gives their place), more are rejected
  (:mod:`formclosure_ros.ros.goals`);
* service ``~/list_faces`` (``formclosure_interfaces/srv/ListFaces``);
* with ``managed`` true, the standard lifecycle services (``~/change_state``, ``~/get_state``, ...) and
  ``~/transition_event``: the node starts unconfigured; ``configure`` loads the mesh and opens the grasp
  database, ``activate`` serves, ``deactivate`` stops the plans in flight and answers every request
  ``UNAVAILABLE``, ``cleanup`` releases the mesh cache and the database, ``shutdown`` ends the process;
* topic ``~/fingertip_poses`` (``geometry_msgs/PoseArray``; reliable, transient local, depth 1): the
  fingertip poses of each iteration, then the final grasp (:mod:`formclosure_ros.ros.publishers`);
* topic ``~/iteration_diagnostics`` (``diagnostic_msgs/DiagnosticArray``; reliable, volatile, depth 100):
  one message per iteration (KeyValue ``final`` = ``false``), then one final message (``final`` = ``true``);
* topic ``~/markers`` (``visualization_msgs/MarkerArray``; reliable, transient local, depth 1): the
  object and the grasp of each plan, after a DELETEALL (:mod:`formclosure_ros.ros.markers`).

Frames and units (REP 103): the mesh file's frame and units (metres for a REP 103 mesh, right-handed),
stamped with the ``frame_id`` parameter; or, when a request's ``object_pose`` names a frame, that frame,
the mesh placed at the pose (:mod:`formclosure_ros.ros.placement`).  The node only translates between
messages and the solver (:mod:`formclosure_ros.ros.convert`); the solver does the planning.

The node wires parts that each have one job: its parameters (:class:`~formclosure_ros.ros.parameters.
NodeParameters`), the objects of requests (:mod:`formclosure_ros.ros.objects`), the plans in flight
(:mod:`formclosure_ros.ros.plans`), the goals, the client watch (:mod:`formclosure_ros.ros.client_watch`)
and the publishers.
"""

from __future__ import annotations

import functools
import math
import sys
import threading
import time
import traceback

import rclpy
from formclosure_interfaces.action import ComputeGrasp
from formclosure_interfaces.srv import ListFaces, PlanGrasp
from rclpy.action import ActionServer
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.lifecycle import LifecycleNodeMixin, LifecycleState, TransitionCallbackReturn
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from formclosure_ros.catalogue.grasp_rows import load_key
from formclosure_ros.common.budget import Budget
from formclosure_ros.common.exceptions import InvalidInputError, PlanningStopped
from formclosure_ros.common.outcomes import PlanStatus
from formclosure_ros.common.result import PlanResult
from formclosure_ros.planning.request import plan_grasp
from formclosure_ros.ros import convert
from formclosure_ros.ros.client_watch import CLIENT_WATCH_PERIOD, ClientWatch
from formclosure_ros.ros.convert import Answer
from formclosure_ros.ros.goals import Goals
from formclosure_ros.ros.memory import limit_malloc_arenas
from formclosure_ros.ros.meshes import MeshCache
from formclosure_ros.ros.objects import ObjectSource
from formclosure_ros.ros.parameters import NodeParameters, NodeSettings, settings_with
from formclosure_ros.ros.placement import Placement
from formclosure_ros.ros.plans import Plan, PlanRegister
from formclosure_ros.ros.publishers import DIAGNOSTICS_QOS, Publishers
from formclosure_ros.ros.signals import ShutdownSignals
from formclosure_ros.solver import qp

NODE_NAME = 'grasp_planner'

#: Requests of the services and of the action's goal, cancel and result services: every request a client
#: sends is kept until it is taken (rclpy's default, the last 10, drops the rest of a burst unanswered).
REQUEST_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)

#: Executor threads besides one per goal: the service plan, list_faces, parameters, the client watch,
#: the action's goal and cancel requests, and the lifecycle services.
EXECUTOR_THREADS = 5
#: Seconds the executor keeps spinning at shutdown once nothing is in flight, to send the last answers
#: (a goal's result goes out in a task after its execute callback).
ANSWER_GRACE = 0.15
#: Seconds the plans in flight get to answer at shutdown (they are cancelled first), and then the
#: executor's threads to finish.
SHUTDOWN_TIMEOUT = 1.0


class NodeInactiveError(Exception):
    """A request came while the managed node was not active."""


def _said(transition):
    """A lifecycle transition whose unexpected exception is logged with its traceback (then ERROR, as
    rclpy would answer it; FAILURE from ``on_error``)."""
    @functools.wraps(transition)
    def logged(node, state):
        try:
            return transition(node, state)
        except Exception:
            node.get_logger().error(f'{transition.__name__} failed unexpectedly:\n{traceback.format_exc()}')
            return TransitionCallbackReturn.FAILURE if transition.__name__ == 'on_error' else \
                TransitionCallbackReturn.ERROR
    return logged


class GraspPlannerNode(LifecycleNodeMixin, Node):
    """The ``grasp_planner`` node (see the module docstring for its interfaces).

    A lifecycle node in both kinds: with ``managed`` false it configures and activates itself at once and
    offers no lifecycle services (the plain node); with ``managed`` true a lifecycle manager drives it.
    Keyword arguments go to :class:`rclpy.node.Node` (e.g. ``context``, ``parameter_overrides``).
    """

    def __init__(self, **kwargs) -> None:
        Node.__init__(self, NODE_NAME, **kwargs)
        self.plans = PlanRegister()
        self.objects = ObjectSource(warn=self.get_logger().warning, inform=self.get_logger().info)
        self._configured = False  # the grasp database is read only once configured
        self._active = False  # requests are planned only while active (under plans.lock)
        self.finalized = False  # the shutdown transition ran: main() ends
        self.parameters = NodeParameters(self, file_problems=ObjectSource.file_problems,
                                         on_database=self._on_database)
        self.topics = Publishers(self, self.plans)
        # Own groups: a long plan does not hold up list_faces nor the parameter services.
        plan_service = self.create_service(PlanGrasp, '~/plan_grasp', self._on_plan_grasp,
                                           qos_profile=REQUEST_QOS,
                                           callback_group=MutuallyExclusiveCallbackGroup())
        self.create_service(ListFaces, '~/list_faces', self._on_list_faces, qos_profile=REQUEST_QOS,
                            callback_group=MutuallyExclusiveCallbackGroup())
        self.client_watch = ClientWatch(self, plan_service.service_name, self.plans)
        watch_group = MutuallyExclusiveCallbackGroup()
        self.create_timer(CLIENT_WATCH_PERIOD, self.client_watch.check, callback_group=watch_group)
        self.create_timer(CLIENT_WATCH_PERIOD, self.topics.markers_for_late, callback_group=watch_group)
        # Goals: reentrant, so that a cancel request is taken while its goal plans.  The capacity is the
        # parameter at start-up (the executor's threads are sized for it; the parameter is read-only).
        settings = self.settings()
        self.goals = Goals(settings.max_concurrent_goals, settings.goal_queue_size, self.plans, self._serve,
                           self._unplanned, self.get_logger(), self.context)
        self._action = ActionServer(self, ComputeGrasp, '~/compute_grasp', self.goals.execute,
                                    goal_callback=self.goals.on_goal, cancel_callback=self.goals.on_cancel,
                                    handle_accepted_callback=self.goals.on_accepted,
                                    callback_group=ReentrantCallbackGroup(),
                                    goal_service_qos_profile=REQUEST_QOS,
                                    result_service_qos_profile=REQUEST_QOS,
                                    cancel_service_qos_profile=REQUEST_QOS,
                                    feedback_pub_qos_profile=DIAGNOSTICS_QOS,
                                    result_timeout=settings.goal_result_timeout)
        self.managed = settings.managed
        LifecycleNodeMixin.__init__(self, enable_communication_interface=self.managed,
                                    callback_group=MutuallyExclusiveCallbackGroup())
        if self.managed:
            self.get_logger().info('unconfigured: a managed node, waiting for configure and activate on '
                                   '~/change_state')
        elif self.trigger_configure() is not TransitionCallbackReturn.SUCCESS or \
                self.trigger_activate() is not TransitionCallbackReturn.SUCCESS:
            raise RuntimeError(f'{NODE_NAME}: the plain node could not configure and activate itself '
                               '(the reason is logged)')

    @property
    def lifecycle_state(self) -> str:
        """The label of the lifecycle state (``unconfigured``, ``inactive``, ``active``, ``finalized``, or a
        transition's)."""
        return self._state_machine.current_state[1]

    # -- lifecycle transitions (rclpy turns an exception into ERROR without a word: _said logs it) --------
    @_said
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Load the mesh and open the grasp database (a managed node: a failure stays unconfigured)."""
        settings = self.settings()
        if self.managed:
            try:
                with self.plans.serving(Plan(watched=False)) as plan:  # shutdown stops a long load
                    self.objects.load(settings.mesh_path, settings, Budget(math.inf, plan.cancel))
            except (InvalidInputError, PlanningStopped) as exc:
                self.get_logger().error(f'configure failed: mesh_path {settings.mesh_path}: '
                                        f'{" ".join(str(exc).split())}')
                return TransitionCallbackReturn.FAILURE
        self._configured = True
        if settings.grasp_database:
            self._on_database(settings.grasp_database)
        self.get_logger().info(f'{"configured" if self.managed else "ready"}: mesh {settings.mesh_path}, '
                               f'faces {list(settings.face_indices) or "automatic"}')
        return TransitionCallbackReturn.SUCCESS

    @_said
    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        with self.plans.lock:
            self._active = True
        if self.managed:
            self.get_logger().info('active: serving ~/plan_grasp, ~/compute_grasp and ~/list_faces')
        return super().on_activate(state)

    @_said
    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Refuse new requests (``UNAVAILABLE``) and stop the plans in flight (they answer what they have)."""
        stopped = self._cancel_all(stopping=False)
        self.get_logger().info(f'inactive: requests are answered UNAVAILABLE; {stopped} plan(s) in flight '
                               'stopped')
        return super().on_deactivate(state)

    @_said
    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        self.get_logger().info('unconfigured: mesh cache and grasp database released')
        return TransitionCallbackReturn.SUCCESS

    @_said
    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """From any state: refuse every request from now on, stop the plans and goals, release everything."""
        with self.plans.lock:
            self._active = False
        self._cancel_all(stopping=True)
        self._release()
        self.finalized = True
        self.get_logger().info('finalized: the node stops')
        return TransitionCallbackReturn.SUCCESS

    @_said
    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """A transition failed unexpectedly: stop what runs and release everything (unconfigured)."""
        self._cancel_all(stopping=False)
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def _release(self) -> None:
        self._configured = False
        self.objects.close(SHUTDOWN_TIMEOUT)
        self.objects.meshes.clear()

    def _on_database(self, path: str) -> None:
        if self._configured:  # an unconfigured managed node reads it when configured
            self.objects.database(path)

    def _check_active(self) -> None:
        """Raise NodeInactiveError unless the node serves (called with the request registered, so that a
        deactivate either sees its plan or is seen by it)."""
        if not self._active:
            raise NodeInactiveError(
                f'the managed node {self.get_fully_qualified_name()} is {self.lifecycle_state}: it plans '
                'only when active (configure, then activate it through ~/change_state)')

    def settings(self) -> NodeSettings:
        """One consistent snapshot of all parameters (an immutable object)."""
        return self.parameters.settings()

    @property
    def meshes(self) -> MeshCache:
        """The cache of loaded meshes."""
        return self.objects.meshes

    @property
    def goal_capacity(self) -> int:
        """Goals accepted at most at once (``max_concurrent_goals`` at start-up)."""
        return self.goals.capacity

    def plans_in_flight(self) -> int:
        """Plans running now (service requests and ``~/list_faces``)."""
        return len(self.plans)

    def goals_in_flight(self) -> int:
        """Goals accepted whose result is not set yet."""
        return len(self.goals)

    def cancel_plans(self) -> int:
        """Stop every plan and goal in flight within an iteration, queued goals at once (on shutdown);
        returns how many."""
        return self._cancel_all(stopping=True)

    def _cancel_all(self, stopping: bool) -> int:
        """Cancel every plan and goal, queued ones too; new requests are refused (``stopping``: cancelled at
        once and answered, the node is going; else: ``UNAVAILABLE``, the node is deactivated)."""
        with self.plans.lock:
            if not stopping:
                self._active = False
            goals = self.goals.plans()
            count = self.plans.stop(goals) if stopping else self.plans.cancel(goals)
        self.goals.release_queued()
        return count

    def destroy_node(self) -> None:
        """Cancel the plans in flight (they answer within an iteration), then destroy the node and its
        action server (which rclpy's destroy_node leaves)."""
        self.cancel_plans()
        self.objects.close(SHUTDOWN_TIMEOUT)
        if self._action is not None:
            self._action.destroy()
            self._action = None
        super().destroy_node()

    # -- services --------------------------------------------------------------------------------------
    def _on_plan_grasp(self, request: PlanGrasp.Request, response: PlanGrasp.Response) -> PlanGrasp.Response:
        return self._serve(request, Plan(self.client_watch.clients())).fill(response)

    def _serve(self, request, plan: Plan, feedback=None, goal_handle=None) -> Answer:
        """Plan one request (a PlanGrasp request or a ComputeGrasp goal) and publish its outcome."""
        settings = self.settings()
        hardware_id = request.mesh_path or settings.mesh_path
        placement = Placement(settings.frame_id)
        obj = scene = None
        started = time.perf_counter()  # the time limit covers loading the mesh too
        with self.plans.serving(plan):  # came in as the node stops: answered at once, cancelled
            try:
                self._check_active()
                settings = convert.apply_plan_request(settings, request)
                placement = Placement.of_request(request.object_pose, settings.frame_id,
                                                 settings.max_frame_id_length)
                inline = convert.has_inline_mesh(request)
                budget = Budget(settings.plan.max_planning_time, plan.cancel, started)
                hardware_id, obj = self.objects.of_request(request, inline, settings, budget)
                initial_points = convert.initial_points(request, placement)
                scene = convert.request_scene(request, placement, settings.max_triangles)
                result, why = None, ''
                hand = settings.hand()
                if settings.grasp_database and not settings.face_indices and initial_points is None \
                        and not inline and scene is None and hand is None:
                    database = self.objects.database(settings.grasp_database)
                    load = load_key(settings.mesh_scale, settings.largest_body)
                    result, why = database.answer(hardware_id, obj, settings.plan, budget, load)
                if result is None:
                    publisher = self.topics.iterations(obj, placement, settings.plan.fingertip_radius,
                                                       hardware_id, plan.cancel, feedback, goal_handle)
                    result = plan_grasp(obj, settings.face_indices, settings.plan,
                                        initial_points=initial_points, budget=budget, callback=publisher,
                                        on_grasp=publisher.found, scene=scene, hand=hand).said(why)
            except NodeInactiveError as exc:
                result = PlanResult.unavailable(str(exc))
            except InvalidInputError as exc:
                result = PlanResult.invalid(' '.join(str(exc).split()))
            except PlanningStopped as exc:  # the mesh's clean-up, cancelled or out of time: nothing planned
                result = PlanResult(PlanStatus.NOT_FOUND, str(exc), exc.termination)
            except Exception as exc:  # never let a request take the executor down
                result = PlanResult.internal_error(self._internal_error('plan_grasp', exc))
            planning_time = time.perf_counter() - started
        if self.plans.stopping or result.status is PlanStatus.UNAVAILABLE:  # nothing is published
            if result.status is PlanStatus.UNAVAILABLE:
                self._log_outcome(result)
            return Answer(result, placement, self.topics.now(), planning_time, obj=obj)
        if plan.orphaned:
            self.get_logger().info('plan_grasp: stopped, every client that could have sent the request '
                                   'has gone')
        stamp = self.topics.now()
        poses = convert.result_pose_array(result, placement, stamp)  # published and answered: one message
        self.topics.result(result, placement, hardware_id, planning_time, obj, settings, stamp, poses, scene)
        self._log_outcome(result)
        return Answer(result, placement, stamp, planning_time, poses, obj)

    def _on_list_faces(self, request: ListFaces.Request, response: ListFaces.Response) -> ListFaces.Response:
        uri = request.mesh_path or self.settings().mesh_path
        # registered: shutdown's cancel reaches the mesh's clean-up too
        with self.plans.serving(Plan(watched=False)) as plan:
            try:
                self._check_active()
                settings = settings_with(self.settings(), convert.load_changes(request))
                _, obj = self.objects.load(uri, settings, Budget(math.inf, plan.cancel))
            except (NodeInactiveError, InvalidInputError, PlanningStopped) as exc:
                response.success, response.message = False, ' '.join(str(exc).split())
                return response
            except Exception as exc:
                response.success, response.message = False, self._internal_error('list_faces', exc)
                return response
        convert.fill_faces_response(response, obj)
        response.success, response.message = True, f'{uri}: {obj.summary()}'
        return response

    def _unplanned(self, result: PlanResult) -> Answer:
        """The answer of a request the node did not plan (nothing is published)."""
        return Answer(result, Placement(self.settings().frame_id), self.topics.now(), 0.0)

    def _internal_error(self, service: str, exc: Exception) -> str:
        """Log an unexpected exception with its traceback; return the text for the response."""
        self.get_logger().error(f'{service} failed unexpectedly:\n{traceback.format_exc()}')
        return f'internal error ({type(exc).__name__}): {exc}'

    def _log_outcome(self, result: PlanResult) -> None:
        # A success is logged at debug level only: an INFO line is a noticeable share of a round trip.
        text = f'plan_grasp: {result.message}'
        if result.status is PlanStatus.FORM_CLOSURE:
            self.get_logger().debug(text)
        elif result.status in (PlanStatus.INVALID_INPUT, PlanStatus.UNAVAILABLE):
            self.get_logger().warning(text)
        else:
            self.get_logger().info(text)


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
        while not stop.is_set() and not node.finalized and rclpy.ok():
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
