"""The paper's claims C1-C4 and their robustness, evaluated on a run's own statistics.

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

Every claim is computed from group *moments* (:mod:`hexloc.results.stats`): the RMSE over
the trials of a group whose error is finite, with its delta-method 95 % interval; a trial
whose solver returned no finite estimate is left out and counted (``nonfinite``), a trial
that missed its stopping rule with a finite estimate is kept (``not_converged``). Verdicts
compare point estimates, as the paper does; the evidence carries the intervals so a reader
sees when a verdict rests on a difference inside the Monte-Carlo noise. Nothing is tuned:
the thresholds are the claims' own words.

Where the compared groups share their trials (two selectors, or two fixed N, of one sweep
point: common random numbers) and the run's paired sums are given (``paired``:
:attr:`RunResults.paired <hexloc.results.RunResults.paired>`), the noise of C1, C3 and C4
is the paired one: the 95 % half-width of the RMSE difference over the shared trials
(:func:`hexloc.results.stats.paired_finalize`), and the evidence carries the paired
difference of the squared errors with its interval (``paired_mse_diff``,
``paired_mse_ci`` [m^2]). Without them, and for C2 (two heights are two sweep points,
not paired), the noise is the conservative one from the two separate intervals.

The results are typed records (:class:`Claim` and its evidence classes); ``to_dict``
gives the JSON form ``summary.json`` has always had.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
import pandas as pd

from hexloc.results import stats

__all__ = [
    "CLAIM_STATEMENTS",
    "VERDICTS",
    "Alg1VsEmpirical",
    "Alg1VsLargestN",
    "BestFixedN",
    "C1Evidence",
    "C2Evidence",
    "C3Evidence",
    "C4Evidence",
    "Claim",
    "Counts",
    "DeltaSweep",
    "HeightComparison",
    "Optimum",
    "Robustness",
    "Survival",
    "Variant",
    "WeightingBest",
    "compute_claims",
    "deciding_margin",
    "moments_of_rows",
    "optimum_under_weighting",
    "robustness",
    "verdict",
]

#: The verdicts a claim can get: the last but one when the deciding margin lies inside its
#: 95 % Monte-Carlo noise half-width (another seed could flip it; more trials settle it).
VERDICTS = ("supported", "not supported", "not resolved at this trial count", "not evaluated")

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

_EXCLUDED_C3 = (30.0, 60.0)

Interval = tuple[float | None, float | None]


def _f(x: Any, nd: int = 4) -> float | None:
    """A JSON-friendly rounded float (None for NaN)."""
    if x is None:
        return None
    x = float(x)
    return round(x, nd) if math.isfinite(x) else None


def _ci(lo: Any, hi: Any) -> Interval:
    return (_f(lo), _f(hi))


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
) -> dict[tuple, tuple[float | None, float | None, Interval, int]]:
    """Paired comparisons of selector ``a`` minus ``b`` (name, fixed N or None for any)
    in ``paired`` (already one experiment, variant and delta_los range), pooled over the
    sweep points of each ``by`` value: ``{by values: (RMSE half-width [m], MSE
    difference [m^2], its 95 % interval, paired trials)}``."""
    if paired is None or paired.empty:
        return {}

    def side(df: pd.DataFrame, s: str, sel: tuple[str, int | None]) -> pd.Series:
        ok = df[f"selector_{s}"] == sel[0]
        if sel[1] is not None:
            ok &= df[f"n_fixed_{s}"] == sel[1]
        return ok

    same = paired[
        (paired["solver_a"] == paired["solver_b"]) & (paired["weights_a"] == paired["weights_b"])
    ]
    fwd = same[side(same, "a", a) & side(same, "b", b)]
    rev = same[side(same, "a", b) & side(same, "b", a)].rename(columns={"sa": "sb", "sb": "sa"})
    both = pd.concat([fwd, rev])
    if both.empty:
        return {}
    pooled = both.groupby(by)[stats.PAIRED_COLUMNS].sum().reset_index()
    st = stats.paired_finalize(pooled)
    out = {}
    for r in st.itertuples(index=False):
        k = tuple(float(getattr(r, c)) for c in by)
        out[k] = (
            _f(r.rmse_diff_half),
            _f(r.mse_diff),
            _ci(r.mse_diff_lo, r.mse_diff_hi),
            int(r.n_pair),
        )
    return out


def _resolved(margin: float | None, noise: float | None) -> bool:
    """Whether the deciding margin is larger than its 95 % noise half-width."""
    if margin is None or noise is None:
        return False
    return abs(margin) > noise


# -- records ---------------------------------------------------------------------------


def _plain(value: Any) -> Any:
    """A record field as JSON: records by their ``to_dict``, tuples as lists."""
    if hasattr(value, "to_dict"):
        return value.to_dict()
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    return value


class _Record:
    """A record whose JSON form is its fields in order (records and tuples converted)."""

    def to_dict(self) -> dict[str, Any]:
        return {f.name: _plain(getattr(self, f.name)) for f in fields(self)}  # type: ignore[arg-type]


@dataclass(frozen=True)
class Counts(_Record):
    """Trials behind a claim: all, left out (no finite estimate), kept but not converged."""

    trials: int
    nonfinite: int
    not_converged: int


@dataclass(frozen=True)
class BestFixedN:
    """C1, one (h, R): the best fixed N and its RMSE against the largest N's. [m]"""

    h_uav: float
    spacing: float
    best_n: int
    rmse_best: float | None
    rmse_best_ci: Interval
    n_max: int
    rmse_n_max: float | None
    gain_vs_n_max: float | None
    noise: float | None
    interior: bool
    paired_mse_diff: float | None = None
    paired_mse_ci: Interval = (None, None)

    def to_dict(self) -> dict[str, Any]:
        return {
            "h_uav": self.h_uav,
            "spacing": self.spacing,
            "best_n": self.best_n,
            "rmse_best": self.rmse_best,
            "rmse_best_ci": list(self.rmse_best_ci),
            f"rmse_n{self.n_max}": self.rmse_n_max,
            f"gain_vs_n{self.n_max}": self.gain_vs_n_max,
            "noise": self.noise,
            "interior": self.interior,
            "paired_mse_diff": self.paired_mse_diff,
            "paired_mse_ci": list(self.paired_mse_ci),
        }


@dataclass(frozen=True)
class C1Evidence(_Record):
    n_range: tuple[int, int]
    distinct_best_n: tuple[int, ...]
    n_interior: int
    resolved: bool
    per_config: tuple[BestFixedN, ...]


@dataclass(frozen=True)
class HeightComparison:
    """C2, one R: the best fixed-N RMSE at the lower and the higher height. [m]"""

    spacing: float
    h_low: float
    h_high: float
    rmse_low: float | None
    rmse_high: float | None
    ci_low: Interval
    ci_high: Interval
    margin: float | None
    noise: float | None

    def to_dict(self) -> dict[str, Any]:
        lo, hi = f"{self.h_low:g}", f"{self.h_high:g}"
        return {
            "spacing": self.spacing,
            f"rmse_best_h{lo}": self.rmse_low,
            f"rmse_best_h{hi}": self.rmse_high,
            f"ci_h{lo}": list(self.ci_low),
            f"ci_h{hi}": list(self.ci_high),
            "margin": self.margin,
            "noise": self.noise,
        }


@dataclass(frozen=True)
class C2Evidence(_Record):
    heights: tuple[float, float]
    worst_margin: float | None
    worst_noise: float | None
    resolved: bool
    per_spacing: tuple[HeightComparison, ...]


@dataclass(frozen=True)
class Alg1VsLargestN:
    """C3, one (h, R): Algorithm 1 against the largest fixed N. [m]"""

    h_uav: float
    spacing: float
    n_max: int
    rmse_alg1: float | None
    rmse_alg1_ci: Interval
    rmse_n_max: float | None
    rmse_n_max_ci: Interval
    rmse_margin: float | None
    noise: float | None
    mean_n_alg1: float | None
    nonfinite_alg1: int
    holds: bool
    paired_mse_diff: float | None = None
    paired_mse_ci: Interval = (None, None)

    def to_dict(self) -> dict[str, Any]:
        return {
            "h_uav": self.h_uav,
            "spacing": self.spacing,
            "rmse_alg1": self.rmse_alg1,
            "rmse_alg1_ci": list(self.rmse_alg1_ci),
            f"rmse_n{self.n_max}": self.rmse_n_max,
            f"rmse_n{self.n_max}_ci": list(self.rmse_n_max_ci),
            "rmse_margin": self.rmse_margin,
            "noise": self.noise,
            "mean_n_alg1": self.mean_n_alg1,
            "nonfinite_alg1": self.nonfinite_alg1,
            "holds": self.holds,
            "paired_mse_diff": self.paired_mse_diff,
            "paired_mse_ci": list(self.paired_mse_ci),
        }


@dataclass(frozen=True)
class C3Evidence(_Record):
    n_compared: int
    worst_rmse_margin: float | None
    worst_noise: float | None
    resolved: bool
    per_config: tuple[Alg1VsLargestN, ...]
    excluded: tuple[Alg1VsLargestN, ...]


@dataclass(frozen=True)
class Alg1VsEmpirical(_Record):
    """C4, one (h, R) at the lowest delta_los. [m]"""

    h_uav: float
    spacing: float
    rmse_alg1: float | None
    rmse_alg1_ci: Interval
    rmse_empirical: float | None
    rmse_empirical_ci: Interval
    empirical_n: float | None
    mean_n_alg1: float | None
    margin: float | None
    noise: float | None
    paired_mse_diff: float | None = None
    paired_mse_ci: Interval = (None, None)


@dataclass(frozen=True)
class DeltaSweep(_Record):
    """C4 over the whole sweep: at one delta_los, in how many (h, R) Algorithm 1 wins."""

    delta_los: float | None
    alg1_wins: int
    configs: int
    mean_margin: float | None


@dataclass(frozen=True)
class C4Evidence(_Record):
    delta_los: float
    worst_margin: float | None
    worst_noise: float | None
    resolved: bool
    per_config: tuple[Alg1VsEmpirical, ...]
    by_delta_los: tuple[DeltaSweep, ...]


Evidence = C1Evidence | C2Evidence | C3Evidence | C4Evidence


@dataclass(frozen=True)
class Claim:
    """One claim's verdict on one variant (measurement model, solver, weights).

    ``evaluated`` is False when the statistics lack what the claim needs; then
    ``supported`` is False and the claim must be read as *not evaluated*. ``summary`` says
    in one line whether and by how much the claim holds or fails.
    """

    id: str
    supported: bool
    evaluated: bool
    summary: str
    variant: str = ""
    evidence: Evidence | None = None
    counts: Counts | None = None

    @property
    def statement(self) -> str:
        return CLAIM_STATEMENTS[self.id]

    @property
    def status(self) -> str:
        """ "supported", "not supported" or "not evaluated"."""
        if not self.evaluated:
            return "not evaluated"
        return "supported" if self.supported else "not supported"

    @property
    def resolved(self) -> bool:
        """Whether the deciding margin exceeds its Monte-Carlo noise."""
        return bool(self.evidence is not None and self.evidence.resolved)

    @property
    def verdict(self) -> str:
        """One of :data:`VERDICTS`: ``status``, or *not resolved at this trial count* for an
        evaluated claim whose deciding margin lies inside its noise half-width."""
        return verdict(self.to_dict())

    def to_dict(self) -> dict[str, Any]:
        """``{id, statement, supported, evidence}`` as in ``summary.json``."""
        ev: dict[str, Any] = {"evaluated": self.evaluated, "summary": self.summary}
        if self.evidence is not None:
            ev.update(self.evidence.to_dict())
        if self.counts is not None:
            ev.update(self.counts.to_dict())
        ev["variant"] = self.variant
        return {
            "id": self.id,
            "statement": self.statement,
            "supported": self.supported,
            "evidence": ev,
        }


def deciding_margin(evidence: dict[str, Any]) -> tuple[float | None, float | None]:
    """The margin that decides a claim and its 95 % noise half-width, from the evidence of
    the claim's JSON form (``summary.json``). [m]

    C2 and C4: the worst margin (the higher height's, or Algorithm 1's, RMSE minus the
    other's; negative supports the claim). C3: the worst RMSE margin of Algorithm 1 over the
    largest fixed N. C1: the interior best N's RMSE gain over the largest N where it stands
    out most from its noise. ``(None, None)`` where the evidence has no such margin (C1
    without an interior best N, a claim not evaluated).
    """
    if "worst_rmse_margin" in evidence:
        return evidence["worst_rmse_margin"], evidence.get("worst_noise")
    if "worst_margin" in evidence:
        return evidence["worst_margin"], evidence.get("worst_noise")
    best: tuple[float | None, float | None] = (None, None)
    score = -math.inf
    for p in evidence.get("per_config") or []:
        gain = next((v for k, v in p.items() if k.startswith("gain_vs_n")), None)
        if not p.get("interior") or gain is None:
            continue
        noise = p.get("noise")
        s = gain - (noise if noise is not None else math.inf)
        if s > score or best[0] is None:
            best, score = (gain, noise), s
    return best


def verdict(claim: dict[str, Any]) -> str:
    """One of :data:`VERDICTS` for a claim in its JSON form (``summary.json``).

    *not evaluated* when the statistics lack what the claim needs; *not resolved at this
    trial count* when the claim's deciding margin lies inside its 95 % noise half-width
    (the evidence's ``resolved`` is false); otherwise *supported* or *not supported*.
    A summary written before the evidence carried ``resolved`` gets a plain verdict.
    """
    ev = claim.get("evidence") or {}
    if not ev.get("evaluated", True):
        return VERDICTS[3]
    if not ev.get("resolved", True):
        return VERDICTS[2]
    return VERDICTS[0] if claim.get("supported") else VERDICTS[1]


def _not_evaluated(cid: str, why: str) -> Claim:
    return Claim(cid, supported=False, evaluated=False, summary=f"not evaluated: {why}")


# -- evaluation ------------------------------------------------------------------------


def moments_of_rows(rows: pd.DataFrame) -> pd.DataFrame:
    """Group moments of per-trial rows, grouped by every group column they have."""
    from hexloc.results.schema import GROUP_COLUMNS, OPTIONAL_GROUP_COLUMNS

    keys = [k for k in [*GROUP_COLUMNS, *OPTIONAL_GROUP_COLUMNS] if k in rows.columns]
    return stats.row_moments(rows, keys)


def _counts(df: pd.DataFrame) -> Counts:
    return Counts(
        int(df["trials"].sum()), int(df["nonfinite"].sum()), int(df["not_converged"].sum())
    )


def _at_zero(df: pd.DataFrame) -> pd.DataFrame:
    if "delta_los" not in df:
        return df
    return df[np.isclose(df["delta_los"].astype(float), 0.0)]


def compute_claims(
    moments: pd.DataFrame,
    *,
    solver: str = "gd",
    weights: str = "equal",
    measurement: str = "crb",
    setup1: str = "setup1",
    setup2: str | None = "setup2",
    paired: pd.DataFrame | None = None,
) -> list[Claim]:
    """The paper's claims C1-C4 from group moments.

    Parameters
    ----------
    moments : DataFrame
        Group keys (``experiment``, ``h_uav``, ``spacing``, ``delta_los``, ``selector``,
        ``n_fixed`` with -1 for none, optional ``solver``, ``weights``, ``measurement``)
        and :data:`~hexloc.results.stats.MOMENT_COLUMNS`: :attr:`RunResults.moments
        <hexloc.results.RunResults.moments>` or :func:`moments_of_rows`.
    solver, weights, measurement : str
        The variant evaluated (the paper's: ``gd``, ``equal``, ``crb``).
    setup1 : str
        Experiment with the fixed-N and ``alg1`` groups at delta_los = 0 (C1-C3).
    setup2 : str or None
        Experiment with the ``empirical`` and ``alg1`` groups over delta_los (C4).
    paired : DataFrame, optional
        The run's paired sums (:attr:`RunResults.paired
        <hexloc.results.RunResults.paired>`): C1, C3 and C4 then judge their margins
        against the paired noise (module docstring).

    Notes
    -----
    The best fixed N of an (h, R) is the N with the lowest RMSE; "N = 20" in C3 is the
    largest fixed N present (20 in the paper's runs), and "strictly inside" in C1 means
    strictly between the smallest and the largest fixed N present. Groups of other sweep
    axes of the same (h, R) are pooled.
    """
    sel = moments
    for col, val in (("solver", solver), ("weights", weights), ("measurement", measurement)):
        if col in sel:
            sel = sel[sel[col] == val]
    p1 = p2 = None
    if paired is not None and not paired.empty:
        pv = paired
        for col, val in (
            ("solver_a", solver),
            ("weights_a", weights),
            ("measurement", measurement),
        ):
            if col in pv:
                pv = pv[pv[col] == val]
        p1 = _at_zero(pv[pv["experiment"] == setup1])
        p2 = pv[pv["experiment"] == setup2]
    m1 = _at_zero(sel[sel["experiment"] == setup1])
    stats1 = stats.pool(m1, ["h_uav", "spacing", "selector", "n_fixed"])
    fixed = stats1[stats1["selector"] == "fixed"]
    claims = [_c1(fixed, p1), _c2(fixed), _c3(stats1, p1)]
    if setup2 is None:
        claims.append(
            _not_evaluated(
                "C4", f"no setup-2 rows (empirical N under a delta_los sweep) for {measurement}"
            )
        )
    else:
        claims.append(_c4(sel[sel["experiment"] == setup2], setup2, p2))
    what = f"{solver}/{weights}, {measurement}"
    return [
        Claim(c.id, c.supported, c.evaluated, c.summary, what, c.evidence, c.counts) for c in claims
    ]


def _best_fixed(fixed: pd.DataFrame) -> pd.DataFrame:
    ok = fixed[np.isfinite(fixed["rmse"])]
    idx = ok.groupby(["h_uav", "spacing"])["rmse"].idxmin()
    return ok.loc[idx].sort_values(["h_uav", "spacing"])


def _hr(h: float, r: float) -> str:
    return f"(h={h:g}, R={r:g})"


def _c1(fixed: pd.DataFrame, paired: pd.DataFrame | None = None) -> Claim:
    if fixed.empty:
        return _not_evaluated("C1", "no fixed-N rows at delta_los = 0")
    n_lo, n_hi = int(fixed["n_fixed"].min()), int(fixed["n_fixed"].max())
    if n_hi - n_lo < 2:
        return _not_evaluated("C1", f"fixed N only {n_lo}..{n_hi}: no interior N")
    per = []
    for b in _best_fixed(fixed).itertuples():
        here = fixed[(fixed["h_uav"] == b.h_uav) & (fixed["spacing"] == b.spacing)]
        at_hi = here[here["n_fixed"] == n_hi]
        r_hi = float(at_hi["rmse"].iloc[0]) if len(at_hi) else math.nan
        noise = (
            _noise(b.rmse_lo, b.rmse_hi, at_hi["rmse_lo"].iloc[0], at_hi["rmse_hi"].iloc[0])
            if len(at_hi)
            else None
        )
        pn = _paired_noise(paired, ("fixed", int(b.n_fixed)), ("fixed", n_hi), ["h_uav", "spacing"])
        p = pn.get((float(b.h_uav), float(b.spacing)))
        if p is not None:
            noise = p[0]
        per.append(
            BestFixedN(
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
    ev = C1Evidence(
        n_range=(n_lo, n_hi),
        distinct_best_n=tuple(best_ns),
        n_interior=len(interior),
        resolved=any((p.gain_vs_n_max or 0.0) > (p.noise or math.inf) for p in interior),
        per_config=tuple(per),
    )
    text = ("supported: " if ok else "not supported: ") + "; ".join(parts)
    return Claim("C1", ok, True, text, evidence=ev, counts=_counts(fixed))


def _c2(fixed: pd.DataFrame) -> Claim:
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
            HeightComparison(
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
    ev = C2Evidence(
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
    per: list[Alg1VsLargestN] = []
    excluded: list[Alg1VsLargestN] = []
    for a in alg.sort_values(["h_uav", "spacing"]).itertuples():
        f = fixed[
            (fixed["h_uav"] == a.h_uav)
            & (fixed["spacing"] == a.spacing)
            & (fixed["n_fixed"] == n_hi)
        ]
        if f.empty:
            continue
        f = f.iloc[0]
        p = pn.get((float(a.h_uav), float(a.spacing)))
        rec = Alg1VsLargestN(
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
    ev = C3Evidence(
        n_compared=n_hi,
        worst_rmse_margin=worst.rmse_margin,
        worst_noise=worst.noise,
        resolved=_resolved(worst.rmse_margin, worst.noise),
        per_config=tuple(per),
        excluded=tuple(excluded),
    )
    return Claim("C3", ok, True, text, evidence=ev, counts=_counts(alg))


def _c4(m2: pd.DataFrame, name: str, paired: pd.DataFrame | None = None) -> Claim:
    if m2.empty:
        return _not_evaluated("C4", f"no rows of experiment {name!r} for this variant")
    keys = ["h_uav", "spacing", "delta_los", "selector"]
    st = stats.pool(m2[m2["selector"].isin(["alg1", "empirical"])], keys)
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
            Alg1VsEmpirical(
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
        DeltaSweep(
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
    ev = C4Evidence(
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


# -- robustness ------------------------------------------------------------------------


@dataclass(frozen=True)
class Variant:
    """One (measurement, solver, weights) with its experiments and the four claims."""

    measurement: str
    solver: str
    weights: str
    setup1: str
    setup2: str | None
    claims: tuple[Claim, ...] = ()

    @property
    def label(self) -> str:
        return f"{self.measurement}, {self.solver}/{self.weights}"

    def to_dict(self) -> dict[str, Any]:
        return {
            "measurement": self.measurement,
            "solver": self.solver,
            "weights": self.weights,
            "setup1": self.setup1,
            "setup2": self.setup2,
            "claims": [
                {
                    "id": c.id,
                    "status": c.status,
                    "supported": c.supported if c.evaluated else None,
                    "summary": c.summary,
                }
                for c in self.claims
            ],
        }


@dataclass(frozen=True)
class Survival:
    """Whether a claim holds in every variant where it was evaluated."""

    evaluated_in: int
    of: int
    survives: bool
    fails_in: tuple[str, ...]
    not_evaluated_in: tuple[str, ...]

    def to_dict(self) -> dict[str, Any]:
        return {
            "evaluated_in": self.evaluated_in,
            "of": self.of,
            "survives": self.survives,
            "fails_in": list(self.fails_in),
            "not_evaluated_in": list(self.not_evaluated_in),
        }


@dataclass(frozen=True)
class Robustness:
    variants: tuple[Variant, ...]
    survives: dict[str, Survival] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "variants": [v.to_dict() for v in self.variants],
            "survives": {k: s.to_dict() for k, s in self.survives.items()},
        }


def roles(moments: pd.DataFrame) -> list[Variant]:
    """Variants to evaluate: per measurement model, the setup-1-like experiment (fixed-N
    groups; ``setup1`` preferred), the setup-2-like one (``empirical`` groups; ``setup2``
    preferred), and every (solver, weights) pair present (the paper's gd/equal first)."""
    if moments.empty:
        return []
    has_fixed = (
        moments[moments["selector"] == "fixed"].groupby("measurement")["experiment"].unique()
    )
    has_emp = (
        moments[moments["selector"] == "empirical"].groupby("measurement")["experiment"].unique()
    )
    pairs = moments[["measurement", "solver", "weights"]].drop_duplicates()

    def pick(names: Sequence[str], prefer: str) -> str:
        names = sorted(names)
        return prefer if prefer in names else names[0]

    order = {"crb": 0, "crb_dense": 1, "waveform": 2}
    out = []
    for m in sorted(has_fixed.index, key=lambda m: (order.get(m, 9), m)):
        s1 = pick(has_fixed[m], "setup1")
        s2 = pick(has_emp[m], "setup2") if m in has_emp.index else None
        ps = pairs[pairs["measurement"] == m]
        for s, w in sorted(
            zip(ps.solver, ps.weights, strict=True),
            key=lambda p: (0 if p == ("gd", "equal") else 1, *p),
        ):
            out.append(Variant(m, s, w, s1, s2))
    return out


def robustness(moments: pd.DataFrame, paired: pd.DataFrame | None = None) -> Robustness:
    """The claims re-evaluated for every measurement model and solver/weights present
    (``paired``: as for :func:`compute_claims`)."""
    variants = []
    for v in roles(moments):
        claims = compute_claims(
            moments,
            solver=v.solver,
            weights=v.weights,
            measurement=v.measurement,
            setup1=v.setup1,
            setup2=v.setup2,
            paired=paired,
        )
        variants.append(
            Variant(v.measurement, v.solver, v.weights, v.setup1, v.setup2, tuple(claims))
        )
    survives = {}
    for cid in CLAIM_STATEMENTS:
        ev = [(v, c) for v in variants for c in v.claims if c.id == cid]
        done = [(v, c) for v, c in ev if c.evaluated]
        fails = tuple(v.label for v, c in done if not c.supported)
        survives[cid] = Survival(
            evaluated_in=len(done),
            of=len(ev),
            survives=bool(done) and not fails,
            fails_in=fails,
            not_evaluated_in=tuple(v.label for v, c in ev if not c.evaluated),
        )
    return Robustness(tuple(variants), survives)


# -- the optimum in N under each weighting ---------------------------------------------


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
