"""The two quadratic programs of the method, each one OSQP workspace per face set.

* :class:`InitialGraspQP` -- the "good" initial grasp (Sec. 3.4, eq. 14 with
  constraints (12)-(13)): the contact points that bring the centroid of the
  primitive wrenches closest to the origin.
* :class:`SearchStepQP` -- one step of the heuristic search (Sec. 3.3,
  eqs. 9-13): the contact points whose wrenches come closest to the wrenches
  moved by ``alpha * e``.

Both work in scaled variables ``u_j = (r_j - c) / L`` (``c`` the centre of
mass, ``L`` the object's characteristic length) so that the problems are
well conditioned whatever the mesh's units and placement.  Constraint (12)
(the point is on face ``j``'s plane) is an equality row; constraint (13) (the
point is inside the face) is one inequality row per edge of the face's convex
contact region, which is exact for a convex face.  The Hessians depend only
on the faces, so each workspace is set up once and only its vectors (and the
values of the constraint-(11) rows) are updated between iterations.
"""

from __future__ import annotations

import os
import signal
import threading
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from formclosure_ros.common.options import CONSTRAINT11_READINGS
from formclosure_ros.solver.wrenches import ContactWrenchModel

_OSQP_SETTINGS = dict(verbose=False, eps_abs=1e-9, eps_rel=1e-9, polishing=True,
                      max_iter=20000, warm_starting=True)


@dataclass(frozen=True)
class QPSolution:
    """A solved QP: scaled variables mapped back to contact points.

    Attributes
    ----------
    points
        ``(n, 3)`` contact points in the mesh frame (not yet projected onto
        their faces: the caller does that).
    status
        OSQP's status string (``"solved"``, ``"primal infeasible"``, ...).
    ok
        True when OSQP solved the problem (accurately or not).
    """

    points: np.ndarray
    status: str
    ok: bool


def _coo_csc(vals, rows, cols, shape) -> sp.csc_matrix:
    """``sp.csc_matrix((vals, (rows, cols)), shape)`` for distinct entries, without scipy's COO round trip.

    The same arrays (entries in column order, rows sorted, explicit zeros kept), built directly.
    """
    rows, cols = np.asarray(rows, dtype=np.int32), np.asarray(cols, dtype=np.int32)
    order = np.lexsort((rows, cols))
    indptr = np.zeros(shape[1] + 1, dtype=np.int32)
    np.cumsum(np.bincount(cols, minlength=shape[1]), out=indptr[1:])
    return sp.csc_matrix((np.asarray(vals, dtype=float)[order], rows[order], indptr), shape=shape)


def _dense_upper_csc(H: np.ndarray) -> sp.csc_matrix:
    """``sp.triu(sp.csc_matrix(H), format="csc")``: the nonzero upper triangle of a dense matrix."""
    upper = np.triu(H)
    cols, rows = np.nonzero(upper.T)  # column-major: CSC order, rows ascending
    indptr = np.zeros(H.shape[1] + 1, dtype=np.int32)
    np.cumsum(np.bincount(cols, minlength=H.shape[1]), out=indptr[1:])
    return sp.csc_matrix((upper[rows, cols], rows.astype(np.int32), indptr), shape=H.shape)


class FaceRows:
    """Rows of constraints (12) and (13) in the scaled variables, shared by both QPs (built once)."""

    def __init__(self, model: ContactWrenchModel, length: float) -> None:
        rows, cols, vals, lower, upper = [], [], [], [], []
        r = 0
        c = model.center
        for j, face in enumerate(model.faces):
            # (12): n . r = offset  ->  n . u = (offset - n . c) / L
            rows += [r] * 3
            cols += list(range(3 * j, 3 * j + 3))
            vals += list(face.normal)
            b = (face.offset - face.normal @ c) / length
            lower.append(b)
            upper.append(b)
            r += 1
            # (13): G r <= h  ->  G u <= (h - G c) / L, rows normalized
            G = np.asarray(face.inequality_matrix, dtype=float)
            h = np.asarray(face.inequality_offsets, dtype=float)
            norms = np.linalg.norm(G, axis=1)
            G = G / norms[:, None]
            h = h / norms
            for g, hk in zip(G, h):
                rows += [r] * 3
                cols += list(range(3 * j, 3 * j + 3))
                vals += list(g)
                lower.append(-np.inf)
                upper.append((hk - g @ c) / length)
                r += 1
        self.n_rows = r
        self.rows = np.array(rows)
        self.cols = np.array(cols)
        self.vals = np.array(vals, dtype=float)
        self.lower = np.array(lower)
        self.upper = np.array(upper)


class _Scaling:
    """The map between contact points and the scaled QP variables."""

    def __init__(self, model: ContactWrenchModel, length: float) -> None:
        self.center = model.center
        self.length = float(length)
        self.n = model.n_fingers

    def to_u(self, points: np.ndarray) -> np.ndarray:
        return ((np.asarray(points, dtype=float) - self.center) / self.length).ravel()

    def to_points(self, u: np.ndarray) -> np.ndarray:
        return np.asarray(u).reshape(self.n, 3) * self.length + self.center


class _Workspace:
    """An OSQP workspace set up on first use after each :meth:`reset`.

    ``OSQP.setup`` spends most of its time checking and converting the matrices in Python.  They are
    converted once here, as ``setup`` converts them (upper triangle of P, CSC, bounds clipped to
    OSQP's infinity), and each set-up makes the solver from them with the settings ``setup`` would
    make: the same solver, so the same iterates (a test compares them bit for bit).  ``FAST_SETUP =
    False``, or an osqp without these internals, uses ``setup`` itself.
    """

    FAST_SETUP = True

    def __init__(self, P, q, A, lower, upper) -> None:
        self._data = (P, q, A, lower, upper)
        self._prob: osqp.OSQP | None = None
        self._converted = None

    def reset(self) -> None:
        """Forget the warm start and OSQP's adapted rho: the next plan starts cold."""
        self._prob = None

    @property
    def cold(self) -> bool:
        """True when the next :meth:`get` sets OSQP up afresh."""
        return self._prob is None

    def get(self) -> osqp.OSQP:
        if self._prob is None:
            prob = osqp.OSQP(algebra="builtin")
            if not (self.FAST_SETUP and self._fast_setup(prob)):
                prob = osqp.OSQP(algebra="builtin")
                prob.setup(*self._data, **_OSQP_SETTINGS)
            self._prob = prob
        return self._prob

    def _fast_setup(self, prob: osqp.OSQP) -> bool:
        """What ``prob.setup(*self._data, **_OSQP_SETTINGS)`` does, with the matrices converted once."""
        try:
            ext = prob.ext
            if self._converted is None:
                P, q, A, lower, upper = self._data
                infinity = prob.constant("OSQP_INFTY")
                entry_cols = np.repeat(np.arange(P.shape[1]), np.diff(P.indptr))
                if (P.indices > entry_cols).any():  # the QPs pass the upper triangle already
                    P = sp.triu(P, format="csc")
                P, A = P.astype(np.float64), A.astype(np.float64)
                q = np.asarray(q, dtype=np.float64)
                lower = np.maximum(lower, -infinity).astype(np.float64)
                upper = np.minimum(upper, infinity).astype(np.float64)
                self._converted = (P, q, A, lower, upper, ext.CSC(P), ext.CSC(A))
            P, q, A, lower, upper, P_ext, A_ext = self._converted
            prob.settings = ext.OSQPSettings()
            ext.osqp_set_default_settings(prob.settings)
            prob.update_settings(**_OSQP_SETTINGS)
            prob.m, prob.n = A.shape[0], P.shape[0]
            # update() keeps the data it is given here (for derivatives): a copy of A, whose values change
            prob._derivative_cache.update({"P": P, "q": q, "A": A.copy(), "l": lower, "u": upper})
            prob._solver = prob.raises_error(ext.OSQPSolver, P_ext, q, A_ext, lower, upper, prob.m, prob.n,
                                             prob.settings)
        except AttributeError:
            return False
        return True


#: One OSQP solve at a time in the process.  OSQP saves the process's SIGINT handler, installs its own
#: and restores the saved one around every solve; two solves overlapping in two threads (OSQP releases
#: the GIL) restore in the wrong order and leave OSQP's handler installed for good, after which SIGINT
#: never reaches Python.  Serialised, the saves and restores nest.
SOLVE_LOCK = threading.Lock()


def _solution(prob: osqp.OSQP, scaling: _Scaling) -> QPSolution:
    with SOLVE_LOCK:
        res = prob.solve(raise_error=False)
    if res.info.status_val == osqp.SolverStatus.OSQP_SIGINT:
        # OSQP catches SIGINT while it solves and keeps it: give it back to the process, whose handler
        # (the node's shutdown, Python's KeyboardInterrupt) would otherwise never see it.
        os.kill(os.getpid(), signal.SIGINT)
    status = str(res.info.status).lower()
    ok = status in ("solved", "solved inaccurate") and res.x is not None and np.all(np.isfinite(res.x))
    points = scaling.to_points(res.x) if ok else np.full((scaling.n, 3), np.nan)
    return QPSolution(points, status, ok)


def _copy(solution: QPSolution) -> QPSolution:
    return QPSolution(solution.points.copy(), solution.status, solution.ok)


class InitialGraspQP:
    """The "good" initial grasp, eq. (14) with (12)-(13).

    Minimizes ``|A + B r|^2``, the squared distance of the wrench centroid
    from the origin, plus ``tie_weight * sum_j |r_j - target_j|^2 / L^2``.  The
    first term alone has many minimizers (on a cube every grasp with zero net
    centroid torque is optimal); the small second term picks the one nearest
    the targets, by default the face centroids, which keeps fingertips away
    from edges.

    Parameters
    ----------
    model
        The wrench model of the face set.
    length
        Characteristic length ``L`` of the object.
    tie_weight
        Weight of the tie-breaking term, relative to the centroid distance.
    """

    def __init__(self, model: ContactWrenchModel, length: float, tie_weight: float = 1e-6,
                 face_rows: "FaceRows | None" = None) -> None:
        self.scaling = _Scaling(model, length)
        self.tie_weight = float(tie_weight)
        n = model.n_fingers
        # The centroid is P = A + B r (Sec. 3.4); only its torque rows depend on the points, and with
        # u = (r - c) / L they are K u + const with K = B[3:] L.  The constant is zero here: the torque
        # about c of a contact at c vanishes, so minimizing |K u|^2 is eq. (14).
        _, B = model.centroid_map()
        K = B[3:] * length
        rows = face_rows or FaceRows(model, length)
        A = _coo_csc(rows.vals, rows.rows, rows.cols, (rows.n_rows, 3 * n))
        H = _dense_upper_csc(2.0 * (K.T @ K + self.tie_weight * np.eye(3 * n)))
        self._centroids = np.array([f.centroid for f in model.faces])
        self._workspace = _Workspace(H, self._q(self._centroids), A, rows.lower, rows.upper)
        # The cold solve toward the centroids (every plan's first) is deterministic: it is kept, and
        # replayed only when a later solve of the same plan must start from the state it leaves.
        self._cold_solution: QPSolution | None = None
        self._replay = False

    def reset(self) -> None:
        """Start the next solve cold, so that a plan does not depend on earlier ones."""
        self._workspace.reset()
        self._replay = False

    def _q(self, targets: np.ndarray) -> np.ndarray:
        return -2.0 * self.tie_weight * self.scaling.to_u(targets)

    def solve(self, targets: np.ndarray | None = None) -> QPSolution:
        """Solve eq. (14); ties broken toward ``targets`` (default: face centroids)."""
        cold = self._workspace.cold
        if targets is None and cold and self._cold_solution is not None:
            self._replay = True
            return _copy(self._cold_solution)
        if self._replay:
            self._replay = False
            self._solve(None)  # the warm start and rho that solve left, as if it had just run
        solution = self._solve(targets)
        if targets is None and cold and solution.ok:  # a failed or interrupted solve is not kept
            self._cold_solution = _copy(solution)
        return solution

    def _solve(self, targets: np.ndarray | None) -> QPSolution:
        prob = self._workspace.get()
        prob.update(q=self._q(self._centroids if targets is None else targets))
        return _solution(prob, self.scaling)


class SearchStepQP:
    """One step of the heuristic search, eqs. (10)-(13).

    Given the current points (wrenches ``w_i^k``), the unit direction ``e`` and
    the step ``alpha``, the desired wrenches are ``w_i^d = w_i^k + alpha e``
    (eq. 9) and the QP finds the points minimizing ``sum |w_i(r) - w_i^d|^2``
    (eq. 10) on the faces ((12), (13)) subject to constraint (11):

    * ``reading="progress"`` (default, as the text explains (11)): each wrench
      moves at less than 90 degrees to ``e``: ``(w_i^{k+1} - w_i^k) . e >= 0``;
    * ``reading="literal"``: ``(w_i^{k+1} - w_i^d) . e >= 0`` as printed,
      which is often infeasible since force parts cannot move.

    The force parts of the wrenches are constant, so only torques enter the
    objective and (11); the Hessian is fixed and the workspace is updated, not
    rebuilt, from one iteration to the next.
    """

    READINGS = CONSTRAINT11_READINGS

    def __init__(self, model: ContactWrenchModel, length: float, reading: str = "progress",
                 face_rows: "FaceRows | None" = None) -> None:
        if reading not in self.READINGS:
            raise ValueError(f"constraint (11) reading must be one of {self.READINGS}, not {reading!r}")
        self.reading = reading
        self.model = model
        self.scaling = _Scaling(model, length)
        n, N = model.n_fingers, model.n_wrenches
        self._M = model.torque_maps * length  # (N, 3, 3): torque of wrench i = M_i u_j
        H = np.zeros((3 * n, 3 * n))
        for j in range(n):
            Mj = self._M[model.finger_of == j]
            H[3 * j:3 * j + 3, 3 * j:3 * j + 3] = 2.0 * np.einsum("iab,iac->bc", Mj, Mj)
        faces = face_rows or FaceRows(model, length)
        # Rows 0..N-1: constraint (11), three entries per row (the finger's variables).
        cols11 = (3 * model.finger_of[:, None] + np.arange(3)).ravel()
        rows11 = np.repeat(np.arange(N), 3)
        rows = np.concatenate([rows11, faces.rows + N])
        cols = np.concatenate([cols11, faces.cols])
        self._order = np.lexsort((rows, cols))  # OSQP's (CSC) order of the values
        self._values = np.concatenate([np.ones(3 * N), faces.vals])
        A = _coo_csc(self._values, rows, cols, (N + faces.n_rows, 3 * n))
        self._lower = np.concatenate([np.zeros(N), faces.lower])
        self._upper = np.concatenate([np.full(N, np.inf), faces.upper])
        self._N = N
        # Within a plan the workspace is only updated (and warm-started) between iterations.
        self._workspace = _Workspace(_dense_upper_csc(H), np.zeros(3 * n), A, self._lower.copy(), self._upper)

    def reset(self) -> None:
        """Start the next solve cold, so that a plan does not depend on earlier ones."""
        self._workspace.reset()

    def solve(self, points: np.ndarray, direction: np.ndarray, step: float) -> QPSolution:
        """The points of iteration ``k + 1`` from those of iteration ``k``.

        Parameters
        ----------
        points
            ``(n, 3)`` current contact points (on their faces).
        direction
            Unit search direction ``e`` in the wrench space (6,).
        step
            Step size ``alpha`` of eq. (9).
        """
        model = self.model
        u = self.scaling.to_u(points)
        u_f = u.reshape(-1, 3)[model.finger_of]  # (N, 3): each wrench's finger variables
        e_force, e_torque = direction[:3], direction[3:]
        torque_now = np.einsum("iab,ib->ia", self._M, u_f)
        torque_desired = torque_now + step * e_torque  # eq. (9), torque part
        q = np.zeros_like(u)
        np.add.at(q.reshape(-1, 3), model.finger_of,
                  -2.0 * np.einsum("iab,ia->ib", self._M, torque_desired))
        g = np.einsum("a,iab->ib", e_torque, self._M)  # (N, 3): rows of (11)
        if self.reading == "progress":
            bound = np.einsum("ib,ib->i", g, u_f)
        else:
            bound = step * (e_force @ e_force) + torque_desired @ e_torque
        self._values[:3 * self._N] = g.ravel()
        self._lower[:self._N] = bound
        prob = self._workspace.get()
        prob.update(q=q, Ax=self._values[self._order], l=self._lower, u=self._upper)
        return _solution(prob, self.scaling)
