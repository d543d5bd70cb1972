"""The NLOS bias study's section of report.md (:mod:`hexloc.results.nlos`).

Registered with :func:`hexloc.render.markdown.register_report_section`; text only, so that
a report without figures loads no plotting library (the study's figures are in
:mod:`hexloc.render.figures_nlos`). For a run of the study it answers: the robust solvers
against gauss_newton per bias level, the paper's claim C4 (Algorithm 1 against the
empirical N of the same bias) per bias level and solver, and ``alg1_los`` against
``alg1`` at the same N.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hexloc.render.markdown import register_report_section
from hexloc.results import RunResults
from hexloc.results import nlos as _nlos

__all__ = ["nlos_section"]


def _label(sel: str, n_fixed: Any) -> str:
    return f"fixed N = {int(n_fixed)}" if sel == "fixed" else sel


def _f(x: Any, nd: int = 2) -> str:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return "-"
    return "-" if not np.isfinite(v) else f"{v:.{nd}f}"


def _bias_experiments(res: RunResults) -> list[str]:
    st = res.stats()
    return [
        e
        for e in dict.fromkeys(st["experiment"])
        if _nlos.has_bias_sweep(st[st["experiment"] == e])
    ]


def _solver_table(res: RunResults, exp: str) -> list[str]:
    t = _nlos.solvers_vs_bias(res, exp)
    out = [
        f"Experiment `{exp}`, pooled over its other sweep axes; p90 is the mean of the "
        "sweep points' 90th percentiles; `excluded` is the mean number of nodes a robust "
        "solver down-weighted or dropped per trial; `failed` counts trials without a "
        "finite estimate.",
        "",
        "| bias [m] | selector | solver | RMSE [m] (95 % CI) | p90 [m] | p95_h [m] | failed | "
        "converged | mean N | NLOS links | excluded |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in t.itertuples():
        out.append(
            f"| {r.nlos_bias_mean:g} | {_label(r.selector, r.n_fixed)} | {r.solver}/{r.weights} | "
            f"{_f(r.rmse)} ({_f(r.rmse_lo)}-{_f(r.rmse_hi)}) | {_f(r.p90)} | {_f(r.p95_h)} | "
            f"{int(r.failed)} | {_f(r.converged, 3)} | {_f(r.mean_n)} | {_f(r.mean_n_nlos)} | "
            f"{_f(r.mean_n_excluded)} |"
        )
    out.append("")
    gn = t[t["solver"] == "gauss_newton"]
    if not gn.empty:
        bits = []
        for (b, sel, nf), g in t.groupby([_nlos.BIAS, "selector", "n_fixed"], sort=True):
            base = gn[(gn[_nlos.BIAS] == b) & (gn["selector"] == sel) & (gn["n_fixed"] == nf)]
            if base.empty or b == 0:
                continue
            r0 = base.iloc[0]
            rob = g[g["solver"] != "gauss_newton"]
            if rob.empty:
                continue
            best = rob.loc[rob["p90"].idxmin()]
            bits.append(
                f"bias {b:g} m, {_label(sel, nf)}: gauss_newton RMSE {_f(r0.rmse)} m, p90 "
                f"{_f(r0.p90)} m; best tail {best.solver} p90 {_f(best.p90)} m "
                f"({_f(100 * (best.p90 / r0.p90 - 1), 0)} %), RMSE {_f(best.rmse)} m; "
                f"failed {int(r0.failed)} vs {int(best.failed)}"
            )
        if bits:
            out += ["Robust solvers against gauss_newton:", ""]
            out += [f"- {b}" for b in bits]
            out.append("")
    return out


def _c4_table(res: RunResults) -> list[str]:
    found = _nlos.c4_by_bias(res)
    if not found:
        return []
    out = [
        "### Does Algorithm 1 still beat the empirical N? (claim C4 under bias)",
        "",
        "Each bias level has its own empirical N: the fixed N with the lowest RMSE at "
        "delta_los = 0 *at that bias*, per (h, R), solver and weights. C4 holds when "
        "Algorithm 1's RMSE is below the empirical N's at every (h, R) at the lowest "
        "delta_los; `wins` counts the (h, R) where it is, at the lowest delta_los and over "
        "all delta_los.",
        "",
        "| bias [m] | solver | C4 | wins at lowest delta_los | wins over all delta_los | "
        "mean margin alg1 - empirical [m] | verdict |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in found:
        ev = c.claim.evidence
        if ev is None:
            out.append(
                f"| {c.bias:g} | {c.solver}/{c.weights} | - | - | - | - | {c.claim.summary} |"
            )
            continue
        per = ev.per_config
        wins = sum(1 for p in per if p.margin is not None and p.margin < 0)
        tot_w = sum(s.alg1_wins for s in ev.by_delta_los)
        tot = sum(s.configs for s in ev.by_delta_los)
        margins = [p.margin for p in per if p.margin is not None]
        mark = "yes" if c.claim.supported else "no"
        out.append(
            f"| {c.bias:g} | {c.solver}/{c.weights} | {mark} | {wins}/{len(per)} | {tot_w}/{tot} | "
            f"{_f(np.mean(margins) if margins else np.nan, 3)} | {c.claim.summary} |"
        )
    out.append("")
    out += _c4_answer(found)
    for solver in dict.fromkeys(c.solver for c in found):
        out += _c4_per_config(solver, [c for c in found if c.solver == solver])
    return out


def _c4_answer(found: list[_nlos.C4AtBias]) -> list[str]:
    """One line per solver: at which bias levels C4 holds, and the wins per level."""
    out = [
        "Answer, per solver/weights (wins = (h, R) with Algorithm 1 below the empirical N "
        "at the lowest delta_los):",
        "",
    ]
    for (solver, weights), cs in _by_solver(found).items():
        held = [f"{c.bias:g}" for c in cs if c.claim.supported]
        wins = ", ".join(f"{c.bias:g} m: {_wins(c)}" for c in cs if c.claim.evidence is not None)
        verdict = f"C4 holds at bias {', '.join(held)} m" if held else "C4 holds at no bias level"
        out.append(f"- {solver}/{weights}: {verdict} (wins {wins}).")
    out.append("")
    return out


def _by_solver(found: list[_nlos.C4AtBias]) -> dict[tuple[str, str], list[_nlos.C4AtBias]]:
    out: dict[tuple[str, str], list[_nlos.C4AtBias]] = {}
    for c in found:
        out.setdefault((c.solver, c.weights), []).append(c)
    return out


def _wins(c: _nlos.C4AtBias) -> str:
    per = c.claim.evidence.per_config
    return f"{sum(1 for p in per if p.margin is not None and p.margin < 0)}/{len(per)}"


def _c4_per_config(solver: str, found: list[_nlos.C4AtBias]) -> list[str]:
    found = [c for c in found if c.claim.evidence is not None]
    if not found:
        return []
    out = [
        f"Per (h, R) at the lowest delta_los, {solver}/{found[0].weights}: RMSE of Algorithm 1 "
        "/ of the empirical N [m] (empirical N, Algorithm 1's mean N):",
        "",
    ]
    hr = [(p.h_uav, p.spacing) for p in found[0].claim.evidence.per_config]
    out.append("| bias [m] | " + " | ".join(f"h={h:g} R={r:g}" for h, r in hr) + " |")
    out.append("|---|" + "---|" * len(hr))
    for c in found:
        cells = []
        by = {(p.h_uav, p.spacing): p for p in c.claim.evidence.per_config}
        for k in hr:
            p = by.get(k)
            cells.append(
                "-"
                if p is None
                else f"{_f(p.rmse_alg1)} / {_f(p.rmse_empirical)} "
                f"(N={_f(p.empirical_n, 0)}, {_f(p.mean_n_alg1, 1)})"
            )
        out.append(f"| {c.bias:g} | " + " | ".join(cells) + " |")
    out.append("")
    return out


def _alg1_los_table(res: RunResults, exp: str) -> list[str]:
    t = _nlos.alg1_los_vs_alg1(res, exp)
    if t.empty:
        return []
    out = [
        "### alg1_los against Algorithm 1 at the same N",
        "",
        "`alg1_los` keeps Algorithm 1's N and puts candidates whose RSSI distance exceeds "
        "their distance from the GPS guess (RSSI inconsistent with LOS) last.",
        "",
        "| bias [m] | solver | RMSE alg1 / alg1_los [m] | ratio | p90 alg1 / alg1_los [m] "
        "| ratio | mean N | NLOS links alg1 / alg1_los |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in t.itertuples():
        out.append(
            f"| {r.nlos_bias_mean:g} | {r.solver}/{r.weights} | {_f(r.rmse_alg1)} / "
            f"{_f(r.rmse_alg1_los)} | {_f(r.rmse_ratio, 3)} | {_f(r.p90_alg1)} / "
            f"{_f(r.p90_alg1_los)} | {_f(r.p90_ratio, 3)} | {_f(r.mean_n_alg1)} | "
            f"{_f(r.mean_n_nlos_alg1)} / {_f(r.mean_n_nlos_alg1_los)} |"
        )
    out.append("")
    return out


def nlos_section(res: RunResults) -> list[str]:
    """The report's "NLOS bias" section (empty for a run without a bias sweep)."""
    exps = _bias_experiments(res)
    if not exps:
        return []
    out = [
        "## NLOS bias",
        "",
        "NLOS links carry an exponential excess range of the given mean on their "
        "pseudo-range; the same trials (links, measurements, unit bias draws) are used at "
        "every bias level, so the comparisons across levels are paired.",
        "",
    ]
    for exp in exps:
        out += _solver_table(res, exp)
    out += _c4_table(res)
    for exp in exps:
        out += _alg1_los_table(res, exp)
    return out


register_report_section(nlos_section, order=10)
