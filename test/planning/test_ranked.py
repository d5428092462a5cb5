"""Ranked grasps (``max_grasps``) and the fingertip radius: distinct, ranked, each verified independently."""

import dataclasses
import itertools
import pathlib

import numpy as np
import pytest

from formclosure_ros.common.budget import Budget
from formclosure_ros.common.options import PlanOptions
from formclosure_ros.geometry.mesh import load_object
from formclosure_ros.planning.ranked import distinct
from formclosure_ros.planning.request import plan_grasp
from formclosure_ros.solver.verification import grasp_problems

MESHES = pathlib.Path(__file__).resolve().parents[1] / 'meshes'


def _check_ranked(obj, result, options, wanted):
    assert result.success, result.message
    grasps = result.grasps
    assert 1 <= len(grasps) <= wanted
    epsilons = [g.epsilon for g in grasps]
    assert epsilons == sorted(epsilons, reverse=True) and min(epsilons) > 0
    # the top-level fields are the best grasp's
    best = grasps[0]
    assert best.face_indices == result.face_indices and best.epsilon == result.epsilon
    np.testing.assert_array_equal(best.contact_points, result.contact_points)
    limit = options.min_contact_distance * obj.characteristic_length
    for a, b in itertools.combinations(grasps, 2):
        assert distinct(a, b, limit), (a.face_indices, b.face_indices)
    for grasp in grasps:  # each one is form closure on the object's surface, by the independent checks
        claimed = dataclasses.replace(result, face_indices=grasp.face_indices,
                                      contact_points=grasp.contact_points)
        assert grasp_problems(obj, claimed, options) == [], grasp.face_indices
    return grasps


@pytest.mark.parametrize('mesh, wanted', [('torus_coacd.obj', 4), ('bracket_coacd.stl', 3)])
def test_automatic_faces_give_distinct_ranked_verified_grasps(mesh, wanted):
    obj = load_object(MESHES / mesh)
    options = PlanOptions(max_grasps=wanted, max_planning_time=20.0, ascent_patience=4)
    grasps = _check_ranked(obj, plan_grasp(obj, options=options), options, wanted)
    assert len(grasps) == wanted  # these objects have many form-closure face sets


def test_given_faces_give_grasps_whose_contacts_differ(cube, paper_faces):
    options = PlanOptions(max_grasps=4)
    result = plan_grasp(cube, paper_faces, options)
    grasps = _check_ranked(cube, result, options, 4)
    assert len(grasps) == 4 and all(g.face_indices == tuple(paper_faces) for g in grasps)
    assert '4 of 4 grasps asked' in result.message
    # the first is the plan's own grasp from eq. (14): the paper's symmetric one
    np.testing.assert_allclose(grasps[0].contact_points, [(2, 0, 0), (0, 2, 0), (0, 0, 2), (0, -2, 0)],
                               atol=1e-6)


def test_one_grasp_asked_is_the_grasp_of_the_result(cube, paper_faces):
    result = plan_grasp(cube, paper_faces)
    assert len(result.grasps) == 1 and result.grasps[0].epsilon == result.epsilon
    assert 'grasps asked' not in result.message
    failed = plan_grasp(cube, paper_faces, PlanOptions(max_iterations=0, max_restarts=0,
                                                       max_grasps=3, friction_coefficient=0.01),
                        initial_points=[(2, 1.9, -1.8), (-1.9, 2, -1.8), (1.5, 1.8, 2), (1.9, -2, 1.9)])
    assert not failed.success and failed.grasps == ()


def test_a_fingertip_of_radius_r_has_its_centre_r_out_along_the_normal(cube, paper_faces):
    plain = plan_grasp(cube, paper_faces)
    round_tip = plan_grasp(cube, paper_faces, PlanOptions(fingertip_radius=0.25))
    np.testing.assert_array_equal(round_tip.contact_points, plain.contact_points)  # closure: the contacts
    assert round_tip.epsilon == plain.epsilon
    for face, contact, pose in zip(paper_faces, round_tip.contact_points, round_tip.fingertip_poses):
        np.testing.assert_allclose(pose.position, contact + 0.25 * np.asarray(cube.face(face).normal))
    np.testing.assert_array_equal([p.orientation for p in round_tip.fingertip_poses],
                                  [p.orientation for p in plain.fingertip_poses])
    for grasp in round_tip.grasps:
        np.testing.assert_allclose([p.position for p in grasp.fingertip_poses],
                                   grasp.contact_points + 0.25 * np.array(
                                       [cube.face(i).normal for i in grasp.face_indices]))


def test_a_cancelled_request_keeps_the_grasps_found_and_says_why(cube, paper_faces):
    import threading
    cancel = threading.Event()
    found = []

    def on_grasp(result):
        found.append(result)
        if len(found) == 2:
            cancel.set()
    options = PlanOptions(max_grasps=50)
    result = plan_grasp(cube, paper_faces, options, budget=Budget(options.max_planning_time, cancel),
                        on_grasp=on_grasp)
    assert result.success and len(result.grasps) == 2
    plan, _, about_the_object = result.message.partition('; the object: ')   # Example 1's cube: side 4
    assert plan.endswith('2 of 50 grasps asked, ranked by epsilon (fewer: cancelled)')
    assert about_the_object == '; '.join(result.object_notes) and 'implausible in metres' in about_the_object
    assert sorted(g.epsilon for g in result.grasps) == sorted(r.epsilon for r in found)
