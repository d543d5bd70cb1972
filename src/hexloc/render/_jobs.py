"""The calls that make a run's figures and report, for the figure workers
(:mod:`hexloc.render._pool`).

Importing this module is cheap: the drawing modules are imported inside the calls, so that
the process that starts the workers (and runs the simulation meanwhile) never loads them.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hexloc import _lazy
from hexloc.render import _sink
from hexloc.render._pool import SHARED, Call, FigureWorkers

if TYPE_CHECKING:
    from hexloc.config import RunConfig
    from hexloc.results import RunResults

__all__ = [
    "MODEL_SELECTORS",
    "MODULES",
    "PACKAGE",
    "figure_calls",
    "jsonable",
    "load",
    "load_report",
    "model_calls",
    "model_figures",
    "plan",
    "plot_results",
    "report_draft",
    "run_figure",
    "warm_up",
]

#: The package, and its drawing and report modules, found by name in its folder: a new
#: ``figures_*`` module (registering run figures) or ``markdown_*`` module (registering a
#: report section) is loaded with the others, and needs no line anywhere else.
PACKAGE = __name__.rpartition(".")[0]
MODULES = _lazy.discover([os.path.dirname(__file__)], ("figures_", "markdown"))

#: Selectors whose rule the model figures explain: they evaluate the path-loss exponent
#: eta and the discrete differences d'_2D(N), d''_2D(N) of the node distances.
MODEL_SELECTORS = frozenset({"alg1", "objective"})
#: Relative costs (as a run figure's registered ``cost``).
_MODEL_COST = 2.0
_REPORT_COST = 3.0


def load_report() -> None:
    """Import every report module (``markdown_*``; each registers its report section). None
    of them loads a plotting library, so a report without figures never does."""
    _lazy.load(PACKAGE, [m for m in MODULES if m.startswith("markdown_")])


def load() -> None:
    """Import every drawing and report module (``figures_*`` register their figures,
    ``markdown_*`` their report sections)."""
    load_report()
    _lazy.load(PACKAGE, [m for m in MODULES if m.startswith("figures_")])


def warm_up() -> None:
    """What a figure worker does first: import the drawing code and the file backends, and
    render a tiny figure once (fonts, the PNG and PDF writers)."""
    import io

    load()
    import matplotlib.backends.backend_agg
    import matplotlib.backends.backend_pdf  # noqa: F401
    import matplotlib.pyplot as plt
    import PIL.PngImagePlugin  # noqa: F401

    fig = plt.figure(figsize=(1.0, 1.0))
    fig.text(0.5, 0.5, "N [-] $d_{2D}$")
    for fmt in ("png", "pdf"):
        fig.savefig(io.BytesIO(), format=fmt)
    plt.close(fig)


def _names(paths: list[Path]) -> list[str]:
    return [p.name for p in paths]


def _eta_stem(mode: str) -> str:
    return "eta_surface" if mode == "paper" else f"eta_surface_{mode}"


def eta_surface(mode: str = "paper") -> list[str]:
    """The model figure of the path-loss exponent in channel mode ``mode`` (names of its
    files)."""
    from hexloc.render import figures_model

    out = _sink.captured_dir()
    return _names(figures_model.plot_eta_surface(out, mode=mode, name=_eta_stem(mode)))


def d2d_differences(spacing: float, n_draws: int) -> list[str]:
    """The model figure of d'_2D and d''_2D on the hexagonal grid of spacing R (names of
    its files)."""
    from hexloc.render import figures_model

    out = _sink.captured_dir()
    return _names(figures_model.plot_d2d_curves(out, spacing=spacing, n_draws=n_draws))


def model_figures(config: RunConfig) -> tuple[list[str], list[float]]:
    """What model figures belong to a run: the channel modes of its eta surfaces and the
    grid spacings R [m] of its d'_2D, d''_2D figures.

    Only sweep points of experiments with a selector of :data:`MODEL_SELECTORS` count (a
    fixed-N study gets neither figure), and only points on the hexagonal grid get a d2d
    figure (a custom layout has no grid spacing to draw).
    """
    from hexloc.config import sweep_points

    modes: set[str] = set()
    spacings: set[float] = set()
    for exp in config.experiments:
        if not any(s.name in MODEL_SELECTORS for s in exp.selectors):
            continue
        for point in sweep_points(config, exp):
            modes.add(point.scenario.channel_mode)
            if point.scenario.layout is None:
                spacings.add(float(point.scenario.spacing))
    return sorted(modes), sorted(spacings)


def model_calls(config: RunConfig | None, d2d_draws: int) -> list[Call]:
    """The calls of the model figures that belong to ``config`` (none without one); they
    need no results, so figure workers can draw them while the run goes on."""
    if config is None:
        return []
    modes, spacings = model_figures(config)
    calls = [Call(eta_surface, (m,), _MODEL_COST, _eta_stem(m)) for m in modes]
    calls += [
        Call(d2d_differences, (r, d2d_draws), _MODEL_COST, f"d2d_differences_R{r:g}")
        for r in spacings
    ]
    return calls


def plan(res: RunResults, report: bool) -> list[Call]:
    """The calls of the run figures of ``res`` (the shared object), and of the report's
    text if ``report``."""
    load()

    calls = figure_calls(res)
    if report:
        calls.append(Call(report_draft, (SHARED,), _REPORT_COST, "report.md"))
    return calls


def run_figure(res: RunResults, name: str, exp: str) -> list[str]:
    """Draw the run figure ``name`` of experiment ``exp`` into a capture
    (:func:`hexloc.render._sink.capture`); returns the names of its files. A worker that
    does not know the name yet imports the drawing modules (:func:`load`) and the run's
    plugins (a plugin's figure)."""
    from hexloc import plugins
    from hexloc.render import figures_run

    if name not in figures_run.RUN_FIGURES:
        load()
        plugins.ensure_loaded(getattr(res.config, "plugins", None))
    draw = figures_run.RUN_FIGURES.lookup(name)
    return [p.name for p in draw(res.subset(exp), exp, _sink.captured_dir())]


def figure_calls(res: RunResults) -> list[Call]:
    """The :class:`~hexloc.render._pool.Call` s that draw the run figures of ``res``
    (:func:`hexloc.render.figures_run.plan_run_figures`), the results the shared object,
    the most expensive (their registered ``cost``) first."""
    from hexloc.render import figures_run

    calls = []
    for name, exp in figures_run.plan_run_figures(res):
        cost = figures_run.RUN_FIGURES.meta(name)["cost"]
        calls.append(Call(run_figure, (SHARED, name, exp), cost, f"{name} of {exp}"))
    return calls


def plot_results(
    res: RunResults,
    out: str | Path,
    *,
    workers: int | None = None,
    extra: Callable[[], list[Path]] | None = None,
) -> list[Path]:
    """Draw every run figure of ``res`` into ``out``; returns the files written.

    ``workers`` processes draw in parallel (default: the cores, at most 4; 1 draws in the
    calling process), the most expensive figures first; this process writes every file
    (:class:`~hexloc.render._pool.FigureWorkers`). ``extra`` (e.g. the model figures) is
    drawn in the calling process first.
    """
    out = Path(out)
    calls = figure_calls(res)
    paths = extra() if extra else []
    with FigureWorkers(1 if len(calls) < 3 else workers) as pool:
        pool.share(res)
        names = pool.run(calls, lambda i, value, files: _sink.write_files(out, files))
    return paths + [out / name for v in names for name in v]


def jsonable(obj: Any) -> Any:
    """``obj`` with numpy scalars as Python numbers and non-finite floats as None."""
    import numpy as np

    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.bool_ | bool):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        return float(obj) if math.isfinite(obj) else None
    return obj


def report_draft(res: RunResults) -> tuple[Any, dict[str, Any]]:
    """``report.md`` but for its figure list (a
    :class:`~hexloc.render.markdown.ReportDraft`), and what the report adds to
    ``summary.json``."""
    load_report()
    from hexloc.render import markdown

    paper = markdown.paper_section(res) if markdown.is_paper_run(res) else None
    draft = markdown.draft_markdown(res, paper=paper)
    update = res.summary()
    if paper is not None:
        update.update(paper.to_summary())
    return draft, jsonable(update)
