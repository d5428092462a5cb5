"""The object model: the surface of what is in the file (duplicates, degenerate triangles, several bodies),
and the load path's vertex merging and bodies as trimesh's own steps give them."""

import threading
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from formclosure_ros.common.budget import Budget
from formclosure_ros.common.exceptions import InvalidInputError, PlanningStopped
from formclosure_ros.common.options import PlanOptions
from formclosure_ros.common.outcomes import Termination
from formclosure_ros.geometry import surface as surface_module
from formclosure_ros.geometry.mesh import load_object, object_from_arrays, object_from_mesh
from formclosure_ros.planning.request import plan_grasp
from formclosure_ros.solver import verification


def _box(extents, at=(0.0, 0.0, 0.0)):
    box = trimesh.creation.box(extents=extents)
    box.apply_translation(at)
    return box


def winding_number(mesh, points):
    return verification.winding_number(np.asarray(mesh.vertices), np.asarray(mesh.faces), points)


def _assert_on_the_outer_surface(obj, points, face_indices):
    """A point just outside each contact is outside the solid, one just inside is inside it."""
    step = 1e-4 * obj.characteristic_length
    normals = np.array([obj.face(i).normal for i in face_indices])
    np.testing.assert_allclose(winding_number(obj.mesh, points + step * normals), 0.0, atol=1e-6)
    np.testing.assert_allclose(winding_number(obj.mesh, points - step * normals), 1.0, atol=1e-6)


def test_a_surface_saved_twice_is_one_surface():
    box = _box((3.0, 2.0, 1.0))
    twice = trimesh.util.concatenate([box, box.copy()])      # vertex-disjoint copy: two coincident shells
    obj = object_from_mesh(twice)
    assert len(obj.faces) == 6 and obj.report.duplicates_removed == 12 and obj.report.bodies_in_file == 1
    assert obj.center_of_mass_source == 'volume' and obj.report.watertight
    np.testing.assert_allclose(obj.center_of_mass, 0.0, atol=1e-12)
    options = PlanOptions(finger_count=5, friction_coefficient=0.5, max_planning_time=1.0)
    result = plan_grasp(obj, options=options)
    assert result.success
    gaps = np.linalg.norm(result.contact_points[:, None] - result.contact_points[None], axis=2)
    assert gaps[np.triu_indices(5, 1)].min() > 0  # no two fingers on one point


def test_degenerate_triangles_are_dropped_and_counted():
    box = _box((1.0, 1.0, 1.0))
    faces = np.vstack([box.faces, [[0, 0, 1], [0, 1, 1]]])  # two triangles with a repeated vertex
    obj = object_from_mesh(trimesh.Trimesh(box.vertices, faces, process=False))
    assert obj.report.degenerate_removed == 2 and len(obj.faces) == 6 and obj.report.watertight


def test_overlapping_pieces_are_their_union():
    """An L made of two overlapping boxes (a convex decomposition): the faces inside the solid are gone."""
    pieces = [_box((4.0, 1.0, 1.0), (2.0, 0.5, 0.5)), _box((1.0, 4.0, 1.0), (0.5, 2.0, 0.5))]
    obj = object_from_mesh(trimesh.util.concatenate(pieces))
    assert obj.report.union and obj.report.bodies_in_file == 2 and obj.report.watertight
    assert len(obj.faces) == 8                               # an L prism: 6 sides, top and bottom
    assert obj.mesh.volume == pytest.approx(7.0)             # not 8: the overlap counts once
    # centre of mass of the L (two 4x1x1 bars sharing the 1x1x1 corner), not of the two pieces
    np.testing.assert_allclose(obj.center_of_mass, [(4 * 2.0 + 3 * 0.5) / 7, (4 * 2.0 + 3 * 0.5) / 7, 0.5])
    for face in obj.faces:                                   # every face is on the outer surface
        inside_the_face = np.mean(face.region_vertices, axis=0)
        _assert_on_the_outer_surface(obj, inside_the_face[None], [face.index])
    result = plan_grasp(obj, options=PlanOptions(friction_coefficient=0.5, max_planning_time=1.0))
    assert result.success
    _assert_on_the_outer_surface(obj, result.contact_points, result.face_indices)


def test_touching_pieces_are_one_object():
    pieces = [_box((1.0, 1.0, 1.0)), _box((1.0, 1.0, 1.0), (1.0, 0, 0))]
    obj = object_from_mesh(trimesh.util.concatenate(pieces))
    assert obj.report.union and len(obj.faces) == 6 and obj.mesh.volume == pytest.approx(2.0)


def test_bodies_that_do_not_touch_are_refused_by_name():
    apart = trimesh.util.concatenate([_box((1.0, 1.0, 1.0)), _box((1.0, 1.0, 1.0), (5.0, 0, 0))])
    with pytest.raises(InvalidInputError, match='2 bodies that do not touch.*4.5..5.5'):
        object_from_mesh(apart)


def test_surfaces_some_open_that_do_not_touch_are_refused_by_name():
    open_box = _without_top(_box((1.0, 1.0, 1.0)))
    with pytest.raises(InvalidInputError, match=r'2 bodies that do not touch.*10 triangles within .*'
                                                r'12 triangles within \[2\.5\.\.3\.5'):
        object_from_mesh(trimesh.util.concatenate([open_box, _box((1.0, 1.0, 1.0), (3.0, 0, 0))]))


def _without_top(box):
    """The box with its +z side removed: an open shell."""
    return trimesh.Trimesh(box.vertices, box.faces[box.face_normals[:, 2] < 0.5], process=False)


def test_one_open_shell_is_an_object_with_a_surface_centroid():
    shell = _without_top(_box((2.0, 2.0, 2.0)))
    obj = object_from_mesh(shell)
    assert not obj.report.watertight and obj.center_of_mass_source == 'surface' and len(obj.faces) == 5


@pytest.mark.parametrize('name, content, words', [
    ('nan.obj', 'v nan 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 3 4\nf 1 4 2\nf 2 4 3\n', 'non-finite'),
    ('inf.obj', 'v 0 0 0\nv inf 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 3 4\nf 1 4 2\nf 2 4 3\n', 'non-finite'),
])
def test_non_finite_vertices_are_refused_not_dropped(tmp_path, name, content, words):
    path = tmp_path / name
    path.write_text(content)
    with pytest.raises(InvalidInputError, match=words):
        load_object(path)


def test_a_truncated_binary_stl_is_refused_with_its_sizes(tmp_path):
    path = tmp_path / 'box.stl'
    _box((1.0, 1.0, 1.0)).export(path)
    path.write_bytes(path.read_bytes()[:-30])
    with pytest.raises(InvalidInputError, match='header says 12 triangles'):
        load_object(path)


MESHES = Path(__file__).resolve().parents[1] / 'meshes'


def _pieces_of(soup):
    """The pieces of an OBJ with one vertex list per piece, by shared vertex indices (scipy, not ours)."""
    rows = np.repeat(np.arange(len(soup.faces)), 3)
    graph = coo_matrix((np.ones(rows.size), (rows, soup.faces.ravel())),
                       shape=(len(soup.faces), len(soup.vertices)))
    _, labels = connected_components(graph @ graph.T, directed=False)
    return [soup.submesh([np.flatnonzero(labels == k)], append=True) for k in np.unique(labels)]


@pytest.mark.parametrize('name, pieces', [('torus_coacd.obj', 11), ('torus_coacd.stl', 11),
                                          ('bracket_coacd.obj', 3), ('bracket_coacd.stl', 3)])
def test_a_convex_decomposition_is_grasped_on_its_outer_surface(name, pieces):
    """CoACD pieces (tools/make_test_meshes.py) meet along cut planes with small gaps: one object, and no
    fingertip on a cut plane inside it."""
    obj = load_object(MESHES / name)
    assert obj.report.union and obj.report.bodies_in_file == pieces and obj.report.watertight
    soup = trimesh.load(MESHES / name.replace('.stl', '.obj'), force='mesh', process=False)
    parts = _pieces_of(soup)
    assert len(parts) == pieces
    for fingers in (3, 4):
        options = PlanOptions(finger_count=fingers, friction_coefficient=0.5, max_planning_time=1.0)
        result = plan_grasp(obj, options=options)
        assert result.success, result.message
        _assert_on_the_outer_surface(obj, result.contact_points, result.face_indices)
        step = 1e-4 * obj.characteristic_length
        normals = np.array([obj.face(i).normal for i in result.face_indices])
        for part in parts:  # just outside a contact is outside every piece of the file
            outside = winding_number(part, result.contact_points + step * normals)
            np.testing.assert_allclose(outside, 0.0, atol=1e-6)


def test_a_box_resting_on_a_box_keeps_its_exposed_faces_exact():
    """Exactly touching pieces are united as they are: nothing is moved to close a gap that is not there."""
    low = _box((1.0, 1.0, 1.0), (0.5, 0.5, 0.5))
    high = _box((0.5, 0.5, 0.5), (0.5, 0.5, 1.25))
    obj = object_from_mesh(trimesh.util.concatenate([low, high]))
    assert obj.report.union and obj.mesh.volume == pytest.approx(1.125, rel=1e-12)
    np.testing.assert_allclose(np.abs(obj.mesh.vertices - np.round(obj.mesh.vertices * 4) / 4).max(), 0.0,
                               atol=1e-12)  # every vertex where the boxes have theirs


def test_pieces_across_a_small_gap_move_by_the_gap_only():
    """A box resting on another across a gap of 1e-5: one object, its exposed faces within the gap."""
    low = _box((1.0, 1.0, 1.0), (0.5, 0.5, 0.5))
    high = _box((0.5, 0.5, 0.5), (0.5, 0.5, 1.25 + 1e-5))
    obj = object_from_mesh(trimesh.util.concatenate([low, high]))
    assert obj.report.union and obj.report.watertight
    top_of_low = [f for f in obj.faces if f.normal[2] > 0.99 and abs(f.offset - 1.0) < 1e-3]
    assert top_of_low and all(abs(f.offset - 1.0) <= 1.1e-5 for f in top_of_low)


@pytest.mark.parametrize('second, words', [
    (_box((1.0, 1.0, 1.0), (1.5, 1.5, 1.5)), 'do not touch'),    # corner to corner
    (_box((1.0, 1.0, 1.0), (1.5, 1.5, 0.5)), 'do not touch'),    # along an edge
    (_box((1.0, 1.0, 1.0), (1.5005, 0.5, 0.5)), 'do not touch'),  # a gap of 2.5e-4 of the size
])
def test_boxes_meeting_at_a_point_or_an_edge_are_two_objects(second, words):
    first = _box((1.0, 1.0, 1.0), (0.5, 0.5, 0.5))
    with pytest.raises(InvalidInputError, match=words):
        object_from_mesh(trimesh.util.concatenate([first, second]))


def test_meshes_that_are_no_object_are_refused_by_name():
    flat = _box((1.0, 1.0, 1.0))
    flat.vertices[:, 2] = 0.0
    with pytest.raises(InvalidInputError, match='no volume|degenerate'):
        object_from_mesh(trimesh.util.concatenate([flat, _box((1.0, 1.0, 1.0), (3.0, 0, 0))]))
    huge = _box((1.0, 1.0, 1.0))
    huge.apply_scale(1e12)
    with pytest.raises(InvalidInputError, match='beyond 1e\\+09'):
        object_from_mesh(huge)


def test_a_closed_mesh_with_a_flipped_triangle_is_mended():
    box = _box((2.0, 1.0, 1.0))
    faces = box.faces.copy()
    faces[0] = faces[0][::-1]
    obj = object_from_mesh(trimesh.Trimesh(box.vertices, faces, process=False))
    assert len(obj.faces) == 6 and obj.center_of_mass_source == 'volume'
    assert obj.mesh.volume == pytest.approx(2.0)


def test_a_truncated_binary_stl_whose_header_says_solid_is_refused(tmp_path):
    path = tmp_path / 'solidworks.stl'
    _box((1.0, 1.0, 1.0)).export(path)
    data = bytearray(path.read_bytes())
    data[:5] = b'solid'
    path.write_bytes(bytes(data[:-30]))
    with pytest.raises(InvalidInputError, match='header says 12 triangles'):
        load_object(path)


# -- many pieces: counted before the clean-up, which its budget stops ---------------------------------------

def _separate_triangles(n):
    """``n`` one-triangle pieces, none touching another: vertices and triangles."""
    i = np.arange(n)
    corners = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    at = 3.0 * np.stack([i % 100, (i // 100) % 100, i // 10_000], axis=1)
    return (corners[None] + at[:, None]).reshape(-1, 3), np.arange(3 * n).reshape(-1, 3)


def _boxes_in_a_row(n, gap=1e-5):
    """``n`` unit boxes in a row, each across ``gap`` from the next: one object, after the gaps are closed."""
    return trimesh.util.concatenate([_box((1.0, 1.0, 1.0), ((1.0 + gap) * k, 0.0, 0.0)) for k in range(n)])


def test_ten_thousand_separate_pieces_are_refused_before_their_clean_up():
    vertices, triangles = _separate_triangles(10_000)
    began = time.perf_counter()
    with pytest.raises(InvalidInputError, match='10000 separate pieces, more than max_pieces = 256'):
        object_from_arrays(vertices, triangles, max_pieces=256)
    elapsed = time.perf_counter() - began
    print(f'10,000 one-triangle pieces refused in {elapsed:.3f} s')
    assert elapsed < 5.0  # a loose guard against per-piece work before the count


def test_pieces_up_to_the_limit_load_as_without_it():
    torus = MESHES / 'torus_coacd.obj'
    unlimited = load_object(torus)
    limited = load_object(torus, max_pieces=11)
    assert limited.report == unlimited.report and limited.report.bodies_in_file == 11
    np.testing.assert_array_equal(limited.mesh.faces, unlimited.mesh.faces)
    np.testing.assert_array_equal(limited.mesh.vertices, unlimited.mesh.vertices)
    with pytest.raises(InvalidInputError, match=r'11 separate pieces, more than max_pieces = 10 \(.*torus'):
        load_object(torus, max_pieces=10)


def test_pieces_over_the_limit_by_edges_are_counted_by_the_file():
    """Two boxes meeting along a side triangulated differently on each side: four bodies joined by edges,
    two by the file's vertex lists, which is what the limit counts when the edges give more."""
    pieces = trimesh.util.concatenate([_box((1.0, 1.0, 1.0)), _box((1.0, 1.0, 1.0), (1.0, 0.0, 0.0))])
    obj = object_from_mesh(pieces, max_pieces=2)
    assert obj.report.union and obj.report.bodies_in_file == 2 and obj.mesh.volume == pytest.approx(2.0)
    with pytest.raises(InvalidInputError, match='2 separate pieces, more than max_pieces = 1'):
        object_from_mesh(pieces, max_pieces=1)


def test_the_clean_up_of_many_pieces_stops_when_cancelled():
    pieces = _boxes_in_a_row(300)
    budget = Budget(60.0)
    timer = threading.Timer(0.05, budget.cancel.set)
    timer.start()
    try:
        with pytest.raises(PlanningStopped, match='cancelled') as stopped:
            object_from_mesh(pieces, budget=budget)
        late = time.perf_counter() - budget.start - 0.05
    finally:
        timer.cancel()
    assert stopped.value.termination is Termination.CANCELLED
    print(f'300 pieces: stopped {late:.3f} s after the cancel')
    assert late < 1.0  # a loose guard: the budget is asked after each piece


def test_the_clean_up_of_many_pieces_stops_at_its_deadline():
    with pytest.raises(PlanningStopped, match='time limit') as stopped:
        object_from_mesh(_boxes_in_a_row(3), budget=Budget(0.0))
    assert stopped.value.termination is Termination.TIME_LIMIT
    assert object_from_mesh(_boxes_in_a_row(3), budget=Budget(60.0)).report.bodies_in_file == 3


# --------------------------------------------------------------------------- #
# the load path: the same surface as trimesh's own steps

FILES = [MESHES.parents[1] / "meshes" / "example1_cube.obj", *sorted(MESHES.iterdir())]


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
    lambda: trimesh.load(MESHES / "torus_coacd.stl", force="mesh", process=False),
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


def test_the_callers_mesh_is_left_as_it_was():
    mesh = _soup(trimesh.creation.icosphere(2))
    vertices, triangles = mesh.vertices.copy(), mesh.faces.copy()
    obj = object_from_mesh(mesh)
    assert len(obj.faces) == 320
    np.testing.assert_array_equal(mesh.vertices, vertices)
    np.testing.assert_array_equal(mesh.faces, triangles)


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
