"""Linearized friction cones and primitive contact wrenches (eqs. 1-4).

For finger ``j`` touching face ``j`` at point ``r_j`` the friction cone is
linearized by ``m`` edges (eq. 1)::

    s_jl = n_j + mu * (cos(theta_l) * t1_j + sin(theta_l) * t2_j),  theta_l = 2 pi l / m

where ``n_j`` is the inward unit normal of the face and ``(t1_j, t2_j)`` its
tangent basis (see :func:`tangent_basis`).  The normal component of every
edge is 1: the cone is the set of forces whose normal part is at least
``|tangential part| / mu`` in each edge's direction.

A primitive contact wrench (eqs. 2-3) is ``w_jl = (s_jl, lambda * (r_j - c) x s_jl)``
with ``c`` the centre of mass and ``lambda`` the torque scale.  It is affine in
the contact point, so the whole wrench matrix ``W`` (eq. 4) is built from
constants that depend only on the faces: :class:`ContactWrenchModel` computes
them once per face set.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from formclosure_ros.geometry.faces import Face


def skew(v: np.ndarray) -> np.ndarray:
    """Return the matrix ``S`` with ``S @ x == np.cross(v, x)``."""
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def tangent_basis(face: Face) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return ``(t1, t2, n_in)``: a right-handed frame of a face.

    ``n_in`` is the inward unit normal (``-face.normal``), ``t1`` the unit
    direction of the face's first boundary edge (``vertices[0] -> vertices[1]``),
    ``t2 = n_in x t1``.  The frame is tied to the face's geometry, so a rigid
    motion of the mesh moves it, and the friction cone edges, with the object.
    """
    n_in = -np.asarray(face.normal, dtype=float)
    edge = face.vertices[1] - face.vertices[0]
    t1 = edge - (edge @ n_in) * n_in
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(n_in, t1)
    return t1, t2, n_in


def tangent_frames(faces: Sequence[Face]) -> np.ndarray:
    """``(F, 3, 3)`` rows ``(t1, t2, n_in)`` of :func:`tangent_basis` for many faces at once."""
    n_in = -np.array([f.normal for f in faces], dtype=float)
    edge = np.array([f.vertices[1] - f.vertices[0] for f in faces], dtype=float)
    t1 = edge - np.einsum("ij,ij->i", edge, n_in)[:, None] * n_in
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    return np.stack([t1, np.cross(n_in, t1), n_in], axis=1)


def cone_edges_of_frames(frames: np.ndarray, mu: float, m: int) -> np.ndarray:
    """``(F, m, 3)`` friction-cone edges (eq. 1) of faces given by their :func:`tangent_frames`."""
    theta = 2.0 * np.pi * np.arange(m) / m
    cos, sin = np.cos(theta)[None, :, None], np.sin(theta)[None, :, None]
    return frames[:, None, 2] + mu * (cos * frames[:, None, 0] + sin * frames[:, None, 1])


def edge_wrenches(edges: np.ndarray, points: np.ndarray, center: np.ndarray,
                  torque_scale: float) -> np.ndarray:
    """``(..., n m, 6)`` the primitive wrenches (eqs. 2-3) of cone edges ``(..., n, m, 3)`` at contact
    points ``(..., n, 3)``, torques about ``center`` times ``torque_scale``, finger by finger."""
    torques = torque_scale * np.cross((points - center)[..., None, :], edges)
    wrenches = np.concatenate([np.broadcast_to(edges, torques.shape), torques], axis=-1)
    return wrenches.reshape(*wrenches.shape[:-3], -1, 6)


def narrowed_cones(edges: np.ndarray, n_in: np.ndarray, mu: np.ndarray, nominal: float) -> np.ndarray:
    """``(n, m, 3)`` the cone edges ``edges`` (of friction ``nominal`` about the inward normals ``n_in``,
    ``(n, 3)``) with each contact's friction ``mu[i]`` instead (:func:`robust_friction`)."""
    n_in = np.asarray(n_in)[:, None, :]
    return n_in + (np.asarray(mu) / nominal)[:, None, None] * (edges - n_in)


def robust_friction(mu: float, m: int, spread: np.ndarray) -> np.ndarray:
    """Friction coefficients that keep a contact's cone inside the cone of every normal it may meet.

    A contact whose normal cone (:class:`~formclosure_ros.geometry.normals.NormalCones`) spreads by
    ``spread`` radians about its face's normal ``n`` is given the ``m``-edge cone of half-angle
    ``atan(mu cos(pi / m)) - spread`` about ``n``: that cone lies in the circular cone of half-angle
    ``atan(mu cos(pi / m))`` about every normal ``n'`` within the spread, which lies in the ``m``-edge cone
    of ``mu`` about ``n'`` however it is turned.  Its wrenches are thus positive combinations of the
    wrenches under any of those normals, and a grasp that is form closure with them is form closure
    whichever normal the fingertip meets.  ``mu`` itself where the spread is 0; 0 or less: no cone fits
    (the contact is on an edge sharper than its friction cone).

    Parameters
    ----------
    spread
        ``(n,)`` spreads of the contacts' normal cones, in radians.

    Returns
    -------
    numpy.ndarray
        ``(n,)`` friction coefficients (``tan`` of the half-angles; negative where no cone fits).
    """
    spread = np.asarray(spread, dtype=float)
    inscribed = np.arctan(mu * np.cos(np.pi / m))
    return np.where(spread > 0.0, np.tan(np.clip(inscribed - spread, -np.pi / 4, None)), mu)


def friction_cone_edges(face: Face, mu: float, m: int) -> np.ndarray:
    """Edges ``s_jl`` of the linearized friction cone on a face (eq. 1).

    Returns
    -------
    numpy.ndarray
        ``(m, 3)`` edge vectors, each with unit inward normal component.
    """
    t1, t2, n_in = tangent_basis(face)
    theta = 2.0 * np.pi * np.arange(m) / m
    return n_in + mu * (np.cos(theta)[:, None] * t1 + np.sin(theta)[:, None] * t2)


def _basis_rows(faces: Sequence[Face]) -> np.ndarray:
    """``(n, 3, 3)`` rows ``(t1, t2, n_in)``: :func:`tangent_basis` of each face, the same floats."""
    n_in = -np.array([f.normal for f in faces], dtype=float)
    edge = np.array([f.vertices[1] - f.vertices[0] for f in faces], dtype=float)
    # Row by row, the dot and the norm of tangent_basis (a vectorized sum rounds differently).
    t1 = edge - np.array([e @ n for e, n in zip(edge, n_in)])[:, None] * n_in
    t1 /= np.array([np.linalg.norm(t) for t in t1])[:, None]
    return np.stack([t1, np.cross(n_in, t1), n_in], axis=1)


def _cone_edges(frames: np.ndarray, mu: float, m: int) -> np.ndarray:
    """``(n, m, 3)``: :func:`friction_cone_edges` of each face of ``frames`` (:func:`_basis_rows`)."""
    t1, t2, n_in = frames[:, 0], frames[:, 1], frames[:, 2]
    theta = 2.0 * np.pi * np.arange(m) / m
    cos, sin = np.cos(theta)[None, :, None], np.sin(theta)[None, :, None]
    return n_in[:, None, :] + mu * (cos * t1[:, None, :] + sin * t2[:, None, :])


class ContactWrenchModel:
    """The primitive wrenches of a face set as an affine function of the points.

    Parameters
    ----------
    faces
        One face per finger.
    mu
        Friction coefficient.
    m
        Number of friction cone edges per finger.
    center
        Point about which torques are taken (the centre of mass).
    torque_scale
        ``lambda``: torques are multiplied by it (1.0 reproduces the paper).

    Notes
    -----
    With ``p_j = r_j - center`` the torque of edge ``s`` is
    ``lambda * p_j x s = T_jl @ p_j`` with ``T_jl = -lambda * skew(s)``;
    the force part is the constant ``s``.  Wrench ``i = j * m + l`` is the
    column of ``W`` in the paper's order (eq. 4).
    """

    def __init__(self, faces: Sequence[Face], mu: float, m: int, center: np.ndarray,
                 torque_scale: float) -> None:
        self.faces = tuple(faces)
        self.n_fingers = len(self.faces)
        self.m = int(m)
        self.mu = float(mu)
        self.center = np.asarray(center, dtype=float)
        self.torque_scale = float(torque_scale)
        self.frames = _basis_rows(self.faces)  # (n, 3, 3): rows t1, t2, n_in of each face (tangent_basis)
        self.edges = _cone_edges(self.frames, self.mu, self.m)  # (n, m, 3)
        s = self.edges.reshape(-1, 3)
        # T[i] maps the finger's point (relative to the centre) to wrench i's torque: -lambda skew(s_i).
        skews = np.zeros((len(s), 3, 3))
        skews[:, 0, 1], skews[:, 0, 2], skews[:, 1, 2] = -s[:, 2], s[:, 1], -s[:, 0]
        skews[:, 1, 0], skews[:, 2, 0], skews[:, 2, 1] = s[:, 2], -s[:, 1], s[:, 0]
        self.torque_maps = -self.torque_scale * skews  # (N, 3, 3)
        self.forces = s  # (N, 3)
        self.finger_of = np.repeat(np.arange(self.n_fingers), self.m)  # (N,)

    @property
    def n_wrenches(self) -> int:
        """``N = n * m``, the number of primitive wrenches."""
        return self.n_fingers * self.m

    def primitive_wrenches(self, points: np.ndarray) -> np.ndarray:
        """The wrench matrix ``W`` (eq. 4) as an ``(N, 6)`` array, one row per wrench.

        Parameters
        ----------
        points
            ``(n, 3)`` contact points in the mesh frame, in face order, or
            ``(S, n, 3)`` for ``S`` grasps at once (then ``(S, N, 6)``).
        """
        p = np.asarray(points, dtype=float) - self.center
        torques = np.einsum("iab,...ib->...ia", self.torque_maps, p[..., self.finger_of, :])
        return np.concatenate([np.broadcast_to(self.forces, torques.shape), torques], axis=-1)

    def centroid_map(self) -> tuple[np.ndarray, np.ndarray]:
        """The centroid ``P = A + B r`` of the primitive wrenches (Sec. 3.4).

        Returns
        -------
        A, B
            ``A`` of shape ``(6,)`` and ``B`` of shape ``(6, 3n)`` such that
            ``P = A + B @ r.ravel()`` for points ``r`` of shape ``(n, 3)``.
        """
        N = self.n_wrenches
        B = np.zeros((6, 3 * self.n_fingers))
        for j in range(self.n_fingers):
            B[3:, 3 * j:3 * j + 3] = self.torque_maps[j * self.m:(j + 1) * self.m].sum(axis=0) / N
        A = np.concatenate([self.forces.mean(axis=0), -B[3:] @ np.tile(self.center, self.n_fingers)])
        return A, B
