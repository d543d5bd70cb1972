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
import os
import re
import signal
import sys
import time
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer
from rich.text import Text

from hexloc._cli_errors import _dispatch, _on_sigterm
from hexloc._cli_output import (
    UserError,
    _claims_note,
    _claims_table,
    _print_path,
    _progress_columns,
    _read_summary,
    _repair_summary,
    _say,
    _start,
    _state,
    _summary_table,
    _verbosity,
    console,
    out_console,
    packaged_config,
)

__all__ = [
    "MAX_FIGURE_DRAWS",
    "MAX_TRIALS",
    "MAX_WORKERS",
    "UserError",
    "app",
    "console",
    "main",
    "out_console",
    "packaged_config",
]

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


class ExecutorKind(StrEnum):
    local = "local"
    dask = "dask"


class FigureName(StrEnum):
    eta = "eta"
    d2d = "d2d"


class ChannelMode(StrEnum):
    paper = "paper"
    gpp = "3gpp"


class _Command(typer.core.TyperCommand):
    """A command whose usage line names its arguments plainly (``hexloc run [OPTIONS]
    CONFIG``; typer would write ``{config}``)."""

    def collect_usage_pieces(self, ctx) -> list[str]:
        return [
            p[1:-1].upper() if p.startswith("{") and p.endswith("}") else p
            for p in super().collect_usage_pieces(ctx)
        ]


def _check_out_dir(out: Path, option: str = "--out", *, writable: bool = False) -> None:
    """Refuse an output folder that is a file (or lies under one), and with ``writable``
    one that cannot take a new file (:func:`_check_writable`), before any work."""
    if os.path.lexists(out) and not out.is_dir():  # a file, or a link to nothing
        raise UserError(f"{option} {out}: exists and is not a directory")
    for parent in out.parents:
        if os.path.lexists(parent):
            if not parent.is_dir():
                raise UserError(f"{option} {out}: {parent} is not a directory")
            break
    if writable:
        _check_writable(out, option)


def _check_writable(out: Path, option: str = "--out") -> None:
    """Refuse an output folder (or, if it does not exist yet, the folder it would be made
    in) that cannot take a new file, before any work."""
    import tempfile

    where = out if out.is_dir() else next((q for q in out.parents if q.is_dir()), Path("."))
    try:
        fd, probe = tempfile.mkstemp(prefix=".hexloc-probe-", dir=where)
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        raise UserError(f"{option} {out}: cannot write in {where}: {err.strerror}") from None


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

    from hexloc import results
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
            summarize=results.summary_step,
        )
        elapsed = time.perf_counter() - t0
    return store, elapsed, counted["total"]


def _print_version(value: bool) -> None:
    if not value:
        return
    import hexloc

    print(hexloc.version_text())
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
    bias_share: Annotated[float, typer.Option(help="Its share in anchor biases [-].")] = 0.72,
    no_altimeter: Annotated[
        bool, typer.Option("--no-altimeter", help="Ignore altimeter.csv.")
    ] = False,
    no_rssi: Annotated[
        bool, typer.Option("--no-rssi", help="Ignore rssi.csv (use every anchor).")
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
    _check_out_dir(out, writable=True)
    try:
        fix_opt = FixOptions(
            window=window,
            loss=loss.value,
            tdoa_std=tdoa_std,
            bias_share=bias_share,
            use_altimeter=not no_altimeter,
            selector=None if no_rssi else FixOptions.selector,
            altimeter_std=altimeter_std,
            altimeter_bias=altimeter_bias,
        )
        track_opt = TrackOptions(enabled=not no_track, smooth=not no_smooth, accel_psd=accel_psd)
    except ValueError as err:  # "FixOptions.tdoa_std = ..." names the option it came from
        raise UserError(
            re.sub(r"^\w+Options\.(\w+)", lambda m: "--" + m[1].replace("_", "-"), str(err))
        ) from None
    t0 = time.perf_counter()
    log = read_log(flight, sort_time=sort_time)
    with console.status(f"locating {log.t.size} rows of {flight}", spinner="line"):
        result = run_locate(log, fix_options=fix_opt, track_options=track_opt)
        _start(out)
        paths = write(result, out, figures=not no_figures)
    from hexloc.locate.output import warning_lines

    for note in warning_lines(result):
        console.print(Text(f"hexloc: warning: {note}"), highlight=False, soft_wrap=True)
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
        code = _dispatch(app, argv)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    if code:
        sys.exit(code)
