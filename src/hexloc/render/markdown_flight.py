"""The flight section of ``report.md``: per flight experiment a table per estimate (the
snapshot fix and each tracker), then findings derived from the numbers only: the tracking
gain, how often the network must resynchronise to keep the 90 % point of the horizontal
error below :data:`RESYNC_TARGET_H`, and what a reference hysteresis changes.

Registered with :func:`hexloc.render.markdown.register_report_section`; it writes text and
draws nothing.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd

from hexloc.render.markdown import register_report_section
from hexloc.results import RunResults
from hexloc.results import flight as rflight

__all__ = ["RESYNC_TARGET_H", "flight_section", "flight_table"]

#: The horizontal accuracy a resynchronisation interval is judged by: the 90 % point of
#: the horizontal error after the warm-up. [m]
RESYNC_TARGET_H = 1.0


def _f(x: Any, nd: int = 3) -> str:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return "-"
    if not math.isfinite(v):
        return "-"
    return f"{v:.{nd}g}" if abs(v) < 1000 else f"{v:.0f}"


def _order(se: pd.DataFrame) -> pd.DataFrame:
    rank = se["tracker"].map(lambda t: (t != "snapshot", t))
    return se.assign(_r=rank).sort_values(
        ["point", "selector", "n_fixed", "solver", "weights", "_r"]
    )


def _sel(r: Any) -> str:
    return f"fixed N={int(r.n_fixed)}" if r.selector == "fixed" else str(r.selector)


def _point(res: RunResults, exp: str, point: int) -> str:
    axes = res.axes.get((exp, int(point)), {})
    return (
        ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in axes.items())
        or "-"
    )


def flight_table(res: RunResults, exp: str) -> pd.DataFrame:
    """One row per sweep point, selector, solver and estimate of a flight experiment:
    the statistics of :meth:`RunResults.stats`, ``ratio`` (RMSE over the snapshot fix's
    RMSE of the same point, selector and solver), ``ref_changes`` (reference changes per
    trial after the warm-up) and ``sync`` (the point's ``clock.sync_interval`` [s])."""
    st = res.stats()
    se = st[st["experiment"] == exp].copy()
    if se.empty:
        return se
    e = next(x for x in res.config.experiments if x.name == exp)
    n_trials = res.config.trials_of(e)
    keys = ["point", "selector", "n_fixed", "solver", "weights"]
    snap = se[se["tracker"] == "snapshot"].set_index(keys)["rmse"]
    idx = pd.MultiIndex.from_frame(se[keys])
    se["ratio"] = se["rmse"].to_numpy() / snap.reindex(idx).to_numpy()
    if "mean_ref_changed" in se:
        se["ref_changes"] = se["mean_ref_changed"] * se["trials"] / n_trials
    else:
        se["ref_changes"] = np.nan
    se["sync"] = [
        res.axes.get((exp, int(p)), {}).get("clock.sync_interval", np.nan) for p in se["point"]
    ]
    return _order(se).drop(columns="_r")


def _experiment_lines(res: RunResults, exp: str, fl: Any, tab: pd.DataFrame) -> list[str]:
    opts = ", ".join(f"{k} = {v}" for k, v in fl.options.items())
    extra = []
    if fl.hysteresis_db:
        extra.append(f"reference hysteresis {fl.hysteresis_db:g} dB")
    if fl.clock_aware:
        extra.append("clock-aware weights")
    out = [
        f"### {exp}",
        "",
        f"Trajectory `{fl.trajectory}` ({opts}), {fl.rate:g} Hz for {fl.duration:g} s "
        f"({fl.n_epochs} epochs); statistics after {fl.warmup:g} s"
        + (f"; {', '.join(extra)}" if extra else "")
        + ".",
        "",
        "| Point | Selector | Solver | Estimate | Epoch rows | RMSE [m] | vs snapshot | "
        "p50_h | p90_h (95 % CI) | p90_v | Converged / updated [%] | Ref. changes per trial |",
        "|---" * 12 + "|",
    ]
    for r in tab.itertuples():
        out.append(
            "| "
            + " | ".join(
                [
                    _point(res, exp, r.point),
                    _sel(r),
                    f"{r.solver}/{r.weights}",
                    str(r.tracker),
                    str(int(r.trials)),
                    f"{_f(r.rmse)} ({_f(r.rmse_lo)}-{_f(r.rmse_hi)})",
                    _f(r.ratio, 2),
                    _f(r.p50_h),
                    f"{_f(r.p90_h)} ({_f(r.p90_h_lo)}-{_f(r.p90_h_hi)})",
                    _f(r.p90_v),
                    _f(100 * r.converged, 3),
                    _f(r.ref_changes, 3),
                ]
            )
            + " |"
        )
    out.append("")
    return out


def _tracking_findings(res: RunResults, tables: dict[str, pd.DataFrame]) -> list[str]:
    out = []
    for exp, tab in tables.items():
        first = tab[tab["point"] == tab["point"].min()]
        first = first[(first["selector"] == first["selector"].iloc[0])]
        snap = first[first["tracker"] == "snapshot"]
        if snap.empty:
            continue
        bits = [
            f"{r.tracker} {_f(r.rmse)} m ({_f(r.ratio, 2)}x)"
            for r in first.itertuples()
            if r.tracker != "snapshot"
        ]
        if bits:
            out.append(
                f"- **{exp}** ({_point(res, exp, int(first['point'].iloc[0]))}, "
                f"{_sel(first.iloc[0])}): snapshot RMSE {_f(snap['rmse'].iloc[0])} m; "
                + ", ".join(bits)
                + "."
            )
    return out


def _resync_findings(tables: dict[str, pd.DataFrame]) -> list[str]:
    out = []
    for exp, tab in tables.items():
        if tab["sync"].nunique() < 2:
            continue
        sel = tab[tab["selector"] == tab["selector"].iloc[0]]
        bits = []
        for tr, g in sel.groupby("tracker", sort=False):
            g = g.sort_values("sync")
            # the longest interval such that it and every shorter one stay below the target
            below = np.cumprod(g["p90_h"].to_numpy() <= RESYNC_TARGET_H).astype(bool)
            if not below.any():
                bits.append(
                    f"{tr}: above {RESYNC_TARGET_H:g} m even at T_sync = "
                    f"{_f(g['sync'].min())} s (p90_h {_f(g['p90_h'].iloc[0])} m)"
                )
                continue
            longest = g["sync"].to_numpy()[below].max()
            nxt = g[g["sync"] > longest]
            tail = (
                f", {_f(nxt['p90_h'].iloc[0])} m at {_f(nxt['sync'].iloc[0])} s"
                if not nxt.empty
                else ""
            )
            bits.append(
                f"{tr}: every {_f(longest)} s or more often (p90_h "
                f"{_f(g.loc[g['sync'] == longest, 'p90_h'].iloc[0])} m{tail})"
            )
        out.append(
            f"- **{exp}**: to keep p90_h <= {RESYNC_TARGET_H:g} m, resynchronise "
            + "; ".join(bits)
            + "."
        )
    return out


def _hysteresis_findings(res: RunResults, tables: dict[str, pd.DataFrame]) -> list[str]:
    flights = rflight.flight_experiments(res.config)
    exps = {e.name: e for e in res.config.experiments}

    def signature(name: str) -> str:
        e = exps[name]
        fl = flights[name].model_dump(mode="json")
        fl.pop("hysteresis_db", None)
        other = e.model_dump(mode="json", exclude={"name", "description", "flight"})
        return repr((sorted(fl.items()), sorted(other.items(), key=lambda kv: kv[0])))

    groups: dict[str, list[str]] = {}
    for name in tables:
        groups.setdefault(signature(name), []).append(name)
    out = []
    for names in groups.values():
        levels = {n: flights[n].hysteresis_db or 0.0 for n in names}
        if len(set(levels.values())) < 2:
            continue
        names = sorted(names, key=lambda n: levels[n])
        base = tables[names[0]]
        for n in names[1:]:
            tab = tables[n]
            keys = ["point", "selector", "n_fixed", "solver", "weights", "tracker"]
            m = base.merge(tab, on=keys, suffixes=("_a", "_b"))
            if m.empty:
                continue
            snap = m[m["tracker"] == "snapshot"]
            changes = ", ".join(
                f"{_sel(r)} {_f(r.ref_changes_a, 3)} -> {_f(r.ref_changes_b, 3)}"
                for r in snap.itertuples()
            )
            rel = (m["rmse_b"] / m["rmse_a"] - 1.0).abs()
            worst = m.loc[rel.idxmax()] if rel.notna().any() else None
            moved = (
                f"the largest relative change of an RMSE is {_f(100 * rel.max(), 2)} % "
                f"({_sel(worst)}, {worst['tracker']}: {_f(worst['rmse_a'])} -> "
                f"{_f(worst['rmse_b'])} m)"
                if worst is not None
                else "no RMSE to compare"
            )
            out.append(
                f"- **{names[0]} -> {n}** (hysteresis {levels[names[0]]:g} -> {levels[n]:g} dB): "
                f"reference changes per trial {changes}; {moved}."
            )
    return out


@register_report_section(order=30)
def flight_section(res: RunResults) -> list[str]:
    """The ``## Flight`` section (no lines for a run without flight experiments)."""
    flights = rflight.flight_experiments(res.config)
    if not flights or "tracker" not in res.keys:
        return []
    tables = {}
    for exp in flights:
        tab = flight_table(res, exp)
        if not tab.empty:
            tables[exp] = tab
    if not tables:
        return []
    lines = [
        "## Flight",
        "",
        "One row per trial, epoch and estimate: `snapshot` is the epoch's own fix, every "
        "other estimate a tracker's position after that epoch's update. Statistics are over "
        "the epoch rows after each experiment's warm-up; *vs snapshot* is the RMSE over the "
        "snapshot fix's RMSE at the same point; *Converged / updated* is the share of epochs "
        "whose snapshot solve converged, or whose TDoA update the tracker applied (the rest "
        "were refused by its innovation gate); *Ref. changes per trial* counts the epochs "
        "after the warm-up at which the reference node changed.",
        "",
    ]
    for exp, tab in tables.items():
        lines += _experiment_lines(res, exp, flights[exp], tab)
    parts = [
        (
            "Tracking gain (RMSE after the warm-up; tracked over snapshot)",
            _tracking_findings(res, tables),
        ),
        ("Resynchronisation", _resync_findings(tables)),
        ("Reference hysteresis (paired flights)", _hysteresis_findings(res, tables)),
    ]
    if any(p for _, p in parts):
        lines += ["### Findings", ""]
        for title, found in parts:
            if found:
                lines += [f"{title}:", "", *found, ""]
    return lines
