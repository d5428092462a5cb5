"""The ROS 2 node ``grasp_planner``: its parts, parameters, messages, the process harness, demo, client."""
