"""Automatic choice of contact faces over the whole surface (beyond the paper).

When no faces are given, candidate face sets of ``finger_count`` faces come from two sources, and the
paper's search (with restarts) runs on the most promising ones, within one time budget:

1. **the whole surface** (:mod:`formclosure_ros.planning.sampling`): contacts drawn uniformly by
   area over every face, tested for closure; the face sets of the form-closure draws, best epsilon first.
   This is what finds grasps on curved objects of thousands of small faces;
2. **normal opposition** among the ``max_candidate_faces`` largest faces: each set scored by the distance
   of its mean inward normal from zero (the force part of the eq. 14 centroid, which no choice of
   points changes; opposed normals score best), the smallest area breaking ties.  This finds the
   symmetric grasps of boxes and prisms at once.

The two lists are interleaved; each set that passes the infeasibility certificates is planned from eq.
(14) (and, if that search fails, from the sampled form-closure points), and the form-closure grasp with
the highest Ferrari-Canny epsilon wins.

Verdicts say what was examined: ``INFEASIBLE`` only when a certificate holds for the whole object (the
corner wrenches of every face together do not positively span R^6, so no choice of faces and points can
be form closure); otherwise ``NOT_FOUND``, with the sets planned and the random draws made.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time
from typing import Callable

import numpy as np

from formclosure_ros.common.budget import Budget
from formclosure_ros.common.exceptions import InvalidInputError
from formclosure_ros.common.options import PlanOptions
from formclosure_ros.common.outcomes import PlanStatus, Termination
from formclosure_ros.common.result import PlanResult, joined
from formclosure_ros.geometry.mesh import GraspObject
from formclosure_ros.planning.sampling import Sampling, sample_face_sets
from formclosure_ros.solver.certificates import infeasibility_reason
from formclosure_ros.solver.planner import GraspPlanner, IterationCallback, cached_planner, check_finger_count
from formclosure_ros.solver.wrenches import ContactWrenchModel

#: Share of the time budget the sampling may use.
SAMPLING_SHARE = 0.3
#: The whole-object certificate (one LP over the corner wrenches of every face) is run up to this many
#: rows: it bounds the size of that LP; beyond it the certificate is skipped, which the message says.
WHOLE_OBJECT_ROWS = 20_000


def rank_face_sets(obj: GraspObject, finger_count: int,
                   max_candidate_faces: int = 12) -> list[tuple[int, ...]]:
    """Face sets of ``finger_count`` distinct faces, most promising first."""
    check_finger_count(finger_count)
    order = np.lexsort((np.arange(len(obj.faces)), -obj.faces.areas))  # by decreasing area, then index
    if hasattr(obj.faces, "reach"):
        # a fingertip in a scene may leave faces out: of a few times as many, the largest it can use
        looked_at = order[:4 * max_candidate_faces].tolist()
        obj.faces.prepare(looked_at)   # their regions cut together
        usable = [i for i in looked_at if obj.faces.usable(i)][:max_candidate_faces]
        if len(usable) < finger_count:
            return []
    else:
        usable = order[:max_candidate_faces].tolist()
    by_area = [obj.faces[i] for i in usable]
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
                         options: PlanOptions = PlanOptions(), *, callback: IterationCallback | None = None,
                         max_sets: int = 6, max_candidate_faces: int = 12,
                         budget: Budget | None = None) -> PlanResult:
    """Choose faces and plan: the best form-closure grasp over the most promising face sets.

    Parameters
    ----------
    obj
        The loaded object.
    finger_count
        Fingers, one face each (>= 3); None for ``options.finger_count``.
    options
        Plan options; ``max_planning_time`` bounds the whole choice, ``seed`` seeds the sampling.
    callback
        Per-iteration callback, as for :meth:`GraspPlanner.plan`.
    max_sets
        Face sets planned at most (after the certificates).
    max_candidate_faces
        Largest faces considered for the normal-opposition ranking.
    budget
        The :class:`~formclosure_ros.common.budget.Budget` to stop at (default: ``max_planning_time``
        from now).

    Returns
    -------
    PlanResult
        A new result: the grasp with the highest epsilon, ``face_indices`` saying which faces it uses;
        ``iterations``, ``starts_used`` and ``history`` cover every face set planned (each record names
        its faces).
    """
    return choose_and_plan(obj, finger_count, options, callback=callback, max_sets=max_sets,
                           max_candidate_faces=max_candidate_faces, budget=budget)[0]


def choose_and_plan(obj: GraspObject, finger_count: int | None = None,
                    options: PlanOptions = PlanOptions(), *, callback: IterationCallback | None = None,
                    max_sets: int = 6, max_candidate_faces: int = 12,
                    budget: Budget | None = None, wanted: int = 1,
                    on_grasp: Callable[[PlanResult], None] | None = None,
                    ) -> tuple[PlanResult, list[tuple[PlanResult, GraspPlanner]]]:
    """:func:`plan_automatic_faces`, and every form-closure grasp found with its planner, best epsilon
    first (the first is the result itself; empty when none was found).

    Face sets are planned until ``max_sets`` were and ``wanted`` grasps were found, or ``max_sets *
    wanted`` were planned, or the budget is spent; ``on_grasp`` is called with each grasp found.
    """
    finger_count = options.finger_count if finger_count is None else finger_count
    options.check_wrench_count(finger_count)
    t_start = time.perf_counter()
    budget = Budget.of(budget, options.max_planning_time)
    opposed = rank_face_sets(obj, finger_count, max_candidate_faces)
    rng = np.random.default_rng(options.seed)
    sampling = sample_face_sets(obj, finger_count, options, rng, budget.share(SAMPLING_SHARE))
    results: list[tuple[PlanResult, GraspPlanner]] = []
    certified = 0
    found: list[tuple[PlanResult, GraspPlanner]] = []
    # a fingertip in a scene: a grasp counts only if it can take the contacts themselves (the faces'
    # regions are cut at the probes' resolution), else the sampled admissible points are planned from
    takes = getattr(obj.faces, "takes", None)

    def admissible(result: PlanResult) -> bool:
        return result.success and (takes is None or takes(result.face_indices, result.contact_points))
    for face_set, points in _interleaved(sampling, opposed):
        if budget.expired() or len(results) >= max_sets * max(wanted, 1) or \
                (len(results) >= max_sets and len(found) >= wanted):
            break
        planner = cached_planner(obj, face_set, options)
        # a sampled set is form closure at its points: no certificate can hold for it
        if points is None and planner.infeasibility() is not None:
            certified += 1
            continue
        result = planner.plan(callback=callback, budget=budget)
        if not admissible(result) and points is not None and not budget.expired():
            if takes is not None:   # admissible draws may lie outside a face's cut region
                points = np.array([face.project(p) for face, p in zip(planner.faces, points)])
            result = planner.plan(points, callback=callback, budget=budget)
        results.append((result, planner))
        if admissible(result):
            found.append((result, planner))
            if on_grasp is not None:
                on_grasp(result)
    elapsed = time.perf_counter() - t_start
    if not found:
        return _no_grasp(obj, finger_count, options, results, certified, sampling, elapsed, budget), []
    found.sort(key=lambda pair: -pair[0].epsilon)  # stable: the first of equals first
    best, best_planner = found[0]
    plans = [r for r, _ in results]
    # Totals over every face set tried; the grasp and its figures are the best set's.
    summary = dataclasses.replace(
        best, **_totals(plans), timings={"solve": elapsed, "quality": best.timings.get("quality", 0.0)},
        detail=joined(f"faces {list(best.face_indices)} chosen automatically ({len(plans)} set(s) planned, "
                      f"{certified} certified infeasible; {sampling.draws} random grasps over the surface, "
                      f"{len(sampling.sets)} face set(s) form closure)", best.detail))
    return summary, [(summary, best_planner), *found[1:]]


def _interleaved(sampling: Sampling, opposed: list[tuple[int, ...]]):
    """Face sets from the sampling and from normal opposition, alternately, each once."""
    seen = set()
    sampled = [(s.face_indices, s.points) for s in sampling.sets]
    ranked = [(tuple(f), None) for f in opposed]
    for pair in itertools.chain.from_iterable(itertools.zip_longest(sampled, ranked)):
        if pair is not None and pair[0] not in seen:
            seen.add(pair[0])
            yield pair


def _no_grasp(obj, finger_count, options, results, certified, sampling, elapsed, budget) -> PlanResult:
    """The honest verdict when no face set gave a grasp: INFEASIBLE only for the whole object."""
    total = math.comb(len(obj.faces), finger_count)
    if certified == total:
        return PlanResult(PlanStatus.INFEASIBLE, f"every one of the {total} face sets of "
                          f"{finger_count} faces is certified infeasible", Termination.INFEASIBLE,
                          timings={"solve": elapsed})
    reason, note = None, ""
    rows = int(obj.faces.region_vertex_counts.sum()) * options.cone_edges
    if rows > WHOLE_OBJECT_ROWS:
        note = f"; the whole-object certificate was not run ({rows} corner wrenches)"
    elif budget.expired():
        note = f"; the whole-object certificate was not run ({budget.why().replace('_', ' ')})"
    else:
        scale = options.torque_scale_for(obj.characteristic_length)
        everything = ContactWrenchModel(obj.faces, options.friction_coefficient, options.cone_edges,
                                        obj.center_of_mass, scale)
        reason = infeasibility_reason(everything)
    if reason is not None:
        return PlanResult(PlanStatus.INFEASIBLE, f"for the whole object, any faces: {reason}",
                          Termination.INFEASIBLE, timings={"solve": elapsed})
    plans = [r for r, _ in results]
    termination = plans[-1].termination if plans else budget.why()
    found = (f"{len(sampling.sets)} face set(s) form closure, not all planned in time" if sampling.sets
             else "none form closure")
    message = (f"{len(plans)} face set(s) of {finger_count} planned and {certified} certified infeasible, "
               f"of {total} possible; {sampling.draws} random grasps over the whole surface, {found}"
               + ("" if plans else " (time budget spent)") + note)
    best = min(plans, key=lambda r: r.distance_difference, default=None)
    if best is None:
        return PlanResult(PlanStatus.NOT_FOUND, message, termination, timings={"solve": elapsed})
    return dataclasses.replace(best, status=PlanStatus.NOT_FOUND, detail=message, timings={"solve": elapsed},
                               **_totals(plans))


def _totals(plans: list[PlanResult]) -> dict:
    """Iterations, starts and history over every face set planned (each record names its faces)."""
    return dict(iterations=sum(r.iterations for r in plans), starts_used=sum(r.starts_used for r in plans),
                history=tuple(record for r in plans for record in r.history))
