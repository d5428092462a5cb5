"""Typed, immutable results of a grasp plan: status, fingertip poses, per-iteration history.

A :class:`PlanResult` is built once from what the search returns; what aggregates plans (automatic
faces, refinement) builds a new one with :func:`dataclasses.replace` instead of editing one.
"""

from __future__ import annotations

import dataclasses

from dataclasses import dataclass, field, fields
from typing import Mapping

import numpy as np

from formclosure_ros.common.outcomes import STATUS_WORDS, ClosureStatus, PlanStatus, Termination


def joined(*parts: str) -> str:
    """The non-empty ``parts`` as one :attr:`PlanResult.detail`: separated by ``;``."""
    return "; ".join(p for p in parts if p)


class _Checked:
    """Unpickled and copied through ``__init__``, so that the checks and read-only arrays hold again."""

    def __reduce__(self):
        return (type(self), tuple(getattr(self, f.name) for f in fields(self)))


@dataclass(frozen=True)
class FingertipPose(_Checked):
    """A fingertip pose in the mesh frame.

    ``position`` is the fingertip's centre: the contact point, moved ``fingertip_radius`` along the
    outward normal (the contact itself for the default radius 0).  ``orientation`` is a unit quaternion
    ``(x, y, z, w)`` (ROS order) of the frame whose z axis is the inward
    surface normal (the direction the fingertip pushes), whose x axis is the
    direction of the face's first boundary edge (``Face.vertices[0] ->
    Face.vertices[1]``) and whose y axis is ``z x x``.
    """

    position: np.ndarray
    orientation: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", _read_only(self.position))
        object.__setattr__(self, "orientation", _read_only(self.orientation))

    def to_dict(self) -> dict:
        return {"position": self.position.tolist(), "orientation": self.orientation.tolist()}


@dataclass(frozen=True)
class IterationRecord(_Checked):
    """One iteration of the search: the grasp tested and the qualitative test's figures.

    ``k`` counts accepted search steps (0 is the initial grasp) within start
    ``start``; ``step_size`` is the ``alpha`` that produced this grasp (0 for an
    initial grasp); ``qp_status`` is OSQP's status for it (or how the grasp was
    made: ``given``, ``random``, ``epsilon refinement``); ``face_indices`` are
    the faces of ``points``, in finger order.
    """

    k: int
    start: int
    face_indices: tuple[int, ...]
    distance_difference: float
    po: float
    pq: float
    lp_value: float
    step_size: float
    qp_status: str
    closure_status: ClosureStatus
    form_closure: bool
    points: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "face_indices", tuple(int(i) for i in self.face_indices))
        object.__setattr__(self, "closure_status", ClosureStatus(self.closure_status))
        object.__setattr__(self, "points", _read_only(self.points))

    @classmethod
    def of_test(cls, test, *, k: int, start: int, face_indices, step_size: float, qp_status: str,
                points) -> "IterationRecord":
        """The record of the grasp ``points``, whose qualitative test (``ClosureTest``) is ``test``."""
        return cls(k=k, start=start, face_indices=face_indices,
                   distance_difference=float(test.distance_difference), po=float(test.po),
                   pq=float(test.pq), lp_value=float(test.lp_value), step_size=float(step_size),
                   qp_status=str(qp_status), closure_status=test.status,
                   form_closure=bool(test.form_closure), points=points)

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in ("k", "start", "distance_difference", "po", "pq", "lp_value",
                                           "step_size", "qp_status", "closure_status", "form_closure")}
        d["face_indices"] = list(self.face_indices)
        d["points"] = self.points.tolist()
        return {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in d.items()}


class Timings(dict):
    """A read-only ``{name: seconds}`` dict (it pickles and copies like a dict; it cannot be edited)."""

    def _refuse(self, *args, **kwargs):
        raise TypeError("a result's timings are read-only: build a new result instead")

    __setitem__ = __delitem__ = clear = pop = popitem = setdefault = update = _refuse
    __ior__ = _refuse

    def __reduce__(self):
        return (Timings, (dict(self),))


def _read_only(array) -> np.ndarray:
    out = np.array(array, dtype=float)
    out.flags.writeable = False
    return out


@dataclass(frozen=True)
class HandPosture(_Checked):
    """Where a hand is for a grasp, in the object's frame (metres, radians): ``moveit_msgs/Grasp``'s
    ``grasp_pose``, ``grasp_posture``, ``pre_grasp_posture`` and ``pre_grasp_approach``.

    Attributes
    ----------
    frame
        The link whose pose ``position`` and ``orientation`` are (the URDF's root link).
    position : (3,) array
    orientation : (4,) array
        Unit quaternion ``(x, y, z, w)``.
    joint_names
        The hand's moving joints, in the URDF's order.
    positions : (joints,) array
        Their positions at the grasp (``grasp_posture``).
    pre_grasp_positions : (joints,) array
        Their positions before it, the hand open (``pre_grasp_posture``).
    approach_direction : (3,) array
        Unit direction in which the wrist moves from the pre-grasp to the grasp.
    approach_distance
        How far it moves: the pre-grasp wrist is ``position - approach_distance * approach_direction``.
    fingers
        The fingertip link of each contact, in contact order.
    penetration
        The deepest any link of the hand at the grasp enters the object (metres).
    """

    frame: str
    position: np.ndarray
    orientation: np.ndarray
    joint_names: tuple[str, ...]
    positions: np.ndarray
    pre_grasp_positions: np.ndarray
    approach_direction: np.ndarray
    approach_distance: float
    fingers: tuple[str, ...]
    penetration: float = 0.0

    def __post_init__(self) -> None:
        for name in ("position", "orientation", "positions", "pre_grasp_positions", "approach_direction"):
            object.__setattr__(self, name, _read_only(getattr(self, name)))
        object.__setattr__(self, "joint_names", tuple(str(n) for n in self.joint_names))
        object.__setattr__(self, "fingers", tuple(str(n) for n in self.fingers))

    @property
    def pre_grasp_position(self) -> np.ndarray:
        """The wrist's position at the pre-grasp."""
        return self.position - self.approach_distance * self.approach_direction

    def to_dict(self) -> dict:
        """The CLI's JSON fields of a hand grasp (``moveit_msgs/Grasp``'s names)."""
        return {"grasp_pose": {"frame": self.frame, "position": self.position.tolist(),
                               "orientation": self.orientation.tolist()},
                "grasp_posture": {"joint_names": list(self.joint_names),
                                  "positions": self.positions.tolist()},
                "pre_grasp_posture": {"joint_names": list(self.joint_names),
                                      "positions": self.pre_grasp_positions.tolist()},
                "pre_grasp_approach": {"direction": self.approach_direction.tolist(),
                                       "desired_distance": float(self.approach_distance),
                                       "min_distance": float(self.approach_distance)},
                "fingers": list(self.fingers), "penetration": float(self.penetration)}


@dataclass(frozen=True)
class Grasp(_Checked):
    """One form-closure grasp of a ranked list (:attr:`PlanResult.grasps`), in the mesh frame."""

    face_indices: tuple[int, ...]
    contact_points: np.ndarray
    fingertip_poses: tuple[FingertipPose, ...]
    epsilon: float
    distance_difference: float
    hand: HandPosture | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "face_indices", tuple(int(i) for i in self.face_indices))
        object.__setattr__(self, "contact_points", _read_only(np.reshape(self.contact_points, (-1, 3))))
        object.__setattr__(self, "fingertip_poses", tuple(self.fingertip_poses))

    @classmethod
    def of(cls, result: "PlanResult") -> "Grasp":
        """The grasp of a result."""
        return cls(result.face_indices, result.contact_points, result.fingertip_poses, result.epsilon,
                   result.distance_difference, result.hand)

    def to_dict(self) -> dict:
        d = {"face_indices": list(self.face_indices), "contact_points": self.contact_points.tolist(),
             "fingertip_poses": [p.to_dict() for p in self.fingertip_poses],
             "epsilon": float(self.epsilon), "distance_difference": float(self.distance_difference)}
        return d if self.hand is None else {**d, **self.hand.to_dict()}


@dataclass(frozen=True)
class PlanResult(_Checked):
    """Result of a plan (:meth:`formclosure_ros.solver.planner.GraspPlanner.plan`,
    :func:`formclosure_ros.planning.request.plan_grasp`); immutable.

    Attributes
    ----------
    status
        Outcome (:class:`~formclosure_ros.common.outcomes.PlanStatus`).
    detail
        What the figures do not say, in clauses separated by ``;`` (how the faces were chosen, what
        moved the grasp, why nothing was found); :attr:`message` is the one-line text built from the
        fields and it.
    termination
        Why the search stopped (:class:`~formclosure_ros.common.outcomes.Termination`).
    face_indices
        The faces used, in finger order.
    contact_points
        ``(n, 3)`` points on their faces, in the mesh frame: exactly the
        points whose wrenches were tested last.
    fingertip_poses
        One :class:`FingertipPose` per finger.
    iterations
        Accepted search steps over all starts (0 when the initial grasp is
        already form closure).
    history
        One :class:`IterationRecord` per grasp tested and kept, over all starts
        (and, with automatic faces, all face sets tried).
    distance_difference
        ``|PO| - |PQ|`` of the returned grasp (nan when nothing was tested).
    epsilon
        Ferrari-Canny quality of the final grasp (0 unless form closure).
    torque_scale
        The torque scale used (1 / length unit).
    starts_used
        Initial grasps the search started from.
    grasps
        The ranked form-closure grasps (:class:`Grasp`), best epsilon first, at most ``max_grasps``;
        ``grasps[0]`` is the grasp of the fields above.  Empty unless form closure.
    hand
        With a hand: where it is for the grasp of the fields above (:class:`HandPosture`).
    hand_rejections
        With a hand: the candidate grasps rejected, by reason (``reach``, ``joint_limits``,
        ``collision``, ...; see :mod:`formclosure_ros.planning.hand_grasps`).
    object_notes
        What a reply must say about the object, one sentence each (an open surface, pieces joined,
        parts not graspable, pieces left out, a size implausible in metres); also at the end of
        ``detail``.
    timings
        Seconds: ``setup`` (wrench model, QP matrices), ``initial`` (eq. 14),
        ``certificates``, ``search``, ``lp`` and ``qp`` (solver calls, inside
        the others), ``refine``, ``solve`` (all of these: the plan after the
        mesh was loaded) and ``quality`` (the epsilon of the result, after
        ``solve``).
    """

    status: PlanStatus
    detail: str
    termination: Termination
    face_indices: tuple[int, ...] = ()
    contact_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    fingertip_poses: tuple[FingertipPose, ...] = ()
    iterations: int = 0
    history: tuple[IterationRecord, ...] = ()
    distance_difference: float = float("nan")
    epsilon: float = 0.0
    torque_scale: float = float("nan")
    center_of_mass: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    center_of_mass_source: str = ""
    starts_used: int = 0
    qp_solves: int = 0
    timings: Mapping[str, float] = field(default_factory=dict)
    grasps: tuple[Grasp, ...] = ()
    object_notes: tuple[str, ...] = ()
    hand: HandPosture | None = None
    hand_rejections: Mapping[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "status", PlanStatus(self.status))
        set_(self, "termination", Termination(self.termination))
        set_(self, "face_indices", tuple(int(i) for i in self.face_indices))
        set_(self, "contact_points", _read_only(np.reshape(self.contact_points, (-1, 3))))
        set_(self, "center_of_mass", _read_only(self.center_of_mass))
        set_(self, "fingertip_poses", tuple(self.fingertip_poses))
        set_(self, "history", tuple(self.history))
        set_(self, "timings", Timings(self.timings))
        set_(self, "grasps", tuple(self.grasps))
        set_(self, "hand_rejections", {str(k): int(v) for k, v in dict(self.hand_rejections).items()})

    @property
    def success(self) -> bool:
        """True exactly when a form-closure grasp was found."""
        return self.status is PlanStatus.FORM_CLOSURE

    @property
    def message(self) -> str:
        """The one-line text of the result, built from its fields (the one place they become words): the
        status, the search's counts and figures, then :attr:`detail`."""
        searched = self.starts_used > 0 and self.status in (PlanStatus.FORM_CLOSURE, PlanStatus.NOT_FOUND)
        head = STATUS_WORDS[self.status]
        if self.status is PlanStatus.NOT_FOUND and self.termination is not Termination.FORM_CLOSURE:
            head += f" ({self.termination.replace('_', ' ')})"
        if searched:
            head += f" after {self.iterations} iteration(s) from {self.starts_used} start(s)"
        figures = []
        if self.status is PlanStatus.FORM_CLOSURE:
            figures.append(f"epsilon = {self.epsilon:.4g}")
        if searched and np.isfinite(self.distance_difference):
            best = "" if self.success else "best "
            figures.append(f"{best}|PO| - |PQ| = {self.distance_difference:.4g}")
        if len(self.grasps) > 1:
            figures.append(f"{len(self.grasps)} ranked grasps")
        if figures:
            head += ": " + ", ".join(figures)
        if not self.detail:
            return head
        return f"{head}{'; ' if figures else ': '}{self.detail}"

    @property
    def distance_history(self) -> list[float]:
        return [r.distance_difference for r in self.history]

    def said(self, *clauses: str) -> "PlanResult":
        """This result with ``clauses`` (the empty ones left out) added to its :attr:`detail`."""
        detail = joined(self.detail, *clauses)
        return self if detail == self.detail else dataclasses.replace(self, detail=detail)

    def with_grasps(self, grasps, detail: str) -> "PlanResult":
        """This result holding the ranked ``grasps`` (non-empty, best first) and describing the first, with
        ``detail``."""
        best = grasps[0]
        return dataclasses.replace(
            self, face_indices=best.face_indices, contact_points=best.contact_points,
            fingertip_poses=best.fingertip_poses, epsilon=best.epsilon,
            distance_difference=best.distance_difference, grasps=tuple(grasps), detail=detail, hand=best.hand)

    @classmethod
    def invalid(cls, message: str) -> "PlanResult":
        """The result for an unusable input (what the node reports)."""
        return cls(PlanStatus.INVALID_INPUT, message, Termination.INVALID_INPUT)

    @classmethod
    def unavailable(cls, message: str) -> "PlanResult":
        """The result for a request the node did not plan because it was not active."""
        return cls(PlanStatus.UNAVAILABLE, message, Termination.INACTIVE)

    @classmethod
    def internal_error(cls, message: str) -> "PlanResult":
        """The result for an unexpected exception (a bug), so that a service still answers."""
        return cls(PlanStatus.NOT_FOUND, message, Termination.INTERNAL_ERROR)

    def to_dict(self) -> dict:
        """A JSON-ready dict (the CLI's ``--json`` schema, see the README)."""
        def finite(x):
            return float(x) if np.isfinite(x) else None
        return {
            "form_closure": self.success,
            "status": str(self.status),
            "message": self.message,
            "termination": str(self.termination),
            "face_indices": list(map(int, self.face_indices)),
            "iterations": int(self.iterations),
            "qp_solves": int(self.qp_solves),
            "starts_used": int(self.starts_used),
            "contact_points": np.asarray(self.contact_points).tolist(),
            "fingertip_poses": [p.to_dict() for p in self.fingertip_poses],
            "distance_difference": finite(self.distance_difference),
            "distance_history": [finite(d) for d in self.distance_history],
            "epsilon": float(self.epsilon),
            "torque_scale": finite(self.torque_scale),
            "center_of_mass": np.asarray(self.center_of_mass).tolist(),
            "center_of_mass_source": self.center_of_mass_source,
            "history": [r.to_dict() for r in self.history],
            "timings": {k: float(v) for k, v in self.timings.items()},
            "grasps": [g.to_dict() for g in self.grasps],
            "object_notes": list(self.object_notes),
            **({"hand": None if self.hand is None else self.hand.to_dict(),
                "hand_rejections": dict(self.hand_rejections)}
               if self.hand is not None or self.hand_rejections else {}),
        }
