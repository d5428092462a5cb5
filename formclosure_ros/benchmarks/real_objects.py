"""Real-object benchmark: automatic faces on the meshes a manipulation stack sends, every claim checked.

``python -m formclosure_ros.benchmarks.real_objects [--quick] [--json FILE]`` (also part of ``make
benchmark``).  The objects: curved primitives of hundreds to 20k triangles (cylinder, capsule, torus,
spheres), in metres and in millimetres; a dome whose largest faces all lie on a creased base; convex
decompositions made with CoACD (``test/meshes``, by ``tools/make_test_meshes.py``); a surface saved twice;
an open shell; the triangle soups of :mod:`formclosure_ros.benchmarks.soups` (a can of three surfaces, a
box of six overlapping quads, a mug with internal faces, flipped triangles, a decomposition touching at
1e-7).  Per object: loading with faces (the ``list_faces`` time); then, for 3, 4 and 5 fingers at mu 0.5
and 1.0, the automatic-face plan without the epsilon ascent (``ascent_patience`` 0: the search's first
grasps; :mod:`formclosure_ros.benchmarks.quality` measures the ascent) (success, solve time, epsilon),
every claimed grasp checked by
:func:`formclosure_ros.solver.verification.grasp_problems` (the margin LP on rebuilt wrenches, contacts on
the outer surface by winding numbers, against the model and against the file's own triangles, or a soup's
watertight original; contact distance), and uniform random sampling of contacts over the whole surface
(up to 2000 draws) as the baseline of coverage: the target is a verified grasp on at least 95% of the
cases where sampling finds one, median solve under 0.2 s, and no false claim.
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import numpy as np
import trimesh

from formclosure_ros.benchmarks.measure import benchmark_main
from formclosure_ros.benchmarks.soups import SOUPS
from formclosure_ros.common.budget import Budget
from formclosure_ros.common.options import PlanOptions
from formclosure_ros.geometry.mesh import load_object, object_from_mesh
from formclosure_ros.planning.request import plan_grasp
from formclosure_ros.planning.sampling import sample_face_sets
from formclosure_ros.solver.verification import grasp_problems

FINGERS = (3, 4, 5)
FRICTIONS = (0.5, 1.0)
BASELINE_DRAWS = 2000
TEST_MESHES = Path(__file__).resolve().parents[2] / "test" / "meshes"
#: The watertight original of each soup among :func:`objects`, by name: the truth its claims are checked
#: against.
ORIGINALS: dict[str, trimesh.Trimesh] = {}


def _dome() -> trimesh.Trimesh:
    t = np.linspace(0, np.pi / 2, 21)
    profile = np.vstack([[0, -0.003], [1.0, 0.0], np.column_stack([np.cos(t[1:]), np.sin(t[1:])])])
    profile[-1, 0] = 0.0
    return trimesh.creation.revolve(profile * 0.05, sections=32)


def _open_cylinder() -> trimesh.Trimesh:
    cylinder = trimesh.creation.cylinder(0.04, 0.12, sections=48)
    sides_and_bottom = cylinder.faces[cylinder.face_normals[:, 2] < 0.5]
    return trimesh.Trimesh(cylinder.vertices, sides_and_bottom, process=False)


def objects(quick: bool = False) -> list[tuple[str, object]]:
    """``(name, mesh or path)`` of the benchmark objects (the soups' originals are in :data:`ORIGINALS`)."""
    box = trimesh.creation.box(extents=(0.12, 0.08, 0.05))
    found = [
        ("cylinder, m, 256 triangles", trimesh.creation.cylinder(0.04, 0.12, sections=64)),
        ("capsule, mm, 2k triangles", trimesh.creation.capsule(100.0, 30.0, count=[32, 32])),
        ("torus, m, 2k triangles", trimesh.creation.torus(0.1, 0.03, major_sections=48, minor_sections=24)),
        ("sphere, m, 5k triangles", trimesh.creation.icosphere(4, radius=0.05)),
        ("dome on a creased base, m", _dome()),
        ("box saved twice, m", trimesh.util.concatenate([box, box.copy()])),
        ("open cylinder (no top), m", _open_cylinder()),
        ("torus, CoACD, 11 pieces (OBJ)", TEST_MESHES / "torus_coacd.obj"),
        ("bracket, CoACD, 3 pieces, mm (STL soup)", TEST_MESHES / "bracket_coacd.stl"),
    ]
    for name, make in SOUPS.items():
        soup, ORIGINALS[f"soup: {name}"] = make()
        found.append((f"soup: {name}", soup))
    if not quick:
        found.append(("sphere, mm, 20k triangles", trimesh.creation.icosphere(5, radius=50.0)))
    return found


def load(name, source):
    """The object, its load time, and the triangles of the truth (for checks against them): a soup's
    watertight original, else the file's own triangles where they are closed."""
    t0 = time.perf_counter()
    obj = load_object(source) if isinstance(source, Path) else object_from_mesh(source)
    elapsed = time.perf_counter() - t0
    if name in ORIGINALS:
        return obj, elapsed, (np.asarray(ORIGINALS[name].vertices, dtype=float),
                              np.asarray(ORIGINALS[name].faces))
    raw = trimesh.load(source, force="mesh", process=False) if isinstance(source, Path) else source
    if not obj.report.watertight:
        return obj, elapsed, None
    return obj, elapsed, (np.asarray(raw.vertices, dtype=float), np.asarray(raw.faces))


def run(quick: bool = False, seed: int = 0) -> dict:
    """Run every object and case; returns the rows and the summary."""
    rows, loads = [], []
    for name, source in objects(quick):
        obj, load_s, original = load(name, source)
        loads.append({"object": name, "triangles": obj.report.triangles_in_file, "faces": len(obj.faces),
                      "surface": obj.report.summary(), "load_and_faces_s": load_s})
        for fingers in FINGERS:
            for mu in FRICTIONS:
                # the search's first grasps (no epsilon ascent): the quality benchmark measures the ascent
                options = PlanOptions(friction_coefficient=mu, finger_count=fingers, seed=seed,
                                      ascent_patience=0)
                t0 = time.perf_counter()
                result = plan_grasp(obj, options=options)
                solve = time.perf_counter() - t0
                problems = grasp_problems(obj, result, options, original)
                baseline = sample_face_sets(obj, fingers, options, np.random.default_rng(seed + 1),
                                            Budget(30.0), max_draws=BASELINE_DRAWS, wanted=1)
                rows.append({"object": name, "fingers": fingers, "mu": mu, "status": str(result.status),
                             "solve_s": solve, "epsilon": float(result.epsilon),
                             "verified": result.success and not problems, "problems": problems,
                             "sampling_found": bool(baseline.sets), "sampling_draws": baseline.draws})
    return {"objects": loads, "cases": rows, "summary": summary(rows)}


def summary(rows: list[dict]) -> dict:
    findable = [r for r in rows if r["sampling_found"]]
    covered = [r for r in findable if r["verified"]]
    return {
        "cases": len(rows),
        "sampling_finds_one": len(findable),
        "verified_where_sampling_finds_one": len(covered),
        "coverage": len(covered) / len(findable) if findable else float("nan"),
        "verified_overall": sum(r["verified"] for r in rows),
        "false_claims": sum(1 for r in rows if r["status"] == "form_closure" and r["problems"]),
        "median_solve_s": statistics.median(r["solve_s"] for r in rows),
        "p95_solve_s": float(np.percentile([r["solve_s"] for r in rows], 95)),
    }


def text_report(results: dict) -> str:
    lines = ["Real objects: automatic faces at 3/4/5 fingers, mu 0.5/1.0, every claim checked independently",
             f"{'object':50s}{'tri':>7s}{'faces':>7s}{'load':>8s}   solved/6   median ms   median eps"]
    for obj in results["objects"]:
        cases = [r for r in results["cases"] if r["object"] == obj["object"]]
        solved = sum(r["verified"] for r in cases)
        eps = [r["epsilon"] for r in cases if r["verified"]]
        lines.append(f"{obj['object']:50s}{obj['triangles']:>7d}{obj['faces']:>7d}"
                     f"{obj['load_and_faces_s']:>7.2f}s   {solved:>4d}/{len(cases)}"
                     f"   {1e3 * statistics.median(r['solve_s'] for r in cases):>9.1f}"
                     f"   {statistics.median(eps) if eps else float('nan'):>10.4f}")
    s = results["summary"]
    lines.append(f"coverage: {s['verified_where_sampling_finds_one']}/{s['sampling_finds_one']} of the cases "
                 f"where uniform sampling ({BASELINE_DRAWS} draws) finds a grasp "
                 f"({100 * s['coverage']:.1f}%); "
                 f"{s['verified_overall']}/{s['cases']} verified overall; false claims: {s['false_claims']}; "
                 f"solve median {1e3 * s['median_solve_s']:.0f} ms, p95 {1e3 * s['p95_solve_s']:.0f} ms")
    for r in results["cases"]:
        if r["problems"]:
            lines.append(f"  FALSE CLAIM {r['object']} {r['fingers']} fingers mu {r['mu']}: {r['problems']}")
    return "\n".join(lines)


def main(argv=None) -> int:
    return benchmark_main("formclosure_ros.benchmarks.real_objects", __doc__,
                          "without the 20k-triangle sphere", run, text_report, argv)


if __name__ == "__main__":
    sys.exit(main())
