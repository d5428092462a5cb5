"""The ROS 2 node ``grasp_planner``: its parts, parameters, message conversions, demo and client."""
