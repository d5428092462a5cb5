"""Grasps a robot can execute: the real-object set resting in its most stable pose, a round fingertip
coming in along the normal, every claim checked independently.

``python -m formclosure_ros.benchmarks.scenes [--quick] [--json FILE]`` (also part of ``make
benchmark``).  The setting is issue 20's:

* the objects of :mod:`formclosure_ros.benchmarks.real_objects`, each on a plane in its most stable
  resting pose (:func:`formclosure_ros.scene.resting.resting_support`);
* a fingertip of radius 5% of the object's characteristic length, with an approach of 30%;
* 3 and 4 fingers, at mu 0.5 and 1.0.

For each case it plans with the scene and measures:

* **false claims.** A returned grasp counts as one when the independent check finds a problem:
  :func:`formclosure_ros.solver.verification.fingertip_problems` (trimesh's distances: a contact within
  1% of the size of the support, a fingertip into the object or below the support, an approach through
  either) or the closure check (:func:`~formclosure_ros.solver.verification.contact_problems`).
* **coverage.** The baseline is uniform sampling of admissible contacts (up to 2000 draws, each contact
  checked exactly). Coverage is the share of the cases where that sampling finds a form-closure grasp
  in which the planner returns a verified one; the target is at least 95%.
* **time.** The median solve; the target is at most 0.2 s for meshes up to 10k triangles.

Without a scene, the answers are today's: see ``tools/compare_plans.py``.
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import numpy as np

from formclosure_ros.benchmarks.measure import benchmark_main
from formclosure_ros.benchmarks.real_objects import objects
from formclosure_ros.common.budget import Budget
from formclosure_ros.common.exceptions import InvalidInputError
from formclosure_ros.common.options import PlanOptions
from formclosure_ros.geometry.mesh import load_object, object_from_mesh
from formclosure_ros.planning.request import plan_grasp
from formclosure_ros.planning.sampling import sample_face_sets
from formclosure_ros.scene.admissible import admissible_object
from formclosure_ros.scene.fingertip import Fingertip, support_clearance
from formclosure_ros.scene.model import Scene
from formclosure_ros.scene.resting import resting_support
from formclosure_ros.solver.verification import contact_problems, fingertip_problems

FINGERS = (3, 4)
FRICTIONS = (0.5, 1.0)
RADIUS, APPROACH = 0.05, 0.30   # of the characteristic length
BASELINE_DRAWS = 2000


def run(quick: bool = False, seed: int = 0, only: tuple[str, ...] | None = None) -> dict:
    """Every object (or those named in ``only``) and case; the rows and the summary."""
    rows = []
    for name, source in objects(quick):
        if only is not None and name not in only:
            continue
        obj = load_object(source) if isinstance(source, Path) else object_from_mesh(source)
        length = obj.characteristic_length
        try:
            plane, _, probability = resting_support(obj)
        except InvalidInputError as exc:
            rows.append({"object": name, "error": str(exc)})
            continue
        scene = Scene().with_support(plane)
        for fingers in FINGERS:
            for mu in FRICTIONS:
                options = PlanOptions(friction_coefficient=mu, finger_count=fingers, seed=seed, max_grasps=3,
                                      fingertip_radius=RADIUS * length, approach_distance=APPROACH * length)
                support = support_clearance(options.min_clearance, length)
                t0 = time.perf_counter()
                result = plan_grasp(obj, options=options, scene=scene)
                solve = time.perf_counter() - t0
                false = sum(bool(contact_problems(obj, g.face_indices, g.contact_points, result.torque_scale,
                                                  options) or
                                 fingertip_problems(obj, g.face_indices, g.contact_points, options, scene,
                                                    support))
                            for g in result.grasps)
                view = admissible_object(obj, Fingertip.of(options), scene)
                baseline = sample_face_sets(view, fingers, options, np.random.default_rng(seed + 1),
                                            Budget(30.0), max_draws=BASELINE_DRAWS, wanted=1)
                rows.append({"object": name, "error": None, "triangles": len(obj.mesh.faces),
                             "resting_probability": probability, "fingers": fingers, "mu": mu,
                             "status": str(result.status), "solve_s": solve, "grasps": len(result.grasps),
                             "false_claims": false, "verified": result.success and false == 0,
                             "epsilon": float(result.epsilon), "sampling_found": bool(baseline.sets)})
    return {"cases": rows, "summary": summary(rows)}


def summary(rows: list[dict]) -> dict:
    cases = [r for r in rows if not r["error"]]
    findable = [r for r in cases if r["sampling_found"]]
    small = [r["solve_s"] for r in cases if r["triangles"] <= 10_000]
    return {
        "cases": len(cases), "refused_objects": sum(1 for r in rows if r["error"]),
        "grasps": sum(r["grasps"] for r in cases), "false_claims": sum(r["false_claims"] for r in cases),
        "sampling_finds_one": len(findable),
        "verified_where_sampling_finds_one": sum(r["verified"] for r in findable),
        "coverage": (sum(r["verified"] for r in findable) / len(findable)) if findable else float("nan"),
        "median_solve_s": statistics.median(small) if small else float("nan"),
    }


def text_report(results: dict) -> str:
    lines = [f"Objects resting in their most stable pose; fingertip radius {RADIUS:g} and approach "
             f"{APPROACH:g} of the size; 3/4 fingers, mu 0.5/1.0",
             f"{'object':50s}{'tri':>7s}   verified/4   grasps   false   median ms   sampling finds"]
    names = list(dict.fromkeys(r["object"] for r in results["cases"]))
    for name in names:
        cases = [r for r in results["cases"] if r["object"] == name]
        if cases[0]["error"]:
            lines.append(f"{name:50s}  REFUSED: {cases[0]['error'][:80]}")
            continue
        lines.append(f"{name:50s}{cases[0]['triangles']:>7d}   {sum(r['verified'] for r in cases):>5d}/"
                     f"{len(cases)}   {sum(r['grasps'] for r in cases):>6d}   "
                     f"{sum(r['false_claims'] for r in cases):>5d}"
                     f"   {1e3 * statistics.median(r['solve_s'] for r in cases):>9.1f}"
                     f"   {sum(r['sampling_found'] for r in cases):>6d}/{len(cases)}")
    s = results["summary"]
    lines.append(f"false claims: {s['false_claims']} of {s['grasps']} grasps; coverage "
                 f"{s['verified_where_sampling_finds_one']}/{s['sampling_finds_one']} of the cases where "
                 f"uniform sampling of admissible contacts finds a grasp ({100 * s['coverage']:.1f}%, "
                 f"target >= 95%); median solve {1e3 * s['median_solve_s']:.0f} ms (target <= 200 ms, "
                 f"meshes up to 10k triangles)")
    return "\n".join(lines)


def main(argv=None) -> int:
    return benchmark_main("formclosure_ros.benchmarks.scenes", __doc__, "without the 20k-triangle sphere",
                          run, text_report, argv)


if __name__ == "__main__":
    sys.exit(main())
