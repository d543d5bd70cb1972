"""The columns of the per-trial rows that the results layer reads, and how it groups them.

A *group* is one sweep point of one experiment evaluated with one selector (and fixed N)
and one solver/weights: the rows of a group all live in one sweep point, so a group's
values can be reduced point by point (:mod:`hexloc.results.streaming`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

__all__ = [
    "CDF_PROBS",
    "EFFICIENCY_KEYS",
    "GROUP_COLUMNS",
    "MEAN_COLUMNS",
    "OPTIONAL_GROUP_COLUMNS",
    "OPTIONAL_VALUE_COLUMNS",
    "PERCENTILES",
    "ROW_FILTERS",
    "SUMMARY_KEYS",
    "VALUE_COLUMNS",
    "percentile_keys",
    "register_mean_column",
    "register_row_filter",
]

#: Columns that identify a group (summary.json keeps this order).
GROUP_COLUMNS = [
    "experiment",
    "point",
    "h_uav",
    "spacing",
    "delta_los",
    "measurement",
    "selector",
    "n_fixed",
    "solver",
    "weights",
]

#: Group columns that some runs carry (flight rows: one group per tracker); used when the
#: rows have them.
OPTIONAL_GROUP_COLUMNS = ["tracker"]

#: Per-trial values every statistic is made from.
VALUE_COLUMNS = [
    "error_3d",
    "error_h",
    "error_v",
    "gps_error_3d",
    "crlb_3d",
    "n_used",
    "converged",
]

#: Values used when the rows have them: ``azimuth_gap`` [deg], the largest azimuth gap
#: between the selected nodes seen from the true UAV.
OPTIONAL_VALUE_COLUMNS = ["azimuth_gap"]

#: Percentiles [%] of the horizontal and the vertical error reported per group (3GPP
#: positioning studies report CDF points rather than an RMSE).
PERCENTILES = (50, 67, 80, 90, 95)

#: Probabilities at which each group's error quantile function is kept for CDF figures.
CDF_PROBS = tuple(i / 100 for i in range(101))

#: Keys of a group in ``summary.json`` before the percentiles (kept in this order).
SUMMARY_KEYS = [
    "trials",
    "failed",
    "rmse",
    "rmse_fallback",
    "mean",
    "median",
    "p90",
    "mean_n_used",
    "converged",
    "crlb_rms",
]


#: Keys of a group in ``summary.json`` after the RMSE interval: the efficiency against the
#: bound, RMSE / RMS of sqrt(trace CRLB) (``ratio``), and the median over trials of each
#: trial's error over its own sqrt(trace CRLB) with its 95 % order-statistic interval
#: (``ratio_median``, ``ratio_median_lo``, ``ratio_median_hi``) [-]; null where the rows
#: carry no finite bound.
EFFICIENCY_KEYS = ["ratio", "ratio_median", "ratio_median_lo", "ratio_median_hi"]


def percentile_keys() -> list[str]:
    """``p50_h .. p95_h``, ``p50_v .. p95_v`` and the 95 % interval ends of the 90 % points
    (``p90_h_lo``, ``p90_h_hi``, ``p90_v_lo``, ``p90_v_hi``)."""
    out = [f"p{p}_{a}" for a in ("h", "v") for p in PERCENTILES]
    out += ["p90_h_lo", "p90_h_hi", "p90_v_lo", "p90_v_hi"]
    return out


#: Per-trial columns whose per-group mean the summary reports as ``mean_<name>`` when the
#: rows carry them (e.g. a study's count of NLOS links); see :func:`register_mean_column`.
MEAN_COLUMNS: list[str] = []

#: Functions ``(config, column names) -> pyarrow.dataset.Expression | None`` whose
#: expressions (combined with "and") select the rows that enter the statistics, e.g. the
#: epochs after a tracking filter's warm-up; see :func:`register_row_filter`.
ROW_FILTERS: list[Callable[[Any, set[str]], Any]] = []


def register_mean_column(name: str) -> str:
    """Report the per-group mean of the per-trial column ``name`` (``mean_<name>`` in
    ``summary.json`` and :meth:`hexloc.results.RunResults.stats`) whenever rows carry it."""
    if name not in MEAN_COLUMNS:
        MEAN_COLUMNS.append(name)
    return name


def register_row_filter(func: Callable[[Any, set[str]], Any]) -> Callable[[Any, set[str]], Any]:
    """Register ``func(config, column_names)`` returning a ``pyarrow.dataset`` expression of
    the rows to keep, or None when it does not apply to the run (usable as a decorator)."""
    if func not in ROW_FILTERS:
        ROW_FILTERS.append(func)
    return func
