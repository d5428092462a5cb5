"""The grasp planner: initial grasp, qualitative test and search (Sec. 3.5).

Data flows one way: faces -> wrench model (eqs. 1-4) -> initial grasp
(eq. 14) -> qualitative test (eqs. 5-8) -> search step (eqs. 9-13) -> test ...

Two search methods:

* ``"paper"`` -- the paper's fixed step ``alpha`` along the normalized facet
  normal ``e``, every step accepted;
* ``"adaptive"`` (default) -- the same step QP, but a step is accepted only if
  ``|PO| - |PQ|`` decreases; a rejected step halves ``alpha`` and a success
  doubles it, so no per-object tuning of ``step_size`` is needed.

Both stop on form closure, the iteration limit, the wall-clock limit,
stagnation (no progress of the best ``|PO| - |PQ|`` over a window of
iterations, or the points stop moving) or oscillation (no progress while the
distance difference keeps going up and down, the paper's Fig. 8).  A failed
start may be followed by restarts from other initial grasps, seeded so that
the same request gives the same answer.
"""

from __future__ import annotations

import collections
import threading
import time
import weakref
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from formclosure_ros.common.budget import Budget
from formclosure_ros.common.exceptions import InvalidInputError
from formclosure_ros.common.options import PlanOptions, is_integer
from formclosure_ros.common.outcomes import ClosureStatus, PlanStatus, Termination
from formclosure_ros.common.result import FingertipPose, IterationRecord, PlanResult
from formclosure_ros.geometry.faces import Face
from formclosure_ros.geometry.mesh import GraspObject
from formclosure_ros.solver.certificates import infeasibility_reason
from formclosure_ros.solver.closure import ClosureTest, shared_test
from formclosure_ros.solver.qp import FaceRows, InitialGraspQP, SearchStepQP
from formclosure_ros.solver.quality import ferrari_canny_epsilon
from formclosure_ros.solver.wrenches import ContactWrenchModel, tangent_basis

IterationCallback = Callable[[IterationRecord], None]

_UNCHECKED = object()
#: Terminations after which no further start is tried.
_FINAL = (Termination.FORM_CLOSURE, Termination.TIME_LIMIT, Termination.INFEASIBLE, Termination.CANCELLED)


def check_finger_count(count: int) -> None:
    """Refuse fewer than 3 fingers: form closure needs at least 3 hard point contacts in 3D."""
    if count < 3:
        raise InvalidInputError(f"{count} finger(s): form closure is impossible with fewer than 3 hard point "
                                "contacts in 3D; give at least 3 faces")


def fingertip_pose(face: Face, point: np.ndarray, radius: float = 0.0) -> FingertipPose:
    """The pose of a fingertip of ``radius`` touching ``face`` at ``point`` (see :class:`FingertipPose`)."""
    t1, t2, n_in = tangent_basis(face)
    quat = matrix_quaternion(np.column_stack([t1, t2, n_in]))
    return FingertipPose(np.asarray(point, dtype=float) - radius * n_in, quat)


def matrix_quaternion(m: np.ndarray) -> np.ndarray:
    """The unit quaternion ``(x, y, z, w)`` of a rotation matrix, in closed form.

    The branch on the largest of the diagonal and the trace (Shepperd's method) is the one
    ``scipy.spatial.transform.Rotation.from_matrix`` takes, so the quaternion is the same, sign included,
    without scipy's per-call overhead.
    """
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    choice = int(np.argmax([m[0, 0], m[1, 1], m[2, 2], trace]))
    q = np.empty(4)
    if choice == 3:
        q[:] = (m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1], 1.0 + trace)
    else:
        i = choice
        j, k = (i + 1) % 3, (i + 2) % 3
        q[i] = 1.0 - trace + 2.0 * m[i, i]
        q[j] = m[j, i] + m[i, j]
        q[k] = m[k, i] + m[i, k]
        q[3] = m[k, j] - m[j, k]
    return q / np.sqrt(q @ q)


def random_points_on_faces(faces: Sequence[Face], rng: np.random.Generator,
                           count: int | None = None) -> np.ndarray:
    """Points uniform on the faces' convex contact regions, one per face.

    A fan triangle of each region is chosen with probability proportional to
    its area, then a uniform point in it.  Returns ``(n, 3)`` points, or
    ``(count, n, 3)`` for ``count`` independent draws at once.
    """
    draws = 1 if count is None else count
    out = np.empty((draws, len(faces), 3))
    for j, face in enumerate(faces):
        v = np.asarray(face.region_vertices, dtype=float)
        tri = np.stack([np.repeat(v[:1], len(v) - 2, axis=0), v[1:-1], v[2:]], axis=1)  # fan
        areas = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        t = tri[rng.choice(len(tri), size=draws, p=areas / areas.sum())]
        ab = rng.random((draws, 2))
        flip = ab.sum(axis=1) > 1.0
        ab[flip] = 1.0 - ab[flip]
        out[:, j] = t[:, 0] + ab[:, :1] * (t[:, 1] - t[:, 0]) + ab[:, 1:] * (t[:, 2] - t[:, 0])
    return out[0] if count is None else out


class GraspPlanner:
    """Plans form-closure grasps on one face set of one object.

    Everything that depends only on the faces (cone edges, wrench maps, the
    two OSQP workspaces, the HiGHS instance) is built here, once; each call of
    :meth:`plan` only updates them.  Not thread-safe: one planner per thread.

    Parameters
    ----------
    obj
        The loaded object (:func:`formclosure_ros.geometry.mesh.load_object`).
    face_indices
        One face per finger (at least 3).
    options
        :class:`PlanOptions`.

    Raises
    ------
    InvalidInputError
        For fewer than three fingers, a face index out of range or unusable
        options.
    """

    def __init__(self, obj: GraspObject, face_indices: Sequence[int],
                 options: PlanOptions = PlanOptions()) -> None:
        t0 = time.perf_counter()
        options.check_wrench_count(len(face_indices))  # first: a huge list costs nothing more
        indices = list(face_indices)
        check_finger_count(len(indices))
        for i in indices:
            if not is_integer(i):
                raise InvalidInputError(f"face index must be an integer, got {i!r}")
        self.options = options
        self.obj = obj
        self.face_indices = tuple(int(i) for i in indices)
        self.faces = [obj.face(i) for i in self.face_indices]
        length = obj.characteristic_length
        self.torque_scale = options.torque_scale_for(length)
        self.model = ContactWrenchModel(self.faces, options.friction_coefficient, options.cone_edges,
                                        obj.center_of_mass, self.torque_scale)
        self._face_rows = FaceRows(self.model, length)
        self.initial_qp = InitialGraspQP(self.model, length, face_rows=self._face_rows)
        self._step_qp: SearchStepQP | None = None
        self._frames: list | None = None
        self._length = length
        self._min_distance = options.min_contact_distance * length
        self._infeasibility: str | None | object = _UNCHECKED
        self._setup_time = time.perf_counter() - t0

    @property
    def test(self):
        """The qualitative test: the calling thread's (:func:`~formclosure_ros.solver.closure.shared_test`),
        so that planners made in one thread may run in others."""
        return shared_test(self.options.boundary_tol)

    # -- helpers ---------------------------------------------------------------------------------
    @property
    def step_qp(self) -> SearchStepQP:
        """The step QP (eqs. 10-13), built on first use: a grasp that is form closure from eq. (14), or
        a face set the certificates refuse, never needs it."""
        if self._step_qp is None:
            self._step_qp = SearchStepQP(self.model, self._length, self.options.constraint11,
                                         face_rows=self._face_rows)
        return self._step_qp

    def snap(self, points: np.ndarray) -> np.ndarray:
        """Put each point exactly on its face's contact region."""
        return np.array([f.project(p) for f, p in zip(self.faces, points)])

    def check_initial_points(self, points) -> np.ndarray:
        """Validate user initial points (one per face, on it) and snap them."""
        try:
            pts = np.asarray(points, dtype=float)
        except (TypeError, ValueError):
            raise InvalidInputError("initial points must be numbers") from None
        n = len(self.faces)
        if pts.shape != (n, 3):
            raise InvalidInputError(f"{len(pts)} initial point(s) given for {n} faces: give one x,y,z point "
                                    "per face, in face order")
        if not np.all(np.isfinite(pts)):
            raise InvalidInputError("initial points must be finite")
        tol = 1e-4 * self._length
        for k, (face, p) in enumerate(zip(self.faces, pts)):
            d = face.distance(p)
            if d > tol:
                raise InvalidInputError(
                    f"initial point {k} ({p[0]:g}, {p[1]:g}, {p[2]:g}) is {d:.3g} off face {face.index}: "
                    "each point must lie on its face")
        return self.snap(pts)

    def _evaluate(self, points: np.ndarray) -> tuple[ClosureTest, float]:
        t0 = time.perf_counter()
        result = self.test(self.model.primitive_wrenches(points))
        return result, time.perf_counter() - t0

    def infeasibility(self) -> str | None:
        """The first failed certificate's reason, or None (computed once: it depends only on the faces)."""
        if self._infeasibility is _UNCHECKED:
            self._infeasibility = infeasibility_reason(self.model, self.test)
        return self._infeasibility

    def separated(self, points: np.ndarray) -> bool:
        """No two contacts closer than ``min_contact_distance`` (times the characteristic length)."""
        if self._min_distance <= 0.0:
            return True
        gaps = np.linalg.norm(points[:, None] - points[None], axis=2)
        return bool(gaps[np.triu_indices(len(points), 1)].min() >= self._min_distance)

    def poses(self, points: np.ndarray) -> tuple[FingertipPose, ...]:
        """The fingertip pose of each finger touching at ``points`` (``fingertip_radius`` out)."""
        radius = self.options.fingertip_radius
        if self._frames is None:  # a face's frame and quaternion do not depend on the point
            self._frames = [(frame[2], matrix_quaternion(frame.T)) for frame in self.model.frames]
        return tuple(FingertipPose(np.asarray(p, dtype=float) - radius * n_in, quat)
                     for (n_in, quat), p in zip(self._frames, points))

    def record(self, test: ClosureTest, points, *, k: int, start: int, step_size: float = 0.0,
               qp_status: str) -> IterationRecord:
        """The history record of the grasp ``points`` on this face set, tested as ``test``."""
        return IterationRecord.of_test(test, k=k, start=start, face_indices=self.face_indices,
                                       step_size=step_size, qp_status=qp_status, points=points)

    # -- the plan --------------------------------------------------------------------------------
    def plan(self, initial_points=None, callback: IterationCallback | None = None, *,
             budget: Budget | None = None, restarts: int | None = None) -> PlanResult:
        """Search for a form-closure grasp.

        Parameters
        ----------
        initial_points
            ``(n, 3)`` points, one on each face (the paper's Approach 1), or
            None for the "good" initial grasp of eq. (14) (Approach 2).
        callback
            Called with each :class:`IterationRecord` as soon as it is known.
        budget
            The :class:`~formclosure_ros.common.budget.Budget` (deadline and cancel
            flag) to stop at (default: ``max_planning_time`` from now); callers
            that share one budget pass theirs.
        restarts
            Further starts after a failed one (default: ``max_restarts``).

        Returns
        -------
        PlanResult
        """
        opts = self.options
        t_start = time.perf_counter()
        clock = {"lp": 0.0, "qp": 0.0, "initial": 0.0}
        self.initial_qp.reset()
        if self._step_qp is not None:
            self._step_qp.reset()
        user_start = None if initial_points is None else self.check_initial_points(initial_points)
        rng = np.random.default_rng(opts.seed)
        history: list[IterationRecord] = []
        budget = Budget.of(budget, opts.max_planning_time)
        best: _StartOutcome | None = None
        termination, iterations, qp_solves, starts = Termination.ITERATION_LIMIT, 0, 0, 0
        for start in range((opts.max_restarts if restarts is None else restarts) + 1):
            if budget.expired():
                termination = budget.why()
                break
            t0 = time.perf_counter()
            points, qp_status = self._start_points(start, user_start, rng)
            clock["initial"] += time.perf_counter() - t0
            starts += 1
            if points is None:
                termination = Termination.QP_INFEASIBLE
                continue
            outcome = self._search(start, points, qp_status, budget, history, callback, clock)
            termination = outcome.termination
            iterations += outcome.iterations
            qp_solves += outcome.qp_solves
            accepted = outcome.termination is Termination.FORM_CLOSURE
            if best is None or accepted or (best.termination is not Termination.FORM_CLOSURE and
                                            outcome.test.distance_difference < best.test.distance_difference):
                best = outcome
            if termination in _FINAL:
                break

        clock["search"] = time.perf_counter() - t_start - clock["initial"] - clock.get("certificates", 0.0)
        clock["setup"] = self._setup_time  # reported by the planner's first plan only
        clock["solve"] = time.perf_counter() - t_start + self._setup_time
        self._setup_time = 0.0
        common = dict(face_indices=self.face_indices, torque_scale=self.torque_scale,
                      center_of_mass=self.obj.center_of_mass,
                      center_of_mass_source=self.obj.center_of_mass_source,
                      history=history, starts_used=starts, qp_solves=qp_solves, iterations=iterations)
        if termination is Termination.INFEASIBLE:
            return PlanResult(PlanStatus.INFEASIBLE, self._infeasibility, termination,
                              distance_difference=history[-1].distance_difference, timings=clock,
                              **common)
        if best is None:
            reason = ("no initial grasp could be computed on these faces" if starts else
                      f"{termination.replace('_', ' ')} before any grasp was tested")
            return PlanResult(PlanStatus.NOT_FOUND, reason, termination, timings=clock, **common)
        test, points = best.test, best.points
        if best.termination is not Termination.FORM_CLOSURE:
            near = ""
            if test.status is ClosureStatus.NEAR_BOUNDARY:
                near = "the best grasp is on the boundary of form closure: not claimed"
            elif test.form_closure:
                near = ("the best grasp is form closure with two contacts closer than min_contact_distance "
                        f"= {self._min_distance:.4g}: not returned as one")
                termination = best.termination
            return PlanResult(PlanStatus.NOT_FOUND, near, termination, contact_points=points,
                              fingertip_poses=self.poses(points),
                              distance_difference=float(test.distance_difference), timings=clock, **common)
        t0 = time.perf_counter()
        epsilon = ferrari_canny_epsilon(self.model.primitive_wrenches(points))
        clock["quality"] = time.perf_counter() - t0
        return PlanResult(PlanStatus.FORM_CLOSURE, "", Termination.FORM_CLOSURE, contact_points=points,
                          fingertip_poses=self.poses(points),
                          distance_difference=float(test.distance_difference),
                          epsilon=epsilon, timings=clock, **common)

    def _start_points(self, start: int, user_start, rng) -> tuple[np.ndarray | None, str]:
        """Initial grasp of a start.

        Start 0 is the user's points or, without them, eq. (14) with ties broken
        toward the face centroids; after user points, start 1 is that grasp.
        Further starts alternate eq. (14) with ties broken toward random points
        (another "good" grasp) and random points, drawn from the seeded ``rng``.
        """
        k = start if user_start is None else start - 1
        if k < 0:
            return user_start, "given"
        if k == 0:
            sol = self.initial_qp.solve()
        elif k % 2 == 1:
            sol = self.initial_qp.solve(random_points_on_faces(self.faces, rng))
        else:
            return random_points_on_faces(self.faces, rng), "random"
        if not sol.ok:
            return None, sol.status
        return self.snap(sol.points), sol.status

    def _search(self, start, points, qp_status, budget: Budget, history, callback, clock) -> "_StartOutcome":
        """One local search (Sec. 3.3) from ``points``: why and where it stopped."""
        opts = self.options
        test, dt = self._evaluate(points)
        clock["lp"] += dt
        k, n_qp = 0, 0

        def stop(termination: Termination) -> _StartOutcome:
            return _StartOutcome(termination, points, test, k, n_qp)

        self._keep(self.record(test, points, k=k, start=start, qp_status=qp_status), history, callback)
        if not test.form_closure and opts.certificates:
            t0 = time.perf_counter()
            infeasible = self.infeasibility() is not None
            clock["certificates"] = clock.get("certificates", 0.0) + time.perf_counter() - t0
            if infeasible:
                return stop(Termination.INFEASIBLE)
        step = opts.step_size
        best, since_best, turns, last_delta = test.distance_difference, 0, [], 0.0
        while True:
            if test.form_closure:
                if self.separated(points):
                    return stop(Termination.FORM_CLOSURE)
                return stop(Termination.CONTACTS_TOO_CLOSE)
            if k >= opts.max_iterations:
                return stop(Termination.ITERATION_LIMIT)
            if budget.expired():
                return stop(budget.why())
            if since_best >= opts.stall_window:
                oscillating = sum(turns[-opts.stall_window:]) >= opts.stall_window // 3
                return stop(Termination.OSCILLATION if oscillating else Termination.STAGNATION)
            trial, failure, solves = self._next_step(points, test, step, budget, clock)
            n_qp += solves
            if trial is None:
                return stop(failure)
            # The paper's step is fixed; the adaptive one carries over to the next iteration.
            step = opts.step_size if opts.search_method == "paper" else trial.step
            delta = trial.test.distance_difference - test.distance_difference
            turns.append(1 if delta * last_delta < 0 else 0)
            last_delta = delta
            moved = np.abs(trial.points - points).max()
            points, test, k = trial.points, trial.test, k + 1
            self._keep(self.record(test, points, k=k, start=start, step_size=trial.step,
                                   qp_status=trial.qp_status), history, callback)
            if test.distance_difference < best - 1e-9 * max(1.0, abs(best)):
                best, since_best = test.distance_difference, 0
            else:
                since_best += 1
            if moved <= 1e-12 * self._length and not test.form_closure:
                return stop(Termination.STAGNATION)

    def _next_step(self, points, test: ClosureTest, step: float, budget: Budget, clock: dict):
        """The grasp of the next iteration: ``(trial, None, qp_solves)`` or ``(None, reason, qp_solves)``.

        The step is halved while its QP is infeasible (both methods) or, for the
        adaptive method, while it does not decrease ``|PO| - |PQ|``; the
        adaptive method then doubles an accepted step while that keeps
        improving (a line search along the QP's path).
        """
        adaptive = self.options.search_method == "adaptive"
        min_step = self.options.step_size * 1e-6
        solves = 0
        while True:
            trial = self._trial(points, test.direction, step, clock)
            solves += 1
            if trial is not None and adaptive and trial.level_with(test):
                # A plateau (the origin on a facet that small steps keep it on, as in Example 1):
                # rounding decides "better", so look further along before looking closer.
                further, more = self._beyond_plateau(points, test, step, clock)
                solves += more
                trial = further or trial
            if trial is not None and (not adaptive or trial.improves(test)):
                break
            step *= 0.5
            if step < min_step or budget.expired():
                return None, (Termination.QP_INFEASIBLE if trial is None else Termination.STAGNATION), solves
        for _ in range(4 if adaptive else 0):
            if trial.test.form_closure:
                break
            bigger = self._trial(points, test.direction, 2.0 * trial.step, clock)
            solves += 1
            if bigger is None or not bigger.improves(trial.test):
                break
            trial = bigger
        return trial, None, solves

    def _beyond_plateau(self, points, test: ClosureTest, step: float, clock: dict):
        """The first of up to 4 doublings of ``step`` that improves on ``test`` by more than rounding."""
        for k in range(1, 5):
            trial = self._trial(points, test.direction, step * 2.0 ** k, clock)
            if trial is None or not (trial.improves(test) or trial.level_with(test)):
                return None, k
            if not trial.level_with(test):
                return trial, k
        return None, 4

    def _trial(self, points, direction, step: float, clock: dict) -> "_Trial | None":
        """Solve the step QP (eqs. 10-13), put the points on their faces and test them; None if infeasible."""
        t0 = time.perf_counter()
        sol = self.step_qp.solve(points, direction, step)
        clock["qp"] += time.perf_counter() - t0
        if not sol.ok:
            return None
        new_points = self.snap(sol.points)
        new_test, dt = self._evaluate(new_points)
        clock["lp"] += dt
        return _Trial(step, sol.status, new_points, new_test)

    @staticmethod
    def _keep(record: IterationRecord, history: list, callback: IterationCallback | None) -> None:
        history.append(record)
        if callback is not None:
            callback(record)


@dataclass(frozen=True)
class _Trial:
    """A candidate next grasp: the step that gave it, OSQP's status, its points and their test."""

    step: float
    qp_status: str
    points: np.ndarray
    test: ClosureTest

    def improves(self, than: ClosureTest) -> bool:
        return self.test.form_closure or self.test.distance_difference < than.distance_difference

    def level_with(self, than: ClosureTest) -> bool:
        """Not form closure, and ``|PO| - |PQ|`` equal to ``than``'s but for rounding."""
        a, b = self.test.distance_difference, than.distance_difference
        return not self.test.form_closure and abs(a - b) <= 1e-12 * max(1.0, abs(a), abs(b))


@dataclass(frozen=True)
class _StartOutcome:
    """How one start ended: why, its last grasp and that grasp's test, steps taken and QP solves."""

    termination: Termination
    points: np.ndarray
    test: ClosureTest
    iterations: int
    qp_solves: int


_PLANNERS = threading.local()
#: Planners kept per object and thread (the most recently used).
PLANNER_CACHE_SIZE = 64


def cached_planner(obj: GraspObject, face_indices: Sequence[int], options: PlanOptions) -> GraspPlanner:
    """A :class:`GraspPlanner` for these faces and options, reused when the same thread asked for it
    before on the same object (the set-up is done once).

    A plan does not depend on the planner's earlier plans (each one resets the QP workspaces and seeds
    its own generator), so a reused planner gives the answer a new one gives.  The cache is per thread
    (a planner's workspaces are not shared between threads) and per object: it goes with the object,
    which its planners refer to weakly (use the planner while you hold the object).
    """
    options.check_wrench_count(len(face_indices))  # before hashing a huge list
    by_object = _PLANNERS.__dict__.setdefault("by_object", weakref.WeakKeyDictionary())
    planners = by_object.setdefault(obj, collections.OrderedDict())
    if not all(is_integer(i) for i in face_indices):
        return GraspPlanner(obj, face_indices, options)  # which says what is wrong
    key = (tuple(int(i) for i in face_indices), options)
    planner = planners.get(key)
    if planner is None:
        # A weak reference: a planner held by the cache must not keep its object (and mesh) alive.
        planner = planners[key] = GraspPlanner(weakref.proxy(obj), face_indices, options)
        while len(planners) > PLANNER_CACHE_SIZE:
            planners.popitem(last=False)
    else:
        planners.move_to_end(key)
    return planner


__all__ = ["GraspPlanner", "cached_planner", "IterationCallback", "check_finger_count", "fingertip_pose",
           "random_points_on_faces"]
