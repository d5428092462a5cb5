"""Automatic choice of contact faces (beyond the paper).

When no faces are given, candidate face sets of the requested finger count
are ranked by cheap tests and the search runs on the best ones:

1. the ``max_candidate_faces`` largest faces are the candidates (a fingertip
   needs room; on a finely tessellated mesh this bounds the combinations);
2. each set of ``finger_count`` distinct candidates gets a score: the
   distance of the mean inward normal from zero (the force part of the
   wrench centroid of eq. 14, which no choice of points can change; opposed
   normals score best), with the smallest face area as a tie-break;
3. the best-scored sets that pass the infeasibility certificates are
   planned in turn, within the options' time budget, and the form-closure
   grasp with the highest Ferrari-Canny epsilon wins.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import replace

import numpy as np

from formclosure_ros.core.certificates import infeasibility_reason
from formclosure_ros.core.exceptions import InvalidInputError
from formclosure_ros.core.mesh import GraspObject
from formclosure_ros.core.planner import GraspPlanner, IterationCallback, PlanOptions
from formclosure_ros.core.result import PlanResult, PlanStatus


def rank_face_sets(obj: GraspObject, finger_count: int,
                   max_candidate_faces: int = 12) -> list[tuple[int, ...]]:
    """Face sets of ``finger_count`` distinct faces, most promising first."""
    if finger_count < 3:
        raise InvalidInputError(f"finger_count {finger_count}: form closure is impossible with fewer than 3 "
                                "hard point contacts in 3D")
    by_area = sorted(obj.faces, key=lambda f: (-f.area, f.index))[:max_candidate_faces]
    if len(by_area) < finger_count:
        raise InvalidInputError(f"the mesh has {len(obj.faces)} faces, fewer than "
                                f"finger_count = {finger_count}")
    normals = {f.index: -np.asarray(f.normal) for f in by_area}
    areas = {f.index: f.area for f in by_area}
    total = max(areas.values())

    def score(face_set):
        opposition = np.linalg.norm(np.mean([normals[i] for i in face_set], axis=0))
        return (round(opposition, 9), -min(areas[i] for i in face_set) / total, face_set)

    sets = itertools.combinations(sorted(normals), finger_count)
    return [s for *_, s in sorted(score(s) for s in sets)]


def plan_automatic_faces(obj: GraspObject, finger_count: int, options: PlanOptions = PlanOptions(),
                         callback: IterationCallback | None = None, max_sets: int = 6,
                         max_candidate_faces: int = 12) -> PlanResult:
    """Choose faces and plan: the best form-closure grasp over the top-ranked face sets.

    Parameters
    ----------
    obj
        The loaded object.
    finger_count
        Fingers, one face each (>= 3).
    options
        Plan options; ``max_time`` bounds the whole choice.
    callback
        Per-iteration callback, as for :meth:`GraspPlanner.plan`.
    max_sets
        Face sets planned at most (after the certificates).
    max_candidate_faces
        Largest faces considered.

    Returns
    -------
    PlanResult
        The grasp with the highest epsilon; ``face_indices`` says which faces
        it uses.  ``iterations``, ``starts_used`` and ``history`` cover every
        face set tried (each record names its faces).  ``INFEASIBLE`` when
        every ranked set examined failed a certificate.
    """
    options = options.validated()
    t_start = time.perf_counter()
    deadline = t_start + options.max_time
    ranked = rank_face_sets(obj, finger_count, max_candidate_faces)
    best, tried, certified, iterations, starts, history = None, 0, 0, 0, 0, []
    for face_set in ranked:
        if tried >= max_sets or time.perf_counter() >= deadline:
            break
        planner = GraspPlanner(obj, face_set, replace(options, certificates=False,
                                                      max_time=max(deadline - time.perf_counter(), 1e-3)))
        if infeasibility_reason(planner.model, planner.test) is not None:
            certified += 1
            continue
        tried += 1
        result = planner.plan(callback=callback)
        iterations += result.iterations
        starts += result.starts_used
        history += result.history
        if best is None or _better(result, best):
            best = result
    elapsed = time.perf_counter() - t_start
    if best is None:
        status = PlanStatus.INFEASIBLE if certified else PlanStatus.NOT_FOUND
        reason = (f"every one of the {certified} face sets of {finger_count} faces examined is certified "
                  "infeasible" if certified else "no face set could be planned within the time budget")
        return PlanResult(status, reason, "infeasible" if certified else "time_limit",
                          timings={"solve": elapsed})
    # Totals over every face set tried; the grasp and its figures are the best set's.
    best.iterations, best.starts_used, best.history = iterations, starts, history
    best.timings = {"solve": elapsed, "quality": best.timings.get("quality", 0.0)}
    best.message = (f"faces {list(best.face_indices)} chosen automatically ({tried} set(s) planned, "
                    f"{certified} certified infeasible): {best.message}")
    return best


def _better(a: PlanResult, b: PlanResult) -> bool:
    if a.success != b.success:
        return a.success
    if a.success:
        return a.epsilon > b.epsilon
    return a.distance_difference < b.distance_difference
