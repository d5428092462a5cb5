"""Where the object is (``ros/placement.py``): a request's object pose, and frame ids refused."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from node_testing import INVALID_REQUEST, PAPER_FACES, positions, xyz


def _quaternions(pose_array):
    return np.array([(p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w)
                     for p in pose_array.poses])


def _same_rotation(q1, q2):
    return np.allclose(np.abs(np.sum(np.asarray(q1) * np.asarray(q2), axis=1)), 1.0, atol=1e-9)


def _pose_stamped(frame, quaternion, translation):
    from geometry_msgs.msg import PoseStamped
    msg = PoseStamped()
    msg.header.frame_id = frame
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = map(float, translation)
    (msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z,
     msg.pose.orientation.w) = map(float, quaternion)
    return msg


def test_an_object_pose_moves_a_known_grasp_exactly(ros, paper_points, paper_random_start):
    rotation = Rotation.from_euler('zyx', [90, 30, -45], degrees=True)
    translation = np.array([0.5, -1.25, 2.0])
    pose = _pose_stamped('world', rotation.as_quat(), translation)
    plain = ros.plan(face_indices=PAPER_FACES)
    placed = ros.plan(face_indices=PAPER_FACES, object_pose=pose)
    assert plain.success and placed.success and placed.epsilon == plain.epsilon
    expected = rotation.apply(np.asarray(paper_points, dtype=float)) + translation
    np.testing.assert_allclose(xyz(placed.contact_points), expected, atol=1e-12)
    np.testing.assert_allclose(positions(placed.fingertip_poses), expected, atol=1e-12)
    assert placed.fingertip_poses.header.frame_id == 'world'
    assert _same_rotation(_quaternions(placed.fingertip_poses),
                          (rotation * Rotation.from_quat(_quaternions(plain.fingertip_poses))).as_quat())
    assert all(g.fingertip_poses.header.frame_id == 'world' for g in placed.grasps)
    # initial points are given in the same frame: the paper's random start, placed, gives the same grasp
    start = rotation.apply(np.asarray(paper_random_start, dtype=float)) + translation
    unplaced = ros.plan(face_indices=PAPER_FACES, points=paper_random_start)
    from_start = ros.plan(face_indices=PAPER_FACES, points=start, object_pose=pose)
    assert from_start.success and from_start.iterations == unplaced.iterations
    np.testing.assert_allclose(xyz(from_start.contact_points),
                               rotation.apply(xyz(unplaced.contact_points)) + translation, atol=1e-9)
    ros.drain()
    assert ros.markers[-1].markers[1].header.frame_id == 'world'


@pytest.mark.parametrize('quaternion, translation, words', [
    ((0.0, 0.0, 0.0, 0.0), (0, 0, 0), 'unit quaternion'),
    ((0.0, 0.0, 0.0, 1.0), (math.nan, 0, 0), 'finite'),
])
def test_a_bad_object_pose_is_refused(ros, quaternion, translation, words):
    response = ros.plan(face_indices=PAPER_FACES, object_pose=_pose_stamped('world', quaternion, translation))
    assert response.status == INVALID_REQUEST and words in response.message
    assert ros.plan(face_indices=PAPER_FACES).success


@pytest.mark.parametrize('frame, words', [
    ('w' * 100_000, '100000 characters, more than max_frame_id_length = 256'),
    ('/world', 'not a frame id'),
    ('my frame', 'not a frame id'),
    ('wörld', 'not a frame id'),
])
def test_an_object_pose_frame_id_that_is_not_one_is_refused(ros, frame, words):
    response = ros.plan(face_indices=PAPER_FACES, object_pose=_pose_stamped(frame, (0, 0, 0, 1), (0, 0, 0)))
    assert response.status == INVALID_REQUEST and words in response.message, response.message
    assert len(response.message) < 400
    frame_ok = 'robot_1/base_link.x-2'
    placed = ros.plan(face_indices=PAPER_FACES, object_pose=_pose_stamped(frame_ok, (0, 0, 0, 1), (0, 0, 0)))
    assert placed.success and placed.fingertip_poses.header.frame_id == frame_ok


def test_a_frame_id_parameter_that_is_not_one_is_refused(ros):
    assert not ros.set_parameter('frame_id', '/grasped object').successful
    assert ros.set_parameter('frame_id', 'grasped_object_2').successful
