# One form-closure grasp of a ranked list (PlanGrasp.Response.grasps, ComputeGrasp result grasps).
# Frame and units: those of the answer (object_pose.header.frame_id when the request set it, else the
# mesh file's frame, stamped with the node's frame_id parameter).
int32[] face_indices                      # one face per finger, in finger order
geometry_msgs/Point[] contact_points      # the contacts on the surface (what the closure test used)
geometry_msgs/PoseArray fingertip_poses   # fingertip centres: contact + fingertip_radius * outward normal;
                                          # orientation z axis = inward surface normal
float64 epsilon                           # Ferrari-Canny quality (torques scaled by torque_scale); ranks the list
float64 distance_difference               # |PO| - |PQ| of the qualitative test (negative = form closure)
