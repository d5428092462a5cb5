"""``formclosure-demo-client``: call a running ``grasp_planner`` node and print what it answers.

It waits for ``<node>/plan_grasp``, subscribes to ``<node>/fingertip_poses`` and
``<node>/iteration_diagnostics``, then plans twice with the service:

1. with an empty request (the node's parameters: with the shipped yaml, the cube of the paper's Example 1
   with its faces chosen automatically, from the QP "good" initial grasp);
2. the paper's Example 1 from initial points (``--initial``, default the paper's random points
   (2.0, 1.9, -1.8), (-1.9, 2.0, -1.8), (1.5, 1.8, 2.0), (1.9, -2.0, 1.9)) on the faces ``--faces``
   (default the paper's 0 1 2 3);

then twice with the action ``<node>/compute_grasp``, printing the feedback as it arrives:

3. a goal for three ranked grasps on the node's mesh, placed in a frame ``world`` by an object pose;
4. a long goal, a hundred grasps on a sphere of 1280 triangles sent inline (``shape_msgs/Mesh``),
   cancelled once ``--cancel-after`` feedback messages have arrived: its result is the grasps found until
   then.

``--mu`` goes into every request, ``--faces`` too when given.  For each plan it prints the outcome, the
fingertip poses, the iteration diagnostics it received and the planning time.  Exit status: 0 if the
plans and the first goal were form closure and the long goal was cancelled, 1 if not, 2 if the node did
not answer in time.
"""

from __future__ import annotations

import argparse
import sys
import time

import rclpy
import trimesh
from action_msgs.msg import GoalStatus
from diagnostic_msgs.msg import DiagnosticArray
from formclosure_interfaces.action import ComputeGrasp
from formclosure_interfaces.srv import PlanGrasp
from geometry_msgs.msg import Point, PoseArray, PoseStamped
from rclpy.action import ActionClient
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.utilities import remove_ros_args
from shape_msgs.msg import Mesh, MeshTriangle

from formclosure_ros.ros.diagnostics import key_values_dict
from formclosure_ros.solver import example1

PROG = 'formclosure-demo-client'
STATUS_NAMES = {PlanGrasp.Response.FORM_CLOSURE: 'FORM_CLOSURE', PlanGrasp.Response.NOT_FOUND: 'NOT_FOUND',
                PlanGrasp.Response.INVALID_REQUEST: 'INVALID_REQUEST',
                PlanGrasp.Response.INFEASIBLE: 'INFEASIBLE', PlanGrasp.Response.UNAVAILABLE: 'UNAVAILABLE'}
# Deeper than the node's depth 1 so that a burst of per-iteration PoseArrays is kept; transient local
# to also receive the node's last grasp.
POSES_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)
DIAGNOSTICS_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)
TABLE_ROWS = 16
GOAL_STATUS_NAMES = {GoalStatus.STATUS_SUCCEEDED: 'SUCCEEDED', GoalStatus.STATUS_CANCELED: 'CANCELED',
                     GoalStatus.STATUS_ABORTED: 'ABORTED'}
#: Feedback lines printed per goal (the rest are counted).
FEEDBACK_LINES = 8


def wait_for_future(executor, future, timeout: float) -> bool:
    """Spin ``executor`` until ``future`` is done or ``timeout`` s passed; return whether it is done.

    The same as ``executor.spin_until_future_complete(future, timeout)``, without its cost in rclpy
    7.1.6: there every inner spin adds a done callback to the future and the loop spins hot (several
    times the client CPU of this loop per call).
    """
    deadline = time.monotonic() + timeout
    while not future.done():
        left = deadline - time.monotonic()
        if left <= 0:
            break
        executor.spin_once(timeout_sec=left)
    return future.done()


def _point(text: str) -> tuple[float, float, float]:
    try:
        values = tuple(float(v) for v in text.split(','))
    except ValueError:
        values = ()
    if len(values) != 3:
        raise argparse.ArgumentTypeError(f'expected X,Y,Z, got {text!r}')
    return values


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split('\n')[0])
    p.add_argument('--node-name', default='/grasp_planner',
                   help='the planner node, with its namespace (default %(default)s)')
    p.add_argument('--timeout', type=float, default=20.0,
                   help='seconds to wait for the service and for each plan (default %(default)s)')
    p.add_argument('--initial', metavar='X,Y,Z', type=_point, action='append',
                   help='initial point of the second plan, once per face in face order; write '
                        '--initial=X,Y,Z (default: the paper\'s random points)')
    p.add_argument('--faces', metavar='I', type=int, nargs='+',
                   help='face indices for both plans (default: the node\'s face_indices parameter for the '
                        'first, the paper\'s 0 1 2 3 for the second)')
    p.add_argument('--mu', type=float, default=0.0,
                   help='friction coefficient for every plan (default: the node\'s parameter)')
    p.add_argument('--cancel-after', type=int, default=5,
                   help='feedback messages after which the long goal is cancelled (default %(default)s)')
    return p


class DemoClient:
    """A client node that records the planner's topics while it calls ``plan_grasp``."""

    def __init__(self, node_name: str, context=None) -> None:
        self.base = node_name.rstrip('/') if node_name.startswith('/') else '/' + node_name.rstrip('/')
        self.node = rclpy.create_node('formclosure_demo_client', context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.poses: list[PoseArray] = []
        self.diagnostics: list[DiagnosticArray] = []
        self.node.create_subscription(PoseArray, self.base + '/fingertip_poses', self.poses.append, POSES_QOS)
        self.node.create_subscription(DiagnosticArray, self.base + '/iteration_diagnostics',
                                      self.diagnostics.append, DIAGNOSTICS_QOS)
        self.client = self.node.create_client(PlanGrasp, self.base + '/plan_grasp')
        self.action = ActionClient(self.node, ComputeGrasp, self.base + '/compute_grasp')

    def wait_for_service(self, timeout: float) -> bool:
        return self.client.wait_for_service(timeout_sec=timeout) and self.action.wait_for_server(timeout)

    def run_goal(self, goal: ComputeGrasp.Goal, timeout: float, cancel_after: int | None = None):
        """Send a goal, print its feedback as it arrives, cancel it after ``cancel_after`` feedback
        messages if given; return (goal status, result), or (None, None) if the node did not answer in
        time."""
        received = []

        def on_feedback(message) -> None:
            received.append(message.feedback)
            f = message.feedback
            if f.queue_position:  # waiting behind other goals (max_concurrent_goals)
                print(f'   feedback {len(received):>3}: queued, place {f.queue_position}', flush=True)
            elif len(received) <= FEEDBACK_LINES:
                print(f'   feedback {len(received):>3}: start {f.start} iteration {f.iteration} faces '
                      f'{list(f.face_indices)}  |PO|-|PQ| {f.distance_difference:.4g}  {f.closure_status}  '
                      f'best epsilon so far {f.best_epsilon:.4g}', flush=True)
        sent = self.action.send_goal_async(goal, feedback_callback=on_feedback)
        if not wait_for_future(self.executor, sent, timeout) or not sent.result().accepted:
            print('   the goal was not accepted')
            return None, None
        handle = sent.result()
        result = handle.get_result_async()
        if cancel_after is not None:
            deadline = time.monotonic() + timeout
            while not result.done() and len(received) < cancel_after and time.monotonic() < deadline:
                self.executor.spin_once(timeout_sec=0.05)
            if not result.done():
                print(f'   ... cancelling after {len(received)} feedback messages', flush=True)
                handle.cancel_goal_async()
        if not wait_for_future(self.executor, result, timeout):
            return None, None
        more = len(received) - FEEDBACK_LINES
        if more > 0:
            print(f'   ... and {more} more feedback message(s)')
        return result.result().status, result.result().result

    def plan(self, request: PlanGrasp.Request, timeout: float):
        """Call plan_grasp; return (response or None, the PoseArrays and diagnostics of this plan)."""
        self._spin_for(0.1)  # deliver anything left from before (e.g. the latched last grasp)
        self.poses.clear()
        self.diagnostics.clear()
        future = self.client.call_async(request)
        if not wait_for_future(self.executor, future, timeout):
            self.client.remove_pending_request(future)
            return None, [], []
        deadline = time.monotonic() + 2.0
        while not self._final_seen() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)
        self._spin_for(0.05)
        return future.result(), list(self.poses), list(self.diagnostics)

    def _final_seen(self) -> bool:
        return any(key_values_dict(a.status[0]).get('final') == 'true'
                   for a in self.diagnostics if a.status)

    def _spin_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)

    def destroy(self) -> None:
        self.executor.shutdown()
        self.action.destroy()
        self.node.destroy_node()


def request_for(args, initial=None) -> PlanGrasp.Request:
    request = PlanGrasp.Request(friction_coefficient=float(args.mu))
    if args.faces:
        request.face_indices = list(args.faces)
    if initial is not None:
        request.face_indices = list(args.faces or example1.FACES)
        request.initial_points = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in initial]
    return request


def ranked_goal(args) -> ComputeGrasp.Goal:
    """Three ranked grasps on the node's mesh, the mesh placed at (1, 0, 0.5) in "world", turned 90
    degrees about z."""
    goal = ComputeGrasp.Goal(friction_coefficient=float(args.mu), max_grasps=3)
    goal.object_pose = PoseStamped()
    goal.object_pose.header.frame_id = 'world'
    goal.object_pose.pose.position = Point(x=1.0, y=0.0, z=0.5)
    goal.object_pose.pose.orientation.z, goal.object_pose.pose.orientation.w = 2 ** -0.5, 2 ** -0.5
    return goal


def long_goal(args) -> ComputeGrasp.Goal:
    """A hundred grasps on an icosphere of 1280 triangles (radius 0.05 m), sent inline."""
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.05)
    mesh = Mesh(vertices=[Point(x=x, y=y, z=z) for x, y, z in sphere.vertices.tolist()],
                triangles=[MeshTriangle(vertex_indices=t) for t in sphere.faces.tolist()])
    return ComputeGrasp.Goal(friction_coefficient=float(args.mu), max_grasps=100, mesh=mesh)


def print_goal(status, result) -> None:
    if result is None:
        print('   no result in time\n')
        return
    print(f'   goal {GOAL_STATUS_NAMES.get(status, status)}; status '
          f'{STATUS_NAMES.get(result.status, result.status)} (termination: {result.termination_reason})')
    print(f'   message     {result.message}')
    print(f'   ranked grasps (frame "{result.fingertip_poses.header.frame_id}", best epsilon first): '
          f'{len(result.grasps)}')
    for k, grasp in enumerate(result.grasps[:5]):
        contacts = ' '.join(f'({p.x:.3f}, {p.y:.3f}, {p.z:.3f})' for p in grasp.contact_points)
        print(f'     {k}: faces {list(grasp.face_indices)}  epsilon {grasp.epsilon:.4g}  contacts {contacts}')
    if len(result.grasps) > 5:
        print(f'     ... {len(result.grasps) - 5} more')
    print()


def print_plan(title: str, response, poses: list[PoseArray], diagnostics: list[DiagnosticArray]) -> None:
    print(f'== {title}')
    if response is None:
        print('   no answer in time\n')
        return
    print(f'   status      {STATUS_NAMES.get(response.status, response.status)} '
          f'(termination: {response.termination_reason})')
    print(f'   message     {response.message}')
    print(f'   faces       {list(response.face_indices)}   iterations {response.iterations}   '
          f'starts {response.starts_used}   epsilon {response.epsilon:.5g}   '
          f'torque scale {response.torque_scale:.5g}')
    print(f'   planning    {1000.0 * response.planning_time:.1f} ms (from the request\'s arrival)')
    frame = response.fingertip_poses.header.frame_id
    print(f'   fingertip poses (frame "{frame}"; position = fingertip centre, orientation z axis = inward '
          'normal):')
    for n, (pose, face) in enumerate(zip(response.fingertip_poses.poses, response.face_indices)):
        p = [_tidy(v, 4) for v in (pose.position.x, pose.position.y, pose.position.z)]
        q = [_tidy(v, 3) for v in (pose.orientation.x, pose.orientation.y, pose.orientation.z,
                                   pose.orientation.w)]
        print(f'     finger {n} on face {face}: position ({p[0]:7.4f}, {p[1]:7.4f}, {p[2]:7.4f})   '
              f'quaternion xyzw ({q[0]:6.3f}, {q[1]:6.3f}, {q[2]:6.3f}, {q[3]:6.3f})')
    _print_diagnostics(diagnostics)
    print(f'   PoseArray messages received on ~/fingertip_poses: {len(poses)}\n')


def _tidy(value: float, digits: int) -> float:
    """Rounded, without the '-0.0' of tiny negative values."""
    return round(value, digits) + 0.0


def _print_diagnostics(diagnostics: list[DiagnosticArray]) -> None:
    rows = [key_values_dict(a.status[0]) for a in diagnostics if a.status]
    iterations = [r for r in rows if r.get('final') == 'false']
    finals = [(a.status[0], r) for a, r in zip(diagnostics, rows) if r.get('final') == 'true']
    print(f'   iteration diagnostics received: {len(iterations)} iteration message(s) + {len(finals)} final')
    if iterations:
        print('     iter  start  k    |PO|-|PQ|       |PO|        |PQ|        step      closure')
        shown = iterations if len(iterations) <= TABLE_ROWS else (
            iterations[:TABLE_ROWS // 2] + [None] + iterations[-TABLE_ROWS // 2:])
        for r in shown:
            if r is None:
                print(f'     ... {len(iterations) - TABLE_ROWS} more ...')
                continue
            figures = [float(r[key]) for key in ('distance_difference', 'po', 'pq', 'step_size')]
            print(f'     {r["iteration"]:>4}  {r["start"]:>5}  {r["k"]:>3}  {figures[0]:>11.5g}'
                  f'  {figures[1]:>10.5g}  {figures[2]:>10.5g}  {figures[3]:>8.4g}  {r["closure_status"]}')
    levels = {0: 'OK', 1: 'WARN', 2: 'ERROR', 3: 'STALE'}
    for status, _ in finals:
        level = int.from_bytes(status.level, 'little') if isinstance(status.level, bytes) else status.level
        print(f'     final: level {levels.get(level, level)}, "{status.message}"')


def main(args=None) -> int:
    """Run the demo client; ``args`` is the command line without the program name (ROS args allowed)."""
    argv = [PROG] + (sys.argv[1:] if args is None else list(args))
    options = build_parser().parse_args(remove_ros_args(argv)[1:])
    rclpy.init(args=argv)
    client = None
    try:
        client = DemoClient(options.node_name)
        print(f'{PROG}: waiting for {client.base}/plan_grasp and compute_grasp (up to '
              f'{options.timeout:g} s)', flush=True)
        if not client.wait_for_service(options.timeout):
            print(f'{PROG}: error: {client.base}/plan_grasp or compute_grasp is not available',
                  file=sys.stderr)
            return 2
        initial = options.initial or example1.RANDOM_START
        plans = [('plan 1: the node\'s parameters (the cube, faces chosen automatically)',
                  request_for(options)),
                 (f'plan 2: Example 1 from the initial points {[tuple(p) for p in initial]}',
                  request_for(options, initial))]
        statuses = []
        for title, request in plans:
            response, poses, diagnostics = client.plan(request, options.timeout)
            print_plan(title, response, poses, diagnostics)
            statuses.append(None if response is None else response.status)
        print('== goal 3: ComputeGrasp, 3 ranked grasps on the node\'s mesh placed in "world"', flush=True)
        ranked_status, ranked = client.run_goal(ranked_goal(options), options.timeout)
        print_goal(ranked_status, ranked)
        print(f'== goal 4: ComputeGrasp, 100 grasps on an inline sphere of 1280 triangles, cancelled after '
              f'{options.cancel_after} feedback messages', flush=True)
        long_status, long = client.run_goal(long_goal(options), options.timeout, options.cancel_after)
        print_goal(long_status, long)
        if None in statuses or ranked is None or long is None:
            return 2
        ok = (all(s == PlanGrasp.Response.FORM_CLOSURE for s in statuses) and
              ranked_status == GoalStatus.STATUS_SUCCEEDED and long_status == GoalStatus.STATUS_CANCELED)
        print(f'{PROG}: ' + ('both plans and the ranked goal are form closure, the long goal was cancelled'
                             if ok else 'not every plan and goal went as expected'))
        return 0 if ok else 1
    except (KeyboardInterrupt, ExternalShutdownException):
        return 130
    finally:
        if client is not None:
            client.destroy()
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())
