"""The ``~/iteration_diagnostics`` messages: one per search iteration, then one final per plan."""

from __future__ import annotations

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from formclosure_ros.common.outcomes import PlanStatus, Termination
from formclosure_ros.common.result import IterationRecord, PlanResult
from formclosure_ros.ros.convert import termination_reason

ITERATION_KEYS = ('k', 'start', 'distance_difference', 'po', 'pq', 'lp_value', 'step_size', 'qp_status',
                  'closure_status', 'form_closure')


def _text(value) -> str:
    if isinstance(value, (bool, np.bool_)):
        return 'true' if value else 'false'
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    return str(value)


def _key_values(pairs) -> list[KeyValue]:
    return [KeyValue(key=k, value=_text(v)) for k, v in pairs]


def diagnostic_array(name: str, hardware_id: str, level, message: str, pairs, stamp) -> DiagnosticArray:
    """A DiagnosticArray with one DiagnosticStatus."""
    status = DiagnosticStatus(level=level, name=name, message=message, hardware_id=hardware_id,
                              values=_key_values(pairs))
    array = DiagnosticArray(status=[status])
    array.header.stamp = stamp
    return array


def iteration_diagnostics(record: IterationRecord, iteration: int, name: str, hardware_id: str,
                          stamp) -> DiagnosticArray:
    """The OK message of one search iteration.

    ``iteration`` counts the records of this plan from 0 (over all starts and,
    for automatic faces, all face sets tried); ``k`` is the step within start
    ``start`` as the solver counts it; ``face_indices`` are the faces of the
    record's points.
    """
    pairs = [('final', False), ('iteration', iteration)]
    pairs += [(key, getattr(record, key)) for key in ITERATION_KEYS]
    pairs.append(('face_indices', list(record.face_indices)))
    message = (f'iteration {iteration} (start {record.start}, k {record.k}): |PO| - |PQ| = '
               f'{record.distance_difference:.6g}' + (', form closure' if record.form_closure else ''))
    return diagnostic_array(name, hardware_id, DiagnosticStatus.OK, message, pairs, stamp)


def result_diagnostics(result: PlanResult, name: str, hardware_id: str, stamp,
                       planning_time: float = 0.0) -> DiagnosticArray:
    """The final message of a plan: OK on form closure, WARN when none was found, ERROR when invalid."""
    if result.status is PlanStatus.FORM_CLOSURE:
        level = DiagnosticStatus.OK
    elif result.status is PlanStatus.INVALID_INPUT or result.termination is Termination.INTERNAL_ERROR:
        level = DiagnosticStatus.ERROR
    else:
        level = DiagnosticStatus.WARN
    pairs = [('final', True), ('status', result.status), ('termination', termination_reason(result)),
             ('iterations', result.iterations), ('history_length', len(result.history)),
             ('distance_difference', result.distance_difference), ('epsilon', result.epsilon),
             ('starts_used', result.starts_used), ('face_indices', list(map(int, result.face_indices))),
             ('planning_time', planning_time)]
    return diagnostic_array(name, hardware_id, level, result.message, pairs, stamp)


def key_values_dict(status: DiagnosticStatus) -> dict:
    """A DiagnosticStatus's KeyValues as a dict (for clients and tests)."""
    return {kv.key: kv.value for kv in status.values}
