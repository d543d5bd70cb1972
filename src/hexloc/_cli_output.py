"""What the ``hexloc`` command prints and the state it words its errors from.

The consoles (stderr for progress, warnings and errors; stdout for tables and paths), the
progress line, the summary and claims tables, and the record of how far a command got
(``_state``), shared by the command definitions in :mod:`hexloc.cli` and the error
machinery in :mod:`hexloc._cli_errors`. Imports typer-free and light: rich's progress and
table modules, pandas and the results layer load inside the functions that use them.
"""

from __future__ import annotations

import math
import os
import sys
from importlib import resources
from pathlib import Path
from typing import Any

from rich.console import Console, Group
from rich.text import Text

# A closed stdout or stderr (``hexloc ... >&-``) is None: write to nowhere rather than fail
# at import; the run's files are its results.
if sys.stdout is None:
    sys.stdout = open(os.devnull, "w")  # for the process's lifetime
if sys.stderr is None:
    sys.stderr = open(os.devnull, "w")
# Neither console interprets emoji codes (":x:" in a path stays ":x:"); user data is printed
# as rich Text or with markup=False, so brackets in it are kept.
console = Console(stderr=True, emoji=False, highlight=False)
# Tables fit the terminal (80 columns and up); piped output gets a fixed, readable width
# unless COLUMNS says otherwise.
_PIPE_WIDTH = None if sys.stdout.isatty() or os.environ.get("COLUMNS", "").isdigit() else 150
out_console = Console(width=_PIPE_WIDTH, emoji=False, highlight=False)

# What main() needs to word an error: has work started, on which path, which signal; and
# how much to print (-1 quiet, 0 normal, 1 verbose).
_state: dict[str, object] = {"running": False, "path": None, "signal": None, "verbosity": 0}


class UserError(ValueError):
    """A mistake in the command line found before any work (exit code 2)."""


def packaged_config(name: str) -> Path:
    """Path of a config shipped with the package (``paper`` or ``quick``)."""
    return Path(str(resources.files("hexloc.configs").joinpath(f"{name}.toml")))


def _start(path: Path) -> None:
    """Mark the end of the checks: from here on a failure is a run-time failure."""
    _state["running"] = True
    _state["path"] = path


def _verbosity(quiet: bool, verbose: bool) -> int:
    """Record -q/-v for the printing below (-1, 0 or 1); both at once is a mistake."""
    if quiet and verbose:
        raise UserError("-q/--quiet and -v/--verbose: choose one")
    level = -1 if quiet else 1 if verbose else 0
    _state["verbosity"] = level
    return level


def _say(renderable: object, **kwargs: Any) -> None:
    """Print to stdout unless -q; a standard output that cannot take it (full, closed) is
    recorded, so the error names the output rather than the run's folder."""
    if int(_state.get("verbosity") or 0) >= 0:
        try:
            out_console.print(renderable, **kwargs)
        except (OSError, ValueError):
            _state["stdout_failed"] = True
            raise


def _print_path(label: str, path: object) -> None:
    _say(f"  {label:<18}{path}", markup=False)


def _rate_column():
    """A column of trial-points per second, short enough for one 80-column line."""
    from rich.progress import ProgressColumn

    class _Rate(ProgressColumn):
        def render(self, task) -> Text:
            speed = task.finished_speed or task.speed
            return Text(f"{speed:,.0f}/s" if speed else "-/s", style="cyan")

    return _Rate()


#: Widest run name the progress line shows (longer ones end in an ellipsis).
_NAME_WIDTH = 24


def _progress_columns() -> tuple:
    """The progress line: name, bar (the space left), done/total trial-points, rate, ETA.

    Everything but the bar has a bounded width, so the line fits 80 columns and never
    wraps (a wrapped live line is redrawn as a pile of repeated lines)."""
    from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeRemainingColumn
    from rich.table import Column

    return (
        TextColumn(
            "{task.description}",
            markup=False,
            table_column=Column(no_wrap=True, overflow="ellipsis", max_width=_NAME_WIDTH),
        ),
        BarColumn(bar_width=None),
        MofNCompleteColumn(),
        _rate_column(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
    )


_SHORT = {"crlb_greedy": "greedy", "objective": "F(N)", "empirical": "empir."}


def _finite(x: object) -> float | None:
    """``x`` as a float, or ``None`` for a missing value (JSON null, NaN, inf)."""
    try:
        f = float(x)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def _cell(rmse: object, n: object, fmt: str = "{rmse:.2f} ({n:.1f})") -> str:
    r, m = _finite(rmse), _finite(n)
    if r is None:
        return "no fix"  # every solve of the group failed
    return fmt.format(rmse=r, n=m if m is not None else math.nan)


def _axis_keys(groups: list[dict]) -> list[str]:
    """Sweep axes a summary group carries beside the standard columns (e.g. uav_offset):
    in ``summary.json`` they sit between the statistics and the percentiles."""
    if not groups:
        return []
    keys = list(groups[0])
    if "crlb_rms" not in keys or "p50_h" not in keys:
        return []
    return keys[keys.index("crlb_rms") + 1 : keys.index("p50_h")]


def _summary_table(summary: dict, *, max_rows: int | None = 24, percentiles: bool = False) -> Group:
    """One screen: a table per experiment and solver/weights with, per sweep point, the
    best fixed N and every other selector of those rows as RMSE of error_3d [m] with the
    mean N used in brackets ("no fix" where every solve of a group failed); with
    ``percentiles`` also the 90 % points of the horizontal and vertical error [m]
    (``p90_h/p90_v``). Each table has only its own selectors, so that it fits 80 columns
    without breaking a word (cells wrap between numbers). ``max_rows`` caps the rows over
    all tables (``None``: every row)."""
    import pandas as pd
    from rich.table import Table

    df = pd.DataFrame(summary.get("groups") or [])
    title = "RMSE of the 3-D error [m] (mean N used)"
    if percentiles:
        title += " p90_h/p90_v [m]"
    parts: list[Any] = [Text(title)]
    if df.empty:
        return Group(*parts)
    axes = _axis_keys(summary.get("groups") or [])
    show_p = percentiles and "p90_h" in df and "p90_v" in df

    def p90(r: Any) -> str:
        if not show_p:
            return ""
        h, v = _finite(r.get("p90_h")), _finite(r.get("p90_v"))
        return " " + "/".join("-" if x is None else f"{x:.2f}" for x in (h, v))

    df["rmse"] = pd.to_numeric(df["rmse"], errors="coerce")
    # Flight rows: one group per estimate (the snapshot fix and each tracker).
    has_tracker = "tracker" in df and df["tracker"].notna().any()
    keys = ["experiment", "point", "solver", "weights", *(["tracker"] if has_tracker else [])]
    shown = 0
    n_groups = len(df.groupby(keys, sort=False, dropna=False))
    for (exp, solver, weights), part in df.groupby(
        ["experiment", "solver", "weights"], sort=False, dropna=False
    ):
        if max_rows is not None and shown >= max_rows:
            break
        selectors = [s for s in dict.fromkeys(part["selector"]) if s != "fixed"]
        has_fixed = (part["selector"] == "fixed").any()
        table = Table(title=Text(f"{exp}: {solver}/{weights}"), title_justify="left")
        table.add_column("point")
        if has_tracker:
            table.add_column("tracker")
        if has_fixed:
            table.add_column("best fixed", justify="right")
        for sel in selectors:
            table.add_column(Text(_SHORT.get(sel, sel)), justify="right")
        for key, g in part.groupby(keys, sort=False, dropna=False):
            if max_rows is not None and shown >= max_rows:
                break
            shown += 1
            r0 = g.iloc[0]
            where = f"h={r0['h_uav']:g} R={r0['spacing']:g}"
            if _finite(r0.get("delta_los")) not in (None, 0.0):
                where += f" dLOS={r0['delta_los']:+g}"
            if "measurement" in df and len(set(df.loc[df["experiment"] == exp, "measurement"])) > 1:
                where += f" {r0['measurement']}"
            for k in axes:
                v = r0.get(k)
                if v is not None and not (isinstance(v, float) and math.isnan(v)):
                    where += f" {k}={v:g}" if isinstance(v, float) else f" {k}={v}"
            cells: list[str | Text] = [Text(where)]
            if has_tracker:
                cells.append(Text(str(key[4])))
            if has_fixed:
                fx = g[g["selector"] == "fixed"]
                if len(fx) and fx["rmse"].notna().any():
                    b = fx.loc[fx["rmse"].idxmin()]
                    n_fixed = _finite(b.get("n_fixed"))
                    label = "?" if n_fixed is None else f"{n_fixed:.0f}"
                    cells.append(f"{b['rmse']:.2f} (N={label}){p90(b)}")
                else:
                    cells.append("no fix" if len(fx) else "")
            for sel in selectors:
                r = g[g["selector"] == sel]
                cells.append(
                    _cell(r["rmse"].iloc[0], r["mean_n_used"].iloc[0]) + p90(r.iloc[0])
                    if len(r)
                    else ""
                )
            table.add_row(*cells)
        parts.append(table)
    if n_groups > shown:
        parts.append(Text(f"... {n_groups - shown} more rows in summary.json"))
    return Group(*parts)


_VERDICT_STYLE = {"supported": "green", "not supported": "red", "not resolved": "yellow"}


def _claims_table(summary: dict):
    """Per claim: the verdict (supported, not supported, not resolved at this trial count,
    not evaluated), the deciding margin and its 95 % noise half-width [m], the evidence."""
    from rich.table import Table

    from hexloc.results.claims import deciding_margin, verdict

    table = Table(title="The paper's claims (gd, equal weights, crb)", title_justify="left")
    table.add_column("claim")
    table.add_column("verdict")
    table.add_column(Text("margin [m]"), justify="right")
    table.add_column(Text("noise [m]"), justify="right")
    table.add_column("evidence")
    for c in summary.get("claims", []):
        ev = c.get("evidence") or {}
        what = verdict(c)
        style = next((v for k, v in _VERDICT_STYLE.items() if what.startswith(k)), "")
        margin, noise = deciding_margin(ev)
        evidence = ev.get("summary", c.get("statement", ""))
        table.add_row(
            Text(str(c.get("id", ""))),
            Text(what, style=style),
            "-" if _finite(margin) is None else f"{margin:+.3f}",
            "-" if _finite(noise) is None else f"{noise:.3f}",
            Text(str(evidence)),
        )
    table.caption = Text(
        "margin: C1 the interior best N's RMSE gain over the largest N (positive holds); "
        "C2-C4 the worst RMSE difference (negative holds). noise: its 95 % half-width."
    )
    table.caption_justify = "left"
    return table


def _claims_note(summary: dict, *, trials: int | None, quick: bool) -> str:
    """What the verdicts rest on, and where to get the ones this run leaves open."""
    from hexloc.results.claims import VERDICTS, verdict

    open_ = [str(c.get("id")) for c in summary.get("claims", []) if verdict(c) == VERDICTS[2]]
    per = f"{trials:,} trials per point" if trials else "this run's trials"
    text = (
        "A verdict is 'not resolved' when its margin lies inside the 95 % noise half-width "
        f"of {per}: another seed could flip it."
    )
    if open_:
        text += f" Not resolved here: {', '.join(open_)}."
    if quick:
        full = _config_trials("paper")
        text += (
            " This is the quick run; the full run, hexloc reproduce without --quick"
            + (f" ({full:,} trials per point)" if full else "")
            + ", narrows the noise."
        )
    elif open_:
        text += " More trials per point (--trials) narrow the noise."
    return text


def _config_trials(name: str) -> int | None:
    """Trials per point of a packaged config (None if it cannot be read)."""
    import tomllib

    try:
        return int(tomllib.loads(packaged_config(name).read_text(encoding="utf-8"))["trials"])
    except (OSError, KeyError, ValueError, TypeError, tomllib.TOMLDecodeError):
        return None


def _read_summary(root: Path) -> dict:
    """``root/summary.json``; a one-line error naming the file if it is not a summary."""
    import json

    path = root / "summary.json"
    try:
        summary = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise UserError(f"{path}: missing (hexloc plot {root} writes it again)") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise UserError(
            f"{path}: not a summary ({err}); hexloc plot {root} writes it again"
        ) from None
    if not isinstance(summary, dict):
        raise UserError(f"{path}: not a summary (a {type(summary).__name__}, not a table)")
    return summary


def _repair_summary(store):
    """A missing or unreadable ``summary.json`` of a finished run, computed again from its
    rows (with a warning naming it); the results read for it, or None."""
    try:
        _read_summary(store.root)
        return None
    except UserError as err:
        if not store.read_manifest().get("complete"):
            return None
        why = str(err).split("; ")[0]
    import json

    from hexloc import results

    summary = results.summary_step(store, store.read_config(), None)
    store.write_text("summary.json", json.dumps(summary, indent=1))
    console.print(
        Text(f"hexloc: warning: {why}: written again from the rows"),
        highlight=False,
        soft_wrap=True,
    )
    return store.results
