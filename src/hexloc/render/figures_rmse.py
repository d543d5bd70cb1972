"""Run figures of the RMSE: versus N, versus delta_los, and against the CRLB.

``error_vs_n_<exp>``, ``error_vs_delta_los_<exp>_<solver>_<weights>`` and
``rmse_vs_crlb_<exp>`` of :mod:`hexloc.render.figures_run`, which registers them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator

from hexloc.render._run_common import (
    _SELECTOR_STYLES,
    _SOLVER_STYLES,
    _colours,
    _curve_label,
    _FigData,
    _pairs,
    _panels,
    _shown,
    _title_h,
)
from hexloc.render._style import band, fit, log_if_wide, save, styled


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
                band(ax, x, g["rmse_lo"].to_numpy(), g["rmse_hi"].to_numpy(), c)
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
                log_if_wide(ax, v)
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
                band(axs[0][j], x, g["rmse_lo"].to_numpy(), g["rmse_hi"].to_numpy(), c)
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
                band(axs[0][j], x, g["rmse_lo"].to_numpy(), g["rmse_hi"].to_numpy(), c)
                axs[1][j].plot(x, g["ratio"], ls=ls, color=c, lw=1.2)
                band(axs[1][j], x, g["ratio_lo"].to_numpy(), g["ratio_hi"].to_numpy(), c)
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
        log_if_wide(ax, v)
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
            band(ax, x, g["crlb_lo"].to_numpy(), g["crlb_hi"].to_numpy(), c)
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
        log_if_wide(ax, v)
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
