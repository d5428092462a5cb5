"""The independent checks of a grasp (the catalogue's and the node's)."""

import numpy as np
import trimesh

from formclosure_ros.solver import verification


def test_winding_number_in_blocks_is_the_same(monkeypatch):
    mesh = trimesh.creation.icosphere(2)
    points = np.array([[0, 0, 0], [2.0, 0, 0], [0.5, 0.2, 0.1]])
    whole = verification.winding_number(mesh.vertices, mesh.faces, points)
    monkeypatch.setattr(verification, "_PAIRS_PER_BLOCK", 7)
    np.testing.assert_allclose(verification.winding_number(mesh.vertices, mesh.faces, points), whole,
                               atol=1e-12)
    np.testing.assert_allclose(whole, [1.0, 0.0, 1.0], atol=1e-9)
