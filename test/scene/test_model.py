"""The scene's shapes and their signed distances (scene/model.py), checked against trimesh's meshes."""

import numpy as np
import pytest
import trimesh

from formclosure_ros.common.exceptions import InvalidInputError
from formclosure_ros.scene.model import Plane, Primitive, Scene, pose_matrix

_TURN = np.array([0.2, -0.3, 0.4, 0.8])
ROTATION = pose_matrix((0.1, -0.05, 0.02), _TURN / np.linalg.norm(_TURN))


def _mesh_of(primitive: Primitive) -> trimesh.Trimesh:
    kind, dims = primitive.kind, primitive.dimensions
    if kind == "box":
        mesh = trimesh.creation.box(extents=dims)
    elif kind == "sphere":
        mesh = trimesh.creation.icosphere(6, radius=dims[0])
    elif kind == "cylinder":
        mesh = trimesh.creation.cylinder(radius=dims[1], height=dims[0], sections=512)
    else:   # base at -h/2, tip at +h/2 (shape_msgs/SolidPrimitive)
        mesh = trimesh.creation.cone(radius=dims[1], height=dims[0], sections=512)
        mesh.apply_translation((0, 0, -dims[0] / 2))
    mesh.apply_transform(primitive.pose)
    return mesh


@pytest.mark.parametrize("kind, dims", [("box", (0.1, 0.06, 0.04)), ("sphere", (0.05,)),
                                        ("cylinder", (0.1, 0.03)), ("cone", (0.1, 0.04))])
def test_primitive_distances_are_those_of_the_shape(kind, dims):
    primitive = Primitive(kind, dims, ROTATION)
    mesh = _mesh_of(primitive)
    points = np.random.default_rng(0).uniform(-0.06, 0.06, (400, 3)) + ROTATION[:3, 3]
    truth = -trimesh.proximity.signed_distance(mesh, points)   # trimesh: positive inside
    tolerance = 1e-9 if kind == "box" else 2e-4            # the meshes' tessellation
    assert np.abs(primitive.distance(points) - truth).max() < tolerance
    assert (primitive.distance(points) < 0).sum() > 10     # some points inside: the sign is tested


def test_a_plane_is_a_half_space_and_moves_with_its_pose():
    plane = Plane.of([0, 0, 2, -0.2])              # z = 0.1, occupied below
    assert plane.distance(np.array([[0, 0, 0.3], [5, 5, 0.0]])) == pytest.approx([0.2, -0.1])
    turned = Plane.of([0, 0, 1, 0], pose_matrix((0, 0, 1), (np.sqrt(0.5), 0, 0, np.sqrt(0.5))))  # z -> -y
    assert turned.distance(np.array([[0, -2.0, 1.0], [0, 3.0, 1.0]])) == pytest.approx([2.0, -3.0])


def test_a_scene_from_its_yaml_form_composes_the_poses():
    scene = Scene.from_dict({
        "support_planes": [[0, 0, 1, 0.05]],
        "collision_objects": [{"id": "wall", "pose": {"position": [0.2, 0, 0]},
                               "primitives": [{"type": "box", "dimensions": [0.02, 0.4, 0.3]}],
                               "primitive_poses": [{"position": [0.0, 0.0, 0.1]}]}]})
    assert scene.describe() == "1 support plane(s), 1 collision object(s) of 1 shape(s)"
    assert scene.distance(np.array([[0.2, 0, 0.1]]))[0] == pytest.approx(-0.01)     # the wall's middle
    assert scene.distance(np.array([[0.0, 0, 0.0]]))[0] == pytest.approx(0.05)      # over the table
    assert scene.support_distance(np.array([[0, 0, -0.05]]))[0] == pytest.approx(0.0)
    assert Scene.from_dict(None).empty and Scene().distance(np.zeros((2, 3))).tolist() == [np.inf] * 2


@pytest.mark.parametrize("data, match", [
    ({"obstacles": []}, "unknown scene field"),
    ({"collision_objects": [{"id": "a", "primitives": [{"type": "box", "dimensions": [1, 2]}]}]},
     "'a': a box has 3 positive dimensions"),
    ({"collision_objects": [{"id": "b", "primitives": [{"type": "torus", "dimensions": [1]}]}]},
     "unknown primitive 'torus'"),
    ({"collision_objects": [{"id": "c", "pose": {"orientation": [0, 0, 0, 2]}}]}, "unit quaternion"),
    ({"collision_objects": [{"id": "d", "primitives": [{"type": "sphere", "dimensions": [1]}],
                             "primitive_poses": [None, None]}]}, "2 poses for 1 shapes"),
    ({"support_planes": [[0, 0, 0, 1]]}, r"\(a, b, c\) not zero"),
    ({"collision_objects": [{"id": "e", "meshes": [{"vertices": [[0, 0, 0]], "triangles": [[0, 1, 2]]}]}]},
     "triangles indexing them"),
])
def test_a_bad_scene_is_refused_with_what_is_wrong(data, match):
    with pytest.raises(InvalidInputError, match=match):
        Scene.from_dict(data)


def test_a_scene_file_that_is_not_yaml_or_missing_is_refused(tmp_path):
    bad = tmp_path / "scene.yaml"
    bad.write_text("support_planes: [[0, 0, 1\n")
    with pytest.raises(InvalidInputError, match="not YAML"):
        Scene.from_yaml(bad)
    with pytest.raises(InvalidInputError, match="cannot read the scene file"):
        Scene.from_yaml(tmp_path / "none.yaml")


def test_a_mesh_obstacle_has_the_signed_distance_of_its_surface():
    box = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    scene = Scene.from_dict({"collision_objects": [{"id": "m", "meshes": [
        {"vertices": box.vertices.tolist(), "triangles": box.faces.tolist()}], "mesh_poses": [
        {"position": [1.0, 0, 0]}]}]})
    assert scene.distance(np.array([[1.0, 0, 0], [1.2, 0, 0]])) == pytest.approx([-0.05, 0.15])
