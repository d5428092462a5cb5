"""The fast geometry helpers of formclosure_ros.geometry.polygons give numpy's floats, bit for bit."""

import numpy as np

from formclosure_ros.geometry.polygons import cross, halfspaces, norm


def numpy_halfspaces(poly, normal):
    edges = np.roll(poly, -1, axis=-2) - poly
    rows = np.cross(edges, normal[..., None, :])
    rows /= np.linalg.norm(rows, axis=-1, keepdims=True)
    return rows, np.einsum("...j,...j->...", rows, poly)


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
