"""``python -m formclosure_ros.benchmarks.node_benchmark``: round trip and memory of the installed node.

Starts the installed ``grasp_planner_node`` (installed params file, a ROS domain of its own, discovery on
this machine only) as a subprocess, calls ``~/plan_grasp`` from a client in this process ``--requests``
times (default 1000) with Example 1's faces (the paper's Example 1 on the cached shipped cube), and prints

* the round trip (client ``call_async`` to response) median, p95 and max, in ms, and the node's own
  ``planning_time`` median;
* the node's resident set size (psutil on the child pid) after request 10, 100, 500 and 1000.

The client waits for each answer with a ``spin_once`` loop (see
:func:`formclosure_ros.ros.demo_client.wait_for_future`); ``--spin-until-future-complete`` uses rclpy's
``spin_until_future_complete`` instead, which in rclpy 7.1.6 adds milliseconds of client-side busy
spinning to every call.

Exit status 0 when the run completed (the figures are printed, not judged; ``--check`` makes it exit 1
if the median or p95 round trip is above 20 ms or the RSS grew by more than ``--rss-noise-mib`` between
request 100 and the last), 2 when the node did not come up.  Needs ``make build`` and the install space
sourced.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

import psutil
from formclosure_interfaces.srv import ListFaces, PlanGrasp
from geometry_msgs.msg import Point
from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from formclosure_ros.ros.demo_client import wait_for_future
from formclosure_ros.ros.process import InstallSpaceError, domain_id_for, running_node, stop_process
from formclosure_ros.solver import example1

RSS_AT = (10, 100, 500, 1000)


def percentile(values, q: float) -> float:
    """The ``q``-quantile (0..1) by linear interpolation."""
    ordered = sorted(values)
    position = q * (len(ordered) - 1)
    low = int(position)
    high = min(low + 1, len(ordered) - 1)
    return ordered[low] + (ordered[high] - ordered[low]) * (position - low)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='python -m formclosure_ros.benchmarks.node_benchmark',
                                description=__doc__.split('\n')[0])
    p.add_argument('--requests', type=int, default=1000, help='requests to send (default %(default)s)')
    p.add_argument('--warmup', type=int, default=5, help='requests before measuring (default %(default)s)')
    p.add_argument('--timeout', type=float, default=30.0, help='seconds to wait for the node and each call')
    p.add_argument('--client-executor', choices=('single', 'events'), default='single',
                   help='executor of the client in this process: rclpy\'s SingleThreadedExecutor or the '
                        'experimental EventsExecutor (default %(default)s)')
    p.add_argument('--spin-until-future-complete', action='store_true',
                   help='wait with executor.spin_until_future_complete (slow in rclpy 7.1.6) instead of a '
                        'spin_once loop')
    p.add_argument('--json', metavar='FILE', help='also write the figures to FILE as JSON')
    p.add_argument('--check', action='store_true',
                   help='exit 1 if the median or p95 round trip is > 20 ms or the RSS grew beyond '
                        '--rss-noise-mib')
    p.add_argument('--rss-noise-mib', type=float, default=2.0,
                   help='RSS growth from request 100 to the last counted as noise (default %(default)s MiB)')
    return p


def run(args) -> dict:
    def executor(context):
        return make_executor(args.client_executor, context)

    with running_node(domain_id=domain_id_for(os.getpid(), offset=37), executor=executor,
                      client_name='node_benchmark_client', start_timeout=args.timeout) as node:
        figures = measure(node.plan, node.executor, psutil.Process(node.process.pid), args)
        figures['list_faces_during_plan_ms'] = list_faces_during_plan(node.client_node, node.plan,
                                                                      node.executor, args)
        node_rc = stop_process(node.process)
    if node_rc != 0:
        print(f'node_benchmark: the node exited with code {node_rc}', file=sys.stderr)
    return figures


def make_executor(kind: str, context):
    """The client's executor: rclpy's SingleThreadedExecutor or the (C++) experimental EventsExecutor."""
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)


def _call(client, executor, timeout: float, spin_until_future_complete: bool = False):
    t0 = time.perf_counter()
    future = client.call_async(PlanGrasp.Request(face_indices=list(example1.FACES)))  # Example 1
    if spin_until_future_complete:
        executor.spin_until_future_complete(future, timeout_sec=timeout)
    else:
        wait_for_future(executor, future, timeout)
    elapsed = time.perf_counter() - t0
    if not future.done():
        raise RuntimeError(f'no answer within {timeout} s')
    return future.result(), elapsed


def measure(client, executor, process: psutil.Process, args) -> dict:
    for _ in range(args.warmup):
        _call(client, executor, args.timeout, args.spin_until_future_complete)
    rss_start = process.memory_info().rss
    round_trips, planning, rss, statuses = [], [], {}, {}
    for n in range(1, args.requests + 1):
        response, elapsed = _call(client, executor, args.timeout, args.spin_until_future_complete)
        round_trips.append(elapsed)
        planning.append(response.planning_time)
        statuses[response.status] = statuses.get(response.status, 0) + 1
        if n in RSS_AT or n == args.requests:
            rss[n] = process.memory_info().rss
    ms = [1000.0 * t for t in round_trips]
    return {
        'requests': args.requests,
        'client_executor': args.client_executor,
        'client_wait': 'spin_until_future_complete' if args.spin_until_future_complete else 'spin_once loop',
        'form_closure': statuses.get(PlanGrasp.Response.FORM_CLOSURE, 0),
        'round_trip_ms': {'median': statistics.median(ms), 'p95': percentile(ms, 0.95), 'max': max(ms),
                          'min': min(ms)},
        'planning_time_ms_median': 1000.0 * statistics.median(planning),
        'rss_mib': {'after_warmup': rss_start / 2 ** 20, **{str(k): v / 2 ** 20 for k, v in rss.items()}},
    }


def list_faces_during_plan(client_node, plan_client, executor, args, calls: int = 50) -> dict:
    """Latency of ``~/list_faces`` while a plan runs to its 5 s limit (the paper's fixed step of 1e-4)."""
    setter = client_node.create_client(SetParameters, '/grasp_planner/set_parameters')
    faces = client_node.create_client(ListFaces, '/grasp_planner/list_faces')
    if not all(c.wait_for_service(timeout_sec=args.timeout) for c in (setter, faces)):
        raise RuntimeError('the node did not offer set_parameters / list_faces in time')

    def set_parameters(**values):
        request = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg()
                                                    for k, v in values.items()])
        wait_for_future(executor, setter.call_async(request), args.timeout)

    set_parameters(search_method='paper', max_restarts=0)
    request = PlanGrasp.Request(face_indices=list(example1.FACES), step_size=1e-4, max_iterations=1_000_000)
    request.initial_points = [Point(x=x, y=y, z=z) for x, y, z in example1.RANDOM_START]
    plan = plan_client.call_async(request)
    latencies = []
    for _ in range(calls):
        if plan.done():
            break
        t0 = time.perf_counter()
        wait_for_future(executor, faces.call_async(ListFaces.Request()), args.timeout)
        latencies.append(1000.0 * (time.perf_counter() - t0))
    during = len(latencies)
    wait_for_future(executor, plan, 3 * args.timeout)
    set_parameters(search_method='adaptive', max_restarts=8)
    return {'calls': during, 'median': statistics.median(latencies), 'p95': percentile(latencies, 0.95),
            'max': max(latencies)}


def report(figures: dict) -> None:
    rt = figures['round_trip_ms']
    print(f'node_benchmark: {figures["requests"]} plan_grasp requests (Example 1, cached mesh), '
          f'{figures["form_closure"]} form closure')
    print(f'  client       {figures["client_executor"]} executor, {figures["client_wait"]}, in this process; '
          'the node in its own')
    print(f'  round trip   median {rt["median"]:.2f} ms   p95 {rt["p95"]:.2f} ms   max {rt["max"]:.2f} ms   '
          f'min {rt["min"]:.2f} ms')
    print(f'  planning     median {figures["planning_time_ms_median"]:.2f} ms (the node\'s planning_time)')
    print('  node RSS     ' + '   '.join(f'{k if k == "after_warmup" else "request " + k}: {v:.1f} MiB'
                                         for k, v in figures['rss_mib'].items()))
    lf = figures['list_faces_during_plan_ms']
    print(f'  list_faces during a 5 s plan: {lf["calls"]} calls, median {lf["median"]:.2f} ms, '
          f'p95 {lf["p95"]:.2f} ms, max {lf["max"]:.2f} ms')


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        figures = run(args)
    except (InstallSpaceError, RuntimeError) as exc:
        print(f'node_benchmark: error: {exc}', file=sys.stderr)
        return 2
    report(figures)
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(figures, f, indent=2)
    if args.check:
        rss = figures['rss_mib']
        growth = rss[str(args.requests)] - rss.get('100', rss['after_warmup'])
        rt = figures['round_trip_ms']
        if max(rt['median'], rt['p95']) > 20.0 or growth > args.rss_noise_mib:
            print(f'node_benchmark: check failed (median {rt["median"]:.2f} ms, p95 {rt["p95"]:.2f} ms, '
                  f'RSS growth {growth:.2f} MiB)', file=sys.stderr)
            return 1
        print(f'node_benchmark: check passed (median and p95 <= 20 ms, RSS growth from request 100 '
              f'{growth:.2f} MiB <= {args.rss_noise_mib} MiB)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
