"""The edge study's view of a run: statistics against the offset of the UAV's placement.

An experiment that sweeps ``scenario.uav_offset`` (the centre of the UAV's disc moved by
``uav_offset`` x r_K from the layout centre, ``docs/models/geometry.md``) is an *edge
study*. This module gives what its figures (:mod:`hexloc.render.figures_edge`) and its
report section (:mod:`hexloc.render.markdown_edge`) are made from:

- :func:`has_offset_sweep`: whether an experiment's groups span several offsets;
- :func:`offset_stats`: the group statistics with each group's offset, bearing and
  placement, and a label of the point's other sweep axes;
- :func:`best_fixed`: per point and solver the fixed N with the lowest RMSE;
- :func:`gap_histograms`: per point and selector the distribution of the azimuth gap, read
  from the rows (the compact results keep only its mean and the one-sided share).

Importing :mod:`hexloc.results` registers ``uav_offset`` as a mean column, so every group
carries ``mean_uav_offset`` (the offset its rows were drawn with) and a figure's
``applies`` predicate can see it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.dataset as pads

from hexloc.config import ScenarioConfig, sweep_points
from hexloc.results.io import iter_point_batches, open_run
from hexloc.results.schema import register_mean_column
from hexloc.results.stats import ONE_SIDED_GAP

__all__ = [
    "GAP_BINS",
    "ONE_SIDED_GAP",
    "best_fixed",
    "gap_histograms",
    "has_offset_sweep",
    "offset_stats",
    "point_scenarios",
    "where_label",
]

#: Edges of the azimuth-gap histograms: 1-degree bins over [0, 360]. [deg]
GAP_BINS = np.arange(0.0, 361.0, 1.0)

register_mean_column("uav_offset")


def has_offset_sweep(se: pd.DataFrame) -> bool:
    """Whether the groups ``se`` (one experiment's rows of
    :meth:`~hexloc.results.RunResults.stats` or ``.table``) span more than one
    ``uav_offset``."""
    if "mean_uav_offset" not in se.columns:
        return False
    v = pd.to_numeric(se["mean_uav_offset"], errors="coerce").dropna()
    return bool(v.round(12).nunique() > 1)


def point_scenarios(res: Any, experiment: str) -> dict[int, ScenarioConfig]:
    """Each sweep point's resolved scenario (point index -> scenario)."""
    exp = next(e for e in res.config.experiments if e.name == experiment)
    return {p.index: p.scenario for p in sweep_points(res.config, exp)}


def where_label(axes: dict[str, Any], sc: ScenarioConfig) -> str:
    """Label of a point without its offset: h, R and any other swept axis."""
    parts = [f"h = {sc.h_uav:g} m", f"R = {sc.spacing:g} m"]
    for k, v in axes.items():
        if k in ("h_uav", "spacing", "uav_offset"):
            continue
        parts.append(f"{k} = {v:g}" if isinstance(v, float) else f"{k} = {v}")
    return ", ".join(parts)


def offset_stats(res: Any, experiment: str) -> pd.DataFrame:
    """Group statistics of one experiment with where its UAV was.

    Returns
    -------
    DataFrame
        The experiment's rows of :meth:`~hexloc.results.RunResults.stats` (the original
        index kept, so it selects the matching rows of ``res.cdf_h`` etc.) plus
        ``uav_offset`` [-], ``uav_bearing`` [deg], ``uav_placement`` and ``where`` (a label
        of the point's other sweep axes, h and R always).
    """
    st = res.stats()
    st = st[st["experiment"] == experiment].copy()
    scen = point_scenarios(res, experiment)
    pts = st["point"].astype(int)
    st["uav_offset"] = [scen[p].uav_offset for p in pts]
    st["uav_bearing"] = [scen[p].uav_bearing for p in pts]
    st["uav_placement"] = [scen[p].uav_placement for p in pts]
    st["where"] = [where_label(res.axes.get((experiment, p), {}), scen[p]) for p in pts]
    return st


def best_fixed(st: pd.DataFrame) -> pd.DataFrame:
    """Per point and solver/weights the fixed-N group with the lowest finite RMSE (rows of
    ``st``, e.g. :func:`offset_stats`)."""
    fx = st[(st["selector"] == "fixed") & np.isfinite(st["rmse"])]
    if fx.empty:
        return fx
    idx = fx.groupby(["point", "solver", "weights"], sort=False)["rmse"].idxmin()
    return st.loc[idx.to_numpy()]


def gap_histograms(
    res: Any,
    experiment: str,
    *,
    solver: tuple[str, str] | None = None,
    selectors: list[str] | None = None,
) -> tuple[pd.DataFrame, np.ndarray]:
    """Per point and selector the histogram of the azimuth gap of the selected nodes.

    The masks of every selector but the evaluation ones (oracle, empirical) are shared by
    all solvers, so one solver's rows suffice.

    Parameters
    ----------
    res : RunResults
        A run's results (its ``root`` is read).
    experiment : str
    solver : (str, str), optional
        (method, weights) whose rows are read; default the first the experiment lists.
    selectors : list of str, optional
        Selectors to count (a fixed N as ``"fixed"`` with its ``n_fixed``); default all.

    Returns
    -------
    keys : DataFrame, [G]
        ``point``, ``selector``, ``n_fixed`` (-1 for none) of each histogram.
    counts : ndarray of int, [G, len(GAP_BINS) - 1]
        Trials per gap bin (:data:`GAP_BINS`); trials without a gap are left out.
    """
    empty = (
        pd.DataFrame(columns=["point", "selector", "n_fixed"]),
        np.zeros((0, GAP_BINS.size - 1), dtype=np.int64),
    )
    if res.root is None or not res.has_azimuth:
        return empty
    exp = next(e for e in res.config.experiments if e.name == experiment)
    sv = solver or (exp.solvers[0].method, exp.solvers[0].weights)
    where = (pads.field("solver") == sv[0]) & (pads.field("weights") == sv[1])
    if selectors is not None:
        where = where & pc.is_in(
            pads.field("selector"), value_set=pa.array(selectors, type=pa.string())
        )
    cfg = res.config.model_copy(update={"experiments": [exp]})
    out: dict[tuple[int, str, int], np.ndarray] = {}
    cols = ["point", "selector", "n_fixed", "azimuth_gap"]
    for batch in iter_point_batches(open_run(res.root), cfg, cols, row_filter=where):
        t = batch.table
        if t.num_rows == 0:
            continue
        df = pd.DataFrame(
            {
                "point": t.column("point").to_numpy(),
                "selector": t.column("selector").to_numpy(zero_copy_only=False),
                "n_fixed": pc.fill_null(t.column("n_fixed"), -1).to_numpy(),
                "gap": t.column("azimuth_gap").to_numpy(zero_copy_only=False),
            }
        )
        df = df[np.isfinite(df["gap"].astype(float))]
        for key, g in df.groupby(["point", "selector", "n_fixed"], sort=False):
            h, _ = np.histogram(g["gap"].to_numpy(dtype=float), bins=GAP_BINS)
            k = (int(key[0]), str(key[1]), int(key[2]))
            out[k] = out.get(k, 0) + h
    if not out:
        return empty
    keys = pd.DataFrame(list(out), columns=["point", "selector", "n_fixed"])
    return keys, np.stack(list(out.values())).astype(np.int64)
