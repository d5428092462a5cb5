"""Independent checks of a claimed grasp: what the tests, the benchmarks and the grasp catalogue verify a
grasp with (the planner never calls them).

* closure: the wrenches are rebuilt from the returned points and checked with the margin LP of
  :func:`formclosure_ros.solver.closure.positive_combination_margin` (another formulation, through SciPy),
  with the rank of ``W - mean`` computed here;
* the contacts are on the outer surface: a point just outside each contact (along its face's outward
  normal, from a point moved a thousandth of the way into the contact region, so that a contact on
  an edge of its face is probed on that face) has winding number 0 with respect to the object's closed
  surface and one just inside has 1, by Van Oosterom and Strackee's solid angle formula, independent of
  the face extraction and of trimesh's ray tests; an open surface bounds no solid and its winding number
  is fractional: there a point counts as outside below 1/2;
* the same against the triangles of the file itself (``original``: a convex decomposition's pieces, a
  shell saved twice), so that the object model cannot vouch for itself: the winding number of the file's
  closed pieces counts the pieces around a point, 0 just outside a true contact and at least 1 just inside;
* no two contacts are closer than the options' ``min_contact_distance``;
* with a fingertip body or a scene (:func:`fingertip_problems`): the fingertip's sphere grown by the
  clearance holds no point of the object, its approach swept in steps of an eighth of its radius meets
  neither the object (distances by trimesh's closest points, not the planner's libigl tree) nor the
  scene, and no contact is on a support;
* robust to the normal (:func:`normal_problems`): the grasp stays form closure when a contact near an edge
  meets the normal of a triangle beside it instead of its face's.
"""

from __future__ import annotations

import numpy as np
import trimesh

from formclosure_ros.common.options import PlanOptions
from formclosure_ros.common.result import PlanResult
from formclosure_ros.geometry.mesh import GraspObject
from formclosure_ros.solver.closure import positive_combination_margin
from formclosure_ros.solver.wrenches import ContactWrenchModel

#: How far off the surface the inside/outside probes are, relative to the characteristic length.
PROBE = 1e-4


#: Point-triangle pairs per block of :func:`winding_number` (bounds its memory to about 100 MB).
_PAIRS_PER_BLOCK = 400_000


def winding_number(vertices: np.ndarray, triangles: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Generalized winding number of a triangle surface at ``points`` (closed: 1 inside, 0 outside)."""
    p = np.asarray(points, dtype=float)[:, None]
    vertices, triangles = np.asarray(vertices, dtype=float), np.asarray(triangles)
    block = max(1, _PAIRS_PER_BLOCK // max(1, len(p)))
    total = np.zeros(len(p))
    for start in range(0, len(triangles), block):
        part = triangles[start:start + block]
        a, b, c = (vertices[part[:, k]][None] - p for k in range(3))
        la, lb, lc = (np.linalg.norm(v, axis=2) for v in (a, b, c))
        det = np.einsum("pti,pti->pt", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("pti,pti->pt", a, b) * lc + np.einsum("pti,pti->pt", b, c) * la
               + np.einsum("pti,pti->pt", c, a) * lb)
        total += (2.0 * np.arctan2(det, den)).sum(axis=1)
    return total / (4.0 * np.pi)


def grasp_problems(obj: GraspObject, result: PlanResult, options: PlanOptions,
                   original: tuple[np.ndarray, np.ndarray] | None = None) -> list[str]:
    """What is wrong with a claimed form-closure grasp (empty: nothing found).

    ``original`` is ``(vertices, triangles)`` of the file as it was read, closed pieces wound outward.
    """
    if not result.success:
        return []
    return contact_problems(obj, result.face_indices, result.contact_points, result.torque_scale, options,
                            original)


def contact_problems(obj: GraspObject, face_indices, contact_points, torque_scale: float,
                     options: PlanOptions,
                     original: tuple[np.ndarray, np.ndarray] | None = None) -> list[str]:
    """What is wrong with contacts ``contact_points`` on faces ``face_indices`` claimed form closure
    (empty: nothing found); see :func:`grasp_problems`."""
    problems = []
    points = np.asarray(contact_points, dtype=float)
    faces = [obj.face(int(i)) for i in face_indices]
    model = ContactWrenchModel(faces, options.friction_coefficient, options.cone_edges, obj.center_of_mass,
                               torque_scale)
    if not _closed(model.primitive_wrenches(points)):
        problems.append("not form closure by the margin LP")
    step = PROBE * obj.characteristic_length
    normals = np.array([f.normal for f in faces])
    centres = np.array([np.mean(f.region_vertices, axis=0) for f in faces])
    probed = points + 1e-3 * (centres - points)
    V, T = np.asarray(obj.mesh.vertices), np.asarray(obj.mesh.faces)
    # closed: watertight, or a winding solid's boundary whose closure was verified (its exact centre of mass)
    closed = obj.report is not None and (obj.report.watertight
                                         or obj.center_of_mass_source == "winding solid")
    outside = np.abs(winding_number(V, T, probed + step * normals)).max()
    if outside > (1e-6 if closed else 0.5):
        problems.append(f"a contact is inside the solid (winding number {outside:.3g} just outside)")
    if closed:
        inside = winding_number(V, T, probed - step * normals)
        if np.abs(inside - 1.0).max() > 1e-6:
            problems.append("a contact is not on the solid's surface (winding number just inside is not 1)")
    if original is not None:
        out = np.abs(winding_number(*original, probed + step * normals)).max()
        inside = winding_number(*original, probed - step * normals).min()
        if out > 0.5 or inside < 0.5:
            problems.append(f"off the file's own surface: winding numbers {out:.3g} just outside, "
                            f"{inside:.3g} just inside a contact")
    gaps = np.linalg.norm(points[:, None] - points[None], axis=2)[np.triu_indices(len(points), 1)]
    if gaps.min() < options.min_contact_distance * obj.characteristic_length:
        problems.append(f"two contacts {gaps.min():.3g} apart, below min_contact_distance")
    return problems


def fingertip_problems(obj: GraspObject, face_indices, contact_points, options: PlanOptions, scene=None,
                       support_clearance: float = 0.0) -> list[str]:
    """What is wrong with contacts for a fingertip of ``options.fingertip_radius`` coming in along
    ``options.approach_distance`` with ``options.min_clearance`` in ``scene`` (a
    :class:`~formclosure_ros.scene.model.Scene` or None); empty: nothing found.

    The sphere of radius ``R = r + c`` centred at ``p + R n`` must hold no point of the object (it
    touches the contact: allowed within ``1e-6`` of the size), nor, swept to ``p + (R + a) n`` with a
    radius of at least ``a / 128``, of the object (a centre inside it counts) or the scene's obstacles;
    each contact is at least ``support_clearance`` above every support."""
    import trimesh
    points = np.asarray(contact_points, dtype=float).reshape(-1, 3)
    normals = np.array([obj.face(int(i)).normal for i in face_indices])
    R = options.fingertip_radius + options.min_clearance
    a = options.approach_distance
    S = max(R, a / 128)   # the approach's sphere: at least a / 128, as the planner checks it
    spacing = max(S / 8, 1e-6 * obj.characteristic_length)
    steps = np.linspace(0.0, a, max(2, int(np.ceil(a / spacing)) + 1)) if a > 0 else np.zeros(1)
    centres = points[:, None] + (R + steps[None, :, None]) * normals[:, None]      # (n, s, 3)
    query = trimesh.proximity.ProximityQuery(obj.mesh)
    _, distance, _ = query.on_surface(centres.reshape(-1, 3))
    # a centre inside the object (winding number above 1/2, by this module's own formula) is 'in' it
    inside = winding_number(np.asarray(obj.mesh.vertices), np.asarray(obj.mesh.faces), centres.reshape(-1, 3))
    distance = np.where(inside > 0.5, -1.0, 1.0) * np.asarray(distance)
    distance = distance.reshape(len(points), len(steps))
    radius = np.minimum(S, R + steps)   # R at the contact, growing to the approach's sphere
    tolerance = 1e-6 * obj.characteristic_length
    problems = []
    for k, row in enumerate(distance):
        if row[0] < R - tolerance:
            problems.append(f"finger {k}: its fingertip enters the object ({R - row[0]:.3g} deep)")
        elif (row < radius - tolerance).any():
            where = steps[np.argmax(row < radius - tolerance)]
            problems.append(f"finger {k}: its approach meets the object {where:.3g} out")
    if scene is not None and not scene.empty:
        inside = scene.distance(centres.reshape(-1, 3)).reshape(len(points), len(steps)) < radius - tolerance
        for k in np.flatnonzero(inside.any(axis=1)):
            problems.append(f"finger {k}: its fingertip or approach meets the scene")
        heights = scene.support_distance(points)
        for k in np.flatnonzero(heights < support_clearance - tolerance):
            problems.append(f"finger {k}: its contact is {heights[k]:.3g} above a support")
    return problems


def normal_problems(obj: GraspObject, face_indices, contact_points, options: PlanOptions) -> list[str]:
    """Contacts whose grasp is not form closure under another normal a fingertip may meet there.

    For each contact, every triangle of the object's surface within ``edge_margin`` (times the
    characteristic length; at least ``1e-6`` of it, so that a contact on an edge or vertex always counts)
    whose normal differs from the face's gives another normal; the contact's ``m``-edge cone is rebuilt
    about it (its own tangent frame, by trimesh's closest points over every triangle, not the planner's
    R-tree) and the grasp checked by the margin LP, one contact at a time and with every contact at its
    most tilted normal at once.
    """
    points = np.asarray(contact_points, dtype=float)
    faces = [obj.face(int(i)) for i in face_indices]
    model = ContactWrenchModel(faces, options.friction_coefficient, options.cone_edges, obj.center_of_mass,
                               options.torque_scale_for(obj.characteristic_length))
    W = model.primitive_wrenches(points).reshape(len(faces), options.cone_edges, 6)
    radius = max(options.edge_margin, 1e-6) * obj.characteristic_length
    triangles = np.asarray(obj.mesh.triangles, dtype=float)
    normals = np.asarray(obj.mesh.face_normals, dtype=float)
    problems, tilted = [], W.copy()
    for i, (face, p) in enumerate(zip(faces, points)):
        near = trimesh.triangles.closest_point(triangles, np.repeat(p[None], len(triangles), axis=0))
        others = normals[np.linalg.norm(near - p, axis=1) <= radius]
        if not (obj.report is not None and obj.report.watertight):      # an open surface's either side
            others = others * np.where(others @ face.normal < 0.0, -1.0, 1.0)[:, None]
        others = others[others @ face.normal < 1.0 - 1e-12]
        worst = None
        for normal in others:
            wrenches = _cone_wrenches(normal, p, options, model)
            if not _closed(np.concatenate([np.delete(W, i, axis=0).reshape(-1, 6), wrenches])):
                problems.append(f"contact {i} is not form closure under an adjacent normal "
                                f"{np.degrees(np.arccos(np.clip(normal @ face.normal, -1, 1))):.3g} deg "
                                "from its face's")
                break
            if worst is None or normal @ face.normal < worst @ face.normal:
                worst = normal
        if worst is not None:
            tilted[i] = _cone_wrenches(worst, p, options, model)
    if not problems and not _closed(tilted.reshape(-1, 6)):
        problems.append("not form closure with every contact at its most tilted adjacent normal")
    return problems


def _cone_wrenches(normal: np.ndarray, point: np.ndarray, options: PlanOptions,
                   model: ContactWrenchModel) -> np.ndarray:
    """``(m, 6)`` the primitive wrenches of an ``m``-edge cone about the outward ``normal`` at ``point``."""
    n_in = -normal / np.linalg.norm(normal)
    t1 = np.cross(n_in, [1.0, 0.0, 0.0] if abs(n_in[0]) < 0.9 else [0.0, 1.0, 0.0])
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(n_in, t1)
    theta = 2.0 * np.pi * np.arange(options.cone_edges) / options.cone_edges
    s = n_in + options.friction_coefficient * (np.cos(theta)[:, None] * t1 + np.sin(theta)[:, None] * t2)
    return np.hstack([s, model.torque_scale * np.cross(point - model.center, s)])


def _closed(W: np.ndarray) -> bool:
    singular = np.linalg.svd(W - W.mean(axis=0), compute_uv=False)
    return bool(singular[-1] > 1e-9 * singular[0] and positive_combination_margin(W) > 0)
