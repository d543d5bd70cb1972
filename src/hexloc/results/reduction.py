"""One batch of rows reduced per group: the columnar core of the streaming pass.

:func:`_reduce_batch` turns a batch's rows into a :class:`_Partial` (per group: the
additive moments of :mod:`hexloc.results.stats`, the ``n_used`` histogram, the sums of the
mean columns and the finite error values), in a worker or in the reading process;
:func:`_merge` adds a partial into the groups of a sweep point (:class:`_Group`).
:mod:`hexloc.results.streaming` drives the pass.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from hexloc.results import schema, stats

#: The per-group value sets whose order statistics a pass keeps ("ratio": each trial's
#: error over its own bound, :func:`~hexloc.results.stats.per_trial_ratio`).
_VALUE_SETS = ("error_3d", "error_h", "error_v", "ratio")


class _Group:
    __slots__ = ("acc", "errors", "extra", "hist", "key", "moments", "trials")

    def __init__(self, key: tuple) -> None:
        self.key = key
        self.extra: dict[str, np.ndarray] = {}  # name -> [sum, count] of a mean column
        self.moments = np.zeros(len(stats.MOMENT_COLUMNS))
        self.hist = np.zeros(0, dtype=np.int64)
        self.acc = {c: stats.QuantileAccumulator() for c in _VALUE_SETS}
        self.trials: list[np.ndarray] | None = []  # None: no trial index (no pairing)
        self.errors: list[np.ndarray] = []  # error_3d aligned with trials


def _codes(col: pa.ChunkedArray) -> tuple[np.ndarray | None, list[Any]]:
    """Integer codes of a key column over one batch and the value of each code (a null
    ``n_fixed`` as -1, a null text as ""); ``None`` codes: the column has one value.

    A batch's key columns are nearly all constant (a chunk file holds one sweep point,
    often one selector and solver): those are recognised with one comparison, the rest
    hashed (text) or offset by their minimum (small integers)."""
    n = len(col)
    if pa.types.is_dictionary(col.type):
        return _dictionary_codes(col)
    if col.null_count:
        if pa.types.is_integer(col.type):
            col = pc.fill_null(col, -1)
        elif pa.types.is_string(col.type) or pa.types.is_large_string(col.type):
            col = pc.fill_null(col, "")
    if pa.types.is_integer(col.type) or pa.types.is_floating(col.type):
        v = col.to_numpy()
        if n == 0 or (v == v[0]).all():
            return None, [col[0].as_py()] if n else []
        if pa.types.is_integer(col.type):
            lo = int(v.min())
            span = int(v.max()) - lo + 1
            if span <= 4 * n + 1024:
                present = np.bincount(v - lo, minlength=span)
                values = np.flatnonzero(present)
                remap = np.cumsum(present > 0) - 1
                return remap[v - lo], [int(x) + lo for x in values]
        uniq, inv = np.unique(v, return_inverse=True)
        return inv.ravel(), [pa.scalar(x, type=col.type).as_py() for x in uniq]
    first = col[0].as_py() if n else None
    if n == 0 or pc.all(pc.equal(col, first)).as_py():
        return None, [first] if n else []
    enc = pc.dictionary_encode(col.combine_chunks())
    return enc.indices.to_numpy(zero_copy_only=False).astype(np.int64), enc.dictionary.to_pylist()


def _dictionary_codes(col: pa.ChunkedArray) -> tuple[np.ndarray | None, list[Any]]:
    """:func:`_codes` of a text column read as a dictionary (a null as "")."""
    n = len(col)
    if n == 0:
        return None, []
    arr = col.unify_dictionaries().combine_chunks() if col.num_chunks > 1 else col.chunk(0)
    values = arr.dictionary.to_pylist()
    if arr.null_count == n:
        return None, [""]
    if len(values) == 1 and arr.null_count == 0:
        return None, values
    idx = arr.indices.to_numpy(zero_copy_only=False)
    if arr.null_count:
        if "" not in values:
            values.append("")
        idx = np.where(arr.is_null().to_numpy(zero_copy_only=False), values.index(""), idx)
    idx = np.asarray(idx, dtype=np.int64)
    # Only the values the rows use (a unified dictionary may hold more), first in order.
    used = np.bincount(idx, minlength=len(values)) > 0
    if used.sum() == 1:
        return None, [values[int(np.argmax(used))]]
    if used.all():
        return idx, values
    remap = np.cumsum(used) - 1
    return remap[idx], [v for v, u in zip(values, used, strict=True) if u]


def _numpy(table: pa.Table, name: str) -> np.ndarray | None:
    if name not in table.column_names:
        return None
    return table.column(name).to_numpy()


def _group_ids(table: pa.Table, keys: list[str]) -> tuple[np.ndarray | None, list[tuple]]:
    """Each row's group (0 .. G-1; ``None``: one group) and each group's key."""
    n = table.num_rows
    combined: np.ndarray | None = None
    cols: list[tuple[np.ndarray | None, list[Any]]] = []
    for k in keys:
        c, values = _codes(table.column(k))
        cols.append((c, values))
        if c is not None:
            combined = c if combined is None else combined * len(values) + c
    if combined is None:
        return None, [tuple(values[0] for _, values in cols)]
    top = int(combined.max()) + 1
    if top <= 4 * n + 1024:
        present = np.bincount(combined, minlength=top) > 0
        uniq = np.flatnonzero(present)
        inverse = (np.cumsum(present) - 1)[combined]
    else:
        uniq, inverse = np.unique(combined, return_inverse=True)
        inverse = inverse.ravel()
    # Each group's key from its code (the codes were combined in mixed radix).
    digits = []
    rest = uniq.copy()
    for c, values in reversed(cols):
        if c is None:
            digits.append(np.zeros(uniq.size, dtype=np.int64))
        else:
            digits.append(rest % len(values))
            rest //= len(values)
    digits.reverse()
    key_rows = [
        tuple(values[int(d[i])] for (_, values), d in zip(cols, digits, strict=True))
        for i in range(uniq.size)
    ]
    return inverse, key_rows


@dataclass
class _Partial:
    """One batch's rows reduced per group (what a worker sends back): each group's key,
    moments, ``n_used`` histogram, mean-column sums and finite error values."""

    keys: list[tuple]
    sums: np.ndarray  # [G, len(MOMENT_COLUMNS)]
    hist: np.ndarray  # [G, width]
    extra: dict[str, np.ndarray]  # name -> [G, 2] (sum, count)
    values: dict[str, list[np.ndarray]]  # column -> per group, its finite values
    rows: int
    trials: list[tuple[np.ndarray, np.ndarray]] | None = None  # per group (trial, error_3d)


def _reduce_batch(
    table: pa.Table, keys: list[str], mean_columns: list[str] | None = None
) -> _Partial:
    """One batch of one point's rows, reduced per group (``mean_columns``: default the
    registered :data:`~hexloc.results.schema.MEAN_COLUMNS`)."""
    n = table.num_rows
    if n == 0:
        return _Partial([], np.zeros((0, len(stats.MOMENT_COLUMNS))), np.zeros((0, 0)), {}, {}, 0)
    inverse, key_rows = _group_ids(table, keys)
    g_n = len(key_rows)
    ids = np.zeros(n, dtype=np.int64) if inverse is None else inverse
    data = {
        c: v
        for c in [*schema.VALUE_COLUMNS, *schema.OPTIONAL_VALUE_COLUMNS]
        if (v := _numpy(table, c)) is not None
    }
    sums = stats.group_sums(ids, g_n, data, n)
    if "n_used" in data:
        nu = np.asarray(data["n_used"], dtype=np.int64)
        width = int(nu.max()) + 1
        hist = np.bincount(ids * width + nu, minlength=g_n * width).reshape(g_n, width)
    else:
        hist = np.zeros((g_n, 0), dtype=np.int64)
    extra = {}
    for name in schema.MEAN_COLUMNS if mean_columns is None else mean_columns:
        v = _numpy(table, name)
        if v is None:
            continue
        v = np.asarray(v, dtype=float)
        fin = np.isfinite(v)
        extra[name] = np.stack(
            [
                np.bincount(ids, weights=np.where(fin, v, 0.0), minlength=g_n),
                np.bincount(ids, weights=fin.astype(float), minlength=g_n),
            ],
            axis=1,
        )
    values = {
        c: np.asarray(data[c], float) for c in ("error_3d", "error_h", "error_v") if c in data
    }
    if "crlb_3d" in data:
        values["ratio"] = stats.per_trial_ratio(data["error_3d"], data["crlb_3d"])
    if g_n == 1:
        per_group = {c: [v[np.isfinite(v)]] for c, v in values.items()}
    else:
        order = np.argsort(ids, kind="stable")
        ends = np.cumsum(np.bincount(ids, minlength=g_n))
        per_group = {}
        for c, v in values.items():
            parts = np.split(v[order], ends[:-1])
            per_group[c] = [x[np.isfinite(x)] for x in parts]
    trials = None
    t = _numpy(table, "trial")
    if t is not None and "error_3d" in values:
        t = np.asarray(t, dtype=np.int64)
        e = values["error_3d"]
        if g_n == 1:
            trials = [(t, e)]
        else:
            trials = list(
                zip(np.split(t[order], ends[:-1]), np.split(e[order], ends[:-1]), strict=True)
            )
    return _Partial(key_rows, sums, hist, extra, per_group, n, trials)


def _merge(part: _Partial, groups: dict[tuple, _Group]) -> None:
    """Add a batch's reduction into the point's ``groups``."""
    width = part.hist.shape[1]
    for gi, key in enumerate(part.keys):
        g = groups.get(key)
        if g is None:
            g = groups[key] = _Group(key)
        g.moments += part.sums[gi]
        for name, sc in part.extra.items():
            g.extra[name] = g.extra.get(name, np.zeros(2)) + sc[gi]
        if width:
            if g.hist.size < width:
                g.hist = np.pad(g.hist, (0, width - g.hist.size))
            g.hist[:width] += part.hist[gi]
        for c, v in part.values.items():
            g.acc[c].add(v[gi])
        if part.trials is None:
            g.trials = None
        elif g.trials is not None:
            g.trials.append(part.trials[gi][0])
            g.errors.append(part.trials[gi][1])


def _reduce(table: pa.Table, keys: list[str], groups: dict[tuple, _Group]) -> None:
    """Add one batch of one point's rows into ``groups``."""
    _merge(_reduce_batch(table, keys), groups)
