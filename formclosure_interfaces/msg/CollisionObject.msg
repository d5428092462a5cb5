# An obstacle around the object, with the field names of moveit_msgs/CollisionObject, so that a MoveIt
# stack copies its planning scene's world objects field by field (its header, operation and type are not
# here). Frame: that of the request's object_pose (the mesh frame when object_pose names none); metres.
# Each shape's pose is relative to `pose`.

string id                                 # names the obstacle in messages
geometry_msgs/Pose pose                   # the object's frame in the request's frame
shape_msgs/SolidPrimitive[] primitives    # BOX, SPHERE, CYLINDER, CONE (shape_msgs conventions)
geometry_msgs/Pose[] primitive_poses      # one per primitive, or empty (all at `pose`)
shape_msgs/Mesh[] meshes                  # triangle meshes (closed or not: inside is winding number > 1/2)
geometry_msgs/Pose[] mesh_poses           # one per mesh, or empty
shape_msgs/Plane[] planes                 # half-spaces: the side where ax + by + cz + d < 0 is occupied
geometry_msgs/Pose[] plane_poses          # one per plane, or empty
