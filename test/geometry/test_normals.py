"""Normal cones of points on a surface (geometry.normals) and the robust friction cones built on them."""

import numpy as np
import pytest
import trimesh
from scipy.optimize import nnls

from formclosure_ros.geometry.mesh import object_from_mesh
from formclosure_ros.geometry.normals import NormalCones
from formclosure_ros.solver.wrenches import robust_friction


@pytest.fixture(scope="module")
def box():
    return object_from_mesh(trimesh.creation.box(extents=(2.0, 2.0, 2.0)))


def _top(obj):
    return int(np.argmax(np.asarray(obj.faces.normals)[:, 2]))


def test_a_face_interior_has_no_spread_and_an_edge_the_dihedral_angle(box):
    cones, top = NormalCones.of(box), _top(box)
    points = np.array([[0.0, 0.0, 1.0], [1.0, 0.3, 1.0], [1.0, 1.0, 1.0], [0.999, 0.0, 1.0],
                       [0.99, 0.0, 1.0]])
    spread = cones.spread(points, np.full(len(points), top), 0.005)
    assert spread[0] == 0.0
    assert spread[1] == pytest.approx(np.pi / 2)       # on an edge
    assert spread[2] == pytest.approx(np.pi / 2)       # on a corner
    assert spread[3] == pytest.approx(np.pi / 2)       # 0.001 from the edge, within 0.005
    assert spread[4] == 0.0                            # 0.01 from it


def test_a_curved_mesh_spreads_by_the_angle_between_its_sections():
    sections = 32
    obj = object_from_mesh(trimesh.creation.cylinder(1.0, 2.0, sections=sections))
    normals = np.asarray(obj.faces.normals)
    side = [i for i in range(len(obj.faces)) if abs(normals[i, 2]) < 1e-9]
    face = obj.faces[side[0]]
    corner = np.asarray(face.region_vertices)
    on_edge = corner[np.argmin(np.abs(corner[:, 2]))] * [1, 1, 0]        # a vertical edge, at z = 0
    spread = NormalCones.of(obj).spread(on_edge[None], [side[0]], 1e-3)
    assert spread[0] == pytest.approx(2 * np.pi / sections, rel=1e-6)


@pytest.mark.parametrize("mu, m", [(0.5, 8), (0.3, 4), (1.0, 16)])
def test_the_robust_cone_lies_in_the_cone_of_every_normal_within_its_spread(mu, m):
    rng = np.random.default_rng(3)
    spread = 0.1
    robust = robust_friction(mu, m, np.array([spread]))[0]
    assert 0 < robust < mu
    n = np.array([0.0, 0.0, 1.0])
    theta = 2 * np.pi * np.arange(m) / m
    edges = n + robust * np.column_stack([np.cos(theta), np.sin(theta), np.zeros(m)])
    for _ in range(20):
        tilt = rng.uniform(0, spread)
        axis = rng.normal(size=3)
        axis -= axis[2] * n
        axis /= np.linalg.norm(axis)
        tilted = np.cos(tilt) * n + np.sin(tilt) * np.cross(axis, n)
        t1 = np.cross(tilted, rng.normal(size=3))
        t1 /= np.linalg.norm(t1)
        t2 = np.cross(tilted, t1)
        turn = rng.uniform(0, 2 * np.pi)
        other = np.array([tilted + mu * (np.cos(a + turn) * t1 + np.sin(a + turn) * t2) for a in theta])
        for edge in edges:   # each edge is a positive combination of the other pyramid's edges
            _, residual = nnls(other.T, edge)
            assert residual < 1e-9


def test_no_spread_keeps_mu_and_an_edge_sharper_than_the_cone_leaves_none():
    mu = robust_friction(0.5, 8, np.array([0.0, 0.05, np.pi / 2]))
    assert mu[0] == 0.5 and 0 < mu[1] < 0.5 and mu[2] <= 0
