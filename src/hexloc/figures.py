"""Figures: the paper's model figures and, from stored results, its result figures.

Every figure is written as PNG and PDF into a folder and the written paths are returned.
Functions here read configs and results; the core never imports this module.

:func:`plot_run` draws everything a run directory's rows allow (see its docstring). Every
curve that is a Monte-Carlo mean carries a 95 % confidence band: for an RMSE the
delta-method interval of :func:`hexloc.report.rmse_summary` (the normal-approximation
interval of the mean squared error, mapped through the square root); the same for the RMS
of the CRLB, and the delta method on the log of the ratio for RMSE / CRLB.
"""

from __future__ import annotations

import functools
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pyarrow.dataset as pads
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.ticker import FormatStrFormatter, MaxNLocator, NullFormatter, NullLocator

from hexloc import channel, deployment
from hexloc.experiment.runner import GROUP_COLUMNS

__all__ = ["plot_d2d_curves", "plot_eta_surface", "plot_run", "save"]

# A fixed title height: matplotlib otherwise measures every axis' tick labels at each draw
# to place the title above them, a third of the drawing time of these small panels.
_STYLE = {"axes.titley": 1.02}


def _styled(func):
    """Run a figure function under this module's matplotlib settings (not global ones)."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        with matplotlib.rc_context(_STYLE):
            return func(*args, **kwargs)

    return wrapper


def save(
    fig: plt.Figure, out_dir: str | Path, name: str, *, tight: bool = True, dpi: int = 120
) -> list[Path]:
    """Write ``fig`` as ``name.png`` and ``name.pdf`` into ``out_dir``; close it.

    ``tight=False`` skips the bounding-box pass (one draw less per file) for figures laid
    out with fixed margins (:func:`_fit`).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / f"{name}.png", out / f"{name}.pdf"]
    bbox = "tight" if tight else None
    fig.savefig(paths[0], dpi=dpi, bbox_inches=bbox)
    fig.savefig(paths[1], bbox_inches=bbox)
    plt.close(fig)
    return paths


@_styled
def plot_eta_surface(
    out_dir: str | Path,
    *,
    mode: str = "paper",
    d2d_max: float = 1000.0,
    h_range: tuple[float, float] = (20.0, 120.0),
) -> list[Path]:
    r"""The paper's Fig. "Path loss component :math:`\eta`" over :math:`d_{2D}` and h.

    Area A1 (:math:`d_{2D} \le d_1`, all LOS) is drawn black, area A2 as a coloured
    surface, as in the paper.
    """
    d = np.linspace(0.0, d2d_max, 126)
    h = np.linspace(*h_range, 61)
    dd, hh = np.meshgrid(d, h)
    eta = channel.path_loss_exponent(dd, hh, mode=mode)
    d1, _ = channel.d1_p1(hh, mode=mode)
    a2 = np.where(dd > d1, eta, np.nan)
    a1 = np.where(dd <= d1, eta, np.nan)
    fig = plt.figure(figsize=(7.0, 5.0))
    ax = fig.add_subplot(projection="3d")
    # Rasterised in the PDF: thousands of vector facets would dominate its writing time.
    surf = ax.plot_surface(
        dd, hh, a2, cmap="viridis", linewidth=0, antialiased=True, rasterized=True
    )
    ax.plot_surface(dd, hh, a1, color="black", linewidth=0, rasterized=True)
    ax.set_xlabel(r"$d_{2D}$ [m]")
    ax.set_ylabel(r"$h$ [m]")
    ax.set_zlabel(r"$\eta$ [-]")
    ax.set_title(r"Path loss component $\eta$ (A1 black, A2 surface), TR 36.777 UMi-AV")
    fig.colorbar(surf, ax=ax, shrink=0.6, pad=0.1, label=r"$\eta$ in A2 [-]")
    ax.view_init(elev=25, azim=-130)
    return save(fig, out_dir, "eta_surface")


@_styled
def plot_d2d_curves(
    out_dir: str | Path,
    *,
    spacing: float = 120.0,
    n_draws: int = 5000,
    n_max: int = 20,
    seed: int = 0,
) -> list[Path]:
    r"""The paper's Fig. ":math:`d'_{2D}(N)` and :math:`d''_{2D}(N)` when R = 120 m".

    Means over ``n_draws`` UAV positions (uniform in the R/2 disc), with 95 % confidence
    bands of the mean (normal approximation).
    """
    rng = np.random.default_rng(seed)
    grid = deployment.hex_grid(spacing, deployment.rings_for(4 * (n_max + 1)))
    uav = deployment.draw_uav(rng, n_draws, spacing=spacing, height=0.0)
    d = np.sort(deployment.horizontal_distances(grid, uav), axis=-1)[:, : n_max + 1]
    first, second = deployment.d2d_differences(d)  # backward scheme, d(0) = 0
    first, second = first[:, :n_max], second[:, :n_max]
    n = np.arange(1, n_max + 1)
    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.6))
    for ax, per_draw, label in (
        (axes[0], first, r"$d'_{2D}(N) = d_{2D}(N) - d_{2D}(N-1)$"),
        (axes[1], second, r"$d''_{2D}(N) = d'_{2D}(N+1) - d'_{2D}(N)$"),
    ):
        mean = per_draw.mean(axis=0)
        half = 1.96 * per_draw.std(axis=0, ddof=1) / np.sqrt(per_draw.shape[0])
        ax.plot(n, mean, "o-", ms=3, label=f"mean of {n_draws} draws")
        ax.fill_between(n, mean - half, mean + half, alpha=0.3, label="95 % CI of the mean")
        ax.axhline(0.0, color="0.6", lw=0.8)
        ax.set_xlabel("N (N-th nearest node)")
        ax.set_ylabel("[m]")
        ax.set_title(label, fontsize=10)
        ax.set_xticks(n[::2])
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"Discrete differences of $d_{{2D}}(N)$, hexagonal grid R = {spacing:g} m")
    _fit(fig, top=0.6, wspace=0.7)
    return save(fig, out_dir, f"d2d_differences_R{spacing:g}", tight=False)


# -- figures from a run directory ------------------------------------------------------

_STAT_KEYS = GROUP_COLUMNS
_DYNAMIC_MARKERS = {
    "alg1": ("*", 13, "Algorithm 1"),
    "empirical": ("D", 7, "empirical N"),
    "objective": ("s", 7, "objective F(N)"),
    "crlb_greedy": ("^", 8, "CRLB greedy"),
    "oracle": ("v", 8, "oracle (per-trial best N)"),
}
_SELECTOR_STYLES = {"alg1": "-", "empirical": "--", "objective": ":", "crlb_greedy": "-."}
_SOLVER_STYLES = ["-", "--", "-.", ":"]


@dataclass
class _RunData:
    """What the run figures need: per-trial rows (few columns), statistics, point labels."""

    rows: pd.DataFrame
    stats: pd.DataFrame
    axes: dict[tuple[str, int], dict[str, Any]]


def _load(root: Path) -> _RunData:
    from hexloc.experiment.config import sweep_points
    from hexloc.experiment.store import RunStore
    from hexloc.report import rmse_summary

    store = RunStore(root)
    if not store.exists():
        raise ValueError(f"{root}: not a hexloc run directory (no manifest.json)")
    cfg = store.read_config()
    files = store.files()
    cols = [*_STAT_KEYS, "n_used", "error_3d", "converged", "crlb_3d"]
    if files:
        ds = pads.dataset([str(f) for f in files], format="parquet")
        rows = ds.to_table(columns=[c for c in cols if c in ds.schema.names]).to_pandas()
    else:
        rows = pd.DataFrame(columns=cols)
    keys = [k for k in _STAT_KEYS if k in rows.columns]
    stats = rmse_summary(rows, keys)
    axes = {}
    for e in cfg.experiments:
        for p in sweep_points(cfg, e):
            axes[(e.name, p.index)] = dict(p.axes)
    return _RunData(rows, stats, axes)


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


def _fit(
    fig: plt.Figure,
    *,
    left: float = 0.75,
    right: float = 0.15,
    top: float = 0.55,
    bottom: float = 0.55,
    wspace: float = 0.6,
    hspace: float = 0.45,
) -> None:
    """Fixed margins in inches (``tight_layout`` costs a full draw per figure)."""
    w, h = fig.get_size_inches()
    ncols = fig.axes[0].get_gridspec().ncols if fig.axes else 1
    nrows = fig.axes[0].get_gridspec().nrows if fig.axes else 1
    aw = (w - left - right - wspace * (ncols - 1)) / ncols
    ah = (h - top - bottom - hspace * (nrows - 1)) / nrows
    fig.subplots_adjust(
        left=left / w,
        right=1 - right / w,
        top=1 - top / h,
        bottom=bottom / h,
        wspace=wspace / aw,
        hspace=hspace / ah,
    )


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


@_styled
def _plot_error_vs_n(data: _RunData, exp: str, out: Path) -> list[Path]:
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
                    mk, ms, _ = _DYNAMIC_MARKERS.get(sel, ("o", 7, sel))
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
        mk, ms, name = _DYNAMIC_MARKERS.get(sel, ("o", 7, sel))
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
    _fit(fig, top=0.75)
    return save(fig, out, f"error_vs_n_{exp}", tight=False)


@_styled
def _plot_error_vs_delta(data: _RunData, exp: str, out: Path) -> list[Path]:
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
                label=_DYNAMIC_MARKERS.get(sel, ("", 0, sel))[2],
            )
            for sel in sels
        ]
        axs[0][-1].legend(handles=handles, fontsize=7, loc="best")
        fig.suptitle(
            f"{exp}: error under LOS modification, {solver}/{weights} weights (bands: 95 % CI)",
            fontsize=10,
        )
        _fit(fig)
        paths += save(fig, out, f"error_vs_delta_los_{exp}_{solver}_{weights}", tight=False)
    return paths


@_styled
def _plot_alg1_n(data: _RunData, exp: str, out: Path) -> list[Path]:
    """Distribution of Algorithm 1's N per configuration: a histogram grid (rows h,
    columns the other axes), or box plots over delta_los when that is swept."""
    r = data.rows[(data.rows["experiment"] == exp) & (data.rows["selector"] == "alg1")]
    if r.empty:
        return []
    solver, weights = _pairs(r)[0]  # the selection does not depend on the solver
    r = r[(r["solver"] == solver) & (r["weights"] == weights)]
    orc = data.rows[
        (data.rows["experiment"] == exp)
        & (data.rows["selector"] == "oracle")
        & (data.rows["solver"] == solver)
        & (data.rows["weights"] == weights)
    ]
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
                data_, pos = [], []
                for k, d in enumerate(ds):
                    v = rh[(rh["point"].isin(pts)) & np.isclose(rh["delta_los"], d)]["n_used"]
                    if len(v):
                        data_.append(v.to_numpy())
                        pos.append(k + (i - (len(groups) - 1) / 2) * width)
                if not data_:
                    continue
                bp = ax.boxplot(
                    data_,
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
        lo = int(min(r["n_used"].min(), orc["n_used"].min() if len(orc) else 99))
        hi = int(max(r["n_used"].max(), orc["n_used"].max() if len(orc) else 0))
        bins = np.arange(lo - 0.5, hi + 1.5)
        for i, h in enumerate(hs):
            for j, lab in enumerate(cols):
                ax = axs[i][j]
                pts = [pt for pt, l in labs.items() if l == lab]
                v = r[(r["h_uav"] == h) & r["point"].isin(pts)]["n_used"].to_numpy()
                if v.size == 0:
                    ax.set_axis_off()
                    continue
                ax.hist(v, bins=bins, density=True, color="C0", alpha=0.7, label="Algorithm 1")
                o = orc[(orc["h_uav"] == h) & orc["point"].isin(pts)]["n_used"].to_numpy()
                if o.size:
                    ax.hist(
                        o,
                        bins=bins,
                        density=True,
                        histtype="step",
                        color="C3",
                        lw=1.2,
                        label=f"oracle ({solver}/{weights})",
                    )
                ax.axvline(v.mean(), color="black", lw=1.0, ls="--", label="mean")
                ax.set_title(f"h = {h:g} m, {lab}, mean N {v.mean():.1f}", fontsize=9)
                if i == 0 and j == len(cols) - 1:
                    ax.legend(fontsize=6, loc="upper right")
                ax.grid(alpha=0.3)
                ax.xaxis.set_major_locator(MaxNLocator(integer=True))
                if i == len(hs) - 1:
                    ax.set_xlabel("N [-]")
                if j == 0:
                    ax.set_ylabel("fraction of trials [-]")
    fig.suptitle(f"{exp}: distribution of the N chosen by Algorithm 1", fontsize=10)
    _fit(fig)
    return save(fig, out, f"alg1_n_distribution_{exp}", tight=False)


@_styled
def _plot_rmse_vs_crlb(data: _RunData, exp: str, out: Path) -> list[Path]:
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
    _fit(fig, top=0.8)
    return save(fig, out, f"rmse_vs_crlb_{exp}", tight=False)


def _draw_crlb_vs_n(data: _RunData, exp: str, axs: Any) -> None:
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


def plot_run(root: str | Path, *, d2d_draws: int = 5000, workers: int | None = None) -> list[Path]:
    r"""Draw every figure a run directory's rows allow into ``root/figures``.

    Model figures (always): the :math:`\eta` surface and :math:`d'_{2D}`, :math:`d''_{2D}`
    at R = 120 m. From the stored rows, per experiment:

    * ``error_vs_n_<exp>``: with fixed-N rows, RMSE of error_3d versus N, a column per h,
      a row per solver/weights, a curve per other sweep axes (R), every dynamic selector
      marked at its mean N (Algorithm 1 as a star): the paper's Fig. "Localization
      performance";
    * ``error_vs_delta_los_<exp>_<solver>_<weights>``: with a delta_los sweep and dynamic
      selectors, RMSE and mean N versus delta_los, a panel per h, a colour per R, a line
      style per selector (empirical against Algorithm 1: the paper's Fig. "with LOS
      modification");
    * ``alg1_n_distribution_<exp>``: with ``alg1`` rows, the distribution of its N per
      configuration (histograms with the oracle's N overlaid, or box plots over
      delta_los); drawn once for experiments that share their links and so its choices;
    * ``rmse_vs_crlb_<exp>``: with fixed-N rows, each solver's RMSE and the CRLB versus N,
      their ratio, and (bottom row) the CRLB versus N with each solver's best fixed N
      marked, which shows whether an optimum in N is one of the bound or of unweighted
      estimation.

    A figure whose data the run lacks is skipped. Confidence bands are 95 %: the
    delta-method interval of the RMSE (normal interval of the mean squared error mapped
    through the square root; :func:`hexloc.report.rmse_summary`).

    Parameters
    ----------
    root : path
        A run directory (``hexloc run`` or ``hexloc reproduce``).
    d2d_draws : int
        UAV draws for the :math:`d_{2D}` figure.
    workers : int, optional
        Processes that draw the run figures in parallel (default: the cores, at most 4);
        1 draws everything in the calling process. Each worker gets only the statistics
        of its experiment, never the per-trial rows.

    Returns
    -------
    list of Path
        Every file written (PNG and PDF).
    """
    root = Path(root)
    out = root / "figures"
    data = _load(root)
    jobs = []
    st = data.stats
    seen_alg1: list[Any] = []
    for exp in dict.fromkeys(st["experiment"]):
        se = st[st["experiment"] == exp]
        has_fixed = (se["selector"] == "fixed").any()
        has_dyn = (se["selector"] != "fixed").any()
        names = []
        if (se["selector"] == "alg1").any():
            # Algorithm 1 sees only RSSI, so experiments that share their links (common
            # random numbers, e.g. the same sweep under another measurement model) share
            # its choices exactly: draw that distribution once.
            key = _alg1_signature(data.rows, exp)
            if key not in seen_alg1:
                seen_alg1.append(key)
                names.append("alg1_n")
        if has_dyn and se["delta_los"].nunique() > 1:
            names.append("error_vs_delta")
        if has_fixed:
            names += ["error_vs_n", "rmse_vs_crlb"]
        if names:
            sub = _subset(data, exp)
            jobs += [(name, sub, exp, out) for name in names]
    n = workers if workers is not None else min(os.cpu_count() or 1, 4)
    if n < 1:
        raise ValueError(f"workers must be >= 1 (got {n})")
    if n == 1 or len(jobs) < 3:
        paths = plot_eta_surface(out)
        paths += plot_d2d_curves(out, spacing=120.0, n_draws=d2d_draws)
        for job in jobs:
            paths += _draw(job)
        return paths
    with ProcessPoolExecutor(max_workers=n, mp_context=_mp_context()) as pool:
        futures = [pool.submit(_draw, job) for job in jobs]
        paths = plot_eta_surface(out)
        paths += plot_d2d_curves(out, spacing=120.0, n_draws=d2d_draws)
        for f in futures:
            paths += f.result()
    return paths


_DRAW = {
    "error_vs_n": _plot_error_vs_n,
    "error_vs_delta": _plot_error_vs_delta,
    "alg1_n": _plot_alg1_n,
    "rmse_vs_crlb": _plot_rmse_vs_crlb,
}


def _draw(job: tuple[str, _RunData, str, Path]) -> list[Path]:
    name, data, exp, out = job
    return _DRAW[name](data, exp, out)


def _alg1_signature(rows: pd.DataFrame, exp: str) -> Any:
    """Algorithm 1's N per (h, R, delta_los, trial) of one experiment, as a hashable."""
    r = rows[(rows["experiment"] == exp) & (rows["selector"] == "alg1")]
    if r.empty:
        return None
    first = r[(r["solver"] == r["solver"].iloc[0]) & (r["weights"] == r["weights"].iloc[0])]
    keys = ["h_uav", "spacing", "delta_los"]
    return tuple(
        (k, tuple(np.sort(g["n_used"].to_numpy()))) for k, g in first.groupby(keys, sort=True)
    )


def _subset(data: _RunData, exp: str) -> _RunData:
    """One experiment's statistics and the per-trial N of its alg1 and oracle rows."""
    r = data.rows
    keep = (r["experiment"] == exp) & r["selector"].isin(["alg1", "oracle"])
    cols = ["experiment", "point", "h_uav", "spacing", "delta_los", "selector", "solver"]
    rows = r.loc[keep, [*cols, "weights", "n_used"]].reset_index(drop=True)
    axes = {k: v for k, v in data.axes.items() if k[0] == exp}
    return _RunData(rows, data.stats[data.stats["experiment"] == exp], axes)


def _mp_context() -> Any:
    # As the engine's LocalExecutor: fork where it is safe and quiet (Linux, Python < 3.12),
    # else a fork server that has imported this module once.
    if sys.platform.startswith("linux") and sys.version_info < (3, 12):
        return get_context("fork")
    ctx = get_context("forkserver")
    ctx.set_forkserver_preload(["hexloc.figures"])
    return ctx
