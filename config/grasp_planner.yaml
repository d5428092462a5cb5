grasp_planner:
  ros__parameters:
    mesh_path: "package://formclosure_ros/meshes/example1_cube.obj"
    face_indices: [0, 1, 2, 3]
    friction_coefficient: 0.1
    cone_edges: 8
    step_size: 0.5
    max_iterations: 100
    max_planning_time: 5.0
    torque_scale: 1.0
    frame_id: "grasped_object"
    finger_count: 4
    search_method: "adaptive"
    max_restarts: 8
    seed: 0
    refine_evaluations: 0
