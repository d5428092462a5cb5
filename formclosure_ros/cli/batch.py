"""``formclosure-batch``: precompute ranked grasps for a catalogue of meshes on Dask.

Each mesh is one Dask task (:func:`formclosure_ros.beyond.catalogue.object_rows`): automatic faces for
every ``--fingers`` count and ``--mu``, up to ``--grasps`` ranked grasps each, every one verified by the
independent checks before it is written.  With no ``--scheduler`` the batch runs on an embedded local
cluster (one single-threaded worker process per core, or ``--workers N``); ``--synchronous`` runs the
tasks one after another in this process (for debugging); ``--scheduler ADDRESS`` uses a running
cluster, whose workers must read the mesh paths and import this package.

The database (``--out DB``) is a Parquet folder (:mod:`formclosure_ros.beyond.grasp_db`); meshes whose
hash and options are in it already are skipped, so a batch can be resumed.  Exit status: 0 when every
mesh has its rows, 1 when some mesh could not be read or planned (its reason is in the database),
2 for bad input.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time
from pathlib import Path

from formclosure_ros.cli.main import _add_option
from formclosure_ros.core.exceptions import InvalidInputError
from formclosure_ros.core.options import PLAN_OPTIONS, PlanOptions

PROG = "formclosure-batch"
EXIT_OK, EXIT_FAILURES, EXIT_BAD_INPUT = 0, 1, 2
#: Mesh files a folder contributes (by extension, lower case).
MESH_SUFFIXES = (".stl", ".obj", ".ply", ".off", ".glb", ".gltf", ".dae")
#: An input with one of these suffixes is a manifest: one mesh path per line ('#' comments).
MANIFEST_SUFFIXES = (".txt", ".list", ".manifest")
#: The plan options that have flags of their own here.
_OWN_FLAGS = ("finger_count", "friction_coefficient", "max_grasps")
#: Seconds between two parts written while a batch runs (and at most PART_ROWS rows each).
FLUSH_SECONDS = 30.0
#: Seconds to wait for a --scheduler to answer.
SCHEDULER_TIMEOUT = 5


class _UsageError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise _UsageError(message)


def build_parser() -> argparse.ArgumentParser:
    defaults = PlanOptions()
    p = _Parser(prog=PROG, description=__doc__.split("\n\n")[0].split(": ", 1)[1])
    p.add_argument("inputs", metavar="INPUT", nargs="*",
                   help="mesh files, folders (searched recursively for " + ", ".join(MESH_SUFFIXES)
                        + ") or manifests (" + ", ".join(MANIFEST_SUFFIXES) + ": one path per line)")
    p.add_argument("--out", metavar="DB", help="the grasp database (a folder of Parquet files)")
    p.add_argument("--summary", metavar="DB", help="print what the database holds per mesh and exit")
    p.add_argument("--fingers", metavar="N", type=int, nargs="+", default=[defaults.finger_count],
                   help=f"finger counts to plan (default {defaults.finger_count})")
    p.add_argument("--mu", metavar="X", type=float, nargs="+", default=[defaults.friction_coefficient],
                   help=f"friction coefficients to plan (default {defaults.friction_coefficient})")
    p.add_argument("--grasps", metavar="K", type=int, default=5, help="ranked grasps per mesh, finger count "
                   "and mu (default 5)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler (tcp://host:8786)")
    p.add_argument("--workers", metavar="N", type=int, help="workers of the local cluster (default: cores)")
    p.add_argument("--synchronous", action="store_true", help="run the tasks in this process, in order")
    p.add_argument("--max-triangles", metavar="N", type=int, default=200_000,
                   help="refuse larger meshes (default 200000, the node's default)")
    options = p.add_argument_group("plan options (the same names, defaults and ranges as the node's "
                                   "parameters)")
    for opt in PLAN_OPTIONS:
        if opt.name not in _OWN_FLAGS:
            _add_option(options, opt)
    return p


def batch_options(args: argparse.Namespace) -> PlanOptions:
    """The plan options of a command line (``--grasps`` is ``max_grasps``)."""
    given = {opt.name: getattr(args, opt.name) for opt in PLAN_OPTIONS if hasattr(args, opt.name)}
    options = PlanOptions(**given, max_grasps=args.grasps)
    for count in args.fingers:
        PlanOptions(finger_count=count)          # the spec's range, with its message
        options.check_wrench_count(count)
    for mu in args.mu:
        PlanOptions(friction_coefficient=mu)
    return options


def expand_inputs(inputs: list[str]) -> list[str]:
    """Mesh paths of files, folders and manifests, each once, in the order given."""
    out: list[str] = []
    for item in inputs:
        path = Path(item)
        if path.is_dir():
            found = sorted(p for p in path.rglob("*") if p.suffix.lower() in MESH_SUFFIXES and p.is_file())
            out += [str(p) for p in found]
        elif path.suffix.lower() in MANIFEST_SUFFIXES:
            try:
                lines = path.read_text().splitlines()
            except (OSError, UnicodeDecodeError) as exc:
                raise InvalidInputError(f"cannot read the manifest {item}: {exc}") from None
            for line in lines:
                line = line.strip()
                if line and not line.startswith("#"):
                    entry = Path(line)
                    out.append(str(entry if entry.is_absolute() else path.parent / entry))
        elif path.exists():
            out.append(str(path))
        else:
            raise InvalidInputError(f"no such file or folder: {item}")
    if not out:
        raise InvalidInputError("no mesh files in the inputs")
    return list(dict.fromkeys(out))


def run_batch(paths: list[str], out: str, pairs, options: PlanOptions, *, scheduler: str | None = None,
              workers: int | None = None, synchronous: bool = False, max_triangles: int | None = None,
              progress=None) -> dict:
    """Plan every mesh of ``paths`` not yet in the database ``out``; return the batch's summary.

    ``pairs`` are the (finger count, mu) combinations; ``progress(done, total, grasps, failed)`` is
    called after each mesh.
    """
    from formclosure_ros.beyond import catalogue, grasp_db

    t0 = time.perf_counter()
    database = grasp_db.GraspDatabase.load(out)
    hashes = {}
    jobs, skipped = [], 0
    for path in paths:
        try:
            sha = catalogue.file_sha256(path)
        except OSError:
            sha = None  # the task records why
        hashes[path] = sha
        todo = [pair for pair in pairs if sha is None or not database.has(
            sha, catalogue.options_hash(catalogue.combination_options(options, *pair)))]
        if todo:
            jobs.append((path, todo, sha))
        else:
            skipped += 1
    writer = _Writer(out)
    counts = {"grasps": 0, "failed": 0, "no_grasp": 0, "done": 0}

    def take(rows):
        writer.add(rows)
        counts["done"] += 1
        counts["grasps"] += sum(r["status"] == "grasp" for r in rows)
        counts["failed"] += any(r["status"] == "failed" for r in rows)
        counts["no_grasp"] += sum(r["status"] == "no_grasp" for r in rows)
        if progress is not None:
            progress(counts["done"], len(jobs), counts["grasps"], counts["failed"])

    tasks_s = 0.0
    try:
        if jobs:
            tasks_s = _run(jobs, options, max_triangles, take, scheduler, workers, synchronous)
    finally:
        writer.flush()
    wall = time.perf_counter() - t0
    return {"meshes": len(paths), "skipped": skipped, "planned": counts["done"], "grasps": counts["grasps"],
            "failed": counts["failed"], "no_grasp": counts["no_grasp"], "wall_s": wall, "tasks_s": tasks_s,
            "objects_per_s": counts["done"] / wall if wall > 0 else 0.0, "parts": writer.parts}


def _run(jobs, options, max_triangles, take, scheduler, workers, synchronous) -> float:
    """The tasks on Dask: synchronously, on a running scheduler, or on an embedded local cluster.

    Returns the seconds from the first task submitted to the last result (the cluster's start excluded).
    """
    import dask
    from formclosure_ros.beyond.catalogue import object_rows

    if synchronous:
        t0 = time.perf_counter()
        for path, pairs, sha in jobs:
            take(dask.delayed(object_rows, pure=True)(path, pairs, options, sha, max_triangles)
                 .compute(scheduler="synchronous"))
        return time.perf_counter() - t0
    from distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler:
        try:
            client = Client(scheduler, timeout=f"{SCHEDULER_TIMEOUT}s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise InvalidInputError(f"cannot reach the Dask scheduler {scheduler}: {exc}") from None
    else:
        cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=logging.ERROR)
        client = Client(cluster)
    try:
        try:  # every worker imports the solver first: a worker that cannot is reported, not retried per mesh
            client.run(_import_solver)
        except Exception as exc:
            raise InvalidInputError(f"the Dask workers cannot run the solver: {type(exc).__name__}: {exc}")
        t0 = time.perf_counter()
        futures = {client.submit(object_rows, path, pairs, options, sha, max_triangles,
                                 key=f"formclosure-object-{i}-{sha or 'unreadable'}"): (path, pairs, sha)
                   for i, (path, pairs, sha) in enumerate(jobs)}
        for future in as_completed(futures):
            try:
                take(future.result())
            except Exception as exc:  # the worker died or the task raised: the mesh's reason is recorded
                path, pairs, sha = futures[future]
                take(_failed_rows(path, pairs, sha, options, f"the task failed: {type(exc).__name__}: {exc}"))
        return time.perf_counter() - t0
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _import_solver() -> None:
    import formclosure_ros.beyond.catalogue  # noqa: F401


def _failed_rows(path, pairs, sha, options, reason) -> list[dict]:
    from formclosure_ros.beyond import catalogue
    base = {"mesh_path": path, "mesh_sha256": sha or "", "solver_version": catalogue.SOLVER_VERSION}
    return [catalogue._row(base, **catalogue._key(catalogue.combination_options(options, *pair)),
                           status="failed", reason=reason) for pair in pairs]


class _Writer:
    """Rows to parts of the database: every PART_ROWS rows or FLUSH_SECONDS, and at the end."""

    def __init__(self, out: str) -> None:
        from formclosure_ros.beyond import grasp_db
        self._grasp_db = grasp_db
        self.out, self.rows, self.parts, self._last = out, [], 0, time.monotonic()

    def add(self, rows: list[dict]) -> None:
        self.rows += rows
        if len(self.rows) >= self._grasp_db.PART_ROWS or time.monotonic() - self._last > FLUSH_SECONDS:
            self.flush()

    def flush(self) -> None:
        if self._grasp_db.write_rows(self.out, self.rows) is not None:
            self.parts += 1
        self.rows, self._last = [], time.monotonic()


def print_summary(out: str) -> int:
    from formclosure_ros.beyond.grasp_db import GraspDatabase
    database = GraspDatabase.load(out)
    summaries = database.summaries()
    print(f"{out}: {len(database)} rows, {len({s.mesh_sha256 for s in summaries})} meshes")
    for s in summaries:
        what = (f"{s.grasps} grasps, epsilon {s.epsilon_min:.4g} to {s.epsilon_max:.4g}" if s.grasps
                else f"{s.status}: {s.reason}")
        print(f"  {s.mesh_path} ({s.mesh_sha256[:12]}) fingers {s.fingers} mu {s.mu:g}: {what}")
    return EXIT_OK


def main(argv: list[str] | None = None) -> int:
    """Run ``formclosure-batch`` (see the module docstring); returns the exit status."""
    try:
        args = build_parser().parse_args(argv)
        if args.summary:
            return print_summary(args.summary)
        if not args.out:
            raise _UsageError("give --out DB (or --summary DB)")
        if not args.inputs:
            raise _UsageError("give at least one INPUT")
        if args.workers is not None and args.workers < 1:
            raise _UsageError("--workers must be at least 1")
        options = batch_options(args)
        paths = expand_inputs(args.inputs)
        from formclosure_ros.beyond.catalogue import combinations
        tty = sys.stderr.isatty()

        def progress(done, total, grasps, failed):
            if tty:
                print(f"\r{PROG}: {done}/{total} meshes, {grasps} grasps, {failed} failed", end="",
                      file=sys.stderr, flush=True)

        summary = run_batch(paths, args.out, combinations(args.fingers, args.mu), options,
                            scheduler=args.scheduler, workers=args.workers, synchronous=args.synchronous,
                            max_triangles=args.max_triangles, progress=progress)
        if tty:
            print(file=sys.stderr)
        print(f"{PROG}: {summary['meshes']} meshes ({summary['skipped']} already in {args.out}), "
              f"{summary['planned']} planned, {summary['grasps']} grasps written, "
              f"{summary['failed']} failed, "
              f"{summary['no_grasp']} without a grasp; {summary['wall_s']:.1f} s, "
              f"{summary['objects_per_s']:.2f} meshes/s")
        return EXIT_FAILURES if summary["failed"] else EXIT_OK
    except (_UsageError, InvalidInputError) as exc:
        print(f"{PROG}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
