"""One request: given or automatic faces, surface sampling, refinement, ranked grasps, many face sets."""
