"""The optimum in N under each weighting, beside the CRLB at the same N."""

from __future__ import annotations

import math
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
    # Plain lists and row numbers instead of a frame per (h, R) and per solver/weights: st
    # is sorted by ``keys``, so each (experiment, measurement, h, R) and each solver/weights
    # in it are runs of rows in that order, N rising (as groupby and sort_values gave them).
    col = {c: st[c].tolist() for c in (*keys, "rmse", "ratio", "crlb_rms", "crlb_lo", "crlb_hi")}
    groups: dict[tuple, list[int]] = {}
    for i, k in enumerate(zip(*(col[c] for c in keys[:4]), strict=True)):
        if not any(pd.isna(v) for v in k):  # groupby leaves a null key out
            groups.setdefault(k, []).append(i)
    n_of, rmse = col["n_fixed"], col["rmse"]
    out = []
    for (exp, m, h, r), rows in groups.items():
        s0, w0 = col["solver"][rows[0]], col["weights"][rows[0]]
        first = [i for i in rows if col["solver"][i] == s0 and col["weights"][i] == w0]
        ns = np.array([n_of[i] for i in first], dtype=int)
        crlb = np.array([col["crlb_rms"][i] for i in first], dtype=float)
        hi = np.array([col["crlb_hi"][i] for i in first], dtype=float)
        half = (hi - np.array([col["crlb_lo"][i] for i in first], dtype=float)) / 2
        rises = np.diff(crlb) > np.sqrt(half[1:] ** 2 + half[:-1] ** 2)
        by_sw: dict[tuple, list[int]] = {}
        for i in rows:
            sw = (col["solver"][i], col["weights"][i])
            if not any(pd.isna(v) for v in sw):
                by_sw.setdefault(sw, []).append(i)
        best = []
        for (s, w), sw_rows in sorted(by_sw.items(), key=lambda t: t[0] != ("gd", "equal")):
            ok = [i for i in sw_rows if math.isfinite(rmse[i])]
            if not ok:
                continue
            # min and max keep the first of equal values, as idxmin and idxmax do.
            b = min(ok, key=lambda i: rmse[i])
            nb = int(n_of[b])
            c_at = [col["crlb_rms"][i] for i in first if n_of[i] == nb]
            best.append(
                WeightingBest(
                    solver=s,
                    weights=w,
                    best_n=nb,
                    rmse_best=_f(rmse[b]),
                    crlb_at_best_n=_f(c_at[0]) if c_at else None,
                    interior=bool(ns[0] < nb < ns[-1]),
                    ratio_at_n_max=_f(col["ratio"][max(ok, key=lambda i: n_of[i])]),
                    ratio_at_n_min=_f(col["ratio"][min(ok, key=lambda i: n_of[i])]),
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
