"""Figures of flight experiments (registered run figures; drawn only for experiments with
a ``flight`` table).

Per flight experiment:

* ``flight_map_<exp>``: one flight (trial 0 of the first sweep point) over the grid: the
  nodes, the true path, the snapshot fixes, every tracker's track and, at a few epochs,
  the reference node chosen then (a line from the UAV to it);
* ``error_vs_time_<exp>``: the 3-D error versus time, median and 90 % band (5 % to
  95 % across trials) per estimate (snapshot fix, each tracker), a panel per sweep point,
  the warm-up marked;
* ``flight_cdf_<exp>``: CDFs of the horizontal and vertical error after the warm-up, a
  line per estimate, a row per sweep point;
* ``error_vs_sync_<exp>``: with a ``clock.sync_interval`` sweep, the RMSE and the 90 %
  point of the horizontal error (with their 95 % intervals) versus the resynchronisation
  interval, per estimate, with the 1 m line.

The map and the error-versus-time figure read the few rows they need (trial 0's path, and
per sweep point the errors per epoch) through :mod:`hexloc.results.flight`; the others
draw from the run's :class:`~hexloc.results.RunResults`. Each figure uses the first
selector and solver of the experiment (Algorithm 1 when it runs).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from hexloc.render._style import save, styled
from hexloc.render.figures_run import draw_cdf, register_run_figure
from hexloc.results import RunResults
from hexloc.results import flight as rflight

__all__ = [
    "MAX_PANELS",
    "N_REFERENCE_MARKS",
    "is_flight",
    "plot_error_vs_sync",
    "plot_error_vs_time",
    "plot_flight_cdf",
    "plot_flight_map",
]

#: Sweep points drawn as panels at most (the first ones).
MAX_PANELS = 6
#: Epochs at which the map marks the chosen reference node.
N_REFERENCE_MARKS = 6

_COLORS = {"snapshot": "0.45"}
_PALETTE = ["C0", "C3", "C2", "C4", "C1", "C5"]


def is_flight(se: pd.DataFrame) -> bool:
    """Whether an experiment's groups are flight groups (they carry a tracker)."""
    return "tracker" in se.columns and bool((se["tracker"].fillna("") != "").any())


def _color(tracker: str, trackers: list[str]) -> str:
    if tracker in _COLORS:
        return _COLORS[tracker]
    others = [t for t in trackers if t not in _COLORS]
    return _PALETTE[others.index(tracker) % len(_PALETTE)]


def _trackers(se: pd.DataFrame) -> list[str]:
    names = list(dict.fromkeys(se["tracker"]))
    return (["snapshot"] if "snapshot" in names else []) + [t for t in names if t != "snapshot"]


def _first_pair(se: pd.DataFrame) -> pd.Series:
    """Mask of the groups of the experiment's first selector (Algorithm 1 if it runs) and
    first solver/weights."""
    sel = "alg1" if (se["selector"] == "alg1").any() else se["selector"].iloc[0]
    r = se[se["selector"] == sel]
    nf = r["n_fixed"].iloc[0]
    solver, weights = r["solver"].iloc[0], r["weights"].iloc[0]
    return (
        (se["selector"] == sel)
        & (se["n_fixed"] == nf)
        & (se["solver"] == solver)
        & (se["weights"] == weights)
    )


def _pair_label(r: Any) -> str:
    sel = f"fixed N={int(r.n_fixed)}" if r.selector == "fixed" else str(r.selector)
    return f"{sel}, {r.solver}/{r.weights}"


def _point_label(res: RunResults, exp: str, point: int) -> str:
    axes = res.axes.get((exp, int(point)), {})
    if not axes:
        return f"point {point}"
    return ", ".join(
        f"{k.split('.')[-1]}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in axes.items()
    )


def _shown_pair(res: RunResults, exp: str) -> tuple[pd.DataFrame, pd.Series, int]:
    """The experiment's groups, the first group of :func:`_first_pair` (the pair the
    per-trial figures show) and its ``n_fixed`` as the stored rows hold it (-1 for a
    dynamic selector)."""
    se = res.table[res.table["experiment"] == exp]
    pair = se[_first_pair(se)].iloc[0]
    return se, pair, -1 if pd.isna(pair.n_fixed) else int(pair.n_fixed)


def _scenario(res: RunResults, exp: str, point: int) -> Any:
    from hexloc.config import sweep_points

    e = next(x for x in res.config.experiments if x.name == exp)
    return sweep_points(res.config, e)[int(point)].scenario


@styled
def plot_flight_map(res: RunResults, exp: str, out: Path) -> list[Path]:
    """The map of trial 0 of the experiment's first sweep point (see the module docstring)."""
    from hexloc.experiment.flight_pipeline import MAP_TRIAL, layout_of

    if res.root is None:
        return []
    _, pair, nf = _shown_pair(res, exp)
    rows = rflight.map_rows(res.root, exp, MAP_TRIAL)
    if rows.empty:
        return []
    point = int(rows["point"].min())
    rows = rows[
        (rows["point"] == point)
        & (rows["selector"] == pair.selector)
        & (rows["n_fixed"].fillna(-1).astype(int) == nf)
        & (rows["solver"] == pair.solver)
        & (rows["weights"] == pair.weights)
    ].sort_values(["tracker", "epoch"])
    if rows.empty:
        return []
    nodes = layout_of(_scenario(res, exp, point))[:, :2]
    trackers = _trackers(rows)
    fig, ax = plt.subplots(figsize=(7.0, 6.0))
    ax.plot(nodes[:, 0], nodes[:, 1], "^", color="0.6", ms=6, label="nodes", zorder=1)
    truth = rows[rows["tracker"] == trackers[0]]
    ax.plot(truth["true_x"], truth["true_y"], "-", color="k", lw=1.6, label="true path", zorder=3)
    for t in trackers:
        r = rows[rows["tracker"] == t]
        fixes = t == "snapshot"
        style = {"ms": 3, "zorder": 2} if fixes else {"lw": 1.2, "zorder": 4}
        label = "snapshot fixes" if fixes else f"track ({t})"
        marker = "." if fixes else "-"
        ax.plot(r["est_x"], r["est_y"], marker, color=_color(t, trackers), label=label, **style)
    n_e = len(truth)
    marks = np.unique(np.linspace(0, n_e - 1, N_REFERENCE_MARKS).round().astype(int))
    for k, i in enumerate(marks):
        r = truth.iloc[i]
        ref = int(r.ref_node)
        if not 0 <= ref < len(nodes):
            continue
        ax.plot(
            [r.true_x, nodes[ref, 0]],
            [r.true_y, nodes[ref, 1]],
            ":",
            color="C1",
            lw=1.0,
            zorder=2,
            label="reference node" if k == 0 else None,
        )
        ax.plot(nodes[ref, 0], nodes[ref, 1], "^", color="C1", ms=9, zorder=3)
        ax.annotate(
            f"{r.t:g} s",
            (r.true_x, r.true_y),
            textcoords="offset points",
            xytext=(4, 6),
            fontsize=8,
        )
    xs = np.concatenate([truth["true_x"].to_numpy(), nodes[:, 0]])
    ys = np.concatenate([truth["true_y"].to_numpy(), nodes[:, 1]])
    pad = 15.0
    ax.set_xlim(xs.min() - pad, xs.max() + pad)
    ax.set_ylim(ys.min() - pad, ys.max() + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(
        f"{exp}: trial {MAP_TRIAL}, {_point_label(res, exp, point)}; {_pair_label(pair)}",
        fontsize=9,
    )
    ax.legend(fontsize=7, loc="best")
    return save(fig, out, f"flight_map_{exp}")


@styled
def plot_error_vs_time(res: RunResults, exp: str, out: Path) -> list[Path]:
    """Median and 90 % band of the 3-D error per epoch, per estimate and sweep point."""
    if res.root is None:
        return []
    se, pair, nf = _shown_pair(res, exp)
    warm = rflight.flight_warmups(res.config).get(exp, 0.0)
    cols = ["selector", "n_fixed", "solver", "weights", "tracker", "epoch", "t", "error_3d"]
    import pyarrow.dataset as pads

    where = (
        (pads.field("selector") == pair.selector)
        & (pads.field("solver") == pair.solver)
        & (pads.field("weights") == pair.weights)
    )
    panels = []
    for point, df in rflight.point_rows(res.root, exp, cols, row_filter=where):
        df = df[df["n_fixed"].fillna(-1).astype(int) == nf]
        panels.append((point, rflight.epoch_quantiles(df)))
        if len(panels) >= MAX_PANELS:
            break
    if not panels:
        return []
    n = len(panels)
    ncol = min(n, 3)
    nrow = -(-n // ncol)
    fig, axs = plt.subplots(
        nrow, ncol, figsize=(4.2 * ncol, 3.2 * nrow), squeeze=False, sharey=True
    )
    trackers = _trackers(se)
    for ax, (point, q) in zip(axs.flat, panels, strict=False):
        for t in trackers:
            r = q[q["tracker"] == t]
            if r.empty:
                continue
            c = _color(t, trackers)
            ax.fill_between(r["t"], r["q05"], r["q95"], color=c, alpha=0.18, lw=0)
            ax.plot(r["t"], r["q50"], "-", color=c, lw=1.3, label=t)
        if warm > 0:
            ax.axvline(warm, color="k", ls="--", lw=0.8)
        ax.set_yscale("log")
        ax.set_title(_point_label(res, exp, point), fontsize=9)
        ax.set_xlabel("t [s]")
        ax.grid(True, which="both", alpha=0.25)
    for ax in axs.flat[n:]:
        ax.set_visible(False)
    for ax in axs[:, 0]:
        ax.set_ylabel("3-D error [m]")
    axs.flat[0].legend(fontsize=7, title="median, 5-95 %", title_fontsize=7)
    fig.suptitle(f"{exp}: error versus time ({_pair_label(pair)}); dashed: warm-up", fontsize=10)
    fig.tight_layout()
    return save(fig, out, f"error_vs_time_{exp}")


@styled
def plot_flight_cdf(res: RunResults, exp: str, out: Path) -> list[Path]:
    """CDFs of the horizontal and vertical error after the warm-up, per estimate."""
    t = res.table
    se_mask = (t["experiment"] == exp).to_numpy()
    se = t[se_mask]
    pair = _first_pair(se)
    base = np.zeros(len(t), dtype=bool)
    base[np.flatnonzero(se_mask)[pair.to_numpy()]] = True
    points = sorted(t.loc[base, "point"].unique())[:MAX_PANELS]
    trackers = _trackers(se)
    fig, axs = plt.subplots(len(points), 2, figsize=(8.4, 2.8 * len(points)), squeeze=False)
    for row, point in zip(axs, points, strict=True):
        for j, axis in enumerate(("h", "v")):
            ax = row[j]
            for tr in trackers:
                m = base & (t["point"] == point).to_numpy() & (t["tracker"] == tr).to_numpy()
                if m.any():
                    draw_cdf(ax, res, m, axis=axis, color=_color(tr, trackers), label=tr)
            ax.set_xscale("log")
            ax.set_ylim(0, 1)
            ax.grid(True, which="both", alpha=0.25)
            ax.set_xlabel(f"{'horizontal' if axis == 'h' else 'vertical'} error [m]")
            ax.set_ylabel("CDF")
            ax.set_title(_point_label(res, exp, point), fontsize=9)
    axs[0, 0].legend(fontsize=7)
    warm = rflight.flight_warmups(res.config).get(exp, 0.0)
    pr = se[pair].iloc[0]
    fig.suptitle(f"{exp}: error CDFs after {warm:g} s ({_pair_label(pr)})", fontsize=10)
    fig.tight_layout()
    return save(fig, out, f"flight_cdf_{exp}")


def sync_intervals(res: RunResults, exp: str) -> dict[int, float]:
    """Sweep point -> its ``clock.sync_interval`` [s] (empty without that sweep axis)."""
    out = {}
    for (e, p), axes in res.axes.items():
        if e == exp and "clock.sync_interval" in axes:
            out[int(p)] = float(axes["clock.sync_interval"])
    return out if len(set(out.values())) > 1 else {}


@styled
def plot_error_vs_sync(res: RunResults, exp: str, out: Path) -> list[Path]:
    """RMSE and p90 of the horizontal error versus the resynchronisation interval."""
    ts = sync_intervals(res, exp)
    if not ts:
        return []
    st = res.stats()
    se = st[st["experiment"] == exp]
    se = se[_first_pair(se)].copy()
    se["sync"] = se["point"].map(ts)
    trackers = _trackers(se)
    fig, axs = plt.subplots(1, 2, figsize=(9.0, 3.6))
    for tr in trackers:
        r = se[se["tracker"] == tr].sort_values("sync")
        c = _color(tr, trackers)
        x = r["sync"].to_numpy()
        for ax, (v, lo, hi) in zip(
            axs, [("rmse", "rmse_lo", "rmse_hi"), ("p90_h", "p90_h_lo", "p90_h_hi")], strict=True
        ):
            y = r[v].to_numpy(dtype=float)
            err = np.abs(
                np.vstack([y - r[lo].to_numpy(dtype=float), r[hi].to_numpy(dtype=float) - y])
            )
            ax.errorbar(
                x, y, yerr=np.nan_to_num(err), fmt="o-", color=c, ms=4, lw=1.2, capsize=2, label=tr
            )
    axs[0].set_ylabel("RMSE of the 3-D error [m]")
    axs[1].set_ylabel("90 % point of the horizontal error [m]")
    axs[1].axhline(1.0, color="k", ls="--", lw=0.8)
    for ax in axs:
        ax.set_xlabel("resynchronisation interval T_sync [s]")
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.25)
    axs[0].legend(fontsize=7)
    pr = se.iloc[0]
    fig.suptitle(
        f"{exp}: error versus resynchronisation interval ({_pair_label(pr)}; 95 % intervals)",
        fontsize=10,
    )
    fig.tight_layout()
    return save(fig, out, f"error_vs_sync_{exp}")


register_run_figure("flight_map", is_flight)(plot_flight_map)
register_run_figure("error_vs_time", is_flight)(plot_error_vs_time)
register_run_figure("flight_cdf", is_flight)(plot_flight_cdf)
register_run_figure("error_vs_sync", is_flight)(plot_error_vs_sync)
