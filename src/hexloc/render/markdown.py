"""``report.md`` for any run, from its :class:`~hexloc.results.RunResults`.

Every report holds the setup (the run's own resolved config), the experiments, summary
tables with the RMSE and the 3GPP-style percentiles of the horizontal and vertical error,
and every figure of ``figures/``. A run of the paper's experiments (one named ``setup1``)
also gets the claims C1-C4, their robustness over every measurement model and solver, the
optimum in N against the CRLB, and a discussion. The text is derived from the numbers only.
The paper's part is written by :mod:`hexloc.render.markdown_claims`. This module writes
text; it draws nothing.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from hexloc.config import sweep_points
from hexloc.render._text import fmt
from hexloc.render.markdown_claims import PaperSection, paper_section, paper_text
from hexloc.results import RunResults, stats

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
#: nothing for it), placed after the summary in the order of their ``order`` keys (then
#: of registration).
REPORT_SECTIONS: list[Callable[[RunResults], list[str]]] = []
_SECTION_ORDER: dict[Callable[[RunResults], list[str]], float] = {}

Section = Callable[[RunResults], list[str]]


def register_report_section(func: Section | None = None, *, order: float = 100.0) -> Any:
    """Add a section to every report (usable as a decorator, bare or with ``order``); see
    :data:`REPORT_SECTIONS`. The built-in studies' sections have orders 10 (NLOS), 20
    (edge) and 30 (flight)."""

    def add(f: Section) -> Section:
        if f not in _SECTION_ORDER:
            _SECTION_ORDER[f] = order
            REPORT_SECTIONS.append(f)
            REPORT_SECTIONS.sort(key=lambda g: _SECTION_ORDER[g])  # stable: ties keep order
        return f

    return add if func is None else add(func)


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
                f"{fmt(r.rmse)} ({fmt(r.rmse_lo)}-{fmt(r.rmse_hi)})",
            ]
            for axis in ("h", "v"):
                for p in pct:
                    v = getattr(r, f"{p}_{axis}")
                    if p == "p90":
                        lo, hi = getattr(r, f"p90_{axis}_lo"), getattr(r, f"p90_{axis}_hi")
                        cells.append(f"{fmt(v)} ({fmt(lo)}-{fmt(hi)})")
                    else:
                        cells.append(fmt(v))
            cells.append(fmt(r.mean_n, 2))
            if bound:
                cells += [fmt(r.ratio, 2), fmt(r.ratio_median, 2)]
            if az:
                cells += [fmt(100 * r.one_sided, 1), fmt(r.mean_azimuth_gap, 1)]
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
                f"{fmt(r.mse_diff)} ({fmt(r.mse_diff_lo)} to {fmt(r.mse_diff_hi)}) | "
                f"{fmt(r.rmse_diff)} +- {fmt(r.rmse_diff_half)} | "
                f"{'yes' if resolved else 'no'} |"
            )
        if len(st) > MAX_SUMMARY_ROWS:
            out += ["", f"... {len(st) - MAX_SUMMARY_ROWS} more pairs in summary.json."]
        out.append("")
    return out


# -- the whole report ------------------------------------------------------------------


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
        more, tail = paper_text(res, paper)
        lines += more
    return ReportDraft(tuple(lines), paper is not None, tuple(tail))


def pooled_table(res: RunResults, keys: list[str]) -> pd.DataFrame:
    """Moment statistics of ``res`` pooled by ``keys`` (a convenience for report sections
    of new studies)."""
    return stats.pool(res.moments, keys)
