"""Grasp catalogues on Dask: many meshes, one task each, into the grasp database.

:func:`run_batch` is what ``formclosure-batch`` runs (and what a program can call): every mesh not yet
in the database is one Dask task (:func:`formclosure_ros.catalogue.grasp_rows.object_rows`), on an embedded
local cluster (a single-threaded worker process per core), on a running scheduler, or synchronously in
this process; the rows are written as parts of the database while the batch runs
(:mod:`formclosure_ros.catalogue.grasp_database`).
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import stat
import threading
import time
from pathlib import Path

from formclosure_ros.common.exceptions import InvalidInputError
from formclosure_ros.common.options import PlanOptions

#: Mesh files a folder contributes (by extension, lower case).
MESH_SUFFIXES = (".stl", ".obj", ".ply", ".off", ".glb", ".gltf", ".dae")
#: An input with one of these suffixes is a manifest: one mesh path per line ('#' comments).
MANIFEST_SUFFIXES = (".txt", ".list", ".manifest")
#: Seconds between two parts written while a batch runs (and at most PART_ROWS rows each).
FLUSH_SECONDS = 30.0
#: Seconds to wait for a --scheduler to answer.
SCHEDULER_TIMEOUT = 5
#: The default time limit of a mesh (:func:`default_mesh_timeout`): seconds for reading and loading it,
#: and how many times ``max_planning_time`` each (finger count, mu) pair may take.
LOAD_SECONDS, PLAN_TIME_FACTOR = 60.0, 3.0
#: Seconds past its time limit after which a task that did not stop by itself (stuck where the planner's
#: cancel does not reach) is given up: its worker process is ended, or, synchronously, its thread left
#: behind.
HARD_GRACE_SECONDS = 5.0
#: Seconds between two looks at which tasks the Dask workers are running.
POLL_SECONDS = 0.25
#: Seconds the batch waits at its end for stuck workers to be ended.
ENDING_SECONDS = 5.0


def expand_inputs(inputs: list[str]) -> list[str]:
    """Mesh paths of files, folders and manifests, each once, in the order given.

    Nothing is opened but a manifest, and that only if it is a regular file: a folder contributes every
    entry with a mesh suffix that is not a folder (a FIFO or a device among them is planned as a
    ``"failed"`` mesh with its reason, never read), a manifest's lines are taken as they are.

    Raises
    ------
    InvalidInputError
        For a missing input, an input that is neither a folder nor a regular file (a FIFO, a device, a
        socket), a manifest that cannot be read, and inputs without a mesh.
    """
    from formclosure_ros.common.files import file_kind, open_regular

    out: list[str] = []
    for item in inputs:
        path = Path(item)
        try:
            mode = os.stat(path).st_mode
        except FileNotFoundError:
            raise InvalidInputError(f"no such file or folder: {item}") from None
        except OSError as exc:
            raise InvalidInputError(f"cannot read {item}: {exc.strerror or exc}") from None
        if stat.S_ISDIR(mode):
            found = sorted(p for p in path.rglob("*") if p.suffix.lower() in MESH_SUFFIXES and not p.is_dir())
            out += [str(p) for p in found]
        elif path.suffix.lower() in MANIFEST_SUFFIXES:
            try:
                with open_regular(path) as f:
                    lines = f.read().decode().splitlines()
            except (OSError, UnicodeDecodeError) as exc:
                why = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
                raise InvalidInputError(f"cannot read the manifest {item}: {why}") from None
            for line in lines:
                line = line.strip()
                if line and not line.startswith("#"):
                    entry = Path(line)
                    out.append(str(entry if entry.is_absolute() else path.parent / entry))
        elif stat.S_ISREG(mode):
            out.append(str(path))
        else:
            raise InvalidInputError(f"not a regular file ({file_kind(mode)}): {item}")
    if not out:
        raise InvalidInputError("no mesh files in the inputs")
    return list(dict.fromkeys(out))


def default_mesh_timeout(pairs, options: PlanOptions) -> float:
    """The time limit of one mesh when none is given: :data:`LOAD_SECONDS`, and
    :data:`PLAN_TIME_FACTOR` times ``max_planning_time`` for each (finger count, mu) pair."""
    return LOAD_SECONDS + PLAN_TIME_FACTOR * len(list(pairs)) * options.max_planning_time


class DatabaseWriteError(Exception):
    """The database could not be written (a full disk, no permission, a read-only file system).

    The batch stopped; the rows written before stay (a re-run plans the rest).

    Attributes
    ----------
    written
        Meshes whose rows are in the database.
    total
        Meshes the batch had to plan.
    """

    def __init__(self, out: str, error: OSError, written: int, total: int) -> None:
        self.out, self.error, self.written, self.total = out, error, written, total
        why = error.strerror or " ".join(str(error).split()) or type(error).__name__
        super().__init__(f"cannot write the grasp database {out}: {why}; the rows of {written} of {total} "
                         f"meshes were written, {total - written} were not (a re-run plans them)")


def run_batch(paths: list[str], out: str, pairs, options: PlanOptions, *, scheduler: str | None = None,
              workers: int | None = None, synchronous: bool = False, max_triangles: int | None = None,
              progress=None, mesh_timeout: float | None = None, max_pieces: int | None = None,
              load: tuple = ()) -> dict:
    """Plan every mesh of ``paths`` not yet in the database ``out``; return the batch's summary.

    Parameters
    ----------
    paths
        Mesh files (see :func:`expand_inputs`).
    out
        The database folder; the batch holds its writer lock
        (:func:`~formclosure_ros.catalogue.grasp_database.writer_lock`) from before it reads what is
        there until its last part is written.
    pairs
        The (finger count, mu) combinations.
    options
        Plan options.
    scheduler, workers, synchronous
        Where the tasks run: a running Dask scheduler, a local cluster of ``workers`` processes, or
        this process.
    load
        How each mesh is loaded (:func:`~formclosure_ros.catalogue.grasp_rows.load_key`: scale, largest
        body), part of the rows' key.
    max_triangles, max_pieces
        Larger meshes, and meshes of more separate pieces, are ``"failed"``.
    progress
        Called as ``progress(done, total, grasps, failed)`` after each mesh.
    mesh_timeout
        Seconds a mesh may take (default :func:`default_mesh_timeout`); then it is ``"failed"`` (timed
        out) and the batch goes on.  A plan is cancelled at the limit; a task stuck where that does not
        reach is given up :data:`HARD_GRACE_SECONDS` later: on Dask its worker process is ended (its
        nanny starts a fresh one), synchronously its thread is left running in the background.

    Returns
    -------
    dict
        ``meshes``, ``skipped``, ``planned``, ``grasps``, ``failed``, ``timed_out``, ``no_grasp``,
        ``wall_s``, ``tasks_s``, ``objects_per_s``, ``parts``, ``failures_replaced`` (old ``"failed"``
        rows of meshes tried again, removed once their new rows were written).

    Raises
    ------
    InvalidInputError
        When another batch is writing ``out``
        (:class:`~formclosure_ros.catalogue.grasp_database.DatabaseBusyError`), the database cannot be read or
        locked, or the Dask scheduler or workers cannot be used.
    DatabaseWriteError
        When a part cannot be written: the batch stops, what was written before stays.
    """
    from formclosure_ros.catalogue import grasp_database, grasp_rows

    t0 = time.perf_counter()
    pairs = list(dict.fromkeys(pairs))  # each combination once
    if mesh_timeout is None:
        mesh_timeout = default_mesh_timeout(pairs, options)
    elif not mesh_timeout > 0:
        raise InvalidInputError(f"the mesh time limit must be positive, got {mesh_timeout}")
    with grasp_database.writer_lock(out):
        database = grasp_database.GraspDatabase.load(out)
        jobs, skipped, planned_hashes = [], 0, set()
        for path in paths:
            try:
                sha = grasp_rows.file_sha256(path)
            except OSError:
                sha = None  # the task records why
            if sha is not None and sha in planned_hashes:
                skipped += 1  # the same bytes under another name: planned once
                continue
            todo = [pair for pair in pairs if sha is None or not database.done(
                sha, grasp_rows.options_hash(grasp_rows.combination_options(options, *pair), load))]
            if todo:
                jobs.append((path, todo, sha))
                planned_hashes.add(sha)
            else:
                skipped += 1
        writer = _Writer(out, len(jobs), database.failed_keys())
        counts = {"grasps": 0, "failed": 0, "timed_out": 0, "no_grasp": 0, "done": 0}
        timed_out = grasp_rows.timeout_reason(mesh_timeout)

        def take(rows):
            writer.add(rows)
            counts["done"] += 1
            counts["grasps"] += sum(r["status"] == "grasp" for r in rows)
            counts["failed"] += any(r["status"] == "failed" for r in rows)
            counts["timed_out"] += any(r["reason"] == timed_out for r in rows)
            counts["no_grasp"] += sum(r["status"] == "no_grasp" for r in rows)
            if progress is not None:
                progress(counts["done"], len(jobs), counts["grasps"], counts["failed"])

        tasks_s = 0.0
        try:
            if jobs:
                limits = {"max_triangles": max_triangles, "max_pieces": max_pieces, "load": load}
                tasks_s = _run(jobs, options, limits, take, scheduler, workers, synchronous, mesh_timeout)
        except DatabaseWriteError:
            raise  # the disk refused a part: writing the rest now would fail the same way
        except BaseException:
            with contextlib.suppress(Exception):  # keep what was planned if it can be; the error stands
                writer.flush()
            raise
        writer.flush()
    wall = time.perf_counter() - t0
    return {"meshes": len(paths), "skipped": skipped, "planned": counts["done"], "grasps": counts["grasps"],
            "failed": counts["failed"], "timed_out": counts["timed_out"], "no_grasp": counts["no_grasp"],
            "wall_s": wall, "tasks_s": tasks_s, "objects_per_s": counts["done"] / wall if wall > 0 else 0.0,
            "parts": writer.parts, "failures_replaced": writer.replaced}


def _run(jobs, options, limits, take, scheduler, workers, synchronous, mesh_timeout) -> float:
    """The tasks on Dask: synchronously, on a running scheduler, or on an embedded local cluster.

    Returns the seconds from the first task submitted to the last result (the cluster's start excluded).
    """
    if synchronous:
        return _run_here(jobs, options, limits, take, mesh_timeout)
    from distributed import Client, LocalCluster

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
        return _run_on(client, jobs, options, limits, take, mesh_timeout)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _run_here(jobs, options, limits, take, mesh_timeout) -> float:
    """The tasks one after another in this process, each in a thread of its own that is waited on for
    its time limit and :data:`HARD_GRACE_SECONDS` (a plan stops at the limit by itself; a task stuck
    elsewhere is left running, its result discarded)."""
    import dask

    from formclosure_ros.catalogue.grasp_rows import failed_rows, object_rows, timeout_reason

    t0 = time.perf_counter()
    for path, pairs, sha in jobs:
        box: dict = {}

        def task(path=path, pairs=pairs, sha=sha, box=box):
            try:
                task_rows = dask.delayed(object_rows, pure=True)(path, pairs, options, sha,
                                                                 time_limit=mesh_timeout, **limits)
                box["rows"] = task_rows.compute(scheduler="synchronous")
            except Exception as exc:  # as a worker's failure is recorded: the mesh's reason
                box["rows"] = failed_rows(path, sha, pairs, options,
                                          f"the task failed: {type(exc).__name__}: {exc}", limits["load"])

        thread = threading.Thread(target=task, name=f"formclosure-batch {path}", daemon=True)
        thread.start()
        thread.join(mesh_timeout + HARD_GRACE_SECONDS)
        if "rows" in box:
            take(box["rows"])
        else:
            logging.getLogger(__name__).warning("%s: still running after its time limit, left behind", path)
            take(failed_rows(path, sha, pairs, options, timeout_reason(mesh_timeout), limits["load"]))
    return time.perf_counter() - t0


def _run_on(client, jobs, options, limits, take, mesh_timeout) -> float:
    """The tasks on the workers of ``client``: as many at a time as the workers there have threads, each
    given up :data:`HARD_GRACE_SECONDS` past its time limit counted from when it was first seen running
    (on a worker with no more tasks than threads; its worker process then ended, so that a fresh one
    runs the next tasks)."""
    from dask.base import tokenize
    from distributed import wait

    from formclosure_ros.catalogue.grasp_rows import failed_rows, object_rows, timeout_reason

    pending = list(reversed(jobs))
    running: dict = {}  # future -> [job, the time it was first seen running, its worker]
    t0 = time.perf_counter()
    last_look, no_workers_since, ending = 0.0, None, []
    while pending or running:
        threads = client.nthreads()  # the workers there now: none is given more tasks than it runs at once
        while pending and len(running) < max(1, sum(threads.values())):
            path, pairs, sha = job = pending.pop()
            # Keys name the whole task: two batches with other options on one scheduler never share a result.
            key = f"formclosure-object-{tokenize(path, pairs, options, sha, limits, mesh_timeout)}"
            future = client.submit(object_rows, path, pairs, options, sha, time_limit=mesh_timeout, key=key,
                                   **limits)
            running[future] = [job, None, None]
        try:
            done = wait(list(running), timeout=POLL_SECONDS, return_when="FIRST_COMPLETED").done
        except TimeoutError:
            done = set()
        for future in done:
            path, pairs, sha = running.pop(future)[0]
            try:
                rows = future.result()
            except Exception as exc:  # the worker died or the task raised: the mesh's reason is recorded
                rows = failed_rows(path, sha, pairs, options, f"the task failed: {type(exc).__name__}: {exc}",
                                   limits["load"])
            take(rows)
        now = time.monotonic()
        if not running or now - last_look < POLL_SECONDS:
            continue
        last_look = now
        processing = client.processing()
        where = {key: worker for worker, keys in processing.items() for key in keys}
        # A worker's processing tasks are running when they are no more than its threads; beyond that
        # some wait behind others (a worker that came back while tasks were rescheduled), and no clock
        # starts on it until they are few enough.
        running_on = {worker for worker, keys in processing.items() if len(keys) <= threads.get(worker, 1)}
        stuck = []
        for future, state in running.items():
            worker = where.get(future.key)
            if worker is not None and worker != state[2] and worker in running_on:
                state[1], state[2] = now, worker  # started, or started again on another worker
            elif state[1] is not None and now - state[1] > mesh_timeout + HARD_GRACE_SECONDS \
                    and not future.done():
                stuck.append(future)
        for future in stuck:
            (path, pairs, sha), _, worker = running.pop(future)
            future.cancel()
            take(failed_rows(path, sha, pairs, options, timeout_reason(mesh_timeout), limits["load"]))
            ending.append(_replace_worker(client, worker, path))
        if where or client.nthreads():
            no_workers_since = None
        elif no_workers_since is None:
            no_workers_since = now
        elif now - no_workers_since > mesh_timeout + HARD_GRACE_SECONDS:  # none came back: give up
            for future, (job, _, _) in list(running.items()):
                future.cancel()
                pending.append(job)
            for path, pairs, sha in reversed(pending):
                take(failed_rows(path, sha, pairs, options, "no Dask worker left to run it", limits["load"]))
            break
    for thread in ending:  # a nanny answers at once; a worker that does not is left to the client's close
        thread.join(ENDING_SECONDS)
    return time.perf_counter() - t0


def _replace_worker(client, worker: str, path: str) -> threading.Thread:
    """End the process of the worker stuck on the task of ``path``, in a thread of its own (a call to
    an unresponsive worker must not hold up the batch); returns the thread.

    Its nanny kills it (``SIGKILL``: a task stuck in C code holding the GIL is ended too) and starts a
    fresh one; a worker without a nanny is asked to end itself from its event loop (which a task holding
    the GIL blocks) and is gone.
    """
    logging.getLogger(__name__).warning("%s: still running past its time limit, worker %s ended", path,
                                        worker)

    def end():
        try:
            killed = client.run(_kill_worker_process, workers=[worker], nanny=True)
        except Exception:  # the nanny is gone, or is no nanny
            killed = {}
        if not any(killed.values()):
            with contextlib.suppress(Exception):  # gone already, or the client closed
                client.run(_stop_worker, workers=[worker], wait=False)

    thread = threading.Thread(target=end, name=f"formclosure-batch end {worker}", daemon=True)
    thread.start()
    return thread


def _kill_worker_process(dask_worker) -> int | None:
    """Run in a worker's nanny (``dask_worker`` is the nanny): kill its worker process; its pid."""
    pid = dask_worker.pid
    if pid:
        os.kill(pid, signal.SIGKILL)
    return pid


async def _stop_worker() -> None:
    """Run in a worker's event loop (not its busy task thread): end the process now."""
    os._exit(1)


def _import_solver() -> None:
    import formclosure_ros.catalogue.grasp_rows  # noqa: F401  (a worker's first import, timed apart)


class _Writer:
    """Rows to parts of the database: every PART_ROWS rows or FLUSH_SECONDS, and at the end.

    Each ``add`` is one mesh's rows; a part that cannot be written is :class:`DatabaseWriteError`,
    which counts the meshes written before it.
    """

    def __init__(self, out: str, total: int, retried: set[tuple[str, str]] = frozenset()) -> None:
        from formclosure_ros.catalogue import grasp_database
        self._grasp_db = grasp_database
        self.out, self.total, self.rows, self.parts, self._last = out, total, [], 0, time.monotonic()
        self.meshes_written = self._meshes_held = 0
        self._retried = set(retried)  # keys whose old "failed" rows go once their new rows are written
        self.replaced = 0

    def add(self, rows: list[dict]) -> None:
        self.rows += rows
        self._meshes_held += 1
        if len(self.rows) >= self._grasp_db.PART_ROWS or time.monotonic() - self._last > FLUSH_SECONDS:
            self.flush()

    def flush(self) -> None:
        try:
            written = self._grasp_db.write_rows(self.out, self.rows)
        except OSError as exc:
            raise DatabaseWriteError(self.out, exc, self.meshes_written, self.total) from None
        if written is not None:
            self.parts += 1
            again = {(r["mesh_sha256"], r["options_hash"]) for r in self.rows} & self._retried
            if again:
                try:
                    self.replaced += self._grasp_db.drop_rows(self.out, again, keep={written.name})
                except OSError as exc:
                    raise DatabaseWriteError(self.out, exc, self.meshes_written, self.total) from None
                self._retried -= again
        self.meshes_written += self._meshes_held
        self.rows, self._meshes_held, self._last = [], 0, time.monotonic()
