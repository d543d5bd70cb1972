"""Flight experiments through the engine: config, rows, invariance, resume, summaries,
figures and the report (tests/data/flight_tiny.toml)."""

from __future__ import annotations

import copy
import json
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from hexloc.config import ConfigError, load_config, parse_config
from hexloc.experiment import schema
from hexloc.experiment.executors import LocalExecutor
from hexloc.experiment.runner import run
from hexloc.experiment.store import RunStore
from hexloc.results import summary_step

TINY = Path(__file__).parent / "data" / "flight_tiny.toml"
#: Sort keys that identify a flight row.
KEYS = [
    "experiment",
    "point",
    "selector",
    "n_fixed",
    "solver",
    "weights",
    "tracker",
    "trial",
    "epoch",
]
#: Agreement of the statistics recomputed from the rows with the summary's. [-]
STAT_RTOL = 1e-9


def tiny_data() -> dict:
    return tomllib.loads(TINY.read_text())


def rows(out: Path) -> pd.DataFrame:
    df = RunStore(out).read_rows()
    df["n_fixed"] = df["n_fixed"].fillna(-1).astype(int)
    df["tracker"] = df["tracker"].fillna("")
    df["epoch"] = df["epoch"].fillna(-1).astype(int)
    return df.sort_values(KEYS).reset_index(drop=True)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("flight") / "run"
    run(load_config(TINY), out, executor=LocalExecutor(1), summarize=summary_step)
    return out


@pytest.fixture(scope="module")
def tiny_rows(tiny_run) -> pd.DataFrame:
    return rows(tiny_run)


# -- config ------------------------------------------------------------------------------


def _mutate(path: str, value):
    def f(d):
        target = d
        parts = path.split(".")
        for p in parts[:-1]:
            target = target[int(p)] if p.isdigit() else target.setdefault(p, {})
        if value is _DEL:
            target.pop(parts[-1])
        else:
            target[parts[-1]] = value

    return f


_DEL = object()

BAD = [
    ("experiments.0.flight.trajectory", "spiral", "flight.trajectory: trajectory 'spiral' is not"),
    ("experiments.0.flight.speed", -1.0, "flight.speed: is outside (0, 100] m/s (got -1.0)"),
    ("experiments.0.flight.bogus", 1.0, "flight.bogus: trajectory 'line' takes no parameter"),
    ("experiments.0.flight.rate", 0.0, "flight.rate: is outside (0, 1000] Hz (got 0.0)"),
    ("experiments.0.flight.warmup", 5.0, "flight.warmup: warmup leaves no epoch"),
    ("experiments.0.flight.hysteresis_db", -3.0, "flight.hysteresis_db: is outside [0, 100] dB"),
    ("experiments.0.flight.start", [float("nan"), 0.0], "flight.start: must be finite"),
    (
        "experiments.0.flight.duration",
        1e9,
        "flight.duration: is outside (0, 86400] s (got 1000000000.0)",
    ),
    (
        "experiments.0.trackers",
        ["snapshot"],
        "trackers.0.name: 'snapshot' labels the per-epoch fix",
    ),
    (
        "experiments.0.trackers",
        [{"name": "k", "accel_psd": -1.0}],
        "trackers.0.accel_psd: is outside (0, 1e+06] m^2/s^3 (got -1.0)",
    ),
    (
        "experiments.0.trackers",
        [{"name": "k", "q": 1.0}],
        "trackers.0.q: tracker kind 'stream' has no option 'q'",
    ),
    (
        "experiments.0.trackers",
        [{"name": "k", "kind": "ekf", "reset_after": 0}],
        "trackers.0.reset_after: is outside [1, 1000000] (got 0)",
    ),
    (
        "experiments.0.trackers",
        [{"name": "k", "reset_after": -1}],
        "trackers.0.reset_after: is outside [0, 1e+06] (got -1)",
    ),
    (
        "experiments.0.trackers",
        [{"name": "k", "clock_states": True}],
        "trackers.0.clock_states: tracker kind 'stream' has no option 'clock_states' (an option "
        "of kind = 'ekf')",
    ),
    (
        "experiments.0.trackers",
        [{"name": "k", "kind": "ekf", "backend": "cuda"}],
        "trackers.0.backend: must be one of ['numba', 'numpy'] (got 'cuda')",
    ),
    ("experiments.0.trackers", ["ekf", "ekf"], "tracker 'ekf' is listed twice"),
    ("experiments.0.trackers", [{"kind": "ukf"}], "trackers.0.kind: must be 'ekf' or 'stream'"),
    ("experiments.1.trackers", ["ekf"], "trackers need a flight table"),
    (
        "experiments.0.selectors",
        [{"name": "fixed", "n": [4]}, {"name": "oracle"}],
        "selector 'oracle' cannot run in a flight",
    ),
    (
        "scenario.clock.sync_interval",
        -1.0,
        "scenario.clock.sync_interval: is outside [0, 3600] s (got -1.0)",
    ),
    ("scenario.clock.drift", 1.0, "scenario.clock.drift: unknown key"),
    ("scenario.spatial.los", -5.0, "scenario.spatial.los: is outside [0, 10000] m (got -5.0)"),
    (
        "experiments.0.sweep",
        {"clock.sync_interval": [0.0, -2.0]},
        "clock.sync_interval: is outside [0, 3600] s (got -2.0)",
    ),
]


@pytest.mark.parametrize(
    ("path", "value", "message"), BAD, ids=[b[0] + "=" + repr(b[1])[:20] for b in BAD]
)
def test_flight_config_errors_are_one_line(path, value, message):
    d = copy.deepcopy(tiny_data())
    _mutate(path, value)(d)
    with pytest.raises(ConfigError) as err:
        parse_config(d, source="f.toml")
    text = str(err.value)
    assert "\n" not in text
    assert text.startswith("f.toml: ")
    assert message in text, text


def test_flight_config_is_derived_from_the_core():
    from hexloc.flight import ClockParams, EkfParams, SpatialParams
    from hexloc.flight.stream import StreamParams

    cfg = load_config(TINY)
    e = cfg.experiments[0]
    assert e.flight.n_epochs == 15 and e.flight.warmup == 1.0
    assert e.flight.options == {"start": [-60.0, 0.0], "heading": 0.0, "speed": 10.0}
    assert [t.name for t in e.trackers] == ["ekf"]
    assert e.trackers[0].to_core() == StreamParams()
    assert cfg.scenario.clock.to_core() == ClockParams(0.0, 1e-8, 0.0)
    assert cfg.scenario.spatial.to_core() == SpatialParams()
    d = tiny_data()
    d["experiments"][0]["trackers"] = [
        {"name": "slow", "accel_psd": 0.25, "reset_after": 4},
        {"name": "vec", "kind": "ekf", "accel_psd": 0.25, "reset_after": 4},
    ]
    t = parse_config(d).experiments[0].trackers
    assert t[0].to_core() == StreamParams(accel_psd=0.25, reset_after=4)
    assert t[1].to_core() == EkfParams(accel_psd=0.25, reset_after=4)


def test_flight_fields_stay_out_of_the_stream_key_at_their_defaults():
    from hexloc.experiment.rng import scenario_key

    cfg = load_config(TINY)
    sc = cfg.scenario
    data = sc.stream_data()
    assert "clock" not in data and "spatial" not in data
    moved = sc.model_copy(update={"clock": type(sc.clock)(sync_interval=1.0)})
    assert moved.stream_data()["clock"]["sync_interval"] == 1.0
    assert scenario_key(moved.stream_data()) != scenario_key(data)


# -- rows ---------------------------------------------------------------------------------


@pytest.mark.slow
def test_rows_follow_the_schema_one_per_trial_epoch_and_estimate(tiny_run, tiny_rows):
    files = RunStore(tiny_run).files("line")
    got = pq.read_schema(files[0])
    want = schema.schema({"clock_sync_interval": 0.0})
    assert got.names == want.names
    assert [f.type for f in got] == [f.type for f in want]
    df = tiny_rows[tiny_rows["experiment"] == "line"]
    # 2 points x 12 trials x 15 epochs x (alg1 + fixed 6) x (snapshot + ekf)
    assert len(df) == 2 * 12 * 15 * 2 * 2
    assert not df.duplicated(KEYS).any()
    counts = df.groupby(["point", "selector", "n_fixed", "tracker"]).size()
    assert (counts == 12 * 15).all()
    assert set(df["tracker"]) == {"snapshot", "ekf"}
    assert set(df["n_fixed"]) == {-1, 6}
    np.testing.assert_allclose(df["t"], df["epoch"] / 5.0)
    assert set(df["clock_sync_interval"]) == {0.0, 1.0}
    assert not df.loc[df["epoch"] == 0, "ref_changed"].any()
    assert (df["n_used"] >= 3).all() and (df["n_used"] <= 20).all()
    assert df[["error_3d", "error_h", "error_v"]].notna().all().all()
    np.testing.assert_allclose(np.hypot(df["error_h"], df["error_v"]), df["error_3d"], rtol=1e-12)
    fixed = df[df["selector"] == "fixed"]
    assert (fixed["n_used"] == 6).all()
    still = tiny_rows[tiny_rows["experiment"] == "still"]
    assert len(still) == 6 and still["t"].isna().all() and (still["tracker"] == "").all()


@pytest.mark.slow
def test_trial_zero_carries_its_path_and_estimates(tiny_rows):
    df = tiny_rows[tiny_rows["experiment"] == "line"]
    t0 = df[df["trial"] == 0]
    others = df[df["trial"] != 0]
    assert others[["true_x", "true_y", "est_x", "est_y"]].isna().all().all()
    assert others["ref_node"].isna().all()
    # The configured line: x = -60 + 10 t, y = 0.
    np.testing.assert_allclose(t0["true_x"], -60.0 + 10.0 * t0["t"], atol=1e-9)
    np.testing.assert_allclose(t0["true_y"], 0.0, atol=1e-9)
    np.testing.assert_allclose(
        np.hypot(t0["est_x"] - t0["true_x"], t0["est_y"] - t0["true_y"]), t0["error_h"], rtol=1e-9
    )
    assert t0["ref_node"].between(0, 36).all()
    # ref_changed is the change of ref_node from the previous epoch
    for _, g in t0.groupby(["point", "selector", "n_fixed", "tracker"]):
        g = g.sort_values("epoch")
        change = g["ref_node"].diff().fillna(0).to_numpy() != 0
        np.testing.assert_array_equal(change, g["ref_changed"].to_numpy())


@pytest.mark.slow
def test_uav_delta_is_the_distance_to_the_nearest_node(tiny_rows):
    from hexloc import deployment

    df = tiny_rows[(tiny_rows["experiment"] == "line") & (tiny_rows["trial"] == 0)]
    grid = deployment.hex_grid(60.0, 3)
    d = np.hypot(
        df["true_x"].to_numpy()[:, None] - grid[:, 0], df["true_y"].to_numpy()[:, None] - grid[:, 1]
    )
    np.testing.assert_allclose(df["uav_delta"], d.min(axis=1), atol=1e-9)


@pytest.mark.slow
def test_engine_rows_equal_the_flight_core(tiny_rows):
    """The chunk's rows are the core's FlightSimulation on the engine's block streams."""
    from hexloc.config import sweep_points
    from hexloc.experiment.flight_pipeline import draw_flight, flight_scenario, selector_specs
    from hexloc.experiment.rng import BlockGenerator, block_seed, scenario_key
    from hexloc.flight import FlightSimulation, SolverSpec

    cfg = load_config(TINY)
    e = cfg.experiments[0]
    p = sweep_points(cfg, e)[1]
    key = scenario_key(p.scenario.stream_data())
    rng = BlockGenerator([block_seed(cfg.seed, key, b) for b in range(4)], [3, 3, 3, 3])
    nodes, traj = draw_flight(p.scenario, e.flight, 12, rng)
    specs, _ = selector_specs(e.selectors)
    res = FlightSimulation(
        nodes,
        traj,
        flight_scenario(p.scenario, e.flight),
        selectors=specs,
        solvers=[SolverSpec("gauss_newton", "rssi")],
        trackers={"ekf": e.trackers[0].to_core()},
    ).run(rng)
    for sel, nf, label in [("alg1", -1, "alg1"), ("fixed", 6, "fixed6")]:
        for tracker in ("snapshot", "ekf"):
            want = res.errors((label, "gauss_newton", "rssi"), tracker)[0]  # [T, E]
            got = tiny_rows[
                (tiny_rows["experiment"] == "line")
                & (tiny_rows["point"] == 1)
                & (tiny_rows["selector"] == sel)
                & (tiny_rows["n_fixed"] == nf)
                & (tiny_rows["tracker"] == tracker)
            ].sort_values(["trial", "epoch"])
            np.testing.assert_allclose(got["error_3d"].to_numpy().reshape(12, 15), want, rtol=1e-12)


@pytest.mark.parametrize(("chunk_size", "workers"), [(12, 1), (3, 2)])
@pytest.mark.slow
def test_rows_identical_across_chunk_sizes_and_workers(tiny_rows, tmp_path, chunk_size, workers):
    d = tiny_data()
    d["chunk_size"] = chunk_size
    out = tmp_path / "run"
    run(parse_config(d), out, executor=LocalExecutor(workers), summarize=summary_step)
    pd.testing.assert_frame_equal(rows(out), tiny_rows)


@pytest.mark.slow
def test_resume_completes_an_interrupted_flight_run(tiny_rows, tmp_path):
    out = tmp_path / "run"
    cfg = load_config(TINY)
    run(cfg, out, executor=LocalExecutor(1), summarize=summary_step)
    store = RunStore(out)
    manifest = store.read_manifest()
    lost = sorted(k for k in manifest["chunks"] if k.startswith("line/"))[1::2]
    for k in lost:
        (out / manifest["chunks"].pop(k)["file"]).unlink()
    manifest["complete"] = False
    store._write_manifest(manifest)
    done = []
    run(
        cfg,
        out,
        executor=LocalExecutor(1),
        resume=True,
        progress=lambda d, t, skipped=False: done.append((d, skipped)),
        summarize=summary_step,
    )
    assert set(store.read_manifest()["chunks"]) >= set(lost)
    assert store.read_manifest()["complete"]
    pd.testing.assert_frame_equal(rows(out), tiny_rows)


# -- summaries ----------------------------------------------------------------------------


@pytest.mark.slow
def test_summaries_per_tracker_after_the_warm_up(tiny_run, tiny_rows):
    summary = json.loads((tiny_run / "summary.json").read_text())
    groups = [g for g in summary["groups"] if g["experiment"] == "line"]
    assert {g["tracker"] for g in groups} == {"snapshot", "ekf"}
    assert len(groups) == 2 * 2 * 2
    df = tiny_rows[(tiny_rows["experiment"] == "line") & (tiny_rows["t"] >= 1.0)]
    for g in groups:
        nf = -1 if g["n_fixed"] is None else g["n_fixed"]
        r = df[
            (df["point"] == g["point"])
            & (df["selector"] == g["selector"])
            & (df["n_fixed"] == nf)
            & (df["tracker"] == g["tracker"])
        ]
        assert g["trials"] == 12 * 10 == len(r)  # epochs 5..14 of 15 at 5 Hz
        e = r["error_3d"].to_numpy()
        assert g["rmse"] == pytest.approx(np.sqrt(np.mean(e**2)), rel=STAT_RTOL)
        assert g["p90_h"] == pytest.approx(np.percentile(r["error_h"], 90), rel=STAT_RTOL)
        assert g["mean_ref_changed"] == pytest.approx(r["ref_changed"].mean(), rel=STAT_RTOL)
    # The per-trial experiment of the same run: every row, no warm-up.
    still = [g for g in summary["groups"] if g["experiment"] == "still"]
    assert len(still) == 1 and still[0]["trials"] == 6


def test_a_run_without_flights_has_no_flight_keys(tmp_path):
    d = tiny_data()
    d["experiments"] = [d["experiments"][1]]
    d["scenario"].pop("clock")
    out = tmp_path / "run"
    run(parse_config(d), out, executor=LocalExecutor(1), summarize=summary_step)
    (g,) = json.loads((out / "summary.json").read_text())["groups"]
    for key in ("tracker", "mean_ref_changed"):
        assert key not in g


@pytest.mark.slow
def test_console_summary_shows_the_tracker(tiny_run):
    from rich.console import Console

    from hexloc.cli import _summary_table

    summary = json.loads((tiny_run / "summary.json").read_text())
    console = Console(width=200, record=True)
    console.print(_summary_table(summary))
    text = console.export_text()
    assert "tracker" in text and "snapshot" in text and "ekf" in text
    assert "clock_sync_interval=1" in text


# -- figures and report -------------------------------------------------------------------


@pytest.mark.slow
def test_figures_and_report_of_a_flight_run(tiny_run):
    from hexloc import render
    from hexloc.render import _jobs, figures_flight  # the flight module registers
    from hexloc.results import collect

    assert figures_flight.is_flight  # imported for its registration, not only in a full run
    res = collect(tiny_run)
    figures = _jobs.plot_results(res, tiny_run / "figures", workers=1)
    names = {p.name for p in figures}
    for stem in ("flight_map_line", "error_vs_time_line", "flight_cdf_line", "error_vs_sync_line"):
        assert f"{stem}.png" in names and f"{stem}.pdf" in names
    for p in figures:
        assert p.stat().st_size > 0
    # per-trial figures of the per-trial experiment only
    assert "error_cdf_still.png" in names and "error_cdf_line.png" not in names
    text = render.write_report(tiny_run, results=res, draw_missing=False).read_text()
    assert "## Flight" in text and "### line" in text and "Resynchronisation" in text
    assert "alg1, ekf" in text  # the summary table names the estimate
    assert "![flight_map_line](figures/flight_map_line.png)" in text


@pytest.mark.slow
def test_flight_rows_identical_on_a_dask_cluster(tiny_rows, tmp_path):
    from hexloc.experiment.executors import DaskExecutor

    out = tmp_path / "run"
    with DaskExecutor(workers=2) as ex:
        run(load_config(TINY), out, executor=ex, summarize=summary_step)
    pd.testing.assert_frame_equal(rows(out), tiny_rows)
