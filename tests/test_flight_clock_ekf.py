"""The TDoA EKF with clock states: its prior against the clock simulator, its update against
the textbook formulas with a finite-difference Jacobian, the plain filter where clocks do
not err, and its gain on a drifting network."""

import numpy as np
import pytest

from hexloc import deployment
from hexloc.config import TrackerConfig
from hexloc.constants import SPEED_OF_LIGHT
from hexloc.flight import (
    ClockParams,
    ClockProcess,
    EkfParams,
    FlightScenario,
    TdoaEkf,
    make_trajectory,
    simulate_flight,
)
from hexloc.flight.clock import offset_std
from hexloc.flight.clock_ekf import ClockTdoaEkf, clock_prior

TOL = 1e-9  # [m], [m/s], covariance entries: the same formula computed two ways
TOL_FD = 1e-6  # central finite difference of the measurement function
TOL_BACKENDS = 1e-9  # [m], relative NIS: compiled vs numpy, same formulas in another order
MC_REL = 0.05  # Monte-Carlo moments from 20,000 draws: about 1 % std, 5 sigma [-]
#: The clock-state filter's tracked RMSE over the clock-aware filter's on a network
#: resynchronised every second at 10 ppb must be below this (measured 0.68 here). [-]
CLOCK_GAIN = 0.85

NODES = np.array(
    [[0.0, 0, 2], [300, 0, 1], [150, 260, 3], [-150, 260, 0], [-300, 0, 4], [-150, -260, 2],
     [150, -260, 5]]
)  # fmt: skip
STD = np.array([0.5, 0.6, 0.4, 0.7, 0.5, 0.8, 0.6])  # per-node ranging std [m]
NUMPY = EkfParams(backend="numpy", clock_states=True)


def test_clock_prior_matches_the_clock_simulator():
    """Moments of (c theta, c alpha) a time tau after a sync, from the simulator's draws."""
    clock = ClockParams(sync_interval=1.0, frequency_error_std=2e-8, frequency_noise_psd=1e-19)
    sync_std = 1e-9
    proc = ClockProcess(20_000, 1, clock, sync_std)
    rng = np.random.default_rng(0)
    proc.step(rng, 0.0)
    theta = proc.step(rng, 0.999)[:, 0]  # every trial has had a sync in (0, 0.999]
    tau = proc.elapsed(0.999)
    keep = tau > 0.5
    b, r = SPEED_OF_LIGHT * theta[keep], SPEED_OF_LIGHT * proc.alpha[keep, 0]
    t = tau[keep]
    vb, cbr, vr = clock_prior(clock, sync_std, t)
    # Normalised by the prior: b / sqrt(var_b) has unit variance, the correlation matches.
    assert np.var(b / np.sqrt(vb)) == pytest.approx(1.0, rel=MC_REL)
    assert np.var(r / np.sqrt(vr)) == pytest.approx(1.0, rel=MC_REL)
    corr = np.mean(b * r / np.sqrt(vb * vr))
    assert corr == pytest.approx(np.mean(cbr / np.sqrt(vb * vr)), rel=MC_REL)
    np.testing.assert_allclose(vb, (SPEED_OF_LIGHT * offset_std(clock, sync_std, t)) ** 2)


def test_predict_moves_each_offset_by_its_drift():
    clock = ClockParams(frequency_error_std=1e-8, frequency_noise_psd=1e-20)
    f = ClockTdoaEkf.from_position(np.zeros((1, 3)), 2.0, NUMPY, 2, clock, 1e-9, [0.3])
    f.x[0, 6:] = [1.0, -2.0, 0.5, 0.25]  # b1, b2 [m], their rates [m/s]
    p0 = f.P[0].copy()
    dt = 0.2
    f.predict(dt)
    np.testing.assert_allclose(f.x[0, 6:], [1.1, -1.95, 0.5, 0.25], atol=TOL)
    # b1's 2 x 2 block: F P F^T + diag(c^2 q_theta dt, 0), written out
    vb, cbr, vr = p0[6, 6], p0[6, 8], p0[8, 8]
    qb = SPEED_OF_LIGHT**2 * clock.frequency_noise_psd * dt
    assert f.P[0, 6, 6] == pytest.approx(vb + 2 * dt * cbr + dt**2 * vr + qb, rel=TOL)
    assert f.P[0, 6, 8] == pytest.approx(cbr + dt * vr, rel=TOL)
    assert f.P[0, 8, 8] == pytest.approx(vr, rel=TOL)
    assert f.P[0, 6, 7] == 0.0  # nodes stay uncorrelated until a measurement ties them


def _h(x, anchors, ids):
    """Range differences with the clock states, for one trial, loop by loop."""
    r = [np.linalg.norm(x[:3] - a) + x[6 + i] for a, i in zip(anchors, ids, strict=True)]
    return np.array([r[n] - r[0] for n in range(1, len(anchors))])


def test_tdoa_update_equals_the_textbook_formulas():
    """Random trials, random node ids and masks, against the dense EKF update with a
    central finite-difference Jacobian."""
    rng = np.random.default_rng(3)
    m, n_t = 9, 25
    d = 6 + 2 * m
    ids = np.stack([rng.permutation(m)[: len(NODES)] for _ in range(n_t)])
    x = np.zeros((n_t, d))
    x[:, :3] = np.c_[rng.uniform(-60, 60, (n_t, 2)), rng.uniform(20, 60, n_t)]
    x[:, 3:] = rng.normal(0.0, 1.0, (n_t, d - 3))
    lo = rng.normal(0.0, 0.5, (n_t, d, d))
    p = lo @ lo.transpose(0, 2, 1) + np.eye(d)
    mask = rng.random((n_t, len(NODES))) < 0.8
    mask[:, 0] = True
    mask[0, 1:] = False  # nothing to update with
    a = np.broadcast_to(NODES, (n_t, *NODES.shape))
    z = np.stack([_h(x[t], NODES, ids[t]) for t in range(n_t)]) + rng.normal(0, 0.5, (n_t, 6))
    f = ClockTdoaEkf(x, p, EkfParams(gate_probability=None, backend="numpy", clock_states=True),
                     ClockParams(), 1e-9)  # fmt: skip
    acc, nis = f.update_tdoa(a, z, np.broadcast_to(STD, (n_t, 7)), mask, ids)
    assert not acc[0] and np.isnan(nis[0])
    for t in range(1, n_t):
        use = np.flatnonzero(mask[t])
        an, idt, sd = NODES[use], ids[t][use], STD[use]
        h = np.zeros((len(use) - 1, d))
        for j in range(d):
            e = np.zeros(d)
            e[j] = 1e-5
            h[:, j] = (_h(x[t] + e, an, idt) - _h(x[t] - e, an, idt)) / 2e-5
        r = np.diag(sd[1:] ** 2) + sd[0] ** 2
        y = z[t][use[1:] - 1] - _h(x[t], an, idt)
        s = h @ p[t] @ h.T + r
        k = p[t] @ h.T @ np.linalg.inv(s)
        ikh = np.eye(d) - k @ h
        assert acc[t]
        np.testing.assert_allclose(f.x[t], x[t] + k @ y, atol=TOL_FD)
        np.testing.assert_allclose(f.P[t], ikh @ p[t] @ ikh.T + k @ r @ k.T, atol=TOL_FD)
        assert nis[t] == pytest.approx(y @ np.linalg.solve(s, y), rel=TOL_FD)


@pytest.mark.parametrize("sync_std", [0.0, 1e-9])
def test_where_clocks_carry_nothing_over_it_is_the_plain_filter(sync_std):
    """Exact clocks (no sync error, no drift): the clock states stay zero and certain.
    Synchronised at every epoch (sync error only, drawn afresh): the clock states are
    their prior at every update, which is the plain filter weighting with the ranging std
    and the sync std in quadrature. Epoch by epoch the same estimates."""
    rng = np.random.default_rng(4)
    n_t = 12
    clock = ClockParams(frequency_error_std=0.0)
    start = np.c_[rng.uniform(-50, 50, (n_t, 2)), np.full(n_t, 30.0)]
    plain = TdoaEkf.from_position(start, 3.0, EkfParams(backend="numpy"))
    withc = ClockTdoaEkf.from_position(start, 3.0, NUMPY, 7, clock, sync_std, np.zeros(n_t))
    total = np.sqrt(STD**2 + (SPEED_OF_LIGHT * sync_std) ** 2)
    truth = start.copy()
    vel = np.c_[rng.normal(0, 5, (n_t, 2)), np.zeros(n_t)]
    ids = np.broadcast_to(np.arange(7), (n_t, 7))
    a = np.broadcast_to(NODES, (n_t, 7, 3))
    for _ in range(20):
        truth = truth + 0.1 * vel
        rng_ = np.linalg.norm(truth[:, None] - NODES, axis=2) + STD * rng.normal(size=(n_t, 7))
        rd = rng_[:, 1:] - rng_[:, :1]
        mask = rng.random((n_t, 7)) < 0.85
        mask[:, 0] = True
        alt = truth[:, 2] + rng.normal(size=n_t)
        std = np.broadcast_to(STD, (n_t, 7))
        std_p = np.broadcast_to(total, (n_t, 7))
        out_p = plain.step(0.1, a, rd, std_p, mask, alt, 1.0, truth, 3.0)
        out_c = withc.step(0.1, a, rd, std, mask, alt, 1.0, truth, 3.0, ids, np.zeros(n_t))
        np.testing.assert_allclose(withc.x[:, :6], plain.x, atol=TOL)
        np.testing.assert_allclose(withc.P[:, :6, :6], plain.P, atol=TOL)
        np.testing.assert_array_equal(out_c[0], out_p[0])
        np.testing.assert_allclose(out_c[1], out_p[1], rtol=1e-7)
    if sync_std == 0.0:
        assert not np.any(withc.x[:, 6:]) and not np.any(withc.P[:, 6:, 6:])


def _line(n_t, duration):
    traj = make_trajectory(
        "line", None, n_t, rate=10, duration=duration, start=[-40.0, 5.0], heading=0.0,
        speed=10.0, height=30.0,
    )  # fmt: skip
    nodes = deployment.draw_nodes(np.random.default_rng(3), deployment.hex_grid(60.0, 3), n_t)
    return nodes, traj


def test_it_tracks_a_drifting_network():
    """Resynchronised every second at 10 ppb (about 3 m of range drift within an
    interval): with the offsets and drifts as states the tracked RMSE is clearly below
    the clock-aware weights' alone, and far below the filter that knows neither."""
    nodes, traj = _line(20, 4.0)
    clock = ClockParams(sync_interval=1.0, frequency_error_std=1e-8)
    key = ("alg1", "gauss_newton", "rssi")
    rmse = {}
    for aware in (False, True):
        sc = FlightScenario(spacing=60.0, h_nominal=30.0, clock=clock, clock_aware=aware)
        trackers = {"ekf": EkfParams(), "ekf_clock": NUMPY}
        res = simulate_flight(np.random.default_rng(5), nodes, traj, sc, trackers=trackers)
        after = res.times >= 2.0
        for name in trackers:
            e = res.errors(key, name)[0][:, after]
            rmse[(aware, name)] = float(np.sqrt(np.nanmean(e**2)))
    assert rmse[(True, "ekf_clock")] < CLOCK_GAIN * rmse[(True, "ekf")], rmse
    assert rmse[(False, "ekf_clock")] < 0.5 * rmse[(False, "ekf")], rmse


@pytest.mark.parametrize("aware", [False, True])
def test_compiled_kernel_equals_the_numpy_reference_in_a_flight(aware):
    """A drifting network with a tight gate (probability 0.6): updates refused, manoeuvre
    retries, tracks reset; the compiled kernel and the numpy filter give the same
    estimates to rounding and take the same decisions."""
    nodes, traj = _line(12, 3.0)
    sc = FlightScenario(
        spacing=60.0, h_nominal=30.0, clock_aware=aware,
        clock=ClockParams(sync_interval=1.0, frequency_error_std=1e-8, frequency_noise_psd=1e-20),
    )  # fmt: skip
    trackers = {
        b: EkfParams(clock_states=True, backend=b, reset_after=2, gate_probability=0.6)
        for b in ("numba", "numpy")
    }
    res = simulate_flight(np.random.default_rng(5), nodes, traj, sc, trackers=trackers)
    tb = res.tracks[("alg1", "gauss_newton", "rssi")]
    assert tb.resets["numpy"].sum() > 0 and not tb.tdoa_accepted["numpy"][:, 1:].all()
    for flags in (tb.tdoa_accepted, tb.resets):
        np.testing.assert_array_equal(flags["numba"], flags["numpy"])
    np.testing.assert_allclose(tb.tracked["numba"], tb.tracked["numpy"], atol=TOL_BACKENDS)
    np.testing.assert_allclose(tb.nis["numba"], tb.nis["numpy"], rtol=TOL_BACKENDS)


def test_errors_and_the_tracker_option():
    with pytest.raises(ValueError, match="clock_states"):
        EkfParams(clock_states=1, backend="numpy")
    core = TrackerConfig.model_validate(
        {"name": "ekf_clock", "kind": "ekf", "clock_states": True}
    ).to_core()
    assert core.clock_states and core.backend == "numba"
    f = ClockTdoaEkf.from_position(np.zeros((1, 3)), 2.0, NUMPY, 3, ClockParams(), 1e-9, [0.0])
    with pytest.raises(ValueError, match="node_ids"):
        f.update_tdoa(NODES[None, :3], np.zeros((1, 2)), STD[None, :3], None, [[0, 1, 3]])
    fc = ClockTdoaEkf.from_position(
        np.zeros((1, 3)), 2.0, EkfParams(clock_states=True), 3, ClockParams(), 1e-9, [0.0]
    )
    with pytest.raises(ValueError, match="node_ids"):
        fc.step(0.1, NODES[None, :3], np.zeros((1, 2)), STD[None, :3], None, 30.0, 1.0,
                np.zeros((1, 3)), 2.0, [[0, 1, 3]], [0.05])  # fmt: skip
    with pytest.raises(ValueError, match="6 \\+ 2M"):
        ClockTdoaEkf(np.zeros((1, 7)), np.zeros((1, 7, 7)), NUMPY, ClockParams(), 1e-9)
