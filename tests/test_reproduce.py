"""A miniature ``hexloc reproduce``: the paper's quick config with few trials, end to end.

Runs configs/quick.toml trimmed (10 trials, fewer fixed N, two R, two delta_los) through
the engine, then the figures and the report, and the CLI's ``plot`` once.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pytest
from typer.testing import CliRunner

from hexloc import render
from hexloc.cli import app, packaged_config
from hexloc.experiment import parse_config
from hexloc.experiment.executors import LocalExecutor
from hexloc.experiment.runner import run

TRIALS = 10
FIXED_N = [3, 5, 8, 12, 20]


def _mini_config() -> dict:
    data = tomllib.loads(packaged_config("quick").read_text(encoding="utf-8"))
    data.update(name="paper-mini", trials=TRIALS, chunk_size=TRIALS, rng_block=TRIALS)
    for e in data["experiments"]:
        e["sweep"]["spacing"] = [60.0, 120.0]
        if "delta_los" in e["sweep"]:
            e["sweep"]["delta_los"] = [-0.4, 0.0]
        for s in e["selectors"]:
            if s["name"] == "fixed":
                s["n"] = FIXED_N
    return data


@pytest.fixture(scope="module")
def mini_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[Path], Path]:
    root = tmp_path_factory.mktemp("reproduce") / "paper-mini"
    run(parse_config(_mini_config()), root, executor=LocalExecutor(1))
    figs = render.plot_run(root, d2d_draws=500, workers=2)
    rep = render.write_report(root)
    return root, figs, rep


@pytest.mark.slow
def test_figures_present_and_non_empty(mini_run) -> None:
    root, figs, _ = mini_run
    names = {p.stem for p in figs}
    expected = {
        "eta_surface",
        "d2d_differences_R120",
        "error_vs_n_setup1",
        "error_vs_n_setup1_crb_dense",
        "error_vs_n_setup1_waveform",
        "error_vs_delta_los_setup2_gd_equal",
        "error_vs_delta_los_setup2_gauss_newton_rssi",
        "alg1_n_distribution_setup1",
        "alg1_n_distribution_setup2",
        "rmse_vs_crlb_setup1",
        "rmse_vs_crlb_setup1_crb_dense",
        "rmse_vs_crlb_setup1_waveform",
    }
    assert expected <= names
    for stem in names:
        for ext in (".png", ".pdf"):
            f = root / "figures" / f"{stem}{ext}"
            assert f.is_file() and f.stat().st_size > 0, f


@pytest.mark.slow
def test_report_and_summary(mini_run) -> None:
    root, figs, rep = mini_run
    assert rep == root / "report.md"
    text = rep.read_text(encoding="utf-8")
    assert text.startswith("# Reproduction report: paper-mini")
    for heading in ("## Setup", "## Claims", "## Robustness", "## Figures", "## Discussion"):
        assert heading in text
    assert "| Claim | Statement | Supported | Evidence |" in text
    for cid in ("C1", "C2", "C3", "C4"):
        assert f"| {cid} |" in text
    # every figure embedded by a relative link
    for p in figs:
        if p.suffix == ".png":
            assert f"](figures/{p.name})" in text
    # the setup table comes from the run's own config
    assert "| f_c | 3.5 GHz |" in text
    assert "| R | 60, 120 m |" in text
    assert f"setup1: {TRIALS}" in text
    summary = json.loads((root / "summary.json").read_text(encoding="utf-8"))
    assert summary["groups"]  # the runner's statistics are kept
    claims = summary["claims"]
    assert [c["id"] for c in claims] == ["C1", "C2", "C3", "C4"]
    for c in claims:
        assert set(c) == {"id", "statement", "supported", "evidence"}
        assert isinstance(c["supported"], bool)
        assert c["evidence"]["evaluated"] is True
        assert c["evidence"]["summary"]
    rob = summary["robustness"]
    variants = {(v["measurement"], v["solver"], v["weights"]) for v in rob["variants"]}
    assert variants == {
        (m, s, w)
        for m in ("crb", "crb_dense", "waveform")
        for s, w in (("gd", "equal"), ("gauss_newton", "rssi"))
    }
    for v in rob["variants"]:
        c4 = next(c for c in v["claims"] if c["id"] == "C4")
        # setup 2 runs the crb model only: C4 is never a fake pass elsewhere
        assert (c4["status"] == "not evaluated") == (v["measurement"] != "crb")
    assert set(rob["survives"]) == {"C1", "C2", "C3", "C4"}
    assert rob["optimum_under_weighting"]


@pytest.mark.slow
def test_cli_plot_redraws_and_rewrites_report(mini_run) -> None:
    root, figs, rep = mini_run
    before = rep.stat().st_mtime_ns
    (root / "figures" / "eta_surface.png").unlink()
    result = CliRunner().invoke(app, ["plot", str(root)])
    assert result.exit_code == 0, result.output
    assert f"{len(figs)} figure files" in result.output
    assert (root / "figures" / "eta_surface.png").stat().st_size > 0
    assert rep.stat().st_mtime_ns >= before
    assert len(json.loads((root / "summary.json").read_text())["claims"]) == 4
