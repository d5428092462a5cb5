"""A hand on a grasp: which finger takes which contact, the wrist pose and the joint positions that put
each fingertip sphere on its contact, coming in along the contact's inward normal, with no link in the
object (:class:`~formclosure_ros.hand.collision.HandCollision`) beyond a tolerance."""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from formclosure_ros.common.budget import Budget
from formclosure_ros.hand.collision import HandCollision
from formclosure_ros.hand.model import REACH_TOLERANCE, HandModel

#: Deepest a link may enter the object (metres).
MAX_PENETRATION = 1e-3
#: Finger-to-contact assignments tried at most (all of them for up to 4 fingers).
MAX_ASSIGNMENTS = 24
#: Tries (an assignment and a wrist start) descended at most, the most promising first, and the steps of
#: each descent that also turns the fingertip links toward the normals (then the positions alone finish).
MAX_TRIES, PLACEMENT_STEPS = 12, 300
#: Turns of the palm about its own axis in the seeded wrist starts.
SPINS = 3


@dataclass(frozen=True)
class HandPlacement:
    """A hand placed on a grasp.

    Attributes
    ----------
    contacts
        The contact each finger takes (indices into the grasp's contacts, in finger order).
    q : (nq,) array
        The configuration: the wrist's position and quaternion ``x, y, z, w``, then the joints.
    errors : (fingers,) array
        Distance of each fingertip centre to its target (metres).
    penetration
        The deepest any link enters the object (metres; 0 for none).
    """

    contacts: tuple[int, ...]
    q: np.ndarray
    errors: np.ndarray
    penetration: float


def place_hand(hand: HandModel, collision: HandCollision, contact_points: np.ndarray, normals: np.ndarray,
               max_penetration: float = MAX_PENETRATION, max_tries: int = MAX_TRIES,
               budget: Budget | None = None) -> tuple[HandPlacement | None, dict[str, int]]:
    """The hand on the contacts ``(fingers, 3)`` with outward unit ``normals`` ``(fingers, 3)``, or None;
    and how many tries were rejected, by reason (``reach``: a fingertip not on its contact within the
    joint limits; ``collision``: a link deeper than ``max_penetration``).

    A try is a finger-to-contact assignment and a seeded wrist start (:func:`_wrist_starts`); the
    ``max_tries`` whose start puts the fingertips nearest their targets are tried, nearest first, while
    the ``budget`` (if any) lasts.

    Each fingertip's centre is put at ``contact + fingertip_radius * normal`` and its link's z axis
    turned along ``-normal`` (the finger comes in along the inward normal)."""
    points = np.asarray(contact_points, dtype=float).reshape(-1, 3)
    normals = np.asarray(normals, dtype=float).reshape(-1, 3)
    if len(points) != hand.fingers:
        raise ValueError(f"{len(points)} contacts for a hand of {hand.fingers} fingers")
    centres = points + hand.fingertip_radius * normals
    rejected = {"reach": 0, "collision": 0}
    starts = _wrist_starts(hand, centres)
    tries = []   # (how far the start's fingertips are from the targets, assignment, start)
    for assignment in itertools.islice(itertools.permutations(range(hand.fingers)), MAX_ASSIGNMENTS):
        order = list(assignment)
        for q0 in starts:
            tries.append((float(np.linalg.norm(hand.fingertip_centres(q0) - centres[order], axis=1).sum()),
                          tuple(assignment), q0))
    tries.sort(key=lambda t: t[0])
    for _, assignment, q0 in tries[:max_tries]:
        if budget is not None and budget.expired():
            break
        order = list(assignment)
        q, errors = hand.reach(centres[order], q0, steps=PLACEMENT_STEPS, directions=-normals[order])
        if errors.max() >= REACH_TOLERANCE:
            rejected["reach"] += 1
            continue
        deepest = max(collision.penetrations(q).values(), default=0.0)
        if deepest > max_penetration:
            rejected["collision"] += 1
            continue
        return HandPlacement(assignment, q, errors, float(deepest)), rejected
    return None, rejected


def _wrist_starts(hand: HandModel, centres: np.ndarray) -> list[np.ndarray]:
    """Configurations to start from: the joints half closed, the palm's axis (its root link's z, the way
    the test hands' fingers rise) along either normal of the plane of the first three fingertip
    centres, turned :data:`SPINS` ways about it, the fingertips' centroid on the centres'."""
    plane = np.cross(centres[1] - centres[0], centres[2] - centres[0])
    if np.linalg.norm(plane) < 1e-12:
        return []
    plane /= np.linalg.norm(plane)
    starts = []
    for axis in (plane, -plane):
        toward = pin.Quaternion.FromTwoVectors(np.array([0.0, 0.0, 1.0]), axis).matrix()
        for spin in np.arange(SPINS) * (2 * np.pi / SPINS):
            turn = toward @ pin.AngleAxis(spin, np.array([0.0, 0.0, 1.0])).matrix()
            starts.append(hand.start(pin.Quaternion(turn).coeffs(), centres))
    return starts
