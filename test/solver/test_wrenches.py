"""Friction cones and primitive wrenches (eqs. 1-4), and the centroid map of Sec. 3.4."""

from pathlib import Path

import numpy as np
import pytest

from formclosure_ros.geometry.mesh import load_object
from formclosure_ros.solver.wrenches import ContactWrenchModel, friction_cone_edges, tangent_basis

CUBE = Path(__file__).resolve().parents[2] / "meshes" / "example1_cube.obj"


@pytest.fixture(scope="module")
def cube():
    return load_object(CUBE)


@pytest.mark.parametrize("mu, m", [(0.1, 8), (1.3, 3), (0.5, 32)])
def test_cone_edges_have_unit_normal_part_and_tangential_part_mu(cube, mu, m):
    face = cube.face(1)
    edges = friction_cone_edges(face, mu, m)
    n_in = -face.normal
    assert edges.shape == (m, 3)
    np.testing.assert_allclose(edges @ n_in, 1.0)
    tangential = edges - np.outer(edges @ n_in, n_in)
    np.testing.assert_allclose(np.linalg.norm(tangential, axis=1), mu)
    np.testing.assert_allclose(edges.mean(axis=0), n_in, atol=1e-12)  # symmetric about the normal
    t1, t2, n = tangent_basis(face)
    np.testing.assert_allclose(np.cross(t1, t2), n, atol=1e-12)  # right-handed


def test_primitive_wrenches_are_force_and_scaled_torque_about_the_centre(cube):
    rng = np.random.default_rng(0)
    faces = [cube.face(i) for i in (0, 1, 2, 3)]
    center = np.array([0.3, -0.2, 0.1])
    model = ContactWrenchModel(faces, 0.2, 6, center, torque_scale=0.5)
    points = rng.normal(size=(4, 3))
    W = model.primitive_wrenches(points)
    assert W.shape == (24, 6)
    for i, w in enumerate(W):
        j, s = i // 6, model.edges[i // 6, i % 6]
        np.testing.assert_allclose(w[:3], s)
        np.testing.assert_allclose(w[3:], 0.5 * np.cross(points[j] - center, s), atol=1e-12)
    A, B = model.centroid_map()
    np.testing.assert_allclose(A + B @ points.ravel(), W.mean(axis=0), atol=1e-12)


def test_the_model_is_built_from_the_per_face_formulas_exactly():
    """The vectorized construction gives the very floats of eq. (1) face by face and of -lambda skew(s)."""
    import trimesh

    from formclosure_ros.geometry.mesh import object_from_mesh
    from formclosure_ros.solver.wrenches import ContactWrenchModel, friction_cone_edges, skew
    obj = object_from_mesh(trimesh.creation.icosphere(subdivisions=2))
    faces = obj.faces[::37]
    model = ContactWrenchModel(faces, 0.37, 7, obj.center_of_mass, 0.61)
    np.testing.assert_array_equal(model.edges, np.stack([friction_cone_edges(f, 0.37, 7) for f in faces]))
    np.testing.assert_array_equal(model.torque_maps,
                                  -0.61 * np.stack([skew(s) for s in model.edges.reshape(-1, 3)]))
    np.testing.assert_array_equal(model.frames, np.stack([np.stack(tangent_basis(f)) for f in faces]))
