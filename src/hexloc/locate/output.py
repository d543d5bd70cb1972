"""Writing a located flight: row files, summary, report and figures.

All files are drawn and encoded first, written to temporary names beside their targets,
and renamed into place together (see :func:`write_result`): an interrupted or failed write
leaves the folder's previous outputs, never half of one nor a mix of two runs.
"""

from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path

import numpy as np

from hexloc.locate.evaluate import CALIBRATED_MEDIAN
from hexloc.locate.fixes import MAX_INIT_WINDOW

__all__ = ["OUTPUTS", "fixes_table", "track_table", "write_result"]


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
    if log.altimeter is None or not fo["use_altimeter"]:
        used = "not used"
    elif result.fixes.has_altimeter.all():
        used = "used"
    elif not result.fixes.has_altimeter.any():
        used = "given, but no reading lies within a window of any fix: not used"
    else:
        n, w = int(result.fixes.has_altimeter.sum()), result.fixes.has_altimeter.size
        used = f"used in {n} of the {w} windows (the others have no reading near)"
    lines = [
        f"# Located flight: {log.folder.name}",
        "",
        f"{log.t.size} range differences over {log.duration:.1f} s from {len(log.anchor_ids)} "
        f"anchors; altimeter {used}"
        f"; windows of {fo['window']:g} s, loss {fo['loss']}, row std {fo['tdoa_std']:g} m "
        f"(a share {fo['bias_share']:g} of its variance in the anchors' shared biases).",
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
    ]
    if s["fixes_flagged_share"] is None:
        lines.append(unscored_note(s))
    else:
        lines.append(
            f"{s['fixes_flagged_share']:.1%} of the {s['airborne_windows']} airborne windows "
            "were flagged as not supported by their data"
            + (
                f" ({s['flagged_over_1m_share']:.0%} of those were off by more than 1 m or had "
                "no position)."
                if s.get("flagged_over_1m_share") is not None
                else "."
            )
        )
    checks = [
        (label, s[key])
        for key, label in (("fixes_std_check", "good fixes"), ("track_std_check", "track"))
        if s.get(key) and s[key]["x"] is not None
    ]
    if checks:
        lines.append(
            "The reported stds against the errors, median |error / std| in x / y / z "
            f"({CALIBRATED_MEDIAN:.3f} where they are right, more where they are too small): "
            + "; ".join(
                f"{label} " + " / ".join(_fmt(c[a], "{:.2f}") for a in "xyz") for label, c in checks
            )
            + "."
        )
    if "track" in s:
        n = s["track_resets"]
        acc = s["track_accepted_share"]
        took = (
            f"accepted {acc:.1%} of the range differences"
            if np.isfinite(acc)
            else "had no range difference after its start"
        )
        lines.append(f"The tracker {took} and re-initialised {n} time{'' if n == 1 else 's'}.")
    lines += sparse_notes(result)
    if figures:
        lines += ["", "Figures: " + ", ".join(f"`{n}`" for n in figure_names(result)) + "."]
    return "\n".join(lines) + "\n"


def unscored_note(summary: dict) -> str:
    """The sentence for a reference under which no window was scored."""
    return (
        f"No window was scored: none of the {summary['windows']} falls where the reference "
        f"is above {summary['airborne_above']:g} m (does it overlap the log's times, and is "
        "it in the anchors' frame?)."
    )


def warning_lines(result) -> list[str]:
    """What the command warns of: a log too sparse for its windows, a reference under
    which nothing was scored."""
    out = sparse_notes(result)
    if result.summary is not None and result.summary["fixes_flagged_share"] is None:
        out.append(unscored_note(result.summary))
    return out


def sparse_notes(result) -> list[str]:
    """Sentences on a log whose windows gave few good fixes: why none was good (too few
    rows, or rows that fit no position), and where the track started from (or that there
    is none)."""
    f, tr, fo = result.fixes, result.track, result.options["fix"]
    if f.t.size == 0:
        return []
    out = []
    rows = float(np.median(f.n_meas))
    if not f.converged.any():
        need = 4 if f.has_altimeter.any() else 5  # the unknowns and two rows beyond them
        if rows < need:
            out.append(
                f"No window of {fo['window']:g} s gave a good fix: they hold a median of "
                f"{rows:g} range differences, fewer than a fix needs ({need}); a longer "
                "--window gives each fix more rows."
            )
        else:
            out.append(
                f"No window of {fo['window']:g} s gave a good fix, although they hold a median "
                f"of {rows:g} range differences: the rows fit no position well enough (check "
                "the anchors' positions and ids, the sign of tdoa = |p - a_j| - |p - a_i|, "
                "--tdoa-std and the altimeter)."
            )
    if tr is not None and tr["start_window"] > fo["window"]:
        out.append(
            f"{f.converged.mean():.0%} of the {fo['window']:g} s windows gave a good fix, so "
            f"the track started and restarts from fixes over {tr['start_window']:g} s."
        )
    elif tr is None and result.options["track"]["enabled"] and not f.converged.any():
        out.append(
            f"No window up to {MAX_INIT_WINDOW:g} s gave a good fix either, so there is no track."
            if fo["window"] < MAX_INIT_WINDOW
            else "So there is no track."
        )
    return out


def figure_names(result) -> list[str]:
    """The figures :func:`write_result` draws for a ``result`` with a reference (it draws
    none without one)."""
    names = ["top_view.png"]
    if result.log.truth is not None:
        names += ["error_time.png", "error_cdf.png"]
    return [*names, "residuals.png"]


def _png(fig) -> bytes:
    """``fig`` as PNG bytes; the figure is closed."""
    import io

    import matplotlib.pyplot as plt

    try:
        buf = io.BytesIO()
        fig.savefig(buf, dpi=120, format="png")
        return buf.getvalue()
    finally:
        plt.close(fig)


def _figures(result) -> list[tuple[str, bytes]]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hexloc.locate.evaluate import errors, truth_at

    log, f, tr = result.log, result.fixes, result.track
    files: list[tuple[str, bytes]] = []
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
    files.append(("top_view.png", _png(fig)))
    if log.truth is not None:
        ref, inside = truth_at(log, f.t)
        e_f = np.where(inside, errors(f.position, ref)["3d"], np.nan)  # the scored times
        fig, ax = plt.subplots(figsize=(7.0, 3.6), layout="constrained")
        ax.plot(f.t[good], e_f[good], ".", ms=3, label="fixes (good)")
        ax.plot(f.t[~good], e_f[~good], "x", ms=4, c="C3", label="fixes (flagged)")
        curves = [("fixes (good)", e_f[good & np.isfinite(e_f)])]
        if tr is not None:
            rt, inside_t = truth_at(log, tr["t"])
            e_t = np.where(inside_t, errors(tr["position"], rt)["3d"], np.nan)
            ax.plot(tr["t"], e_t, "-", lw=1, c="C1", label="track")
            curves.append(("track", e_t[np.isfinite(e_t)]))
        ax.set(xlabel="t [s]", ylabel="3-D error [m]", title="Error against time", yscale="log")
        ax.legend(fontsize=8, loc="upper right")
        files.append(("error_time.png", _png(fig)))
        fig, ax = plt.subplots(figsize=(5.6, 4.0), layout="constrained")
        for label, e in curves:
            srt = np.sort(e)
            ax.plot(srt, np.arange(1, srt.size + 1) / max(srt.size, 1), label=label)
        ax.set(xlabel="3-D error [m]", ylabel="CDF", title="Error CDF (whole flight)", xscale="log")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
        files.append(("error_cdf.png", _png(fig)))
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
    files.append(("residuals.png", _png(fig)))
    return files


#: Every file :func:`write_result` may write.
OUTPUTS = (
    "fixes.parquet",
    "track.parquet",
    "summary.json",
    "report.md",
    "top_view.png",
    "error_time.png",
    "error_cdf.png",
    "residuals.png",
)


def _parquet(frame) -> bytes:
    import io

    buf = io.BytesIO()
    frame.to_parquet(buf, index=False)
    return buf.getvalue()


def _recover(out: Path) -> None:
    """Undo what a write killed part-way left in ``out``: an earlier output moved aside
    whose replacement never came goes back; temporary files and outputs already replaced
    are removed (the next write replaces the rest)."""
    for name in OUTPUTS:
        old, tmp = out / f".{name}.old", out / f".{name}.tmp"
        with contextlib.suppress(OSError):
            if old.is_file() and not (out / name).exists():
                os.replace(old, out / name)
            elif old.is_file():
                old.unlink()
        with contextlib.suppress(OSError):
            tmp.unlink()


def write_result(result, out: Path, *, figures: bool = True) -> list[Path]:
    """Write ``fixes.parquet``, ``track.parquet`` and, with truth, ``summary.json``,
    ``report.md`` and the figures into ``out``; return their paths.

    Everything is drawn and encoded first, then written to temporary names beside the
    targets. Only when every file is on disk are the previous outputs moved aside and the
    new ones renamed into place; a failure at any step (a full disk, a file that cannot be
    moved) puts the previous outputs back and removes the temporary files. Outputs of an
    earlier run that this one does not write (a report, figures) are removed with the
    rest, so the folder never mixes two runs.
    """
    files = [
        ("fixes.parquet", _parquet(fixes_table(result))),
        ("track.parquet", _parquet(track_table(result))),
    ]
    if result.summary is not None:
        files.append(("summary.json", json.dumps(result.summary, indent=2, default=float)))
        files.append(("report.md", report_text(result, figures=figures)))
        if figures:
            files += _figures(result)
    out.mkdir(parents=True, exist_ok=True)
    _recover(out)
    tmps: list[Path] = []
    moved: list[tuple[Path, Path]] = []  # (target, where its previous file waits)
    placed: list[Path] = []
    try:
        for name, data in files:
            tmps.append(out / f".{name}.tmp")
            if isinstance(data, str):
                tmps[-1].write_text(data)
            else:
                tmps[-1].write_bytes(data)
        # every previous output out of the way first (a file that cannot be moved stops
        # the write here, with nothing changed), then the new ones in
        for name in OUTPUTS:
            if (out / name).is_file():
                moved.append((out / name, out / f".{name}.old"))
                os.replace(*moved[-1])
        for (name, _), tmp in zip(files, tmps, strict=True):
            os.replace(tmp, out / name)
            placed.append(out / name)
    except BaseException:
        for target in placed:
            with contextlib.suppress(OSError):
                target.unlink()
        for target, old in reversed(moved):
            with contextlib.suppress(OSError):
                os.replace(old, target)
        raise
    finally:
        for tmp in tmps:
            with contextlib.suppress(OSError):
                tmp.unlink()
    for _, old in moved:
        with contextlib.suppress(OSError):
            old.unlink()
    return [out / name for name, _ in files]
