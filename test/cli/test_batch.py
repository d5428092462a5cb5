"""formclosure-batch on the command line: its arguments and summaries, files that are no mesh, two batches
into one database, a full disk, the max-pieces limit.  (The runner itself is tested in
``test/catalogue/test_dask_runner.py``.)"""

import pathlib

import numpy as np
import pytest

from formclosure_ros.catalogue import dask_runner, grasp_database, grasp_rows
from formclosure_ros.cli import batch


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


def test_a_fifo_a_device_or_a_folder_is_never_opened_as_a_mesh(meshes, tmp_path, capsys, within):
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
        within(10, lambda: grasp_rows.file_sha256(folder / "pipe.stl"), fifos)
    out = str(tmp_path / "db")
    code = within(60, lambda: batch.main([str(folder), str(manifest), "--out", out, "--fingers", "4",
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
        assert within(10, lambda: batch.main([str(given), "--out", out, "--synchronous"]), fifos) == \
            batch.EXIT_BAD_INPUT, given
        err = capsys.readouterr().err.strip()
        assert err.startswith("formclosure-batch: error:") and words in err and "\n" not in err, err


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
    code = batch.main([*argv, "--out", str(out), "--fingers", "4", "--grasps", "2", "--synchronous",
                       "--ascent-patience", "0"])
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
    assert batch.main([*argv, "--out", str(out), "--fingers", "4", "--grasps", "2", "--synchronous",
                       "--ascent-patience", "0"]) == 0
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


def test_a_summary_into_a_closed_pipe_ends_quietly(meshes, tmp_path, into_closed_pipe):
    db = str(tmp_path / "db")
    assert batch.main([str(meshes / "box.stl"), "--out", db, "--synchronous"]) == batch.EXIT_OK
    proc = into_closed_pipe("formclosure_ros.cli.batch", "--summary", db)
    assert proc.returncode == 141, proc.stderr
    assert proc.stderr == ""


def test_mesh_scale_and_largest_body_are_part_of_the_rows_key(tmp_path, capsys):
    import trimesh
    mesh = tmp_path / "box_mm.stl"
    trimesh.creation.box(extents=(100.0, 60.0, 40.0)).export(mesh)
    db = str(tmp_path / "db")
    assert batch.main([str(mesh), "--out", db, "--synchronous", "--mesh-scale", "0.001"]) == batch.EXIT_OK
    assert "1 planned" in capsys.readouterr().out
    assert batch.main([str(mesh), "--out", db, "--synchronous", "--mesh-scale", "0.001"]) == batch.EXIT_OK
    assert "0 planned" in capsys.readouterr().out                     # the same key: skipped
    assert batch.main([str(mesh), "--out", db, "--synchronous"]) == batch.EXIT_OK
    assert "1 planned" in capsys.readouterr().out                     # another object: planned
    database = grasp_database.GraspDatabase.load(db)
    keys = database.keys()
    assert len(keys) == 2 and len({sha for sha, _ in keys}) == 1           # one mesh, two keys
    rows = database.query(next(iter(keys))[0])
    scaled = [r for r in rows if '"mesh_scale"' in r["options_json"]]
    assert scaled and len(scaled) < len(rows)
    assert all(np.abs(np.asarray(r["contact_points"], dtype=float)).max() < 0.1 for r in scaled)   # metres
    assert batch.main(["--summary", db]) == batch.EXIT_OK
    lines = [line for line in capsys.readouterr().out.splitlines() if "box_mm.stl" in line]
    assert len(lines) == 2 and sum("[mesh_scale 0.001 0.001 0.001]" in line for line in lines) == 1
    assert batch.main([str(mesh), "--out", db, "--mesh-scale", "0"]) == batch.EXIT_BAD_INPUT
    assert "mesh_scale must be 1 or 3 positive numbers" in capsys.readouterr().err


def test_a_scene_and_resting_are_part_of_the_rows_key_and_keep_every_grasp_off_the_support(tmp_path, capsys):
    import trimesh
    from formclosure_ros import load_object
    mesh = tmp_path / "box.stl"
    trimesh.creation.box(extents=(0.12, 0.08, 0.05)).export(mesh)
    scene = tmp_path / "scene.yaml"
    scene.write_text("support_planes: [[0, 0, 1, 0.025]]\n")
    db = str(tmp_path / "db")
    common = [str(mesh), "--out", db, "--synchronous", "--fingers", "4", "--mu", "0.5", "--grasps", "3"]
    assert batch.main(common + ["--scene", str(scene), "--fingertip-radius", "0.005"]) == batch.EXIT_OK
    assert batch.main(common + ["--resting"]) == batch.EXIT_OK
    assert batch.main(common + ["--resting"]) == batch.EXIT_OK
    assert "0 planned" in capsys.readouterr().out.splitlines()[-1]        # the same key: skipped
    database = grasp_database.GraspDatabase.load(db)
    rows = database.query(next(iter(database.keys()))[0])
    assert len(database.keys()) == 2 and len(rows) == 6
    scened = [r for r in rows if '"scene"' in r["options_json"]]
    assert len(scened) == 3 and all(min(p[2] for p in r["contact_points"]) > -0.025 + 0.005 for r in scened)
    from formclosure_ros.scene.resting import resting_support
    obj = load_object(str(mesh))
    plane = resting_support(obj)[0]
    resting = [r for r in rows if '"resting"' in r["options_json"]]
    assert len(resting) == 3
    for row in resting:   # no contact on the plane it rests on, nor within 1% of its size
        heights = np.asarray(row["contact_points"]) @ plane[:3] + plane[3]
        assert heights.min() >= 0.01 * obj.characteristic_length
    assert batch.main(["--summary", db]) == batch.EXIT_OK
    out = capsys.readouterr().out
    assert "[scene 1 support plane(s), 0 collision object(s) of 0 shape(s)]" in out and "[resting]" in out
    scene.write_text("support_planes: [[0, 0, 1\n")
    assert batch.main(common + ["--scene", str(scene)]) == batch.EXIT_BAD_INPUT
    assert "the scene file is not YAML" in capsys.readouterr().err
