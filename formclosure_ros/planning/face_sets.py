"""Many plans in one call, reusing everything that can be reused (beyond the paper).

:func:`plan_face_sets` plans many face sets of one object, and :func:`plan_objects` many objects with
their faces chosen automatically.  What a batch reuses: the planners of face sets met before on the
same object and thread (:func:`~formclosure_ros.solver.planner.cached_planner`: wrench model, QP matrices),
the thread's HiGHS instance and LP models (:func:`~formclosure_ros.solver.closure.shared_test`) and each
object's sampling geometry.  Each plan keeps its own ``max_planning_time``; every answer is the one
:func:`~formclosure_ros.planning.request.plan_grasp` gives for the same request.
"""

from __future__ import annotations

from typing import Iterable, Sequence

from formclosure_ros.common.exceptions import InvalidInputError
from formclosure_ros.common.options import PlanOptions
from formclosure_ros.common.result import PlanResult
from formclosure_ros.geometry.mesh import GraspObject
from formclosure_ros.planning.request import plan_grasp


def plan_face_sets(obj: GraspObject, face_sets: Iterable[Sequence[int]],
                   options: PlanOptions = PlanOptions()) -> list[PlanResult]:
    """One plan per face set of ``obj``, from the "good" initial grasp of eq. (14).

    A face set that cannot be planned (an index out of range, fewer than 3 faces) gives an
    ``invalid_input`` result with the reason, in its place: one bad set does not stop the batch.
    """
    results = []
    for faces in face_sets:
        if len(faces) == 0:
            results.append(PlanResult.invalid("an empty face set: give at least 3 faces"))
            continue
        try:
            results.append(plan_grasp(obj, faces, options))
        except InvalidInputError as exc:
            results.append(PlanResult.invalid(str(exc)))
    return results


def plan_objects(objects: Iterable[GraspObject], options: PlanOptions = PlanOptions()) -> list[PlanResult]:
    """One plan per object, its ``options.finger_count`` faces chosen automatically."""
    results = []
    for obj in objects:
        try:
            results.append(plan_grasp(obj, None, options))
        except InvalidInputError as exc:
            results.append(PlanResult.invalid(str(exc)))
    return results
