"""``python -m formclosure_ros.ros.demo`` (``make demo``): the node and a client, as two processes.

1. starts the installed ``grasp_planner_node`` with the installed ``config/grasp_planner.yaml``
   (``--ros-args --params-file ...``) on a ROS domain of its own (derived from this process's pid, or
   ``--domain-id``) with discovery restricted to this machine (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``);
2. runs the installed ``formclosure-demo-client`` as a separate process: it plans the paper's Example 1
   from the node's parameters, then again from the paper's random initial points, and prints the
   fingertip poses, the iteration diagnostics it saw and the planning time; then it sends two goals to
   the ``compute_grasp`` action, printing their feedback as it arrives: three ranked grasps with an
   object pose, and a long goal on an inline mesh that it cancels;
3. stops the node (SIGINT, then SIGKILL if it does not exit in time).

Exit status: 0 only if the client's plans and goals went as expected (see ``formclosure-demo-client``),
1 otherwise, 2 if the install space is missing or the node did not come up.  The node is run by
:func:`formclosure_ros.ros.process.running_node`.
Needs ``make build`` and ``source install/setup.bash`` (``make demo`` does both).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys

from formclosure_ros.ros.process import (NODE_EXECUTABLE, InstallSpaceError, domain_id_for,
                                         installed_executable, installed_params_file, ros_environment,
                                         running_node, stop_process)

CLIENT_EXECUTABLE = 'formclosure-demo-client'


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='python -m formclosure_ros.ros.demo', description=__doc__.split('\n')[0])
    p.add_argument('--domain-id', type=int, help='ROS domain of the demo (default: derived from the pid)')
    p.add_argument('--timeout', type=float, default=30.0,
                   help='seconds the client waits for the service and each plan (default %(default)s)')
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    domain_id = args.domain_id if args.domain_id is not None else domain_id_for(os.getpid())
    try:
        client = installed_executable(CLIENT_EXECUTABLE)
        params = installed_params_file()
        print(f'demo: ROS_DOMAIN_ID={domain_id}, ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST')
        print(f'demo: starting {installed_executable(NODE_EXECUTABLE)} --ros-args --params-file {params}')
        with running_node(domain_id=domain_id, client_name='demo_watch', start_timeout=args.timeout) as node:
            print(f'demo: running {client} (a separate process)\n', flush=True)
            client_rc = _run_client(client, domain_id, args.timeout)
            node_rc = stop_process(node.process)
            log = node.log()
    except (InstallSpaceError, RuntimeError) as exc:
        print(f'demo: error: {exc}', file=sys.stderr)
        return 2
    print('\ndemo: the node\'s log:')
    print(''.join('  | ' + line for line in log.splitlines(keepends=True)), end='')
    print(f'demo: node stopped with SIGINT (exit code {node_rc}); client exit code {client_rc}')
    ok = client_rc == 0
    print('demo: ' + ('the plans and the ranked goal found form-closure grasps, the long goal was cancelled'
                      if ok else 'FAILED: not every plan and goal went as expected'))
    return 0 if ok else 1


def _run_client(client: str, domain_id: int, timeout: float) -> int:
    proc = subprocess.Popen([client, '--timeout', str(timeout)], env=ros_environment(domain_id),
                            stdin=subprocess.DEVNULL)
    try:
        return proc.wait(timeout=6 * timeout + 30)
    except subprocess.TimeoutExpired:
        print('demo: the client did not finish in time: killed', file=sys.stderr)
        return stop_process(proc, timeout=5.0) or 1
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


if __name__ == '__main__':
    sys.exit(main())
