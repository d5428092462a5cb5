"""Quality benchmark: best epsilon against time, beside uniform sampling over the surface.

``python -m formclosure_ros.benchmarks.quality [--quick] [--json FILE]`` (also part of ``make
benchmark``).  On the real-object set of :mod:`formclosure_ros.benchmarks.real_objects` (curved
primitives in metres and millimetres, a dome on a creased base, CoACD decompositions, a doubled box, an
open shell, triangle soups), 4 fingers at mu 0.5, default options otherwise:

* the planner with automatic faces at ``max_planning_time`` 0.1, 0.3, 1 and 5 s (5 s is the default);
* uniform random sampling of contacts over the whole surface (each finger by area over every face,
  distinct faces, ``min_contact_distance`` apart, Liu's test, epsilon of every form-closure draw) for
  30 s, its best epsilon read at the same times and at 30 s.

Every grasp the planner returns is checked independently: form closure and contacts on the surface
(:func:`~formclosure_ros.solver.verification.grasp_problems`), form closure under every adjacent
triangle's normal (:func:`~formclosure_ros.solver.verification.normal_problems`), and its epsilon
recomputed from rebuilt wrenches with qhull's default options (no subsets, no ``Q0``) agreeing with the
planner's.  The targets: at 1 s, best epsilon at least 1.0x the 30 s sampler's (geometric mean) and 0.8x
on every object; non-decreasing in the time limit; at 5 s at least 1.2x; no false claim.  ``--quick``
leaves the 20k-triangle sphere out and samples for 10 s instead of 30 s.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time

import numpy as np
from scipy.spatial import ConvexHull

from formclosure_ros.benchmarks.measure import benchmark_main
from formclosure_ros.benchmarks.real_objects import load, objects
from formclosure_ros.common.options import PlanOptions
from formclosure_ros.planning.request import plan_grasp
from formclosure_ros.planning.sampling import SurfaceSampler
from formclosure_ros.solver.closure import shared_test
from formclosure_ros.solver.quality import ferrari_canny_epsilon
from formclosure_ros.solver.verification import grasp_problems, normal_problems
from formclosure_ros.solver.wrenches import ContactWrenchModel

LIMITS = (0.1, 0.3, 1.0, 5.0)
SAMPLING_SECONDS = 30.0
FINGERS, MU = 4, 0.5


def uniform_sampling(obj, options: PlanOptions, seconds: float, marks, seed: int = 1) -> dict[float, float]:
    """Best epsilon of uniform random grasps over the surface after each of ``marks`` seconds (and
    ``seconds``)."""
    sampler = SurfaceSampler(obj, options)
    test = shared_test(options.boundary_tol)
    rng = np.random.default_rng(seed)
    best, found = 0.0, {}
    pending = sorted({*marks, seconds})
    t0 = time.perf_counter()
    while pending:
        faces, points = sampler.draw(rng, 100, FINGERS)
        for W in sampler.wrenches(faces, points):
            if test(W).form_closure:
                best = max(best, ferrari_canny_epsilon(W))
        elapsed = time.perf_counter() - t0
        while pending and elapsed >= pending[0]:
            found[pending.pop(0)] = best
    return found


def independent_epsilon(obj, face_indices, points, options: PlanOptions) -> float:
    """Epsilon from rebuilt wrenches and qhull's default hull (the smallest facet offset)."""
    model = ContactWrenchModel([obj.face(int(i)) for i in face_indices], options.friction_coefficient,
                               options.cone_edges, obj.center_of_mass,
                               options.torque_scale_for(obj.characteristic_length))
    hull = ConvexHull(model.primitive_wrenches(np.asarray(points)))
    return float(max(-hull.equations[:, -1].max(), 0.0))


def run(quick: bool = False, seed: int = 0) -> dict:
    seconds = 10.0 if quick else SAMPLING_SECONDS
    rows = []
    for name, source in objects(quick):
        obj, _, _ = load(name, source)
        row = {"object": name, "planner": {}, "plan_s": {}, "problems": [], "epsilon_disagreement": 0.0}
        for limit in LIMITS:
            options = PlanOptions(friction_coefficient=MU, finger_count=FINGERS, seed=seed,
                                  max_planning_time=limit)
            t0 = time.perf_counter()
            result = plan_grasp(obj, options=options)
            row["plan_s"][limit] = time.perf_counter() - t0
            row["planner"][limit] = float(result.epsilon) if result.success else 0.0
            for g in result.grasps:
                problems = grasp_problems(obj, _as_result(result, g), options) + \
                    normal_problems(obj, g.face_indices, g.contact_points, options)
                row["problems"] += [f"{limit} s: {p}" for p in problems]
                other = independent_epsilon(obj, g.face_indices, g.contact_points, options)
                row["epsilon_disagreement"] = max(row["epsilon_disagreement"], abs(other - g.epsilon))
        options = PlanOptions(friction_coefficient=MU, finger_count=FINGERS, seed=seed)
        row["sampling"] = uniform_sampling(obj, options, seconds, LIMITS, seed + 1)
        rows.append(row)
    return {"sampling_seconds": seconds, "rows": rows, "summary": summary(rows, seconds)}


def _as_result(result, grasp):
    return dataclasses.replace(result, face_indices=grasp.face_indices, contact_points=grasp.contact_points)


def _decreasing(values: list[float]) -> bool:
    return any(b < a * (1 - 1e-9) for a, b in zip(values, values[1:]))


def _geomean(values) -> float:
    """The geometric mean (0 when any value is: an object without a grasp in time counts)."""
    values = list(values)
    if not values:
        return float("nan")
    if min(values) <= 0:
        return 0.0
    return math.exp(sum(math.log(v) for v in values) / len(values))


def summary(rows: list[dict], seconds: float) -> dict:
    ratios = {limit: [r["planner"][limit] / r["sampling"][seconds] for r in rows
                      if r["sampling"][seconds] > 0] for limit in LIMITS}
    same = {limit: [r["planner"][limit] / r["sampling"][limit] for r in rows if r["sampling"][limit] > 0]
            for limit in LIMITS}
    decreasing = [r["object"] for r in rows if _decreasing([r["planner"][t] for t in LIMITS])]
    return {
        "vs_long_sampling_geomean": {t: _geomean(v) for t, v in ratios.items()},
        "vs_long_sampling_min": {t: min(v, default=float("nan")) for t, v in ratios.items()},
        "vs_same_time_sampling_geomean": {t: _geomean(v) for t, v in same.items()},
        "not_non_decreasing": decreasing,
        "false_claims": sum(len(r["problems"]) for r in rows),
        "largest_epsilon_disagreement": max(r["epsilon_disagreement"] for r in rows),
    }


def text_report(results: dict) -> str:
    seconds = results["sampling_seconds"]
    head = "".join(f"{f'{t:g} s':>8s}" for t in LIMITS)
    lines = [f"Best epsilon against time (4 fingers, mu {MU}), the planner beside uniform sampling",
             f"{'object':46s}{head}  |{head}{f'{seconds:g} s':>8s}   plan/samp@{seconds:g}s at 1 s, 5 s"]
    for r in results["rows"]:
        long = r["sampling"][seconds]
        planner = "".join(f"{r['planner'][t]:8.4f}" for t in LIMITS)
        sampled = "".join(f"{r['sampling'][t]:8.4f}" for t in LIMITS)
        ratio = " ".join(f"{r['planner'][t] / long:.3f}" if long > 0 else "  -  " for t in (1.0, 5.0))
        lines.append(f"{r['object'][:45]:46s}{planner}  |{sampled}{long:8.4f}   {ratio}")
    s = results["summary"]
    for t in LIMITS:
        lines.append(f"at {t:g} s: {s['vs_long_sampling_geomean'][t]:.3f}x the {seconds:g} s sampler "
                     f"(geometric mean; lowest {s['vs_long_sampling_min'][t]:.3f}), "
                     f"{s['vs_same_time_sampling_geomean'][t]:.3f}x the sampler given the same time")
    lines.append(f"not non-decreasing in the time limit: {s['not_non_decreasing'] or 'none'}; false claims: "
                 f"{s['false_claims']}; largest epsilon disagreement with qhull's default hull: "
                 f"{s['largest_epsilon_disagreement']:.2g}")
    for r in results["rows"]:
        for p in r["problems"]:
            lines.append(f"  FALSE CLAIM {r['object']}: {p}")
    return "\n".join(lines)


def main(argv=None) -> int:
    return benchmark_main("formclosure_ros.benchmarks.quality", __doc__,
                          "without the 20k-triangle sphere, sampling for 10 s", run, text_report, argv)


if __name__ == "__main__":
    sys.exit(main())
