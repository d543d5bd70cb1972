"""The paper's claims C1-C4, one evaluator each, on pooled group statistics.

Each ``_cN`` takes the groups its claim compares (pooled by :func:`hexloc.results.claims.
compute_claims`, which selects the variant and calls them) and returns a
:class:`~hexloc.results.claim_types.Claim` with its evidence: the margins by which the
claim holds or fails, and their 95 % noise half-widths, paired where the compared groups
share their trials (see :mod:`hexloc.results.claims`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any, NamedTuple

import numpy as np
import pandas as pd

from hexloc.results import claim_types as ct
from hexloc.results import stats
from hexloc.results.claim_types import Claim, Counts, Interval, _ci, _f

_EXCLUDED_C3 = (30.0, 60.0)


def _noise(a_lo: Any, a_hi: Any, b_lo: Any, b_hi: Any) -> float | None:
    """95 % half-width of a difference of two RMSEs, treating them as independent (the
    compared results are paired, so this overstates the noise: a conservative yardstick)."""
    try:
        return _f(math.hypot((a_hi - a_lo) / 2, (b_hi - b_lo) / 2))
    except TypeError:
        return None


def _paired_noise(
    paired: pd.DataFrame | None,
    a: tuple[str, int | None],
    b: tuple[str, int | None],
    by: list[str],
    *,
    by_n_a: bool = False,
) -> dict[tuple, tuple[float | None, float | None, Interval, int]]:
    """Paired comparisons of selector ``a`` minus ``b`` (name, fixed N or None for any)
    in ``paired`` (already one experiment, variant and delta_los range), pooled over the
    sweep points of each ``by`` value: ``{by values: (RMSE half-width [m], MSE
    difference [m^2], its 95 % interval, paired trials)}``.

    ``by_n_a``: key by ``a``'s fixed N too, ``(N, *by values)``, so one call answers
    every N of ``a`` (C1 compares each (h, R)'s best N with the largest; one pass over
    ``paired`` instead of one per (h, R)). Each key pools exactly the rows, in the same
    order, that a call with that N would, so the sums are the same to the last bit.
    """
    if paired is None or paired.empty:
        return {}
    # The masks on numpy arrays and one small frame to pool: the same rows, in the same
    # order, as filtering and concatenating the frame, at a fraction of pandas' per-call
    # cost (the claims make about twenty of these calls per report).
    same = (
        (paired["solver_a"] == paired["solver_b"]) & (paired["weights_a"] == paired["weights_b"])
    ).to_numpy(dtype=bool, na_value=False)
    col = {c: paired[c].to_numpy() for c in ("selector_a", "selector_b", "n_fixed_a", "n_fixed_b")}

    def side(s: str, sel: tuple[str, int | None]) -> np.ndarray:
        ok = col[f"selector_{s}"] == sel[0]
        if sel[1] is not None:
            ok &= col[f"n_fixed_{s}"] == sel[1]
        return ok

    fwd = np.flatnonzero(same & side("a", a) & side("b", b))
    rev = np.flatnonzero(same & side("a", b) & side("b", a))
    if not fwd.size and not rev.size:
        return {}
    rows = np.concatenate([fwd, rev])

    def both(c_fwd: str, c_rev: str) -> np.ndarray:
        # A reversed row has its sides swapped: its ``b`` values are ``a``'s.
        return np.concatenate([paired[c_fwd].to_numpy()[fwd], paired[c_rev].to_numpy()[rev]])

    keys = ["n_fixed_a", *by] if by_n_a else list(by)
    frame = {k: paired[k].to_numpy()[rows] for k in by}
    if by_n_a:
        frame["n_fixed_a"] = both("n_fixed_a", "n_fixed_b")
    frame |= {
        "n_pair": paired["n_pair"].to_numpy()[rows],
        "sa": both("sa", "sb"),
        "sb": both("sb", "sa"),
        "dd": paired["dd"].to_numpy()[rows],
    }
    pooled = pd.DataFrame(frame).groupby(keys)[stats.PAIRED_COLUMNS].sum().reset_index()
    st = stats.paired_finalize(pooled)
    out = {}
    keyed = zip(*(st[c].to_numpy() for c in keys), strict=True)
    names = ("rmse_diff_half", "mse_diff", "mse_diff_lo", "mse_diff_hi", "n_pair")
    values = zip(*(st[c].to_numpy() for c in names), strict=True)
    for k, (half, d, lo, hi, n) in zip(keyed, values, strict=True):
        k = (int(k[0]), *map(float, k[1:])) if by_n_a else tuple(map(float, k))
        out[k] = (_f(half), _f(d), _ci(lo, hi), int(n))
    return out


def _resolved(margin: float | None, noise: float | None) -> bool:
    """Whether the deciding margin is larger than its 95 % noise half-width."""
    if margin is None or noise is None:
        return False
    return abs(margin) > noise


def _not_evaluated(cid: str, why: str) -> Claim:
    return Claim(cid, supported=False, evaluated=False, summary=f"not evaluated: {why}")


def _counts(df: pd.DataFrame) -> Counts:
    return Counts(
        int(df["trials"].sum()), int(df["nonfinite"].sum()), int(df["not_converged"].sum())
    )


def _best_fixed(fixed: pd.DataFrame) -> pd.DataFrame:
    ok = fixed[np.isfinite(fixed["rmse"])]
    idx = ok.groupby(["h_uav", "spacing"])["rmse"].idxmin()
    return ok.loc[idx].sort_values(["h_uav", "spacing"])


class _Row(NamedTuple):
    """The pooled statistics of one group that the claims read. [m]"""

    h_uav: float
    spacing: float
    n_fixed: int
    rmse: float
    rmse_lo: float
    rmse_hi: float
    mean_n: float
    nonfinite: int


def _rows(df: pd.DataFrame) -> list[_Row]:
    """The rows of pooled statistics ``df``, Python scalars as ``itertuples`` gives them
    (which would convert the ~40 columns no claim reads, too)."""
    return [_Row(*v) for v in zip(*(df[c].tolist() for c in _Row._fields), strict=True)]


def _by_hr(rows: Iterable[_Row]) -> dict[tuple[float, float], _Row]:
    """``rows`` keyed by (h, R), the first where several share one: a lookup per (h, R)
    instead of a boolean filter of the frame."""
    out: dict[tuple[float, float], _Row] = {}
    for r in rows:
        out.setdefault((r.h_uav, r.spacing), r)
    return out


def _hr(h: float, r: float) -> str:
    return f"(h={h:g}, R={r:g})"


def _c1(
    fixed: pd.DataFrame, paired: pd.DataFrame | None = None, best: pd.DataFrame | None = None
) -> Claim:
    if fixed.empty:
        return _not_evaluated("C1", "no fixed-N rows at delta_los = 0")
    n_lo, n_hi = int(fixed["n_fixed"].min()), int(fixed["n_fixed"].max())
    if n_hi - n_lo < 2:
        return _not_evaluated("C1", f"fixed N only {n_lo}..{n_hi}: no interior N")
    at_max = _by_hr(r for r in _rows(fixed) if r.n_fixed == n_hi)
    # Every fixed N against the largest, keyed by (N, h, R): one pass for all (h, R).
    pn = _paired_noise(paired, ("fixed", None), ("fixed", n_hi), ["h_uav", "spacing"], by_n_a=True)
    per = []
    for b in _rows(_best_fixed(fixed) if best is None else best):
        at_hi = at_max.get((b.h_uav, b.spacing))
        r_hi = math.nan if at_hi is None else float(at_hi.rmse)
        noise = (
            None if at_hi is None else _noise(b.rmse_lo, b.rmse_hi, at_hi.rmse_lo, at_hi.rmse_hi)
        )
        p = pn.get((int(b.n_fixed), float(b.h_uav), float(b.spacing)))
        if p is not None:
            noise = p[0]
        per.append(
            ct.BestFixedN(
                h_uav=float(b.h_uav),
                spacing=float(b.spacing),
                best_n=int(b.n_fixed),
                rmse_best=_f(b.rmse),
                rmse_best_ci=_ci(b.rmse_lo, b.rmse_hi),
                n_max=n_hi,
                rmse_n_max=_f(r_hi),
                gain_vs_n_max=_f(r_hi - b.rmse),
                noise=noise,
                interior=bool(n_lo < b.n_fixed < n_hi),
                # the largest N minus the best, as gain_vs_n_max
                paired_mse_diff=None if p is None or p[1] is None else _f(-p[1]),
                paired_mse_ci=(None, None) if p is None else _neg(p[2]),
            )
        )
    best_ns = sorted({p.best_n for p in per})
    interior = [p for p in per if p.interior]
    differs = len(best_ns) > 1
    ok = differs and bool(interior)
    listed = ", ".join(f"{_hr(p.h_uav, p.spacing)} N={p.best_n}" for p in per)
    parts = [f"best fixed N per (h, R): {listed}"]
    if not differs:
        parts.append(f"the same N = {best_ns[0]} everywhere")
    if not interior:
        parts.append(f"no best N strictly inside {n_lo}..{n_hi}")
    else:
        g = max(interior, key=lambda p: p.gain_vs_n_max or 0.0)
        parts.append(
            f"{len(interior)} of {len(per)} interior; largest gain over N = {n_hi}: "
            f"{g.gain_vs_n_max:.3f} m at {_hr(g.h_uav, g.spacing)}"
        )
    ev = ct.C1Evidence(
        n_range=(n_lo, n_hi),
        distinct_best_n=tuple(best_ns),
        n_interior=len(interior),
        resolved=any((p.gain_vs_n_max or 0.0) > (p.noise or math.inf) for p in interior),
        per_config=tuple(per),
    )
    text = ("supported: " if ok else "not supported: ") + "; ".join(parts)
    return Claim("C1", ok, True, text, evidence=ev, counts=_counts(fixed))


def _c2(fixed: pd.DataFrame, best: pd.DataFrame | None = None) -> Claim:
    if fixed.empty:
        return _not_evaluated("C2", "no fixed-N rows at delta_los = 0")
    best = _best_fixed(fixed) if best is None else best
    hs = sorted(best["h_uav"].unique())
    lo, hi = (20.0, 30.0) if {20.0, 30.0} <= set(hs) else (hs[0], hs[-1])
    if lo == hi:
        return _not_evaluated("C2", "only one height in the rows")
    at = _by_hr(_rows(best))
    per = []
    for r in sorted(best["spacing"].unique()):
        a, b = at.get((lo, r)), at.get((hi, r))
        if a is None or b is None:
            continue
        per.append(
            ct.HeightComparison(
                spacing=float(r),
                h_low=float(lo),
                h_high=float(hi),
                rmse_low=_f(a.rmse),
                rmse_high=_f(b.rmse),
                ci_low=_ci(a.rmse_lo, a.rmse_hi),
                ci_high=_ci(b.rmse_lo, b.rmse_hi),
                margin=_f(b.rmse - a.rmse),
                noise=_noise(a.rmse_lo, a.rmse_hi, b.rmse_lo, b.rmse_hi),
            )
        )
    if not per:
        return _not_evaluated("C2", f"no spacing with both h = {lo:g} and {hi:g} m")
    worst = max(per, key=lambda p: p.margin)
    ok = all(p.margin < 0 for p in per)
    fails = [p for p in per if p.margin >= 0]
    if ok:
        text = (
            f"supported: h = {hi:g} m is better at every R; smallest advantage "
            f"{-worst.margin:.3f} m at R = {worst.spacing:g} m"
        )
    else:
        text = (
            f"not supported at {len(fails)} of {len(per)} R: worst at R = "
            f"{worst.spacing:g} m, where h = {hi:g} m is {worst.margin:.3f} m worse "
            f"({worst.rmse_high:.3f} vs {worst.rmse_low:.3f} m)"
        )
    ev = ct.C2Evidence(
        heights=(float(lo), float(hi)),
        worst_margin=worst.margin,
        worst_noise=worst.noise,
        resolved=_resolved(worst.margin, worst.noise),
        per_spacing=tuple(per),
    )
    return Claim("C2", ok, True, text, evidence=ev, counts=_counts(fixed))


def _neg(ci: Interval) -> Interval:
    lo, hi = ci
    return (None if hi is None else -hi, None if lo is None else -lo)


def _c3(st: pd.DataFrame, paired: pd.DataFrame | None = None) -> Claim:
    fixed = st[st["selector"] == "fixed"]
    alg = st[st["selector"] == "alg1"]
    if fixed.empty or alg.empty:
        return _not_evaluated("C3", "needs fixed-N and alg1 rows at delta_los = 0")
    n_hi = int(fixed["n_fixed"].max())
    pn = _paired_noise(paired, ("alg1", None), ("fixed", n_hi), ["h_uav", "spacing"])
    per: list[ct.Alg1VsLargestN] = []
    excluded: list[ct.Alg1VsLargestN] = []
    at_max = _by_hr(r for r in _rows(fixed) if r.n_fixed == n_hi)
    for a in _rows(alg.sort_values(["h_uav", "spacing"])):
        f = at_max.get((a.h_uav, a.spacing))
        if f is None:
            continue
        p = pn.get((float(a.h_uav), float(a.spacing)))
        rec = ct.Alg1VsLargestN(
            h_uav=float(a.h_uav),
            spacing=float(a.spacing),
            n_max=n_hi,
            rmse_alg1=_f(a.rmse),
            rmse_alg1_ci=_ci(a.rmse_lo, a.rmse_hi),
            rmse_n_max=_f(f.rmse),
            rmse_n_max_ci=_ci(f.rmse_lo, f.rmse_hi),
            rmse_margin=_f(a.rmse - f.rmse),
            noise=p[0] if p else _noise(a.rmse_lo, a.rmse_hi, f.rmse_lo, f.rmse_hi),
            mean_n_alg1=_f(a.mean_n, 3),
            nonfinite_alg1=int(a.nonfinite),
            holds=bool(a.rmse <= f.rmse and a.mean_n < n_hi),
            paired_mse_diff=p[1] if p else None,
            paired_mse_ci=p[2] if p else (None, None),
        )
        (excluded if (a.h_uav, a.spacing) == _EXCLUDED_C3 else per).append(rec)
    if not per:
        return _not_evaluated("C3", f"no (h, R) with both alg1 and fixed N = {n_hi}")
    fails = [p for p in per if not p.holds]
    worst = max(per, key=lambda p: p.rmse_margin)
    ok = not fails
    if ok:
        text = (
            f"supported at all {len(per)} (h, R): Algorithm 1 at most N = {n_hi}'s RMSE, "
            f"closest at {_hr(worst.h_uav, worst.spacing)} ({worst.rmse_margin:+.3f} m); "
            f"mean N {min(p.mean_n_alg1 for p in per):.1f}..{max(p.mean_n_alg1 for p in per):.1f}"
        )
    else:
        bits = []
        for p in fails:
            why = []
            if p.rmse_margin > 0:
                why.append(f"RMSE {p.rmse_margin:.3f} m above N = {n_hi}")
            if p.mean_n_alg1 >= n_hi:
                why.append(f"mean N {p.mean_n_alg1:.2f}")
            bits.append(f"{_hr(p.h_uav, p.spacing)}: {', '.join(why)}")
        text = f"not supported at {len(fails)} of {len(per)} (h, R): " + "; ".join(bits)
    ev = ct.C3Evidence(
        n_compared=n_hi,
        worst_rmse_margin=worst.rmse_margin,
        worst_noise=worst.noise,
        resolved=_resolved(worst.rmse_margin, worst.noise),
        per_config=tuple(per),
        excluded=tuple(excluded),
    )
    return Claim("C3", ok, True, text, evidence=ev, counts=_counts(alg))


def _c4(st: pd.DataFrame | None, name: str, paired: pd.DataFrame | None = None) -> Claim:
    """C4 from the ``alg1`` and ``empirical`` groups of one experiment pooled per (h, R,
    delta_los, selector), or None when the experiment has no rows of this variant."""
    if st is None:
        return _not_evaluated("C4", f"no rows of experiment {name!r} for this variant")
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
    pn = _paired_noise(
        paired, ("alg1", None), ("empirical", None), ["h_uav", "spacing", "delta_los"]
    )
    per = []
    for (h, r, d), w in wide.iterrows():
        if not np.isclose(d, d_lo):
            continue
        p = pn.get((float(h), float(r), float(d)))
        per.append(
            ct.Alg1VsEmpirical(
                h_uav=float(h),
                spacing=float(r),
                rmse_alg1=_f(w[("rmse", "alg1")]),
                rmse_alg1_ci=_ci(w[("rmse_lo", "alg1")], w[("rmse_hi", "alg1")]),
                rmse_empirical=_f(w[("rmse", "empirical")]),
                rmse_empirical_ci=_ci(w[("rmse_lo", "empirical")], w[("rmse_hi", "empirical")]),
                empirical_n=_f(w[("mean_n", "empirical")], 3),
                mean_n_alg1=_f(w[("mean_n", "alg1")], 3),
                margin=_f(w[("rmse", "alg1")] - w[("rmse", "empirical")]),
                noise=p[0]
                if p
                else _noise(
                    w[("rmse_lo", "alg1")],
                    w[("rmse_hi", "alg1")],
                    w[("rmse_lo", "empirical")],
                    w[("rmse_hi", "empirical")],
                ),
                paired_mse_diff=p[1] if p else None,
                paired_mse_ci=p[2] if p else (None, None),
            )
        )
    margins = wide[("rmse", "alg1")] - wide[("rmse", "empirical")]
    by_delta = (margins < 0).groupby(level="delta_los").agg(["sum", "size"])
    mean_margin = margins.groupby(level="delta_los").mean()
    sweep = tuple(
        ct.DeltaSweep(
            delta_los=_f(d, 3),
            alg1_wins=int(row["sum"]),
            configs=int(row["size"]),
            mean_margin=_f(mean_margin.loc[d]),
        )
        for d, row in by_delta.iterrows()
    )
    worst = max(per, key=lambda p: p.margin)
    fails = [p for p in per if p.margin >= 0]
    ok = not fails
    where = _hr(worst.h_uav, worst.spacing)
    if ok:
        text = (
            f"supported at delta_los = {d_lo:+.1f}: Algorithm 1 below the empirical N at all "
            f"{len(per)} (h, R); smallest advantage {-worst.margin:.3f} m at {where}"
        )
    else:
        text = (
            f"not supported at delta_los = {d_lo:+.1f}: Algorithm 1 is not below the "
            f"empirical N at {len(fails)} of {len(per)} (h, R); worst at {where}, "
            f"{worst.margin:+.3f} m ({worst.rmse_alg1:.3f} vs {worst.rmse_empirical:.3f} m)"
        )
    ev = ct.C4Evidence(
        delta_los=d_lo,
        worst_margin=worst.margin,
        worst_noise=worst.noise,
        resolved=_resolved(worst.margin, worst.noise),
        per_config=tuple(per),
        by_delta_los=sweep,
    )
    return Claim(
        "C4", ok, True, text, evidence=ev, counts=_counts(st[np.isclose(st["delta_los"], d_lo)])
    )
