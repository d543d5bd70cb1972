"""The results layer: statistics against numpy/pandas, intervals at their nominal rate,
streaming equal to all at once, typed claims, a report for a run that is not the paper's,
and an import graph without cycles."""

from __future__ import annotations

import ast
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.dataset as pads
import pytest
from matplotlib import cbook

from hexloc import render, results
from hexloc.experiment import parse_config
from hexloc.experiment.executors import LocalExecutor
from hexloc.experiment.runner import run
from hexloc.render.figures_run import box_stats, mixture_cdf
from hexloc.results import claims, schema, stats
from hexloc.results.stats import QuantileAccumulator, order_statistic_interval

TOL = 1e-12  # relative, sums in another order [-]
SKETCH_REL = 1.5e-3  # the log-histogram sketch: bins 0.1 % wide, plus interpolation [-]
COVERAGE_TOL = 0.02  # simulated coverage vs the exact binomial coverage [-]
CDF_TOL = 0.02  # pooled CDF from 101-point quantile grids vs the empirical CDF [-]

SRC = Path(__file__).resolve().parents[1] / "src" / "hexloc"


@pytest.fixture(scope="module")
def generic_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A run that is not the paper's: two R, fixed N and Algorithm 1, several chunk files
    per point."""
    cfg = {
        "name": "generic",
        "seed": 11,
        "trials": 24,
        "chunk_size": 6,
        "rng_block": 6,
        "experiments": [
            {
                "name": "grid",
                "sweep": {"spacing": [60.0, 120.0]},
                "selectors": [{"name": "fixed", "n": [3, 6]}, {"name": "alg1"}],
                "solvers": [{"method": "gauss_newton", "weights": "rssi"}],
            }
        ],
    }
    root = tmp_path_factory.mktemp("results") / "run"
    run(parse_config(cfg), root, executor=LocalExecutor(1), summarize=results.summary_step)
    return root


def _rows(root: Path) -> pd.DataFrame:
    files = sorted(str(p) for p in (root / "rows").rglob("*.parquet"))
    return pads.dataset(files, format="parquet").to_table().to_pandas()


def _groups(df: pd.DataFrame):
    df = df.assign(n_fixed=df["n_fixed"].fillna(-1).astype(int))
    return df.groupby(["experiment", "point", "selector", "n_fixed", "solver", "weights"])


# -- statistics against independent computations ---------------------------------------


@pytest.mark.slow
def test_group_statistics_match_numpy(generic_run: Path) -> None:
    res = results.collect(generic_run)
    st = res.stats()
    rows = _rows(generic_run)
    assert res.n_rows == len(rows)
    assert len(st) == _groups(rows).ngroups
    for (exp, pt, sel, nf, sv, w), g in _groups(rows):
        r = st[
            (st.experiment == exp)
            & (st.point == pt)
            & (st.selector == sel)
            & (st.n_fixed == nf)
            & (st.solver == sv)
            & (st.weights == w)
        ]
        assert len(r) == 1
        r = r.iloc[0]
        e = g["error_3d"].to_numpy()
        ok = e[np.isfinite(e)]
        assert r["trials"] == len(g)
        assert r["rmse"] == pytest.approx(math.sqrt(np.mean(ok**2)), rel=TOL)
        se = ok**2
        half = stats.Z95 * se.std(ddof=1) / math.sqrt(se.size)
        assert r["rmse_hi"] == pytest.approx(math.sqrt(se.mean() + half), rel=TOL)
        assert r["median"] == pytest.approx(np.median(ok), rel=TOL)
        assert r["p90"] == pytest.approx(np.percentile(ok, 90), rel=TOL)
        for axis in ("h", "v"):
            v = g[f"error_{axis}"].to_numpy()
            v = np.sort(v[np.isfinite(v)])
            for p in schema.PERCENTILES:
                assert r[f"p{p}_{axis}"] == pytest.approx(np.percentile(v, p), rel=TOL)
            lo, hi = order_statistic_interval(v.size, 0.9)
            want_lo = v[lo - 1] if 1 <= lo <= v.size else np.nan
            want_hi = v[hi - 1] if 1 <= hi <= v.size else np.nan
            np.testing.assert_equal(r[f"p90_{axis}_lo"], want_lo)
            np.testing.assert_equal(r[f"p90_{axis}_hi"], want_hi)
        ratio = (g["error_3d"] / g["crlb_3d"]).to_numpy()
        ratio = np.sort(ratio[np.isfinite(ratio)])
        assert r["ratio_median"] == pytest.approx(np.median(ratio), rel=TOL)
        lo, hi = order_statistic_interval(ratio.size, 0.5)
        assert r["ratio_median_lo"] == ratio[lo - 1] and r["ratio_median_hi"] == ratio[hi - 1]
        counts = np.bincount(g["n_used"].to_numpy())
        h = res.n_hist[r.name]
        np.testing.assert_array_equal(np.trim_zeros(h, "b"), np.trim_zeros(counts, "b"))
        np.testing.assert_allclose(
            res.cdf_h[r.name],
            np.quantile(g["error_h"].dropna(), schema.CDF_PROBS),
            rtol=TOL,
        )


@pytest.mark.slow
def test_summary_json_has_old_keys_then_percentiles(generic_run: Path) -> None:
    summary = json.loads((generic_run / "summary.json").read_text())
    g = summary["groups"][0]
    keys = list(g)
    n_old = len(schema.GROUP_COLUMNS) + len(schema.SUMMARY_KEYS)
    assert keys[:n_old] == [*schema.GROUP_COLUMNS, *schema.SUMMARY_KEYS]
    for k in [*schema.percentile_keys(), *schema.EFFICIENCY_KEYS]:
        assert k in g
    # every engine row carries azimuth_gap, uav_offset, n_nlos (and n_excluded for robust
    # solvers): their group statistics follow the old keys and the percentiles
    for k in ("one_sided", "mean_azimuth_gap", "mean_uav_offset", "mean_n_nlos"):
        assert k in keys[n_old:], k


def test_moments_on_a_hand_built_table() -> None:
    e = np.array([1.0, 2.0, np.nan, 4.0, 3.0, 5.0])
    rows = pd.DataFrame(
        {
            "g": ["a", "a", "a", "a", "b", "b"],
            "error_3d": e,
            "gps_error_3d": [9.0] * 6,
            "crlb_3d": [1.0, 1.0, 1.0, np.nan, 2.0, 2.0],
            "n_used": [3, 4, 5, 6, 7, 8],
            "converged": [True, False, True, True, True, True],
            "azimuth_gap": [100.0, 200.0, 190.0, np.nan, 30.0, 181.0],
        }
    )
    st = stats.rmse_summary(rows, ["g"]).set_index("g")
    a = st.loc["a"]
    assert a["trials"] == 4 and a["failed"] == 1 and a["not_converged"] == 1
    assert a["rmse"] == pytest.approx(math.sqrt((1 + 4 + 16) / 3), rel=TOL)
    assert a["rmse_fallback"] == pytest.approx(math.sqrt((1 + 4 + 81 + 16) / 4), rel=TOL)
    assert a["mean"] == pytest.approx(7 / 3, rel=TOL)
    assert a["mean_n"] == pytest.approx(4.5, rel=TOL)
    assert a["converged"] == pytest.approx(0.75, rel=TOL)
    assert a["crlb_rms"] == pytest.approx(1.0, rel=TOL)
    # ratio over trials where both are finite: e = 1, 2 with c = 1
    assert a["ratio"] == pytest.approx(math.sqrt(2.5), rel=TOL)
    # azimuth: 3 finite gaps, 2 of them above 180 deg
    assert a["one_sided"] == pytest.approx(2 / 3, rel=TOL)
    assert a["mean_azimuth_gap"] == pytest.approx(490 / 3, rel=TOL)
    assert st.loc["b", "one_sided"] == pytest.approx(0.5, rel=TOL)
    # pooling moments equals computing on the pooled rows
    m = stats.row_moments(rows.assign(h=[1, 1, 2, 2, 1, 2]), ["g", "h"])
    pooled = stats.pool(m, ["g"]).set_index("g")
    for c in ("rmse", "rmse_lo", "rmse_hi", "ratio", "crlb_rms", "mean_n", "one_sided"):
        assert pooled.loc["a", c] == pytest.approx(a[c], rel=TOL)


def test_median_efficiency_ratio_on_a_tiny_frame() -> None:
    """The median of e / sqrt(tr CRLB) per trial, by hand, where one huge bound drags the
    ratio of means far below 1 and leaves the median where the other trials put it."""
    rows = pd.DataFrame(
        {
            "g": ["a"] * 5 + ["b"] * 2,
            # ratios of group a: 1.2, 0.9, 1.5, 0.01 (a trial with a huge bound), and a
            # trial without a bound (left out)
            "error_3d": [1.2, 1.8, 0.3, 5.0, 1.0, 2.0, np.nan],
            "crlb_3d": [1.0, 2.0, 0.2, 500.0, np.nan, 0.0, 1.0],
        }
    )
    np.testing.assert_allclose(
        stats.per_trial_ratio(rows["error_3d"], rows["crlb_3d"]),
        [1.2, 0.9, 1.5, 0.01, np.nan, np.nan, np.nan],
        rtol=TOL,
    )
    st = stats.rmse_summary(rows, ["g"]).set_index("g")
    # median of (0.01, 0.9, 1.2, 1.5) = (0.9 + 1.2) / 2
    assert st.loc["a", "ratio_median"] == pytest.approx(1.05, rel=TOL)
    # the ratio of means: sqrt((1.44 + 3.24 + 0.09 + 25) / (1 + 4 + 0.04 + 250000))
    want = math.sqrt((1.44 + 3.24 + 0.09 + 25.0) / (1.0 + 4.0 + 0.04 + 250000.0))
    assert st.loc["a", "ratio"] == pytest.approx(want, rel=TOL)
    assert st.loc["a", "ratio"] < 0.02
    # a zero bound is no bound: b has no finite ratio
    assert np.isnan(st.loc["b", "ratio_median"])


def test_report_line_of_the_per_trial_efficiency() -> None:
    """The paper section's line: the range over groups of the median per-trial ratio at the
    smallest and the largest fixed N, at delta_los = 0 only, beside the ratio of means."""
    from types import SimpleNamespace

    from hexloc.render.markdown_claims import _per_trial_efficiency

    st = pd.DataFrame(
        {
            "selector": ["fixed"] * 5 + ["alg1"],
            "n_fixed": [3, 3, 20, 20, 20, -1],
            "delta_los": [0.0, 0.0, 0.0, 0.0, -0.4, 0.0],
            "solver": ["gd"] * 6,
            "weights": ["equal"] * 6,
            "ratio": [0.41, 0.52, 1.01, 1.10, 9.0, 9.0],
            "ratio_median": [0.80, 0.95, 0.84, 0.86, 9.0, 9.0],
        }
    )
    (line,) = _per_trial_efficiency(SimpleNamespace(stats=lambda: st))
    assert line.startswith("- gd/equal, per trial:")
    assert "is 0.84..0.86 at N = 20 and 0.80..0.95 at N = 3" in line
    assert "groups: 1.01..1.10 and 0.41..0.52)" in line
    no_bound = st.assign(ratio_median=np.nan)
    assert _per_trial_efficiency(SimpleNamespace(stats=lambda: no_bound)) == []


def test_accumulator_matches_numpy_and_the_sketch_is_close() -> None:
    rng = np.random.default_rng(3)
    v = rng.lognormal(0.0, 1.5, size=5000)
    v[::97] = np.nan
    probs = np.linspace(0.0, 1.0, 41)
    exact, sketch = QuantileAccumulator(), QuantileAccumulator()
    for part in np.array_split(v, 7):
        exact.add(part)
        sketch.add(part)
    sketch.to_sketch()
    want = np.percentile(v[np.isfinite(v)], 100 * probs)
    np.testing.assert_allclose(exact.quantiles(probs), want, rtol=TOL)
    assert not sketch.exact and sketch.n == exact.n
    np.testing.assert_allclose(sketch.quantiles(probs[1:-1]), want[1:-1], rtol=SKETCH_REL)
    sketch.add(v[:100])  # adding after the switch keeps counting
    assert sketch.n == exact.n + np.isfinite(v[:100]).sum()


@pytest.mark.slow
def test_p90_interval_covers_at_its_nominal_rate() -> None:
    """Over many samples of an exponential distribution, the order-statistic interval of
    the 90 % point covers the true point as often as the binomial law says (>= 95 %)."""
    n, reps, p = 150, 2000, 0.9
    rng = np.random.default_rng(5)
    true = -math.log(1 - p)
    lo, hi = order_statistic_interval(n, p)
    from scipy import stats as sps

    nominal = sps.binom.cdf(hi - 1, n, p) - sps.binom.cdf(lo - 1, n, p)
    assert nominal >= 0.95
    hits = 0
    for _ in range(reps):
        acc = QuantileAccumulator()
        acc.add(rng.exponential(size=n))
        a, b = acc.interval(p)
        hits += a <= true <= b
    assert hits / reps == pytest.approx(nominal, abs=COVERAGE_TOL)
    # too few samples for an upper end: undetermined, not invented
    acc = QuantileAccumulator()
    acc.add(np.arange(10.0))
    assert math.isnan(acc.interval(0.9)[1])


# -- streaming ---------------------------------------------------------------------------


@pytest.mark.slow
def test_streaming_equals_all_at_once(generic_run: Path) -> None:
    whole = results.collect(generic_run, batch_rows=10**9)
    streamed = results.collect(generic_run, batch_rows=1)  # one chunk file per batch
    pd.testing.assert_frame_equal(
        whole.table, streamed.table, check_exact=False, rtol=TOL, atol=0.0
    )
    np.testing.assert_array_equal(whole.n_hist, streamed.n_hist)
    np.testing.assert_array_equal(whole.cdf_v, streamed.cdf_v)
    sketched = results.collect(generic_run, batch_rows=1, exact_rows_per_point=0)
    pd.testing.assert_frame_equal(
        whole.moments, sketched.moments, check_exact=False, rtol=TOL, atol=0.0
    )
    np.testing.assert_allclose(sketched.table["p90_h"], whole.table["p90_h"], rtol=SKETCH_REL)


def test_box_stats_and_pooled_cdf_from_compact_data() -> None:
    rng = np.random.default_rng(2)
    n_used = rng.integers(3, 15, size=400)
    n_used[:3] = 30  # outliers
    want = cbook.boxplot_stats(n_used)[0]
    got = box_stats(np.bincount(n_used))
    for k in ("med", "q1", "q3", "whislo", "whishi", "mean"):
        assert got[k] == pytest.approx(want[k], rel=TOL), k
    assert set(got["fliers"]) == set(want["fliers"])
    # pooled CDF of two groups from their quantile grids vs the empirical CDF
    a, b = rng.exponential(1.0, 3000), rng.exponential(4.0, 1000)
    q = np.stack([np.quantile(x, schema.CDF_PROBS) for x in (a, b)])
    x = np.array([0.5, 1.0, 2.0, 5.0, 10.0])
    both = np.concatenate([a, b])
    emp = (both[:, None] <= x).mean(axis=0)
    np.testing.assert_allclose(mixture_cdf(q, np.array([3000, 1000]), x), emp, atol=CDF_TOL)


# -- claims as typed records -----------------------------------------------------------


def test_claims_are_typed_and_serialise_as_before() -> None:
    rows = pd.DataFrame(
        [
            {
                "experiment": "setup1",
                "point": 0,
                "h_uav": h,
                "spacing": 60.0,
                "delta_los": 0.0,
                "measurement": "crb",
                "selector": "fixed",
                "n_fixed": float(n),
                "solver": "gd",
                "weights": "equal",
                "n_used": n,
                "error_3d": err,
                "converged": True,
                "crlb_3d": 0.5,
            }
            for h, vs in ((20.0, [3.0, 2.0, 2.5]), (30.0, [2.0, 1.5, 1.8]))
            for n, v in zip([3, 4, 5], vs, strict=True)
            for err in (v * math.sqrt(0.8), v * math.sqrt(1.2))
        ]
    )
    m = claims.moments_of_rows(rows)
    out = claims.compute_claims(m, setup2=None)
    c1, c2 = out[0], out[1]
    assert isinstance(c1, claims.Claim) and isinstance(c1.evidence, claims.C1Evidence)
    assert [p.best_n for p in c1.evidence.per_config] == [4, 4]
    assert c1.evidence.per_config[0].rmse_best == pytest.approx(2.0, abs=1e-4)
    assert isinstance(c2.evidence, claims.C2Evidence)
    assert c2.evidence.worst_margin == pytest.approx(-0.5, abs=1e-4)
    assert c2.supported and c2.status == "supported"
    assert out[3].status == "not evaluated"
    as_json = [
        c.to_dict() for c in claims.compute_claims(claims.moments_of_rows(rows), setup2=None)
    ]
    assert as_json == [c.to_dict() for c in out]
    assert as_json[0]["evidence"]["per_config"][0]["gain_vs_n5"] == pytest.approx(0.5, abs=1e-4)


# -- paired comparisons (common random numbers) --------------------------------------------


def test_paired_difference_by_hand() -> None:
    # Trial 4 has no position for a: the pairs are (1, 2), (2, 2), (3, 1).
    # d = e_a^2 - e_b^2 = -3, 0, 8: mean 5/3, squared deviations (196 + 25 + 361)/9, sample
    # variance 582/18 = 97/3, so the 95 % half-width is 1.96 sqrt(97/3 / 3) = 1.96 sqrt(97)/3.
    sums = stats.paired_sums(np.array([1.0, 2.0, 3.0, np.nan]), np.array([2.0, 2.0, 1.0, 5.0]))
    np.testing.assert_allclose(sums, [3, 14, 9, 9 + 0 + 64])
    st = stats.paired_finalize(
        pd.DataFrame([dict(zip(stats.PAIRED_COLUMNS, sums, strict=True))])
    ).iloc[0]
    half = stats.Z95 * math.sqrt(97.0) / 3.0
    assert st["n_pair"] == 3
    assert st["mse_diff"] == pytest.approx(5.0 / 3.0)
    assert st["mse_diff_lo"] == pytest.approx(5.0 / 3.0 - half)
    assert st["mse_diff_hi"] == pytest.approx(5.0 / 3.0 + half)
    ra, rb = math.sqrt(14.0 / 3.0), math.sqrt(3.0)
    assert st["rmse_diff"] == pytest.approx(ra - rb)
    assert st["rmse_diff_half"] == pytest.approx(half / (ra + rb))


@pytest.mark.slow
def test_the_pass_pairs_groups_trial_by_trial(generic_run: Path) -> None:
    res = results.collect(generic_run)
    df = _rows(generic_run).assign(n_fixed=lambda d: d["n_fixed"].fillna(-1).astype(int))
    p = res.paired
    # per point: alg1 - N=6, N=3 - N=6 (one solver, so no solver pairs)
    assert len(p) == 4
    assert set(zip(p["selector_a"], p["n_fixed_a"], p["n_fixed_b"], strict=True)) == {
        ("alg1", -1, 6),
        ("fixed", 3, 6),
    }
    for r in p.itertuples():
        pt = df[df["point"] == r.point]

        def err(sel: str, n: int, pt: pd.DataFrame = pt) -> pd.Series:
            g = pt[(pt["selector"] == sel) & (pt["n_fixed"] == n)]
            return g.set_index("trial")["error_3d"]

        a, b = err(r.selector_a, r.n_fixed_a), err(r.selector_b, r.n_fixed_b)
        j = pd.concat([a, b], axis=1, keys=["a", "b"]).dropna()
        d = j["a"] ** 2 - j["b"] ** 2
        got = stats.paired_finalize(p.iloc[[r.Index]]).iloc[0]
        assert got["n_pair"] == len(d)
        assert got["mse_diff"] == pytest.approx(d.mean(), rel=TOL)
        half = stats.Z95 * d.std(ddof=1) / math.sqrt(len(d))
        assert got["mse_diff_hi"] - got["mse_diff"] == pytest.approx(half, rel=1e-9)
    summary = res.summary()
    assert len(summary["paired"]) == 4
    assert {"selector_a", "mse_diff", "mse_diff_lo", "rmse_diff_half"} <= set(summary["paired"][0])


def test_claims_judge_a_selector_pair_by_its_paired_noise() -> None:
    # Algorithm 1 is 0.05 m better than N = 20 on every trial, and the trials spread
    # widely: the separate intervals overlap, the paired difference does not.
    rng = np.random.default_rng(3)
    base = rng.uniform(1.0, 4.0, 200)
    rows = pd.DataFrame(
        [
            {
                "experiment": "setup1",
                "point": 0,
                "h_uav": 20.0,
                "spacing": 90.0,
                "delta_los": 0.0,
                "measurement": "crb",
                "selector": sel,
                "n_fixed": float(n) if sel == "fixed" else np.nan,
                "solver": "gd",
                "weights": "equal",
                "n_used": n,
                "trial": k,
                "error_3d": e - off,
                "converged": True,
                "crlb_3d": 0.5,
            }
            for sel, n, off in (("fixed", 3, -1.0), ("fixed", 20, 0.0), ("alg1", 8, 0.05))
            for k, e in enumerate(base)
        ]
    )
    m = claims.moments_of_rows(rows)
    e = {s: rows[rows["selector"] == s] for s in ("alg1",)}
    f20 = rows[(rows["selector"] == "fixed") & (rows["n_fixed"] == 20)]
    sums = stats.paired_sums(e["alg1"]["error_3d"].to_numpy(), f20["error_3d"].to_numpy())
    paired = pd.DataFrame(
        [
            {
                "experiment": "setup1",
                "point": 0,
                "h_uav": 20.0,
                "spacing": 90.0,
                "delta_los": 0.0,
                "measurement": "crb",
                "selector_a": "alg1",
                "n_fixed_a": -1,
                "solver_a": "gd",
                "weights_a": "equal",
                "selector_b": "fixed",
                "n_fixed_b": 20,
                "solver_b": "gd",
                "weights_b": "equal",
                **dict(zip(stats.PAIRED_COLUMNS, sums, strict=True)),
            }
        ]
    )
    plain = claims.compute_claims(m, setup2=None)[2]
    with_pairs = claims.compute_claims(m, setup2=None, paired=paired)[2]
    assert plain.supported and with_pairs.supported
    assert plain.verdict == "not resolved at this trial count"
    assert with_pairs.verdict == "supported"
    st = stats.paired_finalize(paired).iloc[0]
    p = with_pairs.evidence.per_config[0]
    assert p.noise == pytest.approx(st["rmse_diff_half"], abs=1e-4)
    assert p.noise < plain.evidence.per_config[0].noise / 5
    assert p.paired_mse_diff == pytest.approx(st["mse_diff"], abs=1e-4)
    assert p.paired_mse_ci[1] < 0
    # the pair stored the other way round gives the same evidence
    swapped = paired.rename(
        columns={
            f"{k}_{a}": f"{k}_{b}" for k in streaming_sides() for a, b in (("a", "b"), ("b", "a"))
        }
        | {"sa": "sb", "sb": "sa"}
    )
    again = claims.compute_claims(m, setup2=None, paired=swapped)[2].evidence.per_config[0]
    assert again.noise == p.noise and again.paired_mse_diff == p.paired_mse_diff


def streaming_sides() -> list[str]:
    from hexloc.results.streaming import PAIR_SIDES

    return PAIR_SIDES


# -- report for a run that is not the paper's ----------------------------------------------


@pytest.mark.slow
def test_report_and_figures_for_a_non_paper_run(generic_run: Path) -> None:
    out = render.render_run(generic_run, d2d_draws=100, workers=1)
    names = {p.stem for p in out.figures}
    assert {"error_vs_n_grid", "error_cdf_grid", "rmse_vs_crlb_grid"} <= names
    assert "alg1_n_distribution_grid" in names
    text = out.report.read_text(encoding="utf-8")
    assert text.startswith("# Run report: generic")
    for heading in ("## Setup", "## Summary", "### grid", "## Figures"):
        assert heading in text
    assert "## Claims" not in text and "## Robustness" not in text
    assert "| p50_h | p67_h | p80_h | p90_h | p95_h |" in text
    assert "| Mean N | RMSE/CRLB | median e/CRLB |" in text
    # each table row shows the group's median per-trial ratio as summary.json has it
    st = results.collect(generic_run).stats()
    alg1 = st[(st["experiment"] == "grid") & (st["selector"] == "alg1")].iloc[0]
    assert f"| {alg1['ratio']:.2f} | {alg1['ratio_median']:.2f} |" in text
    assert "](figures/error_cdf_grid.png)" in text
    summary = json.loads((generic_run / "summary.json").read_text())
    assert "claims" not in summary
    assert all("p95_v" in g for g in summary["groups"])


# -- no import cycle -------------------------------------------------------------------

#: Modules allowed to form a cycle (none).
ALLOWED_CYCLE_MODULES: set[str] = set()


def _runtime_nodes(tree: ast.AST) -> list[ast.AST]:
    """Every node of ``tree`` except those under ``if TYPE_CHECKING:`` (imports that only
    type checkers see)."""
    out: list[ast.AST] = []
    todo = [tree]
    while todo:
        node = todo.pop()
        out.append(node)
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            todo.extend(node.orelse)
            continue
        todo.extend(ast.iter_child_nodes(node))
    return out


def _module_name(path: Path) -> str:
    rel = path.relative_to(SRC.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _import_graph() -> dict[str, set[str]]:
    """Edges module -> hexloc module it imports (module level and inside functions)."""
    modules = {_module_name(p): p for p in SRC.rglob("*.py")}
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in _runtime_nodes(ast.parse(path.read_text(encoding="utf-8"))):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join([*up, base] if base else up)
                # "from package import submodule" depends on the submodule; a name that is
                # not a module is an attribute of ``base``.
                targets = [
                    f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base
                    for a in node.names
                ]
            targets += _dynamic_targets(node)
            for t in targets:
                while t and t not in modules:
                    t = t.rpartition(".")[0]
                if t and t != name:
                    graph[name].add(t)
    return graph


#: The only modules that may import a module by a name in a string: the plugin loader
#: (the user's modules) and the one lazy-submodule mechanism.
DYNAMIC_IMPORTERS = {"hexloc.plugins", "hexloc._lazy"}


def _dynamic_targets(node: ast.AST) -> list[str]:
    """hexloc modules named by a string constant in ``import_module(...)`` or
    ``find_spec(...)`` (an import the AST's import statements do not show)."""
    if not isinstance(node, ast.Call) or not node.args:
        return []
    f = node.func
    name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
    arg = node.args[0]
    if name in ("import_module", "find_spec") and isinstance(arg, ast.Constant):
        if isinstance(arg.value, str) and arg.value.startswith("hexloc"):
            return [arg.value]
    return []


def _dynamic_imports() -> dict[str, list[str]]:
    """Per module, its calls of ``importlib.import_module`` / ``importlib.util.find_spec``
    (any argument: an f-string hides a hexloc module as well as a constant does)."""
    out: dict[str, list[str]] = {}
    for path in SRC.rglob("*.py"):
        for node in _runtime_nodes(ast.parse(path.read_text(encoding="utf-8"))):
            if not isinstance(node, ast.Call) or not node.args:
                continue
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
            if name in ("import_module", "find_spec"):
                arg = node.args[0]
                if isinstance(arg, ast.Constant) and not str(arg.value).startswith("hexloc"):
                    continue  # a third-party module (numba), not a hidden edge
                out.setdefault(_module_name(path), []).append(ast.unparse(node))
    return out


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


@pytest.mark.slow
def test_import_graph_has_no_cycle() -> None:
    graph = _import_graph()
    assert "hexloc.results.streaming" in graph and "hexloc.render.markdown" in graph
    bad = [c for c in _cycles(graph) if not set(c) <= ALLOWED_CYCLE_MODULES]
    assert not bad, f"import cycles: {bad}"
    # figures and report never import each other, and the run figures and the report text
    # stay apart
    for a, b in (
        ("hexloc.render.figures_run", "hexloc.render.markdown"),
        ("hexloc.render.figures_model", "hexloc.render.markdown"),
    ):
        assert b not in graph[a] and a not in graph[b]
    # results never depend on rendering
    for m in graph:
        if m.startswith("hexloc.results"):
            assert not any(t.startswith("hexloc.render") for t in graph[m]), m
    # render reaches no private module of the engine (shared utilities live in hexloc._io)
    for m in graph:
        if m.startswith("hexloc.render"):
            private = [
                t
                for t in graph[m]
                if t.startswith("hexloc.experiment") and t.rpartition(".")[2].startswith("_")
            ]
            assert not private, (m, private)
            assert "hexloc.experiment.store" not in graph[m], m
    # the core stages and the neutral utilities import no layer above them
    for m in ("hexloc._registry", "hexloc._lazy", "hexloc._io.files", "hexloc._io.processes"):
        assert not {t for t in graph[m] if t != "hexloc"}, (m, graph[m])


def test_no_module_imports_hexloc_by_a_name_in_a_string() -> None:
    """Only the plugin loader and the one lazy mechanism call import_module/find_spec on a
    module name that is not a literal third-party one: every other dependency between
    hexloc's modules is an import statement the graph test sees."""
    bad = {m: calls for m, calls in _dynamic_imports().items() if m not in DYNAMIC_IMPORTERS}
    assert not bad, bad


def test_graph_sees_an_import_module_edge() -> None:
    tree = ast.parse("import importlib\nimportlib.import_module('hexloc.selection.geometry')")
    found = [t for n in ast.walk(tree) for t in _dynamic_targets(n)]
    assert found == ["hexloc.selection.geometry"]


def test_cycle_finder_finds_a_cycle() -> None:
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


@pytest.mark.slow
def test_each_module_imports_first_in_a_fresh_process() -> None:
    """No partially initialised module whichever of ours is imported first."""
    import subprocess
    import sys

    names = [
        "hexloc.results",
        "hexloc.results.io",
        "hexloc.results.streaming",
        "hexloc.results.claims",
        "hexloc.render",
        "hexloc.render.markdown",
        "hexloc.render.figures_run",
        "hexloc.experiment.runner",
    ]
    code = (
        "import importlib, sys\n"
        f"for name in {names!r}:\n"
        "    for m in [m for m in sys.modules if m == 'hexloc' or m.startswith('hexloc.')]:\n"
        "        del sys.modules[m]\n"
        "    importlib.import_module(name)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


@pytest.mark.slow
def test_registered_mean_column_and_row_filter(generic_run: Path) -> None:
    """What a new study plugs in: a per-group mean of its own row column, and a filter of
    the rows that enter (here: the first 12 trials)."""

    def first_trials(config, names):
        return pads.field("trial") < 12 if "trial" in names else None

    schema.register_mean_column("n_los")
    schema.register_row_filter(first_trials)
    try:
        res = results.collect(generic_run)
    finally:
        schema.MEAN_COLUMNS.remove("n_los")
        schema.ROW_FILTERS.remove(first_trials)
    rows = _rows(generic_run)
    rows = rows[rows["trial"] < 12]
    st = res.stats()
    assert "mean_n_los" in res.mean_columns  # beside those other studies register
    assert (st["trials"] == 12).all()
    for (_, pt, sel, nf, _, _), g in _groups(rows):
        r = st[(st.point == pt) & (st.selector == sel) & (st.n_fixed == nf)].iloc[0]
        assert r["mean_n_los"] == pytest.approx(g["n_los"].mean(), rel=TOL)
        e = g["error_3d"].dropna().to_numpy()
        assert r["rmse"] == pytest.approx(math.sqrt(np.mean(e**2)), rel=TOL)
    assert "mean_n_los" in res.summary()["groups"][0]


@pytest.mark.slow
def test_results_kept_by_the_runner_render_as_a_fresh_read(tmp_path: Path) -> None:
    """``run`` keeps the results it summarised; figures and report drawn from them equal
    those of a fresh read, and the report knows the run finished."""
    cfg = parse_config(
        {
            "name": "kept",
            "seed": 3,
            "trials": 12,
            "chunk_size": 6,
            "rng_block": 6,
            "experiments": [
                {
                    "name": "grid",
                    "selectors": [{"name": "fixed", "n": [4]}, {"name": "alg1"}],
                    "solvers": [{"method": "gauss_newton", "weights": "rssi"}],
                }
            ],
        }
    )
    store = run(cfg, tmp_path / "run", executor=LocalExecutor(1), summarize=results.summary_step)
    assert store.results is not None and store.results.manifest["complete"] is True
    kept = render.render_run(store.root, figures=False, results=store.results)
    text = kept.report.read_text()
    assert "run incomplete" not in text
    fresh = render.render_run(store.root, figures=False)
    assert fresh.report.read_text() == text


def test_register_all_imports_a_new_module_of_the_folder(tmp_path, monkeypatch) -> None:
    """A registering package imports every public module in its folder: a module added
    there (here a new 'solver' of a package made for the test) registers without a line
    elsewhere; private modules and ones imported already are left alone."""
    import sys

    from hexloc import _lazy

    pkg = tmp_path / "regpkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text(
        "from hexloc import _lazy\n"
        "ENTRIES = []\n"
        "from regpkg import alpha\n"
        "_lazy.register_all(__name__, __path__)\n"
    )
    (pkg / "alpha.py").write_text("import regpkg\nregpkg.ENTRIES.append('alpha')\n")
    (pkg / "zeta_new.py").write_text("import regpkg\nregpkg.ENTRIES.append('zeta_new')\n")
    (pkg / "_private.py").write_text("raise RuntimeError('never imported')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    try:
        import regpkg  # type: ignore[import-not-found]

        assert regpkg.ENTRIES == ["alpha", "zeta_new"]
        assert _lazy.discover(regpkg.__path__) == ("alpha", "zeta_new")
        assert _lazy.discover(regpkg.__path__, ("zeta",)) == ("zeta_new",)
    finally:
        for name in [m for m in sys.modules if m == "regpkg" or m.startswith("regpkg.")]:
            del sys.modules[name]
