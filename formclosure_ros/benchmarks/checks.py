"""Independent checks of a claimed grasp, for the tests and the benchmarks: they live in
:mod:`formclosure_ros.core.verification` (the grasp catalogue verifies with them too)."""

from formclosure_ros.core.verification import PROBE, contact_problems, grasp_problems, winding_number

__all__ = ["PROBE", "contact_problems", "grasp_problems", "winding_number"]
