"""The node's parameters (``ros/parameters.py``): set and refused values, the option spec, the shipped
yaml files and the README table.
"""

import math

import pytest
import yaml
from formclosure_interfaces.srv import PlanGrasp
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import DescribeParameters, GetParameters
from rclpy.parameter import Parameter

from formclosure_ros.common.options import PLAN_OPTIONS, PRESETS, PlanOptions
from formclosure_ros.ros.parameters import NODE_OPTIONS, PARAMETERS, parameter_defaults, readme_table

from node_testing import INFEASIBLE, INVALID_REQUEST, NOT_FOUND, PAPER_FACES, ROOT, plan_request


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
    # files and folders: checked when set, not at the next request
    ('mesh_path', '/no/such/mesh.stl', 'no such file'),
    ('mesh_path', str(ROOT / 'meshes'), 'no such file'),                   # a directory, not a file
    ('grasp_database', '/no/such/grasps', 'grasp_database'),
    ('grasp_database', str(ROOT / 'meshes' / 'example1_cube.obj'), 'not a folder'),
    ('mesh_directories', f'{ROOT}:/no/such/directory', "'/no/such/directory' is not a directory"),
])
def test_parameters_bad_values_are_refused_and_the_old_value_stays(ros, name, value, words):
    before = ros.get_parameter(name)
    result = ros.set_parameter(name, value)
    assert not result.successful
    assert words in result.reason, result.reason
    assert ros.get_parameter(name) == before
    assert ros.plan().success  # the node still plans with its old settings


def test_parameters_are_the_option_spec_and_match_the_yaml(planner_graph):
    ros = planner_graph(overrides=[Parameter('ascent_patience', value=PlanOptions().ascent_patience)])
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
        read_only = ('max_concurrent_goals', 'goal_queue_size', 'goal_result_timeout', 'managed')
        assert descriptor.read_only == (opt.name in read_only), opt.name
        assert descriptor.description.startswith(opt.doc)
        assert descriptor.additional_constraints == opt.range_text()
        value = ros.get_parameter(opt.name)
        arrays = ('face_indices', 'mesh_scale', 'fingertip_offset', 'fingertip_links')
        assert (list(value) if opt.name in arrays else value) == yaml_values[opt.name], opt.name
    by_name = {d.name: d for d in response.descriptors}
    assert by_name['face_indices'].type == ParameterType.PARAMETER_INTEGER_ARRAY
    assert by_name['mesh_scale'].type == ParameterType.PARAMETER_DOUBLE_ARRAY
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


def test_an_empty_yaml_list_means_automatic_faces(planner_graph):
    # rcl's YAML parser gives an empty list ("face_indices: []") as an untyped, unset value.
    graph = planner_graph(overrides=[Parameter('face_indices', Parameter.Type.NOT_SET)])
    assert graph.node.settings().face_indices == ()
    response = graph.call(GetParameters, 'get_parameters', GetParameters.Request(names=['face_indices']))
    assert response.values[0].type == ParameterType.PARAMETER_INTEGER_ARRAY
    assert list(response.values[0].integer_array_value) == []


def test_files_a_start_up_names_are_checked_and_said(planner_graph, capfd):
    """At start-up a file that cannot be used is a warning naming the parameter; the node starts and a
    request that names a mesh is served."""
    graph = planner_graph(overrides=[Parameter('mesh_path', value='/no/such/mesh.stl'),
                                     Parameter('grasp_database', value='/no/such/grasps'),
                                     Parameter('mesh_directories', value=f'{ROOT}:/no/such/directory')],
                          subscribe=False)
    log = capfd.readouterr().err
    assert "mesh_path: '/no/such/mesh.stl': no such file" in log
    assert "grasp_database: '/no/such/grasps' is not a folder" in log
    assert "mesh_directories: '/no/such/directory' is not a directory" in log
    answer = graph.plan()
    assert answer.status == INVALID_REQUEST and '/no/such/mesh.stl' in answer.message
    assert graph.plan(mesh_path=str(ROOT / 'meshes' / 'example1_cube.obj')).success


def test_an_object_pose_without_a_frame_is_refused_unless_it_is_the_identity(ros):
    request = plan_request(face_indices=PAPER_FACES)
    request.object_pose.pose.position.x = 0.6  # no header.frame_id: in which frame?
    answer = ros.call(PlanGrasp, 'plan_grasp', request)
    assert answer.status == INVALID_REQUEST and 'no header.frame_id' in answer.message
    request.object_pose.pose.position.x = 0.0
    request.object_pose.pose.orientation.w = 0.0  # a quaternion nobody filled in: the identity
    assert ros.call(PlanGrasp, 'plan_grasp', request).success
