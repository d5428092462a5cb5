"""Cheap certificates that no contact points on the chosen faces give form closure.

Each test is a necessary condition for form closure that holds for every
choice of points on the faces, checked by one small LP, before any search:

* the force parts of the primitive wrenches (the friction-cone edges, which
  do not depend on the points) must positively span R^3;
* the torque parts must positively span R^3 for some choice of points.  The
  torque of edge ``s`` at point ``p`` of face ``j`` is ``lambda (p - c) x s``,
  linear in ``p``, and ``p`` is a convex combination of the vertices of the
  face's contact region.  If the torques at the region vertices do not
  positively span R^3 there is a ``tau != 0`` with ``tau . torque >= 0`` for
  all of them, hence for every point of every region, and the pure wrench
  ``(0, -tau)`` cannot be resisted.

A grasp with fewer than three hard point contacts is refused earlier, as
invalid input (:class:`formclosure_ros.exceptions.InvalidInputError`).
"""

from __future__ import annotations

import numpy as np

from .closure import QualitativeTest, positively_spans
from .wrenches import ContactWrenchModel


def infeasibility_reason(model: ContactWrenchModel, test: QualitativeTest | None = None) -> str | None:
    """Return why form closure is impossible on the model's faces, or None.

    ``None`` means only that no certificate applies: a grasp may or may not
    exist.
    """
    test = test or QualitativeTest()
    if not positively_spans(model.forces, test):
        return ("the friction cones of these faces cannot push in every direction: their force parts "
                f"do not positively span R^3 at mu = {model.mu:g}, whatever the contact points")
    torques = []
    for j, face in enumerate(model.faces):
        rel = np.asarray(face.region_vertices, dtype=float) - model.center  # (k, 3)
        edges = model.edges[j]  # (m, 3)
        torques.append(np.cross(rel[:, None, :], edges[None, :, :]).reshape(-1, 3))
    if not positively_spans(np.vstack(torques), test):
        return ("no contact points on these faces can resist every torque: the torques of the cone edges at "
                "the face corners do not positively span R^3")
    return None
