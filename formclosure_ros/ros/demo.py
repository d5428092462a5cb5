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
1 otherwise, 2 if the install space is missing.
Needs ``make build`` and ``source install/setup.bash`` (``make demo`` does both).
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile

from ament_index_python.packages import PackageNotFoundError, get_package_prefix, get_package_share_directory

PACKAGE = 'formclosure_ros'
NODE_EXECUTABLE = 'grasp_planner_node'
CLIENT_EXECUTABLE = 'formclosure-demo-client'


class InstallSpaceError(RuntimeError):
    """The package is not built or its install space is not sourced."""


def installed_executable(name: str) -> str:
    """Path of a console script of the installed package (``<prefix>/lib/formclosure_ros/<name>``).

    Falls back to ``PATH``; raises InstallSpaceError when neither has it.
    """
    try:
        candidate = os.path.join(get_package_prefix(PACKAGE), 'lib', PACKAGE, name)
    except (PackageNotFoundError, ValueError):
        candidate = ''
    if candidate and os.access(candidate, os.X_OK):
        return candidate
    found = shutil.which(name)
    if found:
        return found
    raise InstallSpaceError(f'{name} not found: run `make build` and `source install/setup.bash`')


def installed_params_file() -> str:
    """The installed ``share/formclosure_ros/config/grasp_planner.yaml``."""
    try:
        path = os.path.join(get_package_share_directory(PACKAGE), 'config', 'grasp_planner.yaml')
    except (PackageNotFoundError, ValueError):
        raise InstallSpaceError(f'package {PACKAGE} is not in the ament index: run `make build` and '
                                '`source install/setup.bash`') from None
    if not os.path.isfile(path):
        raise InstallSpaceError(f'{path} is missing: run `make build`')
    return path


def domain_id_for(pid: int, offset: int = 0) -> int:
    """A ROS domain id in 1..100 (below the ports Linux hands out as ephemeral) derived from a pid."""
    return 1 + (pid + offset) % 100


def ros_environment(domain_id: int) -> dict:
    """This process's environment on an isolated domain, discovery on this machine only."""
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.pop('ROS_STATIC_PEERS', None)
    env['PYTHONUNBUFFERED'] = '1'
    return env


def start_node(domain_id: int, log, extra_ros_args=()) -> subprocess.Popen:
    """Start the installed node with the installed params file; its output goes to ``log``."""
    command = [installed_executable(NODE_EXECUTABLE), '--ros-args', '--params-file', installed_params_file(),
               *extra_ros_args]
    return subprocess.Popen(command, env=ros_environment(domain_id), stdout=log, stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL)


def stop_process(proc: subprocess.Popen, timeout: float = 10.0) -> int:
    """SIGINT, wait up to ``timeout`` s, then SIGKILL; return the exit code (negative if killed)."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            return proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
    return proc.wait()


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
        with tempfile.NamedTemporaryFile('w+', prefix='grasp_planner_node.', suffix='.log') as log:
            print(f'demo: ROS_DOMAIN_ID={domain_id}, ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST')
            print(f'demo: starting {installed_executable(NODE_EXECUTABLE)} --ros-args --params-file {params}')
            node = start_node(domain_id, log)
            try:
                print(f'demo: running {client} (a separate process)\n', flush=True)
                client_rc = _run_client(client, domain_id, args.timeout)
            finally:
                node_rc = stop_process(node)
            log.seek(0)
            print('\ndemo: the node\'s log:')
            print(''.join('  | ' + line for line in log.readlines()), end='')
    except InstallSpaceError as exc:
        print(f'demo: error: {exc}', file=sys.stderr)
        return 2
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
