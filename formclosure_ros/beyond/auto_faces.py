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

import dataclasses
import itertools
import time

import numpy as np

from formclosure_ros.core.exceptions import InvalidInputError
from formclosure_ros.core.mesh import GraspObject
from formclosure_ros.core.options import PlanOptions
from formclosure_ros.core.outcomes import PlanStatus, Termination
from formclosure_ros.core.planner import GraspPlanner, IterationCallback, check_finger_count
from formclosure_ros.core.result import PlanResult


def rank_face_sets(obj: GraspObject, finger_count: int,
                   max_candidate_faces: int = 12) -> list[tuple[int, ...]]:
    """Face sets of ``finger_count`` distinct faces, most promising first."""
    check_finger_count(finger_count)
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


def plan_automatic_faces(obj: GraspObject, finger_count: int | None = None,
                         options: PlanOptions = PlanOptions(), callback: IterationCallback | None = None,
                         max_sets: int = 6, max_candidate_faces: int = 12,
                         deadline: float | None = None) -> PlanResult:
    """Choose faces and plan: the best form-closure grasp over the top-ranked face sets.

    Parameters
    ----------
    obj
        The loaded object.
    finger_count
        Fingers, one face each (>= 3); None for ``options.finger_count``.
    options
        Plan options; ``max_planning_time`` bounds the whole choice.
    callback
        Per-iteration callback, as for :meth:`GraspPlanner.plan`.
    max_sets
        Face sets planned at most (after the certificates).
    max_candidate_faces
        Largest faces considered.
    deadline
        ``time.perf_counter()`` value at which to stop (default: now plus ``max_planning_time``).

    Returns
    -------
    PlanResult
        A new result: the grasp with the highest epsilon, ``face_indices`` saying which faces it uses;
        ``iterations``, ``starts_used`` and ``history`` cover every face set tried (each record names
        its faces).  ``INFEASIBLE`` when every ranked set examined failed a certificate.
    """
    return choose_and_plan(obj, finger_count, options, callback, max_sets, max_candidate_faces, deadline)[0]


def choose_and_plan(obj: GraspObject, finger_count: int | None = None,
                    options: PlanOptions = PlanOptions(), callback: IterationCallback | None = None,
                    max_sets: int = 6, max_candidate_faces: int = 12,
                    deadline: float | None = None) -> tuple[PlanResult, GraspPlanner | None]:
    """:func:`plan_automatic_faces`, and the planner of the chosen face set (None when none was chosen)."""
    finger_count = options.finger_count if finger_count is None else finger_count
    t_start = time.perf_counter()
    if deadline is None:
        deadline = t_start + options.max_planning_time
    ranked = rank_face_sets(obj, finger_count, max_candidate_faces)
    results: list[tuple[PlanResult, GraspPlanner]] = []
    certified = 0
    for face_set in ranked:
        if len(results) >= max_sets or time.perf_counter() >= deadline:
            break
        planner = GraspPlanner(obj, face_set, options)
        if planner.infeasibility() is not None:
            certified += 1
            continue
        results.append((planner.plan(callback=callback, deadline=deadline), planner))
    elapsed = time.perf_counter() - t_start
    if not results:
        if certified:
            reason = (f"every one of the {certified} face sets of {finger_count} faces examined is "
                      "certified infeasible")
            return PlanResult(PlanStatus.INFEASIBLE, reason, Termination.INFEASIBLE,
                              timings={"solve": elapsed}), None
        return PlanResult(PlanStatus.NOT_FOUND, "no face set could be planned within the time budget",
                          Termination.TIME_LIMIT, timings={"solve": elapsed}), None
    best, best_planner = results[0]
    for result, planner in results[1:]:
        if _better(result, best):
            best, best_planner = result, planner
    plans = [r for r, _ in results]
    # Totals over every face set tried; the grasp and its figures are the best set's.
    return dataclasses.replace(
        best, iterations=sum(r.iterations for r in plans), starts_used=sum(r.starts_used for r in plans),
        history=tuple(record for r in plans for record in r.history),
        timings={"solve": elapsed, "quality": best.timings.get("quality", 0.0)},
        message=(f"faces {list(best.face_indices)} chosen automatically ({len(plans)} set(s) planned, "
                 f"{certified} certified infeasible): {best.message}")), best_planner


def _better(a: PlanResult, b: PlanResult) -> bool:
    if a.success != b.success:
        return a.success
    if a.success:
        return a.epsilon > b.epsilon
    return a.distance_difference < b.distance_difference
