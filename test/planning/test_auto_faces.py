"""Automatic faces over the whole surface: a curved object whose largest faces all lie on its base."""

import numpy as np
import pytest
import trimesh

from formclosure_ros.common.options import PlanOptions
from formclosure_ros.geometry.mesh import object_from_mesh
from formclosure_ros.planning.auto_faces import plan_automatic_faces, rank_face_sets
from formclosure_ros.planning.request import plan_grasp
from formclosure_ros.solver.certificates import infeasibility_reason
from formclosure_ros.solver.closure import positive_combination_margin
from formclosure_ros.solver.wrenches import ContactWrenchModel


@pytest.fixture(scope='module')
def dome():
    """A dome of 1280 triangles on a base creased by 0.17 degrees into 32 faces, the largest of all."""
    t = np.linspace(0, np.pi / 2, 21)
    profile = np.vstack([[0, -0.003], [1.0, 0.0], np.column_stack([np.cos(t[1:]), np.sin(t[1:])])])
    profile[-1, 0] = 0.0
    return object_from_mesh(trimesh.creation.revolve(profile, sections=32))


def test_the_largest_faces_alone_say_nothing_of_the_dome(dome, fingers=4):
    largest = sorted(dome.faces, key=lambda f: -f.area)[:12]
    assert all(f.normal[2] < -0.99 for f in largest)   # all on the base
    options = PlanOptions(friction_coefficient=0.5)
    L = dome.characteristic_length
    for face_set in rank_face_sets(dome, fingers)[:20]:
        model = ContactWrenchModel([dome.face(i) for i in face_set], 0.5, 8, dome.center_of_mass,
                                   options.torque_scale_for(L))
        assert infeasibility_reason(model) is not None  # every such set pushes the same way


@pytest.mark.parametrize('fingers, mu', [(3, 0.5), (4, 0.5), (4, 1.0), (5, 1.0)])
def test_the_whole_surface_gives_a_grasp_on_the_dome(dome, fingers, mu):
    options = PlanOptions(friction_coefficient=mu, finger_count=fingers)
    result = plan_automatic_faces(dome, options=options)
    assert result.success, result.message
    assert len(set(result.face_indices)) == fingers
    assert any(dome.face(i).normal[2] > 0 for i in result.face_indices)  # not only the base
    # Independent check: the margin LP on wrenches rebuilt from the returned points.
    model = ContactWrenchModel([dome.face(i) for i in result.face_indices], mu, 8, dome.center_of_mass,
                               result.torque_scale)
    assert positive_combination_margin(model.primitive_wrenches(result.contact_points)) > 0
    gaps = np.linalg.norm(result.contact_points[:, None] - result.contact_points[None], axis=2)
    least = options.min_contact_distance * dome.characteristic_length
    assert gaps[np.triu_indices(fingers, 1)].min() >= least


def test_as_many_fingers_as_faces(cube):
    """Six fingers on the cube's six faces: most random draws repeat a face, some chunks keep none."""
    result = plan_grasp(cube, None, PlanOptions(finger_count=6))
    assert result.success and sorted(result.face_indices) == [0, 1, 2, 3, 4, 5], result.message
