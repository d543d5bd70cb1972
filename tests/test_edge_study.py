"""The edge study through the engine: placement fields of the config, the azimuth-gap row
column and its summaries, the figures and report section of a uav_offset sweep, the
console percentiles and the packaged configs/edge.toml."""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.dataset as pads
import pytest
from scipy.spatial import Delaunay

from hexloc import deployment
from hexloc.config import ConfigError, ScenarioConfig, sweep_points
from hexloc.experiment import load_config, parse_config, pipeline
from hexloc.experiment.executors import LocalExecutor
from hexloc.experiment.runner import plan, run
from hexloc.render import figures_edge, markdown_edge, write_report
from hexloc.render.figures_run import plan_run_figures
from hexloc.results import collect, summary_step
from hexloc.results import edge as edge_results

DATA = Path(__file__).parent / "data"
EDGE_TINY = DATA / "edge_tiny.toml"

#: Agreement of recomputed floating-point statistics. [-] (relative)
TOL = 1e-12
#: Agreement of a recomputed azimuth gap with the stored one. [deg]
GAP_TOL = 1e-9
#: Standard errors the mean UAV position may lie from the disc centre.
N_SE = 4.0

EDGE_FIGURES = {"edge_error_vs_offset", "edge_azimuth_gap", "edge_deployment", "edge_error_cdf"}


def _base(**scenario: object) -> dict:
    return {
        "name": "t",
        "seed": 3,
        "trials": 20,
        "chunk_size": 10,
        "rng_block": 10,
        "scenario": {"rings": 3, **scenario},
        "experiments": [
            {
                "name": "e",
                "selectors": [{"name": "fixed", "n": [4]}, {"name": "alg1"}],
                "solvers": [{"method": "gauss_newton", "weights": "rssi"}],
            }
        ],
    }


@pytest.fixture(scope="module")
def edge_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("edge") / "run"
    run(load_config(EDGE_TINY), root, executor=LocalExecutor(1), summarize=summary_step)
    return root


def _rows(root: Path) -> pd.DataFrame:
    files = sorted(str(p) for p in (root / "rows").rglob("*.parquet"))
    return pads.dataset(files, format="parquet").to_table().to_pandas()


# -- config ------------------------------------------------------------------------------


def test_placement_fields_default_to_the_paper_and_stay_out_of_the_stream_key() -> None:
    sc = ScenarioConfig()
    assert (sc.uav_placement, sc.uav_offset, sc.uav_bearing, sc.uav_area_scale) == (
        "disc",
        0.0,
        0.0,
        1.0,
    )
    keys = set(sc.stream_data())
    assert not keys & {"uav_placement", "uav_offset", "uav_bearing", "uav_area_scale"}
    moved = ScenarioConfig(uav_offset=0.5, uav_bearing=60.0).stream_data()
    assert moved["uav_offset"] == 0.5 and moved["uav_bearing"] == 60.0
    assert "uav_placement" not in moved


@pytest.mark.parametrize(
    ("key", "value", "needle"),
    [
        ("uav_offset", -0.1, "uav_offset"),
        ("uav_offset", float("nan"), "uav_offset"),
        ("uav_offset", 11.0, "uav_offset"),
        ("uav_offset", "far", "uav_offset"),
        ("uav_bearing", 400.0, "uav_bearing"),
        ("uav_bearing", float("inf"), "uav_bearing"),
        ("uav_placement", "ring", "uav_placement"),
        ("uav_area_scale", 0.0, "uav_area_scale"),
        ("uav_area_scale", -2.0, "uav_area_scale"),
    ],
)
def test_bad_placement_values_are_one_line_errors(key: str, value: object, needle: str) -> None:
    with pytest.raises(ConfigError) as err:
        parse_config(_base(**{key: value}), source="c.toml")
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith("c.toml: scenario.") and needle in msg


def test_placement_fields_sweep_and_a_bad_sweep_value_names_its_point() -> None:
    cfg = _base()
    cfg["experiments"][0]["sweep"] = {"uav_offset": [0.0, 1.0], "uav_bearing": [0.0, 120.0]}
    cfg["experiments"][0]["scenario"] = {"uav_placement": "disc"}
    run_cfg = parse_config(cfg)
    pts = sweep_points(run_cfg, run_cfg.experiments[0])
    assert [(p.scenario.uav_offset, p.scenario.uav_bearing) for p in pts] == [
        (0.0, 0.0),
        (0.0, 120.0),
        (1.0, 0.0),
        (1.0, 120.0),
    ]
    # swept fields reach the summary as axis values (uav_offset is also a row column)
    assert pts[3].axis_columns() == {"uav_offset": 1.0, "uav_bearing": 120.0}
    cfg["experiments"][0]["sweep"] = {"uav_offset": [0.0, -1.0]}
    with pytest.raises(ConfigError, match=r"sweep point \{'uav_offset': -1.0\}: uav_offset"):
        parse_config(cfg)
    cfg["experiments"][0]["sweep"] = {"uav_placement": ["disc", "area"], "uav_area_scale": [0.5]}
    assert len(sweep_points(parse_config(cfg), parse_config(cfg).experiments[0])) == 2


def test_the_study_config_parses() -> None:
    cfg = load_config(Path(__file__).parents[1] / "configs" / "edge.toml")
    (e,) = cfg.experiments
    pts = sweep_points(cfg, e)
    assert sorted({p.scenario.h_uav for p in pts}) == [20.0, 30.0]
    assert {p.scenario.spacing for p in pts} == {90.0}
    assert sorted({p.scenario.uav_offset for p in pts}) == [0.0, 0.25, 0.5, 0.75, 1.0, 1.25]
    assert len(pts) == 12
    names = [s.name for s in e.selectors]
    assert names == ["fixed", "alg1", "alg1_geometry", "crlb_greedy", "oracle"]
    assert e.selectors[0].fixed_ns == list(range(3, 21))
    assert {sv.label for sv in e.solvers} == {"gd/equal", "gauss_newton/rssi"}
    assert cfg.trials_of(e) == 1000


# -- placement through the engine --------------------------------------------------------


def _scenario(cfg: dict) -> ScenarioConfig:
    run_cfg = parse_config(cfg)
    return sweep_points(run_cfg, run_cfg.experiments[0])[0].scenario


def test_offset_beyond_the_outer_ring_puts_every_uav_outside_r_k() -> None:
    sc = _scenario(_base(rings=4, uav_offset=1.25, uav_bearing=30.0))
    st = pipeline.prepare_links(sc, 400, np.random.default_rng(1))
    r_k = 4 * sc.spacing
    r = np.hypot(st.uav[:, 0], st.uav[:, 1])
    assert r.min() > r_k
    # the disc of radius R/2 about 1.25 r_K along 30 deg
    c = 1.25 * r_k * np.array([math.cos(math.radians(30)), math.sin(math.radians(30))])
    assert np.hypot(*(st.uav[:, :2] - c).T).max() <= sc.spacing / 2 + 1e-9
    assert np.allclose(st.uav[:, 2], sc.h_uav)


@pytest.mark.slow
def test_offset_rows_through_the_engine(tmp_path: Path) -> None:
    """Run a whole (small) experiment: the rows record the offset, and the UAV's distance
    to its nearest node is at least the disc's clearance from the outer corner node."""
    cfg = _base(rings=4)
    cfg["experiments"][0]["sweep"] = {"uav_offset": [0.0, 1.25]}
    root = tmp_path / "run"
    run(parse_config(cfg), root, executor=LocalExecutor(1), summarize=summary_step)
    rows = _rows(root)
    assert set(rows["uav_offset"]) == {0.0, 1.25}
    out = rows[rows["uav_offset"] == 1.25]
    # disc centre 0.25 r_K = 90 m beyond the corner node, radius 45 m
    assert out["uav_delta"].min() >= 0.25 * 4 * 90.0 - 45.0 - 1e-9
    assert rows[rows["uav_offset"] == 0.0]["uav_delta"].max() <= 45.0 + 1e-9


def test_area_placement_through_the_pipeline_stays_in_the_scaled_hull() -> None:
    sc = _scenario(_base(rings=2, uav_placement="area", uav_area_scale=0.5))
    st = pipeline.prepare_links(sc, 500, np.random.default_rng(2))
    hull = 0.5 * deployment.hex_grid(sc.spacing, 2)[:, :2]
    assert (Delaunay(hull).find_simplex(st.uav[:, :2]) >= 0).all()
    # and it spreads over the hull, not just the centre disc
    assert np.hypot(st.uav[:, 0], st.uav[:, 1]).max() > sc.spacing / 2


def test_offset_with_a_custom_layout_centres_the_disc_on_r_k_along_the_bearing() -> None:
    layout = str(DATA / "layout_hex7.csv")
    sc = _scenario(_base(layout=layout, uav_offset=1.0, uav_bearing=60.0, spacing=60.0))
    n = 2000
    st = pipeline.prepare_links(sc, n, np.random.default_rng(3))
    r_k = deployment.layout_radius(deployment.as_layout(layout))
    assert r_k == pytest.approx(60.0)
    c = r_k * np.array([0.5, math.sqrt(3) / 2])  # a corner node of the 7-node layout
    # the disc of radius a = R/2: each coordinate has variance a^2 / 4
    se = (sc.spacing / 2) / 2 / math.sqrt(n)
    assert np.all(np.abs(st.uav[:, :2].mean(axis=0) - c) < N_SE * se)
    assert np.hypot(*(st.uav[:, :2] - c).T).max() <= sc.spacing / 2 + 1e-9


# -- the azimuth_gap column --------------------------------------------------------------


def _gap_reference(pos: np.ndarray, uav: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Per trial, in plain Python: sort the selected nodes' bearings, take the largest
    difference between neighbours, the wrap-around one included."""
    out = []
    for p, u, m in zip(pos, uav, mask, strict=True):
        a = sorted(math.degrees(math.atan2(y - u[1], x - u[0])) for x, y in p[m][:, :2])
        if not a:
            out.append(math.nan)
            continue
        gaps = [b - c for c, b in itertools.pairwise(a)] + [360.0 - (a[-1] - a[0])]
        out.append(max(gaps))
    return np.array(out)


def test_azimuth_gap_rows_equal_an_independent_recomputation() -> None:
    cfg = load_config(EDGE_TINY)
    (e,) = cfg.experiments
    tasks = [t for t in plan(cfg, e) if t.spec.point == 1][:1]
    spec = tasks[0].spec
    table = pipeline.simulate(spec, np.random.default_rng(9)).to_pandas()
    # the same draws again, step by step, for the masks
    rng = np.random.default_rng(9)
    sc = spec.scenario
    st = pipeline.prepare_links(sc, spec.n_trials, rng)
    cand = pipeline.rank_candidates(sc, st)
    meas = pipeline.measure(sc, cand, rng)
    masks = pipeline.select(spec.selectors, pipeline.selection_inputs(sc, st, cand, meas))
    assert len(masks) == 5  # fixed 3, fixed 6, alg1, alg1_geometry, crlb_greedy
    for sv in spec.solvers:
        rows = table[(table["solver"] == sv.method) & (table["weights"] == sv.weights)]
        for m in masks:
            sel = rows[rows["selector"] == m.selector]
            if m.n_fixed is not None:
                sel = sel[sel["n_fixed"] == m.n_fixed]
            ref = _gap_reference(cand.positions, st.uav, m.mask)
            np.testing.assert_allclose(sel["azimuth_gap"].to_numpy(), ref, atol=GAP_TOL)
        # an oracle row is a fixed-N row of the same trial, its gap included
        fixed = rows[rows["selector"] == "fixed"]
        for _, r in rows[rows["selector"] == "oracle"].iterrows():
            same = fixed[(fixed["trial"] == r["trial"]) & (fixed["error_3d"] == r["error_3d"])]
            assert r["azimuth_gap"] in set(same["azimuth_gap"])
    # outside the deployment every node is on one side
    assert (table["azimuth_gap"] > 180.0).all()
    assert (table["uav_offset"] == 1.25).all()


def test_summaries_report_the_mean_gap_and_the_one_sided_share(edge_run: Path) -> None:
    rows = _rows(edge_run)
    groups = json.loads((edge_run / "summary.json").read_text())["groups"]
    assert groups, "no groups"
    keys = ["point", "selector", "n_fixed", "solver", "weights"]
    rows["n_fixed"] = rows["n_fixed"].fillna(-1).astype(int)
    by = dict(list(rows.groupby(keys)))
    assert len(by) == len(groups)
    for grp in groups:
        nf = -1 if grp["n_fixed"] is None else grp["n_fixed"]
        g = by[(grp["point"], grp["selector"], nf, grp["solver"], grp["weights"])]
        gap = g["azimuth_gap"].to_numpy(dtype=float)
        assert grp["mean_azimuth_gap"] == pytest.approx(gap.mean(), rel=TOL)
        assert grp["one_sided"] == pytest.approx(np.mean(gap > 180.0), rel=TOL, abs=0)
        assert grp["mean_uav_offset"] == pytest.approx(g["uav_offset"].iloc[0], abs=TOL)
        assert grp["uav_offset"] == g["uav_offset"].iloc[0]  # the sweep axis
    st = pd.DataFrame(groups)
    centre = st[st["uav_offset"] == 0.0]
    outside = st[st["uav_offset"] == 1.25]
    assert (outside["one_sided"] == 1.0).all()
    # at the centre, six or more nodes surround the UAV in most trials (three often not)
    assert centre.loc[centre["mean_n_used"] >= 6, "one_sided"].max() < 0.5
    assert centre["mean_azimuth_gap"].max() < outside["mean_azimuth_gap"].min()


def test_gap_histograms_count_the_rows(edge_run: Path) -> None:
    res = collect(edge_run)
    keys, counts = edge_results.gap_histograms(res, "edge", selectors=["alg1", "fixed"])
    rows = _rows(edge_run)
    rows = rows[(rows["solver"] == "gauss_newton") & rows["selector"].isin(["alg1", "fixed"])]
    assert len(keys) == rows.groupby(["point", "selector", "n_fixed"], dropna=False).ngroups
    for (pt, sel, nf), c in zip(keys.itertuples(index=False), counts, strict=True):
        g = rows[(rows["point"] == pt) & (rows["selector"] == sel)]
        g = g[g["n_fixed"].isna()] if nf < 0 else g[g["n_fixed"] == nf]
        ref, _ = np.histogram(g["azimuth_gap"], bins=edge_results.GAP_BINS)
        np.testing.assert_array_equal(c, ref)


# -- figures and report ------------------------------------------------------------------


def test_edge_figures_apply_only_to_an_offset_sweep(edge_run: Path, tmp_path: Path) -> None:
    res = collect(edge_run)
    jobs = plan_run_figures(res)
    assert EDGE_FIGURES <= {name for name, _ in jobs}
    other = tmp_path / "plain"
    run(parse_config(_base()), other, executor=LocalExecutor(1), summarize=summary_step)
    assert not EDGE_FIGURES & {name for name, _ in plan_run_figures(collect(other))}
    assert not edge_results.has_offset_sweep(collect(other).table)
    assert markdown_edge.edge_section(collect(other)) == []


@pytest.mark.slow
def test_edge_figures_and_report_for_a_small_edge_run(edge_run: Path) -> None:
    res = collect(edge_run).subset("edge")
    out = edge_run / "figures"
    paths = []
    for draw in (
        figures_edge.plot_error_vs_offset,
        figures_edge.plot_azimuth_gap,
        figures_edge.plot_deployment,
        figures_edge.plot_error_cdf_edge,
    ):
        paths += draw(res, "edge", out)
    names = {p.name for p in paths}
    for stem in ("error_vs_offset", "azimuth_gap", "deployment", "error_cdf"):
        assert f"edge_{stem}_edge.png" in names and f"edge_{stem}_edge.pdf" in names
    assert all(p.stat().st_size > 0 for p in paths)
    report = write_report(edge_run, draw_missing=False).read_text()
    assert "## Edge study: edge" in report
    assert "r_K = 270 m" in report  # K = 3 rings of R = 90 m
    assert "![edge_error_vs_offset_edge](figures/edge_error_vs_offset_edge.png)" in report
    assert "p90_h" in report  # the generic summary tables with percentiles
    # the edge table's numbers are the group statistics
    st = edge_results.offset_stats(collect(edge_run), "edge")
    for o in (0.0, 1.25):
        r = st[
            (st["selector"] == "alg1") & (st["solver"] == "gauss_newton") & (st["uav_offset"] == o)
        ].iloc[0]
        assert f"| {o:g} | {r['mean_n']:.1f} | {r['rmse']:.2f} / {r['p90_h']:.2f} |" in report
    section = report[report.index("## Edge study") : report.index("## Figures")]
    assert section.count("### h = 30 m, R = 90 m,") == 2  # one table per solver
    assert "Algorithm 1: RMSE" in section


def test_offset_table_best_fixed_is_the_lowest_rmse(edge_run: Path) -> None:
    st = edge_results.offset_stats(collect(edge_run), "edge")
    sub = st[st["solver"] == "gauss_newton"]
    t = markdown_edge.offset_table(sub)
    for _, r in t.iterrows():
        fx = sub[(sub["selector"] == "fixed") & (sub["uav_offset"] == r["uav_offset"])]
        assert r["best.rmse"] == fx["rmse"].min()
        assert r["best.n"] == fx.loc[fx["rmse"].idxmin(), "n_fixed"]
        g = sub[(sub["selector"] == "alg1_geometry") & (sub["uav_offset"] == r["uav_offset"])]
        assert r["alg1_geometry.p90_h"] == g["p90_h"].iloc[0]


# -- console -----------------------------------------------------------------------------


def test_console_summary_shows_the_offset_and_with_percentiles_p90(edge_run: Path) -> None:
    from rich.console import Console

    from hexloc.cli import _summary_table

    summary = json.loads((edge_run / "summary.json").read_text())

    def text(**kw: object) -> str:
        con = Console(width=400, record=True)
        con.print(_summary_table(summary, **kw))
        return con.export_text()

    plain, pct = text(), text(percentiles=True)
    assert "uav_offset=1.25" in plain and "p90_h/p90_v" not in plain
    assert "p90_h/p90_v" in pct
    g = next(
        x
        for x in summary["groups"]
        if x["selector"] == "alg1" and x["solver"] == "gauss_newton" and x["point"] == 1
    )
    assert f"{g['p90_h']:.2f}/{g['p90_v']:.2f}" in pct


@pytest.mark.slow
def test_run_takes_a_percentiles_flag(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from hexloc.cli import app

    cfg = tmp_path / "c.toml"
    cfg.write_text(
        EDGE_TINY.read_text()
        .replace("trials = 30", "trials = 10")
        .replace('    { method = "gd", weights = "equal", options = { max_iter = 100 } },\n', "")
    )
    out = tmp_path / "run"
    args = ["run", str(cfg), "--out", str(out), "--no-figures", "--workers", "1"]
    res = CliRunner().invoke(app, [*args, "--percentiles"], terminal_width=300)
    assert res.exit_code == 0, res.output
    assert "p90_h/p90_v" in res.output and "uav_offset=1.25" in res.output
    assert "## Edge study: edge" in (out / "report.md").read_text()
