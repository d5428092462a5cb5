"""The ROS 2 adapter: the ``grasp_planner`` node, its parameters, message conversions, demo client."""
