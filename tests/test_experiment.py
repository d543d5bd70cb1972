"""Experiment engine: config validation, reproducibility, store, resume, executors."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from hexloc.cli import app
from hexloc.config import config_hash, sweep_points
from hexloc.experiment import ConfigError, RunStore, load_config, parse_config, run
from hexloc.experiment.executors import DaskExecutor, LocalExecutor
from hexloc.experiment.rng import BlockGenerator, block_seed
from hexloc.experiment.runner import plan
from hexloc.results import summary_step
from tiny_run import KEYS, TINY, rows, run_tiny, tiny

# -- random streams ----------------------------------------------------------------------


def test_block_generator_is_chunk_invariant():
    seeds = [block_seed(3, (0, 1), b) for b in range(4)]
    whole = BlockGenerator(seeds, [5, 5, 5, 2])
    a = whole.standard_normal((17, 3))
    u = whole.uniform(2.0, 4.0, (17 * 6,))  # trial-major flattening of (17, 6)
    first = BlockGenerator(seeds[:2], [5, 5])
    second = BlockGenerator(seeds[2:], [5, 2])
    np.testing.assert_array_equal(
        a, np.concatenate([first.standard_normal((10, 3)), second.standard_normal((7, 3))])
    )
    np.testing.assert_array_equal(
        u, np.concatenate([first.uniform(2.0, 4.0, (60,)), second.uniform(2.0, 4.0, (42,))])
    )
    assert isinstance(whole, np.random.Generator)


def test_block_generator_refuses_what_it_cannot_split():
    g = BlockGenerator([block_seed(0, (0,), 0)], [4])
    with pytest.raises(ValueError, match="trial axis"):
        g.random((3, 4))
    with pytest.raises(NotImplementedError, match="choice"):
        g.choice(3)
    with pytest.raises(ValueError, match="explicit"):
        g.random()


# -- config validation -------------------------------------------------------------------

BASE = (
    "[[experiments]]\nname='a'\nselectors=[{name='fixed', n=[4, 8]}, {name='alg1'}]\nsolvers=[{}]\n"
)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("seed = [", r"invalid TOML"),
        ("", r"empty config"),
        ("# only a comment\n", r"empty config"),
        (
            "bogus = 1\n[[experiments]]\nname='a'\nselectors=[{name='alg1'}]\nsolvers=[{}]",
            r"bogus: unknown key",
        ),
        (
            "[[experiments]]\nname='a'\nselectors=[{name='alg1'}]\nsolvers=[{}]\n"
            "[scenario]\nh_uav='high'",
            r"scenario.h_uav: .*number.* \(got 'high'\)",
        ),
        (
            "[[experiments]]\nname='a'\nselectors=[{name='alg1'}]\nsolvers=[{}]\n"
            "[scenario]\nh_uav=10.0",
            r"h_uav = 10 m is outside \[20, 300\] m",
        ),
        (
            "[[experiments]]\nname='a'\nselectors=[{name='alg1'}]\nsolvers=[{}]\n"
            "[scenario.link]\nbandwidth=-1.0",
            r"scenario.link.bandwidth: is outside \[1000, 1e\+10\] Hz \(got -1.0\)",
        ),
        (
            "[[experiments]]\nname='a'\nselectors=[{name='nearest'}]\nsolvers=[{}]",
            r"experiments.0.selectors.0.name",
        ),
        (
            "[[experiments]]\nname='a'\nselectors=[{name='fixed', n=[2]}]\nsolvers=[{}]",
            r"selectors.0.n: selector .fixed.: n is outside \[3, 100\] \(got 2\)",
        ),
        (
            "[[experiments]]\nname='a'\nselectors=[{name='alg1'}]\nsolvers=[{weights='some'}]",
            r"experiments.0.solvers.0.weights",
        ),
        (
            "[[experiments]]\nname='a'\nsweep={height=[20.0]}\nselectors=[{name='alg1'}]\n"
            "solvers=[{}]",
            r"experiments.a.sweep.height: unknown scenario key",
        ),
        (
            "[[experiments]]\nname='a'\nsweep={h_uav=[20.0, 5.0]}\nselectors=[{name='alg1'}]\n"
            "solvers=[{}]",
            r"sweep point \{'h_uav': 5.0\}",
        ),
        (
            "trials = 0\n[[experiments]]\nname='a'\nselectors=[{name='alg1'}]\nsolvers=[{}]",
            r"trials: is outside \[1, 1000000000\] \(got 0\)",
        ),
        (
            "chunk_size = 15\nrng_block = 10\n[[experiments]]\nname='a'\n"
            "selectors=[{name='alg1'}]\nsolvers=[{}]",
            r"multiple of rng_block",
        ),
        (
            "[[experiments]]\nname='a'\nselectors=[{name='empirical', source='zz'}]\nsolvers=[{}]",
            r"empirical source 'zz' is not an experiment",
        ),
        (
            "[[experiments]]\nname='a'\nselectors=[{name='fixed', n=4}]\nsolvers=[{}]\n"
            "[[experiments]]\nname='b'\nselectors=[{name='empirical', source='a'}]\n"
            "solvers=[{method='gd'}]",
            r"empirical source 'a' does not run solver gd/equal",
        ),
        (
            "[[experiments]]\nname='a'\nselectors=[{name='alg1'}, {name='alg1'}]\nsolvers=[{}]",
            r"selector 'alg1' is listed twice",
        ),
        (
            "[[experiments]]\nname='a'\nselectors=[{name='alg1'}]\nsolvers=[{}]\n"
            "[scenario.measurement]\noversampling=1",
            r"scenario.measurement.oversampling: is outside \[2, 64\] \(got 1\)",
        ),
        (
            "[[experiments]]\nname='s'\nsweep={delta_los=[-0.2]}\nselectors=[{name='fixed', n=4}]\n"
            "solvers=[{}]\n[[experiments]]\nname='t'\nselectors=[{name='empirical', source='s'}]"
            "\nsolvers=[{}]",
            r"experiments.t: empirical source 's' has no delta_los = 0 point",
        ),
        (
            "[scenario]\nn_max=10\n[[experiments]]\nname='a'\nselectors=[{name='fixed', n=[15]}]"
            "\nsolvers=[{}]",
            r"fixed n = 15 exceeds scenario.n_max = 10",
        ),
        (
            "[[experiments]]\nname='a'\nselectors=[{name='alg1', n_min=25}]\nsolvers=[{}]",
            r"selectors.0: n_min = 25 and n_cap = 20 must satisfy 3 <= n_min <= n_cap",
        ),
        (
            "[[experiments]]\nname='a'\nselectors=[{name='alg1'}]\n"
            "solvers=[{method='gd', options={max_iter=2.5}}]",
            r"option 'max_iter' = 2.5 must be of the type of its default",
        ),
        (
            "[[experiments]]\nname='a'\nselectors=[{name='alg1'}]\n"
            "solvers=[{method='gd', options={max_iter=-5}}]",
            r"option 'max_iter' = -5 must be >= 1",
        ),
        ("experiments = 3", r"experiments: must be a list"),
        # Every float refuses NaN and inf.
        (
            BASE + "[scenario.link]\ntx_power_dbm=nan",
            r"scenario.link.tx_power_dbm: must be finite \[dBm\] \(got nan\)",
        ),
        (
            BASE + "[scenario.link]\nnoise_floor_dbm=-inf",
            r"scenario.link.noise_floor_dbm: .*finite",
        ),
        (
            BASE + "[scenario.measurement]\nsync_std=inf",
            r"scenario.measurement.sync_std: .*finite",
        ),
        (
            BASE + "[scenario.measurement]\ninterference_factor=nan",
            r"interference_factor: .*finite",
        ),
        (
            BASE + "[scenario]\naltitude_std=nan",
            r"scenario.altitude_std: .*finite",
        ),
        (
            BASE + "[scenario]\ngps_std=inf",
            r"scenario.gps_std: .*finite",
        ),
        (
            BASE + "[scenario]\nnode_height_max=inf",
            r"scenario.node_height_max: .*finite",
        ),
        (
            BASE + "[scenario]\nrssi_error_std_db=nan",
            r"scenario.rssi_error_std_db: .*finite",
        ),
        (
            "[[experiments]]\nname='a'\nselectors=[{name='crlb_greedy', min_gain=nan}]\n"
            "solvers=[{}]",
            r"selectors.0.min_gain: selector 'crlb_greedy': .*finite.* \(got nan\)",
        ),
        (
            "[[experiments]]\nname='a'\nselectors=[{name='alg1'}]\nsolvers=[{options={xtol=nan}}]",
            r"solver 'gauss_newton' option 'xtol' = nan must be finite",
        ),
        # The core dataclasses' own checks, at the key they concern.
        (
            BASE + "[scenario.link]\nrician_k_min=5.0",
            r"scenario.link.rician_k_min: .*\(got \(5.0, 3.0\)\)",
        ),
        (
            BASE + "[scenario.link]\nfc=1e8",
            r"scenario.link.fc: is outside \[5e\+08, 1e\+11\] Hz",
        ),
        (
            BASE + "[scenario.measurement]\nmodel='bogus'",
            r"scenario.measurement.model: must be one of",
        ),
        (
            BASE + "[scenario.measurement]\ndetector='x'",
            r"scenario.measurement.detector: must be one of",
        ),
        (
            BASE + "[scenario.link]\nn_paths=100",
            r"scenario.link.n_paths: is outside \[1, 64\]",
        ),
        # Registries, checked when the config is read.
        (
            "[[experiments]]\nname='a'\nselectors=[{name='alg1'}]\nsolvers=[{method='bogus'}]",
            r"solvers.0.method: solver 'bogus' is not one of \[.*'gauss_newton'",
        ),
        (
            "[[experiments]]\nname='a'\nselectors=[{name='alg1', n=4}]\nsolvers=[{}]",
            r"selectors.0.n: selector 'alg1' takes no parameter 'n'",
        ),
        (
            "[[experiments]]\nname='a'\nselectors=[{name='alg1', n_cap='x'}]\nsolvers=[{}]",
            r"selectors.0.n_cap: selector 'alg1': .*integer.* \(got 'x'\)",
        ),
        # Duplicates, tables in sweeps.
        (
            "[[experiments]]\nname='a'\nselectors=[{name='fixed', n=[4, 4]}]\nsolvers=[{}]",
            r"selectors.0.n: selector 'fixed': n lists 4 twice \(got \[4, 4\]\)",
        ),
        (
            "[[experiments]]\nname='a'\nsweep={spacing=[60.0, 60.0]}\n"
            "selectors=[{name='fixed', n=4}]\nsolvers=[{}]",
            r"sweep.spacing: the sweep lists a value twice \(got 60.0\)",
        ),
        (
            "[[experiments]]\nname='a'\nsweep={link=[{bandwidth=1e6}, {bandwidth=2e6}]}\n"
            "selectors=[{name='fixed', n=4}]\nsolvers=[{}]",
            r"sweep.link: a sweep value must be a single value, not a table",
        ),
        # More nodes than the deployment has.
        (
            "[scenario]\nrings=1\n[[experiments]]\nname='a'\nselectors=[{name='fixed', n=[4, 8]}]"
            "\nsolvers=[{}]",
            r"fixed n = 8 exceeds the 7 nodes of the deployment \(rings = 1\)",
        ),
        # Empirical sources in a cycle, refused when the config is read.
        (
            "[[experiments]]\nname='a'\nselectors=[{name='fixed', n=4}, "
            "{name='empirical', source='b'}]\nsolvers=[{}]\n[[experiments]]\nname='b'\n"
            "selectors=[{name='fixed', n=4}, {name='empirical', source='a'}]\nsolvers=[{}]",
            r"empirical sources form a cycle: a -> b -> a",
        ),
        # Runs too large to plan.
        (
            "trials=1000000000\n[[experiments]]\nname='a'\nsweep={spacing=[60.0, 90.0, 120.0]}"
            "\nselectors=[{name='fixed', n=[4, 5, 6]}]\nsolvers=[{}]",
            r"the run plans 9,000,000,000 rows .* \(got 9000000000\)",
        ),
        (
            "trials=2000000000\n[[experiments]]\nname='a'\nselectors=[{name='alg1'}]\nsolvers=[{}]",
            r"trials: is outside \[1, 1000000000\] \(got 2000000000\)",
        ),
    ],
)
def test_malformed_configs_give_one_line_errors(tmp_path, text, match):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=match) as info:
        load_config(path)
    assert "\n" not in str(info.value)
    assert str(path) in str(info.value)


def _layout_config(tmp_path, csv: str, n: int) -> Path:
    (tmp_path / "nodes.csv").write_text(csv)
    path = tmp_path / "c.toml"
    path.write_text(
        "[scenario]\nlayout='nodes.csv'\n[[experiments]]\nname='a'\n"
        f"selectors=[{{name='fixed', n={n}}}]\nsolvers=[{{}}]\n"
    )
    return path


def test_layout_checks(tmp_path):
    three = "x,y\n0,0\n90,0\n45,78\n"
    with pytest.raises(ConfigError, match=r"fixed n = 4 exceeds the 3 nodes of the deployment"):
        load_config(_layout_config(tmp_path, three, 4))
    assert load_config(_layout_config(tmp_path, three, 3)).scenario.n_nodes() == 3
    far = "x,y\n0,0\n90,0\n45,1e7\n"
    with pytest.raises(ConfigError, match=r"coordinate of 1e\+07 m lies beyond 100000 m") as info:
        load_config(_layout_config(tmp_path, far, 3))
    assert "\n" not in str(info.value)


def test_config_tables_are_derived_from_the_core_dataclasses():
    import dataclasses

    from hexloc.config import LinkConfig, MeasurementConfig
    from hexloc.link import LinkParams
    from hexloc.measurement import MeasurementParams

    core = [f.name for f in dataclasses.fields(MeasurementParams)]
    assert list(MeasurementConfig.model_fields) == core
    link_core = [f.name for f in dataclasses.fields(LinkParams)]
    link_cfg = list(LinkConfig.model_fields)
    assert link_cfg == [
        k
        for f in link_core
        for k in (["rician_k_min", "rician_k_max"] if f == "rician_k_range" else [f])
    ]
    # Defaults are the core's: the default config builds the default core objects.
    assert LinkConfig().to_core() == LinkParams()
    assert MeasurementConfig().to_core() == MeasurementParams()
    cfg = parse_config(tiny())
    sc = sweep_points(cfg, cfg.experiments[0])[0].scenario
    assert sc.link_params() == LinkParams()
    assert sc.measurement_params() == MeasurementParams()


def test_measurement_model_names_come_from_the_registry():
    from hexloc import measurement
    from hexloc.measurement.models import MODELS, CrbModel

    @measurement.register("_test_cfg_model")
    class Twice(CrbModel):
        pass

    try:
        data = tiny()
        data["scenario"]["measurement"] = {"model": "_test_cfg_model"}
        cfg = parse_config(data)
        assert cfg.scenario.measurement.model == "_test_cfg_model"
        assert isinstance(measurement.get_model(cfg.scenario.measurement_params()), Twice)
        assert measurement.get("_test_cfg_model") is Twice
        assert "_test_cfg_model" in measurement.available()
    finally:
        MODELS.remove("_test_cfg_model")


def test_stream_key_ignores_fields_added_at_their_default():
    """A scenario field added after the first release moves no random stream unless a
    config sets it: the numbers of existing configs stay."""
    from pydantic import create_model

    from hexloc.config import ScenarioConfig

    cfg = parse_config(tiny())
    sc = cfg.scenario
    # The first release's fields all enter; measurement.options and nlos_bias_mean (added
    # since, at their defaults here) do not.
    dump = sc.model_dump(mode="json")
    assert dump["measurement"].pop("options") == {}
    assert dump["measurement"].pop("nlos_bias_mean") == 0.0
    assert dump.pop("clock") == ScenarioConfig().clock.model_dump(mode="json")  # flights
    assert dump.pop("spatial") == ScenarioConfig().spatial.model_dump(mode="json")
    placement = {"uav_placement": "disc", "uav_offset": 0.0, "uav_bearing": 0.0}
    assert {k: dump.pop(k) for k in placement} == placement
    assert dump.pop("uav_area_scale") == 1.0
    assert sc.stream_data() == dump
    Later = create_model("Later", __base__=ScenarioConfig, new_knob=(float, 0.0))
    later = Later(**sc.model_dump())
    assert later.stream_data() == sc.stream_data()
    assert Later(**sc.model_dump(), new_knob=1.0).stream_data()["new_knob"] == 1.0


def test_oracle_is_an_evaluation_selector_of_the_registry():
    from hexloc import selection

    cls = selection.selector_class("oracle")
    assert cls.evaluation == "oracle"
    with pytest.raises(ValueError, match="has no mask of its own"):
        cls()(selection.SelectionInputs(d_rssi=np.array([[1.0, 2.0, 3.0]]), h_meas=25.0))


@pytest.mark.slow
def test_rows_follow_the_declared_schema(reference, tmp_path):
    import pyarrow.parquet as pq

    from hexloc.experiment import schema

    out = tmp_path / "run"
    cfg = parse_config(tiny(trials=10, chunk_size=10))
    run(cfg, out, executor=LocalExecutor(1), summarize=summary_step)
    files = RunStore(out).files()
    got = pq.read_schema(files[0])
    want = schema.schema()
    assert got.names == want.names
    assert [f.type for f in got] == [f.type for f in want]
    assert set(reference.columns) == set(schema.names())
    with pytest.raises(ValueError, match="not declared"):
        schema.to_table({}, {"trial": np.arange(3), "bogus": np.arange(3)})
    with pytest.raises(ValueError, match="was not produced"):
        schema.to_table({}, {"trial": np.arange(3)})


def test_missing_config_file(tmp_path):
    with pytest.raises(ConfigError, match="no such config file"):
        load_config(tmp_path / "nope.toml")


def test_cli_bad_config_leaves_no_results(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(
        "[[experiments]]\nname='a'\nselectors=[{name='alg1'}]\nsolvers=[{}]\n"
        "[scenario]\nspacing=-5.0"
    )
    out = tmp_path / "out"
    res = CliRunner().invoke(app, ["run", str(bad), "--out", str(out)], catch_exceptions=True)
    assert res.exit_code != 0
    assert isinstance(res.exception, ConfigError)
    assert "scenario.spacing" in str(res.exception)
    assert not out.exists()


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["run", "x.toml", "--out", "o", "--executor", "bogus"], "Invalid value for '--executor'"),
        (["run", "x.toml"], "Missing option '--out'"),
        (["figure", "foo"], "Invalid value for 'name'"),
        (["run", str(TINY), "--out", "AFILE"], "exists and is not a directory"),
    ],
)
@pytest.mark.slow
def test_cli_usage_errors_are_one_line(tmp_path, args, match):
    (tmp_path / "AFILE").write_text("not a directory")
    args = [str(tmp_path / "AFILE") if a == "AFILE" else a for a in args]
    proc = subprocess.run(
        [sys.executable, "-m", "hexloc", *args],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1 and lines[0].startswith("hexloc: error:") and match in lines[0]


@pytest.mark.slow
def test_cli_main_prints_one_line_error(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("seed = [")
    proc = subprocess.run(
        [sys.executable, "-m", "hexloc", "run", str(bad), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("hexloc: error:") and "invalid TOML" in lines[0]
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "o").exists()


def test_sweep_expansion_and_overrides():
    cfg = parse_config(tiny())
    pts = sweep_points(cfg, cfg.experiments[0])
    assert [p.scenario.spacing for p in pts] == [60.0, 120.0]
    b = sweep_points(cfg, cfg.experiments[1])
    assert [(p.scenario.spacing, p.scenario.delta_los) for p in b] == [(60.0, -0.3), (60.0, 0.0)]
    assert cfg.trials_of(cfg.experiments[1]) == 40
    # Chunks tile each point's trials exactly.
    tasks = plan(cfg, cfg.experiments[0])
    assert len(tasks) == 2 * 3
    assert sorted((t.spec.point, t.spec.trial_start) for t in tasks) == [
        (p, s) for p in (0, 1) for s in (0, 20, 40)
    ]


# -- results -----------------------------------------------------------------------------


def test_rows_complete_and_unique(reference):
    df = reference
    assert not df.duplicated(KEYS).any()
    a = df[df.experiment == "a"]
    # 2 points x 60 trials x (3 fixed + alg1 + oracle) x 2 solvers
    assert len(a) == 2 * 60 * 5 * 2
    b = df[df.experiment == "b"]
    assert len(b) == 2 * 40 * 2 * 2
    for col in [
        "h_uav",
        "spacing",
        "delta_los",
        "measurement",
        "selector",
        "n_fixed",
        "solver",
        "weights",
        "trial",
        "n_used",
        "error_3d",
        "error_h",
        "error_v",
        "converged",
        "crlb_3d",
    ]:
        assert col in df.columns
    fixed = df[df.selector == "fixed"]
    assert (fixed["n_used"] == fixed["n_fixed"]).all()
    np.testing.assert_allclose(np.hypot(df.error_h, df.error_v), df.error_3d, rtol=1e-12)


def test_paired_comparison_and_oracle(reference):
    a = reference[(reference.experiment == "a") & (reference.solver == "gd")]
    # The oracle is, per trial, the fixed N with the lowest error.
    fx = a[a.selector == "fixed"].groupby(["point", "trial"])["error_3d"].min()
    orc = a[a.selector == "oracle"].set_index(["point", "trial"])["error_3d"]
    pd.testing.assert_series_equal(orc.sort_index(), fx.sort_index(), check_names=False)
    # Every selector of a trial sees the same UAV (same nearest-node distance).
    spread = a.groupby(["point", "trial"])["uav_delta"].agg(lambda s: s.max() - s.min())
    assert spread.max() == 0.0


def test_empirical_uses_best_fixed_n_of_source(reference):
    a = reference[
        (reference.experiment == "a")
        & (reference.solver == "gd")
        & (reference.selector == "fixed")
        & (reference.spacing == 60.0)
    ]
    best = (a.assign(se=a.error_3d**2).groupby("n_fixed")["se"].mean()).idxmin()
    b = reference[(reference.experiment == "b") & (reference.selector == "empirical")]
    assert set(b[b.solver == "gd"]["n_used"]) == {best}
    # Each solver gets the N that was best for itself.
    g = reference[
        (reference.experiment == "a")
        & (reference.solver == "gauss_newton")
        & (reference.selector == "fixed")
        & (reference.spacing == 60.0)
    ]
    best_g = (g.assign(se=g.error_3d**2).groupby("n_fixed")["se"].mean()).idxmin()
    assert set(b[b.solver == "gauss_newton"]["n_used"]) == {best_g}


def test_summary_matches_rows(reference, tmp_path):
    out = tmp_path / "run"
    run_tiny(out)
    summary = json.loads((out / "summary.json").read_text())
    g = pd.DataFrame(summary["groups"])
    sel = g[(g.experiment == "a") & (g.point == 1) & (g.selector == "alg1") & (g.solver == "gd")]
    assert len(sel) == 1
    r = reference[
        (reference.experiment == "a")
        & (reference.point == 1)
        & (reference.selector == "alg1")
        & (reference.solver == "gd")
    ]
    e = r["error_3d"].to_numpy()
    e = e[np.isfinite(e)]
    assert sel["rmse"].iloc[0] == pytest.approx(np.sqrt(np.mean(e**2)), rel=1e-12)
    assert sel["median"].iloc[0] == pytest.approx(np.median(e), rel=1e-12)
    assert sel["p90"].iloc[0] == pytest.approx(np.percentile(e, 90), rel=1e-12)
    assert sel["mean_n_used"].iloc[0] == pytest.approx(r["n_used"].mean())
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["complete"] and manifest["config_hash"] == config_hash(parse_config(tiny()))
    assert len(manifest["chunks"]) == 2 * 3 + 2 * 2


@pytest.mark.parametrize(
    ("chunk_size", "workers"),
    [(10, 2), (40, 1), (60, 2)],
)
@pytest.mark.slow
def test_same_results_for_chunk_sizes_and_workers(reference, tmp_path, chunk_size, workers):
    out = tmp_path / "run"
    run(
        parse_config(tiny(chunk_size=chunk_size)),
        out,
        executor=LocalExecutor(workers),
        summarize=summary_step,
    )
    pd.testing.assert_frame_equal(rows(RunStore(out)), reference)


@pytest.mark.slow
def test_same_results_on_dask_local_cluster(reference, tmp_path):
    out = tmp_path / "run"
    with DaskExecutor(workers=2) as ex:
        assert ex.n_workers == 2
        run(parse_config(tiny(chunk_size=30)), out, executor=ex, summarize=summary_step)
    pd.testing.assert_frame_equal(rows(RunStore(out)), reference)


def test_refuses_existing_run_and_different_config_on_resume(tmp_path):
    out = tmp_path / "run"
    cfg = parse_config(tiny(trials=20))
    run(cfg, out, executor=LocalExecutor(1), summarize=summary_step)
    with pytest.raises(ConfigError, match="already holds a run"):
        run(cfg, out, executor=LocalExecutor(1), summarize=summary_step)
    with pytest.raises(ConfigError, match="different config"):
        run(
            parse_config(tiny(trials=20, seed=8)),
            out,
            executor=LocalExecutor(1),
            resume=True,
            summarize=summary_step,
        )
    # Resuming a finished run recomputes nothing and changes nothing.
    before = rows(RunStore(out))
    run(cfg, out, executor=LocalExecutor(1), resume=True, summarize=summary_step)
    pd.testing.assert_frame_equal(rows(RunStore(out)), before)


@pytest.mark.slow
def test_sigkill_then_resume_equals_uninterrupted(reference, tmp_path):
    cfg_path = tmp_path / "tiny.toml"
    cfg_path.write_text(TINY.read_text())
    out = tmp_path / "run"
    cmd = [
        sys.executable,
        "-m",
        "hexloc",
        "run",
        str(cfg_path),
        "--out",
        str(out),
        "--workers",
        "1",
        "--no-figures",
    ]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    journal = out / "chunks.jsonl"
    deadline = time.monotonic() + 120
    killed_after = None
    while time.monotonic() < deadline and proc.poll() is None:
        if journal.exists():
            n = journal.read_bytes().count(b"\n")  # whole records (a torn line has no \n)
            if n >= 2:
                proc.send_signal(signal.SIGKILL)
                proc.wait()
                killed_after = n
                break
        time.sleep(0.01)
    if proc.poll() is None:  # pragma: no cover
        proc.kill()
    assert killed_after is not None, "the run finished before it could be killed"
    store = RunStore(out)
    assert not store.read_manifest()["complete"]
    assert 2 <= len(store.done()) < 10
    res = subprocess.run([*cmd, "--resume"], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    df = rows(RunStore(out))
    assert not df.duplicated(KEYS).any()
    pd.testing.assert_frame_equal(df, reference)
    assert not list(out.rglob("*.tmp"))


@pytest.mark.slow
def test_paired_draws_across_measurement_models_and_delta_los(tmp_path):
    data = tiny(trials=30, chunk_size=10)
    data["experiments"] = [
        {
            "name": "m",
            "sweep": {"measurement.model": ["crb", "crb_dense"], "delta_los": [0.0, -0.3]},
            "selectors": [{"name": "alg1"}],
            "solvers": [{"method": "gauss_newton", "weights": "rssi"}],
        }
    ]
    out = tmp_path / "run"
    run(parse_config(data), out, executor=LocalExecutor(1), summarize=summary_step)
    df = rows(RunStore(out))
    # Same deployment, UAV and GPS guess in every point (common random numbers) ...
    for col in ("uav_delta", "gps_error_3d"):
        assert (df.groupby("trial")[col].nunique() == 1).all()
    # ... and, at equal delta_los, the same links, so the same Algorithm 1 choice.
    n = df.pivot_table(index="trial", columns=["delta_los", "measurement"], values="n_used")
    np.testing.assert_array_equal(n[(0.0, "crb")], n[(0.0, "crb_dense")])
    np.testing.assert_array_equal(n[(-0.3, "crb")], n[(-0.3, "crb_dense")])
    # The measurements differ between models.
    e = df.pivot_table(index="trial", columns=["delta_los", "measurement"], values="error_3d")
    assert not np.allclose(e[(0.0, "crb")], e[(0.0, "crb_dense")])


def test_custom_layout_run(tmp_path):
    layout = Path(__file__).parent / "data" / "layout_hex7.csv"
    cfg = tmp_path / "c.toml"
    cfg.write_text(
        "trials = 20\nchunk_size = 10\nrng_block = 10\n"
        "[scenario]\nh_uav = 30.0\nspacing = 60.0\nn_max = 7\n"
        f"layout = '{layout.name}'\n"
        "[[experiments]]\nname = 'l'\n"
        "selectors = [{name = 'fixed', n = [4, 7]}, {name = 'alg1'}]\n"
        "solvers = [{method = 'gauss_newton', weights = 'true'}]\n"
    )
    (tmp_path / layout.name).write_text(layout.read_text())
    out = tmp_path / "run"
    run(load_config(cfg), out, executor=LocalExecutor(1), summarize=summary_step)
    df = rows(RunStore(out))
    assert len(df) == 20 * 3
    assert df["uav_delta"].max() <= 30.0  # the disc of radius R/2 around the centre node
    assert set(df[df.selector == "fixed"]["n_used"]) == {4, 7}
    assert df["n_used"].max() <= 7
    bad = tmp_path / "bad.csv"
    bad.write_text("x,y,z\n0,0,1\n60,0,oops\n")
    cfg.write_text(cfg.read_text().replace(layout.name, "bad.csv"))
    with pytest.raises(ConfigError, match=r"scenario.layout: .*bad.csv line 3"):
        load_config(cfg)


def test_run_directory_keeps_its_layout_and_reruns_without_the_original(tmp_path):
    """The layout CSV is copied into DIR/inputs/ and config.toml names the copy: the run
    directory alone reruns and resumes, whatever happens to the original."""
    import shutil

    layout = Path(__file__).parent / "data" / "layout_hex7.csv"
    work = tmp_path / "work"
    work.mkdir()
    shutil.copy(layout, work / "mine.csv")
    cfg = work / "c.toml"
    cfg.write_text(
        "trials = 20\nchunk_size = 10\nrng_block = 10\n"
        "[scenario]\nh_uav = 30.0\nspacing = 60.0\nn_max = 7\nlayout = 'mine.csv'\n"
        "[[experiments]]\nname = 'l'\nselectors = [{name = 'fixed', n = [4]}]\n"
        "solvers = [{method = 'gauss_newton', weights = 'true'}]\n"
    )
    out = tmp_path / "run"
    store = run(load_config(cfg), out, executor=LocalExecutor(1), summarize=summary_step)
    copies = list((out / "inputs").glob("*-mine.csv"))
    assert len(copies) == 1 and copies[0].read_bytes() == layout.read_bytes()
    assert f"inputs/{copies[0].name}" in (out / "config.toml").read_text()
    first = rows(store)
    shutil.rmtree(work)  # the original layout and config are gone
    again = run(
        load_config(out / "config.toml"),
        tmp_path / "rerun",
        executor=LocalExecutor(1),
        summarize=summary_step,
    )
    pd.testing.assert_frame_equal(rows(again), first)
    # The stored config has the same hash as the original: resuming from it is accepted.
    assert RunStore(out).read_config() is not None
    run(
        load_config(out / "config.toml"),
        out,
        executor=LocalExecutor(1),
        resume=True,
        summarize=summary_step,
    )


def test_summary_fallback_counts_failed_solves_with_the_gps_guess(reference, tmp_path):
    out = tmp_path / "run"
    run_tiny(out)
    g = pd.DataFrame(json.loads((out / "summary.json").read_text())["groups"])
    r = reference
    for _, row in g.iterrows():
        sel = r[
            (r.experiment == row.experiment)
            & (r.point == row.point)
            & (r.selector == row.selector)
            & (r.solver == row.solver)
            & (r.n_fixed == (-1 if pd.isna(row.n_fixed) else row.n_fixed))
        ]
        e = np.where(np.isfinite(sel.error_3d), sel.error_3d, sel.gps_error_3d)
        assert row.rmse_fallback == pytest.approx(np.sqrt(np.mean(e**2)), rel=1e-12)
        assert row.failed == int((~np.isfinite(sel.error_3d)).sum())


@pytest.mark.slow
def test_dask_worker_killed_mid_run_loses_and_duplicates_nothing(reference, tmp_path):
    """SIGKILL one worker process of a real LocalCluster after the first stored chunk: its
    chunks are recomputed elsewhere (or by its restarted nanny), each is written once, and
    the rows equal the uninterrupted run's."""
    out = tmp_path / "run"
    killed = []
    with DaskExecutor(workers=2) as ex:
        pids = ex._client.run(os.getpid)

        def progress(done: int, total: int, skipped: bool = False) -> None:
            if done > 0 and not killed:
                pid = next(iter(pids.values()))
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)

        run(
            parse_config(tiny(chunk_size=10)),
            out,
            executor=ex,
            progress=progress,
            summarize=summary_step,
        )
    assert killed
    df = rows(RunStore(out))
    assert not df.duplicated(KEYS).any()
    pd.testing.assert_frame_equal(df, reference)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["complete"] and len(manifest["chunks"]) == 2 * 6 + 2 * 4
