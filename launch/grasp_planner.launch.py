"""Start the grasp_planner node with the installed parameters file.

    ros2 launch formclosure_ros grasp_planner.launch.py [mesh_path:=URI] [params_file:=FILE]
        [managed:=true] [rviz:=true]

``managed:=true`` starts the managed (lifecycle) node: it waits, unconfigured, for ``configure`` and
``activate`` on ``/grasp_planner/change_state``.  ``launch/grasp_planner.launch.xml`` is the same in XML.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare

PACKAGE = 'formclosure_ros'


def generate_launch_description() -> LaunchDescription:
    share = FindPackageShare(PACKAGE)
    arguments = [
        DeclareLaunchArgument('mesh_path', default_value='package://formclosure_ros/meshes/example1_cube.obj',
                              description='The mesh planned when a request names none (a path, file:// '
                                          'or package:// URI).'),
        DeclareLaunchArgument('params_file',
                              default_value=PathJoinSubstitution([share, 'config', 'grasp_planner.yaml']),
                              description='The parameters file of the node.'),
        DeclareLaunchArgument('managed', default_value='false',
                              description='true: a managed (lifecycle) node, unconfigured until configured '
                                          'and activated.'),
        DeclareLaunchArgument('rviz', default_value='false',
                              description='true: start RViz with config/grasp_planner.rviz.'),
    ]
    planner = Node(
        package=PACKAGE, executable='grasp_planner_node', name='grasp_planner', output='screen',
        parameters=[LaunchConfiguration('params_file'),
                    {'mesh_path': LaunchConfiguration('mesh_path'),
                     'managed': ParameterValue(LaunchConfiguration('managed'), value_type=bool)}])
    rviz = Node(
        package='rviz2', executable='rviz2', name='rviz2', output='screen',
        arguments=['-d', PathJoinSubstitution([share, 'config', 'grasp_planner.rviz'])],
        condition=IfCondition(LaunchConfiguration('rviz')))
    return LaunchDescription(arguments + [planner, rviz])
