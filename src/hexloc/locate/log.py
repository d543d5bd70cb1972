"""Reading and checking a flight's measurement log.

A log is a folder of tables, each as CSV with a header line or as Parquet with the same
columns (``name.csv`` or ``name.parquet``; not both). Times are seconds on one clock.

``anchors``   ``id,x,y,z``: anchor id (integer, unique) and surveyed position [m]
``tdoa``      ``t,i,j,tdoa``: ``tdoa = |p - a_j| - |p - a_i|`` [m], anchor ids i != j
``altimeter`` ``t,range`` (optional): distance from the tag to the floor [m]
``rssi``      ``t,node,rssi_dbm`` (optional): received power of an anchor's signal [dBm]
``gnss``      ``t,x,y,z,std`` (optional): an external position and its std [m]
``truth``     ``t,x,y,z`` (optional): reference positions, for evaluation only [m]

A ``truth`` row with x, y and z all empty (a sample the motion capture lost) is dropped.

Every problem is one :class:`LogError` line naming the file, the line (CSV, the header is
line 1) or row (Parquet, from 0), the column and what is wrong. Times that go backwards are
refused unless the caller asks for the rows to be sorted by time (``sort_time=True``): a
log in arrival order with timestamps out of order usually means two clocks were mixed,
which no sorting repairs, so it is not done silently.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

__all__ = ["TABLES", "FlightLog", "LogError", "read_log"]

#: Columns of each table, and whether the table is required.
TABLES: dict[str, tuple[tuple[str, ...], bool]] = {
    "anchors": (("id", "x", "y", "z"), True),
    "tdoa": (("t", "i", "j", "tdoa"), True),
    "altimeter": (("t", "range"), False),
    "rssi": (("t", "node", "rssi_dbm"), False),
    "gnss": (("t", "x", "y", "z", "std"), False),
    "truth": (("t", "x", "y", "z"), False),
}

#: Integer-valued columns (anchor ids).
_INTEGER = {("anchors", "id"), ("tdoa", "i"), ("tdoa", "j"), ("rssi", "node")}

#: Largest magnitude accepted for a coordinate or range [m], a time [s] and an RSSI [dBm].
_LIMITS = {"coordinate": 1e5, "t": 1e10, "rssi_dbm": 200.0}


class LogError(ValueError):
    """A measurement log that cannot be used, as one line naming the file, line and field."""


@dataclass(frozen=True)
class FlightLog:
    """A flight's measurements, anchor ids mapped to indices ``0..M-1``.

    Attributes
    ----------
    folder : Path
    anchor_ids : ndarray of int, [M]
        The log's anchor ids, in the order of ``anchors``.
    anchors : ndarray, [M, 3]
        Anchor positions. [m]
    t, i, j, tdoa : ndarray, [R]
        TDoA rows: time [s], anchor indices (into ``anchors``) and the range difference
        ``|p - a_j| - |p - a_i|`` [m], sorted by time.
    altimeter : tuple (t [s], range [m]) or None
    rssi : tuple (t [s], anchor index, rssi [dBm]) or None
    gnss : tuple (t [s], xyz [m] [G, 3], std [m]) or None
    truth : tuple (t [s], xyz [m] [N, 3]) or None
    """

    folder: Path
    anchor_ids: NDArray[np.int64]
    anchors: NDArray[np.float64]
    t: NDArray[np.float64]
    i: NDArray[np.int64]
    j: NDArray[np.int64]
    tdoa: NDArray[np.float64]
    altimeter: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
    rssi: tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]] | None = None
    gnss: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]] | None = None
    truth: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None

    @property
    def duration(self) -> float:
        """Time from the first to the last TDoA row. [s]"""
        return float(self.t[-1] - self.t[0])

    def without_truth(self) -> FlightLog:
        """The same log with the reference positions removed (what an estimator sees)."""
        return FlightLog(**{**self.__dict__, "truth": None})


def _where(path: Path, row: int) -> str:
    return f"line {row + 2}" if path.suffix == ".csv" else f"row {row}"


def _find(folder: Path, name: str) -> Path | None:
    names = (folder / f"{name}.csv", folder / f"{name}.parquet")
    for p in names:  # there, but not a file: a folder, or a link to nothing
        if os.path.lexists(p) and not p.is_file():
            raise LogError(f"{p}: is not a readable file")
    found = [p for p in names if p.is_file()]
    if len(found) > 1:
        raise LogError(f"{folder}: both {name}.csv and {name}.parquet; keep one")
    return found[0] if found else None


#: Columns that may be empty all together in a row of a table: the row is then dropped (a
#: reference sample the motion capture lost; the evaluation leaves its gap out).
_MAY_BE_EMPTY = {"truth": ("x", "y", "z")}


def _read_table(path: Path, name: str) -> dict[str, NDArray]:
    """The table's columns as float arrays, every value checked; the rows
    :data:`_MAY_BE_EMPTY` allows are dropped, their file positions under ``"_row"``."""
    import pandas as pd

    columns, _ = TABLES[name]
    try:
        if path.suffix == ".csv":
            frame = pd.read_csv(path, dtype=str, keep_default_na=False, skipinitialspace=True)
        else:
            frame = pd.read_parquet(path)
    except (OSError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise LogError(f"{path}: cannot be read: {first}") from None
    except Exception as exc:  # pandas' parser errors, pyarrow's invalid files
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise LogError(f"{path}: cannot be read: {first}") from None
    frame.columns = [str(c).strip() for c in frame.columns]
    missing = [c for c in columns if c not in frame.columns]
    if missing:
        where = "line 1: header" if path.suffix == ".csv" else "columns"
        raise LogError(
            f"{path}: {where} lacks {', '.join(missing)} (expected {','.join(columns)}; got "
            f"{','.join(frame.columns) or 'nothing'})"
        )
    if len(frame) == 0:
        raise LogError(f"{path}: no rows after the header")
    blank = np.zeros(len(frame), dtype=bool)
    if name in _MAY_BE_EMPTY:
        blank[:] = True
        for col in _MAY_BE_EMPTY[name]:
            v = frame[col]
            blank &= v.isna().to_numpy() | (v.astype(str).str.strip() == "").to_numpy()
        if blank.all():
            raise LogError(f"{path}: every row's {','.join(_MAY_BE_EMPTY[name])} is empty")
    out: dict[str, NDArray] = {}
    for col in columns:
        raw = frame[col]
        values = np.array(pd.to_numeric(raw, errors="coerce"), dtype=float)
        values[blank] = 0.0  # dropped below
        bad = ~np.isfinite(values)
        if bad.any():
            row = int(np.flatnonzero(bad)[0])
            got = raw.iloc[row]
            got = float(got) if isinstance(got, np.floating) else got
            empty = got is None or got is pd.NA or (isinstance(got, str) and not got.strip())
            what = "is empty" if empty else "is not a finite number"
            raise LogError(f"{path}: {_where(path, row)}: {col}: {what} (got {got!r})")
        if (name, col) in _INTEGER:
            frac = values != np.round(values)
            if frac.any():
                row = int(np.flatnonzero(frac)[0])
                raise LogError(
                    f"{path}: {_where(path, row)}: {col}: is not an integer anchor id "
                    f"(got {raw.iloc[row]!r})"
                )
        limit = _LIMITS.get(
            col, _LIMITS["rssi_dbm"] if col == "rssi_dbm" else _LIMITS["coordinate"]
        )
        big = np.abs(values) > limit
        if big.any():
            row = int(np.flatnonzero(big)[0])
            raise LogError(
                f"{path}: {_where(path, row)}: {col}: is outside +-{limit:g} "
                f"(got {raw.iloc[row]!r})"
            )
        out[col] = values
    if blank.any():  # the kept rows, and their positions in the file
        out = {k: v[~blank] for k, v in out.items()}
        out["_row"] = np.flatnonzero(~blank)
    return out


def _check_time(
    path: Path, t: NDArray[np.float64], sort_time: bool, rows: NDArray[np.int64] | None = None
) -> NDArray[np.int64] | None:
    """The order that sorts ``t`` if asked for; refuse backwards times otherwise (``rows``:
    the file positions of ``t``'s rows, where some were dropped)."""
    back = np.flatnonzero(np.diff(t) < 0)
    if back.size == 0:
        return None
    if sort_time:
        return np.argsort(t, kind="stable")
    row = int(back[0]) + 1
    line = row if rows is None else int(rows[row])
    raise LogError(
        f"{path}: {_where(path, line)}: t: goes backwards (got {float(t[row])!r} after "
        f"{float(t[row - 1])!r}; "
        f"{back.size} such rows; sort the file by t, or pass sort_time / --sort-time to sort it)"
    )


def _index(path: Path, col: str, ids: NDArray, id_to_index: dict[int, int]) -> NDArray[np.int64]:
    out = np.empty(ids.size, dtype=np.int64)
    for k, v in enumerate(ids.astype(np.int64)):
        idx = id_to_index.get(int(v))
        if idx is None:
            known = ",".join(str(i) for i in id_to_index)
            raise LogError(
                f"{path}: {_where(path, k)}: {col}: anchor {int(v)} is not in anchors "
                f"(anchors has {known})"
            )
        out[k] = idx
    return out


def read_log(folder: str | Path, *, sort_time: bool = False) -> FlightLog:
    """Read and check a flight's log folder.

    Parameters
    ----------
    folder : str or Path
        The folder holding ``anchors`` and ``tdoa`` and the optional tables.
    sort_time : bool
        Sort rows whose times go backwards (stable) instead of refusing them.

    Returns
    -------
    FlightLog

    Raises
    ------
    LogError
        One line naming the file, the line or row and the column of the first problem.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise LogError(f"{folder}: is not a folder holding a flight log")
    paths: dict[str, Path] = {}
    for name, (_, required) in TABLES.items():
        path = _find(folder, name)
        if path is None and required:
            raise LogError(f"{folder}: has no {name}.csv (or {name}.parquet)")
        if path is not None:
            paths[name] = path

    anc = _read_table(paths["anchors"], "anchors")
    ids = anc["id"].astype(np.int64)
    seen: dict[int, int] = {}
    for k, v in enumerate(ids):
        if int(v) in seen:
            raise LogError(
                f"{paths['anchors']}: {_where(paths['anchors'], k)}: id: anchor {int(v)} appears "
                f"twice (first at {_where(paths['anchors'], seen[int(v)])})"
            )
        seen[int(v)] = k
    if len(ids) < 3:
        raise LogError(f"{paths['anchors']}: has {len(ids)} anchors; a fix needs at least 3")
    anchors = np.stack([anc["x"], anc["y"], anc["z"]], axis=1)

    p = paths["tdoa"]
    td = _read_table(p, "tdoa")
    i = _index(p, "i", td["i"], seen)
    j = _index(p, "j", td["j"], seen)
    same = np.flatnonzero(i == j)
    if same.size:
        k = int(same[0])
        raise LogError(
            f"{p}: {_where(p, k)}: j: pairs anchor {int(td['i'][k])} with itself (i == j)"
        )
    used = np.unique(np.concatenate([i, j]))
    if used.size < 3:
        names = ", ".join(str(int(ids[k])) for k in used)
        raise LogError(
            f"{p}: every row pairs the anchors {names}; a position needs range differences "
            "among at least 3 anchors (4 without an altimeter)"
        )
    t, value = td["t"], td["tdoa"]
    order = _check_time(p, t, sort_time)
    if order is not None:
        t, i, j, value = t[order], i[order], j[order], value[order]

    def timed(name: str, cols: tuple[str, ...]) -> dict[str, NDArray] | None:
        if name not in paths:
            return None
        tab = _read_table(paths[name], name)
        o = _check_time(paths[name], tab["t"], sort_time, tab.pop("_row", None))
        if o is not None:
            tab = {k: v[o] for k, v in tab.items()}
        return tab

    alt = timed("altimeter", ("t", "range"))
    altimeter = None
    if alt is not None:
        neg = np.flatnonzero(alt["range"] < 0)
        if neg.size:
            k = int(neg[0])
            raise LogError(
                f"{paths['altimeter']}: {_where(paths['altimeter'], k)}: range: is negative "
                f"(got {float(alt['range'][k])!r})"
            )
        altimeter = (alt["t"], alt["range"])
    rs = timed("rssi", ("t", "node", "rssi_dbm"))
    rssi = None
    if rs is not None:
        rssi = (rs["t"], _index(paths["rssi"], "node", rs["node"], seen), rs["rssi_dbm"])
    gn = timed("gnss", ("t", "x", "y", "z", "std"))
    gnss = None
    if gn is not None:
        bad = np.flatnonzero(~(gn["std"] > 0))
        if bad.size:
            k = int(bad[0])
            raise LogError(
                f"{paths['gnss']}: {_where(paths['gnss'], k)}: std: must be positive "
                f"(got {float(gn['std'][k])!r})"
            )
        gnss = (gn["t"], np.stack([gn["x"], gn["y"], gn["z"]], 1), gn["std"])
    tr = timed("truth", ("t", "x", "y", "z"))
    truth = None if tr is None else (tr["t"], np.stack([tr["x"], tr["y"], tr["z"]], 1))
    if not math.isfinite(float(t[-1] - t[0])):
        raise LogError(f"{p}: times are not finite")
    return FlightLog(
        folder=folder,
        anchor_ids=ids,
        anchors=anchors,
        t=t,
        i=i,
        j=j,
        tdoa=value,
        altimeter=altimeter,
        rssi=rssi,
        gnss=gnss,
        truth=truth,
    )
