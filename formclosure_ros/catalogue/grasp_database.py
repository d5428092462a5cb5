"""The grasp database: a Parquet dataset of :mod:`~formclosure_ros.catalogue.grasp_rows` rows.

A database is a folder of Parquet files (``part-*.parquet``), one row per grasp (see
:data:`formclosure_ros.catalogue.grasp_rows.COLUMNS`); a batch adds a part, never changes one in place, so
an interrupted batch loses nothing it wrote and a resumed one skips what is there.  A mesh that failed is
tried again by the next batch, and its new rows replace the old ``"failed"`` ones: each part that held
them is replaced by a part of its other rows (:func:`drop_rows`: written aside and renamed in, then the
old part removed), so the table holds each mesh and options once.  Any Parquet reader (pandas, Dask,
DuckDB, pyarrow) reads the folder as one table.

:class:`GraspDatabase` loads it for lookups by mesh hash and options; :func:`scan` lists the part files
and their versions (the node reads again those whose version changed).

Reading is defensive: a file named like a part is read only if it is a regular file (a symbolic link,
a folder or a fifo of that name is not followed), through :class:`PartReader`, which checks that it is
Parquet with the grasp table's columns and types before a row is decoded, knows its row count from the
footer, and decodes :data:`BATCH_ROWS` rows at a time.  What is wrong with a part is a
:class:`PartError` whose :class:`PartOutcome` says which; a row with a null value is refused by
:func:`null_columns`.
"""

from __future__ import annotations

import contextlib
import enum
import fnmatch
import logging
import math
import os
import stat
import uuid
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Iterator

from formclosure_ros.catalogue.grasp_rows import COLUMNS, describe_load, row_load
from formclosure_ros.common.exceptions import InvalidInputError
from formclosure_ros.common.files import NotRegularFileError, one_line, open_regular

#: Rows per part file at most (a batch writes a part every this many rows, and at its end).
PART_ROWS = 20_000
#: The file a writing batch holds locked (``flock``) in the database folder, with its process id in it.
LOCK_NAME = ".formclosure-batch.lock"
#: The names of part files.
PART_PATTERN = "part-*.parquet"
#: Rows decoded at a time when a part is read (a reader converts a slice, then lets other threads run).
BATCH_ROWS = 4096


def _schema():
    import pyarrow as pa
    types = {"mesh_sha256": pa.string(), "mesh_path": pa.string(), "status": pa.string(),
             "reason": pa.string(), "fingers": pa.int32(), "mu": pa.float64(), "cone_edges": pa.int32(),
             "torque_scale": pa.float64(), "options_hash": pa.string(), "solver_version": pa.string(),
             "rank": pa.int32(), "epsilon": pa.float64(), "distance_difference": pa.float64(),
             "face_indices": pa.list_(pa.int32()), "contact_points": pa.list_(pa.list_(pa.float64())),
             "fingertip_poses": pa.list_(pa.list_(pa.float64())), "triangles": pa.int64(),
             "bodies": pa.int32(), "extent": pa.list_(pa.float64()), "time_limited": pa.bool_(),
             "unverified_dropped": pa.int32(), "options_json": pa.string(), "plan_seconds": pa.float64()}
    return pa.schema([(name, types[name]) for name in COLUMNS])


class PartOutcome(enum.Enum):
    """What became of a file named like a part when the database was read."""

    NOT_A_FILE = "not a regular file"
    UNREADABLE = "not readable"
    FOREIGN_SCHEMA = "not a grasp table"
    OVER_LIMIT = "over the database's limits"


class PartError(InvalidInputError):
    """A part that cannot be read as a grasp table.

    Parameters
    ----------
    part
        The part's path.
    outcome
        Which of :class:`PartOutcome`.
    detail
        Why, in a few words.
    """

    def __init__(self, part: str | os.PathLike, outcome: PartOutcome, detail: str) -> None:
        self.part, self.outcome, self.detail = Path(part), outcome, detail
        super().__init__(f"grasp database part {part} is {outcome.value}: {detail}")


@dataclass(frozen=True)
class PartFile:
    """A file named like a part, as the folder lists it (symbolic links not followed).

    Attributes
    ----------
    path
        Where it is.
    version
        ``(device, inode, size, mtime_ns, ctime_ns)``: what changes when it is replaced or rewritten.
    regular
        Whether it is a regular file (only those are read).
    """

    path: Path
    version: tuple
    regular: bool

    @property
    def name(self) -> str:
        return self.path.name

    @property
    def size(self) -> int:
        return self.version[2]

    @property
    def mtime_ns(self) -> int:
        return self.version[3]


def scan(path: str | os.PathLike) -> list[PartFile]:
    """Every file named like a part in the folder ``path``, by name (none when it does not exist).

    Raises OSError when the folder exists but cannot be listed.
    """
    try:
        entries = list(os.scandir(path))
    except (FileNotFoundError, NotADirectoryError):
        return []
    out = []
    for entry in entries:
        if not fnmatch.fnmatchcase(entry.name, PART_PATTERN):
            continue
        try:
            st = entry.stat(follow_symlinks=False)
        except OSError:  # removed meanwhile
            continue
        version = (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns)
        out.append(PartFile(Path(entry.path), version, stat.S_ISREG(st.st_mode)))
    return sorted(out, key=lambda p: p.name)


def _type_problem(name: str, found, expected) -> str:
    return "" if found.equals(expected) else f"column {name} is {found}, not {expected}"


class PartReader:
    """One part opened for reading, checked before any row is decoded.

    Parameters
    ----------
    path
        The part.
    columns
        The columns to read (of :data:`COLUMNS`); each must be in the part with the type a batch writes.

    Attributes
    ----------
    rows
        The part's row count (from its footer).

    Raises
    ------
    PartError
        ``NOT_A_FILE`` for a symbolic link or anything but a regular file, ``UNREADABLE`` for a file
        that cannot be opened or is not Parquet (truncated, say), ``FOREIGN_SCHEMA`` for missing,
        repeated or differently typed columns.
    """

    def __init__(self, path: str | os.PathLike, columns: Iterable[str] = COLUMNS) -> None:
        import pyarrow.parquet as pq
        self.path, self.columns = Path(path), list(columns)
        try:
            self._file = open_regular(self.path, follow_symlinks=False)
        except NotRegularFileError as exc:
            raise PartError(path, PartOutcome.NOT_A_FILE, exc.kind) from None
        except OSError as exc:
            raise PartError(path, PartOutcome.UNREADABLE, exc.strerror or str(exc)) from None
        try:
            try:
                self._parquet = pq.ParquetFile(self._file)
                schema = self._parquet.schema_arrow
                self.rows = int(self._parquet.metadata.num_rows)
            except Exception as exc:  # pyarrow raises ArrowInvalid (a ValueError), OSError, ...
                raise PartError(path, PartOutcome.UNREADABLE, one_line(exc)) from None
            expected = _schema()
            for name in self.columns:
                if schema.names.count(name) != 1:
                    how = "missing" if name not in schema.names else "repeated"
                    raise PartError(path, PartOutcome.FOREIGN_SCHEMA, f"column {name} is {how}")
                problem = _type_problem(name, schema.field(name).type, expected.field(name).type)
                if problem:
                    raise PartError(path, PartOutcome.FOREIGN_SCHEMA, problem)
        except BaseException:
            self._file.close()
            raise

    def batches(self, batch_rows: int = BATCH_ROWS) -> Iterator:
        """The part's rows as pyarrow record batches of ``batch_rows`` rows (the last one shorter).

        Raises PartError (``UNREADABLE``) when a page cannot be decoded.
        """
        try:
            yield from self._parquet.iter_batches(batch_size=batch_rows, columns=self.columns,
                                                  use_threads=False)
        except Exception as exc:
            raise PartError(self.path, PartOutcome.UNREADABLE, one_line(exc)) from None

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> "PartReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def null_columns(row: dict) -> list[str]:
    """The columns of ``row`` holding a null, at any depth (a batch writes none)."""
    def has_null(value) -> bool:
        return value is None or (isinstance(value, list) and any(has_null(v) for v in value))
    return [name for name, value in row.items() if has_null(value)]


def read_rows(path: str | os.PathLike, on_row_problem: Callable[[int, str], None] | None = None,
              batch_rows: int = BATCH_ROWS) -> list[dict]:
    """Every row of one part as a dict of :data:`COLUMNS`, decoded ``batch_rows`` at a time.

    A row with a null value is left out and reported to ``on_row_problem(row number, reason)`` (without
    it, InvalidInputError is raised).  Raises PartError for a part that is not a readable grasp table.
    """
    rows = []
    with PartReader(path) as reader:
        number = 0
        for batch in reader.batches(batch_rows):
            for row in batch.to_pylist():
                nulls = null_columns(row)
                if not nulls:
                    rows.append(row)
                elif on_row_problem is None:
                    raise InvalidInputError(f"grasp database part {path}, row {number}: "
                                            f"null {', '.join(nulls)}")
                else:
                    on_row_problem(number, f"null {', '.join(nulls)}")
                number += 1
    return rows


def write_rows(path: str | os.PathLike, rows: list[dict]) -> Path | None:
    """Add ``rows`` to the database at ``path`` as a new part (written aside, then renamed into place).

    Raises
    ------
    OSError
        When the part cannot be written (a full disk, no permission, a read-only file system): the
        temporary file is removed and the database is as it was.
    """
    if not rows:
        return None
    import pyarrow as pa
    import pyarrow.parquet as pq
    folder = Path(path)
    folder.mkdir(parents=True, exist_ok=True)
    name = f"part-{uuid.uuid4().hex}.parquet"
    table = pa.Table.from_pylist([{c: row[c] for c in COLUMNS} for row in rows], schema=_schema())
    temporary = folder / f".{name}.tmp"
    final = folder / name
    try:
        pq.write_table(table, temporary)
        with open(temporary, "rb+") as f:  # on disk before it is visible: never a truncated part
            os.fsync(f.fileno())
        os.replace(temporary, final)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(temporary)
        raise
    return final


def drop_rows(path: str | os.PathLike, keys: set[tuple[str, str]], status: str = "failed",
              keep: Iterable[str] = ()) -> int:
    """Remove the rows of ``status`` whose ``(mesh_sha256, options_hash)`` is in ``keys`` from the parts
    of the database at ``path`` (but the parts named in ``keep``); returns how many were removed.

    A part holding such rows is replaced: its other rows are written as a new part first, then it is
    removed, so a reader at any moment sees every other row (at worst twice, which readers keep once).
    A part that cannot be read, or holds a row with a null, is left as it is.
    """
    if not keys:
        return 0
    removed, keep = 0, set(keep)
    for part in scan(path):
        if not part.regular or part.name in keep:
            continue
        try:
            with PartReader(part.path, ("mesh_sha256", "options_hash", "status")) as reader:
                hit = any(s == status and (a, b) in keys for batch in reader.batches()
                          for a, b, s in zip(*(batch.column(c).to_pylist()
                                               for c in ("mesh_sha256", "options_hash", "status"))))
            if not hit:
                continue
            nulls = []
            rows = read_rows(part.path, lambda number, why: nulls.append(number))
        except PartError:
            continue
        if nulls:
            continue
        stay = [r for r in rows
                if not (r["status"] == status and (r["mesh_sha256"], r["options_hash"]) in keys)]
        write_rows(path, stay)
        os.unlink(part.path)
        removed += len(rows) - len(stay)
    return removed


class DatabaseBusyError(InvalidInputError):
    """Another batch holds the database's writer lock (:func:`writer_lock`)."""


@contextlib.contextmanager
def writer_lock(path: str | os.PathLike) -> Iterator[None]:
    """Hold the writer lock of the database at ``path`` (made if missing) for a batch.

    An exclusive, non-blocking ``flock`` on :data:`LOCK_NAME` in the folder (released when the process
    ends, however it ends), which holds the owner's process id: two batches never read the same
    contents and both write the same rows.  A file system without ``flock`` is written without it (a
    warning).  Readers (the node, Parquet readers) take no lock: a part appears whole, by a rename.

    Raises
    ------
    DatabaseBusyError
        When another batch holds it: "database X is being written by another batch (pid N)".
    InvalidInputError
        When the folder or the lock file cannot be made, opened or written (no permission, a read-only
        or full file system).
    """
    import fcntl
    folder = Path(path)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd = os.open(folder / LOCK_NAME, os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0), 0o644)
    except OSError as exc:
        raise InvalidInputError(f"cannot write the grasp database {path}: {exc.strerror or exc}") from None
    try:
        locked = True
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            owner = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            raise DatabaseBusyError(f"database {path} is being written by another batch "
                                    f"(pid {owner})") from None
        except OSError as exc:  # ENOLCK, EOPNOTSUPP: some network file systems
            locked = False
            logging.getLogger(__name__).warning("grasp database %s cannot be locked (%s): two batches at "
                                                "once would write their rows twice", path, exc.strerror)
        if locked:
            try:
                os.ftruncate(fd, 0)
                os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
            except OSError as exc:  # a full disk: nothing is planned yet, nothing is lost
                raise InvalidInputError(f"cannot write the grasp database {path}: "
                                        f"{exc.strerror or exc}") from None
        try:
            yield
        finally:
            if locked:
                with contextlib.suppress(OSError):  # no stale owner for the next one to name
                    os.ftruncate(fd, 0)
    finally:
        os.close(fd)


@dataclass(frozen=True)
class ObjectSummary:
    """What a database holds for one mesh and one combination of options."""

    mesh_sha256: str
    mesh_path: str
    fingers: int
    mu: float
    status: str
    grasps: int
    epsilon_min: float
    epsilon_max: float
    reason: str
    #: How the mesh was loaded (:func:`~formclosure_ros.catalogue.grasp_rows.describe_load`: its scale,
    #: the largest body); empty for the file as it is.
    load: str = ""


class GraspDatabase:
    """The rows of a grasp database, indexed by ``(mesh_sha256, options_hash)``.

    Parameters
    ----------
    rows
        Rows as :mod:`~formclosure_ros.catalogue.grasp_rows` makes them (dicts of :data:`COLUMNS`).
    """

    def __init__(self, rows: Iterable[dict] = ()) -> None:
        self._by_key: dict[tuple[str, str], list[dict]] = defaultdict(list)
        plans: dict[tuple[str, str], tuple] = {}
        seen = set()
        for row in rows:
            key = (row["mesh_sha256"], row["options_hash"])
            if row["status"] == "failed":  # a failure repeated (the same mesh path and reason) once
                mark = (key, row["status"], row["mesh_path"], row["reason"])
            else:
                # The rows of one plan share its path and timing.  Of two plans of the same mesh and
                # options (two batches at once, a part copied), the first one's rows are kept, not a mix:
                # a plan cut short by its time limit may have fewer grasps or none.
                plan = (row["mesh_path"], row["plan_seconds"])
                if plans.setdefault(key, plan) != plan:
                    continue
                mark = (key, row["status"], row["rank"])  # and each rank once (a part written twice)
            if mark in seen:
                continue
            seen.add(mark)
            self._by_key[key].append(row)
        for found in self._by_key.values():
            found.sort(key=lambda r: r["rank"])

    @classmethod
    def load(cls, path: str | os.PathLike,
             on_warning: Callable[[str], None] | None = None) -> "GraspDatabase":
        """Read every part of the database at ``path`` (an empty database if there is none).

        Without ``on_warning``, raises InvalidInputError (a :class:`PartError` for a part) when a part is
        not a readable grasp table, is not a regular file, or holds a row with a null value.  With it,
        such a part or row is left out and ``on_warning`` is called with a line that names it.
        """
        rows = []
        try:
            found = scan(path)
        except OSError as exc:
            raise InvalidInputError(f"cannot list the grasp database {path}: {exc.strerror or exc}") from None
        for part in found:
            try:
                if not part.regular:
                    raise PartError(part.path, PartOutcome.NOT_A_FILE, "a symbolic link, not a regular file")
                report = None if on_warning is None else (
                    lambda number, why, part=part: on_warning(f"grasp database part {part.path}, "
                                                              f"row {number} left out: {why}"))
                rows += read_rows(part.path, report)
            except PartError as exc:
                if on_warning is None:
                    raise
                on_warning(f"{exc}: left out")
        return cls(rows)

    def __len__(self) -> int:
        return sum(len(found) for found in self._by_key.values())

    def keys(self) -> set[tuple[str, str]]:
        """Every ``(mesh_sha256, options_hash)`` with rows (grasps, none found, or failed)."""
        return set(self._by_key)

    def has(self, mesh_sha256: str, options_hash: str) -> bool:
        """Rows of any status for the mesh and options."""
        return (mesh_sha256, options_hash) in self._by_key

    def failed_keys(self) -> set[tuple[str, str]]:
        """The ``(mesh_sha256, options_hash)`` with a ``"failed"`` row (the next batch tries them again)."""
        return {key for key, rows in self._by_key.items() if any(r["status"] == "failed" for r in rows)}

    def done(self, mesh_sha256: str, options_hash: str) -> bool:
        """Planned already: grasps, or none found (a failed mesh is tried again by the next batch)."""
        return any(r["status"] != "failed" for r in self._by_key.get((mesh_sha256, options_hash), ()))

    def query(self, mesh_sha256: str, options_hash: str | None = None, *, fingers: int | None = None,
              mu: float | None = None, status: str | None = "grasp") -> list[dict]:
        """Rows of a mesh, best grasp first, matching what is given (``status=None``: every status)."""
        if options_hash is not None:
            found = list(self._by_key.get((mesh_sha256, options_hash), ()))
        else:
            found = [r for (sha, _), rows in self._by_key.items() if sha == mesh_sha256 for r in rows]
        return [r for r in found
                if (status is None or r["status"] == status)
                and (fingers is None or r["fingers"] == fingers)
                and (mu is None or math.isclose(r["mu"], mu, rel_tol=0.0, abs_tol=1e-12))]

    def summaries(self) -> list[ObjectSummary]:
        """One line per mesh and combination: how many grasps, their epsilon range, or why none."""
        out = []
        for rows in self._by_key.values():
            grasps = [r for r in rows if r["status"] == "grasp"]
            eps = [r["epsilon"] for r in grasps]
            first = rows[0]
            status = "grasp" if grasps else first["status"]
            out.append(ObjectSummary(first["mesh_sha256"], first["mesh_path"], first["fingers"], first["mu"],
                                     status, len(grasps), min(eps, default=0.0), max(eps, default=0.0),
                                     "" if grasps else first["reason"], describe_load(row_load(first))))
        return sorted(out, key=lambda s: (s.mesh_path, s.fingers, s.mu))
