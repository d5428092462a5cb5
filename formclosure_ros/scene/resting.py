"""The object lying on a plane in its most stable pose (trimesh's stable poses), as a support plane."""

from __future__ import annotations

import numpy as np
import trimesh

from formclosure_ros.common.exceptions import InvalidInputError
from formclosure_ros.geometry.mesh import GraspObject

__all__ = ["resting_support"]


def resting_support(obj: GraspObject) -> tuple[np.ndarray, np.ndarray, float]:
    """The support plane of the object's most stable resting pose, in the object's frame.

    Returns
    -------
    coefficients : (4,) float array
        ``[a, b, c, d]`` of the plane ``a x + b y + c z + d = 0`` the object rests on (the object where
        it is >= 0).
    transform : (4, 4) float array
        The pose that puts the object on the plane ``z = 0`` of a table (trimesh's stable pose): the
        plane is that table's top seen from the object.
    probability : float
        trimesh's estimate of how likely the object comes to rest so (quasi-static drops).
    """
    try:
        transforms, probabilities = trimesh.poses.compute_stable_poses(obj.mesh,
                                                                       center_mass=obj.center_of_mass)
    except Exception as exc:   # qhull and the like on a degenerate hull
        raise InvalidInputError(f"no stable resting pose for this mesh ({type(exc).__name__}: "
                                f"{exc})") from None
    if len(transforms) == 0:
        raise InvalidInputError("no stable resting pose for this mesh (its convex hull has no stable face)")
    best = int(np.argmax(probabilities))
    transform = np.asarray(transforms[best], dtype=float)
    row = transform[2]   # the height over the table: (T x)_z = row[:3] . x + row[3]
    return row.copy(), transform, float(probabilities[best])
