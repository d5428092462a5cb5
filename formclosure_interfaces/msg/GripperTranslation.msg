# A translation of the hand, as moveit_msgs/GripperTranslation (the same fields): the wrist moves
# desired_distance along direction (unit, in direction.header.frame_id; metres). Grasp.pre_grasp_approach is
# the move from the pre-grasp to the grasp.
geometry_msgs/Vector3Stamped direction
float32 desired_distance
float32 min_distance
