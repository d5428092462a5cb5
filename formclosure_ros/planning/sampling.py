"""Random contacts over the whole surface: which face sets the object itself says can hold it.

A curved object meshed with thousands of triangles has thousands of small faces, and its largest faces
may all lie on one flat base; ranking a few large faces then says nothing about the object.  Here the
contacts are drawn uniformly over the whole surface instead: each finger on a point drawn with
probability proportional to area over the contact regions of every face, the fingers on distinct faces
(and at least ``min_contact_distance`` apart; for a fingertip in a scene, each contact admissible), and
each draw's primitive wrenches go through Liu's
qualitative test (eqs. 5-8), after a screen against separating directions found by earlier draws
(a draw that some known direction ``d`` puts entirely on one side, ``d . w < 0`` for every wrench, is
not form closure: the screen only skips LPs the test would answer "outside").  The form-closure draws
name face sets, ranked by the best epsilon found on them.
"""

from __future__ import annotations

import math
import threading
import weakref
from dataclasses import dataclass

import numpy as np

from formclosure_ros.common.budget import Budget
from formclosure_ros.common.options import PlanOptions
from formclosure_ros.geometry.mesh import GraspObject
from formclosure_ros.geometry.polygons import points_on_triangles
from formclosure_ros.solver.closure import shared_test
from formclosure_ros.solver.quality import ferrari_canny_epsilon
from formclosure_ros.solver.wrenches import cone_edges_of_frames, edge_wrenches, tangent_frames

#: Separating directions kept for the screen.
_BANK_SIZE = 32
#: For a fingertip in a scene, objects of at most this many faces have the faces it can use counted before
#: sampling: no more face sets are wanted than they make.
_FEW_FACES = 64


@dataclass(frozen=True)
class SampledSet:
    """A face set on which a random draw was form closure: its faces, that draw's points and epsilon."""

    face_indices: tuple[int, ...]
    points: np.ndarray
    epsilon: float


@dataclass(frozen=True)
class Sampling:
    """What a sampling run found: face sets (best epsilon first) and the grasps drawn."""

    sets: tuple[SampledSet, ...]
    draws: int


class SurfaceSampler:
    """Uniform random grasps over every face of an object, as wrench sets (see the module docstring)."""

    def __init__(self, obj: GraspObject, options: PlanOptions) -> None:
        # over the whole faces; a fingertip in a scene (AdmissibleFaces) keeps the admissible draws only
        self.reach = getattr(obj.faces, "reach", None)
        geometry = surface_geometry(getattr(obj.faces, "base_object", obj))
        self.triangles, self.triangle_face, self.probability = geometry.triangles, geometry.face, geometry.p
        self.edges = cone_edges_of_frames(geometry.frames, options.friction_coefficient,
                                          options.cone_edges)                   # (F, m, 3)
        self.normals = np.asarray(obj.faces.normals)
        self.center = obj.center_of_mass
        self.torque_scale = options.torque_scale_for(obj.characteristic_length)
        self.min_distance = options.min_contact_distance * obj.characteristic_length

    def draw(self, rng: np.random.Generator, count: int, fingers: int) -> tuple[np.ndarray, np.ndarray]:
        """Up to ``count`` grasps of ``fingers`` contacts on distinct faces: ``(faces, points)``."""
        tri = rng.choice(len(self.triangles), size=(count, fingers), p=self.probability)
        faces = self.triangle_face[tri]
        points = points_on_triangles(self.triangles[tri], rng.random((count, fingers, 2)))
        sorted_faces = np.sort(faces, axis=1)
        keep = (np.diff(sorted_faces, axis=1) > 0).all(axis=1)
        if self.reach is not None and keep.any():
            normals = self.normals[faces[keep]]
            fine = self.reach.admissible(points[keep].reshape(-1, 3), normals.reshape(-1, 3))
            keep[keep] = fine.reshape(-1, fingers).all(axis=1)
        if self.min_distance > 0:
            gaps = np.linalg.norm(points[:, :, None] - points[:, None], axis=3)
            gaps[:, np.arange(fingers), np.arange(fingers)] = np.inf
            keep &= gaps.min(axis=(1, 2)) >= self.min_distance
        return faces[keep], points[keep]

    def wrenches(self, faces: np.ndarray, points: np.ndarray) -> np.ndarray:
        """``(S, n m, 6)`` primitive wrenches (eqs. 2-3) of ``S`` grasps, fingers in the given order."""
        return edge_wrenches(self.edges[faces], points, self.center, self.torque_scale)


def sample_face_sets(obj: GraspObject, fingers: int, options: PlanOptions, rng: np.random.Generator,
                     budget: Budget, max_draws: int = 20_000, wanted: int = 6, enough: int = 1500,
                     chunk: int = 250) -> Sampling:
    """Draw grasps over the whole surface until ``wanted`` face sets were form closure, or ``enough``
    draws found at least one, or ``max_draws`` draws were made, or ``budget`` expired: while nothing is
    found, the sampling goes on to the deadline."""
    sampler = SurfaceSampler(obj, options)
    if sampler.reach is not None and len(obj.faces) <= _FEW_FACES:   # no more face sets exist than
        wanted = min(wanted, math.comb(sum(obj.faces.usable(i) for i in range(len(obj.faces))), fingers))
    test = shared_test(options.boundary_tol)
    bank = np.zeros((6, 0))
    found: dict[tuple[int, ...], SampledSet] = {}
    draws = attempts = 0  # grasps tested; grasps drawn (with those on repeated faces or too close)
    while (attempts < max_draws and len(found) < wanted and not budget.expired()
           and not (found and draws >= enough)):
        faces, points = sampler.draw(rng, chunk, fingers)
        attempts += chunk
        for f, p, W in zip(faces, points, sampler.wrenches(faces, points)):
            draws += 1
            if bank.shape[1] and (W @ bank).max(axis=0).min() < 0.0:
                continue
            result = test(W)
            if result.form_closure:
                order = np.argsort(f)
                key = tuple(int(i) for i in f[order])
                epsilon = ferrari_canny_epsilon(W)
                if key not in found or epsilon > found[key].epsilon:
                    found[key] = SampledSet(key, p[order], epsilon)
                if len(found) >= wanted:
                    break
            elif (W @ result.direction).max() < 0.0:
                bank = np.column_stack([result.direction, bank])[:, :_BANK_SIZE]
            if budget.expired():
                break
    ranked = sorted(found.values(), key=lambda s: -s.epsilon)
    return Sampling(tuple(ranked), draws)


@dataclass(frozen=True)
class _Geometry:
    """What sampling needs of an object whatever the options: the contact regions as fan triangles (their
    face and their probability, by area) and the faces' tangent frames."""

    triangles: np.ndarray
    face: np.ndarray
    p: np.ndarray
    frames: np.ndarray


_GEOMETRY: "weakref.WeakKeyDictionary[GraspObject, _Geometry]" = weakref.WeakKeyDictionary()
_GEOMETRY_LOCK = threading.Lock()


def surface_geometry(obj: GraspObject) -> _Geometry:
    """The sampling geometry of an object, computed once per object (the node plans many times on one)."""
    with _GEOMETRY_LOCK:
        if obj in _GEOMETRY:
            return _GEOMETRY[obj]
    regions = [np.asarray(f.region_vertices, dtype=float) for f in obj.faces]
    counts = np.array([len(r) for r in regions])
    triangles, face = [], []
    for k in np.unique(counts):  # polygons of k corners together: k - 2 fan triangles each
        ids = np.flatnonzero(counts == k)
        v = np.stack([regions[i] for i in ids])                               # (faces, k, 3)
        fan = np.stack([np.repeat(v[:, :1], k - 2, axis=1), v[:, 1:-1], v[:, 2:]], axis=2)
        triangles.append(fan.reshape(-1, 3, 3))
        face.append(np.repeat(ids, k - 2))
    triangles, face = np.concatenate(triangles), np.concatenate(face)
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    geometry = _Geometry(triangles, face, area / area.sum(), tangent_frames(obj.faces))
    with _GEOMETRY_LOCK:
        _GEOMETRY[obj] = geometry
    return geometry
