"""``formclosure-plan``: plan a form-closure grasp on a mesh from the command line.

Examples
--------
::

    formclosure-plan meshes/example1_cube.obj                       # faces chosen automatically
    formclosure-plan meshes/example1_cube.obj --preset paper --faces 0 1 2 3
    formclosure-plan meshes/example1_cube.obj --preset paper --faces 0 1 2 3 \\
        --initial=2,1.9,-1.8 --initial=-1.9,2,-1.8 --initial=1.5,1.8,2 --initial=1.9,-2,1.9
    formclosure-plan meshes/example1_cube.obj --list-faces --json

Every plan option is a flag of the same name (``--friction-coefficient``, ...; the older spellings
``--mu``, ``--method``, ``--max-time``, ``--restarts``, ``--refine`` and ``--fingers`` still work), with the
library's and the node's defaults; ``--preset paper`` puts the paper's settings under the flags given.

Exit codes: 0 form closure found, 1 the plan ran but found none (``not_found``
or ``infeasible``), 2 bad input (one line on stderr).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import os
import sys
from typing import TYPE_CHECKING

import numpy as np

from formclosure_ros.cli.arguments import (OneLineParser, UsageError, add_hand_arguments, add_option,
                                           broken_pipe, command_line_hand, point_argument)
from formclosure_ros.common.exceptions import InvalidInputError
from formclosure_ros.common.options import PLAN_OPTIONS, PRESETS, PlanOptions

if TYPE_CHECKING:
    from formclosure_ros.common.result import PlanResult

# The solver (trimesh, scipy, OSQP, HiGHS: the bulk of the imports) is imported when a mesh is read, so
# that --help and bad arguments answer without it.

PROG = "formclosure-plan"

EXIT_FORM_CLOSURE = 0
EXIT_NO_FORM_CLOSURE = 1
EXIT_BAD_INPUT = 2


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``formclosure-plan``: the request's inputs, then one flag per plan option."""
    p = OneLineParser(prog=PROG, description=(
        "Fingertip positions for a form-closure grasp on chosen faces of a polyhedral mesh "
        "(Ding, Liu and Wang, ICRA 2001). Exit status: 0 form closure found, 1 none found "
        "(not_found or infeasible), 2 bad input."))
    p.add_argument("mesh", metavar="MESH", help="mesh file (STL, OBJ, PLY, OFF, ...)")
    what = p.add_mutually_exclusive_group()
    what.add_argument("--faces", metavar="I", type=int, nargs="+",
                      help="one face index per finger, at least 3 (see --list-faces); without it, "
                           "--finger-count faces are chosen automatically")
    what.add_argument("--list-faces", action="store_true", help="list the mesh's planar faces and exit")
    p.add_argument("--initial", metavar="X,Y,Z", type=point_argument, action="append",
                   help="initial contact point, once per finger in face order; write --initial=X,Y,Z "
                        "(default: the 'good' initial grasp of eq. (14))")
    p.add_argument("--mesh-scale", metavar="S", type=float, nargs="+", default=[1.0],
                   help="factors of the mesh's coordinates, 1 or 3 (x y z), as a URDF <mesh scale>: 0.001 "
                        "for a mesh in millimetres; every answer is in the scaled units (default: 1)")
    p.add_argument("--largest-body", action="store_true",
                   help="for a mesh of bodies that do not touch, plan on the largest (the others are named) "
                        "instead of refusing it")
    p.add_argument("--scene", metavar="FILE.yaml",
                   help="obstacles and support planes around the object, in the mesh's frame (the fields of "
                        "moveit_msgs/CollisionObject; see docs/scene.md)")
    p.add_argument("--support-plane", metavar=("A", "B", "C", "D"), type=float, nargs=4,
                   help="the object rests on the plane Ax + By + Cz + D = 0 of the mesh's frame (the object "
                        "where it is >= 0): no contact on it, no fingertip below it")
    p.add_argument("--resting", action="store_true",
                   help="plan for the object lying in its most stable pose on a plane (trimesh's stable "
                        "poses): that plane is a support")
    p.add_argument("--preset", choices=sorted(PRESETS),
                   help="named settings under the flags given: 'paper' is the paper's method exactly "
                        f"({', '.join(f'{k}={v}' for k, v in PRESETS['paper'].items())})")
    add_hand_arguments(p)
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.add_argument("--plot", metavar="FILE.png",
                   help="write a figure: |PO| - |PQ| per iteration and a 3D view of the grasp")
    options = p.add_argument_group("plan options (the same names, defaults and ranges as the node's "
                                   "parameters)")
    for opt in PLAN_OPTIONS:
        add_option(options, opt)
    return p


def plan_options(args: argparse.Namespace) -> PlanOptions:
    """The options of a command line: the preset (if any), then the flags given."""
    given = {opt.name: getattr(args, opt.name) for opt in PLAN_OPTIONS if hasattr(args, opt.name)}
    if args.preset:
        return PlanOptions.preset(args.preset, **given)
    return PlanOptions(**given)


def main(argv: list[str] | None = None) -> int:
    """Run ``formclosure-plan``.

    Parameters
    ----------
    argv : list of str, optional
        Command-line arguments without the program name; ``sys.argv[1:]``
        by default.

    Returns
    -------
    int
        Exit status: 0 when a form-closure grasp was found (or the faces were
        listed), 1 when the plan ran but found none (status ``not_found`` or
        ``infeasible``), 2 for bad input, reported as one line on stderr
        prefixed ``formclosure-plan: error:``; 141 when the output pipe closed
        (``formclosure-plan ... | head``), quietly.
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        code = list_faces(args) if args.list_faces else plan(args)
        sys.stdout.flush()  # here, not at exit: a closed pipe is reported below, not as a traceback
        return code
    except (UsageError, InvalidInputError) as exc:
        print(f"{PROG}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:
        return broken_pipe()
    except SystemExit as exc:  # --help
        return exc.code if isinstance(exc.code, int) else EXIT_BAD_INPUT


# -- subcommands --------------------------------------------------------------------------------------
def list_faces(args: argparse.Namespace) -> int:
    """``--list-faces``: print the planar faces of the mesh as a table or JSON."""
    from formclosure_ros.geometry.mesh import load_object
    obj = load_object(args.mesh, scale=args.mesh_scale, largest_body=args.largest_body)
    faces = [face_to_dict(f) for f in obj.faces]
    if args.json:
        print(json.dumps(faces))
        return EXIT_FORM_CLOSURE
    print(f"{args.mesh}: {len(faces)} faces, centre of mass {_vec(obj.center_of_mass)} "
          f"({obj.center_of_mass_source}), characteristic length {obj.characteristic_length:.6g}")
    print(f"surface: {obj.report.summary()}")
    print(f"{'index':>5}  {'outward normal':<26}  {'offset':>10}  {'area':>10}  {'centroid':<32}  "
          f"{'vertices':>8}  convex")
    for f in faces:
        print(f"{f['index']:>5}  {_vec(f['normal'], 3):<26}  {f['offset']:>10.4g}  {f['area']:>10.4g}  "
              f"{_vec(f['centroid']):<32}  {len(f['vertices']):>8}  {'yes' if f['convex'] else 'no'}")
    return EXIT_FORM_CLOSURE


def plan(args: argparse.Namespace) -> int:
    """Plan a grasp: load, choose faces, solve, print (and plot)."""
    if args.plot is not None:
        _check_plot_path(args.plot)
    options = plan_options(args)
    if args.faces is None and args.initial:
        raise InvalidInputError("--initial needs --faces: initial points are given in face order")
    from formclosure_ros.geometry.mesh import load_object
    from formclosure_ros.planning.request import plan_grasp
    obj = load_object(args.mesh, scale=args.mesh_scale, largest_body=args.largest_body)
    scene, resting = command_line_scene(args, obj)
    hand = command_line_hand(args, options.fingertip_radius)
    result = plan_grasp(obj, args.faces, options, initial_points=args.initial, scene=scene, hand=hand)
    if args.plot is not None:
        from formclosure_ros.cli.plotting import plot_plan  # imports matplotlib: only when asked for
        try:
            plot_plan(obj, result, options, args.plot, scene, hand)
        except OSError as exc:
            raise InvalidInputError(f"cannot write plot file {args.plot}: {exc.strerror or exc}") from None
    if args.json:
        out = result.to_dict()
        out["mesh"] = args.mesh
        out["surface"] = obj.report.to_dict()
        out["options"] = dict(options.as_dict(), initial_points=args.initial and
                              [list(p) for p in args.initial])
        out["scene"] = None if scene is None else scene.describe()
        if resting is not None:
            out["resting"] = resting
        print(json.dumps(_finite(out), allow_nan=False))
    else:
        print_result(args.mesh, result)
    return EXIT_FORM_CLOSURE if result.success else EXIT_NO_FORM_CLOSURE


def command_line_scene(args: argparse.Namespace, obj) -> tuple:
    """The scene of ``--scene``, ``--support-plane`` and ``--resting`` (None without any), and the resting
    pose's JSON (``support_plane``, ``transform``, ``probability``) with ``--resting``."""
    from formclosure_ros.scene.model import Scene
    scene = Scene.from_yaml(args.scene) if args.scene else None
    if args.support_plane:
        scene = (scene or Scene()).with_support(args.support_plane)
    resting = None
    if args.resting:
        from formclosure_ros.scene.resting import resting_support
        plane, transform, probability = resting_support(obj)
        scene = (scene or Scene()).with_support(plane)
        resting = {"support_plane": plane.tolist(), "transform": transform.tolist(),
                   "probability": probability}
    return scene, resting


# -- output -----------------------------------------------------------------------------------------
def face_to_dict(face) -> dict:
    """A face as a JSON-ready dict (the ``--list-faces --json`` schema)."""
    return {
        "index": int(face.index),
        "normal": np.asarray(face.normal, dtype=float).tolist(),
        "offset": float(face.offset),
        "centroid": np.asarray(face.centroid, dtype=float).tolist(),
        "area": float(face.area),
        "convex": bool(face.convex),
        "vertices": np.asarray(face.vertices, dtype=float).tolist(),
        "region_vertices": np.asarray(face.region_vertices, dtype=float).tolist(),
    }


def print_result(mesh: str, result: "PlanResult") -> None:
    """The human-readable report of a plan."""
    print(f"status: {result.status.value}")
    print(f"message: {result.message}")
    print(f"mesh: {mesh}, faces {' '.join(map(str, result.face_indices))}")
    if result.fingertip_poses:
        print("contact points and fingertip poses (mesh frame; position = fingertip centre; quaternion "
              "x y z w, z axis along the inward normal):")
        for j, (face, point, pose) in enumerate(zip(result.face_indices, result.contact_points,
                                                    result.fingertip_poses)):
            contact = "" if np.allclose(point, pose.position) else f"contact {_vec(point)}  "
            print(f"  finger {j} on face {face}: {contact}position {_vec(pose.position)}  "
                  f"orientation {_vec(pose.orientation)}")
    print(f"iterations: {result.iterations} (starts {result.starts_used}, QP solves {result.qp_solves}, "
          f"termination {result.termination})")
    starts = sorted({r.start for r in result.history})
    for s in starts:
        values = " ".join(f"{r.distance_difference:.4g}" for r in result.history if r.start == s)
        label = "|PO| - |PQ|" if len(starts) == 1 else f"|PO| - |PQ| (start {s})"
        print(f"{label}: {values}")
    if not starts:
        print("|PO| - |PQ|: (no grasp tested)")
    print(f"epsilon: {result.epsilon:.4g}")
    if result.hand is not None:
        h = result.hand
        print(f"hand: {h.frame} at {_vec(h.position)} orientation {_vec(h.orientation)}; fingers "
              f"{' '.join(h.fingers)}")
        print("  joints: " + ", ".join(f"{n} {p:.4g}" for n, p in zip(h.joint_names, h.positions)))
        print(f"  pre-grasp: {h.approach_distance:.4g} back along {_vec(h.approach_direction, 3)}, joints "
              + " ".join(f"{p:.4g}" for p in h.pre_grasp_positions))
    if len(result.grasps) > 1:
        print("ranked grasps (best epsilon first):")
        for k, grasp in enumerate(result.grasps):
            contacts = " ".join(_vec(p) for p in grasp.contact_points)
            print(f"  {k}: faces {' '.join(map(str, grasp.face_indices))}, epsilon {grasp.epsilon:.4g}, "
                  f"contacts {contacts}")
    print(f"torque scale: {result.torque_scale:.6g}")
    print(f"centre of mass: {_vec(result.center_of_mass)} ({result.center_of_mass_source})")
    print(f"solve time: {1000.0 * result.timings.get('solve', float('nan')):.1f} ms")


def _vec(values, digits: int = 4) -> str:
    """``(x, y, z)`` with fixed decimals and no negative zeros."""
    texts = []
    for v in values:
        t = f"{float(v):.{digits}f}"
        texts.append(t.lstrip("-") if float(t) == 0.0 else t)
    return "(" + ", ".join(texts) + ")"


def _finite(value):
    """Replace non-finite floats by None, recursively (strict JSON)."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _check_plot_path(path: str) -> None:
    """Fail before planning if the figure cannot be written there."""
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise InvalidInputError(f"cannot write plot file {path}: directory {folder} does not exist")
    if os.path.isdir(path):
        raise InvalidInputError(f"cannot write plot file {path}: it is a directory")
    if not path.lower().endswith(".png"):
        raise InvalidInputError(f"plot file must end in .png, got {path}")
    if importlib.util.find_spec("matplotlib") is None:
        raise InvalidInputError("--plot needs matplotlib (the 'plot' extra: "
                                "pip install 'formclosure_ros[plot]')")


if __name__ == "__main__":
    sys.exit(main())
