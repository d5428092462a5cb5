"""``python -m formclosure_ros.benchmarks.catalogue_benchmark``: grasp catalogues on Dask, and the node's
answers from the database.

* objects per second of ``formclosure-batch`` on an embedded local cluster of 1 and of 2 worker
  processes, over the same generated meshes (boxes, cylinders, spheres and capsules in metres, 4
  fingers, mu 0.5, 3 ranked grasps): the tasks' wall time, from the first submitted to the last result,
  once every worker has imported the solver (the cluster's start is printed apart);
* the grasps written that fail the independent checks when checked again from the database (0 expected);
* the installed node's round trip for a request answered from the database (the shipped cube, the
  node's own options), against the same request planned, medians of ``--requests`` calls.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh

from formclosure_ros.catalogue import grasp_database, grasp_rows
from formclosure_ros.catalogue.dask_runner import run_batch
from formclosure_ros.common.options import PlanOptions
from formclosure_ros.geometry.mesh import load_object
from formclosure_ros.solver.verification import contact_problems

OPTIONS = PlanOptions(max_grasps=3)
PAIRS = grasp_rows.combinations([4], [0.5])


def generated_meshes(folder: Path, count: int, seed: int = 0) -> list[str]:
    """``count`` meshes of random sizes: boxes, cylinders, icospheres and capsules (metres)."""
    rng = np.random.default_rng(seed)
    paths = []
    for k in range(count):
        size = rng.uniform(0.03, 0.15, 3)
        kind = k % 4
        if kind == 0:
            mesh = trimesh.creation.box(extents=size)
        elif kind == 1:
            mesh = trimesh.creation.cylinder(size[0] / 2, size[1], sections=int(rng.integers(8, 20)))
        elif kind == 2:
            mesh = trimesh.creation.icosphere(1, radius=size[0] / 2)
        else:
            mesh = trimesh.creation.capsule(size[1], size[0] / 3, count=[8, 8])
        path = folder / f"object_{k:03d}.stl"
        mesh.export(path)
        paths.append(str(path))
    return paths


def batch_rates(paths: list[str], folder: Path) -> dict:
    out = {}
    for workers in (1, 2):
        t0 = time.perf_counter()
        summary = run_batch(paths, str(folder / f"db_{workers}"), PAIRS, OPTIONS, workers=workers)
        tasks = summary["tasks_s"]
        out[workers] = {"objects_per_s": summary["planned"] / tasks, "tasks_s": tasks,
                        "start_s": time.perf_counter() - t0 - tasks, "grasps": summary["grasps"],
                        "failed": summary["failed"]}
    out["speedup"] = out[2]["objects_per_s"] / out[1]["objects_per_s"]
    return out


def unverified(folder: Path) -> int:
    """Grasps of the database that the independent checks refuse when run again on the files."""
    database = grasp_database.GraspDatabase.load(folder)
    bad = 0
    objects = {}
    for sha, key in database.keys():
        for row in database.query(sha, key):
            obj = objects.setdefault(row["mesh_path"], load_object(row["mesh_path"]))
            options = PlanOptions(**{k: v for k, v in json.loads(row["options_json"]).items()
                                     if k not in dict(grasp_rows.row_load(row))})
            bad += bool(contact_problems(obj, row["face_indices"], row["contact_points"], row["torque_scale"],
                                         options))
    return bad


def node_answers(requests: int, folder: Path) -> dict | None:
    """Round trip of the installed node from the database and planned (None without an install space)."""
    try:
        from formclosure_interfaces.srv import PlanGrasp

        from formclosure_ros.ros.demo_client import wait_for_future
        from formclosure_ros.ros.process import domain_id_for, running_node
    except ImportError:
        return None
    from ament_index_python.packages import get_package_share_directory
    cube = Path(get_package_share_directory("formclosure_ros")) / "meshes" / "example1_cube.obj"
    node_options = PlanOptions()           # the installed params file's options (a test keeps them equal)
    rows = grasp_rows.object_rows(str(cube), [(node_options.finger_count, node_options.friction_coefficient)],
                                  node_options)
    grasp_database.write_rows(folder / "node_db", rows)
    domain = domain_id_for(os.getpid(), offset=53)
    figures = {}
    for label, overrides in (("planned", []), ("database", [f"grasp_database:={folder / 'node_db'}"])):
        stack = contextlib.ExitStack()
        try:
            node = stack.enter_context(running_node(overrides=overrides, domain_id=domain,
                                                    client_name="catalogue_benchmark_client"))
        except RuntimeError:  # no install space, or the node did not come up
            return None
        with stack:
            times, messages = [], set()
            for k in range(requests + 5):
                t0 = time.perf_counter()
                future = node.plan.call_async(PlanGrasp.Request())
                wait_for_future(node.executor, future, 30)
                if k >= 5:
                    times.append(time.perf_counter() - t0)
                    messages.add("database" in future.result().message)
        figures[label] = {"median_ms": 1e3 * statistics.median(times),
                          "p95_ms": 1e3 * sorted(times)[int(0.95 * (len(times) - 1))],
                          "from_database": messages == {True}}
    return figures


def measure(objects: int = 24, requests: int = 200, node: bool = True) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        paths = generated_meshes(folder, objects)
        figures = {"objects": objects, "batch": batch_rates(paths, folder)}
        figures["unverified_grasps"] = unverified(folder / "db_2")
        figures["node"] = node_answers(requests, folder) if node else None
    return figures


def print_report(figures: dict) -> None:
    b = figures["batch"]
    print(f"\n## Grasp catalogues on Dask ({figures['objects']} meshes, 4 fingers, mu 0.5, 3 grasps each)\n")
    print("| workers | meshes/s (tasks) | tasks wall | cluster start | grasps written | failed |")
    print("| --- | --- | --- | --- | --- | --- |")
    for workers in (1, 2):
        r = b[workers]
        print(f"| {workers} | {r['objects_per_s']:.2f} | {r['tasks_s']:.2f} s | {r['start_s']:.2f} s | "
              f"{r['grasps']} | {r['failed']} |")
    print(f"\n2 workers / 1 worker: {b['speedup']:.2f}x (target >= 1.7x); grasps failing the independent "
          f"checks when checked again: {figures['unverified_grasps']} (target 0)")
    node = figures.get("node")
    if node:
        db, planned = node["database"], node["planned"]
        print(f"node round trip, the shipped cube, automatic faces: from the database median "
              f"{db['median_ms']:.2f} ms (p95 {db['p95_ms']:.2f}; every answer from the database: "
              f"{db['from_database']}), planned {planned['median_ms']:.2f} ms "
              "(target < 2 ms from the database)")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m formclosure_ros.benchmarks.catalogue_benchmark",
                                     description=__doc__.split("\n")[0])
    parser.add_argument("--objects", type=int, default=24, help="generated meshes (default 24)")
    parser.add_argument("--requests", type=int, default=200, help="node requests per mode (default 200)")
    parser.add_argument("--no-node", action="store_true", help="skip the node")
    parser.add_argument("--json", help="also write the figures to FILE")
    args = parser.parse_args(argv)
    figures = measure(args.objects, args.requests, not args.no_node)
    print_report(figures)
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
