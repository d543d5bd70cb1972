"""The ``hexloc`` command.

    hexloc reproduce [--quick] [--out DIR] [--executor local|dask] [--scheduler ADDR] [--workers N]
    hexloc run CONFIG.toml --out DIR [--resume] [--executor ...] [--trials N]
    hexloc plot DIR
    hexloc figure eta|d2d [--out DIR]

    hexloc --version

Errors, one contract for every command:

* A user's mistake found before anything runs (bad config, bad option, a directory that
  holds another run, an output path that is a file) prints exactly one line
  ``hexloc: error: <file or option>: <what is wrong>`` on stderr, writes nothing, and
  exits with 2.
* A failure while running (disk full, read-only or forbidden output, out of memory, a value
  only the computation finds bad) prints one such line naming the path or value and exits
  with 1; the chunks stored so far are kept and ``--resume`` continues.
* Ctrl-C exits with 130, SIGTERM with 143, each after one line.

Set ``HEXLOC_DEBUG=1`` to see the traceback instead. Tracebacks otherwise only appear for
bugs in hexloc.
"""

from __future__ import annotations

import contextlib
import errno
import math
import os
import signal
import sys
import time
from enum import StrEnum
from importlib import resources
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console, Group
from rich.text import Text

# Start-up: ``hexloc --version`` and ``--help`` import typer and rich's console and no
# more. Every heavier module (rich's progress bar and tables, numpy, pandas, pyarrow,
# numba, matplotlib, Dask, the engine) is imported inside the command that needs it.

#: Largest ``figure d2d --draws``: the draws are held in memory at once (1e6 draws take
#: about 100 MB and a few seconds).
MAX_FIGURE_DRAWS = 1_000_000
#: Largest ``--trials`` override per sweep point.
MAX_TRIALS = 1_000_000_000
#: Largest ``--workers``.
MAX_WORKERS = 1024

app = typer.Typer(
    name="hexloc",
    help="TDoA-based UAV self-localization on a hexagonal grid: reproduce the paper, run sweeps.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    # Plain help: rich markup would swallow the units in brackets ("[m]") of help texts.
    rich_markup_mode=None,
    context_settings={"help_option_names": ["-h", "--help"]},
)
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


class ExecutorKind(StrEnum):
    local = "local"
    dask = "dask"


class FigureName(StrEnum):
    eta = "eta"
    d2d = "d2d"


class ChannelMode(StrEnum):
    paper = "paper"
    gpp = "3gpp"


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


class _Command(typer.core.TyperCommand):
    """A command whose usage line names its arguments plainly (``hexloc run [OPTIONS]
    CONFIG``; typer would write ``{config}``)."""

    def collect_usage_pieces(self, ctx) -> list[str]:
        return [
            p[1:-1].upper() if p.startswith("{") and p.endswith("}") else p
            for p in super().collect_usage_pieces(ctx)
        ]


class UserError(ValueError):
    """A mistake in the command line found before any work (exit code 2)."""


def packaged_config(name: str) -> Path:
    """Path of a config shipped with the package (``paper`` or ``quick``)."""
    return Path(str(resources.files("hexloc.configs").joinpath(f"{name}.toml")))


def _start(path: Path) -> None:
    """Mark the end of the checks: from here on a failure is a run-time failure."""
    _state["running"] = True
    _state["path"] = path


def _check_out_dir(out: Path, option: str = "--out") -> None:
    """Refuse an output folder that is a file (or lies under one) before any work."""
    if out.exists() and not out.is_dir():
        raise UserError(f"{option} {out}: exists and is not a directory")
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir():
                raise UserError(f"{option} {out}: {parent} is not a directory")
            break


def _executor(kind: ExecutorKind, workers: int | None, scheduler: str | None):
    from hexloc.experiment.executors import make_executor

    ex = make_executor(kind.value, workers=workers, scheduler=scheduler)
    capped = getattr(ex, "capped_from", None)
    if capped is not None and int(_state.get("verbosity") or 0) >= 0:
        console.print(
            Text(
                f"hexloc: note: --workers {capped} capped to {ex.n_workers} (the cores of "
                "this machine; more processes would only compete for them)"
            ),
            highlight=False,
            soft_wrap=True,
        )
    return ex


def _run(
    config, out: Path, *, executor, resume: bool, quiet: bool = False, allow_version_change=False
):
    from rich.progress import Progress

    from hexloc.experiment import runner

    # The bar is for a terminal; a log (stderr not a terminal) gets the count on stdout.
    show = not quiet and int(_state.get("verbosity") or 0) >= 0 and console.is_terminal
    counted = {"done": 0, "total": 0}
    with Progress(
        *_progress_columns(), console=console, disable=not show, transient=False, expand=True
    ) as bar:
        # It counts what the runner counts: trials x sweep points (each makes one row per
        # selector and solver).
        task = bar.add_task(config.name, total=None)

        def progress(done: int, total: int, skipped: bool = False) -> None:
            counted.update(done=done, total=total)
            if skipped:  # stored earlier: not part of this run's rate
                bar.reset(task, total=total, completed=done)
            else:
                bar.update(task, completed=done, total=total)

        t0 = time.perf_counter()

        def notify(msg: str) -> None:  # e.g. a damaged chunk computed again on resume
            console.print(Text(f"hexloc: warning: {msg}"), highlight=False, soft_wrap=True)

        store = runner.run(
            config,
            out,
            executor=executor,
            resume=resume,
            progress=progress,
            allow_version_change=allow_version_change,
            notify=notify,
        )
        elapsed = time.perf_counter() - t0
    return store, elapsed, counted["total"]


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


def _print_version(value: bool) -> None:
    if not value:
        return
    import hexloc

    info = hexloc.version_info()
    extra = ""
    if info["commit"]:
        extra = f" (commit {str(info['commit'])[:12]}{', modified' if info['dirty'] else ''})"
    print(f"hexloc {info['version']}{extra}")
    raise typer.Exit(0)


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option(
            "--version",
            help="Print the version and commit, then exit.",
            is_eager=True,
            callback=_print_version,
        ),
    ] = False,
) -> None:
    """TDoA-based UAV self-localization on a hexagonal grid: reproduce the paper, run sweeps."""


_WORKERS_HELP = "Worker processes (default: all cores)."

Quiet = Annotated[
    bool,
    typer.Option("-q", "--quiet", help="Print only errors and warnings: no progress, no tables."),
]
Verbose = Annotated[
    bool,
    typer.Option("-v", "--verbose", help="Also print every summary row and every file written."),
]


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


_PERCENTILES_HELP = "Show the 90 % points of the horizontal and vertical error in the summary."


@app.command(cls=_Command)
def run(
    config: Annotated[Path, typer.Argument(help="Run configuration (TOML).")],
    out: Annotated[Path, typer.Option("--out", help="Run directory to create.")],
    resume: Annotated[bool, typer.Option("--resume", help="Continue a killed run.")] = False,
    executor: Annotated[ExecutorKind, typer.Option(help="Where chunks run.")] = ExecutorKind.local,
    scheduler: Annotated[
        str | None, typer.Option(help="Address of a running Dask scheduler (with dask).")
    ] = None,
    workers: Annotated[int | None, typer.Option(help=_WORKERS_HELP, min=1, max=MAX_WORKERS)] = None,
    trials: Annotated[
        int | None,
        typer.Option(
            help="Override the trials per sweep point.",
            min=1,
            max=MAX_TRIALS,
        ),
    ] = None,
    no_figures: Annotated[bool, typer.Option("--no-figures", help="Skip figures.")] = False,
    percentiles: Annotated[bool, typer.Option("--percentiles", help=_PERCENTILES_HELP)] = False,
    allow_version_change: Annotated[
        bool,
        typer.Option(
            "--allow-version-change", help="With --resume: continue a run of another version."
        ),
    ] = False,
    quiet: Quiet = False,
    verbose: Verbose = False,
) -> None:
    """Run a sweep from CONFIG into --out: per-trial rows, summary.json, figures."""
    from hexloc.experiment import RunStore, load_config

    _verbosity(quiet, verbose)
    cfg = load_config(config, trials=trials)
    _check_out_dir(out)
    # Refused before any worker or cluster starts.
    RunStore(out).check(cfg, resume=resume, allow_version_change=allow_version_change)
    _start(out)
    with _figure_workers(not no_figures, cfg) as pool:
        with _executor(executor, workers, scheduler) as ex:
            store, elapsed, total = _run(
                cfg, out, executor=ex, resume=resume, allow_version_change=allow_version_change
            )
        figs, rep = _plot(store.root, figures=not no_figures, results=store.results, pool=pool)
    _finish(store.root, elapsed, figs, rep, total=total, percentiles=percentiles, trials=cfg.trials)


def _figure_workers(figures: bool = True, config=None):
    """The figure workers, started before the simulation so that they load the drawing
    code and draw the model figures of ``config`` meanwhile (a no-op context without
    figures)."""
    if not figures:
        return contextlib.nullcontext()
    from hexloc import render

    return render.figure_workers(config=config)


def _plot(
    root: Path, *, figures: bool = True, results=None, pool=None
) -> tuple[list[Path], Path | None]:
    """Figures and report.md of any run, from one read of its rows (none when the
    runner's summary already read them)."""
    from hexloc import render

    out = render.render_run(root, figures=figures, results=results, pool=pool)
    return out.figures, out.report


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

    from hexloc.experiment import runner

    summary = runner.summarize(store, store.read_config())
    store.write_text("summary.json", json.dumps(summary, indent=1))
    console.print(
        Text(f"hexloc: warning: {why}: written again from the rows"),
        highlight=False,
        soft_wrap=True,
    )
    return store.results


def _print_path(label: str, path: object) -> None:
    _say(f"  {label:<18}{path}", markup=False)


def _finish(
    root: Path,
    elapsed: float,
    figs: list[Path],
    report: Path | None = None,
    total: int = 0,
    *,
    percentiles: bool = False,
    trials: int | None = None,
    quick: bool = False,
) -> None:

    verbose = int(_state.get("verbosity") or 0) > 0
    summary = _read_summary(root)
    _state["complete"] = root  # everything is written; what remains is printing it
    claims = report is not None and summary.get("claims")
    if claims:
        _say(_claims_table(summary))
        _say(Text(_claims_note(summary, trials=trials, quick=quick)))
    if percentiles or verbose or not claims:
        _say(_summary_table(summary, percentiles=percentiles, max_rows=None if verbose else 24))
    _say(Text(f"Run directory: {root}  ({elapsed:.1f} s)"))
    if total:
        _print_path("trials x points:", f"{total:,}")
    _print_path("per-trial rows:", root / "rows")
    _print_path("summary:", root / "summary.json")
    if figs:
        _print_path("figures:", f"{root / 'figures'} ({len(figs)} files)")
        if verbose:
            for f in figs:
                _print_path("", f)
    if report is not None:
        _print_path("report:", report)


@app.command(cls=_Command)
def plot(
    run_dir: Annotated[Path, typer.Argument(help="A run directory.")],
    percentiles: Annotated[bool, typer.Option("--percentiles", help=_PERCENTILES_HELP)] = False,
    quiet: Quiet = False,
    verbose: Verbose = False,
) -> None:
    """Redraw the figures and report.md of a run directory from its stored results."""
    from hexloc.experiment.store import RunStore

    _verbosity(quiet, verbose)
    store = RunStore(run_dir)
    if not store.exists():
        raise UserError(f"{run_dir}: not a hexloc run directory (no manifest.json)")
    if not store.read_manifest().get("complete"):
        console.print(
            Text(
                f"hexloc: warning: {run_dir} is an unfinished run; the figures show only the "
                "chunks stored so far (--resume completes it)"
            ),
            soft_wrap=True,
        )
    store.check_rows()  # damaged, swapped or rewritten chunks are refused, named
    _check_out_dir(store.root / "figures", "figures folder")
    results = _repair_summary(store)
    _start(store.root / "figures")
    with _figure_workers() as pool:  # they start while the rows are read
        figs, _ = _plot(store.root, pool=pool, results=results)
    if percentiles:
        summary = _read_summary(store.root)
        _say(_summary_table(summary, percentiles=True, max_rows=None if verbose else 24))
    _say(Text(f"{len(figs)} figure files in {store.root / 'figures'}"))
    if verbose:
        for f in figs:
            _print_path("", f)


@app.command(cls=_Command)
def reproduce(
    quick: Annotated[
        bool, typer.Option("--quick", help="Fewer trials (configs/quick.toml).")
    ] = False,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            help="Run directory.",
            show_default="results/paper, with --quick results/paper-quick",
        ),
    ] = None,
    executor: Annotated[ExecutorKind, typer.Option(help="Where chunks run.")] = ExecutorKind.local,
    scheduler: Annotated[str | None, typer.Option(help="Dask scheduler address.")] = None,
    workers: Annotated[int | None, typer.Option(help=_WORKERS_HELP, min=1, max=MAX_WORKERS)] = None,
    resume: Annotated[bool, typer.Option("--resume", help="Continue a killed run.")] = False,
    quiet: Quiet = False,
    verbose: Verbose = False,
) -> None:
    """Reproduce the paper: its sweeps, figures, and report.md with the claims table."""
    from hexloc.experiment import RunStore, load_config

    _verbosity(quiet, verbose)
    cfg = load_config(packaged_config("quick" if quick else "paper"))
    out = out or Path("results") / ("paper-quick" if quick else "paper")
    _check_out_dir(out)
    RunStore(out).check(cfg, resume=resume)  # before any worker or cluster starts
    _start(out)
    with _figure_workers(True, cfg) as pool:
        with _executor(executor, workers, scheduler) as ex:
            store, elapsed, total = _run(cfg, out, executor=ex, resume=resume)
        figs, rep = _plot(store.root, results=store.results, pool=pool)
    _finish(store.root, elapsed, figs, rep, total=total, trials=cfg.trials, quick=quick)


@app.command(cls=_Command)
def figure(
    name: Annotated[
        FigureName,
        typer.Argument(help="eta: eta surface; d2d: d'_2D, d''_2D."),
    ],
    out: Annotated[Path, typer.Option("--out", help="Folder for the PNG and PDF.")] = Path(
        "results/figures"
    ),
    spacing: Annotated[
        float, typer.Option(help="Grid spacing R for d2d [m].", min=1.0, max=2000.0)
    ] = 120.0,
    draws: Annotated[
        int,
        typer.Option(help="UAV draws for d2d.", min=10, max=MAX_FIGURE_DRAWS),
    ] = 5000,
    mode: Annotated[ChannelMode, typer.Option(help="Channel mode for eta.")] = ChannelMode.paper,
    quiet: Quiet = False,
    verbose: Verbose = False,
) -> None:
    """Draw one of the paper's model figures (no simulation run needed)."""
    from hexloc.render import figures_model as figures

    _verbosity(quiet, verbose)
    _check_out_dir(out)
    _start(out)
    if name is FigureName.eta:
        paths = figures.plot_eta_surface(out, mode=mode.value)
    else:
        paths = figures.plot_d2d_curves(out, spacing=spacing, n_draws=draws)
    for p in paths:
        _say(Text(str(p)))


class LossName(StrEnum):
    tukey = "tukey"
    huber = "huber"
    fde = "fde"
    gauss_newton = "gauss_newton"


@app.command(cls=_Command)
def locate(
    flight: Annotated[
        Path,
        typer.Argument(
            help="Log folder: anchors, tdoa and optional altimeter, rssi, gnss, truth "
            "(.csv or .parquet).",
            show_default=False,
        ),
    ],
    out: Annotated[Path, typer.Option("--out", help="Folder for the fixes, track, report.")],
    window: Annotated[float, typer.Option(help="Window of a snapshot fix [s].")] = 0.1,
    loss: Annotated[LossName, typer.Option(help="Robust loss of the fixes.")] = LossName.tukey,
    tdoa_std: Annotated[float, typer.Option(help="Std of one range difference [m].")] = 0.25,
    no_altimeter: Annotated[
        bool, typer.Option("--no-altimeter", help="Ignore altimeter.csv.")
    ] = False,
    altimeter_std: Annotated[float, typer.Option(help="Altimeter reading noise [m].")] = 0.02,
    altimeter_bias: Annotated[float, typer.Option(help="Added to each reading [m].")] = 0.0,
    accel_psd: Annotated[
        float, typer.Option(help="Tracker's cruise white-acceleration PSD [m^2/s^3].")
    ] = 1.0,
    no_smooth: Annotated[
        bool, typer.Option("--no-smooth", help="Causal track (no backward pass).")
    ] = False,
    no_track: Annotated[bool, typer.Option("--no-track", help="Fixes only.")] = False,
    no_figures: Annotated[bool, typer.Option("--no-figures", help="Skip figures.")] = False,
    sort_time: Annotated[
        bool, typer.Option("--sort-time", help="Sort rows whose time goes backwards.")
    ] = False,
    quiet: Quiet = False,
    verbose: Verbose = False,
) -> None:
    """Locate a flight from its measurement log: fixes, a track and, with truth, a report."""
    import time

    from hexloc.locate import FixOptions, TrackOptions, read_log, write
    from hexloc.locate import locate as run_locate

    _verbosity(quiet, verbose)
    _check_out_dir(out)
    fix_opt = FixOptions(
        window=window,
        loss=loss.value,
        tdoa_std=tdoa_std,
        use_altimeter=not no_altimeter,
        altimeter_std=altimeter_std,
        altimeter_bias=altimeter_bias,
    )
    track_opt = TrackOptions(enabled=not no_track, smooth=not no_smooth, accel_psd=accel_psd)
    t0 = time.perf_counter()
    log = read_log(flight, sort_time=sort_time)
    with console.status(f"locating {log.t.size} rows of {flight}", spinner="line"):
        result = run_locate(log, fix_options=fix_opt, track_options=track_opt)
        _start(out)
        paths = write(result, out, figures=not no_figures)
    s = result.summary
    good = int(result.fixes.converged.sum())
    _say(
        Text(
            f"{len(result.fixes.t)} fixes ({good} good), "
            f"{0 if result.track is None else len(result.track['t'])} track points "
            f"in {time.perf_counter() - t0:.1f} s"
        )
    )
    if s is not None:
        for key, label in (("fixes", "fixes (good)"), ("track", "track")):
            if key in s and s[key]["3d"]["median"] is not None:
                st = s[key]["3d"]
                _say(
                    Text(
                        f"{label}: 3-D error median {st['median']:.3f} m, p90 {st['p90']:.3f} m, "
                        f"{st['over_1m']:.1%} over 1 m"
                    )
                )
    for p in paths:
        _say(Text(str(p)))


def _on_sigterm(signum: int, frame: object) -> None:
    if os.getpid() != _state.get("pid"):
        # A forked worker inherited this handler: die quietly, as SIGTERM means.
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        os.kill(os.getpid(), signal.SIGTERM)
        return
    _state["signal"] = "SIGTERM"
    raise KeyboardInterrupt


def _one_line(msg: object) -> str:
    return " ".join(str(msg).split())


def _error(msg: object) -> None:
    """Print ``hexloc: error: <msg>`` as one line on stderr (no markup, no emoji)."""
    line = Text.assemble(("hexloc: error:", "red"), " ", _one_line(msg))
    console.print(line, soft_wrap=True, highlight=False)


def _os_error_message(err: OSError) -> str:
    """``<path>: <what> [ERRNO]``, with the path the command was writing if the error has
    none (unless it was the standard output that failed), and what to do about the common
    faults."""
    path = err.filename or (None if _state.get("stdout_failed") else _state["path"])
    what = err.strerror or _one_line(err) or type(err).__name__
    code = errno.errorcode.get(err.errno or 0, "")
    if path is None:  # no file involved: the output itself (a full or closed stdout)
        return f"cannot write the output: {what}" + (f" [{code}]" if code else "")
    msg = f"{path}: {what}" + (f" [{code}]" if code else "")
    if err.filename2:
        msg += f" (with {err.filename2})"
    if _state["running"]:
        hints = {
            errno.ENOSPC: "free some space",
            errno.EDQUOT: "free some space",
            errno.EROFS: "choose a writable folder",
            errno.EACCES: "choose a folder you may write to",
            errno.EPERM: "choose a folder you may write to",
        }
        hint = hints.get(err.errno or 0)
        if hint:
            msg += f"; {hint}"
    return msg


def _resumable_hint() -> str:
    """``; N stored chunks are kept, ...`` if the interrupted run stored any."""
    from hexloc.experiment.store import RunStore, StoreError

    path = _state["path"]
    if not (_state["running"] and isinstance(path, Path)):
        return ""
    if _state.get("complete"):
        return f"; the run is complete in {path}"
    try:
        chunks = RunStore(path).records()
    except (OSError, ValueError, StoreError):
        return ""
    if not chunks:
        return ""
    n = len(chunks)
    return f"; {n} stored chunk{'s' if n > 1 else ''} kept, rerun with --resume --out {path}"


def _interrupted() -> int:
    sig = _state["signal"] or "SIGINT"
    _error(f"interrupted by {sig}{_resumable_hint()}")
    return 143 if sig == "SIGTERM" else 130


def _dispatch(argv: list[str] | None) -> int:
    """Run the command line; return the exit code after at most one error line."""
    try:  # typer >= 0.2x vendors click
        from typer._click import exceptions as click_exc
    except ImportError:  # pragma: no cover - older typer on the click package
        from click import exceptions as click_exc

    from hexloc.errors import ConfigError

    debug = bool(os.environ.get("HEXLOC_DEBUG"))
    try:
        rv = app(args=argv, prog_name="hexloc", standalone_mode=False)
    except click_exc.NoArgsIsHelpError as err:
        print(err.ctx.get_help() if err.ctx else "")
        return 0
    except click_exc.UsageError as err:
        hint = f" (see '{err.ctx.command_path} --help')" if err.ctx else ""
        _error(err.format_message() + hint)
        return 2
    except click_exc.ClickException as err:
        _error(err.format_message())
        return 2
    except (getattr(click_exc, "Abort", KeyboardInterrupt), KeyboardInterrupt):
        return _interrupted()
    except (ConfigError, UserError) as err:
        if debug:
            raise
        _error(err)
        return 2
    except MemoryError:
        if debug:
            raise
        _error(f"{_state['path'] or 'hexloc'}: out of memory{_resumable_hint()}")
        return 1
    except OSError as err:
        if debug:
            raise
        _error(_os_error_message(err) + _resumable_hint())
        return 1 if _state["running"] else 2
    except ValueError as err:
        if debug:
            raise
        from hexloc.plugins import PluginError

        if isinstance(err, PluginError) and int(_state.get("verbosity") or 0) > 0:
            import traceback

            traceback.print_exception(err, file=sys.stderr)  # where in the plugin
        _error(f"{err}{_resumable_hint()}")
        return 1 if _state["running"] else 2
    if rv == 130:  # typer turns a KeyboardInterrupt (Ctrl-C, SIGTERM) into exit code 130
        return _interrupted()
    return rv if isinstance(rv, int) else 0


def main(argv: list[str] | None = None) -> None:
    """Console entry point: the error contract of the module docstring.

    Parameters
    ----------
    argv : list of str, optional
        Arguments after the program name (default: ``sys.argv[1:]``).
    """
    _state.update(
        running=False,
        path=None,
        signal=None,
        verbosity=0,
        pid=os.getpid(),
        complete=None,
        stdout_failed=False,
    )
    previous = None
    try:
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:  # not the main thread: leave signals alone
        previous = None
    try:
        code = _dispatch(argv)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    if code:
        sys.exit(code)
