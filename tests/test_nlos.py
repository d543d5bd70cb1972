"""The NLOS bias study through the engine: the bias enters NLOS links only, draws are paired
across bias levels, the rows carry n_nlos and n_excluded, robust solvers are nameable in a
config, and a run of the study gets its figures and its report section."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.dataset as pads
import pytest

from hexloc import render, results
from hexloc.config import ConfigError, ScenarioConfig, load_config, sweep_points
from hexloc.experiment import parse_config
from hexloc.experiment.executors import LocalExecutor
from hexloc.experiment.pipeline import measure, prepare_links, rank_candidates
from hexloc.experiment.rng import scenario_key
from hexloc.experiment.runner import run
from hexloc.render import figures_nlos, figures_run
from hexloc.results import nlos, summary_step

DATA = Path(__file__).parent / "data"
STUDY = Path(__file__).resolve().parents[1] / "src" / "hexloc" / "configs" / "nlos.toml"

#: Standard errors the sample mean of the Exp(mu) bias may lie from mu. [-]
N_SE_MEAN = 4.0
#: Share of gauss_newton rows with an NLOS link whose error the bias must move. [-]
MIN_MOVED = 0.9
MU = 10.0  # bias level of the tests [m]


def _scenario(bias: float, **kw: float) -> ScenarioConfig:
    return ScenarioConfig.model_validate(
        {
            "h_uav": 30.0,
            "rings": 3,
            "delta_los": -0.4,
            **kw,
            "measurement": {"nlos_bias_mean": bias},
        }
    )


def _measured(bias: float, seed: int = 3, n: int = 400):
    sc = _scenario(bias)
    rng = np.random.default_rng(seed)
    st = prepare_links(sc, n, rng)
    cand = rank_candidates(sc, st)
    return cand, measure(sc, cand, rng)


# -- the measure step --------------------------------------------------------------------


def test_measure_step_biases_nlos_links_only() -> None:
    """Same trials at bias 0 and MU: the range differences move by b_n - b_0 with
    b ~ Exp(MU) on NLOS links and 0 on LOS links (exactly 0 where both are LOS)."""
    cand0, m0 = _measured(0.0)
    cand1, m1 = _measured(MU)
    np.testing.assert_array_equal(cand0.los, cand1.los)  # the same links
    np.testing.assert_array_equal(m0.rssi_std, m1.rssi_std)
    d = m1.range_diff - m0.range_diff  # [T, C-1]
    ref_los = cand0.los[:, 0]
    los = cand0.los[:, 1:]
    both_los = ref_los[:, None] & los
    assert both_los.sum() > 1000
    np.testing.assert_array_equal(d[both_los], 0.0)
    nlos_vs_los_ref = ref_los[:, None] & ~los
    b = d[nlos_vs_los_ref]
    assert b.size > 300
    assert (b > 0).all()
    se = MU / np.sqrt(b.size)  # the std of Exp(mu) is mu
    assert abs(b.mean() - MU) < N_SE_MEAN * se
    # An NLOS reference shifts every difference of its trial by -b_0, the same for all.
    t = np.flatnonzero(~ref_los & los.all(axis=1))
    if t.size:
        np.testing.assert_allclose(d[t], d[t, :1] * np.ones_like(d[t]), atol=1e-9)
        assert (d[t, 0] < 0).all()


def test_stream_key_pairs_bias_levels() -> None:
    """The bias is a measurement setting: it does not enter the random-stream key (the
    deployments, links and noise are common to all bias levels), unlike the height."""
    k0 = scenario_key(_scenario(0.0).stream_data())
    assert scenario_key(_scenario(MU).stream_data()) == k0
    assert scenario_key(_scenario(20.0).stream_data()) == k0
    assert scenario_key(_scenario(0.0, h_uav=40.0).stream_data()) != k0


# -- a tiny study through the runner -------------------------------------------------------


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("nlos") / "run"
    run(
        load_config(DATA / "nlos_tiny.toml"),
        root,
        executor=LocalExecutor(1),
        summarize=summary_step,
    )
    return root


def _rows(root: Path) -> pd.DataFrame:
    files = sorted(str(p) for p in (root / "rows").rglob("*.parquet"))
    return pads.dataset(files, format="parquet").to_table().to_pandas()


def _bias_rows(root: Path) -> pd.DataFrame:
    df = _rows(root)
    df = df[df["experiment"] == "bias"].copy()
    df["n_fixed"] = df["n_fixed"].fillna(-1).astype(int)
    return df


@pytest.mark.slow
def test_rows_count_nlos_links(tiny_run: Path) -> None:
    df = _rows(tiny_run)
    np.testing.assert_array_equal(df["n_nlos"], df["n_used"] - df["n_los"])
    assert (df["n_nlos"] > 0).any() and (df["n_nlos"] == 0).any()


@pytest.mark.slow
def test_rows_count_excluded_nodes_for_robust_solvers(tiny_run: Path) -> None:
    df = _bias_rows(tiny_run)
    gn = df[df["solver"] == "gauss_newton"]
    assert gn["n_excluded"].isna().all()  # gauss_newton decides nothing about outliers
    for solver in ("huber", "tukey", "fde"):
        r = df[df["solver"] == solver]
        assert r["n_excluded"].notna().all(), solver
        assert (r["n_excluded"] >= 0).all() and (r["n_excluded"] <= r["n_used"]).all()
        assert (r["n_excluded"] > 0).any(), solver


@pytest.mark.slow
def test_rows_are_paired_across_bias_levels(tiny_run: Path) -> None:
    """Per trial the bias levels share links, selection and bound; a row whose selected
    links are all LOS has the same error at every bias level, the others move."""
    df = _bias_rows(tiny_run)
    key = ["delta_los", "selector", "n_fixed", "solver", "weights", "trial"]
    a = df[df["measurement_nlos_bias_mean"] == 0.0].set_index(key).sort_index()
    b = df[df["measurement_nlos_bias_mean"] == MU].set_index(key).sort_index()
    assert len(a) == len(b) > 0
    assert a.index.equals(b.index)
    for col in ("n_used", "n_los", "n_nlos", "uav_delta", "gps_error_3d", "ref_snr_db", "crlb_3d"):
        np.testing.assert_array_equal(a[col].to_numpy(), b[col].to_numpy(), err_msg=col)
    los_only = (a["n_nlos"] == 0).to_numpy()
    assert los_only.sum() > 0
    np.testing.assert_array_equal(
        a["error_3d"].to_numpy()[los_only], b["error_3d"].to_numpy()[los_only]
    )
    gn = (a.reset_index()["solver"] == "gauss_newton").to_numpy() & ~los_only
    moved = a["error_3d"].to_numpy()[gn] != b["error_3d"].to_numpy()[gn]
    assert moved.mean() > MIN_MOVED


@pytest.mark.slow
def test_experiments_at_one_bias_share_trials(tiny_run: Path) -> None:
    """The per-bias C4 experiment sees exactly the trials of the bias sweep at its level (the
    experiment name is not part of the stream key)."""
    df = _rows(tiny_run)
    key = ["delta_los", "trial"]
    sweep = df[
        (df["experiment"] == "bias")
        & (df["measurement_nlos_bias_mean"] == MU)
        & (df["selector"] == "alg1")
        & (df["solver"] == "gauss_newton")
    ].set_index(key)
    c4 = df[(df["experiment"] == "c4_b10") & (df["selector"] == "alg1")].set_index(key)
    c4 = c4.loc[sweep.index]
    np.testing.assert_array_equal(sweep["error_3d"].to_numpy(), c4["error_3d"].to_numpy())


@pytest.mark.slow
def test_summary_has_nlos_means(tiny_run: Path) -> None:
    groups = json.loads((tiny_run / "summary.json").read_text())["groups"]
    for g in groups:
        assert "mean_n_nlos" in g and g["mean_n_nlos"] is not None
        robust = g["solver"] in ("huber", "tukey", "fde")
        assert (g["mean_n_excluded"] is not None) == robust
    df = _rows(tiny_run)
    g = next(x for x in groups if x["experiment"] == "emp_b0" and x["n_fixed"] == 12)
    assert g["mean_n_nlos"] == pytest.approx(
        df[(df["experiment"] == "emp_b0") & (df["n_fixed"] == 12)]["n_nlos"].mean(), rel=1e-12
    )


@pytest.mark.slow
def test_results_tables_of_the_study(tiny_run: Path) -> None:
    res = results.collect(tiny_run)
    bias = nlos.group_bias(res)
    t = res.table
    np.testing.assert_array_equal(bias[(t["experiment"] == "c4_b10").to_numpy()], MU)
    np.testing.assert_array_equal(bias[(t["experiment"] == "emp_b0").to_numpy()], 0.0)
    st = res.stats()
    assert nlos.has_bias_sweep(st[st["experiment"] == "bias"])
    assert not nlos.has_bias_sweep(st[st["experiment"] == "c4_b10"])
    cmp = nlos.alg1_los_vs_alg1(res, "bias")
    assert sorted(cmp[nlos.BIAS].unique()) == [0.0, MU]
    np.testing.assert_array_equal(cmp["mean_n_alg1"], cmp["mean_n_alg1_los"])  # same N
    assert (cmp["mean_n_nlos_alg1_los"] <= cmp["mean_n_nlos_alg1"]).all()
    c4 = nlos.c4_by_bias(res)
    assert [(c.bias, c.experiment, c.source) for c in c4] == [
        (0.0, "c4_b0", "emp_b0"),
        (MU, "c4_b10", "emp_b10"),
    ]
    assert all(c.claim.evaluated for c in c4)


@pytest.mark.slow
def test_figures_and_report_of_the_study(tiny_run: Path, tmp_path: Path) -> None:
    res = results.collect(tiny_run)
    jobs = figures_run.plan_run_figures(res)
    assert ("nlos_vs_bias", "bias") in jobs and ("nlos_vs_delta_los", "bias") in jobs
    assert not [j for j in jobs if j[0].startswith("nlos_") and j[1] != "bias"]  # no sweep
    sub = res.subset("bias")
    paths = figures_nlos.plot_nlos_vs_bias(sub, "bias", tmp_path)
    paths += figures_nlos.plot_nlos_vs_delta(sub, "bias", tmp_path)
    assert {p.name for p in paths} >= {"nlos_vs_bias_bias.png", "nlos_vs_delta_los_bias.png"}
    assert all(p.stat().st_size > 0 for p in paths)
    report = render.write_report(tiny_run, results=res, draw_missing=False)
    text = report.read_text()
    assert "## NLOS bias" in text
    assert "claim C4 under bias" in text
    assert "alg1_los against Algorithm 1 at the same N" in text
    assert "- gauss_newton/rssi: C4 holds" in text  # the one-line answer per solver
    assert text.index("## NLOS bias") < text.index("## Figures")
    rows = [ln for ln in text.splitlines() if ln.startswith("| 10 | fixed N = 12 | gauss_newton")]
    assert len(rows) == 1  # one row per bias, selector and solver


# -- configs -------------------------------------------------------------------------------


def test_study_config_parses() -> None:
    cfg = load_config(STUDY)
    exps = {e.name: e for e in cfg.experiments}
    main = exps["nlos"]
    assert main.sweep["measurement.nlos_bias_mean"] == [0.0, 5.0, 10.0, 20.0]
    assert main.sweep["delta_los"] == [-0.4, -0.3, -0.2, -0.1, 0.0, 0.1]
    assert [s.method for s in main.solvers] == ["gauss_newton", "huber", "tukey", "fde"]
    assert all(s.weights == "rssi" for s in main.solvers)
    assert {s.name for s in main.selectors} == {"alg1", "alg1_los", "fixed"}
    # Every empirical N comes from a source at the same bias level as its experiment.
    for e in cfg.experiments:
        for s in e.selectors:
            if s.name != "empirical":
                continue
            levels = {p.scenario.measurement.nlos_bias_mean for p in sweep_points(cfg, e)}
            src = {p.scenario.measurement.nlos_bias_mean for p in sweep_points(cfg, exps[s.source])}
            assert levels == src and len(levels) == 1, e.name
    assert {
        p.scenario.measurement.nlos_bias_mean
        for e in cfg.experiments
        if e.name.startswith("c4_")
        for p in sweep_points(cfg, e)
    } == {0.0, 5.0, 10.0, 20.0}


def _config(solver: dict) -> dict:
    return {
        "name": "x",
        "trials": 10,
        "experiments": [{"name": "e", "selectors": [{"name": "alg1"}], "solvers": [solver]}],
    }


@pytest.mark.parametrize("method", ["huber", "tukey", "fde", "pseudorange"])
def test_robust_solvers_are_nameable(method: str) -> None:
    cfg = parse_config(_config({"method": method, "weights": "rssi"}))
    assert cfg.experiments[0].solvers[0].method == method


@pytest.mark.parametrize(
    ("solver", "text"),
    [
        ({"method": "huber", "options": {"k": 0.0}}, "k = 0.0"),
        ({"method": "tukey", "options": {"c": 0.0}}, "c = 0.0"),
        ({"method": "fde", "options": {"alpha": 1.5}}, "alpha = 1.5"),
        ({"method": "huber", "options": {"weight_tol": 1.0}}, "weight_tol = 1.0"),
        ({"method": "fde", "options": {"c": 4.0}}, "no option 'c'"),
    ],
)
def test_robust_solver_options_checked_in_config(solver: dict, text: str) -> None:
    with pytest.raises(ConfigError) as err:
        parse_config(_config(solver))
    msg = str(err.value)
    assert text in msg and "\n" not in msg
