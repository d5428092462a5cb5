<?xml version="1.0"?>
<!-- Start the grasp_planner node with the installed parameters file: the same as grasp_planner.launch.py.
     ros2 launch formclosure_ros grasp_planner.launch.xml [mesh_path:=URI] [params_file:=FILE]
         [managed:=true] [rviz:=true] -->
<launch>
  <arg name="mesh_path" default="package://formclosure_ros/meshes/example1_cube.obj"
       description="The mesh planned when a request names none (a path, file:// or package:// URI)."/>
  <arg name="params_file" default="$(find-pkg-share formclosure_ros)/config/grasp_planner.yaml"
       description="The parameters file of the node."/>
  <arg name="managed" default="false"
       description="true: a managed (lifecycle) node, unconfigured until configured and activated."/>
  <arg name="rviz" default="false" description="true: start RViz with config/grasp_planner.rviz."/>

  <node pkg="formclosure_ros" exec="grasp_planner_node" name="grasp_planner" output="screen">
    <param from="$(var params_file)"/>
    <param name="mesh_path" value="$(var mesh_path)"/>
    <param name="managed" value="$(var managed)"/>
  </node>
  <node pkg="rviz2" exec="rviz2" name="rviz2" output="screen" if="$(var rviz)"
        args="-d $(find-pkg-share formclosure_ros)/config/grasp_planner.rviz"/>
</launch>
