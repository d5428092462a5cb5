"""Fixtures of the catalogue's tests: the options and (fingers, mu) pairs they plan with, and a database's
rows in a comparable form.  The meshes they plan on (``meshes``) are in ``test/conftest.py``, shared with
the tests of ``formclosure-batch``."""

import pytest

from formclosure_ros.catalogue import grasp_rows
from formclosure_ros.common.options import PlanOptions


@pytest.fixture(scope="session")
def OPTIONS():
    """Three ranked grasps per plan, from the search alone (no epsilon ascent: a plan that ends before its
    time limit is the same on every machine, which the catalogue's tests compare)."""
    return PlanOptions(max_grasps=3, ascent_patience=0)


@pytest.fixture(scope="session")
def PAIRS():
    """3 and 4 fingers at mu 0.5."""
    return grasp_rows.combinations([3, 4], [0.5])


def _canonical(database):
    """Every row of a database without its timing, in a fixed order."""
    rows = [r for key in database.keys() for r in database.query(*key, status=None)]
    return sorted(tuple((k, repr(v)) for k, v in r.items() if k not in ("plan_seconds", "mesh_path"))
                  for r in rows)


@pytest.fixture(scope="session")
def canonical():
    """``canonical(database)``: every row of a database without its timing, in a fixed order."""
    return _canonical
