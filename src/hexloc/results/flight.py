"""Flight rows in the results layer: the warm-up and the reference changes.

Flight experiments store one row per trial, epoch and estimate (``tracker`` is
``"snapshot"`` or a tracker's name; see :mod:`hexloc.experiment.flight_pipeline`). Their
statistics group by ``tracker`` as well (:data:`~hexloc.results.schema.
OPTIONAL_GROUP_COLUMNS`) and use only the epochs after the experiment's warm-up
(``flight.warmup``, default 2 s), which a tracking filter needs to converge from its
first fix: :func:`warmup_filter` is registered as a row filter. The share of epochs at
which the reference node changed is reported as ``mean_ref_changed``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow as pa
import pyarrow.dataset as pads

from hexloc.results.schema import register_mean_column, register_row_filter

__all__ = [
    "MAP_COLUMNS",
    "epoch_quantiles",
    "flight_experiments",
    "flight_warmups",
    "map_rows",
    "point_rows",
    "warmup_filter",
]

#: Columns of a flight's map rows (trial 0 of every sweep point).
MAP_COLUMNS = [
    "point", "selector", "n_fixed", "solver", "weights", "tracker", "epoch", "t",
    "true_x", "true_y", "est_x", "est_y", "ref_node",
]  # fmt: skip


def flight_experiments(config: Any) -> dict[str, Any]:
    """Experiment name -> its :class:`~hexloc.config.FlightConfig`, for the
    flight experiments of a run config."""
    if config is None:
        return {}
    return {e.name: e.flight for e in config.experiments if getattr(e, "flight", None) is not None}


def flight_warmups(config: Any) -> dict[str, float]:
    """Experiment name -> warm-up [s] of every flight experiment of a run config."""
    if config is None:
        return {}
    return {
        e.name: float(e.flight.warmup)
        for e in config.experiments
        if getattr(e, "flight", None) is not None
    }


@register_row_filter
def warmup_filter(config: Any, names: set[str]) -> Any:
    """The rows that enter the statistics: every per-trial row, and a flight experiment's
    rows from its warm-up on (``t >= flight.warmup``); None when the run has no flight."""
    warm = flight_warmups(config)
    if "t" not in names or not warm:
        return None
    t = pads.field("t")
    keep = t.is_null()
    for name, w in warm.items():
        keep = keep | ((pads.field("experiment") == name) & (t >= w))
    return keep


register_mean_column("ref_changed")


def point_rows(
    root: str | Path,
    experiment: str,
    columns: Sequence[str],
    *,
    row_filter: Any = None,
) -> Any:
    """Yield ``(point, DataFrame)`` with the given columns of one flight experiment's rows,
    one sweep point at a time (all epochs, the warm-up included)."""
    from hexloc.results.io import iter_point_batches, open_run

    store = open_run(root)
    cfg = store.read_config()
    one = cfg.model_copy(
        update={"experiments": [e for e in cfg.experiments if e.name == experiment]}
    )
    parts: list[pa.Table] = []
    for batch in iter_point_batches(store, one, list(columns), row_filter=row_filter):
        parts.append(batch.table)
        if batch.last:
            table = pa.concat_tables(parts) if len(parts) > 1 else parts[0]
            parts = []
            yield batch.point, table.to_pandas()


def map_rows(root: str | Path, experiment: str, trial: int = 0) -> pd.DataFrame:
    """The path, estimates and reference node of ``trial`` (the one flight whose rows carry
    them) at every epoch of every sweep point of a flight experiment."""
    where = (pads.field("trial") == trial) & ~pads.field("tracker").is_null()
    frames = [df for _, df in point_rows(root, experiment, MAP_COLUMNS, row_filter=where)]
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=MAP_COLUMNS)


def epoch_quantiles(
    df: pd.DataFrame, value: str = "error_3d", probs: Sequence[float] = (0.05, 0.5, 0.95)
) -> pd.DataFrame:
    """Per tracker and epoch: ``t`` and the quantiles of ``value`` across trials (columns
    ``q05``, ``q50``, ``q95`` for the default ``probs``), NaN errors left out."""
    g = df[df[value].notna()].groupby(["tracker", "epoch"], sort=True)
    q = g[value].quantile(list(probs)).unstack()
    q.columns = [f"q{round(100 * p):02d}" for p in probs]
    q["t"] = g["t"].first()
    return q.reset_index()
