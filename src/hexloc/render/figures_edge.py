"""Figures of the edge study, for every experiment that sweeps ``scenario.uav_offset``.

Registered with :func:`hexloc.render.figures_run.register_run_figure` (so ``hexloc run``
and ``hexloc plot`` draw them) under an ``applies`` check on a ``uav_offset`` sweep
(:func:`hexloc.results.edge.has_offset_sweep`):

* ``edge_error_vs_offset_<exp>``: RMSE of the 3-D error and the 90 % point of the
  horizontal error versus the offset, a curve per selector (the best fixed N per offset
  dashed), a row per solver/weights, a column pair per UAV height (and other sweep axes);
  shaded: 95 % intervals;
* ``edge_azimuth_gap_<exp>``: CDFs of the azimuth gap of the selected nodes, a panel per
  selector, a curve per offset (one-sided geometry right of 180 deg);
* ``edge_deployment_<exp>``: the deployment with the UAV's placement for each offset (the
  discs, or the scaled hull of an ``area`` placement);
* ``edge_error_cdf_<exp>``: CDFs of the horizontal and vertical error at the centre
  (smallest offset), at the edge (offset nearest 1, the outer ring) and outside (largest
  offset above 1), pooled over the other sweep axes.

Everything is drawn from :class:`~hexloc.results.RunResults` and
:mod:`hexloc.results.edge`; see ``docs/models/geometry.md`` for the placements and the
azimuth gap.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Polygon

from hexloc import deployment
from hexloc.render._style import band, fit, log_if_wide, save, styled
from hexloc.render.figures_run import cdf_axes, draw_cdf, register_run_figure
from hexloc.results import RunResults
from hexloc.results import edge as edge_results
from hexloc.selection import SELECTORS

__all__ = [
    "plot_azimuth_gap",
    "plot_deployment",
    "plot_error_cdf_edge",
    "plot_error_vs_offset",
]

#: Selectors drawn, in this order (others follow); labels and markers are the registered
#: presentation (:data:`hexloc.selection.SELECTORS`).
_ORDER = ("alg1", "alg1_geometry", "crlb_greedy", "oracle", "alg1_los", "empirical", "objective")
_BEST = "best fixed N"
_PAIR_STYLES = ["-", "--", "-.", ":"]


def _order(selectors: Any) -> list[str]:
    have = list(dict.fromkeys(s for s in selectors if s != "fixed"))
    return [s for s in _ORDER if s in have] + [s for s in have if s not in _ORDER]


def _label(sel: str) -> str:
    return SELECTORS.presentation(sel).label


def _colour(sel: str, order: list[str]) -> Any:
    if sel == _BEST:
        return "0.35"
    return f"C{order.index(sel) % 10}" if sel in order else "C9"


def _pairs(st: pd.DataFrame) -> list[tuple[str, str]]:
    pairs = list(dict.fromkeys(zip(st["solver"], st["weights"], strict=True)))
    return sorted(pairs, key=lambda p: p != ("gd", "equal"))


def _offset_colours(offsets: list[float]) -> dict[float, Any]:
    cmap = plt.get_cmap("viridis")
    n = max(len(offsets) - 1, 1)
    return {o: cmap(0.9 * i / n) for i, o in enumerate(offsets)}


def _finish(
    fig: Any, out: Path, name: str, title: str, fontsize: float = 10, **margins: float
) -> list[Path]:
    """Title ``fig``, fit its margins (:func:`hexloc.render._style.fit`) and save it as
    ``name``."""
    fig.suptitle(title, fontsize=fontsize)
    fit(fig, **margins)
    return save(fig, out, name, tight=False)


@styled
def plot_error_vs_offset(res: RunResults, exp: str, out: Path) -> list[Path]:
    """RMSE (3-D) and p90 of the horizontal error versus ``uav_offset``."""
    st = edge_results.offset_stats(res, exp)
    if st.empty:
        return []
    pairs = _pairs(st)
    wheres = list(dict.fromkeys(st.sort_values(["h_uav", "spacing"])["where"]))
    order = _order(st["selector"])
    best = edge_results.best_fixed(st)
    fig, grid = plt.subplots(
        len(pairs),
        2 * len(wheres),
        figsize=(3.6 * 2 * len(wheres), 3.2 * len(pairs)),
        squeeze=False,
        sharex=True,
    )
    metrics = [
        ("rmse", "rmse_lo", "rmse_hi", "RMSE of the 3-D error [m]"),
        ("p90_h", "p90_h_lo", "p90_h_hi", "p90 of the horizontal error [m]"),
    ]
    for i, (solver, weights) in enumerate(pairs):
        here = (st["solver"] == solver) & (st["weights"] == weights)
        for j, where in enumerate(wheres):
            sub = st[here & (st["where"] == where)]
            bsub = best[(best["solver"] == solver) & (best["weights"] == weights)]
            bsub = bsub[bsub["where"] == where].sort_values("uav_offset")
            for m, (col, lo, hi, ylabel) in enumerate(metrics):
                ax = grid[i][2 * j + m]
                vals = []
                for sel in order:
                    g = sub[sub["selector"] == sel].sort_values("uav_offset")
                    if g.empty:
                        continue
                    x = g["uav_offset"].to_numpy(dtype=float)
                    c = _colour(sel, order)
                    mk = SELECTORS.presentation(sel).marker
                    ax.plot(x, g[col], marker=mk, ms=6, color=c, lw=1.2, label=_label(sel))
                    band(ax, x, g[lo].to_numpy(float), g[hi].to_numpy(float), c, alpha=0.15)
                    vals.append(g[col].to_numpy(float))
                if not bsub.empty:
                    x = bsub["uav_offset"].to_numpy(dtype=float)
                    ax.plot(x, bsub[col], "o--", ms=3, color=_colour(_BEST, order), lw=1.0,
                            label=f"{_BEST} (per offset)")  # fmt: skip
                    for xi, yi, n in zip(x, bsub[col], bsub["n_fixed"], strict=True):
                        ax.annotate(f"{int(n)}", (xi, yi), fontsize=6, color="0.35",
                                    xytext=(2, -8), textcoords="offset points")  # fmt: skip
                    vals.append(bsub[col].to_numpy(float))
                if vals:
                    log_if_wide(ax, np.concatenate(vals))
                ax.axvline(1.0, color="0.6", lw=0.8, ls=":")
                ax.grid(alpha=0.3)
                ax.set_title(f"{where}, {solver}/{weights}", fontsize=8)
                if j == 0 or m == 1:
                    ax.set_ylabel(ylabel, fontsize=8)
                if i == len(pairs) - 1:
                    ax.set_xlabel("uav_offset [x r_K] (dotted: outer ring)")
    grid[0][0].legend(fontsize=6, loc="upper left")
    title = (
        f"{exp}: error versus the offset of the UAV's disc (95 % intervals shaded; "
        "numbers: the best fixed N)"
    )
    return _finish(fig, out, f"edge_error_vs_offset_{exp}", title, left=0.7, wspace=0.7)


@styled
def plot_azimuth_gap(res: RunResults, exp: str, out: Path) -> list[Path]:
    """CDFs of the azimuth gap of the selected nodes, a curve per offset."""
    st = edge_results.offset_stats(res, exp)
    order = _order(st["selector"])
    keys, counts = edge_results.gap_histograms(res, exp, selectors=order)
    if keys.empty:
        return []
    scen = edge_results.point_scenarios(res, exp)
    keys = keys.assign(
        uav_offset=[scen[int(p)].uav_offset for p in keys["point"]],
        where=[
            edge_results.where_label(res.axes.get((exp, int(p)), {}), scen[int(p)])
            for p in keys["point"]
        ],
    )
    wheres = list(dict.fromkeys(keys.sort_values("point")["where"]))
    sels = [s for s in order if (keys["selector"] == s).any()]
    offsets = sorted(keys["uav_offset"].unique())
    colour = _offset_colours(offsets)
    edges = edge_results.GAP_BINS
    fig, grid = plt.subplots(
        len(wheres), len(sels), figsize=(3.4 * len(sels), 3.0 * len(wheres)), squeeze=False
    )
    for i, where in enumerate(wheres):
        for j, sel in enumerate(sels):
            ax = grid[i][j]
            for o in offsets:
                m = (keys["where"] == where) & (keys["selector"] == sel) & (keys["uav_offset"] == o)
                c = counts[m.to_numpy()].sum(axis=0)
                if not c.sum():
                    continue
                cdf = np.concatenate([[0.0], np.cumsum(c) / c.sum()])
                ax.plot(edges, cdf, color=colour[o], lw=1.2, label=f"{o:g}")
            ax.axvline(edge_results.ONE_SIDED_GAP, color="0.5", lw=0.8, ls=":")
            ax.set_xlim(0, 360)
            ax.set_ylim(0, 1)
            ax.set_xticks([0, 90, 180, 270, 360])
            ax.grid(alpha=0.3)
            ax.set_title(f"{_label(sel)}\n{where}", fontsize=8)
            if i == len(wheres) - 1:
                ax.set_xlabel("azimuth gap [deg]")
            if j == 0:
                ax.set_ylabel("fraction of trials [-]")
    grid[0][-1].legend(title="uav_offset", fontsize=6, title_fontsize=7, loc="upper left")
    sv = next(e for e in res.config.experiments if e.name == exp).solvers[0]
    note = f" (oracle: {sv.method}/{sv.weights})" if "oracle" in sels else ""
    title = (
        f"{exp}: azimuth gap of the selected nodes seen from the UAV; right of the dotted "
        f"line every node lies on one side{note}"
    )
    return _finish(fig, out, f"edge_azimuth_gap_{exp}", title, 9, top=0.75, hspace=0.95)


def _geometry(sc: Any) -> tuple[np.ndarray, np.ndarray, float]:
    """Nodes [M, 2], the layout centre [2] and r_K of a scenario (as the engine builds it)."""
    if sc.layout is not None:
        lay = deployment.as_layout(sc.layout)
    else:
        k = sc.rings if sc.rings is not None else deployment.default_rings(sc.n_max)
        lay = deployment.hex_grid(sc.spacing, k)
    return lay[:, :2], deployment.layout_centre(lay), deployment.layout_radius(lay)


@styled
def plot_deployment(res: RunResults, exp: str, out: Path) -> list[Path]:
    """The nodes and the UAV's placement for each offset."""
    scen = edge_results.point_scenarios(res, exp)
    panels: dict[tuple, list[Any]] = {}
    for sc in scen.values():
        key = (sc.spacing, sc.rings, sc.layout, sc.n_max)
        panels.setdefault(key, []).append(sc)
    offsets = sorted({sc.uav_offset for sc in scen.values()})
    colour = _offset_colours(offsets)
    fig, axs = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 5.0), squeeze=False)
    for ax, (_, scs) in zip(axs[0], panels.items(), strict=True):
        nodes, centre, r_k = _geometry(scs[0])
        ax.plot(nodes[:, 0], nodes[:, 1], "k^", ms=4, label="reference nodes")
        ax.plot(*centre, "ks", ms=6, mfc="none", label="centre node")
        ax.add_patch(Circle(centre, r_k, fill=False, ls=":", color="0.5", lw=0.8))
        seen = set()
        lim = [nodes.min(axis=0), nodes.max(axis=0)]
        for sc in sorted(scs, key=lambda s: s.uav_offset):
            b = np.radians(sc.uav_bearing)
            shift = sc.uav_offset * r_k * np.array([np.cos(b), np.sin(b)])
            key = (sc.uav_offset, sc.uav_bearing, sc.uav_placement, sc.uav_area_scale)
            if key in seen:
                continue
            seen.add(key)
            c = colour[sc.uav_offset]
            if sc.uav_placement == "area":
                from scipy.spatial import ConvexHull

                hull = nodes[ConvexHull(nodes).vertices]
                poly = centre + shift + sc.uav_area_scale * (hull - centre)
                ax.add_patch(Polygon(poly, fill=False, color=c, lw=1.4))
                lim = [np.minimum(lim[0], poly.min(axis=0)), np.maximum(lim[1], poly.max(axis=0))]
            else:
                cc = centre + shift
                ax.add_patch(Circle(cc, sc.spacing / 2, color=c, alpha=0.35, lw=0))
                ax.add_patch(Circle(cc, sc.spacing / 2, fill=False, color=c, lw=1.2))
                lo, hi = cc - sc.spacing / 2, cc + sc.spacing / 2
                lim = [np.minimum(lim[0], lo), np.maximum(lim[1], hi)]
        pad = 0.05 * float(np.max(lim[1] - lim[0]))
        ax.set_xlim(lim[0][0] - pad, lim[1][0] + pad)
        ax.set_ylim(lim[0][1] - pad, lim[1][1] + pad)
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        sc0 = scs[0]
        ax.set_title(f"R = {sc0.spacing:g} m, {len(nodes)} nodes", fontsize=9)
        handles = [
            Line2D([], [], color="k", marker="^", ls="", label="reference nodes"),
            Line2D(
                [],
                [],
                color="0.5",
                lw=0.8,
                ls=":",
                label=f"r_K = {r_k:g} m (farthest node from the centre)",
            ),
            *[
                Line2D([], [], color=colour[o], lw=6, alpha=0.5, label=f"uav_offset = {o:g}")
                for o in offsets
            ],
        ]
        ax.legend(handles=handles, fontsize=6, loc="upper left")
    title = f"{exp}: where the UAV is drawn for each offset"
    return _finish(fig, out, f"edge_deployment_{exp}", title, left=0.8, top=0.5)


def _cdf_offsets(offsets: list[float]) -> list[tuple[str, float]]:
    """(title, offset) of the CDF columns: the centre, the edge (nearest 1) and outside."""
    out = [("centre", offsets[0])]
    edge = min(offsets, key=lambda o: abs(o - 1.0))
    if edge != offsets[0]:
        out.append(("edge (outer ring)", edge))
    if offsets[-1] > 1.0 and offsets[-1] not in (o for _, o in out):
        out.append(("outside", offsets[-1]))
    return out


@styled
def plot_error_cdf_edge(res: RunResults, exp: str, out: Path) -> list[Path]:
    """Horizontal and vertical error CDFs at the centre, the edge and outside."""
    st = edge_results.offset_stats(res, exp)
    if st.empty:
        return []
    offsets = sorted(st["uav_offset"].unique())
    cols = _cdf_offsets(offsets)
    pairs = _pairs(st)
    order = _order(st["selector"])
    n_rows = 2 * len(pairs)
    fig, grid = plt.subplots(
        n_rows, len(cols), figsize=(3.8 * len(cols), 2.8 * n_rows), squeeze=False
    )
    full = np.zeros(len(res.table), dtype=bool)
    for i, (solver, weights) in enumerate(pairs):
        pair = (st["solver"] == solver) & (st["weights"] == weights)
        for j, (title, o) in enumerate(cols):
            here = pair & np.isclose(st["uav_offset"], o)
            curves: list[tuple[str, Any]] = []
            fx = st[here & (st["selector"] == "fixed")]
            if not fx.empty:
                mse = fx.groupby("n_fixed")["rmse"].apply(lambda s: float(np.nanmean(s**2)))
                if np.isfinite(mse).any():
                    n = int(mse.idxmin())
                    m = here & (st["selector"] == "fixed") & (st["n_fixed"] == n)
                    curves.append((f"{_BEST} = {n}", m))
            for sel in order:
                curves.append((sel, here & (st["selector"] == sel)))
            for k, axis in enumerate(("h", "v")):
                ax = grid[2 * i + k][j]
                for name, m in curves:
                    mask = full.copy()
                    mask[st.index[m.to_numpy()]] = True
                    if not mask.any():
                        continue
                    is_best = name.startswith(_BEST)
                    c = _colour(_BEST if is_best else name, order)
                    lab = name if is_best else _label(name)
                    draw_cdf(ax, res, mask, axis=axis, color=c, lw=1.2,
                             ls="--" if is_best else "-", label=lab)  # fmt: skip
                cdf_axes(ax)
                what = "horizontal" if axis == "h" else "vertical"
                ax.set_title(f"{title}: uav_offset = {o:g}, {solver}/{weights}", fontsize=8)
                ax.set_xlabel(f"{what} error [m]", fontsize=8)
                if j == 0:
                    ax.set_ylabel("fraction of trials [-]", fontsize=8)
                if j == len(cols) - 1:
                    ax.legend(fontsize=6, loc="lower right")
    title = (
        f"{exp}: error CDFs at the centre, the edge and outside (pooled over the other "
        "sweep axes; dotted: 90 %)"
    )
    return _finish(fig, out, f"edge_error_cdf_{exp}", title, top=0.6, hspace=0.85)


_applies = edge_results.has_offset_sweep
register_run_figure("edge_error_vs_offset", _applies)(plot_error_vs_offset)
register_run_figure("edge_azimuth_gap", _applies)(plot_azimuth_gap)
register_run_figure("edge_deployment", _applies)(plot_deployment)
register_run_figure("edge_error_cdf", _applies)(plot_error_cdf_edge)
