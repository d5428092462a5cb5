"""The option spec: one declaration per option, checks, aliases, presets, and bad values refused by name."""

import dataclasses

import numpy as np
import pytest

from formclosure_ros.common.exceptions import InvalidInputError
from formclosure_ros.common.options import PLAN_OPTIONS, PRESETS, Option, PlanOptions, markdown_table


def test_every_field_is_declared_once_and_its_default_passes_its_own_check():
    assert [o.name for o in PLAN_OPTIONS] == [f.name for f in dataclasses.fields(PlanOptions)]
    for opt in PLAN_OPTIONS:
        assert opt.doc and opt.doc.endswith('.'), opt.name
        assert opt.check(opt.default) == opt.default and type(opt.check(opt.default)) is opt.type
        assert getattr(PlanOptions(), opt.name) == opt.default


def test_values_are_normalized_to_the_declared_type():
    options = PlanOptions(friction_coefficient=1, cone_edges=np.int64(6), step_size=np.float32(0.25),
                          certificates=np.bool_(False), torque_scale='auto')
    assert type(options.friction_coefficient) is float and options.friction_coefficient == 1.0
    assert type(options.cone_edges) is int and options.cone_edges == 6
    assert type(options.step_size) is float and type(options.certificates) is bool
    assert options.torque_scale == 0.0 and options.torque_scale_for(4.0) == 0.25
    assert PlanOptions(torque_scale=2.0).torque_scale_for(4.0) == 2.0


def test_older_names_are_aliases_and_unknown_names_are_refused():
    old = PlanOptions.from_mapping({'mu': 0.3, 'method': 'paper', 'max_time': 2.0, 'restarts': 1,
                                    'refine': 5, 'fingers': 3})
    assert old == PlanOptions(friction_coefficient=0.3, search_method='paper', max_planning_time=2.0,
                              max_restarts=1, refine_evaluations=5, finger_count=3)
    base = PlanOptions(seed=7)
    assert PlanOptions.from_mapping({'cone_edges': 6}, base=base) == dataclasses.replace(base, cone_edges=6)
    with pytest.raises(InvalidInputError, match="unknown option 'friction'"):
        PlanOptions.from_mapping({'friction': 0.3})
    with pytest.raises(InvalidInputError, match='search_method given twice'):
        PlanOptions.from_mapping({'method': 'adaptive', 'search_method': 'paper'})
    with pytest.raises(InvalidInputError, match='indices must be a list'):  # not a numpy error
        Option('indices', (), 'Doc.').check([[3], [4, 5]])


def test_the_paper_preset_and_overrides_on_top_of_it():
    paper = PlanOptions.preset('paper')
    assert paper.search_method == 'paper' and paper.torque_scale == 1.0
    assert paper.max_restarts == 0 and paper.step_size == 0.5
    assert {k: getattr(paper, k) for k in PRESETS['paper']} == PRESETS['paper']
    assert PlanOptions.preset('paper', max_restarts=3).max_restarts == 3
    with pytest.raises(InvalidInputError, match='unknown preset'):
        PlanOptions.preset('fast')
    with pytest.raises(InvalidInputError, match='cone_edges'):
        PlanOptions.preset('paper', cone_edges=1)


def test_the_markdown_table_has_one_row_per_option_and_escapes_bars():
    table = markdown_table(PLAN_OPTIONS)
    rows = table.splitlines()[2:]
    assert len(rows) == len(PLAN_OPTIONS)
    assert all(row.count(' | ') == 6 for row in rows)  # a | inside a cell is escaped, so 7 cells stay 7
    assert r'\|PO\|' in table


@pytest.mark.parametrize("fields, match", [
    (dict(friction_coefficient=0.0), "friction_coefficient"),
    (dict(friction_coefficient=-1.0), "friction_coefficient"),
    (dict(friction_coefficient=float("nan")), "friction_coefficient"),
    (dict(friction_coefficient=float("inf")), "friction_coefficient"),
    (dict(friction_coefficient=True), "friction_coefficient"),
    (dict(cone_edges=2), "cone_edges"),
    (dict(cone_edges=8.0), "cone_edges"),
    (dict(step_size=0.0), "step_size"),
    (dict(step_size=-0.5), "step_size"),
    (dict(torque_scale=-1.0), "torque_scale"),
    (dict(torque_scale="metres"), "torque_scale"),
    (dict(search_method="newton"), "search_method"),
    (dict(constraint11="maybe"), "constraint11"),
    (dict(max_planning_time=0.0), "max_planning_time"),
    (dict(max_iterations=-1), "max_iterations"),
    (dict(step_size=10 ** 400), "step_size"),
    (dict(seed=-1), "seed"),
    (dict(seed=1.5), "seed"),
    (dict(max_restarts=-1), "max_restarts"),
    (dict(refine_evaluations=-5), "refine_evaluations"),
    (dict(boundary_tol=0.0), "boundary_tol"),
    (dict(certificates="yes"), "certificates"),
    (dict(finger_count=2), "finger_count"),
])
def test_bad_options_raise_the_documented_error_naming_the_option(fields, match):
    with pytest.raises(InvalidInputError, match=match):
        PlanOptions(**fields)
    with pytest.raises(InvalidInputError, match=match):  # replace() checks as well
        dataclasses.replace(PlanOptions(), **fields)
