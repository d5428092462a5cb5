# Parameters of the grasp_planner node: the same values as the in-code defaults (a test checks it).
# Every parameter, its range and unit: the README's parameter table.
grasp_planner:
  ros__parameters:
    # the node's own
    mesh_path: "package://formclosure_ros/meshes/example1_cube.obj"
    face_indices: []             # empty: finger_count faces chosen automatically
    mesh_scale: [1.0]            # x y z factors (or one), as a URDF <mesh scale>: 0.001 for millimetres
    largest_body: false          # bodies that do not touch: refused (false) or the largest planned (true)
    frame_id: "grasped_object"
    max_mesh_bytes: 67108864     # 64 MiB
    max_triangles: 200000
    max_pieces: 256              # separate pieces (a convex decomposition's) of a mesh
    mesh_directories: ""         # ':'-separated; empty: any
    mesh_cache_bytes: 134217728  # 128 MiB
    grasp_database: ""           # formclosure-batch's Parquet folder; empty: plan every request
    max_concurrent_goals: 1      # ~/compute_grasp goals planned at once; more wait in the queue
    goal_queue_size: 4           # goals waiting; a goal sent when it is full is rejected
    goal_result_timeout: 60.0    # s a finished goal's result is kept
    managed: false               # true: a lifecycle node, serving once configured and activated
    hand_description: ""         # a hand's URDF (text, path or package:// URI); empty: point fingertips
    fingertip_links: []          # with a hand: one link per finger, in finger order
    fingertip_offset: [0.0, 0.0, 0.0]   # m, the fingertip sphere's centre in its link's frame
    palm_link: ""                # empty: the hand URDF's root link
    max_frame_id_length: 256     # object_pose.header.frame_id
    # plan options (the library's PlanOptions and the CLI's flags, same names)
    friction_coefficient: 0.1
    cone_edges: 8
    step_size: 0.5
    max_iterations: 100
    max_planning_time: 5.0
    torque_scale: 0.0            # 0: auto, 1 / characteristic length (unit invariant); 1.0: the paper's
    search_method: "adaptive"
    constraint11: "progress"
    max_restarts: 8
    seed: 0
    stall_window: 12
    boundary_tol: 1.0e-6
    certificates: true
    refine_evaluations: 0
    ascent_patience: 32          # automatic faces: epsilon ascents in a row without a better grasp (0: none)
    edge_margin: 0.001           # x characteristic length: contacts this near an edge hold under its normals
    finger_count: 4
    max_fingers: 32
    max_wrenches: 128
    min_contact_distance: 0.02   # x characteristic length
    max_grasps: 1                # ranked grasps per plan, best epsilon first
    fingertip_radius: 0.0        # mesh units (m): poses are fingertip centres this far out of the surface
    approach_distance: 0.0       # mesh units (m): each fingertip's straight approach along the normal
    min_clearance: 0.0           # mesh units (m): of the fingertip and its approach from object and scene
