"""Run figures of distributions: Algorithm 1's N and the error CDFs.

``alg1_n_distribution_<exp>`` and ``error_cdf_<exp>`` of :mod:`hexloc.render.figures_run`
(which registers them and offers the helpers here), and the helpers a study's figures use
to draw distributions from the compact results (:func:`n_used_counts`, :func:`draw_cdf`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.ticker import FormatStrFormatter, MaxNLocator, NullFormatter, NullLocator

from hexloc.render._run_common import (
    _SOLVER_STYLES,
    _colours,
    _curve_label,
    _FigData,
    _pairs,
    _panels,
    _shown,
    _title_h,
)
from hexloc.render._style import fit, save, styled
from hexloc.results import RunResults, schema

__all__ = ["box_stats", "cdf_axes", "draw_cdf", "mixture_cdf", "n_used_counts"]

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


def cdf_axes(ax: Any) -> None:
    """Dress ``ax`` for error CDFs: log x axis with plain tick labels, the 90 % line dotted,
    y in [0, 1], a light grid."""
    ax.set_xscale("log")
    ax.xaxis.set_major_formatter(FormatStrFormatter("%g"))
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.xaxis.set_minor_locator(NullLocator())
    ax.axhline(0.9, color="0.5", lw=0.8, ls=":")
    ax.set_ylim(0.0, 1.0)
    ax.grid(alpha=0.3)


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
        cdf_axes(ax)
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
