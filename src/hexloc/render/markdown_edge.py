"""The edge study's section of ``report.md``, for every experiment that sweeps
``scenario.uav_offset``.

Per experiment: where the UAV was drawn (placement, bearing, r_K, the offsets), then per
point label (h, R, other axes) and solver/weights a table against the offset: Algorithm
1's mean N, the RMSE of the 3-D error and the 90 % point of the horizontal error of
Algorithm 1, of ``alg1_geometry`` at the same N (and its change against Algorithm 1), of
``crlb_greedy``, of the best fixed N and of the oracle, and the share of one-sided trials
and the mean azimuth gap. A sentence states how much Algorithm 1's error grows from the
centre to the edge and outside. Registered with
:func:`hexloc.render.markdown.register_report_section`; made from
:mod:`hexloc.results.edge` only (it draws nothing).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd

from hexloc.render.markdown import register_report_section
from hexloc.results import RunResults
from hexloc.results import edge as edge_results

__all__ = ["edge_section", "offset_table"]

#: Selectors given a column of their own, in this order (when the run has them).
_COLUMNS = ("alg1", "alg1_geometry", "crlb_greedy", "oracle")


def _f(x: Any, nd: int = 2) -> str:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return "-"
    return f"{v:.{nd}f}" if math.isfinite(v) else "-"


def _pct(new: float, old: float) -> str:
    if not (math.isfinite(new) and math.isfinite(old)) or old <= 0:
        return "-"
    return f"{100.0 * (new / old - 1.0):+.0f} %"


def offset_table(st: pd.DataFrame) -> pd.DataFrame:
    """One row per offset of one point label and solver/weights (rows of
    :func:`hexloc.results.edge.offset_stats`): per selector of :data:`_COLUMNS` and the
    best fixed N its ``rmse``, ``p90_h``, ``mean_n``, ``one_sided`` and
    ``mean_azimuth_gap`` as ``<selector>.<stat>`` columns (NaN where absent), and
    ``best.n`` (the best fixed N)."""
    rows = []
    best = edge_results.best_fixed(st)
    for o, g in st.groupby("uav_offset", sort=True):
        r: dict[str, Any] = {"uav_offset": float(o)}
        picks = {sel: g[g["selector"] == sel] for sel in _COLUMNS}
        picks["best"] = best[np.isclose(best["uav_offset"], o)]
        for name, sub in picks.items():
            first = sub.iloc[0] if len(sub) else None
            for stat in ("rmse", "p90_h", "mean_n", "one_sided", "mean_azimuth_gap"):
                val = np.nan
                if first is not None and stat in sub.columns:
                    val = float(first[stat])
                r[f"{name}.{stat}"] = val
        r["best.n"] = float(picks["best"]["n_fixed"].iloc[0]) if len(picks["best"]) else np.nan
        rows.append(r)
    return pd.DataFrame(rows)


def _growth(t: pd.DataFrame, sel: str, name: str) -> str:
    """'<name>: RMSE a m at the centre, b m (xc) at offset o, ...; p90_h ...'."""
    if t.empty or not np.isfinite(t[f"{sel}.rmse"]).any():
        return ""
    c = t.iloc[0]
    parts = []
    for stat, what in (("rmse", "RMSE"), ("p90_h", "p90_h")):
        base = float(c[f"{sel}.{stat}"])
        steps = [f"{_f(base)} m at offset {c['uav_offset']:g}"]
        for _, r in t.iloc[1:].iterrows():
            if r["uav_offset"] < 1.0 - 1e-9 and r["uav_offset"] != t["uav_offset"].max():
                continue
            v = float(r[f"{sel}.{stat}"])
            ratio = v / base if base > 0 and math.isfinite(v) else math.nan
            steps.append(f"{_f(v)} m (x{_f(ratio, 1)}) at {r['uav_offset']:g}")
        parts.append(f"{what} " + ", ".join(steps))
    return f"{name}: " + "; ".join(parts) + "."


def _setup(res: RunResults, exp: str) -> list[str]:
    scen = edge_results.point_scenarios(res, exp)
    scs = list(scen.values())
    offsets = sorted({sc.uav_offset for sc in scs})
    placements = sorted({sc.uav_placement for sc in scs})
    bearings = sorted({sc.uav_bearing for sc in scs})
    geo = []
    from hexloc import deployment

    for sc in {(s.spacing, s.rings, s.layout, s.n_max): s for s in scs}.values():
        if sc.layout is not None:
            lay = deployment.as_layout(sc.layout)
            what = f"layout {sc.layout}"
        else:
            k = sc.rings if sc.rings is not None else deployment.default_rings(sc.n_max)
            lay = deployment.hex_grid(sc.spacing, k)
            what = f"hex grid, K = {k} rings, R = {sc.spacing:g} m"
        geo.append(f"{what}: {len(lay)} nodes, r_K = {deployment.layout_radius(lay):g} m")
    place = (
        "the paper's disc of radius R/2"
        if placements == ["disc"]
        else "placement " + ", ".join(placements)
    )
    return [
        f"UAV drawn in {place}, its centre moved from the centre node by uav_offset x r_K "
        f"along the bearing {', '.join(f'{b:g}' for b in bearings)} deg "
        f"(uav_offset = {', '.join(f'{o:g}' for o in offsets)}; 1 centres the disc on an "
        "outer corner node, above 1 lies outside the deployment). " + "; ".join(geo) + ".",
        "",
    ]


def edge_section(res: RunResults) -> list[str]:
    """The edge section of ``report.md`` (no lines when the run sweeps no offset)."""
    out: list[str] = []
    for e in res.config.experiments:
        se = res.table[res.table["experiment"] == e.name]
        if se.empty or not edge_results.has_offset_sweep(se):
            continue
        st = edge_results.offset_stats(res, e.name)
        have = [s for s in _COLUMNS if (st["selector"] == s).any()]
        out += [f"## Edge study: {e.name}", "", *_setup(res, e.name)]
        out += [
            "Per offset: RMSE of the 3-D error / 90 % point of the horizontal error [m]; "
            "`alg1_geometry` uses Algorithm 1's N, so its change against Algorithm 1 is at "
            "the same N; one-sided: share of trials whose selected nodes all lie in one "
            "half-plane through the UAV (azimuth gap > 180 deg).",
            "",
        ]
        pairs = list(dict.fromkeys(zip(st["solver"], st["weights"], strict=True)))
        pairs.sort(key=lambda p: p != ("gd", "equal"))
        wheres = list(dict.fromkeys(st.sort_values(["h_uav", "spacing"])["where"]))
        for where in wheres:
            for solver, weights in pairs:
                sub = st[
                    (st["where"] == where) & (st["solver"] == solver) & (st["weights"] == weights)
                ]
                t = offset_table(sub)
                if t.empty:
                    continue
                head = ["uav_offset"]
                if "alg1" in have:
                    head += ["alg1 N", "alg1"]
                if "alg1_geometry" in have:
                    head += ["alg1_geometry"]
                    if "alg1" in have:
                        head += ["geometry vs alg1 (RMSE, p90_h)"]
                if "crlb_greedy" in have:
                    head += ["crlb_greedy (N)"]
                head += ["best fixed N"]
                if "oracle" in have:
                    head += ["oracle"]
                gap_sel = [s for s in ("alg1", "alg1_geometry") if s in have]
                if res.has_azimuth and gap_sel:
                    head += [
                        f"one-sided {' / '.join(gap_sel)} [%]",
                        f"mean gap {' / '.join(gap_sel)} [deg]",
                    ]
                out += [
                    f"### {where}, {solver}/{weights}",
                    "",
                    "| " + " | ".join(head) + " |",
                    "|---" * len(head) + "|",
                ]
                for _, r in t.iterrows():

                    def pair(sel: str, r: Any = r) -> str:
                        return f"{_f(r[f'{sel}.rmse'])} / {_f(r[f'{sel}.p90_h'])}"

                    cells = [f"{r['uav_offset']:g}"]
                    if "alg1" in have:
                        cells += [_f(r["alg1.mean_n"], 1), pair("alg1")]
                    if "alg1_geometry" in have:
                        cells += [pair("alg1_geometry")]
                        if "alg1" in have:
                            cells += [
                                _pct(r["alg1_geometry.rmse"], r["alg1.rmse"])
                                + ", "
                                + _pct(r["alg1_geometry.p90_h"], r["alg1.p90_h"])
                            ]
                    if "crlb_greedy" in have:
                        cells += [f"{pair('crlb_greedy')} ({_f(r['crlb_greedy.mean_n'], 1)})"]
                    n = r["best.n"]
                    cells += [f"{pair('best')} (N = {int(n)})" if np.isfinite(n) else "-"]
                    if "oracle" in have:
                        cells += [pair("oracle")]
                    if res.has_azimuth and gap_sel:
                        cells += [
                            " / ".join(_f(100 * r[f"{s}.one_sided"], 0) for s in gap_sel),
                            " / ".join(_f(r[f"{s}.mean_azimuth_gap"], 0) for s in gap_sel),
                        ]
                    out.append("| " + " | ".join(cells) + " |")
                out.append("")
                for sel, name in (("alg1", "Algorithm 1"), ("best", "Best fixed N")):
                    text = _growth(t, sel, name)
                    if text:
                        out += [text, ""]
    return out


register_report_section(edge_section, order=20)
