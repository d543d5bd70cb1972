"""Custom node layouts: an ``(M, 2)`` or ``(M, 3)`` array, or a CSV file of coordinates.

Accepted wherever a hex grid is (:mod:`hexloc.deployment`, which offers these names too).
Positions are in metres, ``x, y`` horizontal and ``z`` up.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["as_layout", "load_layout"]

_MIN_NODES = 3  # fewest nodes a layout may have (a TDoA fix needs a reference and two more)


def _validate_layout(a: NDArray[np.float64], where: str) -> NDArray[np.float64]:
    if a.ndim != 2 or a.shape[1] not in (2, 3):
        raise ValueError(f"{where}: layout must have shape (M, 2) or (M, 3), got {a.shape}")
    if a.shape[0] < _MIN_NODES:
        raise ValueError(f"{where}: layout needs at least {_MIN_NODES} nodes, got {a.shape[0]}")
    bad = ~np.isfinite(a).all(axis=1)
    if np.any(bad):
        raise ValueError(f"{where}: node {int(np.argmax(bad))} has a non-finite coordinate")
    _, first, counts = np.unique(a, axis=0, return_index=True, return_counts=True)
    if np.any(counts > 1):
        dup = a[first[np.argmax(counts > 1)]]
        raise ValueError(f"{where}: duplicate node at {tuple(float(v) for v in dup)}")
    return a


def as_layout(layout: ArrayLike | str | os.PathLike) -> NDArray[np.float64]:
    """Validate a node layout given as an array or as a CSV path (see :func:`load_layout`).

    Parameters
    ----------
    layout : array_like, [M, 2] or [M, 3], or str or path-like
        Node ``x, y[, z]`` [m], or a CSV file of them.

    Returns
    -------
    ndarray, [M, 2] or [M, 3]
        A float copy of the layout.

    Raises
    ------
    ValueError
        If the shape is not ``(M, 2)`` or ``(M, 3)``, there are fewer than 3 nodes, a
        coordinate is not finite, or two nodes coincide (identical rows).
    """
    if isinstance(layout, str | os.PathLike):
        return load_layout(layout)
    try:
        a = np.array(layout, dtype=float)
    except (TypeError, ValueError):
        raise ValueError("layout must be a numeric (M, 2) or (M, 3) array") from None
    return _validate_layout(a, "layout")


_HEADER_NAMES = ("x", "y", "z")


def load_layout(path: str | os.PathLike) -> NDArray[np.float64]:
    """Read a node layout from a CSV file.

    Format: one node per line, comma-separated numbers ``x, y, z`` [m], or ``x, y`` (then
    the result has 2 columns and :func:`draw_nodes` draws the heights). Blank lines and
    lines starting with ``#`` are skipped. An optional header line names the columns with
    ``x``, ``y`` and optionally ``z`` (case-insensitive, any order, each once); columns
    are returned in ``x, y, z`` order. Without a header the first data line fixes the
    number of columns (2 or 3) and every line must have the same.

    Parameters
    ----------
    path : str or path-like
        CSV file.

    Returns
    -------
    ndarray, [M, 3] or [M, 2]
        Node coordinates. [m]

    Raises
    ------
    ValueError
        One line naming the file and line number for a malformed line, e.g.
        ``layout.csv line 4: expected 3 numbers, got 'a,b'``; or for an invalid layout
        (see :func:`as_layout`).
    """
    name = os.fspath(path)
    try:
        text = Path(name).read_text(encoding="utf-8")
    except OSError as e:
        raise ValueError(f"{name}: cannot read layout ({e.strerror or e})") from None
    order: list[int] | None = None  # permutation of file columns into x, y, z
    n_cols: int | None = None
    rows: list[list[float]] = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        fields = [f.strip() for f in line.split(",")]
        if n_cols is None:  # first content line: a header or the first data row
            names = [f.lower() for f in fields]
            if all(f in _HEADER_NAMES for f in names):
                if (
                    len(set(names)) != len(names)
                    or not {"x", "y"} <= set(names)
                    or len(names) not in (2, 3)
                ):
                    raise ValueError(
                        f"{name} line {lineno}: header must name x, y and optionally z "
                        f"once each, got {line!r}"
                    )
                n_cols = len(names)
                order = [names.index(c) for c in _HEADER_NAMES[:n_cols]]
                continue
            if len(fields) not in (2, 3):
                raise ValueError(
                    f"{name} line {lineno}: expected 2 or 3 numbers (x, y[, z]), got {line!r}"
                )
            n_cols = len(fields)
        try:
            if len(fields) != n_cols:
                raise ValueError
            vals = [float(f) for f in fields]
            if not all(math.isfinite(v) for v in vals):
                raise ValueError
        except ValueError:
            raise ValueError(
                f"{name} line {lineno}: expected {n_cols} numbers, got {line!r}"
            ) from None
        rows.append(vals if order is None else [vals[i] for i in order])
    if not rows:
        raise ValueError(f"{name}: no nodes found")
    return _validate_layout(np.array(rows, dtype=float), name)
