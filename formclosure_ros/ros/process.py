"""The installed node as a child process: found in the install space, started on a ROS domain of its own,
waited for, stopped; :func:`running_node` does it all for the demo, the benchmarks and the process tests."""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator, Sequence

import rclpy
from ament_index_python.packages import PackageNotFoundError, get_package_prefix, get_package_share_directory
from formclosure_interfaces.srv import PlanGrasp
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.node import Node

PACKAGE = 'formclosure_ros'
NODE_EXECUTABLE = 'grasp_planner_node'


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


#: Discovery on this machine only: these variables set, and no static peers.
LOCAL_DISCOVERY = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'ROS_STATIC_PEERS': None}


def _set_environment(env, values: dict) -> None:
    """``env`` (a mapping, ``os.environ`` too) with ``values`` set, those that are None removed."""
    for key, value in values.items():
        if value is None:
            env.pop(key, None)
        else:
            env[key] = value


def ros_environment(domain_id: int) -> dict:
    """This process's environment on an isolated domain, discovery on this machine only."""
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    _set_environment(env, LOCAL_DISCOVERY)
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


#: Name of the service :func:`running_node` waits for.
PLAN_SERVICE = '/grasp_planner/plan_grasp'


@dataclass
class RunningNode:
    """What :func:`running_node` gives: the node's process and a client on a private Context."""

    #: The node's process.
    process: subprocess.Popen
    #: The file its stdout and stderr go to.
    log_path: Path
    #: A node of the client's private Context, and its executor.
    client_node: Node
    executor: Executor
    #: A client of ``~/plan_grasp``, its service up.
    plan: object
    domain_id: int

    def log(self) -> str:
        """What the node has written so far."""
        return self.log_path.read_text(errors='replace')


@contextlib.contextmanager
def running_node(*, overrides: Sequence[str] = (), ros_args: Sequence[str] = (), domain_id: int | None = None,
                 log_path: str | os.PathLike | None = None,
                 executor: Callable[..., Executor] = SingleThreadedExecutor,
                 client_name: str = 'grasp_planner_client', start_timeout: float = 30.0,
                 stop_timeout: float = 10.0) -> Iterator[RunningNode]:
    """Start the installed node, wait for ``~/plan_grasp``, yield; stop everything on the way out.

    Parameters
    ----------
    overrides
        ``name:=value`` parameter overrides (each after ``-p``, after the installed params file).
    ros_args
        Further ``--ros-args`` arguments.
    domain_id
        The ROS domain of the node and the client (default: derived from this process's pid).
        Discovery stays on this machine (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) on both sides.
    log_path
        Where the node's output goes (default: a temporary file, removed at the end).
    executor
        Makes the client's executor, given ``context=``.
    start_timeout, stop_timeout
        Seconds to wait for the service, and for the node to exit on SIGINT (then it is killed).

    Raises
    ------
    InstallSpaceError
        When the package is not built or its install space is not sourced.
    RuntimeError
        When the node exits or offers no ``~/plan_grasp`` within ``start_timeout`` (with its log).
    """
    domain_id = domain_id_for(os.getpid()) if domain_id is None else domain_id
    with contextlib.ExitStack() as stack:
        if log_path is None:
            folder = stack.enter_context(tempfile.TemporaryDirectory(prefix='grasp_planner.'))
            log_path = Path(folder) / 'node.log'
        log_path = Path(log_path)
        arguments = [arg for override in overrides for arg in ('-p', override)] + list(ros_args)
        with open(log_path, 'w') as log:
            process = start_node(domain_id, log, arguments)
        stack.callback(stop_process, process, stop_timeout)
        context = rclpy.Context()
        with _local_discovery():
            rclpy.init(context=context, domain_id=domain_id)
        stack.callback(rclpy.try_shutdown, context=context)
        client_node = rclpy.create_node(client_name, context=context)
        stack.callback(client_node.destroy_node)
        spinner = executor(context=context)
        spinner.add_node(client_node)
        stack.callback(spinner.shutdown)
        plan = client_node.create_client(PlanGrasp, PLAN_SERVICE)
        running = RunningNode(process, log_path, client_node, spinner, plan, domain_id)
        deadline = time.monotonic() + start_timeout
        while not plan.wait_for_service(timeout_sec=0.5):
            if process.poll() is not None:
                raise RuntimeError(f'the node exited with code {process.returncode}:\n' + running.log())
            if time.monotonic() > deadline:
                raise RuntimeError(f'the node offered no {PLAN_SERVICE} within {start_timeout:g} s:\n'
                                   + running.log())
        yield running


@contextlib.contextmanager
def _local_discovery() -> Iterator[None]:
    """This process's discovery settings as :func:`ros_environment` gives the node, while a Context starts."""
    saved = {key: os.environ.get(key) for key in LOCAL_DISCOVERY}
    _set_environment(os.environ, LOCAL_DISCOVERY)
    try:
        yield
    finally:
        _set_environment(os.environ, saved)
