"""Where drawn figure files go: written atomically, or handed to a collector.

Figure functions end with :func:`hexloc.render._style.save`, which renders a figure's PNG
and PDF into memory and passes them to :func:`deliver`. Outside :func:`capture` they are
written at once; inside, they are collected (a figure worker sends them to the process that
writes them). Either way a figure file is written whole or not at all: each file is
written beside its final name and renamed into place (``os.replace``), so that neither a
failed draw, nor a killed process, nor a Ctrl-C leaves a half-written figure.

This module imports no plotting library.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Sequence
from pathlib import Path

from hexloc._io.files import atomic_write_bytes

__all__ = ["capture", "captured_dir", "deliver", "write_files"]

#: The collector of the innermost :func:`capture`, else None (write at once).
_SINK: list[tuple[str, bytes]] | None = None


@contextlib.contextmanager
def capture() -> Iterator[list[tuple[str, bytes]]]:
    """Within the block, :func:`deliver` appends ``(file name, bytes)`` to the yielded list
    instead of writing."""
    global _SINK
    previous, _SINK = _SINK, []
    try:
        yield _SINK
    finally:
        _SINK = previous


def captured_dir() -> Path:
    """The folder to hand to a figure function whose files are captured (only their names
    count); outside :func:`capture`, an error (they would land in the working directory)."""
    if _SINK is None:
        raise RuntimeError("a captured figure call outside hexloc.render._sink.capture()")
    return Path("figures")


def write_files(out_dir: str | Path, files: Sequence[tuple[str, bytes]]) -> list[Path]:
    """Write ``(file name, bytes)`` pairs into ``out_dir``, each atomically.

    Without an fsync: a figure is cheap to draw again, and a reader never sees a part of one.
    """
    out = Path(out_dir)
    if files:
        out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, data in files:
        path = out / name
        try:
            atomic_write_bytes(path, data, sync=False)
        except OSError as err:
            if err.errno is None:
                raise
            # Name the figure, not the temporary file beside it.
            raise OSError(err.errno, err.strerror, str(path)) from None
        paths.append(path)
    return paths


def deliver(out_dir: str | Path, files: Sequence[tuple[str, bytes]]) -> list[Path]:
    """Write ``files`` into ``out_dir`` (or collect them inside :func:`capture`); return
    their paths."""
    if _SINK is not None:
        _SINK.extend(files)
        return [Path(out_dir) / name for name, _ in files]
    return write_files(out_dir, files)
