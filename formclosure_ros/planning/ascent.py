"""An anytime ascent of the Ferrari-Canny epsilon over the whole surface (beyond the paper).

The paper's step (eqs. 9-13) moves each contact within one planar face; on a curved mesh of small
triangles that confines a finger to one triangle.  Here the contacts move over the surface:

* **a step in the tangent planes, projected back onto the surface.**  Each contact moves in its face's
  tangent plane and is then put on the nearest point of the contact regions (any face's), where its wrenches
  take that face's normal.  On a face the projection is the face itself, so a contact stays on its planar
  face unless the step leaves it.
* **the direction from the hull's nearest facets.**  Epsilon is the smallest offset of the facets of the
  wrenches' hull (:func:`~formclosure_ros.solver.quality.nearest_facets`).  The offset of a facet moves, to
  first order, by ``sum_j lambda_j u . dw_j`` (``u`` its normal, ``lambda`` the barycentric coordinates of
  the origin's projection on it); a wrench moves with its contact's torque arm and, where the surface
  curves, with its normal, whose rate of turn is fitted per face to its neighbours' normals.  The step
  maximizes the smallest linearized offset of the facets within ``WINDOW`` of epsilon over a box of
  half-width ``t`` in each contact's tangent coordinates: a small LP (HiGHS).  ``t`` is a trust region:
  it grows when a step gains what it predicted and shrinks when it gains less or nothing.  A step is
  kept only when the exact epsilon of the moved grasp rises.
* **contacts robust to the normal.**  A contact within ``edge_margin`` of an edge between triangles of
  other normals is held to the cone of every normal it may meet there
  (:mod:`formclosure_ros.planning.robust`): the ascent maximizes the epsilon of these cones, so a
  contact stays off an edge unless the edge is worth its narrower cone, and never sits on
  an edge sharper than its friction cone.
* **multi-start, anytime.**  Ascents start from the grasps the search found, then from the best of
  fresh random form-closure draws over the surface, until the budget is spent or ``ascent_patience``
  ascents in a row end without a better grasp.  The answer at any moment is the best grasp so far; the
  local optima are the ranked grasps.
"""

from __future__ import annotations

import dataclasses
import threading
import weakref
from dataclasses import dataclass
from typing import Callable

import highspy
import numpy as np
import trimesh
from scipy.spatial import cKDTree

from formclosure_ros.common.budget import Budget
from formclosure_ros.common.options import PlanOptions
from formclosure_ros.common.result import PlanResult
from formclosure_ros.geometry.mesh import GraspObject
from formclosure_ros.planning.ranked import distinct, same_grasp_distance
from formclosure_ros.planning.robust import robust_mu
from formclosure_ros.planning.sampling import SurfaceSampler, surface_geometry
from formclosure_ros.solver.closure import quiet_highs, shared_test
from formclosure_ros.solver.planner import GraspPlanner, IterationCallback, cached_planner
from formclosure_ros.solver.quality import NearestFacets, ferrari_canny_epsilon, nearest_facets
from formclosure_ros.solver.wrenches import edge_wrenches, narrowed_cones

#: Facets within this factor of epsilon enter the step's LP, the nearest ``FACETS`` at most.
WINDOW, FACETS = 1.5, 40
#: The first trust region, relative to the characteristic length, and the smallest before an ascent ends.
FIRST_STEP, LAST_STEP = 0.02, 1e-5
#: Steps one ascent may take at most.
MAX_STEPS = 200
#: An ascent is given up when after ``k`` steps its epsilon is below ``share`` of the best: ``(k, share)``.
BEHIND = ((4, 0.5), (12, 0.8))
#: An ascent ends when its last ``STALL_STEPS`` steps raised epsilon by less than ``STALL_GAIN`` (relative).
STALL_STEPS, STALL_GAIN = 6, 2e-3
#: Screens in a row that bring no face set not yet ascended end the ascents.
EMPTY_SCREENS = 3
#: Screened face sets kept at most.
POOL_SIZE = 5000
#: Random grasps screened before each fresh start (the qualitative test only: about 9000 a second).
SCREEN_DRAWS = 400
#: A better grasp is one whose epsilon exceeds the best by this factor.
BETTER = 1.0 + 1e-3
#: Faces whose normals differ from a face's by more than this (degrees) are not its smooth neighbours.
SMOOTH_NEIGHBOUR = 30.0
#: Local optima made results per ranked grasp asked (the best first).
CONVERTED_PER_GRASP = 2
#: Triangles of the contact regions a moved point is projected onto (the nearest by their centroid).
PROJECTION_CANDIDATES = 16


@dataclass(frozen=True)
class Optimum:
    """A grasp where an ascent ended: faces (one per finger, in finger order), points and epsilons.

    ``epsilon`` is that of the faces' own normals (what a plan reports); ``robust_epsilon`` that of the
    contacts' robust cones (never larger; positive: form closure whichever normal a fingertip meets).
    """

    face_indices: tuple[int, ...]
    contact_points: np.ndarray
    epsilon: float
    robust_epsilon: float
    steps: int


class _Surface:
    """What the ascent needs of an object whatever the options: the contact regions' triangles, a tree of
    their centroids, and each face's normal, tangent frame and rate of turn of the normal."""

    def __init__(self, obj: GraspObject) -> None:
        geometry = surface_geometry(obj)
        self.triangles, self.triangle_face, self.frames = geometry.triangles, geometry.face, geometry.frames
        self.tree = cKDTree(self.triangles.mean(axis=1))
        self.normals = np.asarray(obj.faces.normals, dtype=float)
        self.centroids = np.asarray(obj.faces.centroids, dtype=float)
        self.turn = _normal_turn(self.normals, self.centroids)
        self.candidates = min(PROJECTION_CANDIDATES, len(self.triangles))
        self.order = np.argsort(self.triangle_face, kind="stable")          # the triangles of each face
        self.starts = np.searchsorted(self.triangle_face[self.order], np.arange(len(self.normals) + 1))
        self.curved = bool(np.abs(self.turn).max(initial=0.0) > 0.0)

    def smooth(self, faces: np.ndarray, points: np.ndarray,
               edges: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The surrogate's normals at ``points`` (each face's normal turned at its fitted rate from its
        centroid, by at most ``SMOOTH_NEIGHBOUR / 2``) and ``edges`` (about the faces' normals) turned with
        them."""
        n = self.normals[faces]
        turned = n + np.einsum("nij,nj->ni", self.turn[faces], points - self.centroids[faces])
        turned /= np.linalg.norm(turned, axis=1, keepdims=True)
        axis = np.cross(n, turned)
        sin = np.linalg.norm(axis, axis=1)
        limit = np.sin(np.radians(SMOOTH_NEIGHBOUR / 2))
        angle = np.arcsin(np.clip(sin, 0.0, limit))
        k = np.divide(axis, sin[:, None], out=np.zeros_like(axis), where=sin[:, None] > 0)
        cos, sin = np.cos(angle)[:, None, None], np.sin(angle)[:, None, None]
        kk = k[:, None, :]
        rotated = (edges * cos + np.cross(np.broadcast_to(kk, edges.shape), edges) * sin
                   + kk * (edges * kk).sum(axis=2, keepdims=True) * (1.0 - cos))
        normals = n * cos[:, :, 0] + np.cross(k, n) * sin[:, :, 0]
        return normals, rotated

    def project(self, points: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(faces, points)``: the nearest point of the contact regions to each of ``points``, among the
        triangles of the nearest centroids and those of the point's current face in ``faces``."""
        _, ids = self.tree.query(points, k=self.candidates)
        ids = ids.reshape(len(points), -1)
        own = [self.order[self.starts[f]:self.starts[f + 1]] for f in faces]
        counts = np.array([len(o) for o in own])
        candidates = np.concatenate([ids.ravel(), *own])
        which = np.concatenate([np.repeat(np.arange(len(points)), ids.shape[1]),
                                np.repeat(np.arange(len(points)), counts)])
        near = trimesh.triangles.closest_point(self.triangles[candidates], points[which])
        distance = np.linalg.norm(near - points[which], axis=1)
        order = np.lexsort((distance, which))
        first = order[np.searchsorted(which[order], np.arange(len(points)))]   # the nearest per point
        return self.triangle_face[candidates[first]], near[first]


def _normal_turn(normals: np.ndarray, centroids: np.ndarray) -> np.ndarray:
    """``(F, 3, 3)`` per face, the least-squares rate ``dn/dx`` of the outward normal over its smooth
    neighbours (the faces of the nearest centroids within ``SMOOTH_NEIGHBOUR``); 0 on a face with fewer
    than 3 of them (a planar face among sharp edges)."""
    count = min(10, len(normals))
    if count < 4:
        return np.zeros((len(normals), 3, 3))
    _, neighbours = cKDTree(centroids).query(centroids, k=count)
    ids = neighbours[:, 1:]                                                  # (F, k)
    smooth = np.einsum("fkc,fc->fk", normals[ids], normals) > np.cos(np.radians(SMOOTH_NEIGHBOUR))
    tangent = np.eye(3) - np.einsum("fi,fj->fij", normals, normals)         # (F, 3, 3)
    dx = np.einsum("fkc,fcd->fkd", centroids[ids] - centroids[:, None], tangent) * smooth[..., None]
    dn = np.einsum("fkc,fcd->fkd", normals[ids] - normals[:, None], tangent) * smooth[..., None]
    rate = np.linalg.pinv(dx.transpose(0, 2, 1) @ dx, rcond=1e-9) @ (dx.transpose(0, 2, 1) @ dn)
    turn = tangent @ rate.transpose(0, 2, 1) @ tangent
    turn[smooth.sum(axis=1) < 3] = 0.0
    return turn


_SURFACES: "weakref.WeakKeyDictionary[GraspObject, _Surface]" = weakref.WeakKeyDictionary()
_SURFACES_LOCK = threading.Lock()


def _surface(obj: GraspObject) -> _Surface:
    with _SURFACES_LOCK:
        if obj not in _SURFACES:
            _SURFACES[obj] = _Surface(obj)
        return _SURFACES[obj]


@dataclass
class _State:
    """A grasp during an ascent, with its robust wrenches' nearest facets."""

    faces: np.ndarray
    points: np.ndarray
    normals: np.ndarray      # (n, 3) the outward normals the cones are about
    edges: np.ndarray        # (n, m, 3) the robust cones' edges
    facets: NearestFacets
    smooth: bool             # the surrogate's normals (else the faces' own)


class EpsilonAscent:
    """Local ascents of epsilon over an object's surface, for one set of options (see the module
    docstring)."""

    def __init__(self, obj: GraspObject, options: PlanOptions) -> None:
        base = getattr(obj.faces, "base_object", obj)
        self.surface = _surface(base)
        self.sampler = SurfaceSampler(obj, options)
        self.obj, self.options = obj, options
        self.length = obj.characteristic_length
        self.m, self.mu = options.cone_edges, options.friction_coefficient
        self.test = shared_test(options.boundary_tol)
        self._highs: highspy.Highs | None = None

    # -- one grasp ---------------------------------------------------------------------------------
    def state(self, faces: np.ndarray, points: np.ndarray, hint: np.ndarray | None = None,
              smooth: bool = False) -> _State | None:
        """The grasp with its robust epsilon's facets; None when it may not be taken or is not form
        closure with its robust cones.  ``smooth``: with the surrogate's normals (see :meth:`ascend`)."""
        faces, points = np.asarray(faces), np.asarray(points, dtype=float)
        if not self._allowed(faces, points):
            return None
        normals = self.surface.normals[faces]
        mu = robust_mu(self.obj, self.options, faces, points)
        if (mu <= 0.0).any():
            return None
        edges = narrowed_cones(self.sampler.edges[faces], -normals, mu, self.mu)            # (n, m, 3)
        if smooth:
            normals, edges = self.surface.smooth(faces, points, edges)
        facets = nearest_facets(self._wrenches(edges, points), WINDOW, hint)
        return None if facets is None else _State(faces, points, normals, edges, facets, smooth)

    def optimum(self, state: _State, steps: int) -> Optimum | None:
        """``state`` as an :class:`Optimum`, its nominal epsilon checked by the qualitative test."""
        W = self.sampler.wrenches(state.faces[None], state.points[None])[0]
        if not self.test(W).form_closure:
            return None
        return Optimum(tuple(int(f) for f in state.faces), state.points, ferrari_canny_epsilon(W),
                       state.facets.epsilon, steps)

    def _wrenches(self, edges: np.ndarray, points: np.ndarray) -> np.ndarray:
        return edge_wrenches(edges, points, self.sampler.center, self.sampler.torque_scale)

    def _allowed(self, faces: np.ndarray, points: np.ndarray) -> bool:
        """Fingers on distinct faces, ``min_contact_distance`` apart, admissible for a fingertip in a
        scene."""
        if len(np.unique(faces)) < len(faces):
            return False
        if self.sampler.min_distance > 0:
            gaps = np.linalg.norm(points[:, None] - points[None], axis=2)
            if gaps[np.triu_indices(len(points), 1)].min() < self.sampler.min_distance:
                return False
        reach = self.sampler.reach
        return reach is None or bool(reach.admissible(points, self.surface.normals[faces]).all())

    # -- the ascent --------------------------------------------------------------------------------
    def ascend(self, state: _State, budget: Budget, best: float = 0.0) -> tuple[_State | None, int]:
        """The grasp where an ascent from ``state`` ends, and the steps it took.

        First on the smooth surrogate (the faces' normals turned at their fitted rates, so that a step
        follows the surface's curvature rather than the facets of its mesh), then on the faces' own
        normals, from the surrogate's end or from ``state`` if that is better.  Each ascent ends on the
        budget, a trust region below ``LAST_STEP``, no predicted gain, ``MAX_STEPS``, or being behind
        ``best`` after ``EARLY`` steps.  None if the surrogate's end is not form closure and ``state`` was
        not given exactly.
        """
        exact = state if not state.smooth else self.state(state.faces, state.points)
        smooth = state if state.smooth else self.state(state.faces, state.points, smooth=True)
        steps, t = 0, FIRST_STEP * self.length
        if smooth is not None and self.surface.curved:
            smooth, steps, t = self._climb(smooth, budget, best, t)
            end = self.state(smooth.faces, smooth.points)
            if end is not None and (exact is None or end.facets.epsilon > exact.facets.epsilon):
                exact = end
        if exact is None:
            return None, steps
        exact, more, _ = self._climb(exact, budget, best, t)
        return exact, steps + more

    def _climb(self, state: _State, budget: Budget, best: float, t: float) -> tuple[_State, int, float]:
        """One trust-region ascent from the region ``t``, on ``state``'s normals (see :meth:`ascend`):
        where it ends, its steps and its last region."""
        steps = 0
        behind = dict(BEHIND)
        path = [state.facets.epsilon]
        while steps < MAX_STEPS and t > LAST_STEP * self.length and not budget.expired():
            if state.facets.epsilon < behind.get(steps, 0.0) * best:
                break
            if steps >= STALL_STEPS and path[-1] < (1.0 + STALL_GAIN) * path[-1 - STALL_STEPS]:
                break
            moved, predicted = self._step(state, t)
            if moved is None or predicted <= 1e-12 * state.facets.epsilon:
                break
            steps += 1
            faces, points = self.surface.project(moved, state.faces)
            candidate = self.state(faces, points, np.unique(state.facets.vertices), state.smooth)
            gain = -1.0 if candidate is None else candidate.facets.epsilon - state.facets.epsilon
            if gain > 0.0:
                state = candidate
                path.append(state.facets.epsilon)
                t *= 2.0 if gain > 0.75 * predicted else (0.5 if gain < 0.25 * predicted else 1.0)
            else:
                path.append(state.facets.epsilon)
                t *= 0.5
        return state, steps, t

    def _step(self, state: _State, t: float) -> tuple[np.ndarray | None, float]:
        """The moved points of the trust-region LP's step, and the gain it predicts."""
        G = self._gradients(state)                                         # (K, n, 3)
        offsets = state.facets.offsets[:len(G)]
        frames = self.surface.frames[state.faces][:, :2]                   # (n, 2, 3)
        tangential = np.einsum("knc,njc->knj", G, frames).reshape(len(G), -1)
        x = self._minimax_lp(tangential, offsets, t)
        if x is None:
            return None, 0.0
        move = np.einsum("nj,njc->nc", x[:-1].reshape(-1, 2), frames)
        return state.points + move, float(x[-1] - state.facets.epsilon)

    def _gradients(self, state: _State) -> np.ndarray:
        """``(K, n, 3)``: the rate of each nearest facet's offset with each contact point."""
        facets = state.facets
        simplices, normals = facets.vertices[:FACETS], facets.normals[:FACETS]
        W = self._wrenches(state.edges, state.points)
        vertices = W[simplices]                                             # (K, 6, 6)
        D = (vertices[:, 1:] - vertices[:, :1]).transpose(0, 2, 1)         # (K, 6, 5)
        foot = facets.offsets[:FACETS, None] * normals - vertices[:, 0]
        Dt = D.transpose(0, 2, 1)
        gram = Dt @ D
        gram += 1e-12 * np.trace(gram, axis1=1, axis2=2)[:, None, None] * np.eye(5)   # a flat facet
        mu = np.linalg.solve(gram, np.einsum("kab,kb->ka", Dt, foot)[..., None])[..., 0]
        lam = np.concatenate([1.0 - mu.sum(axis=1, keepdims=True), mu], axis=1)   # (K, 6)
        finger = simplices // self.m
        s = state.edges.reshape(-1, 3)[simplices]                         # (K, 6, 3)
        r = (state.points - self.sampler.center)[finger]
        u_force, u_torque = normals[:, None, :3], normals[:, None, 3:]
        scale = self.sampler.torque_scale
        # the torque arm: d(u . w) = scale (s x u_t) . dr; the normal's turn omega = n x (J dr) turns s
        rate = scale * np.cross(s, u_torque)
        turned = np.cross(s, u_force) + scale * np.cross(s, np.cross(u_torque, r))
        if state.smooth:
            n = state.normals[finger]
            J = self.surface.turn[state.faces][finger]
            rate = rate + np.einsum("kaji,kaj->kai", J, np.cross(turned, n))
        onehot = (finger[:, :, None] == np.arange(len(state.faces))).astype(float)
        return np.einsum("ka,kan,kac->knc", lam, onehot, rate)

    def _minimax_lp(self, G: np.ndarray, offsets: np.ndarray, t: float) -> np.ndarray | None:
        """``max z`` s.t. ``z <= offsets_k + G_k . x``, ``|x_i| <= t``: the solution ``(x, z)`` or None."""
        if self._highs is None:
            self._highs = quiet_highs()
            self._highs.setOptionValue("presolve", "off")
        K, nv = G.shape
        inf = highspy.kHighsInf
        lp = highspy.HighsLp()
        lp.num_col_, lp.num_row_ = nv + 1, K
        lp.sense_ = highspy.ObjSense.kMaximize
        lp.col_cost_ = np.r_[np.zeros(nv), 1.0]
        lp.col_lower_ = np.r_[np.full(nv, -t), -inf]
        lp.col_upper_ = np.r_[np.full(nv, t), inf]
        lp.row_lower_ = np.full(K, -inf)
        lp.row_upper_ = np.ascontiguousarray(offsets, dtype=float)
        lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
        lp.a_matrix_.start_ = np.arange(0, K * (nv + 1) + 1, K, dtype=np.int32)
        lp.a_matrix_.index_ = np.tile(np.arange(K, dtype=np.int32), nv + 1)
        lp.a_matrix_.value_ = np.hstack([-G, np.ones((K, 1))]).ravel(order="F")
        self._highs.passModel(lp)
        self._highs.run()
        if self._highs.getModelStatus() != highspy.HighsModelStatus.kOptimal:
            return None
        return np.array(self._highs.getSolution().col_value)

    # -- starts ------------------------------------------------------------------------------------
    def screen(self, rng: np.random.Generator, budget: Budget, fingers: int, pool: "_Pool") -> None:
        """Add ``SCREEN_DRAWS`` random grasps over the surface to ``pool``: those the qualitative test
        finds form closure, ranked by ``|PO| / |PQ|`` (its LP's figure; Spearman's rank correlation
        with epsilon was 0.89-0.94 on the benchmark's objects), no epsilon computed."""
        faces, points = self.sampler.draw(rng, SCREEN_DRAWS, fingers)
        for f, p, W in zip(faces, points, self.sampler.wrenches(faces, points)):
            if budget.expired():
                return
            test = self.test(W)
            if test.form_closure:
                pool.add(test.po / test.pq, f, p)


class _Pool:
    """Screened form-closure grasps, one per face set (the best ratio), taken best first; a face set taken
    once comes again only with ``again`` (other points on the same faces: another local optimum)."""

    def __init__(self) -> None:
        self.best: dict[tuple[int, ...], tuple[float, np.ndarray, np.ndarray]] = {}
        self.taken: set[tuple[int, ...]] = set()
        self.again = False

    def add(self, ratio: float, faces: np.ndarray, points: np.ndarray) -> None:
        key = tuple(sorted(int(f) for f in faces))
        if (self.again or key not in self.taken) and (key not in self.best or ratio < self.best[key][0]):
            self.best[key] = (ratio, faces, points)
            if len(self.best) > POOL_SIZE:   # bounded: the worst goes
                del self.best[max(self.best, key=lambda k: self.best[k][0])]

    def take(self) -> tuple[np.ndarray, np.ndarray] | None:
        if not self.best:
            return None
        key = min(self.best, key=lambda k: self.best[k][0])
        _, faces, points = self.best.pop(key)
        self.taken.add(key)
        return faces, points


def ascend_over_surface(obj: GraspObject, options: PlanOptions, starts: list[tuple[tuple[int, ...],
                        np.ndarray]], fingers: int, budget: Budget, rng: np.random.Generator,
                        on_better=None) -> tuple[list[Optimum], int]:
    """Multi-start ascents from ``starts`` (faces and points) and then fresh draws, anytime.

    Ascents run until ``budget`` expires, ``options.ascent_patience`` in a row end without an epsilon
    above the best's by ``BETTER``, or ``EMPTY_SCREENS`` screens in a row bring no new face set and then
    as many no grasp at all (after the first time, face sets ascended already come again from other
    draws: on a polyhedron of few faces, each face set has several local optima).
    Returns the distinct local optima (contacts farther apart than
    ``min_contact_distance`` for some finger, or other faces), best epsilon first, and the ascents made;
    ``on_better`` is called with each optimum that raises the best.
    """
    ascent = EpsilonAscent(obj, options)
    distance = same_grasp_distance(options, obj.characteristic_length)
    optima: list[Optimum] = []
    best, idle, made, empty = 0.0, 0, 0, 0
    queue = list(starts)
    pool = _Pool()
    while not budget.expired() and idle < options.ascent_patience:
        state = None
        while state is None and queue:
            faces, points = queue.pop(0)
            state = ascent.state(np.asarray(faces), np.asarray(points))
        if state is None:
            ascent.screen(rng, budget, fingers, pool)
            start = pool.take()
            empty = 0 if start is not None else empty + 1
            if empty >= EMPTY_SCREENS:   # every form-closure face set the draws meet was ascended:
                if pool.again:           # and from other points too
                    break
                pool.again, empty = True, 0
            state = None if start is None else ascent.state(*start)
        if state is None:
            idle += 1
            continue
        end, steps = ascent.ascend(state, budget, best)
        made += 1
        found = None if end is None else ascent.optimum(end, steps)
        if found is None:
            idle += 1
            continue
        if found.robust_epsilon > best * BETTER:
            best, idle = found.robust_epsilon, 0
            if on_better is not None:
                on_better(found)
        else:
            idle += 1
        if all(distinct(found, o, distance) for o in optima):
            optima.append(found)
    optima.sort(key=lambda o: -o.epsilon)
    return optima, made


def ascended(obj: GraspObject, options: PlanOptions, base: PlanResult, found: list, budget: Budget,
             callback: IterationCallback | None = None,
             on_grasp: Callable[[PlanResult], None] | None = None) -> tuple[list, str, tuple]:
    """The grasps ``found`` (form-closure results with their planners, best first; may be empty) with
    the distinct local optima of :func:`ascend_over_surface` started from them, all best epsilon first;
    what the ascent did in words; and its history records.

    Each optimum becomes a result of its faces (sorted) with ``base``'s other fields, tested again by
    the qualitative test and recorded (``qp_status`` ``"epsilon ascent"``; ``callback`` is called with
    each record as it is made); ``on_grasp`` is called with each one that raises the best.
    """
    fingers = len(base.face_indices)
    starts = [(r.face_indices, r.contact_points) for r, _ in found]
    rng = np.random.default_rng([options.seed, 2])
    converted: dict[int, tuple[PlanResult, GraspPlanner] | None] = {}
    records: list = []

    def result_of(optimum: Optimum):
        key = id(optimum)
        if key not in converted:
            converted[key] = _as_result(obj, options, base, optimum)
            if converted[key] is not None:
                records.append(converted[key][0].history[-1])
                if callback is not None:
                    callback(records[-1])
        return converted[key]

    def better(optimum: Optimum) -> None:
        pair = result_of(optimum)
        if pair is not None and on_grasp is not None:
            on_grasp(pair[0])
    optima, made = ascend_over_surface(obj, options, starts, fingers, budget, rng, better)
    # the best few become results (a planner each): what a ranked answer can use, not every optimum
    kept = optima[:CONVERTED_PER_GRASP * options.max_grasps]
    pairs = [p for p in (result_of(o) for o in kept) if p is not None]
    top = max((r.epsilon for r, _ in pairs), default=0.0)
    words = (f"epsilon ascent over the surface: {made} ascent(s), {len(optima)} distinct local optima, the "
             f"best of epsilon {top:.4g}")
    everything = sorted(found + pairs, key=lambda pair: -pair[0].epsilon)
    return everything, words, tuple(records)


def _as_result(obj, options, base: PlanResult, optimum: Optimum) -> tuple[PlanResult, GraspPlanner] | None:
    """The result of an optimum on its (sorted) faces, or None if its own planner's test disagrees."""
    order = np.argsort(optimum.face_indices)
    faces = tuple(optimum.face_indices[i] for i in order)
    points = optimum.contact_points[order]
    planner = cached_planner(obj, faces, options)
    W = planner.model.primitive_wrenches(points)
    test = planner.test(W)
    if not test.form_closure:
        return None
    record = planner.record(test, points, k=optimum.steps, start=0, qp_status="epsilon ascent")
    epsilon = ferrari_canny_epsilon(W)
    result = dataclasses.replace(
        base, face_indices=faces, contact_points=points, fingertip_poses=planner.poses(points),
        epsilon=epsilon, distance_difference=float(test.distance_difference),
        history=base.history + (record,),
        detail=f"found by an epsilon ascent over the surface ({optimum.steps} step(s))")
    return result, planner
