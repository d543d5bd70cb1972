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

The results are typed records (:class:`Claim` and its evidence classes, defined in
:mod:`hexloc.results.claim_types`); ``to_dict`` gives the JSON form ``summary.json`` has
always had. The four evaluators are in :mod:`hexloc.results.claims_paper`, the optimum
under each weighting in :mod:`hexloc.results.claims_optimum`; this module selects a
variant, calls them, and repeats the claims per variant (:func:`robustness`).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import pandas as pd

from hexloc.results import stats
from hexloc.results.claim_types import (
    CLAIM_STATEMENTS,
    VERDICTS,
    Alg1VsEmpirical,
    Alg1VsLargestN,
    BestFixedN,
    C1Evidence,
    C2Evidence,
    C3Evidence,
    C4Evidence,
    Claim,
    Counts,
    DeltaSweep,
    Evidence,
    HeightComparison,
    Interval,
    _at_zero,
    deciding_margin,
    verdict,
)
from hexloc.results.claims_optimum import Optimum, WeightingBest, optimum_under_weighting
from hexloc.results.claims_paper import _best_fixed, _c1, _c2, _c3, _c4, _not_evaluated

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
    "Evidence",
    "HeightComparison",
    "Interval",
    "Optimum",
    "Robustness",
    "Survival",
    "Variant",
    "WeightingBest",
    "compute_claims",
    "deciding_margin",
    "moments_of_rows",
    "optimum_under_weighting",
    "paper_claims",
    "robustness",
    "roles",
    "verdict",
]

# -- evaluation ------------------------------------------------------------------------

#: The moments' variant columns, and the paired sums' column for each (their ``a`` side;
#: the pairs compared have the same solver and weights on both sides).
_VARIANT = ("solver", "weights", "measurement")
_PAIRED_VARIANT = {"solver_a": "solver", "weights_a": "weights", "measurement": "measurement"}


def moments_of_rows(rows: pd.DataFrame) -> pd.DataFrame:
    """Group moments of per-trial rows, grouped by every group column they have."""
    from hexloc.results.schema import GROUP_COLUMNS, OPTIONAL_GROUP_COLUMNS

    keys = [k for k in [*GROUP_COLUMNS, *OPTIONAL_GROUP_COLUMNS] if k in rows.columns]
    return stats.row_moments(rows, keys)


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
    sel = _only(moments, (("solver", solver), ("weights", weights), ("measurement", measurement)))
    pv = None
    if paired is not None and not paired.empty:
        pv = _only(
            paired, (("solver_a", solver), ("weights_a", weights), ("measurement", measurement))
        )
    return _Pooled(sel, pv).claims(solver, weights, measurement, setup1, setup2)


def _only(df: pd.DataFrame, values: Sequence[tuple[str, str]]) -> pd.DataFrame:
    """The rows of ``df`` with each of ``values``' columns that it has at its value."""
    for col, val in values:
        if col in df:
            df = df[df[col] == val]
    return df


def _split(df: pd.DataFrame, keys: list[str]) -> dict[tuple, pd.DataFrame]:
    """The rows of ``df`` per value of ``keys``, each part in ``df``'s row order."""
    if df.empty:
        return {}
    return dict(iter(df.groupby(keys, sort=False)))


class _Pooled:
    """What the claims compare, for every variant in ``moments`` and ``paired``, pooled and
    split by variant and experiment once.

    :func:`robustness` evaluates the claims for each (measurement, solver, weights):
    filtering and pooling the frames again per variant cost more than the claims
    themselves. Pooling with the variant and experiment as extra group keys sums the same
    rows in the same order for every group, so each statistic is the same to the last bit
    as from the variant's rows alone.
    """

    def __init__(self, moments: pd.DataFrame, paired: pd.DataFrame | None) -> None:
        if paired is not None and paired.empty:
            paired = None
        self._moments = moments
        self._by = [c for c in _VARIANT if c in moments]
        keys = [*self._by, "experiment"]
        # The (variant, experiment) with any rows: C4 says so when setup 2 has none.
        self._present = set(zip(*(moments[k].tolist() for k in keys), strict=True))
        zero = stats.pool(_at_zero(moments), [*keys, "h_uav", "spacing", "selector", "n_fixed"])
        self._empty1 = zero.iloc[:0]
        self._setup1 = _split(zero, keys)
        self._pby = [c for c in _PAIRED_VARIANT if c in paired] if paired is not None else []
        self._paired = None if paired is None else _split(paired, [*self._pby, "experiment"])

    @functools.cached_property
    def _setup2(self) -> tuple[dict[tuple, pd.DataFrame], pd.DataFrame]:
        """C4's groups per (variant, experiment), and the empty frame for one without."""
        # Pooled only when C4 is evaluated: setup 1 alone needs no delta_los sweep.
        m = self._moments
        two = m[m["selector"].isin(["alg1", "empirical"])]
        keys = [*self._by, "experiment"]
        st = stats.pool(two, [*keys, "h_uav", "spacing", "delta_los", "selector"])
        return _split(st, keys), st.iloc[:0]

    def claims(
        self, solver: str, weights: str, measurement: str, setup1: str, setup2: str | None
    ) -> list[Claim]:
        """C1-C4 of one variant (as :func:`compute_claims`)."""
        val = {"solver": solver, "weights": weights, "measurement": measurement}
        key = tuple(val[c] for c in self._by)
        pkey = tuple(val[_PAIRED_VARIANT[c]] for c in self._pby)
        p1 = p2 = None
        if self._paired is not None:
            p1 = self._paired.get((*pkey, setup1))
            p1 = None if p1 is None else _at_zero(p1)
            p2 = self._paired.get((*pkey, setup2))
        stats1 = self._setup1.get((*key, setup1), self._empty1)
        fixed = stats1[stats1["selector"] == "fixed"]
        best = _best_fixed(fixed) if not fixed.empty else fixed
        claims = [_c1(fixed, p1, best), _c2(fixed, best), _c3(stats1, p1)]
        if setup2 is None:
            claims.append(
                _not_evaluated(
                    "C4", f"no setup-2 rows (empirical N under a delta_los sweep) for {measurement}"
                )
            )
        elif (*key, setup2) not in self._present:
            claims.append(_c4(None, setup2))
        else:
            parts, empty = self._setup2
            claims.append(_c4(parts.get((*key, setup2), empty), setup2, p2))
        what = f"{solver}/{weights}, {measurement}"
        return [
            Claim(c.id, c.supported, c.evaluated, c.summary, what, c.evidence, c.counts)
            for c in claims
        ]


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
    return _robustness(_Pooled(moments, paired), roles(moments))


def paper_claims(
    moments: pd.DataFrame,
    paired: pd.DataFrame | None = None,
    *,
    setup1: str = "setup1",
    setup2: str | None = "setup2",
    variants: Sequence[Variant] | None = None,
) -> tuple[list[Claim], Robustness]:
    """:func:`compute_claims` of the paper's variant (gd/equal, crb) and
    :func:`robustness`, as the report needs both: the moments are pooled once for the two.

    ``variants``: :func:`roles` of ``moments`` if the caller has them already.
    """
    pooled = _Pooled(moments, paired)
    paper = pooled.claims("gd", "equal", "crb", setup1, setup2)
    return paper, _robustness(pooled, roles(moments) if variants is None else variants)


def _robustness(pooled: _Pooled, todo: Sequence[Variant]) -> Robustness:
    """The claims of each variant in ``todo`` from ``pooled``, and which claims survive."""
    variants = []
    for v in todo:
        claims = pooled.claims(v.solver, v.weights, v.measurement, v.setup1, v.setup2)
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
