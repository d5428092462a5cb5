"""The grasp catalogue: rows of verified ranked grasps, the Parquet database, and formclosure-batch on a
real local Dask cluster (distributed, 2 worker processes)."""

import pathlib

import numpy as np
import pytest
import trimesh

from formclosure_ros.beyond import catalogue, catalogue_batch, grasp_db
from formclosure_ros.beyond.request import plan_grasp
from formclosure_ros.cli import batch
from formclosure_ros.core import verification
from formclosure_ros.core.mesh import load_object
from formclosure_ros.core.options import PlanOptions

OPTIONS = PlanOptions(max_grasps=3)
PAIRS = catalogue.combinations([3, 4], [0.5])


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
    rows = catalogue.object_rows(path, PAIRS, OPTIONS)
    obj = load_object(path)
    for fingers, mu in PAIRS:
        options = catalogue.combination_options(OPTIONS, fingers, mu)
        mine = [r for r in rows if r["fingers"] == fingers]
        fresh = plan_grasp(obj, None, options)
        assert fresh.success and [r["status"] for r in mine] == ["grasp"] * len(fresh.grasps)
        assert [r["rank"] for r in mine] == list(range(len(mine)))
        for row, grasp in zip(mine, fresh.grasps, strict=True):
            assert row["face_indices"] == list(grasp.face_indices)
            np.testing.assert_array_equal(row["contact_points"], grasp.contact_points)
            assert row["epsilon"] == grasp.epsilon
            assert row["options_hash"] == catalogue.options_hash(options)
            assert row["mesh_sha256"] == catalogue.file_sha256(path)
            assert row["triangles"] == len(obj.mesh.faces)
            assert not verification.contact_problems(obj, row["face_indices"], row["contact_points"],
                                                     row["torque_scale"], options)
        epsilons = [r["epsilon"] for r in mine]
        assert epsilons == sorted(epsilons, reverse=True)


def test_a_grasp_that_fails_the_checks_is_not_written(meshes, monkeypatch):
    monkeypatch.setattr(catalogue, "contact_problems", lambda *args: ["pretend: inside the solid"])
    rows = catalogue.object_rows(str(meshes / "box.stl"), [(4, 0.5)], OPTIONS)
    assert [r["status"] for r in rows] == ["no_grasp"]
    assert rows[0]["unverified_dropped"] == 3 and "independent checks" in rows[0]["reason"]


def test_bad_files_give_failed_rows_with_the_reason(meshes, tmp_path):
    broken = catalogue.object_rows(str(meshes / "broken.stl"), PAIRS, OPTIONS)
    assert [r["status"] for r in broken] == ["failed", "failed"]
    assert "no triangles" in broken[0]["reason"] and broken[0]["mesh_sha256"]
    assert {r["options_hash"] for r in broken} == {catalogue.options_hash(
        catalogue.combination_options(OPTIONS, f, mu)) for f, mu in PAIRS}
    missing = catalogue.object_rows(str(tmp_path / "missing.stl"), [(4, 0.5)], OPTIONS)
    assert missing[0]["status"] == "failed" and "cannot read" in missing[0]["reason"]


def test_a_file_changed_while_it_is_read_and_a_failing_plan_are_recorded(meshes, tmp_path, monkeypatch):
    path = tmp_path / "moving.stl"
    trimesh.creation.box(extents=(0.1, 0.06, 0.04)).export(path)
    real_load = catalogue.load_object

    def load_then_replace(name, **limits):
        obj = real_load(name, **limits)
        trimesh.creation.icosphere(1, radius=0.05).export(path)   # replaced after it was read
        return obj

    monkeypatch.setattr(catalogue, "load_object", load_then_replace)
    rows = catalogue.object_rows(str(path), [(4, 0.5)], OPTIONS)
    assert [r["status"] for r in rows] == ["failed"] and "changed while" in rows[0]["reason"]
    monkeypatch.setattr(catalogue, "load_object", real_load)

    def broken_plan(*args, **kwargs):
        raise RuntimeError("a solver bug")

    monkeypatch.setattr(catalogue, "plan_grasp", broken_plan)
    rows = catalogue.object_rows(str(meshes / "box.stl"), PAIRS, OPTIONS)
    assert [r["status"] for r in rows] == ["failed", "failed"] and "a solver bug" in rows[0]["reason"]
    assert rows[0]["mesh_sha256"] == catalogue.file_sha256(meshes / "box.stl")


def test_the_options_hash_ignores_the_time_limit_only():
    base = catalogue.options_hash(OPTIONS)
    assert catalogue.options_hash(PlanOptions(max_grasps=3, max_planning_time=60.0)) == base
    for changed in (dict(seed=1), dict(cone_edges=6), dict(max_grasps=2), dict(fingertip_radius=0.01)):
        assert catalogue.options_hash(PlanOptions(**{"max_grasps": 3, **changed})) != base, changed


def test_the_database_round_trips_and_answers_queries(meshes, tmp_path):
    rows = catalogue.object_rows(str(meshes / "box.stl"), PAIRS, OPTIONS)
    rows += catalogue.object_rows(str(meshes / "broken.stl"), PAIRS, OPTIONS)
    assert grasp_db.signature(tmp_path / "db") == ()
    grasp_db.write_rows(tmp_path / "db", rows)
    first = grasp_db.signature(tmp_path / "db")
    database = grasp_db.GraspDatabase.load(tmp_path / "db")
    assert len(database) == len(rows)
    assert _canonical(database) == _canonical(grasp_db.GraspDatabase(rows))
    sha = rows[0]["mesh_sha256"]
    key = catalogue.options_hash(catalogue.combination_options(OPTIONS, 4, 0.5))
    found = database.query(sha, key)
    assert [r["rank"] for r in found] == [0, 1, 2] and all(r["fingers"] == 4 for r in found)
    assert database.query(sha, fingers=3, mu=0.5)[0]["fingers"] == 3
    assert database.query("0" * 64) == []
    summary = {(s.mesh_path.rsplit("/", 1)[1], s.fingers): s for s in database.summaries()}
    box = summary["box.stl", 4]
    assert box.grasps == 3 and box.epsilon_max >= box.epsilon_min
    assert summary["broken.stl", 3].status == "failed" and "no triangles" in summary["broken.stl", 3].reason
    grasp_db.write_rows(tmp_path / "db", rows[:1])          # a rank written twice (two batches, say)
    assert grasp_db.signature(tmp_path / "db") != first
    again = grasp_db.GraspDatabase.load(tmp_path / "db")
    assert len(again) == len(rows) and [r["rank"] for r in again.query(sha, key)] == [0, 1, 2]


def test_a_part_that_is_not_a_grasp_table_is_refused(tmp_path):
    (tmp_path / "part-bad.parquet").write_bytes(b"not parquet")
    with pytest.raises(Exception, match="not readable"):
        grasp_db.GraspDatabase.load(tmp_path)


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
    paths = catalogue_batch.expand_inputs([str(meshes)])
    assert [p.rsplit("/", 1)[1] for p in paths] == ["box.stl", "broken.stl", "cylinder.stl", "sphere.obj"]
    local = catalogue_batch.run_batch(paths, str(tmp_path / "local"), PAIRS, OPTIONS, workers=2)
    assert local["planned"] == 4 and local["failed"] == 1 and local["grasps"] == 18
    synchronous = catalogue_batch.run_batch(paths, str(tmp_path / "sync"), PAIRS, OPTIONS, synchronous=True)
    assert _canonical(grasp_db.GraspDatabase.load(tmp_path / "local")) == \
        _canonical(grasp_db.GraspDatabase.load(tmp_path / "sync"))
    assert synchronous["grasps"] == 18
    from distributed import LocalCluster
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        remote = catalogue_batch.run_batch(paths, str(tmp_path / "remote"), PAIRS, OPTIONS,
                                           scheduler=cluster.scheduler_address)
        other = catalogue_batch.run_batch(paths, str(tmp_path / "other"), [(4, 0.8)], OPTIONS,
                                          scheduler=cluster.scheduler_address)   # the same scheduler
    other_rows = grasp_db.GraspDatabase.load(tmp_path / "other")
    assert other["planned"] == 4
    assert {r["mu"] for k in other_rows.keys() for r in other_rows.query(*k)} == {0.8}
    assert remote["grasps"] == 18 and _canonical(grasp_db.GraspDatabase.load(tmp_path / "remote")) == \
        _canonical(grasp_db.GraspDatabase.load(tmp_path / "sync"))
    again = catalogue_batch.run_batch(paths, str(tmp_path / "local"), PAIRS, OPTIONS, workers=2)
    assert (again["planned"], again["skipped"], again["failed"]) == (1, 3, 1)   # the failed one again
    copy = tmp_path / "copy of box.stl"
    copy.write_bytes(pathlib.Path(paths[0]).read_bytes())     # the same bytes: planned once, not twice
    twice = catalogue_batch.run_batch([paths[0], str(copy)], str(tmp_path / "twice"), PAIRS, OPTIONS,
                                      synchronous=True)
    assert (twice["planned"], twice["skipped"]) == (1, 1)
    extra = tmp_path / "extra.stl"
    trimesh.creation.box(extents=(0.2, 0.1, 0.05)).export(extra)
    more = catalogue_batch.run_batch([*paths, str(extra)], str(tmp_path / "local"), PAIRS, OPTIONS,
                                     synchronous=True)
    assert (more["planned"], more["skipped"]) == (2, 3)      # the new mesh, and the failed one again


def test_the_command_line(meshes, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(catalogue_batch, "SCHEDULER_TIMEOUT", 1)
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
                        ([str(meshes), "--out", str(tmp_path / "db2"), "--scheduler", "tcp://127.0.0.1:9"],
                         "cannot reach the Dask scheduler"),
                        ([str(meshes), "--out", str(manifest)], "is a file"),
                        (["--summary", str(tmp_path / "none")], "no grasp database")):
        assert batch.main(argv) == batch.EXIT_BAD_INPUT, argv
        err = capsys.readouterr().err.strip()
        assert err.startswith("formclosure-batch: error:") and words in err and "\n" not in err, err
