"""A grasp database that cannot lie: crafted rows are never served, bad parts are left out with a warning
and the others served, loads run in the background, read only what changed, and stay within limits."""

import copy
import math
import os

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import trimesh

from formclosure_ros.catalogue import grasp_database, grasp_rows
from formclosure_ros.common.options import PlanOptions
from formclosure_ros.geometry.mesh import load_object
from formclosure_ros.ros import database_source

OPTIONS = PlanOptions(max_grasps=2)


@pytest.fixture(scope="module")
def box(tmp_path_factory):
    """A box mesh, its object and its rows as formclosure-batch writes them for OPTIONS."""
    folder = tmp_path_factory.mktemp("box")
    mesh = folder / "box.stl"
    trimesh.creation.box(extents=(0.1, 0.06, 0.04)).export(mesh)
    rows = grasp_rows.object_rows(str(mesh), [(OPTIONS.finger_count, OPTIONS.friction_coefficient)], OPTIONS)
    assert [r["status"] for r in rows] == ["grasp", "grasp"]
    return str(mesh), load_object(str(mesh)), rows


@pytest.fixture
def source_of(monkeypatch):
    """``source_of(folder, **limits) -> DatabaseSource`` loaded (waited for), looked at on every call."""
    monkeypatch.setattr(database_source, "RECHECK_SECONDS", 0.0)
    sources = []

    def make(folder, **limits):
        source = database_source.DatabaseSource(str(folder), **limits)
        sources.append(source)
        reload(source)
        return source

    yield make
    for source in sources:
        source.close(5.0)


def reload(source):
    assert source.wait(5.0)
    assert source.refresh()
    assert source.wait(5.0)


def _crafted(rows, craft):
    rows = copy.deepcopy(rows)
    craft(rows[0])
    return rows


def _far(row):
    row["contact_points"] = [[100.0, 100.0, 100.0]] * len(row["contact_points"])
    row["epsilon"] = 9.99


def _coincident(row):
    row["contact_points"] = [row["contact_points"][0]] * len(row["contact_points"])


def _one_point(row):  # four fingers on one point of one face
    for c in ("face_indices", "contact_points", "fingertip_poses"):
        row[c] = [row[c][0]] * len(row[c])


def _nan(row):
    row["contact_points"][1] = [row["contact_points"][1][0], float("nan"), row["contact_points"][1][2]]


def _two_contacts(row):
    row["contact_points"] = row["contact_points"][:2]


def _thousand_lists(row):
    for c in ("face_indices", "contact_points", "fingertip_poses"):
        row[c] = row[c] * 250


def _thousand_fingers(row):
    _thousand_lists(row)
    row["fingers"] = 1000


def _null_face(row):
    row["face_indices"] = [None, *row["face_indices"][1:]]


def _epsilon(row):
    row["epsilon"] = 9.99


def _off_face(row):  # on the surface, on another face than the row says
    row["face_indices"] = [row["face_indices"][1], row["face_indices"][0], *row["face_indices"][2:]]


def _pose(row):
    row["fingertip_poses"][0] = [9.0, 9.0, 9.0, 0.0, 0.0, 0.0, 1.0]


def _torque_scale(row):
    row["torque_scale"] = 1e6


CRAFTS = [_far, _coincident, _one_point, _nan, _two_contacts, _thousand_lists, _thousand_fingers, _null_face,
          _epsilon, _off_face, _pose, _torque_scale]


@pytest.mark.parametrize("craft", CRAFTS, ids=[c.__name__.strip("_") for c in CRAFTS])
def test_a_crafted_row_is_never_served(box, tmp_path, source_of, craft):
    mesh, obj, rows = box
    part = grasp_database.write_rows(tmp_path / "db", _crafted(rows, craft))
    source = source_of(tmp_path / "db")
    assert source.answer(mesh, obj, OPTIONS)[0] is None            # planned afresh
    assert source.answer(mesh, obj, OPTIONS)[0] is None            # and again (the verdict is kept)
    assert any(part.name in w and "row 0" in w for w in source.warnings), list(source.warnings)


def test_the_honest_rows_are_served_and_checked_once(box, tmp_path, source_of, monkeypatch):
    mesh, obj, rows = box
    grasp_database.write_rows(tmp_path / "db", rows)
    checks = []
    real = database_source.grasp_problems
    monkeypatch.setattr(database_source, "grasp_problems", lambda *a: checks.append(a) or real(*a))
    source = source_of(tmp_path / "db")
    for _ in range(3):
        answer = source.answer(mesh, obj, OPTIONS)[0]
        assert answer is not None and "from the grasp database" in answer.message
    assert len(checks) == 1 and not source.warnings
    assert [g.epsilon for g in answer.grasps] == [r["epsilon"] for r in rows]
    np.testing.assert_array_equal(answer.contact_points, rows[0]["contact_points"])
    other = load_object(mesh)                                   # another object: checked again
    assert source.answer(mesh, other, OPTIONS)[0] is not None and len(checks) == 2


def test_null_values_in_any_column_crash_nothing(box, tmp_path, source_of):
    mesh, obj, rows = box
    for column in grasp_rows.COLUMNS:
        crafted = _crafted(rows, lambda row: row.update({column: None}))
        grasp_database.write_rows(tmp_path / column, crafted)
        source = source_of(tmp_path / column)
        served = source.answer(mesh, obj, OPTIONS)[0]
        if column in database_source.NODE_COLUMNS:
            assert served is None and any(f"null {column}" in w for w in source.warnings), column
        else:  # a column the node does not read
            assert served is not None, column
        warnings = []
        database = grasp_database.GraspDatabase.load(tmp_path / column, on_warning=warnings.append)
        assert len(database) == len(rows) - 1 and f"null {column}" in warnings[0]
        database.summaries()


def _truncated(folder, good):
    data = good.read_bytes()
    (folder / "part-truncated.parquet").write_bytes(data[:len(data) // 2])


def _foreign(folder, good):
    pq.write_table(pa.table({"a": [1, 2], "b": ["x", "y"]}), folder / "part-foreign.parquet")


def _wrong_types(folder, good):
    table = pq.read_table(good)
    index = table.schema.get_field_index("fingers")
    table = table.set_column(index, "fingers", pa.array([str(v) for v in table["fingers"].to_pylist()]))
    pq.write_table(table, folder / "part-types.parquet")


def _symlink(folder, good):
    elsewhere = folder.parent / "elsewhere.parquet"
    elsewhere.write_bytes(good.read_bytes())
    os.symlink(elsewhere, folder / "part-link.parquet")


def _directory(folder, good):
    (folder / "part-folder.parquet").mkdir()


def _fifo(folder, good):
    os.mkfifo(folder / "part-fifo.parquet")


BAD_PARTS = [_truncated, _foreign, _wrong_types, _symlink, _directory, _fifo]


@pytest.mark.parametrize("bad", BAD_PARTS, ids=[b.__name__.strip("_") for b in BAD_PARTS])
def test_a_bad_part_is_left_out_and_the_others_served(box, tmp_path, source_of, bad):
    mesh, obj, rows = box
    folder = tmp_path / "db"
    good = grasp_database.write_rows(folder, rows)
    bad(folder, good)
    name = next(p.name for p in folder.iterdir() if p.name != good.name)
    source = source_of(folder)
    assert source.answer(mesh, obj, OPTIONS)[0] is not None
    assert any(name in w for w in source.warnings), list(source.warnings)
    warnings = []
    assert len(grasp_database.GraspDatabase.load(folder, on_warning=warnings.append)) == len(rows)
    assert any(name in w for w in warnings)
    with pytest.raises(grasp_database.PartError):
        grasp_database.GraspDatabase.load(folder)   # without on_warning: refused, as the batch wants it


def test_a_reload_reads_only_the_new_parts_and_drops_the_removed(box, tmp_path, source_of, monkeypatch):
    mesh, obj, rows = box
    folder = tmp_path / "db"
    first = grasp_database.write_rows(folder, [{**r, "mesh_sha256": "0" * 64} for r in rows])
    read = []
    real = database_source.read_part
    monkeypatch.setattr(database_source, "read_part",
                        lambda path, *a: read.append(path.name) or real(path, *a))
    source = source_of(folder)
    assert read == [first.name] and source.answer(mesh, obj, OPTIONS)[0] is None
    second = grasp_database.write_rows(folder, rows)
    reload(source)
    assert read == [first.name, second.name] and source.answer(mesh, obj, OPTIONS)[0] is not None
    reload(source)                                   # nothing changed: nothing read
    assert read == [first.name, second.name] and source.loads == 2
    second.unlink()
    reload(source)
    assert read == [first.name, second.name] and source.answer(mesh, obj, OPTIONS)[0] is None
    assert len(source) == len(rows) and source.loads == 3


def test_parts_over_the_limits_are_left_out_with_a_warning(box, tmp_path, source_of):
    mesh, obj, rows = box
    folder = tmp_path / "db"
    for k in range(3):
        grasp_database.write_rows(folder, [{**r, "mesh_sha256": f"{k}" * 64} for r in rows])
    source = source_of(folder, max_parts=2)
    assert len(source) == 2 * len(rows)
    assert any("1 of 3 parts over the limits" in w for w in source.warnings), list(source.warnings)
    source = source_of(folder, max_rows=len(rows))
    assert len(source) == len(rows)
    assert sum("over the database's limits" in w for w in source.warnings) == 2


def test_a_slow_load_serves_the_previous_contents_meanwhile(box, tmp_path, source_of, held_part_reads):
    mesh, obj, rows = box
    folder = tmp_path / "db"
    source = source_of(folder)
    assert len(source.database()) == 0
    grasp_database.write_rows(folder, rows)
    started, release = held_part_reads
    assert source.wait(5.0) and source.refresh() and started.wait(5.0)
    assert source.answer(mesh, obj, OPTIONS)[0] is None and source.loading   # answered while it reads
    release.set()
    assert source.wait(5.0) and source.answer(mesh, obj, OPTIONS)[0] is not None


def test_the_rows_read_are_the_rows_written(box, tmp_path):
    """The columnar copy the node keeps gives back every value of the rows."""
    mesh, obj, rows = box
    part = grasp_database.write_rows(tmp_path / "db", rows + [{**rows[0], "status": "no_grasp", "rank": 5}])
    contents = database_source.read_part(part)
    assert contents.count == len(rows) + 1 and not contents.refused
    [(key, refs)] = contents.rows.items()
    assert key == (rows[0]["mesh_sha256"], rows[0]["options_hash"])
    for (chunk, i), row in zip(refs, rows, strict=True):
        stored = chunk.grasp(i)
        assert (stored.rank, stored.fingers, stored.face_indices, stored.epsilon) == \
            (row["rank"], row["fingers"], tuple(row["face_indices"]), row["epsilon"])
        assert math.isclose(stored.mu, row["mu"]) and stored.torque_scale == row["torque_scale"]
        np.testing.assert_array_equal(stored.contact_points, row["contact_points"])
        np.testing.assert_array_equal(stored.fingertip_poses, row["fingertip_poses"])


def test_a_grasp_repeated_at_another_rank_is_never_served(box, tmp_path, source_of):
    """Rank 1 a copy of rank 0 (its rank and epsilon the same, each row checks alone): two ranks of one
    grasp are no ranked answer."""
    mesh, obj, rows = box
    crafted = copy.deepcopy(rows)
    crafted[1] = dict(copy.deepcopy(rows[0]), rank=1)
    part = grasp_database.write_rows(tmp_path / "db", crafted)
    source = source_of(tmp_path / "db")
    assert source.answer(mesh, obj, OPTIONS)[0] is None
    assert any(part.name in w and "the grasp of rank 0 again" in w for w in source.warnings), source.warnings


def test_the_ranks_of_two_parts_are_never_mixed(box, tmp_path, source_of):
    """Two parts with rows of one mesh and options (a copied part, two batches): the answer is the rows
    of one of them.  Here the second holds rank 1 of the first as its own rank 0, so a mix by rank
    (the first row of each rank over the parts) would serve one grasp twice, in one order of the
    parts' names or the other."""
    mesh, obj, rows = box
    alone = [dict(copy.deepcopy(rows[1]), rank=0)]
    for name, part_rows in (("part-1.parquet", rows), ("part-0.parquet", alone)):
        grasp_database.write_rows(tmp_path / "db", part_rows).rename(tmp_path / "db" / name)  # part-0 first
    source = source_of(tmp_path / "db")
    answer = source.answer(mesh, obj, OPTIONS)[0]
    assert answer is not None and [g.epsilon for g in answer.grasps] == [rows[1]["epsilon"]]


def test_the_first_check_stops_with_the_request_and_concludes_nothing(box, tmp_path, source_of):
    """A request whose budget has run out (cancelled, or past its time limit) is not answered from rows
    still unchecked, and no verdict is kept: the next request checks them and is served."""
    from formclosure_ros.common.budget import Budget
    mesh, obj, rows = box
    grasp_database.write_rows(tmp_path / "db", rows)
    source = source_of(tmp_path / "db")
    cancelled = Budget(60.0)
    cancelled.cancel.set()
    assert source.answer(mesh, obj, OPTIONS, cancelled) == (None, '') and not source.warnings
    assert source.answer(mesh, obj, OPTIONS, Budget(60.0))[0] is not None
    assert source.answer(mesh, obj, OPTIONS, cancelled)[0] is not None  # checked already: a lookup
