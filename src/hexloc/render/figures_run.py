"""Figures of a run, from its :class:`~hexloc.results.RunResults` (never from rows).

Per experiment (each skipped when the run lacks its data):

* ``error_vs_n_<exp>``: with fixed-N groups, RMSE of error_3d versus N, a column per h, a
  row per solver/weights, a curve per other sweep axes (R), every dynamic selector marked
  at its mean N (Algorithm 1 as a star): the paper's Fig. "Localization performance";
* ``error_cdf_<exp>``: next to it, the CDFs of the horizontal and the vertical error per
  selector (dynamic selectors and the best fixed N; a line style per solver/weights),
  pooled over the experiment's sweep points (the 3GPP way of reporting positioning errors);
* ``error_vs_delta_los_<exp>_<solver>_<weights>``: with a delta_los sweep and dynamic
  selectors, RMSE and mean N versus delta_los (the paper's Fig. "with LOS modification");
* ``alg1_n_distribution_<exp>``: with ``alg1`` groups, the distribution of its N
  (histograms with the oracle's N overlaid, or box plots over delta_los); drawn once for
  experiments that share their links and so its choices;
* ``rmse_vs_crlb_<exp>``: with fixed-N groups, each solver's RMSE and the CRLB versus N,
  their ratio, and the CRLB versus N with each solver's best fixed N marked.

Confidence bands are 95 %: the delta-method interval of the RMSE (normal interval of the
mean squared error mapped through the square root), the same for the RMS of the CRLB,
and the delta method on the log of the ratio for RMSE / CRLB
(:mod:`hexloc.results.stats`).

Adding a figure for a new study: write ``def my_figure(res: RunResults, exp: str, out:
Path) -> list[Path]`` (draw from ``res.stats()``, ``res.n_hist``, ``res.cdf_h`` /
``res.cdf_v``; :func:`draw_cdf` and :func:`n_used_counts` help), register it with
:func:`register_run_figure` and a predicate that says for which experiments it applies.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.ticker import FormatStrFormatter, MaxNLocator, NullFormatter, NullLocator

from hexloc._registry import Registry
from hexloc.render._style import fit, save, styled
from hexloc.results import RunResults, schema
from hexloc.selection import SELECTORS

__all__ = [
    "DEFAULT_FIGURE_COST",
    "RUN_FIGURES",
    "box_stats",
    "draw_cdf",
    "mixture_cdf",
    "n_used_counts",
    "plan_run_figures",
    "register_run_figure",
]


def _shown(sel: str) -> tuple[str, float, str]:
    """(marker, marker size, label) of a selector: its registered presentation."""
    p = SELECTORS.presentation(sel)
    return p.marker, p.size, p.label


_SELECTOR_STYLES = {"alg1": "-", "empirical": "--", "objective": ":", "crlb_greedy": "-."}
_SOLVER_STYLES = ["-", "--", "-.", ":"]


@dataclass
class _FigData:
    """One experiment's results with its statistics computed once."""

    res: RunResults
    stats: pd.DataFrame
    axes: dict[tuple[str, int], dict[str, Any]]


def _data(res: RunResults) -> _FigData:
    st = res.stats()
    # Plain object columns for the text keys: the figures filter these small tables by
    # them hundreds of times, and a comparison of Arrow-backed strings costs several
    # times more (same values, same order).
    text = [c for c in st.columns if pd.api.types.is_string_dtype(st[c])]
    return _FigData(res, st.astype(dict.fromkeys(text, object)), res.axes)


def _curve_label(axes: dict[str, Any], row: Any, exclude: set[str]) -> str:
    parts = []
    for k, v in axes.items():
        if k in exclude:
            continue
        if k == "spacing":
            parts.append(f"R = {v:g} m")
        elif k == "delta_los":
            parts.append(f"ΔLOS = {v:+.1f}")
        elif k == "measurement.model":
            parts.append(str(v))
        else:
            parts.append(f"{k} = {v}")
    if not any(k == "spacing" for k in axes) and "spacing" not in exclude:
        parts.insert(0, f"R = {row.spacing:g} m")
    return ", ".join(parts)


def _colours(labels: list[str]) -> dict[str, Any]:
    cmap = plt.get_cmap("tab10")
    return {lab: cmap(i % 10) for i, lab in enumerate(dict.fromkeys(labels))}


def _pairs(df: pd.DataFrame) -> list[tuple[str, str]]:
    """(solver, weights) pairs present, the paper's (gd, equal) first."""
    pairs = list(dict.fromkeys(zip(df["solver"], df["weights"], strict=True)))
    return sorted(pairs, key=lambda p: p != ("gd", "equal"))


def _panels(n: int, *, rows: int = 1, width: float = 4.6, height: float = 3.6):
    fig, axes = plt.subplots(
        rows, n, figsize=(width * n, height * rows), squeeze=False, sharex="col"
    )
    return fig, axes


def _band(ax: Any, x: np.ndarray, lo: np.ndarray, hi: np.ndarray, colour: Any) -> None:
    ok = np.isfinite(lo) & np.isfinite(hi)
    if ok.any():
        ax.fill_between(x[ok], lo[ok], hi[ok], color=colour, alpha=0.18, lw=0)


def _logscale_if_wide(ax: Any, values: np.ndarray) -> None:
    v = values[np.isfinite(values) & (values > 0)]
    if v.size and v.max() / v.min() > 8.0:
        ax.set_yscale("log")
        ax.yaxis.set_major_formatter(FormatStrFormatter("%g"))
        ax.yaxis.set_minor_formatter(NullFormatter())
        # Unlabelled minor ticks of a log axis cost a Tick object each at every draw.
        ax.yaxis.set_minor_locator(NullLocator())


def _title_h(h: float) -> str:
    return f"UAV height h = {h:g} m"


@styled
def _plot_error_vs_n(data: _FigData, exp: str, out: Path) -> list[Path]:
    """RMSE vs fixed N per h (columns) and solver/weights (rows), a curve per other sweep
    axes, dynamic selectors marked at their mean N; one figure per experiment."""
    st = data.stats[data.stats["experiment"] == exp]
    fixed = st[st["selector"] == "fixed"]
    dyn = st[st["selector"] != "fixed"]
    hs = sorted(fixed["h_uav"].unique())
    pairs = _pairs(fixed)
    fig, grid = _panels(len(hs), rows=len(pairs))
    labels = {
        pt: _curve_label(data.axes.get((exp, pt), {}), g.iloc[0], {"h_uav"})
        for pt, g in fixed.groupby("point")
    }
    colour = _colours([labels[k] for k in sorted(labels)])
    for axs, (solver, weights) in zip(grid, pairs, strict=True):
        f = fixed[(fixed["solver"] == solver) & (fixed["weights"] == weights)]
        d = dyn[(dyn["solver"] == solver) & (dyn["weights"] == weights)]
        allv = []
        for ax, h in zip(axs, hs, strict=True):
            fh = f[f["h_uav"] == h]
            for pt, g in fh.groupby("point"):
                g = g.sort_values("n_fixed")
                c = colour[labels[pt]]
                x = g["n_fixed"].to_numpy(dtype=float)
                ax.plot(x, g["rmse"], "o-", ms=3, color=c, label=labels[pt])
                _band(ax, x, g["rmse_lo"].to_numpy(), g["rmse_hi"].to_numpy(), c)
                allv.append(g["rmse"].to_numpy())
                for sel, gs in d[d["point"] == pt].groupby("selector"):
                    mk, ms, _ = _shown(sel)
                    r = gs.iloc[0]
                    ax.errorbar(
                        r["mean_n"],
                        r["rmse"],
                        yerr=[[r["rmse"] - r["rmse_lo"]], [r["rmse_hi"] - r["rmse"]]],
                        fmt=mk,
                        ms=ms,
                        color=c,
                        mec="black" if sel == "alg1" else c,
                        mew=0.7,
                        capsize=2,
                        zorder=5 if sel == "alg1" else 4,
                    )
                    allv.append(np.array([r["rmse"]]))
            ax.set_title(f"{_title_h(h)}, {solver}/{weights}", fontsize=9)
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
            ax.grid(alpha=0.3)
        axs[0].set_ylabel("RMSE of the 3-D error [m]")
        if allv:
            v = np.concatenate(allv)
            for ax in axs:
                _logscale_if_wide(ax, v)
    for ax in grid[-1]:
        ax.set_xlabel("number of reference nodes N [-]")
    handles, labs = grid[0][0].get_legend_handles_labels()
    for sel in dict.fromkeys(dyn["selector"]):
        mk, ms, name = _shown(sel)
        handles.append(
            Line2D(
                [],
                [],
                ls="none",
                marker=mk,
                ms=ms,
                color="0.35",
                mec="black",
                label=f"{name} at its mean N",
            )
        )
        labs.append(f"{name} at its mean N")
    if handles:
        grid[0][-1].legend(handles, labs, fontsize=7, loc="best")
    fig.suptitle(
        f"{exp}: RMSE vs fixed N, a row per solver/weights (bands and bars: 95 % CI)",
        fontsize=10,
    )
    fit(fig, top=0.75)
    return save(fig, out, f"error_vs_n_{exp}", tight=False)


@styled
def _plot_error_vs_delta(data: _FigData, exp: str, out: Path) -> list[Path]:
    """RMSE (top) and mean N (bottom) vs delta_los per h, a colour per other axes and a
    line style per dynamic selector; one figure per solver/weights."""
    st = data.stats[(data.stats["experiment"] == exp) & (data.stats["selector"] != "fixed")]
    paths: list[Path] = []
    hs = sorted(st["h_uav"].unique())
    for solver, weights in _pairs(st):
        s = st[(st["solver"] == solver) & (st["weights"] == weights)].copy()
        s["_label"] = [
            _curve_label(data.axes.get((exp, int(r.point)), {}), r, {"h_uav", "delta_los"})
            for r in s.itertuples()
        ]
        colour = _colours(list(s.sort_values("point")["_label"]))
        fig, axs = _panels(len(hs), rows=2, height=3.2)
        sels = list(dict.fromkeys(s["selector"]))
        for j, h in enumerate(hs):
            sh = s[s["h_uav"] == h]
            for (lab, sel), g in sh.groupby(["_label", "selector"], sort=False):
                g = g.sort_values("delta_los")
                x = g["delta_los"].to_numpy(dtype=float)
                ls = _SELECTOR_STYLES.get(sel, ":")
                c = colour[lab]
                axs[0][j].plot(x, g["rmse"], ls=ls, marker="o", ms=3, color=c)
                _band(axs[0][j], x, g["rmse_lo"].to_numpy(), g["rmse_hi"].to_numpy(), c)
                axs[1][j].plot(x, g["mean_n"], ls=ls, marker="o", ms=3, color=c)
            axs[0][j].set_title(_title_h(h))
            axs[1][j].set_xlabel("LOS-probability modification ΔLOS [-]")
            for ax in axs[:, j]:
                ax.grid(alpha=0.3)
        axs[0][0].set_ylabel("RMSE of the 3-D error [m]")
        axs[1][0].set_ylabel("mean N used [-]")
        handles = [Line2D([], [], color=c, label=lab) for lab, c in colour.items()]
        handles += [
            Line2D(
                [],
                [],
                color="0.3",
                ls=_SELECTOR_STYLES.get(sel, ":"),
                label=_shown(sel)[2],
            )
            for sel in sels
        ]
        axs[0][-1].legend(handles=handles, fontsize=7, loc="best")
        fig.suptitle(
            f"{exp}: error under LOS modification, {solver}/{weights} weights (bands: 95 % CI)",
            fontsize=10,
        )
        fit(fig)
        paths += save(fig, out, f"error_vs_delta_los_{exp}_{solver}_{weights}", tight=False)
    return paths


@styled
def _plot_rmse_vs_crlb(data: _FigData, exp: str, out: Path) -> list[Path]:
    """Top: each solver's RMSE and the CRLB RMS vs fixed N; bottom: RMSE / CRLB."""
    st = data.stats[(data.stats["experiment"] == exp) & (data.stats["selector"] == "fixed")]
    if st.empty or "crlb_rms" not in st or not np.isfinite(st["crlb_rms"]).any():
        return []
    hs = sorted(st["h_uav"].unique())
    pairs = _pairs(st)
    labels = {
        pt: _curve_label(data.axes.get((exp, pt), {}), g.iloc[0], {"h_uav"})
        for pt, g in st.groupby("point")
    }
    colour = _colours([labels[k] for k in sorted(labels)])
    fig, axs = _panels(len(hs), rows=3, height=3.3)
    allv = []
    for j, h in enumerate(hs):
        sh = st[st["h_uav"] == h]
        for pt, gp in sh.groupby("point"):
            c = colour[labels[pt]]
            for k, (s, w) in enumerate(pairs):
                g = gp[(gp["solver"] == s) & (gp["weights"] == w)].sort_values("n_fixed")
                if g.empty:
                    continue
                x = g["n_fixed"].to_numpy(dtype=float)
                ls = _SOLVER_STYLES[k % len(_SOLVER_STYLES)]
                axs[0][j].plot(x, g["rmse"], ls=ls, color=c, lw=1.2)
                _band(axs[0][j], x, g["rmse_lo"].to_numpy(), g["rmse_hi"].to_numpy(), c)
                axs[1][j].plot(x, g["ratio"], ls=ls, color=c, lw=1.2)
                _band(axs[1][j], x, g["ratio_lo"].to_numpy(), g["ratio_hi"].to_numpy(), c)
                allv.append(g["rmse"].to_numpy())
            g = gp[(gp["solver"] == pairs[0][0]) & (gp["weights"] == pairs[0][1])]
            g = g.sort_values("n_fixed")
            x = g["n_fixed"].to_numpy(dtype=float)
            axs[0][j].plot(x, g["crlb_rms"], ls="none", marker=".", ms=5, color=c)
            allv.append(g["crlb_rms"].to_numpy())
        axs[1][j].axhline(1.0, color="0.4", lw=0.8)
        axs[0][j].set_title(_title_h(h))
        axs[2][j].set_xlabel("number of reference nodes N [-]")
        axs[2][j].xaxis.set_major_locator(MaxNLocator(integer=True))
        for ax in axs[:, j]:
            ax.grid(alpha=0.3)
    v = np.concatenate(allv) if allv else np.array([])
    for ax in axs[0]:
        _logscale_if_wide(ax, v)
    axs[0][0].set_ylabel("RMSE, RMS of sqrt(tr CRLB) [m]")
    axs[1][0].set_ylabel("RMSE / RMS CRLB [-]")
    handles = [Line2D([], [], color=c, label=lab) for lab, c in colour.items()]
    handles += [
        Line2D(
            [], [], color="0.3", ls=_SOLVER_STYLES[k % len(_SOLVER_STYLES)], label=f"RMSE {s}/{w}"
        )
        for k, (s, w) in enumerate(pairs)
    ]
    handles.append(
        Line2D([], [], color="0.3", ls="none", marker=".", ms=5, label="CRLB (model's own std)")
    )
    axs[0][-1].legend(handles=handles, fontsize=7, loc="best")
    _draw_crlb_vs_n(data, exp, axs[2])
    fig.suptitle(
        f"{exp}: solvers against the CRLB; bottom: the CRLB vs N with each solver's best N "
        "(bands: 95 % CI)",
        fontsize=10,
    )
    fit(fig, top=0.8)
    return save(fig, out, f"rmse_vs_crlb_{exp}", tight=False)


def _draw_crlb_vs_n(data: _FigData, exp: str, axs: Any) -> None:
    """Into the row ``axs``: CRLB RMS vs fixed N per h, a curve per other axes, each
    solver's best N marked (whether an optimum in N is one of the bound or of
    unweighted estimation)."""
    st = data.stats[(data.stats["experiment"] == exp) & (data.stats["selector"] == "fixed")]
    if st.empty or "crlb_rms" not in st or not np.isfinite(st["crlb_rms"]).any():
        return
    hs = sorted(st["h_uav"].unique())
    pairs = _pairs(st)
    markers = ["o", "s", "D", "^"]
    labels = {
        pt: _curve_label(data.axes.get((exp, pt), {}), g.iloc[0], {"h_uav"})
        for pt, g in st.groupby("point")
    }
    colour = _colours([labels[k] for k in sorted(labels)])
    allv = []
    for ax, h in zip(axs, hs, strict=True):
        for pt, gp in st[st["h_uav"] == h].groupby("point"):
            c = colour[labels[pt]]
            g = gp[(gp["solver"] == pairs[0][0]) & (gp["weights"] == pairs[0][1])]
            g = g.sort_values("n_fixed")
            x = g["n_fixed"].to_numpy(dtype=float)
            ax.plot(x, g["crlb_rms"], "-", color=c, lw=1.3)
            _band(ax, x, g["crlb_lo"].to_numpy(), g["crlb_hi"].to_numpy(), c)
            allv.append(g["crlb_rms"].to_numpy())
            for k, (s, w) in enumerate(pairs):
                gs = gp[(gp["solver"] == s) & (gp["weights"] == w) & np.isfinite(gp["rmse"])]
                if gs.empty:
                    continue
                nb = gs.loc[gs["rmse"].idxmin(), "n_fixed"]
                cb = g.loc[g["n_fixed"] == nb, "crlb_rms"]
                if len(cb):
                    ax.plot(nb, cb.iloc[0], markers[k % 4], ms=8, mfc="none", mec=c, mew=1.5)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(alpha=0.3)
    v = np.concatenate(allv) if allv else np.array([])
    for ax in axs:
        _logscale_if_wide(ax, v)
    axs[0].set_ylabel("RMS of sqrt(trace CRLB) [m]")
    handles = [Line2D([], [], color=c, label=lab) for lab, c in colour.items()]
    handles += [
        Line2D(
            [],
            [],
            ls="none",
            marker=markers[k % 4],
            mfc="none",
            mec="0.3",
            ms=8,
            label=f"best fixed N of {s}/{w}",
        )
        for k, (s, w) in enumerate(pairs)
    ]
    axs[-1].legend(handles=handles, fontsize=7, loc="best")


# -- distributions from the compact results ----------------------------------------------


def n_used_counts(res: RunResults, mask: np.ndarray | pd.Series) -> np.ndarray:
    """Pooled histogram of n_used over the groups selected by ``mask``: counts per N."""
    m = np.asarray(mask, dtype=bool)
    if not m.any() or res.n_hist.size == 0:
        return np.zeros(0, dtype=np.int64)
    return res.n_hist[m].sum(axis=0)


def _int_quantile(counts: np.ndarray, p: float) -> float:
    """numpy's linear-interpolation quantile of the integers 0.. with these counts."""
    n = int(counts.sum())
    cum = np.cumsum(counts)
    pos = p * (n - 1)
    lo = int(np.floor(pos))
    a = float(np.searchsorted(cum, lo, side="right"))
    b = float(np.searchsorted(cum, min(lo + 1, n - 1), side="right"))
    return a + (pos - lo) * (b - a)


def box_stats(counts: np.ndarray) -> dict[str, Any]:
    """Box-plot statistics (matplotlib ``bxp``) of integers 0.. with these counts: the same
    quartiles, 1.5 IQR whiskers, fliers (each value once) and mean as ``boxplot`` on the
    expanded values."""
    vals = np.arange(counts.size)
    present = vals[counts > 0]
    q1, med, q3 = (_int_quantile(counts, p) for p in (0.25, 0.5, 0.75))
    iqr = q3 - q1
    lo_w = present[present >= q1 - 1.5 * iqr].min()
    hi_w = present[present <= q3 + 1.5 * iqr].max()
    return {
        "med": med,
        "q1": q1,
        "q3": q3,
        "whislo": float(lo_w),
        "whishi": float(hi_w),
        "mean": float((vals * counts).sum() / counts.sum()),
        "fliers": present[(present < lo_w) | (present > hi_w)].astype(float),
    }


def mixture_cdf(quantiles: np.ndarray, weights: np.ndarray, x: np.ndarray) -> np.ndarray:
    """CDF at ``x`` of the pooled values of several groups, from each group's quantile
    function on :data:`~hexloc.results.schema.CDF_PROBS` (``quantiles`` [G, P]) and its
    number of values (``weights`` [G]): the weighted mean of the groups' CDFs."""
    probs = np.asarray(schema.CDF_PROBS)
    ok = np.isfinite(quantiles).all(axis=1) & (weights > 0)
    if not ok.any():
        return np.full(x.shape, np.nan)
    q, w = quantiles[ok], weights[ok].astype(float)
    f = np.stack([np.interp(x, qi, probs, left=0.0, right=1.0) for qi in q])
    return (w[:, None] * f).sum(axis=0) / w.sum()


def draw_cdf(
    ax: Any,
    res: RunResults,
    mask: np.ndarray | pd.Series,
    *,
    axis: str = "h",
    n_points: int = 160,
    **plot_kw: Any,
) -> None:
    """Into ``ax``: the CDF of error_``axis`` (``"h"`` or ``"v"``) pooled over the groups
    selected by ``mask`` (log x axis)."""
    m = np.asarray(mask, dtype=bool)
    q = (res.cdf_h if axis == "h" else res.cdf_v)[m]
    w = res.table["n_ok"].to_numpy(dtype=float)[m]
    fin = q[np.isfinite(q)]
    pos = fin[fin > 0]
    if not pos.size:
        return
    x = np.geomspace(max(pos.min(), 1e-4), pos.max(), n_points)
    ax.plot(x, mixture_cdf(q, w, x), **plot_kw)


# -- figures -----------------------------------------------------------------------------


@styled
def _plot_alg1_n(data: _FigData, exp: str, out: Path) -> list[Path]:
    """Distribution of Algorithm 1's N per configuration: a histogram grid (rows h,
    columns the other axes), or box plots over delta_los when that is swept."""
    st = data.stats
    base = (st["experiment"] == exp) & (st["selector"] == "alg1")
    if not base.any():
        return []
    solver, weights = _pairs(st[base])[0]  # the selection does not depend on the solver
    pair = (st["solver"] == solver) & (st["weights"] == weights)
    r = st[base & pair]
    orc_mask = (st["experiment"] == exp) & (st["selector"] == "oracle") & pair
    hs = sorted(r["h_uav"].unique())
    swept = r["delta_los"].nunique() > 1
    if swept:
        fig, axs = _panels(len(hs), width=5.5)
        labs = {
            pt: _curve_label(data.axes.get((exp, pt), {}), g.iloc[0], {"h_uav", "delta_los"})
            for pt, g in r.groupby("point")
        }
        colour = _colours([labs[k] for k in sorted(labs)])
        groups = list(colour)
        width = 0.8 / max(len(groups), 1)
        for ax, h in zip(axs[0], hs, strict=True):
            rh = r[r["h_uav"] == h]
            ds = sorted(rh["delta_los"].unique())
            for i, lab in enumerate(groups):
                pts = [pt for pt, l in labs.items() if l == lab]
                bxs, pos = [], []
                for k, d in enumerate(ds):
                    sel = base & pair & (st["h_uav"] == h) & st["point"].isin(pts)
                    sel &= np.isclose(st["delta_los"], d)
                    counts = n_used_counts(data.res, sel)
                    if counts.sum():
                        bxs.append(box_stats(counts))
                        pos.append(k + (i - (len(groups) - 1) / 2) * width)
                if not bxs:
                    continue
                bp = ax.bxp(
                    bxs,
                    positions=pos,
                    widths=width * 0.9,
                    showmeans=True,
                    patch_artist=True,
                    manage_ticks=False,
                    flierprops={"ms": 2},
                    meanprops={"marker": "^", "mfc": "white", "mec": "black", "ms": 4},
                )
                for b in bp["boxes"]:
                    b.set(facecolor=colour[lab], alpha=0.6)
            ax.set_xticks(range(len(ds)), [f"{d:+.1f}" for d in ds])
            ax.set_xlabel("ΔLOS [-]")
            ax.set_title(_title_h(h))
            ax.grid(alpha=0.3, axis="y")
        axs[0][0].set_ylabel("N selected by Algorithm 1 [-]")
        handles = [Patch(color=c, alpha=0.6, label=lab) for lab, c in colour.items()]
        handles.append(
            Line2D([], [], ls="none", marker="^", mfc="white", mec="black", label="mean")
        )
        axs[0][-1].legend(handles=handles, fontsize=7, loc="best")
    else:
        labs = {
            pt: _curve_label(data.axes.get((exp, pt), {}), g.iloc[0], {"h_uav"})
            for pt, g in r.groupby("point")
        }
        cols = list(dict.fromkeys(labs[k] for k in sorted(labs)))
        fig, axs = plt.subplots(
            len(hs),
            len(cols),
            figsize=(3.0 * len(cols), 2.5 * len(hs)),
            squeeze=False,
            sharex=True,
        )
        both = n_used_counts(data.res, (base & pair) | orc_mask)
        present = np.flatnonzero(both)
        lo, hi = int(present.min()), int(present.max())
        edges = np.arange(lo - 0.5, hi + 1.5)
        for i, h in enumerate(hs):
            for j, lab in enumerate(cols):
                ax = axs[i][j]
                pts = [pt for pt, l in labs.items() if l == lab]
                here = (st["h_uav"] == h) & st["point"].isin(pts)
                v = n_used_counts(data.res, base & pair & here)
                if not v.sum():
                    ax.set_axis_off()
                    continue
                v = np.pad(v, (0, max(0, hi + 1 - v.size)))[lo : hi + 1]
                ns = np.arange(lo, hi + 1)
                mean = float((ns * v).sum() / v.sum())
                ax.stairs(v / v.sum(), edges, fill=True, color="C0", alpha=0.7, label="Algorithm 1")
                o = n_used_counts(data.res, orc_mask & here)
                if o.sum():
                    o = np.pad(o, (0, max(0, hi + 1 - o.size)))[lo : hi + 1]
                    ax.stairs(
                        o / o.sum(), edges, color="C3", lw=1.2, label=f"oracle ({solver}/{weights})"
                    )
                ax.axvline(mean, color="black", lw=1.0, ls="--", label="mean")
                ax.set_title(f"h = {h:g} m, {lab}, mean N {mean:.1f}", fontsize=9)
                if i == 0 and j == len(cols) - 1:
                    ax.legend(fontsize=6, loc="upper right")
                ax.grid(alpha=0.3)
                ax.xaxis.set_major_locator(MaxNLocator(integer=True))
                if i == len(hs) - 1:
                    ax.set_xlabel("N [-]")
                if j == 0:
                    ax.set_ylabel("fraction of trials [-]")
    fig.suptitle(f"{exp}: distribution of the N chosen by Algorithm 1", fontsize=10)
    fit(fig)
    return save(fig, out, f"alg1_n_distribution_{exp}", tight=False)


def _cdf_selections(st: pd.DataFrame, exp: str, solver: str, weights: str) -> list[tuple[str, Any]]:
    """(label, mask) of the CDF curves of one solver/weights: the best fixed N (lowest
    pooled RMSE) and every other selector."""
    here = (st["experiment"] == exp) & (st["solver"] == solver) & (st["weights"] == weights)
    out = []
    fixed = st[here & (st["selector"] == "fixed")]
    if not fixed.empty:
        mse = fixed.groupby("n_fixed")["rmse"].apply(lambda s: float(np.nanmean(s**2)))
        if np.isfinite(mse).any():
            n = int(mse.idxmin())
            out.append(
                (f"best fixed N = {n}", here & (st["selector"] == "fixed") & (st["n_fixed"] == n))
            )
    for sel in dict.fromkeys(st.loc[here & (st["selector"] != "fixed"), "selector"]):
        name = _shown(sel)[2]
        out.append((name, here & (st["selector"] == sel)))
    return out


@styled
def _plot_error_cdf(data: _FigData, exp: str, out: Path) -> list[Path]:
    """CDFs of the horizontal (left) and the vertical (right) error: a colour per
    selector, a line style per solver/weights."""
    st = data.stats
    pairs = _pairs(st[st["experiment"] == exp])
    if not pairs:
        return []
    fig, axs = plt.subplots(1, 2, figsize=(9.0, 3.6), squeeze=False)
    row = axs[0]
    colour: dict[str, str] = {}
    for j, (solver, weights) in enumerate(pairs):
        ls = _SOLVER_STYLES[j % len(_SOLVER_STYLES)]
        for label, mask in _cdf_selections(st, exp, solver, weights):
            # the best fixed N may differ per solver: one colour for "best fixed N"
            key = "best fixed N" if label.startswith("best fixed") else label
            c = colour.setdefault(key, f"C{len(colour) % 10}")
            for ax, axis in zip(row, ("h", "v"), strict=True):
                draw_cdf(ax, data.res, mask, axis=axis, color=c, ls=ls, lw=1.2)
    for ax, what in zip(row, ("horizontal", "vertical"), strict=True):
        ax.set_xscale("log")
        ax.xaxis.set_major_formatter(FormatStrFormatter("%g"))
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.xaxis.set_minor_locator(NullLocator())
        ax.axhline(0.9, color="0.5", lw=0.8, ls=":")
        ax.set_ylim(0.0, 1.0)
        ax.grid(alpha=0.3)
        ax.set_xlabel(f"{what} error [m]")
    row[0].set_ylabel("fraction of trials [-]")
    handles = [Line2D([], [], color=c, label=lab) for lab, c in colour.items()]
    handles += [
        Line2D([], [], color="0.3", ls=_SOLVER_STYLES[j % len(_SOLVER_STYLES)], label=f"{s}/{w}")
        for j, (s, w) in enumerate(pairs)
    ]
    row[0].legend(handles=handles, fontsize=7, loc="upper left")
    fig.suptitle(
        f"{exp}: error CDFs (trials with a position), pooled over the sweep points; dotted: 90 %",
        fontsize=10,
    )
    fit(fig, top=0.5)
    return save(fig, out, f"error_cdf_{exp}", tight=False)


# -- the registry of run figures ------------------------------------------------------------

#: name -> ``draw(res, exp, out) -> paths``; each entry's ``meta`` holds ``applies`` (stats
#: of one experiment -> bool) and ``cost``. Figures run in the registration order.
RUN_FIGURES: Registry[Callable[..., list[Path]]] = Registry(
    "run figure", replaces=lambda old, new: True
)

#: Relative drawing cost of a run figure not given one (for the order in which workers
#: take them; about 0.2 s per unit on one core).
DEFAULT_FIGURE_COST = 2.0


def register_run_figure(
    name: str, applies: Callable[[pd.DataFrame], bool], *, cost: float = DEFAULT_FIGURE_COST
) -> Callable[[Callable[..., list[Path]]], Callable[..., list[Path]]]:
    """Register a run figure: ``draw(res: RunResults, exp: str, out: Path) -> paths`` is
    called for every experiment whose group statistics (``res.stats()`` rows of that
    experiment) satisfy ``applies``; ``cost`` is its relative drawing time (the most
    expensive are drawn first). Figures run in the registration order."""
    return RUN_FIGURES.register(name, applies=applies, cost=cost)


def _own(func: Callable[[_FigData, str, Path], list[Path]]) -> Callable[..., list[Path]]:
    def draw(res: RunResults, exp: str, out: Path) -> list[Path]:
        return func(_data(res), exp, out)

    draw.__name__ = func.__name__
    return draw


def _per_trial(se: pd.DataFrame) -> bool:
    """Per-trial groups (flight experiments, one group per tracker, have figures of their
    own in :mod:`hexloc.render.figures_flight`)."""
    return "tracker" not in se.columns or bool((se["tracker"].fillna("") == "").all())


def _has_fixed(se: pd.DataFrame) -> bool:
    return bool((se["selector"] == "fixed").any()) and _per_trial(se)


def _has_delta_sweep(se: pd.DataFrame) -> bool:
    return bool((se["selector"] != "fixed").any() and se["delta_los"].nunique() > 1)


register_run_figure("alg1_n", lambda se: bool((se["selector"] == "alg1").any()), cost=2.0)(
    _own(_plot_alg1_n)
)
register_run_figure("error_vs_delta", _has_delta_sweep, cost=3.0)(_own(_plot_error_vs_delta))
register_run_figure("error_vs_n", _has_fixed, cost=2.5)(_own(_plot_error_vs_n))
register_run_figure("error_cdf", lambda se: len(se) > 0 and _per_trial(se), cost=1.0)(
    _own(_plot_error_cdf)
)
register_run_figure("rmse_vs_crlb", _has_fixed, cost=3.0)(_own(_plot_rmse_vs_crlb))


def _alg1_signature(res: RunResults, exp: str) -> Any:
    """Algorithm 1's N distribution per (h, R, delta_los) of one experiment (hashable)."""
    t = res.table
    r = t[(t["experiment"] == exp) & (t["selector"] == "alg1")]
    if r.empty:
        return None
    first = (t["solver"] == r["solver"].iloc[0]) & (t["weights"] == r["weights"].iloc[0])
    base = (t["experiment"] == exp) & (t["selector"] == "alg1") & first
    out = []
    for key, g in t[base].groupby(["h_uav", "spacing", "delta_los"], sort=True):
        c = res.n_hist[g.index.to_numpy()].sum(axis=0)
        out.append((key, tuple(np.trim_zeros(c, "b").tolist())))
    return tuple(out)


def plan_run_figures(res: RunResults) -> list[tuple[str, str]]:
    """(figure name, experiment) pairs :func:`hexloc.render._jobs.plot_results` draws for
    these results."""
    st = res.table
    jobs = []
    seen_alg1: list[Any] = []
    for exp in dict.fromkeys(st["experiment"]):
        se = st[st["experiment"] == exp]
        for name in RUN_FIGURES.names():
            if not RUN_FIGURES.meta(name)["applies"](se):
                continue
            if name == "alg1_n":
                # Algorithm 1 sees only RSSI, so experiments that share their links
                # (common random numbers, e.g. the same sweep under another measurement
                # model) share its choices exactly: draw that distribution once.
                key = _alg1_signature(res, exp)
                if key in seen_alg1:
                    continue
                seen_alg1.append(key)
            jobs.append((name, exp))
    return jobs
