"""Files read from paths a caller gives: only regular files, opened without ever blocking on one.

A FIFO, a device or a socket given as a mesh or found in a folder must not be opened (a FIFO blocks the
open until a writer comes, a device may be endless): :func:`open_regular` checks the path before it
opens it, opens it ``O_NONBLOCK`` (a FIFO swapped in meanwhile is not waited on) and checks the open
file again.  The mesh loader, the batch and the grasp database read through it.
"""

from __future__ import annotations

import errno
import os
import stat


class NotRegularFileError(OSError):
    """A path that is not a regular file; :attr:`kind` says what it is ("a FIFO", "a directory", ...)."""

    def __init__(self, path: str, kind: str) -> None:
        super().__init__(errno.EINVAL, f"not a regular file ({kind})", path)
        self.kind = kind


def file_kind(mode: int) -> str:
    """What a file of ``st_mode`` ``mode`` is, in words ("a FIFO", "a directory", "a regular file")."""
    for test, kind in ((stat.S_ISREG, "a regular file"), (stat.S_ISDIR, "a directory"),
                       (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"),
                       (stat.S_ISLNK, "a symbolic link")):
        if test(mode):
            return kind
    return "not a file"


def open_regular(path: str | os.PathLike, follow_symlinks: bool = True):
    """``path`` opened for reading in binary mode, if it is a regular file.

    Raises
    ------
    NotRegularFileError
        For anything but a regular file (and for a symbolic link when ``follow_symlinks`` is False).
    OSError
        For a missing or unreadable path.
    """
    name = os.fspath(path)
    st = os.stat(name, follow_symlinks=follow_symlinks)
    if not stat.S_ISREG(st.st_mode):
        raise NotRegularFileError(name, file_kind(st.st_mode))
    flags = os.O_RDONLY | os.O_NONBLOCK | (0 if follow_symlinks else getattr(os, "O_NOFOLLOW", 0))
    try:
        fd = os.open(name, flags)
    except OSError as exc:
        if exc.errno == errno.ELOOP and not follow_symlinks:  # made a link since the stat
            raise NotRegularFileError(name, "a symbolic link") from None
        raise
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            raise NotRegularFileError(name, file_kind(mode))
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def one_line(exc: BaseException) -> str:
    """An exception's text on one line (its type's name when it has none)."""
    return " ".join(str(exc).split()) or type(exc).__name__
