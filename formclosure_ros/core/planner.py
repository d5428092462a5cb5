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

import math
import time
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from formclosure_ros.core.certificates import infeasibility_reason
from formclosure_ros.core.closure import ClosureTest, QualitativeTest
from formclosure_ros.core.exceptions import InvalidInputError
from formclosure_ros.core.faces import Face
from formclosure_ros.core.mesh import GraspObject
from formclosure_ros.core.qp import InitialGraspQP, SearchStepQP
from formclosure_ros.core.quality import ferrari_canny_epsilon
from formclosure_ros.beyond.refine import raise_epsilon
from formclosure_ros.core.result import FingertipPose, IterationRecord, PlanResult, PlanStatus
from formclosure_ros.core.wrenches import ContactWrenchModel, tangent_basis

IterationCallback = Callable[[IterationRecord], None]

METHODS = ("adaptive", "paper")
_UNCHECKED = object()


@dataclass(frozen=True)
class PlanOptions:
    """Parameters of a plan.

    Attributes
    ----------
    friction_coefficient
        Coulomb friction coefficient ``mu`` (> 0).
    cone_edges
        Edges ``m`` of the linearized friction cone (>= 3).
    step_size
        Step ``alpha`` of eq. (9) (> 0); the initial step of ``"adaptive"``.
    max_iterations
        Search steps allowed per start.
    max_time
        Wall-clock seconds allowed for the whole plan (all starts).
    torque_scale
        ``lambda`` multiplying torques: a positive number (1.0 reproduces the
        paper), or ``"auto"`` for ``1 / L`` with ``L`` the object's
        characteristic length, which makes the search independent of the
        mesh's units.
    method
        ``"adaptive"`` or ``"paper"``.
    constraint11
        ``"progress"``: ``(w^{k+1} - w^k) . e >= 0``; ``"literal"``:
        ``(w^{k+1} - w^d) . e >= 0``.
    max_restarts
        Further starts after a failed one (0: the initial grasp only).
    seed
        Seed of the restarts' random initial grasps.
    stall_window
        Iterations without progress of the best distance difference after
        which a start is stopped as stagnating or oscillating.
    boundary_tol
        Relative tolerance of the closure test near the hull's boundary.
    certificates
        Run the infeasibility certificates (:mod:`formclosure_ros.core.certificates`)
        when the first initial grasp is not form closure, before searching.
    refine_evaluations
        After form closure, epsilon evaluations allowed to raise the grasp's
        Ferrari-Canny epsilon (:mod:`formclosure_ros.beyond.refine`); 0 (default)
        returns the first form-closure grasp, as the paper does.
    """

    friction_coefficient: float = 0.1
    cone_edges: int = 8
    step_size: float = 0.5
    max_iterations: int = 100
    max_time: float = 10.0
    torque_scale: float | str = 1.0
    method: str = "adaptive"
    constraint11: str = "progress"
    max_restarts: int = 0
    seed: int = 0
    stall_window: int = 12
    boundary_tol: float = 1e-6
    certificates: bool = True
    refine_evaluations: int = 0

    def validated(self) -> "PlanOptions":
        """Return self if every field is usable, else raise InvalidInputError."""
        mu = self.friction_coefficient
        if not _finite_number(mu) or mu <= 0:
            raise InvalidInputError(f"friction coefficient must be a finite number > 0, got {mu!r}")
        if not _integer(self.cone_edges) or self.cone_edges < 3:
            raise InvalidInputError(f"cone_edges must be an integer >= 3, got {self.cone_edges!r}")
        if not _finite_number(self.step_size) or self.step_size <= 0:
            raise InvalidInputError(f"step size must be a finite number > 0, got {self.step_size!r}")
        if not _integer(self.max_iterations) or self.max_iterations < 0:
            raise InvalidInputError(f"max_iterations must be an integer >= 0, got {self.max_iterations!r}")
        if not _finite_number(self.max_time) or self.max_time <= 0:
            raise InvalidInputError(f"max_time must be a finite number > 0 seconds, got {self.max_time!r}")
        ts = self.torque_scale
        if ts != "auto" and (not _finite_number(ts) or ts <= 0):
            raise InvalidInputError(f"torque scale must be 'auto' or a finite number > 0, got {ts!r}")
        if self.method not in METHODS:
            raise InvalidInputError(f"method must be one of {', '.join(METHODS)}, got {self.method!r}")
        if self.constraint11 not in SearchStepQP.READINGS:
            raise InvalidInputError(f"constraint11 must be one of {', '.join(SearchStepQP.READINGS)}, "
                                    f"got {self.constraint11!r}")
        if not _integer(self.max_restarts) or self.max_restarts < 0:
            raise InvalidInputError(f"max_restarts must be an integer >= 0, got {self.max_restarts!r}")
        if not _integer(self.seed) or self.seed < 0:
            raise InvalidInputError(f"seed must be an integer >= 0, got {self.seed!r}")
        if not _integer(self.refine_evaluations) or self.refine_evaluations < 0:
            raise InvalidInputError(f"refine_evaluations must be an integer >= 0, "
                                    f"got {self.refine_evaluations!r}")
        if not _integer(self.stall_window) or self.stall_window < 2:
            raise InvalidInputError(f"stall_window must be an integer >= 2, got {self.stall_window!r}")
        return self


def _finite_number(x) -> bool:
    numeric = isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool)
    return numeric and math.isfinite(x)


def _integer(x) -> bool:
    return isinstance(x, (int, np.integer)) and not isinstance(x, bool)


def fingertip_pose(face: Face, point: np.ndarray) -> FingertipPose:
    """The fingertip pose at a contact point (see :class:`FingertipPose`)."""
    t1, t2, n_in = tangent_basis(face)
    quat = Rotation.from_matrix(np.column_stack([t1, t2, n_in])).as_quat()  # (x, y, z, w)
    return FingertipPose(np.asarray(point, dtype=float).copy(), quat)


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
        The loaded object (:func:`formclosure_ros.core.mesh.load_object`).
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
        self.options = options.validated()
        indices = list(face_indices)
        if len(indices) < 3:
            raise InvalidInputError(
                f"{len(indices)} face(s) given: form closure is impossible with fewer than 3 hard point "
                "contacts in 3D; give at least 3 face indices")
        for i in indices:
            if not _integer(i):
                raise InvalidInputError(f"face index must be an integer, got {i!r}")
        self.obj = obj
        self.face_indices = [int(i) for i in indices]
        self.faces = [obj.face(i) for i in self.face_indices]
        length = obj.characteristic_length
        ts = options.torque_scale
        self.torque_scale = 1.0 / length if ts == "auto" else float(ts)
        self.model = ContactWrenchModel(self.faces, options.friction_coefficient, options.cone_edges,
                                        obj.center_of_mass, self.torque_scale)
        self.initial_qp = InitialGraspQP(self.model, length)
        self.step_qp = SearchStepQP(self.model, length, options.constraint11)
        self.test = QualitativeTest(boundary_tol=options.boundary_tol)
        self._length = length
        self._infeasibility: str | None | object = _UNCHECKED
        self._setup_time = time.perf_counter() - t0

    # -- helpers ---------------------------------------------------------------------------------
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

    def _certified_infeasible(self, clock: dict) -> bool:
        """Run the certificates once per planner (they depend only on the faces)."""
        if self._infeasibility is _UNCHECKED:
            t0 = time.perf_counter()
            self._infeasibility = infeasibility_reason(self.model, self.test)
            clock["certificates"] = time.perf_counter() - t0
        return self._infeasibility is not None

    # -- the plan --------------------------------------------------------------------------------
    def plan(self, initial_points=None, callback: IterationCallback | None = None) -> PlanResult:
        """Search for a form-closure grasp.

        Parameters
        ----------
        initial_points
            ``(n, 3)`` points, one on each face (the paper's Approach 1), or
            None for the "good" initial grasp of eq. (14) (Approach 2).
        callback
            Called with each :class:`IterationRecord` as soon as it is known.

        Returns
        -------
        PlanResult
        """
        opts = self.options
        t_start = time.perf_counter()
        clock = {"lp": 0.0, "qp": 0.0, "initial": 0.0}
        self.initial_qp.reset()
        self.step_qp.reset()
        user_start = None if initial_points is None else self.check_initial_points(initial_points)
        base = dict(face_indices=self.face_indices, torque_scale=self.torque_scale,
                    center_of_mass=self.obj.center_of_mass.copy(),
                    center_of_mass_source=self.obj.center_of_mass_source)

        rng = np.random.default_rng(opts.seed)
        history: list[IterationRecord] = []
        deadline = t_start + opts.max_time
        best = None  # (distance difference, points, test) of the best grasp seen
        termination, iterations, qp_solves, starts = "iteration_limit", 0, 0, 0
        for start in range(opts.max_restarts + 1):
            if time.perf_counter() >= deadline:
                termination = "time_limit"
                break
            t0 = time.perf_counter()
            points, qp_status = self._start_points(start, user_start, rng)
            clock["initial"] += time.perf_counter() - t0
            starts += 1
            if points is None:
                termination = "qp_infeasible"
                continue
            outcome = self._search(start, points, qp_status, deadline, history, callback, clock)
            termination, points, test, n_iter, n_qp = outcome
            iterations += n_iter
            qp_solves += n_qp
            if best is None or test.distance_difference < best[0] or test.form_closure:
                best = (test.distance_difference, points, test)
            if test.form_closure or termination in ("time_limit", "infeasible"):
                break

        clock["search"] = time.perf_counter() - t_start - clock["initial"] - clock.get("certificates", 0.0)
        clock["setup"] = self._setup_time
        clock["solve"] = time.perf_counter() - t_start + self._setup_time
        if termination == "infeasible":
            return PlanResult(PlanStatus.INFEASIBLE, f"infeasible: {self._infeasibility}", "infeasible",
                              history=history, distance_difference=history[-1].distance_difference,
                              starts_used=starts, timings=clock, **base)
        if best is None:
            return PlanResult(PlanStatus.NOT_FOUND, "no initial grasp could be computed on these faces",
                              termination, history=history, starts_used=starts, timings=clock, **base)
        _, points, test = best
        poses = [fingertip_pose(f, p) for f, p in zip(self.faces, points)]
        if test.form_closure:
            t0 = time.perf_counter()
            epsilon = ferrari_canny_epsilon(self.model.primitive_wrenches(points))
            clock["quality"] = time.perf_counter() - t0
            status = PlanStatus.FORM_CLOSURE
            message = (f"form closure after {iterations} iteration(s) from {starts} start(s): "
                       f"|PO| - |PQ| = {test.distance_difference:.4g}, epsilon = {epsilon:.4g}")
            if opts.refine_evaluations:
                points, test, epsilon, note = self._refine(points, epsilon, deadline, rng, history, callback,
                                                           clock)
                poses = [fingertip_pose(f, p) for f, p in zip(self.faces, points)]
                message += note
        else:
            epsilon = 0.0
            status = PlanStatus.NOT_FOUND
            near = ""
            if test.status == "near_boundary":
                near = " (the best grasp is on the boundary of form closure: not claimed)"
            message = (f"no form-closure grasp found ({termination.replace('_', ' ')}) after {iterations} "
                       f"iteration(s) from {starts} start(s); best |PO| - |PQ| = "
                       f"{test.distance_difference:.4g}{near}")
        return PlanResult(status, message, termination if not test.form_closure else "form_closure",
                          contact_points=points, fingertip_poses=poses, iterations=iterations,
                          history=history, distance_difference=float(test.distance_difference),
                          epsilon=epsilon, starts_used=starts, qp_solves=qp_solves,
                          timings=clock, **base)

    def _refine(self, points, epsilon, deadline, rng, history, callback, clock):
        """Raise epsilon after form closure; the grasp returned is tested (and recorded) again."""
        t0 = time.perf_counter()
        refined, refined_eps, used = raise_epsilon(self.model, points, self.options.refine_evaluations,
                                                   rng, deadline)
        test, _ = self._evaluate(refined)
        if not test.form_closure:  # cannot happen with epsilon > 0; never trade closure for it
            refined, refined_eps = points, epsilon
            test, _ = self._evaluate(refined)
        last = history[-1]
        self._keep(self._record(last.k + 1, last.start, test, 0.0, "epsilon refinement", refined),
                   history, callback)
        clock["refine"] = time.perf_counter() - t0
        clock["solve"] += clock["refine"]
        return refined, test, refined_eps, (f"; epsilon raised to {refined_eps:.4g} in {used} "
                                            "evaluation(s)")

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

    def _search(self, start, points, qp_status, deadline, history, callback, clock):
        """One local search (Sec. 3.3) from ``points``; returns why and where it stopped."""
        opts = self.options
        test, dt = self._evaluate(points)
        clock["lp"] += dt
        k, n_qp = 0, 0
        self._keep(self._record(k, start, test, 0.0, qp_status, points), history, callback)
        if not test.form_closure and opts.certificates and self._certified_infeasible(clock):
            return "infeasible", points, test, k, n_qp
        step = opts.step_size
        best, since_best, turns, last_delta = test.distance_difference, 0, [], 0.0
        while True:
            if test.form_closure:
                return "form_closure", points, test, k, n_qp
            if k >= opts.max_iterations:
                return "iteration_limit", points, test, k, n_qp
            if time.perf_counter() >= deadline:
                return "time_limit", points, test, k, n_qp
            if since_best >= opts.stall_window:
                oscillating = sum(turns[-opts.stall_window:]) >= opts.stall_window // 3
                return ("oscillation" if oscillating else "stagnation"), points, test, k, n_qp
            trial, failure, solves = self._next_step(points, test, step, deadline, clock)
            n_qp += solves
            if trial is None:
                return failure, points, test, k, n_qp
            # The paper's step is fixed; the adaptive one carries over to the next iteration.
            step = opts.step_size if opts.method == "paper" else trial.step
            delta = trial.test.distance_difference - test.distance_difference
            turns.append(1 if delta * last_delta < 0 else 0)
            last_delta = delta
            moved = np.abs(trial.points - points).max()
            points, test, k = trial.points, trial.test, k + 1
            self._keep(self._record(k, start, test, trial.step, trial.qp_status, points), history, callback)
            if test.distance_difference < best - 1e-9 * max(1.0, abs(best)):
                best, since_best = test.distance_difference, 0
            else:
                since_best += 1
            if moved <= 1e-12 * self._length and not test.form_closure:
                return "stagnation", points, test, k, n_qp

    def _next_step(self, points, test: ClosureTest, step: float, deadline: float, clock: dict):
        """The grasp of the next iteration: ``(trial, None, qp_solves)`` or ``(None, reason, qp_solves)``.

        The step is halved while its QP is infeasible (both methods) or, for the
        adaptive method, while it does not decrease ``|PO| - |PQ|``; the
        adaptive method then doubles an accepted step while that keeps
        improving (a line search along the QP's path).
        """
        adaptive = self.options.method == "adaptive"
        min_step = self.options.step_size * 1e-6
        solves = 0
        while True:
            trial = self._trial(points, test.direction, step, clock)
            solves += 1
            if trial is not None and (not adaptive or trial.improves(test)):
                break
            step *= 0.5
            if step < min_step or time.perf_counter() >= deadline:
                return None, ("qp_infeasible" if trial is None else "stagnation"), solves
        for _ in range(4 if adaptive else 0):
            if trial.test.form_closure:
                break
            bigger = self._trial(points, test.direction, 2.0 * trial.step, clock)
            solves += 1
            if bigger is None or not bigger.improves(trial.test):
                break
            trial = bigger
        return trial, None, solves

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

    def _record(self, k, start, test: ClosureTest, step, qp_status, points) -> IterationRecord:
        return IterationRecord(k=k, start=start, face_indices=tuple(self.face_indices),
                               distance_difference=float(test.distance_difference),
                               po=float(test.po), pq=float(test.pq), lp_value=float(test.lp_value),
                               step_size=float(step), qp_status=str(qp_status),
                               closure_status=test.status, form_closure=bool(test.form_closure),
                               points=np.array(points, dtype=float))


@dataclass(frozen=True)
class _Trial:
    """A candidate next grasp: the step that gave it, OSQP's status, its points and their test."""

    step: float
    qp_status: str
    points: np.ndarray
    test: ClosureTest

    def improves(self, than: ClosureTest) -> bool:
        return self.test.form_closure or self.test.distance_difference < than.distance_difference


def plan_grasp(obj: GraspObject, face_indices: Sequence[int], options: PlanOptions = PlanOptions(),
               initial_points=None, callback: IterationCallback | None = None) -> PlanResult:
    """Plan a form-closure grasp in one call (see :class:`GraspPlanner`)."""
    return GraspPlanner(obj, face_indices, options).plan(initial_points, callback)


__all__ = ["GraspPlanner", "PlanOptions", "PlanResult", "PlanStatus", "plan_grasp", "fingertip_pose",
           "random_points_on_faces", "METHODS"]
