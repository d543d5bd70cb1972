"""Writing a located flight: row files, summary, report and figures.

Every file is written to a temporary name beside its target and renamed into place, so an
interrupted write leaves the previous file or none, never half of one.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from hexloc.locate.fixes import MAX_INIT_WINDOW

__all__ = ["fixes_table", "track_table", "write_result"]


def _atomic(path: Path, write) -> Path:
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def fixes_table(result) -> "pandas.DataFrame":  # noqa: F821, UP037
    """``fixes.parquet``'s columns."""
    import pandas as pd

    f = result.fixes
    return pd.DataFrame(
        {
            "t": f.t,
            "x": f.position[:, 0],
            "y": f.position[:, 1],
            "z": f.position[:, 2],
            "std_x": f.std[:, 0],
            "std_y": f.std[:, 1],
            "std_z": f.std[:, 2],
            "n_meas": f.n_meas,
            "n_used": f.n_used,
            "n_anchors": f.n_anchors,
            "converged": f.converged,
            "residual_rms": f.residual_rms,
        }
    )


def track_table(result) -> "pandas.DataFrame":  # noqa: F821, UP037
    """``track.parquet``'s columns."""
    import pandas as pd

    tr = result.track
    if tr is None:
        cols = ["t", "x", "y", "z", "vx", "vy", "vz", "std_x", "std_y", "std_z"]
        return pd.DataFrame({c: np.zeros(0) for c in cols})
    p, v, s = tr["position"], tr["velocity"], tr["std"]
    return pd.DataFrame(
        {
            "t": tr["t"],
            "x": p[:, 0],
            "y": p[:, 1],
            "z": p[:, 2],
            "vx": v[:, 0],
            "vy": v[:, 1],
            "vz": v[:, 2],
            "std_x": s[:, 0],
            "std_y": s[:, 1],
            "std_z": s[:, 2],
        }
    )


def _fmt(v: object, fmt: str = "{:.3f}") -> str:
    return "-" if v is None else fmt.format(v)


def report_text(result, *, figures: bool = True) -> str:
    """``report.md``: what was located, how, and how well (``figures``: and which figures
    were drawn beside it)."""
    log, s = result.log, result.summary
    fo = result.options["fix"]
    used = "used" if log.altimeter is not None and fo["use_altimeter"] else "not used"
    lines = [
        f"# Located flight: {log.folder.name}",
        "",
        f"{log.t.size} range differences over {log.duration:.1f} s from {len(log.anchor_ids)} "
        f"anchors; altimeter {used}"
        f"; windows of {fo['window']:g} s, loss {fo['loss']}, row std {fo['tdoa_std']:g} m.",
        "",
    ]
    if s is None:
        lines += ["The log has no reference positions, so nothing is evaluated.", ""]
        return "\n".join(lines)
    lines += [
        f"Evaluation: {s['rule']}.",
        "",
        "| estimate | axis | median [m] | p90 [m] | RMSE [m] | share > 1 m or none | n |",
        "|---|---|---|---|---|---|---|",
    ]
    for key, label in (
        ("fixes", "fixes (good)"),
        ("fixes_all", "fixes (all)"),
        ("track", "track"),
        ("track_filtered", "track (causal)"),
    ):
        if key not in s:
            continue
        for axis, name in (("3d", "3-D"), ("h", "horizontal"), ("v", "vertical")):
            st = s[key][axis]
            lines.append(
                f"| {label} | {name} | {_fmt(st['median'])} | {_fmt(st['p90'])} | "
                f"{_fmt(st['rmse'])} | {_fmt(st['over_1m'], '{:.1%}')} | {st['n']} |"
            )
    lines += [
        "",
        "Median, p90 and RMSE are over the estimates that have a position; the share counts "
        "one without a position (none) as over 1 m; n counts both.",
        "",
        f"{s['fixes_flagged_share']:.1%} of the {s['airborne_windows']} airborne windows were "
        "flagged as not supported by their data"
        + (
            f" ({s['flagged_over_1m_share']:.0%} of those were off by more than 1 m or had no "
            "position)."
            if s.get("flagged_over_1m_share") is not None
            else "."
        ),
    ]
    if "track" in s:
        lines.append(
            f"The tracker accepted {s['track_accepted_share']:.1%} of the range differences "
            f"and re-initialised {s['track_resets']} time{'' if s['track_resets'] == 1 else 's'}."
        )
    lines += [f"{note}" for note in sparse_notes(result)]
    if figures:
        lines += ["", "Figures: " + ", ".join(f"`{n}`" for n in figure_names(result)) + "."]
    return "\n".join(lines) + "\n"


def sparse_notes(result) -> list[str]:
    """Sentences on a log too sparse for the fixes' window: no good fix, and where the
    track started from (or that there is no track)."""
    f, tr, fo = result.fixes, result.track, result.options["fix"]
    if f.converged.any() or f.t.size == 0:
        return []
    rows = float(np.median(f.n_meas))
    out = [
        f"No window of {fo['window']:g} s gave a good fix (a median of {rows:g} range "
        f"differences per window); a longer --window gives each fix more rows."
    ]
    if tr is not None and tr["start_window"] > fo["window"]:
        out.append(f"The track started from a fix over {tr['start_window']:g} s.")
    elif tr is None and result.options["track"]["enabled"]:
        out.append(
            f"No window up to {MAX_INIT_WINDOW:g} s gave a good fix either, so there is no track."
        )
    return out


def figure_names(result) -> list[str]:
    """The figures :func:`write_result` draws for a ``result`` with a reference (it draws
    none without one)."""
    names = ["top_view.png"]
    if result.log.truth is not None:
        names += ["error_time.png", "error_cdf.png"]
    return [*names, "residuals.png"]


def _save_figure(fig, path: Path) -> None:
    """Write ``fig`` as a PNG, atomically, and close it."""
    import matplotlib.pyplot as plt

    try:
        _atomic(path, lambda p: fig.savefig(p, dpi=120, format="png"))
    finally:
        plt.close(fig)


def _figures(result, out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hexloc.locate.evaluate import errors, truth_at

    log, f, tr = result.log, result.fixes, result.track
    paths = []
    good = f.converged
    # top view
    fig, ax = plt.subplots(figsize=(6.4, 5.6), layout="constrained")
    ax.scatter(log.anchors[:, 0], log.anchors[:, 1], marker="^", s=60, c="k", label="anchors")
    if log.truth is not None:
        path = log.truth[1][:: max(1, len(log.truth[1]) // 4000)]  # enough points to draw
        ax.plot(path[:, 0], path[:, 1], "-", c="0.6", lw=1.5, label="truth")
    ax.plot(f.position[good, 0], f.position[good, 1], ".", ms=3, c="C0", label="fixes (good)")
    ax.plot(f.position[~good, 0], f.position[~good, 1], "x", ms=4, c="C3", label="fixes (flagged)")
    if tr is not None:
        ax.plot(tr["position"][:, 0], tr["position"][:, 1], "-", c="C1", lw=1, label="track")
    ax.set(xlabel="x [m]", ylabel="y [m]", title="Top view", aspect="equal")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    paths.append(out / "top_view.png")
    _save_figure(fig, paths[-1])
    if log.truth is not None:
        ref, _ = truth_at(log, f.t)
        e_f = errors(f.position, ref)["3d"]
        fig, ax = plt.subplots(figsize=(7.0, 3.6), layout="constrained")
        ax.plot(f.t[good], e_f[good], ".", ms=3, label="fixes (good)")
        ax.plot(f.t[~good], e_f[~good], "x", ms=4, c="C3", label="fixes (flagged)")
        curves = [("fixes (good)", e_f[good & np.isfinite(e_f)])]
        if tr is not None:
            rt, _ = truth_at(log, tr["t"])
            e_t = errors(tr["position"], rt)["3d"]
            ax.plot(tr["t"], e_t, "-", lw=1, c="C1", label="track")
            curves.append(("track", e_t[np.isfinite(e_t)]))
        ax.set(xlabel="t [s]", ylabel="3-D error [m]", title="Error against time", yscale="log")
        ax.legend(fontsize=8, loc="upper right")
        paths.append(out / "error_time.png")
        _save_figure(fig, paths[-1])
        fig, ax = plt.subplots(figsize=(5.6, 4.0), layout="constrained")
        for label, e in curves:
            srt = np.sort(e)
            ax.plot(srt, np.arange(1, srt.size + 1) / max(srt.size, 1), label=label)
        ax.set(xlabel="3-D error [m]", ylabel="CDF", title="Error CDF (whole flight)", xscale="log")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
        paths.append(out / "error_cdf.png")
        _save_figure(fig, paths[-1])
    # residuals per pair at the fixes
    rows = f.row_index >= 0
    kept = rows & (f.row_weight >= 0.5)
    idx = f.row_index[rows]
    pair_id = log.i[idx] * 1000 + log.j[idx]
    uniq, inv = np.unique(pair_id, return_inverse=True)
    fig, ax = plt.subplots(figsize=(max(6.0, 0.25 * uniq.size + 2), 4.0), layout="constrained")
    res = f.residual[rows]
    k = kept[rows]
    jitter = (np.random.default_rng(0).random(inv.size) - 0.5) * 0.6
    ax.plot(inv[k] + jitter[k], res[k], ".", ms=1.5, c="C0", label="kept", rasterized=True)
    ax.plot(inv[~k] + jitter[~k], res[~k], ".", ms=2.5, c="C3", label="refused (outliers)",
            rasterized=True)  # fmt: skip
    labels = [f"{log.anchor_ids[u // 1000]}-{log.anchor_ids[u % 1000]}" for u in uniq]
    ax.set_xticks(np.arange(uniq.size), labels, rotation=90, fontsize=6)
    ax.set(xlabel="anchor pair (i-j)", ylabel="residual [m]", title="Residuals per anchor pair")
    ax.set_yscale("symlog", linthresh=1.0)
    ticks = [-100, -10, -1, -0.5, 0, 0.5, 1, 10, 100]
    ax.set_yticks(ticks, [f"{v:g}" for v in ticks])
    ax.legend(fontsize=8, markerscale=4, loc="upper right")
    paths.append(out / "residuals.png")
    _save_figure(fig, paths[-1])
    return paths


def write_result(result, out: Path, *, figures: bool = True) -> list[Path]:
    """Write ``fixes.parquet``, ``track.parquet`` and, with truth, ``summary.json``,
    ``report.md`` and the figures into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    written = [
        _atomic(out / "fixes.parquet", lambda p: fixes_table(result).to_parquet(p, index=False)),
        _atomic(out / "track.parquet", lambda p: track_table(result).to_parquet(p, index=False)),
    ]
    if result.summary is not None:
        text = json.dumps(result.summary, indent=2, default=float)
        written.append(_atomic(out / "summary.json", lambda p: p.write_text(text)))
        rep = report_text(result, figures=figures)
        written.append(_atomic(out / "report.md", lambda p: p.write_text(rep)))
        if figures:
            written += _figures(result, out)
    return written
