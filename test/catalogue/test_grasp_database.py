"""The Parquet grasp database: written parts read back, queries, summaries, one plan's rows per mesh and
options, unreadable parts and folders refused.  (The node's checks of the rows it serves are in
``test/ros/test_database_source_checks.py``.)"""

import os

import pytest

from formclosure_ros.catalogue import grasp_database, grasp_rows


def test_the_database_round_trips_and_answers_queries(meshes, tmp_path, OPTIONS, PAIRS, canonical):
    rows = grasp_rows.object_rows(str(meshes / "box.stl"), PAIRS, OPTIONS)
    rows += grasp_rows.object_rows(str(meshes / "broken.stl"), PAIRS, OPTIONS)
    assert grasp_database.scan(tmp_path / "db") == []
    grasp_database.write_rows(tmp_path / "db", rows)
    first = grasp_database.scan(tmp_path / "db")
    database = grasp_database.GraspDatabase.load(tmp_path / "db")
    assert len(database) == len(rows)
    assert canonical(database) == canonical(grasp_database.GraspDatabase(rows))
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


def test_the_database_keeps_the_rows_of_one_plan_per_mesh_and_options(meshes, OPTIONS):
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


def test_a_database_folder_that_cannot_be_listed_is_one_error(tmp_path, monkeypatch):
    import errno

    from formclosure_ros.common.exceptions import InvalidInputError

    def refused(path):
        raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(path))

    (tmp_path / "db").mkdir()
    monkeypatch.setattr(os, "scandir", refused)
    with pytest.raises(InvalidInputError, match="cannot list the grasp database .*Permission denied"):
        grasp_database.GraspDatabase.load(tmp_path / "db")
