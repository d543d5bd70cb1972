"""Tests of the batched TDoA solvers (hexloc.solvers)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hexloc.bounds import tdoa_crlb
from hexloc.deployment import hex_grid
from hexloc.solvers import Solution, available, solve

METHODS = ["gauss_newton", "gd", "chan"]
ALL_METHODS = ["gauss_newton", "lm", "gd", "chan", "chan_altitude"]

#: Noiseless recovery tolerance required of every method. [m]
NOISELESS_TOL = 1e-6
#: Two runs of the same deterministic solver on equivalent inputs (padding, translation,
#: rotation) may differ by rounding and by where the stopping rule fires. [m]
INVARIANCE_TOL = 1e-6
#: gd must land within this distance of gauss_newton where both converged (issue). [m]
GD_GN_MAX_DIST = 0.01


def hex_scenario(rng, n_trials, n_nodes=12, spacing=90.0, noise=True, std_scale=2.0):
    """Hex-lattice nodes at 0-5 m, UAV at 20-30 m within R/2 of the centre, nearest nodes.

    Per-node std grows like distance^(eta/2), eta = 2.5, 2 m at 50 m.
    """
    q, r = np.meshgrid(np.arange(-4, 5), np.arange(-4, 5))
    q, r = q.ravel(), r.ravel()
    keep = np.abs(q + r) <= 4
    xy = np.stack([spacing * (q + r / 2), spacing * r * np.sqrt(3) / 2], axis=1)[keep]
    m = xy.shape[0]
    nodes = np.concatenate(
        [np.broadcast_to(xy, (n_trials, m, 2)), rng.uniform(0, 5, (n_trials, m, 1))], axis=2
    )
    rho = spacing / 2 * np.sqrt(rng.uniform(0, 1, n_trials))
    phi = rng.uniform(0, 2 * np.pi, n_trials)
    uav = np.stack([rho * np.cos(phi), rho * np.sin(phi), rng.uniform(20, 30, n_trials)], axis=1)
    dist = np.linalg.norm(nodes - uav[:, None], axis=2)
    order = np.argsort(dist, axis=1)[:, :n_nodes]
    anchors = np.take_along_axis(nodes, order[..., None], axis=1)
    d = np.take_along_axis(dist, order, axis=1)
    std = std_scale * (d / 50.0) ** 1.25
    meas = d + (std * rng.standard_normal(d.shape) if noise else 0.0)
    kw = dict(
        anchors=anchors,
        range_diff=meas[:, 1:] - meas[:, :1],
        range_std=std,
        x0=uav + np.sqrt(5.0) * rng.standard_normal((n_trials, 3)),
        altitude=uav[:, 2] + (rng.standard_normal(n_trials) if noise else 0.0),
        altitude_std=1.0,
    )
    return kw, uav


def without_altitude(kw):
    out = dict(kw)
    out.pop("altitude")
    out.pop("altitude_std")
    return out


def subset(kw, idx):
    return {k: (v[idx] if isinstance(v, np.ndarray) else v) for k, v in kw.items()}


def test_registry_names():
    assert set(ALL_METHODS) <= set(available())
    with pytest.raises(ValueError, match="method"):
        solve(
            "nope",
            np.zeros((1, 4, 3)),
            np.zeros((1, 3)),
            range_std=np.ones((1, 4)),
            x0=[[0, 0, 1.0]],
        )


@pytest.mark.slow
def test_solution_shapes_and_frozen():
    rng = np.random.default_rng(1)
    kw, _ = hex_scenario(rng, 7)
    sol = solve("gauss_newton", **kw)
    assert isinstance(sol, Solution)
    assert sol.position.shape == (7, 3)
    assert sol.converged.shape == sol.iterations.shape == sol.cost.shape == (7,)
    assert sol.converged.dtype == bool
    with pytest.raises(AttributeError):
        sol.position = None  # type: ignore[misc]


@pytest.mark.parametrize("method", ALL_METHODS)
@pytest.mark.parametrize("altimeter", [True, False])
def test_noiseless_recovery(method, altimeter):
    if method == "chan_altitude" and not altimeter:
        pytest.skip("chan_altitude needs the altimeter")
    rng = np.random.default_rng(2)
    kw, uav = hex_scenario(rng, 200, noise=False)
    if not altimeter:
        kw = without_altitude(kw)
    sol = solve(method, **kw)
    assert sol.converged.all()
    np.testing.assert_allclose(sol.position, uav, rtol=0, atol=NOISELESS_TOL)
    np.testing.assert_allclose(sol.cost, 0.0, atol=1e-12)


@pytest.mark.parametrize("method", ["chan", "chan_altitude", "gauss_newton", "gd"])
def test_noiseless_minimal_node_count(method):
    """3 nodes + altimeter and 4 nodes without it are the smallest identifiable sets."""
    rng = np.random.default_rng(3)
    kw, uav = hex_scenario(rng, 100, n_nodes=3, noise=False)
    sol = solve(method, **kw)
    ok = sol.converged
    # With 3 nodes there can be a second, mirror solution; x0 (5 m GPS error) picks the right
    # one for nearly every draw.
    assert ok.mean() > 0.95
    np.testing.assert_allclose(sol.position[ok], uav[ok], rtol=0, atol=NOISELESS_TOL)
    if method != "chan_altitude":
        kw4, uav4 = hex_scenario(rng, 100, n_nodes=4, noise=False)
        sol4 = solve(method, **without_altitude(kw4))
        # 3 TDoA equations in 3 unknowns usually have two exact solutions (the cost is 0 at
        # both); a descent method may end at either, so require the exact fit everywhere and
        # the true one for most draws.
        assert sol4.converged.mean() > 0.9
        np.testing.assert_allclose(sol4.cost[sol4.converged], 0.0, atol=1e-12)
        hit = np.linalg.norm(sol4.position - uav4, axis=1) <= NOISELESS_TOL
        assert hit.mean() > 0.9


def test_chan_altitude_requires_altimeter():
    rng = np.random.default_rng(4)
    kw, _ = hex_scenario(rng, 3)
    with pytest.raises(ValueError, match="altitude"):
        solve("chan_altitude", **without_altitude(kw))
    with pytest.raises(ValueError, match="together"):
        solve("gauss_newton", **{**without_altitude(kw), "altitude": kw["altitude"]})


@pytest.mark.parametrize("method", METHODS)
def test_translation_invariance(method):
    rng = np.random.default_rng(5)
    kw, _ = hex_scenario(rng, 200)
    shift = np.array([1234.5, -987.6, 42.0])
    moved = dict(kw)
    moved["anchors"] = kw["anchors"] + shift
    moved["x0"] = kw["x0"] + shift
    moved["altitude"] = kw["altitude"] + shift[2]
    a = solve(method, **kw)
    b = solve(method, **moved)
    np.testing.assert_array_equal(a.converged, b.converged)
    np.testing.assert_allclose(b.position - shift, a.position, rtol=0, atol=INVARIANCE_TOL)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("altimeter", [True, False])
def test_rotation_invariance(method, altimeter):
    """Rotation about z with the altimeter, any rotation without it."""
    rng = np.random.default_rng(6)
    kw, _ = hex_scenario(rng, 200)
    if altimeter:
        t = 0.7
        rot = np.array([[np.cos(t), -np.sin(t), 0], [np.sin(t), np.cos(t), 0], [0, 0, 1.0]])
    else:
        kw = without_altitude(kw)
        q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
        rot = q * np.sign(np.linalg.det(q))
    turned = dict(kw)
    turned["anchors"] = kw["anchors"] @ rot.T
    turned["x0"] = kw["x0"] @ rot.T
    # Chan & Ho's squared-coordinate stage 2 (the default without the altimeter) is tied to
    # the axes by construction; the linearised stage 2 is exactly equivariant.
    opts = {"stage2": "linear"} if method == "chan" and not altimeter else {}
    a = solve(method, **kw, **opts)
    b = solve(method, **turned, **opts)
    both = a.converged & b.converged
    assert both.mean() > 0.9
    if method == "gd" and not altimeter:
        # gd's Jacobi preconditioner is tied to the axes, so a general rotation changes its
        # path; without the altimeter the flat geometry has a mirror local minimum, which a
        # different path may reach. Same minimum (same cost) must mean the same point.
        same = both & np.isclose(a.cost, b.cost, rtol=1e-9, atol=1e-9)
        assert same.mean() > 0.95
        both = same
    np.testing.assert_allclose(
        b.position[both] @ rot, a.position[both], rtol=0, atol=INVARIANCE_TOL
    )


@pytest.mark.parametrize("method", METHODS)
def test_masked_padded_batch_equals_separate(method):
    rng = np.random.default_rng(7)
    n_nodes = [12, 5, 8, 4, 10, 3]
    kw, _ = hex_scenario(rng, len(n_nodes))
    mask = np.zeros((len(n_nodes), 12), dtype=bool)
    for t, k in enumerate(n_nodes):
        # keep the reference and k-1 others, not necessarily the first ones
        others = np.sort(rng.choice(np.arange(1, 12), size=k - 1, replace=False))
        mask[t, 0] = True
        mask[t, others] = True
    padded = dict(kw)
    # garbage in the masked entries must not matter
    padded["anchors"] = np.where(mask[..., None], kw["anchors"], np.nan)
    padded["range_diff"] = np.where(mask[:, 1:], kw["range_diff"], np.inf)
    padded["range_std"] = np.where(mask, kw["range_std"], -1.0)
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
        np.testing.assert_allclose(batch.position[t], alone.position[0], rtol=0, atol=1e-9)
        np.testing.assert_allclose(batch.cost[t], alone.cost[0], rtol=1e-9)


# --- efficiency against the CRLB -------------------------------------------------------------
#: Monte-Carlo size for the efficiency tests.
N_EFFICIENCY = 2000
#: Sampling tolerance, in standard deviations of the RMSE/CRLB ratio estimate. For Gaussian
#: errors with covariance P_t, Var(|e_t|^2) = 2 tr(P_t^2), so the ratio's std is about
#: sqrt(sum_t 2 tr(P_t^2)) / (2 sum_t tr P_t); with T = 2000 that is ~0.016, and 4 sigma is a
#: false-alarm rate below 1e-4 for a fixed seed.
N_SIGMA = 4.0
#: Allowance for estimator bias/excess variance from the nonlinearity at these SNRs (a
#: few-metre std at 30-150 m range): the ML estimate is efficient to within a few percent.
NONLINEAR_ALLOWANCE = {"gauss_newton": 0.03, "gd": 0.03, "chan": 0.10}
#: Fraction of trials allowed beyond 6 sqrt(trace CRLB) (Gaussian: ~1e-7 for 3 dof).
MAX_OUTLIER_FRACTION = 0.002


@pytest.fixture(scope="module")
def efficiency_data():
    rng = np.random.default_rng(8)
    kw, uav = hex_scenario(rng, N_EFFICIENCY)
    crlb = tdoa_crlb(kw["anchors"], uav, kw["range_std"], altitude_std=1.0)
    return kw, uav, crlb


@pytest.mark.parametrize("method", METHODS)
def test_efficiency_against_crlb(method, efficiency_data):
    kw, uav, crlb = efficiency_data
    sol = solve(method, **kw)
    assert sol.converged.mean() >= 0.999
    err2 = np.sum((sol.position - uav) ** 2, axis=1)
    tr = np.trace(crlb, axis1=1, axis2=2)
    tr2 = np.trace(crlb @ crlb, axis1=1, axis2=2)
    ratio = np.sqrt(np.mean(err2) / np.mean(tr))
    sampling_std = np.sqrt(np.sum(2 * tr2)) / (2 * np.sum(tr))
    lo = 1.0 - N_SIGMA * sampling_std - 0.01
    hi = 1.0 + N_SIGMA * sampling_std + NONLINEAR_ALLOWANCE[method]
    assert lo <= ratio <= hi, (ratio, lo, hi)
    assert np.mean(err2 > 36 * tr) <= MAX_OUTLIER_FRACTION


def test_gd_matches_gauss_newton(efficiency_data):
    kw, _, _ = efficiency_data
    gn = solve("gauss_newton", **kw)
    gd = solve("gd", **kw)
    both = gn.converged & gd.converged
    assert gd.converged.mean() >= 0.999
    assert np.max(np.linalg.norm(gd.position[both] - gn.position[both], axis=1)) <= GD_GN_MAX_DIST
    # the minimiser: gd's cost is not below GN's by more than rounding
    assert np.all(gd.cost[both] >= gn.cost[both] - 1e-8 * (1 + gn.cost[both]))


# --- chan in a 3-D anchor set and on the ground grid ----------------------------------------
#: A synthetic 8-anchor room (non-coplanar: near the corners of a 7 x 8 x 3 m box, heights
#: alternating low and high, the reference at a low corner). [m]
ROOM_ANCHORS = np.array(
    [
        [-3.1, -4.0, 0.2],
        [-3.2, 3.8, 2.9],
        [3.7, 3.6, 0.2],
        [4.0, -4.3, 3.2],
        [-3.1, -4.4, 3.0],
        [3.9, -3.9, 0.2],
        [4.1, 3.8, 3.2],
        [-3.1, 3.4, 0.2],
    ]
)
#: The anchors of a recorded UWB pilot in such a room (id, x, y, z); the tests using it are
#: skipped where the recording is not present.
RECORDED_ANCHORS = Path("/work/shared/data/uwb/pilot-tdoa2/anchors.csv")
#: Room box the UAV positions are drawn in. [m]
ROOM_BOX = (np.array([-2.5, -3.5, 0.5]), np.array([3.5, 3.0, 2.5]))
#: Required chan RMSE over gauss_newton's on the room, per range noise sigma [m].
CHAN_OVER_GN_MAX = {0.03: 1.10, 0.1: 1.25, 0.3: 1.50}
#: Allowance for chan's excess over the CRLB at small noise (measured: 0.1 % at 0.01 m on
#: the room, within 1 % with the altimeter on the ground grid). [-]
CHAN_SMALL_NOISE_ALLOWANCE = 0.02


def room_anchors(which):
    if which == "synthetic":
        return ROOM_ANCHORS
    if not RECORDED_ANCHORS.exists():
        pytest.skip(f"recorded anchors not present ({RECORDED_ANCHORS})")
    return np.loadtxt(RECORDED_ANCHORS, delimiter=",", skiprows=1)[:, 1:]


def room_case(anchors, sigma, n_trials, seed):
    """Star TDoA in the room, independent range noise ``sigma`` [m], no altimeter, x0 the
    truth plus 1 m noise."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(*ROOM_BOX, (n_trials, 3))
    an = np.broadcast_to(anchors, (n_trials, *anchors.shape))
    r = np.linalg.norm(x[:, None] - an, axis=2) + sigma * rng.standard_normal(an.shape[:2])
    kw = dict(
        anchors=an,
        range_diff=r[:, 1:] - r[:, :1],
        range_std=np.full(an.shape[:2], sigma),
        x0=x + rng.standard_normal((n_trials, 3)),
    )
    return kw, x


def efficiency_ratio(position, truth, crlb):
    """RMSE / sqrt(mean trace CRLB) and the sampling std of that ratio (see N_SIGMA)."""
    err2 = np.sum((position - truth) ** 2, axis=1)
    tr = np.trace(crlb, axis1=1, axis2=2)
    tr2 = np.trace(crlb @ crlb, axis1=1, axis2=2)
    return np.sqrt(np.mean(err2) / np.mean(tr)), np.sqrt(np.sum(2 * tr2)) / (2 * np.sum(tr))


@pytest.mark.parametrize("which", ["synthetic", "recorded"])
def test_chan_attains_the_bound_at_small_noise_in_3d(which):
    """Chan & Ho is efficient at small noise in a non-coplanar anchor set without an
    altimeter (its squared-coordinate stage 2 alone was 1.15-6 times the bound here)."""
    kw, x = room_case(room_anchors(which), 0.01, N_EFFICIENCY, seed=21)
    sol = solve("chan", **kw)
    assert sol.converged.all()
    ratio, sampling_std = efficiency_ratio(
        sol.position, x, tdoa_crlb(kw["anchors"], x, kw["range_std"])
    )
    lo = 1.0 - N_SIGMA * sampling_std - 0.01
    hi = 1.0 + N_SIGMA * sampling_std + CHAN_SMALL_NOISE_ALLOWANCE
    assert lo <= ratio <= hi, (ratio, lo, hi)


@pytest.mark.parametrize("which", ["synthetic", "recorded"])
@pytest.mark.parametrize("sigma", list(CHAN_OVER_GN_MAX))
def test_chan_near_gauss_newton_in_the_room(which, sigma):
    kw, x = room_case(room_anchors(which), sigma, N_EFFICIENCY, seed=22)
    gn = solve("gauss_newton", **kw)
    ch = solve("chan", **kw)
    assert ch.converged.all() and gn.converged.all()
    ratio = np.sqrt(
        np.mean(np.sum((ch.position - x) ** 2, 1)) / np.mean(np.sum((gn.position - x) ** 2, 1))
    )
    assert ratio <= CHAN_OVER_GN_MAX[sigma], ratio


def test_chan_attains_the_bound_on_the_ground_grid_with_the_altimeter():
    """Coplanar-ish ground nodes (the package's hex grid, heights 0-5 m), altitude-aided:
    efficient at small noise (range std 0.2 m, altimeter 0.2 m)."""
    rng = np.random.default_rng(23)
    n, std, alt_std = N_EFFICIENCY, 0.2, 0.2
    xy = hex_grid(90.0, 2)
    nodes = np.concatenate(
        [np.broadcast_to(xy, (n, *xy.shape)), rng.uniform(0, 5, (n, xy.shape[0], 1))], axis=2
    )
    rho, phi = 45.0 * np.sqrt(rng.uniform(0, 1, n)), rng.uniform(0, 2 * np.pi, n)
    uav = np.stack([rho * np.cos(phi), rho * np.sin(phi), rng.uniform(20, 30, n)], axis=1)
    dist = np.linalg.norm(nodes - uav[:, None], axis=2)
    order = np.argsort(dist, axis=1)[:, :8]
    anchors = np.take_along_axis(nodes, order[..., None], axis=1)
    r = np.take_along_axis(dist, order, axis=1) + std * rng.standard_normal((n, 8))
    kw = dict(
        anchors=anchors,
        range_diff=r[:, 1:] - r[:, :1],
        range_std=np.full((n, 8), std),
        x0=uav + rng.standard_normal((n, 3)),
        altitude=uav[:, 2] + alt_std * rng.standard_normal(n),
        altitude_std=alt_std,
    )
    sol = solve("chan", **kw)
    assert sol.converged.all()
    crlb = tdoa_crlb(anchors, uav, kw["range_std"], altitude_std=alt_std)
    ratio, sampling_std = efficiency_ratio(sol.position, uav, crlb)
    lo = 1.0 - N_SIGMA * sampling_std - 0.01
    hi = 1.0 + N_SIGMA * sampling_std + CHAN_SMALL_NOISE_ALLOWANCE
    assert lo <= ratio <= hi, (ratio, lo, hi)


def test_chan_best_stage2_is_the_lower_cost_form():
    """``stage2="best"`` returns, per trial, the linear or the squared form, whichever has
    the smaller cost; without the altimeter it is the default."""
    kw, _ = room_case(ROOM_ANCHORS, 0.3, 200, seed=24)
    lin = solve("chan", **kw, stage2="linear", stage2_iter=3)
    sq = solve("chan", **kw, stage2="squares")
    best = solve("chan", **kw, stage2="best", stage2_iter=3)
    want = np.where((sq.cost < lin.cost)[:, None], sq.position, lin.position)
    np.testing.assert_array_equal(best.position, want)
    np.testing.assert_array_equal(solve("chan", **kw).position, best.position)
    assert np.all(best.cost <= np.minimum(lin.cost, sq.cost))
    assert 0 < np.mean(sq.cost < lin.cost) < 1  # both forms win somewhere


def test_altimeter_std_as_array_equals_scalar():
    rng = np.random.default_rng(9)
    kw, _ = hex_scenario(rng, 20)
    a = solve("gauss_newton", **kw)
    b = solve("gauss_newton", **{**kw, "altitude_std": np.ones(20)})
    np.testing.assert_allclose(a.position, b.position, atol=1e-12)


# --- degenerate input ------------------------------------------------------------------------


def corrupt(kw, t, **changes):
    """Copy of kw with trial t's entries changed."""
    out = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in kw.items()}
    for key, fn in changes.items():
        fn(out[key][t])
    return out


def _set_nan(a):
    a[1] = np.nan


def _set_inf(a):
    a.flat[2] = np.inf


def _duplicate_all(a):
    a[1:] = a[1]


def _collinear(a):
    a[:, 1] = 0.0
    a[:, 2] = 0.0
    a[:, 0] = np.arange(a.shape[0]) * 40.0 - 200.0


def _zero_std(a):
    a[3] = 0.0


DEGENERATE = {
    "nan_anchor": (dict(anchors=_set_nan), True),
    "inf_range_diff": (dict(range_diff=_set_inf), True),
    "nan_range_std": (dict(range_std=_set_nan), True),
    "zero_range_std": (dict(range_std=_zero_std), True),
    "nan_x0": (dict(x0=_set_nan), True),
    "duplicate_nodes": (dict(anchors=_duplicate_all), True),
    "duplicate_nodes_no_altimeter": (dict(anchors=_duplicate_all), False),
    "collinear_no_altimeter": (dict(anchors=_collinear), False),
}


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("case", list(DEGENERATE))
def test_degenerate_trial_only_that_trial_fails(method, case):
    rng = np.random.default_rng(10)
    kw, _ = hex_scenario(rng, 6)
    changes, altimeter = DEGENERATE[case]
    if not altimeter:
        kw = without_altitude(kw)
    ref = solve(method, **kw)
    bad = corrupt(kw, 2, **changes)
    sol = solve(method, **bad)
    assert not sol.converged[2]
    assert np.all(np.isnan(sol.position[2]))
    assert np.isnan(sol.cost[2])
    others = np.arange(6) != 2
    np.testing.assert_array_equal(sol.converged[others], ref.converged[others])
    np.testing.assert_allclose(sol.position[others], ref.position[others], atol=1e-9)


@pytest.mark.parametrize("method", METHODS)
def test_degenerate_altimeter_and_counts(method):
    rng = np.random.default_rng(11)
    kw, _ = hex_scenario(rng, 5)
    mask = np.ones((5, 12), dtype=bool)
    mask[1, 2:] = False  # 2 nodes + altimeter: too few
    mask[4, 0] = False  # reference masked
    alt = kw["altitude"].copy()
    alt[3] = np.nan
    sol = solve(method, **{**kw, "altitude": alt}, mask=mask)
    assert list(sol.converged) == [True, False, True, False, False]
    assert np.isnan(sol.position[[1, 3, 4]]).all()
    # 3 nodes without the altimeter is too few
    mask2 = np.ones((5, 12), dtype=bool)
    mask2[0, 3:] = False
    sol2 = solve(method, **without_altitude(kw), mask=mask2)
    assert not sol2.converged[0] and sol2.converged[1:].all()
    assert np.isnan(sol2.position[0]).all()


def test_shape_errors_name_the_field():
    rng = np.random.default_rng(12)
    kw, _ = hex_scenario(rng, 4)
    with pytest.raises(ValueError, match="range_diff"):
        solve("gd", **{**kw, "range_diff": kw["range_diff"][:, :-1]})
    with pytest.raises(ValueError, match="x0"):
        solve("gd", **{**kw, "x0": kw["x0"][:2]})
    with pytest.raises(ValueError, match="mask"):
        solve("gd", **kw, mask=np.ones((4, 11), dtype=bool))


def test_inconsistent_minimal_problem_is_no_solution_not_a_far_point():
    """Range differences larger than the baselines: the least-squares minimum lies at
    infinity. Gauss-Newton walks outwards and is stopped by the run-away check; no method
    reports convergence, and none returns a point farther than the run-away bound."""
    from hexloc.solvers import RUNAWAY_FACTOR

    anchors = np.array([[[0.0, 0, 0], [60, 0, 2], [30, 52, 1]]])
    kw = dict(
        range_std=np.ones((1, 3)),
        x0=np.array([[10.0, 10, 20]]),
        altitude=np.array([20.0]),
        altitude_std=1.0,
    )
    for method in ("gauss_newton", "gd", "chan"):
        sol = solve(method, anchors, np.array([[100.0, -100.0]]), **kw)
        assert not sol.converged[0]
        dist = np.linalg.norm(sol.position[0])
        assert np.isnan(dist) or dist <= RUNAWAY_FACTOR * (60.0 + np.linalg.norm(kw["x0"]) + 1)
    assert np.isnan(
        solve("gauss_newton", anchors, np.array([[100.0, -100.0]]), **kw).position
    ).all()
    # A consistent problem on the same nodes is solved.
    ok = solve("gauss_newton", anchors, np.array([[5.0, 3.0]]), **kw)
    assert ok.converged[0] and np.isfinite(ok.position).all()


# --- compiled kernels against the numpy reference ---------------------------------------------
#: Bound on |numba - numpy| positions; the kernels sum in the reference's order, so they agree
#: to the last bit on this machine, and to rounding on any. [m]
BACKEND_TOL = 1e-7


def _random_batch(seed, n_trials=600, n_nodes=20):
    """Hex problems with random masks (3..20 nodes), half without the altimeter-compatible
    node count, plus degenerate and run-away trials."""
    rng = np.random.default_rng(seed)
    kw, _ = hex_scenario(rng, n_trials, n_nodes=n_nodes, std_scale=rng.uniform(0.5, 4.0))
    mask = np.zeros((n_trials, n_nodes), dtype=bool)
    mask[:, 0] = True
    k = rng.integers(3, n_nodes + 1, n_trials)
    order = np.argsort(rng.uniform(size=(n_trials, n_nodes - 1)), axis=1)
    keep = np.argsort(order, axis=1) < (k - 1)[:, None]
    mask[:, 1:] = keep
    kw["anchors"][5, 2] = kw["anchors"][5, 0]  # duplicate node
    kw["anchors"][7] = kw["anchors"][7, :1]  # all nodes on one point: unidentifiable
    mask[9] = False
    mask[9, :3] = True  # 3 nodes (with the altimeter) whose range differences exceed the
    kw["range_diff"][9, :2] = [150.0, -150.0]  # baselines: the minimum lies far away
    kw["range_diff"][11, 0] = np.nan  # unusable input
    kw["x0"][13] += 500.0  # a far start
    return kw, mask


@pytest.mark.parametrize("method", ["gauss_newton", "gd"])
@pytest.mark.parametrize("altimeter", [True, False])
@pytest.mark.parametrize("seed", [11, 12])
@pytest.mark.slow
def test_compiled_and_numpy_backends_agree(method, altimeter, seed):
    """The numba kernel and the vectorised numpy reference run the same rules in the same
    floating-point order: same flags and iterations, positions to BACKEND_TOL."""
    kw, mask = _random_batch(seed)
    if not altimeter:
        kw = without_altitude(kw)
    opts = {"max_iter": 300} if method == "gd" else {}
    a = solve(method, **kw, mask=mask, backend="numba", **opts)
    b = solve(method, **kw, mask=mask, backend="numpy", **opts)
    np.testing.assert_array_equal(a.converged, b.converged)
    np.testing.assert_array_equal(a.iterations, b.iterations)
    np.testing.assert_array_equal(np.isnan(a.position), np.isnan(b.position))
    np.testing.assert_allclose(a.position, b.position, rtol=0, atol=BACKEND_TOL)
    np.testing.assert_allclose(a.cost, b.cost, rtol=1e-9, atol=1e-12)
    # the batch exercises every branch: failures, unconverged and converged trials
    assert np.isnan(a.position[[7, 11]]).all()
    assert not a.converged[9]
    assert 0.5 < a.converged.mean() < 1.0


def test_backend_default_is_compiled_and_unknown_backend_raises():
    import inspect

    from hexloc.solvers import get

    for method in ("gauss_newton", "gd"):
        assert inspect.signature(get(method)).parameters["backend"].default == "numba"
        kw, _ = hex_scenario(np.random.default_rng(0), 3)
        with pytest.raises(ValueError, match="backend"):
            solve(method, **kw, backend="fortran")


@pytest.mark.parametrize("altimeter", [True, False])
def test_compiled_prepare_equals_numpy_prepare(altimeter):
    """Every array of the compiled prepare equals the numpy one bit for bit."""
    from hexloc.solvers._core import prepare

    kw, mask = _random_batch(3)
    kw["range_std"][3, 4] = -1.0  # unusable std on a used or unused node
    kw["anchors"][4, 6] = np.inf
    if not altimeter:
        kw = without_altitude(kw)
    else:
        kw["altitude"][8] = np.nan
    a = prepare(**kw, mask=mask)
    b = prepare(**kw, mask=mask, compiled=True)
    for field in ("anchors", "range_diff", "weights", "gamma", "x0", "origin", "valid"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)
    np.testing.assert_array_equal(a.ref_weight, b.ref_weight)
    if altimeter:
        np.testing.assert_array_equal(a.altitude, b.altitude)
        np.testing.assert_array_equal(a.altitude_weight, b.altitude_weight)
    else:
        assert b.altitude is None and b.altitude_weight is None


def test_pairwise_sum_matches_numpy():
    """The kernels' sum of weights reproduces numpy's (pairwise) reduction order."""
    from hexloc.solvers._kernels import pairwise_sum

    rng = np.random.default_rng(5)
    for n in (1, 5, 7, 8, 9, 16, 19, 33, 130, 300):
        a = rng.standard_normal((50, n)) * 10.0 ** rng.uniform(-4, 4, (50, n))
        ref = a.sum(axis=1)
        got = np.array([pairwise_sum(row, n) for row in a])
        np.testing.assert_array_equal(got, ref)


def _pairwise_ref(v):
    """numpy's pairwise summation of a list of floats, written out (n <= 128)."""
    n = len(v)
    if n < 8:
        res = 0.0
        for x in v:
            res += x
        return res
    r = list(v[:8])
    full = n - n % 8
    for i in range(8, full, 8):
        for g in range(8):
            r[g] += v[i + g]
    res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    for x in v[full:]:
        res += x
    return 0.0 + res


def _two_lane_ref(a, b):
    """Two lanes over even / odd positions, each group of eight as 6, 4, 2, 0."""
    n = len(a)
    full = n - n % 8
    lanes = []
    for lane in range(2):
        acc = 0.0
        for g in range(0, full, 8):
            for j in (6, 4, 2, 0):
                acc = a[g + j + lane] * b[g + j + lane] + acc
        for i in range(full + lane, n, 2):
            acc = a[i] * b[i] + acc
        lanes.append(acc)
    return 0.0 + (lanes[0] + lanes[1])


@pytest.mark.parametrize("n", [1, 2, 5, 7, 8, 9, 15, 16, 19, 33, 99, 128, 129, 140])
def test_node_sum_and_node_dot_orders(n):
    """The node sums of the numpy reference add in the documented orders (values spread
    over eight decades, so that another order gives other bits)."""
    from hexloc.solvers._core import node_dot, node_sum

    rng = np.random.default_rng(n)
    a = rng.standard_normal((n, 6)) * 10.0 ** rng.uniform(-4, 4, (n, 6))
    b = rng.standard_normal((n, 6)) * 10.0 ** rng.uniform(-4, 4, (n, 6))
    if n <= 128:
        want = [_pairwise_ref(list(a[:, k])) for k in range(6)]
    else:  # one sequential run
        want = []
        for k in range(6):
            acc = 0.0
            for x in a[:, k]:
                acc += x
            want.append(acc)
    np.testing.assert_array_equal(node_sum(a), want)
    np.testing.assert_array_equal(
        node_dot(a, b), [_two_lane_ref(a[:, k], b[:, k]) for k in range(6)]
    )


def test_node_sum_is_numpys_reduction_order():
    """``node_sum`` is the order of ``numpy.add.reduce`` over an axis contiguous in memory
    (the order the first release's solvers summed in)."""
    from hexloc.solvers._core import node_sum

    rng = np.random.default_rng(3)
    for n in (3, 8, 12, 19, 64, 99):
        a = rng.standard_normal((40, n)) * 10.0 ** rng.uniform(-4, 4, (40, n))
        np.testing.assert_array_equal(node_sum(np.ascontiguousarray(a.T)), a.sum(axis=1))


@pytest.mark.parametrize("n_nodes", [4, 9, 12, 20, 27, 40, 61])
@pytest.mark.parametrize("method", ["gauss_newton", "gd"])
@pytest.mark.slow
def test_compiled_kernels_sum_in_the_padded_order(method, n_nodes):
    """The kernels loop over the used nodes only but add each where its padded position
    does in the numpy reference: both backends agree bit for bit, whatever the mask."""
    rng = np.random.default_rng(n_nodes)
    n_trials = 60
    kw, _ = hex_scenario(rng, n_trials, n_nodes=n_nodes, std_scale=2.0)
    mask = rng.uniform(size=(n_trials, n_nodes)) < rng.uniform(0.3, 1.0, (n_trials, 1))
    mask[:, :4] = True
    opts = {"max_iter": 300} if method == "gd" else {}
    a = solve(method, **kw, mask=mask, backend="numba", **opts)
    b = solve(method, **kw, mask=mask, backend="numpy", **opts)
    np.testing.assert_array_equal(a.iterations, b.iterations)
    assert a.position.tobytes() == b.position.tobytes()
    assert a.cost.tobytes() == b.cost.tobytes()


# --- registry and option checks ------------------------------------------------------------


def test_user_solver_registers_with_our_decorator():
    """A user solver: the same decorator, the documented contract, the same final checks."""
    from hexloc.solvers import SOLVERS, RawResult, register
    from hexloc.solvers._registry import get

    @register("test_start_point")
    def start_point(p, *, shift: float = 0.0):
        return RawResult(
            position=p.x0 + shift,
            converged=np.ones(p.n_trials, dtype=bool),
            iterations=np.zeros(p.n_trials, dtype=int),
        )

    try:
        assert get("test_start_point") is start_point
        rng = np.random.default_rng(1)
        kw, _ = hex_scenario(rng, 4)
        sol = solve("test_start_point", **kw)
        np.testing.assert_allclose(sol.position, kw["x0"], atol=1e-12)
        assert sol.n_excluded is None and np.isfinite(sol.cost).all()
        with pytest.raises(ValueError, match="already registered"):
            register("gd")(start_point)
        with pytest.raises(ValueError, match="no option 'max_iter'"):
            solve("test_start_point", **kw, max_iter=3)
    finally:
        SOLVERS.remove("test_start_point")


@pytest.mark.slow
def test_solver_modules_import_without_the_package_cycle():
    """Each solver module imports on its own in a fresh interpreter (no __init__ cycle)."""
    import subprocess
    import sys

    for mod in ("gauss_newton", "gd", "chan", "robust"):
        code = f"import hexloc.solvers.{mod} as m; import hexloc.solvers as s; print(s.available())"
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
        assert out.returncode == 0, out.stderr
        assert "gauss_newton" in out.stdout


BAD_OPTIONS = [
    ("gd", {"max_iter": 0}, "max_iter = 0"),
    ("gauss_newton", {"max_iter": -3}, "max_iter = -3"),
    ("gauss_newton", {"max_iter": 2.5}, "max_iter = 2.5"),
    ("gauss_newton", {"xtol": float("nan")}, "xtol = nan"),
    ("gauss_newton", {"xtol": -1e-8}, "xtol = -1e-08"),
    ("gd", {"gtol": float("inf")}, "gtol = inf"),
    ("gd", {"tol": 1e-3}, "no option 'tol'"),
    ("huber", {"xtol": float("nan")}, "xtol = nan"),
    ("fde", {"max_iter": 0}, "max_iter = 0"),
]


@pytest.mark.parametrize(("method", "options", "message"), BAD_OPTIONS)
def test_bad_option_is_a_one_line_value_error(method, options, message):
    kw, _ = hex_scenario(np.random.default_rng(2), 2)
    with pytest.raises(ValueError, match=message) as info:
        solve(method, **kw, **options)
    assert "\n" not in str(info.value)
    assert method in str(info.value) or next(iter(options)) in str(info.value)


@pytest.mark.parametrize("method", ["gauss_newton", "gd", "chan", "huber"])
@pytest.mark.parametrize("altimeter", [False, True])
@pytest.mark.slow
def test_one_problem_without_a_trial_axis(method, altimeter):
    """anchors (N, 3), range_diff (N-1,), range_std (N,), x0 (3,): the batch of one's answer,
    without the trial axis."""
    rng = np.random.default_rng(31)
    kw, _ = hex_scenario(rng, 3)
    kw = kw if altimeter else without_altitude(kw)
    mask = np.ones((3, 12), dtype=bool)
    mask[:, 9:] = False
    batch = solve(method, **kw, mask=mask)
    for t in range(3):
        one = {k: (v[t] if isinstance(v, np.ndarray) else v) for k, v in kw.items()}
        if altimeter:
            one["altitude"] = float(one["altitude"])
        sol = solve(method, **one, mask=mask[t])
        assert sol.position.shape == (3,)
        assert isinstance(sol.converged, bool) and isinstance(sol.iterations, int)
        assert isinstance(sol.cost, float)
        np.testing.assert_array_equal(sol.position, batch.position[t])
        assert sol.converged == bool(batch.converged[t])
        assert sol.iterations == int(batch.iterations[t])
        if batch.n_excluded is None:
            assert sol.n_excluded is None
        else:
            assert sol.n_excluded == int(batch.n_excluded[t])


def test_one_problem_shape_errors_name_the_field():
    rng = np.random.default_rng(32)
    kw, _ = hex_scenario(rng, 1)
    one = {k: (v[0] if isinstance(v, np.ndarray) else v) for k, v in without_altitude(kw).items()}
    with pytest.raises(ValueError, match=r"range_diff must have shape \(11,\) for one problem"):
        solve("gd", **{**one, "range_diff": one["range_diff"][:-1]})
    with pytest.raises(ValueError, match=r"x0 must have shape \(3,\)"):
        solve("gd", **{**one, "x0": kw["x0"]})  # a batch's x0 with one problem's anchors
    with pytest.raises(ValueError, match="altitude must have shape"):
        solve("gd", **one, altitude=np.array([20.0]), altitude_std=1.0)
