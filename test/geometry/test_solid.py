"""Triangle soups as stacks send them: the solid of their generalized winding number (geometry/solid.py).

Each soup is built from a watertight original, which gives the truth: the centre of mass, and an
independent check of every claimed grasp (winding numbers of the original just outside and just inside
each contact, and the margin LP).
"""

import numpy as np
import pytest
import trimesh

from formclosure_ros import PlanOptions, object_from_mesh, plan_grasp
from formclosure_ros.benchmarks.soups import box_of_overlapping_quads as _box_of_overlapping_quads
from formclosure_ros.benchmarks.soups import can as _can
from formclosure_ros.benchmarks.soups import flipped as _flipped
from formclosure_ros.benchmarks.soups import mug_with_internal_faces as _mug_with_internal_faces
from formclosure_ros.benchmarks.soups import touching_decomposition as _touching_decomposition
from formclosure_ros.common.exceptions import InvalidInputError
from formclosure_ros.solver.verification import contact_problems, winding_number

OPTIONS = PlanOptions(friction_coefficient=0.5, max_grasps=3, max_planning_time=1.0)


SOUPS = {
    "can of a tube and two caps": _can,
    "box of six overlapping quads": _box_of_overlapping_quads,
    "mug with internal faces": _mug_with_internal_faces,
    "can with a quarter of its triangles flipped": lambda: (_flipped(_can()[0]), _can()[1]),
    "decomposition touching at 1e-7": _touching_decomposition,
}


def _checked_plan(obj, original):
    result = plan_grasp(obj, options=OPTIONS)
    assert result.success, result.message
    truth = (np.asarray(original.vertices), np.asarray(original.faces))
    for grasp in result.grasps:
        problems = contact_problems(obj, grasp.face_indices, grasp.contact_points, result.torque_scale,
                                    OPTIONS, original=truth)
        assert problems == [], (grasp.face_indices, problems)
    return result


@pytest.mark.parametrize("make", SOUPS.values(), ids=SOUPS.keys())
def test_a_soup_is_its_solid_with_the_centre_of_mass_of_its_original(make):
    soup, original = make()
    obj = object_from_mesh(soup, name="soup")
    size = obj.characteristic_length
    assert np.linalg.norm(obj.center_of_mass - original.center_mass) <= 1e-3 * size, obj.report.summary()
    assert obj.report.bounds_solid
    assert obj.center_of_mass_source in ("volume", "winding solid", "winding solid, grid")
    normals_out = [np.dot(f.normal, f.centroid - obj.center_of_mass) > 0 for f in obj.faces]
    assert all(normals_out)  # outward, whatever the file's winding (every soup here is convex)
    _checked_plan(obj, original)


def test_the_soups_say_what_was_done():
    can = object_from_mesh(_can()[0]).report
    assert can.solid == "winding" and can.bodies_in_file == 3 and can.left_out == ()
    assert "3 surfaces, some open, were joined by their winding number" in can.notes()
    flipped = object_from_mesh(_flipped(_can()[0])).report
    assert flipped.flipped > 0 and flipped.solid == "winding"
    mug = object_from_mesh(_mug_with_internal_faces()[0]).report
    assert mug.left_out and "is inside the solid" in mug.left_out[0] and mug.not_graspable == 2
    quads = object_from_mesh(_box_of_overlapping_quads()[0]).report
    assert quads.partly_graspable == 12 and quads.solid == "winding"   # each quad clipped to the box


def test_no_face_and_no_contact_in_the_seam_of_touching_pieces():
    soup, original = _touching_decomposition()
    obj = object_from_mesh(soup)
    assert obj.report.solid == "union" and obj.report.not_graspable > 0
    in_seam = [f.index for f in obj.faces if abs(abs(f.normal[0]) - 1) < 1e-9 and abs(f.centroid[0]) < 1e-3]
    assert in_seam == []
    result = _checked_plan(obj, original)
    pieces = (np.asarray(soup.vertices), np.asarray(soup.faces))
    for grasp in result.grasps:   # just outside each contact, outside every piece
        normals = np.array([obj.face(i).normal for i in grasp.face_indices])
        outside = winding_number(*pieces, grasp.contact_points + 1e-3 * obj.characteristic_length * normals)
        assert np.abs(outside).max() < 0.01


def test_a_stray_open_piece_is_left_out_and_named():
    box = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    label = trimesh.Trimesh([[0.2, 0, 0], [0.25, 0, 0], [0.25, 0.05, 0]], [[0, 1, 2]], process=False)
    obj = object_from_mesh(trimesh.util.concatenate([box, label]))
    assert len(obj.faces) == 6 and obj.report.solid == "winding"
    assert len(obj.report.left_out) == 1 and "1 triangles within [0.2..0.25" in obj.report.left_out[0]
    assert "encloses nothing" in obj.report.left_out[0]
    assert any(n.startswith("left out: ") for n in obj.report.notes())


def test_surfaces_that_enclose_nothing_are_refused():
    sheets = [trimesh.Trimesh([[0, 0, z], [1, 0, z], [0, 1, z]], [[0, 1, 2]], process=False) for z in (0, 2)]
    with pytest.raises(InvalidInputError, match="enclose no solid"):
        object_from_mesh(trimesh.util.concatenate(sheets))


@pytest.mark.parametrize("make", [_can, _touching_decomposition], ids=["can", "decomposition"])
def test_a_soup_in_millimetres_with_mesh_scale_is_the_soup_in_metres(make):
    soup, _ = make()
    metres = object_from_mesh(soup)
    millimetres = trimesh.Trimesh(np.asarray(soup.vertices) * 1000.0, soup.faces, process=False)
    unscaled = object_from_mesh(millimetres)
    assert any("implausible in metres" in n for n in unscaled.notes())
    scaled = object_from_mesh(millimetres, scale=0.001)
    assert not any("implausible" in n for n in scaled.notes())
    assert len(scaled.faces) == len(metres.faces) and scaled.report.solid == metres.report.solid
    assert np.allclose(scaled.center_of_mass, metres.center_of_mass, atol=1e-9)
    assert scaled.characteristic_length == pytest.approx(metres.characteristic_length, rel=1e-9)
    result = plan_grasp(scaled, options=OPTIONS)
    assert result.success and np.abs(result.contact_points).max() < 0.1   # metres, not millimetres


def test_bodies_that_do_not_touch_are_refused_or_the_largest_is_planned():
    knob = trimesh.creation.box(extents=(0.02, 0.02, 0.02))
    knob.apply_translation((0.3, 0, 0))
    for body, solid in ((trimesh.creation.box(extents=(0.1, 0.1, 0.1)), "union"), (_can()[0], "winding")):
        soup = trimesh.util.concatenate([body, knob])
        with pytest.raises(InvalidInputError, match=r"2 bodies that do not touch.*\(largest_body\)"):
            object_from_mesh(soup)
        obj = object_from_mesh(soup, largest_body=True)
        assert obj.report.solid == solid and obj.mesh.bounds[1][0] < 0.1   # the knob is not in it
        assert len(obj.report.left_out) == 1
        assert obj.report.left_out[0].startswith("a body of 12 triangles within [0.29..0.31")
        assert obj.report.left_out[0].endswith("does not touch the largest")
        assert f"left out: {obj.report.left_out[0]}" in obj.notes()
        assert any(n.endswith("were joined (their union), but for those left out") or
                   n.endswith("by their winding number, but for those left out") for n in obj.notes())
        assert plan_grasp(obj, options=OPTIONS).success


def test_a_soup_read_from_an_stl_is_the_soup_of_its_arrays(tmp_path):
    """An STL holds no shared vertices (every triangle is a piece of the file): the same object."""
    from formclosure_ros import load_object
    soup, original = _flipped(_can()[0]), _can()[1]
    path = tmp_path / "can.stl"
    soup.export(path)
    from_file, from_arrays = load_object(path), object_from_mesh(soup)
    assert from_file.report.solid == from_arrays.report.solid == "winding"
    assert len(from_file.faces) == len(from_arrays.faces)
    assert np.allclose(from_file.center_of_mass, original.center_mass, atol=1e-6)


def test_a_soup_with_a_crack_takes_its_centre_of_mass_from_the_nearly_closed_boundary():
    """Two open hemispheres 1e-6 apart: the boundary does not close, but its integral about two origins
    agrees, and is used (no grid)."""
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.05)
    top = sphere.triangles_center[:, 2] > 0
    upper = trimesh.Trimesh(sphere.vertices, sphere.faces[top], process=False)
    lower = trimesh.Trimesh(sphere.vertices - [0, 0, 1e-6], sphere.faces[~top], process=False)
    obj = object_from_mesh(trimesh.util.concatenate([upper, lower]))
    assert obj.report.solid == "winding" and obj.center_of_mass_source == "winding solid, nearly closed"
    assert np.linalg.norm(obj.center_of_mass - sphere.center_mass) <= 1e-4 * obj.characteristic_length


def test_a_soup_of_long_slivers_has_the_winding_number_of_its_triangles():
    """A can of 1000 sections (a CAD cylinder: 6,000 long slivers): the hierarchy is built on shorter
    pieces of the same triangles, so the winding number is the exact one, and the can loads as the
    48-section can does."""
    from formclosure_ros.geometry.solid import WindingSolid, _subdivided
    soup, original = _can(sections=1000)
    corners = np.asarray(soup.vertices)[np.asarray(soup.faces)]
    pieces = _subdivided(corners)
    assert pieces is not None and len(pieces) > 10 * len(corners)
    area = np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)
    parts = np.cross(pieces[:, 1] - pieces[:, 0], pieces[:, 2] - pieces[:, 0])
    assert np.linalg.norm(parts, axis=1).sum() == pytest.approx(area.sum(), rel=1e-9)
    normal = parts.sum(axis=0)   # the pieces are wound as their triangles: the same vector area
    whole = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]).sum(axis=0)
    assert np.allclose(normal, whole, atol=1e-12)
    rng = np.random.default_rng(0)
    rows = rng.choice(len(soup.faces), 300, replace=False)
    near = soup.triangles_center[rows], 1e-4 * soup.face_normals[rows]   # the probes' distance
    points = np.concatenate([near[0] + near[1], near[0] - near[1],
                             rng.uniform(soup.bounds[0], soup.bounds[1], (300, 3))])
    exact = winding_number(np.asarray(soup.vertices), np.asarray(soup.faces), points)
    assert np.abs(WindingSolid(soup.vertices, soup.faces).winding(points) - exact).max() < 0.02
    obj = object_from_mesh(soup)
    assert obj.report.solid == "winding" and obj.report.not_graspable == 0
    assert np.linalg.norm(obj.center_of_mass - original.center_mass) <= 1e-3 * obj.characteristic_length
