"""The claims as typed records: their evidence, verdicts and JSON form.

:class:`Claim` and the evidence classes of C1-C4 (:mod:`hexloc.results.claims` computes
them per variant, :mod:`hexloc.results.claims_paper` evaluates each); ``to_dict``
gives the form ``summary.json`` has always had, and :func:`verdict` and
:func:`deciding_margin` read that form back. Also the small helpers every claim family
uses to round numbers for JSON and to take the delta_los = 0 groups.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
import pandas as pd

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


Interval = tuple[float | None, float | None]


def _f(x: Any, nd: int = 4) -> float | None:
    """A JSON-friendly rounded float (None for NaN)."""
    if x is None:
        return None
    x = float(x)
    return round(x, nd) if math.isfinite(x) else None


def _ci(lo: Any, hi: Any) -> Interval:
    return (_f(lo), _f(hi))


def _at_zero(df: pd.DataFrame) -> pd.DataFrame:
    if "delta_los" not in df:
        return df
    return df[np.isclose(df["delta_los"].astype(float), 0.0)]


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


class _ByLargestN(_Record):
    """A record whose keys name the largest fixed N it compares with (``rmse_n_max`` is
    ``rmse_n20`` in JSON when ``n_max`` is 20); ``n_max`` itself is not a key."""

    n_max: int

    def to_dict(self) -> dict[str, Any]:
        n = f"n{self.n_max}"
        return {
            f.name.replace("n_max", n): _plain(getattr(self, f.name))
            for f in fields(self)  # type: ignore[arg-type]
            if f.name != "n_max"
        }


@dataclass(frozen=True)
class Counts(_Record):
    """Trials behind a claim: all, left out (no finite estimate), kept but not converged."""

    trials: int
    nonfinite: int
    not_converged: int


@dataclass(frozen=True)
class BestFixedN(_ByLargestN):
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
class Alg1VsLargestN(_ByLargestN):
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
