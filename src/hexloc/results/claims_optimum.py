"""The optimum in N under each weighting, beside the CRLB at the same N."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from hexloc.results import stats
from hexloc.results.claim_types import _at_zero, _f

__all__ = ["Optimum", "WeightingBest", "optimum_under_weighting"]


@dataclass(frozen=True)
class WeightingBest:
    """One solver/weights: its best fixed N and the CRLB there. [m]"""

    solver: str
    weights: str
    best_n: int
    rmse_best: float | None
    crlb_at_best_n: float | None
    interior: bool
    ratio_at_n_max: float | None
    ratio_at_n_min: float | None

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass(frozen=True)
class Optimum:
    """Per (experiment, measurement, h, R): the CRLB over N and each weighting's best N."""

    experiment: str
    measurement: str
    h_uav: float
    spacing: float
    n_range: tuple[int, int]
    crlb_n_min: float | None
    crlb_n_max: float | None
    crlb_argmin_n: int
    crlb_monotone: bool
    best: tuple[WeightingBest, ...]

    def to_dict(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d["n_range"] = list(self.n_range)
        d["best"] = [b.to_dict() for b in self.best]
        return d


def optimum_under_weighting(moments: pd.DataFrame) -> list[Optimum]:
    """Best fixed N per solver/weights and the CRLB at the same N, per (experiment,
    measurement, h, R), at delta_los = 0.

    The stored ``crlb_3d`` is sqrt(trace CRLB) with the model's own std (a bound for any
    unbiased estimator, weighted or not); if it falls monotonically in N while the
    equal-weights RMSE has an interior minimum, the optimum is a property of unweighted
    estimation, not of the information in the measurements. ``crlb_monotone``: the CRLB RMS
    never rises by more than its own 95 % interval from one N to the next.
    """
    fx = _at_zero(moments[moments["selector"] == "fixed"])
    if fx.empty:
        return []
    keys = ["experiment", "measurement", "h_uav", "spacing", "solver", "weights", "n_fixed"]
    st = stats.pool(fx, keys)
    out = []
    for (exp, m, h, r), g in st.groupby(["experiment", "measurement", "h_uav", "spacing"]):
        first = g[(g["solver"] == g["solver"].iloc[0]) & (g["weights"] == g["weights"].iloc[0])]
        first = first.sort_values("n_fixed")
        ns = first["n_fixed"].to_numpy(dtype=int)
        crlb = first["crlb_rms"].to_numpy()
        half = (first["crlb_hi"] - first["crlb_lo"]).to_numpy() / 2
        rises = np.diff(crlb) > np.sqrt(half[1:] ** 2 + half[:-1] ** 2)
        best = []
        groups = sorted(g.groupby(["solver", "weights"]), key=lambda t: t[0] != ("gd", "equal"))
        for (s, w), gg in groups:
            gg = gg[np.isfinite(gg["rmse"])]
            if gg.empty:
                continue
            b = gg.loc[gg["rmse"].idxmin()]
            nb = int(b["n_fixed"])
            c_at = first.loc[first["n_fixed"] == nb, "crlb_rms"]
            top = gg.loc[gg["n_fixed"].idxmax()]
            best.append(
                WeightingBest(
                    solver=s,
                    weights=w,
                    best_n=nb,
                    rmse_best=_f(b["rmse"]),
                    crlb_at_best_n=_f(c_at.iloc[0]) if len(c_at) else None,
                    interior=bool(ns[0] < nb < ns[-1]),
                    ratio_at_n_max=_f(top["ratio"]),
                    ratio_at_n_min=_f(gg.loc[gg["n_fixed"].idxmin(), "ratio"]),
                )
            )
        out.append(
            Optimum(
                experiment=str(exp),
                measurement=str(m),
                h_uav=float(h),
                spacing=float(r),
                n_range=(int(ns[0]), int(ns[-1])),
                crlb_n_min=_f(crlb[0]),
                crlb_n_max=_f(crlb[-1]),
                crlb_argmin_n=int(ns[np.nanargmin(crlb)]),
                crlb_monotone=bool(not rises.any()),
                best=tuple(best),
            )
        )
    return out
