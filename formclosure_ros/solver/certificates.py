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
  ``(0, -tau)`` cannot be resisted;
* the same argument for whole wrenches: the primitive wrench of edge ``s`` at
  ``p`` is affine in ``p``, so the wrench at any point of a region is the same
  convex combination of the wrenches at the region's vertices.  If the
  wrenches at all region vertices, over all fingers, do not positively span
  R^6, some ``u != 0`` has ``u . w >= 0`` for every primitive wrench of every
  grasp on these faces.  This test contains the two above; they come first
  for their plainer messages.

A grasp with fewer than three hard point contacts is refused earlier, as
invalid input (:class:`formclosure_ros.common.exceptions.InvalidInputError`).
"""

from __future__ import annotations

import numpy as np

from formclosure_ros.solver.closure import QualitativeTest, positively_spans
from formclosure_ros.solver.wrenches import ContactWrenchModel


def infeasibility_reason(model: ContactWrenchModel, test: QualitativeTest | None = None) -> str | None:
    """Return why form closure is impossible on the model's faces, or None.

    ``None`` means only that no certificate applies: a grasp may or may not
    exist.
    """
    test = test or QualitativeTest()
    if not positively_spans(model.forces, test):
        return ("the friction cones of these faces cannot push in every direction: their force parts "
                f"do not positively span R^3 at mu = {model.mu:g}, whatever the contact points")
    corner_wrenches = _corner_wrenches(model)
    if not positively_spans(corner_wrenches[:, 3:], test):
        return ("no contact points on these faces can resist every torque: the torques of the cone edges at "
                "the face corners do not positively span R^3")
    if not positively_spans(corner_wrenches, test):
        return ("no contact points on these faces can resist every wrench: the primitive wrenches at the "
                "face corners do not positively span R^6: some wrench direction is unresisted by any grasp")
    return None


def _corner_wrenches(model: ContactWrenchModel) -> np.ndarray:
    """Primitive wrenches (eqs. 2-3) of every finger at every corner of its contact region."""
    rows = []
    for j, face in enumerate(model.faces):
        s = model.edges[j]  # (m, 3)
        for corner in np.asarray(face.region_vertices, dtype=float):
            rows.append(np.hstack([s, model.torque_scale * np.cross(corner - model.center, s)]))
    return np.vstack(rows)
