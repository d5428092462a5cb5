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

The sweep is checked by sphere tracing with a sphere of radius ``S = max(R, a / 128)``: a thinner
fingertip's approach is checked as that, the radius growing from ``R`` at the contact as the centre
moves out. From a centre whose signed distance to everything is ``d >= S``, the next centre is
``max(d - S, S / 4)`` further:

* a step of ``d - S`` passes nothing closer than ``S`` (distances are 1-Lipschitz);
* a step held at ``S / 4`` can pass at most ``S / 128`` closer, and a surface the path crosses is
  always within ``S / 8`` of a centre.

Distances to the object are libigl's (an AABB tree), negative where the object's generalized winding
number is above 1/2. A contact or normal that is not finite is not admissible.
"""

from __future__ import annotations

import threading
import weakref
from dataclasses import dataclass

import numpy as np

from formclosure_ros.common.options import PlanOptions
from formclosure_ros.geometry.mesh import GraspObject
from formclosure_ros.geometry.solid import SignedDistance
from formclosure_ros.scene.model import Scene

__all__ = ["SUPPORT_CLEARANCE", "Fingertip", "Reach", "support_clearance"]

#: Least distance of a contact from a support plane, as a fraction of the characteristic length (when
#: ``min_clearance`` is smaller): a contact on the table, or a hair above it, is not one a hand can take.
SUPPORT_CLEARANCE = 0.01
#: Distance tolerance of the touch at the contact, relative to the characteristic length.
_TOUCH = 1e-7
#: Most sphere-tracing steps along one approach (steps are at least a / 512: 513 reach its end).
_MAX_STEPS = 600
#: Each object's signed distance (:meth:`Reach.of`), built once.
_DISTANCES: "weakref.WeakKeyDictionary[GraspObject, SignedDistance]" = weakref.WeakKeyDictionary()
_DISTANCES_LOCK = threading.Lock()


def support_clearance(clearance: float, length: float) -> float:
    """The least distance of a contact from a support: ``min_clearance``, and at least
    :data:`SUPPORT_CLEARANCE` of the characteristic length ``length``."""
    return max(clearance, SUPPORT_CLEARANCE * length)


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
    distance
        The object's :class:`~formclosure_ros.geometry.solid.SignedDistance` (:meth:`of` keeps one per
        object).
    length
        The object's characteristic length (for the tolerances and the support's clearance).
    fingertip
        The fingertip.
    scene
        The scene, or None.
    """

    #: Why a contact is not admissible, by code (:meth:`reasons`).
    REASONS = ("", "the fingertip enters the object", "the approach meets the object",
               "the fingertip or its approach meets the scene", "the contact is on a support",
               "the contact or its normal is not finite")

    def __init__(self, distance: SignedDistance, length: float, fingertip: Fingertip,
                 scene: Scene | None = None) -> None:
        self.fingertip, self.scene = fingertip, scene if scene is not None and not scene.empty else None
        self.object_distance = distance
        self.touch = _TOUCH * length
        self.support_clearance = support_clearance(fingertip.clearance, length)

    @classmethod
    def of(cls, obj: GraspObject, fingertip: Fingertip, scene: Scene | None = None) -> "Reach":
        """The reach of ``fingertip`` on ``obj`` in ``scene``; the object's distance is built once per
        object (the node plans on one object many times)."""
        with _DISTANCES_LOCK:
            distance = _DISTANCES.get(obj)
        if distance is None:
            distance = SignedDistance(obj.mesh.vertices, obj.mesh.faces)
            with _DISTANCES_LOCK:
                _DISTANCES[obj] = distance
        return cls(distance, obj.characteristic_length, fingertip, scene)

    def reasons(self, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """``(n,)`` codes into :data:`REASONS` (0: admissible) of contacts at ``(n, 3)`` points with
        ``(n, 3)`` outward unit normals."""
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        normals = np.asarray(normals, dtype=float).reshape(-1, 3)
        code = np.zeros(len(points), dtype=np.int8)
        finite = np.isfinite(points).all(axis=1) & np.isfinite(normals).all(axis=1)
        code[~finite] = 5
        points, normals = np.where(finite[:, None], points, 0.0), np.where(finite[:, None], normals, 0.0)
        if self.scene is not None:
            near = self.scene.support_distance(points) < self.support_clearance - self.touch
            code[(code == 0) & near] = 4
        R, a = self.fingertip.reach, self.fingertip.approach
        if R == 0 and a == 0 and self.scene is None:
            return code
        swept = self.swept_reach
        t = np.zeros(len(points))
        live = code == 0
        for step in range(_MAX_STEPS):
            if not live.any():
                break
            rows = np.flatnonzero(live)
            radius = np.minimum(swept, R + t[rows])   # R at the contact, growing to the approach's sphere
            centres = points[rows] + (R + t[rows, None]) * normals[rows]
            d = self.object_distance(centres)
            code[rows[d < radius - self.touch]] = 1 if step == 0 else 2
            if self.scene is not None:
                d_scene = self.scene.distance(centres)
                code[rows[(d_scene < radius - self.touch) & (code[rows] == 0)]] = 3
                d = np.minimum(d, d_scene)
            blocked = code[rows] != 0
            done = t[rows] >= a
            live[rows[blocked | done]] = False
            go = ~blocked & ~done
            t[rows[go]] = np.minimum(a, t[rows[go]] + np.maximum(d[go] - swept, swept / 4))
        code[live] = 2   # not traced to the end in the steps allowed: not shown free
        return code

    @property
    def swept_reach(self) -> float:
        """The radius of the sphere swept along the approach: ``R``, and at least ``a / 128``."""
        return max(self.fingertip.reach, self.fingertip.approach / 128, self.touch)

    def admissible(self, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """``(n,)`` bool: the contacts the fingertip can take."""
        return self.reasons(points, normals) == 0
