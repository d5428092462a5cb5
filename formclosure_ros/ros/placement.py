"""Where the object is: the rigid transform from the mesh frame to the frame of a request's answer.

A request's ``object_pose`` (``geometry_msgs/PoseStamped``) with a ``header.frame_id`` places the mesh in
that frame: a point ``p`` of the mesh is ``R p + t`` there, and a fingertip orientation ``q`` is
``q_pose * q``.  Without one the answer stays in the mesh frame, stamped with the ``frame_id`` parameter.
The transform is exact to floating point: REP 103 frames, right-handed, the mesh's length units.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from scipy.spatial.transform import Rotation

from formclosure_ros.common.exceptions import InvalidInputError

#: A pose quaternion whose norm is this close to 1 is normalized; farther, the request is refused.
UNIT_TOLERANCE = 1e-3
#: Largest translation accepted, in mesh units (the faces' own coordinate bound).
MAX_TRANSLATION = 1e9
#: A frame id as tf2 takes it: letters, digits, '_', '-', '.' and '/', not starting with '/'.
_FRAME_ID = re.compile(r'[A-Za-z0-9_.\-][A-Za-z0-9_./\-]*')


def check_frame_id(frame_id: str, max_length: int, what: str = 'frame id') -> str:
    """``frame_id`` if it is a usable tf2 frame id of at most ``max_length`` characters; raises
    InvalidInputError naming ``what`` otherwise."""
    if len(frame_id) > max_length:
        raise InvalidInputError(f'{what} has {len(frame_id)} characters, more than max_frame_id_length = '
                                f'{max_length}')
    if not _FRAME_ID.fullmatch(frame_id):
        shown = frame_id if len(frame_id) <= 64 else frame_id[:64] + '...'
        raise InvalidInputError(f"{what} {shown!r} is not a frame id: letters, digits, '_', '-', '.' and "
                                "'/', not starting with '/'")
    return frame_id


def _is_identity(pose) -> bool:
    """Whether a ``geometry_msgs/Pose`` is the identity: position 0 and orientation (0, 0, 0, +-1), or the
    all-zero quaternion of a message nobody filled in."""
    p, q = pose.position, pose.orientation
    return (p.x, p.y, p.z, q.x, q.y, q.z) == (0.0,) * 6 and abs(q.w) in (0.0, 1.0)


@dataclass(frozen=True)
class Placement:
    """The mesh frame placed in ``frame_id`` by ``quaternion`` (x, y, z, w) and ``translation``."""

    frame_id: str
    quaternion: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.0, 1.0]))
    translation: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @cached_property
    def _rotation(self) -> Rotation:
        return Rotation.from_quat(self.quaternion)

    @cached_property
    def _matrix(self) -> np.ndarray:
        return self._rotation.as_matrix()

    @cached_property
    def is_identity(self) -> bool:
        return bool(np.array_equal(self.translation, np.zeros(3)) and
                    np.array_equal(self.quaternion, [0.0, 0.0, 0.0, 1.0]))

    @classmethod
    def of_request(cls, pose_stamped, default_frame: str, max_frame_id_length: int) -> 'Placement':
        """The placement a request asks for: its ``object_pose`` if that names a frame, else none.

        Raises InvalidInputError for a frame id that is not one (:func:`check_frame_id`), a non-finite
        pose or a quaternion that is not (close to) unit.
        """
        frame = pose_stamped.header.frame_id
        if not frame:
            if not _is_identity(pose_stamped.pose):
                raise InvalidInputError('object_pose has a pose but no header.frame_id: name the frame the '
                                        'pose is in, or leave the pose at the identity to answer in the mesh '
                                        f'frame ({default_frame!r})')
            return cls(default_frame)
        check_frame_id(frame, max_frame_id_length, 'object_pose.header.frame_id')
        p, q = pose_stamped.pose.position, pose_stamped.pose.orientation
        t = np.array([p.x, p.y, p.z], dtype=float)
        quat = np.array([q.x, q.y, q.z, q.w], dtype=float)
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(quat))):
            raise InvalidInputError('object_pose must be finite')
        if np.abs(t).max() > MAX_TRANSLATION:
            raise InvalidInputError(f'object_pose position beyond {MAX_TRANSLATION:g} (mesh units)')
        norm = float(np.linalg.norm(quat))
        if not abs(norm - 1.0) <= UNIT_TOLERANCE:
            raise InvalidInputError(f'object_pose orientation must be a unit quaternion, its norm is '
                                    f'{norm:.6g}')
        return cls(frame, quat / norm, t)

    def points(self, points) -> np.ndarray:
        """``(n, 3)`` mesh-frame points in ``frame_id``."""
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        if self.is_identity:  # equal to the product by the identity matrix, without scipy
            return p.copy()
        return p @ self._matrix.T + self.translation

    def to_mesh(self, points) -> np.ndarray:
        """``(n, 3)`` points of ``frame_id`` in the mesh frame (the inverse of :meth:`points`)."""
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        if self.is_identity:
            return p.copy()
        return (p - self.translation) @ self._matrix

    def orientations(self, quaternions) -> np.ndarray:
        """``(n, 4)`` mesh-frame orientations (x, y, z, w) in ``frame_id``."""
        q = np.asarray(quaternions, dtype=float).reshape(-1, 4)
        if len(q) == 0 or self.is_identity:
            return q
        return (self._rotation * Rotation.from_quat(q)).as_quat()
