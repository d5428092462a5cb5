"""Contacts robust to the normal: a grasp is returned only if it is form closure whichever normal of its
contacts' normal cones a fingertip meets (beyond the paper).

A contact within ``edge_margin`` (times the characteristic length) of an edge between triangles of other
normals (:class:`~formclosure_ros.geometry.normals.NormalCones`) is given the narrower cone of
:func:`~formclosure_ros.solver.wrenches.robust_friction`; a grasp that is form closure with those cones is
form closure under every adjacent triangle's normal, at every contact at once.  A returned grasp that is
not is moved: each such contact goes ``2 edge_margin`` into its contact region, towards the region's
centroid, and the grasp is kept if it is then form closure both ways; otherwise it is dropped when the
faces were chosen automatically, and kept, with a word, on faces the request gave (the paper's method on
those faces may have no grasp off their edges).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from formclosure_ros.common.options import PlanOptions
from formclosure_ros.common.outcomes import PlanStatus
from formclosure_ros.common.result import Grasp, PlanResult, joined
from formclosure_ros.geometry.mesh import GraspObject
from formclosure_ros.geometry.normals import NormalCones
from formclosure_ros.solver.planner import GraspPlanner, cached_planner
from formclosure_ros.solver.quality import ferrari_canny_epsilon
from formclosure_ros.solver.wrenches import ContactWrenchModel, edge_wrenches, narrowed_cones, robust_friction


def robust_mu(obj: GraspObject, options: PlanOptions, faces, points: np.ndarray) -> np.ndarray:
    """``(n,)`` the friction coefficient each contact is held to (``mu`` away from edges; 0 or less: none
    fits), from the normal cones of ``obj``'s surface within ``edge_margin``."""
    margin = options.edge_margin * obj.characteristic_length
    mu, m = options.friction_coefficient, options.cone_edges
    if margin <= 0.0:
        return np.full(len(points), mu)
    base = getattr(obj.faces, "base_object", obj)
    return robust_friction(mu, m, NormalCones.of(base).spread(points, np.asarray(faces), margin))


def robust_wrenches(model: ContactWrenchModel, points: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """``(n m, 6)`` the primitive wrenches of ``model``'s faces at ``points`` with the friction
    coefficients ``mu`` (one per contact) in place of the model's."""
    edges = narrowed_cones(model.edges, model.frames[:, 2], mu, model.mu)
    return edge_wrenches(edges, np.asarray(points, dtype=float), model.center, model.torque_scale)


def robust(planner: GraspPlanner, points: np.ndarray, mu: np.ndarray | None = None) -> bool:
    """Whether the grasp ``points`` on ``planner``'s faces is form closure with its robust cones
    (``mu``: their friction coefficients, if known, from :func:`robust_mu`)."""
    if mu is None:
        mu = robust_mu(planner.obj, planner.options, planner.face_indices, points)
    if (mu == planner.options.friction_coefficient).all():
        return True
    if (mu <= 0.0).any():
        return False
    return planner.test(robust_wrenches(planner.model, points, mu)).form_closure


def robust_results(found: list, obj: GraspObject, options: PlanOptions,
                   enforce: bool = True) -> tuple[list, str]:
    """``found`` (form-closure results with their planners) robust to their contacts' normals: each kept,
    moved off its edges (a new result) or dropped, best epsilon first; and what was done in words ("" for
    nothing).  Without ``enforce`` (faces the request gave), a grasp that cannot be moved is kept, and
    the words say that it is form closure with its faces' normals only."""
    if options.edge_margin <= 0.0:
        return found, ""

    def moved(pair, points, epsilon, test):
        result, planner = pair
        return dataclasses.replace(
            result, contact_points=points, fingertip_poses=planner.poses(points), epsilon=epsilon,
            distance_difference=float(test.distance_difference),
            detail=joined(result.detail, f"moved off an edge (epsilon was {result.epsilon:.4g})")), planner
    kept, words = _robust_each(found, lambda pair: pair[1], lambda pair: pair[0].contact_points, moved,
                               enforce)
    kept.sort(key=lambda pair: -pair[0].epsilon)
    return kept, words


def robust_only(result: PlanResult, obj: GraspObject, options: PlanOptions,
                enforce: bool = True) -> PlanResult:
    """``result`` with every ranked grasp robust to its contacts' normals (moved or dropped, see the
    module docstring); NOT_FOUND, saying why, when none is left.  Without ``enforce``, as
    :func:`robust_results`."""
    if not result.success or options.edge_margin <= 0.0:
        return result

    def moved(grasp, points, epsilon, test):
        return Grasp(grasp.face_indices, points, planner_of(grasp).poses(points), epsilon,
                     float(test.distance_difference))

    def planner_of(grasp):
        return cached_planner(obj, grasp.face_indices, options)
    kept, words = _robust_each(result.grasps, planner_of, lambda grasp: grasp.contact_points, moved, enforce)
    return robust_answer(result, kept, words) if words else result


def robust_answer(result: PlanResult, kept: list[Grasp], words: str) -> PlanResult:
    """``result`` with the grasps ``kept``, best epsilon first, and ``words`` said; NOT_FOUND when none."""
    if not kept:
        return dataclasses.replace(result, status=PlanStatus.NOT_FOUND, grasps=(), epsilon=0.0,
                                   detail=f"no grasp robust to its contacts' normals: {words}"
                                          + (f" ({result.detail})" if result.detail else ""))
    return result.with_grasps(sorted(kept, key=lambda g: -g.epsilon), joined(result.detail, words))


def _robust_each(items, planner_of, points_of, moved, enforce: bool) -> tuple[list, str]:
    """Each of ``items`` (grasps with a planner and points) kept when robust, ``moved(item, points,
    epsilon, test)`` when its contacts moved inward are, else dropped (kept without ``enforce``); the
    items kept and what was done in words."""
    kept, moves, dropped = [], 0, 0
    for item in items:
        planner, points = planner_of(item), points_of(item)
        mu = robust_mu(planner.obj, planner.options, planner.face_indices, points)
        if robust(planner, points, mu):
            kept.append(item)
            continue
        inward = _moved_inward(planner, points, mu)
        W = planner.model.primitive_wrenches(inward)
        test = planner.test(W)
        if test.form_closure and robust(planner, inward):
            kept.append(moved(item, inward, ferrari_canny_epsilon(W), test))
            moves += 1
        else:
            dropped += 1
            if not enforce:
                kept.append(item)
    return kept, _words(moves, dropped, enforce)


def _words(moved: int, dropped: int, enforce: bool = True) -> str:
    if not moved and not dropped:
        return ""
    if not enforce:
        return (f"{moved} grasp(s) moved off edges; {dropped} with a contact on an edge of the faces given "
                f"could not be: form closure with the faces' own normals, not under every normal within "
                f"edge_margin of the contact")
    return (f"{moved} grasp(s) moved off edges and {dropped} dropped: form closure must hold under every "
            f"normal within edge_margin of a contact")


def _moved_inward(planner: GraspPlanner, points: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """Each contact not held to ``mu`` alone (its :func:`robust_mu`) moved ``2 edge_margin`` towards its
    region's centroid."""
    step = 2.0 * planner.options.edge_margin * planner.obj.characteristic_length
    moved = np.array(points, dtype=float)
    for i, face in enumerate(planner.faces):
        if mu[i] != planner.options.friction_coefficient:
            centre = np.asarray(face.region_vertices, dtype=float).mean(axis=0)
            toward = centre - moved[i]
            length = np.linalg.norm(toward)
            if length > 0:
                moved[i] = face.project(moved[i] + min(step, length) * toward / length)
    return moved
