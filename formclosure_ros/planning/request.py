"""One planning request, as the CLI, the node and a library user make it.

:func:`plan_grasp` is the one entry point behind ``formclosure-plan`` and ``~/plan_grasp``: the faces
given (or, with none, chosen automatically), the search, then the optional epsilon refinement, all
within one ``max_planning_time``.  The same object, faces and options give the same grasp whichever
way the request came.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Callable, Sequence

import numpy as np

from formclosure_ros.common.budget import Budget
from formclosure_ros.common.exceptions import InvalidInputError
from formclosure_ros.common.options import PlanOptions, is_integer
from formclosure_ros.common.outcomes import PlanStatus, Termination
from formclosure_ros.common.result import PlanResult, joined
from formclosure_ros.geometry.mesh import GraspObject
from formclosure_ros.hand.model import HandModel
from formclosure_ros.planning.ascent import ascended
from formclosure_ros.planning.auto_faces import choose_and_plan
from formclosure_ros.planning.hand_grasps import plan_with_hand
from formclosure_ros.planning.ranked import add_distinct, more_grasps, ranked
from formclosure_ros.planning.refine import refine_grasp
from formclosure_ros.planning.robust import robust_answer, robust_only, robust_results
from formclosure_ros.scene.admissible import SHARE_SAMPLES, admissible_object, admissible_share
from formclosure_ros.scene.fingertip import Fingertip
from formclosure_ros.scene.model import Scene
from formclosure_ros.solver.planner import IterationCallback, cached_planner


def plan_grasp(obj: GraspObject, face_indices: Sequence[int] | None = None,
               options: PlanOptions = PlanOptions(), *, initial_points=None, budget: Budget | None = None,
               callback: IterationCallback | None = None,
               on_grasp: Callable[[PlanResult], None] | None = None,
               scene: Scene | None = None, hand: HandModel | None = None) -> PlanResult:
    """Plan a form-closure grasp.

    Parameters
    ----------
    obj
        The loaded object (:func:`formclosure_ros.geometry.mesh.load_object`).
    face_indices
        One face per finger (at least 3), or None / empty for ``options.finger_count`` faces chosen
        automatically (:func:`~formclosure_ros.planning.auto_faces.plan_automatic_faces`).
    options
        :class:`~formclosure_ros.common.options.PlanOptions`.
    initial_points
        ``(n, 3)`` initial points, one on each given face (the paper's Approach 1), or None for the
        "good" initial grasp of eq. (14).
    budget
        The request's :class:`~formclosure_ros.common.budget.Budget` (default: ``max_planning_time``
        from now).  A caller that did work first (loading the mesh) passes a budget started then, so
        that the work is inside the limit; setting its cancel flag (from another thread) stops the plan
        within an iteration: the answer is the grasp found so far, or ``not_found`` with termination
        ``cancelled``.
    callback
        Called with each :class:`~formclosure_ros.common.result.IterationRecord` as soon as it is known.
    on_grasp
        Called with each form-closure grasp as soon as it is found (the node sends them as feedback).
    scene
        The :class:`~formclosure_ros.scene.model.Scene` around the object (in its frame), or None.  With a
        scene, or a fingertip with a body (``fingertip_radius``, ``approach_distance``, ``min_clearance``),
        the plan is on the faces' admissible parts (:mod:`formclosure_ros.scene.admissible`) and every
        grasp returned is admissible at its contacts.
    hand
        The :class:`~formclosure_ros.hand.model.HandModel` that takes the grasp, or None for point
        fingertips.  With a hand, the contacts are where its fingertips arrive as it closes on the object
        (:mod:`formclosure_ros.planning.hand_grasps`): only hand-feasible grasps are returned, each with
        its :class:`~formclosure_ros.common.result.HandPosture`, in the hand's finger order, no link in
        the object or the scene.  The faces and the finger count are then the hand's.

    Returns
    -------
    PlanResult

    Raises
    ------
    InvalidInputError
        For unusable faces or initial points (and initial points without faces).
    """
    if hand is not None:
        result = _hand_plan(obj, face_indices, options, initial_points, budget, callback, on_grasp, scene,
                            hand)
        return with_object_notes(result, obj)
    fingertip = Fingertip.of(options)
    if not fingertip.active and (scene is None or scene.empty):
        result = _planned(obj, face_indices, options, initial_points, budget, callback, on_grasp)
        return with_object_notes(robust_only(result, obj, options, _automatic(face_indices)), obj)
    budget = Budget.of(budget, options.max_planning_time)
    t0 = time.perf_counter()
    view = admissible_object(obj, fingertip, scene)
    faces = view.faces
    share = admissible_share(view, np.random.default_rng(options.seed))
    what = (f"the fingertip (radius {fingertip.radius:g}, approach {fingertip.approach:g}, clearance "
            f"{fingertip.clearance:g})" + (f" in a scene of {scene.describe()}" if scene is not None and
                                           not scene.empty else "")
            + f" leaves about {100 * share:.3g}% of the surface admissible")
    setup = time.perf_counter() - t0
    given = [] if face_indices is None else list(face_indices)
    excluded = [int(i) for i in given if is_integer(i) and 0 <= i < len(faces) and not faces.usable(int(i))]
    if excluded or share == 0:   # found by probes and samples, not proved: not found, not infeasible
        why = (f"face(s) {excluded} have no admissible contact the probes found" if excluded else
               f"none of {SHARE_SAMPLES} random contacts over the surface is admissible")
        result = PlanResult(PlanStatus.NOT_FOUND, f"no admissible contacts: {why}: {what}",
                            Termination.INFEASIBLE, timings={"admissible": setup})
        return with_object_notes(result, obj)

    def admissible_found(found: PlanResult) -> None:   # feedback only of grasps that pass at their contacts
        if on_grasp is not None and faces.takes(found.face_indices, found.contact_points):
            on_grasp(found)
    result = _planned(view, face_indices, options, initial_points, budget, callback, admissible_found,
                      ascend=False)
    result = _admissible_only(robust_only(result, obj, options, _automatic(face_indices)), faces)
    result = dataclasses.replace(result, detail=joined(result.detail, what),
                                 timings={**result.timings, "admissible": setup})
    return with_object_notes(result, obj)


def _hand_plan(obj, face_indices, options: PlanOptions, initial_points, budget, callback, on_grasp, scene,
               hand: HandModel) -> PlanResult:
    if not _automatic(face_indices) or initial_points is not None:
        raise InvalidInputError("with a hand the faces are where its fingertips arrive: give no face_indices "
                                "or initial_points")

    def plan_points(points_only: PlanOptions, share: Budget) -> PlanResult:
        return plan_grasp(obj, None, points_only, budget=share, scene=scene)
    return plan_with_hand(obj, hand, options, budget, on_grasp, scene, callback, plan_points)


def _admissible_only(result: PlanResult, faces) -> PlanResult:
    """``result`` without the grasps that fail the fingertip's check at their contacts (the regions are
    cut at the probes' resolution); NOT_FOUND when none is left."""
    if not result.success:
        return result
    kept = [g for g in result.grasps if faces.takes(g.face_indices, g.contact_points)]
    if len(kept) == len(result.grasps):
        return result
    dropped = len(result.grasps) - len(kept)
    if not kept:
        return dataclasses.replace(
            result, status=PlanStatus.NOT_FOUND, grasps=(), epsilon=0.0,
            detail=f"no admissible form-closure grasp: the {dropped} found failed the fingertip's check at "
                   f"their contacts" + (f" ({result.detail})" if result.detail else ""))
    return result.with_grasps(kept, joined(result.detail, f"{dropped} grasp(s) failed the fingertip's check "
                                           "at their contacts and were dropped"))


def with_object_notes(result: PlanResult, obj: GraspObject) -> PlanResult:
    """``result`` with what a reply must say of the object (:meth:`GraspObject.notes`) in
    ``object_notes`` and at the end of its message."""
    notes = obj.notes()
    if not notes:
        return result
    return dataclasses.replace(result, detail=joined(result.detail, f"the object: {'; '.join(notes)}"),
                               object_notes=tuple(notes))


def _automatic(face_indices) -> bool:
    return face_indices is None or len(face_indices) == 0


def _summarized(summary: PlanResult, best: PlanResult) -> PlanResult:
    """``best``'s grasp with ``summary``'s totals, history, timings and message."""
    if best is summary:
        return summary
    return dataclasses.replace(
        summary, face_indices=best.face_indices, contact_points=best.contact_points,
        fingertip_poses=best.fingertip_poses, epsilon=best.epsilon,
        distance_difference=best.distance_difference,
        detail=joined(summary.detail, f"the grasp returned is on faces {list(best.face_indices)}"
                      if best.face_indices != summary.face_indices else ""))


def _planned(obj: GraspObject, face_indices: Sequence[int] | None, options: PlanOptions, initial_points,
             budget: Budget | None, callback: IterationCallback | None,
             on_grasp: Callable[[PlanResult], None] | None, ascend: bool = True) -> PlanResult:
    budget = Budget.of(budget, options.max_planning_time)
    wanted = options.max_grasps
    if _automatic(face_indices):
        if initial_points is not None:
            raise InvalidInputError("initial_points need face_indices (one point per face, in face order): "
                                    "without face_indices the faces are chosen automatically")
        result, found = choose_and_plan(obj, options=options, callback=callback, budget=budget,
                                        wanted=wanted, on_grasp=on_grasp)
        if not found:
            return result
        found, words = robust_results(found, obj, options)   # the ascent starts from robust grasps
        if ascend and options.ascent_patience > 0 and not budget.expired():
            found, ascent, records = ascended(obj, options, result, found, budget, callback, on_grasp)
            words = "; ".join(w for w in (words, ascent) if w)
            result = dataclasses.replace(result, history=result.history + records)
    else:
        planner = cached_planner(obj, face_indices, options)
        result = planner.plan(initial_points, callback, budget=budget)
        if not result.success:
            return result
        if on_grasp is not None:
            on_grasp(result)
        found, words = robust_results([(result, planner)], obj, options, enforce=False)
    if not found:
        return robust_answer(result, [], words)
    if words:
        result = result.said(words)
    found[0] = (_summarized(result, found[0][0]), found[0][1])
    # The best grasp is refined first: the search for more never takes the budget of its refinement.
    result, planner = found[0]
    first = refine_grasp(planner, result, budget, callback)
    if on_grasp is not None and first is not result:
        on_grasp(first)
    if wanted == 1:
        return ranked(first, [first], 1)
    found = more_grasps([(first, planner), *found[1:]], wanted, budget, callback, on_grasp)
    refined = [found[0], *((refine_grasp(p, r, budget, callback), p) for r, p in found[1:])]
    kept: list = []
    for pair in refined:
        add_distinct(kept, pair)  # refinement may have moved two grasps together
    return ranked(first, [r for r, _ in kept], wanted, budget)
