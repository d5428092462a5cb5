"""formclosure_ros: fingertip positions for a form-closure grasp on a polyhedron.

The method is Ding, Liu and Wang, "Computation of Fingertip Positions for a Form-Closure Grasp",
ICRA 2001.  The package is in layers, each importing only those before it:

* :mod:`formclosure_ros.common` -- options, outcomes, results, the budget and errors, which all share;
* :mod:`formclosure_ros.geometry` -- the object: mesh loading, surface, planar faces;
* :mod:`formclosure_ros.solver` -- the paper's method on one face set (wrenches, closure test, QPs,
  planner) and the checks of its answer;
* :mod:`formclosure_ros.planning` -- one request: given or automatic faces, refinement, ranked grasps;
* :mod:`formclosure_ros.catalogue` -- grasp catalogues of many meshes, on Dask, in a Parquet database;
* :mod:`formclosure_ros.cli` -- ``formclosure-plan`` and ``formclosure-batch`` (no ROS);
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
    "plan_grasp": "formclosure_ros.planning.request",
    "plan_automatic_faces": "formclosure_ros.planning.auto_faces",
    # the object
    "load_object": "formclosure_ros.geometry.mesh",
    "object_from_mesh": "formclosure_ros.geometry.mesh",
    "GraspObject": "formclosure_ros.geometry.mesh",
    "Face": "formclosure_ros.geometry.faces",
    # the scene and the fingertip's body
    "Scene": "formclosure_ros.scene.model",
    "CollisionObject": "formclosure_ros.scene.model",
    "Primitive": "formclosure_ros.scene.model",
    # options
    "PlanOptions": "formclosure_ros.common.options",
    "PLAN_OPTIONS": "formclosure_ros.common.options",
    "PRESETS": "formclosure_ros.common.options",
    # one face set, and the closure analysis
    "GraspPlanner": "formclosure_ros.solver.planner",
    "QualitativeTest": "formclosure_ros.solver.closure",
    "ClosureTest": "formclosure_ros.solver.closure",
    "ContactWrenchModel": "formclosure_ros.solver.wrenches",
    "ferrari_canny_epsilon": "formclosure_ros.solver.quality",
    "infeasibility_reason": "formclosure_ros.solver.certificates",
    # outcomes and results
    "PlanStatus": "formclosure_ros.common.outcomes",
    "Termination": "formclosure_ros.common.outcomes",
    "ClosureStatus": "formclosure_ros.common.outcomes",
    "PlanResult": "formclosure_ros.common.result",
    "IterationRecord": "formclosure_ros.common.result",
    "FingertipPose": "formclosure_ros.common.result",
    # errors
    "FormClosureError": "formclosure_ros.common.exceptions",
    "InvalidInputError": "formclosure_ros.common.exceptions",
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
