"""The benchmark suite's machinery: case generation, the independent check, the statistics.

No timing assertions: the figures themselves come from a full run
(``python -m formclosure_ros.benchmarks.suite``).
"""

import collections

import numpy as np
import pytest

from formclosure_ros.benchmarks import suite as bs
from formclosure_ros.solver.certificates import infeasibility_reason
from formclosure_ros.solver.closure import QualitativeTest
from formclosure_ros.solver.planner import random_points_on_faces


@pytest.fixture(scope="module")
def quick_cases():
    info = {}
    cases = bs.build_cases(seed=0, quick=True, info=info)
    return cases, info


def _signature(cases):
    return [(c.describe(), np.asarray(c.obj.mesh.vertices).round(12).tolist()) for c in cases]


def test_full_grid_has_every_kind_finger_count_and_friction():
    cases = bs.grid_cases(seed=0, samples=0)  # no fraction draws: the face choice only
    assert len(cases) == (bs.N_POLYHEDRA + len(bs.BOX_EXTENTS) + len(bs.PRISMS)) * 9 == 108
    kinds = collections.Counter(c.kind for c in cases)
    assert kinds == {"polyhedron": 9 * bs.N_POLYHEDRA, "box": 9 * len(bs.BOX_EXTENTS),
                     "prism": 9 * len(bs.PRISMS)}
    assert {(c.fingers, c.mu) for c in cases} == {(n, mu) for n in (3, 4, 5) for mu in (0.2, 0.5, 1.0)}
    assert len({c.name for c in cases}) == len(cases)
    assert {c.face_choice for c in cases if c.kind == "polyhedron"} == {"ranked", "random"}
    test = QualitativeTest()
    for c in cases:
        assert len(set(c.face_indices)) == c.fingers
        assert infeasibility_reason(c.model(), test) is None, c.name  # not trivially impossible


def test_quick_cases_and_hard_cases(quick_cases):
    cases, info = quick_cases
    kinds = collections.Counter(c.kind for c in cases)
    assert set(kinds) == set(bs.KINDS) and kinds["hard"] == info["hard_found"] == info["hard_target"] == 2
    for c in cases:
        assert c.obj.characteristic_length > 0 and 0.0 <= c.random_fc_fraction <= 1.0
        if c.kind == "hard":
            assert c.fingers == 3 and c.mu in bs.HARD_FRICTIONS
            assert 0.0 < c.random_fc_fraction < bs.HARD_FRACTION and c.fc_samples == 500
    assert len({c.seed for c in cases}) == len(cases)


def test_cases_are_deterministic_in_the_seed(quick_cases):
    cases, _ = quick_cases
    assert _signature(bs.build_cases(seed=0, quick=True)) == _signature(cases)
    assert _signature(bs.build_cases(seed=1, quick=True)) != _signature(cases)


def test_screened_fraction_equals_the_plain_qualitative_test_count(quick_cases):
    case = next(c for c in quick_cases[0] if c.kind == "hard")
    model, test = case.model(), QualitativeTest()
    hits, draws = bs.random_fc_fraction(model, np.random.default_rng(7), 400, test, chunk=100)
    points = random_points_on_faces(model.faces, np.random.default_rng(7), 400)  # the same draws
    W = model.primitive_wrenches(points)
    np.testing.assert_allclose(W[5], model.primitive_wrenches(points[5]))
    assert draws == 400 and hits == sum(test(w).form_closure for w in W)


def test_uniform_draws_are_on_the_faces_and_centred(quick_cases):
    case = quick_cases[0][0]
    faces = [case.obj.face(i) for i in case.face_indices]
    points = random_points_on_faces(faces, np.random.default_rng(3), 4000)
    length = case.obj.characteristic_length
    for j, face in enumerate(faces):
        assert max(face.distance(p) for p in points[::50, j]) < 1e-9 * length
        # a convex face's uniform mean is its area centroid (4000 draws: well inside 5 % of L)
        assert np.linalg.norm(points[:, j].mean(axis=0) - face.centroid) < 0.05 * length


def test_sampling_claims_are_confirmed_by_the_independent_check(quick_cases):
    cases, _ = quick_cases
    runs = [bs.check_run(c, bs.run_sampling(c, 0.2)) for c in cases]
    assert sum(r.success for r in runs) >= len(cases) // 2
    for case, run in zip(cases, runs):
        if run.success:
            assert not run.refuted and run.margin > 0
            assert bs.independent_check(case, run.points)[0]
            assert run.termination == "form_closure" and run.epsilon > 0
        else:
            assert run.termination == "time_limit" and not run.refuted and run.margin is None


def test_planner_runs_are_checked(quick_cases):
    case = quick_cases[0][0]
    runs = bs.run_case(case, 0.5)
    assert set(runs) == set(bs.METHOD_NAMES)
    assert runs["improved"].success and not runs["improved"].refuted and runs["improved"].margin > 0


def _non_closure_points(case):
    """Points on the case's faces that are certainly not form closure."""
    rng, test = np.random.default_rng(11), QualitativeTest()
    model = case.model()
    while True:
        points = random_points_on_faces(model.faces, rng)
        if test(model.primitive_wrenches(points)).status == "outside":
            return points


def test_false_claims_are_refuted_and_counted(quick_cases):
    cases, _ = quick_cases
    case = next(c for c in cases if c.kind == "hard")
    bad = _non_closure_points(case)
    liar = bs.check_run(case, bs.MethodRun("sampling", True, 0.01, 0.1, bad, "form_closure", 1))
    assert liar.refuted and liar.margin <= 0
    found = bs.run_sampling(case, 5.0)
    assert found.success and bs.independent_check(case, found.points)[0]
    normals = np.array([case.obj.face(i).normal for i in case.face_indices])
    off_face = found.points + 1e-3 * case.obj.characteristic_length * normals
    lifted = bs.check_run(case, bs.MethodRun("paper", True, 0.01, 0.1, off_face, "form_closure", 1))
    assert lifted.refuted and lifted.margin == -np.inf  # refused for leaving the faces
    assert bs.check_run(case, bs.MethodRun("paper", True, 0.01, 0.1, np.zeros((0, 3)), "x", 1)).refuted
    honest = bs.check_run(case, bs.MethodRun("paper", False, 0.01, 0.0, bad, "time_limit", 1))
    assert not honest.refuted

    good = {m: bs.MethodRun(m, True, 0.002, 0.05, np.zeros((0, 3)), "form_closure", 0)
            for m in bs.METHOD_NAMES}
    summary = bs.summarize([case, case], [good, dict(good, sampling=liar)])
    assert summary["refutations"] == {"paper": 0, "improved": 0, "sampling": 1}
    assert not summary["targets"]["no_refutations"]
    assert "| 1 |" in bs.markdown_table(summary)


def test_statistics_of_a_method():
    def run(ok, t, eps):
        termination = "form_closure" if ok else "time_limit"
        return bs.MethodRun("improved", ok, t, eps, np.zeros((0, 3)), termination, 0)
    runs = [run(True, 0.001, 0.1), run(True, 0.003, 0.3), run(False, 1.0, 0.0), run(True, 0.002, 0.2)]
    stats = bs.method_stats(runs)
    assert stats["cases"] == 4 and stats["successes"] == 3 and stats["success_rate"] == 0.75
    assert stats["median_ms_success"] == pytest.approx(2.0)
    assert stats["median_ms_all"] == pytest.approx(2.5)
    assert stats["p95_ms_all"] == pytest.approx(np.percentile([1, 3, 1000, 2], 95))
    assert stats["median_epsilon"] == pytest.approx(0.2) and stats["refutations"] == 0


def test_coverage_and_speedup(quick_cases):
    case = quick_cases[0][0]

    def runs(improved, sampling, paper=(False, 1.0)):
        mk = {"improved": improved, "sampling": sampling, "paper": paper}
        return {m: bs.MethodRun(m, ok, t, 0.1 if ok else 0.0, np.zeros((0, 3)), "", 0)
                for m, (ok, t) in mk.items()}
    results = [runs((True, 0.001), (True, 0.1)), runs((True, 0.002), (True, 0.4)),
               runs((False, 1.0), (True, 0.5)), runs((False, 1.0), (False, 1.0))]
    s = bs.summarize([case] * 4, results)
    assert s["solved_by_any"] == 3 and s["coverage"] == pytest.approx(2 / 3)
    assert s["speedup_both_solved"] == pytest.approx(0.25 / 0.0015)
    expected = np.median([0.1, 0.4, 0.5, 1.0]) / np.median([0.001, 0.002, 1.0, 1.0])
    assert s["speedup_all"] == pytest.approx(expected)
    assert not s["targets"]["coverage_at_least_0.95"] and s["targets"]["speedup_both_solved_at_least_10"]
    assert [m["name"] for m in bs.misses([case] * 4, results)] == [case.name]
