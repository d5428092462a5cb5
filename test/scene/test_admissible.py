"""Planning for a fingertip with a body in a scene (scene/fingertip.py, scene/admissible.py): every grasp
returned is checked by the verification module's own fingertip check (trimesh's distances)."""

import numpy as np
import pytest
import trimesh

from formclosure_ros import PlanOptions, object_from_mesh, plan_grasp
from formclosure_ros.common.outcomes import PlanStatus
from formclosure_ros.scene.admissible import admissible_object
from formclosure_ros.scene.fingertip import SUPPORT_CLEARANCE, Fingertip, Reach
from formclosure_ros.scene.model import Scene
from formclosure_ros.solver.verification import contact_problems, fingertip_problems

BOX = (0.12, 0.08, 0.05)
TABLE = [0.0, 0.0, 1.0, BOX[2] / 2]          # z = -0.025: the box's bottom face rests on it


def _box():
    return object_from_mesh(trimesh.creation.box(extents=BOX))


def _u_block():
    """A block with a slot 1 cm wide and 4 cm deep cut into its top."""
    block = trimesh.creation.box(extents=(0.1, 0.06, 0.06))
    slot = trimesh.creation.box(extents=(0.01, 0.08, 0.04))
    slot.apply_translation((0, 0, 0.03))
    return object_from_mesh(trimesh.boolean.difference([block, slot], engine="manifold"))


def _checked(obj, result, options, scene):
    assert result.success, result.message
    for grasp in result.grasps:
        assert contact_problems(obj, grasp.face_indices, grasp.contact_points, result.torque_scale,
                                options) == []
        support = max(options.min_clearance, SUPPORT_CLEARANCE * obj.characteristic_length)
        assert fingertip_problems(obj, grasp.face_indices, grasp.contact_points, options, scene,
                                  support) == [], grasp.face_indices


def test_a_box_on_a_table_is_never_touched_on_or_near_the_table():
    obj, scene = _box(), Scene().with_support(TABLE)
    options = PlanOptions(friction_coefficient=0.5, max_grasps=5, fingertip_radius=0.005,
                          approach_distance=0.03)
    plain = plan_grasp(obj, options=PlanOptions(friction_coefficient=0.5, max_grasps=5))
    assert any(np.isclose(g.contact_points[:, 2], -BOX[2] / 2).any() for g in plain.grasps)  # without it
    result = plan_grasp(obj, options=options, scene=scene)
    _checked(obj, result, options, scene)
    lowest = min(g.contact_points[:, 2].min() for g in result.grasps)
    assert lowest >= -BOX[2] / 2 + options.fingertip_radius + SUPPORT_CLEARANCE * obj.characteristic_length
    assert "leaves" in result.message and "% of the surface admissible" in result.message


def test_the_support_cuts_a_side_face_to_a_convex_region_above_the_fingertip():
    obj = _box()
    view = admissible_object(obj, Fingertip(0.005, 0.03, 0.001), Scene().with_support(TABLE))
    bottom = int(np.argmin(obj.faces.normals[:, 2]))
    assert not view.faces.usable(bottom) and view.faces.usable(int(np.argmax(obj.faces.normals[:, 2])))
    side = int(np.argmax(obj.faces.normals[:, 0]))
    region = view.faces[side].region_vertices
    assert region[:, 2].min() == pytest.approx(-BOX[2] / 2 + 0.006)    # r + c above the table
    assert region[:, 2].max() == pytest.approx(BOX[2] / 2) and np.ptp(region[:, 1]) == pytest.approx(BOX[1])
    face = view.faces[side]
    assert np.all(face.inequality_matrix @ region.T <= face.inequality_offsets[:, None] + 1e-12)


def test_no_fingertip_goes_into_a_slot_narrower_than_it():
    obj = _u_block()
    options = PlanOptions(friction_coefficient=0.5, max_grasps=4, fingertip_radius=0.008,
                          approach_distance=0.02)
    result = plan_grasp(obj, options=options)
    _checked(obj, result, options, None)
    in_slot = [p for g in result.grasps for p in g.contact_points
               if abs(p[0]) <= 0.005 + 1e-9 and p[2] >= 0.01 - 1e-9 and abs(p[1]) < 0.03 - 1e-9]
    assert in_slot == []
    view = admissible_object(obj, Fingertip(0.008, 0.02), None)
    slot = [f.index for f in obj.faces if abs(f.centroid[0]) <= 0.005 + 1e-9 and f.centroid[2] > 0.005]
    assert len(slot) == 3 and not any(view.faces.usable(i) for i in slot)    # its two walls and its floor
    reach = Reach.of(obj, Fingertip(0.008, 0.02))
    wall = np.array([[0.005, 0.0, 0.02]])     # on the slot's right wall, facing -x into the slot
    assert reach.reasons(wall, np.array([[-1.0, 0, 0]]))[0] == 1     # the sphere would enter the far wall


def test_an_obstacle_beside_a_face_keeps_every_fingertip_off_it():
    obj = _box()
    scene = Scene.from_dict({"collision_objects": [{
        "id": "wall", "pose": {"position": [0.08, 0.0, 0.0]},
        "primitives": [{"type": "box", "dimensions": [0.01, 0.3, 0.3]}]}]})
    options = PlanOptions(friction_coefficient=0.5, max_grasps=5, fingertip_radius=0.005,
                          approach_distance=0.03)
    result = plan_grasp(obj, options=options, scene=scene)
    _checked(obj, result, options, scene)
    right = int(np.argmax(obj.faces.normals[:, 0]))
    assert all(right not in g.face_indices for g in result.grasps)
    refused = plan_grasp(obj, [right, 0, 1, 2], options, scene=scene)
    assert refused.status is PlanStatus.NOT_FOUND and "no admissible contact" in refused.message


def test_without_a_scene_or_a_body_the_answers_are_today_s():
    obj = _box()
    options = PlanOptions(friction_coefficient=0.5, max_grasps=3)
    a, b = plan_grasp(obj, options=options), plan_grasp(obj, options=options, scene=Scene())
    assert a.message == b.message and [g.face_indices for g in a.grasps] == [g.face_indices for g in b.grasps]
    assert all(np.array_equal(x.contact_points, y.contact_points) for x, y in zip(a.grasps, b.grasps))


def test_a_concave_corner_is_no_place_for_a_round_fingertip():
    block = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    step = trimesh.creation.box(extents=(0.05, 0.1, 0.05))
    step.apply_translation((0.025, 0, 0.025))
    obj = object_from_mesh(trimesh.boolean.difference([block, step], engine="manifold"))   # an L
    reach = Reach.of(obj, Fingertip(0.005))
    near_corner = np.array([[0.002, 0.0, 0.0], [0.02, 0.0, 0.0]])   # on the step's floor z = 0, facing up
    assert reach.reasons(near_corner, np.array([[0, 0, 1.0]] * 2)).tolist() == [1, 0]


def test_a_long_approach_sees_a_sheet_and_a_thin_wall_it_would_pass_through():
    from formclosure_ros.scene.model import CollisionObject, Mesh, Primitive, pose_matrix
    obj = _box()
    sheet = Mesh(np.array([[0.081, -1, -1], [0.081, 1, -1], [0.081, 0, 1]]), np.array([[0, 1, 2]]))
    wall = Primitive('box', (0.0005, 1, 1), pose_matrix([0.081, 0, 0]))
    options = PlanOptions(friction_coefficient=0.5, max_grasps=3, fingertip_radius=0.001,
                          approach_distance=0.1)
    for scene in (Scene((CollisionObject('sheet', meshes=(sheet,)),)),
                  Scene((CollisionObject('wall', primitives=(wall,)),))):
        reach = Reach.of(obj, Fingertip.of(options), scene)
        assert reach.reasons(np.array([[0.06, 0, 0]]), np.array([[1.0, 0, 0]]))[0] == 3   # 100 R out
        _checked(obj, plan_grasp(obj, options=options, scene=scene), options, scene)


def test_a_thin_fingertip_s_approach_never_passes_through_the_object():
    obj = _u_block()
    for radius in (0.0, 0.0003):
        options = PlanOptions(friction_coefficient=0.5, max_grasps=3, fingertip_radius=radius,
                              approach_distance=0.05)
        result = plan_grasp(obj, options=options)
        _checked(obj, result, options, None)
        assert "failed the fingertip's check" not in result.message


def test_contacts_on_exactly_cut_regions_pass_the_check_and_bad_contacts_fail_it():
    obj, rng = _box(), np.random.default_rng(3)
    options = PlanOptions(friction_coefficient=0.5, max_grasps=3, fingertip_radius=0.004,
                          approach_distance=0.02)
    for _ in range(6):   # tilted tables under the box: regions cut exactly, corners on the cut
        normal = np.array([*rng.normal(scale=0.3, size=2), 1.0])
        normal /= np.linalg.norm(normal)
        scene = Scene().with_support([*normal, 0.03])
        result = plan_grasp(obj, options=options, scene=scene)
        _checked(obj, result, options, scene)
        assert "failed the fingertip's check" not in result.message
    reach = Reach.of(obj, Fingertip(0.004))
    codes = reach.reasons(np.array([[np.nan, 0, 0], [0.06, 0, 0]]), np.array([[1.0, 0, 0]] * 2))
    assert codes.tolist() == [5, 0]


def test_a_decomposed_torus_resting_on_a_table_gets_grasps_from_its_admissible_samples():
    """A CoACD torus lying in its stable pose, a 1 cm fingertip: the search from eq. (14) on the cut
    regions lands on contacts the fingertip cannot take; the sampled admissible contacts are planned."""
    from pathlib import Path
    from formclosure_ros import load_object
    from formclosure_ros.scene.resting import resting_support
    obj = load_object(Path(__file__).resolve().parents[1] / 'meshes' / 'torus_coacd.obj')
    scene = Scene().with_support(resting_support(obj)[0])
    options = PlanOptions(friction_coefficient=0.5, max_grasps=3, fingertip_radius=0.01,
                          approach_distance=0.05)
    result = plan_grasp(obj, options=options, scene=scene)
    _checked(obj, result, options, scene)
    assert len(result.grasps) == 3
