"""A fingertip with a body and a way in: which contacts it can take on an object in a scene.

A fingertip is a sphere of radius ``r`` (``fingertip_radius``) whose centre is on the outward normal at
its contact, ``p + r n``; it comes in along that normal from ``approach_distance`` ``a`` away.  With the
clearance ``c`` (``min_clearance``) let ``R = r + c``: the sphere grown by the clearance and moved out
by it, so that it still touches ``p`` only.  A contact is admissible when

* that sphere, centred at ``p + R n``, holds no point of the object (the fingertip touches the object at
  its contact alone, ``c`` clear of it elsewhere: not in a concave corner, not under a rim);
* swept along the approach, centres ``p + (R + t) n`` for ``t`` in ``[0, a]``, it stays clear of the
  object and of every obstacle of the scene, the supports' half-spaces included;
* the contact is at least ``max(c, SUPPORT_CLEARANCE x size)`` above every support plane.

The sweep is checked by sphere tracing: from a centre whose distance to everything is ``d >= R`` the
next is ``max(d - R, floor)`` further, ``floor = max(R, a / 8) / 4`` (distances are 1-Lipschitz, so a
step of ``d - R`` passes nothing closer than ``R``; a step held at the floor can pass at most
``floor^2 / (8 R)`` closer, ``R / 128`` for a short approach).  Distances to the object are libigl's
(an AABB tree, unsigned: a centre cannot get inside without first coming within ``R`` of the surface).
"""

from __future__ import annotations

from dataclasses import dataclass

import igl
import numpy as np

from formclosure_ros.common.options import PlanOptions
from formclosure_ros.scene.model import Scene

__all__ = ["SUPPORT_CLEARANCE", "Fingertip", "Reach"]

#: Least distance of a contact from a support plane, as a fraction of the characteristic length (when
#: ``min_clearance`` is smaller): a contact on the table, or a hair above it, is not one a hand can take.
SUPPORT_CLEARANCE = 0.01
#: Distance tolerance of the touch at the contact, relative to the characteristic length.
_TOUCH = 1e-7
#: Most sphere-tracing steps along one approach.
_MAX_STEPS = 64


@dataclass(frozen=True)
class Fingertip:
    """The fingertip's body and approach (mesh units)."""

    radius: float = 0.0
    approach: float = 0.0
    clearance: float = 0.0

    @classmethod
    def of(cls, options: PlanOptions) -> "Fingertip":
        return cls(options.fingertip_radius, options.approach_distance, options.min_clearance)

    @property
    def active(self) -> bool:
        """Whether it restricts anything on an object alone (a point fingertip without approach does not)."""
        return self.radius > 0 or self.approach > 0 or self.clearance > 0

    @property
    def reach(self) -> float:
        """``R = r + c``: the radius of the sphere that must stay clear."""
        return self.radius + self.clearance


class Reach:
    """Which contacts of one object a fingertip can take in one scene (see the module docstring).

    Parameters
    ----------
    vertices, triangles
        The object's surface.
    length
        The object's characteristic length (for the tolerances and the support's clearance).
    fingertip
        The fingertip.
    scene
        The scene, or None.
    """

    #: Why a contact is not admissible, by code (:meth:`reasons`).
    REASONS = ("", "the fingertip enters the object", "the approach meets the object",
               "the fingertip or its approach meets the scene", "the contact is on a support")

    def __init__(self, vertices: np.ndarray, triangles: np.ndarray, length: float, fingertip: Fingertip,
                 scene: Scene | None = None) -> None:
        self.fingertip, self.scene = fingertip, scene if scene is not None and not scene.empty else None
        self._V = np.ascontiguousarray(vertices, dtype=float)
        self._T = np.ascontiguousarray(triangles, dtype=np.int64)
        self._tree = igl.AABB()
        self._tree.init(self._V, self._T)
        self.touch = _TOUCH * length
        self.support_clearance = max(fingertip.clearance, SUPPORT_CLEARANCE * length)

    def object_distance(self, points: np.ndarray) -> np.ndarray:
        """``(n,)`` unsigned distances of ``(n, 3)`` points from the object's surface."""
        points = np.ascontiguousarray(points, dtype=float).reshape(-1, 3)
        if len(points) == 0:
            return np.zeros(0)
        d2, _, _ = self._tree.squared_distance(self._V, self._T, points)
        return np.sqrt(np.maximum(np.asarray(d2, dtype=float), 0.0))

    def reasons(self, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """``(n,)`` codes into :data:`REASONS` (0: admissible) of contacts at ``(n, 3)`` points with
        ``(n, 3)`` outward unit normals."""
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        normals = np.asarray(normals, dtype=float).reshape(-1, 3)
        code = np.zeros(len(points), dtype=np.int8)
        if self.scene is not None:
            code[self.scene.support_distance(points) < self.support_clearance] = 4
        R, a = self.fingertip.reach, self.fingertip.approach
        if R == 0 and a == 0 and self.scene is None:
            return code
        floor = max(max(R, a / 8) / 4, self.touch)
        t = np.zeros(len(points))
        live = code == 0
        for step in range(_MAX_STEPS):
            if not live.any():
                break
            rows = np.flatnonzero(live)
            centres = points[rows] + (R + t[rows, None]) * normals[rows]
            d_object = self.object_distance(centres)
            d = d_object
            if step == 0:
                code[rows[d_object < R - self.touch]] = 1
            else:
                code[rows[d_object < R - self.touch]] = 2
            if self.scene is not None:
                d_scene = self.scene.distance(centres)
                code[rows[(d_scene < R) & (code[rows] == 0)]] = 3
                d = np.minimum(d, d_scene)
            blocked = code[rows] != 0
            done = t[rows] >= a
            live[rows[blocked | done]] = False
            go = rows[~blocked & ~done]
            t[go] = np.minimum(a, t[go] + np.maximum((d[~blocked & ~done] - R), floor))
        return code

    def admissible(self, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """``(n,)`` bool: the contacts the fingertip can take."""
        return self.reasons(points, normals) == 0
