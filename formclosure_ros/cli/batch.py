"""``formclosure-batch``: precompute ranked grasps for a catalogue of meshes on Dask.

Each mesh is one Dask task (:func:`formclosure_ros.catalogue.grasp_rows.object_rows`): automatic faces for
every ``--fingers`` count and ``--mu``, up to ``--grasps`` ranked grasps each, every one verified by the
independent checks before it is written.  With no ``--scheduler`` the batch runs on an embedded local
cluster (one single-threaded worker process per core, or ``--workers N``); ``--synchronous`` runs the
tasks one after another in this process (for debugging); ``--scheduler ADDRESS`` uses a running
cluster, whose workers must read the mesh paths and import this package.

The database (``--out DB``) is a Parquet folder (:mod:`~formclosure_ros.catalogue.grasp_database`); meshes
whose hash and options are in it already are skipped, so a batch can be resumed.  One batch writes a database
at a time (a second is refused).  A mesh that takes longer than ``--mesh-timeout`` is recorded as failed and
the batch goes on.  Exit status: 0 when every mesh has its rows, 1 when some mesh could not be read or
planned (its reason is in the database) or when the database could not be written (the batch stops; one line
says how many meshes' rows were written), 2 for bad input.
"""

from __future__ import annotations

import argparse
import os
import sys

from formclosure_ros.catalogue.dask_runner import (LOAD_SECONDS, MANIFEST_SUFFIXES, MESH_SUFFIXES,
                                                   PLAN_TIME_FACTOR, DatabaseWriteError, expand_inputs,
                                                   run_batch)
from formclosure_ros.cli.arguments import OneLineParser, UsageError, add_option, broken_pipe
from formclosure_ros.common.exceptions import InvalidInputError
from formclosure_ros.common.options import PLAN_OPTIONS, PlanOptions

PROG = "formclosure-batch"
EXIT_OK, EXIT_FAILURES, EXIT_BAD_INPUT = 0, 1, 2
#: The plan options that have flags of their own here.
_OWN_FLAGS = ("finger_count", "friction_coefficient", "max_grasps")


def build_parser() -> argparse.ArgumentParser:
    defaults = PlanOptions()
    p = OneLineParser(prog=PROG, description=__doc__.split("\n\n")[0].split(": ", 1)[1])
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
    p.add_argument("--max-pieces", metavar="N", type=int, default=256,
                   help="refuse meshes of more separate pieces (default 256, the node's default)")
    p.add_argument("--mesh-scale", metavar="S", type=float, nargs="+", default=[1.0],
                   help="factors of every mesh's coordinates, 1 or 3 (x y z), as a URDF <mesh scale> "
                        "(0.001 for meshes in millimetres); part of the rows' key (default: 1)")
    p.add_argument("--largest-body", action="store_true",
                   help="of bodies that do not touch, plan on the largest (part of the rows' key)")
    p.add_argument("--scene", metavar="FILE.yaml",
                   help="obstacles and support planes around every mesh, in its frame (as formclosure-plan "
                        "--scene); part of the rows' key")
    p.add_argument("--resting", action="store_true",
                   help="plan each mesh lying in its most stable pose on a plane (part of the rows' key)")
    p.add_argument("--mesh-timeout", metavar="SECONDS", type=float,
                   help=f"time limit of one mesh, after which it is recorded as failed and the batch goes "
                        f"on (default {LOAD_SECONDS:g} s and {PLAN_TIME_FACTOR:g} x max_planning_time per "
                        f"finger count and mu)")
    options = p.add_argument_group("plan options (the same names, defaults and ranges as the node's "
                                   "parameters)")
    for opt in PLAN_OPTIONS:
        if opt.name not in _OWN_FLAGS:
            add_option(options, opt)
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


def scene_text(path: str | None) -> str | None:
    """The text of a ``--scene`` file (None without one)."""
    if path is None:
        return None
    try:
        with open(path, encoding="utf-8") as f:
            return f.read()
    except OSError as exc:
        raise UsageError(f"cannot read the scene file {path}: {exc.strerror or exc}") from None


def print_summary(out: str) -> int:
    if not os.path.isdir(out):
        raise UsageError(f"no grasp database at {out}")
    from formclosure_ros.catalogue.grasp_database import GraspDatabase
    database = GraspDatabase.load(out)
    summaries = database.summaries()
    print(f"{out}: {len(database)} rows, {len({s.mesh_sha256 for s in summaries})} meshes")
    for s in summaries:
        what = (f"{s.grasps} grasps, epsilon {s.epsilon_min:.4g} to {s.epsilon_max:.4g}" if s.grasps
                else f"{s.status}: {s.reason}")
        load = f" [{s.load}]" if s.load else ""
        print(f"  {s.mesh_path} ({s.mesh_sha256[:12]}){load} fingers {s.fingers} mu {s.mu:g}: {what}")
    return EXIT_OK


def main(argv: list[str] | None = None) -> int:
    """Run ``formclosure-batch`` (see the module docstring); returns the exit status."""
    try:
        args = build_parser().parse_args(argv)
        if args.summary:
            return print_summary(args.summary)
        if not args.out:
            raise UsageError("give --out DB (or --summary DB)")
        if not args.inputs:
            raise UsageError("give at least one INPUT")
        if args.workers is not None and args.workers < 1:
            raise UsageError("--workers must be at least 1")
        for flag, value in (("--max-triangles", args.max_triangles), ("--max-pieces", args.max_pieces)):
            if value < 1:
                raise UsageError(f"{flag} must be at least 1, got {value}")
        if args.mesh_timeout is not None and not args.mesh_timeout > 0:
            raise UsageError(f"--mesh-timeout must be positive, got {args.mesh_timeout:g}")
        if os.path.exists(args.out) and not os.path.isdir(args.out):
            raise UsageError(f"--out {args.out} is a file, not a database folder")
        options = batch_options(args)
        paths = expand_inputs(args.inputs)
        from formclosure_ros.catalogue.grasp_rows import combinations, load_key
        tty = sys.stderr.isatty()

        def progress(done, total, grasps, failed):
            if tty:
                print(f"\r{PROG}: {done}/{total} meshes, {grasps} grasps, {failed} failed", end="",
                      file=sys.stderr, flush=True)

        summary = run_batch(paths, args.out, combinations(args.fingers, args.mu), options,
                            scheduler=args.scheduler, workers=args.workers, synchronous=args.synchronous,
                            max_triangles=args.max_triangles, max_pieces=args.max_pieces, progress=progress,
                            mesh_timeout=args.mesh_timeout,
                            load=load_key(args.mesh_scale, args.largest_body, scene_text(args.scene),
                                          args.resting))
        if tty:
            print(file=sys.stderr)
        timed_out = f" ({summary['timed_out']} timed out)" if summary["timed_out"] else ""
        print(f"{PROG}: {summary['meshes']} meshes ({summary['skipped']} already in {args.out}), "
              f"{summary['planned']} planned, {summary['grasps']} grasps written, "
              f"{summary['failed']} failed{timed_out}, "
              f"{summary['no_grasp']} without a grasp; {summary['wall_s']:.1f} s, "
              f"{summary['objects_per_s']:.2f} meshes/s")
        return EXIT_FAILURES if summary["failed"] else EXIT_OK
    except (UsageError, InvalidInputError) as exc:
        print(f"{PROG}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:
        return broken_pipe()
    except DatabaseWriteError as exc:  # what was written stays; a re-run plans the rest
        if sys.stderr.isatty():
            print(file=sys.stderr)  # after the progress line
        print(f"{PROG}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return EXIT_FAILURES


if __name__ == "__main__":
    sys.exit(main())
