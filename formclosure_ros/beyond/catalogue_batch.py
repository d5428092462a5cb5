"""Grasp catalogues on Dask: many meshes, one task each, into the grasp database.

:func:`run_batch` is what ``formclosure-batch`` runs (and what a program can call): every mesh not yet
in the database is one Dask task (:func:`formclosure_ros.beyond.catalogue.object_rows`), on an embedded
local cluster (a single-threaded worker process per core), on a running scheduler, or synchronously in
this process; the rows are written as parts of the database while the batch runs
(:mod:`formclosure_ros.beyond.grasp_db`).
"""

from __future__ import annotations

import contextlib
import logging
import os
import time
from pathlib import Path

from formclosure_ros.core.exceptions import InvalidInputError
from formclosure_ros.core.options import PlanOptions

#: Mesh files a folder contributes (by extension, lower case).
MESH_SUFFIXES = (".stl", ".obj", ".ply", ".off", ".glb", ".gltf", ".dae")
#: An input with one of these suffixes is a manifest: one mesh path per line ('#' comments).
MANIFEST_SUFFIXES = (".txt", ".list", ".manifest")
#: Seconds between two parts written while a batch runs (and at most PART_ROWS rows each).
FLUSH_SECONDS = 30.0
#: Seconds to wait for a --scheduler to answer.
SCHEDULER_TIMEOUT = 5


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
    pairs = list(dict.fromkeys(pairs))  # each combination once
    database = grasp_db.GraspDatabase.load(out)
    jobs, skipped, planned_hashes = [], 0, set()
    for path in paths:
        try:
            sha = catalogue.file_sha256(path)
        except OSError:
            sha = None  # the task records why
        if sha is not None and sha in planned_hashes:
            skipped += 1  # the same bytes under another name: planned once
            continue
        todo = [pair for pair in pairs if sha is None or not database.done(
            sha, catalogue.options_hash(catalogue.combination_options(options, *pair)))]
        if todo:
            jobs.append((path, todo, sha))
            planned_hashes.add(sha)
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
    except BaseException:
        with contextlib.suppress(Exception):  # keep what was planned if it can be written; the error stands
            writer.flush()
        raise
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
    from formclosure_ros.beyond.catalogue import failed_rows, object_rows

    if synchronous:
        t0 = time.perf_counter()
        for path, pairs, sha in jobs:
            try:
                take(dask.delayed(object_rows, pure=True)(path, pairs, options, sha, max_triangles)
                     .compute(scheduler="synchronous"))
            except Exception as exc:  # as a worker's failure is recorded: the mesh's reason, and on
                take(failed_rows(path, sha, pairs, options, f"the task failed: {type(exc).__name__}: {exc}"))
        return time.perf_counter() - t0
    from dask.base import tokenize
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
        try:
            client = Client(cluster)
        except BaseException:
            cluster.close()
            raise
    try:
        try:  # every worker imports the solver first: a worker that cannot is reported, not retried per mesh
            client.run(_import_solver)
        except Exception as exc:
            raise InvalidInputError(f"the Dask workers cannot run the solver: {type(exc).__name__}: {exc}")
        t0 = time.perf_counter()
        # Keys name the whole task: two batches with other options on one scheduler never share a result.
        futures = {}
        for path, pairs, sha in jobs:
            key = f"formclosure-object-{tokenize(path, pairs, options, sha, max_triangles)}"
            futures[client.submit(object_rows, path, pairs, options, sha, max_triangles, key=key)] = \
                (path, pairs, sha)
        for future in as_completed(futures):
            try:
                take(future.result())
            except Exception as exc:  # the worker died or the task raised: the mesh's reason is recorded
                path, pairs, sha = futures[future]
                take(failed_rows(path, sha, pairs, options, f"the task failed: {type(exc).__name__}: {exc}"))
        return time.perf_counter() - t0
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _import_solver() -> None:
    import formclosure_ros.beyond.catalogue  # noqa: F401  (a worker's first import, timed apart)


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
