"""Answers from the grasp database: the node's side of ``formclosure-batch``.

A request for automatic faces on a mesh file is answered from the database (parameter
``grasp_database``) when the file's content hash and the request's plan options (all but the time limit,
:func:`formclosure_ros.catalogue.grasp_rows.options_hash`) have grasps there that no time limit cut short:
the same grasps a fresh plan gives, ranked, at the cost of a lookup.  A request for ``k`` grasps is also
served by rows planned for ``n > k`` with otherwise the same options: their first ``k``, the ranking's
prefix (:func:`~formclosure_ros.catalogue.grasp_rows.ranking_hash`).  That is what a plan asked for ``n``
found first, not always what a fresh plan asked for ``k`` gives: asked for more, a plan searches more
face sets and keeps more of its ascent's optima (docs/batch.md has what was measured).  Rows a fresh plan
might not give (a plan that reached a share of its time limit, a grasp dropped by the checks) are not
served.  When the
mesh is there but the request is planned, :meth:`DatabaseSource.answer` says why: which options differ
from the closest option set held, or what kept its rows from being served.

Nothing in the folder is trusted:

* a file named like a part is read only if it is a regular file and a grasp table
  (:class:`~formclosure_ros.catalogue.grasp_database.PartReader`); a part that is not is left out with
  a warning, the others are served;
* every row is checked when it is read (no null, finite numbers, one face, contact and pose per finger,
  see :func:`read_part`) and again, against the loaded object and the request's options, before it is
  first served (:func:`grasp_problems`): face indices of this object, contacts on their faces, the
  closure and the contacts' placement by :func:`formclosure_ros.solver.verification.contact_problems` (what
  the batch verified its grasps with), epsilon recomputed as the planner computes it, the poses the
  planner gives.  The verdict is kept per object, mesh hash and options hash; a key with a row that fails
  a check is not served (the request is planned afresh) and the warning names the part and the row;
* the database is read in a background thread (the previous contents are served meanwhile; before the
  first load completes every request is planned), again when its files change (looked at no more often
  than every :data:`RECHECK_SECONDS`), and only what changed: parts are never rewritten by a batch, so
  a part whose version is the one read before is kept, a removed part is dropped; at most
  :data:`MAX_PARTS` parts, :data:`MAX_BYTES` bytes of files and :data:`MAX_ROWS` rows are read (oldest
  parts first), the rest left out with a warning.
"""

from __future__ import annotations

import collections
import json
import math
import os
import threading
import time
import weakref
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from formclosure_ros.catalogue.grasp_database import PartError, PartFile, PartOutcome, PartReader, scan
from formclosure_ros.catalogue.grasp_rows import (file_sha256, hash_of, hashed_options, options_hash,
                                                  ranking_hash)
from formclosure_ros.common.budget import Budget
from formclosure_ros.common.exceptions import InvalidInputError
from formclosure_ros.common.options import PlanOptions
from formclosure_ros.common.outcomes import PlanStatus, Termination
from formclosure_ros.common.result import FingertipPose, Grasp, PlanResult
from formclosure_ros.geometry.mesh import GraspObject
from formclosure_ros.planning.ranked import SAME_POINT, distinct
from formclosure_ros.planning.request import with_object_notes
from formclosure_ros.ros.meshes import file_version
from formclosure_ros.solver.planner import fingertip_pose
from formclosure_ros.solver.quality import ferrari_canny_epsilon
from formclosure_ros.solver.verification import contact_problems
from formclosure_ros.solver.wrenches import ContactWrenchModel

#: Seconds between two looks at the database's files for changes.
RECHECK_SECONDS = 1.0
#: Parts read at most (the oldest first); more are left out with a warning.
MAX_PARTS = 10_000
#: Bytes of part files read at most.
MAX_BYTES = 256 << 20
#: Rows read at most (counted from the parts' footers before they are decoded: Parquet compresses
#: repeated values so well that the bytes of the files do not bound the memory).
MAX_ROWS = 500_000
#: A contact may be this far from its face's contact region, times the object's characteristic length.
CONTACT_TOLERANCE = 1e-6
#: A row's epsilon may differ from the one recomputed by this much, relative to it.
EPSILON_TOLERANCE = 1e-9
#: A row's fingertip pose may differ from the planner's by this much (positions relative to the
#: characteristic length, quaternions absolute).
POSE_TOLERANCE = 1e-9
#: Refused rows named in the warning about a part (the others are counted).
SHOWN_PROBLEMS = 3
#: Warnings kept by a source (:attr:`DatabaseSource.warnings`).
KEPT_WARNINGS = 100

#: The columns the node reads.
NODE_COLUMNS = ("mesh_sha256", "options_hash", "status", "fingers", "mu", "torque_scale", "rank", "epsilon",
                "distance_difference", "face_indices", "contact_points", "fingertip_poses", "triangles",
                "time_limited", "unverified_dropped", "options_json")
_INTEGERS = ("fingers", "rank", "triangles", "unverified_dropped")  # the order of _Chunk.ints
_FLOATS = ("mu", "torque_scale", "epsilon", "distance_difference")  # the order of _Chunk.floats

Key = tuple[str, str]


@dataclass(frozen=True, eq=False)
class StoredGrasp:
    """One ``grasp`` row of the database as the node keeps it, checked for what needs no object."""

    part: str
    row: int
    rank: int
    fingers: int
    mu: float
    torque_scale: float
    epsilon: float
    distance_difference: float
    triangles: int
    time_limited: bool
    unverified_dropped: int
    face_indices: tuple[int, ...]
    contact_points: np.ndarray
    fingertip_poses: np.ndarray

    @property
    def where(self) -> str:
        return f"part {self.part}, row {self.row}"


class _Chunk:
    """The checked ``grasp`` rows of one slice of a part, column by column (row ``i``'s fingers are
    ``starts[i]:starts[i + 1]`` of ``faces``, ``points`` and ``poses``)."""

    __slots__ = ("part", "numbers", "ints", "floats", "limited", "starts", "faces", "points", "poses")

    def __init__(self, part, numbers, ints, floats, limited, starts, faces, points, poses) -> None:
        self.part, self.numbers, self.ints, self.floats, self.limited = part, numbers, ints, floats, limited
        self.starts, self.faces, self.points, self.poses = starts, faces, points, poses

    def rank(self, i: int) -> int:
        return int(self.ints[i, 1])

    def grasp(self, i: int) -> StoredGrasp:
        a, b = self.starts[i], self.starts[i + 1]
        fingers, rank, triangles, dropped = (int(v) for v in self.ints[i])
        mu, scale, epsilon, difference = (float(v) for v in self.floats[i])
        return StoredGrasp(self.part, int(self.numbers[i]), rank, fingers, mu, scale, epsilon, difference,
                           triangles, bool(self.limited[i]), dropped, tuple(int(f) for f in self.faces[a:b]),
                           self.points[a:b], self.poses[a:b])


Ref = tuple[_Chunk, int]


@dataclass(frozen=True, eq=False)
class PartContents:
    """The ``grasp`` rows of one part, by key, and the keys with a row that failed a check."""

    rows: dict[Key, list[Ref]]
    refused: dict[Key, str]
    count: int
    refused_rows: int = 0
    problems: tuple[str, ...] = ()
    #: The ``options_json`` of each key with grasp rows (as written: parsed when the key is merged).
    options: dict[Key, str] = field(default_factory=dict)


class Entry:
    """What the database holds for one key: its grasp rows by rank, or why the key is not served, and the
    options they were planned with (``options``: the row's ``options_json`` when it hashes to the key, else
    None; ``ranking``: its :func:`~formclosure_ros.catalogue.grasp_rows.ranking_hash`)."""

    __slots__ = ("refs", "problem", "options", "ranking")

    def __init__(self, refs: tuple[Ref, ...], problem: str = "", options_json: str | None = None,
                 options_hash: str = "") -> None:
        self.refs, self.problem = refs, problem
        try:
            options = json.loads(options_json) if options_json else None
        except ValueError:
            options = None
        ok = isinstance(options, dict) and hash_of(options) == options_hash
        self.options = options if ok else None
        self.ranking = ranking_hash(options) if ok else ""

    @property
    def max_grasps(self) -> int:
        """The grasps its plan was asked for (0 when its options are not known)."""
        return int(self.options.get("max_grasps", 0)) if self.options else 0

    def __len__(self) -> int:
        return len(self.refs)

    def rows(self, count: int | None = None) -> tuple[StoredGrasp, ...]:
        """The first ``count`` rows (all: None)."""
        return tuple(chunk.grasp(i) for chunk, i in self.refs[:count])


def read_part(path, budget_rows: int | None = None, stop: threading.Event | None = None) -> PartContents:
    """The grasp rows of one part, each checked for what needs no object.

    A row is refused (and its key, when it has one, is never served) when a value is null, a number is
    not finite, its finger count is below 3, or its face indices, contacts (``[x, y, z]``) and poses
    (``[x, y, z, qx, qy, qz, qw]``) are not one per finger.  Rows are decoded in slices of
    :data:`~formclosure_ros.catalogue.grasp_database.BATCH_ROWS`.

    Parameters
    ----------
    path
        The part.
    budget_rows
        Refuse a part of more rows (``OVER_LIMIT``) before decoding it.
    stop
        Set: stop between two slices (raises PartError).

    Raises
    ------
    PartError
        The part is not a readable grasp table, or over the budget.
    """
    name = os.path.basename(os.fspath(path))
    rows: dict[Key, list[Ref]] = collections.defaultdict(list)
    refused: dict[Key, str] = {}
    problems: list[str] = []
    strings: dict[str, str] = {}  # one object per distinct hash
    options: dict[Key, str] = {}
    with PartReader(path, NODE_COLUMNS) as reader:
        if budget_rows is not None and reader.rows > budget_rows:
            raise PartError(path, PartOutcome.OVER_LIMIT,
                            f"{reader.rows} rows, {max(budget_rows, 0)} left of the rows allowed")
        first = 0
        for batch in reader.batches():
            if stop is not None and stop.is_set():
                raise PartError(path, PartOutcome.UNREADABLE, "the read was stopped")
            chunk, keys, refusals, settings = _batch_grasps(batch, name, first, strings)
            for i, key in enumerate(keys):
                rows[key].append((chunk, i))
            for key, text in settings.items():
                options.setdefault(key, text)
            for number, key, problem in refusals:
                if key is not None:
                    refused.setdefault(key, f"part {name}, row {number}: {problem}")
                problems.append(f"row {number}{'' if key else ' (no key)'}: {problem}")
            first += batch.num_rows
            time.sleep(0)  # let a request's thread have the GIL between two slices
    return PartContents(dict(rows), refused, first, len(problems), tuple(problems[:SHOWN_PROBLEMS]),
                        options=options)


def _batch_grasps(batch, part: str, first: int, strings: dict[str, str]):
    """``(chunk, keys, refusals, options)`` of a record batch: its ``grasp`` rows that pass the checks as
    a :class:`_Chunk` with the key of each, ``(row number, key or None, problem)`` of each refused row
    (rows of another status are neither), and the ``options_json`` of each key of the rows that pass."""
    column = dict(zip(batch.schema.names, batch.columns))
    sha, ohash, status = (column[c].to_pylist() for c in ("mesh_sha256", "options_hash", "status"))
    keys = [(strings.setdefault(a, a), strings.setdefault(b, b)) if a is not None and b is not None else None
            for a, b in zip(sha, ohash)]
    null_in = {c: _nulls(column[c]) for c in NODE_COLUMNS}
    null = np.logical_or.reduce(list(null_in.values()))
    ints = np.column_stack([column[c].fill_null(0).to_numpy(zero_copy_only=False).astype(np.int64)
                            for c in _INTEGERS])
    floats = np.column_stack([column[c].fill_null(0.0).to_numpy(zero_copy_only=False).astype(float)
                              for c in _FLOATS])
    limited = column["time_limited"].fill_null(False).to_numpy(zero_copy_only=False).astype(bool)
    lists = {c: _lists(column[c], width, integers=c == "face_indices")
             for c, width in (("face_indices", None), ("contact_points", 3), ("fingertip_poses", 7))}
    fingers = ints[:, 0]
    counts = {c: np.diff(starts) // (width or 1)
              for (c, (_, starts, _)), width in zip(lists.items(), (None, 3, 7))}
    grasp = np.array([v == "grasp" for v in status], dtype=bool)
    unusable = {c: ~ok for c, (_, _, ok) in lists.items()}
    unusable.update({c: ~np.isfinite(floats[:, k]) for k, c in enumerate(_FLOATS)})
    bad_values = np.logical_or.reduce(list(unusable.values()))
    bad_counts = (fingers < 3) | np.logical_or.reduce([counts[c] != fingers for c in counts])
    bad_other = (ints[:, 1] < 0) | (ints[:, 2] < 1) | ~(floats[:, 2] > 0.0)
    refusals = []
    for r in np.flatnonzero(null | (grasp & (bad_values | bad_counts | bad_other))):
        if null[r]:
            problem = f"null {', '.join(c for c in NODE_COLUMNS if null_in[c][r])}"
        elif bad_values[r]:
            problem = ("a null or a number that is not finite, or a point or pose of another length, in "
                       f"{', '.join(c for c in unusable if unusable[c][r])}")
        elif bad_counts[r]:
            problem = (f"{fingers[r]} fingers with {counts['face_indices'][r]} face indices, "
                       f"{counts['contact_points'][r]} contacts and {counts['fingertip_poses'][r]} poses")
        else:
            problem = "a negative rank, no triangles or an epsilon that is not positive"
        refusals.append((first + int(r), keys[r], problem))
    good = np.flatnonzero(grasp & ~(null | bad_values | bad_counts | bad_other))
    starts = np.concatenate([[0], np.cumsum(fingers[good])])
    gathered = []
    for (values, row_starts, _), width in zip(lists.values(), (1, 3, 7)):
        index = _ranges(row_starts[good], width * fingers[good])
        gathered.append(values[index].reshape(-1, width) if width > 1 else values[index].astype(np.int64))
    chunk = _Chunk(part, first + good, ints[good], floats[good], limited[good], starts, *gathered)
    settings = column["options_json"].to_pylist()
    return chunk, [keys[r] for r in good], refusals, {keys[r]: settings[r] for r in good}


def _ranges(starts: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """The indices ``starts[k] .. starts[k] + lengths[k] - 1`` of every ``k``, one after the other."""
    total = int(lengths.sum())
    if total == 0:
        return np.zeros(0, dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    return np.repeat(starts - offsets, lengths) + np.arange(total)


def _nulls(array) -> np.ndarray:
    return array.is_null().to_numpy(zero_copy_only=False)


def _all_within(ok: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Whether every element of each range ``offsets[k]:offsets[k + 1]`` is ``ok``."""
    bad = np.concatenate([[0], np.cumsum(~ok)])
    return bad[offsets[1:]] == bad[offsets[:-1]]


def _lists(array, width: int | None, integers: bool = False):
    """``(values, starts, ok)`` of a list column: row ``r``'s numbers are ``values[starts[r]:starts[r + 1]]``
    (for ``width``, a list of lists of ``width`` numbers each, flattened); ``ok[r]`` when its list, every
    list in it and every number are present and finite, and every inner list has ``width`` numbers."""
    outer = array.offsets.to_numpy()
    row_ok = ~_nulls(array)
    inner = array.values
    if width is None:
        leaf, leaf_offsets = inner, outer
    else:
        leaf, leaf_offsets = inner.values, inner.offsets.to_numpy()
    values = leaf.fill_null(0).to_numpy(zero_copy_only=False)
    leaf_ok = ~_nulls(leaf) & (True if integers else np.isfinite(values))
    if width is None:
        return values, outer, row_ok & _all_within(leaf_ok, outer)
    inner_ok = ~_nulls(inner) & (np.diff(leaf_offsets) == width) & _all_within(leaf_ok, leaf_offsets)
    return values, leaf_offsets[outer], row_ok & _all_within(inner_ok, outer)


def grasp_problems(rows: tuple[StoredGrasp, ...], obj: GraspObject, options: PlanOptions,
                   budget: Budget | None = None) -> str | None:
    """What is wrong with serving ``rows`` (ranks 0, 1, ...) as the answer for ``obj`` and ``options``
    (empty: nothing; None: ``budget``, the request's, ran out before every row was checked), naming the
    part and the row.

    Each row's face indices must be faces of ``obj``, its contacts on their faces' contact regions (within
    :data:`CONTACT_TOLERANCE` of the characteristic length), its torque scale the one the planner uses,
    the grasp must pass :func:`~formclosure_ros.solver.verification.contact_problems` (the margin LP on the
    rebuilt wrenches, the contacts on the outer surface and apart), its epsilon must be the Ferrari-Canny
    epsilon of those wrenches and its poses the planner's; the epsilons must not grow with the rank, and
    no grasp may repeat another (:func:`~formclosure_ros.planning.ranked.distinct`, as the planner ranks).
    """
    length = obj.characteristic_length
    scale = options.torque_scale_for(length)
    apart = max(options.min_contact_distance, SAME_POINT) * length  # the planner's distinct grasps
    previous = math.inf
    for n, row in enumerate(rows):
        if budget is not None and budget.expired():
            return None
        where = row.where
        if row.fingers != options.finger_count or not math.isclose(row.mu, options.friction_coefficient,
                                                                   rel_tol=0.0, abs_tol=1e-12):
            return f"{where}: {row.fingers} fingers and mu {row.mu:g}, not the request's"
        try:
            options.check_wrench_count(row.fingers)
        except InvalidInputError as exc:
            return f"{where}: {exc}"
        if row.triangles != len(obj.mesh.faces):
            return f"{where}: {row.triangles} triangles, the mesh has {len(obj.mesh.faces)}"
        bad = [i for i in row.face_indices if not 0 <= i < len(obj.faces)]
        if bad:
            return f"{where}: face indices {bad} are not faces of the mesh (it has {len(obj.faces)})"
        if not math.isclose(row.torque_scale, scale, rel_tol=1e-12):
            return f"{where}: torque scale {row.torque_scale:g}, the planner's is {scale:g}"
        faces = [obj.face(i) for i in row.face_indices]
        off = max(face.distance(p) for face, p in zip(faces, row.contact_points))
        if off > CONTACT_TOLERANCE * length:
            return f"{where}: a contact is {off:.3g} off its face"
        problems = contact_problems(obj, row.face_indices, row.contact_points, scale, options)
        if problems:
            return f"{where}: {'; '.join(problems)}"
        model = ContactWrenchModel(faces, options.friction_coefficient, options.cone_edges,
                                   obj.center_of_mass, scale)
        epsilon = ferrari_canny_epsilon(model.primitive_wrenches(row.contact_points))
        if not abs(row.epsilon - epsilon) <= EPSILON_TOLERANCE * epsilon:
            return f"{where}: epsilon {row.epsilon:.6g}, recomputed {epsilon:.6g}"
        if row.epsilon > previous:
            return f"{where}: epsilon {row.epsilon:.6g} above the previous rank's {previous:.6g}"
        previous = row.epsilon
        same = [kept for kept in rows[:n] if not distinct(row, kept, apart)]
        if same:
            return f"{where}: the grasp of rank {same[0].rank} again"
        for face, point, pose in zip(faces, row.contact_points, row.fingertip_poses):
            expected = fingertip_pose(face, point, options.fingertip_radius)
            if not (np.abs(pose[:3] - expected.position).max() <= POSE_TOLERANCE * length
                    and np.abs(pose[3:] - expected.orientation).max() <= POSE_TOLERANCE):
                return f"{where}: a fingertip pose is not the planner's for its contact"
    return ""


@dataclass(frozen=True, eq=False)
class _Verdict:
    entry: Entry
    grasps: tuple[Grasp, ...] | None  # None: not served
    why: str = ''  # why not


class DatabaseSource:
    """The latest contents of the grasp database at ``path``, and the hashes of the mesh files asked for.

    Parameters
    ----------
    path
        The database's folder.
    warn
        Called with each warning (a part or a row left out, a key not served), from the thread that
        found it; the warnings are also kept in :attr:`warnings`.
    inform
        Called with what each load that changed the contents left: meshes, option sets, rows, parts.
    max_parts, max_bytes, max_rows
        What is read at most (see :data:`MAX_PARTS`, :data:`MAX_BYTES`, :data:`MAX_ROWS`).
    """

    def __init__(self, path: str, warn: Callable[[str], None] | None = None, *,
                 inform: Callable[[str], None] | None = None, max_parts: int = MAX_PARTS,
                 max_bytes: int = MAX_BYTES, max_rows: int = MAX_ROWS) -> None:
        self.path = path
        self.max_parts, self.max_bytes, self.max_rows = max_parts, max_bytes, max_rows
        self._warn = warn
        self._inform = inform
        self.warnings: collections.deque[str] = collections.deque(maxlen=KEPT_WARNINGS)
        self._lock = threading.Lock()
        self._entries: dict[Key, Entry] = {}
        self._by_mesh: dict[str, tuple[Key, ...]] = {}  # the keys of each mesh hash
        self._rankings: dict[tuple[str, str], list[tuple[int, Key]]] = {}  # (mesh, ranking) -> (n, key)
        self._rows = 0
        self._checked = -float('inf')
        self._loader: threading.Thread | None = None
        self._stop = threading.Event()
        self._hashes: dict[tuple, str] = {}
        self._verdicts: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
        # The loader's own state: what was read of each part, which parts hold a key, what was reported.
        self._signature: tuple | None = None
        self._parts: dict[str, tuple[tuple, PartContents]] = {}
        self._key_parts: dict[Key, set[str]] = collections.defaultdict(set)
        self._reported: set = set()
        self.loads = 0
        self.parts_read = 0
        self.error = ''

    # -- the contents -----------------------------------------------------------------------------------
    def database(self) -> dict[Key, Entry]:
        """The contents loaded last (never waited for); a background load starts when the last look at the
        folder is :data:`RECHECK_SECONDS` old and none is running."""
        with self._lock:
            if time.monotonic() - self._checked >= RECHECK_SECONDS:
                self._start_load()
            return self._entries

    def refresh(self) -> bool:
        """Start a background load now unless one is running; whether one was started."""
        with self._lock:
            return self._start_load()

    def _start_load(self) -> bool:
        if self.loading or self._stop.is_set():
            return False
        self._checked = time.monotonic()
        self._loader = threading.Thread(target=self._load, name='grasp_database loader', daemon=True)
        self._loader.start()
        return True

    def __len__(self) -> int:
        """Grasp rows of the contents loaded last."""
        return self._rows

    @property
    def loading(self) -> bool:
        return self._loader is not None and self._loader.is_alive()

    def wait(self, timeout: float | None = None) -> bool:
        """Wait for the load in progress, if any; whether none is running."""
        loader = self._loader
        if loader is not None:
            loader.join(timeout)
        return not self.loading

    def close(self, timeout: float | None = None) -> None:
        """Stop the load in progress (between two slices of a part) and start no other."""
        self._stop.set()
        self.wait(timeout)

    def _report(self, text: str, log: Callable[[str], None] | None = None, keep: bool = True) -> None:
        if keep:
            self.warnings.append(text)
        log = self._warn if log is None else log
        if log is not None:
            try:
                log(text)
            except Exception:  # a logger that fails must not stop a load or a request
                pass

    def describe(self) -> str:
        """What the contents loaded last hold, in a line."""
        with self._lock:
            entries, meshes = self._entries, len(self._by_mesh)
        sets = len({key[1] for key in entries})
        return (f'grasp database {self.path}: {meshes} mesh(es), {sets} option set(s), {len(entries)} '
                f'(mesh, options) key(s) with {self._rows} grasp row(s) in {len(self._parts)} part(s)')

    def _report_once(self, key, text: str) -> None:
        if key not in self._reported:
            self._reported.add(key)
            self._report(text)

    def _load(self) -> None:
        if hasattr(os, 'setpriority'):  # background work: below the requests' threads (Linux: per thread)
            try:
                os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 10)
            except OSError:
                pass
        try:
            files = scan(self.path)
        except OSError as exc:
            with self._lock:
                self.error = f'cannot list {self.path}: {exc.strerror or exc}'
            return
        current = tuple((f.name, f.version, f.regular) for f in files)
        if current == self._signature:
            return
        try:
            self._apply(files)
        except Exception as exc:  # a bug: keep serving what was loaded, say why (once a state of the folder)
            with self._lock:
                self.error = f'internal error ({type(exc).__name__}): {exc}'
            self._report_once(('internal', current, type(exc).__name__),
                              f'grasp database {self.path}: not reloaded: {self.error}')
            return
        self._signature = current

    def _apply(self, files: list[PartFile]) -> None:
        """Read the new and changed parts of ``files``, drop the removed ones, publish the contents."""
        for f in files:
            if not f.regular:
                self._report_once(('irregular', f.name, f.version), f'grasp database part {f.path} is not '
                                  'a regular file (a symbolic link, a folder, ...): left out')
        regular = sorted((f for f in files if f.regular), key=lambda f: (f.mtime_ns, f.name))
        wanted, total_bytes = [], 0
        for f in regular:
            if len(wanted) < self.max_parts and total_bytes + f.size <= self.max_bytes:
                wanted.append(f)
                total_bytes += f.size
        over = len(regular) - len(wanted)
        if over:
            self._report_once(('over', tuple(f.name for f in regular[len(wanted):])),
                              f'grasp database {self.path}: {over} of {len(regular)} parts over the limits '
                              f'({self.max_parts} parts, {self.max_bytes} bytes) left out')
        kept = {f.name for f in wanted if self._parts.get(f.name, ((),))[0] == f.version}
        changed = set(self._parts) - kept
        rows = sum(self._parts[name][1].count for name in kept)
        read: dict[str, tuple[tuple, PartContents]] = {}
        for f in wanted:
            if f.name in kept:
                continue
            if self._stop.is_set():
                return
            try:
                contents = read_part(f.path, self.max_rows - rows, self._stop)
            except PartError as exc:
                if self._stop.is_set():
                    return
                self._report_once(('part', f.name, f.version, exc.outcome), f'{exc}: left out')
                continue
            except Exception as exc:  # a bug in the reading of one part: the others are served
                self._report_once(('part', f.name, f.version), f'grasp database part {f.path} is not '
                                  f'readable ({type(exc).__name__}: {exc}): left out')
                continue
            self.parts_read += 1
            if contents.refused_rows:
                self._report(f'grasp database part {f.path}: {contents.refused_rows} row(s) left out, their '
                             f'meshes and options planned afresh: {"; ".join(contents.problems)}'
                             + (' ...' if contents.refused_rows > len(contents.problems) else ''))
            rows += contents.count
            read[f.name] = (f.version, contents)
        # Publish: the keys of the parts dropped, changed and read are merged again, the others kept.
        touched = set()
        for name in changed:
            for key in (*self._parts[name][1].rows, *self._parts[name][1].refused):
                touched.add(key)
                self._key_parts[key].discard(name)
            del self._parts[name]
        for name, (version, contents) in read.items():
            self._parts[name] = (version, contents)
            for key in (*contents.rows, *contents.refused):
                touched.add(key)
                self._key_parts[key].add(name)
        entries = dict(self._entries)
        for key in touched:
            names = sorted(self._key_parts.get(key, ()))
            if not names:
                entries.pop(key, None)
                self._key_parts.pop(key, None)
                continue
            entries[key] = self._merged(key, names)
        by_mesh: dict[str, list[Key]] = collections.defaultdict(list)
        rankings: dict[tuple[str, str], list[tuple[int, Key]]] = collections.defaultdict(list)
        for key, entry in entries.items():
            by_mesh[key[0]].append(key)
            if entry.ranking:
                rankings[(key[0], entry.ranking)].append((entry.max_grasps, key))
        with self._lock:
            self._entries = entries
            self._by_mesh = {sha: tuple(keys) for sha, keys in by_mesh.items()}
            self._rankings = dict(rankings)
            self._rows = sum(len(e) for e in entries.values())
            self.error = ''
            self.loads += 1
        if touched and self._inform is not None:
            self._report(self.describe(), self._inform, keep=False)
        try:  # what the reading decoded into goes back to the system
            import pyarrow
            pyarrow.default_memory_pool().release_unused()
        except Exception:
            pass

    def _merged(self, key: Key, names: list[str]) -> Entry:
        """A key's rows: those of the first of its parts in the order of their names, ranked (a batch
        writes one plan's rows into one part; two plans, from a copied part or two batches, are never
        mixed, as :class:`~formclosure_ros.catalogue.grasp_database.GraspDatabase` keeps them); a
        problem of any of its parts stands."""
        refs: list[Ref] = []
        problem, options = '', None
        for name in names:
            contents = self._parts[name][1]
            problem = problem or contents.refused.get(key, '')
            if not refs:
                refs = list(contents.rows.get(key, ()))
                options = contents.options.get(key)
        return Entry(tuple(sorted(refs, key=lambda ref: ref[0].rank(ref[1]))), problem, options, key[1])

    # -- the answers -----------------------------------------------------------------------------------
    def mesh_sha256(self, path: str) -> str:
        """SHA-256 of a mesh file's bytes, computed once per version of the file."""
        key = file_version(os.stat(path))  # the mesh cache's notion of a file's version (links followed)
        sha = self._hashes.get(key)
        if sha is None:
            sha = file_sha256(path)
            if len(self._hashes) > 1024:
                self._hashes.clear()
            self._hashes[key] = sha
        return sha

    def answer(self, mesh_path: str, obj: GraspObject, options: PlanOptions,
               budget: Budget | None = None, load: tuple = ()) -> tuple[PlanResult | None, str]:
        """The database's answer to automatic faces on ``mesh_path`` with ``options``, the mesh loaded as
        ``load`` says (:func:`~formclosure_ros.catalogue.grasp_rows.load_key`); or None (plan it) and
        why, in a sentence ("" when the database holds nothing of the mesh).

        The rows of exactly these options are served, else the first ``max_grasps`` of the rows of the
        same options planned for more grasps (the fewest more).  The first check of a key's rows stops
        when ``budget`` (the request's) has expired.
        """
        try:
            sha = self.mesh_sha256(mesh_path)
        except OSError:
            return None, ''
        self.database()  # a background load may start: what it publishes comes in one piece, below
        with self._lock:
            entries, rankings, held = self._entries, self._rankings, self._by_mesh.get(sha, ())
        hashed = hashed_options(options, load)
        key = (sha, options_hash(options, load))
        if key not in entries:
            larger = [(n, k) for n, k in rankings.get((sha, ranking_hash(hashed)), ())
                      if n >= options.max_grasps]
            if not larger:
                return None, _differences(hashed, [entries[k].options for k in held])
            key = min(larger)[1]
        entry = entries[key]
        grasps, why = self._verdict(key, entry, mesh_path, obj, options, budget)
        if grasps is None:
            return None, why
        best, scale = grasps[0], options.torque_scale_for(obj.characteristic_length)
        fewer = '' if len(grasps) >= options.max_grasps else f' ({len(grasps)} of {options.max_grasps} asked)'
        prefix = '' if entry.max_grasps <= options.max_grasps else \
            f', the first {len(grasps)} of the {len(entry)} of a plan asked for {entry.max_grasps}'
        detail = f'from the grasp database: {len(grasps)} ranked grasp(s){fewer}{prefix}'
        return with_object_notes(PlanResult(
            PlanStatus.FORM_CLOSURE, detail, Termination.FORM_CLOSURE, face_indices=best.face_indices,
            contact_points=best.contact_points, fingertip_poses=best.fingertip_poses,
            distance_difference=best.distance_difference, epsilon=best.epsilon, torque_scale=scale,
            center_of_mass=obj.center_of_mass, center_of_mass_source=obj.center_of_mass_source,
            grasps=grasps), obj), ''

    def _verdict(self, key: Key, entry: Entry, mesh_path: str, obj: GraspObject, options: PlanOptions,
                 budget: Budget | None) -> tuple[tuple[Grasp, ...] | None, str]:
        """The grasps to serve for the first ``options.max_grasps`` rows of ``entry`` on ``obj`` (None:
        plan afresh, and why), checked once per object, key, count and contents."""
        count = options.max_grasps
        with self._lock:
            verdicts = self._verdicts.setdefault(obj, {})
            verdict = verdicts.get((key, count))
        if verdict is not None and verdict.entry is entry:
            return verdict.grasps, verdict.why
        rows = entry.rows(count)
        problem = entry.problem
        if not problem and not _fresh(rows):  # not a fresh plan's answer: planned, nothing is wrong
            grasps, why = None, ('planned afresh: its rows in the grasp database are not a fresh plan\'s '
                                 'answer (that plan reached its time limit, or the checks dropped a grasp)')
        else:
            problem = problem or grasp_problems(rows, obj, options, budget)
            if problem is None:  # the request ran out of time or was cancelled: nothing concluded
                return None, ''
            grasps = None if problem else tuple(_grasp(r) for r in rows)
            why = f'planned afresh: its rows in the grasp database failed a check ({problem})' if problem \
                else ''
        if problem:
            self._report(f'grasp database {self.path}: not served for {mesh_path} (mesh {key[0][:12]}, '
                         f'options {key[1]}), planned afresh: {problem}')
        with self._lock:
            if len(verdicts) > 256:
                verdicts.clear()
            verdicts[(key, count)] = _Verdict(entry, grasps, why)
        return grasps, why


def _differences(asked: dict, held: list[dict | None]) -> str:
    """Why a mesh the database holds with the option sets ``held`` is planned for the options ``asked``
    (:func:`~formclosure_ros.catalogue.grasp_rows.hashed_options` dicts): the options that differ from
    the closest set held, with both values ("" when none is held)."""
    if not held:
        return ''
    known = [h for h in held if h is not None]
    if not known:
        return 'planned afresh: the grasp database holds this mesh with options it cannot read back'
    asked = json.loads(json.dumps(asked))  # as a row's options_json holds them: lists, not tuples

    def differing(stored):
        return [n for n in sorted(set(stored) | set(asked)) if stored.get(n) != asked.get(n)
                and not (n == 'max_grasps' and stored.get(n, 0) >= asked.get(n, 0))]
    closest = min(known, key=lambda h: len(differing(h)))

    def value(name, v):
        if v is None:  # a load_key item is absent when it is the file as it is
            return {'mesh_scale': '1', 'scene': 'none'}.get(name, 'false')
        return ' '.join(map(str, v)) if isinstance(v, list) else str(v)
    words = ', '.join(f'{n} {value(n, asked.get(n))} (it holds {value(n, closest.get(n))})'
                      for n in differing(closest))
    return (f'planned afresh: the grasp database holds this mesh ({len(held)} option set(s)), the closest '
            f'with other options: {words}')


def _fresh(rows: tuple[StoredGrasp, ...]) -> bool:
    """Rows that are a fresh plan's answer: ranks 0..n-1, no plan cut short by its time limit, no grasp of
    the plan dropped by the checks (the best would then not be the plan's best)."""
    return (bool(rows) and [r.rank for r in rows] == list(range(len(rows)))
            and not any(r.time_limited or r.unverified_dropped for r in rows))


def _grasp(row: StoredGrasp) -> Grasp:
    poses = tuple(FingertipPose(p[:3], p[3:]) for p in row.fingertip_poses)
    return Grasp(row.face_indices, row.contact_points, poses, row.epsilon, row.distance_difference)
