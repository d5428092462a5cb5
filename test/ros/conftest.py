"""Fixtures of the node tests, shaped like rclpy's own tests (``rclpy/test/test_client.py``).

``planner_graph(...)`` starts the node under test and a client node on one executor, on a private
``rclpy.Context`` initialised with this run's own ``domain_id``; everything is shut down in ``finally``
(the fixture's teardown).  Discovery stays on this machine (``ROS_AUTOMATIC_DISCOVERY_RANGE``, set for
the session by a fixture, not at import).
"""

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor

from node_testing import DOMAIN_ID, Graph


@pytest.fixture(scope='session', autouse=True)
def local_discovery():
    """Discovery on loopback only, for every participant this session creates."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        patch.delenv('ROS_STATIC_PEERS', raising=False)
        yield


@pytest.fixture
def planner_graph():
    """``planner_graph(executor_type=SingleThreadedExecutor, overrides=(), subscribe=True) -> Graph``."""
    graphs = []

    def start(executor_type=SingleThreadedExecutor, overrides=(), subscribe=True) -> Graph:
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=DOMAIN_ID)
        executor = executor_type(context=context)
        try:
            graphs.append(Graph(context, executor, overrides, subscribe))
        except BaseException:
            executor.shutdown()
            rclpy.shutdown(context=context)
            raise
        return graphs[-1]

    try:
        yield start
    finally:
        for graph in graphs:
            graph.destroy()


@pytest.fixture
def ros(planner_graph):
    """The node with its default parameters and a subscribed client."""
    return planner_graph()
