"""The README's picture: the best of three ranked grasps of four fingertips on a bottle standing on a table.

    python tools/readme_figure.py [OUT.png [HAND.png]]
        (make figure: docs/images/ranked-grasp.png and docs/images/hand-grasp.png)

Headless (matplotlib's Agg canvas, no display). The bottle is a solid of revolution of 20 flat sides,
22.5 cm tall and 7.4 cm wide, standing on the plane z = 0 (a support: no contact on it or near it);
the fingertips are spheres of 8 mm, mu = 0.5.
"""

from __future__ import annotations

import pathlib
import sys

import numpy as np
import trimesh

from formclosure_ros.cli.plotting import plot_grasp
from formclosure_ros.common.options import PlanOptions
from formclosure_ros.geometry.mesh import GraspObject, object_from_arrays
from formclosure_ros.planning.request import plan_grasp
from formclosure_ros.scene.model import Scene

ROOT = pathlib.Path(__file__).resolve().parents[1]
FIGURE = ROOT / "docs" / "images" / "ranked-grasp.png"
#: The bottle's profile: (radius, height) in metres, from the bottom's centre to the cap's.
PROFILE = ((0.0, 0.0), (0.034, 0.0), (0.037, 0.006), (0.037, 0.13), (0.032, 0.155), (0.02, 0.175),
           (0.0135, 0.19), (0.0135, 0.215), (0.015, 0.218), (0.015, 0.225), (0.0, 0.225))
OPTIONS = PlanOptions(finger_count=4, friction_coefficient=0.5, fingertip_radius=0.008, max_grasps=3)
TABLE = (0.0, 0.0, 1.0, 0.0)  # z >= 0
HAND_FIGURE = ROOT / "docs" / "images" / "hand-grasp.png"
HAND_TIPS = ("finger0_tip", "finger1_tip", "finger2_tip", "thumb_tip")
HAND_OPTIONS = PlanOptions(finger_count=4, friction_coefficient=0.5, fingertip_radius=0.009, max_grasps=3)


def bottle() -> GraspObject:
    """The bottle, as a mesh a stack would send (``object_from_arrays``)."""
    mesh = trimesh.creation.revolve(np.array(PROFILE), sections=20)
    return object_from_arrays(mesh.vertices, mesh.faces, name="bottle")


def render(path: str | pathlib.Path = FIGURE):
    """Plan and draw; returns the plan's result and the figure."""
    obj, scene = bottle(), Scene().with_support(TABLE)
    result = plan_grasp(obj, None, OPTIONS, scene=scene)
    if not result.success:
        raise RuntimeError(f"no grasp to draw: {result.message}")
    title = (f"the best of {len(result.grasps)} ranked grasps: epsilon {result.epsilon:.3g}\n"
             f"{OPTIONS.finger_count} fingertips of {OPTIONS.fingertip_radius * 1000:g} mm, "
             f"mu = {OPTIONS.friction_coefficient:g}, a bottle on a table")
    return result, plot_grasp(obj, result, OPTIONS, path, title=title, scene=scene)


def can() -> GraspObject:
    """A can 6.6 cm wide and 11 cm tall (24 flat sides) standing on the plane z = 0."""
    mesh = trimesh.creation.cylinder(0.033, 0.11, sections=24)
    mesh.apply_translation((0.0, 0.0, 0.055))
    return object_from_arrays(mesh.vertices, mesh.faces, name="can")


def render_hand(path: str | pathlib.Path = HAND_FIGURE):
    """The four-finger test hand on a can standing on the table: plan and draw."""
    from formclosure_ros.hand.model import HandModel
    hand = HandModel.load(str(ROOT / "hands" / "four_finger_hand.urdf"), HAND_TIPS, fingertip_radius=0.009)
    obj, scene = can(), Scene().with_support(TABLE)
    result = plan_grasp(obj, None, HAND_OPTIONS, scene=scene, hand=hand)
    if not result.success:
        raise RuntimeError(f"no hand grasp to draw: {result.message}")
    title = (f"the four-finger test hand's best of {len(result.grasps)} grasps: epsilon {result.epsilon:.3g}"
             f"\na can of 6.6 x 11 cm on a table, mu = {HAND_OPTIONS.friction_coefficient:g}")
    return result, plot_grasp(obj, result, HAND_OPTIONS, path, title=title, scene=scene, hand=hand,
                              view=(25.0, 35.0))


if __name__ == "__main__":
    out = sys.argv[1] if len(sys.argv) > 1 else FIGURE
    result, _ = render(out)
    print(f"{out}: {result.message}")
    if len(sys.argv) > 2:
        result, _ = render_hand(sys.argv[2])
        print(f"{sys.argv[2]}: {result.message}")
