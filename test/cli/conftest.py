"""Fixtures of the command lines' tests."""

import os
import subprocess
import sys

import pytest


@pytest.fixture
def into_closed_pipe():
    """``into_closed_pipe(module, *args)``: run ``python -m module args`` with its stdout a pipe whose
    reader (``| head``) is gone before anything is written; the CompletedProcess (stderr as text)."""
    def run(module, *args):
        read, write = os.pipe()
        os.close(read)
        try:
            return subprocess.run([sys.executable, '-m', module, *map(str, args)], stdout=write,
                                  stderr=subprocess.PIPE, text=True, timeout=120)
        finally:
            os.close(write)
    return run
