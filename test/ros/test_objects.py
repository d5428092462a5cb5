"""A request's object (``ros/objects.py``): inline meshes, and a time limit that covers loading the mesh."""

import math

import numpy as np
import pytest
import trimesh
from formclosure_interfaces.srv import ListFaces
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


def _can_soup(r=0.03, h=0.1, sections=24):
    """A tube and two separate caps with T-junctions (the caps' rims hold the tube's edge midpoints)."""
    whole = trimesh.creation.cylinder(radius=r, height=h, sections=sections)
    side = np.abs(whole.face_normals[:, 2]) < 0.5
    tube = trimesh.Trimesh(whole.vertices, whole.faces[side], process=False)
    tube.remove_unreferenced_vertices()
    angles = np.linspace(0, 2 * np.pi, 2 * sections, endpoint=False)
    radius = np.where(np.arange(2 * sections) % 2 == 0, r, r * np.cos(np.pi / sections))
    caps = []
    for z, up in ((h / 2, True), (-h / 2, False)):
        ring = np.c_[radius * np.cos(angles), radius * np.sin(angles), np.full(len(angles), z)]
        fan = np.array([[0, 1 + k, 1 + (k + 1) % len(angles)] for k in range(len(angles))])
        caps.append(trimesh.Trimesh(np.vstack([[0, 0, z], ring]), fan if up else fan[:, ::-1],
                                    process=False))
    return trimesh.util.concatenate([tube, *caps])


def test_the_reply_says_what_the_object_is(ros):
    soup = _can_soup()
    response = ros.plan(mesh=mesh_msg(soup.vertices, soup.faces))
    assert response.success and response.object_solid == 'winding' and list(response.left_out) == []
    assert any('were joined by their winding number' in n for n in response.object_notes)
    assert response.message.endswith('; the object: ' + '; '.join(response.object_notes))
    box = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    shell = trimesh.Trimesh(box.vertices, box.faces[box.face_normals[:, 2] < 0.5], process=False)
    opened = ros.plan(mesh=mesh_msg(shell.vertices, shell.faces))
    assert opened.object_solid == 'open'
    assert 'torques are about its surface centroid' in opened.object_notes[0]
    plain = ros.plan(mesh=mesh_msg(box.vertices, box.faces))
    assert plain.object_solid == 'closed' and list(plain.object_notes) == []
    assert plain.triangles_not_graspable == 0


def test_mesh_scale_from_the_request_or_the_parameter_puts_the_answer_in_metres(ros, tmp_path):
    box = trimesh.creation.box(extents=(100.0, 60.0, 40.0))   # millimetres
    path = tmp_path / 'box_mm.stl'
    box.export(path)
    in_mm = ros.plan(mesh_path=str(path), friction_coefficient=0.5)
    assert in_mm.success and any('implausible in metres' in n for n in in_mm.object_notes)
    in_m = ros.plan(mesh_path=str(path), friction_coefficient=0.5, mesh_scale=[0.001])
    assert in_m.success and list(in_m.object_notes) == []
    assert np.allclose(xyz(in_m.contact_points) * 1000.0, xyz(in_mm.contact_points), atol=1e-6)
    inline = ros.plan(mesh=mesh_msg(box.vertices, box.faces), friction_coefficient=0.5,
                      mesh_scale=[0.001] * 3)
    assert np.allclose(xyz(inline.contact_points), xyz(in_m.contact_points), atol=1e-9)
    refused = ros.plan(mesh_path=str(path), mesh_scale=[1.0, 0.0, 1.0])
    assert refused.status == INVALID_REQUEST and 'mesh_scale' in refused.message
    assert ros.set_parameter('mesh_scale', [1, 1, 1]).successful          # integers are taken as doubles
    assert not ros.set_parameter('mesh_scale', [0.001, 0.001]).successful  # 1 or 3 factors
    assert ros.set_parameter('mesh_scale', [0.001]).successful
    by_parameter = ros.plan(mesh_path=str(path), friction_coefficient=0.5)
    assert np.allclose(xyz(by_parameter.contact_points), xyz(in_m.contact_points), atol=1e-9)
    faces = ros.call(ListFaces, 'list_faces', ListFaces.Request(mesh_path=str(path), mesh_scale=[1.0]))
    assert faces.success and faces.characteristic_length > 50 and faces.object_solid == 'closed'
    assert any('implausible in metres' in n for n in faces.object_notes)


def test_largest_body_from_the_request_plans_on_the_largest_and_names_the_others(ros):
    body = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    knob = trimesh.creation.box(extents=(0.02, 0.02, 0.02))
    knob.apply_translation((0.3, 0, 0))
    both = trimesh.util.concatenate([body, knob])
    refused = ros.plan(mesh=mesh_msg(both.vertices, both.faces))
    assert refused.status == INVALID_REQUEST and 'largest_body' in refused.message
    planned = ros.plan(mesh=mesh_msg(both.vertices, both.faces), largest_body=True)
    assert planned.success and len(planned.left_out) == 1
    assert 'does not touch the largest' in planned.left_out[0]
    assert xyz(planned.contact_points)[:, 0].max() < 0.06       # on the largest body only
