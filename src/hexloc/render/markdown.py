"""``report.md`` for any run, from its :class:`~hexloc.results.RunResults`.

Every report holds the setup (the run's own resolved config), the experiments, summary
tables with the RMSE and the 3GPP-style percentiles of the horizontal and vertical error,
and every figure of ``figures/``. A run of the paper's experiments (one named ``setup1``)
also gets the claims C1-C4, their robustness over every measurement model and solver, the
optimum in N against the CRLB, and a discussion. The text is derived from the numbers only.
This module writes text; it draws nothing.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from hexloc.config import sweep_points
from hexloc.results import RunResults, stats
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

__all__ = [
    "REPORT_SECTIONS",
    "PaperSection",
    "ReportDraft",
    "draft_markdown",
    "is_paper_run",
    "paper_section",
    "register_report_section",
    "render_markdown",
]

#: Rows of one experiment's summary table (beyond: "more in summary.json").
MAX_SUMMARY_ROWS = 240

#: A study's report sections: ``section(res) -> Markdown lines`` (none when the run has
#: nothing for it), placed after the summary in registration order.
REPORT_SECTIONS: list[Callable[[RunResults], list[str]]] = []


def register_report_section(
    func: Callable[[RunResults], list[str]],
) -> Callable[[RunResults], list[str]]:
    """Add a section to every report (usable as a decorator); see :data:`REPORT_SECTIONS`."""
    if func not in REPORT_SECTIONS:
        REPORT_SECTIONS.append(func)
    return func


def _fmt(x: Any, nd: int = 3) -> str:
    if x is None:
        return "-"
    if isinstance(x, float | np.floating):
        return f"{x:.{nd}f}" if math.isfinite(x) else "-"
    return str(x)


def is_paper_run(res: RunResults) -> bool:
    """Whether the run holds the paper's experiments (one named ``setup1``)."""
    return any(e.name == "setup1" for e in res.config.experiments)


# -- setup -----------------------------------------------------------------------------


def _setup_table(cfg: Any) -> list[str]:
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
            "synchronisation error std (the paper prints 1 us, i.e. 300 m of range; "
            "hexloc's paper configs use 1 ns)",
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


def _n_values(ns: Sequence[int]) -> str:
    """The fixed N of a selector as the config lists them: ``3..20`` for a run of 3 or more
    consecutive values, else each value (``6, 12, 20``)."""
    ns = list(ns)
    if len(ns) > 2 and ns == list(range(ns[0], ns[-1] + 1)):
        return f"{ns[0]}..{ns[-1]}"
    return ", ".join(str(n) for n in ns)


def _experiments_table(cfg: Any) -> list[str]:
    out = ["| Experiment | Sweep | Selectors | Solvers (weights) |", "|---|---|---|---|"]
    for e in cfg.experiments:
        sweep = "; ".join(f"{k} = {', '.join(f'{v}' for v in vs)}" for k, vs in e.sweep.items())
        sels = []
        for s in e.selectors:
            if s.name == "fixed":
                ns = s.fixed_ns
                sels.append(f"fixed N = {_n_values(ns)}")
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


# -- summary tables ----------------------------------------------------------------------


def _point_label(axes: dict[str, Any], row: Any) -> str:
    parts = [f"h={row.h_uav:g}", f"R={row.spacing:g}"]
    if row.delta_los != 0:
        parts.append(f"dLOS={row.delta_los:+g}")
    for k, v in axes.items():
        if k not in ("h_uav", "spacing", "delta_los"):
            parts.append(f"{k}={v}")
    return " ".join(parts)


def _summary_rows(st: pd.DataFrame) -> pd.DataFrame:
    """Per sweep point and solver: the best fixed N (lowest RMSE) and every other
    selector."""
    keep = []
    parts = st.groupby(["point", "solver", "weights"], sort=False)
    # within a point the paper's solver (gd, equal weights) first
    for _, g in sorted(parts, key=lambda t: (t[0][0], t[0][1:] != ("gd", "equal"))):
        fx = g[g["selector"] == "fixed"]
        if len(fx) and np.isfinite(fx["rmse"]).any():
            keep.append(fx["rmse"].idxmin())
        keep += list(g.index[g["selector"] != "fixed"])
    return st.loc[keep]


def _summary_tables(res: RunResults) -> list[str]:
    st = res.stats()
    out = [
        "Per sweep point and solver/weights: the best fixed N (lowest RMSE) and every other "
        "selector. RMSE of the 3-D error with its 95 % interval; percentiles of the "
        "horizontal (h) and vertical (v) error [m] over the trials with a position, the 90 % "
        "points with their 95 % order-statistic interval (- where the trials are too few to "
        "bound it). Where the rows carry the bound: RMSE / RMS of sqrt(trace CRLB), and the "
        "median over trials of each trial's error over its own sqrt(trace CRLB) (not moved "
        "by the few trials of a nearly singular geometry whose huge bound dominates the RMS; "
        "for an efficient estimator with Gaussian errors it lies between 0.67, one axis "
        "dominating the bound, and 0.89, an isotropic bound). All groups are in "
        "`summary.json`.",
        "",
    ]
    pct = ["p50", "p67", "p80", "p90", "p95"]
    az = res.has_azimuth
    for e in res.config.experiments:
        se = st[st["experiment"] == e.name]
        if se.empty:
            continue
        rows = _summary_rows(se)
        bound = bool(np.isfinite(se["ratio_median"].to_numpy(dtype=float)).any())
        head = (
            "| Point | Selector | Solver | Trials | Failed | RMSE [m] | "
            + " | ".join(f"{p}_h" for p in pct)
            + " | "
            + " | ".join(f"{p}_v" for p in pct)
            + " | Mean N |"
            + (" RMSE/CRLB | median e/CRLB |" if bound else "")
            + (" One-sided [%] | Mean gap [deg] |" if az else "")
        )
        out += [f"### {e.name}", "", head, "|---" * (head.count("|") - 1) + "|"]
        for r in rows.head(MAX_SUMMARY_ROWS).itertuples():
            sel = f"fixed N={int(r.n_fixed)}" if r.selector == "fixed" else r.selector
            if getattr(r, "tracker", ""):
                sel = f"{sel}, {r.tracker}"  # a flight's estimate
            cells = [
                _point_label(res.axes.get((e.name, int(r.point)), {}), r),
                sel,
                f"{r.solver}/{r.weights}",
                str(int(r.trials)),
                str(int(r.failed)),
                f"{_fmt(r.rmse)} ({_fmt(r.rmse_lo)}-{_fmt(r.rmse_hi)})",
            ]
            for axis in ("h", "v"):
                for p in pct:
                    v = getattr(r, f"{p}_{axis}")
                    if p == "p90":
                        lo, hi = getattr(r, f"p90_{axis}_lo"), getattr(r, f"p90_{axis}_hi")
                        cells.append(f"{_fmt(v)} ({_fmt(lo)}-{_fmt(hi)})")
                    else:
                        cells.append(_fmt(v))
            cells.append(_fmt(r.mean_n, 2))
            if bound:
                cells += [_fmt(r.ratio, 2), _fmt(r.ratio_median, 2)]
            if az:
                cells += [_fmt(100 * r.one_sided, 1), _fmt(r.mean_azimuth_gap, 1)]
            out.append("| " + " | ".join(cells) + " |")
        if len(rows) > MAX_SUMMARY_ROWS:
            out.append("")
            out.append(f"... {len(rows) - MAX_SUMMARY_ROWS} more rows in summary.json.")
        out.append("")
    return out


def _side(sel: Any, n: Any) -> str:
    return f"fixed N={int(n)}" if sel == "fixed" and n is not None and n == n else str(sel)


def _paired_tables(res: RunResults) -> list[str]:
    """Paired differences of the selectors (and solvers) of each experiment, pooled over
    its sweep points: every pair but fixed N against fixed N (those are in
    ``summary.json``)."""
    p = res.paired
    if p.empty:
        return []
    keep = ~((p["selector_a"] == "fixed") & (p["selector_b"] == "fixed"))
    p = p[keep]
    if p.empty:
        return []
    sides = [f"{k}_{s}" for s in ("a", "b") for k in ("selector", "n_fixed", "solver", "weights")]
    out = [
        "## Paired comparisons",
        "",
        "The selectors and solvers of a sweep point see the same trials (the same "
        "deployments, links and noise), so they compare trial by trial: per trial the "
        "difference of the squared 3-D errors, a minus b, over the trials where both have a "
        "position, pooled over the experiment's sweep points. Its 95 % interval leaves out "
        "what the shared geometry does to both, and is narrower than the two separate RMSE "
        "intervals suggest. Negative: a is the more accurate. The RMSE difference is over "
        "the same trials, with its 95 % half-width. Fixed N against the largest fixed N at "
        "every sweep point is in `summary.json` (`paired`).",
        "",
    ]
    for e in res.config.experiments:
        pe = p[p["experiment"] == e.name]
        if pe.empty:
            continue
        by = [c for c in ["measurement", *sides] if c in pe]
        pooled = pe.groupby(by, sort=False, dropna=False)
        sums = pooled[stats.PAIRED_COLUMNS].sum()
        sums["points"] = pooled.size()
        st = stats.paired_finalize(sums.reset_index())
        out += [
            f"### {e.name}",
            "",
            "| a minus b | Solver/weights | Measurement | Points | Paired trials | "
            "Difference of e^2 [m^2] (95 % CI) | Difference of RMSE [m] | Resolved |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for r in st.head(MAX_SUMMARY_ROWS).itertuples():
            a = _side(r.selector_a, r.n_fixed_a if r.n_fixed_a >= 0 else None)
            b = _side(r.selector_b, r.n_fixed_b if r.n_fixed_b >= 0 else None)
            sa, sb = f"{r.solver_a}/{r.weights_a}", f"{r.solver_b}/{r.weights_b}"
            if sa == sb:
                what, solver = f"{a} minus {b}", sa
            else:
                what, solver = f"{a}: {sa} minus {sb}", "-"
            resolved = r.mse_diff_lo > 0 or r.mse_diff_hi < 0
            out.append(
                f"| {what} | {solver} | {r.measurement} | {int(r.points)} | {int(r.n_pair)} | "
                f"{_fmt(r.mse_diff)} ({_fmt(r.mse_diff_lo)} to {_fmt(r.mse_diff_hi)}) | "
                f"{_fmt(r.rmse_diff)} +- {_fmt(r.rmse_diff_half)} | "
                f"{'yes' if resolved else 'no'} |"
            )
        if len(st) > MAX_SUMMARY_ROWS:
            out += ["", f"... {len(st) - MAX_SUMMARY_ROWS} more pairs in summary.json."]
        out.append("")
    return out


# -- claims ------------------------------------------------------------------------------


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
    return f"({_fmt(ci[0])}-{_fmt(ci[1])})"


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
                    f"| {p.h_uav:g} | {p.spacing:g} | {p.best_n} | {_fmt(p.rmse_best)} "
                    f"{_ci(p.rmse_best_ci)} | {_fmt(p.rmse_n_max)} | {_fmt(p.gain_vs_n_max)} |"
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
                    f"| {p.spacing:g} | {_fmt(p.rmse_low)} | {_fmt(p.rmse_high)} | "
                    f"{_fmt(p.margin)} |"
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
                    f"| {p.h_uav:g} | {p.spacing:g}{tag} | {_fmt(p.rmse_alg1)} "
                    f"{_ci(p.rmse_alg1_ci)} | {_fmt(p.rmse_n_max)} {_ci(p.rmse_n_max_ci)} | "
                    f"{_fmt(p.rmse_margin)} (+-{_fmt(p.noise)}) | {_fmt(p.paired_mse_diff)} "
                    f"{_ci(p.paired_mse_ci)} | {_fmt(p.mean_n_alg1, 2)} | "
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
                    f"| {p.h_uav:g} | {p.spacing:g} | {_fmt(p.rmse_alg1)} "
                    f"{_ci(p.rmse_alg1_ci)} | {_fmt(p.rmse_empirical)} "
                    f"{_ci(p.rmse_empirical_ci)} | {_fmt(p.empirical_n, 0)} | "
                    f"{_fmt(p.mean_n_alg1, 2)} | {_fmt(p.margin)} (+-{_fmt(p.noise)}) | "
                    f"{_fmt(p.paired_mse_diff)} {_ci(p.paired_mse_ci)} |"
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
                    f"| {s.delta_los:+.1f} | {s.alg1_wins} of {s.configs} | {_fmt(s.mean_margin)} |"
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
            cells.append(f"{b[0].best_n} ({_fmt(b[0].crlb_at_best_n)})" if b else "-")
        out.append(
            f"| {o.measurement} | {o.h_uav:g} | {o.spacing:g} | "
            + " | ".join(cells)
            + f" | {_fmt(o.crlb_n_min)} / {_fmt(o.crlb_n_max)} | "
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


# -- the whole report ------------------------------------------------------------------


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
    from hexloc.results.claims import compute_claims, optimum_under_weighting, robustness, roles

    m = res.moments
    names = [e.name for e in res.config.experiments]
    crb = [v for v in roles(m) if v.measurement == "crb"]
    s1 = "setup1" if "setup1" in names else (crb[0].setup1 if crb else "setup1")
    s2 = "setup2" if "setup2" in names else (crb[0].setup2 if crb else None)
    return PaperSection(
        compute_claims(m, setup1=s1, setup2=s2, paired=res.paired),
        robustness(m, res.paired),
        optimum_under_weighting(m),
    )


@dataclass(frozen=True)
class ReportDraft:
    """The text of ``report.md`` but for the figures: made while they are drawn, finished
    (:meth:`finish`) once they exist."""

    head: tuple[str, ...]
    paper: bool
    tail: tuple[str, ...]

    def finish(self, figure_pngs: Sequence[Path]) -> str:
        """The report, embedding ``figure_pngs`` (PNG files in the run's ``figures/``
        folder, with their PDF where one exists beside them)."""
        pngs = sorted(figure_pngs)
        lines = list(self.head)
        if self.paper:
            for p in pngs:
                if p.name.startswith("rmse_vs_crlb"):
                    lines += [f"![{p.stem}](figures/{p.name})", ""]
        lines += ["## Figures", ""]
        if not pngs:
            lines += ["No figures were drawn for this run.", ""]
        for p in pngs:
            lines += [f"### {p.stem}", "", f"![{p.stem}](figures/{p.name})", ""]
            if p.with_suffix(".pdf").exists():
                lines += [f"PDF: [figures/{p.stem}.pdf](figures/{p.stem}.pdf)", ""]
        lines += self.tail
        return "\n".join(lines)


def render_markdown(
    res: RunResults,
    figure_pngs: Sequence[Path],
    *,
    paper: PaperSection | None = None,
) -> str:
    """The text of ``report.md``.

    Parameters
    ----------
    res : RunResults
        The run's results.
    figure_pngs : sequence of Path
        PNG files in the run's ``figures/`` folder, embedded by relative links.
    paper : PaperSection, optional
        The paper's claims (only for a run of the paper's experiments).
    """
    return draft_markdown(res, paper=paper).finish(figure_pngs)


def draft_markdown(res: RunResults, *, paper: PaperSection | None = None) -> ReportDraft:
    """Everything of :func:`render_markdown` that does not depend on the figures."""
    cfg, manifest = res.config, res.manifest
    meta = (
        f"hexloc {manifest.get('hexloc_version', '?')}, config hash "
        f"`{manifest.get('config_hash', '?')}`, started {manifest.get('created', '?')}, "
        f"finished {manifest.get('finished', '?')}"
        + ("" if manifest.get("complete") else " (**run incomplete**)")
        + f"; {res.n_rows} per-trial rows."
    )
    if paper is not None:
        lines = [
            f"# Reproduction report: {cfg.name}",
            "",
            'Z. Fang et al., "Lightweight Node Selection in Hexagonal Grid Topology for '
            "TDoA-Based UAV Localization\": the paper's claims held against this run's own "
            "per-trial rows.",
            "",
        ]
    else:
        lines = [f"# Run report: {cfg.name}", ""]
    lines += [
        meta,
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
        "with a finite estimate are kept. 95 % intervals: delta method for the RMSE (normal "
        "interval of the mean squared error mapped through the square root), order "
        "statistics for the percentiles."
        + (" Verdicts compare point estimates." if paper is not None else ""),
        "",
        "## Summary",
        "",
        *_summary_tables(res),
        *_paired_tables(res),
    ]
    for section in REPORT_SECTIONS:
        lines += section(res)
    tail: list[str] = []
    if paper is not None:
        lines += [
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
    return ReportDraft(tuple(lines), paper is not None, tuple(tail))


def pooled_table(res: RunResults, keys: list[str]) -> pd.DataFrame:
    """Moment statistics of ``res`` pooled by ``keys`` (a convenience for report sections
    of new studies)."""
    return stats.pool(res.moments, keys)
