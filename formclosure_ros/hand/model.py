"""A hand from a URDF: its kinematics (Pinocchio), a free-floating wrist and a sphere on each fingertip.

The model is the URDF's tree on a free-flyer root joint, so that a configuration ``q`` is the wrist
pose (the root link's position and unit quaternion ``x, y, z, w`` in the object's frame, metres) then
the positions of the URDF's joints.  Each fingertip is a sphere of ``fingertip_radius`` centred at
``fingertip_offset`` in its link's frame: a frame ``<link>_fingertip`` is added there.
:meth:`HandModel.reach` puts the sphere centres on given points (damped least squares on their
positions, the joints held to their limits).
"""

from __future__ import annotations

import os
import threading
import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
import pinocchio as pin

from formclosure_ros.common.exceptions import InvalidInputError

#: Position error (metres) under which a fingertip centre is on its target.
REACH_TOLERANCE = 5e-4
#: Damping of the least-squares steps (metres): the step's size where the Jacobian is singular.
DAMPING = 1e-3
#: Steps of one descent at most.
MAX_STEPS = 300
#: Descents of :meth:`HandModel.reach_anyhow` at most (the first from ``q0``, then random wrists).
STARTS = 16
#: Damping of the steps that turn the fingertip links' z axes (in the positions' null space).
DIRECTION_DAMPING = 0.1
#: Fingertip radii whose hands :meth:`HandModel.with_radius` keeps at most.
RADII = 8
#: A step under this (radians or metres per joint) on the targets ends a descent that turns the axes.
SETTLED = 1e-4


@dataclass(frozen=True)
class LinkShape:
    """One shape of a link's geometry, placed: ``kind`` ``box`` (``dimensions`` its sides), ``cylinder``
    (length, radius; along its z axis), ``sphere`` (radius) or ``mesh`` (``dimensions`` the mesh's scale,
    ``mesh_path`` its file); ``pose`` its ``(4, 4)`` placement in the wrist pose's frame."""

    link: str
    kind: str
    dimensions: tuple
    pose: np.ndarray
    mesh_path: str = ""


class HandModel:
    """A hand: the URDF's kinematic tree on a free-floating wrist, with one fingertip sphere per finger.

    Parameters
    ----------
    urdf
        The URDF's text.
    fingertip_links
        One link per finger, in finger order.
    fingertip_offset : (3,) array_like
        The sphere's centre in each fingertip link's frame (default its origin).
    fingertip_radius
        The sphere's radius (metres, >= 0).
    palm_link
        The link whose frame the approach axis and the grasp centre are in (default the URDF's root
        link); a grasp's wrist pose is always the root link's.

    Raises
    ------
    InvalidInputError
        A URDF Pinocchio cannot read, a link it does not have, fewer than 3 fingertips, a bad offset or
        radius.
    """

    def __init__(self, urdf: str, fingertip_links: Sequence[str], fingertip_offset=(0.0, 0.0, 0.0),
                 fingertip_radius: float = 0.0, palm_link: str | None = None,
                 package_dirs: Sequence[str] = ()) -> None:
        try:
            model = pin.buildModelFromXML(urdf, pin.JointModelFreeFlyer())
        except (RuntimeError, ValueError) as exc:
            raise InvalidInputError(f"the hand's URDF cannot be read: {' '.join(str(exc).split())}") from None
        links = [str(link) for link in fingertip_links]
        if len(links) < 3:
            raise InvalidInputError(f"a hand needs at least 3 fingertip links, got {len(links)}")
        offset = np.asarray(fingertip_offset, dtype=float)
        if offset.shape != (3,) or not np.isfinite(offset).all():
            raise InvalidInputError(f"fingertip_offset must be 3 finite numbers, got {fingertip_offset!r}")
        if not (np.isfinite(fingertip_radius) and fingertip_radius >= 0):
            raise InvalidInputError(f"fingertip_radius must be >= 0, got {fingertip_radius!r}")
        for link in [*links, *([palm_link] if palm_link else [])]:
            if not model.existBodyName(link):
                raise InvalidInputError(f"the hand's URDF has no link {link!r}")
        self.fingertip_links = tuple(links)
        self.fingertip_offset = tuple(float(x) for x in offset)
        self.fingertip_radius = float(fingertip_radius)
        #: The URDF's root link (whose pose a grasp's wrist pose is) and robot name.
        self.root_link = model.frames[2].name  # frames: universe, root_joint, root link
        self.name = _robot_name(urdf)
        self.palm_link = palm_link or self.root_link
        #: Where ``package://`` meshes of the URDF's collision geometry are looked for.
        self.package_dirs = tuple(str(d) for d in package_dirs)
        self._tips = []
        for link in links:
            body = model.frames[model.getBodyId(link)]
            placement = body.placement * pin.SE3(np.eye(3), offset)
            frame = pin.Frame(f"{link}_fingertip", body.parentJoint, model.getBodyId(link), placement,
                              pin.FrameType.OP_FRAME)
            self._tips.append(model.addFrame(frame))
        self.model = model
        self.urdf = urdf
        self._radii: dict[float, HandModel] = {}
        self._lock = threading.Lock()
        self._visual: pin.GeometryModel | None = None
        self._local = threading.local()   # Pinocchio data per thread: plans run concurrently
        self._palm = model.getFrameId(self.palm_link)
        #: The URDF's moving joints, in the order of ``q[7:]``, and their limits.
        self.joint_names = tuple(model.names[j] for j in range(2, model.njoints))
        self.lower = np.asarray(model.lowerPositionLimit[7:], dtype=float)
        self.upper = np.asarray(model.upperPositionLimit[7:], dtype=float)
        if model.nq - 7 != len(self.joint_names) or not (np.isfinite(self.lower).all()
                                                         and np.isfinite(self.upper).all()):
            raise InvalidInputError("the hand's URDF has a joint other than revolute or prismatic with "
                                    "limits (continuous, planar, floating): not supported")
        #: Per finger, the indices into ``q[7:]`` of the joints that move its fingertip alone.
        self.finger_joints = self._finger_joints()
        #: Per joint of ``q[7:]``, whether it twists a finger about its own length (an abduction joint,
        #: like the Allegro hand's first joints) rather than flexing it (see :meth:`_twisting`).
        self.twist = self._twisting()
        #: Per joint, the limit that opens the hand and the one that closes it (see :meth:`_open_closed`).
        self.open, self.closed = self._open_closed()
        #: In the palm link's frame: the centre of the smallest ball around the fingertip centres half
        #: closed (where the hand holds an object: between a thumb and the fingers it opposes), and the
        #: unit mean of the directions in which the open fingers point (from each finger's first joint to
        #: its fingertip): the way the hand approaches an object.
        half = self.configuration(0.5)
        centroid = _enclosing_centre(self.fingertip_centres(half))
        palm = self._data.oMf[self._palm].copy()
        self.grasp_centre = palm.rotation.T @ (centroid - palm.translation)
        opened = self.configuration(0.0)
        tips = self.fingertip_centres(opened)
        bases = np.array([self._data.oMi[self._first_joint(k)].translation for k in range(self.fingers)])
        pointing = tips - bases
        pointing /= np.maximum(np.linalg.norm(pointing, axis=1, keepdims=True), 1e-12)
        axis = palm.rotation.T @ pointing.mean(axis=0)
        norm = np.linalg.norm(axis)
        self.approach_axis = axis / norm if norm > 1e-9 else np.array([0.0, 0.0, 1.0])
        #: The hand's span: the largest distance between two fingertip centres, the hand open.
        tips = self.fingertip_centres(self.configuration(0.0))
        self.span = float(np.linalg.norm(tips[:, None] - tips[None], axis=2).max())

    @classmethod
    def load(cls, source: str, fingertip_links: Sequence[str], *,
             resolve: Callable[[str], str] | None = None, **keywords) -> "HandModel":
        """A hand from ``source``: the URDF's text (as ``robot_description`` is passed), or a path that
        ``resolve`` turns into a file path (a ``package://`` URI, say; default: taken as it is)."""
        text = source.lstrip()
        if not text.startswith("<"):
            path = resolve(source) if resolve is not None else os.path.expanduser(source)
            try:
                with open(path, encoding="utf-8") as f:
                    text = f.read()
            except OSError as exc:
                raise InvalidInputError(f"cannot read the hand's URDF {source!r}: "
                                        f"{exc.strerror or exc}") from None
        return cls(text, fingertip_links, **keywords)

    def with_radius(self, radius: float) -> "HandModel":
        """This hand with fingertip spheres of ``radius`` (made once per radius)."""
        radius = float(radius)
        if radius == self.fingertip_radius:
            return self
        with self._lock:
            if radius not in self._radii:
                if len(self._radii) >= RADII:   # bounded: the oldest goes
                    del self._radii[next(iter(self._radii))]
                palm = self.palm_link if self.palm_link != self.root_link else None
                self._radii[radius] = HandModel(self.urdf, self.fingertip_links, self.fingertip_offset,
                                                radius, palm, self.package_dirs)
            return self._radii[radius]

    def link_shapes(self, q: np.ndarray) -> list[LinkShape]:
        """The URDF's visual geometry (its collision geometry where it has none) placed at ``q``, to draw
        the hand."""
        with self._lock:
            if self._visual is None:
                kinds = (pin.GeometryType.VISUAL, pin.GeometryType.COLLISION)
                for kind in kinds:
                    try:
                        geometry = pin.buildGeomFromUrdfString(self.model, self.urdf, kind,
                                                               package_dirs=list(self.package_dirs))
                    except (RuntimeError, ValueError):
                        continue
                    if geometry.ngeoms:
                        break
                else:
                    geometry = pin.GeometryModel()
                self._visual = geometry
        geometry = self._visual
        data = geometry.createData()
        pin.updateGeometryPlacements(self.model, self.model.createData(), geometry, data,
                                     np.asarray(q, dtype=float))
        shapes = []
        for k, g in enumerate(geometry.geometryObjects):
            shape, pose = g.geometry, data.oMg[k].homogeneous
            link = self.model.frames[g.parentFrame].name
            if hasattr(shape, "halfSide"):
                shapes.append(LinkShape(link, "box", tuple(2 * np.asarray(shape.halfSide)), pose))
            elif hasattr(shape, "halfLength"):
                shapes.append(LinkShape(link, "cylinder", (2 * shape.halfLength, shape.radius), pose))
            elif hasattr(shape, "radius"):
                shapes.append(LinkShape(link, "sphere", (shape.radius,), pose))
            elif g.meshPath:
                shapes.append(LinkShape(link, "mesh", tuple(np.asarray(g.meshScale, dtype=float)), pose,
                                        g.meshPath))
        return shapes

    def at_limit(self, q: np.ndarray, tol: float = 1e-6) -> bool:
        """Whether a joint of ``q`` is at one of its limits."""
        joints = np.asarray(q, dtype=float)[7:]
        return bool(((joints <= self.lower + tol) | (joints >= self.upper - tol)).any())

    @property
    def _data(self) -> pin.Data:
        data = getattr(self._local, "data", None)
        if data is None:
            data = self._local.data = self.model.createData()
        return data

    @property
    def fingers(self) -> int:
        return len(self._tips)

    def neutral(self) -> np.ndarray:
        """The wrist at the origin, unturned, every joint at 0 clamped to its limits."""
        q = pin.neutral(self.model)
        q[7:] = np.clip(q[7:], self.lower, self.upper)
        return q

    def configuration(self, closure: float, wrist: np.ndarray | None = None) -> np.ndarray:
        """The wrist at ``wrist`` (position and quaternion, default the origin, unturned), every finger's
        flexing joints ``closure`` of the way from open (0) to closed (1), its twisting ones half way, the
        joints of no finger (a finger without a fingertip link, say) at 0 within their limits (a URDF's
        straight hand)."""
        q = self.neutral()
        if wrist is not None:
            q[:7] = wrist
        between = np.where(self.twist, self.lower + 0.5 * (self.upper - self.lower),
                           self.open + closure * (self.closed - self.open))
        for joints in self.finger_joints:
            ids = np.asarray(joints, dtype=int)
            q[7 + ids] = between[ids]
        return q

    def palm_placement(self, q: np.ndarray) -> pin.SE3:
        """The palm link's placement at ``q``."""
        pin.framesForwardKinematics(self.model, self._data, np.asarray(q, dtype=float))
        return self._data.oMf[self._palm].copy()

    def start(self, quaternion: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """A configuration to start a descent from: the wrist turned by the unit ``quaternion`` (``x, y, z,
        w``), every joint half way between its limits, the fingertips' centroid on the ``targets``'."""
        q = self.neutral()
        q[7:] = self.lower + 0.5 * (self.upper - self.lower)
        q[3:7] = quaternion
        q[:3] += np.mean(targets, axis=0) - self.fingertip_centres(q).mean(axis=0)
        return q

    def fingertip_centres(self, q: np.ndarray) -> np.ndarray:
        """``(fingers, 3)`` centres of the fingertip spheres at configuration ``q``."""
        pin.framesForwardKinematics(self.model, self._data, np.asarray(q, dtype=float))
        return np.array([self._data.oMf[f].translation for f in self._tips])

    def wrist_pose(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Position and unit quaternion ``(x, y, z, w)`` of the palm link at ``q``."""
        placement = self.palm_placement(q)
        return placement.translation.copy(), pin.Quaternion(placement.rotation).coeffs().copy()

    def reach(self, targets: np.ndarray, q0: np.ndarray | None = None, steps: int = MAX_STEPS,
              directions: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """A configuration whose fingertip centres are on ``targets`` (``(fingers, 3)``, finger order),
        from ``q0`` (default :meth:`neutral`): damped least squares on the centres' positions, the joints
        clamped to their limits after each step.  With ``directions`` (``(fingers, 3)`` unit vectors),
        each fingertip link's z axis is also turned toward its direction, in the null space of the
        positions' task (the positions come first).  Returns it and each centre's distance to
        its target (all below :data:`REACH_TOLERANCE` when reached)."""
        targets = np.asarray(targets, dtype=float).reshape(self.fingers, 3)
        q = self.neutral() if q0 is None else np.array(q0, dtype=float)
        model, data = self.model, self._data
        for _ in range(steps):
            pin.computeJointJacobians(model, data, q)
            pin.updateFramePlacements(model, data)
            residual = targets - np.array([data.oMf[f].translation for f in self._tips])
            if np.linalg.norm(residual, axis=1).max() < REACH_TOLERANCE and directions is None:
                break
            jacobians = [pin.getFrameJacobian(model, data, f, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
                         for f in self._tips]
            J = np.vstack([j[:3] for j in jacobians])
            e = residual.reshape(-1)
            inverse = J.T @ np.linalg.inv(J @ J.T + DAMPING ** 2 * np.eye(len(e)))
            dv = inverse @ e
            if directions is not None:  # second, in the positions' null space: the links' z axes
                axes = np.array([data.oMf[f].rotation[:, 2] for f in self._tips])
                turn = (np.asarray(directions, dtype=float).reshape(self.fingers, 3) - axes).reshape(-1)
                if np.linalg.norm(residual, axis=1).max() < REACH_TOLERANCE and np.abs(turn).max() < 1e-3:
                    break
                # d(axis) = omega x axis = -[axis]x omega
                A = np.vstack([-_cross_matrix(a) @ j[3:] for a, j in zip(axes, jacobians)])
                free = np.eye(len(dv)) - inverse @ J
                AN = A @ free
                damped = AN @ AN.T + DIRECTION_DAMPING ** 2 * np.eye(len(turn))
                dv = dv + free @ (AN.T @ np.linalg.solve(damped, turn - A @ dv))
                if np.linalg.norm(residual, axis=1).max() < REACH_TOLERANCE and np.abs(dv).max() < SETTLED:
                    break   # on the targets, and the axes turn no more
            q = pin.integrate(model, q, dv)
            q[7:] = np.clip(q[7:], self.lower, self.upper)
        if directions is not None:  # the joint limits may have traded positions for directions: back
            return self.reach(targets, q, steps)
        return q, np.linalg.norm(targets - self.fingertip_centres(q), axis=1)

    def reach_anyhow(self, targets: np.ndarray, rng: np.random.Generator, q0: np.ndarray | None = None,
                     starts: int = STARTS,
                     directions: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`reach` from ``q0``, then from random wrist orientations (the joints half closed, the
        fingertips' centroid on the targets'), until one reaches; the best of them otherwise."""
        targets = np.asarray(targets, dtype=float).reshape(self.fingers, 3)
        best = self.reach(targets, q0, directions=directions)
        for _ in range(starts - 1):
            if best[1].max() < REACH_TOLERANCE:
                break
            quaternion = rng.normal(size=4)
            found = self.reach(targets, self.start(quaternion / np.linalg.norm(quaternion), targets),
                               directions=directions)
            if found[1].max() < best[1].max():
                best = found
        return best

    def _first_joint(self, finger: int) -> int:
        """The joint (Pinocchio's index) nearest the root that moves ``finger`` alone (the root joint for a
        finger without one)."""
        model = self.model
        own = set(model.idx_qs[j] - 7 for j in range(2, model.njoints)) & set(self.finger_joints[finger])
        path = model.supports[model.frames[self._tips[finger]].parentJoint]
        for j in path:
            if j >= 2 and model.idx_qs[j] - 7 in own:
                return j
        return 1

    def _finger_joints(self) -> tuple[tuple[int, ...], ...]:
        model = self.model
        paths = [set(model.supports[model.frames[f].parentJoint]) for f in self._tips]
        joints = []
        for k, path in enumerate(paths):
            shared = set().union(*(p for j, p in enumerate(paths) if j != k))
            joints.append(tuple(sorted(model.idx_qs[j] - 7 for j in path - shared if j >= 2)))
        return tuple(joints)

    def _twisting(self) -> np.ndarray:
        """A revolute finger joint twists when, from the neutral configuration, turning it moves its
        fingertip at under half the rate of a turn about an axis across the joint-to-fingertip line (its
        axis is near that line: the finger turns about its own length)."""
        model, q = self.model, self.neutral()
        twist = np.zeros(len(self.lower), dtype=bool)
        tips = self.fingertip_centres(q)
        joints = {model.idx_qs[j] - 7: j for j in range(2, model.njoints)}
        step = 1e-5
        for finger, own in enumerate(self.finger_joints):
            for j in own:
                joint = joints[j]
                if "R" not in model.joints[joint].shortname().replace("JointModel", "")[:2]:
                    continue   # prismatic: it flexes, in the sense here
                arm = np.linalg.norm(tips[finger] - self._data.oMi[joint].translation)
                moved = q.copy()
                moved[7 + j] += step
                rate = np.linalg.norm(self.fingertip_centres(moved)[finger] - tips[finger]) / step
                twist[j] = arm > 0 and rate < 0.5 * arm
                self.fingertip_centres(q)   # the data back at q, for the next joint's origin
        return twist

    def _open_closed(self) -> tuple[np.ndarray, np.ndarray]:
        """Per joint, the limit toward which its fingertip moves away from the others (open) and the one
        toward which it moves nearer (closed), from the neutral configuration (every joint at 0 within its
        limits: a URDF's straight hand)."""
        opened, closed = self.lower.copy(), self.upper.copy()
        step = 1e-4

        def spread(q):
            tips = self.fingertip_centres(q)
            return np.linalg.norm(tips[:, None] - tips[None], axis=2).sum()
        for joints in self.finger_joints:
            for j in joints:
                q_more, q_less = self.neutral(), self.neutral()
                q_more[7 + j] += step
                q_less[7 + j] -= step
                if spread(q_more) > spread(q_less):
                    opened[j], closed[j] = self.upper[j], self.lower[j]
        return opened, closed


def _enclosing_centre(points: np.ndarray, rounds: int = 2000) -> np.ndarray:
    """The centre of (nearly) the smallest ball around ``points`` (Badoiu and Clarkson's iteration)."""
    centre = points.mean(axis=0)
    for k in range(1, rounds + 1):
        far = points[np.argmax(np.linalg.norm(points - centre, axis=1))]
        centre = centre + (far - centre) / (k + 1)
    return centre


def _robot_name(urdf: str) -> str:
    """The ``name`` of the URDF's ``<robot>`` element ("" if it has none)."""
    try:
        return ElementTree.fromstring(urdf).get("name", "")
    except ElementTree.ParseError:
        return ""


def _cross_matrix(v: np.ndarray) -> np.ndarray:
    """The matrix of ``x -> v x x``."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
