"""The grasp database: a Parquet dataset of :mod:`~formclosure_ros.beyond.catalogue` rows.

A database is a folder of Parquet files (``part-*.parquet``), one row per grasp (see
:data:`formclosure_ros.beyond.catalogue.COLUMNS`); a batch adds a part, never rewrites one, so an
interrupted batch loses nothing it wrote and a resumed one skips what is there.  Any Parquet reader
(pandas, Dask, DuckDB, pyarrow) reads the folder as one table.

:class:`GraspDatabase` loads it for lookups by mesh hash and options; :func:`signature` tells a reader
(the node) that the folder changed and must be loaded again.
"""

from __future__ import annotations

import math
import os
import uuid
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

from formclosure_ros.beyond.catalogue import COLUMNS
from formclosure_ros.core.exceptions import InvalidInputError

#: Rows per part file at most (a batch writes a part every this many rows, and at its end).
PART_ROWS = 20_000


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


def parts(path: str | os.PathLike) -> list[Path]:
    """The part files of the database at ``path`` (none when the folder does not exist)."""
    folder = Path(path)
    return sorted(folder.glob("part-*.parquet")) if folder.is_dir() else []


def signature(path: str | os.PathLike) -> tuple:
    """What changes when a part is added, removed or rewritten: names, sizes and modification times."""
    out = []
    for part in parts(path):
        try:
            st = part.stat()
        except OSError:
            continue
        out.append((part.name, st.st_size, st.st_mtime_ns))
    return tuple(out)


def write_rows(path: str | os.PathLike, rows: list[dict]) -> Path | None:
    """Add ``rows`` to the database at ``path`` as a new part (written aside, then renamed into place)."""
    if not rows:
        return None
    import pyarrow as pa
    import pyarrow.parquet as pq
    folder = Path(path)
    folder.mkdir(parents=True, exist_ok=True)
    name = f"part-{uuid.uuid4().hex}.parquet"
    table = pa.Table.from_pylist([{c: row[c] for c in COLUMNS} for row in rows], schema=_schema())
    temporary = folder / f".{name}.tmp"
    pq.write_table(table, temporary)
    with open(temporary, "rb+") as f:  # on disk before it is visible: never a truncated part
        os.fsync(f.fileno())
    final = folder / name
    os.replace(temporary, final)
    return final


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


class GraspDatabase:
    """The rows of a grasp database, indexed by ``(mesh_sha256, options_hash)``.

    Parameters
    ----------
    rows
        Rows as :mod:`~formclosure_ros.beyond.catalogue` makes them (dicts of :data:`COLUMNS`).
    """

    def __init__(self, rows: Iterable[dict] = ()) -> None:
        self._by_key: dict[tuple[str, str], list[dict]] = defaultdict(list)
        seen = set()
        for row in rows:
            key = (row["mesh_sha256"], row["options_hash"])
            if row["status"] != "failed":  # a grasp rank (or the no-grasp row) once: the first part's
                if (key, row["status"], row["rank"]) in seen:
                    continue
                seen.add((key, row["status"], row["rank"]))
            self._by_key[key].append(row)
        for found in self._by_key.values():
            found.sort(key=lambda r: r["rank"])

    @classmethod
    def load(cls, path: str | os.PathLike) -> "GraspDatabase":
        """Read every part of the database at ``path`` (an empty database if there is none).

        Raises InvalidInputError when a part is not a readable grasp table.
        """
        import pyarrow.parquet as pq
        rows = []
        for part in parts(path):
            try:
                table = pq.read_table(part)
            except (OSError, ValueError) as exc:  # pyarrow's ArrowInvalid is a ValueError
                raise InvalidInputError(f"grasp database part {part} is not readable: {exc}") from None
            missing = set(COLUMNS) - set(table.column_names)
            if missing:
                raise InvalidInputError(f"grasp database part {part} lacks the columns {sorted(missing)}")
            rows += table.select(list(COLUMNS)).to_pylist()
        return cls(rows)

    def __len__(self) -> int:
        return sum(len(found) for found in self._by_key.values())

    def keys(self) -> set[tuple[str, str]]:
        """Every ``(mesh_sha256, options_hash)`` with rows (grasps, none found, or failed)."""
        return set(self._by_key)

    def has(self, mesh_sha256: str, options_hash: str) -> bool:
        """Rows of any status for the mesh and options."""
        return (mesh_sha256, options_hash) in self._by_key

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
                                     "" if grasps else first["reason"]))
        return sorted(out, key=lambda s: (s.mesh_path, s.fingers, s.mu))
