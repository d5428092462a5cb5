"""Hand grasps: how often a hand gets a hand-feasible form-closure grasp, how soon, every posture checked.

``python -m formclosure_ros.benchmarks.hands [--quick] [--json FILE]`` (also part of ``make benchmark``);
``--hand URDF --fingertip-links L1 L2 ... --fingertip-radius R`` adds a hand of your own (a real one).

The setting is issue 23's: objects of graspable size for the hand, their largest side 40%, 80% and 120% of
the hand's span (:attr:`~formclosure_ros.hand.model.HandModel.span`, the open hand): the objects of
:mod:`formclosure_ros.benchmarks.real_objects` scaled so, mu 0.5, ``max_planning_time`` 5 s, one grasp.
Per case: whether a grasp was found, the time to the first (``first_grasp``), and the independent check of
it: a Pinocchio model of the URDF alone puts each fingertip ball touching the object at its contact
(within 1 mm, by trimesh's closest point), no link's collision geometry (sampled by trimesh) deeper than
1 mm in the object (inside by the generalized winding number, as deep as trimesh's distance to the
surface; at the grasp and at the pre-grasp), joints within the file's limits, and the closure check of
:func:`~formclosure_ros.solver.verification.contact_problems`.  The targets: a grasp for at least 80% of
the objects, median first grasp at most 1 s, no false claim.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import trimesh

from formclosure_ros.benchmarks.real_objects import objects
from formclosure_ros.common.exceptions import InvalidInputError
from formclosure_ros.common.options import PlanOptions
from formclosure_ros.geometry.mesh import object_from_mesh
from formclosure_ros.hand.collision import surface_samples
from formclosure_ros.hand.model import HandModel
from formclosure_ros.planning.request import plan_grasp
from formclosure_ros.solver.verification import contact_problems, winding_number

HANDS_DIR = Path(__file__).resolve().parents[2] / "hands"
#: The test hands: (name, URDF, fingertip links, fingertip radius).
TEST_HANDS = (
    ("three-finger test hand", HANDS_DIR / "three_finger_hand.urdf",
     ("finger0_tip", "finger1_tip", "finger2_tip"), 0.009),
    ("four-finger test hand", HANDS_DIR / "four_finger_hand.urdf",
     ("finger0_tip", "finger1_tip", "finger2_tip", "thumb_tip"), 0.009),
)
#: The objects' largest side, as shares of the hand's span.
SIZES = (0.4, 0.8, 1.2)
TIME_LIMIT = 5.0


def _scaled(source, size: float) -> trimesh.Trimesh:
    """The object's mesh as given (a soup stays a soup), centred, its largest side ``size``."""
    mesh = trimesh.load(source, force="mesh", process=False) if isinstance(source, Path) else source.copy()
    mesh.apply_translation(-mesh.bounding_box.centroid)
    mesh.apply_scale(size / max(mesh.extents))
    return mesh


def posture_problems(urdf: str, radius: float, posture, contacts: np.ndarray, mesh: trimesh.Trimesh,
                     package_dirs=()) -> list[str]:
    """What is wrong with a returned hand posture, from the URDF's text, Pinocchio and trimesh alone."""
    model = pin.buildModelFromXML(urdf, pin.JointModelFreeFlyer())
    geometry = pin.buildGeomFromUrdfString(model, urdf, pin.GeometryType.COLLISION,
                                           package_dirs=list(package_dirs))
    data, gdata = model.createData(), geometry.createData()
    problems = []
    lower, upper = model.lowerPositionLimit[7:], model.upperPositionLimit[7:]
    for what, position, joints in (("grasp", posture.position, posture.positions),
                                   ("pre-grasp", posture.pre_grasp_position, posture.pre_grasp_positions)):
        if ((joints < lower - 1e-9) | (joints > upper + 1e-9)).any():
            problems.append(f"{what}: a joint beyond its limits")
        q = np.concatenate([position, posture.orientation, joints])
        pin.framesForwardKinematics(model, data, q)
        pin.updateGeometryPlacements(model, data, geometry, gdata, q)
        if what == "grasp":
            centres = np.array([data.oMf[model.getFrameId(link)].translation for link in posture.fingers])
            nearest, distance, _ = trimesh.proximity.closest_point(mesh, centres)
            off = np.linalg.norm(nearest - contacts, axis=1)
            if off.max() > 1e-3 or np.abs(distance - radius).max() > 1e-3:
                problems.append(f"a fingertip ball touches {off.max():.2e} m off its contact")
        for k, g in enumerate(geometry.geometryObjects):
            points = surface_samples(g.geometry, k)
            if points is None:
                continue
            points = points @ gdata.oMg[k].rotation.T + gdata.oMg[k].translation
            depth = _depth(mesh, points)
            if depth > 1e-3 + 1e-9:
                problems.append(f"{what}: {model.frames[g.parentFrame].name} {depth:.2e} m inside")
    return problems


def _depth(mesh: trimesh.Trimesh, points: np.ndarray) -> float:
    """The deepest of ``points`` inside the mesh's solid: inside by the generalized winding number (right
    for soups of open surfaces too, where a ray's sign is not), as deep as its distance to the surface."""
    inside = winding_number(mesh.vertices, mesh.faces, points) > 0.5
    if not inside.any():
        return 0.0
    _, distance, _ = trimesh.proximity.closest_point(mesh, points[inside])
    return float(distance.max())


def run(quick: bool = False, extra: tuple | None = None) -> dict:
    """Every hand, object and size; the rows and a summary per hand."""
    hands = list(TEST_HANDS) + ([extra] if extra is not None else [])
    items = objects(quick=True)[:5 if quick else None]
    rows = []
    for name, urdf, links, radius in hands:
        hand = HandModel.load(str(urdf), links, fingertip_radius=radius,
                              package_dirs=[str(Path(urdf).resolve().parent)])
        for object_name, source in items:
            for share in SIZES[1:2] if quick else SIZES:
                options = PlanOptions(finger_count=len(links), friction_coefficient=0.5,
                                      fingertip_radius=radius, max_planning_time=TIME_LIMIT)
                try:
                    obj = object_from_mesh(_scaled(source, share * hand.span))
                    result = plan_grasp(obj, None, options, hand=hand)
                except InvalidInputError as exc:
                    rows.append({"hand": name, "object": object_name, "size": share, "error": str(exc)})
                    continue
                problems = []
                if result.success:
                    problems = contact_problems(obj, result.face_indices, result.contact_points,
                                                result.torque_scale, options)
                    problems += posture_problems(hand.urdf, radius, result.hand, result.contact_points,
                                                 obj.mesh, hand.package_dirs)
                rows.append({"hand": name, "object": object_name, "size": share, "error": None,
                             "found": result.success, "first_grasp_s": result.timings.get("first_grasp"),
                             "epsilon": float(result.epsilon), "false_claim": bool(problems),
                             "problems": problems, "rejected": dict(result.hand_rejections),
                             "contacts": np.asarray(result.contact_points).tolist(),
                             "hand_posture": None if result.hand is None else result.hand.to_dict()})
    return {"cases": rows, "summary": {name: summary([r for r in rows if r["hand"] == name])
                                       for name, *_ in hands}}


def summary(rows: list[dict]) -> dict:
    cases = [r for r in rows if not r["error"]]
    firsts = [r["first_grasp_s"] for r in cases if r["found"]]
    return {"cases": len(cases), "found": sum(r["found"] for r in cases),
            "share": sum(r["found"] for r in cases) / len(cases) if cases else float("nan"),
            "false_claims": sum(r["false_claim"] for r in cases),
            "median_first_grasp_s": statistics.median(firsts) if firsts else float("nan")}


def text_report(results: dict) -> str:
    lines = [f"Hands on objects of {', '.join(f'{100 * s:g}%' for s in SIZES)} of their span; mu 0.5, "
             f"{TIME_LIMIT:g} s, targets: 80% found, median first grasp <= 1 s, no false claim"]
    for hand, s in results["summary"].items():
        lines.append(f"{hand:28s} found {s['found']}/{s['cases']} ({100 * s['share']:.0f}%), false claims "
                     f"{s['false_claims']}, median first grasp {1e3 * s['median_first_grasp_s']:.0f} ms")
        for r in (r for r in results["cases"] if r["hand"] == hand):
            if r["error"]:
                lines.append(f"  {r['object'][:44]:44s} {100 * r['size']:4.0f}%  REFUSED: {r['error'][:60]}")
                continue
            first = "-" if r["first_grasp_s"] is None else f"{1e3 * r['first_grasp_s']:.0f} ms"
            false = "FALSE: " + "; ".join(r["problems"]) if r["false_claim"] else ""
            lines.append(f"  {r['object'][:44]:44s} {100 * r['size']:4.0f}%  "
                         f"{'found' if r['found'] else '-':5s}  {first:>8s}  {false}")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m formclosure_ros.benchmarks.hands",
                                     description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="5 objects at 80% of the span")
    parser.add_argument("--json", help="also write the figures as JSON")
    parser.add_argument("--hand", metavar="URDF", help="a hand of your own, beside the test hands")
    parser.add_argument("--fingertip-links", metavar="LINK", nargs="+")
    parser.add_argument("--fingertip-radius", metavar="R", type=float, default=0.01)
    args = parser.parse_args(argv)
    extra = None
    if args.hand:
        extra = (Path(args.hand).stem, Path(args.hand), tuple(args.fingertip_links or ()),
                 args.fingertip_radius)
    results = run(quick=args.quick, extra=extra)
    print(text_report(results))
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
