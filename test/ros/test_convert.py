"""Messages and results (``ros/convert.py``): finite floats, the .srv constants, the goal and the request."""

import dataclasses
import math

from formclosure_interfaces.action import ComputeGrasp
from formclosure_interfaces.srv import PlanGrasp

from formclosure_ros.common.options import PlanOptions
from formclosure_ros.common.outcomes import PlanStatus, Termination
from formclosure_ros.ros import convert


def test_non_finite_floats_do_not_reach_the_response():
    assert convert.finite(math.nan) == 0.0 and convert.finite(-math.inf) == 0.0
    assert convert.finite(1.5) == 1.5


def test_every_outcome_has_its_srv_constant():
    assert set(convert.STATUS_CODES) == set(PlanStatus)
    assert len(set(convert.STATUS_CODES.values())) == len(PlanStatus)
    spelled = {convert.SRV_TERMINATION.get(t, str(t)) for t in Termination}
    assert 'invalid_request' in spelled and 'invalid_input' not in spelled
    assert len(spelled) == len(Termination)


def test_goal_and_request_share_fields_and_answers():
    """The goal is the request and the result the response, field for field (the .action is built from
    the .srv's text)."""
    assert ComputeGrasp.Goal.get_fields_and_field_types() == PlanGrasp.Request.get_fields_and_field_types()
    assert ComputeGrasp.Result.get_fields_and_field_types() == PlanGrasp.Response.get_fields_and_field_types()
    assert dataclasses.is_dataclass(PlanOptions) and 'max_grasps' in PlanOptions.__dataclass_fields__
