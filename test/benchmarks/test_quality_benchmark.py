"""The quality benchmark's own measures: the sampler's best epsilon over time and the independent
epsilon (the benchmark itself runs in ``make benchmark``)."""

import numpy as np
import pytest
import trimesh

from formclosure_ros.benchmarks.quality import FINGERS, MU, independent_epsilon, summary, uniform_sampling
from formclosure_ros.common.options import PlanOptions
from formclosure_ros.geometry.mesh import object_from_mesh
from formclosure_ros.planning.request import plan_grasp


@pytest.fixture(scope="module")
def cylinder():
    return object_from_mesh(trimesh.creation.cylinder(0.04, 0.12, sections=24))


def test_the_samplers_best_only_rises_with_time(cylinder):
    options = PlanOptions(friction_coefficient=MU, finger_count=FINGERS)
    found = uniform_sampling(cylinder, options, 0.4, (0.1, 0.2))
    assert sorted(found) == [0.1, 0.2, 0.4]
    assert 0 < found[0.1] <= found[0.2] <= found[0.4]


def test_the_independent_epsilon_agrees_with_the_planners(cylinder):
    options = PlanOptions(friction_coefficient=MU, finger_count=FINGERS, max_planning_time=0.5, max_grasps=3)
    result = plan_grasp(cylinder, options=options)
    assert result.success
    for g in result.grasps:
        assert independent_epsilon(cylinder, g.face_indices, g.contact_points, options) == \
            pytest.approx(g.epsilon, rel=1e-9)


def test_the_summary_flags_an_epsilon_that_falls_with_more_time():
    rows = [{"object": "a", "planner": {0.1: 0.2, 0.3: 0.3, 1.0: 0.3, 5.0: 0.4},
             "sampling": {0.1: 0.1, 0.3: 0.2, 1.0: 0.3, 5.0: 0.3, 30.0: 0.35}, "problems": [],
             "epsilon_disagreement": 0.0},
            {"object": "b", "planner": {0.1: 0.2, 0.3: 0.1, 1.0: 0.3, 5.0: 0.4},
             "sampling": {0.1: 0.1, 0.3: 0.2, 1.0: 0.3, 5.0: 0.3, 30.0: 0.4}, "problems": ["x"],
             "epsilon_disagreement": 0.0}]
    s = summary(rows, 30.0)
    assert s["not_non_decreasing"] == ["b"] and s["false_claims"] == 1
    assert s["vs_long_sampling_geomean"][5.0] == pytest.approx(np.sqrt(0.4 / 0.35 * 0.4 / 0.4))
    assert s["vs_long_sampling_min"][1.0] == pytest.approx(0.3 / 0.4)
    rows[1]["planner"][0.1] = 0.0                  # no grasp in time: the mean says so
    assert summary(rows, 30.0)["vs_long_sampling_geomean"][0.1] == 0.0
