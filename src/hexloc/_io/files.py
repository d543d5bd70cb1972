"""Files written so that a reader sees the old content or the new, never a part.

Shared by the run store (:mod:`hexloc.experiment.store`), the figures and the report
(:mod:`hexloc.render`); it imports nothing of hexloc, so neither layer reaches into the
other for it. Files are created with mode ``0o666`` minus the umask, like any other output.
"""

from __future__ import annotations

import errno
import os
from pathlib import Path

__all__ = [
    "atomic_write_bytes",
    "atomic_write_text",
    "oneline",
    "tmp_name",
    "tmp_suffix",
    "write_new",
]

_TMP_COUNTER = iter(range(1 << 62))


def oneline(err: OSError) -> str:
    """What went wrong, with the errno's name (``Read-only file system [EROFS]``)."""
    code = errno.errorcode.get(err.errno or 0, "")
    return (err.strerror or str(err)) + (f" [{code}]" if code else "")


def tmp_suffix() -> str:
    """A suffix no other temporary file of this process has (``<pid>-<counter>``)."""
    return f"{os.getpid()}-{next(_TMP_COUNTER)}"


def tmp_name(path: Path) -> Path:
    """The temporary file a write of ``path`` goes to before it is renamed."""
    return path.parent / f".{path.name}.{tmp_suffix()}.tmp"


def write_new(path: str | Path, data: bytes, *, sync: bool = False) -> None:
    """Write ``data`` to a new file ``path`` with mode 0o666 minus the umask."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o666)
    try:
        view = memoryview(data)
        while view:
            n = os.write(fd, view)
            view = view[n:]
        if sync:
            os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write_bytes(path: Path, data: bytes, *, sync: bool = True) -> None:
    """Write a file so that readers see the old or the new content, never a part."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = tmp_name(path)
    try:
        write_new(tmp, data, sync=sync)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_text(path: Path, text: str) -> None:
    """Write a text file so that readers see the old or the new content, never a part
    (mode 0o666 minus the umask, like any other output)."""
    atomic_write_bytes(Path(path), text.encode("utf-8"))
