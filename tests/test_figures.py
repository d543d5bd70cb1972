"""Figures: the model figures, and plot_run on runs that lack some selectors or sweeps."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import pytest

from hexloc import render
from hexloc.experiment import parse_config
from hexloc.experiment.executors import LocalExecutor
from hexloc.experiment.runner import run
from hexloc.render import figures_model
from hexloc.results import summary_step

TRIALS = 10


def _config(experiments: list[dict], name: str = "tiny") -> dict:
    return {
        "name": name,
        "seed": 7,
        "trials": TRIALS,
        "chunk_size": TRIALS,
        "rng_block": TRIALS,
        "experiments": experiments,
    }


def _run(tmp: Path, experiments: list[dict]) -> Path:
    out = tmp / "run"
    run(parse_config(_config(experiments)), out, executor=LocalExecutor(1), summarize=summary_step)
    return out


def _names(paths: list[Path]) -> set[str]:
    return {p.stem for p in paths}


def _check_files(paths: list[Path]) -> None:
    assert paths
    for p in paths:
        assert p.is_file() and p.stat().st_size > 0, p
    assert {p.suffix for p in paths} == {".png", ".pdf"}
    assert len(paths) == 2 * len(_names(paths))


@pytest.mark.slow
def test_model_figures(tmp_path: Path) -> None:
    eta = figures_model.plot_eta_surface(tmp_path)
    d2d = figures_model.plot_d2d_curves(tmp_path, spacing=90.0, n_draws=200)
    _check_files(eta + d2d)
    assert _names(eta + d2d) == {"eta_surface", "d2d_differences_R90"}
    assert not plt.get_fignums()


@pytest.mark.slow
def test_plot_run_fixed_only(tmp_path: Path) -> None:
    """A generic run with fixed N only: no Algorithm 1, no delta_los sweep."""
    root = _run(
        tmp_path,
        [
            {
                "name": "grid",
                "sweep": {"spacing": [60.0, 120.0]},
                "selectors": [{"name": "fixed", "n": [3, 5, 8]}],
                "solvers": [{"method": "gauss_newton", "weights": "rssi"}],
            }
        ],
    )
    paths = render.plot_run(root, d2d_draws=200, workers=1)
    _check_files(paths)
    # No Algorithm 1 nor objective: the model figures, which explain them, do not belong.
    assert _names(paths) == {
        "error_vs_n_grid",
        "error_cdf_grid",
        "rmse_vs_crlb_grid",
    }
    assert all(p.parent == root / "figures" for p in paths)
    assert not plt.get_fignums()


@pytest.mark.slow
def test_plot_run_dynamic_only_with_delta_sweep(tmp_path: Path) -> None:
    """No fixed N at all, a delta_los sweep and an axis that is not a row column."""
    root = _run(
        tmp_path,
        [
            {
                "name": "los",
                "scenario": {"h_uav": 30.0, "spacing": 150.0},
                "sweep": {"delta_los": [-0.2, 0.0], "link.bandwidth": [10e6, 20e6]},
                "selectors": [{"name": "alg1"}, {"name": "objective"}],
                "solvers": [{"method": "gd", "weights": "equal"}],
            }
        ],
    )
    paths = render.plot_run(root, d2d_draws=200, workers=1)
    _check_files(paths)
    # The d2d figure of the run's own grid (R = 150 m), not the paper's R = 120 m.
    assert _names(paths) == {
        "eta_surface",
        "d2d_differences_R150",
        "error_vs_delta_los_los_gd_equal",
        "error_cdf_los",
        "alg1_n_distribution_los",
    }


def _model_figures(experiments: list[dict], **scenario) -> tuple[list[str], list[float]]:
    from hexloc.render._jobs import model_figures

    data = _config(experiments)
    if scenario:
        data["scenario"] = scenario
    return model_figures(parse_config(data))


def test_model_figures_follow_the_config(tmp_path: Path) -> None:
    alg1 = {"selectors": [{"name": "alg1"}], "solvers": [{"method": "gd", "weights": "equal"}]}
    fixed = {"selectors": [{"name": "fixed", "n": [4, 8]}], "solvers": alg1["solvers"]}
    # One study at R = 150 m: its own grid only.
    assert _model_figures([{"name": "a", **alg1}], spacing=150.0) == (["paper"], [150.0])
    # A spacing sweep and a second channel mode; the fixed-N experiment adds nothing.
    got = _model_figures(
        [
            {"name": "a", "sweep": {"spacing": [60.0, 90.0]}, **alg1},
            {"name": "b", "scenario": {"channel_mode": "3gpp"}, **alg1},
            {"name": "c", "sweep": {"spacing": [500.0]}, **fixed},
        ]
    )
    assert got == (["3gpp", "paper"], [60.0, 90.0])
    assert _model_figures([{"name": "c", **fixed}]) == ([], [])
    # A custom layout has no grid spacing: an eta surface, no d2d figure.
    layout = tmp_path / "nodes.csv"
    layout.write_text("x,y\n" + "".join(f"{30 * i},{17 * (i % 3)}\n" for i in range(25)))
    assert _model_figures([{"name": "a", **alg1}], layout=str(layout)) == (["paper"], [])


def test_plot_run_rejects_non_run(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="not a hexloc run directory"):
        render.plot_run(tmp_path)


@pytest.mark.slow
def test_no_title_of_a_run_figure_is_clipped(tmp_path: Path, monkeypatch) -> None:
    """Every figure a run draws passes the layout rule of ``save``: after it, no title's
    drawn extent leaves the figure (one column of panels and a long experiment name made
    ``error_vs_n_alg1_vs_greedy``'s title overflow both sides); the eta surface's legend
    says what its two areas are and its z label is upright."""
    from hexloc.render import _style

    seen: dict[str, list[str]] = {}
    legends: dict[str, list[str]] = {}
    rule = _style.keep_titles_inside

    def checked(fig, **kw):
        rule(fig, **kw)
        key = fig.texts[0].get_text() if fig.texts else fig.axes[0].get_title()
        seen[key] = _style.clipped_titles(fig)
        for ax in fig.axes:
            if ax.name == "3d":
                assert not ax.zaxis.get_rotate_label("a long label")
                assert ax.zaxis.label.get_rotation() == 90
        for leg in [*fig.legends, *(ax.get_legend() for ax in fig.axes)]:
            if leg is not None:
                legends.setdefault(key, []).extend(t.get_text() for t in leg.get_texts())

    monkeypatch.setattr(_style, "keep_titles_inside", checked)
    root = _run(
        tmp_path,
        [
            {
                "name": "alg1_vs_greedy",
                "sweep": {"spacing": [60.0, 120.0]},
                "selectors": [
                    {"name": "fixed", "n": [3, 6]},
                    {"name": "alg1"},
                    {"name": "crlb_greedy"},
                ],
                "solvers": [{"method": "gauss_newton", "weights": "rssi"}],
            }
        ],
    )
    paths = render.plot_run(root, d2d_draws=200, workers=1)
    assert "error_vs_n_alg1_vs_greedy" in _names(paths)
    assert len(seen) == len(_names(paths)), "every figure went through save in this process"
    assert {k: v for k, v in seen.items() if v} == {}
    eta = next(v for k, v in legends.items() if "Path loss exponent" in k)
    assert any(s.startswith("A1:") for s in eta) and any(s.startswith("A2:") for s in eta)


def test_the_layout_rule_wraps_a_title_wider_than_its_figure() -> None:
    from hexloc.render import _style

    fig, ax = plt.subplots(figsize=(4.6, 3.6))
    fig.suptitle("x" * 30 + " a title much wider than one narrow panel " * 3, fontsize=10)
    ax.set_title("an axes title that is also far too long for this one small panel " * 2)
    _style.fit(fig, top=0.75)
    assert _style.clipped_titles(fig)
    h = fig.get_size_inches()[1]
    pos = ax.get_position().height * h
    _style.keep_titles_inside(fig)
    assert _style.clipped_titles(fig) == []
    assert fig.get_size_inches()[1] > h  # taller by the title's added lines ...
    assert ax.get_position().height * fig.get_size_inches()[1] == pytest.approx(pos)  # ... only
    plt.close(fig)


def test_render_modules_are_found_by_name_in_their_folder() -> None:
    """A new ``figures_*`` or ``markdown_*`` module is loaded with the others: the list is
    the folder's listing, not a hand-kept one."""
    from pathlib import Path

    from hexloc import render
    from hexloc.render import _jobs

    folder = Path(_jobs.__file__).parent
    on_disk = sorted(
        p.stem for p in folder.glob("*.py") if p.stem.startswith(("figures_", "markdown"))
    )
    assert list(_jobs.MODULES) == on_disk and render.SUBMODULES == _jobs.MODULES
    _jobs.load()
    import sys

    assert all(f"hexloc.render.{m}" in sys.modules for m in on_disk)


def test_report_sections_follow_their_order_keys(monkeypatch) -> None:
    from hexloc.render import _jobs, markdown

    _jobs.load_report()
    names = [f.__name__ for f in markdown.REPORT_SECTIONS]
    assert names[:3] == ["nlos_section", "edge_section", "flight_section"]
    monkeypatch.setattr(markdown, "REPORT_SECTIONS", list(markdown.REPORT_SECTIONS))
    monkeypatch.setattr(markdown, "_SECTION_ORDER", dict(markdown._SECTION_ORDER))

    def between(res):
        return []

    def last(res):
        return []

    markdown.register_report_section(last)
    markdown.register_report_section(order=15)(between)
    markdown.register_report_section(between, order=99)  # registered once: keeps 15
    names = [f.__name__ for f in markdown.REPORT_SECTIONS]
    assert names == ["nlos_section", "between", "edge_section", "flight_section", "last"]
