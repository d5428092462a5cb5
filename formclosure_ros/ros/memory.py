"""Freed memory back to the system, so that a node that loads large meshes for days keeps the resident
size of what it holds, not of the largest loads it ever did.

CPython frees a loaded mesh's arrays and objects to glibc's malloc, which keeps much of it (one arena per
thread of the executor, fragmented by the many small face objects), so that a stream of large meshes
grows the node far beyond its cache (measured in ``docs/benchmarks.md``).  Fewer arenas and a
``malloc_trim`` after each load hand it back (the same remedy as Dask's workers).  Elsewhere than on
glibc both calls do nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools

#: mallopt parameter of glibc's <malloc.h>.
_M_ARENA_MAX = -8


@functools.lru_cache(maxsize=1)
def _glibc():
    try:
        libc = ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6')
        libc.malloc_trim.argtypes = [ctypes.c_size_t]
        libc.mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
        return libc
    except (OSError, AttributeError):
        return None


def limit_malloc_arenas(count: int = 2) -> bool:
    """At most ``count`` malloc arenas for the threads started from now on; False where not glibc."""
    libc = _glibc()
    return bool(libc is not None and libc.mallopt(_M_ARENA_MAX, count))


def release_free_memory() -> bool:
    """Return the free memory at the top and inside every malloc arena to the system (glibc
    ``malloc_trim(0)``); False where not glibc."""
    libc = _glibc()
    return bool(libc is not None and libc.malloc_trim(0))
