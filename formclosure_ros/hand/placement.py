"""A hand on a grasp: which finger takes which contact, the wrist pose and the joint positions that put
each fingertip sphere on its contact, coming in along the contact's inward normal, with no link in the
object (:class:`~formclosure_ros.hand.collision.HandCollision`) beyond a tolerance."""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from formclosure_ros.hand.collision import HandCollision
from formclosure_ros.hand.model import REACH_TOLERANCE, HandModel

#: Deepest a link may enter the object (metres).
MAX_PENETRATION = 1e-3
#: Finger-to-contact assignments tried at most (all of them for up to 4 fingers).
MAX_ASSIGNMENTS = 24
#: Descents per assignment (:meth:`HandModel.reach_anyhow`).
STARTS = 8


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
               rng: np.random.Generator, max_penetration: float = MAX_PENETRATION
               ) -> tuple[HandPlacement | None, dict[str, int]]:
    """The hand on the contacts ``(fingers, 3)`` with outward unit ``normals`` ``(fingers, 3)``, or None;
    and how many finger-to-contact assignments were rejected, by reason (``reach``: a fingertip not on
    its contact within the joint limits; ``collision``: a link deeper than ``max_penetration``).

    Each fingertip's centre is put at ``contact + fingertip_radius * normal`` and its link's z axis
    turned along ``-normal`` (the finger comes in along the inward normal)."""
    points = np.asarray(contact_points, dtype=float).reshape(-1, 3)
    normals = np.asarray(normals, dtype=float).reshape(-1, 3)
    if len(points) != hand.fingers:
        raise ValueError(f"{len(points)} contacts for a hand of {hand.fingers} fingers")
    centres = points + hand.fingertip_radius * normals
    rejected = {"reach": 0, "collision": 0}
    for assignment in itertools.islice(itertools.permutations(range(hand.fingers)), MAX_ASSIGNMENTS):
        order = list(assignment)
        q, errors = hand.reach_anyhow(centres[order], rng, starts=STARTS, directions=-normals[order])
        if errors.max() >= REACH_TOLERANCE:
            rejected["reach"] += 1
            continue
        depths = collision.penetrations(q)
        deepest = max(depths.values(), default=0.0)
        if deepest > max_penetration:
            rejected["collision"] += 1
            continue
        return HandPlacement(tuple(assignment), q, errors, float(deepest)), rejected
    return None, rejected
