"""The QPs' OSQP data: built without scipy's COO round trip and set up without OSQP.setup's checks,
yet the same matrices and the same iterates."""

import numpy as np
import pytest
import scipy.sparse as sp
import trimesh

from formclosure_ros.common.options import PlanOptions
from formclosure_ros.geometry.mesh import object_from_mesh
from formclosure_ros.solver import qp
from formclosure_ros.solver.planner import GraspPlanner


def _same_csc(a, b):
    assert a.shape == b.shape
    np.testing.assert_array_equal(a.indptr, b.indptr)
    np.testing.assert_array_equal(a.indices, b.indices)
    np.testing.assert_array_equal(a.data, b.data)


def test_coo_csc_is_scipys_including_explicit_zeros():
    rng = np.random.default_rng(0)
    for _ in range(20):
        shape = (int(rng.integers(1, 30)), int(rng.integers(1, 15)))
        size = shape[0] * shape[1]
        cells = rng.choice(size, size=int(rng.integers(1, size + 1)), replace=False)
        rows, cols = np.divmod(cells, shape[1])
        vals = rng.normal(size=cells.size) * (rng.random(cells.size) > 0.3)   # some explicit zeros
        _same_csc(qp._coo_csc(vals, rows, cols, shape), sp.csc_matrix((vals, (rows, cols)), shape=shape))


def test_dense_upper_csc_is_scipys_upper_triangle():
    rng = np.random.default_rng(1)
    for n in (1, 3, 12, 15):
        H = rng.normal(size=(n, n)) * (rng.random((n, n)) > 0.4)
        _same_csc(qp._dense_upper_csc(H + H.T), sp.triu(sp.csc_matrix(H + H.T), format="csc"))


@pytest.mark.parametrize("method", ["adaptive", "paper"])
def test_fast_osqp_setup_gives_the_iterates_of_osqp_setup(monkeypatch, method):
    objects = [object_from_mesh(trimesh.creation.icosphere(1)),
               object_from_mesh(trimesh.creation.cylinder(1.0, 2.0, sections=9))]
    rng = np.random.default_rng(2)
    cases = []
    for k in range(16):
        obj = objects[k % 2]
        faces = [int(i) for i in rng.choice(len(obj.faces), 3 + k % 3, replace=False)]
        options = PlanOptions(search_method=method, max_restarts=2, seed=k, certificates=False,
                              max_iterations=30, friction_coefficient=0.3)
        cases.append((obj, faces, options))

    def histories():
        out = []
        for obj, faces, options in cases:
            planner = GraspPlanner(obj, faces, options)
            for _ in range(2):   # a fresh and a reset workspace
                out.append([(r.qp_status, r.points.tobytes()) for r in planner.plan().history])
        return out

    fast = histories()
    monkeypatch.setattr(qp._Workspace, "FAST_SETUP", False)
    assert histories() == fast
    assert sum(len(h) for h in fast) > 3 * len(fast)  # the searches ran their QPs


def test_a_sigint_osqp_caught_is_given_back_to_the_process():
    """OSQP takes SIGINT while it solves (status OSQP_SIGINT): the process's handler must still run."""
    import signal
    import types

    import osqp

    received = []
    info = types.SimpleNamespace(status_val=osqp.SolverStatus.OSQP_SIGINT, status="interrupted")
    interrupted = types.SimpleNamespace(solve=lambda raise_error: types.SimpleNamespace(info=info, x=None))
    previous = signal.signal(signal.SIGINT, lambda signum, frame: received.append(signum))
    try:
        solution = qp._solution(interrupted, types.SimpleNamespace(n=3))
        for _ in range(100):  # the handler runs in the main thread at the next bytecode boundary
            if received:
                break
    finally:
        signal.signal(signal.SIGINT, previous)
    assert received == [signal.SIGINT] and not solution.ok


def test_sigint_reaches_python_after_solves_in_two_threads(cube, paper_faces, paper_random_start):
    """OSQP swaps the SIGINT handler around each solve: solves in two threads at once must not leave its
    handler installed (before the solves were serialised, 4 runs in 4 ended with SIGINT lost)."""
    import os
    import signal
    import threading
    import time

    def work():
        planner = GraspPlanner(cube, paper_faces, PlanOptions.preset("paper"))
        for _ in range(150):
            planner.plan(initial_points=np.array(paper_random_start))

    received = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: received.append(signum))
    try:
        threads = [threading.Thread(target=work) for _ in range(2)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        os.kill(os.getpid(), signal.SIGINT)
        end = time.monotonic() + 1.0
        while not received and time.monotonic() < end:
            time.sleep(0.01)
    finally:
        signal.signal(signal.SIGINT, previous)
    assert received == [signal.SIGINT]
