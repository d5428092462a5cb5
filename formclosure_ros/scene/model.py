"""The scene around the object: obstacles shaped like ``moveit_msgs/CollisionObject`` and support planes.

Everything is in the object's frame (the mesh's coordinates, after ``mesh_scale``; REP 103: metres,
right-handed).  A :class:`CollisionObject` holds, as MoveIt's does, solid primitives (``box``,
``sphere``, ``cylinder``, ``cone``: ``shape_msgs/SolidPrimitive``'s dimensions and conventions, each
centred on its pose, the cylinder's and cone's axis along its z, the cone's tip at +z), triangle meshes
and planes, each with its pose.  A plane ``a x + b y + c z + d = 0`` is the boundary of a half-space:
the side where ``a x + b y + c z + d < 0`` is occupied (a table top's underside), the object is on the
other.  A *support* plane is such a plane that the object rests on: no contact may be on it or within
the clearance of it.

:meth:`Scene.distance` is the signed distance of points to the nearest obstacle (negative inside one):
exact for primitives and planes, libigl's exact distance for meshes (the sign from the generalized
winding number, so a mesh need not be closed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from formclosure_ros.common.exceptions import InvalidInputError
from formclosure_ros.geometry.polygons import plane_basis
from formclosure_ros.geometry.solid import SignedDistance

__all__ = ["PRIMITIVE_DIMENSIONS", "CollisionObject", "Mesh", "Plane", "Primitive", "Scene", "pose_matrix"]

#: The dimensions of each primitive, in ``shape_msgs/SolidPrimitive``'s order.
PRIMITIVE_DIMENSIONS = {"box": ("x", "y", "z"), "sphere": ("radius",), "cylinder": ("height", "radius"),
                        "cone": ("height", "radius")}


def pose_matrix(position=(0.0, 0.0, 0.0), orientation=(0.0, 0.0, 0.0, 1.0)) -> np.ndarray:
    """The ``(4, 4)`` transform of a pose: ``position`` ``[x, y, z]`` and the unit quaternion
    ``orientation`` ``[x, y, z, w]`` (``geometry_msgs/Pose``'s order)."""
    p = np.asarray(position, dtype=float).reshape(-1)
    q = np.asarray(orientation, dtype=float).reshape(-1)
    if p.shape != (3,) or q.shape != (4,) or not (np.isfinite(p).all() and np.isfinite(q).all()):
        raise InvalidInputError(f"a pose is a position [x, y, z] and an orientation [x, y, z, w] of finite "
                                f"numbers, got {p.tolist()} and {q.tolist()}")
    length = float(np.linalg.norm(q))
    if abs(length - 1.0) > 1e-3:   # as object_pose is checked; normalized below
        raise InvalidInputError(f"an orientation must be a unit quaternion [x, y, z, w], got norm "
                                f"{length:.6g}")
    x, y, z, w = q / length
    matrix = np.eye(4)
    matrix[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                      [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                      [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    matrix[:3, 3] = p
    return matrix


def _local(points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """``(n, 3)`` points in the frame of ``pose``."""
    return (points - pose[:3, 3]) @ pose[:3, :3]


def _segment_distance(q: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(n,)`` distances of ``(n, 2)`` points from the segment ``a b`` in the plane."""
    ab = b - a
    t = np.clip((q - a) @ ab / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(q - (a + t[:, None] * ab), axis=1)


@dataclass(frozen=True, eq=False)
class Primitive:
    """A solid primitive at ``pose`` (``(4, 4)``, in the object's frame)."""

    kind: str
    dimensions: tuple[float, ...]
    pose: np.ndarray = field(default_factory=lambda: np.eye(4))

    def __post_init__(self) -> None:
        if self.kind not in PRIMITIVE_DIMENSIONS:
            raise InvalidInputError(f"unknown primitive {self.kind!r}: use one of "
                                    f"{', '.join(PRIMITIVE_DIMENSIONS)}")
        names = PRIMITIVE_DIMENSIONS[self.kind]
        dims = tuple(float(d) for d in self.dimensions)
        if len(dims) != len(names) or not all(math.isfinite(d) and d > 0 for d in dims):
            raise InvalidInputError(f"a {self.kind} has {len(names)} positive dimensions "
                                    f"({', '.join(names)}), got {list(self.dimensions)}")
        object.__setattr__(self, "dimensions", dims)

    def mesh(self) -> trimesh.Trimesh:
        """The primitive as triangles (curved ones in 32 sections), at its pose: to draw it."""
        d = self.dimensions
        if self.kind == "box":
            shape = trimesh.creation.box(extents=d)
        elif self.kind == "sphere":
            shape = trimesh.creation.icosphere(2, radius=d[0])
        elif self.kind == "cylinder":
            shape = trimesh.creation.cylinder(radius=d[1], height=d[0], sections=32)
        else:   # trimesh's cone has its base at z = 0
            shape = trimesh.creation.cone(radius=d[1], height=d[0], sections=32)
            shape.apply_translation((0, 0, -d[0] / 2))
        shape.apply_transform(self.pose)
        return shape

    def distance(self, points: np.ndarray) -> np.ndarray:
        """``(n,)`` signed distances of ``(n, 3)`` points (negative inside)."""
        q = _local(points, self.pose)
        if self.kind == "sphere":
            return np.linalg.norm(q, axis=1) - self.dimensions[0]
        if self.kind == "box":
            d = np.abs(q) - np.asarray(self.dimensions) / 2
            return np.linalg.norm(np.maximum(d, 0.0), axis=1) + np.minimum(d.max(axis=1), 0.0)
        height, radius = self.dimensions
        flat = np.column_stack([np.linalg.norm(q[:, :2], axis=1), q[:, 2]])   # (rho, z): the profile's plane
        if self.kind == "cylinder":
            d = np.column_stack([flat[:, 0] - radius, np.abs(flat[:, 1]) - height / 2])
            return np.linalg.norm(np.maximum(d, 0.0), axis=1) + np.minimum(d.max(axis=1), 0.0)
        base, rim = np.array([0.0, -height / 2]), np.array([radius, -height / 2])
        tip = np.array([0.0, height / 2])
        near = np.minimum(_segment_distance(flat, base, rim), _segment_distance(flat, rim, tip))
        below_slant = (flat - rim) @ np.array([height, radius]) <= 0.0   # the slant's outward normal (h, r)
        inside = (flat[:, 1] >= -height / 2) & below_slant
        return np.where(inside, -near, near)


@dataclass(frozen=True, eq=False)
class Mesh:
    """A triangle mesh obstacle, its vertices already in the object's frame; ``distance(points)`` is its
    :class:`~formclosure_ros.geometry.solid.SignedDistance`."""

    vertices: np.ndarray
    triangles: np.ndarray

    def __post_init__(self) -> None:
        V = np.ascontiguousarray(self.vertices, dtype=float)
        T = np.ascontiguousarray(self.triangles, dtype=np.int64)
        if V.ndim != 2 or V.shape[1] != 3 or T.ndim != 2 or T.shape[1] != 3 or len(T) == 0 \
                or not np.isfinite(V).all() or T.min() < 0 or T.max() >= len(V):
            raise InvalidInputError("a scene mesh needs (v, 3) finite vertices and (t >= 1, 3) triangles "
                                    "indexing them")
        object.__setattr__(self, "vertices", V)
        object.__setattr__(self, "triangles", T)
        object.__setattr__(self, "distance", SignedDistance(V, T))


@dataclass(frozen=True, eq=False)
class Plane:
    """The half-space ``normal . x + offset < 0`` (``normal`` a unit vector), as an obstacle."""

    normal: np.ndarray
    offset: float

    @classmethod
    def of(cls, coefficients, pose: np.ndarray | None = None) -> "Plane":
        """From ``shape_msgs/Plane``'s ``[a, b, c, d]`` (in the frame of ``pose``, if given)."""
        coef = np.asarray(coefficients, dtype=float).reshape(-1)
        if coef.shape != (4,) or not np.isfinite(coef).all() or np.linalg.norm(coef[:3]) == 0:
            raise InvalidInputError(f"a plane is [a, b, c, d] of finite numbers with (a, b, c) not zero, "
                                    f"got {coef.tolist()}")
        length = float(np.linalg.norm(coef[:3]))
        normal, offset = coef[:3] / length, coef[3] / length
        if pose is not None:   # n . (R^T (x - t)) + d = (R n) . x + d - (R n) . t
            normal = pose[:3, :3] @ normal
            offset = offset - normal @ pose[:3, 3]
        return cls(normal, float(offset))

    def distance(self, points: np.ndarray) -> np.ndarray:
        """``(n,)`` signed distances (negative on the occupied side)."""
        return points @ self.normal + self.offset

    def frame_under(self, point: np.ndarray) -> np.ndarray:
        """The ``(4, 4)`` pose on the plane under ``point`` (its foot), its z axis the plane's normal: to
        draw the plane there."""
        pose = np.eye(4)
        u, v = plane_basis(self.normal)
        pose[:3, :3] = np.column_stack([u, v, self.normal])
        pose[:3, 3] = point - self.distance(np.asarray(point)[None])[0] * self.normal
        return pose


@dataclass(frozen=True, eq=False)
class CollisionObject:
    """One obstacle of the scene, as ``moveit_msgs/CollisionObject``: its shapes in the object's frame."""

    id: str
    primitives: tuple[Primitive, ...] = ()
    meshes: tuple[Mesh, ...] = ()
    planes: tuple[Plane, ...] = ()

    @property
    def shapes(self) -> tuple:
        return (*self.primitives, *self.meshes, *self.planes)

    @classmethod
    def placed(cls, id: str, frame: np.ndarray, primitives=(), primitive_poses=(), meshes=(), mesh_poses=(),
               planes=(), plane_poses=()) -> "CollisionObject":
        """An obstacle from its shapes as ``moveit_msgs/CollisionObject`` gives them: ``primitives`` as
        ``(kind, dimensions)``, ``meshes`` as ``(vertices, triangles)``, ``planes`` as ``[a, b, c, d]``,
        each with its ``(4, 4)`` pose in the obstacle's ``frame`` (none: every shape at the frame)."""
        def at(shapes, poses, field):
            poses = list(poses) or [np.eye(4)] * len(shapes)
            if len(poses) != len(shapes):
                raise InvalidInputError(f"{field}: {len(poses)} poses for {len(shapes)} shapes: give one per "
                                        "shape, or none")
            return [(shape, frame @ pose) for shape, pose in zip(shapes, poses)]
        return cls(id,
                   tuple(Primitive(kind, tuple(dims), pose)
                         for (kind, dims), pose in at(primitives, primitive_poses, "primitive_poses")),
                   tuple(Mesh(np.asarray(V, dtype=float) @ pose[:3, :3].T + pose[:3, 3], T)
                         for (V, T), pose in at(meshes, mesh_poses, "mesh_poses")),
                   tuple(Plane.of(c, pose) for c, pose in at(planes, plane_poses, "plane_poses")))


@dataclass(frozen=True, eq=False)
class Scene:
    """Obstacles and support planes around the object, in its frame (see the module docstring)."""

    objects: tuple[CollisionObject, ...] = ()
    supports: tuple[Plane, ...] = ()

    @property
    def empty(self) -> bool:
        return not self.supports and not any(o.shapes for o in self.objects)

    def distance(self, points: np.ndarray) -> np.ndarray:
        """``(n,)`` signed distance of ``(n, 3)`` points to the nearest obstacle or support's half-space
        (negative inside one; ``inf`` for an empty scene)."""
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        out = np.full(len(points), np.inf)
        for shape in (*self.supports, *(s for o in self.objects for s in o.shapes)):
            out = np.minimum(out, shape.distance(points))
        return out

    def support_distance(self, points: np.ndarray) -> np.ndarray:
        """``(n,)`` height of points over the nearest support plane (``inf`` without one)."""
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        out = np.full(len(points), np.inf)
        for plane in self.supports:
            out = np.minimum(out, plane.distance(points))
        return out

    def with_support(self, coefficients) -> "Scene":
        """This scene and the support plane ``[a, b, c, d]`` (the object where ``a x + b y + c z + d >=
        0``)."""
        return Scene(self.objects, (*self.supports, Plane.of(coefficients)))

    def describe(self) -> str:
        """One line: what the scene holds."""
        shapes = sum(len(o.shapes) for o in self.objects)
        return (f"{len(self.supports)} support plane(s), {len(self.objects)} collision object(s) of "
                f"{shapes} shape(s)")

    @classmethod
    def from_dict(cls, data, where: str = "") -> "Scene":
        """A scene from the YAML form (the field names of ``moveit_msgs/CollisionObject``)::

            support_planes: [[0, 0, 1, 0.05]]       # each [a, b, c, d]
            collision_objects:
              - id: wall
                pose: {position: [0.2, 0, 0], orientation: [0, 0, 0, 1]}
                primitives: [{type: box, dimensions: [0.02, 0.4, 0.3]}]
                primitive_poses: [{position: [0, 0, 0]}]   # optional, one per primitive
                meshes: [{vertices: [[...], ...], triangles: [[0, 1, 2], ...]}]
                mesh_poses: [...]
                planes: [[0, 0, 1, 0]]
                plane_poses: [...]
        """
        if data is None:
            return cls()
        if not isinstance(data, dict):
            raise InvalidInputError(f"a scene is a mapping with support_planes and collision_objects{where}")
        unknown = set(data) - {"support_planes", "collision_objects"}
        if unknown:
            raise InvalidInputError(f"unknown scene field(s) {', '.join(sorted(unknown))}{where}: use "
                                    "support_planes and collision_objects")
        supports = tuple(Plane.of(p) for p in data.get("support_planes") or ())
        listed = data.get("collision_objects") or ()
        objects = tuple(_collision_object(o, k, where) for k, o in enumerate(listed))
        return cls(objects, supports)

    @classmethod
    def from_yaml(cls, path: str | Path) -> "Scene":
        """A scene from a YAML file (:meth:`from_dict`)."""
        try:
            with open(path, encoding="utf-8") as f:
                text = f.read()
        except OSError as exc:
            raise InvalidInputError(f"cannot read the scene file ({path}): {exc.strerror or exc}") from None
        return cls.from_text(text, f" ({path})")

    @classmethod
    def from_text(cls, text: str, where: str = "") -> "Scene":
        """A scene from its YAML text (:meth:`from_dict`)."""
        import yaml
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            first = str(exc).splitlines()[0]
            raise InvalidInputError(f"the scene file is not YAML{where}: {first}") from None
        return cls.from_dict(data, where)


def _pose(data, what: str, where: str) -> np.ndarray:
    if data is None:
        return np.eye(4)
    if not isinstance(data, dict) or set(data) - {"position", "orientation"}:
        raise InvalidInputError(f"{what}: a pose is {{position: [x, y, z], orientation: [x, y, z, w]}}"
                                f"{where}")
    try:
        return pose_matrix(data.get("position", (0, 0, 0)), data.get("orientation", (0, 0, 0, 1)))
    except (InvalidInputError, ValueError, TypeError) as exc:
        raise InvalidInputError(f"{what}: {exc}{where}") from None


def _collision_object(data, k: int, where: str) -> CollisionObject:
    if not isinstance(data, dict):
        raise InvalidInputError(f"collision object {k} is not a mapping{where}")
    fields = {"id", "pose", "primitives", "primitive_poses", "meshes", "mesh_poses", "planes", "plane_poses"}
    unknown = set(data) - fields
    name = str(data.get("id", k))
    what = f"collision object {name!r}"
    if unknown:
        raise InvalidInputError(f"{what}: unknown field(s) {', '.join(sorted(unknown))}{where}")

    def poses(field):
        return [_pose(p, what, where) for p in data.get(field) or ()]
    try:
        return CollisionObject.placed(
            name, _pose(data.get("pose"), what, where),
            [(str(p["type"]).lower(), p["dimensions"]) for p in data.get("primitives") or ()],
            poses("primitive_poses"),
            [(m["vertices"], np.asarray(m["triangles"])) for m in data.get("meshes") or ()],
            poses("mesh_poses"),
            data.get("planes") or (), poses("plane_poses"))
    except InvalidInputError as exc:
        raise InvalidInputError(f"{what}: {exc}{where}") from None
    except (KeyError, TypeError, ValueError) as exc:
        raise InvalidInputError(f"{what}: a primitive is {{type, dimensions}} and a mesh {{vertices, "
                                f"triangles}} ({type(exc).__name__}: {exc}){where}") from None
