"""What of a hand enters an object: the URDF's collision geometry against the object's triangles (coal,
through Pinocchio's placements), and the inside of its solid (the generalized winding number) for a
link that is wholly inside without crossing the surface."""

from __future__ import annotations

import math
import threading
from typing import Sequence

import coal
import numpy as np
import pinocchio as pin

from formclosure_ros.common.exceptions import InvalidInputError
from formclosure_ros.geometry.solid import INSIDE, WindingSolid
from formclosure_ros.hand.closing import SurfaceDistance
from formclosure_ros.hand.model import HandModel

#: Contacts asked of coal per link (the deepest is the link's penetration).
CONTACTS = 8


class HandCollision:
    """A hand's collision geometry against one object.

    Parameters
    ----------
    hand
        The hand.
    vertices : (v, 3) float array
    triangles : (t, 3) int array
        The object's surface, in the frame of the hand's configurations (the wrist pose's).
    package_dirs
        Where ``package://`` meshes of the URDF's collision geometry are looked for.

    Raises
    ------
    InvalidInputError
        A URDF whose collision geometry cannot be loaded.
    """

    def __init__(self, hand: HandModel, vertices: np.ndarray, triangles: np.ndarray,
                 package_dirs: Sequence[str] = ()) -> None:
        try:
            self._geometry = pin.buildGeomFromUrdfString(hand.model, hand.urdf, pin.GeometryType.COLLISION,
                                                         package_dirs=list(package_dirs))
        except (RuntimeError, ValueError) as exc:
            raise InvalidInputError(f"the hand's collision geometry cannot be loaded: "
                                    f"{' '.join(str(exc).split())}") from None
        self._hand = hand
        self._local = threading.local()   # Pinocchio data per thread: plans run concurrently
        V = np.ascontiguousarray(vertices, dtype=float)
        T = np.ascontiguousarray(triangles, dtype=np.int32)
        self._surface = coal.BVHModelOBBRSS()
        self._surface.beginModel(len(T), len(V))
        self._surface.addVertices(V)
        self._surface.addTriangles(T)
        self._surface.endModel()
        self._solid = WindingSolid(V, T)
        self._distance = SurfaceDistance(V[T])
        frames = hand.model.frames
        #: The link of each collision geometry, in the geometry model's order.
        self.links = tuple(frames[g.parentFrame].name for g in self._geometry.geometryObjects)
        self._samples = [surface_samples(g.geometry, k)
                         for k, g in enumerate(self._geometry.geometryObjects)]

    def _sampled_depth(self, i: int, placement) -> float:
        points = self._samples[i]
        if points is None:
            return 0.0
        points = points @ placement.rotation.T + placement.translation
        inside = self._solid.winding(points) > INSIDE
        if not inside.any():
            return 0.0
        return float(np.abs(self._distance.nearest(points[inside])[0]).max())

    @property
    def _datas(self) -> tuple[pin.Data, pin.GeometryData]:
        datas = getattr(self._local, "datas", None)
        if datas is None:
            datas = self._local.datas = (self._hand.model.createData(), self._geometry.createData())
        return datas

    def obstacle_penetrations(self, q: np.ndarray, obstacles) -> dict[str, float]:
        """Depth (metres) by which each link enters any of ``obstacles`` (:func:`scene_obstacles`) at
        configuration ``q``, for the links that do."""
        if not obstacles:
            return {}
        model_data, data = self._datas
        pin.updateGeometryPlacements(self._hand.model, model_data, self._geometry, data,
                                     np.asarray(q, dtype=float))
        request = coal.CollisionRequest()
        request.enable_contact, request.num_max_contacts = True, CONTACTS
        found: dict[str, float] = {}
        for i, (link, shape) in enumerate(zip(self.links, self._geometry.geometryObjects)):
            for geometry, placement in obstacles:
                result = coal.CollisionResult()
                if coal.collide(shape.geometry, data.oMg[i], geometry, placement, request, result):
                    depth = max((-c.penetration_depth for c in result.getContacts()), default=0.0)
                    found[link] = max(found.get(link, 0.0), depth, 1e-12)
        return found

    def penetrations(self, q: np.ndarray, skip: Sequence[str] = (), exact: bool = True) -> dict[str, float]:
        """Depth (metres) by which each link but those in ``skip`` enters the object at configuration
        ``q``, for the links that do: for a link that coal finds crossing the object's triangles, the
        deeper of coal's contacts and of the points sampled over the link's surface that are inside the
        solid (winding number above 1/2; their distance to the surface); ``inf`` for a link whose
        geometry's origin is inside the solid without crossing its surface.  Without ``exact``, coal's
        depth alone (enough to say which links touch)."""
        model_data, data = self._datas
        pin.updateGeometryPlacements(self._hand.model, model_data, self._geometry, data,
                                     np.asarray(q, dtype=float))
        request = coal.CollisionRequest()
        request.enable_contact, request.num_max_contacts = True, CONTACTS
        identity = coal.Transform3s.Identity()
        origins = np.array([data.oMg[i].translation for i in range(len(self.links))])
        inside = self._solid.winding(origins) > INSIDE
        found: dict[str, float] = {}
        for i, (link, shape) in enumerate(zip(self.links, self._geometry.geometryObjects)):
            if link in skip:
                continue
            result = coal.CollisionResult()
            if coal.collide(shape.geometry, data.oMg[i], self._surface, identity, request, result):
                # coal's depth is per triangle (a link can leave a triangle sideways while deeper in the
                # solid): the deepest of points over the link's surface, inside by the winding number
                depth = max((-c.penetration_depth for c in result.getContacts()), default=0.0)
                if exact:
                    depth = max(depth, self._sampled_depth(i, data.oMg[i]))
            else:
                depth = math.inf if inside[i] else 0.0
            if depth > 0.0:
                found[link] = max(found.get(link, 0.0), depth)
        return found


#: Points sampled per square centimetre of a link's collision geometry, for its depth in the object.
SAMPLE_DENSITY = 40.0


def surface_samples(shape, seed: int) -> np.ndarray | None:
    """Points on a collision shape's surface in its own frame (its vertices and an even sampling), or
    None for a shape of another kind."""
    import trimesh
    if hasattr(shape, "halfSide"):
        mesh = trimesh.creation.box(extents=2 * np.asarray(shape.halfSide))
    elif hasattr(shape, "halfLength"):
        mesh = trimesh.creation.cylinder(shape.radius, 2 * shape.halfLength, sections=32)
    elif hasattr(shape, "radius"):
        mesh = trimesh.creation.icosphere(3, radius=shape.radius)
    elif hasattr(shape, "num_vertices") and shape.num_vertices:
        return np.array([np.asarray(shape.vertices(i), dtype=float) for i in range(shape.num_vertices)])
    else:
        return None
    count = int(min(2000, max(50, SAMPLE_DENSITY * mesh.area * 1e4)))
    return np.vstack([mesh.vertices, trimesh.sample.sample_surface_even(mesh, count, seed=seed)[0]])


def scene_obstacles(scene) -> list[tuple[object, "coal.Transform3s"]]:
    """The obstacles and supports of a :class:`~formclosure_ros.scene.model.Scene` as coal geometry, placed
    (a support plane or an obstacle's plane is the half-space under it)."""
    found = []

    def placed(pose: np.ndarray):
        return coal.Transform3s(np.asarray(pose[:3, :3], dtype=float), np.asarray(pose[:3, 3], dtype=float))
    for obstacle in scene.objects:
        for p in obstacle.primitives:
            d = p.dimensions
            shape = {"box": lambda: coal.Box(*d), "sphere": lambda: coal.Sphere(d[0]),
                     "cylinder": lambda: coal.Cylinder(d[1], d[0]),
                     "cone": lambda: coal.Cone(d[1], d[0])}[p.kind]()
            found.append((shape, placed(p.pose)))
        for mesh in obstacle.meshes:
            bvh = coal.BVHModelOBBRSS()
            bvh.beginModel(len(mesh.triangles), len(mesh.vertices))
            bvh.addVertices(np.ascontiguousarray(mesh.vertices, dtype=float))
            bvh.addTriangles(np.ascontiguousarray(mesh.triangles, dtype=np.int32))
            bvh.endModel()
            found.append((bvh, coal.Transform3s.Identity()))
    for plane in (*scene.supports, *(p for o in scene.objects for p in o.planes)):
        found.append((coal.Halfspace(np.asarray(plane.normal, dtype=float), -float(plane.offset)),
                      coal.Transform3s.Identity()))
    return found
