"""Tests of the lazy face list and the faster load path: the very faces, floats and surfaces of before.

The reference here is the extraction as it was when every face was built at once with numpy's ``cross``,
``linalg.norm``, ``mean`` and ``max`` (:func:`eager_faces`), and trimesh's own vertex merging, STL loading
and edge grouping; every face of :class:`~formclosure_ros.geometry.faces.FaceList` must equal it field by
field, bit for bit.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from formclosure_ros.common.exceptions import InvalidInputError
from formclosure_ros.geometry import faces as faces_module
from formclosure_ros.geometry import mesh as mesh_module
from formclosure_ros.geometry import surface as surface_module
from formclosure_ros.geometry.faces import (ANGLE_TOLERANCE, DISTANCE_TOLERANCE, Face, FaceList, check_mesh,
                                            extract_faces)
from formclosure_ros.geometry.mesh import load_object, object_from_mesh
from formclosure_ros.geometry.polygons import cross, halfspaces, norm
from formclosure_ros.planning.auto_faces import rank_face_sets

ROOT = Path(__file__).resolve().parents[1]
FILES = [ROOT / "meshes" / "example1_cube.obj", *sorted((ROOT / "test" / "meshes").iterdir())]


# --------------------------------------------------------------------------- #
# the eager reference: the extraction before faces were built lazily


def eager_faces(mesh: trimesh.Trimesh, length: float) -> tuple[Face, ...]:
    """Every face of ``mesh``, built at once as the eager extraction did."""
    tol = DISTANCE_TOLERANCE * length
    V = np.asarray(mesh.vertices, dtype=float)
    T = np.asarray(mesh.faces, dtype=np.int64)
    tri = V[T]
    cross_products = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    double_area = np.linalg.norm(cross_products, axis=1)
    longest = np.linalg.norm(tri - np.roll(tri, -1, axis=1), axis=2).max(axis=1)
    valid = double_area > tol * longest
    unit = np.zeros_like(cross_products)
    unit[valid] = cross_products[valid] / double_area[valid, None]
    pairs, pair_edges = _eager_coplanar_pairs(mesh, V, T, unit, valid, tol)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(T), len(T)))
    labels = faces_module._renumber(np.where(valid, connected_components(graph, directed=False)[1], -1))
    planes = _eager_fit_planes(V, T, cross_products, double_area, labels)
    if np.any(planes[-1] > tol):
        labels = faces_module._renumber(
            faces_module._regrow(labels, planes[-1] > tol, pairs, unit, V, T, double_area, tol))
        planes = _eager_fit_planes(V, T, cross_products, double_area, labels)
    normals, offsets, areas, centroids, _ = planes
    for array in (normals, offsets, areas, centroids):
        array.flags.writeable = False
    n_faces = len(normals)
    starts, ends, first, counts, successor, pinched = faces_module._boundary_edges(
        T, valid, labels, pairs, pair_edges, n_faces)
    tri_order = np.argsort(labels, kind="stable")[np.count_nonzero(labels < 0):]
    tri_order.flags.writeable = False
    tri_groups = np.split(tri_order, np.cumsum(np.bincount(labels[labels >= 0]))[:-1])
    built: list[Face | None] = [None] * n_faces
    batchable = ~pinched & (counts >= 3) & (counts <= faces_module._BATCH_MAX_EDGES)
    for k in np.unique(counts[batchable]):
        ids = np.nonzero(batchable & (counts == k))[0]
        batch = _eager_batch_polygons(ids, k, first, successor, starts, V, normals, offsets, tol)
        for f, poly, rows, bounds in zip(*batch):
            built[f] = Face(
                index=int(f), normal=normals[f], offset=float(offsets[f]), vertices=poly,
                centroid=centroids[f], area=float(areas[f]), triangles=tri_groups[f], convex=True,
                inequality_matrix=rows, inequality_offsets=bounds, region_vertices=poly,
            )
    for f in range(n_faces):
        if built[f] is None:
            edges = slice(first[f], first[f] + counts[f])
            built[f] = faces_module._general_face(
                f, T[tri_groups[f]], starts[edges], ends[edges], V, normals[f], float(offsets[f]),
                centroids[f], float(areas[f]), tri_groups[f], tol,
            )
    return tuple(built)


def _eager_coplanar_pairs(mesh, V, T, unit, valid, tol):
    adjacency = np.asarray(mesh.face_adjacency, dtype=np.int64).reshape(-1, 2)
    free = np.asarray(mesh.face_adjacency_unshared, dtype=np.int64).reshape(-1, 2)
    t0, t1 = adjacency.T
    hit0, hit1 = T[t0] == free[:, :1], T[t1] == free[:, 1:]
    edge0, edge1 = (np.argmax(hit0, axis=1) + 1) % 3, (np.argmax(hit1, axis=1) + 1) % 3
    gap0 = np.abs(np.einsum("ij,ij->i", unit[t0], V[free[:, 1]] - V[T[t0, 0]]))
    gap1 = np.abs(np.einsum("ij,ij->i", unit[t1], V[free[:, 0]] - V[T[t1, 0]]))
    merged = (
        (hit0.sum(axis=1) == 1) & (hit1.sum(axis=1) == 1)
        & (T[t0, edge0] == T[t1, (edge1 + 1) % 3]) & (T[t0, (edge0 + 1) % 3] == T[t1, edge1])
        & valid[t0] & valid[t1]
        & (np.einsum("ij,ij->i", unit[t0], unit[t1]) >= math.cos(ANGLE_TOLERANCE))
        & (gap0 <= tol) & (gap1 <= tol)
    )
    return adjacency[merged], np.stack([edge0, edge1], axis=1)[merged]


def _eager_fit_planes(V, T, cross_products, double_area, labels):
    ok = labels >= 0
    lab, n_faces = labels[ok], labels.max() + 1
    sums = np.stack([np.bincount(lab, cross_products[ok, j], n_faces) for j in range(3)], axis=1)
    normals = sums / np.linalg.norm(sums, axis=1)[:, None]
    corner_key = np.unique(lab[:, None] * len(V) + T[ok])
    corner_face, corner_vertex = corner_key // len(V), corner_key % len(V)
    count = np.bincount(corner_face, minlength=n_faces)
    mean = np.stack([np.bincount(corner_face, V[corner_vertex, j], n_faces) for j in range(3)], 1)
    offsets = np.einsum("ij,ij->i", normals, mean / count[:, None])
    area_t = 0.5 * double_area[ok]
    areas = np.bincount(lab, area_t, n_faces)
    centers = V[T[ok]].mean(axis=1)
    centroids = np.stack([np.bincount(lab, area_t * centers[:, j], n_faces) for j in range(3)], 1)
    centroids /= areas[:, None]
    centroids -= (np.einsum("ij,ij->i", normals, centroids) - offsets)[:, None] * normals
    dev = np.abs(np.einsum("tkj,tj->tk", V[T[ok]], normals[lab]) - offsets[lab, None]).max(axis=1)
    deviation = np.zeros(n_faces)
    np.maximum.at(deviation, lab, dev)
    return normals, offsets, areas, centroids, deviation


def _eager_batch_polygons(ids, k, first, successor, starts, V, normals, offsets, tol):
    walk = np.empty((len(ids), k), dtype=np.int64)
    walk[:, 0] = first[ids]
    ok = np.ones(len(ids), dtype=bool)
    for step in range(1, k + 1):
        nxt = successor[walk[:, step - 1]]
        ok &= nxt >= 0
        nxt = np.where(nxt >= 0, nxt, walk[:, 0])
        if step < k:
            ok &= nxt != walk[:, 0]
            walk[:, step] = nxt
        else:
            ok &= nxt == walk[:, 0]
    n, d = normals[ids], offsets[ids]
    poly = V[starts[walk]]
    poly -= (np.einsum("ikj,ij->ik", poly, n) - d[:, None])[..., None] * n[:, None, :]
    before, after = np.roll(poly, 1, axis=1), np.roll(poly, -1, axis=1)
    e1, e2 = poly - before, after - poly
    turn = np.einsum("ikj,ij->ik", np.cross(e1, e2), n)
    chord = np.linalg.norm(after - before, axis=2)
    ok &= np.all(turn > tol * chord, axis=1)
    turning = np.arctan2(turn, np.einsum("ikj,ikj->ik", e1, e2)).sum(axis=1)
    ok &= np.abs(turning - 2 * np.pi) < 1e-6
    poly = poly[ok]
    poly.flags.writeable = False
    rows, bounds = numpy_halfspaces(poly, n[ok])
    rows.flags.writeable = False
    bounds.flags.writeable = False
    return ids[ok], poly, rows, bounds


def numpy_halfspaces(poly, normal):
    edges = np.roll(poly, -1, axis=-2) - poly
    rows = np.cross(edges, normal[..., None, :])
    rows /= np.linalg.norm(rows, axis=-1, keepdims=True)
    return rows, np.einsum("...j,...j->...", rows, poly)


def assert_same_face(face: Face, ref: Face) -> None:
    for field in dataclasses.fields(Face):
        a, b = getattr(face, field.name), getattr(ref, field.name)
        if isinstance(b, np.ndarray):
            assert isinstance(a, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape, field.name
            assert a.tobytes() == b.tobytes(), (ref.index, field.name)
            assert a.flags.writeable == b.flags.writeable and a.flags.c_contiguous == b.flags.c_contiguous
        else:
            assert type(a) is type(b) and a == b, (ref.index, field.name, a, b)
    assert (face.region_vertices is face.vertices) == (ref.region_vertices is ref.vertices)


# --------------------------------------------------------------------------- #
# meshes


def l_prism() -> trimesh.Trimesh:
    """Prism over an L: two non-convex caps."""
    outline = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], dtype=float)
    k = len(outline)
    vertices = np.vstack([np.c_[outline, np.zeros(k)], np.c_[outline, np.ones(k)]])
    fan = [[0, i, i + 1] for i in range(1, k - 1)]
    top = [[a + k, b + k, c + k] for a, b, c in fan]
    bottom = [[a, c, b] for a, b, c in fan]
    sides = [t for i in range(k) for t in ([i, (i + 1) % k, (i + 1) % k + k], [i, (i + 1) % k + k, i + k])]
    return trimesh.Trimesh(vertices, top + bottom + sides, process=False)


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


def meshes() -> dict[str, trimesh.Trimesh]:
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


MESHES = meshes()


# --------------------------------------------------------------------------- #
# the faces are those of the eager extraction


@pytest.mark.parametrize("name", sorted(MESHES))
def test_every_face_is_that_of_the_eager_extraction(name):
    obj = object_from_mesh(MESHES[name])
    reference = eager_faces(obj.mesh, obj.characteristic_length)
    assert isinstance(obj.faces, FaceList) and len(obj.faces) == len(reference)
    for i in reversed(range(len(reference))):  # an order other than the file's
        assert_same_face(obj.faces[i], reference[i])


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_the_faces_of_mesh_files_are_those_of_the_eager_extraction(path):
    obj = load_object(path)
    reference = eager_faces(obj.mesh, obj.characteristic_length)
    assert len(obj.faces) == len(reference)
    for face, ref in zip(obj.faces, reference):
        assert_same_face(face, ref)


@pytest.mark.parametrize("make, scale", [(curved_strip, 1.0), (square_with_sliver, 1.0)],
                         ids=["curved strip", "sliver"])
def test_extract_faces_regrown_and_sliver_faces_are_those_of_the_eager_extraction(make, scale):
    mesh = make()
    faces, reference = extract_faces(mesh, scale), eager_faces(mesh, scale)
    assert len(faces) == len(reference)
    for face, ref in zip(faces, reference):
        assert_same_face(face, ref)
    if make is curved_strip:
        assert len(faces) > 2  # split again: one face would be curved
    else:
        assert len(faces) == 1 and faces[0].triangles.tolist() == [1, 2]  # the sliver is in none


def test_the_fast_geometry_helpers_give_numpys_floats():
    rng = np.random.default_rng(7)
    for shape in [(1, 3), (1000, 3), (400, 5, 3)]:
        a = rng.standard_normal(shape) * 10.0 ** rng.integers(-6, 6, shape)
        b = rng.standard_normal(shape) * 10.0 ** rng.integers(-6, 6, shape)
        assert cross(a, b).tobytes() == np.cross(a, b).tobytes()
        assert cross(a, b[..., :1, :]).tobytes() == np.cross(a, b[..., :1, :]).tobytes()  # broadcast
        assert norm(a).tobytes() == np.linalg.norm(a, axis=-1).tobytes()
    poly = rng.standard_normal((50, 6, 3))
    normal = rng.standard_normal((50, 3))
    for got, want in zip(halfspaces(poly, normal), numpy_halfspaces(poly, normal)):
        assert got.tobytes() == want.tobytes()
    for got, want in zip(halfspaces(poly[0], normal[0]), numpy_halfspaces(poly[0], normal[0])):
        assert got.tobytes() == want.tobytes()


# --------------------------------------------------------------------------- #
# the load path: the same surface as trimesh's own steps


def _trimesh_merged(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    merged = trimesh.Trimesh(mesh.vertices.copy(), mesh.faces.copy(), process=False)
    merged.merge_vertices()
    return merged


def _near_duplicates() -> trimesh.Trimesh:
    rng = np.random.default_rng(3)
    points = rng.random((300, 3))
    vertices = np.vstack([points, points + 4e-9, points + 6e-9, points - 1e-8, rng.random((50, 3))])
    return trimesh.Trimesh(vertices, rng.integers(0, len(vertices) - 50, (900, 3)), process=False)


def _soup(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    return trimesh.Trimesh(mesh.triangles.reshape(-1, 3), np.arange(3 * len(mesh.faces)).reshape(-1, 3),
                           process=False)


@pytest.mark.parametrize("make", [
    lambda: _soup(trimesh.creation.uv_sphere(count=[16, 16])),
    lambda: _soup(trimesh.creation.icosphere(2).apply_scale(1e6).apply_translation((3e8, -2e8, 1e7))),
    _near_duplicates,
    lambda: trimesh.load(ROOT / "test" / "meshes" / "torus_coacd.stl", force="mesh", process=False),
], ids=["sphere soup", "far and large", "near duplicates", "coacd stl"])
def test_vertex_merging_is_trimeshs(make, monkeypatch):
    mesh = make()
    want = _trimesh_merged(mesh)
    for colliding in (False, True):
        if colliding:  # every key equal: trimesh's own merge takes over
            monkeypatch.setattr(surface_module, "_mix", lambda key: key.fill(0))
        got = trimesh.Trimesh(mesh.vertices.copy(), mesh.faces.copy(), process=False)
        surface_module._merge_vertices(got)
        assert got.vertices.tobytes() == want.vertices.tobytes()
        assert got.faces.tobytes() == want.faces.tobytes()


def _eager_bodies(T: np.ndarray) -> np.ndarray:
    edges = np.sort(T[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, edge, count = np.unique(surface_module._row_keys(edges), return_inverse=True, return_counts=True)
    edge = edge.ravel()
    owner = np.repeat(np.arange(len(T)), 3)
    order = np.argsort(edge, kind="stable")
    pairs = owner[order][count[edge[order]] == 2].reshape(-1, 2)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(T), len(T)))
    return connected_components(graph, directed=False)[1]


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_bodies_are_those_of_the_edge_count(path):
    raw = trimesh.load(path, force="mesh", process=False)
    surface = surface_module._cleaned(raw, "")[0]
    np.testing.assert_array_equal(surface_module._bodies(surface), _eager_bodies(np.asarray(surface.faces)))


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


def test_the_callers_mesh_is_left_as_it_was():
    mesh = _soup(trimesh.creation.icosphere(2))
    vertices, triangles = mesh.vertices.copy(), mesh.faces.copy()
    obj = object_from_mesh(mesh)
    assert len(obj.faces) == 320
    np.testing.assert_array_equal(mesh.vertices, vertices)
    np.testing.assert_array_equal(mesh.faces, triangles)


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


def test_the_characteristic_length_is_that_of_the_used_vertices():
    mesh = trimesh.Trimesh(np.vstack([trimesh.creation.box().vertices, [[9, 9, 9]]]),
                           trimesh.creation.box().faces, process=False)
    center = np.array([0.1, 0.0, -0.2])
    want = float(np.linalg.norm(mesh.vertices[np.unique(mesh.faces)] - center, axis=1).max())
    assert mesh_module._characteristic_length(mesh, center) == want


# --------------------------------------------------------------------------- #
# the sequence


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
    reference = eager_faces(mesh.copy(), 0.05)
    mesh.vertices[:] = 0.0  # an edit after extraction
    for face, ref in zip(faces, reference):
        assert_same_face(face, ref)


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
