"""A hand on a planned grasp (``hand/placement.py``): the three-finger test hand on objects of its size,
each placement checked independently of the code that found it."""

import pathlib

import numpy as np
import pinocchio as pin
import pytest
import trimesh

from formclosure_ros.common.options import PlanOptions
from formclosure_ros.geometry.mesh import object_from_arrays
from formclosure_ros.hand.collision import HandCollision
from formclosure_ros.hand.model import HandModel
from formclosure_ros.hand.placement import MAX_PENETRATION, MAX_TRIES, place_hand
from formclosure_ros.planning.request import plan_grasp

HANDS = pathlib.Path(__file__).resolve().parents[2] / 'hands'
URDF = HANDS / 'three_finger_hand.urdf'
TIPS = ('finger0_tip', 'finger1_tip', 'finger2_tip')
RADIUS = 0.009
#: Phalanges of the test hand: (link, length); each a cylinder of PHALANX along its link's z axis.
PHALANX = 0.007
PHALANGES = [(f'finger{i}_link{k}', length) for i in range(3) for k, length in enumerate((0.05, 0.04, 0.03))]


def _independent_problems(q, placement, contacts, normals, mesh):
    """What is wrong with a placement, from the URDF file, Pinocchio's forward kinematics and trimesh's
    signed distance alone: a fingertip centre off ``contact + r n``, or a phalanx axis point closer
    to the object than its radius less MAX_PENETRATION (or inside it)."""
    model = pin.buildModelFromUrdf(str(URDF), pin.JointModelFreeFlyer())
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    problems = []
    for finger, contact in enumerate(placement.contacts):
        centre = data.oMf[model.getFrameId(TIPS[finger])].translation
        target = contacts[contact] + RADIUS * normals[contact]
        if np.linalg.norm(centre - target) > 5e-4:
            problems.append(f'{TIPS[finger]} {np.linalg.norm(centre - target):.2e} m off')
    for link, length in PHALANGES:
        frame = data.oMf[model.getFrameId(link)]
        axis = frame.translation + np.outer(np.linspace(0.0, length, 12), frame.rotation[:, 2])
        depth = trimesh.proximity.signed_distance(mesh, axis)  # positive inside
        if (depth > -(PHALANX - MAX_PENETRATION) + 1e-9).any():
            problems.append(f'{link} within {PHALANX + depth.max():.2e} m of the object')
    return problems


@pytest.mark.parametrize('name, mesh', [
    ('box 6 x 5 x 8 cm', trimesh.creation.box(extents=(0.06, 0.05, 0.08))),
    ('sphere of 3.5 cm', trimesh.creation.icosphere(2, radius=0.035)),
])
def test_the_three_finger_hand_on_ranked_grasps_of_objects_its_size(name, mesh):
    hand = HandModel.load(str(URDF), TIPS, fingertip_radius=RADIUS)
    obj = object_from_arrays(mesh.vertices, mesh.faces)
    collision = HandCollision(hand, obj.mesh.vertices, obj.mesh.faces)
    options = PlanOptions(finger_count=3, friction_coefficient=0.5, fingertip_radius=RADIUS, max_grasps=10,
                          ascent_patience=0)
    grasps = plan_grasp(obj, None, options).grasps
    placed, rejected = 0, {'reach': 0, 'collision': 0}
    for grasp in grasps:
        normals = np.array([obj.faces[i].normal for i in grasp.face_indices])
        placement, why = place_hand(hand, collision, grasp.contact_points, normals)
        for reason, count in why.items():
            rejected[reason] += count
        if placement is None:
            assert sum(why.values()) == MAX_TRIES  # every try said
            continue
        placed += 1
        assert sorted(placement.contacts) == [0, 1, 2] and placement.penetration <= MAX_PENETRATION
        assert (placement.q[7:] >= hand.lower).all() and (placement.q[7:] <= hand.upper).all()
        assert _independent_problems(placement.q, placement, grasp.contact_points, normals, obj.mesh) == []
    # 4 of 10 on the box and 5 of 10 on the sphere with MAX_TRIES 12 and a link's depth that of its deepest
    # point (7 of 10 each when every assignment was tried and coal's per-triangle depth was the depth)
    assert placed >= 4, (name, rejected)


def test_a_grasp_of_another_finger_count_is_refused():
    hand = HandModel.load(str(URDF), TIPS, fingertip_radius=RADIUS)
    box = trimesh.creation.box(extents=(0.06, 0.05, 0.08))
    with pytest.raises(ValueError, match='4 contacts for a hand of 3 fingers'):
        place_hand(hand, HandCollision(hand, box.vertices, box.faces), np.zeros((4, 3)), np.zeros((4, 3)))
