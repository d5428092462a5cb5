"""Beyond the paper, ROS-free: aggregates of plans (automatic faces, epsilon refinement, one request)."""
