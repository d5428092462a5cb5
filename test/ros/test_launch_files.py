"""The launch files and the RViz config, checked without ``launch`` or ``rviz2`` (neither installs here):
both launch front ends say the same, everything they name exists in the install space, and RViz listens
to what the node publishes, with the node's QoS."""

import ast
import os
import re
import xml.etree.ElementTree as ET

import pytest
import yaml
from ament_index_python.packages import get_package_share_directory
from geometry_msgs.msg import PoseArray
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from visualization_msgs.msg import MarkerArray

from formclosure_ros.ros.parameters import DEFAULT_MESH_URI, PARAMETER_NAMES, NodeSettings, parameter_defaults
from formclosure_ros.ros.process import NODE_EXECUTABLE, installed_executable
from formclosure_ros.ros.publishers import POSES_QOS
from node_testing import ROOT

PACKAGE = 'formclosure_ros'
LAUNCH = ROOT / 'launch'
SHARE_SUBSTITUTION = re.compile(r'\$\(find-pkg-share (\w+)\)/([\w./-]+)')


def _python_launch():
    """(arguments: name -> default, nodes: [keyword arguments]) of the Python launch file, from its AST."""
    source = (LAUNCH / 'grasp_planner.launch.py').read_text()
    tree = ast.parse(source)
    compile(source, 'grasp_planner.launch.py', 'exec')
    arguments, nodes = {}, []
    for call in (n for n in ast.walk(tree) if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)):
        keywords = {k.arg: k.value for k in call.keywords}
        if call.func.id == 'DeclareLaunchArgument':
            default = keywords['default_value']
            arguments[call.args[0].value] = default.value if isinstance(default, ast.Constant) else default
        elif call.func.id == 'Node':
            nodes.append(keywords)
    return tree, arguments, nodes


def _xml_launch():
    return ET.parse(LAUNCH / 'grasp_planner.launch.xml').getroot()


def _share_file(text):
    """The installed file a ``$(find-pkg-share pkg)/path`` names (only our package's are checked)."""
    package, path = SHARE_SUBSTITUTION.search(text).groups()
    assert package == PACKAGE
    return os.path.join(get_package_share_directory(package), path)


def test_both_front_ends_declare_the_same_arguments():
    _, arguments, _ = _python_launch()
    xml_arguments = {a.get('name'): a.get('default') for a in _xml_launch().iter('arg')}
    assert set(arguments) == set(xml_arguments) == {'mesh_path', 'params_file', 'managed', 'rviz'}
    assert arguments['mesh_path'] == xml_arguments['mesh_path'] == DEFAULT_MESH_URI
    assert arguments['managed'] == xml_arguments['managed'] == 'false'
    assert str(parameter_defaults()['managed']).lower() == 'false'
    assert arguments['rviz'] == xml_arguments['rviz'] == 'false'
    for argument in _xml_launch().iter('arg'):
        assert argument.get('description'), argument.get('name')


def test_the_xml_starts_the_installed_node_with_the_installed_parameters_file():
    root = _xml_launch()
    planner, rviz = root.findall('node')
    assert (planner.get('pkg'), planner.get('exec'), planner.get('name')) == \
        (PACKAGE, NODE_EXECUTABLE, 'grasp_planner')
    assert os.access(installed_executable(planner.get('exec')), os.X_OK)
    params_file = {a.get('name'): a.get('default') for a in root.iter('arg')}['params_file']
    installed = _share_file(params_file)
    assert installed.endswith('config/grasp_planner.yaml') and os.path.isfile(installed)
    named = [p.get('name') for p in planner.iter('param') if p.get('name')]
    assert named == ['mesh_path', 'managed'] and set(named) <= PARAMETER_NAMES
    assert [p.get('from') for p in planner.iter('param') if p.get('from')] == ['$(var params_file)']
    # the parameters file is the node's: every key a parameter, under the node's name
    with open(installed) as f:
        values = yaml.safe_load(f)['grasp_planner']['ros__parameters']
    assert set(values) <= PARAMETER_NAMES
    assert (rviz.get('pkg'), rviz.get('exec'), rviz.get('if')) == ('rviz2', 'rviz2', '$(var rviz)')
    assert os.path.isfile(_share_file(rviz.get('args')))


def test_the_python_file_starts_the_same_node_with_the_same_parameters():
    tree, arguments, nodes = _python_launch()
    functions = [n.name for n in tree.body if isinstance(n, ast.FunctionDef)]
    assert 'generate_launch_description' in functions
    planner = next(n for n in nodes if ast.literal_eval(n['executable']) == NODE_EXECUTABLE)
    assert ast.literal_eval(planner['name']) == 'grasp_planner'
    assert ast.unparse(planner['package']) == 'PACKAGE'
    parameters = planner['parameters']
    dicts = [e for e in parameters.elts if isinstance(e, ast.Dict)]
    keys = [ast.literal_eval(k) for d in dicts for k in d.keys]
    assert keys == ['mesh_path', 'managed'] and set(keys) <= PARAMETER_NAMES
    assert "LaunchConfiguration('params_file')" in ast.unparse(parameters.elts[0])
    share_paths = [ast.unparse(n) for n in ast.walk(tree) if isinstance(n, ast.List)
                   and ast.unparse(n).startswith('[share')]
    assert "[share, 'config', 'grasp_planner.yaml']" in share_paths
    assert "[share, 'config', 'grasp_planner.rviz']" in share_paths
    share = get_package_share_directory(PACKAGE)
    for path in share_paths:
        parts = ast.literal_eval(path.replace('share', repr(share), 1))
        assert os.path.isfile(os.path.join(*parts)), parts


def test_the_launch_files_are_installed():
    share = get_package_share_directory(PACKAGE)
    for name in ('grasp_planner.launch.py', 'grasp_planner.launch.xml'):
        with open(os.path.join(share, 'launch', name)) as installed:
            assert installed.read() == (LAUNCH / name).read_text()


@pytest.fixture(scope='module')
def rviz_config():
    with open(os.path.join(get_package_share_directory(PACKAGE), 'config', 'grasp_planner.rviz')) as f:
        return yaml.safe_load(f)


def test_rviz_shows_what_the_node_publishes_with_its_qos(rviz_config, ros):
    manager = rviz_config['Visualization Manager']
    assert manager['Global Options']['Fixed Frame'] == NodeSettings().frame_id
    displays = {d['Class']: d for d in manager['Displays']}
    published = {p.topic_name: p.msg_type for p in ros.node.publishers}  # the node's own
    for display, type_ in (('rviz_default_plugins/MarkerArray', MarkerArray),
                           ('rviz_default_plugins/PoseArray', PoseArray)):
        topic = displays[display]['Topic']
        assert published[topic['Value']] is type_
        assert topic['Reliability Policy'] == 'Reliable'
        assert POSES_QOS.reliability is ReliabilityPolicy.RELIABLE
        assert topic['Durability Policy'] == 'Transient Local' and \
            POSES_QOS.durability is DurabilityPolicy.TRANSIENT_LOCAL
        assert topic['Depth'] == POSES_QOS.depth
        assert displays[display]['Enabled'] is True
