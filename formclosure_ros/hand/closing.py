"""A hand closing on an object: each finger's joints move from open toward closed until its fingertip
sphere touches the surface (GraspIt!'s auto-grasp, on the fingertips), so that the contacts are where this
hand's fingertips arrive, not points it must be bent to reach."""

from __future__ import annotations

from dataclasses import dataclass

import igl
import numpy as np

from formclosure_ros.hand.model import HandModel

#: Steps of a closing motion (each moves a fingertip well under its radius on the test hands).
STEPS = 48
#: Halvings of the last step of a finger that touched.
BISECTIONS = 8


class SurfaceDistance:
    """Nearest points of a triangle surface (libigl's AABB tree) and which side of it a point is on.

    Parameters
    ----------
    triangles : (t, 3, 3) float array
        The surface's triangles (outward winding).
    """

    def __init__(self, triangles: np.ndarray) -> None:
        triangles = np.asarray(triangles, dtype=float)
        self.vertices = np.ascontiguousarray(triangles.reshape(-1, 3))
        self.triangles = np.arange(len(self.vertices), dtype=np.int64).reshape(-1, 3)
        self._tree = igl.AABB()
        self._tree.init(self.vertices, self.triangles)
        a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
        normals = np.cross(b - a, c - a)
        self.normals = normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)

    def nearest(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For ``(k, 3)`` points: their distance to the surface, negative on the inner side of the nearest
        triangle; the nearest points ``(k, 3)``; the nearest triangles ``(k,)``."""
        points = np.ascontiguousarray(np.asarray(points, dtype=float).reshape(-1, 3))
        squared, triangle, closest = self._tree.squared_distance(self.vertices, self.triangles, points)
        triangle = np.asarray(triangle, dtype=int).reshape(-1)
        closest = np.asarray(closest, dtype=float).reshape(-1, 3)
        side = np.einsum("kc,kc->k", points - closest, self.normals[triangle])
        distance = np.sqrt(np.maximum(np.asarray(squared, dtype=float).reshape(-1), 0.0))
        return np.where(side < 0.0, -distance, distance), closest, triangle


@dataclass(frozen=True)
class Closing:
    """Where a closing motion ended: the configuration and, per finger, whether its fingertip touched."""

    q: np.ndarray
    touched: np.ndarray


def close_fingers(hand: HandModel, start: np.ndarray, end: np.ndarray, surface: SurfaceDistance,
                  steps: int = STEPS) -> Closing:
    """Move each finger's joints from ``start`` to ``end`` (configurations with the same wrist) and stop
    each where its fingertip sphere first reaches the surface (its centre ``fingertip_radius`` from it,
    or past it), to the resolution of :data:`BISECTIONS` halvings of the step; a fingertip on the surface
    at ``start`` stays there."""
    start, end = np.asarray(start, dtype=float), np.asarray(end, dtype=float)
    radius = hand.fingertip_radius
    fingers = [7 + np.asarray(j, dtype=int) for j in hand.finger_joints]
    stopped = np.full(hand.fingers, np.nan)   # the closure at which each finger touched
    previous = np.zeros(hand.fingers)

    def at(t: np.ndarray) -> np.ndarray:
        q = start.copy()
        for k, ids in enumerate(fingers):
            q[ids] = start[ids] + t[k] * (end[ids] - start[ids])
        return q

    def touching(t: np.ndarray) -> np.ndarray:
        distance, _, _ = surface.nearest(hand.fingertip_centres(at(t)))
        return distance <= radius

    t = np.zeros(hand.fingers)
    stopped[touching(t)] = 0.0   # fingertips on the object already
    for s in range(1, steps + 1):
        moving = np.isnan(stopped)
        if not moving.any():
            break
        t = np.where(moving, s / steps, stopped)
        hit = touching(t) & moving
        for k in np.flatnonzero(hit):
            low, high = previous[k], t[k]
            for _ in range(BISECTIONS):
                middle = 0.5 * (low + high)
                probe = t.copy()
                probe[k] = middle
                if touching(probe)[k]:
                    high = middle
                else:
                    low = middle
            stopped[k] = high
        previous = np.where(np.isnan(stopped), t, previous)
    touched = ~np.isnan(stopped)
    return Closing(at(np.where(touched, stopped, 1.0)), touched)
