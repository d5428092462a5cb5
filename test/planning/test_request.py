"""One request: options by keyword after the faces, one budget type."""

import time

import pytest

from formclosure_ros.common.budget import Budget
from formclosure_ros.common.options import PlanOptions
from formclosure_ros.common.outcomes import Termination
from formclosure_ros.planning.request import plan_grasp


def test_a_request_takes_its_options_by_keyword_and_one_budget_type(cube, paper_faces, paper_random_start):
    with pytest.raises(TypeError):
        plan_grasp(cube, paper_faces, PlanOptions(), paper_random_start)   # initial points by keyword only
    with pytest.raises(TypeError, match='budget must be a Budget'):
        plan_grasp(cube, paper_faces, budget=time.perf_counter() + 5.0)   # a bare deadline is not a budget
    cancelled = Budget(60.0)
    cancelled.cancel.set()
    result = plan_grasp(cube, paper_faces, initial_points=paper_random_start, budget=cancelled)
    assert result.termination is Termination.CANCELLED and not result.success
