"""The node's topics (``ros/publishers.py``): markers for a late subscriber, fingertip poses of round
fingertips.
"""

import numpy as np
import pytest
from rclpy.parameter import Parameter

from node_testing import PAPER_FACES, TIMEOUT, positions, xyz


def test_a_late_markers_subscriber_gets_the_latest_plan(planner_graph):
    """Without a subscriber the markers are not built; one that comes later gets the last plan's."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from visualization_msgs.msg import MarkerArray
    graph = planner_graph(subscribe=False)
    assert graph.plan(face_indices=[0, 1, 2, 3]).success
    latest = graph.plan(face_indices=[0, 2, 4, 5])
    assert latest.success
    received = []
    qos = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
    graph.client_node.create_subscription(MarkerArray, '/grasp_planner/markers', received.append, qos)
    assert graph.spin_until(lambda: received, timeout=TIMEOUT)
    graph.spin_until(lambda: False, timeout=0.5)
    assert len(received) == 1  # the latest plan's only
    labels = [m.text for m in received[0].markers if m.ns == 'labels']
    assert labels == [f'finger {j}: face {f}' for j, f in enumerate(latest.face_indices)]


def test_fingertip_poses_are_the_centres_of_round_fingertips(planner_graph, cube, paper_points):
    graph = planner_graph(overrides=[Parameter('fingertip_radius', value=0.3)])
    response = graph.plan(face_indices=PAPER_FACES)
    assert response.success
    np.testing.assert_allclose(xyz(response.contact_points), paper_points, atol=1e-12)  # closure: surface
    normals = np.array([cube.face(i).normal for i in PAPER_FACES])
    np.testing.assert_allclose(positions(response.fingertip_poses), np.asarray(paper_points) + 0.3 * normals,
                               atol=1e-12)
    graph.drain()
    tips = [m for m in graph.markers[-1].markers if m.ns == 'contacts']
    assert [m.scale.x for m in tips] == [pytest.approx(0.6)] * 4  # the fingertip, on its centre
    centres = np.asarray(paper_points) + 0.3 * normals
    np.testing.assert_allclose(xyz([m.pose.position for m in tips]), centres, atol=1e-12)
    iteration_poses = graph.poses[-1]  # the topic's poses are centres too
    np.testing.assert_allclose(positions(iteration_poses), np.asarray(paper_points) + 0.3 * normals,
                               atol=1e-12)
