"""A request's object (``ros/objects.py``): inline meshes, and a time limit that covers loading the mesh."""

import math

import numpy as np
import pytest
import trimesh
from rclpy.parameter import Parameter

from node_testing import INVALID_REQUEST, NOT_FOUND, PAPER_FACES, mesh_msg, xyz


def test_the_time_limit_covers_loading_the_mesh(planner_graph, tmp_path):
    import trimesh
    path = tmp_path / 'sphere.stl'
    trimesh.creation.icosphere(subdivisions=5, radius=0.1).export(path)  # 20480 triangles: ~0.3 s to load
    graph = planner_graph(overrides=[Parameter('max_planning_time', value=0.05)], subscribe=False)
    late = graph.plan(mesh_path=str(path))
    assert (late.status, late.termination_reason) == (NOT_FOUND, 'time_limit'), late.message
    assert late.planning_time > 0.05 and late.epsilon == 0.0
    assert graph.set_parameter('max_planning_time', 5.0).successful
    assert graph.plan(mesh_path=str(path)).success  # now cached: the whole limit is the plan's


def test_an_inline_mesh_answers_as_its_file_does(ros, cube_path, tmp_path):
    mesh = trimesh.load(cube_path, process=False, force='mesh')
    inline = mesh_msg(mesh.vertices, mesh.faces)
    for fields in (dict(face_indices=PAPER_FACES), dict(), dict(max_grasps=3)):
        from_file = ros.plan(mesh_path=str(cube_path), **fields)
        from_message = ros.plan(mesh=inline, **fields)
        assert from_file.success and from_message.success, from_message.message
        assert from_message.face_indices.tolist() == from_file.face_indices.tolist()
        assert from_message.epsilon == from_file.epsilon and from_message.iterations == from_file.iterations
        np.testing.assert_array_equal(xyz(from_message.contact_points), xyz(from_file.contact_points))
        assert len(from_message.grasps) == len(from_file.grasps)
    loads = ros.node.meshes.loads
    again = mesh_msg(mesh.vertices, mesh.faces)  # the same content in a new message: from the cache
    assert ros.plan(mesh=again).success and ros.node.meshes.loads == loads
    # a mesh_path wins over the inline mesh
    assert ros.plan(mesh_path=str(tmp_path / 'missing.obj'), mesh=inline).status == INVALID_REQUEST


@pytest.mark.parametrize('case, words', [
    ('index out of range', 'indices must be integers in [0, 7]'),
    ('nan vertex', 'non-finite'),
    ('flat', 'zero extent'),
    ('too many triangles', '48 triangles, more than max_triangles = 12'),
])
def test_a_bad_inline_mesh_is_refused_like_a_bad_file(planner_graph, cube_path, case, words):
    graph = planner_graph(overrides=[Parameter('max_triangles', value=12)])  # the cube's own count
    mesh = trimesh.load(cube_path, process=False, force='mesh')
    if 'many' in case:
        mesh = mesh.subdivide()
    vertices, triangles = np.array(mesh.vertices), np.array(mesh.faces)
    if case == 'index out of range':
        triangles[3, 1] = 8
    elif case == 'nan vertex':
        vertices[2, 0] = math.nan
    elif case == 'flat':
        vertices[:] = 1.0
    response = graph.plan(mesh=mesh_msg(vertices, triangles))
    assert response.status == INVALID_REQUEST and words in response.message, response.message
    assert graph.plan().success
