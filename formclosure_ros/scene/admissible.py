"""The object as a fingertip in a scene sees it: each face's contact region cut to its admissible part.

Planning respects the scene by planning on these regions, not by filtering grasps afterwards: the
sampling over the surface keeps admissible contacts only (each drawn contact is checked exactly), the
automatic choice skips faces with nothing admissible, and the paper's search keeps each contact inside
its face's admissible region (constraint (13)).  A face's region is cut when the planner first asks for
the face (a curved mesh has thousands of faces; a plan looks at a few dozen), and stays convex:

* **planes** (supports and the scene's planes) cut it exactly, by half-planes: the swept sphere of
  :mod:`formclosure_ros.scene.fingertip` (centre ``p + (R + t) n``, radius ``min(S, R + t)``) stays
  above a plane ``N . x + d = 0`` iff ``N . p + d >= S - S N . n`` and ``>= S - (R + a) N . n`` (the
  margin is convex in ``t``: least at ``t = S - R`` or ``t = a``), and a contact is at least the
  support clearance above a support: each a half-plane of the face;
* **everything else** (the object itself: concave corners, rims, handles in the way; the scene's
  primitives and meshes) is probed at a grid of points of the region (spaced about ``R / 2``, at most
  :data:`GRID` per side, and its corners and centre): a region whose probes all pass is kept, one whose
  probes all fail is left out, and one partly admissible is cut by a half-plane half-way between each
  failed probe and the passed probe farthest from the failed ones, so that every probe kept passes.

The cuts are at the probes' resolution: the grasps found are checked again at their contacts, and a
grasp that fails there is not returned.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from formclosure_ros.geometry.faces import Face, frozen_array
from formclosure_ros.geometry.mesh import GraspObject
from formclosure_ros.geometry.polygons import halfspaces, points_on_triangles
from formclosure_ros.scene.fingertip import Fingertip, Reach
from formclosure_ros.scene.model import Plane, Scene

__all__ = ["GRID", "SHARE_SAMPLES", "AdmissibleFaces", "admissible_object", "admissible_share"]

#: Most probes per side of a region's grid.
GRID = 7
#: Random points over the surface by which :func:`admissible_share` estimates the admissible share.
SHARE_SAMPLES = 2000
#: Regions smaller than this fraction of the face's area are left out (nothing a fingertip can aim at).
_SLIVER = 1e-6


class AdmissibleFaces(Sequence):
    """The faces of an object with their contact regions cut to what a fingertip can take.

    The interface of :class:`~formclosure_ros.geometry.faces.FaceList` (indices, and the per-face arrays
    of the whole faces), each face's region cut when the face is first asked for, and
    :meth:`usable`: whether a face has an admissible part at all (one without keeps its whole region,
    and must not be planned on).

    Parameters
    ----------
    obj
        The object (its faces are the uncut ones).
    reach
        The fingertip in the scene.
    spacing
        The probes' spacing scale (about ``R``).
    """

    def __init__(self, obj: GraspObject, reach: Reach, spacing: float) -> None:
        self.base_object, self.reach, self._spacing = obj, reach, spacing
        self._base = obj.faces
        self._planes = _plane_cuts(reach)
        self._regions: dict[int, np.ndarray | None] = {}
        self._faces: dict[int, Face] = {}
        base = self._base
        self.normals, self.offsets, self.centroids = base.normals, base.offsets, base.centroids
        self.areas, self.region_vertex_counts = self._base.areas, self._base.region_vertex_counts

    def __len__(self) -> int:
        return len(self._base)

    def __getitem__(self, key):
        if isinstance(key, slice):
            return tuple(self[i] for i in range(*key.indices(len(self))))
        face = self._base[key]
        if face.index not in self._faces:
            region = self.region(face.index)
            if region is None or region is face.region_vertices:
                self._faces[face.index] = face
            else:
                rows, bounds = halfspaces(region, face.normal)
                self._faces[face.index] = dataclasses.replace(
                    face, region_vertices=frozen_array(region), inequality_matrix=frozen_array(rows),
                    inequality_offsets=frozen_array(bounds))
        return self._faces[face.index]

    def __iter__(self):
        return (self[i] for i in range(len(self)))

    def __repr__(self) -> str:
        return f"AdmissibleFaces({len(self)} faces, {len(self._regions)} cut so far)"

    def usable(self, index: int) -> bool:
        """Whether face ``index`` (an index of the object's faces) has an admissible part."""
        return 0 <= index < len(self) and self.region(int(index)) is not None

    def takes(self, face_indices, points) -> bool:
        """Whether the fingertip can take every one of the contacts ``points`` (``(n, 3)``) on the faces
        ``face_indices`` (checked at the points themselves, not by the cut regions)."""
        normals = np.asarray(self.normals)[[int(i) for i in face_indices]]
        return bool(self.reach.admissible(points, normals).all())

    def region(self, index: int) -> np.ndarray | None:
        """The admissible part of face ``index``'s contact region (``(k, 3)``; the face's own array when
        it is all admissible), or None."""
        if index not in self._regions:
            self.prepare([index])
        return self._regions[index]

    def prepare(self, indices) -> None:
        """Cut the regions of the faces ``indices`` now, together (one probing of them all)."""
        faces = [self._base[int(i)] for i in dict.fromkeys(indices) if int(i) not in self._regions]
        clipped, grids = [], []
        for face in faces:
            region = np.asarray(face.region_vertices, dtype=float)
            for N, bound in self._planes:
                region = _clipped(region, face.normal, N, bound(face.normal))
                if region is None:
                    break
            clipped.append(region)
            grids.append(None if region is None else
                         _grids(region[None], face.normal[None], self._spacing)[0])
        probed = [g for g in grids if g is not None]
        if probed:
            normals = np.concatenate([np.repeat(f.normal[None], len(g), axis=0)
                                      for f, g in zip(faces, grids) if g is not None])
            passed = self.reach.admissible(np.concatenate(probed), normals)
        start = 0
        for face, region, probes in zip(faces, clipped, grids):
            if region is not None:
                ok = passed[start:start + len(probes)]
                start += len(probes)
                whole = region
                if not ok.all():
                    region = _separated(region, face.normal, probes, ok) if ok.any() else None
                if region is not None and _area(region, face.normal) < _SLIVER * face.area:
                    region = None
                elif region is whole and len(region) == len(face.region_vertices) and \
                        np.array_equal(region, face.region_vertices):
                    region = face.region_vertices
            self._regions[face.index] = region


def admissible_object(obj: GraspObject, fingertip: Fingertip, scene: Scene | None) -> GraspObject:
    """``obj`` with :class:`AdmissibleFaces` for ``fingertip`` in ``scene`` (the same mesh, centre of mass
    and size: the answers' face indices are the object's)."""
    reach = Reach.of(obj, fingertip, scene)
    spacing = max(fingertip.reach, 1e-3 * obj.characteristic_length)
    return dataclasses.replace(obj, faces=AdmissibleFaces(obj, reach, spacing))


def admissible_share(view: GraspObject, rng: np.random.Generator, samples: int = SHARE_SAMPLES) -> float:
    """The share of the surface a fingertip can take, estimated from ``samples`` points drawn uniformly
    by area over the object's triangles (each with its triangle's normal): within about
    ``1 / sqrt(samples)``."""
    mesh = view.mesh
    area = np.asarray(mesh.area_faces, dtype=float)
    rows = rng.choice(len(area), size=samples, p=area / area.sum())
    points = points_on_triangles(np.asarray(mesh.triangles)[rows], rng.random((samples, 2)))
    return float(view.faces.reach.admissible(points, np.asarray(mesh.face_normals)[rows]).mean())


def _plane_cuts(reach: Reach) -> list:
    """``(N, bound(n))`` per plane of the reach's scene: a contact ``p`` on a face of normal ``n`` is
    admissible for that plane only if ``N . p >= bound(n)``."""
    scene = reach.scene
    if scene is None:   # (Reach keeps no empty scene)
        return []
    R, a, S = reach.fingertip.reach, reach.fingertip.approach, reach.swept_reach
    cuts = []

    def swept(plane: Plane, floor: float):
        def bound(n):   # n: (f, 3) face normals; the centre p + (R + t) n, the radius min(S, R + t)
            along = n @ plane.normal   # convex in t: the least margin at t = S - R or t = a
            return np.maximum(np.maximum(S - S * along, S - (R + a) * along), floor) - plane.offset
        return bound

    for plane in scene.supports:
        cuts.append((plane.normal, swept(plane, reach.support_clearance)))
    for plane in (p for o in scene.objects for p in o.planes):
        cuts.append((plane.normal, swept(plane, 0.0)))
    return cuts


def _clipped(region: np.ndarray, normal: np.ndarray, N: np.ndarray, bound: float) -> np.ndarray | None:
    """The convex polygon ``(k, 3)`` where ``N . x >= bound``, or None if nothing of it (beyond a
    sliver) is."""
    s = region @ N - bound
    scale = max(float(np.ptp(region, axis=0).max()), np.finfo(float).tiny)
    tol = 1e-12 * scale
    if s.min() >= -tol:
        return region
    if s.max() <= tol:
        return None
    out = []
    for k in range(len(region)):
        p, q, sp, sq = region[k], region[(k + 1) % len(region)], s[k], s[(k + 1) % len(region)]
        if sp >= -tol:
            out.append(p)
        if (sp > tol and sq < -tol) or (sp < -tol and sq > tol):
            out.append(p + sp / (sp - sq) * (q - p))
    out = np.array(out)
    if len(out) < 3 or _area(out, normal) <= tol * scale:
        return None
    return out


def _grids(regions: np.ndarray, normals: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Probes of ``(f, k, 3)`` convex regions (normals ``(f, 3)``): each one's corners pulled 1% in, its
    centre, and the points of a grid of about ``spacing / 2`` (at most :data:`GRID` per side) inside it;
    ``(p, 3)`` points and the row of the region of each."""
    f, k = regions.shape[:2]
    centre = regions.mean(axis=1)
    axis = np.zeros((f, 3))
    axis[np.arange(f), np.argmin(np.abs(normals), axis=1)] = 1.0
    u = np.cross(normals, axis)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(normals, u)
    offsets = regions - centre[:, None]
    flat = np.stack([np.einsum("fkd,fd->fk", offsets, u), np.einsum("fkd,fd->fk", offsets, v)], axis=2)
    low, high = flat.min(axis=1), flat.max(axis=1)                                # (f, 2)
    sides = np.clip(np.ceil((high - low) / (spacing / 2)).astype(int), 1, GRID)  # (f, 2)
    steps = np.arange(GRID) + 0.5
    x = low[:, :1] + steps[None] * ((high - low)[:, :1] / sides[:, :1])          # (f, GRID)
    y = low[:, 1:] + steps[None] * ((high - low)[:, 1:] / sides[:, 1:])
    xy = np.stack(np.broadcast_arrays(x[:, :, None], y[:, None, :]), axis=-1).reshape(f, -1, 2)
    used = ((np.arange(GRID)[None, :, None] < sides[:, None, :1]) &
            (np.arange(GRID)[None, None, :] < sides[:, None, 1:])).reshape(f, -1)
    for e in range(k):   # counter-clockwise: inside is left of every edge
        a, b = flat[:, e], flat[:, (e + 1) % k]
        used &= ((b[:, None, 0] - a[:, None, 0]) * (xy[..., 1] - a[:, None, 1])
                 - (b[:, None, 1] - a[:, None, 1]) * (xy[..., 0] - a[:, None, 0])) >= 0
    grid = centre[:, None] + xy[..., :1] * u[:, None] + xy[..., 1:] * v[:, None]   # (f, GRID^2, 3)
    fixed = np.concatenate([centre[:, None], centre[:, None] + 0.99 * offsets], axis=1)  # (f, k + 1, 3)
    points = np.concatenate([fixed.reshape(-1, 3), grid[used]])
    owner = np.concatenate([np.repeat(np.arange(f), k + 1), np.nonzero(used)[0]])
    return points, owner


def _separated(region: np.ndarray, normal: np.ndarray, probes: np.ndarray,
               ok: np.ndarray) -> np.ndarray | None:
    """The region cut, by a half-plane half-way between each failed probe and the passed probe farthest
    from every failed one, so that no failed probe is in it."""
    passed, failed = probes[ok], probes[~ok]
    gaps = np.linalg.norm(passed[:, None] - failed[None], axis=2).min(axis=1)
    anchor = passed[int(np.argmax(gaps))]
    for s in failed:
        direction = anchor - s
        length = float(np.linalg.norm(direction))
        if length == 0:
            return None
        direction /= length
        region = _clipped(region, normal, direction, direction @ (s + anchor) / 2)
        if region is None:
            return None
    return region


def _area(polygon: np.ndarray, normal: np.ndarray) -> float:
    """Area of a planar polygon ``(k, 3)``, counter-clockwise about ``normal``."""
    return 0.5 * float(np.cross(polygon, np.roll(polygon, -1, axis=0)).sum(axis=0) @ normal)
