"""Ranked grasps: several distinct form-closure grasps of one request, best epsilon first (beyond the paper).

A manipulation stack filters grasp candidates by reachability and collisions and executes the first that
passes, so it wants more than one.  The candidates are the form-closure grasps the request found (with
automatic faces, one per face set planned); when fewer than ``max_grasps`` are distinct, more come from
further searches on those face sets, each from random initial points (the paper's Approach 1), within the
request's budget.  Two grasps are distinct when their face sets differ, or when some finger's contacts
are farther apart than ``min_contact_distance`` (times the characteristic length).
"""

from __future__ import annotations

import itertools
from typing import Callable

import numpy as np

from formclosure_ros.common.budget import Budget
from formclosure_ros.common.result import Grasp, PlanResult, joined
from formclosure_ros.solver.planner import GraspPlanner, IterationCallback, random_points_on_faces

#: Searches for further grasps allowed per grasp still wanted.
SEARCHES_PER_GRASP = 4
#: Contacts closer than this (times the characteristic length) are the same when min_contact_distance is 0.
SAME_POINT = 1e-6

Found = tuple[PlanResult, GraspPlanner]


def distinct(a, b, min_distance: float) -> bool:
    """Whether two grasps (anything with ``face_indices`` and ``contact_points``: results, local optima)
    differ: other faces, or a finger's contacts farther apart than ``min_distance``."""
    if a.face_indices != b.face_indices:
        return True
    gaps = np.linalg.norm(np.asarray(a.contact_points) - np.asarray(b.contact_points), axis=1)
    return bool(gaps.max() > min_distance)


def same_grasp_distance(options, length: float) -> float:
    """Contacts closer than this are the same contact, for :func:`distinct` (``min_contact_distance``, at
    least ``SAME_POINT``, times the characteristic length ``length``)."""
    return max(options.min_contact_distance, SAME_POINT) * length


def _min_distance(planner: GraspPlanner) -> float:
    return same_grasp_distance(planner.options, planner.obj.characteristic_length)


def add_distinct(kept: list[Found], candidate: Found) -> bool:
    """Append ``candidate`` to ``kept`` unless it repeats a kept grasp; returns whether it was added."""
    limit = _min_distance(candidate[1])
    if all(distinct(candidate[0], k[0], limit) for k in kept):
        kept.append(candidate)
        return True
    return False


def more_grasps(found: list[Found], wanted: int, budget: Budget, callback: IterationCallback | None = None,
                on_grasp: Callable[[PlanResult], None] | None = None) -> list[Found]:
    """``found`` (distinct form-closure grasps with their planners) grown to ``wanted`` distinct grasps.

    Searches from random initial points (seeded by each planner's ``seed``) on the face sets of ``found``
    in turn, no restarts, until ``wanted`` are distinct, the budget expires or
    ``SEARCHES_PER_GRASP`` searches per missing grasp were made.  ``on_grasp`` is called with each new one.
    """
    kept: list[Found] = []
    for pair in found:
        add_distinct(kept, pair)
    if not kept:
        return kept
    rngs = {id(p): np.random.default_rng([p.options.seed, 1]) for _, p in kept}
    planners = itertools.cycle([p for _, p in kept])
    for _ in range(SEARCHES_PER_GRASP * max(wanted - len(kept), 0)):
        if len(kept) >= wanted or budget.expired():
            break
        planner = next(planners)
        start = random_points_on_faces(planner.faces, rngs[id(planner)])
        result = planner.plan(start, callback, budget=budget, restarts=0)
        if result.success and add_distinct(kept, (result, planner)) and on_grasp is not None:
            on_grasp(result)
    return kept


def ranked(result: PlanResult, grasps: list[PlanResult], wanted: int,
           budget: Budget | None = None) -> PlanResult:
    """``result`` (its totals, timings and history) describing the best of ``grasps``, with the ranked list.

    ``grasps`` are distinct form-closure results; at most ``wanted`` are kept, best epsilon first (the
    earlier found first among equals).  The message says how many were found when more than one was
    asked, and why fewer (the request's ``budget``: cancelled or the time limit).
    """
    order = sorted(grasps, key=lambda r: -r.epsilon)[:wanted]
    best = order[0]
    clauses = []
    if wanted > 1:
        stopped = budget is not None and budget.expired()
        why = ("cancelled" if budget.cancel.is_set() else "time limit reached") if stopped else \
            "no more distinct ones found"
        fewer = "" if len(order) == wanted else f" (fewer: {why})"
        clauses.append(f"{len(order)} of {wanted} grasps asked, ranked by epsilon{fewer}")
    if best is not result:
        clauses.append(f"the best is on faces {list(best.face_indices)}")
    return result.with_grasps([Grasp.of(r) for r in order], joined(result.detail, *clauses))
