"""Automatic faces over the whole surface: a curved object whose largest faces all lie on its base, the cube,
a random polyhedron, the verdicts for a whole object and for the sets examined."""

import numpy as np
import pytest
import trimesh

from formclosure_ros.common.exceptions import InvalidInputError
from formclosure_ros.common.options import PlanOptions
from formclosure_ros.common.outcomes import PlanStatus
from formclosure_ros.geometry.mesh import object_from_mesh
from formclosure_ros.planning.auto_faces import plan_automatic_faces, rank_face_sets
from formclosure_ros.planning.request import plan_grasp
from formclosure_ros.solver.certificates import infeasibility_reason
from formclosure_ros.solver.closure import positive_combination_margin
from formclosure_ros.solver.wrenches import ContactWrenchModel


@pytest.fixture(scope='module')
def dome():
    """A dome of 1280 triangles on a base creased by 0.17 degrees into 32 faces, the largest of all."""
    t = np.linspace(0, np.pi / 2, 21)
    profile = np.vstack([[0, -0.003], [1.0, 0.0], np.column_stack([np.cos(t[1:]), np.sin(t[1:])])])
    profile[-1, 0] = 0.0
    return object_from_mesh(trimesh.creation.revolve(profile, sections=32))


def test_the_largest_faces_alone_say_nothing_of_the_dome(dome, fingers=4):
    largest = sorted(dome.faces, key=lambda f: -f.area)[:12]
    assert all(f.normal[2] < -0.99 for f in largest)   # all on the base
    options = PlanOptions(friction_coefficient=0.5)
    L = dome.characteristic_length
    for face_set in rank_face_sets(dome, fingers)[:20]:
        model = ContactWrenchModel([dome.face(i) for i in face_set], 0.5, 8, dome.center_of_mass,
                                   options.torque_scale_for(L))
        assert infeasibility_reason(model) is not None  # every such set pushes the same way


@pytest.mark.parametrize('fingers, mu', [(3, 0.5), (4, 0.5), (4, 1.0), (5, 1.0)])
def test_the_whole_surface_gives_a_grasp_on_the_dome(dome, fingers, mu):
    options = PlanOptions(friction_coefficient=mu, finger_count=fingers)
    result = plan_automatic_faces(dome, options=options)
    assert result.success, result.message
    assert len(set(result.face_indices)) == fingers
    assert any(dome.face(i).normal[2] > 0 for i in result.face_indices)  # not only the base
    # Independent check: the margin LP on wrenches rebuilt from the returned points.
    model = ContactWrenchModel([dome.face(i) for i in result.face_indices], mu, 8, dome.center_of_mass,
                               result.torque_scale)
    assert positive_combination_margin(model.primitive_wrenches(result.contact_points)) > 0
    gaps = np.linalg.norm(result.contact_points[:, None] - result.contact_points[None], axis=2)
    least = options.min_contact_distance * dome.characteristic_length
    assert gaps[np.triu_indices(fingers, 1)].min() >= least


def test_as_many_fingers_as_faces(cube):
    """Six fingers on the cube's six faces: most random draws repeat a face, some chunks keep none."""
    result = plan_grasp(cube, None, PlanOptions(finger_count=6))
    assert result.success and sorted(result.face_indices) == [0, 1, 2, 3, 4, 5], result.message


def test_automatic_faces_on_the_cube(cube):
    result = plan_automatic_faces(cube, 4, PlanOptions())
    assert result.success and len(result.face_indices) == 4
    assert len(set(result.face_indices)) == 4
    assert "chosen automatically" in result.message
    # The history covers every set tried; the result's figures are the chosen set's.
    assert result.iterations == sum(1 for r in result.history if r.k > 0)
    chosen = [r for r in result.history if r.face_indices == tuple(result.face_indices)]
    assert chosen[-1].form_closure and chosen[-1].distance_difference == result.distance_difference
    assert len({r.face_indices for r in result.history}) > 1
    # At least as good as the paper's faces.
    paper = plan_grasp(cube, [0, 1, 2, 3])
    assert result.epsilon >= paper.epsilon > 0
    # Independent check of the returned grasp.
    model = ContactWrenchModel([cube.face(i) for i in result.face_indices], 0.1, 8, cube.center_of_mass, 1.0)
    assert positive_combination_margin(model.primitive_wrenches(result.contact_points)) > 0


def test_automatic_faces_on_a_random_polyhedron():
    rng = np.random.default_rng(8)
    obj = object_from_mesh(trimesh.convex.convex_hull(rng.normal(size=(40, 3))))
    options = PlanOptions(friction_coefficient=0.5, torque_scale="auto")
    for fingers in (3, 4):
        result = plan_automatic_faces(obj, fingers, options)
        assert result.success and len(set(result.face_indices)) == fingers
        again = plan_automatic_faces(obj, fingers, options)
        assert again.face_indices == result.face_indices  # deterministic
        np.testing.assert_array_equal(again.contact_points, result.contact_points)


def _creased_corner():
    """The sides +x, +y, +z of a unit cube, each a 2 x 2 grid whose centre is raised by 0.5%."""
    vertices, triangles = [], []
    for axis in range(3):
        u, v = [a for a in range(3) if a != axis]
        grid = np.zeros((3, 3, 3))
        for i in range(3):
            for j in range(3):
                grid[i, j, axis] = 1.0 + (0.005 if i == j == 1 else 0.0)
                grid[i, j, u], grid[i, j, v] = i / 2, j / 2
        base = len(vertices)
        vertices += list(grid.reshape(-1, 3))
        for i in range(2):
            for j in range(2):
                a, b, c, d = (base + 3 * i + j, base + 3 * (i + 1) + j, base + 3 * (i + 1) + j + 1,
                              base + 3 * i + j + 1)
                triangles += [(a, b, c), (a, c, d)]
    mesh = trimesh.Trimesh(np.array(vertices), np.array(triangles))
    mesh.fix_normals()
    if mesh.face_normals.sum() < 0:  # outward: away from the cube's inside
        mesh.invert()
    return mesh


def test_automatic_faces_are_infeasible_only_for_the_whole_object(cube):
    # The open corner of a box (faces +x, +y, +z only): at mu 0.3 every force pushes into the negative
    # octant, whatever faces and points: INFEASIBLE, for the whole object.
    box = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
    corner = trimesh.Trimesh(box.vertices, box.faces[(box.face_normals > 0.5).any(axis=1)], process=False)
    result = plan_automatic_faces(object_from_mesh(corner), 3, PlanOptions(friction_coefficient=0.3))
    assert result.status is PlanStatus.INFEASIBLE and 'every one of the 1 face sets' in result.message
    # Each side creased into 8 faces (24 faces, 2024 sets of 3): with only 4 sets examined, it is the
    # certificate of the whole object that says INFEASIBLE.
    creased = object_from_mesh(_creased_corner())
    assert len(creased.faces) == 24
    result = plan_automatic_faces(creased, 3, PlanOptions(friction_coefficient=0.3), max_candidate_faces=4)
    assert result.status is PlanStatus.INFEASIBLE and 'whole object' in result.message, result.message
    # The cube at mu 0.3: the three faces of a corner are certified, but that says nothing of the
    # cube; a set with opposed faces is found.
    result = plan_automatic_faces(cube, 3, PlanOptions(friction_coefficient=0.3))
    assert result.success
    normals = np.array([cube.face(i).normal for i in result.face_indices])
    assert np.min(normals @ normals.T) < -0.99  # two of the faces are opposite


def test_no_grasp_among_the_sets_examined_is_not_found_and_says_how_many(cube):
    # No time to plan any set: nothing was proved about the cube, so the verdict is NOT_FOUND, with
    # what was examined.
    result = plan_automatic_faces(cube, 3, PlanOptions(max_planning_time=1e-6))
    assert result.status is PlanStatus.NOT_FOUND and result.termination == 'time_limit', result.message
    assert 'of 20 possible' in result.message and 'random grasps over the whole surface' in result.message


def test_rank_face_sets_refuses_too_few_fingers(cube):
    with pytest.raises(InvalidInputError, match="fewer than 3"):
        rank_face_sets(cube, 2)
    with pytest.raises(InvalidInputError, match="faces"):
        rank_face_sets(cube, 7)
