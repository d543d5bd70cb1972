"""Tests of hexloc.link: link budget, LOS draws, shadowing, Rician taps, RSSI ranging."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.stats import kstest

from hexloc import channel, link
from hexloc import deployment as dep
from hexloc.link import LinkParams

KS_ALPHA = 1e-3  # significance of the KS tests (fixed seeds: deterministic outcome)
Z_MAX = 4.0  # |z| bound of the binomial / mean z-tests (two-sided p ~ 6e-5 per test)
# Ranging against the nominal mean model through the default eta_bar table: the table's
# eta error is <= ~1e-5 (channel docs), i.e. <= 1e-5 * 10 * log10(d3d) <= 5e-4 dB of path
# loss; the model's slope is >= 10 eta / ln 10 > 9 dB per unit of ln d3d, so the relative
# distance error is <= ~5e-5. 2e-4 leaves a factor of 4.
RANGING_RTOL_TABLE = 2e-4
RANGING_RTOL_EXACT = 1e-8  # with the exact eta the root finder's own tolerance (~1e-9) rules


def _exact_eta(mode="paper"):
    def table(d2d, h):
        return channel.path_loss_exponent(np.minimum(d2d, 4000.0), h, mode=mode)

    return table


def _ring(d2d, n, z=0.0):
    """``n`` nodes at horizontal distance ``d2d`` around the origin, height ``z``."""
    a = np.arange(n) * 2 * np.pi / n
    return np.stack([d2d * np.cos(a), d2d * np.sin(a), np.full(n, z)], axis=1)


# ---------------------------------------------------------------------------------------
# LinkParams
# ---------------------------------------------------------------------------------------


def test_link_params_defaults_and_duration():
    p = LinkParams()
    assert (p.fc, p.tx_power_dbm, p.noise_floor_dbm, p.bandwidth) == (3.5e9, 15.0, -91.0, 10e6)
    assert p.signal_duration is None and p.duration == pytest.approx(1e-7)
    assert p.rician_k_range == (0.1, 3.0) and p.n_paths == 4
    assert p.max_excess_delay == 200e-9 and p.shadowing is True
    assert LinkParams(signal_duration=66.7e-6).duration == 66.7e-6
    assert LinkParams(rician_k_range=[1, 2]).rician_k_range == (1.0, 2.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.fc = 2e9


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"fc": 0.1e9}, "fc"),
        ({"fc": float("nan")}, "fc"),
        ({"tx_power_dbm": float("inf")}, "tx_power_dbm"),
        ({"noise_floor_dbm": "x"}, "noise_floor_dbm"),
        ({"bandwidth": 0.0}, "bandwidth"),
        ({"bandwidth": -1e6}, "bandwidth"),
        ({"signal_duration": 0.0}, "signal_duration"),
        ({"rician_k_range": (3.0, 0.1)}, "rician_k_range"),
        ({"rician_k_range": (0.0, 1.0)}, "rician_k_range"),
        ({"rician_k_range": (1.0,)}, "rician_k_range"),
        ({"n_paths": 0}, "n_paths"),
        ({"n_paths": 2.5}, "n_paths"),
        ({"max_excess_delay": 0.0}, "max_excess_delay"),
        ({"shadowing": "yes"}, "shadowing"),
    ],
)
def test_link_params_validation(kwargs, field):
    with pytest.raises(ValueError, match=f"LinkParams.{field} ") as e:
        LinkParams(**kwargs)
    assert "\n" not in str(e.value)


# Every limit of LinkParams, at and just beyond each documented edge (and NaN/inf).
_LINK_EDGES = [
    ("fc", 0.5e9, 100e9),
    ("tx_power_dbm", -200.0, 200.0),
    ("noise_floor_dbm", -200.0, 200.0),
    ("bandwidth", 1e3, 1e10),
    ("max_excess_delay", None, 1e-4),
    ("signal_duration", None, 1.0),
]


@pytest.mark.parametrize(("name", "lo", "hi"), _LINK_EDGES)
def test_link_params_limits_are_inclusive_edges(name, lo, hi):
    for edge in (lo, hi):
        if edge is not None:
            assert getattr(LinkParams(**{name: edge}), name) == edge
            with pytest.raises(ValueError, match=f"LinkParams.{name} = .* is outside"):
                step = 1e-6 * abs(edge)
                LinkParams(**{name: edge - step if edge == lo else edge + step})
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(ValueError, match=f"LinkParams.{name} = (nan|inf|-inf) must be finite"):
            LinkParams(**{name: bad})


def test_link_params_open_lower_edges_and_pairs():
    with pytest.raises(ValueError, match="max_excess_delay = 0 s is outside"):
        LinkParams(max_excess_delay=0.0)
    assert LinkParams(n_paths=64).n_paths == 64
    with pytest.raises(ValueError, match="n_paths = 65 is outside"):
        LinkParams(n_paths=65)
    assert LinkParams(rician_k_range=(2.0, 2.0)).rician_k_range == (2.0, 2.0)
    with pytest.raises(ValueError, match="rician_k_range = inf must be finite"):
        LinkParams(rician_k_range=(0.1, math.inf))
    assert isinstance(LinkParams(fc=np.float32(3.5e9)).fc, float)


def test_link_params_limits_are_machine_readable():
    from hexloc._validate import field_limits

    lim = field_limits(LinkParams)
    assert lim["bandwidth"] == {"ge": 1e3, "le": 1e10, "unit": "Hz"}
    assert lim["tx_power_dbm"]["unit"] == "dBm"
    assert lim["signal_duration"]["optional"] is True
    assert lim["rician_k_range"]["pair"] is True and lim["rician_k_range"]["gt"] == 0.0
    assert lim["n_paths"]["integer"] is True
    # the paper's values are inside every limit
    LinkParams(fc=3.5e9, tx_power_dbm=15.0, noise_floor_dbm=-91.0, bandwidth=10e6)


# ---------------------------------------------------------------------------------------
# draw_links: geometry and link budget
# ---------------------------------------------------------------------------------------


def test_rssi_by_hand_los_and_nlos():
    """LOS / NLOS at h = 30 m, d3d = 100 m, fc = 3.5 GHz, from TR 36.777 Table B-2."""
    h, d3d = 30.0, 100.0
    d2d = math.sqrt(d3d**2 - h**2)
    nodes = np.array([[d2d, 0.0, 0.0]])
    uav = np.array([[0.0, 0.0, h]])
    lf = math.log10(3.5)
    fspl = 32.45 + 20 * lf + 20 * math.log10(d3d)  # 83.331 dB
    pl_los = max(fspl, 30.9 + (22.25 - 0.5 * math.log10(h)) * math.log10(d3d) + 20 * lf)
    pl_nlos = max(pl_los, 32.4 + (43.2 - 7.6 * math.log10(h)) * math.log10(d3d) + 20 * lf)
    assert pl_los == pytest.approx(84.8043, abs=1e-4)  # worked by hand
    assert pl_nlos == pytest.approx(107.2291, abs=1e-4)
    params = LinkParams(shadowing=False)
    rng = np.random.default_rng(0)
    for delta, pl in ((1.0, pl_los), (-1.0, pl_nlos)):  # force the state
        lk = link.draw_links(rng, nodes[None], uav, params, delta_los=delta)
        assert lk.los[0, 0] == (delta > 0)
        assert lk.d2d[0, 0] == pytest.approx(d2d) and lk.d3d[0, 0] == pytest.approx(d3d)
        assert lk.path_loss_db[0, 0] == pytest.approx(pl, abs=1e-9)
        assert lk.rssi_dbm[0, 0] == pytest.approx(15.0 - pl, abs=1e-9)
        assert lk.snr_db[0, 0] == pytest.approx(15.0 - pl + 91.0, abs=1e-9)
        assert lk.ebno[0, 0] == pytest.approx(10 ** ((106.0 - pl) / 10), rel=1e-12)
    assert 15.0 - pl_los == pytest.approx(-69.8043, abs=1e-4)
    # longer reference signal: E/N0 = SNR * beta * T_s
    lk = link.draw_links(
        rng, nodes, uav, LinkParams(shadowing=False, signal_duration=66.7e-6), delta_los=1.0
    )
    assert lk.ebno[0, 0] == pytest.approx(10 ** ((106.0 - pl_los) / 10) * 10e6 * 66.7e-6)


def test_node_heights_enter_via_d3d_only():
    uav = np.array([[0.0, 0.0, 30.0]])
    nodes = np.array([[[40.0, 0.0, 5.0], [40.0, 0.0, 0.0]]])
    lk = link.draw_links(np.random.default_rng(1), nodes, uav, LinkParams(shadowing=False))
    np.testing.assert_allclose(lk.d3d[0], [math.hypot(40, 25), 50.0])
    np.testing.assert_array_equal(lk.d2d[0], [40.0, 40.0])
    np.testing.assert_array_equal(lk.p_los[0, 0], lk.p_los[0, 1])  # P_LOS(d2d, h_UAV)


def test_shapes_broadcast_and_reproducibility():
    grid = dep.hex_grid(60.0, 4)
    rng = np.random.default_rng(3)
    nodes = dep.draw_nodes(rng, grid, 1)[0]  # (M, 3) shared by all trials
    uav = dep.draw_uav(rng, 50, 60.0, 25.0)
    a = link.draw_links(np.random.default_rng(9), nodes, uav)
    b = link.draw_links(np.random.default_rng(9), np.broadcast_to(nodes, (50, 61, 3)), uav)
    for f in dataclasses.fields(link.Links):
        x, y = getattr(a, f.name), getattr(b, f.name)
        np.testing.assert_array_equal(x, y)
        want = (50, 61, 4) if f.name.startswith("tap_") else (50, 61)
        assert x.shape == want, f.name
    assert a.shape == (50, 61)
    assert a.los.dtype == bool and a.tap_gains.dtype == np.complex128
    np.testing.assert_allclose(a.rssi_dbm, 15.0 - a.path_loss_db - a.shadowing_db)
    np.testing.assert_allclose(a.snr_db, a.rssi_dbm + 91.0)


@pytest.mark.parametrize(
    ("nodes", "uav", "match"),
    [
        (np.zeros((2, 5, 3)), np.zeros((3, 3)), "trials"),
        (np.zeros((2, 5, 2)), np.zeros((2, 3)), "nodes"),
        (np.ones((2, 5, 3)), np.zeros((2, 2)), "uav"),
        (np.full((1, 5, 3), np.nan), np.zeros((1, 3)), "finite"),
        (np.array([[[0.0, 0.0, 30.0]]]), np.array([[0.0, 0.0, 30.0]]), "coincides"),
        (np.array([[[50.0, 0.0, 0.0]]]), np.array([[0.0, 0.0, 10.0]]), "h = 10 m"),
        (np.array([[[5000.0, 0.0, 0.0]]]), np.array([[0.0, 0.0, 30.0]]), "d2d = 5000"),
    ],
)
def test_draw_links_bad_input(nodes, uav, match):
    with pytest.raises(ValueError, match=match) as e:
        link.draw_links(np.random.default_rng(0), nodes, uav)
    assert "\n" not in str(e.value)


def test_three_gpp_mode_below_aerial_range():
    nodes = _ring(50.0, 6)[None]
    uav = np.array([[0.0, 0.0, 10.0]])
    lk = link.draw_links(np.random.default_rng(0), nodes, uav, mode="3gpp")
    assert np.all(np.isfinite(lk.rssi_dbm))


# ---------------------------------------------------------------------------------------
# draw_links: LOS state and shadowing statistics
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("h", [20.0, 30.0, 100.0])
@pytest.mark.slow
def test_los_fraction_matches_probability(h):
    d2d = np.array([10.0, 60.0, 150.0, 400.0, 1500.0])
    nodes = np.concatenate([_ring(d, 4) for d in d2d])  # 20 nodes, 4 per distance
    t = 20000
    uav = np.tile([0.0, 0.0, h], (t, 1))
    lk = link.draw_links(np.random.default_rng(int(h)), nodes, uav)
    p = channel.los_probability(d2d, h)
    np.testing.assert_allclose(lk.p_los[0], np.repeat(p, 4))
    n = 4 * t
    k = lk.los.reshape(t, 5, 4).sum(axis=(0, 2))
    for ki, pi in zip(k, p, strict=True):
        if pi in (0.0, 1.0):
            assert ki == n * pi
        else:
            assert abs(ki - n * pi) / math.sqrt(n * pi * (1 - pi)) < Z_MAX


@pytest.mark.slow
def test_delta_los_shifts_and_clips():
    h, t = 30.0, 20000
    nodes = np.concatenate([_ring(d, 4) for d in (10.0, 150.0, 600.0)])
    uav = np.tile([0.0, 0.0, h], (t, 1))
    p0 = channel.los_probability(np.array([10.0, 150.0, 600.0]), h)
    for delta in (-0.4, -0.1, 0.1):
        lk = link.draw_links(np.random.default_rng(5), nodes, uav, delta_los=delta)
        p = np.clip(p0 + delta, 0.0, 1.0)
        np.testing.assert_allclose(lk.p_los[0], np.repeat(p, 4))
        k = lk.los.reshape(t, 3, 4).sum(axis=(0, 2))
        for ki, pi in zip(k, p, strict=True):
            n = 4 * t
            if pi in (0.0, 1.0):
                assert ki == n * pi
            else:
                assert abs(ki - n * pi) / math.sqrt(n * pi * (1 - pi)) < Z_MAX
    assert link.draw_links(np.random.default_rng(0), nodes, uav[:10], delta_los=1.0).los.all()
    assert not link.draw_links(np.random.default_rng(0), nodes, uav[:10], delta_los=-1.0).los.any()


@pytest.mark.parametrize("h", [20.0, 60.0, 200.0])
def test_shadowing_std_per_state(h):
    t = 5000
    nodes = _ring(200.0 if h < 100 else 800.0, 20)  # P_LOS between 0.3 and 0.7
    uav = np.tile([0.0, 0.0, h], (t, 1))
    lk = link.draw_links(np.random.default_rng(17), nodes, uav)
    for state in (True, False):
        x = lk.shadowing_db[lk.los == state]
        n = x.size
        assert n > 5000
        sigma = max(5 * math.exp(-0.01 * h), 2.0) if state else 8.0  # TR 36.777 Table B-3
        # mean: z-test; variance: s^2/sigma^2 has std sqrt(2/(n-1)) for Gaussian samples
        # (chi-square with n-1 degrees of freedom), so Z_MAX of those bounds the ratio.
        assert abs(x.mean()) / (sigma / math.sqrt(n)) < Z_MAX
        assert abs(x.var(ddof=1) / sigma**2 - 1) < Z_MAX * math.sqrt(2 / (n - 1))
        assert kstest(x / sigma, "norm").pvalue > KS_ALPHA
    np.testing.assert_allclose(lk.rssi_dbm, 15.0 - lk.path_loss_db - lk.shadowing_db)


def test_shadowing_off_is_zero():
    nodes = _ring(200.0, 10)
    uav = np.tile([0.0, 0.0, 40.0], (100, 1))
    lk = link.draw_links(np.random.default_rng(2), nodes, uav, LinkParams(shadowing=False))
    np.testing.assert_array_equal(lk.shadowing_db, 0.0)
    np.testing.assert_array_equal(lk.rssi_dbm, 15.0 - lk.path_loss_db)


# ---------------------------------------------------------------------------------------
# draw_links: Rician taps
# ---------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def many_links():
    rng = np.random.default_rng(2718)
    t = 4000
    nodes = dep.draw_nodes(rng, dep.hex_grid(90.0, 3), t)
    uav = dep.draw_uav(rng, t, 90.0, 30.0)
    return link.draw_links(rng, nodes, uav)


def test_rician_k_uniform_in_range(many_links):
    k = many_links.rician_k
    assert np.all((k >= 0.1) & (k <= 3.0))
    assert kstest(k.ravel()[:50000], "uniform", args=(0.1, 2.9)).pvalue > KS_ALPHA


def test_tap_power_split(many_links):
    k = many_links.rician_k
    g2 = np.abs(many_links.tap_gains) ** 2
    p = g2.shape[-1]
    np.testing.assert_allclose(g2[..., 0], k / (k + 1), rtol=1e-12)  # exact per link
    # diffuse taps: each |g_p|^2 (K+1)(P-1) is Exp(1); their sum (K+1) sum_p |g_p|^2 is
    # Gamma(P-1, 1/(P-1)) with mean 1 and variance 1/(P-1).
    diffuse = g2[..., 1:].sum(axis=-1) * (k + 1)
    n = diffuse.size
    assert abs(diffuse.mean() - 1) / math.sqrt(1 / (p - 1) / n) < Z_MAX
    per_tap = g2[..., 1:] * ((k + 1) * (p - 1))[..., None]
    for j in range(p - 1):
        assert abs(per_tap[..., j].mean() - 1) / math.sqrt(1 / n) < Z_MAX
    total = g2.sum(axis=-1)  # E sum |g|^2 = 1; var <= 1/((1 + k_lo)^2 (P - 1))
    assert abs(total.mean() - 1) / math.sqrt(1 / (1.1**2 * 3) / n) < Z_MAX
    phase = np.angle(many_links.tap_gains[..., 0]).ravel()[:50000]
    assert kstest(phase, "uniform", args=(-np.pi, 2 * np.pi)).pvalue > KS_ALPHA


def test_tap_delays(many_links):
    tau = many_links.tap_delays
    np.testing.assert_array_equal(tau[..., 0], 0.0)
    assert np.all((tau[..., 1:] > 0) & (tau[..., 1:] <= 200e-9))
    assert np.all(np.diff(tau, axis=-1) >= 0)
    # sorting permutes i.i.d. draws, so the pooled excess delays stay U(0, tau_max]
    pooled = tau[..., 1:].ravel()[:60000]
    assert kstest(pooled, "uniform", args=(0.0, 200e-9)).pvalue > KS_ALPHA


def test_single_path_is_flat_rician():
    nodes = _ring(100.0, 50)
    uav = np.tile([0.0, 0.0, 30.0], (2000, 1))
    lk = link.draw_links(np.random.default_rng(4), nodes, uav, LinkParams(n_paths=1))
    assert lk.tap_gains.shape == (2000, 50, 1)
    np.testing.assert_array_equal(lk.tap_delays, 0.0)
    g2 = np.abs(lk.tap_gains[..., 0]) ** 2
    # |g|^2 of a Rician tap has mean 1 and variance (2K + 1)/(K + 1)^2 <= 1.05 on [0.1, 3]
    assert abs(g2.mean() - 1) / math.sqrt(1.05 / g2.size) < Z_MAX


# ---------------------------------------------------------------------------------------
# RSSI ranging
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("mode", ["paper", "3gpp"])
def test_mean_model_monotone(mode):
    lo, _ = channel.height_range(mode)
    d = np.geomspace(1.0, 1e5, 20001)
    for h in (lo, 21.0, 22.5, 23.0, 30.0, 34.2, 60.0, 120.0, 300.0):
        if h < lo:
            continue
        pl = link.mean_path_loss_model_db(d[d >= h], h, mode=mode)
        assert np.all(np.diff(pl) > 0), h
        pl = link.mean_path_loss_model_db(d[d >= h], h, table=_exact_eta(mode), mode=mode)
        assert np.all(np.diff(pl) > 0), h


@pytest.mark.parametrize("mode", ["paper", "3gpp"])
def test_ranging_recovers_nominal_mean_model(mode):
    rng = np.random.default_rng(99)
    t, m = 200, 40
    lo = channel.height_range(mode)[0]
    h = rng.uniform(lo, 120.0, t)
    d2d = np.exp(rng.uniform(np.log(0.5), np.log(3900.0), (t, m)))
    d3d = np.hypot(d2d, h[:, None])
    pl = channel.mean_path_loss_db(d2d, d3d, h[:, None], 3.5e9, mode=mode)
    rssi = 15.0 - pl
    d_exact = link.rssi_ranging(rssi, h, table=_exact_eta(mode), mode=mode)
    np.testing.assert_allclose(d_exact, d3d, rtol=RANGING_RTOL_EXACT)
    d_table = link.rssi_ranging(rssi, h, mode=mode)  # the UAV's table
    np.testing.assert_allclose(d_table, d3d, rtol=RANGING_RTOL_TABLE)


def test_ranging_of_drawn_links_without_shadowing_brackets_truth():
    """LOS links look nearer than the mean model says, NLOS links farther."""
    rng = np.random.default_rng(5)
    t = 300
    nodes = np.concatenate([_ring(d, 6) for d in (60.0, 150.0, 400.0, 1000.0)])
    uav = np.tile([0.0, 0.0, 30.0], (t, 1))
    lk = link.draw_links(rng, nodes, uav, LinkParams(shadowing=False))
    d = link.rssi_ranging(lk.rssi_dbm, uav[:, 2])
    assert np.all(d[lk.los] < lk.d3d[lk.los])
    assert np.all(d[~lk.los] > lk.d3d[~lk.los])


def test_deep_nlos_ranges_long():
    h = np.array([20.0, 30.0, 60.0, 120.0])
    d2d = np.array([30.0, 100.0, 300.0, 1000.0])
    hh, dd = np.meshgrid(h, d2d, indexing="ij")
    d3d = np.hypot(dd, hh)
    pl = channel.path_loss_db(dd, d3d, hh, 3.5e9, los=False)
    shadow = 3 * channel.shadow_fading_std_db(hh, los=False)  # +3 sigma = 24 dB
    d = link.rssi_ranging(15.0 - pl - shadow, h)
    assert np.all(d > d3d)
    assert np.all(d > 1.5 * d3d)  # 24 dB at slope <= 43.2 dB/decade is > 10^0.55


def test_ranging_is_monotone_in_rssi():
    rssi = np.linspace(-40.0, -160.0, 3001)
    for h in (20.0, 30.0, 100.0):
        d = link.rssi_ranging(rssi, h)
        assert np.all(np.diff(d) >= 0)
        assert d[0] == pytest.approx(h, rel=1e-9)  # stronger than at d3d = h: clipped to h
        assert np.all(d >= h * (1 - 1e-12))


def test_ranging_out_of_model_range():
    d = link.rssi_ranging(np.array([[10.0, -400.0]]), np.array([30.0]))
    assert d[0, 0] == pytest.approx(30.0)
    assert d[0, 1] == pytest.approx(link.RANGING_MAX_DISTANCE)
    # between 4000 m horizontal and the search bound: eta and A held at 4000 m
    d3d = 8000.0
    pl = link.mean_path_loss_model_db(d3d, 30.0)
    eta = channel.path_loss_exponent(4000.0, 30.0)
    a = channel.mean_path_loss_constant_db(4000.0, 30.0, 3.5e9)
    assert pl == pytest.approx(a + 10 * eta * math.log10(d3d), rel=1e-6)
    assert link.rssi_ranging(15.0 - pl, 30.0) == pytest.approx(d3d, rel=RANGING_RTOL_TABLE)


def test_ranging_broadcasting():
    rng = np.random.default_rng(8)
    rssi = rng.uniform(-120.0, -60.0, (5, 7))
    h = np.array([20.0, 25.0, 30.0, 60.0, 120.0])
    d = link.rssi_ranging(rssi, h)  # (T,) applied per row
    assert d.shape == (5, 7)
    for i in range(5):
        np.testing.assert_allclose(d[i], link.rssi_ranging(rssi[i], h[i]), rtol=1e-8)
    np.testing.assert_allclose(link.rssi_ranging(rssi, h[:, None]), d, rtol=1e-8)
    full = link.rssi_ranging(rssi, np.broadcast_to(h[:, None], (5, 7)).copy())
    np.testing.assert_allclose(full, d, rtol=1e-8)
    assert link.rssi_ranging(-80.0, 30.0).shape == ()
    # a 1-D rssi with a same-length h pairs elementwise
    np.testing.assert_allclose(
        link.rssi_ranging(rssi[:, 0], h), [link.rssi_ranging(rssi[i, 0], h[i]) for i in range(5)]
    )
    with pytest.raises(ValueError, match="broadcast"):
        link.rssi_ranging(rssi, np.full(4, 30.0))


def test_ranging_clamps_noisy_heights_for_lookups_only():
    rssi = np.array([-90.0, -100.0, -110.0])  # all above the model's value at d3d = h
    table = channel.eta_bar_table("paper")
    for h_meas, h_tab in ((19.2, 20.0), (305.0, 300.0)):
        d = link.rssi_ranging(rssi, h_meas)
        # The geometry uses the reading, the table and A its clamped value.
        d2d = np.sqrt(np.maximum(d**2 - h_meas**2, 0.0))
        pl = channel.mean_path_loss_constant_db(d2d, h_tab, 3.5e9) + 10 * table(
            d2d, h_tab
        ) * np.log10(d)
        np.testing.assert_allclose(pl, 15.0 - rssi, atol=1e-6)
        assert not np.array_equal(d, link.rssi_ranging(rssi, h_tab))
    for bad in (5.0, 400.0, float("nan")):
        with pytest.raises(ValueError, match="h_meas") as e:
            link.rssi_ranging(rssi, bad)
        assert "\n" not in str(e.value)
    with pytest.raises(ValueError, match="h_meas"):
        link.rssi_ranging(rssi, 18.0, h_tolerance=1.0)
    with pytest.raises(ValueError, match="h_tolerance"):
        link.rssi_ranging(rssi, 30.0, h_tolerance=-1.0)
    with pytest.raises(ValueError, match="rssi_dbm"):
        link.rssi_ranging(np.array([np.nan]), 30.0)
    with pytest.raises(ValueError, match="mode"):
        link.rssi_ranging(rssi, 30.0, mode="umi")


def test_ranging_uses_params_tx_power():
    d = link.rssi_ranging(-80.0, 30.0)
    d2 = link.rssi_ranging(-75.0, 30.0, LinkParams(tx_power_dbm=20.0))
    assert d2 == pytest.approx(d, rel=1e-9)


#: The root finder stops at a path-loss residual of 1e-8 dB or a bracket of 1e-9 in
#: ln(d3d) (at most ~40 dB per unit of ln d: 4e-8 dB); margin for rounding. [dB]
RANGING_RESIDUAL_DB = 1e-6


@pytest.mark.parametrize("mode", ["paper", "3gpp"])
def test_rssi_ranging_precomputed_heights_match_the_model_bit_for_bit(mode: str) -> None:
    """The default table takes a path that computes the height-only terms once; a table
    given as a plain callable takes mean_path_loss_model_db itself. Same bits."""
    rng = np.random.default_rng(11)
    lo, hi = channel.height_range(mode)
    rssi = rng.uniform(-140.0, -20.0, (40, 20))
    h = rng.uniform(lo - 5.0, hi + 5.0, 40)
    tab = channel.eta_bar_table(mode)
    fast = link.rssi_ranging(rssi, h, mode=mode)
    generic = link.rssi_ranging(rssi, h, mode=mode, table=lambda d, hh: tab(d, hh))
    assert fast.tobytes() == generic.tobytes()
    # and it is the root of the model (where the root is inside the search bounds)
    pl = link.mean_path_loss_model_db(fast, h[:, None], mode=mode)
    inside = (fast > 1.001 * np.maximum(h, 1.0)[:, None]) & (fast < 0.999e5)
    assert inside.sum() > 100
    assert np.max(np.abs(pl - (LinkParams().tx_power_dbm - rssi))[inside]) < RANGING_RESIDUAL_DB
