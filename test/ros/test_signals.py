"""The node's shutdown signals stay installed when a library replaces them in C (as OSQP did)."""

import ctypes
import os
import signal
import threading
import time

import pytest

from formclosure_ros.ros.signals import ShutdownSignals, c_handler

pytestmark = pytest.mark.skipif(c_handler(signal.SIGINT) is None, reason='sigaction cannot be read here')


def _wait_for(received, count=1):
    end = time.monotonic() + 1.0
    while len(received) < count and time.monotonic() < end:
        time.sleep(0.01)


def _ignore_sigint_in_c():
    """SIG_IGN for SIGINT, behind Python's back: Python still reports its own handler."""
    libc = ctypes.CDLL(None)
    libc.signal.argtypes, libc.signal.restype = [ctypes.c_int, ctypes.c_void_p], ctypes.c_void_p
    libc.signal(signal.SIGINT, 1)


def test_a_handler_replaced_in_c_is_installed_again():
    received = []
    signals = ShutdownSignals(lambda signum, frame: received.append(signum))
    try:
        assert not signals.keep()  # nothing replaced: nothing done
        _ignore_sigint_in_c()
        assert signal.getsignal(signal.SIGINT) is signals.handler
        os.kill(os.getpid(), signal.SIGINT)
        _wait_for(received)
        assert received == []  # the signal was lost: what the node suffered
        assert signals.keep() and signals.reinstalled == 1
        os.kill(os.getpid(), signal.SIGINT)
        _wait_for(received)
        assert received == [signal.SIGINT]
    finally:
        signals.restore()
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_a_handler_lent_for_a_moment_is_no_takeover():
    """While the borrowed lock is held (an OSQP solve has the handler and will give it back), keep()
    neither reports nor touches anything; once it is free, a handler not given back is installed again."""
    borrowed = threading.Lock()
    signals = ShutdownSignals(lambda signum, frame: None, borrowed=borrowed)
    try:
        with borrowed:
            _ignore_sigint_in_c()
            assert not signals.keep() and signals.reinstalled == 0
        assert signals.keep() and signals.reinstalled == 1
    finally:
        signals.restore()
