"""Where a request's object comes from: a mesh URI through the bounded cache, an inline mesh, and the
grasp database that may answer for it."""

from __future__ import annotations

import os
import threading
from typing import Callable

from formclosure_ros.common.budget import Budget
from formclosure_ros.common.exceptions import InvalidInputError
from formclosure_ros.geometry.mesh import GraspObject
from formclosure_ros.ros import convert
from formclosure_ros.ros.database_source import DatabaseSource
from formclosure_ros.ros.memory import release_free_memory
from formclosure_ros.ros.meshes import MeshCache, allowed_path
from formclosure_ros.ros.parameters import NodeSettings

#: Vertices and triangles of an inline mesh above which the memory its message held is handed back to
#: the system once converted (a small mesh frees little).
TRIM_ELEMENTS = 10_000


class ObjectSource:
    """The objects of the node's requests, within the loading limits of the settings.

    Parameters
    ----------
    warn, inform
        Where the grasp database's warnings and what it holds after each load go (the node's logger).
    """

    def __init__(self, warn: Callable[[str], object], inform: Callable[[str], object]) -> None:
        self.meshes = MeshCache()
        self._warn = warn
        self._inform = inform
        self._database: DatabaseSource | None = None
        self._lock = threading.Lock()

    def load(self, uri: str, settings: NodeSettings, budget: Budget | None = None) -> tuple[str, GraspObject]:
        """The file path of a mesh URI and its object, within the loading limits (and ``budget``, a
        request's); the messages name the URI as the request gave it, not the path it resolved to (no
        install paths in answers)."""
        path = allowed_path(uri, settings.mesh_directories)
        self.meshes.capacity_bytes = settings.mesh_cache_bytes
        try:
            return path, self.meshes.get(path, max_bytes=settings.max_mesh_bytes,
                                         max_triangles=settings.max_triangles,
                                         max_pieces=settings.max_pieces, budget=budget,
                                         scale=settings.mesh_scale, largest_body=settings.largest_body)
        except InvalidInputError as exc:
            raise InvalidInputError(str(exc).replace(path, uri)) from None

    def of_request(self, request, inline: bool, settings: NodeSettings,
                   budget: Budget) -> tuple[str, GraspObject]:
        """The request's object and how diagnostics name it: its ``inline`` mesh, or the mesh file."""
        if not inline:
            return self.load(settings.mesh_path, settings, budget)
        large = len(request.mesh.vertices) + len(request.mesh.triangles) > TRIM_ELEMENTS
        loads = self.meshes.loads
        try:
            vertices, triangles = convert.mesh_arrays(request.mesh, settings.max_triangles)
            # A goal's request lives as long as its result (goal_result_timeout): its mesh, one Python
            # object a point, goes now.
            request.mesh.vertices, request.mesh.triangles = [], []
            self.meshes.capacity_bytes = settings.mesh_cache_bytes
            return 'inline mesh', self.meshes.get_inline(vertices, triangles, settings.max_triangles,
                                                         max_pieces=settings.max_pieces, budget=budget,
                                                         scale=settings.mesh_scale,
                                                         largest_body=settings.largest_body)
        finally:
            request.mesh.vertices, request.mesh.triangles = [], []
            if large and self.meshes.loads == loads:  # the memory it held back to the system (a load
                release_free_memory()                 # by the cache has done so already)

    @staticmethod
    def file_problems(settings: NodeSettings, changed: frozenset[str]) -> list[str]:
        """What is wrong with the files and folders the ``changed`` parameters name, one sentence each
        naming the parameter (empty: nothing): the mesh file (it exists, is readable and within
        ``mesh_directories``), the directories meshes may come from, the grasp database's folder.
        Directories that leave the default mesh out are not refused: they bound what requests may name."""
        problems = []
        if 'mesh_directories' in changed:
            problems += [f'mesh_directories: {d!r} is not a directory'
                         for d in settings.mesh_directories.split(os.pathsep) if d and not os.path.isdir(d)]
        if 'mesh_path' in changed:
            uri = settings.mesh_path
            try:
                path = allowed_path(uri, settings.mesh_directories)
                if not os.path.isfile(path):
                    raise InvalidInputError(f'{uri!r}: no such file')
                if not os.access(path, os.R_OK):
                    raise InvalidInputError(f'{uri!r}: not readable')
            except InvalidInputError as exc:
                problems.append(f'mesh_path: {exc}')
        folder = settings.grasp_database
        if 'grasp_database' in changed and folder and not os.path.isdir(folder):
            problems.append(f'grasp_database: {folder!r} is not a folder (formclosure-batch --output writes '
                            'one)')
        return problems

    def database(self, path: str) -> DatabaseSource:
        """The grasp database at ``path`` (a new source, read in the background, when ``path`` names
        another folder than the current one)."""
        with self._lock:
            if self._database is None or self._database.path != path:
                if self._database is not None:
                    self._database.close(timeout=0)  # its reader stops between two slices
                self._database = DatabaseSource(path, warn=self._warn, inform=self._inform)
                self._database.refresh()
            return self._database

    @property
    def current_database(self) -> DatabaseSource | None:
        """The source of the last database asked for (None before any)."""
        with self._lock:
            return self._database

    def close(self, timeout: float) -> None:
        """Stop reading the database (waiting up to ``timeout`` seconds)."""
        with self._lock:
            database, self._database = self._database, None
        if database is not None:
            database.close(timeout)
