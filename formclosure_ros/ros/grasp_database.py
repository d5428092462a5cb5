"""Answers from the grasp database: the node's side of ``formclosure-batch``.

A request for automatic faces on a mesh file is answered from the database (parameter
``grasp_database``) when the file's content hash and the request's plan options (all but the time limit,
:func:`formclosure_ros.beyond.catalogue.options_hash`) have grasps there that no time limit cut short:
the same grasps a fresh plan gives, ranked, at the cost of a lookup.  Rows a fresh plan might not give
(a plan that reached a share of its time limit, a grasp dropped by the checks) are not served.  The
database is read again when its files change (checked at most every :data:`RECHECK_SECONDS`).
"""

from __future__ import annotations

import os
import threading
import time

from formclosure_ros.beyond.catalogue import file_sha256, options_hash
from formclosure_ros.beyond.grasp_db import GraspDatabase, signature
from formclosure_ros.core.mesh import GraspObject
from formclosure_ros.core.options import PlanOptions
from formclosure_ros.core.outcomes import PlanStatus, Termination
from formclosure_ros.core.result import FingertipPose, Grasp, PlanResult
from formclosure_ros.ros.meshes import file_version

#: Seconds between two looks at the database's files for changes.
RECHECK_SECONDS = 1.0


class DatabaseSource:
    """The latest contents of the grasp database at ``path``, and the hashes of the mesh files asked for."""

    def __init__(self, path: str) -> None:
        self.path = path
        self._lock = threading.Lock()
        self._loading = threading.Lock()
        self._database = GraspDatabase()
        self._signature: tuple | None = None
        self._checked = -float('inf')
        self._hashes: dict[tuple, str] = {}
        self.loads = 0
        self.error = ''

    def database(self) -> GraspDatabase:
        """The database, read again if its files changed since the last look (an unreadable database
        is empty, with the reason in :attr:`error`).  One thread reads it; the others are answered
        from the previous contents meanwhile."""
        now = time.monotonic()
        with self._lock:
            if now - self._checked < RECHECK_SECONDS:
                return self._database
            self._checked = now
            database, known = self._database, self._signature
        current = signature(self.path)
        if current == known or not self._loading.acquire(blocking=False):
            return database
        try:
            try:
                database, error = GraspDatabase.load(self.path), ''
            except Exception as exc:  # a part being written by hand, a foreign file: keep serving
                database, error = GraspDatabase(), str(exc)
            with self._lock:
                self._database, self.error, self._signature = database, error, current
                self.loads += 1
            return database
        finally:
            self._loading.release()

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

    def answer(self, mesh_path: str, obj: GraspObject, options: PlanOptions) -> PlanResult | None:
        """The database's answer to automatic faces on ``mesh_path`` with ``options``, or None."""
        try:
            sha = self.mesh_sha256(mesh_path)
        except OSError:
            return None
        rows = self.database().query(sha, options_hash(options), fingers=options.finger_count,
                                     mu=options.friction_coefficient)
        if not _servable(rows, obj):
            return None
        grasps = tuple(_grasp(r) for r in rows[:options.max_grasps])
        best = grasps[0]
        fewer = '' if len(grasps) >= options.max_grasps else f' ({len(grasps)} of {options.max_grasps} asked)'
        message = (f'form closure from the grasp database: faces {list(best.face_indices)}, '
                   f'epsilon = {best.epsilon:.4g}, {len(grasps)} ranked grasp(s){fewer}')
        return PlanResult(PlanStatus.FORM_CLOSURE, message, Termination.FORM_CLOSURE,
                          face_indices=best.face_indices, contact_points=best.contact_points,
                          fingertip_poses=best.fingertip_poses, distance_difference=best.distance_difference,
                          epsilon=best.epsilon, torque_scale=float(rows[0]['torque_scale']),
                          center_of_mass=obj.center_of_mass, center_of_mass_source=obj.center_of_mass_source,
                          grasps=grasps)


def _servable(rows: list[dict], obj: GraspObject) -> bool:
    """Rows that are a fresh plan's answer: ranks 0..n-1, no plan cut short by its time limit, no grasp
    of the plan dropped by the checks (the best would then not be the plan's best), and faces of this
    object (the same triangles, every face index on it)."""
    return (bool(rows) and [r['rank'] for r in rows] == list(range(len(rows)))
            and not any(r['time_limited'] or r['unverified_dropped'] for r in rows)
            and all(r['triangles'] == len(obj.mesh.faces) for r in rows)
            and all(0 <= i < len(obj.faces) for r in rows for i in r['face_indices']))


def _grasp(row: dict) -> Grasp:
    poses = tuple(FingertipPose(p[:3], p[3:]) for p in row['fingertip_poses'])
    return Grasp(row['face_indices'], row['contact_points'], poses, float(row['epsilon']),
                 float(row['distance_difference']))
