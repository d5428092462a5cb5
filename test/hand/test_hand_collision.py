"""What of a hand enters an object (``hand/collision.py``): the test hand's URDF geometry against boxes
whose placement makes the answer known."""

import math
import pathlib

import pytest
import trimesh

from formclosure_ros.hand.collision import HandCollision
from formclosure_ros.hand.model import HandModel

HANDS = pathlib.Path(__file__).resolve().parents[2] / 'hands'
TIPS = ('finger0_tip', 'finger1_tip', 'finger2_tip')
RADIUS = 0.009  # the test hands' fingertips (their phalanges are 7 mm)


@pytest.fixture(scope='module')
def hand():
    return HandModel.load(str(HANDS / 'three_finger_hand.urdf'), TIPS, fingertip_radius=RADIUS)


def _box(extents, centre):
    box = trimesh.creation.box(extents=extents)
    box.apply_translation(centre)
    return box


def test_every_link_of_the_urdf_has_its_geometry(hand):
    box = _box((0.1, 0.1, 0.1), (0, 0, 1))
    collision = HandCollision(hand, box.vertices, box.faces)
    phalanges = {f'finger{i}_link{k}' for i in range(3) for k in range(3)}
    assert set(collision.links) == {'palm', *TIPS, *phalanges}


def test_a_hand_away_from_the_object_enters_nothing(hand):
    box = _box((0.06, 0.06, 0.06), (0, 0, 0.5))
    assert HandCollision(hand, box.vertices, box.faces).penetrations(hand.neutral()) == {}


def test_the_depth_of_a_fingertip_pressing_into_a_face(hand):
    """Fingertip 0's sphere (centre (0.035, 0, 0.13) with the hand open) 0.5 mm into a box's bottom face."""
    depth = 0.0005
    box = _box((0.02, 0.02, 0.02), (0.035, 0.0, 0.13 + RADIUS - depth + 0.01))
    found = HandCollision(hand, box.vertices, box.faces).penetrations(hand.neutral())
    assert found.keys() == {'finger0_tip'} and found['finger0_tip'] == pytest.approx(depth, abs=1e-9)
    assert HandCollision(hand, box.vertices, box.faces).penetrations(hand.neutral(), skip=TIPS) == {}


def test_a_palm_in_the_object_and_links_wholly_inside_it(hand):
    cube = _box((0.06, 0.06, 0.06), (0, 0, 0))  # the palm (9 x 9 x 2 cm) crosses its faces
    found = HandCollision(hand, cube.vertices, cube.faces).penetrations(hand.neutral())
    # the deepest point of the palm in the cube: the middle of its faces at z = +-1 cm, 2 cm under the
    # cube's faces at z = +-3 cm (deeper than coal's 1.5 cm, the shortest move that separates them)
    assert found['palm'] == pytest.approx(0.02, abs=1e-4)
    room = _box((1.0, 1.0, 1.0), (0, 0, 0))  # the whole hand inside: no surface crossed, every link inside
    inside = HandCollision(hand, room.vertices, room.faces).penetrations(hand.neutral())
    assert set(inside) == set(HandCollision(hand, room.vertices, room.faces).links)
    assert all(math.isinf(d) for d in inside.values())
