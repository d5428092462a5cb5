"""Tests of formclosure_ros.geometry.mesh: loading meshes, bad files, the centre of mass, binary STL read as
trimesh reads it, the characteristic length."""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh

from formclosure_ros.common.exceptions import InvalidInputError
from formclosure_ros.geometry import mesh as mesh_module
from formclosure_ros.geometry.faces import extract_faces
from formclosure_ros.geometry.mesh import GraspObject, load_object, object_from_mesh

CUBE = Path(__file__).resolve().parents[2] / "meshes" / "example1_cube.obj"


# --------------------------------------------------------------------------- #
# Example 1 cube


@pytest.fixture(scope="module")
def cube() -> GraspObject:
    return load_object(CUBE)


def test_cube_object_properties(cube: GraspObject) -> None:
    np.testing.assert_allclose(cube.center_of_mass, 0, atol=1e-12)
    assert cube.center_of_mass_source == "volume"
    assert cube.characteristic_length == pytest.approx(2 * math.sqrt(3))


@pytest.mark.parametrize("index", [6, 7, -1, -6])
def test_face_index_out_of_range(cube: GraspObject, index: int) -> None:
    with pytest.raises(InvalidInputError, match="6 faces"):
        cube.face(index)


@pytest.mark.parametrize("index", [1.0, "1", None, True])
def test_face_index_not_an_integer(cube: GraspObject, index: object) -> None:
    with pytest.raises(InvalidInputError, match="integer"):
        cube.face(index)  # type: ignore[arg-type]


def test_face_index_numpy_integer(cube: GraspObject) -> None:
    assert cube.face(np.int64(3)).index == 3


# --------------------------------------------------------------------------- #
# file formats and loading errors


def test_all_formats_give_the_same_faces(tmp_path: Path) -> None:
    mesh = trimesh.creation.box((1.0, 2.0, 3.0))
    mesh.apply_translation([0.5, 0.25, -0.125])
    objects = {}
    for ext in ("stl", "obj", "ply", "off"):
        path = tmp_path / f"box.{ext}"
        mesh.export(path)
        objects[ext] = load_object(path)
    reference = objects.pop("obj")
    assert len(reference.faces) == 6
    for obj in objects.values():
        assert len(obj.faces) == 6
        np.testing.assert_allclose(obj.center_of_mass, reference.center_of_mass, atol=1e-6)
        for face, ref in zip(obj.faces, reference.faces):
            np.testing.assert_allclose(face.normal, ref.normal, atol=1e-6)
            assert face.offset == pytest.approx(ref.offset, abs=1e-6)
            assert face.area == pytest.approx(ref.area, rel=1e-6)
            np.testing.assert_allclose(face.centroid, ref.centroid, atol=1e-6)
            np.testing.assert_array_equal(face.triangles, ref.triangles)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(InvalidInputError, match="not found"):
        load_object(tmp_path / "nope.stl")


def test_directory(tmp_path: Path) -> None:
    with pytest.raises(InvalidInputError, match="directory"):
        load_object(tmp_path)


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root reads any file")
def test_unreadable_file(tmp_path: Path) -> None:
    path = tmp_path / "secret.stl"
    path.write_bytes(CUBE.read_bytes())
    path.chmod(0)
    with pytest.raises(InvalidInputError, match="cannot read"):
        load_object(path)


@pytest.mark.parametrize("name", ["notes.txt", "notes.obj", "notes.stl", "notes.ply"])
def test_text_file_that_is_not_a_mesh(tmp_path: Path, name: str) -> None:
    path = tmp_path / name
    path.write_text("this is not a mesh\njust some words\n")
    with pytest.raises(InvalidInputError):
        load_object(path)


@pytest.mark.parametrize("name", ["empty.stl", "empty.obj", "empty.off"])
def test_empty_mesh_file(tmp_path: Path, name: str) -> None:
    path = tmp_path / name
    path.write_text("")
    with pytest.raises(InvalidInputError):
        load_object(path)


def test_obj_with_vertices_but_no_triangles(tmp_path: Path) -> None:
    path = tmp_path / "points.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    with pytest.raises(InvalidInputError, match="no triangles"):
        load_object(path)


def test_mesh_with_zero_extent(tmp_path: Path) -> None:
    path = tmp_path / "point.obj"
    path.write_text("v 1 1 1\nv 1 1 1\nv 1 1 1\nf 1 2 3\n")
    with pytest.raises(InvalidInputError):
        load_object(path)
    mesh = trimesh.Trimesh(np.ones((3, 3)), [[0, 1, 2]], process=False)
    with pytest.raises(InvalidInputError, match="zero extent"):
        object_from_mesh(mesh)


def test_only_degenerate_triangles() -> None:
    mesh = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[0, 1, 2]], process=False)
    with pytest.raises(InvalidInputError, match="degenerate"):
        object_from_mesh(mesh)


def test_not_a_mesh_object() -> None:
    with pytest.raises(InvalidInputError, match="triangle mesh"):
        object_from_mesh("cube.obj")  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError, match="triangle mesh"):
        extract_faces(None, 1.0)  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError, match="scale"):
        extract_faces(trimesh.creation.box(), scale=0.0)


# --------------------------------------------------------------------------- #
# centre of mass


def test_non_watertight_mesh_uses_surface_centroid() -> None:
    box = trimesh.creation.box((2.0, 2.0, 2.0))
    box.apply_translation([1, 2, 3])
    open_box = trimesh.Trimesh(box.vertices, box.faces[:-1], process=False)
    obj = object_from_mesh(open_box)
    assert obj.center_of_mass_source == "surface"
    expected = open_box.area_faces @ open_box.triangles_center / open_box.area
    np.testing.assert_allclose(obj.center_of_mass, expected)
    assert not np.allclose(obj.center_of_mass, [1, 2, 3])
    assert len(obj.faces) == 6
    assert sorted(len(f.triangles) for f in obj.faces) == [1, 2, 2, 2, 2, 2]
    assert object_from_mesh(box).center_of_mass_source == "volume"


# --------------------------------------------------------------------------- #
# many separate pieces


@pytest.mark.parametrize("ext", ["stl", "obj"])
def test_a_file_of_ten_thousand_separate_triangles_is_refused_before_its_clean_up(
        tmp_path: Path, ext: str) -> None:
    i = np.arange(10_000)
    corners = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    at = 3.0 * np.stack([i % 100, i // 100, np.zeros_like(i)], axis=1)
    vertices = (corners[None] + at[:, None]).reshape(-1, 3)
    path = tmp_path / f"triangles.{ext}"
    trimesh.Trimesh(vertices, np.arange(len(vertices)).reshape(-1, 3), process=False).export(path)
    began = time.perf_counter()
    words = rf"10000 separate pieces, more than max_pieces = 256 \(.*triangles.{ext}"
    with pytest.raises(InvalidInputError, match=words):
        load_object(path, max_pieces=256)
    elapsed = time.perf_counter() - began
    print(f"10,000 one-triangle pieces ({ext}) refused in {elapsed:.3f} s")
    assert elapsed < 5.0  # a loose guard against per-piece work before the count


def test_a_binary_stl_is_read_as_trimesh_reads_it(tmp_path):
    path = tmp_path / "sphere.stl"
    trimesh.creation.uv_sphere(count=[20, 20]).export(path)
    data = path.read_bytes()
    assert mesh_module._check_binary_stl(str(path), data, None)
    fast = mesh_module._parse_binary_stl(data)
    slow = trimesh.load(path, file_type="stl", force="mesh", process=False)
    assert fast.vertices.tobytes() == slow.vertices.tobytes() and fast.faces.tobytes() == slow.faces.tobytes()
    empty = data[:80] + (0).to_bytes(4, "little")
    assert mesh_module._parse_binary_stl(empty) is None  # left to trimesh.load and its messages


def test_the_characteristic_length_is_that_of_the_used_vertices():
    mesh = trimesh.Trimesh(np.vstack([trimesh.creation.box().vertices, [[9, 9, 9]]]),
                           trimesh.creation.box().faces, process=False)
    center = np.array([0.1, 0.0, -0.2])
    want = float(np.linalg.norm(mesh.vertices[np.unique(mesh.faces)] - center, axis=1).max())
    assert mesh_module._characteristic_length(mesh, center) == want


def test_mesh_scale_scales_the_object_as_a_urdf_mesh_scale(tmp_path):
    path = tmp_path / "box_mm.stl"
    trimesh.creation.box(extents=(100.0, 60.0, 40.0)).export(path)
    metres = load_object(path, scale=0.001)
    assert np.allclose(metres.mesh.bounds, [[-0.05, -0.03, -0.02], [0.05, 0.03, 0.02]])
    stretched = load_object(path, scale=[0.001, 0.001, 0.002])
    assert np.allclose(stretched.mesh.bounds[1], [0.05, 0.03, 0.04])
    assert len(stretched.faces) == len(metres.faces) == 6
    for bad in (0.0, -1.0, [1.0, 2.0], float("nan"), "big", [1.0, -1.0, 1.0]):
        with pytest.raises(InvalidInputError, match="mesh_scale must be 1 or 3 positive numbers"):
            load_object(path, scale=bad)
    assert any("implausible in metres" in note for note in load_object(path).notes())
    assert metres.notes() == []
