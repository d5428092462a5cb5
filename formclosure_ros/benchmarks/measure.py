"""What the benchmarks share: Example 1's setup, the installed cube, medians of runs, a command line."""

from __future__ import annotations

import statistics
import time
from pathlib import Path

import numpy as np

from formclosure_ros.common.options import PlanOptions
from formclosure_ros.solver import example1

PAPER_FACES = list(example1.FACES)
PAPER_RANDOM_START = example1.RANDOM_START
#: Example 1 as the paper sets it, with the adaptive search: the figures of the README's tables.
EXAMPLE1_OPTIONS = PlanOptions.preset("paper", search_method="adaptive")


def median_plan_ms(fn, repeats: int) -> dict:
    """Medians of a plan: wall clock (planner construction and epsilon included), the result's
    ``solve`` (epsilon excluded) and ``quality`` (the epsilon alone), in ms; and the last result."""
    results, walls = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        results.append(fn())
        walls.append(time.perf_counter() - t0)
    med = statistics.median
    return {"wall_ms": 1e3 * med(walls),
            "solve_ms": 1e3 * med(r.timings.get("solve", 0.0) for r in results),
            "quality_ms": 1e3 * med(r.timings.get("quality", 0.0) for r in results),
            "result": results[-1]}


def median_ms(fn, repeats: int) -> tuple[float, object]:
    out, times = None, []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times), out


def example1_mesh() -> Path:
    """The installed Example 1 cube (``share/formclosure_ros/meshes``, found through the ament index)."""
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    try:
        return Path(get_package_share_directory("formclosure_ros")) / "meshes" / "example1_cube.obj"
    except PackageNotFoundError:
        raise SystemExit("formclosure_ros is not in the ament index: source install/setup.bash "
                         "(make benchmark does) or pass --mesh") from None


def paper_faces(obj) -> list[int]:
    """Indices of the faces x = +2, y = +2, z = +2, y = -2 of a (subdivided) cube."""
    wanted = [(1, 0, 0), (0, 1, 0), (0, 0, 1), (0, -1, 0)]
    return [next(f.index for f in obj.faces if np.allclose(f.normal, w, atol=1e-6)) for w in wanted]


def benchmark_main(module: str, doc: str, quick_help: str, run, text_report, argv=None) -> int:
    """The command line of a benchmark module: ``python -m MODULE [--quick] [--json FILE]`` runs
    ``run(quick=...)``, prints ``text_report`` of its figures and, with ``--json``, writes them."""
    import argparse
    import json

    parser = argparse.ArgumentParser(prog=f"python -m {module}", description=doc.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help=quick_help)
    parser.add_argument("--json", help="also write the figures as JSON")
    args = parser.parse_args(argv)
    results = run(quick=args.quick)
    print(text_report(results))
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))
    return 0
