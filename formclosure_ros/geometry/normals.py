"""The normals a fingertip may meet at a point of the surface: the normal cone of a contact near an edge.

A contact on an edge or vertex of a mesh, or near one, touches a real fingertip with a normal that is any
of the adjacent triangles' normals (or a blend of them).  :class:`NormalCones` gives, for points on the
surface, the largest angle between a given normal and the normal of any triangle of the object's surface
within a distance of the point: the spread of the normal cone the contact must be robust to.  A point
farther than the distance from the boundary of its face's contact region has none (a face is coplanar
throughout); for the others, triangles are found by trimesh's R-tree of the surface and measured by exact
closest points.  The angle ignores a triangle's orientation (an open surface's triangles may face either
way).
"""

from __future__ import annotations

import threading
import weakref

import numpy as np
import trimesh

from formclosure_ros.geometry.mesh import GraspObject

#: Normals closer than this (radians) are the same normal (coplanar triangles of one face).
SAME_NORMAL = 1e-6


class NormalCones:
    """Normal cones of points on an object's surface (see the module docstring)."""

    def __init__(self, obj: GraspObject) -> None:
        self.triangles = np.asarray(obj.mesh.triangles, dtype=float)     # (T, 3, 3)
        self.normals = np.asarray(obj.mesh.face_normals, dtype=float)    # (T, 3)
        self.face_normals = np.asarray(obj.faces.normals, dtype=float)
        self._regions = [(np.asarray(f.inequality_matrix), np.asarray(f.inequality_offsets))
                         for f in obj.faces]
        self._tree = obj.mesh.triangles_tree
        self._tree_lock = threading.Lock()   # plans in several threads share an object's R-tree

    @classmethod
    def of(cls, obj: GraspObject) -> "NormalCones":
        """The normal cones of ``obj``'s surface, built once per object (kept with its faces, which a
        planner's reference to the object also reaches)."""
        with _LOCK:
            if obj.faces not in _CONES:
                _CONES[obj.faces] = cls(obj)
            return _CONES[obj.faces]

    def spread(self, points: np.ndarray, faces: np.ndarray, radius: float) -> np.ndarray:
        """``(n,)`` the largest angle (radians) between the normal of face ``faces[i]`` and that of a
        triangle within ``radius`` of ``points[i]`` (a point of that face's contact region); 0 when every
        such triangle is coplanar with the face."""
        points = np.atleast_2d(points)
        spread = np.zeros(len(points))
        for i, (p, f) in enumerate(zip(points, faces)):
            A, b = self._regions[f]
            if (b - A @ p).min() > radius:
                continue
            box = np.concatenate([p - radius, p + radius])
            with self._tree_lock:
                ids = np.fromiter(self._tree.intersection(box), dtype=int)
            if len(ids) == 0:
                continue
            cos = np.abs(self.normals[ids] @ self.face_normals[f])
            tilted = cos < np.cos(SAME_NORMAL)
            if not tilted.any():
                continue
            ids, cos = ids[tilted], cos[tilted]
            near = trimesh.triangles.closest_point(self.triangles[ids], np.repeat(p[None], len(ids), axis=0))
            within = np.linalg.norm(near - p, axis=1) <= radius
            if within.any():
                spread[i] = float(np.arccos(np.clip(cos[within].min(), -1.0, 1.0)))
        return spread


_CONES: "weakref.WeakKeyDictionary[object, NormalCones]" = weakref.WeakKeyDictionary()
_LOCK = threading.Lock()
