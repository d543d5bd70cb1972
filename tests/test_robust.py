"""Tests of the robust pseudo-range solvers (hexloc.solvers.robust)."""

from __future__ import annotations

import numpy as np
import pytest

from hexloc.bounds import tdoa_crlb
from hexloc.solvers import solve
from test_solvers import hex_scenario, without_altitude

ROBUST = ["huber", "tukey", "fde"]

#: Noise-free recovery tolerance of the solvers that can reject a node outright. [m]
EXACT_TOL = 1e-6
#: Huber's influence is bounded, not zero: with one node biased by BIAS its error must be at
#: most this fraction of the plain weighted solution's (about 0.1 in these geometries). [-]
HUBER_SHRINK = 0.2
#: Gross bias of the one faulty node. [m]
BIAS = 40.0
#: "No loss without bias": robust RMSE within this fraction of gauss_newton's (issue text). [-]
NO_LOSS = 0.03
#: The pseudo-range form without robust weights equals the TDoA solution (issue text). [m]
EQUIVALENCE_TOL = 1e-6
#: Monte-Carlo size of the unbiased comparisons.
N_TRIALS = 3000


def biased(kw, node, bias=BIAS):
    """Copy of the inputs with ``node``'s range too long by ``bias`` (node 0: the reference,
    whose bias shortens every range difference)."""
    out = dict(kw)
    rd = kw["range_diff"].copy()
    if node == 0:
        rd -= bias
    else:
        rd[:, node - 1] += bias
    out["range_diff"] = rd
    return out


@pytest.fixture(scope="module")
def unbiased():
    rng = np.random.default_rng(21)
    kw, uav = hex_scenario(rng, N_TRIALS)
    crlb = tdoa_crlb(kw["anchors"], uav, kw["range_std"], altitude_std=1.0)
    return kw, uav, crlb, solve("gauss_newton", **kw)


def rmse(position, truth):
    return np.sqrt(np.nanmean(np.sum((position - truth) ** 2, axis=1)))


# --- exact recovery with one grossly biased node ---------------------------------------------


@pytest.mark.parametrize("node", [0, 1, 4, 9])
@pytest.mark.parametrize("method", ["tukey", "fde"])
@pytest.mark.slow
def test_exact_recovery_with_one_biased_node(method, node):
    """Noise-free ranges, equal stds, one node (the reference included) 40 m too long:
    the redescending and the excluding solver recover the truth exactly and name one
    node; the plain solution is metres off."""
    kw, uav = hex_scenario(np.random.default_rng(5), 300, noise=False)
    kw["range_std"] = np.full_like(kw["range_std"], 2.0)
    bad = biased(kw, node)
    plain = solve("gauss_newton", **bad)
    assert np.min(np.linalg.norm(plain.position - uav, axis=1)) > 1.0
    sol = solve(method, **bad)
    assert sol.converged.all()
    np.testing.assert_allclose(sol.position, uav, rtol=0, atol=EXACT_TOL)
    np.testing.assert_array_equal(sol.n_excluded, 1)


@pytest.mark.parametrize("node", [0, 3])
@pytest.mark.slow
def test_fde_recovers_a_biased_reference_with_unequal_weights(node):
    """The reference is the nearest node, the most heavily weighted: the fit follows it and
    its plain residual is small; the leverage-corrected statistic still finds it."""
    kw, uav = hex_scenario(np.random.default_rng(6), 300, noise=False)
    sol = solve("fde", **biased(kw, node, 30.0))
    assert sol.converged.all()
    np.testing.assert_allclose(sol.position, uav, rtol=0, atol=EXACT_TOL)
    np.testing.assert_array_equal(sol.n_excluded, 1)


@pytest.mark.parametrize("node", [0, 1, 4])
def test_huber_bounds_the_influence_of_a_biased_node(node):
    kw, uav = hex_scenario(np.random.default_rng(7), 300, noise=False)
    kw["range_std"] = np.full_like(kw["range_std"], 2.0)
    bad = biased(kw, node)
    plain = np.linalg.norm(solve("gauss_newton", **bad).position - uav, axis=1)
    sol = solve("huber", **bad)
    err = np.linalg.norm(sol.position - uav, axis=1)
    assert sol.converged.all()
    assert np.all(err <= HUBER_SHRINK * plain)
    # the biased node is the one beyond k, at least; noise-free good nodes mostly fit
    assert np.all(sol.n_excluded >= 1)


def test_noise_free_unbiased_is_exact_and_excludes_nothing():
    kw, uav = hex_scenario(np.random.default_rng(8), 200, noise=False)
    for method in ["pseudorange", *ROBUST]:
        sol = solve(method, **kw)
        assert sol.converged.all()
        np.testing.assert_allclose(sol.position, uav, rtol=0, atol=EXACT_TOL)
        np.testing.assert_array_equal(sol.n_excluded, 0)
        np.testing.assert_allclose(sol.cost, 0.0, atol=1e-12)


# --- no loss without bias -------------------------------------------------------------------


def test_pseudorange_form_equals_tdoa_solution(unbiased):
    """Least squares on (x, b0) with every node's own residual = TDoA with the full
    covariance (b0 eliminated), to EQUIVALENCE_TOL."""
    kw, _, _, gn = unbiased
    pr = solve("pseudorange", **kw)
    np.testing.assert_array_equal(pr.converged, gn.converged)
    np.testing.assert_allclose(pr.position, gn.position, rtol=0, atol=EQUIVALENCE_TOL)
    # and the same minimum: the profile cost over b0 is the TDoA cost
    np.testing.assert_allclose(pr.cost, gn.cost, rtol=1e-6, atol=1e-9)
    no_alt = without_altitude(kw)
    a, b = solve("pseudorange", **no_alt), solve("gauss_newton", **no_alt)
    both = a.converged & b.converged
    # without the altimeter the flat geometry converges slowly for some draws (both ways)
    assert both.mean() > 0.9
    np.testing.assert_allclose(a.position[both], b.position[both], rtol=0, atol=EQUIVALENCE_TOL)


@pytest.mark.parametrize("method", ROBUST)
def test_no_loss_and_no_new_divergence_without_bias(method, unbiased):
    kw, uav, _, gn = unbiased
    sol = solve(method, **kw)
    assert sol.converged.mean() >= gn.converged.mean()
    assert rmse(sol.position, uav) <= (1.0 + NO_LOSS) * rmse(gn.position, uav)


#: Sampling tolerance of the efficiency ratio, in its standard deviations (see
#: tests/test_solvers.py: about 0.016 at 2000-3000 trials).
N_SIGMA = 4.0
#: Gaussian efficiency of the M-estimators with the usual constants is 95 %, so their RMSE
#: may exceed the bound by about 1/sqrt(0.95) - 1 = 2.6 %; plus the nonlinearity allowance
#: of the plain solvers (3 %). fde only loses on its alpha = 1 % false exclusions.
ALLOWANCE = {"pseudorange": 0.03, "huber": 0.06, "tukey": 0.06, "fde": 0.04}


@pytest.mark.parametrize("method", ["pseudorange", *ROBUST])
def test_efficiency_against_crlb_without_bias(method, unbiased):
    kw, uav, crlb, _ = unbiased
    sol = solve(method, **kw)
    err2 = np.sum((sol.position - uav) ** 2, axis=1)
    tr = np.trace(crlb, axis1=1, axis2=2)
    tr2 = np.trace(crlb @ crlb, axis1=1, axis2=2)
    ratio = np.sqrt(np.mean(err2) / np.mean(tr))
    sampling_std = np.sqrt(np.sum(2 * tr2)) / (2 * np.sum(tr))
    lo = 1.0 - N_SIGMA * sampling_std - 0.01
    hi = 1.0 + N_SIGMA * sampling_std + ALLOWANCE[method]
    assert lo <= ratio <= hi, (ratio, lo, hi)


#: Binomial tolerance of fde's false-exclusion rate, in standard deviations, plus an
#: allowance for the nonlinearity of the model (the statistic is chi-square only to first
#: order). [-]
FA_SIGMA = 4.0
FA_ALLOWANCE = 0.005


def test_fde_false_exclusion_rate_is_alpha(unbiased):
    """Without bias the chi-square test fails, and fde excludes, with probability alpha."""
    kw, _, _, _ = unbiased
    for alpha in (0.01, 0.05):
        sol = solve("fde", **kw, alpha=alpha)
        rate = np.mean(sol.n_excluded > 0)
        std = np.sqrt(alpha * (1 - alpha) / N_TRIALS)
        assert abs(rate - alpha) <= FA_SIGMA * std + FA_ALLOWANCE, (alpha, rate)


# --- biased noisy trials ---------------------------------------------------------------------


def test_robust_solvers_cut_the_tail_of_noisy_biased_trials():
    """Noisy ranges, a random node per trial 10-40 m too long: every robust solver beats
    the plain weighted solution in RMSE and p90, without new divergence."""
    rng = np.random.default_rng(22)
    kw, uav = hex_scenario(rng, 1500)
    node = rng.integers(0, 12, 1500)
    bias = rng.uniform(10.0, 40.0, 1500)
    rd = kw["range_diff"].copy()
    rows = np.arange(1500)
    rd[node == 0] -= bias[node == 0, None]
    sel = node > 0
    rd[rows[sel], node[sel] - 1] += bias[sel]
    bad = dict(kw, range_diff=rd)
    gn = solve("gauss_newton", **bad)
    e_gn = np.linalg.norm(gn.position - uav, axis=1)
    for method in ROBUST:
        sol = solve(method, **bad)
        e = np.linalg.norm(sol.position - uav, axis=1)
        assert sol.converged.mean() >= gn.converged.mean(), method
        assert np.sqrt(np.nanmean(e**2)) < np.sqrt(np.nanmean(e_gn**2)), method
        assert np.nanpercentile(e, 90) < np.nanpercentile(e_gn, 90), method


def test_fde_exclusion_does_not_add_failed_solves_with_few_nodes():
    """Five nodes, 30 % of them NLOS-biased by Exp(20 m): excluding nodes must not leave a
    geometry without a fix. fde fails no more often than the plain solution (without the
    undo of an exclusion whose re-solve does not converge it failed 78 times against 17)."""
    rng = np.random.default_rng(35)
    t, n = 4000, 5
    kw, _ = hex_scenario(rng, t, n_nodes=n)
    b = np.where(rng.uniform(size=(t, n)) < 0.3, rng.exponential(20.0, (t, n)), 0.0)
    bad = dict(kw, range_diff=kw["range_diff"] + (b[:, 1:] - b[:, :1]))
    gn, fd = solve("gauss_newton", **bad), solve("fde", **bad)
    failed = [int(np.sum(~np.isfinite(s.position).all(axis=1))) for s in (gn, fd)]
    assert failed[1] <= failed[0], failed


# --- batching, degenerate input, options -----------------------------------------------------


@pytest.mark.parametrize("method", ROBUST)
def test_masked_padded_batch_equals_separate(method):
    rng = np.random.default_rng(9)
    n_nodes = [12, 5, 8, 4, 10, 3]
    kw, _ = hex_scenario(rng, len(n_nodes))
    kw = biased(kw, 2, 25.0)
    mask = np.zeros((len(n_nodes), 12), dtype=bool)
    for t, k in enumerate(n_nodes):
        others = np.sort(rng.choice(np.arange(1, 12), size=k - 1, replace=False))
        mask[t, 0] = True
        mask[t, others] = True
    padded = dict(kw)
    padded["anchors"] = np.where(mask[..., None], kw["anchors"], np.nan)
    padded["range_diff"] = np.where(mask[:, 1:], kw["range_diff"], np.inf)
    batch = solve(method, **padded, mask=mask)
    for t in range(len(n_nodes)):
        cols = np.flatnonzero(mask[t])
        alone = solve(
            method,
            anchors=kw["anchors"][t : t + 1, cols],
            range_diff=kw["range_diff"][t : t + 1, cols[1:] - 1],
            range_std=kw["range_std"][t : t + 1, cols],
            x0=kw["x0"][t : t + 1],
            altitude=kw["altitude"][t : t + 1],
            altitude_std=1.0,
        )
        assert batch.converged[t] == alone.converged[0]
        assert batch.n_excluded[t] == alone.n_excluded[0]
        np.testing.assert_array_equal(batch.position[t], alone.position[0])


@pytest.mark.parametrize("method", ROBUST)
def test_degenerate_trials_fail_alone(method):
    rng = np.random.default_rng(10)
    kw, _ = hex_scenario(rng, 6)
    ref = solve(method, **kw)
    bad = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in kw.items()}
    bad["anchors"][2, 1:] = bad["anchors"][2, 1]  # duplicate nodes
    bad["range_std"][4, 3] = np.nan
    sol = solve(method, **bad)
    assert not sol.converged[[2, 4]].any()
    assert np.isnan(sol.position[[2, 4]]).all() and np.isnan(sol.cost[[2, 4]]).all()
    others = [0, 1, 3, 5]
    np.testing.assert_array_equal(sol.position[others], ref.position[others])
    mask = np.ones((6, 12), dtype=bool)
    mask[1, 3:] = False  # 3 nodes + altimeter: the smallest usable set
    mask[3, 2:] = False  # 2 nodes: too few
    sol = solve(method, **kw, mask=mask)
    assert sol.converged[1] and not sol.converged[3]


@pytest.mark.parametrize(
    ("method", "options", "message"),
    [
        ("huber", {"k": 0.0}, "k = 0.0"),
        ("tukey", {"c": float("nan")}, "c = nan"),
        ("fde", {"alpha": 1.5}, "alpha = 1.5"),
        ("huber", {"weight_tol": 1.0}, "weight_tol = 1.0"),
        ("fde", {"k": 1.0}, "no option 'k'"),
    ],
)
def test_bad_robust_options(method, options, message):
    kw, _ = hex_scenario(np.random.default_rng(2), 2)
    with pytest.raises(ValueError, match=message):
        solve(method, **kw, **options)


# --- fde with few nodes: no cost without bias, its gain under bias ---------------------------
#: fde's RMSE without bias at most this fraction above the plain solution's, on the
#: pipeline's selections (Algorithm 1's N, often 5-8 nodes, and fixed N = 20). [-]
FDE_CLEAN_LOSS = 0.03
#: Under NLOS bias (mean 10 m) fde's p90 must stay at most this fraction of the plain
#: solution's (measured 0.60-0.64 with the dilution limit, 0.60-0.64 without). [-]
FDE_BIASED_P90 = 0.75
#: Monte-Carlo size of the pipeline-shaped fde comparisons (trials per selector).
N_PIPELINE = 2000


def pipeline_inputs(bias, seed):
    """The solve step's inputs of the NLOS study at h = 30 m, R = 90 m, delta_los = -0.4:
    Algorithm 1's selection and fixed N = 20 stacked, rssi weights; and the truth."""
    from hexloc.config import ScenarioConfig, SelectorConfig
    from hexloc.experiment import pipeline

    sc = ScenarioConfig.model_validate(
        {"h_uav": 30.0, "spacing": 90.0, "delta_los": -0.4, "measurement": {"nlos_bias_mean": bias}}
    )
    rng = np.random.default_rng(seed)
    st = pipeline.prepare_links(sc, N_PIPELINE, rng)
    cand = pipeline.rank_candidates(sc, st)
    meas = pipeline.measure(sc, cand, rng)
    sel = (SelectorConfig(name="alg1"), SelectorConfig(name="fixed", n=20))
    masks = pipeline.select(sel, pipeline.selection_inputs(sc, st, cand, meas))

    def tile(a):
        return np.concatenate([a] * len(masks), axis=0)

    kw = dict(
        anchors=tile(cand.positions),
        range_diff=tile(meas.range_diff),
        range_std=tile(meas.rssi_std),
        x0=tile(st.x0),
        altitude=tile(st.h_meas),
        altitude_std=sc.altitude_std,
        mask=np.concatenate([m.mask for m in masks], axis=0),
    )
    return kw, tile(st.uav)


@pytest.mark.parametrize("seed", [20240602, 7])
@pytest.mark.slow
def test_fde_costs_nothing_without_bias_and_keeps_its_gain_under_bias(seed):
    """With few nodes a chance failure of the chi-square test used to exclude a node from
    an already weak geometry (RMSE 1.16 times the plain one's for seed 20240602); the
    dilution limit undoes such exclusions, and under bias fde still cuts the tail."""
    for bias in (0.0, 10.0):
        kw, uav = pipeline_inputs(bias, seed)
        gn, fd = solve("gauss_newton", **kw), solve("fde", **kw)
        assert fd.converged.mean() >= gn.converged.mean() - 1e-3
        e_gn = np.linalg.norm(gn.position - uav, axis=1)
        e_fd = np.linalg.norm(fd.position - uav, axis=1)
        for block in (slice(0, N_PIPELINE), slice(N_PIPELINE, None)):  # alg1, fixed 20
            r_gn, r_fd = rmse(gn.position[block], uav[block]), rmse(fd.position[block], uav[block])
            p_gn, p_fd = np.nanpercentile(e_gn[block], 90), np.nanpercentile(e_fd[block], 90)
            if bias == 0.0:
                assert r_fd <= (1.0 + FDE_CLEAN_LOSS) * r_gn, (block, r_fd / r_gn)
            else:
                assert p_fd <= FDE_BIASED_P90 * p_gn, (block, p_fd / p_gn)
                assert r_fd < r_gn, (block, r_fd / r_gn)


def test_fde_dilution_limit_bounds_the_error_bound_of_the_subset():
    """The tighter the limit, the fewer exclusions survive (removing a node nearly always
    loosens the bound); a limit below 1 is refused."""
    kw, _ = pipeline_inputs(10.0, 11)
    strict = solve("fde", **kw, dilution=1.0)
    free = solve("fde", **kw, dilution=np.inf)
    default = solve("fde", **kw)
    assert np.mean(free.n_excluded) > np.mean(default.n_excluded) > np.mean(strict.n_excluded)
    with pytest.raises(ValueError, match=r"dilution = 0\.5"):
        solve("fde", **kw, dilution=0.5)
