"""Hand-feasible form-closure grasps (``planning/hand_grasps.py``) of the two test hands on objects of their
size, every returned posture checked independently of the code that found it: Pinocchio's forward
kinematics of the URDF file with the returned wrist pose and joint positions, trimesh's signed distance
for every link's collision geometry, the joint limits of the file, and the margin LP and winding numbers
of the verification module for closure."""

import dataclasses
import pathlib
import threading

import numpy as np
import pinocchio as pin
import pytest
import trimesh

from formclosure_ros.common.exceptions import InvalidInputError
from formclosure_ros.common.options import PlanOptions
from formclosure_ros.geometry.mesh import object_from_arrays
from formclosure_ros.hand.model import HandModel
from formclosure_ros.planning import hand_grasps
from formclosure_ros.planning.request import plan_grasp
from formclosure_ros.scene.model import Scene
from formclosure_ros.solver.verification import contact_problems

HANDS = pathlib.Path(__file__).resolve().parents[2] / 'hands'
RADIUS = 0.009
SPECS = {
    'three': ('three_finger_hand.urdf', ('finger0_tip', 'finger1_tip', 'finger2_tip')),
    'four': ('four_finger_hand.urdf', ('finger0_tip', 'finger1_tip', 'finger2_tip', 'thumb_tip')),
}
#: Objects whose largest side is 40% to 100% of the test hands' span (13-15 cm).
OBJECTS = {
    'box 6 x 5 x 8 cm': lambda: trimesh.creation.box(extents=(0.06, 0.05, 0.08)),
    'cube of 6 cm, turned': lambda: trimesh.creation.box(
        extents=(0.06, 0.06, 0.06), transform=trimesh.transformations.rotation_matrix(0.5, (1, 1, 0))),
    'cylinder 6 cm wide, 9 cm long': lambda: trimesh.creation.cylinder(0.03, 0.09, sections=24),
    'sphere of 7 cm': lambda: trimesh.creation.icosphere(2, radius=0.035),
    'capsule 4 cm wide, 9 cm long': lambda: trimesh.creation.capsule(0.05, 0.02),
}


def _options(fingers, **more):
    return PlanOptions(**{'finger_count': fingers, 'friction_coefficient': 0.5, 'fingertip_radius': RADIUS,
                          'max_planning_time': 3.0, **more})


def _link_surfaces(urdf: pathlib.Path, q: np.ndarray) -> dict[str, np.ndarray]:
    """Points on each link's collision geometry at ``q`` (the file's boxes, cylinders and spheres, sampled
    by trimesh), from a Pinocchio model of the file alone."""
    model = pin.buildModelFromUrdf(str(urdf), pin.JointModelFreeFlyer())
    geometry = pin.buildGeomFromUrdf(model, str(urdf), pin.GeometryType.COLLISION)
    data, gdata = model.createData(), geometry.createData()
    pin.updateGeometryPlacements(model, data, geometry, gdata, q)
    found = {}
    for k, g in enumerate(geometry.geometryObjects):
        shape = g.geometry
        if hasattr(shape, 'halfSide'):
            mesh = trimesh.creation.box(extents=2 * np.asarray(shape.halfSide))
        elif hasattr(shape, 'halfLength'):
            mesh = trimesh.creation.cylinder(shape.radius, 2 * shape.halfLength, sections=24)
        else:
            mesh = trimesh.creation.icosphere(2, radius=shape.radius)
        points = np.vstack([mesh.vertices, trimesh.sample.sample_surface_even(mesh, 200, seed=k)[0]])
        found[model.frames[g.parentFrame].name] = points @ gdata.oMg[k].rotation.T + gdata.oMg[k].translation
    return found


def _posture_problems(urdf, tips, hand_posture, contacts, mesh, pre_grasp=False):
    """What is wrong with a returned posture, from the URDF file, Pinocchio and trimesh alone."""
    model = pin.buildModelFromUrdf(str(urdf), pin.JointModelFreeFlyer())
    data = model.createData()
    position = hand_posture.pre_grasp_position if pre_grasp else hand_posture.position
    joints = hand_posture.pre_grasp_positions if pre_grasp else hand_posture.positions
    q = np.concatenate([position, hand_posture.orientation, joints])
    problems = []
    names = [model.names[j] for j in range(2, model.njoints)]
    if list(hand_posture.joint_names) != names:
        problems.append(f'joint names {hand_posture.joint_names} are not the file\'s {names}')
    lower, upper = model.lowerPositionLimit[7:], model.upperPositionLimit[7:]
    if ((joints < lower - 1e-9) | (joints > upper + 1e-9)).any():
        problems.append('a joint beyond its limits')
    pin.framesForwardKinematics(model, data, q)
    if not pre_grasp:   # each fingertip ball touches the object at its contact: its centre r from it
        centres = np.array([data.oMf[model.getFrameId(link)].translation for link in hand_posture.fingers])
        nearest, distance, _ = trimesh.proximity.closest_point(mesh, centres)
        for finger, link in enumerate(hand_posture.fingers):
            off = np.linalg.norm(nearest[finger] - contacts[finger])
            if off > 1e-3 or abs(distance[finger] - RADIUS) > 1e-3:
                problems.append(f'{link}: its ball touches {off:.2e} m off its contact, its centre '
                                f'{distance[finger]:.4f} m from the surface')
        if list(hand_posture.fingers) != list(tips):
            problems.append(f'fingers {hand_posture.fingers}, not {tips}')
    for link, points in _link_surfaces(urdf, q).items():
        depth = trimesh.proximity.signed_distance(mesh, points).max()   # positive inside
        if depth > 1e-3 + 1e-9:
            where = ' at the pre-grasp' if pre_grasp else ''
            problems.append(f'{link} {depth:.2e} m inside the object{where}')
    return problems


@pytest.fixture(scope='module')
def hands():
    return {k: HandModel.load(str(HANDS / f), tips, fingertip_radius=RADIUS)
            for k, (f, tips) in SPECS.items()}


@pytest.mark.parametrize('which', SPECS)
@pytest.mark.parametrize('name', OBJECTS)
def test_hand_grasps_are_form_closure_reached_and_clear_of_the_object(hands, which, name):
    mesh = OBJECTS[name]()
    obj = object_from_arrays(mesh.vertices, mesh.faces)
    urdf, tips = HANDS / SPECS[which][0], SPECS[which][1]
    options = _options(len(tips), max_grasps=2)
    result = plan_grasp(obj, None, options, hand=hands[which])
    assert result.success, result.message
    assert result.hand is not None and result.hand == result.grasps[0].hand
    assert 'closing(s) of the hand' in result.message and 'rejected' in result.message
    assert result.timings['first_grasp'] <= result.timings['solve']
    for grasp in result.grasps:
        assert len(grasp.contact_points) == len(tips)
        assert contact_problems(obj, grasp.face_indices, grasp.contact_points, result.torque_scale,
                                options) == []
        assert _posture_problems(urdf, tips, grasp.hand, grasp.contact_points, mesh) == []
        assert _posture_problems(urdf, tips, grasp.hand, grasp.contact_points, mesh, pre_grasp=True) == []
        assert np.linalg.norm(grasp.hand.approach_direction) == pytest.approx(1.0)
        assert grasp.hand.approach_distance > 0
        closer = np.linalg.norm(grasp.hand.pre_grasp_position - obj.center_of_mass)
        assert closer > np.linalg.norm(grasp.hand.position - obj.center_of_mass) - 1e-9   # it backs away
    epsilons = [g.epsilon for g in result.grasps]
    assert epsilons == sorted(epsilons, reverse=True)


def test_the_json_of_a_hand_grasp_has_moveits_fields(hands):
    mesh = OBJECTS['box 6 x 5 x 8 cm']()
    obj = object_from_arrays(mesh.vertices, mesh.faces)
    result = plan_grasp(obj, None, _options(3), hand=hands['three'])
    d = result.to_dict()
    grasp = d['grasps'][0]
    assert set(grasp['grasp_pose']) == {'frame', 'position', 'orientation'}
    assert grasp['grasp_pose']['frame'] == 'palm'
    assert grasp['grasp_posture']['joint_names'] == list(hands['three'].joint_names)
    assert len(grasp['pre_grasp_posture']['positions']) == len(hands['three'].joint_names)
    assert grasp['fingers'] == list(SPECS['three'][1])
    assert set(grasp['pre_grasp_approach']) == {'direction', 'desired_distance', 'min_distance'}
    reasons = {'clearance', 'reach', 'joint_limits', 'surface', 'closure', 'collision', 'approach'}
    assert set(d['hand_rejections']) <= reasons
    assert d['hand']['grasp_pose'] == grasp['grasp_pose']


def test_without_a_hand_the_json_has_no_hand_fields():
    mesh = OBJECTS['box 6 x 5 x 8 cm']()
    d = plan_grasp(object_from_arrays(mesh.vertices, mesh.faces), [0, 5, 1]).to_dict()
    assert 'hand' not in d and 'grasp_pose' not in d['grasps'][0]


def test_an_object_far_larger_than_the_hand_is_not_found_with_the_reasons(hands):
    crate = trimesh.creation.box(extents=(1.0, 0.8, 0.6))
    result = plan_grasp(object_from_arrays(crate.vertices, crate.faces), None,
                        _options(3, max_planning_time=1.0), hand=hands['three'])
    assert not result.success and result.termination == 'time_limit'
    assert sum(result.hand_rejections.values()) > 0 and 'rejected:' in result.message


def test_a_hand_with_faces_is_refused(hands):
    mesh = OBJECTS['box 6 x 5 x 8 cm']()
    obj = object_from_arrays(mesh.vertices, mesh.faces)
    with pytest.raises(InvalidInputError, match='give no face_indices'):
        plan_grasp(obj, [0, 1, 5], _options(3), hand=hands['three'])


@pytest.mark.parametrize('which', SPECS)
def test_a_hand_in_a_scene_stays_above_the_table_and_out_of_the_wall(hands, which):
    """A box 6 x 5 x 8 cm standing on a table (z = -0.04), a wall 2 cm beyond its +x face: every link of
    every returned grasp and pre-grasp is above the table and outside the wall, by trimesh and the file."""
    mesh = OBJECTS['box 6 x 5 x 8 cm']()
    obj = object_from_arrays(mesh.vertices, mesh.faces)
    wall = trimesh.creation.box(extents=(0.02, 0.4, 0.3),
                                transform=trimesh.transformations.translation_matrix((0.06, 0.0, 0.1)))
    scene = Scene.from_dict({'support_planes': [[0, 0, 1, 0.04]], 'collision_objects': [
        {'id': 'wall', 'pose': {'position': [0.06, 0.0, 0.1]},
         'primitives': [{'type': 'box', 'dimensions': [0.02, 0.4, 0.3]}]}]})
    urdf, tips = HANDS / SPECS[which][0], SPECS[which][1]
    result = plan_grasp(obj, None, _options(len(tips), max_grasps=2, max_planning_time=5.0),
                        hand=hands[which], scene=scene)
    assert result.success, result.message
    for grasp in result.grasps:
        h = grasp.hand
        for position, joints in ((h.position, h.positions), (h.pre_grasp_position, h.pre_grasp_positions)):
            q = np.concatenate([position, h.orientation, joints])
            for link, points in _link_surfaces(urdf, q).items():
                assert points[:, 2].min() > -0.04 - 1e-3, f'{link} below the table'
                assert trimesh.proximity.signed_distance(wall, points).max() <= 1e-3, f'{link} in the wall'
        assert (grasp.contact_points[:, 2] > -0.04 + RADIUS - 1e-3).all()   # no fingertip on the table


def test_plans_in_two_threads_at_once_agree_with_one_alone(hands, monkeypatch):
    """The hand's Pinocchio data is per thread: two plans at once give each what it gives alone (the plan's
    two uses of the clock, the placements' share of the time and the search's time limit, made moot)."""
    monkeypatch.setattr(hand_grasps, 'PLANNED_AFTER', 10 ** 9)
    monkeypatch.setattr(hand_grasps, 'SEARCH_TIME', 60.0)
    mesh = OBJECTS['cylinder 6 cm wide, 9 cm long']()
    obj = object_from_arrays(mesh.vertices, mesh.faces)
    options = _options(3, max_planning_time=30.0, max_grasps=1)
    alone = plan_grasp(obj, None, options, hand=hands['three'])
    found = [None, None]

    def run(k):
        found[k] = plan_grasp(obj, None, dataclasses.replace(options, seed=k), hand=hands['three'])
    threads = [threading.Thread(target=run, args=(k,)) for k in (0, 1)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert np.array_equal(found[0].contact_points, alone.contact_points)
    assert np.array_equal(found[0].hand.positions, alone.hand.positions)


def test_point_fingertips_on_a_hand_are_said_to_be_a_likely_mistake():
    hand = HandModel.load(str(HANDS / SPECS['three'][0]), SPECS['three'][1])   # radius 0
    mesh = OBJECTS['box 6 x 5 x 8 cm']()
    options = PlanOptions(finger_count=3, friction_coefficient=0.5, max_planning_time=0.3)
    result = plan_grasp(object_from_arrays(mesh.vertices, mesh.faces), None, options, hand=hand)
    assert 'fingertip_radius is 0' in result.message
