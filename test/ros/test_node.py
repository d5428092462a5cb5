"""The grasp_planner node in this process: services, topics, parameters, bad requests, concurrency, cache.

Launch-free and mock-free on the ROS side (shaped like rclpy's own test_client.py): each test gets a
private rclpy.Context, the node and a client node on one executor (the ``planner_graph`` and ``ros``
fixtures of ``conftest.py``), ``call_async`` then ``spin_until_future_complete``, and everything is
destroyed in the fixture's teardown.
"""

import json
import math
import os
import pathlib
import shutil

import numpy as np
import pytest
import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticStatus
from formclosure_interfaces.srv import ListFaces, PlanGrasp
from geometry_msgs.msg import Point, PoseArray
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import DescribeParameters, GetParameters
from rclpy.executors import MultiThreadedExecutor
from rclpy.parameter import Parameter
from scipy.spatial.transform import Rotation

from formclosure_ros.cli.plan import main as cli_main
from formclosure_ros.common.exceptions import InvalidInputError
from formclosure_ros.common.options import PLAN_OPTIONS, PRESETS, PlanOptions
from formclosure_ros.common.outcomes import PlanStatus, Termination
from formclosure_ros.geometry.mesh import load_object
from formclosure_ros.planning.request import plan_grasp
from formclosure_ros.ros import convert
from formclosure_ros.ros.diagnostics import key_values_dict
from formclosure_ros.ros.meshes import MeshCache, object_bytes, resolve_mesh_uri
from formclosure_ros.ros.parameters import NODE_OPTIONS, PARAMETERS, parameter_defaults, readme_table
from formclosure_ros.ros.publishers import POSES_QOS

from node_testing import (FORM_CLOSURE, INFEASIBLE, INVALID_REQUEST, NOT_FOUND, PAPER_FACES, PAPER_PARAMETERS,
                          SERVICE, TIMEOUT, positions)

ROOT = pathlib.Path(__file__).resolve().parents[2]
CUBE_NORMALS = [(1, 0, 0), (0, 1, 0), (0, 0, 1), (0, -1, 0), (-1, 0, 0), (0, 0, -1)]


def _statuses(diagnostics):
    assert all(len(array.status) == 1 for array in diagnostics)
    return [array.status[0] for array in diagnostics]


def _iteration_and_final(harness):
    statuses = _statuses(harness.diagnostics)
    values = [key_values_dict(s) for s in statuses]
    iterations = [(s, v) for s, v in zip(statuses, values) if v['final'] == 'false']
    finals = [(s, v) for s, v in zip(statuses, values) if v['final'] == 'true']
    return iterations, finals


# -- the paper's Example 1 ---------------------------------------------------------------------------------

# -- the paper's Example 1 and the defaults ----------------------------------------------------------------

def test_example1_on_the_papers_faces_with_the_default_parameters(ros, cube, paper_points):
    response = ros.plan(face_indices=PAPER_FACES)
    assert response.success and response.status == FORM_CLOSURE, response.message
    assert response.termination_reason == 'form_closure'
    np.testing.assert_allclose(positions(response.fingertip_poses), paper_points, atol=1e-3)
    assert response.fingertip_poses.header.frame_id == 'grasped_object'
    assert list(response.face_indices) == PAPER_FACES
    assert response.iterations == 0 and response.starts_used == 1
    assert len(response.distance_history) == 1 and response.distance_difference < 0
    # The default torque scale is auto: 1 / characteristic length.
    assert response.epsilon > 0 and response.torque_scale == pytest.approx(1.0 / cube.characteristic_length)
    assert response.planning_time > 0
    stamp = response.fingertip_poses.header.stamp
    assert stamp.sec > 0
    for pose, face in zip(response.fingertip_poses.poses, response.face_indices):
        q = pose.orientation
        z_axis = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()[:, 2]
        np.testing.assert_allclose(z_axis, -np.array(CUBE_NORMALS[face]), atol=1e-9)  # inward normal

    ros.drain()
    iterations, finals = _iteration_and_final(ros)
    assert len(iterations) == len(response.distance_history)
    assert len(finals) == 1 and finals[0][0].level == DiagnosticStatus.OK
    assert finals[0][0].name == 'grasp_planner: plan_grasp'
    assert finals[0][0].hardware_id.endswith('share/formclosure_ros/meshes/example1_cube.obj')
    assert ros.spin_until(lambda: len(ros.poses) == len(response.distance_history) + 1)
    np.testing.assert_allclose(positions(ros.poses[-1]), positions(response.fingertip_poses))

    # Transient local: a subscriber created after the plan still receives the last grasp.
    late = []
    ros.client_node.create_subscription(PoseArray, SERVICE + 'fingertip_poses', late.append, POSES_QOS)
    assert ros.spin_until(lambda: len(late) == 1)
    np.testing.assert_allclose(positions(late[0]), positions(response.fingertip_poses))
    assert late[0].header.frame_id == 'grasped_object'


def test_example1_from_the_papers_random_points_with_the_paper_preset(planner_graph, cube_path,
                                                                      paper_random_start):
    graph = planner_graph(overrides=[*PAPER_PARAMETERS, Parameter('frame_id', value='cube_link')])
    response = graph.plan(mesh_path=str(cube_path), face_indices=PAPER_FACES, points=paper_random_start)
    assert response.success and response.status == FORM_CLOSURE, response.message
    assert response.iterations == 9 and response.torque_scale == 1.0  # as the library and the CLI give
    assert response.fingertip_poses.header.frame_id == 'cube_link'
    assert response.distance_history[0] > 0 > response.distance_history[-1]
    assert response.distance_difference == response.distance_history[-1]

    graph.drain()
    iterations, finals = _iteration_and_final(graph)
    assert len(iterations) == len(response.distance_history) == response.iterations + 1
    for n, (status, values) in enumerate(iterations):
        assert status.level == DiagnosticStatus.OK
        assert status.hardware_id == str(cube_path)
        for key in ('iteration', 'start', 'distance_difference', 'po', 'pq', 'lp_value', 'step_size',
                    'qp_status', 'closure_status', 'form_closure'):
            assert key in values, key
        assert int(values['iteration']) == n
        assert float(values['distance_difference']) == pytest.approx(response.distance_history[n])
    assert [v['form_closure'] for _, v in iterations] == ['false'] * response.iterations + ['true']
    assert [v['closure_status'] for _, v in iterations][-1] == 'form_closure'
    assert float(iterations[1][1]['step_size']) == 0.5
    assert finals[0][0].level == DiagnosticStatus.OK
    # One PoseArray per iteration, then the final grasp; the first is the given start.
    assert graph.spin_until(lambda: len(graph.poses) == len(response.distance_history) + 1)
    np.testing.assert_allclose(positions(graph.poses[0]), paper_random_start, atol=1e-9)
    assert all(p.header.frame_id == 'cube_link' for p in graph.poses)


def test_library_cli_and_node_give_the_same_grasp_with_no_overrides(ros, cube_path, capsys):
    """One request, no overrides, three ways in: the same faces and points (defaults are shared)."""
    library = plan_grasp(load_object(cube_path), None, PlanOptions())
    assert cli_main([str(cube_path), '--json']) == 0
    cli = json.loads(capsys.readouterr().out)
    node = ros.plan()  # the node's default mesh is this cube, its default face_indices empty
    assert library.success and cli['form_closure'] and node.success, node.message
    assert list(library.face_indices) == cli['face_indices'] == list(node.face_indices)
    np.testing.assert_allclose(cli['contact_points'], library.contact_points, atol=1e-12)
    np.testing.assert_allclose(positions(node.fingertip_poses), library.contact_points, atol=1e-12)
    assert cli['epsilon'] == pytest.approx(library.epsilon) == pytest.approx(node.epsilon)
    assert 'chosen automatically' in node.message


def test_request_fields_override_the_parameters(ros, paper_random_start):
    assert ros.set_parameter('face_indices', [0, 1, 2]).successful
    assert ros.plan().status == INFEASIBLE                        # the parameter's faces
    assert ros.plan(face_indices=PAPER_FACES).status == FORM_CLOSURE  # the request's faces

    assert ros.set_parameter('face_indices', PAPER_FACES).successful
    default_mu = ros.plan()
    request_mu = ros.plan(friction_coefficient=0.3, cone_edges=6)
    assert request_mu.success and request_mu.epsilon != pytest.approx(default_mu.epsilon)
    assert ros.set_parameter('friction_coefficient', 0.3).successful
    assert ros.set_parameter('cone_edges', 6).successful
    assert ros.plan().epsilon == pytest.approx(request_mu.epsilon)  # the same mu, from the parameters

    assert ros.set_parameter('search_method', 'paper').successful
    assert ros.set_parameter('max_restarts', 0).successful
    ros.clear()
    capped = ros.plan(max_iterations=2, step_size=0.25, friction_coefficient=0.1, cone_edges=8,
                      points=paper_random_start)
    assert capped.status == NOT_FOUND and not capped.success
    assert capped.termination_reason == 'iteration_limit' and capped.iterations == 2
    assert len(capped.fingertip_poses.poses) == 4  # the best grasp found
    ros.drain()
    _, finals = _iteration_and_final(ros)
    assert finals[-1][0].level == DiagnosticStatus.WARN


def test_parameters_good_values_are_accepted_and_used(ros, cube, cube_path, paper_random_start):
    assert ros.set_parameter('torque_scale', 2.0).successful
    assert ros.plan(face_indices=PAPER_FACES).torque_scale == 2.0
    assert ros.set_parameter('torque_scale', 0.0).successful       # 0 = auto: 1 / characteristic length
    response = ros.plan(face_indices=PAPER_FACES)
    assert response.success
    assert response.torque_scale == pytest.approx(1.0 / cube.characteristic_length)

    first = ros.plan(face_indices=PAPER_FACES, points=paper_random_start)
    assert ros.set_parameter('refine_evaluations', 40).successful   # raise epsilon after form closure
    refined = ros.plan(face_indices=PAPER_FACES, points=paper_random_start)
    assert refined.success and refined.epsilon > first.epsilon > 0
    assert ros.set_parameter('refine_evaluations', 0).successful

    assert ros.set_parameter('certificates', False).successful
    assert ros.plan(face_indices=[0, 1, 2], max_iterations=3).status == NOT_FOUND  # searched, not certified
    assert ros.set_parameter('certificates', True).successful
    assert ros.plan(face_indices=[0, 1, 2]).status == INFEASIBLE
    assert ros.set_parameter('constraint11', 'literal').successful
    assert ros.node.settings().plan.constraint11 == 'literal'

    assert ros.set_parameter('step_size', 1, Parameter.Type.INTEGER).successful  # an integer for a double
    assert ros.get_parameter('step_size') == 1.0
    assert ros.set_parameter('mesh_path', 'file://' + str(cube_path)).successful
    assert ros.set_parameter('frame_id', 'object').successful
    response = ros.plan()
    assert response.success and response.fingertip_poses.header.frame_id == 'object'
    assert ros.node.settings().mesh_path == 'file://' + str(cube_path)

    # An empty integer array keeps its type over the wire (automatic faces).
    assert ros.set_parameter('face_indices', [], Parameter.Type.INTEGER_ARRAY).successful
    assert list(ros.get_parameter('face_indices')) == []
    assert ros.node.settings().face_indices == ()
    # `ros2 param set /grasp_planner face_indices "[]"` sends an empty *bool* array: accepted as well.
    assert ros.set_parameter('face_indices', PAPER_FACES).successful
    assert ros.set_parameter('face_indices', [], Parameter.Type.BOOL_ARRAY).successful
    assert ros.node.settings().face_indices == ()
    response = ros.call(GetParameters, 'get_parameters', GetParameters.Request(names=['face_indices']))
    assert response.values[0].type == ParameterType.PARAMETER_INTEGER_ARRAY
    assert not ros.set_parameter('face_indices', [True], Parameter.Type.BOOL_ARRAY).successful


@pytest.mark.parametrize('name, value, words', [
    ('friction_coefficient', -1.0, 'friction'),
    ('friction_coefficient', 0.0, 'friction_coefficient'),
    ('friction_coefficient', math.nan, 'friction'),
    ('cone_edges', 2, 'cone_edges'),
    ('step_size', 0.0, 'step_size'),
    ('step_size', math.inf, 'step_size'),
    ('max_iterations', -1, 'max_iterations'),
    ('mesh_path', 'file://[unclosed/x.obj', 'mesh_path'),
    ('max_planning_time', 0.0, 'max_planning_time'),
    ('torque_scale', -1.0, 'torque'),
    ('search_method', 'x', 'search_method'),
    ('constraint11', 'maybe', 'constraint11'),
    ('stall_window', 1, 'stall_window'),
    ('boundary_tol', 0.0, 'boundary_tol'),
    ('certificates', 'yes', 'type'),
    ('mesh_path', '', 'mesh_path'),
    ('mesh_path', 'package://no_such_package_here/cube.obj', 'no_such_package_here'),
    ('mesh_path', 'http://example.com/cube.obj', 'scheme'),
    ('face_indices', [0, 1], 'at least 3'),
    ('face_indices', [0, 1, -2], 'face_indices'),
    ('finger_count', 2, 'finger_count'),
    ('max_restarts', -1, 'max_restarts'),
    ('seed', -1, 'seed'),
    ('refine_evaluations', -1, 'refine_evaluations'),
    ('frame_id', '', 'frame_id'),
    ('cone_edges', 'eight', 'type'),
])
def test_parameters_bad_values_are_refused_and_the_old_value_stays(ros, name, value, words):
    before = ros.get_parameter(name)
    result = ros.set_parameter(name, value)
    assert not result.successful
    assert words in result.reason, result.reason
    assert ros.get_parameter(name) == before
    assert ros.plan().success  # the node still plans with its old settings


def test_parameters_are_the_option_spec_and_match_the_yaml(ros):
    with open(ROOT / 'config' / 'grasp_planner.yaml') as f:
        yaml_values = yaml.safe_load(f)['grasp_planner']['ros__parameters']
    assert yaml_values == parameter_defaults()
    # Every plan option of the library is a parameter, with the library's default.
    assert [o.name for o in PARAMETERS] == [o.name for o in NODE_OPTIONS + PLAN_OPTIONS]
    assert {o.name: o.default for o in PLAN_OPTIONS}.items() <= parameter_defaults().items()
    names = list(yaml_values)
    response = ros.call(DescribeParameters, 'describe_parameters', DescribeParameters.Request(names=names))
    for opt, descriptor in zip(PARAMETERS, response.descriptors):
        assert descriptor.name == opt.name
        assert descriptor.read_only == (opt.name in ('max_concurrent_goals', 'goal_result_timeout')), opt.name
        assert descriptor.description.startswith(opt.doc)
        assert descriptor.additional_constraints == opt.range_text()
        value = ros.get_parameter(opt.name)
        assert (list(value) if opt.name == 'face_indices' else value) == yaml_values[opt.name], opt.name
    by_name = {d.name: d for d in response.descriptors}
    assert by_name['face_indices'].type == ParameterType.PARAMETER_INTEGER_ARRAY
    assert by_name['certificates'].type == ParameterType.PARAMETER_BOOL
    assert by_name['friction_coefficient'].floating_point_range[0].to_value == 10.0
    assert by_name['cone_edges'].integer_range[0].from_value == 3
    refused = ros.set_parameter('max_concurrent_goals', 4)  # sizes the executor: start-up only
    assert not refused.successful and 'read-only' in refused.reason


def test_the_paper_preset_file_is_the_preset():
    with open(ROOT / 'config' / 'paper_preset.yaml') as f:
        values = yaml.safe_load(f)['grasp_planner']['ros__parameters']
    assert values == PRESETS['paper']


def test_the_readme_parameter_table_is_the_spec():
    text = (ROOT / 'README.md').read_text()
    begin = text.index('<!-- parameters: begin')
    table = text[text.index('\n', begin) + 1:text.index('<!-- parameters: end -->')]
    assert table == readme_table(), 'README.md is stale: paste `python -m formclosure_ros.ros.parameters`'
    assert all(f'| `{o.name}` |' in table for o in PARAMETERS)


# -- bad requests ------------------------------------------------------------------------------------------

ON_FACES = [(2.0, 0, 0), (0, 2.0, 0), (0, 0, 2.0), (0, -2.0, 0)]
# request fields -> text the message must contain; {tmp} is a scratch directory.
BAD_REQUESTS = {
    'missing file': (dict(mesh_path='{tmp}/missing.obj'), 'not found'),
    'not a mesh': (dict(mesh_path='{tmp}/notes.stl'), 'notes.stl'),
    'directory': (dict(mesh_path='{tmp}'), 'directory'),
    'unknown package': (dict(mesh_path='package://no_such_package_here/cube.obj'), 'no_such_package_here'),
    'unparsable URI': (dict(mesh_path='file://[unclosed/x.obj'), 'cannot parse mesh URI'),
    'a FIFO': (dict(mesh_path='{tmp}/fifo.stl'), 'not a regular file (a FIFO)'),
    'compressed': (dict(mesh_path='{tmp}/part.stl.bz2'), 'compressed'),
    'truncated STL': (dict(mesh_path='{tmp}/truncated.stl'), 'not a complete binary STL'),
    'STL header claiming 10^9 triangles': (dict(mesh_path='{tmp}/lying.stl'), 'header says 1000000000'),
    'NaN vertex': (dict(mesh_path='{tmp}/nan.obj'), 'non-finite vertex'),
    'empty file': (dict(mesh_path='{tmp}/empty.stl'), 'no triangles'),
    'out of the share directory': (dict(mesh_path='package://formclosure_ros/../../../../etc/passwd'),
                                   'leaves the share directory'),
    '10,000 fingers': (dict(face_indices=list(range(10_000))), 'max_fingers = 32'),
    'too many wrenches': (dict(cone_edges=64), 'max_wrenches'),
    'face out of range': (dict(face_indices=[0, 1, 2, 9]), 'face index 9 out of range'),
    'negative face': (dict(face_indices=[0, 1, -1]), 'face_indices'),
    'two faces': (dict(face_indices=[0, 1]), 'at least 3'),
    'negative mu': (dict(friction_coefficient=-1.0), 'friction_coefficient'),
    'nan mu': (dict(friction_coefficient=math.nan), 'friction_coefficient'),
    'negative step': (dict(step_size=-0.5), 'step_size'),
    'two cone edges': (dict(cone_edges=2), 'cone_edges'),
    'too few points': (dict(face_indices=PAPER_FACES, points=ON_FACES[:3]),
                       '3 initial point(s) given for 4 faces'),
    'point off its face': (dict(face_indices=PAPER_FACES, points=[(5.0, 0, 0)] + ON_FACES[1:]), 'off face 0'),
    'nan point': (dict(face_indices=PAPER_FACES, points=[(math.nan, 0, 0)] + ON_FACES[1:]), 'finite'),
    'points without faces': (dict(points=ON_FACES), 'face_indices'),
}


def _write_broken_meshes(directory):
    import struct

    import trimesh
    stl = trimesh.creation.box((1, 1, 1)).export(file_type='stl')  # binary: 84 + 12 x 50 bytes
    (directory / 'truncated.stl').write_bytes(stl[:-30])
    (directory / 'lying.stl').write_bytes(stl[:80] + struct.pack('<I', 10 ** 9) + stl[84:])
    (directory / 'nan.obj').write_text('v nan 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 3 4\nf 1 4 2\n'
                                       'f 2 4 3\n')
    (directory / 'empty.stl').write_bytes(b'')


@pytest.mark.parametrize('case', sorted(BAD_REQUESTS))
def test_a_bad_request_is_answered_and_the_next_one_served(ros, tmp_path, case):
    (tmp_path / 'notes.stl').write_text('this is not a mesh\n')
    (tmp_path / 'part.stl.bz2').write_bytes(b'BZh9')
    _write_broken_meshes(tmp_path)
    os.mkfifo(tmp_path / 'fifo.stl')  # a read of it would block forever
    fields, words = BAD_REQUESTS[case]
    if 'mesh_path' in fields:
        fields = dict(fields, mesh_path=fields['mesh_path'].format(tmp=tmp_path))
    response = ros.plan(**fields)
    assert response.status == INVALID_REQUEST and not response.success, response.message
    assert words in response.message, response.message
    assert str(ROOT / 'install') not in response.message  # no install paths in answers
    assert response.termination_reason == 'invalid_request'
    assert response.iterations == 0 and len(response.fingertip_poses.poses) == 0
    assert all(math.isfinite(x) for x in (response.distance_difference, response.epsilon,
                                          response.torque_scale, response.planning_time))
    ros.drain()
    statuses = _statuses(ros.diagnostics)
    assert len(statuses) == 1 and statuses[0].level == DiagnosticStatus.ERROR
    assert words in statuses[0].message
    assert ros.poses == []
    assert ros.plan().status == FORM_CLOSURE


def test_an_empty_yaml_list_means_automatic_faces(planner_graph):
    # rcl's YAML parser gives an empty list ("face_indices: []") as an untyped, unset value.
    graph = planner_graph(overrides=[Parameter('face_indices', Parameter.Type.NOT_SET)])
    assert graph.node.settings().face_indices == ()
    response = graph.call(GetParameters, 'get_parameters', GetParameters.Request(names=['face_indices']))
    assert response.values[0].type == ParameterType.PARAMETER_INTEGER_ARRAY
    assert list(response.values[0].integer_array_value) == []


def test_automatic_faces(ros):
    assert ros.set_parameter('finger_count', 3).successful
    assert ros.set_parameter('friction_coefficient', 0.3).successful
    response = ros.plan()
    assert response.success, response.message
    assert len(set(response.face_indices)) == 3 and len(response.fingertip_poses.poses) == 3
    ros.drain()
    iterations, finals = _iteration_and_final(ros)
    # The history covers every face set tried, one diagnostics message per record, each naming its faces.
    assert len(iterations) == len(response.distance_history) and len(finals) == 1
    assert finals[0][1]['face_indices'] == str(list(response.face_indices))
    tried = {v['face_indices'] for _, v in iterations}
    assert str(list(response.face_indices)) in tried and len(tried) > 1


def test_an_unexpected_exception_is_answered_and_logged(ros):
    def broken_loader(path, **limits):
        raise RuntimeError('disk on fire')

    ros.node.objects.meshes = MeshCache(loader=broken_loader)
    response = ros.plan()
    assert response.status == NOT_FOUND and not response.success
    assert 'disk on fire' in response.message and response.termination_reason == 'error'
    ros.drain()
    assert _statuses(ros.diagnostics)[0].level == DiagnosticStatus.ERROR
    faces = ros.list_faces()
    assert not faces.success and 'disk on fire' in faces.message
    ros.node.objects.meshes = MeshCache()
    assert ros.plan().success


def test_infeasible_faces(ros):
    response = ros.plan(face_indices=[0, 1, 2], friction_coefficient=0.1)
    assert response.status == INFEASIBLE and not response.success
    assert response.termination_reason == 'infeasible' and 'infeasible' in response.message
    assert response.iterations == 0 and len(response.distance_history) <= 1  # at most the initial grasp
    assert all(math.isfinite(d) for d in response.distance_history)
    assert math.isfinite(response.distance_difference)  # 0.0 when nothing was tested, never NaN
    assert list(response.face_indices) == [0, 1, 2] and len(response.fingertip_poses.poses) == 0
    ros.drain()
    iterations, finals = _iteration_and_final(ros)
    assert len(iterations) == len(response.distance_history)
    assert len(finals) == 1 and finals[0][0].level == DiagnosticStatus.WARN
    assert len(ros.poses) == len(response.distance_history)  # no final PoseArray: no grasp


def test_every_outcome_has_its_srv_constant():
    assert set(convert.STATUS_CODES) == set(PlanStatus)
    assert len(set(convert.STATUS_CODES.values())) == len(PlanStatus)
    spelled = {convert.SRV_TERMINATION.get(t, str(t)) for t in Termination}
    assert 'invalid_request' in spelled and 'invalid_input' not in spelled
    assert len(spelled) == len(Termination)


# -- list_faces --------------------------------------------------------------------------------------------

def test_list_faces_of_the_cube(ros, cube_path):
    for mesh_path in ('', str(cube_path)):
        response = ros.list_faces(mesh_path)
        assert response.success, response.message
        assert list(response.indices) == list(range(6))
        normals = [(n.x, n.y, n.z) for n in response.normals]
        np.testing.assert_allclose(normals, CUBE_NORMALS, atol=1e-12)
        centroids = [(c.x, c.y, c.z) for c in response.centroids]
        np.testing.assert_allclose(centroids, 2.0 * np.array(CUBE_NORMALS), atol=1e-12)
        np.testing.assert_allclose(response.areas, [16.0] * 6)
        assert list(response.vertex_counts) == [4] * 6
        assert response.triangles == response.triangles_in_file == 12 and response.triangles_dropped == 0
        assert response.bodies_in_file == 1 and not response.bodies_merged and response.watertight
        assert response.center_of_mass_source == 'volume' and response.characteristic_length > 0
        assert '12 triangles, closed' in response.surface_summary and 'closed' in response.message


def test_list_faces_reports_a_union_and_dropped_triangles(ros, tmp_path):
    """Two overlapping boxes and a duplicated triangle: the union, and what was dropped, are reported."""
    import trimesh
    first = trimesh.creation.box(extents=(2.0, 1.0, 1.0))
    second = trimesh.creation.box(extents=(1.0, 2.0, 1.0))
    pieces = trimesh.util.concatenate([first, second])
    pieces = trimesh.Trimesh(pieces.vertices, np.vstack([pieces.faces, pieces.faces[:1]]), process=False)
    path = tmp_path / 'cross.obj'
    pieces.export(path)
    response = ros.list_faces(str(path))
    assert response.success, response.message
    assert response.bodies_in_file == 2 and response.bodies_merged and response.watertight
    assert response.triangles_in_file == 25 and response.triangles_dropped == 1
    assert 'union of 2 closed bodies' in response.surface_summary


def test_list_faces_of_a_missing_file(ros, tmp_path):
    response = ros.list_faces(str(tmp_path / 'missing.stl'))
    assert not response.success and 'not found' in response.message
    assert list(response.indices) == []
    assert ros.list_faces().success


# -- concurrency -------------------------------------------------------------------------------------------

def test_a_long_plan_does_not_freeze_the_node(planner_graph, paper_random_start):
    graph = planner_graph(MultiThreadedExecutor, overrides=[
        *PAPER_PARAMETERS, Parameter('max_planning_time', value=2.0)], subscribe=False)
    graph.client(ListFaces, 'list_faces')
    graph.client(GetParameters, 'get_parameters')
    plan = graph.plan_async(face_indices=PAPER_FACES, points=paper_random_start, step_size=1e-4,
                            max_iterations=100000)
    graph.spin_until(lambda: graph.node.meshes.hits + graph.node.meshes.loads > 0, timeout=1.0)
    for _ in range(3):
        assert graph.list_faces().success
        assert graph.get_parameter('search_method') == 'paper'
    # A parameter set during the plan does not change it: the request took a snapshot.
    assert graph.set_parameter('frame_id', 'changed_during_the_plan').successful
    assert not plan.done(), 'the plan ended before the other services were answered'
    graph.executor.spin_until_future_complete(plan, timeout_sec=TIMEOUT)
    response = plan.result()
    assert response.status == NOT_FOUND and response.termination_reason == 'time_limit'
    assert response.fingertip_poses.header.frame_id == 'grasped_object'
    assert response.planning_time >= 2.0  # a time-limited plan cannot end before its limit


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


def _long_plan_request(points) -> PlanGrasp.Request:
    """Example 1 from the paper's random start with a tiny fixed step: runs to its time limit."""
    request = PlanGrasp.Request(face_indices=PAPER_FACES, step_size=1e-4, max_iterations=1_000_000)
    request.initial_points = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in points]
    return request


def test_a_plan_whose_clients_have_all_gone_is_stopped(planner_graph, paper_random_start):
    """The only client of a 60 s plan leaves: the plan stops within the watch period, and the node
    serves the next request at once."""
    graph = planner_graph(MultiThreadedExecutor, overrides=[
        *PAPER_PARAMETERS, Parameter('max_planning_time', value=60.0)], subscribe=False)
    leaving = rclpy.create_node('leaving_client', context=graph.context)
    graph.executor.add_node(leaving)
    client = leaving.create_client(PlanGrasp, '/grasp_planner/plan_grasp')
    assert client.wait_for_service(timeout_sec=TIMEOUT)
    client.call_async(_long_plan_request(paper_random_start))
    assert graph.spin_until(lambda: graph.node.plans_in_flight() == 1, timeout=TIMEOUT)
    assert not graph.spin_until(lambda: graph.node.plans_in_flight() == 0, timeout=1.0)  # it is running
    graph.executor.remove_node(leaving)
    leaving.destroy_node()
    assert graph.spin_until(lambda: graph.node.plans_in_flight() == 0, timeout=TIMEOUT), \
        'the plan kept running after its client had gone'
    assert graph.plan(face_indices=PAPER_FACES).success


def test_a_plan_is_not_stopped_while_a_client_that_may_have_sent_it_stays(planner_graph, paper_random_start):
    graph = planner_graph(MultiThreadedExecutor, overrides=[
        *PAPER_PARAMETERS, Parameter('max_planning_time', value=1.5)], subscribe=False)
    staying = graph.client(PlanGrasp, 'plan_grasp')  # a second client of the service, present throughout
    leaving = rclpy.create_node('leaving_client', context=graph.context)
    client = leaving.create_client(PlanGrasp, '/grasp_planner/plan_grasp')
    assert client.wait_for_service(timeout_sec=TIMEOUT) and staying.service_is_ready()
    plan = staying.call_async(_long_plan_request(paper_random_start))
    assert graph.spin_until(lambda: graph.node.plans_in_flight() == 1, timeout=TIMEOUT)
    leaving.destroy_node()
    graph.executor.spin_until_future_complete(plan, timeout_sec=TIMEOUT)
    assert plan.result().termination_reason == 'time_limit'  # answered, not stopped


# -- mesh cache --------------------------------------------------------------------------------------------

def test_a_mesh_used_again_is_not_loaded_again(ros, tmp_path, cube_path):
    mesh = tmp_path / 'cube.obj'
    shutil.copy(cube_path, mesh)
    cache = ros.node.meshes
    loads = cache.loads
    assert ros.plan(mesh_path=str(mesh)).success
    assert ros.plan(mesh_path=str(mesh)).success
    assert ros.list_faces(str(mesh)).success
    assert cache.loads == loads + 1 and cache.hits >= 2
    st = mesh.stat()
    os.utime(mesh, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))  # "touched": a new mtime
    assert ros.plan(mesh_path=str(mesh)).success
    assert cache.loads == loads + 2
    assert sum(1 for key in cache._entries if key[0] == os.path.realpath(mesh)) == 1  # old version dropped


def test_the_mesh_cache_is_bounded_by_memory(tmp_path):
    import trimesh
    paths = []
    for i in range(4):
        paths.append(str(tmp_path / f'm{i}.stl'))
        trimesh.creation.icosphere(3).export(paths[-1])            # 1280 triangles each
    one = object_bytes(load_object(paths[0]))
    cache = MeshCache(capacity_bytes=int(2.5 * one))
    for p in paths[:2]:
        cache.get(p)
    cache.get(paths[0])          # most recently used now
    cache.get(paths[2])          # evicts paths[1]: three would not fit
    assert len(cache) == 2 and cache.loads == 3 and cache.bytes <= cache.capacity_bytes
    cache.get(paths[0])
    assert cache.hits == 2
    cache.get(paths[1])          # loaded again
    assert cache.loads == 4
    tiny = MeshCache(capacity_bytes=one // 2)
    tiny.get(paths[3])
    assert len(tiny) == 0 and tiny.bytes == 0  # larger than the whole cache: not kept
    with pytest.raises(InvalidInputError, match='not found'):
        MeshCache().get(str(tmp_path / 'nothing.obj'))


@pytest.mark.parametrize('make', [
    lambda trimesh: trimesh.creation.uv_sphere(radius=0.1, count=[64, 64]),          # curved: a face each
    lambda trimesh: trimesh.creation.annulus(r_min=0.02, r_max=0.05, height=0.03, sections=500),
    lambda trimesh: trimesh.creation.box((1, 2, 3)).subdivide().subdivide().subdivide().subdivide(),
], ids=['sphere', 'annulus', 'fine box'])
def test_the_cache_estimate_is_the_memory_an_object_holds(tmp_path, make):
    """The cache's figure of an object is within 25 % of what tracemalloc finds it holds (shapes and
    sizes other than those the constants were measured on)."""
    import gc
    import tracemalloc

    import trimesh
    path = tmp_path / 'object.stl'
    make(trimesh).export(path)
    gc.collect()
    tracemalloc.start()
    try:
        obj = load_object(path)
        gc.collect()
        held, _ = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert 0.75 * held < object_bytes(obj) < 1.25 * held, (held, object_bytes(obj))


def test_meshes_come_only_from_the_allowed_directories(ros, tmp_path, cube_path):
    inside = tmp_path / 'allowed'
    inside.mkdir()
    shutil.copy(cube_path, inside / 'cube.obj')
    (tmp_path / 'elsewhere.obj').symlink_to(inside / 'cube.obj')  # a link into it is its real path
    assert ros.set_parameter('mesh_directories', str(inside)).successful
    assert ros.plan(mesh_path=str(inside / 'cube.obj')).success
    assert ros.plan(mesh_path=str(tmp_path / 'elsewhere.obj')).success
    refused = ros.plan(mesh_path=str(cube_path))
    assert refused.status == INVALID_REQUEST and 'mesh_directories' in refused.message
    assert not ros.list_faces(str(cube_path)).success
    assert ros.set_parameter('mesh_directories', '').successful
    assert ros.plan(mesh_path=str(cube_path)).success


def test_a_replaced_file_with_its_old_mtime_is_loaded_again(ros, tmp_path, cube_path):
    """cp -p / rsync -t keep the mtime and the size; the key has the inode and the ctime too."""
    import trimesh
    mesh = tmp_path / 'part.stl'
    trimesh.creation.box(extents=(1.0, 1.0, 1.0)).export(mesh)
    first = ros.list_faces(str(mesh))
    st = mesh.stat()
    other = tmp_path / 'other.stl'
    trimesh.creation.box(extents=(3.0, 1.0, 1.0)).export(other)   # same size, other geometry
    assert other.stat().st_size == st.st_size
    os.replace(other, mesh)
    os.utime(mesh, ns=(st.st_atime_ns, st.st_mtime_ns))
    second = ros.list_faces(str(mesh))
    assert sorted(first.areas) != sorted(second.areas)  # not the stale object


# -- conversions -------------------------------------------------------------------------------------------

def test_mesh_uris_resolve():
    share = resolve_mesh_uri('package://formclosure_ros/meshes/example1_cube.obj')
    assert os.path.isfile(share)
    assert resolve_mesh_uri('file:///tmp/a%20b.obj') == '/tmp/a b.obj'
    assert resolve_mesh_uri('file://localhost/tmp/x.obj') == '/tmp/x.obj'
    assert resolve_mesh_uri('meshes/x.obj') == 'meshes/x.obj'
    for bad in ('', '  ', 'package://formclosure_ros', 'package://no_such_package_here/x.obj',
                'ftp://host/x.obj', 'file://otherhost/x.obj'):
        with pytest.raises(InvalidInputError):
            resolve_mesh_uri(bad)


def test_non_finite_floats_do_not_reach_the_response():
    assert convert.finite(math.nan) == 0.0 and convert.finite(-math.inf) == 0.0
    assert convert.finite(1.5) == 1.5


def test_eight_clients_at_once_are_all_answered(planner_graph, tmp_path):
    """8 client nodes send plans (good and bad) and face lists at once; every call is answered right."""
    graph = planner_graph(MultiThreadedExecutor, subscribe=False)
    (tmp_path / 'junk.stl').write_text('not a mesh\n')
    clients = []
    for k in range(8):
        node = rclpy.create_node(f'client_{k}', context=graph.context)
        graph.executor.add_node(node)
        graph.nodes.append(node)
        clients.append((node.create_client(PlanGrasp, SERVICE + 'plan_grasp'),
                        node.create_client(ListFaces, SERVICE + 'list_faces')))
    for plan, faces in clients:
        assert plan.wait_for_service(timeout_sec=TIMEOUT) and faces.wait_for_service(timeout_sec=TIMEOUT)
    futures = []
    for k, (plan, faces) in enumerate(clients):
        bad = k % 3 == 2
        request = PlanGrasp.Request(mesh_path=str(tmp_path / 'junk.stl')) if bad else PlanGrasp.Request()
        futures.append(('bad' if bad else 'good', plan.call_async(request)))
        futures.append(('faces', faces.call_async(ListFaces.Request())))
    assert graph.spin_until(lambda: all(f.done() for _, f in futures), timeout=60.0)
    for kind, future in futures:
        response = future.result()
        if kind == 'good':
            assert response.status == FORM_CLOSURE, response.message
        elif kind == 'bad':
            assert response.status == INVALID_REQUEST and 'junk.stl' in response.message
        else:
            assert response.success and len(response.indices) == 6


def test_a_mesh_of_many_pieces_is_refused_or_stopped_and_never_cached(ros, tmp_path):
    """More than max_pieces: INVALID_REQUEST naming the limit; a clean-up of pieces past the time limit:
    NOT_FOUND, time_limit, and not cached (the next request loads the mesh again)."""
    import trimesh
    apart = tmp_path / 'apart.stl'
    trimesh.util.concatenate([trimesh.creation.box(bounds=[[3 * k, 0, 0], [3 * k + 1, 1, 1]])
                              for k in range(3)]).export(apart)
    assert ros.set_parameter('max_pieces', 2).successful
    refused = ros.plan(mesh_path=str(apart))
    assert refused.status == INVALID_REQUEST and 'apart.stl' in refused.message, refused.message
    assert '3 separate pieces, more than max_pieces = 2' in refused.message
    overlapping = tmp_path / 'overlapping.stl'
    trimesh.util.concatenate([trimesh.creation.box(bounds=[[0, 0, 0], [4, 1, 1]]),
                              trimesh.creation.box(bounds=[[0, 0, 0], [1, 4, 1]])]).export(overlapping)
    entries, loads = len(ros.node.meshes), ros.node.meshes.loads
    assert ros.set_parameter('max_planning_time', 1e-6).successful
    late = ros.plan(mesh_path=str(overlapping))
    assert (late.status, late.termination_reason) == (NOT_FOUND, 'time_limit'), late.message
    assert 'clean-up' in late.message and len(ros.node.meshes) == entries
    assert ros.set_parameter('max_planning_time', 5.0).successful
    assert ros.plan(mesh_path=str(overlapping), friction_coefficient=0.5).success
    assert ros.node.meshes.loads == loads + 1 and len(ros.node.meshes) == entries + 1


def test_shutdown_stops_list_faces_in_a_mesh_clean_up(ros, tmp_path):
    """~/list_faces of a mesh of 250 boxes in a row across gaps (a clean-up of about half a second here)
    is stopped by the node's shutdown cancel and answered with the reason."""
    import threading

    import trimesh

    from formclosure_ros.benchmarks.pieces_benchmark import boxes as boxes_in_a_row
    boxes = tmp_path / 'boxes.obj'  # text: the gaps of 1e-5 survive (a float32 STL closes them)
    trimesh.Trimesh(*boxes_in_a_row(250, 1.0 + 1e-5), process=False).export(boxes)
    timer = threading.Timer(0.1, ros.node.cancel_plans)
    timer.start()
    try:
        listed = ros.list_faces(str(boxes))
    finally:
        timer.cancel()
    assert not listed.success and 'clean-up was stopped (cancelled)' in listed.message, listed.message
    assert len(ros.node.meshes) == 0
