"""The results layer: rows of a run directory in, statistics, claims and figure data out.

    schema   the row columns read and how they are grouped
    io       the one reader of a run directory's Parquet rows (point by point, projected)
    stats    moments, RMSE and its interval, percentiles and their intervals (one place)
    streaming  one streaming pass over the rows into a compact :class:`RunResults`
    claims   the paper's claims C1-C4 and their robustness, as typed records
    edge     the edge study's view: statistics against the UAV placement's offset
    nlos     the NLOS bias study: bias levels, solvers under bias, C4 per bias level

Summaries, figures (:mod:`hexloc.render`) and the report are all made from one
:class:`RunResults`; nothing here draws or writes Markdown.
"""

# edge registers the uav_offset mean column (the offset of each group's UAV placement)
from hexloc.results import (
    edge,
    nlos,  # registers the NLOS study's mean columns
)
from hexloc.results import flight as _flight  # noqa: F401  (registers the warm-up)
from hexloc.results.schema import (
    GROUP_COLUMNS,
    PERCENTILES,
    register_mean_column,
    register_row_filter,
)
from hexloc.results.stats import Z95, finalize, pool, rmse_summary, row_moments
from hexloc.results.streaming import (
    EXACT_ROWS_PER_POINT,
    RunResults,
    collect,
    summarize,
    summary_step,
)

__all__ = [
    "EXACT_ROWS_PER_POINT",
    "GROUP_COLUMNS",
    "PERCENTILES",
    "Z95",
    "RunResults",
    "collect",
    "edge",
    "finalize",
    "nlos",
    "pool",
    "register_mean_column",
    "register_row_filter",
    "rmse_summary",
    "row_moments",
    "summarize",
    "summary_step",
]
