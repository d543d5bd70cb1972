"""The reproduction report: the paper's claims C1-C4, their robustness, and ``report.md``.

The claims (SPEC section 7, issue 6) are evaluated on a run's own per-trial rows:

C1
    The best fixed N is not the same for every (h, R), and for at least one (h, R) it lies
    strictly inside the fixed-N range (3..20).
C2
    For every R, the best fixed-N RMSE at h = 30 m is below that at h = 20 m.
C3
    For every (h, R) other than (30 m, 60 m), Algorithm 1's RMSE is at most that of fixed
    N = 20 and its mean N is below 20.
C4
    At the lowest delta_los of setup 2, Algorithm 1's RMSE is below the empirical N's for
    every (h, R).

Statistics
----------
The error measure is the RMSE of ``error_3d`` over the trials of a group whose error is
finite. A trial whose solver returned no finite estimate (NaN or inf error) is left out of
the RMSE and counted (``nonfinite`` in every evidence record); a trial that did not meet its
solver's stopping rule but returned a finite estimate (``converged`` False) is kept as it
is, because that estimate is what the UAV would use; those are counted too
(``not_converged``). The 95 % confidence interval of an RMSE is the delta-method interval:
the normal-approximation interval of the mean squared error, ``MSE +- 1.96 s/sqrt(n)``, mapped
through the square root (lower end clipped at 0). The same is used for the CRLB's RMS, and for
the ratio RMSE / RMS(CRLB) the delta method on ``log`` of the ratio of the two paired means.

Verdicts compare point estimates, as the paper does; the evidence carries the intervals so a
reader sees when a verdict rests on a difference inside the Monte-Carlo noise. Nothing here
is tuned: the thresholds are the claims' own words.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from hexloc.experiment.runner import GROUP_COLUMNS

__all__ = [
    "CLAIM_STATEMENTS",
    "compute_claims",
    "optimum_under_weighting",
    "rmse_summary",
    "robustness",
    "write_report",
]

Z95 = 1.959963984540054

CLAIM_STATEMENTS = {
    "C1": (
        "The best fixed N is not the same for every (h, R), and for at least one (h, R) it "
        "lies strictly inside the fixed-N range."
    ),
    "C2": "For every R, the best fixed-N RMSE at h = 30 m is below that at h = 20 m.",
    "C3": (
        "For every (h, R) other than (30 m, 60 m), Algorithm 1's RMSE is at most that of "
        "fixed N = 20 and its mean N is below 20."
    ),
    "C4": (
        "At the lowest delta_los of setup 2, Algorithm 1's RMSE is below the empirical N's "
        "for every (h, R)."
    ),
}

ROW_COLUMNS = [
    *GROUP_COLUMNS,
    "trial",
    "n_used",
    "error_3d",
    "converged",
    "crlb_3d",
]

_EXCLUDED_C3 = (30.0, 60.0)


# -- statistics ------------------------------------------------------------------------


def rmse_summary(rows: pd.DataFrame, keys: Sequence[str]) -> pd.DataFrame:
    """RMSE of ``error_3d`` with a 95 % confidence interval, per group of ``keys``.

    Parameters
    ----------
    rows : DataFrame
        Per-trial rows with at least ``error_3d`` and ``keys``; optional ``crlb_3d``,
        ``n_used`` and ``converged``.
    keys : sequence of str
        Grouping columns. A null ``n_fixed`` (dynamic selectors) is kept as a group.

    Returns
    -------
    DataFrame
        One row per group: ``keys``, ``trials``, ``nonfinite`` (trials with a NaN/inf
        error, left out), ``not_converged``, ``rmse``, ``rmse_lo``, ``rmse_hi`` [m],
        ``mean_n``, and when ``crlb_3d`` is present ``crlb_rms``, ``crlb_lo``, ``crlb_hi``
        [m] (sqrt of the mean squared sqrt-trace CRLB) and ``ratio``, ``ratio_lo``,
        ``ratio_hi`` (RMSE / RMS CRLB over trials where both are finite). Intervals: see
        the module docstring (delta method).
    """
    keys = list(keys)
    cols = ["trials", "nonfinite", "not_converged", "rmse", "rmse_lo", "rmse_hi", "mean_n"]
    if rows.empty:
        return pd.DataFrame(columns=[*keys, *cols])
    df = rows[keys].copy()
    filled = [k for k in keys if df[k].isna().any()]
    for k in filled:
        df[k] = df[k].fillna(-1)
    e = rows["error_3d"].to_numpy(dtype=float)
    ok = np.isfinite(e)
    se = np.where(ok, e, 0.0) ** 2
    df["_ok"] = ok.astype(float)
    df["_se"] = se
    df["_se2"] = se**2
    df["_nc"] = (
        (~rows["converged"].to_numpy(dtype=bool) & ok).astype(float) if "converged" in rows else 0.0
    )
    df["_n"] = rows["n_used"].to_numpy(dtype=float) if "n_used" in rows else np.nan
    has_crlb = "crlb_3d" in rows
    if has_crlb:
        c = rows["crlb_3d"].to_numpy(dtype=float)
        both = ok & np.isfinite(c)
        c2 = np.where(np.isfinite(c), c, 0.0) ** 2
        df["_cok"] = np.isfinite(c).astype(float)
        df["_c2"] = c2
        df["_c4"] = c2**2
        df["_b"] = both.astype(float)
        df["_bse"] = np.where(both, se, 0.0)
        df["_bc2"] = np.where(both, c2, 0.0)
        df["_bse2"] = np.where(both, se**2, 0.0)
        df["_bc4"] = np.where(both, c2**2, 0.0)
        df["_bx"] = np.where(both, se * c2, 0.0)
    g = df.groupby(keys, sort=True)
    s = g.sum(numeric_only=True)
    out = pd.DataFrame(index=s.index)
    out["trials"] = g.size()
    n = s["_ok"]
    out["nonfinite"] = (out["trials"] - n).astype(int)
    out["not_converged"] = s["_nc"].astype(int)
    mse, half = _mean_half(s["_se"], s["_se2"], n)
    out["rmse"] = np.sqrt(mse)
    out["rmse_lo"] = np.sqrt(np.clip(mse - half, 0.0, None))
    out["rmse_hi"] = np.sqrt(mse + half)
    out["mean_n"] = g["_n"].mean()
    if has_crlb:
        mc, hc = _mean_half(s["_c2"], s["_c4"], s["_cok"])
        out["crlb_rms"] = np.sqrt(mc)
        out["crlb_lo"] = np.sqrt(np.clip(mc - hc, 0.0, None))
        out["crlb_hi"] = np.sqrt(mc + hc)
        nb = s["_b"].to_numpy()
        with np.errstate(divide="ignore", invalid="ignore"):
            a = s["_bse"].to_numpy() / nb
            b = s["_bc2"].to_numpy() / nb
            va = s["_bse2"].to_numpy() / nb - a**2
            vb = s["_bc4"].to_numpy() / nb - b**2
            cab = s["_bx"].to_numpy() / nb - a * b
            ratio = np.sqrt(a / b)
            var_log = 0.25 * (va / a**2 + vb / b**2 - 2.0 * cab / (a * b)) / nb
            hl = Z95 * np.sqrt(np.clip(var_log, 0.0, None))
        out["ratio"] = ratio
        out["ratio_lo"] = ratio * np.exp(-hl)
        out["ratio_hi"] = ratio * np.exp(hl)
    out = out.reset_index()
    for k in filled:
        out[k] = out[k].where(out[k] != -1, np.nan)
    return out


def _mean_half(s1: pd.Series, s2: pd.Series, n: pd.Series) -> tuple[np.ndarray, np.ndarray]:
    """Mean and 95 % half-width of a mean from sums of x and x^2 over n samples."""
    s1, s2, n = s1.to_numpy(), s2.to_numpy(), n.to_numpy()
    with np.errstate(divide="ignore", invalid="ignore"):
        m = np.where(n > 0, s1 / n, np.nan)
        var = np.where(n > 1, (s2 - n * m**2) / (n - 1), np.nan)
        half = Z95 * np.sqrt(np.clip(var, 0.0, None) / n)
    return m, half


# -- claims ----------------------------------------------------------------------------


def _f(x: Any, nd: int = 4) -> float | None:
    """A JSON-friendly rounded float (None for NaN)."""
    if x is None:
        return None
    x = float(x)
    return round(x, nd) if math.isfinite(x) else None


def _noise(a_lo: Any, a_hi: Any, b_lo: Any, b_hi: Any) -> float | None:
    """95 % half-width of a difference of two RMSEs, treating them as independent (the
    compared results are paired, so this overstates the noise: a conservative yardstick)."""
    try:
        return _f(math.hypot((a_hi - a_lo) / 2, (b_hi - b_lo) / 2))
    except TypeError:
        return None


def _not_evaluated(cid: str, why: str) -> dict[str, Any]:
    return {
        "id": cid,
        "statement": CLAIM_STATEMENTS[cid],
        "supported": False,
        "evidence": {"evaluated": False, "summary": f"not evaluated: {why}"},
    }


def _counts(df: pd.DataFrame) -> dict[str, int]:
    return {
        "trials": int(df["trials"].sum()),
        "nonfinite": int(df["nonfinite"].sum()),
        "not_converged": int(df["not_converged"].sum()),
    }


def _at_zero(df: pd.DataFrame) -> pd.DataFrame:
    if "delta_los" not in df:
        return df
    return df[np.isclose(df["delta_los"].astype(float), 0.0)]


def compute_claims(
    rows: pd.DataFrame,
    *,
    solver: str = "gd",
    weights: str = "equal",
    measurement: str = "crb",
    setup1: str = "setup1",
    setup2: str | None = "setup2",
) -> list[dict[str, Any]]:
    """The paper's claims C1-C4 evaluated on per-trial rows.

    Parameters
    ----------
    rows : DataFrame
        Per-trial rows (the columns of :data:`ROW_COLUMNS`; ``crlb_3d``, ``converged`` and
        ``point`` optional).
    solver, weights, measurement : str
        Which solver, weighting and measurement model the claims are evaluated for (the
        paper's: ``gd``, ``equal``, ``crb``).
    setup1 : str
        Experiment with the fixed-N and ``alg1`` rows at delta_los = 0 (C1-C3).
    setup2 : str or None
        Experiment with the ``empirical`` and ``alg1`` rows over delta_los (C4).

    Returns
    -------
    list of dict
        ``[{id, statement, supported, evidence}]`` for C1..C4. ``evidence`` holds the
        numbers per (h, R) [m], the worst margin, the counts of trials (``trials``,
        ``nonfinite`` left out of the RMSE, ``not_converged`` kept), ``evaluated`` (False
        when the rows do not hold what the claim needs; then ``supported`` is False and the
        claim must be read as *not evaluated*) and a one-line ``summary`` that says plainly
        whether and by how much the claim holds or fails.

    Notes
    -----
    RMSE is over trials with a finite error, see the module docstring. The best fixed N of
    an (h, R) is the N with the lowest RMSE; "N = 20" in C3 is the largest fixed N in the
    rows (20 in the paper's runs), and "strictly inside" in C1 means strictly between the
    smallest and the largest fixed N present.
    """
    sel = rows
    for col, val in (("solver", solver), ("weights", weights), ("measurement", measurement)):
        if col in sel:
            sel = sel[sel[col] == val]
    s1 = _at_zero(sel[sel["experiment"] == setup1])
    keys = ["h_uav", "spacing", "selector", "n_fixed"]
    stats1 = rmse_summary(s1, keys)
    fixed = stats1[stats1["selector"] == "fixed"]
    claims = [
        _c1(fixed),
        _c2(fixed),
        _c3(stats1),
    ]
    if setup2 is None:
        claims.append(
            _not_evaluated(
                "C4",
                f"no setup-2 rows (empirical N under a delta_los sweep) for {measurement}",
            )
        )
    else:
        s2 = sel[sel["experiment"] == setup2]
        claims.append(_c4(s2, setup2))
    what = f"{solver}/{weights}, {measurement}"
    for c in claims:
        c["evidence"]["variant"] = what
    return claims


def _best_fixed(fixed: pd.DataFrame) -> pd.DataFrame:
    ok = fixed[np.isfinite(fixed["rmse"])]
    idx = ok.groupby(["h_uav", "spacing"])["rmse"].idxmin()
    return ok.loc[idx].sort_values(["h_uav", "spacing"])


def _c1(fixed: pd.DataFrame) -> dict[str, Any]:
    if fixed.empty:
        return _not_evaluated("C1", "no fixed-N rows at delta_los = 0")
    n_lo, n_hi = int(fixed["n_fixed"].min()), int(fixed["n_fixed"].max())
    if n_hi - n_lo < 2:
        return _not_evaluated("C1", f"fixed N only {n_lo}..{n_hi}: no interior N")
    best = _best_fixed(fixed)
    per = []
    for b in best.itertuples():
        here = fixed[(fixed["h_uav"] == b.h_uav) & (fixed["spacing"] == b.spacing)]
        at_hi = here[here["n_fixed"] == n_hi]
        r_hi = float(at_hi["rmse"].iloc[0]) if len(at_hi) else math.nan
        noise = (
            _noise(b.rmse_lo, b.rmse_hi, at_hi["rmse_lo"].iloc[0], at_hi["rmse_hi"].iloc[0])
            if len(at_hi)
            else None
        )
        per.append(
            {
                "h_uav": float(b.h_uav),
                "spacing": float(b.spacing),
                "best_n": int(b.n_fixed),
                "rmse_best": _f(b.rmse),
                "rmse_best_ci": [_f(b.rmse_lo), _f(b.rmse_hi)],
                f"rmse_n{n_hi}": _f(r_hi),
                f"gain_vs_n{n_hi}": _f(r_hi - b.rmse),
                "noise": noise,
                "interior": bool(n_lo < b.n_fixed < n_hi),
            }
        )
    best_ns = sorted({p["best_n"] for p in per})
    interior = [p for p in per if p["interior"]]
    differs = len(best_ns) > 1
    ok = differs and bool(interior)
    listed = ", ".join(f"{_hr(p)} N={p['best_n']}" for p in per)
    parts = [f"best fixed N per (h, R): {listed}"]
    if not differs:
        parts.append(f"the same N = {best_ns[0]} everywhere")
    if not interior:
        parts.append(f"no best N strictly inside {n_lo}..{n_hi}")
    else:
        g = max(interior, key=lambda p: p[f"gain_vs_n{n_hi}"] or 0.0)
        parts.append(
            f"{len(interior)} of {len(per)} interior; largest gain over N = {n_hi}: "
            f"{g[f'gain_vs_n{n_hi}']:.3f} m at {_hr(g)}"
        )
    return {
        "id": "C1",
        "statement": CLAIM_STATEMENTS["C1"],
        "supported": ok,
        "evidence": {
            "evaluated": True,
            "summary": ("supported: " if ok else "not supported: ") + "; ".join(parts),
            "n_range": [n_lo, n_hi],
            "distinct_best_n": best_ns,
            "n_interior": len(interior),
            "resolved": any(
                (p[f"gain_vs_n{n_hi}"] or 0.0) > (p["noise"] or math.inf) for p in interior
            ),
            "per_config": per,
            **_counts(fixed),
        },
    }


def _hr(p: dict[str, Any]) -> str:
    return f"(h={p['h_uav']:g}, R={p['spacing']:g})"


def _c2(fixed: pd.DataFrame) -> dict[str, Any]:
    if fixed.empty:
        return _not_evaluated("C2", "no fixed-N rows at delta_los = 0")
    best = _best_fixed(fixed)
    hs = sorted(best["h_uav"].unique())
    lo, hi = (20.0, 30.0) if {20.0, 30.0} <= set(hs) else (hs[0], hs[-1])
    if lo == hi:
        return _not_evaluated("C2", "only one height in the rows")
    per = []
    for r in sorted(best["spacing"].unique()):
        a = best[(best["h_uav"] == lo) & (best["spacing"] == r)]
        b = best[(best["h_uav"] == hi) & (best["spacing"] == r)]
        if a.empty or b.empty:
            continue
        a, b = a.iloc[0], b.iloc[0]
        per.append(
            {
                "spacing": float(r),
                f"rmse_best_h{lo:g}": _f(a.rmse),
                f"rmse_best_h{hi:g}": _f(b.rmse),
                f"ci_h{lo:g}": [_f(a.rmse_lo), _f(a.rmse_hi)],
                f"ci_h{hi:g}": [_f(b.rmse_lo), _f(b.rmse_hi)],
                "margin": _f(b.rmse - a.rmse),
                "noise": _noise(a.rmse_lo, a.rmse_hi, b.rmse_lo, b.rmse_hi),
            }
        )
    if not per:
        return _not_evaluated("C2", f"no spacing with both h = {lo:g} and {hi:g} m")
    worst = max(per, key=lambda p: p["margin"])
    ok = all(p["margin"] < 0 for p in per)
    fails = [p for p in per if p["margin"] >= 0]
    if ok:
        text = (
            f"supported: h = {hi:g} m is better at every R; smallest advantage "
            f"{-worst['margin']:.3f} m at R = {worst['spacing']:g} m"
        )
    else:
        text = (
            f"not supported at {len(fails)} of {len(per)} R: worst at R = "
            f"{worst['spacing']:g} m, where h = {hi:g} m is {worst['margin']:.3f} m worse "
            f"({worst[f'rmse_best_h{hi:g}']:.3f} vs {worst[f'rmse_best_h{lo:g}']:.3f} m)"
        )
    return {
        "id": "C2",
        "statement": CLAIM_STATEMENTS["C2"],
        "supported": ok,
        "evidence": {
            "evaluated": True,
            "summary": text,
            "heights": [lo, hi],
            "worst_margin": worst["margin"],
            "worst_noise": worst["noise"],
            "resolved": _resolved(worst["margin"], worst["noise"]),
            "per_spacing": per,
            **_counts(fixed),
        },
    }


def _resolved(margin: float | None, noise: float | None) -> bool:
    """Whether the deciding margin is larger than its 95 % noise half-width."""
    if margin is None or noise is None:
        return False
    return abs(margin) > noise


def _c3(stats: pd.DataFrame) -> dict[str, Any]:
    fixed = stats[stats["selector"] == "fixed"]
    alg = stats[stats["selector"] == "alg1"]
    if fixed.empty or alg.empty:
        return _not_evaluated("C3", "needs fixed-N and alg1 rows at delta_los = 0")
    n_hi = int(fixed["n_fixed"].max())
    per, excluded = [], []
    for a in alg.sort_values(["h_uav", "spacing"]).itertuples():
        f = fixed[
            (fixed["h_uav"] == a.h_uav)
            & (fixed["spacing"] == a.spacing)
            & (fixed["n_fixed"] == n_hi)
        ]
        if f.empty:
            continue
        f = f.iloc[0]
        rec = {
            "h_uav": float(a.h_uav),
            "spacing": float(a.spacing),
            "rmse_alg1": _f(a.rmse),
            "rmse_alg1_ci": [_f(a.rmse_lo), _f(a.rmse_hi)],
            f"rmse_n{n_hi}": _f(f.rmse),
            f"rmse_n{n_hi}_ci": [_f(f.rmse_lo), _f(f.rmse_hi)],
            "rmse_margin": _f(a.rmse - f.rmse),
            "noise": _noise(a.rmse_lo, a.rmse_hi, f.rmse_lo, f.rmse_hi),
            "mean_n_alg1": _f(a.mean_n, 3),
            "nonfinite_alg1": int(a.nonfinite),
        }
        rec["holds"] = bool(a.rmse <= f.rmse and a.mean_n < n_hi)
        (excluded if (a.h_uav, a.spacing) == _EXCLUDED_C3 else per).append(rec)
    if not per:
        return _not_evaluated("C3", f"no (h, R) with both alg1 and fixed N = {n_hi}")
    fails = [p for p in per if not p["holds"]]
    worst = max(per, key=lambda p: p["rmse_margin"])
    ok = not fails
    if ok:
        text = (
            f"supported at all {len(per)} (h, R): Algorithm 1 at most N = {n_hi}'s RMSE, "
            f"closest at {_hr(worst)} ({worst['rmse_margin']:+.3f} m); mean N "
            f"{min(p['mean_n_alg1'] for p in per):.1f}..{max(p['mean_n_alg1'] for p in per):.1f}"
        )
    else:
        bits = []
        for p in fails:
            why = []
            if p["rmse_margin"] > 0:
                why.append(f"RMSE {p['rmse_margin']:.3f} m above N = {n_hi}")
            if p["mean_n_alg1"] >= n_hi:
                why.append(f"mean N {p['mean_n_alg1']:.2f}")
            bits.append(f"{_hr(p)}: {', '.join(why)}")
        text = f"not supported at {len(fails)} of {len(per)} (h, R): " + "; ".join(bits)
    alg_counts = _counts(alg)
    return {
        "id": "C3",
        "statement": CLAIM_STATEMENTS["C3"],
        "supported": ok,
        "evidence": {
            "evaluated": True,
            "summary": text,
            "n_compared": n_hi,
            "worst_rmse_margin": worst["rmse_margin"],
            "worst_noise": worst["noise"],
            "resolved": _resolved(worst["rmse_margin"], worst["noise"]),
            "per_config": per,
            "excluded": excluded,
            **alg_counts,
        },
    }


def _c4(s2: pd.DataFrame, name: str) -> dict[str, Any]:
    if s2.empty:
        return _not_evaluated("C4", f"no rows of experiment {name!r} for this variant")
    keys = ["h_uav", "spacing", "delta_los", "selector"]
    st = rmse_summary(s2[s2["selector"].isin(["alg1", "empirical"])], keys)
    if set(st["selector"]) != {"alg1", "empirical"}:
        return _not_evaluated("C4", f"{name!r} lacks alg1 or empirical rows")
    wide = st.pivot_table(
        index=["h_uav", "spacing", "delta_los"],
        columns="selector",
        values=["rmse", "rmse_lo", "rmse_hi", "mean_n", "nonfinite"],
    ).dropna()
    if wide.empty:
        return _not_evaluated("C4", "alg1 and empirical share no (h, R, delta_los)")
    d_lo = float(wide.index.get_level_values("delta_los").min())
    per = []
    for (h, r, d), w in wide.iterrows():
        if not np.isclose(d, d_lo):
            continue
        per.append(
            {
                "h_uav": float(h),
                "spacing": float(r),
                "rmse_alg1": _f(w[("rmse", "alg1")]),
                "rmse_alg1_ci": [_f(w[("rmse_lo", "alg1")]), _f(w[("rmse_hi", "alg1")])],
                "rmse_empirical": _f(w[("rmse", "empirical")]),
                "rmse_empirical_ci": [
                    _f(w[("rmse_lo", "empirical")]),
                    _f(w[("rmse_hi", "empirical")]),
                ],
                "empirical_n": _f(w[("mean_n", "empirical")], 3),
                "mean_n_alg1": _f(w[("mean_n", "alg1")], 3),
                "margin": _f(w[("rmse", "alg1")] - w[("rmse", "empirical")]),
                "noise": _noise(
                    w[("rmse_lo", "alg1")],
                    w[("rmse_hi", "alg1")],
                    w[("rmse_lo", "empirical")],
                    w[("rmse_hi", "empirical")],
                ),
            }
        )
    margins = wide[("rmse", "alg1")] - wide[("rmse", "empirical")]
    by_delta = (
        (margins < 0)
        .groupby(level="delta_los")
        .agg(["sum", "size"])
        .rename(columns={"sum": "alg1_wins", "size": "configs"})
    )
    mean_margin = margins.groupby(level="delta_los").mean()
    sweep = [
        {
            "delta_los": _f(d, 3),
            "alg1_wins": int(row["alg1_wins"]),
            "configs": int(row["configs"]),
            "mean_margin": _f(mean_margin.loc[d]),
        }
        for d, row in by_delta.iterrows()
    ]
    worst = max(per, key=lambda p: p["margin"])
    fails = [p for p in per if p["margin"] >= 0]
    ok = not fails
    if ok:
        text = (
            f"supported at delta_los = {d_lo:+.1f}: Algorithm 1 below the empirical N at all "
            f"{len(per)} (h, R); smallest advantage {-worst['margin']:.3f} m at {_hr(worst)}"
        )
    else:
        text = (
            f"not supported at delta_los = {d_lo:+.1f}: Algorithm 1 is not below the "
            f"empirical N at {len(fails)} of {len(per)} (h, R); worst at {_hr(worst)}, "
            f"{worst['margin']:+.3f} m ({worst['rmse_alg1']:.3f} vs "
            f"{worst['rmse_empirical']:.3f} m)"
        )
    sel = st[np.isclose(st["delta_los"], d_lo)]
    return {
        "id": "C4",
        "statement": CLAIM_STATEMENTS["C4"],
        "supported": ok,
        "evidence": {
            "evaluated": True,
            "summary": text,
            "delta_los": d_lo,
            "worst_margin": worst["margin"],
            "worst_noise": worst["noise"],
            "resolved": _resolved(worst["margin"], worst["noise"]),
            "per_config": per,
            "by_delta_los": sweep,
            **_counts(sel),
        },
    }


# -- robustness ------------------------------------------------------------------------


def _roles(rows: pd.DataFrame) -> list[dict[str, Any]]:
    """Variants to evaluate: per measurement model, the setup-1-like experiment (fixed-N
    rows; ``setup1`` preferred), the setup-2-like one (``empirical`` rows; ``setup2``
    preferred), and every (solver, weights) pair present."""
    out = []
    if rows.empty:
        return out
    has_fixed = rows[rows["selector"] == "fixed"].groupby("measurement")["experiment"].unique()
    has_emp = rows[rows["selector"] == "empirical"].groupby("measurement")["experiment"].unique()
    pairs = rows[["measurement", "solver", "weights"]].drop_duplicates()

    def pick(names: Sequence[str], prefer: str) -> str:
        names = sorted(names)
        return prefer if prefer in names else names[0]

    order = {"crb": 0, "crb_dense": 1, "waveform": 2}
    for m in sorted(has_fixed.index, key=lambda m: (order.get(m, 9), m)):
        s1 = pick(has_fixed[m], "setup1")
        s2 = pick(has_emp[m], "setup2") if m in has_emp.index else None
        ps = pairs[pairs["measurement"] == m]
        ps = ps.assign(
            _o=[
                (0 if (s, w) == ("gd", "equal") else 1, s, w)
                for s, w in zip(ps.solver, ps.weights, strict=True)
            ]
        ).sort_values("_o")
        for p in ps.itertuples():
            out.append(
                {
                    "measurement": m,
                    "solver": p.solver,
                    "weights": p.weights,
                    "setup1": s1,
                    "setup2": s2,
                }
            )
    return out


def robustness(rows: pd.DataFrame) -> dict[str, Any]:
    """The claims re-evaluated for every measurement model and solver/weights in the rows.

    Returns
    -------
    dict
        ``variants``: one entry per (measurement, solver, weights) with its experiments and
        the four claims, each with ``status`` in {"supported", "not supported",
        "not evaluated"} and the claim's one-line ``summary``; ``survives``: per claim,
        whether it holds in every variant where it was evaluated, and where it fails.
    """
    variants = []
    for v in _roles(rows):
        claims = compute_claims(
            rows,
            solver=v["solver"],
            weights=v["weights"],
            measurement=v["measurement"],
            setup1=v["setup1"],
            setup2=v["setup2"],
        )
        v = dict(v)
        v["claims"] = [
            {
                "id": c["id"],
                "status": _status(c),
                "supported": c["supported"] if c["evidence"].get("evaluated", True) else None,
                "summary": c["evidence"]["summary"],
            }
            for c in claims
        ]
        variants.append(v)
    survives = {}
    for cid in CLAIM_STATEMENTS:
        ev = [(v, c) for v in variants for c in v["claims"] if c["id"] == cid]
        done = [(v, c) for v, c in ev if c["status"] != "not evaluated"]
        fails = [_label(v) for v, c in done if c["status"] == "not supported"]
        survives[cid] = {
            "evaluated_in": len(done),
            "of": len(ev),
            "survives": bool(done) and not fails,
            "fails_in": fails,
            "not_evaluated_in": [_label(v) for v, c in ev if c["status"] == "not evaluated"],
        }
    return {"variants": variants, "survives": survives}


def _status(c: dict[str, Any]) -> str:
    if not c["evidence"].get("evaluated", True):
        return "not evaluated"
    return "supported" if c["supported"] else "not supported"


def _label(v: dict[str, Any]) -> str:
    return f"{v['measurement']}, {v['solver']}/{v['weights']}"


def optimum_under_weighting(rows: pd.DataFrame) -> list[dict[str, Any]]:
    """Best fixed N per solver/weights and the CRLB at the same N, per (measurement, h, R).

    The stored ``crlb_3d`` is sqrt(trace CRLB) with the model's own std (a bound for any
    unbiased estimator, weighted or not); if it falls monotonically in N while the
    equal-weights RMSE has an interior minimum, the optimum is a property of unweighted
    estimation, not of the information in the measurements.

    Returns
    -------
    list of dict
        Per (experiment, measurement, h, R): ``best_n`` per ``solver/weights``, the CRLB RMS
        at the smallest N, at each best N and at the largest N [m], and
        ``crlb_monotone`` (True when the CRLB RMS never rises by more than its own 95 %
        interval from one N to the next).
    """
    fx = _at_zero(rows[rows["selector"] == "fixed"])
    if fx.empty:
        return []
    keys = ["experiment", "measurement", "h_uav", "spacing", "solver", "weights", "n_fixed"]
    st = rmse_summary(fx, keys)
    out = []
    for (exp, m, h, r), g in st.groupby(["experiment", "measurement", "h_uav", "spacing"]):
        first = g[(g["solver"] == g["solver"].iloc[0]) & (g["weights"] == g["weights"].iloc[0])]
        first = first.sort_values("n_fixed")
        ns = first["n_fixed"].to_numpy(dtype=int)
        crlb = first["crlb_rms"].to_numpy()
        half = (first["crlb_hi"] - first["crlb_lo"]).to_numpy() / 2
        rises = np.diff(crlb) > np.sqrt(half[1:] ** 2 + half[:-1] ** 2)
        rec: dict[str, Any] = {
            "experiment": exp,
            "measurement": m,
            "h_uav": float(h),
            "spacing": float(r),
            "n_range": [int(ns[0]), int(ns[-1])],
            "crlb_n_min": _f(crlb[0]),
            "crlb_n_max": _f(crlb[-1]),
            "crlb_argmin_n": int(ns[np.nanargmin(crlb)]),
            "crlb_monotone": bool(not rises.any()),
            "best": [],
        }
        groups = sorted(g.groupby(["solver", "weights"]), key=lambda t: t[0] != ("gd", "equal"))
        for (s, w), gg in groups:
            gg = gg[np.isfinite(gg["rmse"])]
            if gg.empty:
                continue
            b = gg.loc[gg["rmse"].idxmin()]
            nb = int(b["n_fixed"])
            c_at = first.loc[first["n_fixed"] == nb, "crlb_rms"]
            top = gg.loc[gg["n_fixed"].idxmax()]
            rec["best"].append(
                {
                    "solver": s,
                    "weights": w,
                    "best_n": nb,
                    "rmse_best": _f(b["rmse"]),
                    "crlb_at_best_n": _f(c_at.iloc[0]) if len(c_at) else None,
                    "interior": bool(ns[0] < nb < ns[-1]),
                    "ratio_at_n_max": _f(top["ratio"]),
                    "ratio_at_n_min": _f(gg.loc[gg["n_fixed"].idxmin(), "ratio"]),
                }
            )
        out.append(rec)
    return out


# -- report.md -------------------------------------------------------------------------


def _read_rows(root: Path) -> pd.DataFrame:
    from hexloc.experiment.store import RunStore

    store = RunStore(root)
    files = store.files()
    if not files:
        return pd.DataFrame(columns=ROW_COLUMNS)
    import pyarrow.dataset as pads

    ds = pads.dataset([str(f) for f in files], format="parquet")
    cols = [c for c in ROW_COLUMNS if c in ds.schema.names]
    return ds.to_table(columns=cols).to_pandas()


def _fmt(x: Any, nd: int = 3) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.{nd}f}" if math.isfinite(x) else "-"
    return str(x)


def _setup_table(cfg: Any) -> list[str]:
    from hexloc.experiment.config import sweep_points

    sc = cfg.scenario
    ln, ms = sc.link, sc.measurement
    axes: dict[str, set[Any]] = {}
    trials = {}
    models = set()
    for e in cfg.experiments:
        trials[e.name] = cfg.trials_of(e)
        for p in sweep_points(cfg, e):
            models.add(p.scenario.measurement.model)
            for k in ("h_uav", "spacing", "delta_los"):
                axes.setdefault(k, set()).add(getattr(p.scenario, k))

    def vals(k: str, unit: str) -> str:
        v = sorted(axes.get(k, {getattr(sc, k)}))
        return ", ".join(f"{x:g}" for x in v) + f" {unit}"

    ts = ln.signal_duration if ln.signal_duration is not None else 1.0 / ln.bandwidth
    rows = [
        ("f_c", f"{ln.fc / 1e9:g} GHz", "carrier frequency"),
        ("P_t", f"{ln.tx_power_dbm:g} dBm", "transmit power"),
        ("N_o", f"{ln.noise_floor_dbm:g} dBm", "noise floor over the band"),
        ("beta", f"{ln.bandwidth / 1e6:g} MHz", "bandwidth"),
        ("T_s", f"{ts * 1e6:g} us", "reference-signal duration (E/N0 = SNR beta T_s)"),
        ("K", f"({ln.rician_k_min:g}, {ln.rician_k_max:g})", "Rician factor range, linear"),
        ("N_p", f"{ln.n_paths}", "multipath components"),
        ("tau_max", f"{ln.max_excess_delay * 1e9:g} ns", "maximum excess delay"),
        (
            "sigma_t",
            f"{ms.sync_std * 1e9:g} ns",
            "synchronisation error std; the paper prints 1 us (300 m of range), SPEC sets 1 ns",
        ),
        ("sigma_h", f"{sc.altitude_std:g} m", "altimeter error std (paper: power 1 m^2)"),
        ("sigma_GPS", f"{sc.gps_std:.4g} m", "GPS initial-guess std per axis (power 5 m^2)"),
        ("h_n", f"U({sc.node_height_min:g}, {sc.node_height_max:g}) m", "node heights"),
        ("R", vals("spacing", "m"), "grid spacing (node coverage)"),
        ("h_u", vals("h_uav", "m"), "UAV height"),
        ("Delta_LOS", vals("delta_los", ""), "LOS-probability modification"),
        ("N_m", f"{sc.n_max}", "most references Algorithm 1 may select"),
        ("channel mode", sc.channel_mode, "aerial formulas from 20 m (paper) or strict 3GPP"),
        ("measurement", ", ".join(sorted(models)), "TDoA measurement models run"),
        (
            "trials",
            ", ".join(f"{k}: {v}" for k, v in trials.items()),
            "Monte-Carlo trials per sweep point",
        ),
        ("seed", f"{cfg.seed}", "root of every random stream"),
    ]
    out = ["| Parameter | Value | Remark |", "|---|---|---|"]
    out += [f"| {a} | {b} | {c} |" for a, b, c in rows]
    return out


def _experiments_table(cfg: Any) -> list[str]:
    out = ["| Experiment | Sweep | Selectors | Solvers (weights) |", "|---|---|---|---|"]
    for e in cfg.experiments:
        sweep = "; ".join(f"{k} = {', '.join(f'{v}' for v in vs)}" for k, vs in e.sweep.items())
        sels = []
        for s in e.selectors:
            if s.name == "fixed":
                ns = s.fixed_ns
                sels.append(f"fixed N = {ns[0]}..{ns[-1]}" if len(ns) > 2 else f"fixed N = {ns}")
            elif s.name == "empirical":
                how = (
                    f"{s.source_solver}/{s.source_weights}"
                    if s.source_solver
                    else "each solver its own best N"
                )
                sels.append(f"empirical (from {s.source}, {how})")
            else:
                sels.append(s.name)
        sol = ", ".join(s.label for s in e.solvers)
        extra = ", ".join(f"{k} = {v}" for k, v in e.scenario.items())
        out.append(
            f"| {e.name} | {sweep or '-'}{'; ' + extra if extra else ''} | {', '.join(sels)} "
            f"| {sol} |"
        )
    return out


def _claims_table(claims: list[dict[str, Any]]) -> list[str]:
    out = ["| Claim | Statement | Supported | Evidence |", "|---|---|---|---|"]
    for c in claims:
        st = _status(c)
        mark = {"supported": "**yes**", "not supported": "**no**"}.get(st, "not evaluated")
        ev = c["evidence"]
        cnt = (
            f" ({ev['trials']} trials; {ev['nonfinite']} non-finite left out; "
            f"{ev['not_converged']} not converged kept)"
            if "trials" in ev
            else ""
        )
        out.append(f"| {c['id']} | {c['statement']} | {mark} | {ev['summary']}{cnt} |")
    return out


def _claim_details(claims: list[dict[str, Any]]) -> list[str]:
    out: list[str] = []
    for c in claims:
        ev = c["evidence"]
        if not ev.get("evaluated", True):
            continue
        out += ["", f"**{c['id']}** ({ev['variant']})", ""]
        if c["id"] == "C1":
            n_hi = ev["n_range"][1]
            out += [
                f"| h [m] | R [m] | best N | RMSE at best N [m] (95 % CI) | RMSE at N = {n_hi}"
                " [m] | gain [m] |",
                "|---|---|---|---|---|---|",
            ]
            for p in ev["per_config"]:
                lo, hi = p["rmse_best_ci"]
                out.append(
                    f"| {p['h_uav']:g} | {p['spacing']:g} | {p['best_n']} | "
                    f"{_fmt(p['rmse_best'])} ({_fmt(lo)}-{_fmt(hi)}) | "
                    f"{_fmt(p[f'rmse_n{n_hi}'])} | {_fmt(p[f'gain_vs_n{n_hi}'])} |"
                )
        elif c["id"] == "C2":
            lo, hi = ev["heights"]
            out += [
                f"| R [m] | best RMSE, h = {lo:g} m [m] | best RMSE, h = {hi:g} m [m] | "
                f"h = {hi:g} minus h = {lo:g} [m] |",
                "|---|---|---|---|",
            ]
            for p in ev["per_spacing"]:
                out.append(
                    f"| {p['spacing']:g} | {_fmt(p[f'rmse_best_h{lo:g}'])} | "
                    f"{_fmt(p[f'rmse_best_h{hi:g}'])} | {_fmt(p['margin'])} |"
                )
        elif c["id"] == "C3":
            n = ev["n_compared"]
            out += [
                f"| h [m] | R [m] | RMSE alg1 [m] (95 % CI) | RMSE N = {n} [m] (95 % CI) | "
                f"alg1 minus N = {n} [m] | mean N alg1 | holds |",
                "|---|---|---|---|---|---|---|",
            ]
            for p in ev["per_config"] + ev["excluded"]:
                a_lo, a_hi = p["rmse_alg1_ci"]
                f_lo, f_hi = p[f"rmse_n{n}_ci"]
                tag = " (excluded)" if p in ev["excluded"] else ""
                out.append(
                    f"| {p['h_uav']:g} | {p['spacing']:g}{tag} | {_fmt(p['rmse_alg1'])} "
                    f"({_fmt(a_lo)}-{_fmt(a_hi)}) | {_fmt(p[f'rmse_n{n}'])} "
                    f"({_fmt(f_lo)}-{_fmt(f_hi)}) | {_fmt(p['rmse_margin'])} | "
                    f"{_fmt(p['mean_n_alg1'], 2)} | {'yes' if p['holds'] else 'no'} |"
                )
        elif c["id"] == "C4":
            out += [
                f"At delta_los = {ev['delta_los']:+.1f}:",
                "",
                "| h [m] | R [m] | RMSE alg1 [m] (95 % CI) | RMSE empirical [m] (95 % CI) | "
                "empirical N | mean N alg1 | alg1 minus empirical [m] |",
                "|---|---|---|---|---|---|---|",
            ]
            for p in ev["per_config"]:
                a_lo, a_hi = p["rmse_alg1_ci"]
                e_lo, e_hi = p["rmse_empirical_ci"]
                out.append(
                    f"| {p['h_uav']:g} | {p['spacing']:g} | {_fmt(p['rmse_alg1'])} "
                    f"({_fmt(a_lo)}-{_fmt(a_hi)}) | {_fmt(p['rmse_empirical'])} "
                    f"({_fmt(e_lo)}-{_fmt(e_hi)}) | {_fmt(p['empirical_n'], 0)} | "
                    f"{_fmt(p['mean_n_alg1'], 2)} | {_fmt(p['margin'])} |"
                )
            out += [
                "",
                "Over the whole sweep (how many (h, R) Algorithm 1 wins, mean of alg1 minus "
                "empirical):",
                "",
                "| delta_los | alg1 wins | mean difference [m] |",
                "|---|---|---|",
            ]
            for s in ev["by_delta_los"]:
                out.append(
                    f"| {s['delta_los']:+.1f} | {s['alg1_wins']} of {s['configs']} | "
                    f"{_fmt(s['mean_margin'])} |"
                )
    return out


def _robustness_table(rob: dict[str, Any]) -> list[str]:
    ids = list(CLAIM_STATEMENTS)
    out = [
        "| Measurement | Solver/weights | Experiments | " + " | ".join(ids) + " |",
        "|---|---|---|" + "---|" * len(ids),
    ]
    short = {"supported": "yes", "not supported": "**no**", "not evaluated": "n/e"}
    for v in rob["variants"]:
        cells = [short[c["status"]] for c in v["claims"]]
        exps = v["setup1"] + (f", {v['setup2']}" if v["setup2"] else "")
        out.append(
            f"| {v['measurement']} | {v['solver']}/{v['weights']} | {exps} | "
            + " | ".join(cells)
            + " |"
        )
    out += ["", "yes: supported; **no**: not supported; n/e: not evaluated (no data for it).", ""]
    for cid, s in rob["survives"].items():
        if s["evaluated_in"] == 0:
            out.append(f"- {cid}: not evaluated in any variant.")
        elif s["survives"]:
            out.append(
                f"- {cid} survives: supported in all {s['evaluated_in']} variants where it was "
                "evaluated"
                + (
                    f" (not evaluated: {'; '.join(s['not_evaluated_in'])})"
                    if s["not_evaluated_in"]
                    else ""
                )
                + "."
            )
        else:
            out.append(
                f"- {cid} does not survive: fails in {len(s['fails_in'])} of "
                f"{s['evaluated_in']} evaluated variants ({'; '.join(s['fails_in'])})."
            )
    out += ["", "Failing or unevaluated cases, one line each:", ""]
    for v in rob["variants"]:
        for c in v["claims"]:
            if c["status"] != "supported":
                out.append(f"- {_label(v)}, {c['id']}: {c['summary']}")
    return out


def _optimum_table(opt: list[dict[str, Any]]) -> list[str]:
    if not opt:
        return ["No fixed-N rows: nothing to compare."]
    pairs = list(dict.fromkeys((b["solver"], b["weights"]) for o in opt for b in o["best"]))
    head = "| Measurement | h [m] | R [m] | " + " | ".join(
        f"best N {s}/{w} (CRLB there [m])" for s, w in pairs
    )
    out = [
        head + " | CRLB RMS at N min / N max [m] | CRLB monotone in N |",
        "|---|---|---|" + "---|" * len(pairs) + "---|---|",
    ]
    for o in opt:
        cells = []
        for s, w in pairs:
            b = [x for x in o["best"] if (x["solver"], x["weights"]) == (s, w)]
            cells.append(f"{b[0]['best_n']} ({_fmt(b[0]['crlb_at_best_n'])})" if b else "-")
        out.append(
            f"| {o['measurement']} | {o['h_uav']:g} | {o['spacing']:g} | "
            + " | ".join(cells)
            + f" | {_fmt(o['crlb_n_min'])} / {_fmt(o['crlb_n_max'])} | "
            f"{'yes' if o['crlb_monotone'] else 'no'} |"
        )
    return out


def _optimum_text(opt: list[dict[str, Any]]) -> list[str]:
    out = []
    for s, w in dict.fromkeys((b["solver"], b["weights"]) for o in opt for b in o["best"]):
        bs = [(o, b) for o in opt for b in o["best"] if (b["solver"], b["weights"]) == (s, w)]
        inter = sum(b["interior"] for _, b in bs)
        at_max = sum(b["best_n"] == o["n_range"][1] for o, b in bs)
        out.append(
            f"- {s}/{w}: best fixed N strictly interior in {inter} of {len(bs)} "
            f"(measurement, h, R); at the largest N in {at_max}."
        )
        r_hi = [b["ratio_at_n_max"] for _, b in bs if b["ratio_at_n_max"] is not None]
        r_lo = [b["ratio_at_n_min"] for _, b in bs if b["ratio_at_n_min"] is not None]
        if r_hi:
            out.append(
                f"  RMSE / RMS CRLB at the largest N: {min(r_hi):.2f}..{max(r_hi):.2f}; "
                f"at the smallest N: {min(r_lo):.2f}..{max(r_lo):.2f}."
            )
    mono = sum(o["crlb_monotone"] for o in opt)
    out.append(
        f"- The CRLB (model's own std, i.e. ideal weighting) is non-increasing in N within "
        f"its 95 % interval in {mono} of {len(opt)} (measurement, h, R)."
    )
    return out


def _selector_notes(rows: pd.DataFrame) -> list[str]:
    """Facts about the selectors that the claims do not cover, from the run's own rows."""
    out: list[str] = []
    r = rows[(rows["measurement"] == "crb") & np.isclose(rows["delta_los"], 0.0)]
    r = r[(r["solver"] == "gd") & (r["weights"] == "equal")]
    e = r.assign(se=r["error_3d"] ** 2).groupby(["h_uav", "spacing", "selector"])
    stats = e.agg(mse=("se", "mean"), n=("n_used", "mean")).reset_index()
    stats["rmse"] = np.sqrt(stats["mse"])
    piv = stats.pivot_table(index=["h_uav", "spacing"], columns="selector", values=["rmse", "n"])
    if ("rmse", "objective") in piv and ("rmse", "alg1") in piv:
        d = piv[("rmse", "objective")] - piv[("rmse", "alg1")]
        out += [
            "",
            "The paper's objective F(N) = Phi(N)^2 / N^3 minimised on each trial's own RSSI "
            f"inputs (selector `objective`) picks {piv[('n', 'objective')].min():.1f} to "
            f"{piv[('n', 'objective')].max():.1f} nodes on average and is worse than Algorithm 1 "
            f"by {d.min():+.3f} to {d.max():+.3f} m RMSE over the (h, R) of setup 1 (gd, equal, "
            "crb). Algorithm 1's N comes largely from its compensation step: since "
            "|mean(T2)| = -mean(T2) when mean(T2) <= 0, both branches of step 4 compute "
            "T2 - mean(T2), so N_opt_c is the number of T2 values below their mean, about half "
            "of N_m; the final N is the average of that and the raw count.",
        ]
    have = set(zip(rows["solver"], rows["weights"], strict=False))
    if ("gauss_newton", "rssi") in have and ("gauss_newton", "true") not in have:
        out += [
            "",
            "With the `crb` model and an exact RSSI (the paper's setting, rssi_error_std_db = 0) "
            "the UAV's SNR estimate equals the link's true SNR, so `rssi` weights are the "
            "model's own std: the weighted rows are the ideally weighted solution. Under "
            "`crb_dense` and `waveform` they are a prediction that misses the multipath "
            "interference and the waveform receiver's outliers at low SNR.",
        ]
    return out


def _discussion(claims: list[dict[str, Any]], rob: dict[str, Any], opt: list[dict]) -> list[str]:
    out = []
    ok = [c["id"] for c in claims if _status(c) == "supported"]
    no = [c["id"] for c in claims if _status(c) == "not supported"]
    ne = [c["id"] for c in claims if _status(c) == "not evaluated"]
    out.append(
        f"With the paper's solver as the paper ran it (gd, equal weights, crb), "
        f"{len(ok)} of 4 claims are supported ({', '.join(ok) or 'none'})"
        + (f"; not supported: {', '.join(no)}" if no else "")
        + (f"; not evaluated: {', '.join(ne)}" if ne else "")
        + ". Each verdict compares Monte-Carlo point estimates."
    )
    unres = [c for c in claims if _status(c) != "not evaluated" and not c["evidence"]["resolved"]]
    if unres:
        bits = []
        for c in unres:
            ev = c["evidence"]
            m = ev.get("worst_margin", ev.get("worst_rmse_margin"))
            if c["id"] == "C1":
                bits.append("C1 (no interior optimum beats the largest N by more than the noise)")
            else:
                bits.append(
                    f"{c['id']} (deciding margin {m:+.3f} m against a 95 % noise half-width "
                    f"of {ev.get('worst_noise') or math.nan:.3f} m)"
                )
        out.append("")
        out.append(
            "Not resolved by this run's Monte-Carlo noise, so the verdict could flip with "
            "another seed: " + "; ".join(bits) + ". The noise half-width treats the two "
            "RMSEs as independent; they are paired (same trials), so it is conservative."
        )
    surv = [k for k, v in rob["survives"].items() if v["survives"]]
    brk = [k for k, v in rob["survives"].items() if v["evaluated_in"] and not v["survives"]]
    out.append("")
    verb = "survives" if len(surv) <= 1 else "survive"
    text = (
        f"Across the variants (measurement models and solvers), {', '.join(surv) or 'no claim'} "
        f"{verb} every variant where it was evaluated"
        + (
            f"; {', '.join(brk)} {'fails' if len(brk) == 1 else 'fail'} in at least one"
            if brk
            else ""
        )
        + " (see the robustness table for where)."
    )
    ne4 = rob["survives"].get("C4", {}).get("not_evaluated_in", [])
    if ne4:
        text += (
            " C4 needs setup-2 rows (the empirical N under a delta_los sweep), so it is not "
            f"evaluated for: {'; '.join(ne4)}."
        )
    out.append(text)
    equal = [b for o in opt for b in o["best"] if b["weights"] == "equal"]
    weighted = [b for o in opt for b in o["best"] if b["weights"] != "equal"]
    if equal and weighted:
        out.append("")
        out.append(
            f"The optimum in N: with equal weights the best fixed N is interior in "
            f"{sum(b['interior'] for b in equal)} of {len(equal)} cases, with SNR-based "
            f"weights in {sum(b['interior'] for b in weighted)} of {len(weighted)}; the CRLB, "
            f"which assumes ideal weights, is non-increasing in N in "
            f"{sum(o['crlb_monotone'] for o in opt)} of {len(opt)}. Where the weighted "
            "solver's best N sits at the top of the range while the equal-weights one is "
            "interior, the optimum is a property of unweighted estimation with "
            "distance-dependent errors (SPEC section 6), not of the information the nodes "
            "carry."
        )
    small = [b["ratio_at_n_min"] for o in opt for b in o["best"] if b["ratio_at_n_min"]]
    if small and min(small) < 0.9:
        out += [
            "",
            f"RMSE below the CRLB (ratio down to {min(small):.2f}) at the smallest N is not a "
            "solver beating the bound: with 3-4 nodes some geometries are nearly singular, "
            "their CRLB is huge and dominates its RMS, while the solvers, started at the GPS "
            "guess and held by the altimeter term, stay biased near the truth. The CRLB bounds "
            "unbiased estimators only; the ratio is meaningful from about N = 5 on.",
        ]
    out += [
        "",
        "Departures from the paper that matter for the numbers: the synchronisation error "
        "std is 1 ns, not the printed 1 us (300 m of range would swamp every fix); the "
        "paper's gradient-descent step rule is unpublished, so `gd` uses its own documented "
        "rule; the ranging variance follows the corrected TOA bound (c^-2), SPEC section 5.",
    ]
    return out


def write_report(root: str | Path) -> Path:
    """Write ``root/report.md`` and add ``claims`` and ``robustness`` to ``summary.json``.

    The report holds the setup table from the run's own resolved config, the experiments
    run, the claims table for the paper's variant (gd, equal weights, crb) with per-(h, R)
    evidence, the robustness table over every measurement model and solver/weights in the
    run, the best N under each weighting against the CRLB, every figure in
    ``root/figures`` (drawn first if the folder holds none), and a short discussion. The
    text is derived from the numbers only.

    Parameters
    ----------
    root : path
        A run directory.

    Returns
    -------
    Path
        ``root/report.md``.
    """
    from hexloc.experiment.store import RunStore, atomic_write_text

    root = Path(root)
    store = RunStore(root)
    if not store.exists():
        raise ValueError(f"{root}: not a hexloc run directory (no manifest.json)")
    cfg = store.read_config()
    manifest = store.read_manifest()
    rows = _read_rows(root)
    names = [e.name for e in cfg.experiments]
    s1 = (
        "setup1"
        if "setup1" in names
        else next((v["setup1"] for v in _roles(rows) if v["measurement"] == "crb"), "setup1")
    )
    s2 = (
        "setup2"
        if "setup2" in names
        else next((v["setup2"] for v in _roles(rows) if v["measurement"] == "crb"), None)
    )
    claims = compute_claims(rows, setup1=s1, setup2=s2)
    rob = robustness(rows)
    opt = optimum_under_weighting(rows)

    fig_dir = root / "figures"
    if not any(fig_dir.glob("*.png")):
        from hexloc import figures

        figures.plot_run(root)
    pngs = sorted(fig_dir.glob("*.png"))

    lines = [
        f"# Reproduction report: {cfg.name}",
        "",
        'Z. Fang et al., "Lightweight Node Selection in Hexagonal Grid Topology for '
        "TDoA-Based UAV Localization\": the paper's claims held against this run's own "
        "per-trial rows.",
        "",
        f"hexloc {manifest.get('hexloc_version', '?')}, config hash "
        f"`{manifest.get('config_hash', '?')}`, started {manifest.get('created', '?')}, "
        f"finished {manifest.get('finished', '?')}"
        + ("" if manifest.get("complete") else " (**run incomplete**)")
        + f"; {len(rows)} per-trial rows.",
        "",
        "## Setup",
        "",
        *_setup_table(cfg),
        "",
        "Experiments run:",
        "",
        *_experiments_table(cfg),
        "",
        "Statistics: RMSE of the 3-D error over trials with a finite error (a trial whose "
        "solver returned no finite estimate is left out and counted); non-converged trials "
        "with a finite estimate are kept. 95 % intervals: delta method (normal interval of "
        "the mean squared error mapped through the square root). Verdicts compare point "
        "estimates.",
        "",
        "## Claims (gd, equal weights, crb: the paper's solver as the paper ran it)",
        "",
        *_claims_table(claims),
        *_claim_details(claims),
        "",
        "## Robustness",
        "",
        "The same claims for every measurement model and solver/weights in the run.",
        "",
        *_robustness_table(rob),
        "",
        "## The optimum in N and the bound",
        "",
        "Best fixed N (lowest RMSE, delta_los = 0) per solver/weights, with the CRLB RMS "
        "(sqrt of the mean of trace CRLB at the truth, model's own std) at that N:",
        "",
        *_optimum_table(opt),
        "",
        *_optimum_text(opt),
        "",
    ]
    crlb_figs = [p for p in pngs if p.name.startswith("rmse_vs_crlb")]
    for p in crlb_figs:
        lines += [f"![{p.stem}](figures/{p.name})", ""]
    lines += ["## Figures", ""]
    for p in pngs:
        lines += [f"### {p.stem}", "", f"![{p.stem}](figures/{p.name})", ""]
        if p.with_suffix(".pdf").exists():
            lines += [f"PDF: [figures/{p.stem}.pdf](figures/{p.stem}.pdf)", ""]
    lines += ["## Discussion", "", *_discussion(claims, rob, opt), *_selector_notes(rows), ""]
    path = root / "report.md"
    atomic_write_text(path, "\n".join(lines))

    sp = root / "summary.json"
    summary = json.loads(sp.read_text(encoding="utf-8")) if sp.is_file() else {}
    summary["claims"] = claims
    summary["robustness"] = {**rob, "optimum_under_weighting": opt}
    atomic_write_text(sp, json.dumps(_jsonable(summary), indent=1, allow_nan=False))
    return path


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.bool_ | bool):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        return float(obj) if math.isfinite(obj) else None
    return obj
