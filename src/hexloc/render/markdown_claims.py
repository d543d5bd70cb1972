"""The paper's part of ``report.md``: claims, robustness, the optimum in N, discussion.

Made from the typed claim records of :mod:`hexloc.results.claims` (:func:`paper_section`);
:func:`hexloc.render.markdown.draft_markdown` places :func:`paper_text` after the summary
of a run of the paper's experiments, and offers :class:`PaperSection` and
:func:`paper_section` too.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from hexloc.render._text import fmt
from hexloc.results import RunResults
from hexloc.results.claims import (
    CLAIM_STATEMENTS,
    C1Evidence,
    C2Evidence,
    C3Evidence,
    C4Evidence,
    Claim,
    Optimum,
    Robustness,
)

__all__ = ["PaperSection", "paper_section", "paper_text"]


def _claims_table(claims: Sequence[Claim]) -> list[str]:
    out = ["| Claim | Statement | Supported | Evidence |", "|---|---|---|---|"]
    for c in claims:
        mark = {"supported": "**yes**", "not supported": "**no**"}.get(c.status, "not evaluated")
        cnt = (
            f" ({c.counts.trials} trials; {c.counts.nonfinite} non-finite left out; "
            f"{c.counts.not_converged} not converged kept)"
            if c.counts is not None
            else ""
        )
        out.append(f"| {c.id} | {c.statement} | {mark} | {c.summary}{cnt} |")
    return out


def _ci(ci: tuple[Any, Any]) -> str:
    return f"({fmt(ci[0])}-{fmt(ci[1])})"


def _claim_details(claims: Sequence[Claim]) -> list[str]:
    out: list[str] = []
    for c in claims:
        ev = c.evidence
        if not c.evaluated or ev is None:
            continue
        out += ["", f"**{c.id}** ({c.variant})", ""]
        if isinstance(ev, C1Evidence):
            n_hi = ev.n_range[1]
            out += [
                f"| h [m] | R [m] | best N | RMSE at best N [m] (95 % CI) | RMSE at N = {n_hi}"
                " [m] | gain [m] |",
                "|---|---|---|---|---|---|",
            ]
            for p in ev.per_config:
                out.append(
                    f"| {p.h_uav:g} | {p.spacing:g} | {p.best_n} | {fmt(p.rmse_best)} "
                    f"{_ci(p.rmse_best_ci)} | {fmt(p.rmse_n_max)} | {fmt(p.gain_vs_n_max)} |"
                )
        elif isinstance(ev, C2Evidence):
            lo, hi = ev.heights
            out += [
                f"| R [m] | best RMSE, h = {lo:g} m [m] | best RMSE, h = {hi:g} m [m] | "
                f"h = {hi:g} minus h = {lo:g} [m] |",
                "|---|---|---|---|",
            ]
            for p in ev.per_spacing:
                out.append(
                    f"| {p.spacing:g} | {fmt(p.rmse_low)} | {fmt(p.rmse_high)} | {fmt(p.margin)} |"
                )
        elif isinstance(ev, C3Evidence):
            n = ev.n_compared
            out += [
                f"| h [m] | R [m] | RMSE alg1 [m] (95 % CI) | RMSE N = {n} [m] (95 % CI) | "
                f"alg1 minus N = {n} [m] (noise) | paired e^2 difference [m^2] (95 % CI) | "
                "mean N alg1 | holds |",
                "|---|---|---|---|---|---|---|---|",
            ]
            for p, tag in [(p, "") for p in ev.per_config] + [
                (p, " (excluded)") for p in ev.excluded
            ]:
                out.append(
                    f"| {p.h_uav:g} | {p.spacing:g}{tag} | {fmt(p.rmse_alg1)} "
                    f"{_ci(p.rmse_alg1_ci)} | {fmt(p.rmse_n_max)} {_ci(p.rmse_n_max_ci)} | "
                    f"{fmt(p.rmse_margin)} (+-{fmt(p.noise)}) | {fmt(p.paired_mse_diff)} "
                    f"{_ci(p.paired_mse_ci)} | {fmt(p.mean_n_alg1, 2)} | "
                    f"{'yes' if p.holds else 'no'} |"
                )
        elif isinstance(ev, C4Evidence):
            out += [
                f"At delta_los = {ev.delta_los:+.1f}:",
                "",
                "| h [m] | R [m] | RMSE alg1 [m] (95 % CI) | RMSE empirical [m] (95 % CI) | "
                "empirical N | mean N alg1 | alg1 minus empirical [m] (noise) | paired e^2 "
                "difference [m^2] (95 % CI) |",
                "|---|---|---|---|---|---|---|---|",
            ]
            for p in ev.per_config:
                out.append(
                    f"| {p.h_uav:g} | {p.spacing:g} | {fmt(p.rmse_alg1)} "
                    f"{_ci(p.rmse_alg1_ci)} | {fmt(p.rmse_empirical)} "
                    f"{_ci(p.rmse_empirical_ci)} | {fmt(p.empirical_n, 0)} | "
                    f"{fmt(p.mean_n_alg1, 2)} | {fmt(p.margin)} (+-{fmt(p.noise)}) | "
                    f"{fmt(p.paired_mse_diff)} {_ci(p.paired_mse_ci)} |"
                )
            out += [
                "",
                "Over the whole sweep (how many (h, R) Algorithm 1 wins, mean of alg1 minus "
                "empirical):",
                "",
                "| delta_los | alg1 wins | mean difference [m] |",
                "|---|---|---|",
            ]
            for s in ev.by_delta_los:
                out.append(
                    f"| {s.delta_los:+.1f} | {s.alg1_wins} of {s.configs} | {fmt(s.mean_margin)} |"
                )
    return out


def _robustness_table(rob: Robustness) -> list[str]:
    ids = list(CLAIM_STATEMENTS)
    out = [
        "| Measurement | Solver/weights | Experiments | " + " | ".join(ids) + " |",
        "|---|---|---|" + "---|" * len(ids),
    ]
    short = {"supported": "yes", "not supported": "**no**", "not evaluated": "n/e"}
    for v in rob.variants:
        cells = [short[c.status] for c in v.claims]
        exps = v.setup1 + (f", {v.setup2}" if v.setup2 else "")
        out.append(
            f"| {v.measurement} | {v.solver}/{v.weights} | {exps} | " + " | ".join(cells) + " |"
        )
    out += ["", "yes: supported; **no**: not supported; n/e: not evaluated (no data for it).", ""]
    for cid, s in rob.survives.items():
        if s.evaluated_in == 0:
            out.append(f"- {cid}: not evaluated in any variant.")
        elif s.survives:
            out.append(
                f"- {cid} survives: supported in all {s.evaluated_in} variants where it was "
                "evaluated"
                + (
                    f" (not evaluated: {'; '.join(s.not_evaluated_in)})"
                    if s.not_evaluated_in
                    else ""
                )
                + "."
            )
        else:
            out.append(
                f"- {cid} does not survive: fails in {len(s.fails_in)} of "
                f"{s.evaluated_in} evaluated variants ({'; '.join(s.fails_in)})."
            )
    out += ["", "Failing or unevaluated cases, one line each:", ""]
    for v in rob.variants:
        for c in v.claims:
            if c.status != "supported":
                out.append(f"- {v.label}, {c.id}: {c.summary}")
    return out


def _optimum_table(opt: Sequence[Optimum]) -> list[str]:
    if not opt:
        return ["No fixed-N rows: nothing to compare."]
    pairs = list(dict.fromkeys((b.solver, b.weights) for o in opt for b in o.best))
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
            b = [x for x in o.best if (x.solver, x.weights) == (s, w)]
            cells.append(f"{b[0].best_n} ({fmt(b[0].crlb_at_best_n)})" if b else "-")
        out.append(
            f"| {o.measurement} | {o.h_uav:g} | {o.spacing:g} | "
            + " | ".join(cells)
            + f" | {fmt(o.crlb_n_min)} / {fmt(o.crlb_n_max)} | "
            f"{'yes' if o.crlb_monotone else 'no'} |"
        )
    return out


def _per_trial_efficiency(res: RunResults) -> list[str]:
    """Per solver/weights, the range over the fixed-N groups at delta_los = 0 (every sweep
    point and measurement) of the median per-trial ratio e / sqrt(trace CRLB), at the
    smallest and the largest N, beside the ratio of means at the same groups."""
    st = res.stats()
    st = st[(st["selector"] == "fixed") & np.isfinite(st["ratio_median"].to_numpy(dtype=float))]
    if "delta_los" in st:
        st = st[np.isclose(st["delta_los"].astype(float), 0.0)]
    if st.empty:
        return []

    def span(g: pd.DataFrame, col: str, n: int) -> str:
        v = g.loc[g["n_fixed"] == n, col].to_numpy(dtype=float)
        return f"{np.nanmin(v):.2f}..{np.nanmax(v):.2f}"

    out = []
    for (s, w), g in st.groupby(["solver", "weights"], sort=False):
        lo_n, hi_n = int(g["n_fixed"].min()), int(g["n_fixed"].max())
        out.append(
            f"- {s}/{w}, per trial: the median of e / sqrt(trace CRLB) over each group's "
            f"trials is {span(g, 'ratio_median', hi_n)} at N = {hi_n} and "
            f"{span(g, 'ratio_median', lo_n)} at N = {lo_n} (RMSE / RMS CRLB of the same "
            f"groups: {span(g, 'ratio', hi_n)} and {span(g, 'ratio', lo_n)}). For an "
            "efficient estimator with Gaussian errors the median lies between 0.67 and "
            "0.89; unlike the ratio of means it is not dragged down by the few trials whose "
            "nearly singular geometry has a huge bound."
        )
    return out


def _optimum_text(opt: Sequence[Optimum]) -> list[str]:
    out = []
    for s, w in dict.fromkeys((b.solver, b.weights) for o in opt for b in o.best):
        bs = [(o, b) for o in opt for b in o.best if (b.solver, b.weights) == (s, w)]
        inter = sum(b.interior for _, b in bs)
        at_max = sum(b.best_n == o.n_range[1] for o, b in bs)
        out.append(
            f"- {s}/{w}: best fixed N strictly interior in {inter} of {len(bs)} "
            f"(measurement, h, R); at the largest N in {at_max}."
        )
        r_hi = [b.ratio_at_n_max for _, b in bs if b.ratio_at_n_max is not None]
        r_lo = [b.ratio_at_n_min for _, b in bs if b.ratio_at_n_min is not None]
        if r_hi and r_lo:
            out.append(
                f"  RMSE / RMS CRLB at the largest N: {min(r_hi):.2f}..{max(r_hi):.2f}; "
                f"at the smallest N: {min(r_lo):.2f}..{max(r_lo):.2f}."
            )
    mono = sum(o.crlb_monotone for o in opt)
    out.append(
        f"- The CRLB (model's own std, i.e. ideal weighting) is non-increasing in N within "
        f"its 95 % interval in {mono} of {len(opt)} (measurement, h, R)."
    )
    return out


def _selector_notes(res: RunResults) -> list[str]:
    """Facts about the selectors that the claims do not cover, from the run's statistics."""
    out: list[str] = []
    t = res.table
    if t.empty:
        return out
    mask = (
        (t["measurement"] == "crb")
        & np.isclose(t["delta_los"].astype(float), 0.0)
        & (t["solver"] == "gd")
        & (t["weights"] == "equal")
    )
    st = res.pooled(["h_uav", "spacing", "selector"], mask)
    piv = st.pivot_table(index=["h_uav", "spacing"], columns="selector", values=["rmse", "mean_n"])
    if ("rmse", "objective") in piv and ("rmse", "alg1") in piv:
        d = piv[("rmse", "objective")] - piv[("rmse", "alg1")]
        n = piv[("mean_n", "objective")]
        out += [
            "",
            "The paper's objective F(N) = Phi(N)^2 / N^3 minimised on each trial's own RSSI "
            f"inputs (selector `objective`) picks {n.min():.1f} to {n.max():.1f} nodes on "
            f"average and is worse than Algorithm 1 by {d.min():+.3f} to {d.max():+.3f} m RMSE "
            "over the (h, R) of setup 1 (gd, equal, crb). Algorithm 1's N comes largely from "
            "its compensation step: since |mean(T2)| = -mean(T2) when mean(T2) <= 0, both "
            "branches of step 4 compute T2 - mean(T2), so N_opt_c is the number of T2 values "
            "below their mean, about half of N_m; the final N is the average of that and the "
            "raw count.",
        ]
    have = set(zip(t["solver"], t["weights"], strict=False))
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


def _discussion(claims: Sequence[Claim], rob: Robustness, opt: Sequence[Optimum]) -> list[str]:
    out = []
    ok = [c.id for c in claims if c.status == "supported"]
    no = [c.id for c in claims if c.status == "not supported"]
    ne = [c.id for c in claims if c.status == "not evaluated"]
    out.append(
        f"With the paper's solver as the paper ran it (gd, equal weights, crb), "
        f"{len(ok)} of 4 claims are supported ({', '.join(ok) or 'none'})"
        + (f"; not supported: {', '.join(no)}" if no else "")
        + (f"; not evaluated: {', '.join(ne)}" if ne else "")
        + ". Each verdict compares Monte-Carlo point estimates."
    )
    unres = [c for c in claims if c.evaluated and not c.resolved]
    if unres:
        bits = []
        for c in unres:
            ev = c.evidence
            if isinstance(ev, C1Evidence):
                bits.append("C1 (no interior optimum beats the largest N by more than the noise)")
                continue
            m = ev.worst_rmse_margin if isinstance(ev, C3Evidence) else ev.worst_margin
            bits.append(
                f"{c.id} (deciding margin {m:+.3f} m against a 95 % noise half-width "
                f"of {ev.worst_noise or math.nan:.3f} m)"
            )
        out.append("")
        out.append(
            "Not resolved by this run's Monte-Carlo noise, so the verdict could flip with "
            "another seed: " + "; ".join(bits) + ". The noise half-width treats the two "
            "RMSEs as independent; they are paired (same trials), so it is conservative."
        )
    surv = [k for k, v in rob.survives.items() if v.survives]
    brk = [k for k, v in rob.survives.items() if v.evaluated_in and not v.survives]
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
    c4 = rob.survives.get("C4")
    if c4 is not None and c4.not_evaluated_in:
        text += (
            " C4 needs setup-2 rows (the empirical N under a delta_los sweep), so it is not "
            f"evaluated for: {'; '.join(c4.not_evaluated_in)}."
        )
    out.append(text)
    equal = [b for o in opt for b in o.best if b.weights == "equal"]
    weighted = [b for o in opt for b in o.best if b.weights != "equal"]
    if equal and weighted:
        out.append("")
        out.append(
            f"The optimum in N: with equal weights the best fixed N is interior in "
            f"{sum(b.interior for b in equal)} of {len(equal)} cases, with SNR-based "
            f"weights in {sum(b.interior for b in weighted)} of {len(weighted)}; the CRLB, "
            f"which assumes ideal weights, is non-increasing in N in "
            f"{sum(o.crlb_monotone for o in opt)} of {len(opt)}. Where the weighted "
            "solver's best N sits at the top of the range while the equal-weights one is "
            "interior, the optimum is a property of unweighted estimation with "
            "distance-dependent errors (far nodes range worse, and equal weights let them "
            "pull the fix), not of the information the nodes carry."
        )
    small = [b.ratio_at_n_min for o in opt for b in o.best if b.ratio_at_n_min]
    if small and min(small) < 0.9:
        out += [
            "",
            f"RMSE below the CRLB (ratio down to {min(small):.2f}) at the smallest N is not a "
            "solver beating the bound: with 3-4 nodes some geometries are nearly singular, "
            "their CRLB is huge and dominates its RMS, while the solvers, started at the GPS "
            "guess and held by the altimeter term, stay biased near the truth. The CRLB bounds "
            "unbiased estimators only; the ratio of means is meaningful from about N = 5 "
            "on, the median of the per-trial ratios (in the optimum section) at every N.",
        ]
    out += [
        "",
        "Departures from the paper that matter for the numbers: the synchronisation error "
        "std is 1 ns, not the printed 1 us (300 m of range would swamp every fix); the "
        "paper's gradient-descent step rule is unpublished, so `gd` uses its own documented "
        "rule; the ranging variance follows the corrected TOA bound (with the c^-2 factor).",
    ]
    return out


class PaperSection:
    """The paper's claims evaluated on one run (typed records)."""

    def __init__(self, claims: list[Claim], robustness: Robustness, optimum: list[Optimum]) -> None:
        self.claims = claims
        self.robustness = robustness
        self.optimum = optimum

    def to_summary(self) -> dict[str, Any]:
        """The ``claims`` and ``robustness`` entries of ``summary.json``."""
        return {
            "claims": [c.to_dict() for c in self.claims],
            "robustness": {
                **self.robustness.to_dict(),
                "optimum_under_weighting": [o.to_dict() for o in self.optimum],
            },
        }


def paper_section(res: RunResults) -> PaperSection:
    """Claims, robustness and the optimum in N, from the run's group moments."""
    from hexloc.results.claims import optimum_under_weighting, paper_claims, roles

    m = res.moments
    names = [e.name for e in res.config.experiments]
    variants = roles(m)
    crb = [v for v in variants if v.measurement == "crb"]
    s1 = "setup1" if "setup1" in names else (crb[0].setup1 if crb else "setup1")
    s2 = "setup2" if "setup2" in names else (crb[0].setup2 if crb else None)
    claims, robustness = paper_claims(m, res.paired, setup1=s1, setup2=s2, variants=variants)
    return PaperSection(claims, robustness, optimum_under_weighting(m))


def paper_text(res: RunResults, paper: PaperSection) -> tuple[list[str], list[str]]:
    """The report's paper part: the lines after the summary (claims, robustness, the
    optimum in N) and the discussion that follows the figures."""
    lines = [
        "## Claims (gd, equal weights, crb: the paper's solver as the paper ran it)",
        "",
        *_claims_table(paper.claims),
        *_claim_details(paper.claims),
        "",
        "## Robustness",
        "",
        "The same claims for every measurement model and solver/weights in the run.",
        "",
        *_robustness_table(paper.robustness),
        "",
        "## The optimum in N and the bound",
        "",
        "Best fixed N (lowest RMSE, delta_los = 0) per solver/weights, with the CRLB RMS "
        "(sqrt of the mean of trace CRLB at the truth, model's own std) at that N:",
        "",
        *_optimum_table(paper.optimum),
        "",
        *_optimum_text(paper.optimum),
        *_per_trial_efficiency(res),
        "",
    ]
    tail = [
        "## Discussion",
        "",
        *_discussion(paper.claims, paper.robustness, paper.optimum),
        *_selector_notes(res),
        "",
    ]
    return lines, tail
