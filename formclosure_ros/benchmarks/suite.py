"""Seeded benchmark suite: the paper's method, the improved method and random sampling.

Cases
-----
:func:`build_cases` generates, deterministically from one seed:

* a regular grid: random convex polyhedra (convex hulls of 8 to 16 random
  points, random aspect ratios and sizes), boxes of several aspect ratios and
  regular prisms, each at 3, 4 and 5 fingers and ``mu`` in {0.2, 0.5, 1.0}.
  The face set of a case is the best-ranked set of
  :func:`formclosure_ros.planning.auto_faces.rank_face_sets` that passes
  :func:`formclosure_ros.solver.certificates.infeasibility_reason` at the case's
  ``mu`` (what the automatic face choice would try first), except that every
  second polyhedron uses a uniformly random certified set among the same
  candidates instead, so that not every case has well-opposed faces;
* hard cases: 3 fingers at ``mu`` 0.1 and 0.15 on fresh random objects, with
  ranked certified face sets, kept only when the measured fraction of
  uniformly random contact choices that are form closure is above 0 and
  below 1 % (:data:`HARD_SAMPLES` draws).  Candidates are examined in a fixed
  order up to :data:`HARD_MAX_CANDIDATES`; fewer hard cases than asked for
  are reported, never searched for forever.

Every case uses ``torque_scale = 1 / L`` (``"auto"``) and 8 cone edges.  Grid
cases also carry their random-FC fraction, from :data:`GRID_SAMPLES` draws,
over which the speed-up is broken down.

Methods
-------
Each method gets the same wall-clock budget per case:

* ``paper``: the fixed step of the paper (``search_method="paper"``,
  ``step_size=0.5``, no restart) from the good initial grasp of eq. (14);
* ``improved``: the adaptive step from the good initial grasp, then seeded
  restarts until form closure or the budget;
* ``sampling``: one uniform random point per face, tested with
  :class:`formclosure_ros.solver.closure.QualitativeTest`, repeated until form
  closure or the budget (the sampling approach of Borst, Fischer and
  Hirzinger, 2003).

A case's time covers everything after the mesh is loaded up to the answer:
building the planner (or the wrench model and the test) and the search.  The
Ferrari-Canny epsilon of the grasp found (the same qhull call for every
method, about 5 ms, more than most searches) is computed but timed apart.

Every form closure a method reports is re-checked from the returned points
with :func:`formclosure_ros.solver.closure.positive_combination_margin` and the
rank of the centred wrenches (a separate LP code path); a claim that fails
the check is a refutation.

Run ``python -m formclosure_ros.benchmarks.suite [--budget S] [--seed N]
[--json FILE] [--quick]``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass, field, replace
from typing import Callable, Sequence

import numpy as np
import trimesh

from formclosure_ros.common.options import PlanOptions
from formclosure_ros.common.outcomes import Termination
from formclosure_ros.geometry.mesh import GraspObject, object_from_mesh
from formclosure_ros.planning.auto_faces import rank_face_sets
from formclosure_ros.solver.certificates import infeasibility_reason
from formclosure_ros.solver.closure import QualitativeTest, positive_combination_margin
from formclosure_ros.solver.planner import GraspPlanner, random_points_on_faces
from formclosure_ros.solver.quality import ferrari_canny_epsilon
from formclosure_ros.solver.wrenches import ContactWrenchModel

METHOD_NAMES = ("paper", "improved", "sampling")
KINDS = ("polyhedron", "box", "prism", "hard")
FINGER_COUNTS = (3, 4, 5)
FRICTIONS = (0.2, 0.5, 1.0)
HARD_FRICTIONS = (0.1, 0.15)
CONE_EDGES = 8
#: Extents of the grid's boxes (overall sizes differ too: the method is unit invariant).
BOX_EXTENTS = ((1.0, 1.0, 1.0), (0.3, 0.2, 0.1), (50.0, 10.0, 5.0))
#: (sides, radius, height) of the grid's regular prisms.
PRISMS = ((3, 1.0, 2.0), (6, 0.05, 0.02), (8, 1.0, 3.0))
N_POLYHEDRA = 6
#: Random draws that measure the random-form-closure fraction of a hard candidate.
HARD_SAMPLES = 2000
#: A hard case has fewer than this fraction of random contact choices form closure.
HARD_FRACTION = 0.01
HARD_TARGET = 10
HARD_MAX_CANDIDATES = 80
#: Ranked certified face sets tried per hard candidate object.
HARD_SETS_PER_OBJECT = 4
#: Random draws that estimate the (informative) random-FC fraction of a grid case.
GRID_SAMPLES = 200
#: Ranges of the random-FC fraction over which the speed-up is also reported.
FRACTION_BINS = (0.0, 0.01, 0.05, 0.2, 0.5, 1.0 + 1e-9)


@dataclass(frozen=True)
class Case:
    """One benchmark case: an object, one face per finger and a friction coefficient.

    Attributes
    ----------
    name
        Unique, human-readable name.
    obj
        The loaded object.
    face_indices
        One face per finger.
    mu
        Friction coefficient.
    kind
        ``"polyhedron"``, ``"box"``, ``"prism"`` or ``"hard"``.
    random_fc_fraction
        Fraction of ``fc_samples`` uniform random contact choices on the
        faces that are form closure.
    fc_samples
        Draws behind ``random_fc_fraction``.
    face_choice
        ``"ranked"`` (best-ranked certified set) or ``"random"`` (a random
        certified set).
    seed
        Seed of the case's random draws (restarts, sampling).
    """

    name: str
    obj: GraspObject = field(repr=False, compare=False)
    face_indices: tuple[int, ...]
    mu: float
    kind: str
    random_fc_fraction: float
    fc_samples: int
    face_choice: str = "ranked"
    seed: int = 0

    @property
    def fingers(self) -> int:
        """Number of fingers (faces)."""
        return len(self.face_indices)

    def model(self) -> ContactWrenchModel:
        """The case's wrench model (``torque_scale = 1 / L``, 8 cone edges)."""
        return _wrench_model(self.obj, self.face_indices, self.mu)

    def describe(self) -> dict:
        """JSON-ready description (without the mesh)."""
        return {"name": self.name, "kind": self.kind, "fingers": self.fingers, "mu": self.mu,
                "face_indices": list(self.face_indices), "face_choice": self.face_choice,
                "random_fc_fraction": self.random_fc_fraction, "fc_samples": self.fc_samples,
                "faces_on_object": len(self.obj.faces), "seed": self.seed}


@dataclass
class MethodRun:
    """Outcome of one method on one case.

    Attributes
    ----------
    method
        One of :data:`METHOD_NAMES`.
    success
        The method reported form closure.
    time
        Wall-clock seconds to find the grasp, from after the mesh was loaded
        (planner construction included) to the answer, without the epsilon
        computation (``quality_time``), which costs the same for every method.
    epsilon
        Ferrari-Canny epsilon of the grasp found (0 without one).
    points
        Returned contact points (``(n, 3)``; empty when none).
    termination
        Why the method stopped.
    work
        Iterations (planners) or random draws (sampling).
    refuted
        A reported form closure that the independent check rejects.
    quality_time
        Seconds of the Ferrari-Canny epsilon of the grasp found (qhull in
        6-D, about 5 ms: more than most searches), not in ``time``.
    margin
        The independent check's positive-combination margin (None unless
        checked).
    """

    method: str
    success: bool
    time: float
    epsilon: float
    points: np.ndarray
    termination: Termination
    work: int
    quality_time: float = 0.0
    refuted: bool = False
    margin: float | None = None

    def to_dict(self) -> dict:
        """JSON-ready record (no points)."""
        return {"success": self.success, "time": self.time, "quality_time": self.quality_time,
                "epsilon": self.epsilon,
                "termination": str(self.termination), "work": self.work, "refuted": self.refuted,
                "margin": self.margin if self.margin is None or np.isfinite(self.margin) else None}


# --------------------------------------------------------------------------------------------- #
# objects


def random_polyhedron(rng: np.random.Generator) -> trimesh.Trimesh:
    """The convex hull of 8 to 16 uniform random points, random aspect ratio and size.

    Parameters
    ----------
    rng
        Source of the points.

    Returns
    -------
    trimesh.Trimesh
    """
    n = int(rng.integers(8, 17))
    scale = rng.uniform(0.4, 1.6, 3) * 10.0 ** rng.uniform(-2.0, 1.0)
    return trimesh.convex.convex_hull(rng.uniform(-1.0, 1.0, (n, 3)) * scale)


def box(extents: Sequence[float]) -> trimesh.Trimesh:
    """An axis-aligned box with the given extents."""
    return trimesh.creation.box(extents=tuple(float(e) for e in extents))


def prism(sides: int, radius: float, height: float) -> trimesh.Trimesh:
    """A right prism over a regular polygon of ``sides`` sides."""
    return trimesh.creation.cylinder(radius=radius, height=height, sections=int(sides))


def _random_box(rng: np.random.Generator) -> trimesh.Trimesh:
    return box(rng.uniform(0.2, 1.0, 3) * 10.0 ** rng.uniform(-2.0, 1.0))


def _random_prism(rng: np.random.Generator) -> trimesh.Trimesh:
    return prism(int(rng.integers(3, 9)), 1.0, float(rng.uniform(0.3, 3.0)))


# --------------------------------------------------------------------------------------------- #
# face sets and the random-form-closure fraction


def _wrench_model(obj: GraspObject, face_set: Sequence[int], mu: float) -> ContactWrenchModel:
    """The suite's wrench model of a face set: 8 cone edges, the auto torque scale ``1 / L``."""
    faces = [obj.face(i) for i in face_set]
    torque_scale = PlanOptions(torque_scale="auto").torque_scale_for(obj.characteristic_length)
    return ContactWrenchModel(faces, mu, CONE_EDGES, obj.center_of_mass, torque_scale)


def _certified(obj: GraspObject, face_set: Sequence[int], mu: float, test: QualitativeTest) -> bool:
    """True when no infeasibility certificate applies to the face set at ``mu``."""
    return infeasibility_reason(_wrench_model(obj, face_set, mu), test) is None


def certified_face_sets(obj: GraspObject, fingers: int, mu: float, test: QualitativeTest,
                        limit: int) -> list[tuple[int, ...]]:
    """The first ``limit`` ranked face sets that pass the infeasibility certificates.

    Parameters
    ----------
    obj
        The object.
    fingers
        Faces per set.
    mu
        Friction coefficient of the certificates.
    test
        Qualitative test used by the certificates.
    limit
        Sets wanted at most.

    Returns
    -------
    list of tuple of int
        Best-ranked first; possibly fewer than ``limit`` (or none).
    """
    found = []
    for face_set in rank_face_sets(obj, fingers):
        if len(found) >= limit:
            break
        if _certified(obj, face_set, mu, test):
            found.append(tuple(int(i) for i in face_set))
    return found


def random_certified_face_set(obj: GraspObject, fingers: int, mu: float, test: QualitativeTest,
                              rng: np.random.Generator, tries: int = 50) -> tuple[int, ...] | None:
    """A uniformly random candidate face set that passes the certificates, or None.

    Candidates are the sets of :func:`rank_face_sets` (the largest faces).
    """
    sets = rank_face_sets(obj, fingers)
    for _ in range(tries):
        face_set = sets[int(rng.integers(len(sets)))]
        if _certified(obj, face_set, mu, test):
            return tuple(int(i) for i in face_set)
    return None


def random_fc_fraction(model: ContactWrenchModel, rng: np.random.Generator, samples: int,
                       test: QualitativeTest, stop_hits: int | None = None,
                       chunk: int = 250) -> tuple[int, int]:
    """Count the uniform random contact choices that are form closure.

    A draw is screened first against separating directions found by earlier
    draws: if some ``d`` has ``d . w < 0`` for every wrench ``w`` the origin
    is outside the hull and the LP is skipped.  The screen only rejects
    draws the qualitative test would reject too, so the count is the
    qualitative test's.

    Parameters
    ----------
    model
        Wrench model of the face set.
    rng
        Source of the draws (:func:`formclosure_ros.solver.planner.random_points_on_faces`).
    samples
        Draws at most.
    test
        The qualitative test.
    stop_hits
        Stop as soon as this many form closures were counted.
    chunk
        Draws generated at once.

    Returns
    -------
    hits, draws
        Form-closure draws and draws made (``samples`` unless stopped).
    """
    bank = np.zeros((6, 0))
    hits, done = 0, 0
    while done < samples:
        W_all = model.primitive_wrenches(random_points_on_faces(model.faces, rng, min(chunk, samples - done)))
        for W in W_all:
            done += 1
            if bank.shape[1] and (W @ bank).max(axis=0).min() < 0.0:
                continue
            result = test(W)
            if result.form_closure:
                hits += 1
                if stop_hits is not None and hits >= stop_hits:
                    return hits, done
            elif (W @ result.direction).max() < 0.0:
                bank = np.column_stack([result.direction, bank])[:, :32]
    return hits, samples


# --------------------------------------------------------------------------------------------- #
# cases


def _grid_objects(rng: np.random.Generator, quick: bool) -> list[tuple[str, str, GraspObject, str]]:
    """(name, kind, object, face choice) of the regular grid."""
    n_poly = 2 if quick else N_POLYHEDRA
    objects = []
    for k in range(n_poly):
        choice = "ranked" if k % 2 == 0 else "random"
        objects.append((f"poly{k}", "polyhedron", object_from_mesh(random_polyhedron(rng)), choice))
    for extents in BOX_EXTENTS[:1 if quick else None]:
        name = "box" + "x".join(f"{e:g}" for e in extents)
        objects.append((name, "box", object_from_mesh(box(extents)), "ranked"))
    for sides, radius, height in PRISMS[:1 if quick else None]:
        objects.append((f"prism{sides}_r{radius:g}_h{height:g}", "prism",
                        object_from_mesh(prism(sides, radius, height)), "ranked"))
    return objects


def grid_cases(seed: int = 0, quick: bool = False, samples: int = GRID_SAMPLES,
               test: QualitativeTest | None = None) -> list[Case]:
    """The regular grid: objects x finger counts x friction coefficients.

    Parameters
    ----------
    seed
        Seed of the polyhedra, the random face sets and the fraction draws.
    quick
        Two polyhedra, one box, one prism, 3 and 4 fingers, ``mu = 0.5``.
    samples
        Draws that estimate each case's random-FC fraction (0: not
        estimated, the fraction is reported as nan).
    test
        Qualitative test to use (a new one by default).

    Returns
    -------
    list of Case
        In the order objects, finger counts, friction coefficients; a
        combination without a certified face set is left out.
    """
    test = test or QualitativeTest()
    ss_objects, ss_faces, ss_frac = np.random.SeedSequence([seed, 1]).spawn(3)
    rng_faces, rng_frac = np.random.default_rng(ss_faces), np.random.default_rng(ss_frac)
    fingers = FINGER_COUNTS[:2] if quick else FINGER_COUNTS
    frictions = FRICTIONS[1:2] if quick else FRICTIONS
    cases = []
    for name, kind, obj, choice in _grid_objects(np.random.default_rng(ss_objects), quick):
        for n in fingers:
            for mu in frictions:
                face_set = _grid_face_set(obj, n, mu, choice, test, rng_faces)
                if face_set is None:
                    continue
                case = Case(f"{name}_f{n}_mu{mu:g}", obj, face_set, mu, kind, float("nan"), 0, choice)
                if samples:
                    hits, _ = random_fc_fraction(case.model(), rng_frac, samples, test)
                    case = replace(case, random_fc_fraction=hits / samples, fc_samples=samples)
                cases.append(case)
    return cases


def _grid_face_set(obj: GraspObject, fingers: int, mu: float, choice: str, test: QualitativeTest,
                   rng: np.random.Generator) -> tuple[int, ...] | None:
    if choice == "random":
        return random_certified_face_set(obj, fingers, mu, test, rng)
    ranked = certified_face_sets(obj, fingers, mu, test, 1)
    return ranked[0] if ranked else None


_HARD_MAKERS: tuple[tuple[str, Callable[[np.random.Generator], trimesh.Trimesh]], ...] = (
    ("poly", random_polyhedron), ("poly", random_polyhedron), ("box", _random_box), ("prism", _random_prism))


def _hard_cases(seed: int, target: int, max_candidates: int, samples: int,
                test: QualitativeTest) -> tuple[list[Case], dict]:
    """Search candidates in a fixed order for 3-finger cases with 0 < random-FC fraction < 1 %."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 2]))
    stop = int(np.ceil(HARD_FRACTION * samples))  # this many hits: fraction >= 1 %
    cases, examined, k = [], 0, 0
    while len(cases) < target and examined < max_candidates:
        label, maker = _HARD_MAKERS[k % len(_HARD_MAKERS)]
        mu = HARD_FRICTIONS[(k // len(_HARD_MAKERS)) % len(HARD_FRICTIONS)]
        obj = object_from_mesh(maker(rng))
        for face_set in certified_face_sets(obj, 3, mu, test, HARD_SETS_PER_OBJECT):
            if examined >= max_candidates:
                break
            examined += 1
            case = Case(f"hard{k}_{label}_mu{mu:g}", obj, face_set, mu, "hard", 0.0, 0, "ranked")
            hits, draws = random_fc_fraction(case.model(), rng, samples, test, stop_hits=stop)
            if 0 < hits < stop:
                cases.append(replace(case, random_fc_fraction=hits / draws, fc_samples=draws))
                break
        k += 1
    return cases, {"hard_found": len(cases), "hard_target": target, "hard_candidates_examined": examined}


def build_cases(seed: int = 0, quick: bool = False, info: dict | None = None) -> list[Case]:
    """Generate the benchmark cases, deterministically from ``seed``.

    Parameters
    ----------
    seed
        Seed of every random choice (objects, face sets, fraction estimates).
    quick
        A handful of cases (two polyhedra, one box, one prism at 3 and 4
        fingers and ``mu = 0.5``, and two hard cases from 500 draws each) for
        tests.
    info
        If given, updated with how the hard-case search went
        (``hard_found``, ``hard_target``, ``hard_candidates_examined``) and
        the building time.

    Returns
    -------
    list of Case
        Grid cases, then hard cases; each ``seed`` field is the case's
        position in the list.
    """
    t0 = time.perf_counter()
    test = QualitativeTest()
    cases = grid_cases(seed, quick, GRID_SAMPLES, test)
    target, cap, samples = (2, 12, 500) if quick else (HARD_TARGET, HARD_MAX_CANDIDATES, HARD_SAMPLES)
    hard, hard_info = _hard_cases(seed, target, cap, samples, test)
    cases = [replace(c, seed=int(np.random.SeedSequence([seed, 3, i]).generate_state(1)[0]))
             for i, c in enumerate(cases + hard)]
    if info is not None:
        info.update(hard_info, build_seconds=time.perf_counter() - t0)
    return cases


# --------------------------------------------------------------------------------------------- #
# methods


def _plan_options(case: Case, budget: float, method: str) -> PlanOptions:
    common = dict(friction_coefficient=case.mu, cone_edges=CONE_EDGES, torque_scale="auto",
                  max_planning_time=budget, seed=case.seed)
    if method == "paper":
        return PlanOptions(search_method="paper", step_size=0.5, max_restarts=0, **common)
    return PlanOptions(search_method="adaptive", max_restarts=1_000_000, **common)


def run_planner(case: Case, budget: float, method: str) -> MethodRun:
    """Run ``paper`` or ``improved`` on a case, timing construction and plan.

    Parameters
    ----------
    case
        The case.
    budget
        Wall-clock seconds (the planner's ``max_planning_time``).
    method
        ``"paper"`` or ``"improved"``.

    Returns
    -------
    MethodRun
    """
    options = _plan_options(case, budget, method)
    t0 = time.perf_counter()
    result = GraspPlanner(case.obj, case.face_indices, options).plan()
    elapsed = time.perf_counter() - t0
    quality = float(result.timings.get("quality", 0.0))
    return MethodRun(method, result.success, elapsed - quality, float(result.epsilon),
                     np.asarray(result.contact_points, dtype=float), result.termination, result.iterations,
                     quality_time=quality)


def run_sampling(case: Case, budget: float) -> MethodRun:
    """Uniform random contact points on the case's faces until form closure or the budget.

    Parameters
    ----------
    case
        The case; its ``seed`` seeds the draws.
    budget
        Wall-clock seconds.

    Returns
    -------
    MethodRun
        ``work`` is the number of draws tested.
    """
    t0 = time.perf_counter()
    deadline = t0 + budget
    model = case.model()
    test = QualitativeTest()
    rng = np.random.default_rng(case.seed)
    draws = 0
    while True:
        points = random_points_on_faces(model.faces, rng)
        W = model.primitive_wrenches(points)
        draws += 1
        if test(W).form_closure:
            found = time.perf_counter()
            epsilon = ferrari_canny_epsilon(W)
            return MethodRun("sampling", True, found - t0, epsilon, points, Termination.FORM_CLOSURE, draws,
                             quality_time=time.perf_counter() - found)
        if time.perf_counter() >= deadline:
            return MethodRun("sampling", False, time.perf_counter() - t0, 0.0, points, Termination.TIME_LIMIT,
                             draws)


def independent_check(case: Case, points: np.ndarray) -> tuple[bool, float]:
    """Re-check a claimed form closure from the returned points alone.

    The points must lie on their faces (within ``1e-6 L``), the centred
    wrenches must have rank 6 and the positive-combination margin LP
    (SciPy, independent of the qualitative test) must be positive.

    Parameters
    ----------
    case
        The case the points were returned for.
    points
        ``(n, 3)`` contact points, in face order.

    Returns
    -------
    confirmed, margin
        Whether the check confirms form closure, and the margin (``-inf``
        for points of the wrong shape or off their faces).
    """
    pts = np.asarray(points, dtype=float)
    if pts.shape != (case.fingers, 3) or not np.all(np.isfinite(pts)):
        return False, float("-inf")
    tol = 1e-6 * case.obj.characteristic_length
    if any(case.obj.face(i).distance(p) > tol for i, p in zip(case.face_indices, pts)):
        return False, float("-inf")
    W = case.model().primitive_wrenches(pts)
    margin = positive_combination_margin(W)
    rank = np.linalg.matrix_rank(W - W.mean(axis=0))
    return bool(margin > 0.0 and rank == 6), margin


def check_run(case: Case, run: MethodRun) -> MethodRun:
    """Set ``run.refuted`` (and ``run.margin``) from :func:`independent_check`.

    Runs that report no form closure are not checked (never refuted).

    Returns
    -------
    MethodRun
        ``run``, updated in place.
    """
    if run.success:
        confirmed, margin = independent_check(case, run.points)
        run.refuted, run.margin = not confirmed, margin
    return run


def run_case(case: Case, budget: float) -> dict[str, MethodRun]:
    """All three methods on one case, each checked independently."""
    runs = {"paper": run_planner(case, budget, "paper"),
            "improved": run_planner(case, budget, "improved"),
            "sampling": run_sampling(case, budget)}
    return {name: check_run(case, run) for name, run in runs.items()}


# --------------------------------------------------------------------------------------------- #
# statistics


def _ms(values: Sequence[float], q: float) -> float | None:
    return float(np.percentile(values, q) * 1e3) if len(values) else None


def method_stats(runs: Sequence[MethodRun]) -> dict:
    """Success rate, median / p95 time (ms) and median epsilon of some runs of one method.

    Parameters
    ----------
    runs
        Runs of one method (any cases).

    Returns
    -------
    dict
        ``cases``, ``successes``, ``success_rate``, ``median_ms_success``,
        ``p95_ms_success``, ``median_ms_all``, ``p95_ms_all``,
        ``median_epsilon`` (of successes), ``refutations``; None where
        undefined.
    """
    ok = [r for r in runs if r.success]
    t_ok, t_all = [r.time for r in ok], [r.time for r in runs]
    return {"cases": len(runs), "successes": len(ok),
            "success_rate": len(ok) / len(runs) if runs else None,
            "median_ms_success": _ms(t_ok, 50), "p95_ms_success": _ms(t_ok, 95),
            "median_ms_all": _ms(t_all, 50), "p95_ms_all": _ms(t_all, 95),
            "median_epsilon": float(np.median([r.epsilon for r in ok])) if ok else None,
            "refutations": sum(r.refuted for r in runs)}


def summarize(cases: Sequence[Case], results: Sequence[dict[str, MethodRun]]) -> dict:
    """Per-method tables (overall and per kind), coverage, speed-up and refutations.

    Parameters
    ----------
    cases
        The cases.
    results
        ``results[i][method]`` is the run of ``method`` on ``cases[i]``.

    Returns
    -------
    dict
        ``tables[method][group]`` (group ``"all"`` or a kind) of
        :func:`method_stats`; ``coverage`` (fraction of the cases solved by
        any method that ``improved`` solved); ``speedup_both_solved`` and
        ``speedup_all`` (sampling's median time over improved's), the same
        per kind in ``speedup_by_kind`` and per range of the cases'
        random-FC fraction in ``by_random_fc_fraction``;
        ``improved_initial_grasp`` (cases whose eq.-14 grasp was already
        form closure);
        ``refutations`` per method; ``targets``.
    """
    groups = ["all"] + [k for k in KINDS if any(c.kind == k for c in cases)]
    tables = {m: {g: method_stats([r[m] for c, r in zip(cases, results) if g in ("all", c.kind)])
                  for g in groups} for m in METHOD_NAMES}
    any_solved = [r for r in results if any(run.success for run in r.values())]
    coverage = (sum(r["improved"].success for r in any_solved) / len(any_solved)) if any_solved else None
    both = [r for r in results if r["improved"].success and r["sampling"].success]
    speed_both, speed_all = _speedups(results)
    by_kind = {}
    for g in groups[1:]:
        of_kind = [r for c, r in zip(cases, results) if c.kind == g]
        by_kind[g] = dict(zip(("both_solved", "all"), _speedups(of_kind)))
    by_fraction = [_fraction_bin(cases, results, lo, hi) for lo, hi in zip(FRACTION_BINS, FRACTION_BINS[1:])]
    refutations = {m: tables[m]["all"]["refutations"] for m in METHOD_NAMES}
    targets = {"coverage_at_least_0.95": coverage is not None and coverage >= 0.95,
               "speedup_both_solved_at_least_10": speed_both is not None and speed_both >= 10.0,
               "speedup_all_at_least_10": speed_all is not None and speed_all >= 10.0,
               "no_refutations": not any(refutations.values())}
    return {"tables": tables, "solved_by_any": len(any_solved), "coverage": coverage,
            "both_solved": len(both), "speedup_both_solved": speed_both, "speedup_all": speed_all,
            "speedup_by_kind": by_kind, "by_random_fc_fraction": by_fraction,
            "improved_initial_grasp": sum(r["improved"].success and r["improved"].work == 0 for r in results),
            "refutations": refutations, "targets": targets}


def _fraction_bin(cases: Sequence[Case], results: Sequence[dict[str, MethodRun]], lo: float,
                  hi: float) -> dict:
    """Successes, median times and speed-ups of the cases whose random-FC fraction is in [lo, hi)."""
    runs = [r for c, r in zip(cases, results) if lo <= c.random_fc_fraction < hi]
    both, every = _speedups(runs)
    out = {"fraction_from": lo, "fraction_to": min(hi, 1.0), "cases": len(runs),
           "speedup_both_solved": both, "speedup_all": every}
    for m in ("improved", "sampling"):
        out[f"{m}_successes"] = sum(r[m].success for r in runs)
        out[f"{m}_median_ms_all"] = _ms([r[m].time for r in runs], 50)
    return out


def _speedups(results: Sequence[dict[str, MethodRun]]) -> tuple[float | None, float | None]:
    """Sampling's median time over improved's: on the cases both solved, and on all."""
    both = [r for r in results if r["improved"].success and r["sampling"].success]
    return (_ratio([r["sampling"].time for r in both], [r["improved"].time for r in both]),
            _ratio([r["sampling"].time for r in results], [r["improved"].time for r in results]))


def _ratio(numerator: Sequence[float], denominator: Sequence[float]) -> float | None:
    if not numerator or not denominator:
        return None
    bottom = float(np.median(denominator))
    return float(np.median(numerator)) / bottom if bottom > 0 else None


def misses(cases: Sequence[Case], results: Sequence[dict[str, MethodRun]]) -> list[dict]:
    """Cases another method solved but ``improved`` did not, with termination reasons."""
    out = []
    for case, r in zip(cases, results):
        if not r["improved"].success and any(run.success for run in r.values()):
            out.append({**case.describe(), **{f"{m}_termination": r[m].termination for m in METHOD_NAMES},
                        **{f"{m}_ms": r[m].time * 1e3 for m in METHOD_NAMES},
                        "improved_iterations": r["improved"].work, "sampling_draws": r["sampling"].work})
    return out


# --------------------------------------------------------------------------------------------- #
# the suite


def run_suite(budget: float = 1.0, seed: int = 0, quick: bool = False,
              progress: Callable[[str], None] | None = None) -> dict:
    """Build the cases, run the three methods on each and summarize.

    Parameters
    ----------
    budget
        Wall-clock seconds per method per case.
    seed
        Seed of the cases and of the methods' random draws.
    quick
        The handful of cases of ``build_cases(quick=True)``.
    progress
        Called with one line per case as it finishes.

    Returns
    -------
    dict
        JSON-ready: ``config``, ``build`` (hard-case search and time),
        ``summary`` (:func:`summarize`), ``misses`` (:func:`misses`),
        ``cases`` (description and per-method records), ``markdown`` (the
        README table) and ``seconds``.
    """
    t0 = time.perf_counter()
    info: dict = {}
    cases = build_cases(seed, quick=quick, info=info)
    if cases:  # warm-up outside the measurements (imports, first solver instances)
        run_case(cases[0], min(budget, 0.05))
    results = []
    for i, case in enumerate(cases):
        results.append(run_case(case, budget))
        if progress is not None:
            progress(_progress_line(i, len(cases), case, results[-1]))
    summary = summarize(cases, results)
    return {"config": {"budget": budget, "seed": seed, "quick": quick, "cone_edges": CONE_EDGES,
                       "torque_scale": "auto", "cases": len(cases)},
            "build": info, "summary": summary, "misses": misses(cases, results),
            "cases": [{**c.describe(), "methods": {m: r[m].to_dict() for m in METHOD_NAMES}}
                      for c, r in zip(cases, results)],
            "markdown": markdown_table(summary), "seconds": time.perf_counter() - t0}


def _progress_line(i: int, n: int, case: Case, runs: dict[str, MethodRun]) -> str:
    parts = [f"{m} {'ok' if r.success else '--'} {r.time * 1e3:7.1f} ms" for m, r in runs.items()]
    return f"[{i + 1:3d}/{n}] {case.name:28s} " + " | ".join(parts)


def _fmt(x, spec: str = ".1f") -> str:
    return "-" if x is None else format(x, spec)


def text_report(data: dict) -> str:
    """The human-readable report of :func:`run_suite`'s result.

    Parameters
    ----------
    data
        :func:`run_suite`'s result.

    Returns
    -------
    str
    """
    build, config = data["build"], data["config"]
    lines = [f"{config['cases']} cases, budget {config['budget']:g} s per method, seed {config['seed']}; "
             f"built in {build.get('build_seconds', 0):.1f} s, hard cases {build.get('hard_found')}/"
             f"{build.get('hard_target')} ({build.get('hard_candidates_examined')} candidates examined)", ""]
    lines += _table_lines(data["summary"]) + [""] + _summary_lines(data["summary"])
    lines += _miss_lines(data["misses"])
    return "\n".join(lines)


def _table_lines(s: dict) -> list[str]:
    header = (f"{'method':9s} {'group':11s} {'cases':>5s} {'succ':>5s} {'rate':>6s} {'med ok':>8s} "
              f"{'p95 ok':>8s} {'med all':>8s} {'p95 all':>8s} {'med eps':>9s} {'refut':>5s}")
    lines = [header, "-" * len(header)]
    for m in METHOD_NAMES:
        for g, t in s["tables"][m].items():
            lines.append(f"{m:9s} {g:11s} {t['cases']:5d} {t['successes']:5d} "
                         f"{_fmt(t['success_rate'], '.1%'):>6s} {_fmt(t['median_ms_success']):>8s} "
                         f"{_fmt(t['p95_ms_success']):>8s} {_fmt(t['median_ms_all']):>8s} "
                         f"{_fmt(t['p95_ms_all']):>8s} {_fmt(t['median_epsilon'], '.4f'):>9s} "
                         f"{t['refutations']:5d}")
    return lines + ["times in ms; 'ok' = over the method's successful cases, 'all' = over every case"]


def _summary_lines(s: dict) -> list[str]:
    lines = [f"coverage (improved / solved by any): {_fmt(s['coverage'], '.1%')} of {s['solved_by_any']}; "
             "improved's first (eq. 14) grasp was already form closure in "
             f"{s['improved_initial_grasp']} cases",
             f"speed-up sampling/improved median time: {_fmt(s['speedup_both_solved'], '.2f')}x "
             f"over the {s['both_solved']} cases both solved, {_fmt(s['speedup_all'], '.2f')}x over all",
             "  per kind (both solved / all): " + ", ".join(
                 f"{k} {_fmt(v['both_solved'], '.2f')}x / {_fmt(v['all'], '.2f')}x"
                 for k, v in s["speedup_by_kind"].items()),
             "  per random-FC fraction of the case (both solved / all):"]
    for b in s["by_random_fc_fraction"]:
        lines.append(f"    {b['fraction_from']:4.0%} to {b['fraction_to']:4.0%}: {b['cases']:3d} cases, "
                     "improved "
                     f"{b['improved_successes']} ok, median {_fmt(b['improved_median_ms_all'])} ms; sampling "
                     f"{b['sampling_successes']} ok, median {_fmt(b['sampling_median_ms_all'])} ms; speed-up "
                     f"{_fmt(b['speedup_both_solved'], '.2f')}x / {_fmt(b['speedup_all'], '.2f')}x")
    return lines + [f"refutations: {s['refutations']}",
                    "targets: " + ", ".join(f"{k} {'MET' if v else 'MISSED'}"
                                            for k, v in s["targets"].items())]


def _miss_lines(missed: list[dict]) -> list[str]:
    if not missed:
        return []
    return ["", "cases solved by another method but not by improved:"] + [
        f"  {m['name']}: improved {m['improved_termination']} after {m['improved_iterations']} it, "
        f"paper {m['paper_termination']}, sampling {m['sampling_termination']} ({m['sampling_draws']} draws, "
        f"{m['sampling_ms']:.1f} ms), random-FC fraction {m['random_fc_fraction']:.3%}" for m in missed]


def markdown_table(summary: dict) -> str:
    """The per-method, per-kind table in Markdown (for the README).

    Parameters
    ----------
    summary
        :func:`summarize`'s result.

    Returns
    -------
    str
    """
    rows = ["| method | cases | success | median ms (solved) | p95 ms (solved) | median ms (all) "
            "| p95 ms (all) | median epsilon | refuted |",
            "|---|---|---|---|---|---|---|---|---|"]
    for m in METHOD_NAMES:
        for g, t in summary["tables"][m].items():
            rows.append(f"| {m} ({g}) | {t['cases']} | {t['successes']} ({_fmt(t['success_rate'], '.0%')}) "
                        f"| {_fmt(t['median_ms_success'])} | {_fmt(t['p95_ms_success'])} "
                        f"| {_fmt(t['median_ms_all'])} | {_fmt(t['p95_ms_all'])} "
                        f"| {_fmt(t['median_epsilon'], '.4f')} | {t['refutations']} |")
    return "\n".join(rows)


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: run the suite, print the report and the Markdown table.

    Parameters
    ----------
    argv
        Arguments (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        0, or 1 when a method reported a form closure the independent check
        refuted.
    """
    parser = argparse.ArgumentParser(prog="python -m formclosure_ros.benchmarks.suite",
                                     description="Compare the paper's method, the improved method and "
                                                 "random sampling on seeded cases.")
    parser.add_argument("--budget", type=float, default=1.0, help="seconds per method per case (default 1)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the cases (default 0)")
    parser.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    parser.add_argument("--quick", action="store_true", help="a handful of cases only")
    args = parser.parse_args(argv)
    if not args.budget > 0:
        parser.error("--budget must be > 0")
    data = run_suite(args.budget, args.seed, args.quick,
                     progress=lambda line: print(line, file=sys.stderr, flush=True))
    print(text_report(data))
    print()
    print(data["markdown"])
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(data, fh, indent=1, default=_json_default)
    return 1 if any(data["summary"]["refutations"].values()) else 0


def _json_default(x):
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"not JSON serializable: {type(x).__name__}")


if __name__ == "__main__":
    sys.exit(main())
