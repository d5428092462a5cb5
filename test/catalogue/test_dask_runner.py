"""formclosure-batch's runner on a real local Dask cluster (distributed, 2 worker processes):
deterministic and resumable, meshes that hang timed out, a hung worker restarted."""

import pathlib

import trimesh

from formclosure_ros.catalogue import dask_runner, grasp_database, grasp_rows


def test_batch_on_a_local_dask_cluster_is_deterministic_and_resumable(meshes, tmp_path, OPTIONS, PAIRS,
                                                                      canonical):
    """Two workers (real distributed processes), embedded or behind a scheduler address, write the rows
    the synchronous run writes; a second run plans nothing; a new mesh alone is planned on the third;
    the broken file is recorded."""
    paths = dask_runner.expand_inputs([str(meshes)])
    assert [p.rsplit("/", 1)[1] for p in paths] == ["box.stl", "broken.stl", "cylinder.stl", "sphere.obj"]
    local = dask_runner.run_batch(paths, str(tmp_path / "local"), PAIRS, OPTIONS, workers=2)
    assert local["planned"] == 4 and local["failed"] == 1 and local["grasps"] == 18
    table = _table(tmp_path / "local")
    synchronous = dask_runner.run_batch(paths, str(tmp_path / "sync"), PAIRS, OPTIONS, synchronous=True)
    assert canonical(grasp_database.GraspDatabase.load(tmp_path / "local")) == \
        canonical(grasp_database.GraspDatabase.load(tmp_path / "sync"))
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
    assert remote["grasps"] == 18 and canonical(grasp_database.GraspDatabase.load(tmp_path / "remote")) == \
        canonical(grasp_database.GraspDatabase.load(tmp_path / "sync"))
    again = dask_runner.run_batch(paths, str(tmp_path / "local"), PAIRS, OPTIONS, workers=2)
    assert (again["planned"], again["skipped"], again["failed"]) == (1, 3, 1)   # the failed one again
    # its new rows replaced the old ones: the table, as any Parquet reader sees it, holds it once
    assert again["failures_replaced"] == len(PAIRS) and _table(tmp_path / "local") == table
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
    rows = _table(tmp_path / "local")
    assert more["failures_replaced"] == len(PAIRS) and len(rows) == len(set(rows))
    assert sum(status == "failed" for _, _, status, _ in rows) == len(PAIRS)


def _table(folder):
    """(mesh, options, status, rank) of every row of every part, sorted: what pandas reads of it."""
    import pyarrow.parquet as pq
    table = pq.read_table(folder, columns=["mesh_sha256", "options_hash", "status", "rank"])
    return sorted(zip(*(table.column(c).to_pylist() for c in table.column_names)))


def _slow_meshes(meshes, tmp_path):
    """box.stl, and copies of other meshes named to hang in the loader and to be slow in the planner."""
    folder = tmp_path / "in"
    folder.mkdir()
    for name, source in (("box.stl", "box.stl"), ("hang.stl", "cylinder.stl"), ("slow.obj", "sphere.obj")):
        (folder / name).write_bytes((meshes / source).read_bytes())
    return [str(folder / name) for name in ("box.stl", "hang.stl", "slow.obj")]


def test_a_mesh_that_hangs_is_timed_out_and_the_batch_goes_on(meshes, tmp_path, monkeypatch, OPTIONS, within):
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
        summary = within(30, lambda: dask_runner.run_batch(paths, str(tmp_path / "db"), [(4, 0.5)],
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


def test_a_hung_dask_worker_is_restarted_and_the_batch_finishes(meshes, tmp_path, monkeypatch, OPTIONS,
                                                                within):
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
        summary = within(60, lambda: dask_runner.run_batch(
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
