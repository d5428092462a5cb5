"""Benchmark: ``python -m formclosure_ros.benchmarks.benchmark [--quick] [--json FILE] [--no-suite]``
(also ``--no-real``, ``--no-catalogue``, ``--no-targets``).

Prints, and writes as JSON (default ``benchmark_results.json``):

* Example 1 beside the paper's Table 1 (both approaches, both search methods);
* where the time of one plan goes (setup, eq. 14, LP, QP);
* one search iteration with N = 32 wrenches;
* cost against the number of fingers (3 to 8) and of cone edges (4 to 32);
* mesh size up to about 100k triangles: loading and face extraction, the
  solve on a fixed face set, and the peak resident memory of a process that
  loads the largest mesh and plans on it;
* the comparison suite of :mod:`formclosure_ros.benchmarks.suite` (paper's
  method, improved method, uniform random sampling);
* then the soups, scenes, quality and hand benchmarks (:mod:`formclosure_ros.benchmarks.hands`).

Times are medians over repeated runs, measured after the mesh is loaded
unless stated otherwise.  This is a benchmark, not a test: it asserts
nothing.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import trimesh

from formclosure_ros.benchmarks.measure import (EXAMPLE1_OPTIONS, PAPER_FACES, PAPER_RANDOM_START,
                                                example1_mesh, median_ms, median_plan_ms, paper_faces)
from formclosure_ros.common.options import PlanOptions
from formclosure_ros.geometry.mesh import GraspObject, load_object, object_from_mesh
from formclosure_ros.planning.auto_faces import rank_face_sets
from formclosure_ros.solver.planner import GraspPlanner

PAPER_TABLE1 = {"approach1": {"time_s": 3.89, "iterations": 7},
                "approach2": {"time_s": 0.21, "iterations": 1}}


def example1(obj: GraspObject, repeats: int) -> dict:
    """Example 1: the paper's Table 1 beside ours (planner construction included)."""
    rows = {}
    for method in ("paper", "adaptive"):
        options = PlanOptions.preset("paper", search_method=method)
        for approach, start in (("approach1", PAPER_RANDOM_START), ("approach2", None)):
            m = median_plan_ms(lambda: GraspPlanner(obj, PAPER_FACES, options).plan(start), repeats)
            result = m.pop("result")
            rows[f"{method}/{approach}"] = {
                "method": method, "approach": approach, **m,
                "iterations": result.iterations, "qp_solves": result.qp_solves,
                "form_closure": result.success,
                "timings_ms": {k: 1e3 * v for k, v in result.timings.items()},
            }
    return {"paper_table1": PAPER_TABLE1, "ours": rows}


def one_iteration(obj: GraspObject, repeats: int) -> dict:
    """One search iteration (step QP, projection, wrenches, LP) with N = 4 x 8 = 32 wrenches."""
    planner = GraspPlanner(obj, PAPER_FACES, EXAMPLE1_OPTIONS)
    points = planner.check_initial_points(PAPER_RANDOM_START)
    test = planner.test(planner.model.primitive_wrenches(points))

    def step():
        sol = planner.step_qp.solve(points, test.direction, 0.5)
        new = planner.snap(sol.points)
        return planner.test(planner.model.primitive_wrenches(new))

    parts = {
        "qp_ms": median_ms(lambda: planner.step_qp.solve(points, test.direction, 0.5), repeats)[0],
        "lp_ms": median_ms(lambda: planner.test(planner.model.primitive_wrenches(points)), repeats)[0],
        "snap_ms": median_ms(lambda: planner.snap(points), repeats)[0],
    }
    return {"n_wrenches": planner.model.n_wrenches, "iteration_ms": median_ms(step, repeats)[0], **parts}


def fingers_and_edges(obj: GraspObject, repeats: int) -> dict:
    """Cost against the number of fingers (random polyhedron) and of cone edges (Example 1)."""
    rng = np.random.default_rng(0)
    poly = object_from_mesh(trimesh.convex.convex_hull(rng.normal(size=(60, 3))))
    fingers = []
    for n in range(3, 9):
        faces = list(rank_face_sets(poly, n, max_candidate_faces=10)[0])
        options = PlanOptions(friction_coefficient=0.5, torque_scale="auto", max_restarts=4)
        m = median_plan_ms(lambda: GraspPlanner(poly, faces, options).plan(), repeats)
        result = m.pop("result")
        per_iter = 1e3 * result.timings.get("search", 0.0) / max(result.iterations, 1)
        fingers.append({"fingers": n, **m, "iterations": result.iterations,
                        "form_closure": result.success, "search_ms_per_iteration": per_iter})
    edges = []
    for m in (4, 8, 16, 32):
        options = dataclasses.replace(EXAMPLE1_OPTIONS, cone_edges=m)
        t = median_plan_ms(lambda: GraspPlanner(obj, PAPER_FACES, options).plan(PAPER_RANDOM_START), repeats)
        result = t.pop("result")
        edges.append({"cone_edges": m, "n_wrenches": 4 * m, **t, "iterations": result.iterations,
                      "form_closure": result.success})
    return {"fingers": fingers, "cone_edges": edges}


def gridded_cube(n: int, half: float = 2.0) -> trimesh.Trimesh:
    """The cube of Example 1 with each face cut into an ``n x n`` grid: ``12 n^2`` triangles."""
    g = np.linspace(-half, half, n + 1)
    a, b = np.meshgrid(g, g, indexing="ij")
    quads = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    q0, q1, q2, q3 = quads[:-1, :-1], quads[1:, :-1], quads[1:, 1:], quads[:-1, 1:]
    tris = np.concatenate([np.stack([q0, q1, q2], -1).reshape(-1, 3),
                           np.stack([q0, q2, q3], -1).reshape(-1, 3)])
    vertices, faces = [], []
    for axis in range(3):
        for sign in (1.0, -1.0):
            v = np.zeros((a.size, 3))
            u, w = (axis + 1) % 3, (axis + 2) % 3
            v[:, axis], v[:, u], v[:, w] = sign * half, a.ravel(), b.ravel()
            t = tris if sign > 0 else tris[:, ::-1]  # outward winding
            faces.append(t + sum(len(x) for x in vertices))
            vertices.append(v)
    return trimesh.Trimesh(np.vstack(vertices), np.vstack(faces), process=True)


def mesh_sizes(repeats: int, largest: int) -> dict:
    """Loading + face extraction against mesh size, and the solve on the paper's four faces.

    ``largest`` is the grid size of the largest mesh (91: 99,372 triangles).
    """
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in sorted({1, 9, 29, largest}):
            mesh = gridded_cube(n)
            path = Path(tmp) / f"box_{len(mesh.faces)}.stl"
            mesh.export(path)
            load_ms, obj = median_ms(lambda: load_object(path), max(1, repeats // 4))
            faces = paper_faces(obj)
            solve_ms, result = median_ms(
                lambda: GraspPlanner(obj, faces, EXAMPLE1_OPTIONS).plan(PAPER_RANDOM_START), repeats)
            rows.append({"triangles": len(mesh.faces), "faces": len(obj.faces), "load_and_faces_ms": load_ms,
                         "solve_ms": solve_ms, "iterations": result.iterations,
                         "form_closure": result.success})
        memory = _peak_memory(path)
    return {"rows": rows, "peak_memory": memory}


def _peak_memory(path: Path) -> dict:
    """Peak RSS of a fresh process that imports the solver, loads ``path`` and plans on it."""
    code = (
        "import resource, sys, json\n"
        "from formclosure_ros.benchmarks.measure import paper_faces, EXAMPLE1_OPTIONS, \\\n"
        "    PAPER_RANDOM_START\n"
        "from formclosure_ros.geometry.mesh import load_object\n"
        "from formclosure_ros.solver.planner import GraspPlanner\n"
        "obj = load_object(sys.argv[1])\n"
        "r = GraspPlanner(obj, paper_faces(obj), EXAMPLE1_OPTIONS).plan(PAPER_RANDOM_START)\n"
        "print(json.dumps({'peak_rss_mb': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,"
        " 'triangles': len(obj.mesh.faces), 'form_closure': r.success}))\n"
    )
    out = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _print_report(results: dict) -> None:
    ex = results["example1"]
    print("Example 1 (cube, faces x=+2, y=+2, z=+2, y=-2, mu 0.1, 8 edges) beside the paper's Table 1")
    print(f"{'':28s}{'wall':>12s}{'solve':>10s}{'epsilon':>10s}{'iterations':>12s}{'QP solves':>11s}")
    labels = (("approach1", "Approach 1 (random start)"), ("approach2", "Approach 2 (good start)"))
    for approach, label in labels:
        paper = ex["paper_table1"][approach]
        print(f"  paper, {label:20s}{paper['time_s'] * 1e3:>10.0f}ms{'':>20s}{paper['iterations']:>12d}")
        for method in ("paper", "adaptive"):
            row = ex["ours"][f"{method}/{approach}"]
            print(f"  ours {method:8s}{'':15s}{row['wall_ms']:>10.2f}ms{row['solve_ms']:>8.2f}ms"
                  f"{row['quality_ms']:>8.2f}ms{row['iterations']:>12d}{row['qp_solves']:>11d}")
    print("  (wall: planner construction + plan + epsilon; solve: the result's timings['solve'], epsilon "
          "excluded;\n   paper: Matlab on a Sun SPARC5, its Approach 2 counts the initial QP as one "
          "iteration)")
    it = results["one_iteration"]
    print(f"\nOne iteration, N = {it['n_wrenches']} wrenches: {it['iteration_ms']:.3f} ms "
          f"(QP {it['qp_ms']:.3f}, LP + wrenches {it['lp_ms']:.3f}, projection {it['snap_ms']:.3f})")
    fe = results["fingers_and_edges"]
    print("\nFingers (random polyhedron, mu 0.5, auto torque scale, good start + restarts):")
    for row in fe["fingers"]:
        print(f"  {row['fingers']} fingers: wall {row['wall_ms']:8.2f} ms (solve {row['solve_ms']:7.2f}, "
              f"epsilon {row['quality_ms']:7.2f}), {row['iterations']} iterations, "
              f"form closure {row['form_closure']}")
    print("Cone edges (Example 1, random start, adaptive):")
    for row in fe["cone_edges"]:
        print(f"  m = {row['cone_edges']:2d} (N = {row['n_wrenches']:3d}): wall {row['wall_ms']:8.2f} ms "
              f"(solve {row['solve_ms']:7.2f}, epsilon {row['quality_ms']:7.2f}), "
              f"{row['iterations']} iterations, form closure {row['form_closure']}")
    ms = results["mesh_sizes"]
    print("\nMesh size (subdivided cube saved as STL; solve on the paper's faces from its random start):")
    for row in ms["rows"]:
        print(f"  {row['triangles']:7d} triangles, {row['faces']} faces: load + faces "
              f"{row['load_and_faces_ms']:9.1f} ms, solve {row['solve_ms']:7.2f} ms")
    mem = ms["peak_memory"]
    print(f"  peak RSS of a process loading {mem['triangles']} triangles and planning: "
          f"{mem['peak_rss_mb']:.0f} MB")
    if "suite" in results:
        from formclosure_ros.benchmarks.suite import text_report
        print()
        print(text_report(results["suite"]))
    if "real_objects" in results:
        from formclosure_ros.benchmarks import real_objects
        print()
        print(real_objects.text_report(results["real_objects"]))


def main(argv=None) -> int:
    """Run the benchmark; print the tables and write them as JSON."""
    parser = argparse.ArgumentParser(prog="python -m formclosure_ros.benchmarks.benchmark",
                                     description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats, smaller meshes, quick suite")
    parser.add_argument("--no-suite", action="store_true", help="skip the method comparison suite")
    parser.add_argument("--no-real", action="store_true", help="skip the real-object benchmark")
    parser.add_argument("--json", default="benchmark_results.json", help="output file")
    parser.add_argument("--mesh", type=Path, help="Example 1 cube (default: the installed one)")
    parser.add_argument("--no-targets", action="store_true",
                        help="skip the performance-target table (benchmarks/targets.py)")
    parser.add_argument("--no-catalogue", action="store_true",
                        help="skip the grasp catalogue on Dask (benchmarks/catalogue_benchmark.py)")
    parser.add_argument("--no-pieces", action="store_true",
                        help="skip the meshes of many pieces (benchmarks/pieces_benchmark.py)")
    args = parser.parse_args(argv)
    cube_path = args.mesh or example1_mesh()
    obj = load_object(cube_path)
    repeats = 5 if args.quick else 31
    results = {
        "machine": {"python": sys.version.split()[0], "platform": sys.platform},
        "example1": example1(obj, repeats),
        "one_iteration": one_iteration(obj, repeats * 10),
        "fingers_and_edges": fingers_and_edges(obj, max(3, repeats // 3)),
        "mesh_sizes": mesh_sizes(max(3, repeats // 3), 40 if args.quick else 91),
    }
    if not args.no_suite:
        from formclosure_ros.benchmarks.suite import run_suite
        results["suite"] = run_suite(quick=args.quick)
    if not args.no_real:
        from formclosure_ros.benchmarks.real_objects import run
        results["real_objects"] = run(quick=args.quick)
    if not args.no_catalogue:
        from formclosure_ros.benchmarks import catalogue_benchmark
        quick = args.quick
        results["catalogue"] = catalogue_benchmark.measure(12 if quick else 24, 50 if quick else 200)
    if not args.no_targets:
        from formclosure_ros.benchmarks import targets
        results["targets"] = targets.measure(str(cube_path), quick=args.quick,
                                             suite=results.get("suite", {}).get("summary"))
    _print_report(results)
    if "catalogue" in results:
        catalogue_benchmark.print_report(results["catalogue"])
    if "targets" in results:
        targets.print_table(results["targets"])
    if not args.no_pieces:
        from formclosure_ros.benchmarks import pieces_benchmark
        print("\nMeshes of many separate pieces (benchmarks/pieces_benchmark.py)")
        pieces_benchmark.main(["--quick"] if args.quick else [])
    from formclosure_ros.benchmarks import hands, quality, scenes, soups
    print("\nTriangle soups of several surfaces (benchmarks/soups.py)")
    soups.main(["--quick"] if args.quick else [])
    print("\nObjects resting on a table, a round fingertip and its approach (benchmarks/scenes.py)")
    scenes.main(["--quick"] if args.quick else [])
    print("\nBest epsilon against time, beside uniform sampling over the surface (benchmarks/quality.py)")
    quality.main(["--quick"] if args.quick else [])
    print("\nHand-feasible grasps of the test hands (benchmarks/hands.py)")
    hands.main(["--quick"] if args.quick else [])
    Path(args.json).write_text(json.dumps(results, indent=1))
    print(f"\nwritten: {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
