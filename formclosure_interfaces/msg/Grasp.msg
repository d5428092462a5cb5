# One form-closure grasp of a ranked list (PlanGrasp.Response.grasps, ComputeGrasp result grasps).
# Frame and units: those of the answer (object_pose.header.frame_id when the request set it, else the
# mesh file's frame, stamped with the node's frame_id parameter).
int32[] face_indices                      # one face per finger, in finger order
geometry_msgs/Point[] contact_points      # the contacts on the surface (what the closure test used)
geometry_msgs/PoseArray fingertip_poses   # fingertip centres: contact + fingertip_radius * outward normal;
                                          # orientation z axis = inward surface normal
float64 epsilon                           # Ferrari-Canny quality (torques scaled by torque_scale); ranks the list
float64 distance_difference               # |PO| - |PQ| of the qualitative test (negative = form closure)
# With a hand (the node's hand_description): moveit_msgs/Grasp's fields of the same names, so that a MoveIt
# adapter copies them; left empty (no joint names, empty frame_id) without a hand.
geometry_msgs/PoseStamped grasp_pose      # the pose of the hand URDF's root link at the grasp
trajectory_msgs/JointTrajectory pre_grasp_posture  # the hand open before it: joint_names, one point
trajectory_msgs/JointTrajectory grasp_posture      # the joint positions at the grasp (radians or metres)
GripperTranslation pre_grasp_approach     # from the pre-grasp wrist pose to grasp_pose
string[] finger_links                     # the fingertip link of each contact, in contact order
