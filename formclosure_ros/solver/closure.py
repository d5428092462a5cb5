"""Qualitative test of form closure: Liu's ray-shooting LP (Sec. 3.2, eqs. 5-8).

The grasp is form closure when the origin ``O`` of the wrench space lies
strictly inside the convex hull ``H(W)`` of the primitive wrenches.  With ``P``
the centroid of the wrenches (eq. 5) and ``t = (O - P) / |PO|`` the ray from
``P`` to ``O``, the LP (eqs. 6-7)::

    max  t' x   s.t.  (w_i - P)' x <= 1,  i = 1..N

has as solution ``e``, the facet ``e' (y - P) = 1`` of ``H(W)`` that the ray
crosses (eq. 8), at ``Q = P + t / (t' e)``.  So ``|PQ| = 1 / (t' e)`` and the
grasp is form closure iff ``|PO| < |PQ|``.

The theorem assumes ``P`` is an interior point, i.e. that the hull is
six-dimensional.  :class:`QualitativeTest` checks ``rank(W - P) = 6`` first
(a lower-dimensional hull never holds the origin strictly inside), handles
``P`` at the origin and an LP that HiGHS reports unbounded, and refuses to
call form closure a grasp whose ``|PO| / |PQ|`` is within ``boundary_tol``
of 1.

The LP is solved by a small active-set solver in C (``_ray_lp.c``, built with the package; it spares
HiGHS's per-call overhead on these small dense LPs).  Its answer is used only when the optimal vertex is
unique (every multiplier clearly positive) and feasible on re-check; then it is HiGHS's vertex too (to
rounding).  Ties between optimal vertices, unbounded or numerically hard LPs, and a missing build go to
HiGHS, so the search direction of a tie is the one HiGHS picks, as before.
"""

from __future__ import annotations

import ctypes
import os
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import highspy
import numpy as np

from formclosure_ros.common.outcomes import ClosureStatus

_BANNER_LOCK = threading.Lock()
_banner_done = False


def quiet_highs() -> highspy.Highs:
    """A silent HiGHS instance (highspy prints a banner on stdout once per process)."""
    global _banner_done
    with _BANNER_LOCK:
        if _banner_done:
            h = highspy.Highs()
        else:
            saved = os.dup(1)
            try:
                with open(os.devnull, "w") as devnull:
                    os.dup2(devnull.fileno(), 1)
                    h = highspy.Highs()
            finally:
                os.dup2(saved, 1)
                os.close(saved)
            _banner_done = True
    h.setOptionValue("output_flag", False)
    return h


def _load_compiled_lp():
    """The C solver's ``ray_lp`` function, or None when the package was installed without it."""
    for path in sorted(Path(__file__).parent.glob("_ray_lp*.so")):
        try:
            function = ctypes.CDLL(str(path)).ray_lp
        except (OSError, AttributeError):
            continue
        function.restype = ctypes.c_int
        function.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_double,
                             ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
        return function
    return None


_COMPILED_RAY_LP = _load_compiled_lp()
#: True when the compiled ray-shooting LP is in use (HiGHS then solves only what it hands back).
COMPILED_LP = _COMPILED_RAY_LP is not None
#: Largest dimension the compiled solver takes (``RAY_LP_MAX_DIM`` in ``_ray_lp.c``).
_COMPILED_MAX_DIM = 8
#: A multiplier below this fraction of the largest means optimal vertices may tie: HiGHS decides.
_TIE_TOLERANCE = 1e-9


class _CompiledRayLP:
    """Work arrays of one caller of the C solver (a :class:`QualitativeTest` is used by one thread)."""

    def __init__(self) -> None:
        self.x = np.zeros(_COMPILED_MAX_DIM)
        self.multipliers = np.zeros(_COMPILED_MAX_DIM)
        self.active = np.zeros(_COMPILED_MAX_DIM, dtype=np.int32)
        self.pivots = np.zeros(1, dtype=np.int32)
        self._addresses = (self.x.ctypes.data, self.multipliers.ctypes.data, self.active.ctypes.data,
                           self.pivots.ctypes.data)

    def __call__(self, D: np.ndarray, t: np.ndarray) -> tuple[np.ndarray | None, bool]:
        """``(x, tie)``: an optimal ``x``, checked feasible, and whether other optimal points may tie;
        ``(None, False)`` when HiGHS must solve the LP."""
        n_rows, n_cols = D.shape
        if n_cols > _COMPILED_MAX_DIM:
            return None, False
        D = np.ascontiguousarray(D, dtype=float)
        t = np.ascontiguousarray(t, dtype=float)
        status = _COMPILED_RAY_LP(n_rows, n_cols, D.ctypes.data, t.ctypes.data, _TIE_TOLERANCE,
                                  50 + 10 * n_rows, *self._addresses)
        if status not in (0, 1):
            return None, False
        x = self.x[:n_cols].copy()
        if (D @ x).max() > 1.0 + 1e-9:
            return None, False
        return x, status == 1


@dataclass(frozen=True)
class ClosureTest:
    """Outcome of the qualitative test of one wrench set.

    Attributes
    ----------
    form_closure
        True only when the hull is 6-dimensional and ``|PO| < |PQ|`` by more
        than the boundary tolerance.
    status
        The verdict (:class:`~formclosure_ros.common.outcomes.ClosureStatus`):
        form closure; outside (the origin is outside the hull); near the
        boundary (``|PO|/|PQ|`` within the tolerance of 1: not claimed);
        degenerate (rank of ``W - P`` below 6).
    distance_difference
        ``|PO| - |PQ|``; negative means form closure.
    po, pq
        ``|PO|`` and ``|PQ|``.
    lp_value
        Optimal value ``t' e`` of the LP (``nan`` when no LP was solved).
    direction
        Unit search direction: the normalized facet normal ``e`` (for a
        degenerate hull, the part of ``t`` normal to the hull's affine span,
        or ``e`` of the LP restricted to that span).
    rank
        ``rank(W - P)``.
    """

    form_closure: bool
    status: ClosureStatus
    distance_difference: float
    po: float
    pq: float
    lp_value: float
    _direction: np.ndarray | None
    rank: int
    _tie: Callable[[], np.ndarray] | None = field(default=None, repr=False, compare=False)

    @property
    def direction(self) -> np.ndarray:
        """The unit search direction (see the class docstring)."""
        if self._tie is not None:  # optimal facets tie: HiGHS picks, when (and only if) it is asked for
            object.__setattr__(self, "_direction", self._tie())
            object.__setattr__(self, "_tie", None)
        return self._direction


class QualitativeTest:
    """Liu's ray-shooting test, with one HiGHS instance reused across calls.

    Parameters
    ----------
    boundary_tol
        Relative tolerance on ``|PO| / |PQ| - 1`` inside which the answer is
        ``near_boundary`` rather than form closure.
    rank_tol
        Singular values of ``W - P`` below ``rank_tol`` times the largest one
        count as zero.

    Notes
    -----
    An instance is not thread-safe; use one per thread.
    """

    def __init__(self, boundary_tol: float = 1e-6, rank_tol: float = 1e-9) -> None:
        self.boundary_tol = float(boundary_tol)
        self.rank_tol = float(rank_tol)
        self._highs = quiet_highs()
        self._highs.setOptionValue("presolve", "off")
        self._lps: dict[tuple[int, int], highspy.HighsLp] = {}
        self._compiled = _CompiledRayLP() if COMPILED_LP else None

    def __call__(self, W: np.ndarray) -> ClosureTest:
        """Test the wrench set ``W`` (shape ``(N, d)``, one row per wrench; d = 6 for wrenches)."""
        W = np.asarray(W, dtype=float)
        d = W.shape[1]
        P = W.mean(axis=0)
        D = W - P
        _, sv, vt = np.linalg.svd(D, full_matrices=False)
        scale = max(sv[0] if sv.size else 0.0, np.abs(W).max(initial=0.0))
        if scale == 0.0:
            return ClosureTest(False, ClosureStatus.DEGENERATE, 0.0, 0.0, 0.0, float("nan"), np.zeros(d), 0)
        rank = int(np.sum(sv > self.rank_tol * sv[0])) if sv[0] > 0 else 0
        po = float(np.linalg.norm(P))
        at_origin = po <= 1e-12 * scale
        # Direction of the ray P -> O; at P = O any direction will do: take the first axis.
        t = np.eye(d)[0] if at_origin else -P / po
        if rank < d:
            return self._degenerate(D, t, po, vt[:rank], rank)
        status, x, z, tie = self._ray_lp(D, t)
        if status != "optimal" or z <= 0.0:
            # Numerically on the edge of degeneracy: the centroid is not safely interior.
            return ClosureTest(False, ClosureStatus.DEGENERATE, po, po, 0.0, float("nan"), t.copy(), rank)
        pq = 1.0 / z
        e = None if tie is not None else x / np.linalg.norm(x)
        ratio = po * z  # |PO| / |PQ|
        if ratio < 1.0 - self.boundary_tol:
            verdict = ClosureStatus.FORM_CLOSURE
        elif ratio <= 1.0 + self.boundary_tol:
            verdict = ClosureStatus.NEAR_BOUNDARY
        else:
            verdict = ClosureStatus.OUTSIDE
        return ClosureTest(verdict is ClosureStatus.FORM_CLOSURE, verdict, po - pq, po, pq, z, e, rank, tie)

    def _degenerate(self, D: np.ndarray, t: np.ndarray, po: float, span: np.ndarray,
                    rank: int) -> ClosureTest:
        """Hull of dimension below 6: never form closure; find a direction anyway."""
        t_normal = t - span.T @ (span @ t)
        if np.linalg.norm(t_normal) > 1e-9 or rank == 0:
            # The ray leaves the hull's affine span at once: Q = P.
            e = t_normal / np.linalg.norm(t_normal) if np.linalg.norm(t_normal) > 0 else t
            return ClosureTest(False, ClosureStatus.DEGENERATE, po, po, 0.0, float("nan"), e, rank)
        status, y, z, tie = self._ray_lp(D @ span.T, span @ t)
        if status != "optimal" or z <= 0.0:
            return ClosureTest(False, ClosureStatus.DEGENERATE, po, po, 0.0, float("nan"), t.copy(), rank)
        e = span.T @ (y if tie is None else tie.point())
        return ClosureTest(False, ClosureStatus.DEGENERATE, po - 1.0 / z, po, 1.0 / z, z,
                           e / np.linalg.norm(e), rank)

    def _ray_lp(self, D: np.ndarray,
                t: np.ndarray) -> tuple[str, np.ndarray, float, "_HighsDirection | None"]:
        """Solve ``max t'x s.t. D x <= 1`` (eqs. 6-7); return status, an optimal x, t'x and, when
        optimal points tie, what gives HiGHS's choice among them on demand.

        The compiled solver first (see the module docstring); otherwise HiGHS's simplex without
        presolve (nothing to remove in a dense LP of 6 columns, so presolve is pure overhead), on a model
        whose structure is kept per shape: only the costs and the matrix change.
        """
        if self._compiled is not None:
            x, tied = self._compiled(D, t)
            if x is not None:
                return "optimal", x, float(t @ x), (_HighsDirection(self, D, t, x) if tied else None)
        return (*self._highs_ray_lp(D, t), None)

    def _highs_ray_lp(self, D: np.ndarray, t: np.ndarray) -> tuple[str, np.ndarray, float]:
        """:meth:`_ray_lp` by HiGHS."""
        n_rows, n_cols = D.shape
        lp = self._lp(n_rows, n_cols)
        lp.col_cost_ = np.ascontiguousarray(t, dtype=float)
        lp.a_matrix_.value_ = np.ascontiguousarray(D.T).ravel()
        h = self._highs
        h.passModel(lp)
        h.run()
        model_status = h.getModelStatus()
        if model_status == highspy.HighsModelStatus.kOptimal:
            x = np.array(h.getSolution().col_value)
            return "optimal", x, float(t @ x)
        if model_status in (highspy.HighsModelStatus.kUnbounded,
                            highspy.HighsModelStatus.kUnboundedOrInfeasible):
            return "unbounded", np.zeros(n_cols), float("inf")
        return h.modelStatusToString(model_status), np.zeros(n_cols), float("nan")

    def _lp(self, n_rows: int, n_cols: int) -> highspy.HighsLp:
        """The LP's structure for ``n_rows`` wrenches in ``n_cols`` dimensions."""
        key = (n_rows, n_cols)
        if key not in self._lps:
            inf = highspy.kHighsInf
            lp = highspy.HighsLp()
            lp.num_col_, lp.num_row_ = n_cols, n_rows
            lp.sense_ = highspy.ObjSense.kMaximize
            lp.col_lower_ = np.full(n_cols, -inf)
            lp.col_upper_ = np.full(n_cols, inf)
            lp.row_lower_ = np.full(n_rows, -inf)
            lp.row_upper_ = np.ones(n_rows)
            lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
            lp.a_matrix_.start_ = np.arange(0, n_rows * n_cols + 1, n_rows, dtype=np.int32)
            lp.a_matrix_.index_ = np.tile(np.arange(n_rows, dtype=np.int32), n_cols)
            self._lps[key] = lp
        return self._lps[key]


class _HighsDirection:
    """The search direction of a tied LP, as HiGHS breaks the tie (the thread's HiGHS instance)."""

    def __init__(self, test: "QualitativeTest", D: np.ndarray, t: np.ndarray, x: np.ndarray) -> None:
        self.boundary_tol, self.D, self.t, self.x = test.boundary_tol, D, t, x

    def point(self) -> np.ndarray:
        """The optimal point HiGHS picks."""
        status, x, _ = shared_test(self.boundary_tol)._highs_ray_lp(self.D, self.t)
        return x if status == "optimal" else self.x  # HiGHS confirmed none: the compiled solver's

    def __call__(self) -> np.ndarray:
        x = self.point()
        return x / np.linalg.norm(x)


_PER_THREAD = threading.local()


def shared_test(boundary_tol: float = 1e-6) -> QualitativeTest:
    """This thread's :class:`QualitativeTest` of ``boundary_tol``: one HiGHS instance and one LP model
    per shape reused by every planner of the thread (so a planner does not build its own)."""
    tests = _PER_THREAD.__dict__.setdefault("tests", {})
    key = float(boundary_tol)
    if key not in tests:
        tests[key] = QualitativeTest(boundary_tol=key)
    return tests[key]


def positive_combination_margin(W: np.ndarray) -> float:
    """An independent closure criterion: ``max s`` over ``alpha`` with
    ``W' alpha = 0``, ``sum(alpha) = 1``, ``alpha_i >= s``.

    The origin is strictly inside the hull of the rows of ``W`` (shape
    ``(N, d)``) iff ``rank(W - mean) = d`` and the returned margin is
    positive; equivalently, the rows positively span ``R^d``.  Solved with
    SciPy's ``linprog`` (a separate code path from :class:`QualitativeTest`).
    Returns ``-inf`` when no convex combination reaches the origin.
    """
    from scipy.optimize import linprog

    W = np.asarray(W, dtype=float)
    N, d = W.shape
    # variables: alpha (N), s
    c = np.zeros(N + 1)
    c[-1] = -1.0
    A_eq = np.zeros((d + 1, N + 1))
    A_eq[:d, :N] = W.T
    A_eq[d, :N] = 1.0
    b_eq = np.zeros(d + 1)
    b_eq[d] = 1.0
    A_ub = np.hstack([-np.eye(N), np.ones((N, 1))])  # s - alpha_i <= 0
    res = linprog(c, A_ub=A_ub, b_ub=np.zeros(N), A_eq=A_eq, b_eq=b_eq,
                  bounds=[(None, None)] * N + [(None, 1.0)], method="highs")
    return float(res.x[-1]) if res.status == 0 else float("-inf")


def positively_spans(X: np.ndarray, test: QualitativeTest | None = None) -> bool:
    """True when the rows of ``X`` (shape ``(k, d)``) positively span ``R^d``.

    That is the origin strictly inside their convex hull: the same test as
    form closure, in ``d`` dimensions.  A near-boundary answer counts as
    False (not proved to span).
    """
    return (test or QualitativeTest())(X).form_closure
