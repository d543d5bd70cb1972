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

The RMSE figures are drawn in :mod:`hexloc.render.figures_rmse`, the distributions in
:mod:`hexloc.render.figures_dist`; this module registers them and plans what a run draws.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from hexloc._registry import Registry
from hexloc.render._run_common import _data, _FigData
from hexloc.render.figures_dist import (
    _plot_alg1_n,
    _plot_error_cdf,
    box_stats,
    cdf_axes,
    draw_cdf,
    mixture_cdf,
    n_used_counts,
)
from hexloc.render.figures_rmse import _plot_error_vs_delta, _plot_error_vs_n, _plot_rmse_vs_crlb
from hexloc.results import RunResults

__all__ = [
    "DEFAULT_FIGURE_COST",
    "RUN_FIGURES",
    "box_stats",
    "cdf_axes",
    "draw_cdf",
    "mixture_cdf",
    "n_used_counts",
    "plan_run_figures",
    "register_run_figure",
]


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
