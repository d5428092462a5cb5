"""Plan results: immutable, read-only arrays, the same after pickling and copying, checked when rebuilt."""

import copy
import dataclasses
import pickle
import re

import numpy as np
import pytest

from formclosure_ros.common.options import PlanOptions
from formclosure_ros.common.outcomes import STATUS_WORDS, PlanStatus, Termination
from formclosure_ros.planning.request import plan_grasp


def test_results_are_immutable(cube, paper_faces):
    result = plan_grasp(cube, paper_faces)
    assert result.status is PlanStatus.FORM_CLOSURE and result.termination is Termination.FORM_CLOSURE
    with pytest.raises(dataclasses.FrozenInstanceError):
        result.detail = 'edited'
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
    edited = dataclasses.replace(result, detail='another')
    assert edited.message.endswith('; another') and 'another' not in result.message
    with pytest.raises(ValueError):
        dataclasses.replace(result, termination='finished')


# -- the message is built from the fields ------------------------------------------------------------------

def _figures(message):
    """The counts and figures the first clause of a message states (the later ones are the detail)."""
    head = message.split(';')[0]
    counts = re.search(r'after (\d+) iteration\(s\) from (\d+) start\(s\)', head)
    epsilon = re.search(r'epsilon = ([-\d.e]+)', head)
    ranked = re.search(r', (\d+) ranked grasps', head)
    return (tuple(map(int, counts.groups())) if counts else None,
            float(epsilon.group(1)) if epsilon else None, int(ranked.group(1)) if ranked else None)


@pytest.mark.parametrize('faces, options', [
    (None, {}),                                       # automatic faces: totals over face sets and starts
    (None, {'max_grasps': 3}),                        # ranked grasps
    ([0, 1, 2, 3], {}),                               # the paper's faces
    ([0, 1, 2, 3], {'max_grasps': 2, 'refine_evaluations': 50}),
    ([0, 0, 0, 0], {}),                               # infeasible
    ([0, 1, 2, 3], {'max_iterations': 1, 'step_size': 1e-4, 'max_restarts': 1, 'search_method': 'paper'}),
])
def test_the_message_states_the_fields_it_names(cube, faces, options, paper_random_start):
    points = paper_random_start if options.get('search_method') == 'paper' else None
    result = plan_grasp(cube, faces, PlanOptions(ascent_patience=4, **options), initial_points=points)
    message = result.message
    assert message.startswith(STATUS_WORDS[result.status]), message
    assert f'{result.status.value}: {result.status.value}' not in message.replace('_', ' ')
    counts, epsilon, ranked = _figures(message)
    if result.status in (PlanStatus.FORM_CLOSURE, PlanStatus.NOT_FOUND) and result.starts_used:
        assert counts == (result.iterations, result.starts_used), message
    else:
        assert counts is None, message  # nothing searched: no counts to state
    if result.success:
        assert epsilon == pytest.approx(result.epsilon, rel=1e-3), message
        assert ranked == (len(result.grasps) if len(result.grasps) > 1 else None), message
    else:
        assert epsilon is None, message
    assert result.detail in message


def test_a_summary_over_face_sets_states_the_totals_not_one_sets(cube):
    """The message once said "form closure after 0 iteration(s) from 1 start(s)" beside iterations = 4
    and starts_used = 6: the best face set's counts, not the request's."""
    result = plan_grasp(cube, None, PlanOptions(ascent_patience=0, friction_coefficient=0.1))
    assert result.starts_used > 1 and len(re.findall(r'start\(s\)', result.message)) == 1
    assert _figures(result.message)[0] == (result.iterations, result.starts_used)
