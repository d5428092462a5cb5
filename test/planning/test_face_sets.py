"""The batch API: the answers of one-by-one requests, bad sets answered in place."""

import numpy as np
import trimesh

from formclosure_ros.common.options import PlanOptions
from formclosure_ros.geometry.mesh import object_from_mesh
from formclosure_ros.planning.face_sets import plan_face_sets, plan_objects
from formclosure_ros.planning.request import plan_grasp


def test_a_batch_of_face_sets_answers_as_single_requests():
    obj = object_from_mesh(trimesh.creation.icosphere(subdivisions=1))
    rng = np.random.default_rng(3)
    sets = [tuple(sorted(rng.choice(len(obj.faces), 4, replace=False))) for _ in range(40)]
    sets += sets[:5] + [(0, 1), (0, 1, 2, 999)]  # repeated sets, then two bad ones
    options = PlanOptions(max_restarts=2)
    batch = plan_face_sets(obj, sets, options)
    assert len(batch) == len(sets)
    for faces, result in zip(sets[:-2], batch):
        single = plan_grasp(obj, faces, options)
        assert result.status == single.status and result.epsilon == single.epsilon
        assert result.distance_history == single.distance_history
        np.testing.assert_array_equal(result.contact_points, single.contact_points)
    assert any(r.success for r in batch) and not all(r.success for r in batch)
    assert batch[-2].status == 'invalid_input' and 'at least 3' in batch[-2].message
    assert batch[-1].status == 'invalid_input' and 'out of range' in batch[-1].message


def test_a_batch_of_objects(cube):
    sphere = object_from_mesh(trimesh.creation.icosphere(subdivisions=2))
    results = plan_objects([cube, sphere, cube], PlanOptions(finger_count=3, ascent_patience=0))
    assert len(results) == 3 and results[0].success and results[2].success
    assert results[0].face_indices == results[2].face_indices
