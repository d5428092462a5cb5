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

from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from formclosure_ros.core.options import CONSTRAINT11_READINGS
from formclosure_ros.core.wrenches import ContactWrenchModel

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


class _FaceRows:
    """Rows of constraints (12) and (13) in the scaled variables, shared by both QPs."""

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
    """An OSQP workspace set up on first use after each :meth:`reset`."""

    def __init__(self, P, q, A, lower, upper) -> None:
        self._data = (P, q, A, lower, upper)
        self._prob: osqp.OSQP | None = None

    def reset(self) -> None:
        """Forget the warm start and OSQP's adapted rho: the next plan starts cold."""
        self._prob = None

    def get(self) -> osqp.OSQP:
        if self._prob is None:
            self._prob = osqp.OSQP(algebra="builtin")
            self._prob.setup(*self._data, **_OSQP_SETTINGS)
        return self._prob


def _solution(prob: osqp.OSQP, scaling: _Scaling) -> QPSolution:
    res = prob.solve(raise_error=False)
    status = str(res.info.status).lower()
    ok = status in ("solved", "solved inaccurate") and res.x is not None and np.all(np.isfinite(res.x))
    points = scaling.to_points(res.x) if ok else np.full((scaling.n, 3), np.nan)
    return QPSolution(points, status, ok)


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

    def __init__(self, model: ContactWrenchModel, length: float, tie_weight: float = 1e-6) -> None:
        self.scaling = _Scaling(model, length)
        self.tie_weight = float(tie_weight)
        n = model.n_fingers
        # The centroid is P = A + B r (Sec. 3.4); only its torque rows depend on the points, and with
        # u = (r - c) / L they are K u + const with K = B[3:] L.  The constant is zero here: the torque
        # about c of a contact at c vanishes, so minimizing |K u|^2 is eq. (14).
        _, B = model.centroid_map()
        K = B[3:] * length
        rows = _FaceRows(model, length)
        A = sp.csc_matrix((rows.vals, (rows.rows, rows.cols)), shape=(rows.n_rows, 3 * n))
        H = sp.csc_matrix(2.0 * (K.T @ K + self.tie_weight * np.eye(3 * n)))
        self._centroids = np.array([f.centroid for f in model.faces])
        self._workspace = _Workspace(H, self._q(self._centroids), A, rows.lower, rows.upper)

    def reset(self) -> None:
        """Start the next solve cold, so that a plan does not depend on earlier ones."""
        self._workspace.reset()

    def _q(self, targets: np.ndarray) -> np.ndarray:
        return -2.0 * self.tie_weight * self.scaling.to_u(targets)

    def solve(self, targets: np.ndarray | None = None) -> QPSolution:
        """Solve eq. (14); ties broken toward ``targets`` (default: face centroids)."""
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

    def __init__(self, model: ContactWrenchModel, length: float, reading: str = "progress") -> None:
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
        faces = _FaceRows(model, length)
        # Rows 0..N-1: constraint (11), three entries per row (the finger's variables).
        cols11 = (3 * model.finger_of[:, None] + np.arange(3)).ravel()
        rows11 = np.repeat(np.arange(N), 3)
        rows = np.concatenate([rows11, faces.rows + N])
        cols = np.concatenate([cols11, faces.cols])
        # Mark each entry with its position to learn OSQP's (CSC) order of the values.
        marks = sp.csc_matrix((np.arange(1, rows.size + 1, dtype=float), (rows, cols)),
                              shape=(N + faces.n_rows, 3 * n))
        self._order = marks.data.astype(int) - 1
        self._values = np.concatenate([np.ones(3 * N), faces.vals])
        A = sp.csc_matrix((self._values[self._order], marks.indices, marks.indptr), shape=marks.shape)
        self._lower = np.concatenate([np.zeros(N), faces.lower])
        self._upper = np.concatenate([np.full(N, np.inf), faces.upper])
        self._N = N
        # Within a plan the workspace is only updated (and warm-started) between iterations.
        self._workspace = _Workspace(sp.csc_matrix(H), np.zeros(3 * n), A, self._lower.copy(), self._upper)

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
