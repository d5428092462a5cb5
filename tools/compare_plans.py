"""The same answers from two checkouts: ``python tools/compare_plans.py OLD NEW [--quick]``.

Runs the same plans (several objects, both search methods, restarts, automatic and given faces, the
paper's random start, ranked grasps, several seeds) with each checkout's package, through the public API
only (``from formclosure_ros import load_object, plan_grasp, PlanOptions``), and compares a digest of
every answer: the result's dictionary (``PlanResult.to_dict()``) without its ``timings``, floats written
exactly (``float.hex``).  The plans have a time limit of 60 s, which none reaches, so that no answer
depends on the machine's speed.
Exit 0 when every plan is byte-identical, 1 otherwise (the first differences printed).

A checkout is a folder holding ``formclosure_ros/`` (a clone, or ``git worktree add /tmp/old REV``); its
compiled parts (``solver/_ray_lp*.so``) must be built there (``make venv`` builds this tree's). Each runs
in a process of its own with that folder first on ``sys.path``, with the interpreter running this script.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_RUNNER = r"""
import hashlib, json, sys
from formclosure_ros import PlanOptions, load_object, plan_grasp

def exact(value):
    if isinstance(value, float):
        return value.hex()
    if isinstance(value, dict):
        return {k: exact(v) for k, v in sorted(value.items()) if k != 'timings'}
    if isinstance(value, (list, tuple)):
        return [exact(v) for v in value]
    return value

cases = json.load(open(sys.argv[1]))
objects = {}
out = []
for mesh, faces, start, options in cases:
    obj = objects.get(mesh) or objects.setdefault(mesh, load_object(mesh))
    result = plan_grasp(obj, faces, PlanOptions(**options), initial_points=start)
    text = json.dumps(exact(result.to_dict()), sort_keys=True)
    out.append([hashlib.sha256(text.encode()).hexdigest(), str(result.status), len(result.grasps)])
json.dump(out, sys.stdout)
"""


def meshes(folder: Path) -> list[str]:
    """The objects: the paper's cube, generated convex and curved shapes, two convex decompositions."""
    import trimesh
    made = {
        "box.stl": trimesh.creation.box(extents=(0.1, 0.06, 0.04)),
        "tetrahedron.stl": trimesh.convex.convex_hull([[0, 0, 0], [3, 0, 0], [0, 3, 0], [0, 0, 3]]),
        "cylinder.stl": trimesh.creation.cylinder(0.03, 0.12, sections=12),
        "sphere.stl": trimesh.creation.icosphere(subdivisions=1, radius=0.05),
    }
    paths = [str(ROOT / "meshes" / "example1_cube.obj")]
    for name, mesh in made.items():
        mesh.export(folder / name)
        paths.append(str(folder / name))
    paths += [str(ROOT / "test" / "meshes" / name) for name in ("bracket_coacd.obj", "torus_coacd.obj")]
    return paths


def cases(paths: list[str], quick: bool) -> list:
    """Automatic faces on every object over methods, restarts, ranked grasps and seeds; the paper's
    faces of the cube from eq. (14) and from its random start over methods and friction; face sets of
    the cube that are infeasible or not found at low friction."""
    out = []
    seeds = range(2 if quick else 6)
    for mesh in paths:
        for method in ("paper", "adaptive"):
            for restarts in (0, 8):
                for grasps in (1, 3):
                    for seed in seeds:
                        out.append([mesh, None, None, dict(search_method=method, max_restarts=restarts,
                                                           max_grasps=grasps, seed=seed,
                                                           friction_coefficient=0.5,
                                                           max_planning_time=60.0)])
    cube = paths[0]
    random_start = [[2.0, 1.9, -1.8], [-1.9, 2.0, -1.8], [1.5, 1.8, 2.0], [1.9, -2.0, 1.9]]
    for method in ("paper", "adaptive"):
        for start in (None, random_start):
            for mu in (0.1, 0.3, 0.5):
                out.append([cube, [0, 1, 2, 3], start, dict(search_method=method, friction_coefficient=mu,
                                                            max_planning_time=60.0)])
        for faces in ([0, 1, 2], [0, 4, 1], [0, 1, 3, 4]):  # outcomes other than form closure too
            for mu in (0.05, 0.2):
                out.append([cube, faces, None, dict(search_method=method, friction_coefficient=mu,
                                                    max_iterations=30, max_planning_time=60.0)])
    return out


def run(checkout: Path, case_file: Path) -> list:
    env = dict(os.environ, PYTHONPATH=str(checkout))
    done = subprocess.run([sys.executable, "-c", _RUNNER, str(case_file)], cwd=checkout, env=env,
                          capture_output=True, text=True)
    if done.returncode != 0:
        sys.exit(f"compare_plans: {checkout} failed:\n{done.stderr[-2000:]}")
    return json.loads(done.stdout)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("old", type=Path)
    parser.add_argument("new", type=Path)
    parser.add_argument("--quick", action="store_true", help="2 seeds instead of 6")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as folder:
        plan_cases = cases(meshes(Path(folder)), args.quick)
        case_file = Path(folder) / "cases.json"
        case_file.write_text(json.dumps(plan_cases))
        old, new = run(args.old.resolve(), case_file), run(args.new.resolve(), case_file)
    differ = [i for i, (a, b) in enumerate(zip(old, new)) if a != b]
    solved = sum(status.endswith("FORM_CLOSURE") or status == "form_closure" for _, status, _ in new)
    print(f"{len(plan_cases)} plans ({solved} form closure, {sum(g for *_, g in new)} ranked grasps): "
          f"{len(plan_cases) - len(differ)} identical, {len(differ)} different")
    for i in differ[:10]:
        mesh, faces, start, options = plan_cases[i]
        print(f"  differs: {Path(mesh).name} faces={faces} start={'random' if start else None} {options}: "
              f"{old[i][1]} -> {new[i][1]}")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
