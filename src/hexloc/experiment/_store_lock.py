"""The lock of a run directory: one process at a time may run into it.

``flock`` on ``DIR/.lock``, which holds the running process's pid; a file system without
locks runs unlocked. A forked child closes its copies of the lock descriptors (closing a
copy does not release the parent's lock, and a child outliving its parent must not keep
the directory locked).
"""

from __future__ import annotations

import errno
import fcntl
import os
from pathlib import Path

from hexloc.errors import StoreError

#: errno values of a file system that does not support locks.
_NO_LOCKS = {errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL}


def try_lock(root: Path, lock_path: Path) -> int | None:
    """Take the lock of ``root`` (its descriptor; None if the directory does not
    exist) or raise a one-line :class:`StoreError` naming the pid holding it."""
    try:
        fd = os.open(lock_path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
    except OSError as err:
        if err.errno == errno.ENOENT:  # check() on a directory that does not exist
            return None
        raise
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as err:
        if err.errno in _NO_LOCKS:  # a file system without locks: run unlocked
            return fd
        try:
            pid = os.read(fd, 32).decode("ascii", "replace").strip()
        except OSError:
            pid = ""
        os.close(fd)
        if err.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
            who = f" (pid {pid})" if pid.isdigit() else ""
            raise StoreError(
                f"{root} is in use by another hexloc process{who}; wait for it to "
                "finish or choose another --out"
            ) from None
        raise
    return fd


def take_lock(root: Path, lock_path: Path) -> int:
    """Take the lock and write this process's pid into it; its descriptor."""
    fd = try_lock(root, lock_path)
    if fd is None:  # pragma: no cover - the directory was just created
        raise StoreError(f"{root}: cannot create the lock file")
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    HELD_LOCKS.add(fd)
    return fd


#: Lock descriptors held by this process; a forked child closes its copies (closing a
#: copy does not release the parent's lock, and a child outliving its parent must not
#: keep the directory locked).
HELD_LOCKS: set[int] = set()


def _close_inherited_locks() -> None:
    for fd in list(HELD_LOCKS):
        try:
            os.close(fd)
        except OSError:
            pass
    HELD_LOCKS.clear()


os.register_at_fork(after_in_child=_close_inherited_locks)
