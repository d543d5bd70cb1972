"""The NLOS bias study's numbers: bias levels, solvers under bias, claim C4 per bias level.

An NLOS link's pseudo-range carries an exponential excess range of mean
``measurement.nlos_bias_mean`` (0 is the paper's model). A run of the study
(``configs/nlos.toml``) sweeps that mean next to the paper's setup-2 grid and compares the
robust solvers with gauss_newton, Algorithm 1 with the empirical N at each bias level
(the paper's claim C4, :mod:`hexloc.results.claims`), and the NLOS-aware ``alg1_los``
with Algorithm 1 at the same N.

Importing this module (the package does) registers the row columns whose group means the
summary reports: ``n_nlos`` (selected links not in line of sight), ``n_excluded`` (nodes a
robust solver down-weighted or excluded; null, so no mean, for solvers that do neither)
and the sweep axis ``measurement_nlos_bias_mean`` (constant within a group: its "mean"
is the group's bias level, which lets figure predicates see a bias sweep).

Every function here takes a :class:`~hexloc.results.RunResults` and returns tables; the
figures are drawn by :mod:`hexloc.render.figures_nlos`, the report section written by
:mod:`hexloc.render.markdown_nlos`.

"p90" below is the mean over the pooled sweep points of each point's exact 90th
percentile of the 3-D error (percentiles do not pool like moments); the RMSE is pooled
over the trials of those points.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from hexloc.results import claims as _claims
from hexloc.results import stats
from hexloc.results.schema import register_mean_column

if TYPE_CHECKING:
    from hexloc.results.claims import Claim
    from hexloc.results.streaming import RunResults

__all__ = [
    "BIAS",
    "BIAS_COLUMN",
    "C4AtBias",
    "alg1_los_vs_alg1",
    "c4_by_bias",
    "group_bias",
    "has_bias_sweep",
    "solvers_vs_bias",
    "with_bias",
]

#: Name of the bias level in the tables of this module. [m]
BIAS = "nlos_bias_mean"
#: The sweep axis as a row column (``measurement.nlos_bias_mean``).
BIAS_COLUMN = "measurement_nlos_bias_mean"

register_mean_column("n_nlos")
register_mean_column("n_excluded")
register_mean_column(BIAS_COLUMN)


def has_bias_sweep(se: pd.DataFrame) -> bool:
    """Whether the group statistics ``se`` (one experiment's) span several bias levels."""
    col = f"mean_{BIAS_COLUMN}"
    return col in se.columns and se[col].dropna().nunique() > 1


def group_bias(res: RunResults) -> np.ndarray:
    """The NLOS bias level of every group of ``res.table``, from the run's config (a swept
    value, an experiment's scenario value or the run's default). [m], [G]"""
    from hexloc.config import sweep_points

    level = {}
    for e in res.config.experiments:
        for p in sweep_points(res.config, e):
            level[(e.name, p.index)] = float(p.scenario.measurement.nlos_bias_mean)
    t = res.table
    return np.array(
        [level.get((e, int(p)), np.nan) for e, p in zip(t["experiment"], t["point"], strict=True)]
    )


def with_bias(res: RunResults) -> pd.DataFrame:
    """``res.stats()`` with the column :data:`BIAS`."""
    st = res.stats()
    st[BIAS] = group_bias(res)
    return st


def _pooled(res: RunResults, mask: np.ndarray, keys: list[str]) -> pd.DataFrame:
    """RMSE (pooled moments), mean per-point p90, the failed trials and the trial-weighted
    means of the NLOS columns per group of ``keys`` over the groups in ``mask``."""
    st = with_bias(res)[mask]
    m = res.moments[mask].copy()
    m[BIAS] = st[BIAS].to_numpy()
    out = stats.pool(m, keys)
    g = st.groupby(keys, sort=True, dropna=False)
    out = out.merge(g["p90"].mean().rename("p90").reset_index(), on=keys, how="left")
    out = out.merge(g["p95_h"].mean().rename("p95_h").reset_index(), on=keys, how="left")
    for name in ("mean_n_nlos", "mean_n_excluded"):
        if name in st.columns:
            w = st["trials"].to_numpy(dtype=float)
            v = st[name].to_numpy(dtype=float)
            ok = np.isfinite(v)
            tmp = st[keys].copy()
            tmp["_wv"] = np.where(ok, v * w, 0.0)
            tmp["_w"] = np.where(ok, w, 0.0)
            s = tmp.groupby(keys, sort=True, dropna=False)[["_wv", "_w"]].sum().reset_index()
            with np.errstate(invalid="ignore", divide="ignore"):
                s[name] = np.where(s["_w"] > 0, s["_wv"] / s["_w"], np.nan)
            out = out.merge(s[[*keys, name]], on=keys, how="left")
        else:
            out[name] = np.nan
    return out


def solvers_vs_bias(
    res: RunResults,
    experiment: str,
    *,
    by: tuple[str, ...] = (),
) -> pd.DataFrame:
    """Per bias level, selector (and fixed N) and solver/weights of one experiment, pooled
    over its other sweep axes except ``by`` (e.g. ``("delta_los",)``): ``rmse`` with its
    interval, ``p90`` (mean per-point p90) [m], ``failed``, ``converged``, ``mean_n``,
    ``mean_n_nlos`` and ``mean_n_excluded``."""
    mask = (res.table["experiment"] == experiment).to_numpy()
    keys = [BIAS, *by, "selector", "n_fixed", "solver", "weights"]
    return _pooled(res, mask, keys)


def alg1_los_vs_alg1(res: RunResults, experiment: str) -> pd.DataFrame:
    """``alg1_los`` against ``alg1`` (the same N) per bias level and solver/weights, pooled
    over the experiment's other sweep axes: for each, ``rmse``, ``p90`` [m], ``mean_n``
    and ``mean_n_nlos``, and the ratios ``rmse_ratio`` and ``p90_ratio`` (alg1_los over
    alg1)."""
    t = solvers_vs_bias(res, experiment)
    keys = [BIAS, "solver", "weights"]
    cols = ["rmse", "p90", "mean_n", "mean_n_nlos", "failed"]
    a = t[t["selector"] == "alg1"][[*keys, *cols]]
    b = t[t["selector"] == "alg1_los"][[*keys, *cols]]
    out = a.merge(b, on=keys, suffixes=("_alg1", "_alg1_los"))
    out["rmse_ratio"] = out["rmse_alg1_los"] / out["rmse_alg1"]
    out["p90_ratio"] = out["p90_alg1_los"] / out["p90_alg1"]
    return out


@dataclass(frozen=True)
class C4AtBias:
    """The paper's claim C4 evaluated in one experiment (one bias level) for one solver.

    Attributes
    ----------
    bias : float
        NLOS bias level. [m]
    experiment, source : str
        The experiment with ``empirical`` and ``alg1`` groups, and the empirical N's
        source experiment.
    solver, weights : str
    claim : Claim
        C4 (:func:`hexloc.results.claims.compute_claims`): at the lowest delta_los,
        Algorithm 1 below the empirical N at every (h, R); its evidence holds the
        per-(h, R) margins and the wins per delta_los.
    """

    bias: float
    experiment: str
    source: str
    solver: str
    weights: str
    claim: Claim


def c4_by_bias(res: RunResults) -> list[C4AtBias]:
    """Claim C4 for every experiment with ``empirical`` and ``alg1`` selectors at a single
    bias level, and each of its solvers, sorted by bias then solver."""
    bias = group_bias(res)
    t = res.table
    out = []
    for e in res.config.experiments:
        names = {s.name for s in e.selectors}
        emp = [s for s in e.selectors if s.name == "empirical" and s.source is not None]
        if "alg1" not in names or not emp:
            continue
        levels = np.unique(bias[(t["experiment"] == e.name).to_numpy()])
        levels = levels[np.isfinite(levels)]
        if levels.size != 1:
            continue
        for sv in e.solvers:
            measurements = t.loc[t["experiment"] == e.name, "measurement"].unique()
            for meas in measurements:
                found = _claims.compute_claims(
                    res.moments,
                    solver=sv.method,
                    weights=sv.weights,
                    measurement=str(meas),
                    setup1=emp[0].source,
                    setup2=e.name,
                )
                c4 = next(c for c in found if c.id == "C4")
                out.append(
                    C4AtBias(float(levels[0]), e.name, emp[0].source, sv.method, sv.weights, c4)
                )
    return sorted(out, key=lambda c: (c.bias, c.solver, c.weights, c.experiment))
