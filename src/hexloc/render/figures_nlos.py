"""Figures and the report section of the NLOS bias study (:mod:`hexloc.results.nlos`).

Per experiment that sweeps ``measurement.nlos_bias_mean`` over several levels:

* ``nlos_vs_bias_<exp>``: RMSE (top, log scale) and p90 (bottom) of the 3-D error versus the bias
  level, a column per selector (fixed N labelled with its N), a line per solver/weights,
  pooled over the experiment's other sweep axes;
* ``nlos_vs_delta_los_<exp>``: with a delta_los sweep too, RMSE and p90 versus delta_los
  for Algorithm 1 (or the first dynamic selector), a column per bias level, a line per
  solver/weights, pooled over h and R.

p90 is the mean over the pooled sweep points of each point's 90th percentile.

The study's report section is :func:`hexloc.render.markdown_nlos.nlos_section` (text
only, so that a report without figures loads no plotting library); importing this module
registers it too.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import pandas as pd

from hexloc.render._style import fit, save, styled
from hexloc.render.figures_run import register_run_figure
from hexloc.render.markdown_nlos import nlos_section
from hexloc.results import RunResults
from hexloc.results import nlos as _nlos

__all__ = ["nlos_section", "plot_nlos_vs_bias", "plot_nlos_vs_delta"]

_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")


def _label(sel: str, n_fixed: Any) -> str:
    return f"fixed N = {int(n_fixed)}" if sel == "fixed" else sel


def _solver_colour(pairs: list[tuple[str, str]]) -> dict[tuple[str, str], str]:
    return {p: _COLOURS[i % len(_COLOURS)] for i, p in enumerate(pairs)}


def _column(
    axs: Any,
    t: pd.DataFrame,
    pairs: list[tuple[str, str]],
    colour: dict[tuple[str, str], str],
    x_col: str,
    title: str,
    x_label: str,
) -> None:
    """One column of a study figure: RMSE with its 95 % band (top, log scale) and p90
    (bottom) versus ``x_col``, a line per solver/weights pair."""
    for pair in pairs:
        g = t[(t["solver"] == pair[0]) & (t["weights"] == pair[1])].sort_values(x_col)
        x = g[x_col].to_numpy(dtype=float)
        c = colour[pair]
        axs[0].plot(x, g["rmse"], marker="o", ms=3, color=c, label=f"{pair[0]}/{pair[1]}")
        axs[0].fill_between(x, g["rmse_lo"], g["rmse_hi"], color=c, alpha=0.15, lw=0)
        axs[1].plot(x, g["p90"], marker="o", ms=3, color=c)
    axs[0].set_title(title)
    axs[1].set_xlabel(x_label)
    axs[0].set_yscale("log")  # a diverging solver must not flatten the others
    for ax in axs:
        ax.grid(alpha=0.3)


def _labels(axs: Any) -> None:
    axs[0][0].set_ylabel("RMSE of the 3-D error [m]")
    axs[1][0].set_ylabel("p90 of the 3-D error [m]")
    axs[0][-1].legend(fontsize=7, loc="upper left")


@styled
def plot_nlos_vs_bias(res: RunResults, exp: str, out: Path) -> list[Path]:
    """RMSE and p90 versus the NLOS bias level per selector and solver (see module)."""
    t = _nlos.solvers_vs_bias(res, exp)
    if t.empty:
        return []
    sels = list(dict.fromkeys(zip(t["selector"], t["n_fixed"], strict=True)))
    pairs = list(dict.fromkeys(zip(t["solver"], t["weights"], strict=True)))
    colour = _solver_colour(pairs)
    fig, axs = plt.subplots(2, len(sels), figsize=(3.2 * len(sels) + 0.9, 6.0), squeeze=False)
    for j, (sel, nf) in enumerate(sels):
        ts = t[(t["selector"] == sel) & (t["n_fixed"] == nf)]
        _column(axs[:, j], ts, pairs, colour, _nlos.BIAS, _label(sel, nf), "NLOS bias mean [m]")
    _labels(axs)
    fig.suptitle(
        f"{exp}: error versus NLOS bias, pooled over the other sweep axes (bands: 95 % CI)",
        fontsize=10,
    )
    fit(fig)
    return save(fig, out, f"nlos_vs_bias_{exp}", tight=False)


@styled
def plot_nlos_vs_delta(res: RunResults, exp: str, out: Path) -> list[Path]:
    """RMSE and p90 versus delta_los per bias level and solver, for Algorithm 1."""
    t = _nlos.solvers_vs_bias(res, exp, by=("delta_los",))
    dyn = [s for s in dict.fromkeys(t["selector"]) if s != "fixed"]
    if t.empty or not dyn or t["delta_los"].nunique() < 2:
        return []
    sel = "alg1" if "alg1" in dyn else dyn[0]
    t = t[t["selector"] == sel]
    levels = sorted(t[_nlos.BIAS].unique())
    pairs = list(dict.fromkeys(zip(t["solver"], t["weights"], strict=True)))
    colour = _solver_colour(pairs)
    fig, axs = plt.subplots(
        2, len(levels), figsize=(3.0 * len(levels) + 0.9, 6.0), squeeze=False, sharey="row"
    )
    for j, b in enumerate(levels):
        tb = t[t[_nlos.BIAS] == b]
        _column(
            axs[:, j], tb, pairs, colour, "delta_los", f"NLOS bias mean {b:g} m",
            "LOS-probability modification ΔLOS [-]",
        )  # fmt: skip
    _labels(axs)
    fig.suptitle(
        f"{exp}: {sel} under LOS modification and NLOS bias, pooled over h and R", fontsize=10
    )
    fit(fig)
    return save(fig, out, f"nlos_vs_delta_los_{exp}", tight=False)


def _has_bias_and_delta(se: pd.DataFrame) -> bool:
    return _nlos.has_bias_sweep(se) and se["delta_los"].nunique() > 1


register_run_figure("nlos_vs_bias", _nlos.has_bias_sweep)(plot_nlos_vs_bias)
register_run_figure("nlos_vs_delta_los", _has_bias_and_delta)(plot_nlos_vs_delta)
