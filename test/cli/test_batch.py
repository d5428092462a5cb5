"""The grasp catalogue: rows of verified ranked grasps, the Parquet database, and formclosure-batch on a
real local Dask cluster (distributed, 2 worker processes)."""

import pathlib

import numpy as np
import pytest
import trimesh

from formclosure_ros.catalogue import dask_runner, grasp_database, grasp_rows
from formclosure_ros.cli import batch
from formclosure_ros.common.options import PlanOptions
from formclosure_ros.geometry.mesh import load_object
from formclosure_ros.planning.request import plan_grasp
from formclosure_ros.solver import verification

OPTIONS = PlanOptions(max_grasps=3)
PAIRS = grasp_rows.combinations([3, 4], [0.5])


@pytest.fixture(scope="module")
def meshes(tmp_path_factory):
    """Generated objects in metres, and one file that is not a mesh."""
    folder = tmp_path_factory.mktemp("catalogue")
    trimesh.creation.box(extents=(0.1, 0.06, 0.04)).export(folder / "box.stl")
    trimesh.creation.cylinder(0.03, 0.12, sections=10).export(folder / "cylinder.stl")
    trimesh.creation.icosphere(1, radius=0.05).export(folder / "sphere.obj")
    (folder / "broken.stl").write_bytes(b"solid broken\nfacet normal 0 0 1\n")
    return folder


def _canonical(database):
    """Every row of a database without its timing, in a fixed order."""
    rows = [r for key in database.keys() for r in database.query(*key, status=None)]
    return sorted(tuple((k, repr(v)) for k, v in r.items() if k not in ("plan_seconds", "mesh_path"))
                  for r in rows)


def test_rows_are_the_ranked_grasps_of_a_fresh_plan_each_verified(meshes):
    path = str(meshes / "cylinder.stl")
    rows = grasp_rows.object_rows(path, PAIRS, OPTIONS)
    obj = load_object(path)
    for fingers, mu in PAIRS:
        options = grasp_rows.combination_options(OPTIONS, fingers, mu)
        mine = [r for r in rows if r["fingers"] == fingers]
        fresh = plan_grasp(obj, None, options)
        assert fresh.success and [r["status"] for r in mine] == ["grasp"] * len(fresh.grasps)
        assert [r["rank"] for r in mine] == list(range(len(mine)))
        for row, grasp in zip(mine, fresh.grasps, strict=True):
            assert row["face_indices"] == list(grasp.face_indices)
            np.testing.assert_array_equal(row["contact_points"], grasp.contact_points)
            assert row["epsilon"] == grasp.epsilon
            assert row["options_hash"] == grasp_rows.options_hash(options)
            assert row["mesh_sha256"] == grasp_rows.file_sha256(path)
            assert row["triangles"] == len(obj.mesh.faces)
            assert not verification.contact_problems(obj, row["face_indices"], row["contact_points"],
                                                     row["torque_scale"], options)
        epsilons = [r["epsilon"] for r in mine]
        assert epsilons == sorted(epsilons, reverse=True)


def test_a_grasp_that_fails_the_checks_is_not_written(meshes, monkeypatch):
    monkeypatch.setattr(grasp_rows, "contact_problems", lambda *args: ["pretend: inside the solid"])
    rows = grasp_rows.object_rows(str(meshes / "box.stl"), [(4, 0.5)], OPTIONS)
    assert [r["status"] for r in rows] == ["no_grasp"]
    assert rows[0]["unverified_dropped"] == 3 and "independent checks" in rows[0]["reason"]


def test_bad_files_give_failed_rows_with_the_reason(meshes, tmp_path):
    broken = grasp_rows.object_rows(str(meshes / "broken.stl"), PAIRS, OPTIONS)
    assert [r["status"] for r in broken] == ["failed", "failed"]
    assert "no triangles" in broken[0]["reason"] and broken[0]["mesh_sha256"]
    assert {r["options_hash"] for r in broken} == {grasp_rows.options_hash(
        grasp_rows.combination_options(OPTIONS, f, mu)) for f, mu in PAIRS}
    missing = grasp_rows.object_rows(str(tmp_path / "missing.stl"), [(4, 0.5)], OPTIONS)
    assert missing[0]["status"] == "failed" and "cannot read" in missing[0]["reason"]


def test_a_file_changed_while_it_is_read_and_a_failing_plan_are_recorded(meshes, tmp_path, monkeypatch):
    path = tmp_path / "moving.stl"
    trimesh.creation.box(extents=(0.1, 0.06, 0.04)).export(path)
    real_load = grasp_rows.load_object

    def load_then_replace(name, **limits):
        obj = real_load(name, **limits)
        trimesh.creation.icosphere(1, radius=0.05).export(path)   # replaced after it was read
        return obj

    monkeypatch.setattr(grasp_rows, "load_object", load_then_replace)
    rows = grasp_rows.object_rows(str(path), [(4, 0.5)], OPTIONS)
    assert [r["status"] for r in rows] == ["failed"] and "changed while" in rows[0]["reason"]
    monkeypatch.setattr(grasp_rows, "load_object", real_load)

    def broken_plan(*args, **kwargs):
        raise RuntimeError("a solver bug")

    monkeypatch.setattr(grasp_rows, "plan_grasp", broken_plan)
    rows = grasp_rows.object_rows(str(meshes / "box.stl"), PAIRS, OPTIONS)
    assert [r["status"] for r in rows] == ["failed", "failed"] and "a solver bug" in rows[0]["reason"]
    assert rows[0]["mesh_sha256"] == grasp_rows.file_sha256(meshes / "box.stl")


def test_the_options_hash_ignores_the_time_limit_only():
    base = grasp_rows.options_hash(OPTIONS)
    assert grasp_rows.options_hash(PlanOptions(max_grasps=3, max_planning_time=60.0)) == base
    for changed in (dict(seed=1), dict(cone_edges=6), dict(max_grasps=2), dict(fingertip_radius=0.01)):
        assert grasp_rows.options_hash(PlanOptions(**{"max_grasps": 3, **changed})) != base, changed


def test_the_database_round_trips_and_answers_queries(meshes, tmp_path):
    rows = grasp_rows.object_rows(str(meshes / "box.stl"), PAIRS, OPTIONS)
    rows += grasp_rows.object_rows(str(meshes / "broken.stl"), PAIRS, OPTIONS)
    assert grasp_database.scan(tmp_path / "db") == []
    grasp_database.write_rows(tmp_path / "db", rows)
    first = grasp_database.scan(tmp_path / "db")
    database = grasp_database.GraspDatabase.load(tmp_path / "db")
    assert len(database) == len(rows)
    assert _canonical(database) == _canonical(grasp_database.GraspDatabase(rows))
    sha = rows[0]["mesh_sha256"]
    key = grasp_rows.options_hash(grasp_rows.combination_options(OPTIONS, 4, 0.5))
    found = database.query(sha, key)
    assert [r["rank"] for r in found] == [0, 1, 2] and all(r["fingers"] == 4 for r in found)
    assert database.query(sha, fingers=3, mu=0.5)[0]["fingers"] == 3
    assert database.query("0" * 64) == []
    summary = {(s.mesh_path.rsplit("/", 1)[1], s.fingers): s for s in database.summaries()}
    box = summary["box.stl", 4]
    assert box.grasps == 3 and box.epsilon_max >= box.epsilon_min
    assert summary["broken.stl", 3].status == "failed" and "no triangles" in summary["broken.stl", 3].reason
    grasp_database.write_rows(tmp_path / "db", rows[:1])          # a rank written twice (two batches, say)
    assert len(grasp_database.scan(tmp_path / "db")) == len(first) + 1
    again = grasp_database.GraspDatabase.load(tmp_path / "db")
    assert len(again) == len(rows) and [r["rank"] for r in again.query(sha, key)] == [0, 1, 2]


def test_a_part_that_is_not_a_grasp_table_is_refused(tmp_path):
    (tmp_path / "part-bad.parquet").write_bytes(b"not parquet")
    with pytest.raises(Exception, match="not readable"):
        grasp_database.GraspDatabase.load(tmp_path)


def test_winding_number_in_blocks_is_the_same(monkeypatch):
    mesh = trimesh.creation.icosphere(2)
    points = np.array([[0, 0, 0], [2.0, 0, 0], [0.5, 0.2, 0.1]])
    whole = verification.winding_number(mesh.vertices, mesh.faces, points)
    monkeypatch.setattr(verification, "_PAIRS_PER_BLOCK", 7)
    np.testing.assert_allclose(verification.winding_number(mesh.vertices, mesh.faces, points), whole,
                               atol=1e-12)
    np.testing.assert_allclose(whole, [1.0, 0.0, 1.0], atol=1e-9)


def test_batch_on_a_local_dask_cluster_is_deterministic_and_resumable(meshes, tmp_path):
    """Two workers (real distributed processes), embedded or behind a scheduler address, write the rows
    the synchronous run writes; a second run plans nothing; a new mesh alone is planned on the third;
    the broken file is recorded."""
    paths = dask_runner.expand_inputs([str(meshes)])
    assert [p.rsplit("/", 1)[1] for p in paths] == ["box.stl", "broken.stl", "cylinder.stl", "sphere.obj"]
    local = dask_runner.run_batch(paths, str(tmp_path / "local"), PAIRS, OPTIONS, workers=2)
    assert local["planned"] == 4 and local["failed"] == 1 and local["grasps"] == 18
    synchronous = dask_runner.run_batch(paths, str(tmp_path / "sync"), PAIRS, OPTIONS, synchronous=True)
    assert _canonical(grasp_database.GraspDatabase.load(tmp_path / "local")) == \
        _canonical(grasp_database.GraspDatabase.load(tmp_path / "sync"))
    assert synchronous["grasps"] == 18
    from distributed import LocalCluster
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        remote = dask_runner.run_batch(paths, str(tmp_path / "remote"), PAIRS, OPTIONS,
                                       scheduler=cluster.scheduler_address)
        other = dask_runner.run_batch(paths, str(tmp_path / "other"), [(4, 0.8)], OPTIONS,
                                      scheduler=cluster.scheduler_address)   # the same scheduler
    other_rows = grasp_database.GraspDatabase.load(tmp_path / "other")
    assert other["planned"] == 4
    assert {r["mu"] for k in other_rows.keys() for r in other_rows.query(*k)} == {0.8}
    assert remote["grasps"] == 18 and _canonical(grasp_database.GraspDatabase.load(tmp_path / "remote")) == \
        _canonical(grasp_database.GraspDatabase.load(tmp_path / "sync"))
    again = dask_runner.run_batch(paths, str(tmp_path / "local"), PAIRS, OPTIONS, workers=2)
    assert (again["planned"], again["skipped"], again["failed"]) == (1, 3, 1)   # the failed one again
    copy = tmp_path / "copy of box.stl"
    copy.write_bytes(pathlib.Path(paths[0]).read_bytes())     # the same bytes: planned once, not twice
    twice = dask_runner.run_batch([paths[0], str(copy)], str(tmp_path / "twice"), PAIRS, OPTIONS,
                                  synchronous=True)
    assert (twice["planned"], twice["skipped"]) == (1, 1)
    extra = tmp_path / "extra.stl"
    trimesh.creation.box(extents=(0.2, 0.1, 0.05)).export(extra)
    more = dask_runner.run_batch([*paths, str(extra)], str(tmp_path / "local"), PAIRS, OPTIONS,
                                 synchronous=True)
    assert (more["planned"], more["skipped"]) == (2, 3)      # the new mesh, and the failed one again


def test_the_command_line(meshes, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(dask_runner, "SCHEDULER_TIMEOUT", 1)
    manifest = tmp_path / "meshes.txt"
    manifest.write_text(f"# two meshes\n{meshes / 'box.stl'}\n\n{meshes / 'broken.stl'}\n")
    out = str(tmp_path / "db")
    code = batch.main([str(manifest), "--out", out, "--fingers", "4", "--mu", "0.5", "--grasps", "2",
                       "--synchronous"])
    assert code == batch.EXIT_FAILURES                      # the broken file
    assert "2 meshes (0 already in" in capsys.readouterr().out
    assert batch.main(["--summary", out]) == 0
    text = capsys.readouterr().out
    assert "box.stl" in text and "2 grasps, epsilon" in text and "failed: mesh has no triangles" in text
    for argv, words in ((["--out", out], "at least one INPUT"), ([str(meshes)], "--out"),
                        ([str(tmp_path / "nothing"), "--out", out], "no such file"),
                        ([str(meshes), "--out", out, "--fingers", "2"], "finger"),
                        ([str(meshes), "--out", out, "--mu", "-1"], "friction_coefficient"),
                        ([str(meshes), "--out", out, "--mesh-timeout", "0"], "--mesh-timeout must be"),
                        ([str(meshes), "--out", out, "--max-pieces", "0"], "--max-pieces must be at least 1"),
                        ([str(meshes), "--out", str(tmp_path / "db2"), "--scheduler", "tcp://127.0.0.1:9"],
                         "cannot reach the Dask scheduler"),
                        ([str(meshes), "--out", str(manifest)], "is a file"),
                        (["--summary", str(tmp_path / "none")], "no grasp database")):
        assert batch.main(argv) == batch.EXIT_BAD_INPUT, argv
        err = capsys.readouterr().err.strip()
        assert err.startswith("formclosure-batch: error:") and words in err and "\n" not in err, err


def _within(seconds, work, fifos=()):
    """Run ``work()`` in a thread; fail if it has not returned after ``seconds`` (a read blocked on one
    of ``fifos`` is then released by opening its write end, so that the thread ends)."""
    import os
    import threading
    box = {}

    def run():
        try:
            box["value"] = work()
        except BaseException as exc:  # noqa: B902  (re-raised in the test's thread)
            box["error"] = exc

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    thread.join(seconds)
    if thread.is_alive():
        for fifo in fifos:
            try:
                os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
            except OSError:
                pass
        thread.join(5)
        pytest.fail(f"still blocked after {seconds} s")
    if "error" in box:
        raise box["error"]
    return box["value"]


def test_a_fifo_a_device_or_a_folder_is_never_opened_as_a_mesh(meshes, tmp_path, capsys):
    """A FIFO in a folder or a manifest, a device and a folder in a manifest are recorded as failed with
    the reason, without being opened; a FIFO on the command line or as the manifest is refused (exit 2)."""
    import os
    folder = tmp_path / "in"
    folder.mkdir()
    (folder / "box.stl").write_bytes((meshes / "box.stl").read_bytes())
    os.mkfifo(folder / "pipe.stl")
    os.mkfifo(tmp_path / "listed.obj")
    (tmp_path / "folder.stl").mkdir()
    manifest = tmp_path / "list.txt"
    manifest.write_text("listed.obj\n/dev/null\nfolder.stl\n")
    fifos = [folder / "pipe.stl", tmp_path / "listed.obj"]
    with pytest.raises(OSError, match="not a regular file \\(a FIFO\\)"):
        _within(10, lambda: grasp_rows.file_sha256(folder / "pipe.stl"), fifos)
    out = str(tmp_path / "db")
    code = _within(60, lambda: batch.main([str(folder), str(manifest), "--out", out, "--fingers", "4",
                                           "--grasps", "1", "--synchronous"]), fifos)
    assert code == batch.EXIT_FAILURES
    assert "5 meshes (0 already in" in capsys.readouterr().out
    database = grasp_database.GraspDatabase.load(out)
    rows = {pathlib.Path(r["mesh_path"]).name: r
            for k in database.keys() for r in database.query(*k, status=None)}
    assert rows["box.stl"]["status"] == "grasp"
    assert rows["pipe.stl"]["status"] == "failed"
    assert "not a regular file (a FIFO)" in rows["pipe.stl"]["reason"]
    assert rows["listed.obj"]["status"] == "failed" and "(a FIFO)" in rows["listed.obj"]["reason"]
    assert "(a character device)" in rows["null"]["reason"]
    assert "(a directory)" in rows["folder.stl"]["reason"]
    os.mkfifo(tmp_path / "fifo.txt")
    fifos.append(tmp_path / "fifo.txt")
    for given, words in ((folder / "pipe.stl", "not a regular file (a FIFO)"),
                         (tmp_path / "fifo.txt", "the manifest"), ("/dev/null", "a character device")):
        assert _within(10, lambda: batch.main([str(given), "--out", out, "--synchronous"]), fifos) == \
            batch.EXIT_BAD_INPUT, given
        err = capsys.readouterr().err.strip()
        assert err.startswith("formclosure-batch: error:") and words in err and "\n" not in err, err


def _slow_meshes(meshes, tmp_path):
    """box.stl, and copies of other meshes named to hang in the loader and to be slow in the planner."""
    folder = tmp_path / "in"
    folder.mkdir()
    for name, source in (("box.stl", "box.stl"), ("hang.stl", "cylinder.stl"), ("slow.obj", "sphere.obj")):
        (folder / name).write_bytes((meshes / source).read_bytes())
    return [str(folder / name) for name in ("box.stl", "hang.stl", "slow.obj")]


def test_a_mesh_that_hangs_is_timed_out_and_the_batch_goes_on(meshes, tmp_path, monkeypatch):
    """Synchronously: a plan slower than the time limit is cancelled at it (the planner's cancel); a
    load that cannot be interrupted is left behind at the limit and a grace; both are recorded."""
    import threading
    import time
    release = threading.Event()
    real_load, real_plan = grasp_rows.load_object, grasp_rows.plan_grasp

    def load(path, **limits):
        if pathlib.Path(path).name == "hang.stl":
            release.wait(60)                      # not interruptible: the batch must not wait for it
        return real_load(path, **limits)

    def plan(obj, faces, options, **kwargs):
        if pathlib.Path(obj.path).name == "slow.obj":
            assert kwargs["budget"].cancel.wait(60)  # as slow as the planner's own limit allows
        return real_plan(obj, faces, options, **kwargs)

    monkeypatch.setattr(grasp_rows, "load_object", load)
    monkeypatch.setattr(grasp_rows, "plan_grasp", plan)
    monkeypatch.setattr(dask_runner, "HARD_GRACE_SECONDS", 0.5)
    paths = _slow_meshes(meshes, tmp_path)
    t0 = time.perf_counter()
    try:
        summary = _within(30, lambda: dask_runner.run_batch(paths, str(tmp_path / "db"), [(4, 0.5)],
                                                            OPTIONS, synchronous=True, mesh_timeout=1.0))
    finally:
        release.set()
    wall = time.perf_counter() - t0
    assert (summary["planned"], summary["failed"], summary["timed_out"]) == (3, 2, 2)
    assert wall < 6.0, wall
    summaries = {pathlib.Path(s.mesh_path).name: s for s in grasp_database.GraspDatabase.load(tmp_path / "db")
                 .summaries()}
    assert summaries["box.stl"].grasps == 3
    for name in ("hang.stl", "slow.obj"):
        assert summaries[name].status == "failed" and summaries[name].reason == "timed out after 1 s", name


def test_a_hung_dask_worker_is_restarted_and_the_batch_finishes(meshes, tmp_path, monkeypatch):
    """On a real cluster, a task stuck where nothing can interrupt it (in C, holding the GIL: the worker's
    own event loop is stuck too) is recorded at the time limit and its worker process killed by its
    nanny, which starts a fresh one: the batch finishes, with every worker back."""
    import os
    import time

    from distributed import Client, LocalCluster

    def hang_in_the_loader():                     # run in each worker: the parent's patches do not reach it
        import re

        from formclosure_ros.catalogue import grasp_rows as worker_catalogue
        real = worker_catalogue.load_object

        def load(path, **limits):
            if str(path).endswith("/hang.stl"):   # stuck in C code holding the GIL (for years)
                re.match(r"(a+)+$", "a" * 60 + "b")
            return real(path, **limits)

        worker_catalogue.load_object = load

    monkeypatch.setattr(dask_runner, "HARD_GRACE_SECONDS", 0.5)
    paths = _slow_meshes(meshes, tmp_path)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        client.run(hang_in_the_loader)

        def pids():
            try:
                return set(client.run(os.getpid).values())
            except Exception:                     # a worker going away meanwhile
                return set()

        before = pids()
        t0 = time.perf_counter()
        summary = _within(60, lambda: dask_runner.run_batch(
            paths, str(tmp_path / "db"), [(4, 0.5)], OPTIONS, scheduler=cluster.scheduler_address,
            mesh_timeout=1.0))
        wall = time.perf_counter() - t0
        deadline = time.monotonic() + 30
        while (len(pids()) != 2 or pids() == before) and time.monotonic() < deadline:
            time.sleep(0.1)
        after = pids()
    assert (summary["planned"], summary["failed"], summary["timed_out"]) == (3, 1, 1)
    assert len(after) == 2 and len(after & before) == 1   # one worker process was replaced
    assert wall < 10, wall
    summaries = {pathlib.Path(s.mesh_path).name: s for s in grasp_database.GraspDatabase.load(tmp_path / "db")
                 .summaries()}
    assert summaries["box.stl"].grasps == 3 and summaries["slow.obj"].grasps == 3
    assert summaries["hang.stl"].status == "failed" and summaries["hang.stl"].reason == "timed out after 1 s"


def test_two_batches_into_one_database_at_once_write_each_row_once(meshes, tmp_path, monkeypatch, capsys):
    """While a batch writes a database, another (a thread here, a process below) is refused in one line
    naming the first one's process; the database then holds the rows of one batch."""
    import os
    import subprocess
    import sys
    import threading

    import pyarrow.parquet as pq
    started, release, calls = threading.Event(), threading.Event(), []
    real_plan = grasp_rows.plan_grasp

    def plan(*args, **kwargs):
        calls.append(1)
        if len(calls) == 1:                       # the first batch stays inside its plan for a while
            started.set()
            release.wait(30)
        return real_plan(*args, **kwargs)

    monkeypatch.setattr(grasp_rows, "plan_grasp", plan)
    out = str(tmp_path / "db")
    argv = [str(meshes / "box.stl"), "--out", out, "--fingers", "4", "--grasps", "2", "--synchronous"]
    first = {}
    thread = threading.Thread(target=lambda: first.update(code=batch.main(argv)), daemon=True)
    thread.start()
    assert started.wait(30)
    try:
        second = batch.main(argv)
    finally:
        release.set()
        thread.join(30)
    assert first["code"] == 0 and second == batch.EXIT_BAD_INPUT
    err = capsys.readouterr().err.strip()
    assert err == f"formclosure-batch: error: database {out} is being written by another batch " \
                  f"(pid {os.getpid()})", err
    assert pq.read_table(out).num_rows == 2 == len(grasp_database.GraspDatabase.load(out))  # once, any reader
    holder = subprocess.Popen([sys.executable, "-c",
                               "import sys\nfrom formclosure_ros.catalogue import grasp_database as db\n"
                               "with db.writer_lock(sys.argv[1]):\n    print('held', flush=True)\n"
                               "    sys.stdin.read()\n", out],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        assert batch.main([str(meshes / "sphere.obj"), "--out", out, "--synchronous"]) == batch.EXIT_BAD_INPUT
        assert f"another batch (pid {holder.pid})" in capsys.readouterr().err
    finally:
        holder.communicate("", timeout=30)
    assert batch.main([str(meshes / "sphere.obj"), "--out", out, "--fingers", "4", "--grasps", "1",
                       "--synchronous"]) == 0     # released with the process
    capsys.readouterr()


def test_the_database_keeps_the_rows_of_one_plan_per_mesh_and_options(meshes):
    """Rows of two plans of one mesh and options (two batches that ran at once before the lock, a part
    copied by hand) are not mixed: the first plan's rows, each rank once; a failure repeated is one row."""
    rows = grasp_rows.object_rows(str(meshes / "box.stl"), [(4, 0.5)], OPTIONS)
    assert len(rows) == 3
    shorter = [dict(r, plan_seconds=r["plan_seconds"] + 1.0, epsilon=r["epsilon"] / 2) for r in rows[:2]]
    none = [dict(rows[0], status="no_grasp", rank=-1, plan_seconds=9.0, face_indices=[], reason="none")]
    failed = grasp_rows.failed_rows(str(meshes / "box.stl"), rows[0]["mesh_sha256"], [(4, 0.5)], OPTIONS, "x")
    key = rows[0]["mesh_sha256"], rows[0]["options_hash"]
    for mixed, kept in ((shorter + rows + none, shorter), (rows + shorter + rows, rows), (none + rows, none)):
        database = grasp_database.GraspDatabase(failed + mixed + failed)
        assert [r for r in database.query(*key, status=None) if r["status"] != "failed"] == kept
        assert len(database.query(*key, status="failed")) == 1


def test_a_write_error_keeps_what_was_written_and_ends_in_one_line(meshes, tmp_path, monkeypatch, capsys):
    """The disk fills up at the second part: the first part's rows stay, the partial file is removed,
    and the command line says in one line how many meshes were written and that a re-run plans the rest."""
    import errno

    import pyarrow.parquet as pq
    real_write, calls = pq.write_table, []

    def write_table(table, where, **kwargs):
        calls.append(where)
        real_write(table, where, **kwargs)        # a partial file on disk, then the error
        if len(calls) == 2:
            raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(pq, "write_table", write_table)
    monkeypatch.setattr(dask_runner, "FLUSH_SECONDS", -1.0)       # a part after every mesh
    out = tmp_path / "db"
    argv = [str(meshes / name) for name in ("box.stl", "cylinder.stl", "sphere.obj")]
    code = batch.main([*argv, "--out", str(out), "--fingers", "4", "--grasps", "2", "--synchronous"])
    captured = capsys.readouterr()
    assert code == batch.EXIT_FAILURES and captured.out == ""
    err = captured.err.strip()
    assert err == (f"formclosure-batch: error: cannot write the grasp database {out}: No space left on "
                   "device; the rows of 1 of 3 meshes were written, 2 were not (a re-run plans them)"), err
    assert len(calls) == 2 and not [p for p in out.iterdir() if p.name.endswith(".tmp")]
    written = grasp_database.GraspDatabase.load(out)
    assert {r["mesh_path"] for k in written.keys() for r in written.query(*k)} == {argv[0]}
    assert len(written) == 2
    monkeypatch.setattr(pq, "write_table", real_write)
    assert batch.main([*argv, "--out", str(out), "--fingers", "4", "--grasps", "2", "--synchronous"]) == 0
    assert "3 meshes (1 already in" in capsys.readouterr().out


def test_a_mesh_of_more_pieces_than_max_pieces_is_failed_before_its_clean_up(tmp_path, capsys):
    """The CoACD torus holds 11 convex pieces: with --max-pieces 10 it is failed, naming the limit."""
    torus = pathlib.Path(__file__).resolve().parents[1] / "meshes" / "torus_coacd.obj"
    out = str(tmp_path / "db")
    code = batch.main([str(torus), "--out", out, "--max-pieces", "10", "--synchronous", "--grasps", "1"])
    assert code == batch.EXIT_FAILURES
    rows = grasp_database.GraspDatabase.load(out).query(grasp_rows.file_sha256(torus), status="failed")
    assert rows and "more than max_pieces = 10" in rows[0]["reason"], rows


def test_a_lock_file_that_cannot_be_written_is_one_line(meshes, tmp_path, monkeypatch, capsys):
    """A full disk before anything is planned: the lock file's pid cannot be written (a traceback
    before); one line, exit 2, nothing planned."""
    import errno
    import os

    def full(*args):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "pwrite", full)
    code = batch.main([str(meshes / "box.stl"), "--out", str(tmp_path / "db"), "--synchronous"])
    err = capsys.readouterr().err.strip()
    assert code == batch.EXIT_BAD_INPUT
    assert err == f"formclosure-batch: error: cannot write the grasp database {tmp_path / 'db'}: " \
                  "No space left on device", err
