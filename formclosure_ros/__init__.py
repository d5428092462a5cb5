"""formclosure_ros: fingertip positions for a form-closure grasp on a polyhedron.

The method is Ding, Liu and Wang, "Computation of Fingertip Positions for a Form-Closure Grasp",
ICRA 2001.  The package is in layers, each importing only those before it:

* :mod:`formclosure_ros.core` -- the paper's method on one face set and the types all layers share
  (no ROS);
* :mod:`formclosure_ros.beyond` -- aggregates of plans: automatic faces, epsilon refinement, one
  request (no ROS);
* :mod:`formclosure_ros.cli` -- ``formclosure-plan`` and its figure (no ROS);
* :mod:`formclosure_ros.ros` -- the ROS 2 node ``grasp_planner`` and its demo client;
* :mod:`formclosure_ros.benchmarks` -- what ``make benchmark`` runs (nothing imports it).

What a library user needs is importable from here::

    from formclosure_ros import PlanOptions, load_object, plan_grasp

    result = plan_grasp(load_object("cube.obj"), [0, 1, 2, 3], PlanOptions(friction_coefficient=0.5))

The names are loaded on first use, so importing a submodule costs only what it imports.
"""

import importlib

#: Public name -> module that defines it.
_API = {
    # one request: explicit or automatic faces, then refinement
    "plan_grasp": "formclosure_ros.beyond.request",
    "plan_automatic_faces": "formclosure_ros.beyond.auto_faces",
    # the object
    "load_object": "formclosure_ros.core.mesh",
    "object_from_mesh": "formclosure_ros.core.mesh",
    "GraspObject": "formclosure_ros.core.mesh",
    "Face": "formclosure_ros.core.faces",
    # options
    "PlanOptions": "formclosure_ros.core.options",
    "PLAN_OPTIONS": "formclosure_ros.core.options",
    "PRESETS": "formclosure_ros.core.options",
    # one face set, and the closure analysis
    "GraspPlanner": "formclosure_ros.core.planner",
    "QualitativeTest": "formclosure_ros.core.closure",
    "ClosureTest": "formclosure_ros.core.closure",
    "ContactWrenchModel": "formclosure_ros.core.wrenches",
    "ferrari_canny_epsilon": "formclosure_ros.core.quality",
    "infeasibility_reason": "formclosure_ros.core.certificates",
    # outcomes and results
    "PlanStatus": "formclosure_ros.core.outcomes",
    "Termination": "formclosure_ros.core.outcomes",
    "ClosureStatus": "formclosure_ros.core.outcomes",
    "PlanResult": "formclosure_ros.core.result",
    "IterationRecord": "formclosure_ros.core.result",
    "FingertipPose": "formclosure_ros.core.result",
    # errors
    "FormClosureError": "formclosure_ros.core.exceptions",
    "InvalidInputError": "formclosure_ros.core.exceptions",
}

__all__ = sorted(_API)


def __getattr__(name: str):
    if name not in _API:
        raise AttributeError(f"module 'formclosure_ros' has no attribute {name!r}")
    value = getattr(importlib.import_module(_API[name]), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
