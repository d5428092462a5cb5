"""Tests of formclosure_ros.geometry.faces: planar faces, tolerances and contact regions, the lazy face list,
and the very faces of the eager extraction (every face built at once, before the lazy list), field by field
and bit for bit, as hashes stored in test/data/face_extraction_hashes.json."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import threading
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from formclosure_ros.common.exceptions import InvalidInputError
from formclosure_ros.geometry.faces import DISTANCE_TOLERANCE, Face, FaceList, check_mesh, extract_faces
from formclosure_ros.geometry.mesh import GraspObject, load_object, object_from_mesh
from formclosure_ros.planning.auto_faces import rank_face_sets

CUBE = Path(__file__).resolve().parents[2] / "meshes" / "example1_cube.obj"


# --------------------------------------------------------------------------- #
# helpers


def polygon_area_vector(poly: np.ndarray) -> np.ndarray:
    """Vector area of a closed 3D polygon (its direction is the CCW normal)."""
    return 0.5 * np.cross(poly, np.roll(poly, -1, axis=0)).sum(axis=0)


def strictly_convex_ccw(poly: np.ndarray, normal: np.ndarray) -> bool:
    """Every corner turns left around ``normal`` and the polygon winds once."""
    e1 = poly - np.roll(poly, 1, axis=0)
    e2 = np.roll(poly, -1, axis=0) - poly
    turn = np.cross(e1, e2) @ normal
    angle = np.arctan2(turn, np.einsum("ij,ij->i", e1, e2)).sum()
    return bool(np.all(turn > 0) and abs(angle - 2 * np.pi) < 1e-9)


def l_prism() -> trimesh.Trimesh:
    """Prism over the L polygon (0,0) (2,0) (2,1) (1,1) (1,2) (0,2), z in [0, 1].

    The caps (faces 0 and 1) are non-convex with area 3.
    """
    outline = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], dtype=float)
    k = len(outline)
    vertices = np.vstack([np.c_[outline, np.zeros(k)], np.c_[outline, np.ones(k)]])
    fan = [[0, i, i + 1] for i in range(1, k - 1)]  # the L is star-shaped from (0, 0)
    top = [[a + k, b + k, c + k] for a, b, c in fan]
    bottom = [[a, c, b] for a, b, c in fan]
    sides = []
    for i in range(k):
        j = (i + 1) % k
        sides += [[i, j, j + k], [i, j + k, i + k]]
    return trimesh.Trimesh(vertices, top + bottom + sides, process=False)


def creased_box(angle_deg: float) -> trimesh.Trimesh:
    """Box [-1, 1]^3 subdivided once whose top face is folded along x = 0 by ``angle_deg``.

    The top vertices at x = +1 are lowered, which keeps the side faces planar.
    """
    mesh = trimesh.creation.box((2, 2, 2)).subdivide()
    v = mesh.vertices.copy()
    moved = np.isclose(v[:, 0], 1) & np.isclose(v[:, 2], 1)
    assert moved.sum() == 3
    v[moved, 2] -= math.tan(math.radians(angle_deg))
    return trimesh.Trimesh(v, mesh.faces, process=False)


def assert_on_surface(obj: GraspObject, points: np.ndarray) -> None:
    _, dist, _ = trimesh.proximity.closest_point(obj.mesh, points)
    assert dist.max() <= 1e-6 * obj.characteristic_length


def rotated_box_stl(tmp_path: Path, seed: int, subdivisions: int = 0) -> GraspObject:
    mesh = trimesh.creation.box((1.0, 2.0, 3.0))
    for _ in range(subdivisions):
        mesh = mesh.subdivide()
    transform = np.eye(4)
    transform[:3, :3] = Rotation.random(random_state=seed).as_matrix()
    transform[:3, 3] = [0.1, -0.2, 0.3]
    mesh.apply_transform(transform)
    path = tmp_path / f"box{seed}_{subdivisions}.stl"
    mesh.export(path)  # binary STL: float32 vertices
    assert np.fromfile(path, dtype=np.uint8)[:5].tobytes() != b"solid"
    return load_object(path)


# --------------------------------------------------------------------------- #
# Example 1 cube


@pytest.fixture(scope="module")
def cube() -> GraspObject:
    return load_object(CUBE)


def test_cube_faces_follow_file_order(cube: GraspObject) -> None:
    expected = [(0, 1), (1, 1), (2, 1), (1, -1), (0, -1), (2, -1)]
    assert len(cube.faces) == 6
    assert cube.path == str(CUBE)
    for i, (axis, sign) in enumerate(expected):
        face = cube.face(i)
        normal = np.zeros(3)
        normal[axis] = sign
        assert face.index == i
        np.testing.assert_allclose(face.normal, normal, atol=1e-12)
        assert face.offset == pytest.approx(2.0)
        assert face.area == pytest.approx(16.0)
        assert face.vertices.shape == (4, 3)
        np.testing.assert_allclose(face.centroid, 2 * normal, atol=1e-12)
        assert face.convex
        assert face.region_vertices is face.vertices
        np.testing.assert_array_equal(face.triangles, [2 * i, 2 * i + 1])
        assert polygon_area_vector(face.vertices) @ face.normal == pytest.approx(16.0)
        np.testing.assert_allclose(np.abs(face.vertices) @ (1 - np.abs(normal)), 4.0)


def test_cube_inequalities_are_the_square(cube: GraspObject) -> None:
    face = cube.face(2)  # z = +2
    assert face.inequality_matrix.shape == (4, 3)
    np.testing.assert_allclose(face.inequality_matrix @ face.normal, 0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(face.inequality_matrix, axis=1), 1)
    rng = np.random.default_rng(0)
    xy = rng.uniform(-3, 3, size=(200, 2))
    points = np.c_[xy, np.full(200, 2.0)]
    inside = np.all(face.inequality_matrix @ points.T <= face.inequality_offsets[:, None], axis=0)
    np.testing.assert_array_equal(inside, np.all(np.abs(xy) <= 2, axis=1))


def test_cube_project_distance_contains(cube: GraspObject) -> None:
    top = cube.face(2)
    np.testing.assert_allclose(top.project([0.5, -1, 7]), [0.5, -1, 2])
    assert top.distance([0.5, -1, 7]) == pytest.approx(5.0)
    np.testing.assert_allclose(top.project([5, 0, 1]), [2, 0, 2])  # clamps to an edge
    assert top.distance([5, 0, 1]) == pytest.approx(math.sqrt(10))
    np.testing.assert_allclose(top.project([5, 5, 5]), [2, 2, 2])  # clamps to a corner
    assert top.distance([5, 5, 5]) == pytest.approx(math.sqrt(27))
    np.testing.assert_allclose(cube.face(3).project([-9, 0, 0.5]), [-2, -2, 0.5])
    assert top.contains([1, 1, 2], 1e-9)
    assert not top.contains([1, 1, 2.1], 1e-9)
    assert top.contains([1, 1, 2.1], 0.2)
    assert not top.contains([3, 0, 2], 0.5)


def test_face_arrays_are_read_only(cube: GraspObject) -> None:
    face = cube.face(0)
    with pytest.raises(ValueError):
        face.normal[0] = 5.0
    with pytest.raises(ValueError):
        face.inequality_offsets[0] = 5.0


@pytest.mark.parametrize("point", [[1, 2], [1, 2, float("nan")], "abc", [[1, 2, 3]]])
def test_bad_points(cube: GraspObject, point: object) -> None:
    with pytest.raises(InvalidInputError, match="point"):
        cube.face(0).project(point)  # type: ignore[arg-type]


def test_bad_tolerance(cube: GraspObject) -> None:
    with pytest.raises(InvalidInputError, match="tolerance"):
        cube.face(0).contains([2, 0, 0], -1.0)


# --------------------------------------------------------------------------- #
# tolerances: float32 noise merges, a 0.1 degree crease splits


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_rotated_float32_box_keeps_six_faces(tmp_path: Path, seed: int) -> None:
    obj = rotated_box_stl(tmp_path, seed)
    vertices = np.asarray(obj.mesh.vertices)
    np.testing.assert_array_equal(vertices, vertices.astype(np.float32))  # float32 noise
    assert len(obj.faces) == 6
    assert sorted(round(f.area, 6) for f in obj.faces) == [2, 2, 3, 3, 6, 6]
    assert all(f.convex and len(f.vertices) == 4 for f in obj.faces)


def test_rotated_float32_subdivided_box_keeps_six_faces(tmp_path: Path) -> None:
    obj = rotated_box_stl(tmp_path, seed=4, subdivisions=4)  # 3072 small triangles
    assert len(obj.mesh.faces) == 3072
    assert len(obj.faces) == 6
    assert all(f.convex and len(f.vertices) == 4 for f in obj.faces)


def test_crease_of_a_tenth_of_a_degree_splits_the_face(tmp_path: Path) -> None:
    mesh = creased_box(0.1)
    mesh.export(tmp_path / "creased.stl")
    for obj in (object_from_mesh(mesh), load_object(tmp_path / "creased.stl")):
        assert len(obj.faces) == 7
        tops = [f for f in obj.faces if f.normal[2] > 0.99]
        assert len(tops) == 2
        angle = math.degrees(math.acos(np.clip(tops[0].normal @ tops[1].normal, -1, 1)))
        assert angle == pytest.approx(0.1, rel=1e-3)
        assert sorted(len(f.vertices) for f in tops) == [4, 4]
        assert all(f.convex for f in obj.faces)


def test_uncreased_subdivided_box_is_one_face_per_side() -> None:
    assert len(object_from_mesh(creased_box(0.0)).faces) == 6


def test_subdivided_box_has_six_square_faces() -> None:
    box = trimesh.creation.box((2.0, 2.0, 2.0))
    vertices, faces = trimesh.remesh.subdivide(box.vertices, box.faces)
    vertices, faces = trimesh.remesh.subdivide(vertices, faces)
    obj = object_from_mesh(trimesh.Trimesh(vertices, faces))
    plain = object_from_mesh(box)
    assert len(obj.faces) == 6
    for face, reference in zip(obj.faces, plain.faces):
        assert face.vertices.shape == (4, 3)
        assert len(face.triangles) == 32
        assert face.area == pytest.approx(4.0)
        assert face.convex
        np.testing.assert_allclose(face.normal, reference.normal, atol=1e-12)
        np.testing.assert_allclose(face.centroid, reference.centroid, atol=1e-12)
        # the general (subdivided) and vectorized (plain) paths agree
        assert {tuple(v) for v in face.vertices.round(9)} == {tuple(v) for v in reference.vertices.round(9)}
        assert polygon_area_vector(face.vertices) @ face.normal == pytest.approx(4.0)


def test_gently_curved_strip_is_split_into_planar_faces() -> None:
    # adjacent quads differ by 1e-4 rad, so pairwise tests merge them, but the
    # whole strip curves by 0.01 rad: it must be split into planar faces
    steps = 200
    angles = np.arange(steps + 1) * 1e-4
    arc = np.c_[np.sin(angles), 1 - np.cos(angles)]
    vertices = np.vstack([np.c_[arc[:, 0], np.zeros(steps + 1), arc[:, 1]],
                          np.c_[arc[:, 0], np.full(steps + 1, 0.01), arc[:, 1]]])
    n = steps + 1
    tris = [t for i in range(steps) for t in ([i, i + 1, n + i + 1], [i, n + i + 1, n + i])]
    obj = object_from_mesh(trimesh.Trimesh(vertices, tris, process=False))
    assert obj.center_of_mass_source == "surface"
    assert len(obj.faces) > 1
    assert sum(len(f.triangles) for f in obj.faces) == 2 * steps
    tol = DISTANCE_TOLERANCE * obj.characteristic_length
    for face in obj.faces:
        corners = obj.mesh.vertices[obj.mesh.faces[face.triangles]].reshape(-1, 3)
        assert np.abs(corners @ face.normal - face.offset).max() <= tol


# --------------------------------------------------------------------------- #
# non-convex faces and winding


def frame_prism() -> trimesh.Trimesh:
    """Square frame: outer square |x|, |y| <= 2 minus the hole |x|, |y| < 1, z in [0, 1].

    The caps (faces 0 and 1) have a hole and area 12.
    """
    outer = [[-2, -2], [2, -2], [2, 2], [-2, 2]]
    inner = [[-1, -1], [1, -1], [1, 1], [-1, 1]]
    ring = np.array(outer + inner, dtype=float)
    vertices = np.vstack([np.c_[ring, np.zeros(8)], np.c_[ring, np.ones(8)]])
    top, sides = [], []
    for i in range(4):
        j = (i + 1) % 4
        top += [[i, j, 4 + j], [i, 4 + j, 4 + i]]
        sides += [[i, j, j + 8], [i, j + 8, i + 8]]  # outer walls face outwards
        sides += [[4 + j, 4 + i, 12 + i], [4 + j, 12 + i, 12 + j]]  # inner walls face the hole
    caps = [[a + 8, b + 8, c + 8] for a, b, c in top] + [[a, c, b] for a, b, c in top]
    return trimesh.Trimesh(vertices, caps + sides, process=False)


def test_face_with_a_hole_is_non_convex_with_a_region_beside_the_hole() -> None:
    mesh = frame_prism()
    assert mesh.is_watertight and mesh.volume == pytest.approx(12.0)
    obj = object_from_mesh(mesh)
    assert len(obj.faces) == 10
    rng = np.random.default_rng(3)
    for face in obj.faces[:2]:
        assert not face.convex
        assert face.area == pytest.approx(12.0)
        assert face.vertices.shape == (4, 3)  # the outer loop
        region = face.region_vertices
        assert strictly_convex_ccw(region, face.normal)
        assert 3.0 - 1e-9 <= polygon_area_vector(region) @ face.normal < 12.0
        weights = rng.dirichlet(np.ones(len(region)), size=500)
        samples = weights @ region
        assert np.all(np.abs(samples[:, :2]).max(axis=1) >= 1 - 1e-12)  # not in the hole
        assert_on_surface(obj, samples)
        points = np.array([face.project(p) for p in rng.uniform(-3, 3, size=(50, 3))])
        assert_on_surface(obj, points)
    assert all(face.convex for face in obj.faces[2:])


@pytest.mark.parametrize("subdivisions", [0, 2])
def test_l_prism_caps_are_non_convex_with_a_convex_region_on_the_face(subdivisions: int) -> None:
    mesh = l_prism()
    for _ in range(subdivisions):
        mesh = mesh.subdivide()
    obj = object_from_mesh(mesh)
    assert len(obj.faces) == 8
    caps, sides = obj.faces[:2], obj.faces[2:]
    assert all(face.convex for face in sides)
    rng = np.random.default_rng(1)
    for face in caps:
        assert not face.convex
        assert face.area == pytest.approx(3.0)
        assert face.vertices.shape == (6, 3)
        region = face.region_vertices
        assert strictly_convex_ccw(region, face.normal)
        region_area = polygon_area_vector(region) @ face.normal
        assert 1.5 - 1e-9 <= region_area < face.area
        # the region lies inside the L (and on its plane)
        xy = region[:, :2]
        assert np.all((xy >= -1e-12) & (xy <= 2 + 1e-12))
        assert not np.any((xy[:, 0] > 1 + 1e-12) & (xy[:, 1] > 1 + 1e-12))
        np.testing.assert_allclose(region @ face.normal, face.offset, atol=1e-12)
        points = np.array([face.project(p) for p in rng.uniform(-1, 3, size=(100, 3))])
        assert np.all(face.inequality_matrix @ points.T <= face.inequality_offsets[:, None] + 1e-12)
        assert_on_surface(obj, points)
        assert_on_surface(obj, region)
    np.testing.assert_allclose(caps[0].normal, [0, 0, 1])
    np.testing.assert_allclose(caps[1].normal, [0, 0, -1])


def test_inverted_watertight_mesh_gets_outward_normals() -> None:
    box = trimesh.creation.box((2.0, 2.0, 2.0))
    inverted = trimesh.Trimesh(box.vertices, box.faces[:, ::-1], process=False)
    before = inverted.faces.copy()
    obj = object_from_mesh(inverted)
    np.testing.assert_array_equal(inverted.faces, before)  # caller's mesh untouched
    for face in obj.faces:
        assert face.normal @ (face.centroid - obj.center_of_mass) > 0
        assert polygon_area_vector(face.vertices) @ face.normal > 0


def test_extract_faces_matches_object_faces(cube: GraspObject) -> None:
    faces = extract_faces(cube.mesh, cube.characteristic_length)
    assert len(faces) == 6 and all(isinstance(f, Face) for f in faces)
    for face, ref in zip(faces, cube.faces):
        np.testing.assert_array_equal(face.vertices, ref.vertices)


# --------------------------------------------------------------------------- #
# projected points lie on the surface


@pytest.mark.parametrize("kind", ["rotated_stl", "icosphere", "subdivided_stl"])
def test_projected_points_lie_on_the_surface(tmp_path: Path, kind: str) -> None:
    if kind == "rotated_stl":
        obj = rotated_box_stl(tmp_path, seed=7)
    elif kind == "subdivided_stl":
        obj = rotated_box_stl(tmp_path, seed=8, subdivisions=2)
    else:
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=3.0)
        mesh.export(tmp_path / "sphere.stl")
        obj = load_object(tmp_path / "sphere.stl")
    rng = np.random.default_rng(2)
    scale = obj.characteristic_length
    points = []
    for face in obj.faces:
        for p in obj.center_of_mass + rng.normal(scale=scale, size=(5, 3)):
            q = face.project(p)
            assert face.contains(q, 1e-12 * scale)
            assert face.distance(p) == pytest.approx(np.linalg.norm(p - q))
            points.append(q)
        points.append(face.centroid)
        points.extend(face.region_vertices)
        assert polygon_area_vector(face.region_vertices) @ face.normal > 0
    assert_on_surface(obj, np.array(points))


def test_angle_tolerance_acts_where_the_distance_test_cannot() -> None:
    # with a huge reference length the distance test accepts the crease; the
    # 2e-4 rad angle tolerance alone must still split 0.1 degree, not 0.005
    assert len(extract_faces(creased_box(0.1), scale=1e4)) == 7
    assert len(extract_faces(creased_box(0.005), scale=1e4)) == 6


# --------------------------------------------------------------------------- #
# the faces of the eager extraction (before faces were built lazily), as stored hashes

ROOT = Path(__file__).resolve().parents[2]
FILES = [ROOT / "meshes" / "example1_cube.obj", *sorted((ROOT / "test" / "meshes").iterdir())]
#: The eager extraction's faces on the meshes below (see :func:`face_digest`), made once with the eager
#: extraction itself, which these tests kept as a frozen copy until it was replaced by this file.
HASHES = ROOT / "test" / "data" / "face_extraction_hashes.json"


def face_digest(faces) -> dict:
    """The faces as the eager extraction's were compared with, field by field and bit for bit: per field
    of :class:`Face`, a SHA-256 over the faces in index order of an array's dtype, shape, flags
    (writeable, C-contiguous) and bytes, or of a number's type and repr; and whether each face's
    ``region_vertices`` is its ``vertices``."""
    hashes = {field.name: hashlib.sha256() for field in dataclasses.fields(Face)}
    shared = hashlib.sha256()
    for face in faces:
        for field in dataclasses.fields(Face):
            value = getattr(face, field.name)
            if isinstance(value, np.ndarray):
                head = f"{value.dtype.str}|{value.shape}|{value.flags.writeable}|{value.flags.c_contiguous}|"
                hashes[field.name].update(head.encode() + value.tobytes())
            else:
                hashes[field.name].update(f"{type(value).__name__}|{value!r};".encode())
        shared.update(b"1" if face.region_vertices is face.vertices else b"0")
    return {"faces": len(faces), "fields": {name: h.hexdigest() for name, h in hashes.items()},
            "region_vertices is vertices": shared.hexdigest()}


def assert_eager_faces(faces, case: str) -> None:
    """``faces`` (in index order) are those the eager extraction gave for ``case``."""
    want = json.loads(HASHES.read_text())["cases"][case]
    got = face_digest(faces)
    assert got["faces"] == want["faces"], case
    differ = [name for name in want["fields"] if got["fields"][name] != want["fields"][name]]
    assert not differ, (case, differ)
    assert got["region_vertices is vertices"] == want["region_vertices is vertices"], case


def curved_strip() -> trimesh.Trimesh:
    """An open strip of a cylinder in steps of 1e-4 rad: adjacent triangles merge, the group curves and is
    split again (the region growing of the extraction)."""
    angles = np.arange(201) * 1e-4
    ring = np.c_[np.cos(angles), np.sin(angles)]
    vertices = np.vstack([np.c_[ring, np.zeros(len(ring))], np.c_[ring, np.ones(len(ring))]])
    n = len(ring)
    triangles = [t for i in range(n - 1) for t in ([i, i + n, i + 1], [i + 1, i + n, i + 1 + n])]
    return trimesh.Trimesh(vertices, triangles, process=False)


def square_with_sliver() -> trimesh.Trimesh:
    """Two triangles of a square and a sliver along one edge (no face of its own)."""
    vertices = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, -1e-9, 0]]
    return trimesh.Trimesh(vertices, [[0, 4, 1], [0, 1, 2], [0, 2, 3]], process=False)


def _meshes() -> dict[str, trimesh.Trimesh]:
    fine = trimesh.creation.box((0.2, 0.1, 0.05)).subdivide().subdivide()
    corner = trimesh.creation.box((1, 1, 1))
    corner.apply_translation((0.5, 0.5, 0.5))
    notched = trimesh.boolean.difference([trimesh.creation.box((2, 2, 1)), corner], engine="manifold")
    box = trimesh.creation.box()
    return {
        "box": trimesh.creation.box((0.3, 0.2, 0.1)),
        "icosphere": trimesh.creation.icosphere(subdivisions=2),
        "cylinder": trimesh.creation.cylinder(radius=0.04, height=0.1, sections=64),
        "uv_sphere": trimesh.creation.uv_sphere(radius=0.05, count=[24, 24]),
        "annulus": trimesh.creation.annulus(r_min=0.02, r_max=0.05, height=0.03, sections=24),
        "l_prism": l_prism(),
        "notched box": notched,
        "fine box": fine,
        "open box": trimesh.Trimesh(box.vertices, box.faces[box.face_normals[:, 2] < 0.5], process=False),
        "torus": trimesh.creation.torus(major_radius=0.05, minor_radius=0.02, major_sections=16,
                                        minor_sections=8),
    }


MESHES = _meshes()


@pytest.mark.parametrize("name", sorted(MESHES))
def test_every_face_is_that_of_the_eager_extraction(name):
    obj = object_from_mesh(MESHES[name])
    assert isinstance(obj.faces, FaceList)
    for i in reversed(range(len(obj.faces))):  # built in an order other than the file's
        obj.faces[i]
    assert_eager_faces(obj.faces, f"mesh: {name}")


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_the_faces_of_mesh_files_are_those_of_the_eager_extraction(path):
    """Of the object's whole surface; the faces of a union leave its seams out (test_solid.py)."""
    obj = load_object(path)
    assert_eager_faces(extract_faces(obj.mesh, obj.characteristic_length), f"file: {path.name}")
    if obj.report.not_graspable == obj.report.partly_graspable == 0:
        assert_eager_faces(obj.faces, f"file: {path.name}")


@pytest.mark.parametrize("make, scale", [(curved_strip, 1.0), (square_with_sliver, 1.0)],
                         ids=["curved strip", "sliver"])
def test_extract_faces_regrown_and_sliver_faces_are_those_of_the_eager_extraction(make, scale):
    mesh = make()
    faces = extract_faces(mesh, scale)
    assert_eager_faces(faces, f"extract_faces: {make.__name__} at {scale}")
    if make is curved_strip:
        assert len(faces) > 2  # split again: one face would be curved
    else:
        assert len(faces) == 1 and faces[0].triangles.tolist() == [1, 2]  # the sliver is in none


def test_check_mesh_refuses_what_it_refused():
    box = trimesh.creation.box()
    for vertices, message in [
        (np.vstack([box.vertices[:-1], [[np.nan, 0, 0]]]), "non-finite"),
        (np.vstack([box.vertices[:-1], [[np.inf, 0, 0]]]), "non-finite"),
        (np.vstack([box.vertices[:-1], [[2e9, 0, 0]]]), "beyond"),
        (np.zeros_like(box.vertices), "zero extent"),
    ]:
        with pytest.raises(InvalidInputError, match=message):
            check_mesh(trimesh.Trimesh(vertices, box.faces, process=False))
    unused = np.vstack([box.vertices, [[np.nan, np.inf, 1e12]]])  # a vertex no triangle uses
    check_mesh(trimesh.Trimesh(unused, box.faces, process=False))
    with pytest.raises(InvalidInputError, match="no triangles"):
        check_mesh(trimesh.Trimesh(box.vertices, np.zeros((0, 3), dtype=np.int64), process=False))


# --------------------------------------------------------------------------- #
# the lazy face list: a sequence of faces built when first asked for


@pytest.fixture(scope="module")
def annulus():
    return object_from_mesh(MESHES["annulus"])


def test_the_list_behaves_as_the_tuple_of_its_faces(annulus):
    faces = annulus.faces
    every = tuple(faces)
    n = len(every)
    assert n == len(faces) == 50 and all(f.index == i for i, f in enumerate(every))
    assert faces[-1] is faces[n - 1] is every[-1] and faces[np.int64(3)] is every[3]
    assert faces[1:7:2] == every[1:7:2] and faces[::-1] == every[::-1] and faces[5:2] == ()
    assert isinstance(faces[:3], tuple)
    assert annulus.face(4) is faces[4] and faces[7] in faces and faces.index(faces[7]) == 7
    assert list(reversed(faces)) == list(every[::-1])
    for bad in (n, -n - 1):
        with pytest.raises(IndexError):
            faces[bad]
    for bad in (1.0, "1", None):
        with pytest.raises(TypeError):
            faces[bad]
    with pytest.raises(InvalidInputError, match="out of range"):
        annulus.face(n)
    assert repr(faces) == "FaceList(50 faces)"


def test_the_arrays_are_those_of_the_faces_and_read_only(annulus):
    faces = annulus.faces
    for name, field in [("normals", "normal"), ("offsets", "offset"), ("areas", "area"),
                        ("centroids", "centroid")]:
        array = getattr(faces, name)
        assert not array.flags.writeable and len(array) == len(faces)
        np.testing.assert_array_equal(array, np.array([getattr(f, field) for f in faces]))
    counts = faces.region_vertex_counts
    assert not counts.flags.writeable
    assert counts.tolist() == [len(f.region_vertices) for f in faces]
    assert sum(not f.convex for f in faces) == 2  # the holed caps


def test_faces_are_built_only_when_asked_for(tmp_path):
    path = tmp_path / "sphere.stl"
    trimesh.creation.uv_sphere(count=[32, 32]).export(path)
    obj = load_object(path)
    assert len(obj.faces) > 900 and not obj.faces._built
    obj.faces.normals, obj.faces.areas, obj.faces.region_vertex_counts
    assert not obj.faces._built  # every face of a sphere is convex: none built for the counts
    sets = rank_face_sets(obj, 4, max_candidate_faces=12)
    built = sorted(obj.faces._built)
    largest = sorted(obj.faces, key=lambda f: (-f.area, f.index))[:12]
    assert sets and built == sorted(f.index for f in largest)


def test_extract_faces_keeps_its_own_copy_of_the_mesh():
    mesh = trimesh.creation.annulus(r_min=0.02, r_max=0.05, height=0.03, sections=24)
    faces = extract_faces(mesh, 0.05)
    mesh.vertices[:] = 0.0  # an edit after extraction
    assert_eager_faces(faces, "extract_faces: annulus at 0.05")


def test_threads_share_one_face_per_index():
    obj = object_from_mesh(MESHES["torus"])
    got: list[list[Face]] = []

    def read():
        got.append([obj.faces[i] for i in range(len(obj.faces))])

    threads = [threading.Thread(target=read) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for faces in got:
        assert all(a is b for a, b in zip(faces, obj.faces))
