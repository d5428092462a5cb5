"""A grasp catalogue: the ranked grasps of one object, verified, as rows of the grasp database.

:func:`object_rows` is the unit of work of ``formclosure-batch`` (one Dask task per object): it reads the
mesh, then for each requested finger count and friction coefficient chooses the faces automatically and
plans up to ``max_grasps`` ranked grasps (:func:`formclosure_ros.planning.request.plan_grasp`, exactly as
the node and the CLI plan a request without faces).  Every grasp is checked by the independent checks of
:mod:`formclosure_ros.solver.verification` before it becomes a row; a grasp that fails them is dropped and
counted.  One row per grasp (``status`` ``"grasp"``, ``rank`` 0 = best); a combination without a grasp
gives one ``"no_grasp"`` row with the planner's message, an object that cannot be read one ``"failed"``
row with the reason, so that a batch records everything it tried and a resumed batch skips it.

A row is keyed by ``mesh_sha256`` (the file's bytes), ``fingers``, ``mu`` and ``options_hash``: the hash
of every plan option except the time limit, and of :data:`SOLVER_VERSION`.  The same file with the same
options gives the same rows (the planner is seeded by ``seed``), as long as no plan reaches its time
limit (``time_limited`` says when one did).  Points and poses are in the mesh file's frame and units.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import threading
import time
from pathlib import Path
from typing import Sequence

import numpy as np

from formclosure_ros.common.budget import Budget
from formclosure_ros.common.exceptions import InvalidInputError, PlanningStopped
from formclosure_ros.common.files import open_regular
from formclosure_ros.common.options import PlanOptions
from formclosure_ros.common.outcomes import Termination
from formclosure_ros.geometry.mesh import GraspObject, check_scale, load_object
from formclosure_ros.planning.auto_faces import SAMPLING_SHARE
from formclosure_ros.planning.request import plan_grasp
from formclosure_ros.scene.fingertip import Fingertip, support_clearance
from formclosure_ros.scene.model import Scene
from formclosure_ros.scene.resting import resting_support
from formclosure_ros.solver.verification import contact_problems, fingertip_problems

#: The packages whose code makes a row: a change to any of them makes earlier rows another version's.
PLANNING_PACKAGES = ("common", "geometry", "solver", "scene", "planning", "catalogue")


def _solver_version() -> str:
    """The package version and a hash of the Python sources of :data:`PLANNING_PACKAGES` (the same in
    the source tree and an install): a change of the code that plans makes earlier rows another
    version's, which the node does not serve and a batch plans again."""
    package = Path(__file__).resolve().parents[1]
    digest = hashlib.sha256()
    for source in sorted(s for p in PLANNING_PACKAGES for s in package.glob(f"{p}/*.py")):
        digest.update(source.name.encode() + b"\0" + source.read_bytes())
    return f"formclosure_ros 0.1.0 ({digest.hexdigest()[:12]})"


#: Rows of another version are not served (nor skipped by a batch): see :func:`_solver_version`.
SOLVER_VERSION = _solver_version()
#: Options that do not enter ``options_hash``: they bound the work, not the answer.
UNHASHED_OPTIONS = ("max_planning_time",)
#: The columns of a row, in order.
COLUMNS = ("mesh_sha256", "mesh_path", "status", "reason", "fingers", "mu", "cone_edges", "torque_scale",
           "options_hash", "solver_version", "rank", "epsilon", "distance_difference", "face_indices",
           "contact_points", "fingertip_poses", "triangles", "bodies", "extent", "time_limited",
           "unverified_dropped", "options_json", "plan_seconds")


def file_sha256(path: str | Path) -> str:
    """SHA-256 of a regular file's bytes (hex), read in 1 MiB blocks; anything but a regular file is an
    OSError (:func:`~formclosure_ros.common.files.open_regular`), never opened."""
    digest = hashlib.sha256()
    with open_regular(path) as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def timeout_reason(seconds: float) -> str:
    """The reason of the ``"failed"`` rows of a mesh that reached its time limit."""
    return f"timed out after {seconds:g} s"


def load_key(mesh_scale=(1.0,), largest_body: bool = False, scene: str | None = None,
             resting: bool = False) -> tuple:
    """How a mesh was loaded and placed, as a key part: ``()`` for the file as it is, else its ``(name,
    value)`` pairs that differ from that (a mesh scale other than 1, the largest body, a scene's YAML
    text, resting in its most stable pose)."""
    scale = tuple(float(f) for f in check_scale(mesh_scale))
    items = []
    if scale != (1.0, 1.0, 1.0):
        items.append(("mesh_scale", scale))
    if largest_body:
        items.append(("largest_body", True))
    if scene:
        Scene.from_text(scene)   # refused here, not by every task
        items.append(("scene", scene))
    if resting:
        items.append(("resting", True))
    return tuple(items)


def placed_scene(obj: GraspObject, load: tuple) -> Scene | None:
    """The scene of a :func:`load_key` for a loaded object (None without one)."""
    loading = dict(load)
    scene = Scene.from_text(loading["scene"]) if loading.get("scene") else None
    if loading.get("resting"):
        scene = (scene or Scene()).with_support(resting_support(obj)[0])
    return scene


def row_load(row: dict) -> tuple:
    """The :func:`load_key` a row was planned with (read back from its ``options_json``)."""
    stored = json.loads(row["options_json"]) if row.get("options_json") else {}
    return load_key(stored.get("mesh_scale", (1.0,)), stored.get("largest_body", False), stored.get("scene"),
                    stored.get("resting", False))


def describe_load(load: tuple) -> str:
    """A :func:`load_key` as text (``"mesh_scale 0.001 0.001 0.001, largest_body"``; empty for the file
    as it is)."""
    def text(name, value):
        if value is True:
            return name
        if name == "scene":
            return f"scene {Scene.from_text(value).describe()}"
        return f"{name} {' '.join(f'{v:g}' for v in value)}"
    return ", ".join(text(name, value) for name, value in load)


def hashed_options(options: PlanOptions, load: tuple = ()) -> dict:
    """The options ``options_hash`` covers (all but :data:`UNHASHED_OPTIONS`) and the mesh's
    :func:`load_key` when it has one, JSON-ready."""
    hashed = {k: v for k, v in dataclasses.asdict(options).items() if k not in UNHASHED_OPTIONS}
    return {**hashed, **{k: list(v) if isinstance(v, tuple) else v for k, v in load}}


@functools.lru_cache(maxsize=256)
def options_hash(options: PlanOptions, load: tuple = ()) -> str:
    """A short hash of :func:`hashed_options` and :data:`SOLVER_VERSION` (16 hex digits)."""
    return hash_of(hashed_options(options, load))


def hash_of(hashed: dict) -> str:
    """The :func:`options_hash` of a :func:`hashed_options` dict (as a row's ``options_json`` holds it)."""
    text = json.dumps({"options": hashed, "solver": SOLVER_VERSION}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def ranking_hash(hashed: dict) -> str:
    """The hash of a :func:`hashed_options` dict without ``max_grasps``: the same for every number of
    grasps asked of one ranking (the first ``k`` rows of a plan asked for ``n >= k`` are its prefix)."""
    return hash_of({k: v for k, v in hashed.items() if k != "max_grasps"})


def combination_options(options: PlanOptions, fingers: int, mu: float) -> PlanOptions:
    """``options`` for one finger count and friction coefficient of a batch."""
    return dataclasses.replace(options, finger_count=int(fingers), friction_coefficient=float(mu))


def combinations(fingers: Sequence[int], mus: Sequence[float]) -> list[tuple[int, float]]:
    """Every (finger count, friction coefficient) pair of a batch, in order."""
    return [(int(f), float(mu)) for f in fingers for mu in mus]


def object_rows(path: str, pairs: Sequence[tuple[int, float]], options: PlanOptions,
                mesh_sha256: str | None = None, max_triangles: int | None = None,
                time_limit: float | None = None, max_pieces: int | None = None,
                load: tuple = ()) -> list[dict]:
    """The rows of one mesh file: its verified ranked grasps for every (finger count, ``mu``) pair.

    Parameters
    ----------
    path
        The mesh file (anything but a regular file is a ``"failed"`` row, and is never opened).
    pairs
        Finger counts and friction coefficients to plan (see :func:`combinations`).
    options
        Plan options (``max_grasps`` grasps are asked for each pair).
    mesh_sha256
        The file's hash if the caller has it (else it is computed here).
    max_triangles, max_pieces
        Refuse larger meshes, or meshes of more separate pieces (a ``"failed"`` row).
    load
        How the mesh is loaded (:func:`load_key`: its scale, the largest body); part of the rows' key.
    time_limit
        Seconds for the whole mesh: a plan still running then is cancelled (the planner's ``cancel``)
        and the mesh is ``"failed"`` (:func:`timeout_reason`).  Reading, hashing and loading the mesh,
        one iteration of the search and the independent checks are not interrupted: the limit is seen
        after them.

    Returns
    -------
    list of dict
        Rows with the keys :data:`COLUMNS`; never raises for a bad mesh or a failed plan.
    """
    base = {"mesh_path": str(path), "solver_version": SOLVER_VERSION, "mesh_sha256": mesh_sha256 or ""}

    def failed(reason: str) -> list[dict]:
        return failed_rows(path, base["mesh_sha256"], pairs, options, reason, load)

    cancel = threading.Event()
    timer = None
    if time_limit is not None:
        timer = threading.Timer(time_limit, cancel.set)
        timer.daemon = True
        timer.start()
    try:
        try:
            # The rows are keyed by the bytes that were read: hashed before and after the load, which
            # must agree (a file replaced meanwhile, or another copy than the caller hashed, is caught).
            base["mesh_sha256"] = before = file_sha256(path)
            loading = dict(load)
            obj = load_object(path, max_triangles=max_triangles, max_pieces=max_pieces,
                              budget=Budget(math.inf, cancel),  # the clean-up stops at the time limit
                              scale=loading.get("mesh_scale", 1.0),
                              largest_body=loading.get("largest_body", False))
            after = file_sha256(path)
        except OSError as exc:
            return failed(f"cannot read {path}: {exc.strerror or exc}")
        except PlanningStopped:
            return failed(timeout_reason(time_limit))
        except InvalidInputError as exc:
            return failed(" ".join(str(exc).split()))
        if before != after or (mesh_sha256 and mesh_sha256 != before):
            return failed(f"{path} changed while the batch read it: plan it again")
        base.update(_summary(obj))
        rows = []
        for count, mu in dict.fromkeys(pairs):
            if not cancel.is_set():
                rows += _combination_rows(obj, base, combination_options(options, count, mu), cancel, load)
            if cancel.is_set():  # a plan cut short is not the mesh's answer: none of its rows are kept
                return failed(timeout_reason(time_limit))
        return rows
    finally:
        if timer is not None:
            timer.cancel()


def failed_rows(path: str, mesh_sha256: str | None, pairs: Sequence[tuple[int, float]], options: PlanOptions,
                reason: str, load: tuple = ()) -> list[dict]:
    """One ``"failed"`` row with ``reason`` per (finger count, ``mu``) pair of a mesh that could not be
    planned (keyed, so that a later batch knows it failed and tries it again)."""
    base = {"mesh_path": str(path), "mesh_sha256": mesh_sha256 or "", "solver_version": SOLVER_VERSION}
    return [_row(base, **_key(combination_options(options, count, mu), load), status="failed", reason=reason)
            for count, mu in dict.fromkeys(pairs)]


def _key(options: PlanOptions, load: tuple = ()) -> dict:
    return {"fingers": options.finger_count, "mu": options.friction_coefficient,
            "cone_edges": options.cone_edges, "options_hash": options_hash(options, load),
            "options_json": json.dumps(hashed_options(options, load), sort_keys=True)}


def _combination_rows(obj: GraspObject, base: dict, options: PlanOptions,
                      cancel: threading.Event | None = None, load: tuple = ()) -> list[dict]:
    key = _key(options, load)
    t0 = time.perf_counter()
    try:
        scene = placed_scene(obj, load)
        result = plan_grasp(obj, None, options, budget=Budget(options.max_planning_time, cancel), scene=scene)
    except InvalidInputError as exc:
        return [_row(base, **key, status="failed", reason=" ".join(str(exc).split()))]
    except Exception as exc:  # a bug or no memory: this mesh's reason, and the batch goes on
        return [_row(base, **key, status="failed", reason=f"internal error ({type(exc).__name__}): {exc}")]
    seconds = time.perf_counter() - t0
    if cancel is not None and cancel.is_set():
        return []  # the caller records the time limit
    # The face search stops its random draws at a share of the time limit: past that share, the answer
    # may depend on the machine's speed.
    key.update(torque_scale=float(result.torque_scale), plan_seconds=seconds,
               time_limited=result.termination is Termination.TIME_LIMIT
               or seconds >= SAMPLING_SHARE * options.max_planning_time)
    rows, dropped = [], 0
    checked = Fingertip.of(options).active or scene is not None
    support = support_clearance(options.min_clearance, obj.characteristic_length)
    for grasp in result.grasps if result.success else ():
        if contact_problems(obj, grasp.face_indices, grasp.contact_points, result.torque_scale, options) or \
                (checked and fingertip_problems(obj, grasp.face_indices, grasp.contact_points, options, scene,
                                                support)):
            dropped += 1
            continue
        rows.append(_row(base, **key, status="grasp", rank=len(rows), epsilon=float(grasp.epsilon),
                         distance_difference=float(grasp.distance_difference),
                         face_indices=list(grasp.face_indices), contact_points=grasp.contact_points.tolist(),
                         fingertip_poses=[[*p.position.tolist(), *p.orientation.tolist()]
                                          for p in grasp.fingertip_poses]))
    for row in rows:
        row["unverified_dropped"] = dropped
    if not rows:
        reason = result.message if not dropped else f"{dropped} grasp(s) failed the independent checks"
        rows.append(_row(base, **key, status="no_grasp", reason=reason, unverified_dropped=dropped))
    return rows


def _summary(obj: GraspObject) -> dict:
    corners = np.asarray(obj.mesh.vertices)
    report = obj.report
    return {"triangles": int(len(obj.mesh.faces)), "bodies": int(report.bodies_in_file) if report else 1,
            "extent": np.ptp(corners, axis=0).tolist()}


def _row(base: dict, **values) -> dict:
    row = {"mesh_sha256": "", "mesh_path": "", "status": "", "reason": "", "fingers": 0, "mu": float("nan"),
           "cone_edges": 0, "torque_scale": float("nan"), "options_hash": "", "solver_version": "",
           "rank": -1, "epsilon": 0.0, "distance_difference": float("nan"), "face_indices": [],
           "contact_points": [], "fingertip_poses": [], "triangles": 0, "bodies": 0, "extent": [],
           "time_limited": False, "unverified_dropped": 0, "options_json": "", "plan_seconds": 0.0}
    row.update(base)
    row.update(values)
    return row
