"""A hand: its URDF's kinematics (Pinocchio), a free-floating wrist and the fingertips' spheres."""
