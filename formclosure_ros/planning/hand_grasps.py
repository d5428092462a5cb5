"""Form-closure grasps a given hand can take (beyond the paper): where its fingertips arrive when it closes
on the object, tested as the paper's grasps are, kept only when no link enters the object.

Each candidate is drawn as a hand would be brought to the object:

1. **a wrist pose**: the palm's approach axis (:attr:`HandModel.approach_axis`) along the inward normal of a
   surface point drawn uniformly by area, turned at random about it, the hand's grasp centre between that
   point and the object's centre of mass; then backed off along the axis until the open hand is clear of
   the object (and of the scene);
2. **a closing** from the open hand toward a random closed one
   (:func:`~formclosure_ros.hand.closing.close_fingers`): every finger stops where its fingertip sphere
   meets the surface; a finger that meets nothing closes again along another random path (the others
   stay), up to ``FINGER_RETRIES`` times, and then rejects the draw;
3. **the contacts**: each fingertip's nearest point of the contact regions, on its face, in finger order
   (two fingers may share a face); form closure by Liu's test (eqs. 5-8) with the faces' normals and
   with the robust cones of contacts near an edge (:mod:`formclosure_ros.planning.robust`), epsilon by
   Ferrari-Canny; contacts that are not get the paper's search on their faces from where they are
   (eqs. 9-13, its Approach 1) before the draw is dropped;
4. **the placement**: damped least squares put each fingertip centre exactly at ``contact + r n``
   (:meth:`HandModel.reach`, joints within their limits), and no link may enter the object deeper than
   ``MAX_PENETRATION`` (:class:`~formclosure_ros.hand.collision.HandCollision`), nor into the scene's
   obstacles and supports; the pre-grasp is the open hand backed off ``approach`` along the axis, clear
   of them too.

Once :data:`PLANNED_AFTER` closings are drawn, up to :data:`PLANNED_TIME` of the work goes to grasps of
point fingertips that the paper's planner found (the request's own plan, without a hand), the hand put on
it by inverse kinematics (:func:`~formclosure_ros.hand.placement.place_hand`) and checked the same way:
small objects, which a closing hand sweeps past, are reached so.

Draws go on until the budget or ``HAND_PATIENCE`` draws in a row without a better grasp (after
``max_grasps`` were found); the distinct grasps are ranked by epsilon.  Every rejected draw is counted by
its reason (:data:`REASONS`).
"""

from __future__ import annotations

import dataclasses
import threading
import time
import weakref
from dataclasses import dataclass
from typing import Callable

import numpy as np
import pinocchio as pin

from formclosure_ros.common.budget import Budget
from formclosure_ros.common.exceptions import InvalidInputError
from formclosure_ros.common.options import PlanOptions
from formclosure_ros.common.outcomes import PlanStatus, Termination
from formclosure_ros.common.result import HandPosture, PlanResult
from formclosure_ros.geometry.mesh import GraspObject
from formclosure_ros.geometry.solid import INSIDE, PROBE, WindingSolid
from formclosure_ros.hand.closing import SurfaceDistance, close_fingers
from formclosure_ros.hand.collision import HandCollision, scene_obstacles
from formclosure_ros.hand.model import REACH_TOLERANCE, HandModel
from formclosure_ros.hand.placement import place_hand
from formclosure_ros.planning.ranked import distinct, ranked, same_grasp_distance
from formclosure_ros.planning.robust import robust_mu
from formclosure_ros.planning.sampling import SurfaceSampler, surface_geometry
from formclosure_ros.scene.model import Scene
from formclosure_ros.solver.closure import shared_test
from formclosure_ros.solver.planner import IterationCallback, cached_planner
from formclosure_ros.solver.quality import ferrari_canny_epsilon
from formclosure_ros.solver.wrenches import edge_wrenches, narrowed_cones

#: Deepest a link may enter the object (metres).
MAX_PENETRATION = 1e-3
#: Why a draw was rejected, in the order a reply lists them.
REASONS = ("clearance", "reach", "joint_limits", "surface", "closure", "collision", "approach")
#: Draws in a row without a better grasp that end the search once ``max_grasps`` grasps were found.
HAND_PATIENCE = 40
#: Back-off steps of the open hand over the object's characteristic length and the hand's span, at most,
#: and halvings of the last.
BACK_OFF_STEPS, BACK_OFF_HALVINGS = 12, 3
#: Then the hand is backed off farther by up to this share of its palm's distance to its grasp centre, at
#: random (fingertips that meet the object nearer its middle).
BACK_OFF_EXTRA = 0.8
#: The pre-grasp's distance back along the approach axis, relative to the hand's span, when the options
#: give no ``approach_distance``.
PRE_GRASP_SHARE = 0.25
#: After ``PLANNED_AFTER`` closings, a draw is a grasp of point fingertips planned by the paper's method
#: (the hand placed on it by inverse kinematics) instead of a closing while those have cost under
#: ``PLANNED_TIME`` of the work so far, counted in closings and not by the clock, so that the same request
#: gives the same answer: a placement's try (one descent) costs ``TRY_COST`` closings, their plan
#: ``PLAN_COST`` (as measured on the test hands). At most ``PLANNED_GRASPS`` of them, planned within
#: ``PLANNED_SHARE`` of the budget left.
PLANNED_AFTER, PLANNED_TIME, PLANNED_GRASPS, PLANNED_SHARE = 24, 0.3, 10, 0.2
TRY_COST, PLAN_COST = 6, 25
#: Closings again of the fingers that met nothing (each finger's chain is its own: the others stay).
FINGER_RETRIES = 3
#: Seconds the paper's search may take to move a closing's contacts that are not form closure.
SEARCH_TIME = 0.05
#: Angle (radians) by which the approach axis is tilted at random off the surface's inward normal, at most.
TILT = 0.35
#: The closing goes to at least ``1 - PRESHAPE`` of each joint's way from open to closed (at random).
PRESHAPE = 0.4


@dataclass(frozen=True)
class _Candidate:
    face_indices: tuple[int, ...]
    contact_points: np.ndarray
    epsilon: float
    q: np.ndarray
    pre_grasp: np.ndarray
    direction: np.ndarray
    distance: float
    penetration: float


class HandGraspSearch:
    """Draws of a hand closing on one object (see the module docstring), for one set of options."""

    def __init__(self, obj: GraspObject, hand: HandModel, options: PlanOptions,
                 collision: HandCollision | None = None, scene: Scene | None = None) -> None:
        if options.fingertip_radius != hand.fingertip_radius:
            hand = hand.with_radius(options.fingertip_radius)
        self.obj, self.hand, self.options = obj, hand, options
        self.collision = collision if collision is not None else hand_collision(obj, hand)
        self.scene = scene
        self.obstacles = scene_obstacles(scene) if scene is not None and not scene.empty else []
        geometry = surface_geometry(obj)
        self.surface = SurfaceDistance(geometry.triangles)
        self.triangle_face = geometry.face
        self.sampler = SurfaceSampler(obj, options)
        self.test = shared_test(options.boundary_tol)
        self.length = obj.characteristic_length
        self.normals = np.asarray(obj.faces.normals, dtype=float)
        self.approach = options.approach_distance or PRE_GRASP_SHARE * hand.span
        self.min_distance = options.min_contact_distance * self.length
        bounds = obj.report is None or obj.report.bounds_solid   # an open surface bounds no solid
        self.solid = WindingSolid(np.asarray(obj.mesh.vertices, dtype=float),
                                  np.asarray(obj.mesh.faces)) if bounds else None
        self.rejected = dict.fromkeys(REASONS, 0)
        #: Descents the placements on point grasps made (their cost).
        self.tries = 0

    def draw(self, rng: np.random.Generator) -> _Candidate | None:
        """One draw: a hand-feasible form-closure grasp, or None (the reason counted in ``rejected``)."""
        hand = self.hand
        start, end = self._preshape(rng)
        wrist = self._wrist(rng, start)
        if wrist is None:
            return self._reject("clearance")
        start[:7] = end[:7] = wrist
        closing = close_fingers(hand, start, end, self.surface)
        for _ in range(FINGER_RETRIES):   # the fingers that met nothing close again, along other paths
            if closing.touched.all():
                break
            again, other = self._preshape(rng)
            retry_start, retry_end = closing.q.copy(), closing.q.copy()
            for k in np.flatnonzero(~closing.touched):
                ids = 7 + np.asarray(hand.finger_joints[k], dtype=int)
                retry_start[ids], retry_end[ids] = again[ids], other[ids]
            closing = close_fingers(hand, retry_start, retry_end, self.surface)
        if not closing.touched.all():
            return self._reject("reach")
        _, points, triangles = self.surface.nearest(hand.fingertip_centres(closing.q))
        faces = self.triangle_face[triangles]
        unfit = self._unfit(faces, points)
        if unfit:
            return self._reject(unfit)
        epsilon = self._closure(faces, points)
        if epsilon is None:   # the paper's search on these faces, from these points (its Approach 1)
            points = self._searched(faces, points)
            if points is not None and self._unfit(faces, points):
                points = None   # moved where the closing's checks no longer hold
            epsilon = None if points is None else self._closure(faces, points)
            if epsilon is None:
                return self._reject("closure")
        q, errors = hand.reach(points + hand.fingertip_radius * self.normals[faces], closing.q)
        if errors.max() >= REACH_TOLERANCE:
            return self._reject("joint_limits" if hand.at_limit(q) else "reach")
        clear = self._clear(q, start)
        if isinstance(clear, str):
            return self._reject(clear)
        return _Candidate(tuple(int(f) for f in faces), points, epsilon, q, *clear)

    def placed(self, faces: np.ndarray, points: np.ndarray,
               budget: Budget | None = None) -> _Candidate | None:
        """The hand placed on a grasp of point contacts (one per finger, from the paper's planner):
        :func:`~formclosure_ros.hand.placement.place_hand` chooses which finger takes which contact and
        reaches them; then the same checks as a closing's, and the pre-grasp the open hand backed off
        along its approach axis."""
        hand = self.hand
        placement, rejected = place_hand(hand, self.collision, points, self.normals[faces], MAX_PENETRATION,
                                         budget=budget)
        self.tries += sum(rejected.values()) + (placement is not None)
        if placement is None:
            return self._reject("collision" if rejected["collision"] else "reach")
        order = list(placement.contacts)
        faces, points, q = faces[order], points[order], placement.q
        unfit = self._unfit(faces, points)
        if unfit:
            return self._reject(unfit)
        clear = self._clear(q, hand.configuration(0.0))
        if isinstance(clear, str):
            return self._reject(clear)
        epsilon = self._closure(faces, points)
        if epsilon is None:
            return self._reject("closure")
        return _Candidate(tuple(int(f) for f in faces), points, epsilon, q, *clear)

    def _unfit(self, faces: np.ndarray, points: np.ndarray) -> str:
        """Why no fingertips can take these contacts ("collision": too close or overlapping spheres;
        "surface": where no fingertip can touch), or "" when they can."""
        if self._overlapping(faces, points):
            return "collision"
        return "" if self._on_surface(faces, points) else "surface"

    def _clear(self, q: np.ndarray, opened: np.ndarray) -> tuple | str:
        """``(pre_grasp, direction, distance, penetration)`` of the candidate at ``q``, the pre-grasp
        ``opened``'s joints with the wrist backed off along the approach axis; or why not ("collision":
        a link too deep at ``q``; "approach": the pre-grasp touches the object or scene)."""
        deepest = self._deepest(q)
        if deepest > MAX_PENETRATION:
            return "collision"
        axis = self.hand.palm_placement(q).rotation @ self.hand.approach_axis
        pre = opened.copy()
        pre[:3] = q[:3] - self.approach * axis
        pre[3:7] = q[3:7]
        if self._deepest(pre, exact=False) > 0.0:
            return "approach"
        return pre, axis, self.approach, float(deepest)

    def _on_surface(self, faces: np.ndarray, points: np.ndarray) -> bool:
        """Whether a fingertip can touch each contact: just outside it along its face's normal (at
        ``PROBE`` of the object's size) the winding number is below 1/2, just inside above (not in a seam
        between touching pieces, nor on an internal sheet); always, for an open surface."""
        if self.solid is None:
            return True
        normals = self.normals[faces]
        step = PROBE * self.length
        winding = self.solid.winding(np.vstack([points + step * normals, points - step * normals]))
        outside, inside = winding[:len(points)], winding[len(points):]
        return bool((outside < INSIDE).all() and (inside > INSIDE).all())

    def _overlapping(self, faces: np.ndarray, points: np.ndarray) -> bool:
        """Two contacts closer than ``min_contact_distance``, or two fingertip spheres (on the contacts'
        outward normals) that overlap."""
        pairs = np.triu_indices(len(points), 1)
        if np.linalg.norm(points[:, None] - points[None], axis=2)[pairs].min() < self.min_distance:
            return True
        centres = points + self.hand.fingertip_radius * self.normals[faces]
        gaps = np.linalg.norm(centres[:, None] - centres[None], axis=2)[pairs]
        return bool(gaps.min() < 2.0 * self.hand.fingertip_radius * (1.0 - 1e-9))

    def _deepest(self, q: np.ndarray, exact: bool = True) -> float:
        """The deepest any link enters the object or the scene at ``q`` (0: none touches), the fingertip
        spheres in the scene included; without ``exact``, positive exactly when one does."""
        deepest = max(self.collision.penetrations(q, exact=exact).values(), default=0.0)
        if self.obstacles:
            deepest = max(deepest, *self.collision.obstacle_penetrations(q, self.obstacles).values(), 0.0)
            tips = self.scene.distance(self.hand.fingertip_centres(q)) - self.hand.fingertip_radius
            deepest = max(deepest, -float(tips.min()))
        return deepest

    def _reject(self, reason: str) -> None:
        self.rejected[reason] += 1
        return None

    def _preshape(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """The closing's start (the hand open) and end (each finger's flexing joints at least ``1 -
        PRESHAPE`` of the way to closed, at random; a twisting joint at one random position of the middle
        half of its range, in both)."""
        hand = self.hand
        start, end = hand.configuration(0.0), hand.configuration(1.0)
        span, moving = hand.closed - hand.open, _moving(hand)
        end[7:] = np.where(moving, hand.open + rng.uniform(1 - PRESHAPE, 1.0, len(span)) * span, end[7:])
        twists = moving & hand.twist   # a twisting joint holds a random position of its middle half
        middle, half = 0.5 * (hand.lower + hand.upper), 0.25 * (hand.upper - hand.lower)
        start[7:][twists] = end[7:][twists] = rng.uniform(middle - half, middle + half)[twists]
        return start, end

    def _wrist(self, rng: np.random.Generator, q: np.ndarray) -> np.ndarray | None:
        """The wrist pose of a draw (position, quaternion), the hand at ``q``'s joints clear of the object;
        None when backing off does not clear it."""
        hand = self.hand
        faces, points = self.sampler.draw(rng, 1, 1)
        face, point = int(faces[0, 0]), points[0, 0]
        inward = -self.normals[face]
        axis = _tilted(inward, rng.uniform(0.0, TILT), rng)
        share = rng.uniform()   # the hand's axis: between its fingers' and the palm-to-grasp-centre direction
        to_centre = hand.grasp_centre / np.linalg.norm(hand.grasp_centre)
        toward = share * hand.approach_axis + (1 - share) * to_centre
        turn = pin.Quaternion.FromTwoVectors(toward / np.linalg.norm(toward), axis).matrix()
        turn = pin.AngleAxis(rng.uniform(0, 2 * np.pi), axis).matrix() @ turn
        centre = point + rng.uniform(0.2, 1.0) * (self.obj.center_of_mass - point)
        q = q.copy()
        q[:3], q[3:7] = 0.0, pin.Quaternion(np.eye(3)).coeffs()
        palm = hand.palm_placement(q)   # the palm's placement relative to the root at this preshape
        rotation = turn @ palm.rotation.T
        root = centre - rotation @ (palm.rotation @ hand.grasp_centre + palm.translation)
        q[3:7] = pin.Quaternion(rotation).coeffs()
        step = (self.length + hand.span) / BACK_OFF_STEPS
        for k in range(BACK_OFF_STEPS + 1):
            q[:3] = root - k * step * axis
            if self._deepest(q, exact=False) == 0.0:
                break
        else:
            return None
        if k > 0:   # nearer: halve the last step while the hand stays clear
            low, high = k - 1.0, float(k)
            for _ in range(BACK_OFF_HALVINGS):
                q[:3] = root - 0.5 * (low + high) * step * axis
                if self._deepest(q, exact=False) > 0.0:
                    low = 0.5 * (low + high)
                else:
                    high = 0.5 * (low + high)
            q[:3] = root - high * step * axis
        # then a little farther, at random
        q[:3] -= rng.uniform(0.0, BACK_OFF_EXTRA) * np.linalg.norm(hand.grasp_centre) * axis
        return q[:7]

    def _searched(self, faces: np.ndarray, points: np.ndarray) -> np.ndarray | None:
        """The points where the paper's search (eqs. 9-13) from ``points`` on ``faces`` reaches form
        closure, one start, within :data:`SEARCH_TIME`; None if it does not."""
        planner = cached_planner(self.obj, tuple(int(f) for f in faces), self.options)
        try:
            result = planner.plan(points, budget=Budget(SEARCH_TIME), restarts=0)
        except InvalidInputError:
            return None
        return np.asarray(result.contact_points) if result.success else None

    def _closure(self, faces: np.ndarray, points: np.ndarray) -> float | None:
        """Epsilon of the contacts with their faces' normals, if form closure both so and with the robust
        cones of contacts near an edge; None otherwise."""
        W = self.sampler.wrenches(faces[None], points[None])[0]
        if not self.test(W).form_closure:
            return None
        mu = robust_mu(self.obj, self.options, faces, points)
        if (mu <= 0.0).any():
            return None
        if (mu < self.options.friction_coefficient).any():
            normals = self.normals[faces]
            edges = narrowed_cones(self.sampler.edges[faces], -normals, mu, self.options.friction_coefficient)
            if not self.test(edge_wrenches(edges, points, self.sampler.center,
                                           self.sampler.torque_scale)).form_closure:
                return None
        return ferrari_canny_epsilon(W)

    def posture(self, candidate: _Candidate) -> HandPosture:
        """The hand's part of a grasp, shaped as ``moveit_msgs/Grasp``."""
        hand = self.hand
        root = pin.XYZQUATToSE3(candidate.q[:7])
        return HandPosture(
            frame=hand.root_link, position=root.translation,
            orientation=pin.Quaternion(root.rotation).coeffs(), joint_names=hand.joint_names,
            positions=candidate.q[7:], pre_grasp_positions=candidate.pre_grasp[7:],
            approach_direction=candidate.direction, approach_distance=candidate.distance,
            fingers=hand.fingertip_links, penetration=candidate.penetration)


def _moving(hand: HandModel) -> np.ndarray:
    """Per joint of ``q[7:]``, whether it is a finger's own."""
    mask = np.zeros(len(hand.lower), dtype=bool)
    for joints in hand.finger_joints:
        mask[list(joints)] = True
    return mask


def _tilted(axis: np.ndarray, angle: float, rng: np.random.Generator) -> np.ndarray:
    """``axis`` turned by ``angle`` about a random perpendicular."""
    side = np.cross(axis, rng.normal(size=3))
    side /= np.linalg.norm(side)
    return np.cos(angle) * axis + np.sin(angle) * side


_COLLISIONS: "weakref.WeakKeyDictionary[GraspObject, dict]" = weakref.WeakKeyDictionary()
_COLLISIONS_LOCK = threading.Lock()


def hand_collision(obj: GraspObject, hand: HandModel) -> HandCollision:
    """The hand's collision geometry against ``obj``, built once per object and hand (the same for every
    fingertip radius: the radius is not in the kinematics or the geometry)."""
    with _COLLISIONS_LOCK:
        per_object = _COLLISIONS.setdefault(obj, {})
        key = (hand.urdf, hand.fingertip_links, hand.fingertip_offset, hand.package_dirs)
        if key not in per_object:
            collision = HandCollision(hand, obj.mesh.vertices, obj.mesh.faces, hand.package_dirs)
            per_object[key] = (hand, collision)
        return per_object[key][1]


def plan_with_hand(obj: GraspObject, hand: HandModel, options: PlanOptions, budget: Budget | None = None,
                   on_grasp: Callable[[PlanResult], None] | None = None, scene: Scene | None = None,
                   callback: IterationCallback | None = None,
                   plan_points: Callable[[PlanOptions, Budget], PlanResult] | None = None) -> PlanResult:
    """The ranked hand-feasible form-closure grasps of ``hand`` on ``obj`` (see the module docstring).

    Each grasp's contacts are in finger order (``face_indices[k]`` is finger ``k``'s face) and carries
    its :class:`~formclosure_ros.common.result.HandPosture`.  The result's ``hand_rejections`` counts the
    draws rejected, by reason; ``callback`` is called with the record of each grasp found (``qp_status``
    ``"hand closing"``), ``on_grasp`` with each that raises the best.  ``plan_points(options, budget)``
    plans grasps of point fingertips on the object (the request's planner): after :data:`PLANNED_AFTER`
    draws, some place the hand on one of them instead of closing it (:data:`PLANNED_TIME`).  With a
    ``scene``, no link (and no fingertip sphere) may enter its obstacles or go below its support planes
    either.
    """
    budget = Budget.of(budget, options.max_planning_time)
    t0 = time.perf_counter()
    search = HandGraspSearch(obj, hand, options, scene=scene)
    rng = np.random.default_rng([options.seed, 3])
    distance = same_grasp_distance(options, obj.characteristic_length)
    found: list[PlanResult] = []
    best, since, draws, first = 0.0, 0, 0, None
    planned: list | None = None   # point grasps of the paper's planner, made when first wanted
    placing = 0                   # their cost, in closings (see PLANNED_TIME)
    placements = 0
    while not budget.expired():
        if len(found) >= options.max_grasps and since >= HAND_PATIENCE:
            break
        draws += 1
        since += 1
        closings = draws - placements
        if draws > PLANNED_AFTER and planned != [] and placing < PLANNED_TIME * (placing + closings):
            if planned is None:
                planned = _point_grasps(plan_points, hand, options, budget) if plan_points else []
                placing += PLAN_COST
            tries = search.tries
            candidate = search.placed(*planned.pop(0), budget=budget) if planned else None
            placing += TRY_COST * (search.tries - tries)
            placements += 1
        else:
            candidate = search.draw(rng)
        if candidate is None:
            continue
        result = _as_result(obj, options, candidate, search.posture(candidate))
        if result is None or not all(distinct(result, other, distance) for other in found):
            continue
        if first is None:
            first = time.perf_counter() - t0
        found.append(result)
        if result.epsilon > best:
            best, since = result.epsilon, 0
            if on_grasp is not None:
                on_grasp(result)
        if callback is not None:
            callback(result.history[-1])
    rejected = {k: v for k, v in search.rejected.items() if v}
    reasons = ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in rejected.items()) or "none"
    words = (f"{draws} closing(s) of the hand {hand.name!r}, {len(found)} hand-feasible form-closure "
             f"grasp(s); rejected: {reasons}")
    if options.fingertip_radius == 0.0:
        words += ("; fingertip_radius is 0: the fingertips are points, and a fingertip link's own geometry "
                  "then enters the object (give the radius of the hand's fingertip balls)")
    timings = {"hand": time.perf_counter() - t0, "solve": time.perf_counter() - t0}
    if first is not None:
        timings["first_grasp"] = first
    if not found:
        return PlanResult(PlanStatus.NOT_FOUND, f"no hand-feasible form-closure grasp: {words}", budget.why(),
                          timings=timings,
                          hand_rejections=rejected, torque_scale=search.sampler.torque_scale,
                          center_of_mass=obj.center_of_mass, center_of_mass_source=obj.center_of_mass_source)
    top = max(found, key=lambda r: r.epsilon)
    base = dataclasses.replace(top, timings=timings, hand_rejections=rejected, detail=words,
                               starts_used=draws)
    return ranked(base, found, options.max_grasps, budget)


def _point_grasps(plan_points: Callable[[PlanOptions, Budget], PlanResult], hand: HandModel,
                  options: PlanOptions, budget: Budget) -> list[tuple[np.ndarray, np.ndarray]]:
    """Up to :data:`PLANNED_GRASPS` ranked grasps of point fingertips (one per finger, the fingertip's
    radius) by ``plan_points``, within :data:`PLANNED_SHARE` of what is left of ``budget``: their faces
    and points."""
    points_only = dataclasses.replace(options, finger_count=hand.fingers, max_grasps=PLANNED_GRASPS,
                                      ascent_patience=0)
    result = plan_points(points_only, budget.share(PLANNED_SHARE))
    return [(np.asarray(g.face_indices), np.asarray(g.contact_points)) for g in result.grasps]


def _as_result(obj: GraspObject, options: PlanOptions, candidate: _Candidate,
               posture: HandPosture) -> PlanResult | None:
    """The plan result of a candidate, on its faces in finger order, tested again by its planner's test."""
    planner = cached_planner(obj, candidate.face_indices, options)
    W = planner.model.primitive_wrenches(candidate.contact_points)
    test = planner.test(W)
    if not test.form_closure:
        return None
    record = planner.record(test, candidate.contact_points, k=0, start=0, qp_status="hand closing")
    return PlanResult(
        PlanStatus.FORM_CLOSURE, "", Termination.FORM_CLOSURE, face_indices=candidate.face_indices,
        contact_points=candidate.contact_points, fingertip_poses=planner.poses(candidate.contact_points),
        history=(record,), distance_difference=float(test.distance_difference),
        epsilon=ferrari_canny_epsilon(W), torque_scale=planner.model.torque_scale,
        center_of_mass=obj.center_of_mass, center_of_mass_source=obj.center_of_mass_source,
        hand=posture)
