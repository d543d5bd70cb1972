"""Figures and report.md, from a run's compact results (:mod:`hexloc.results`).

Its modules::

    figures_model  the paper's model figures (eta surface, d2d differences)
    figures_run    the run figures' registry: RMSE vs N, error CDFs, delta_los, Algorithm 1's
                   N, CRLB (drawn in figures_rmse and figures_dist)
    figures_edge   the edge study's run figures (a uav_offset sweep)
    figures_nlos   the NLOS bias study's figures
    markdown       report.md for any run
    markdown_claims  the paper's claims, robustness and discussion for the paper's runs
    markdown_edge  the edge study's report section
    markdown_nlos  the NLOS bias study's report section

``figures_run`` and ``markdown`` never import each other; a study's modules (such as
``figures_nlos`` and ``markdown_nlos``) register its figures into the one and its report
section into the other; this module composes them. The report modules load no plotting
library, so a report without figures never imports matplotlib.
:func:`render_run` reads the rows once and makes everything::

    from hexloc import render
    out = render.render_run("results/my-run")   # figures/, report.md, summary.json

The figures are drawn by worker processes (one per core, at most four), the most expensive
first, while the report's text is made; the calling process writes every file, each
atomically (:mod:`hexloc.render._pool`). :func:`figure_workers` starts them ahead of time,
so that they load the drawing code and draw the model figures while a simulation runs::

    with render.figure_workers() as workers:
        store = runner.run(config, out, ...)
        render.render_run(out, results=store.results, pool=workers)

Importing this package loads no plotting library: the modules above load on first use.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hexloc import _lazy
from hexloc._io.files import atomic_write_text
from hexloc.render import _jobs
from hexloc.render._pool import SHARED, Call, FigureWorkers, RenderError
from hexloc.render._sink import write_files

if TYPE_CHECKING:
    from hexloc.config import RunConfig
    from hexloc.results import RunResults

__all__ = [
    "SUBMODULES",
    "FigureWorkers",
    "RenderError",
    "Rendered",
    "figure_workers",
    "plot_run",
    "render_run",
    "write_report",
]

#: The drawing and report modules (:data:`hexloc.render._jobs.MODULES`, found by name in
#: this folder), loaded on first use (``render.figures_run``, ``render.markdown``) through
#: :mod:`hexloc._lazy`.
SUBMODULES = _jobs.MODULES
__getattr__, __dir__ = _lazy.submodules(__name__, SUBMODULES, globals())


@dataclass(frozen=True)
class Rendered:
    """What :func:`render_run` wrote."""

    figures: list[Path]
    report: Path | None
    results: RunResults


def figure_workers(
    workers: int | None = None, *, d2d_draws: int = 5000, config: RunConfig | None = None
) -> FigureWorkers:
    """Figure workers for :func:`render_run`, started now (where workers are forked): they
    import the drawing code and draw the model figures of ``config`` at once, e.g. while a
    simulation runs (on the cores it leaves idle between its phases and while it
    summarises).

    Parameters
    ----------
    workers : int, optional
        Processes (default: the cores, at most 4); 1 draws everything later, in the
        calling process.
    d2d_draws : int
        UAV draws for the :math:`d_{2D}` figure (as :func:`render_run`'s).
    config : RunConfig, optional
        The run's config, whose model figures (:func:`hexloc.render._jobs.model_figures`)
        are drawn early; without it they are drawn with the run figures.
    """
    pool = FigureWorkers(workers, warm_up=Call(_jobs.warm_up, (), 0.0, "warm-up"))
    return pool.start(_jobs.model_calls(config, d2d_draws))


def _collect(root: Path) -> RunResults:
    from hexloc.results import collect

    return collect(root)


def _write_summary(root: Path, update: dict[str, Any]) -> None:
    sp = root / "summary.json"
    summary = json.loads(sp.read_text(encoding="utf-8")) if sp.is_file() else {}
    summary.update(update)
    atomic_write_text(sp, json.dumps(_jobs.jsonable(summary), indent=1, allow_nan=False))


def _draw(
    root: Path, res: RunResults, pool: FigureWorkers, *, report: bool, d2d_draws: int
) -> tuple[list[Path], Path | None]:
    """Every figure (and the report) of ``res`` with ``pool``; this process writes."""
    fig_dir = root / "figures"
    pool.share(res)
    plan = pool.run([Call(_jobs.plan, (SHARED, report), 0.0, "the figures' plan")])[0]
    calls = [*_jobs.model_calls(res.config, d2d_draws), *plan]
    drafts: list[Any] = []

    def done(i: int, value: Any, files: list[tuple[str, bytes]]) -> None:
        write_files(fig_dir, files)
        if calls[i].fn is _jobs.report_draft:
            draft, update = value
            _write_summary(root, update)
            drafts.append(draft)

    values = pool.run(calls, done)
    figs = [
        fig_dir / name
        for call, names in zip(calls, values, strict=True)
        if call.fn is not _jobs.report_draft
        for name in names
    ]
    if not report:
        return figs, None
    path = root / "report.md"
    atomic_write_text(path, drafts[0].finish(sorted(fig_dir.glob("*.png"))))
    return figs, path


def _render(
    root: Path,
    res: RunResults,
    *,
    report: bool,
    d2d_draws: int,
    workers: int | None,
    pool: FigureWorkers | None,
) -> tuple[list[Path], Path | None]:
    if pool is not None:
        return _draw(root, res, pool, report=report, d2d_draws=d2d_draws)
    with FigureWorkers(workers, warm_up=Call(_jobs.warm_up, (), 0.0, "warm-up")) as own:
        return _draw(root, res, own, report=report, d2d_draws=d2d_draws)


def plot_run(
    root: str | Path,
    *,
    d2d_draws: int = 5000,
    workers: int | None = None,
    results: RunResults | None = None,
    pool: FigureWorkers | None = None,
) -> list[Path]:
    r"""Draw every figure of a run directory into ``root/figures``: the model figures that
    belong to its config (the :math:`\eta` surface in each channel mode and
    :math:`d'_{2D}`, :math:`d''_{2D}` at each grid spacing R of the experiments with
    Algorithm 1 or the ``objective`` selector) and every run figure its results allow
    (:mod:`hexloc.render.figures_run`).

    Parameters
    ----------
    root : path
        A run directory.
    d2d_draws : int
        UAV draws for the :math:`d_{2D}` figure.
    workers : int, optional
        Processes that draw (default: the cores, at most 4; 1 draws in the calling
        process).
    results : RunResults, optional
        The run's results if already collected (else read once here).
    pool : FigureWorkers, optional
        Workers started earlier (:func:`figure_workers`); ``workers`` is then unused.

    Returns
    -------
    list of Path
        Every file written (PNG and PDF).
    """
    root = Path(root)
    res = results if results is not None else _collect(root)
    figs, _ = _render(root, res, report=False, d2d_draws=d2d_draws, workers=workers, pool=pool)
    return figs


def write_report(
    root: str | Path,
    *,
    results: RunResults | None = None,
    draw_missing: bool = True,
    d2d_draws: int = 5000,
    workers: int | None = None,
) -> Path:
    """Write ``root/report.md`` for any run and refresh ``summary.json``.

    The report holds the setup, summary tables with percentiles and every figure in
    ``root/figures`` (drawn first when the folder holds none and ``draw_missing``); for a
    run of the paper's experiments also the claims, their robustness and the optimum in N,
    whose records are added to ``summary.json`` (``claims``, ``robustness``).

    Returns
    -------
    Path
        ``root/report.md``.
    """
    root = Path(root)
    res = results if results is not None else _collect(root)
    fig_dir = root / "figures"
    if draw_missing and not any(fig_dir.glob("*.png")):
        plot_run(root, results=res, d2d_draws=d2d_draws, workers=workers)
    draft, update = _jobs.report_draft(res)
    path = root / "report.md"
    atomic_write_text(path, draft.finish(sorted(fig_dir.glob("*.png"))))
    _write_summary(root, update)
    return path


def render_run(
    root: str | Path,
    *,
    figures: bool = True,
    report: bool = True,
    d2d_draws: int = 5000,
    workers: int | None = None,
    results: RunResults | None = None,
    pool: FigureWorkers | None = None,
) -> Rendered:
    """Figures and report.md of a run directory from one read of its rows.

    Parameters
    ----------
    root : path
        A run directory (``hexloc run`` or ``hexloc reproduce``).
    figures, report : bool
        What to make.
    d2d_draws, workers, pool
        As :func:`plot_run`; the report's text is made by a worker too, while the
        figures are drawn.
    results : RunResults, optional
        The run's results if already collected (the runner keeps them as
        ``RunStore.results``); else read once here.
    """
    root = Path(root)
    res = results if results is not None else _collect(root)
    if not figures:
        rep = write_report(root, results=res, draw_missing=False) if report else None
        return Rendered([], rep, res)
    figs, rep = _render(root, res, report=report, d2d_draws=d2d_draws, workers=workers, pool=pool)
    return Rendered(figs, rep, res)
