"""formclosure_ros: fingertip positions for a form-closure grasp on a polyhedron.

The solver modules (everything but :mod:`formclosure_ros.ros.node` and
:mod:`formclosure_ros.ros.demo_client`) import no ROS, so the CLI, the tests, the
benchmark and the ROS 2 node all run the same code.  The method is Ding, Liu
and Wang, "Computation of Fingertip Positions for a Form-Closure Grasp",
ICRA 2001.
"""
