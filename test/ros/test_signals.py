"""The node's shutdown signals stay installed when a library replaces them in C (as OSQP did)."""

import ctypes
import os
import signal
import time

import pytest

from formclosure_ros.ros.signals import ShutdownSignals, c_handler

pytestmark = pytest.mark.skipif(c_handler(signal.SIGINT) is None, reason='sigaction cannot be read here')


def _wait_for(received, count=1):
    end = time.monotonic() + 1.0
    while len(received) < count and time.monotonic() < end:
        time.sleep(0.01)


def test_a_handler_replaced_in_c_is_installed_again():
    received = []
    signals = ShutdownSignals(lambda signum, frame: received.append(signum))
    try:
        assert not signals.keep()  # nothing replaced: nothing done
        libc = ctypes.CDLL(None)
        libc.signal.argtypes, libc.signal.restype = [ctypes.c_int, ctypes.c_void_p], ctypes.c_void_p
        libc.signal(signal.SIGINT, 1)  # SIG_IGN, behind Python's back: Python still reports its handler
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
