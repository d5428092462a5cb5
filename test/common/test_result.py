"""Plan results: immutable, read-only arrays, the same after pickling and copying, checked when rebuilt."""

import copy
import dataclasses
import pickle

import numpy as np
import pytest

from formclosure_ros.common.outcomes import PlanStatus, Termination
from formclosure_ros.planning.request import plan_grasp


def test_results_are_immutable(cube, paper_faces):
    result = plan_grasp(cube, paper_faces)
    assert result.status is PlanStatus.FORM_CLOSURE and result.termination is Termination.FORM_CLOSURE
    with pytest.raises(dataclasses.FrozenInstanceError):
        result.message = 'edited'
    with pytest.raises(ValueError):
        result.contact_points[0, 0] = 0.0
    with pytest.raises(ValueError):
        result.history[0].points[0, 0] = 0.0
    with pytest.raises(TypeError):
        result.timings['solve'] = 0.0
    assert isinstance(result.history, tuple) and isinstance(result.fingertip_poses, tuple)
    # Pickled and copied, it stays what it was: equal figures, read-only arrays.
    for again in (pickle.loads(pickle.dumps(result)), copy.deepcopy(result)):
        np.testing.assert_array_equal(again.contact_points, result.contact_points)
        assert again.timings == result.timings and again.status is PlanStatus.FORM_CLOSURE
        with pytest.raises(ValueError):
            again.contact_points[0, 0] = 0.0
        with pytest.raises(ValueError):
            again.history[0].points[0, 0] = 0.0
    # A new result is built instead, and checked like the first.
    edited = dataclasses.replace(result, message='another')
    assert edited.message == 'another' and result.message != 'another'
    with pytest.raises(ValueError):
        dataclasses.replace(result, termination='finished')
