"""The hand model (``hand/model.py``): the test hands' kinematics checked against their URDFs' numbers and
against Pinocchio's own forward kinematics of the file, fingertips put on points within the joint
limits, and bad hands refused."""

import math
import pathlib

import numpy as np
import pinocchio as pin
import pytest

from formclosure_ros.common.exceptions import InvalidInputError
from formclosure_ros.hand.model import REACH_TOLERANCE, HandModel

HANDS = pathlib.Path(__file__).resolve().parents[2] / 'hands'
THREE = (HANDS / 'three_finger_hand.urdf', ('finger0_tip', 'finger1_tip', 'finger2_tip'))
FOUR = (HANDS / 'four_finger_hand.urdf', ('finger0_tip', 'finger1_tip', 'finger2_tip', 'thumb_tip'))


def _hand(spec, **keywords):
    path, links = spec
    return HandModel.load(str(path), links, **keywords)


def _random_configuration(hand, rng):
    q = hand.neutral()
    q[7:] = rng.uniform(hand.lower, hand.upper)
    q[:3] = rng.normal(size=3) * 0.1
    quaternion = rng.normal(size=4)
    q[3:7] = quaternion / np.linalg.norm(quaternion)
    return q


def _centres_of_the_file(path, links, offset, q):
    """The fingertip centres at ``q`` by Pinocchio from the URDF file alone (no frame of the model's)."""
    model = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    return np.array([data.oMf[model.getFrameId(link)].act(np.asarray(offset, dtype=float)) for link in links])


def test_the_open_three_finger_hand_is_its_urdf():
    """Fingers at 120 degrees on a circle of 3.5 cm, 1 cm above the palm's centre, phalanges 5 + 4 + 3 cm."""
    hand = _hand(THREE)
    assert hand.fingers == 3 and len(hand.joint_names) == 9 and hand.palm_link == 'palm'
    expected = [(0.035 * math.cos(a), 0.035 * math.sin(a), 0.01 + 0.05 + 0.04 + 0.03)
                for a in (0.0, 2 * math.pi / 3, 4 * math.pi / 3)]
    np.testing.assert_allclose(hand.fingertip_centres(hand.neutral()), expected, atol=1e-7)  # 6 digits
    position, quaternion = hand.wrist_pose(hand.neutral())
    np.testing.assert_allclose(position, 0.0, atol=1e-15)
    np.testing.assert_allclose(quaternion, (0, 0, 0, 1), atol=1e-15)
    np.testing.assert_array_equal(hand.lower, [-0.35, 0, 0] * 3)
    np.testing.assert_array_equal(hand.upper, [1.4, 1.6, 1.6] * 3)


def test_positive_joint_angles_close_the_hand():
    hand = _hand(THREE)
    q = hand.neutral()
    q[7:] = 0.1  # the fingertips curl 2.2 cm toward the palm's axis, 3.5 cm off it when open
    closed = hand.fingertip_centres(q)
    opened = hand.fingertip_centres(hand.neutral())
    assert (np.linalg.norm(closed[:, :2], axis=1) < np.linalg.norm(opened[:, :2], axis=1)).all()


def test_the_fingertip_offset_moves_the_sphere_in_its_links_frame():
    rng = np.random.default_rng(3)
    for spec in (THREE, FOUR):
        hand = _hand(spec, fingertip_offset=(0.0, 0.004, -0.009))
        for _ in range(5):
            q = _random_configuration(hand, rng)
            np.testing.assert_allclose(hand.fingertip_centres(q),
                                       _centres_of_the_file(*spec, (0.0, 0.004, -0.009), q), atol=1e-12)


@pytest.mark.parametrize('spec', [THREE, FOUR], ids=['three fingers', 'four fingers'])
def test_reach_puts_every_fingertip_on_points_the_hand_can_reach_within_its_limits(spec):
    """Targets made by the hand itself at random configurations (the wrist anywhere, turned any way):
    each reached within REACH_TOLERANCE, as Pinocchio's forward kinematics of the file alone confirms,
    with every joint within its limits."""
    hand = _hand(spec, fingertip_radius=0.009)
    rng = np.random.default_rng(0)
    for _ in range(30):
        targets = hand.fingertip_centres(_random_configuration(hand, rng))
        q, errors = hand.reach_anyhow(targets, rng)
        assert errors.max() < REACH_TOLERANCE
        reached = _centres_of_the_file(*spec, (0, 0, 0), q)
        assert np.linalg.norm(reached - targets, axis=1).max() < REACH_TOLERANCE
        assert (q[7:] >= hand.lower).all() and (q[7:] <= hand.upper).all()
        assert np.linalg.norm(q[3:7]) == pytest.approx(1.0)


def test_points_out_of_reach_are_not_claimed_reached():
    hand = _hand(THREE)
    far = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0]])  # 2 m apart: the hand spans about 0.3 m
    q, errors = hand.reach_anyhow(far, np.random.default_rng(0), starts=4)
    assert errors.max() > 0.5
    np.testing.assert_allclose(np.linalg.norm(hand.fingertip_centres(q) - far, axis=1), errors, atol=1e-9)


def test_a_hand_comes_from_urdf_text_or_a_resolved_uri():
    text = THREE[0].read_text()
    from_text = HandModel.load(text, THREE[1])
    resolved = []
    from_uri = HandModel.load('package://hands/three_finger_hand.urdf', THREE[1],
                              resolve=lambda uri: resolved.append(uri) or str(THREE[0]))
    assert resolved == ['package://hands/three_finger_hand.urdf']
    q = from_text.neutral()
    np.testing.assert_array_equal(from_text.fingertip_centres(q), from_uri.fingertip_centres(q))


@pytest.mark.parametrize('source, links, keywords, words', [
    (str(THREE[0]), ('finger0_tip', 'finger1_tip', 'no_such_link'), {}, "no link 'no_such_link'"),
    (str(THREE[0]), ('finger0_tip', 'finger1_tip'), {}, 'at least 3 fingertip links'),
    (str(THREE[0]), THREE[1], {'fingertip_radius': -0.01}, 'fingertip_radius'),
    (str(THREE[0]), THREE[1], {'fingertip_offset': (0, 0)}, 'fingertip_offset'),
    (str(THREE[0]), THREE[1], {'palm_link': 'wrist'}, "no link 'wrist'"),
    ('<robot name="x"><link name="a"/><joint', THREE[1], {}, "URDF cannot be read"),
    ('/no/such/hand.urdf', THREE[1], {}, 'cannot read the hand'),
])
def test_a_bad_hand_is_refused_with_its_reason(source, links, keywords, words):
    with pytest.raises(InvalidInputError, match=words):
        HandModel.load(source, links, **keywords)


def test_reach_turns_the_fingertip_links_toward_their_directions_after_the_positions():
    """Targets and directions (each fingertip link's z axis) of the hand's own random configurations:
    every position reached, and the directions met where the hand can meet them with its positions
    held (a finger of this hand flexes in one plane: not every direction can be)."""
    hand = _hand(THREE, fingertip_radius=0.009)
    rng = np.random.default_rng(0)
    aligned = 0
    for _ in range(30):
        goal = _random_configuration(hand, rng)
        targets = hand.fingertip_centres(goal)
        directions = _axes(hand, goal)
        q, errors = hand.reach_anyhow(targets, rng, directions=directions)
        assert errors.max() < REACH_TOLERANCE
        aligned += np.einsum('ij,ij->i', _axes(hand, q), directions).min() > 0.99
    assert aligned >= 24  # 27 of 30 when written


def _axes(hand, q):
    """Each fingertip link's z axis at ``q`` (by Pinocchio from the file alone)."""
    path, links = THREE
    model = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    return np.array([data.oMf[model.getFrameId(link)].rotation[:, 2] for link in links])
