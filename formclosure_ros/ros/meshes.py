"""Where the node's meshes come from: mesh URIs (path, ``file://``, ``package://``) and a bounded cache."""

from __future__ import annotations

import collections
import os
import threading
import urllib.parse

from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

from formclosure_ros.core.exceptions import InvalidInputError
from formclosure_ros.core.mesh import GraspObject, load_object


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
            share = get_package_share_directory(package)
        except (PackageNotFoundError, ValueError):
            raise InvalidInputError(f'cannot resolve {uri!r}: package {package!r} not found in the ament '
                                    'index (is its install space sourced?)') from None
        return os.path.join(share, rel)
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


class MeshCache:
    """A bounded LRU cache of loaded meshes keyed on (real path, mtime_ns, size); thread safe.

    ``loads`` counts the files actually loaded, ``hits`` the lookups answered from the cache.
    """

    def __init__(self, capacity: int = 8, loader=load_object) -> None:
        self.capacity = capacity
        self.loads = 0
        self.hits = 0
        self._loader = loader
        self._entries: collections.OrderedDict = collections.OrderedDict()
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return len(self._entries)

    def get(self, path: str) -> GraspObject:
        """The object of a mesh file; raises InvalidInputError for a missing or bad file."""
        try:
            st = os.stat(path)
        except OSError:
            return self._loader(path)  # raises the solver's message (missing, unreadable, ...)
        key = (os.path.realpath(path), st.st_mtime_ns, st.st_size)
        with self._lock:
            if key in self._entries:
                self._entries.move_to_end(key)
                self.hits += 1
                return self._entries[key]
        obj = self._loader(path)  # outside the lock: a slow load does not block other lookups
        with self._lock:
            for old in [k for k in self._entries if k[0] == key[0]]:
                del self._entries[old]  # an older version of the same file
            self._entries[key] = obj
            self.loads += 1
            while len(self._entries) > self.capacity:
                self._entries.popitem(last=False)
        return obj
