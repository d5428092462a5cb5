"""The vocabulary of outcomes, defined once: plan status, termination reason, closure-test status.

Each is a :class:`enum.StrEnum`, so a member compares equal to, prints as and serializes to its value
(``PlanStatus.FORM_CLOSURE == "form_closure"``).  The ROS adapter maps them to the ``.srv`` constants in
one place (:mod:`formclosure_ros.ros.convert`).
"""

from __future__ import annotations

import enum


class PlanStatus(enum.StrEnum):
    """Outcome of a plan."""

    FORM_CLOSURE = "form_closure"    #: a form-closure grasp was found
    NOT_FOUND = "not_found"          #: the search stopped without one (see the termination)
    INFEASIBLE = "infeasible"        #: no contact points on these faces can give form closure
    INVALID_INPUT = "invalid_input"  #: the input was unusable (see the message)
    UNAVAILABLE = "unavailable"      #: the managed node was not active: nothing planned (send it again)


#: The words every message of a status begins with (``PlanResult.message``).
STATUS_WORDS = {
    PlanStatus.FORM_CLOSURE: "form closure",
    PlanStatus.NOT_FOUND: "no form-closure grasp found",
    PlanStatus.INFEASIBLE: "infeasible",
    PlanStatus.INVALID_INPUT: "invalid input",
    PlanStatus.UNAVAILABLE: "unavailable",
}


class Termination(enum.StrEnum):
    """Why a plan stopped."""

    FORM_CLOSURE = "form_closure"        #: a form-closure grasp was found
    ITERATION_LIMIT = "iteration_limit"  #: ``max_iterations`` steps in every start
    TIME_LIMIT = "time_limit"            #: ``max_planning_time`` ran out
    STAGNATION = "stagnation"            #: no progress over ``stall_window`` steps, or the points stopped
    OSCILLATION = "oscillation"          #: no progress, |PO| - |PQ| up and down (the paper's Fig. 8)
    QP_INFEASIBLE = "qp_infeasible"      #: a QP had no solution, even with the step halved
    INFEASIBLE = "infeasible"            #: a certificate proved that no grasp exists on these faces
    CONTACTS_TOO_CLOSE = "contacts_too_close"  #: closure reached with contacts below min_contact_distance
    CANCELLED = "cancelled"              #: the plan was cancelled (shutdown, or the client asked)
    INVALID_INPUT = "invalid_input"      #: the input was unusable
    INACTIVE = "inactive"                #: the managed node was not active (unconfigured or inactive)
    INTERNAL_ERROR = "error"             #: an unexpected exception (a bug), reported by a wrapper


class ClosureStatus(enum.StrEnum):
    """Verdict of the qualitative test on one wrench set (``ClosureTest.status``)."""

    FORM_CLOSURE = "form_closure"    #: the origin is strictly inside the hull, by more than the tolerance
    OUTSIDE = "outside"              #: the origin is outside the hull
    NEAR_BOUNDARY = "near_boundary"  #: |PO| / |PQ| within the boundary tolerance of 1: not claimed
    DEGENERATE = "degenerate"        #: the hull has dimension below 6: never form closure
