"""The catalogue's rows: the verified ranked grasps of a fresh plan per mesh and (fingers, mu), failed
rows with their reason, and the options hash."""

import numpy as np
import trimesh

from formclosure_ros.catalogue import grasp_rows
from formclosure_ros.common.options import PlanOptions
from formclosure_ros.geometry.mesh import load_object
from formclosure_ros.planning.request import plan_grasp
from formclosure_ros.solver import verification


def test_rows_are_the_ranked_grasps_of_a_fresh_plan_each_verified(meshes, OPTIONS, PAIRS):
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


def test_a_grasp_that_fails_the_checks_is_not_written(meshes, monkeypatch, OPTIONS):
    monkeypatch.setattr(grasp_rows, "contact_problems", lambda *args: ["pretend: inside the solid"])
    rows = grasp_rows.object_rows(str(meshes / "box.stl"), [(4, 0.5)], OPTIONS)
    assert [r["status"] for r in rows] == ["no_grasp"]
    assert rows[0]["unverified_dropped"] == 3 and "independent checks" in rows[0]["reason"]


def test_bad_files_give_failed_rows_with_the_reason(meshes, tmp_path, OPTIONS, PAIRS):
    broken = grasp_rows.object_rows(str(meshes / "broken.stl"), PAIRS, OPTIONS)
    assert [r["status"] for r in broken] == ["failed", "failed"]
    assert "no triangles" in broken[0]["reason"] and broken[0]["mesh_sha256"]
    assert {r["options_hash"] for r in broken} == {grasp_rows.options_hash(
        grasp_rows.combination_options(OPTIONS, f, mu)) for f, mu in PAIRS}
    missing = grasp_rows.object_rows(str(tmp_path / "missing.stl"), [(4, 0.5)], OPTIONS)
    assert missing[0]["status"] == "failed" and "cannot read" in missing[0]["reason"]


def test_a_file_changed_while_it_is_read_and_a_failing_plan_are_recorded(meshes, tmp_path, monkeypatch,
                                                                         OPTIONS, PAIRS):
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


def test_the_options_hash_ignores_the_time_limit_only(OPTIONS):
    base = grasp_rows.options_hash(OPTIONS)
    same = PlanOptions(max_grasps=3, ascent_patience=0, max_planning_time=60.0)
    assert grasp_rows.options_hash(same) == base
    for changed in (dict(seed=1), dict(cone_edges=6), dict(max_grasps=2), dict(fingertip_radius=0.01)):
        other = PlanOptions(**{"max_grasps": 3, "ascent_patience": 0, **changed})
        assert grasp_rows.options_hash(other) != base, changed
