"""Raising the Ferrari-Canny epsilon of a form-closure grasp (beyond the paper).

The paper stops at the first form-closure grasp.  In the spirit of the
authors' "optimal form-closure grasps" work, :func:`raise_epsilon` continues
from it: a seeded hill climb that moves one fingertip at a time to a random
nearby point of its contact region and keeps the move when the epsilon
(:func:`formclosure_ros.solver.quality.ferrari_canny_epsilon`) grows.  Each finger's
step starts at a quarter of its region's size and halves after a round of
failed moves of every finger.  It is a local method: a grasp that no
single-finger move improves (the paper's symmetric grasp of Example 1, for
one) is returned as it is.  A grasp with epsilon > 0 has the origin
strictly inside the hull, so every accepted grasp stays form closure.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from formclosure_ros.common.budget import Budget
from formclosure_ros.common.result import PlanResult, joined
from formclosure_ros.solver.planner import GraspPlanner, IterationCallback
from formclosure_ros.solver.quality import ferrari_canny_epsilon
from formclosure_ros.solver.wrenches import ContactWrenchModel, tangent_basis


def refine_grasp(planner: GraspPlanner, result: PlanResult, budget: Budget,
                 callback: IterationCallback | None = None) -> PlanResult:
    """A new result with the epsilon of ``result``'s grasp raised by :func:`raise_epsilon`.

    ``planner`` is the planner of ``result``'s faces; its options give the evaluations
    (``refine_evaluations``) and the seed.  A result that is not form closure, or no evaluations,
    gives ``result`` itself.  The refined grasp is tested again and recorded in the history
    (``qp_status`` ``"epsilon refinement"``, as the next step of the start that found the grasp); a grasp
    that is not form closure is never returned.
    """
    evaluations = planner.options.refine_evaluations
    if not result.success or evaluations == 0:
        return result
    t0 = time.perf_counter()
    rng = np.random.default_rng(planner.options.seed)
    points, epsilon, used = raise_epsilon(planner.model, result.contact_points, evaluations, rng, budget,
                                          allowed=planner.separated)
    test = planner.test(planner.model.primitive_wrenches(points))
    if not test.form_closure:  # cannot happen with epsilon > 0; never trade closure for it
        points, epsilon = result.contact_points, result.epsilon
        test = planner.test(planner.model.primitive_wrenches(points))
    last = next(r for r in reversed(result.history) if r.face_indices == result.face_indices)
    record = planner.record(test, points, k=last.k + 1, start=last.start, qp_status="epsilon refinement")
    if callback is not None:
        callback(record)
    elapsed = time.perf_counter() - t0
    timings = {**result.timings, "refine": elapsed, "solve": result.timings.get("solve", 0.0) + elapsed}
    return dataclasses.replace(
        result, contact_points=points, fingertip_poses=planner.poses(points), epsilon=epsilon,
        distance_difference=float(test.distance_difference), history=result.history + (record,),
        detail=joined(result.detail, f"epsilon raised from {result.epsilon:.4g} in {used} evaluation(s)"),
        timings=timings)


def raise_epsilon(model: ContactWrenchModel, points: np.ndarray, evaluations: int,
                  rng: np.random.Generator, budget: Budget,
                  allowed=lambda points: True) -> tuple[np.ndarray, float, int]:
    """Hill-climb the epsilon of a form-closure grasp.

    Parameters
    ----------
    model
        Wrench model of the face set (its faces give the contact regions).
    points
        ``(n, 3)`` form-closure contact points, on their faces.
    evaluations
        Epsilon evaluations allowed (each one qhull call).
    rng
        Seeded generator: the same inputs give the same grasp.
    budget
        The request's :class:`~formclosure_ros.common.budget.Budget`: the climb stops when it expires.
    allowed
        Whether a candidate grasp may be taken (the planner's ``separated``: no two contacts closer than
        ``min_contact_distance``); a refused one counts as an evaluation that did not improve.

    Returns
    -------
    points, epsilon, evaluations_used
        The best grasp found (``points`` itself if nothing better) and its epsilon.
    """
    faces = model.faces
    best = np.array(points, dtype=float)
    best_eps = ferrari_canny_epsilon(model.primitive_wrenches(best))
    sizes = np.array([np.ptp(np.asarray(f.region_vertices), axis=0).max() for f in faces])
    steps = 0.25 * sizes
    frames = [tangent_basis(f)[:2] for f in faces]
    failures, used = 0, 0
    while used < evaluations and not budget.expired() and steps.max() > 1e-9 * sizes.max():
        j = used % len(faces)
        t1, t2 = frames[j]
        a, b = rng.normal(size=2) * steps[j]
        candidate = best.copy()
        candidate[j] = faces[j].project(best[j] + a * t1 + b * t2)
        eps = ferrari_canny_epsilon(model.primitive_wrenches(candidate)) if allowed(candidate) else -1.0
        used += 1
        if eps > best_eps:
            best, best_eps, failures = candidate, eps, 0
        else:
            failures += 1
            if failures >= len(faces):
                steps *= 0.5
                failures = 0
    return best, best_eps, used
