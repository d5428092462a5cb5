"""The node's SIGINT and SIGTERM handlers, kept installed whatever a library does.

A library may install a handler of its own in C (``sigaction``) and fail to give the process's back:
OSQP does this around every solve, and two solves in two threads used to leave its handler in place
for good (the solver now serialises them, :data:`formclosure_ros.solver.qp.SOLVE_LOCK`).  Python cannot
see such a change (``signal.getsignal`` reports what Python installed), so :class:`ShutdownSignals`
reads the C-level handler itself and installs Python's again when another has taken its place.
"""

from __future__ import annotations

import ctypes
import signal
import threading

#: The signals that stop the node.
SIGNALS = (signal.SIGINT, signal.SIGTERM)
#: Bytes of a ``struct sigaction`` at least (glibc x86_64 and aarch64: 152); the handler comes first.
_SIGACTION_BYTES = 512


def _libc():
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.sigaction.argtypes = [ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p]
        return libc
    except (OSError, AttributeError):
        return None


_LIBC = _libc()


def c_handler(signum: int) -> int | None:
    """The address of the C-level handler of ``signum`` (None where it cannot be read)."""
    if _LIBC is None:
        return None
    action = ctypes.create_string_buffer(_SIGACTION_BYTES)
    if _LIBC.sigaction(signum, None, action) != 0:
        return None
    return ctypes.c_void_p.from_buffer(action).value or 0


class ShutdownSignals:
    """Install ``handler`` for SIGINT and SIGTERM (main thread only) and keep it installed.

    Parameters
    ----------
    handler
        ``handler(signum, frame)``, as :func:`signal.signal` takes it.
    borrowed
        A lock held while a library has the handler for a moment and gives it back (OSQP's solve,
        :data:`formclosure_ros.solver.qp.SOLVE_LOCK`): its handler seen then is no takeover, so
        :meth:`keep` looks only while it can take that lock at once.

    Call :meth:`keep` often (the node's spin loop does, every wait) and :meth:`restore` at the end.
    """

    def __init__(self, handler, borrowed=None) -> None:
        self.handler = handler
        self.borrowed = borrowed if borrowed is not None else threading.Lock()
        self.previous = {s: signal.signal(s, handler) for s in SIGNALS}
        self._ours = {s: c_handler(s) for s in SIGNALS}
        #: Times a handler had been replaced behind Python's back and was installed again.
        self.reinstalled = 0

    def keep(self) -> bool:
        """Install the handler again where a library replaced it in C and did not give it back; True if
        one had been replaced (False too while the handler is lent)."""
        if not self.borrowed.acquire(blocking=False):
            return False
        try:
            taken = [s for s, ours in self._ours.items() if ours is not None and c_handler(s) != ours]
            for s in taken:
                signal.signal(s, self.handler)
        finally:
            self.borrowed.release()
        self.reinstalled += len(taken)
        return bool(taken)

    def restore(self) -> None:
        """Put back the handlers there were before."""
        for s, previous in self.previous.items():
            if previous is not None:  # None: not installed from Python, nothing Python can put back
                signal.signal(s, previous)
