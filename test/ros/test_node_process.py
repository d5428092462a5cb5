"""The installed grasp_planner_node as a separate process: params file, services over DDS, clean SIGINT stop.

Skipped (with the reason) when the install space is missing or not sourced; ``make test`` builds and
sources it.  Every wait is bounded.
"""

import contextlib
import os
import pathlib
import signal
import subprocess
import time

import numpy as np
import psutil
import pytest
from formclosure_interfaces.srv import ListFaces, PlanGrasp
from geometry_msgs.msg import Point
from rcl_interfaces.srv import GetParameters

from formclosure_ros.ros.node import REQUEST_QOS
from formclosure_ros.ros.process import running_node

from node_testing import PAPER_POINTS, PAPER_RANDOM_START, ROOT

INSTALL = ROOT / 'install' / 'formclosure_ros'
NODE = INSTALL / 'lib' / 'formclosure_ros' / 'grasp_planner_node'
PARAMS = INSTALL / 'share' / 'formclosure_ros' / 'config' / 'grasp_planner.yaml'
DOMAIN_ID = 1 + (os.getpid() + 50) % 100  # not the in-process tests' domain
START_TIMEOUT = 30.0
CALL_TIMEOUT = 10.0
STOP_TIMEOUT = 15.0

#: A search from the paper's random start with a tiny step that runs to its time limit (the paper's search
#: and torque scale: with the default torque scale it ends by oscillation after 7570 iterations, in
#: 1.2 s on a fast machine).
LONG_SEARCH = ('search_method:=paper', 'torque_scale:=1.0')


def _skip_reason():
    if not NODE.exists() or not PARAMS.exists():
        return f'{NODE} or {PARAMS} missing: run `make build`'
    if str(INSTALL) not in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        return ('install/setup.bash is not sourced (AMENT_PREFIX_PATH lacks install/formclosure_ros): '
                'use `make test`')
    return None


pytestmark = pytest.mark.skipif(_skip_reason() is not None, reason=_skip_reason() or '')


def _call(executor, client, request):
    future = client.call_async(request)
    executor.spin_until_future_complete(future, timeout_sec=CALL_TIMEOUT)
    assert future.done(), f'{client.srv_name} did not answer within {CALL_TIMEOUT} s'
    return future.result()


@contextlib.contextmanager
def _running_node(tmp_path, *overrides):
    """The installed node (params file, then ``-p`` overrides) and a client on a private Context, once
    ``~/plan_grasp`` is up (:func:`~formclosure_ros.ros.process.running_node`): ``(process, log path,
    client node, executor, plan client)``."""
    with running_node(overrides=overrides, domain_id=DOMAIN_ID, log_path=tmp_path / 'node.log',
                      client_name='process_test_client', start_timeout=START_TIMEOUT,
                      stop_timeout=STOP_TIMEOUT) as node:
        yield node.process, node.log_path, node.client_node, node.executor, node.plan


def test_installed_node_answers_and_stops_cleanly_on_sigint(tmp_path):
    with _running_node(tmp_path, 'frame_id:=process_test_frame') as (node, log_path, client_node, executor,
                                                                     plan):
        faces = client_node.create_client(ListFaces, '/grasp_planner/list_faces')
        params = client_node.create_client(GetParameters, '/grasp_planner/get_parameters')
        assert faces.wait_for_service(timeout_sec=CALL_TIMEOUT)
        assert params.wait_for_service(timeout_sec=CALL_TIMEOUT)

        # The params file was loaded (with the -p override on top of it).
        values = _call(executor, params, GetParameters.Request(
            names=['mesh_path', 'frame_id', 'max_restarts'])).values
        assert values[0].string_value == 'package://formclosure_ros/meshes/example1_cube.obj'
        assert values[1].string_value == 'process_test_frame'
        assert values[2].integer_value == 8

        listed = _call(executor, faces, ListFaces.Request())
        assert listed.success and len(listed.indices) == 6, listed.message

        response = _call(executor, plan, PlanGrasp.Request(face_indices=[0, 1, 2, 3]))
        assert response.success and response.status == PlanGrasp.Response.FORM_CLOSURE, response.message
        assert response.fingertip_poses.header.frame_id == 'process_test_frame'
        positions = [(p.position.x, p.position.y, p.position.z) for p in response.fingertip_poses.poses]
        np.testing.assert_allclose(positions, PAPER_POINTS, atol=1e-3)
        automatic = _call(executor, plan, PlanGrasp.Request())  # the yaml's face_indices: [] = automatic
        assert automatic.success and 'chosen automatically' in automatic.message, automatic.message

        bad = _call(executor, plan, PlanGrasp.Request(mesh_path=str(tmp_path / 'missing.obj')))
        assert bad.status == PlanGrasp.Response.INVALID_REQUEST and 'not found' in bad.message
        assert _call(executor, plan, PlanGrasp.Request()).success  # still serving

        children = psutil.Process(node.pid).children(recursive=True)
        node.send_signal(signal.SIGINT)
        returncode = node.wait(timeout=STOP_TIMEOUT)
        assert returncode == 0, f'exit code {returncode}:\n' + log_path.read_text()
        assert not [c for c in children if c.is_running() and c.status() != psutil.STATUS_ZOMBIE]
        assert 'Traceback' not in log_path.read_text(), log_path.read_text()


def test_a_managed_node_is_driven_through_its_lifecycle_and_exits_on_shutdown(tmp_path):
    """``managed:=true`` (as ``ros2 launch ... managed:=true`` passes it): unconfigured until configured and
    activated through ~/change_state, then the shutdown transition ends the process, exit 0."""
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState, GetState
    with _running_node(tmp_path, 'managed:=true') as (node, log_path, client_node, executor, plan):
        change = client_node.create_client(ChangeState, '/grasp_planner/change_state')
        state = client_node.create_client(GetState, '/grasp_planner/get_state')
        assert change.wait_for_service(timeout_sec=CALL_TIMEOUT)
        assert state.wait_for_service(timeout_sec=CALL_TIMEOUT)
        assert _call(executor, state, GetState.Request()).current_state.label == 'unconfigured'
        request = PlanGrasp.Request(face_indices=[0, 1, 2, 3])
        assert _call(executor, plan, request).status == PlanGrasp.Response.UNAVAILABLE
        for transition in (Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE):
            assert _call(executor, change, ChangeState.Request(transition=Transition(id=transition))).success
        assert _call(executor, plan, request).success
        assert _call(executor, change, ChangeState.Request(
            transition=Transition(id=Transition.TRANSITION_ACTIVE_SHUTDOWN))).success
        assert node.wait(timeout=STOP_TIMEOUT) == 0, log_path.read_text()
        text = log_path.read_text()
        assert 'finalized' in text and 'Traceback' not in text, text


def test_sigint_during_a_plan_exits_at_once_and_quietly(tmp_path):
    """A plan of up to 60 s is in flight when SIGINT comes: the node cancels it and exits 0 within 1 s
    (asserted with a generous margin), printing nothing but its own log lines."""
    with _running_node(tmp_path, 'max_planning_time:=60.0', *LONG_SEARCH,
                       'max_restarts:=0') as (node, log_path, client_node, executor, plan):
        request = PlanGrasp.Request(face_indices=[0, 1, 2, 3], step_size=1e-4, max_iterations=1_000_000)
        request.initial_points = [Point(x=x, y=y, z=z) for x, y, z in PAPER_RANDOM_START]
        future = plan.call_async(request)
        end = time.monotonic() + 1.5
        while time.monotonic() < end:  # let the plan get going
            executor.spin_once(timeout_sec=0.05)
        assert not future.done(), 'the plan ended before the signal'
        sent = time.monotonic()
        node.send_signal(signal.SIGINT)
        returncode = node.wait(timeout=STOP_TIMEOUT)
        took = time.monotonic() - sent
        text = log_path.read_text()
        assert returncode == 0, text
        assert took < 3.0, f'{took:.2f} s to exit'
        for noise in ('Traceback', 'never retrieved', 'context is invalid', 'Destroyable'):
            assert noise not in text, text
        executor.spin_until_future_complete(future, timeout_sec=CALL_TIMEOUT)  # it was answered
        assert future.done() and future.result().termination_reason == 'cancelled'


def _memory_mib(pid: int) -> tuple[float, float]:
    """Resident and peak resident memory (VmRSS, VmHWM) of a process, MiB."""
    fields = dict(line.split(':', 1) for line in pathlib.Path(f'/proc/{pid}/status').read_text().splitlines())
    return tuple(int(fields[key].split()[0]) / 1024 for key in ('VmRSS', 'VmHWM'))


def test_memory_stays_bounded_under_a_stream_of_large_meshes(tmp_path):
    """With the default limits, six different 82k-triangle spheres (every triangle its own face), then
    one of 199k triangles, each listed and planned on: the node's memory stops growing once the cache is
    full, its peak stays under 1 GB, and a mesh over max_triangles is refused."""
    import trimesh
    paths = []
    for i in range(6):
        paths.append(tmp_path / f'sphere{i}.stl')
        trimesh.creation.icosphere(subdivisions=6, radius=0.05 * (1 + i)).export(paths[-1])
    paths.append(tmp_path / 'largest.stl')
    trimesh.creation.uv_sphere(radius=0.1, count=[224, 224]).export(paths[-1])
    too_large = tmp_path / 'too_large.stl'
    trimesh.creation.icosphere(subdivisions=7, radius=0.1).export(too_large)
    with _running_node(tmp_path, 'max_planning_time:=1.0') as (node, log_path, client_node, executor, plan):
        faces = client_node.create_client(ListFaces, '/grasp_planner/list_faces')
        assert faces.wait_for_service(timeout_sec=CALL_TIMEOUT)
        resident = []
        for path in paths:
            listed = _call(executor, faces, ListFaces.Request(mesh_path=str(path)))
            assert listed.success and listed.triangles >= 81920, listed.message
            answer = _call(executor, plan, PlanGrasp.Request(mesh_path=str(path)))
            assert answer.status != PlanGrasp.Response.INVALID_REQUEST, answer.message
            resident.append(_memory_mib(node.pid))
        refused = _call(executor, plan, PlanGrasp.Request(mesh_path=str(too_large)))
        assert refused.status == PlanGrasp.Response.INVALID_REQUEST and 'max_triangles' in refused.message
        after_cache_full, after_stream = resident[2][0], resident[5][0]
        peak = _memory_mib(node.pid)[1]
        print('resident, peak (MiB) after each mesh:', resident)
        assert after_stream - after_cache_full < 100, f'still growing: {resident}'
        assert peak < 1000, f'peak {peak:.0f} MiB: {resident}'
        assert _call(executor, plan, PlanGrasp.Request(face_indices=[0, 1, 2, 3])).success  # still serving


def test_sigint_during_a_goal_sends_its_result_then_exits(tmp_path):
    """A goal of up to 60 s runs when SIGINT comes: its client gets the result (cancelled, the best
    grasp so far) before the node exits 0."""
    from action_msgs.msg import GoalStatus
    from formclosure_interfaces.action import ComputeGrasp
    from rclpy.action import ActionClient
    with _running_node(tmp_path, 'max_planning_time:=60.0', *LONG_SEARCH,
                       'max_restarts:=0') as (node, log_path, client_node, executor, plan):
        action = ActionClient(client_node, ComputeGrasp, '/grasp_planner/compute_grasp')
        try:
            assert action.wait_for_server(timeout_sec=CALL_TIMEOUT)
            goal = ComputeGrasp.Goal(face_indices=[0, 1, 2, 3], step_size=1e-4, max_iterations=1_000_000)
            goal.initial_points = [Point(x=x, y=y, z=z) for x, y, z in PAPER_RANDOM_START]
            sent = action.send_goal_async(goal)
            executor.spin_until_future_complete(sent, timeout_sec=CALL_TIMEOUT)
            assert sent.done() and sent.result().accepted
            result = sent.result().get_result_async()
            end = time.monotonic() + 1.5
            while time.monotonic() < end:  # let the plan get going
                executor.spin_once(timeout_sec=0.05)
            assert not result.done(), 'the goal ended before the signal'
            node.send_signal(signal.SIGINT)
            executor.spin_until_future_complete(result, timeout_sec=CALL_TIMEOUT)
            assert result.done(), 'the goal got no result:\n' + log_path.read_text()
            assert result.result().status in (GoalStatus.STATUS_CANCELED, GoalStatus.STATUS_ABORTED)
            assert result.result().result.termination_reason == 'cancelled'
            assert node.wait(timeout=STOP_TIMEOUT) == 0, log_path.read_text()
        finally:
            action.destroy()


def _flood(client_node, executor, plan_clients: int, goals: int, goal_fields: dict, plan_fields: dict):
    """``plan_clients`` PlanGrasp clients and ``goals`` ComputeGrasp goals (on 5 action clients), all
    sent at once; returns the futures of the calls and of the goals' acceptance."""
    from formclosure_interfaces.action import ComputeGrasp
    from rclpy.action import ActionClient
    clients = [client_node.create_client(PlanGrasp, '/grasp_planner/plan_grasp', qos_profile=REQUEST_QOS)
               for _ in range(plan_clients)]
    # A client's responses are kept as deep as its own QoS: rclpy's default (the last 10) loses some of a
    # burst of answers it does not take at once (32 of 50 goals answered, all of them sent).
    deep = dict(goal_service_qos_profile=REQUEST_QOS, result_service_qos_profile=REQUEST_QOS,
                cancel_service_qos_profile=REQUEST_QOS)
    actions = [ActionClient(client_node, ComputeGrasp, '/grasp_planner/compute_grasp', **deep)
               for _ in range(5)]
    for c in clients:
        assert c.wait_for_service(timeout_sec=CALL_TIMEOUT)
    for a in actions:
        assert a.wait_for_server(timeout_sec=CALL_TIMEOUT)
    calls = [c.call_async(_with_points(PlanGrasp.Request(**plan_fields))) for c in clients]
    sent = [actions[i % len(actions)].send_goal_async(_with_points(ComputeGrasp.Goal(**goal_fields)))
            for i in range(goals)]
    return calls, sent, actions


def _with_points(request):
    request.initial_points = [Point(x=x, y=y, z=z) for x, y, z in PAPER_RANDOM_START]
    return request


def _spin_until(executor, done, timeout):
    end = time.monotonic() + timeout
    while not done() and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    return done()


def test_a_flood_of_calls_goals_and_cancels_is_answered_in_full(tmp_path):
    """30 PlanGrasp clients and 50 goals at once, then a cancel of every accepted goal and 200 cancels
    of goals that do not exist: every call is answered, every goal accepted or rejected, every accepted
    goal gets its result and every cancel request a reply (rclpy's default request QoS, the last 10,
    answered 11 of 30 calls and 15 of 50 goals in one run)."""
    from rclpy.action.client import ClientGoalHandle
    from unique_identifier_msgs.msg import UUID
    with _running_node(tmp_path, 'max_concurrent_goals:=2') as (node, log_path, client_node, executor, plan):
        fields = dict(face_indices=[0, 1, 2, 3])
        calls, sent, actions = _flood(client_node, executor, 30, 50, fields, fields)
        assert _spin_until(executor, lambda: all(f.done() for f in calls + sent), 60.0), (
            f'{sum(f.done() for f in calls)} of 30 calls and {sum(f.done() for f in sent)} of 50 goals '
            'answered')
        assert all(f.result().success for f in calls), [f.result().message for f in calls]
        accepted = [f.result() for f in sent if f.result().accepted]
        assert 1 <= len(accepted) <= 50
        results = [g.get_result_async() for g in accepted]
        cancels = [g.cancel_goal_async() for g in accepted]
        unknown = [ClientGoalHandle(actions[i % len(actions)], UUID(uuid=list(os.urandom(16))),
                                    accepted[0]).cancel_goal_async() for i in range(200)]
        assert _spin_until(executor, lambda: all(f.done() for f in results + cancels + unknown), 60.0), (
            f'{sum(f.done() for f in results)} of {len(results)} results, '
            f'{sum(f.done() for f in cancels)} of {len(cancels)} cancels, '
            f'{sum(f.done() for f in unknown)} of 200 cancels of unknown goals answered')
        print(f'flood: 30 of 30 calls, 50 of 50 goals ({len(accepted)} accepted), {len(results)} results, '
              f'{len(cancels) + len(unknown)} cancel replies')
        for a in actions:
            a.destroy()
        node.send_signal(signal.SIGINT)
        assert node.wait(timeout=STOP_TIMEOUT) == 0, log_path.read_text()


#: Runs of the SIGINT-under-flood test (set FLOOD_SIGINT_RUNS for a long series, see the README).
FLOOD_SIGINT_RUNS = int(os.environ.get('FLOOD_SIGINT_RUNS', '3'))


@pytest.mark.parametrize('run', range(FLOOD_SIGINT_RUNS))
def test_sigint_under_a_flood_of_goals_and_plans_exits_0_within_a_second(tmp_path, run):
    """Long goals two at a time, more goals and plans queued, then SIGINT: exit 0 within a second, every
    run (a library's SIGINT handler left in place once made the node deaf to it, 6 runs in 12)."""
    overrides = ('max_concurrent_goals:=2', 'max_planning_time:=60.0', *LONG_SEARCH,
                 'max_restarts:=0')
    with _running_node(tmp_path, *overrides) as (node, log_path, client_node, executor, plan):
        long = dict(face_indices=[0, 1, 2, 3], step_size=1e-4, max_iterations=1_000_000)
        calls, sent, actions = _flood(client_node, executor, 10, 20, long, long)
        _spin_until(executor, lambda: False, 1.5)  # the goals and a plan get going, many OSQP solves
        assert not all(f.done() for f in calls), 'the plans ended before the signal'
        sent_at = time.monotonic()
        node.send_signal(signal.SIGINT)
        try:
            returncode = node.wait(timeout=STOP_TIMEOUT)
        except subprocess.TimeoutExpired:
            pytest.fail('SIGINT ignored:\n' + log_path.read_text())
        took = time.monotonic() - sent_at
        print(f'run {run}: exit {returncode} after {took:.2f} s')
        assert returncode == 0, log_path.read_text()
        assert took < 1.0, f'{took:.2f} s to exit'
        for a in actions:
            a.destroy()


def test_memory_returns_to_its_level_after_a_soak_of_goals_with_inline_meshes(tmp_path):
    """Goals one after another, each with a 12k-triangle inline mesh: once the first are done, the node's
    resident memory stays where it was (each goal kept its mesh, about 3.5 MB, until its result expired,
    15 minutes later by rclpy's default)."""
    import trimesh
    from formclosure_interfaces.action import ComputeGrasp
    from rclpy.action import ActionClient
    from shape_msgs.msg import Mesh, MeshTriangle
    box = trimesh.creation.box(extents=(0.08, 0.06, 0.1))
    for _ in range(5):
        box = box.subdivide()
    goal = ComputeGrasp.Goal(mesh=Mesh(
        vertices=[Point(x=float(x), y=float(y), z=float(z)) for x, y, z in box.vertices],
        triangles=[MeshTriangle(vertex_indices=[int(i) for i in t]) for t in box.faces]))
    # memory, not quality: without the epsilon ascent (its per-object trees go with the object too)
    with _running_node(tmp_path, 'ascent_patience:=0') as (node, log_path, client_node, executor, plan):
        action = ActionClient(client_node, ComputeGrasp, '/grasp_planner/compute_grasp')
        try:
            assert action.wait_for_server(timeout_sec=CALL_TIMEOUT)
            resident = []
            for i in range(45):
                sent = action.send_goal_async(goal)
                executor.spin_until_future_complete(sent, timeout_sec=CALL_TIMEOUT)
                assert sent.done() and sent.result().accepted
                result = sent.result().get_result_async()
                executor.spin_until_future_complete(result, timeout_sec=CALL_TIMEOUT)
                assert result.done() and result.result().result.success, result.result().result.message
                resident.append(_memory_mib(node.pid)[0])
        finally:
            action.destroy()
    print(f'soak: {len(box.faces)} triangles a goal; resident MiB after goal 5: {resident[4]:.0f}, '
          f'after goal 45: {resident[-1]:.0f}')
    assert resident[-1] - resident[4] < 40, resident
