"""Shared fixtures: the paper's Example 1 (its mesh, faces, random start, expected grasp and settings), the
meshes of the catalogue's and formclosure-batch's tests, a time limit on blocking work, and the grasp
database's part reads held.

The node tests' fixtures (a node and a client on a private rclpy Context) are in ``test/ros/conftest.py``,
so that the solver's tests import no ROS.
"""

from pathlib import Path

import numpy as np
import pytest
import trimesh

from formclosure_ros.common.options import PlanOptions
from formclosure_ros.geometry.mesh import load_object
from formclosure_ros.solver import example1

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def cube_path() -> Path:
    """The cube of Example 1 (side 4, centred at the origin), as shipped in ``meshes/``."""
    return ROOT / example1.MESH


@pytest.fixture(scope="session")
def cube(cube_path):
    return load_object(cube_path)


@pytest.fixture(scope="session")
def paper_faces() -> list[int]:
    """Example 1's faces x = +2, y = +2, z = +2, y = -2."""
    return list(example1.FACES)


@pytest.fixture(scope="session")
def paper_random_start() -> list[tuple[float, float, float]]:
    """Example 1's random initial grasp (the paper's Approach 1)."""
    return [tuple(p) for p in example1.RANDOM_START]


@pytest.fixture(scope="session")
def paper_points() -> np.ndarray:
    """The grasp the paper reports for Example 1 from eq. (14) (its Approach 2), written out here."""
    return np.array([(2.0, 0.0, 0.0), (0.0, 2.0, 0.0), (0.0, 0.0, 2.0), (0.0, -2.0, 0.0)])


@pytest.fixture(scope="session")
def paper_options():
    """``paper_options(**overrides)``: the paper's settings (the ``paper`` preset) with overrides."""
    def make(**overrides) -> PlanOptions:
        return PlanOptions.preset("paper", **overrides)
    return make


@pytest.fixture(scope="module")
def meshes(tmp_path_factory):
    """Generated objects in metres, and one file that is not a mesh (the catalogue's and formclosure-batch's
    tests)."""
    folder = tmp_path_factory.mktemp("catalogue")
    trimesh.creation.box(extents=(0.1, 0.06, 0.04)).export(folder / "box.stl")
    trimesh.creation.cylinder(0.03, 0.12, sections=10).export(folder / "cylinder.stl")
    trimesh.creation.icosphere(1, radius=0.05).export(folder / "sphere.obj")
    (folder / "broken.stl").write_bytes(b"solid broken\nfacet normal 0 0 1\n")
    return folder


def _within(seconds, work, fifos=()):
    """Run ``work()`` in a thread; fail if it has not returned after ``seconds`` (a read blocked on one
    of ``fifos`` is then released by opening its write end, so that the thread ends)."""
    import os
    import threading
    box = {}

    def run():
        try:
            box["value"] = work()
        except BaseException as exc:  # noqa: B902  (re-raised in the test's thread)
            box["error"] = exc

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    thread.join(seconds)
    if thread.is_alive():
        for fifo in fifos:
            try:
                os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
            except OSError:
                pass
        thread.join(5)
        pytest.fail(f"still blocked after {seconds} s")
    if "error" in box:
        raise box["error"]
    return box["value"]


@pytest.fixture(scope="session")
def within():
    """``within(seconds, work, fifos=())``: ``work()``'s value, or the test fails when it has not returned
    after ``seconds`` (a read blocked on one of ``fifos`` is then released, so that its thread ends)."""
    return _within


@pytest.fixture
def held_part_reads(monkeypatch):
    """The grasp database's part reads held up until ``release`` is set: ``(started, release)``, two
    :class:`threading.Event`; ``started`` is set when a read has begun.  Released at the end."""
    import threading

    from formclosure_ros.ros import database_source  # imported here: the solver's tests import no ROS
    started, release = threading.Event(), threading.Event()
    real = database_source.read_part

    def held(*args):
        started.set()
        assert release.wait(20.0)
        return real(*args)

    monkeypatch.setattr(database_source, "read_part", held)
    try:
        yield started, release
    finally:
        release.set()
