"""The calls that make a run's figures and report, for the figure workers
(:mod:`hexloc.render._pool`).

Importing this module is cheap: the drawing modules are imported inside the calls, so that
the process that starts the workers (and runs the simulation meanwhile) never loads them.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hexloc.render import _sink
from hexloc.render._pool import SHARED, Call

if TYPE_CHECKING:
    from hexloc.results import RunResults

__all__ = ["D2D_SPACING", "jsonable", "load", "model_calls", "plan", "report_draft", "warm_up"]

#: Grid spacing R of the model figure of d'_2D and d''_2D. [m]
D2D_SPACING = 120.0
#: Relative costs (see :data:`hexloc.render.figures_run.FIGURE_COSTS`).
_MODEL_COST = 2.0
_REPORT_COST = 3.0


def load() -> None:
    """Import every drawing and report module (each registers its figures and report
    sections)."""
    from hexloc.render import (  # noqa: F401
        figures_edge,
        figures_flight,
        figures_model,
        figures_nlos,
        figures_run,
        markdown,
        markdown_edge,
        markdown_flight,
    )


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


def eta_surface() -> list[str]:
    """The model figure of the path-loss exponent (names of its files)."""
    from hexloc.render import figures_model

    return _names(figures_model.plot_eta_surface(_sink.captured_dir()))


def d2d_differences(n_draws: int) -> list[str]:
    """The model figure of d'_2D and d''_2D at R = :data:`D2D_SPACING` (names of its
    files)."""
    from hexloc.render import figures_model

    out = _sink.captured_dir()
    return _names(figures_model.plot_d2d_curves(out, spacing=D2D_SPACING, n_draws=n_draws))


def model_calls(d2d_draws: int) -> list[Call]:
    """The model figures (they need no run)."""
    return [
        Call(eta_surface, (), _MODEL_COST, "eta_surface"),
        Call(d2d_differences, (d2d_draws,), _MODEL_COST, f"d2d_differences_R{D2D_SPACING:g}"),
    ]


def plan(res: RunResults, report: bool) -> list[Call]:
    """The calls of the run figures of ``res`` (the shared object), and of the report's
    text if ``report``."""
    load()
    from hexloc.render import figures_run

    calls = figures_run.figure_calls(res)
    if report:
        calls.append(Call(report_draft, (SHARED,), _REPORT_COST, "report.md"))
    return calls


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
    load()
    from hexloc.render import markdown

    paper = markdown.paper_section(res) if markdown.is_paper_run(res) else None
    draft = markdown.draft_markdown(res, paper=paper)
    update = res.summary()
    if paper is not None:
        update.update(paper.to_summary())
    return draft, jsonable(update)
