"""The performance table: each stage's figure beside its target, measured in this run.

``python -m formclosure_ros.benchmarks.targets [--quick] [--no-large] [--no-node] [--json FILE]`` (and
``make benchmark``, which runs it after the other sections).  Medians on this machine; the node row
starts the installed node (needs ``source install/setup.bash``), the 1M-triangle row a process that loads
a generated sphere.  A benchmark, not a test: it asserts nothing and prints ``met`` or ``not met``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh

from formclosure_ros.benchmarks.measure import EXAMPLE1_OPTIONS, PAPER_FACES, example1_mesh, median_ms
from formclosure_ros.common.options import PlanOptions
from formclosure_ros.geometry.mesh import GraspObject, load_object, object_from_mesh
from formclosure_ros.planning.face_sets import plan_face_sets
from formclosure_ros.planning.request import plan_grasp
from formclosure_ros.solver import example1
from formclosure_ros.solver.closure import QualitativeTest
from formclosure_ros.solver.planner import GraspPlanner, random_points_on_faces
from formclosure_ros.solver.quality import ferrari_canny_epsilon

FACES = PAPER_FACES
ADAPTIVE = EXAMPLE1_OPTIONS  # Example 1 as the paper sets it, with the adaptive search
PAPER = PlanOptions.preset("paper")


def _ms(fn, repeats: int) -> float:
    return median_ms(fn, repeats)[0]


def example1_plans(cube: GraspObject, repeats: int) -> dict:
    """Whole plans (planner, search, epsilon, poses) of Example 1, interleaved."""
    plans = {"good_initial_ms": lambda: plan_grasp(cube, FACES, ADAPTIVE),
             "random_adaptive_ms": lambda: plan_grasp(cube, FACES, ADAPTIVE,
                                                      initial_points=example1.RANDOM_START),
             "random_paper_ms": lambda: plan_grasp(cube, FACES, PAPER, initial_points=example1.RANDOM_START)}
    rows = {name: [] for name in plans}
    for _ in range(3):
        for name, plan in plans.items():
            rows[name].append(_ms(plan, repeats))
    return {k: min(v) for k, v in rows.items()}


def closure_test_ms(cube: GraspObject, repeats: int) -> float:
    """One qualitative test of 4 fingers x 8 cone edges (N = 32), random grasps on the paper's faces."""
    planner = GraspPlanner(cube, FACES, ADAPTIVE)
    rng = np.random.default_rng(0)
    sets = [planner.model.primitive_wrenches(random_points_on_faces(planner.faces, rng)) for _ in range(200)]
    test = QualitativeTest()
    best = []
    for _ in range(max(3, repeats // 50)):
        times = []
        for W in sets:
            t0 = time.perf_counter()
            test(W)
            times.append(time.perf_counter() - t0)
        best.append(statistics.median(times))
    return 1e3 * min(best)


def epsilon_ms(cube: GraspObject, repeats: int) -> float:
    """Epsilon of a form-closure grasp of 4 fingers with m = 32 cone edges (128 wrenches)."""
    options = PlanOptions(cone_edges=32)
    result = plan_grasp(cube, FACES, options)
    W = GraspPlanner(cube, FACES, options).model.primitive_wrenches(result.contact_points)
    return _ms(lambda: ferrari_canny_epsilon(W), max(3, repeats // 10))


def batch_plans_per_second(count: int) -> dict:
    """``count`` random 4-face sets of an 80-face polyhedron (icosphere), default options, one call."""
    obj = object_from_mesh(trimesh.creation.icosphere(subdivisions=1))
    rng = np.random.default_rng(0)
    sets = [tuple(sorted(rng.choice(len(obj.faces), 4, replace=False))) for _ in range(count)]
    t0 = time.perf_counter()
    results = plan_face_sets(obj, sets, PlanOptions())
    elapsed = time.perf_counter() - t0
    return {"plans_per_s": count / elapsed, "form_closure": sum(r.success for r in results), "sets": count}


def cli_walls(cube_path: str, repeats: int = 5) -> dict:
    """Process wall time of ``formclosure-plan --help`` and of a plan (Example 1's faces)."""
    def wall(args):
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "formclosure_ros.cli.plan", *args], check=False,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            times.append(time.perf_counter() - t0)
        return statistics.median(times)
    return {"help_s": wall(["--help"]), "plan_s": wall([cube_path, "--faces", "0", "1", "2", "3"])}


_LOAD_SCRIPT = """
import sys, time
from formclosure_ros.geometry.mesh import load_object
t0 = time.perf_counter()
obj = load_object(sys.argv[1])
elapsed = time.perf_counter() - t0
peak = [l for l in open('/proc/self/status') if l.startswith('VmHWM')][0].split()[1]
print(elapsed, int(peak) / 1024, len(obj.mesh.faces), len(obj.faces))
"""


def large_mesh() -> dict:
    """Load and faces of a sphere of about 1 M triangles (each its own face), in a fresh process."""
    sphere = trimesh.creation.uv_sphere(radius=0.1, count=[503, 503])
    with tempfile.TemporaryDirectory() as folder:
        path = os.path.join(folder, "sphere.stl")
        sphere.export(path)
        out = subprocess.run([sys.executable, "-c", _LOAD_SCRIPT, path], capture_output=True, text=True,
                             check=True).stdout.split()
    return {"load_s": float(out[0]), "peak_rss_mib": float(out[1]), "triangles": int(out[2]),
            "faces": int(out[3])}


def node_round_trip(requests: int) -> dict | None:
    """Median round trip of ``plan_grasp`` (Example 1, cached mesh) from another process; None when the
    install space is not sourced."""
    if "formclosure_ros" not in os.environ.get("AMENT_PREFIX_PATH", ""):
        return None
    with tempfile.TemporaryDirectory() as folder:
        out = os.path.join(folder, "node.json")
        subprocess.run([sys.executable, "-m", "formclosure_ros.benchmarks.node_benchmark", "--requests",
                        str(requests), "--json", out], check=True, stdout=subprocess.DEVNULL)
        return json.loads(Path(out).read_text())


def _suite_figures(suite: dict | None) -> tuple[float | None, float | None]:
    if not suite:
        return None, None
    hard = [b for b in suite["by_random_fc_fraction"] if b["fraction_to"] <= 0.01 and b["cases"]]
    return suite["speedup_all"], (hard[0]["speedup_all"] if hard else None)


def measure(cube_path: str, quick: bool = False, large: bool = True, node: bool = True,
            suite: dict | None = None) -> dict:
    """Every figure of the table (``suite``: the comparison suite's summary, if it was run)."""
    cube = load_object(cube_path)
    repeats = 21 if quick else 101
    figures = {"example1": example1_plans(cube, repeats),
               "closure_test_ms": closure_test_ms(cube, repeats),
               "epsilon_m32_ms": epsilon_ms(cube, repeats),
               "batch": batch_plans_per_second(200 if quick else 1000),
               "cli": cli_walls(cube_path, 3 if quick else 5)}
    figures["suite_speedup_all"], figures["suite_speedup_hard"] = _suite_figures(suite)
    figures["large_mesh"] = large_mesh() if large and not quick else None
    figures["node"] = node_round_trip(200 if quick else 1000) if node else None
    return figures


def rows(f: dict) -> list[tuple[str, str, str, bool | None]]:
    """(measure, figure, target, met) for each row of the table."""
    e = f["example1"]
    out = [
        ("Example 1, good initial grasp, whole plan with epsilon and poses",
         f"{e['good_initial_ms']:.2f} ms", "2 ms", e["good_initial_ms"] <= 2.0),
        ("Example 1, paper's random start, adaptive / paper method",
         f"{e['random_adaptive_ms']:.2f} / {e['random_paper_ms']:.2f} ms", "8 / 6 ms",
         e["random_adaptive_ms"] <= 8.0 and e["random_paper_ms"] <= 6.0),
        ("one closure test at N*m = 32", f"{f['closure_test_ms']:.3f} ms", "0.1 ms",
         f["closure_test_ms"] <= 0.1),
        ("epsilon, 4 fingers, m = 32", f"{f['epsilon_m32_ms']:.1f} ms", "10 ms", f["epsilon_m32_ms"] <= 10.0),
        (f"batch of {f['batch']['sets']} random 4-face sets on one polyhedron",
         f"{f['batch']['plans_per_s']:.0f} plans/s", "600 plans/s", f["batch"]["plans_per_s"] >= 600),
    ]
    all_cases, hard = f.get("suite_speedup_all"), f.get("suite_speedup_hard")
    if all_cases is not None:
        out.append(("benchmark suite, sampling's median over improved's, all / hard stratum",
                    f"{all_cases:.2f}x / {hard:.0f}x" if hard is not None else f"{all_cases:.2f}x / -",
                    ">= 1x / >= 50x", all_cases >= 1.0 and (hard or 0) >= 50))
    c = f["cli"]
    out.append(("`formclosure-plan --help` / a plan, process wall",
                f"{c['help_s']:.2f} / {c['plan_s']:.2f} s", "0.15 / 0.45 s",
                c["help_s"] <= 0.15 and c["plan_s"] <= 0.45))
    if f.get("large_mesh"):
        m = f["large_mesh"]
        out.append((f"{m['triangles'] / 1e6:.2f} M-triangle mesh, load and faces, time / peak RSS",
                    f"{m['load_s']:.1f} s / {m['peak_rss_mib'] / 1024:.2f} GB", "5 s / 1 GB",
                    m["load_s"] <= 5.0 and m["peak_rss_mib"] <= 1024))
    if f.get("node"):
        rt = f["node"]["round_trip_ms"]["median"]
        out.append(("node round trip, Example 1, cached mesh", f"{rt:.2f} ms", "4 ms", rt <= 4.0))
    return out


def print_table(figures: dict) -> None:
    print("\n## Performance targets (this run, this machine; medians)\n")
    print("| measure | now | target | |\n| --- | --- | --- | --- |")
    for name, now, target, met in rows(figures):
        print(f"| {name} | {now} | {target} | {'met' if met else 'not met'} |")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m formclosure_ros.benchmarks.targets",
                                     description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats; no 1M-triangle mesh")
    parser.add_argument("--no-large", action="store_true", help="skip the 1M-triangle mesh")
    parser.add_argument("--no-node", action="store_true", help="skip the node round trip")
    parser.add_argument("--mesh", default=None, help="Example 1 cube (default: the installed one)")
    parser.add_argument("--json", help="also write the figures to FILE")
    args = parser.parse_args(argv)
    figures = measure(str(args.mesh or example1_mesh()), args.quick, not args.no_large, not args.no_node)
    print_table(figures)
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
