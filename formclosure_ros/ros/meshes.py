"""Where the node's meshes come from: mesh URIs (path, ``file://``, ``package://``) and a bounded cache."""

from __future__ import annotations

import collections
import functools
import hashlib
import os
import threading
import urllib.parse

import numpy as np
from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

from formclosure_ros.common.budget import Budget
from formclosure_ros.common.exceptions import InvalidInputError
from formclosure_ros.geometry.mesh import GraspObject, check_scale, load_object, object_from_arrays
from formclosure_ros.ros.memory import release_free_memory


def resolve_mesh_uri(uri: str) -> str:
    """The file path of a mesh URI: a plain path, ``file://`` or ``package://pkg/rel``.

    ``package://`` resolves through the ament index (the package's share
    directory).  Raises InvalidInputError for an empty string, another URI
    scheme, an unknown package or a URI without a file part.
    """
    if not isinstance(uri, str) or not uri.strip():
        raise InvalidInputError('mesh path is empty: give a file path, file:// or package:// URI')
    try:
        parsed = urllib.parse.urlparse(uri)
    except ValueError as exc:  # e.g. "file://[x": an unclosed IPv6 bracket
        raise InvalidInputError(f'cannot parse mesh URI {uri!r}: {exc}') from None
    if parsed.scheme == 'package':
        package, rel = parsed.netloc, urllib.parse.unquote(parsed.path).lstrip('/')
        if not package or not rel:
            raise InvalidInputError(f'package URI must be package://<package>/<path>, got {uri!r}')
        try:
            share = _share_directory(package, os.environ.get('AMENT_PREFIX_PATH', ''))
        except (PackageNotFoundError, ValueError):
            raise InvalidInputError(f'cannot resolve {uri!r}: package {package!r} not found in the ament '
                                    'index (is its install space sourced?)') from None
        path = os.path.realpath(os.path.join(share, rel))
        if os.path.commonpath([share, path]) != share:
            raise InvalidInputError(f'{uri!r} leaves the share directory of package {package!r}')
        return path
    if parsed.scheme == 'file':
        if parsed.netloc not in ('', 'localhost'):
            raise InvalidInputError(f'file URI must name a local file (file:///path), got {uri!r}')
        if not parsed.path:
            raise InvalidInputError(f'file URI has no path: {uri!r}')
        return urllib.parse.unquote(parsed.path)
    if '://' in uri:
        raise InvalidInputError(f'unsupported mesh URI scheme {parsed.scheme!r} in {uri!r}: use a path, '
                                'file:// or package://')
    return os.path.expanduser(uri)


@functools.lru_cache(maxsize=64)
def _share_directory(package: str, ament_prefix_path: str) -> str:
    """The real share directory of ``package`` under ``ament_prefix_path`` (cached: an index lookup
    reads files, which a request should not repeat)."""
    return os.path.realpath(get_package_share_directory(package))


def file_version(st: os.stat_result) -> tuple:
    """What changes with the contents of a file: device, inode, size, mtime and ctime (a rewrite in place
    that keeps the size and restores the mtime, as ``cp -p`` and ``rsync -t`` do, changes the ctime)."""
    return st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns


def check_allowed(path: str, uri: str, directories: str) -> None:
    """Refuse a mesh whose real path is outside every one of the ``os.pathsep``-separated directories."""
    if not directories:
        return
    real = os.path.realpath(path)
    roots = [os.path.realpath(d) for d in directories.split(os.pathsep) if d]
    if not any(os.path.commonpath([root, real]) == root for root in roots):
        raise InvalidInputError(f'{uri!r} is outside the directories meshes may come from '
                                '(parameter mesh_directories)')


def allowed_path(uri: str, directories: str) -> str:
    """The file path of a mesh URI (:func:`resolve_mesh_uri`), refused outside ``directories``
    (:func:`check_allowed`)."""
    path = resolve_mesh_uri(uri)
    check_allowed(path, uri, directories)
    return path


class MeshCache:
    """An LRU cache of loaded meshes, bounded by the memory they hold; thread safe.

    The key is the file's identity and state: real path, device, inode, size, and modification and
    status-change times in ns (a file replaced by ``cp -p`` or ``rsync -t`` keeps its mtime but not its
    ctime or inode), so a changed file is always loaded again.  ``capacity_bytes`` bounds the estimated
    memory of the cached objects (:func:`object_bytes`); an object larger than it is not cached.
    ``loads`` counts the files actually loaded, ``hits`` the lookups answered from the cache.
    After each load the freed memory is handed back to the system (:mod:`formclosure_ros.ros.memory`).
    """

    def __init__(self, capacity_bytes: int = 128 * 2 ** 20, loader=load_object) -> None:
        self.capacity_bytes = capacity_bytes
        self.loads = 0
        self.hits = 0
        self._loader = loader
        self._entries: collections.OrderedDict = collections.OrderedDict()  # key -> (object, bytes)
        self._bytes = 0
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return len(self._entries)

    @property
    def bytes(self) -> int:
        """Estimated memory of the cached objects."""
        return self._bytes

    def clear(self) -> None:
        """Drop every cached object (a managed node's cleanup)."""
        with self._lock:
            self._entries.clear()
            self._bytes = 0
        release_free_memory()

    def get(self, path: str, **limits) -> GraspObject:
        """The object of a mesh file; raises InvalidInputError for a missing or bad file.

        ``limits`` (``max_bytes``, ``max_triangles``, ``max_pieces``, ``budget``, ``scale``,
        ``largest_body``) go to the loader; each scale (and choice of body) of a file is an entry of its
        own.  A load stopped by its budget
        (``PlanningStopped``) or refused is not cached: the next request loads again.
        """
        try:
            st = os.stat(path)
        except OSError:
            return self._loader(path, **limits)  # raises the solver's message (missing, unreadable, ...)
        key = ((os.path.realpath(path), _scale_key(limits.get('scale')), bool(limits.get('largest_body'))),
               *file_version(st))
        return self._cached(key, lambda: self._loader(path, **limits))

    def get_inline(self, vertices: np.ndarray, triangles: np.ndarray, max_triangles: int | None = None, *,
                   max_pieces: int | None = None, budget: Budget | None = None, scale=1.0,
                   largest_body: bool = False) -> GraspObject:
        """The object of an inline mesh (``(v, 3)`` vertices, ``(t, 3)`` triangles), cached by content:
        the same arrays, from any request, are one entry.  The limits and the budget are those of
        :func:`~formclosure_ros.geometry.mesh.object_from_arrays`."""
        V = np.ascontiguousarray(vertices, dtype=float)
        T = np.ascontiguousarray(triangles, dtype=np.int64)
        digest = hashlib.sha256(V.tobytes() + b'|' + T.tobytes()).hexdigest()
        key = ((f'inline:{digest}', _scale_key(scale), largest_body), V.shape, T.shape)
        return self._cached(key, lambda: object_from_arrays(V, T, max_triangles, max_pieces=max_pieces,
                                                            budget=budget, scale=scale,
                                                            largest_body=largest_body))

    def _cached(self, key: tuple, load) -> GraspObject:
        """The object of ``key`` from the cache, or ``load()`` and keep it (``key[0]`` names the source:
        an entry of the same source with another key is an older version, dropped)."""
        with self._lock:
            if key in self._entries:
                self._entries.move_to_end(key)
                self.hits += 1
                return self._entries[key][0]
        try:
            obj = load()  # outside the lock: a slow load does not block other lookups
        except BaseException:
            release_free_memory()  # what a failed load allocated goes back
            raise
        size = object_bytes(obj)
        with self._lock:
            self.loads += 1
            for old in [k for k in self._entries if k[0] == key[0]]:
                self._bytes -= self._entries.pop(old)[1]  # an older version of the same file
            if size <= self.capacity_bytes:
                self._entries[key] = (obj, size)
                self._bytes += size
            while self._bytes > self.capacity_bytes:
                self._bytes -= self._entries.popitem(last=False)[1][1]
        release_free_memory()  # what the load freed and the meshes dropped go back to the system: a few ms
        return obj


def _scale_key(scale) -> tuple:
    """A mesh scale as part of a cache key (1 and [1, 1, 1] alike)."""
    return tuple(check_scale(1.0 if scale is None else scale))


#: Memory a loaded object holds per triangle (the mesh, trimesh's caches, the face triangle lists) and per
#: face (its plane, polygon and halfspace arrays; the Face objects are built on first use, about 1 kB
#: each, and not counted), as tracemalloc measured it on spheres, cylinders, annuli and finely meshed boxes
#: of 800 to 355,000 triangles (within 5 % of these figures).
BYTES_PER_TRIANGLE = 350
BYTES_PER_FACE = 270


def object_bytes(obj) -> int:
    """Estimated memory a loaded object holds (:data:`BYTES_PER_TRIANGLE`, :data:`BYTES_PER_FACE`)."""
    mesh = getattr(obj, 'mesh', None)
    if mesh is None:
        return 0
    return BYTES_PER_TRIANGLE * len(mesh.faces) + BYTES_PER_FACE * len(obj.faces)
