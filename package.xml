<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>formclosure_ros</name>
  <version>0.1.0</version>
  <description>
    Fingertip positions for a form-closure grasp on a polyhedral object
    (Ding, Liu and Wang, ICRA 2001), as a library, a CLI and a ROS 2 node.
  </description>
  <maintainer email="maintainers@formclosure-ros.dev">formclosure_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- Run dependencies: exactly what the node, the library and the CLI import (a test checks it). -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>action_msgs</exec_depend>
  <exec_depend>shape_msgs</exec_depend>
  <exec_depend>formclosure_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <!-- the launch files (launch/): Python and XML front ends; rviz:=true starts rviz2 -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>launch_xml</exec_depend>
  <exec_depend>rviz2</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <!-- pip-only rosdep keys: these come from PyPI (see requirements.txt), not from apt.
       python3-trimesh-pip is in rosdistro's rosdep/python.yaml; python3-osqp-pip and
       python3-highspy-pip are not (yet): rosdep users need a local rule mapping them to pip. -->
  <exec_depend>python3-trimesh-pip</exec_depend>
  <exec_depend>python3-osqp-pip</exec_depend>
  <exec_depend>python3-highspy-pip</exec_depend>
  <!-- used through trimesh.boolean (engine="manifold"), not imported by name -->
  <exec_depend>python3-manifold3d-pip</exec_depend>
  <!-- the generalized winding number of a triangle soup (geometry/solid.py) -->
  <exec_depend>python3-libigl-pip</exec_depend>
  <!-- trimesh.proximity's triangle index (geometry/surface.py: do the parts of a soup touch) -->
  <exec_depend>python3-rtree</exec_depend>
  <!-- used by trimesh: fix_normals (winding of closed meshes), text decoding of ASCII mesh files -->
  <exec_depend>python3-networkx</exec_depend>
  <exec_depend>python3-charset-normalizer</exec_depend>
  <!-- formclosure-batch: Dask (a local or remote cluster); Parquet: the grasp database (the node reads it) -->
  <exec_depend>python3-dask</exec_depend>
  <exec_depend>python3-distributed</exec_depend>
  <exec_depend>python3-pyarrow-pip</exec_depend>
  <!-- a hand from a URDF (hand/): Pinocchio and its collision library coal, from PyPI as pin -->
  <exec_depend>pinocchio</exec_depend>
  <exec_depend>coal</exec_depend>
  <!-- scene files of the command lines (formclosure-plan, formclosure-batch) -->
  <exec_depend>python3-yaml</exec_depend>

  <!-- Tests, and the optional parts the tests run: the CLI's figure (setup.py extra "plot") and the
       benchmarks (extra "benchmark"). -->
  <test_depend>ament_flake8</test_depend>
  <test_depend>python3-flake8</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-matplotlib</test_depend>
  <test_depend>python3-psutil</test_depend>
  <test_depend>unique_identifier_msgs</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
