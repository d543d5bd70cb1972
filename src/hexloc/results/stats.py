r"""Grouped statistics of the per-trial errors, with their 95 % intervals.

Everything the summaries, the claims and the figures report is computed here, once:

*Moments* (:func:`row_moments`) are per-group sums (trial counts, :math:`\sum e^2`,
:math:`\sum e^4`, ...) that add up across chunks and sweep points, so a statistic over any
coarser grouping is the sum of the finer groups' moments (:func:`pool`), and
:func:`finalize` turns moments into the statistics:

``rmse``
    :math:`\sqrt{\overline{e^2}}` of ``error_3d`` over the trials with a finite error. A
    trial whose solver returned no finite estimate is left out and counted
    (``nonfinite``, also ``failed``); a trial that missed its stopping rule but returned a
    finite estimate is kept (and counted in ``not_converged``).
``rmse_lo``, ``rmse_hi``
    The delta-method 95 % interval: the normal interval of the mean squared error,
    :math:`\overline{e^2} \pm 1.96\, s/\sqrt{n}`, mapped through the square root (lower
    end clipped at 0).
``rmse_fallback``
    The RMSE when a failed solve counts with the error of the GPS guess the UAV is left with.
``crlb_rms``, ``crlb_lo``, ``crlb_hi``
    The same for :math:`\sqrt{\mathrm{tr}\,\mathrm{CRLB}}`.
``ratio``, ``ratio_lo``, ``ratio_hi``
    RMSE / RMS CRLB over trials where both are finite; the interval from the delta method
    on the log of the ratio of the two paired means.
``ratio_median``, ``ratio_median_lo``, ``ratio_median_hi``
    The median over trials of each trial's own efficiency ratio
    :math:`e / \sqrt{\mathrm{tr}\,\mathrm{CRLB}}` (:func:`per_trial_ratio`), with its
    95 % order-statistic interval. ``ratio`` divides two means, so a few trials with a
    huge bound (3-4 nodes, a nearly singular geometry) dominate its denominator and can
    push it far below 1; the median of the per-trial ratios is not moved by them.

*Paired differences* (:func:`paired_sums`, :func:`paired_finalize`): the groups of one
sweep point share their trials (common random numbers: trial ``k`` of every selector and
solver sees the same deployment, links and noise), so two groups compare trial by trial.
Over the trials where both errors are finite, :math:`d_k = e_{a,k}^2 - e_{b,k}^2`; the
sums :math:`n`, :math:`\sum e_a^2`, :math:`\sum e_b^2`, :math:`\sum d^2` add up across
sweep points like the moments, and give

``mse_diff``, ``mse_diff_lo``, ``mse_diff_hi``
    :math:`\bar d \pm 1.96\, s_d/\sqrt{n}`, the paired 95 % interval of the difference
    of the mean squared errors. [m^2]
``rmse_diff``, ``rmse_diff_half``
    :math:`\sqrt{\overline{e_a^2}} - \sqrt{\overline{e_b^2}}` over the paired trials and
    its 95 % half-width, the MSE half-width divided by
    :math:`\sqrt{\overline{e_a^2}} + \sqrt{\overline{e_b^2}}` (from
    :math:`\sqrt a - \sqrt b = (a - b)/(\sqrt a + \sqrt b)`). [m]

The paired interval is narrower than the two groups' separate intervals suggest: both
errors rise and fall with the shared geometry, and the difference leaves that out.

Order statistics (percentiles, medians) do not add up; they are computed per group from
the group's values (:class:`QuantileAccumulator`), which live in one sweep point. The 95 %
interval of a p-quantile is the distribution-free order-statistic interval
(:func:`order_statistic_interval`).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

__all__ = [
    "MOMENT_COLUMNS",
    "PAIRED_COLUMNS",
    "Z95",
    "QuantileAccumulator",
    "finalize",
    "order_statistic_interval",
    "paired_finalize",
    "paired_sums",
    "per_trial_ratio",
    "pool",
    "rmse_summary",
    "row_moments",
]

Z95 = 1.959963984540054  # standard normal 97.5 % point

#: The additive per-group sums that :func:`finalize` turns into statistics.
MOMENT_COLUMNS = [
    "trials",  # rows
    "n_ok",  # rows with a finite error_3d
    "se",  # sum e^2 over ok
    "se2",  # sum e^4 over ok
    "e1",  # sum e over ok
    "fb2",  # sum of e^2 with the GPS guess's error for a failed solve
    "nc",  # ok but not converged
    "conv",  # converged
    "n_sum",  # sum n_used
    "c_ok",  # rows with a finite crlb_3d
    "c2",  # sum c^2
    "c4",  # sum c^4
    "b",  # rows with both finite
    "bse",
    "bc2",
    "bse2",
    "bc4",
    "bx",  # sum e^2 c^2 over both
    "az_n",  # rows with a finite azimuth_gap
    "az_sum",  # sum of azimuth_gap [deg]
    "az_one",  # rows with azimuth_gap > 180 deg (one-sided geometry)
]

#: Azimuth gap above which every selected node lies on one side of the UAV. [deg]
ONE_SIDED_GAP = 180.0


def _col(data: Any, name: str, n: int, default: float = math.nan) -> np.ndarray:
    if name in data:
        return np.asarray(data[name], dtype=float)
    return np.full(n, default)


def _moment_terms(data: Any, n: int):
    """Yield (moment name, per-row contribution [n]) in :data:`MOMENT_COLUMNS` order,
    one array at a time (a batch's temporaries stay small)."""
    e = np.asarray(data["error_3d"], dtype=float)
    ok = np.isfinite(e)
    se = np.where(ok, e, 0.0) ** 2
    yield "trials", np.ones(n)
    yield "n_ok", ok.astype(float)
    yield "se", se
    yield "se2", se**2
    yield "e1", np.where(ok, e, 0.0)
    gps = _col(data, "gps_error_3d", n)
    yield "fb2", np.where(ok, e, gps) ** 2
    del gps
    conv = np.asarray(data["converged"], dtype=bool) if "converged" in data else np.ones(n, bool)
    yield "nc", (ok & ~conv).astype(float)
    yield "conv", conv.astype(float)
    del conv
    yield "n_sum", _col(data, "n_used", n)
    c = _col(data, "crlb_3d", n)
    cok = np.isfinite(c)
    c2 = np.where(cok, c, 0.0) ** 2
    del c
    both = ok & cok
    yield "c_ok", cok.astype(float)
    yield "c2", c2
    yield "c4", c2**2
    yield "b", both.astype(float)
    yield "bse", np.where(both, se, 0.0)
    yield "bc2", np.where(both, c2, 0.0)
    yield "bse2", np.where(both, se**2, 0.0)
    yield "bc4", np.where(both, c2**2, 0.0)
    yield "bx", np.where(both, se * c2, 0.0)
    del c2, both, se
    az = _col(data, "azimuth_gap", n)
    azok = np.isfinite(az)
    yield "az_n", azok.astype(float)
    yield "az_sum", np.where(azok, az, 0.0)
    yield "az_one", (azok & (az > ONE_SIDED_GAP)).astype(float)


def per_trial_ratio(error: Any, crlb: Any) -> np.ndarray:
    r"""Each trial's error over its own bound, :math:`e / \sqrt{\mathrm{tr}\,\mathrm{CRLB}}`.

    Parameters
    ----------
    error : array_like, [n]
        3-D position error ``error_3d`` [m].
    crlb : array_like, [n]
        The trial's :math:`\sqrt{\mathrm{tr}\,\mathrm{CRLB}}` (``crlb_3d``) [m].

    Returns
    -------
    ndarray, [n]
        The ratio [-]; NaN where either is not finite or the bound is not positive.
    """
    e = np.asarray(error, dtype=float)
    c = np.asarray(crlb, dtype=float)
    ok = np.isfinite(e) & np.isfinite(c) & (c > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(ok, e / np.where(ok, c, 1.0), np.nan)


def moment_arrays(data: Any, n: int) -> dict[str, np.ndarray]:
    """Per-row contributions to each moment, from a mapping of columns (DataFrame or
    dict of arrays) with at least ``error_3d``. [n] each"""
    return dict(_moment_terms(data, n))


def group_sums(ids: np.ndarray, n_groups: int, data: Any, n: int) -> np.ndarray:
    """Sum each moment of the rows in ``data`` per group id: [n_groups, len(MOMENT_COLUMNS)]."""
    out = np.empty((n_groups, len(MOMENT_COLUMNS)))
    for j, (name, v) in enumerate(_moment_terms(data, n)):
        assert name == MOMENT_COLUMNS[j]
        out[:, j] = np.bincount(ids, weights=v, minlength=n_groups)
    return out


def _null_filled(df: pd.DataFrame, keys: Sequence[str]) -> tuple[pd.DataFrame, list[str]]:
    out = df[list(keys)].copy()
    filled = []
    for k in keys:
        if out[k].isna().any():
            out[k] = out[k].fillna(-1)
            filled.append(k)
    return out, filled


def row_moments(rows: pd.DataFrame, keys: Sequence[str]) -> pd.DataFrame:
    """Moments of per-trial ``rows`` per group of ``keys``.

    A null key (``n_fixed`` of a dynamic selector) is kept as a group, stored as -1.

    Returns
    -------
    DataFrame
        ``keys`` and :data:`MOMENT_COLUMNS`, one row per group, sorted by the keys.
    """
    keys = list(keys)
    if rows.empty:
        return pd.DataFrame(columns=[*keys, *MOMENT_COLUMNS])
    df, _ = _null_filled(rows, keys)
    arrays = moment_arrays(rows, len(rows))
    for k in MOMENT_COLUMNS:
        df[k] = arrays[k]
    if "n_fixed" in df:
        df["n_fixed"] = df["n_fixed"].astype(int)
    return df.groupby(keys, sort=True, dropna=False)[MOMENT_COLUMNS].sum().reset_index()


def pool(moments: pd.DataFrame, keys: Sequence[str]) -> pd.DataFrame:
    """Statistics per group of ``keys`` from finer groups' ``moments`` (their sums)."""
    keys = list(keys)
    if moments.empty:
        return finalize(pd.DataFrame(columns=[*keys, *MOMENT_COLUMNS]))
    summed = moments.groupby(keys, sort=True, dropna=False)[MOMENT_COLUMNS].sum()
    return finalize(summed.reset_index())


def _mean_half(s1: np.ndarray, s2: np.ndarray, n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and 95 % half-width of a mean from sums of x and x^2 over n samples."""
    with np.errstate(divide="ignore", invalid="ignore"):
        m = np.where(n > 0, s1 / n, np.nan)
        var = np.where(n > 1, (s2 - n * m**2) / (n - 1), np.nan)
        half = Z95 * np.sqrt(np.clip(var, 0.0, None) / n)
    return m, half


def finalize(m: pd.DataFrame) -> pd.DataFrame:
    """Statistics from moments (one row per group; other columns are kept in front).

    See the module docstring for each statistic. Empty groups give NaN.
    """
    keys = [c for c in m.columns if c not in MOMENT_COLUMNS]
    g = {k: m[k].to_numpy(dtype=float) for k in MOMENT_COLUMNS}
    n = g["n_ok"]
    trials = g["trials"]
    # The columns are collected and joined to the keys once: assigning ~20 columns one by
    # one into a frame cost more than computing them (the claims pool a dozen times).
    out: dict[str, np.ndarray] = {}
    out["trials"] = trials.astype(int)
    out["nonfinite"] = (trials - n).astype(int)
    out["failed"] = out["nonfinite"]
    out["not_converged"] = g["nc"].astype(int)
    mse, half = _mean_half(g["se"], g["se2"], n)
    out["rmse"] = np.sqrt(mse)
    out["rmse_lo"] = np.sqrt(np.clip(mse - half, 0.0, None))
    out["rmse_hi"] = np.sqrt(mse + half)
    with np.errstate(divide="ignore", invalid="ignore"):
        out["rmse_fallback"] = np.sqrt(np.where(trials > 0, g["fb2"] / trials, np.nan))
        out["mean"] = np.where(n > 0, g["e1"] / n, np.nan)
        out["mean_n"] = np.where(trials > 0, g["n_sum"] / trials, np.nan)
        out["converged"] = np.where(trials > 0, g["conv"] / trials, np.nan)
    out["mean_n_used"] = out["mean_n"]
    mc, hc = _mean_half(g["c2"], g["c4"], g["c_ok"])
    out["crlb_rms"] = np.sqrt(mc)
    out["crlb_lo"] = np.sqrt(np.clip(mc - hc, 0.0, None))
    out["crlb_hi"] = np.sqrt(mc + hc)
    nb = g["b"]
    with np.errstate(divide="ignore", invalid="ignore"):
        a = g["bse"] / nb
        b = g["bc2"] / nb
        va = g["bse2"] / nb - a**2
        vb = g["bc4"] / nb - b**2
        cab = g["bx"] / nb - a * b
        ratio = np.sqrt(a / b)
        var_log = 0.25 * (va / a**2 + vb / b**2 - 2.0 * cab / (a * b)) / nb
        hl = Z95 * np.sqrt(np.clip(var_log, 0.0, None))
        out["one_sided"] = np.where(g["az_n"] > 0, g["az_one"] / g["az_n"], np.nan)
        out["mean_azimuth_gap"] = np.where(g["az_n"] > 0, g["az_sum"] / g["az_n"], np.nan)
    out["ratio"] = ratio
    out["ratio_lo"] = ratio * np.exp(-hl)
    out["ratio_hi"] = ratio * np.exp(hl)
    return _joined(m[keys], out)


def _joined(front: pd.DataFrame, cols: dict[str, np.ndarray]) -> pd.DataFrame:
    """``front`` (index dropped) followed by ``cols`` (copied: two names of one array stay
    two columns), in one frame."""
    out = front.reset_index(drop=True)
    new = pd.DataFrame(cols, index=out.index)
    return pd.concat([out, new], axis=1) if len(out.columns) else new


def rmse_summary(rows: pd.DataFrame, keys: Sequence[str]) -> pd.DataFrame:
    """RMSE of ``error_3d`` with its 95 % interval (and the other moment statistics) per
    group of ``keys`` of per-trial ``rows``; a null key stays a group (NaN in the output).

    Returns
    -------
    DataFrame
        ``keys``, ``trials``, ``nonfinite``, ``not_converged``, ``rmse``, ``rmse_lo``,
        ``rmse_hi`` [m], ``mean_n``, ``crlb_rms``, ``crlb_lo``, ``crlb_hi`` [m], ``ratio``,
        ``ratio_lo``, ``ratio_hi``, the rest of :func:`finalize` and ``ratio_median`` (the
        median of :func:`per_trial_ratio`, NaN without a finite one; rows without
        ``crlb_3d`` give NaN).
    """
    keys = list(keys)
    if rows.empty:
        out = finalize(pd.DataFrame(columns=[*keys, *MOMENT_COLUMNS]))
        out["ratio_median"] = pd.Series(dtype=float)
        return out
    df, filled = _null_filled(rows, keys)
    out = finalize(row_moments(rows, keys))
    crlb = rows["crlb_3d"] if "crlb_3d" in rows else np.full(len(rows), np.nan)
    df["_r"] = per_trial_ratio(rows["error_3d"], crlb)
    if "n_fixed" in df:
        df["n_fixed"] = df["n_fixed"].astype(int)
    med = df.groupby(keys, sort=True, dropna=False)["_r"].median()
    out["ratio_median"] = med.to_numpy()
    for k in filled:
        out[k] = out[k].where(out[k] != -1, np.nan)
    return out


# -- paired differences ----------------------------------------------------------------

#: The additive sums of a paired comparison of groups a and b (see the module docstring).
PAIRED_COLUMNS = [
    "n_pair",  # trials with both errors finite
    "sa",  # sum e_a^2 over them
    "sb",  # sum e_b^2
    "dd",  # sum (e_a^2 - e_b^2)^2
]


def paired_sums(e_a: np.ndarray, e_b: np.ndarray) -> np.ndarray:
    """:data:`PAIRED_COLUMNS` of the errors of two groups on the same trials (element k of
    each is trial k; a trial where either is not finite is left out). [4]"""
    a = np.asarray(e_a, dtype=float)
    b = np.asarray(e_b, dtype=float)
    ok = np.isfinite(a) & np.isfinite(b)
    a2, b2 = a[ok] ** 2, b[ok] ** 2
    return np.array([ok.sum(), a2.sum(), b2.sum(), ((a2 - b2) ** 2).sum()], dtype=float)


def paired_finalize(p: pd.DataFrame) -> pd.DataFrame:
    """Paired statistics (module docstring) from :data:`PAIRED_COLUMNS` sums; the other
    columns are kept in front. ``mse_*`` [m^2], ``rmse_*`` [m]."""
    keys = [c for c in p.columns if c not in PAIRED_COLUMNS]
    n = p["n_pair"].to_numpy(dtype=float)
    sa = p["sa"].to_numpy(dtype=float)
    sb = p["sb"].to_numpy(dtype=float)
    out: dict[str, np.ndarray] = {}
    with np.errstate(divide="ignore", invalid="ignore"):
        d, half = _mean_half(sa - sb, p["dd"].to_numpy(dtype=float), n)
        ra = np.sqrt(np.where(n > 0, sa / n, np.nan))
        rb = np.sqrt(np.where(n > 0, sb / n, np.nan))
        out["n_pair"] = n.astype(int)
        out["mse_diff"] = d
        out["mse_diff_lo"] = d - half
        out["mse_diff_hi"] = d + half
        out["rmse_a"] = ra
        out["rmse_b"] = rb
        out["rmse_diff"] = ra - rb
        out["rmse_diff_half"] = half / (ra + rb)
    return _joined(p[keys], out)


# -- order statistics ------------------------------------------------------------------


@functools.lru_cache(maxsize=4096)  # groups of a run share their sizes
def order_statistic_interval(n: int, p: float, conf: float = 0.95) -> tuple[int, int]:
    """1-based ranks (l, u) of the distribution-free interval of the p-quantile.

    For n independent samples of a continuous distribution,
    P(x_(l) <= xi_p <= x_(u)) = B(u - 1) - B(l - 1) >= ``conf``, with B the binomial
    (n, p) CDF: l - 1 is the largest k with B(k) <= (1 - conf)/2 and u - 1 the smallest
    with B(k) >= (1 + conf)/2. A rank outside 1..n means that end is not determined by
    n samples (returned as 0 or n + 1).
    """
    if n <= 0:
        return 0, 1
    # Imported here: a figure worker that reads the results never needs it, and
    # scipy.special costs it about 0.1 s to import.
    from scipy.special import bdtr

    a = (1.0 - conf) / 2.0
    # The binomial CDF on a window of +-12 standard deviations around n p holds both ends.
    sd = math.sqrt(n * p * (1.0 - p))
    k = np.arange(max(0, int(n * p - 12 * sd) - 2), min(n, int(n * p + 12 * sd) + 2) + 1)
    cdf = bdtr(k, n, p)
    # l - 1 = largest k with B(k) <= a (l = 0: undetermined); u - 1 = smallest k with
    # B(k) >= 1 - a.
    below = k[cdf <= a]
    lo = int(below[-1]) + 1 if below.size else 0
    above = k[cdf >= 1.0 - a]
    hi = int(above[0]) + 1 if above.size else n + 1
    return max(lo, 0), min(hi, n + 1)


#: Log-histogram sketch used beyond the exact budget: bin edges from 1e-6 m to 1e7 m with
#: a ratio of 1 + 1e-3 between edges, so a quantile is off by at most 0.1 % of its value.
SKETCH_MIN, SKETCH_MAX, SKETCH_RATIO = 1e-6, 1e7, 1.001
_SKETCH_EDGES = SKETCH_MIN * SKETCH_RATIO ** np.arange(
    math.ceil(math.log(SKETCH_MAX / SKETCH_MIN) / math.log(SKETCH_RATIO)) + 1
)


class QuantileAccumulator:
    """Values of one group (finite values only), added batch by batch.

    Exact (numpy's linear-interpolation quantiles) while the values are kept; after
    :meth:`to_sketch` (the collector calls it when a sweep point exceeds its budget) the
    values live in a fixed log-spaced histogram (:data:`SKETCH_RATIO`) and every quantile
    is accurate to 0.1 % of its value, in constant memory.
    """

    def __init__(self) -> None:
        self._parts: list[np.ndarray] = []
        self._hist: np.ndarray | None = None
        self._zero = 0  # values below SKETCH_MIN (sketch only)
        self._over = 0
        self.n = 0
        self._sorted: np.ndarray | None = None

    @property
    def exact(self) -> bool:
        return self._hist is None

    @property
    def stored(self) -> int:
        return 0 if self._hist is not None else self.n

    def add(self, values: np.ndarray) -> None:
        v = np.asarray(values, dtype=float)
        v = v[np.isfinite(v)]
        if not v.size:
            return
        self.n += v.size
        self._sorted = None
        if self._hist is None:
            self._parts.append(v)
        else:
            self._bin(v)

    def _bin(self, v: np.ndarray) -> None:
        assert self._hist is not None
        self._zero += int(np.count_nonzero(v < SKETCH_MIN))
        self._over += int(np.count_nonzero(v >= SKETCH_MAX))
        inside = v[(v >= SKETCH_MIN) & (v < SKETCH_MAX)]
        idx = np.searchsorted(_SKETCH_EDGES, inside, side="right") - 1
        self._hist += np.bincount(idx, minlength=self._hist.size)

    def to_sketch(self) -> None:
        """Move the values into the histogram and drop them."""
        if self._hist is not None:
            return
        self._hist = np.zeros(_SKETCH_EDGES.size - 1, dtype=np.int64)
        for v in self._parts:
            self._bin(v)
        self._parts = []
        self._sorted = None

    def _values(self) -> np.ndarray:
        if self._sorted is None:
            v = np.concatenate(self._parts) if self._parts else np.empty(0)
            v.sort()
            self._parts = [v]
            self._sorted = v
        return self._sorted

    def at_ranks(self, ranks: np.ndarray) -> np.ndarray:
        """Values of the 0-based (possibly fractional) order positions ``ranks``."""
        ranks = np.asarray(ranks, dtype=float)
        if self.n == 0:
            return np.full(ranks.shape, np.nan)
        lo = np.floor(ranks).astype(int)
        hi = np.minimum(lo + 1, self.n - 1)
        frac = ranks - lo
        a, b = self._element(lo), self._element(hi)
        return a + frac * (b - a)

    def _element(self, k: np.ndarray) -> np.ndarray:
        if self._hist is None:
            return self._values()[k]
        # k-th value (0-based) spread evenly inside its bin.
        counts = np.concatenate([[self._zero], self._hist, [self._over]])
        cum = np.cumsum(counts)
        b = np.searchsorted(cum, k, side="right")
        start = cum[b] - counts[b]
        edges = np.concatenate([[0.0], _SKETCH_EDGES, [SKETCH_MAX]])
        left, right = edges[b], edges[np.minimum(b + 1, edges.size - 1)]
        pos = (k - start + 0.5) / np.maximum(counts[b], 1)
        return left + pos * (right - left)

    def quantiles(self, probs: Sequence[float] | np.ndarray) -> np.ndarray:
        """Quantiles at ``probs`` (numpy's default linear interpolation). [m]"""
        p = np.asarray(probs, dtype=float)
        return self.at_ranks(p * (self.n - 1))

    def interval(self, p: float, conf: float = 0.95) -> tuple[float, float]:
        """The order-statistic ``conf`` interval of the p-quantile (NaN where n samples do
        not determine an end)."""
        lo, hi = order_statistic_interval(self.n, p, conf)
        a = float(self.at_ranks(np.array([lo - 1]))[0]) if 1 <= lo <= self.n else math.nan
        b = float(self.at_ranks(np.array([hi - 1]))[0]) if 1 <= hi <= self.n else math.nan
        return a, b
