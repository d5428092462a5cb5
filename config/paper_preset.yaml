# The preset "paper" (PlanOptions.preset("paper"), formclosure-plan --preset paper) as node parameters:
# give it after grasp_planner.yaml, as a second --params-file. A test checks it against the preset.
grasp_planner:
  ros__parameters:
    search_method: "paper"
    torque_scale: 1.0
    max_restarts: 0
    step_size: 0.5
    friction_coefficient: 0.1
    cone_edges: 8
    min_contact_distance: 0.0
