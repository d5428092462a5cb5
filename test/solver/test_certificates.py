"""Infeasibility certificates (both sides of each threshold), and a planner with them off."""

import numpy as np
import trimesh

from formclosure_ros.common.options import PlanOptions
from formclosure_ros.common.outcomes import PlanStatus
from formclosure_ros.geometry.mesh import object_from_mesh
from formclosure_ros.planning.request import plan_grasp
from formclosure_ros.solver.certificates import infeasibility_reason
from formclosure_ros.solver.closure import QualitativeTest
from formclosure_ros.solver.planner import GraspPlanner, random_points_on_faces
from formclosure_ros.solver.wrenches import ContactWrenchModel


def pinwheel(r0=0.2, radius=1.0, length=1.0, thickness=0.02):
    """Three thin blades around the x axis, 120 degrees apart, starting r0 from the axis, held by a hub.

    The hub (a 7-sided prism whose inscribed radius is a little above r0) makes it one object: its
    union with the blades is what is grasped.
    """
    along_x = trimesh.transformations.rotation_matrix(np.pi / 2, (0, 1, 0))
    parts = [trimesh.creation.cylinder(1.2 * r0, length, sections=7, transform=along_x)]
    for k in range(3):
        blade = trimesh.creation.box(extents=(length, radius, thickness))
        blade.apply_translation((0, r0 + radius / 2, 0))
        blade.apply_transform(trimesh.transformations.rotation_matrix(2 * np.pi * k / 3, (1, 0, 0)))
        parts.append(blade)
    return object_from_mesh(trimesh.util.concatenate(parts))


def _face_with_normal(obj, normal):
    """The largest face with this outward normal."""
    normal = np.asarray(normal, dtype=float)
    return max((f for f in obj.faces if np.allclose(f.normal, normal, atol=1e-6)), key=lambda f: f.area).index


def _sampling_finds_form_closure(obj, faces, mu, samples=400, seed=0):
    model = ContactWrenchModel([obj.face(i) for i in faces], mu, 8, obj.center_of_mass, 1.0)
    rng = np.random.default_rng(seed)
    test = QualitativeTest()
    return any(test(model.primitive_wrenches(random_points_on_faces(model.faces, rng))).form_closure
               for _ in range(samples))


def test_force_certificate_on_both_sides_of_its_threshold(cube):
    # Faces +x, +y, +z: the inward normals all point into the negative octant; the force
    # parts can push along (1, 1, 1) only if a cone edge can, i.e. mu * sqrt(2) > 1 with
    # 8 edges (an edge at 45 degrees): the threshold is mu = 0.7071.
    below = plan_grasp(cube, [0, 1, 2], PlanOptions(friction_coefficient=0.70))
    assert below.status is PlanStatus.INFEASIBLE and below.iterations == 0
    assert "force" in below.message
    assert not _sampling_finds_form_closure(cube, [0, 1, 2], 0.70)
    above = plan_grasp(cube, [0, 1, 2], PlanOptions(friction_coefficient=0.72, max_restarts=4))
    assert above.status is PlanStatus.FORM_CLOSURE  # a grasp exists, and it was not refused


def test_torque_certificate_on_both_sides():
    obj = pinwheel()
    # The blade faces of one rotational sense: every contact's torque about the x axis has
    # the same sign, for any point and any friction, so the pure torque -x is unresisted.
    same_sense = [_face_with_normal(obj, n) for n in [(0, 0, 1), (0, -0.8660254, -0.5), (0, 0.8660254, -0.5)]]
    model = ContactWrenchModel([obj.face(i) for i in same_sense], 1.0, 8, obj.center_of_mass, 1.0)
    reason = infeasibility_reason(model)
    assert reason is not None and "torque" in reason
    assert not _sampling_finds_form_closure(obj, same_sense, 1.0)
    result = plan_grasp(obj, same_sense, PlanOptions(friction_coefficient=1.0))
    assert result.status is PlanStatus.INFEASIBLE and result.iterations == 0
    # Turn one blade's face around: no certificate, and the search finds a grasp.
    mixed = same_sense[:2] + [_face_with_normal(obj, (0, -0.8660254, 0.5))]
    model = ContactWrenchModel([obj.face(i) for i in mixed], 1.0, 8, obj.center_of_mass, 1.0)
    assert infeasibility_reason(model) is None
    found = plan_grasp(obj, mixed, PlanOptions(friction_coefficient=1.0, max_restarts=10))
    assert found.status is PlanStatus.FORM_CLOSURE


def test_wrench_certificate_on_both_sides():
    """Forces and torques each span, but the corner wrenches together do not, at mu 0.6."""
    obj = object_from_mesh(trimesh.convex.convex_hull(np.random.default_rng(0).normal(size=(10, 3))))
    faces = [0, 2, 7]
    model = ContactWrenchModel([obj.face(i) for i in faces], 0.6, 8, obj.center_of_mass, 1.0)
    reason = infeasibility_reason(model)
    assert reason is not None and "R^6" in reason
    assert not _sampling_finds_form_closure(obj, faces, 0.6)
    assert plan_grasp(obj, faces, PlanOptions(friction_coefficient=0.6)).status is PlanStatus.INFEASIBLE
    above = plan_grasp(obj, faces, PlanOptions(friction_coefficient=0.8, max_restarts=10))
    assert above.status is PlanStatus.FORM_CLOSURE


def test_certificates_never_refuse_a_grasp_that_exists():
    """Over random polyhedra: whenever sampling finds form closure, no certificate fired."""
    rng = np.random.default_rng(3)
    checked = 0
    for trial in range(12):
        obj = object_from_mesh(trimesh.convex.convex_hull(rng.normal(size=(10, 3))))
        for _ in range(6):
            faces = list(rng.choice(len(obj.faces), size=3, replace=False))
            mu = float(rng.choice([0.3, 0.6, 1.0]))
            model = ContactWrenchModel([obj.face(i) for i in faces], mu, 8, obj.center_of_mass, 1.0)
            if infeasibility_reason(model) is not None:
                assert not _sampling_finds_form_closure(obj, faces, mu, samples=150, seed=trial)
                checked += 1
    assert checked >= 5


def test_planner_with_certificates_off_still_searches(cube):
    options = PlanOptions(friction_coefficient=0.5, certificates=False, max_iterations=10)
    planner = GraspPlanner(cube, [0, 1, 2], options)
    result = planner.plan()
    assert result.status is PlanStatus.NOT_FOUND and result.history
