"""Tests of hexloc.selection: objective, Algorithm 1, selectors.

Reference values are re-derived here by hand (constant-eta tables make phi a polynomial) or
with plain-Python loops independent of the vectorised code; derivatives are checked against
central finite differences; the CRLB criterion against ``hexloc.bounds.tdoa_crlb``.
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate

from hexloc import channel, deployment
from hexloc import selection as sel

# Named tolerances
TOL_EXACT = 1e-12  # same arithmetic, different order
TOL_FD_REL = 1e-6  # central finite differences, relative
TOL_FACTOR_REL = 1e-6  # continuous F' vs T1*T2 (finite difference of a quadrature)
TOL_CRLB_REL = 1e-9  # Schur-complement FIM vs the Sherman-Morrison one of hexloc.bounds


def const_table(value):
    """A constant eta table (no ``mode``: heights are passed through unchanged)."""

    def table(d2d, h):
        return np.full(np.broadcast(np.asarray(d2d), np.asarray(h)).shape, float(value))

    return table


ETA4 = const_table(4.0)  # phi = d2d^2 + h^2, dphi/dd = 2 d2d


def rssi_from_d2d(d2d, h):
    return np.sqrt(np.asarray(d2d, dtype=float) ** 2 + h**2)


# ----------------------------------------------------------------------------------------
# phi and its derivatives
# ----------------------------------------------------------------------------------------


def test_phi_is_d3d_to_the_half_eta():
    d = np.array([0.0, 10.0, 50.0, 200.0, 1000.0])
    h = 30.0
    eta = channel.path_loss_exponent(d, h)
    ref = [math.sqrt(x * x + h * h) ** (e / 2) for x, e in zip(d, eta, strict=True)]
    np.testing.assert_allclose(sel.phi(d, h), ref, rtol=TOL_EXACT)
    np.testing.assert_allclose(sel.phi(d, h, eta=2.0), np.sqrt(d**2 + h**2), rtol=TOL_EXACT)


@pytest.mark.parametrize("h", [20.0, 25.0, 30.0, 60.0, 120.0])
def test_phi_derivatives_match_finite_differences(h):
    d1, _ = channel.d1_p1(h)
    # Area 2 only, away from the kink at d1 where the left/right derivatives differ.
    d = np.concatenate([np.linspace(float(d1) + 2.0, 600.0, 60), [1500.0, 3000.0]])
    step = 1e-3
    p1 = sel.phi_derivative(d, h)
    fd1 = (sel.phi(d + step, h) - sel.phi(d - step, h)) / (2 * step)
    np.testing.assert_allclose(p1, fd1, rtol=TOL_FD_REL)
    p2 = sel.phi_second_derivative(d, h)
    fd2 = (sel.phi_derivative(d + step, h) - sel.phi_derivative(d - step, h)) / (2 * step)
    np.testing.assert_allclose(p2, fd2, rtol=TOL_FD_REL, atol=TOL_FD_REL * np.abs(fd2).max())


def test_phi_derivatives_constant_eta_and_area1():
    h = 10.0
    d = np.array([0.0, 5.0, 10.0, 30.0])
    # eta = 4: phi = d^2 + h^2, phi' = 2d, phi'' = 2
    np.testing.assert_allclose(sel.phi_derivative(d, h, eta=4.0), 2 * d, atol=1e-12)
    np.testing.assert_allclose(sel.phi_second_derivative(d, h, eta=4.0), 2.0, rtol=1e-12)
    # Area 1 of the nominal model (d2d <= d1 = 18 m at h = 25 m): eta constant.
    h = 25.0
    d = np.array([2.0, 8.0, 15.0])
    eta_b = channel.path_loss_exponent(0.0, h)
    np.testing.assert_allclose(
        sel.phi_derivative(d, h), sel.phi_derivative(d, h, eta=eta_b), rtol=TOL_EXACT
    )


def paper_eq23_dphi(d, h):
    """The paper's printed bracket of eq:1stderiaN (its 2 d eta / s term)."""
    eta = channel.path_loss_exponent(d, h)
    de, _ = channel.path_loss_exponent_derivatives(d, h)
    s = d**2 + h**2
    return s ** (eta / 4) * (0.25 * de * np.log(s) + 2 * d * eta / s)


def paper_eq24_bracket(d, h):
    """The paper's printed first bracket of eq:2edderiaN."""
    eta = channel.path_loss_exponent(d, h)
    de, dde = channel.path_loss_exponent_derivatives(d, h)
    s = d**2 + h**2
    lg = np.log(s)
    return lg / 16 * (de**2 * lg - 0.25 * dde) + (d * eta * de * lg + 2 * eta + 2.5 * d * de) / s


def test_paper_printed_phi_derivatives_differ_from_the_true_ones():
    """Documents the slips the docstrings describe; the true forms are FD-checked above."""
    h = 25.0
    d = np.array([50.0, 100.0, 200.0])
    true1 = sel.phi_derivative(d, h)
    printed1 = paper_eq23_dphi(d, h)
    assert np.all(printed1 > 1.5 * true1)  # the 2 d eta / s term is 4x too large
    # Correcting exactly that term recovers the true derivative.
    eta = channel.path_loss_exponent(d, h)
    s = d**2 + h**2
    fixed = printed1 - s ** (eta / 4) * (2 * d * eta / s - 0.5 * d * eta / s)
    np.testing.assert_allclose(fixed, true1, rtol=TOL_EXACT)
    true2 = sel.phi_second_derivative(d, h) / sel.phi(d, h)
    assert np.all(np.abs(paper_eq24_bracket(d, h) - true2) > 0.5 * np.abs(true2))


# ----------------------------------------------------------------------------------------
# Discrete curves: d', Phi, F, T1, T2
# ----------------------------------------------------------------------------------------


def test_d2d_difference_schemes():
    d = np.array([[10.0, 40.0, 50.0, 90.0]])
    np.testing.assert_array_equal(sel.d2d_difference(d), [[30.0, 10.0, 40.0, 40.0]])
    np.testing.assert_array_equal(
        sel.d2d_difference(d, scheme="backward"), [[10.0, 30.0, 10.0, 40.0]]
    )
    np.testing.assert_array_equal(
        sel.d2d_difference(d, scheme="central"), [[30.0, 20.0, 25.0, 40.0]]
    )
    with pytest.raises(ValueError, match="scheme"):
        sel.d2d_difference(d, scheme="upwind")


def test_schemes_match_deployment_differences():
    rng = np.random.default_rng(7)
    d = np.sort(rng.uniform(0, 300, (5, 12)), axis=1)
    back, _ = deployment.d2d_differences(d)  # its default, used for the paper's figure
    np.testing.assert_allclose(sel.d2d_difference(d, scheme="backward"), back, rtol=TOL_EXACT)
    fwd, _ = deployment.d2d_differences(d, scheme="forward")
    np.testing.assert_allclose(sel.d2d_difference(d)[:, :-1], fwd, rtol=TOL_EXACT)


def test_phi_Phi_F_T1_T2_by_hand():
    p = np.array([2.0, 3.0, 7.0])
    pp = np.array([1.0, 2.0, 4.0])
    np.testing.assert_allclose(sel.Phi(p), [2.0, 5.0, 12.0])
    np.testing.assert_allclose(sel.F(p), [4.0, 25.0 / 8, 144.0 / 27])
    np.testing.assert_allclose(sel.T1(p), [4.0, 10.0 / 8, 24.0 / 27])
    # T2 = phi - 3/(2N) Phi + phi'/2
    np.testing.assert_allclose(sel.T2(p, pp), [2 - 3 + 0.5, 3 - 3.75 + 1, 7 - 6 + 2])


@pytest.mark.parametrize("h", [20.0, 30.0])
@pytest.mark.slow
def test_F_prime_factorises_as_T1_T2_in_continuous_N(h):
    """F'(N) = T1(N) T2(N), N continuous, with the paper's Phi'(N) = phi(N) + phi'(N)/2.

    d2d(x) = R sqrt(x / c) is the continuous hexagonal-lattice growth (x nodes in a disc);
    Phi(N) = int_1^N phi(x) dx + phi(N)/2 is the Euler-Maclaurin form whose derivative is
    exactly phi(N) + phi'(N)/2, with phi'(N) = dphi/dd2d * d2d'(N) from phi_derivative.
    With Phi'(N) = phi(N) instead (Phi = int phi), F' = T1 (T2 - phi'/2).
    """
    spacing, c = 90.0, 2 * math.pi / math.sqrt(3)

    def d_of(x):
        return spacing * np.sqrt(x / c)

    def dd_of(x):
        return spacing / (2 * np.sqrt(c * x))

    def phi_x(x):
        return float(sel.phi(d_of(x), h))

    def dphi_x(x):
        return float(sel.phi_derivative(d_of(x), h)) * dd_of(x)

    def integral(n):
        return integrate.quad(phi_x, 1.0, n, epsabs=0, epsrel=1e-13, limit=200)[0]

    n = np.array([2.5, 4.0, 7.3, 12.0, 19.0])
    step = 1e-4
    for with_half, extra in [(True, 0.0), (False, 1.0)]:

        def cap(x, with_half=with_half):
            return integral(x) + (0.5 * phi_x(x) if with_half else 0.0)

        def f(x, cap=cap):
            return cap(x) ** 2 / x**3

        fprime = np.array([(f(x + step) - f(x - step)) / (2 * step) for x in n])
        p = np.array([phi_x(x) for x in n])
        pp = np.array([dphi_x(x) for x in n])
        caps = np.array([cap(x) for x in n])
        t1 = sel.T1(p, Phi_n=caps, n=n)
        t2 = sel.T2(p, pp, Phi_n=caps, n=n)
        np.testing.assert_allclose(fprime, t1 * (t2 - extra * 0.5 * pp), rtol=TOL_FACTOR_REL)


def test_objective_curves_sources_of_eta():
    d = np.sort(np.random.default_rng(3).uniform(0, 400, (4, 20)), axis=1)
    h = np.array([20.0, 25.0, 40.0, 100.0])
    exact = sel.objective_curves(d, h)
    tab = sel.objective_curves(d, h, table=channel.eta_bar_table())
    np.testing.assert_allclose(tab.eta, exact.eta, atol=5e-5)  # the table's own accuracy
    # The table's central-difference slope deviates only within ETA_TABLE_STEP of the kink.
    d1, _ = channel.d1_p1(np.broadcast_to(h[:, None], d.shape))
    far = np.abs(d - d1) > 2 * sel.ETA_TABLE_STEP
    np.testing.assert_allclose(tab.eta_prime[far], exact.eta_prime[far], rtol=1e-2, atol=1e-7)
    const = sel.objective_curves(d, h, eta=3.0)
    np.testing.assert_allclose(const.phi, (d**2 + h[:, None] ** 2) ** 0.75, rtol=TOL_EXACT)


def test_optimum_on_average_is_argmin_of_F_and_near_the_T2_count():
    res = sel.optimum_on_average(20.0, 60.0, n_max=20, n_draws=2000, rng=np.random.default_rng(0))
    again = sel.optimum_on_average(20.0, 60.0, n_max=20, n_draws=2000, rng=np.random.default_rng(0))
    assert res.n_argmin == again.n_argmin and res.n_t2 == again.n_t2
    d = res.curves.d2d
    assert d.shape == (20,) and np.all(np.diff(d) >= 0)
    # Brute force on the same mean curve, plain Python.
    eta = channel.path_loss_exponent(d, 20.0)
    phis = [(x * x + 400.0) ** (e / 4) for x, e in zip(d, eta, strict=True)]
    fs = {n: sum(phis[:n]) ** 2 / n**3 for n in range(2, 21)}
    assert res.n_argmin == min(fs, key=fs.get)
    assert abs(res.n_t2 - res.n_argmin) <= 2
    t2 = res.curves.T2
    k = int(np.floor(res.t2_crossing))  # T2 changes sign between N = k and k + 1
    assert t2[k - 1] < 0 <= t2[k]


# ----------------------------------------------------------------------------------------
# Algorithm 1
# ----------------------------------------------------------------------------------------


def test_alg1_hand_case_positive_mean_and_lower_clamp():
    """eta = 4, h = 2, d2d = 1..6: phi = d2d^2 + 4 = [5, 8, 13, 20, 29, 40],
    Phi = [5, 13, 26, 46, 75, 115], phi' = 2 d2d * 1 = [2, 4, 6, 8, 10, 12],
    T2 = [-1.5, 0.25, 3, 6.75, 11.5, 17.25] -> N_opt = 1; mean = 37.25/6 > 0,
    T2 - mean = [-7.71, -5.96, -3.21, 0.54, ...] -> N_opt_c = 3; round(2) = 2 -> clamp 3.
    """
    h = 2.0
    d = rssi_from_d2d([[1, 2, 3, 4, 5, 6]], h)
    det = sel.rssi_optimum_finder_details(d, h, n_max=6, table=ETA4)
    np.testing.assert_allclose(det.curves.T2[0], [-1.5, 0.25, 3, 6.75, 11.5, 17.25], atol=1e-9)
    assert det.t2_mean[0] == pytest.approx(37.25 / 6)
    assert (det.n_opt_raw[0], det.n_opt_compensated[0], det.n_opt[0]) == (1, 3, 3)
    np.testing.assert_allclose(det.t2_compensated[0], det.curves.T2[0] - 37.25 / 6)
    assert sel.rssi_optimum_finder(d, h, n_max=6, table=ETA4, n_min=1)[0] == 2


def test_alg1_hand_case_negative_mean_and_half_up_rounding():
    """eta = 4, h = 2, d2d = [3, 4, 4, 4, 4, 4, 4, 4]: phi = [13, 20, ...],
    forward d' = [1, 0, ..., 0], phi' = 2 d2d d' = [6, 0, ...],
    T2 = [-3.5, -4.75, -6.5, -7.375, -7.9, -8.25, -8.5, -8.6875] -> N_opt = 8;
    mean = -55.4625/8 <= 0, T2 + |mean| = [3.43, 2.18, 0.43, -0.44, ...] -> N_opt_c = 5;
    8/2 + 5/2 = 6.5 -> 7 (half up; numpy's half-to-even would give 6).
    """
    h = 2.0
    d = rssi_from_d2d([[3, 4, 4, 4, 4, 4, 4, 4]], h)
    det = sel.rssi_optimum_finder_details(d, h, n_max=8, table=ETA4)
    np.testing.assert_allclose(
        det.curves.T2[0], [-3.5, -4.75, -6.5, -7.375, -7.9, -8.25, -8.5, -8.6875], atol=1e-9
    )
    assert det.t2_mean[0] == pytest.approx(-55.4625 / 8)
    assert (det.n_opt_raw[0], det.n_opt_compensated[0]) == (8, 5)
    np.testing.assert_allclose(det.t2_compensated[0], det.curves.T2[0] + 55.4625 / 8)
    assert det.n_opt[0] == 7
    assert np.round(6.5) == 6  # the rule that was not chosen


def test_alg1_upper_clamp_and_n_cap():
    h = 2.0
    d = rssi_from_d2d([[3.0] + [4.0] * 29], h)  # T2 < 0 for every N
    det = sel.rssi_optimum_finder_details(d, h, n_max=30, table=ETA4)
    assert det.n_opt_raw[0] == 30
    assert (det.n_opt_raw[0] + det.n_opt_compensated[0] + 1) // 2 > 20
    assert det.n_opt[0] == 20
    assert sel.rssi_optimum_finder(d, h, n_max=30, table=ETA4, n_cap=25)[0] == 25


def ref_alg1(row, h, n_max, eta=4.0, n_min=3, n_cap=20):
    """Plain-Python Algorithm 1 with a constant eta (eta' = 0)."""
    d = sorted(row)[:n_max]
    d2d = [math.sqrt(max(x * x - h * h, 0.0)) for x in d]
    s = [x * x + h * h for x in d2d]
    phis = [v ** (eta / 4) for v in s]
    fwd = [d2d[i + 1] - d2d[i] for i in range(len(d2d) - 1)]
    fwd.append(fwd[-1])  # forward differences, last one repeated
    t2, cum = [], 0.0
    for i, (x, v, p) in enumerate(zip(d2d, s, phis, strict=True)):
        cum += p
        dphi = p * (eta * x / (2 * v)) * fwd[i]
        t2.append(p - 1.5 / (i + 1) * cum + 0.5 * dphi)
    n_raw = sum(v < 0 for v in t2)
    mean = sum(t2) / len(t2)
    t2c = [v - mean for v in t2] if mean > 0 else [v + abs(mean) for v in t2]
    n_c = sum(v < 0 for v in t2c)
    return min(n_cap, max(n_min, math.floor(n_raw / 2 + n_c / 2 + 0.5)))


def test_alg1_batched_equals_plain_python_reference():
    rng = np.random.default_rng(11)
    t, m = 300, 30
    d = rng.uniform(20, 400, (t, m)) * rng.uniform(0.5, 1.5, (t, 1))
    h = rng.uniform(19, 40, t)
    for eta in (2.2, 3.0, 4.0):
        got = sel.rssi_optimum_finder(d, h, n_max=20, table=const_table(eta))
        ref = [ref_alg1(d[i], h[i], 20, eta) for i in range(t)]
        np.testing.assert_array_equal(got, ref)


def test_alg1_rounding_is_half_up_on_typical_inputs():
    rng = np.random.default_rng(5)
    d = np.abs(rng.normal(0, 150, (2000, 40))) + 10
    det = sel.rssi_optimum_finder_details(d, 25.0)
    s = det.n_opt_raw + det.n_opt_compensated
    np.testing.assert_array_equal(det.n_opt, np.clip((s + 1) // 2, 3, 20))
    # Half cases where half-to-even would differ do occur in this sample.
    differ = (s % 2 == 1) & ((s // 2) % 2 == 0)
    assert differ.sum() > 0


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.floats(1.0, 3000.0), min_size=5, max_size=35),
    st.floats(15.0, 130.0),
    st.randoms(use_true_random=False),
)
def test_alg1_invariant_to_node_order(values, h, rnd):
    d = np.array([values])
    perm = list(range(len(values)))
    rnd.shuffle(perm)
    a = sel.rssi_optimum_finder_details(d, h)
    b = sel.rssi_optimum_finder_details(d[:, perm], h)
    assert a.n_opt[0] == b.n_opt[0]
    assert 3 <= a.n_opt[0] <= 20
    np.testing.assert_array_equal(a.curves.T2, b.curves.T2)


def test_alg1_inputs_few_nodes_height_clip_and_errors():
    d = rssi_from_d2d([[10.0, 50.0, 60.0, 70.0, 100.0]], 25.0)
    det = sel.rssi_optimum_finder_details(d, 25.0, n_max=20)  # M < n_max: all 5
    assert det.curves.T2.shape == (1, 5)
    # An altimeter reading below the paper mode's 20 m does not raise; the look-up uses 20 m.
    low = sel.rssi_optimum_finder_details(d, 19.2)
    d2d = low.curves.d2d
    np.testing.assert_allclose(low.curves.eta, channel.eta_bar_table()(d2d, 20.0), rtol=1e-12)
    np.testing.assert_allclose(d2d**2 + 19.2**2, np.maximum(d**2, 19.2**2), rtol=1e-12)
    with pytest.raises(ValueError, match="at least 3"):
        sel.rssi_optimum_finder(d[:, :2], 25.0)
    with pytest.raises(ValueError, match="d_rssi"):
        sel.rssi_optimum_finder(np.array([[1.0, np.inf, 3.0]]), 25.0)
    with pytest.raises(ValueError, match="h must"):
        sel.rssi_optimum_finder(d, np.ones(3))
    h = np.array([20.0, 30.0])
    np.testing.assert_array_equal(
        sel.rssi_optimum_finder(np.vstack([d, d]), h),
        [sel.rssi_optimum_finder(d, 20.0)[0], sel.rssi_optimum_finder(d, 30.0)[0]],
    )


# ----------------------------------------------------------------------------------------
# Selectors
# ----------------------------------------------------------------------------------------


def scenario(rng, t=400, spacing=90.0, h=25.0, m_rings=4, altitude_std=1.0, n_max=20):
    grid = deployment.hex_grid(spacing, m_rings)
    nodes = deployment.draw_nodes(rng, grid, t)
    uav = deployment.draw_uav(rng, t, spacing=spacing, height=h)
    d3 = np.linalg.norm(nodes - uav[:, None, :], axis=-1)
    d_rssi = d3 * np.exp(rng.normal(0.0, 0.4, d3.shape))  # log-normal ranging error
    std = 0.02 * d_rssi ** rng.uniform(1.0, 1.3, (t, 1))  # predicted std grows with range
    x0 = uav + rng.normal(0.0, math.sqrt(5.0), uav.shape)
    h_meas = h + rng.normal(0.0, 1.0, t)
    inputs, idx = sel.prepare_inputs(
        d_rssi,
        h_meas,
        n_max=n_max,
        positions=nodes,
        x0=x0,
        range_std=std,
        altitude_std=altitude_std,
        spacing=spacing,
        h_true=h,
    )
    return inputs, idx, d_rssi


ALL_SELECTORS = [
    ("fixed", {"n": 3}),
    ("fixed", {"n": 12}),
    ("fixed", {"n": 50, "clip": True}),
    ("alg1", {}),
    ("empirical", {"table": {(25.0, 90.0): 9, (20.0, 60.0): 5}}),
    ("empirical", {"table": 7}),
    ("objective", {}),
    ("crlb_greedy", {}),
]


def test_registry_names():
    # Built-ins; evaluation selectors (the oracle) and plugins may register more.
    assert {"fixed", "alg1", "empirical", "objective", "crlb_greedy"} <= set(sel.SELECTORS)
    assert sel.available() == sorted(sel.SELECTORS)
    assert {"alg1_geometry", "alg1_los"} <= set(sel.SELECTORS)  # selection.geometry
    for name, cls in sel.SELECTORS.items():
        assert cls.name == name and issubclass(cls, sel.Selector)
    # One registry: the decorator is the registry's, under the name a user's file imports too.
    assert sel.register is sel.register_selector
    assert sel.SELECTORS.presentation("alg1").label == "Algorithm 1"
    assert sel.EmpiricalSelector.evaluation == "empirical" and sel.FixedSelector.evaluation is None


def test_register_a_selector_and_use_it():
    @sel.register("_test_every_other")
    class EveryOther(sel.Selector):
        def __init__(self, start: int = 1, keep_reference: bool = True) -> None:
            self.start, self.keep_reference = start, keep_reference

        def _select(self, inputs):
            m = np.zeros((inputs.n_trials, inputs.n_candidates), dtype=bool)
            m[:, self.start :: 2] = True
            m[:, 0] |= self.keep_reference
            return m

    try:
        inputs, _, _ = scenario(np.random.default_rng(26), t=5)
        m = sel.get("_test_every_other", start=1)(inputs)
        assert np.all(m[:, 0]) and np.all(m[:, 1::2]) and not np.any(m[:, 2::2])
        assert sel.selector_class("_test_every_other") is EveryOther
        with pytest.raises(ValueError, match="already registered"):
            sel.register("_test_every_other")(EveryOther)
        with pytest.raises(TypeError, match="not a Selector subclass"):
            sel.register("_test_not_a_selector")(dict)
        # A rule that drops the reference is refused, whoever wrote it.
        with pytest.raises(RuntimeError, match="dropped the reference"):
            sel.get("_test_every_other", start=1, keep_reference=False)(inputs)
    finally:
        sel.SELECTORS.remove("_test_every_other")


def test_a_plugin_edited_and_loaded_again_replaces_its_registration():
    """The same class from a plugin module of another content hash (an edited file loaded
    again in one session) replaces the old registration; a different class may not."""
    ns_a: dict = {"__name__": "hexloc_plugin_rules_0123456789ab"}
    ns_b: dict = {"__name__": "hexloc_plugin_rules_ba9876543210"}
    src = (
        "from hexloc.selection import FixedSelector, register\n"
        "@register('_test_edited')\n"
        "class Rule(FixedSelector):\n"
        "    def __init__(self, n: int = 5):\n"
        "        super().__init__(n)\n"
    )
    try:
        exec(compile(src, "rules.py", "exec"), ns_a)
        exec(compile(src, "rules.py", "exec"), ns_b)
        assert sel.SELECTORS["_test_edited"] is ns_b["Rule"]
        with pytest.raises(ValueError, match="already registered"):
            sel.register("_test_edited")(sel.FixedSelector)
    finally:
        sel.SELECTORS.remove("_test_edited")


def test_rank_by_rssi_is_the_candidate_order_of_the_rssi_distances():
    rng = np.random.default_rng(27)
    rssi = rng.uniform(-100.0, -70.0, (30, 40))  # all farther than h: distinct distances
    from hexloc import link

    d = link.rssi_ranging(rssi, 25.0, link.LinkParams())
    assert np.all(d > 25.0)
    np.testing.assert_array_equal(sel.rank_by_rssi(rssi, 20), sel.candidates(d, 20))
    # Exact ties keep the input order.
    np.testing.assert_array_equal(sel.rank_by_rssi([[-50.0, -40.0, -50.0]], 3), [[1, 0, 2]])


PUBLIC_NAMES = (
    "SELECTORS T1 T2 Alg1Details Alg1Selector AverageOptimum CrlbGreedySelector "
    "EmpiricalSelector F FixedSelector ObjectiveCurves ObjectiveSelector Phi SelectionInputs "
    "Selector candidates d2d_difference get objective_curves optimum_on_average phi "
    "phi_derivative phi_second_derivative prefix_mask prepare_inputs register_selector "
    "rssi_optimum_finder rssi_optimum_finder_details tdoa_crlb_trace ETA_TABLE_STEP "
    "WEAK_ALTITUDE_STD EtaSource azimuth_gap geometry_subset los_consistent Alg1GeometrySelector "
    "Alg1LosSelector"
).split()


def test_every_public_name_imports_from_the_package():
    import importlib

    mod = importlib.import_module("hexloc.selection")
    missing = [n for n in PUBLIC_NAMES if not hasattr(mod, n)]
    assert not missing
    # and each module stays one idea of moderate size
    from pathlib import Path

    for f in Path(mod.__file__).parent.glob("*.py"):
        assert len(f.read_text().splitlines()) < 650, f.name


def test_the_crlb_trace_lives_beside_the_bound():
    from hexloc import bounds

    assert sel.tdoa_crlb_trace is bounds.tdoa_crlb_trace


def test_empirical_without_a_table_is_an_evaluation_device():
    e = sel.get("empirical", source="nominal")
    inputs, _, _ = scenario(np.random.default_rng(28), t=3)
    with pytest.raises(ValueError, match="no table yet"):
        e(inputs)
    with pytest.raises(ValueError, match="needs source"):
        sel.get("empirical")
    with pytest.raises(ValueError, match="give both source_solver and source_weights"):
        sel.get("empirical", source="x", source_solver="gd")


@pytest.mark.parametrize(("name", "params"), ALL_SELECTORS)
def test_every_selector_returns_valid_masks(name, params):
    inputs, _, _ = scenario(np.random.default_rng(21))
    mask = sel.get(name, **params)(inputs)
    assert mask.shape == (inputs.n_trials, inputs.n_candidates) and mask.dtype == bool
    assert np.all(mask[:, 0])
    assert np.all(mask.sum(axis=1) >= 3)


def test_count_selectors_pick_the_nearest():
    inputs, _, _ = scenario(np.random.default_rng(22))
    c = inputs.n_candidates
    for name, params in [("fixed", {"n": 12}), ("alg1", {}), ("objective", {})]:
        m = sel.get(name, **params)(inputs)
        np.testing.assert_array_equal(m, sel.prefix_mask(m.sum(axis=1), c))
    assert np.all(sel.get("fixed", n=12)(inputs).sum(axis=1) == 12)
    assert np.all(sel.get("fixed", n=50, clip=True)(inputs).sum(axis=1) == c)  # all C
    with pytest.raises(ValueError, match=f"n = 50 exceeds the {c} candidates"):
        sel.get("fixed", n=50)(inputs)
    n_alg1 = sel.get("alg1")(inputs).sum(axis=1)
    np.testing.assert_array_equal(n_alg1, sel.rssi_optimum_finder(inputs.d_rssi, inputs.h_meas))


def test_candidates_sorted_and_stable():
    d = np.array([[5.0, 1.0, 3.0, 1.0, 9.0]])
    np.testing.assert_array_equal(sel.candidates(d, 4), [[1, 3, 2, 0]])
    np.testing.assert_array_equal(sel.candidates(d, 20), [[1, 3, 2, 0, 4]])
    inputs, idx, d_rssi = scenario(np.random.default_rng(23), t=50)
    assert np.all(np.diff(inputs.d_rssi, axis=1) >= 0)
    np.testing.assert_array_equal(inputs.d_rssi, np.take_along_axis(d_rssi, idx, axis=1))
    np.testing.assert_allclose(inputs.d_rssi, np.sort(d_rssi, axis=1)[:, :20])


def test_objective_selector_equals_brute_force():
    inputs, _, _ = scenario(np.random.default_rng(24), t=60)
    got = sel.get("objective")(inputs).sum(axis=1)
    table = channel.eta_bar_table()
    for t in range(inputs.n_trials):
        h = inputs.h_meas[t]
        d2d = np.sqrt(np.maximum(inputs.d_rssi[t] ** 2 - h**2, 0.0))
        eta = table(d2d, min(max(h, 20.0), 300.0))
        phis = [(x * x + h * h) ** (e / 4) for x, e in zip(d2d, eta, strict=True)]
        fs = {n: sum(phis[:n]) ** 2 / n**3 for n in range(3, 21)}
        assert got[t] == min(fs, key=fs.get)


def test_empirical_lookup_and_error():
    inputs, _, _ = scenario(np.random.default_rng(25), t=10)
    m = sel.get("empirical", table={(25, 90): 9})(inputs)
    assert np.all(m.sum(axis=1) == 9)
    with pytest.raises(ValueError, match=r"no N for \(h, R\) = \(25, 90\) m"):
        sel.get("empirical", table={(30.0, 90.0): 9})(inputs)


def test_get_selector_errors():
    with pytest.raises(ValueError, match="not one of"):
        sel.get("nearest")
    with pytest.raises(ValueError, match="takes"):
        sel.get("fixed", m=3)
    with pytest.raises(ValueError, match=r"in \[3, 100\]"):
        sel.get("fixed", n=2)
    with pytest.raises(ValueError, match=r"in \[3, 100\]"):
        sel.get("fixed", n=101)
    with pytest.raises(ValueError, match=r"n_cap <= 100"):
        sel.get("alg1", n_cap=10**9)
    with pytest.raises(ValueError, match="already registered"):
        sel.register_selector("fixed")(sel.FixedSelector)


def test_selection_inputs_validation():
    with pytest.raises(ValueError, match="sorted ascending"):
        sel.SelectionInputs(d_rssi=np.array([[3.0, 1.0, 2.0]]), h_meas=25.0)
    bare = sel.SelectionInputs(d_rssi=np.array([[1.0, 2.0, 3.0, 4.0]]), h_meas=25.0)
    with pytest.raises(ValueError, match=r"needs SelectionInputs\.positions, x0, range_std"):
        sel.get("crlb_greedy")(bare)
    with pytest.raises(ValueError, match="x0 must have shape"):
        sel.SelectionInputs(d_rssi=np.array([[1.0, 2.0]]), h_meas=25.0, x0=np.zeros(3))


def test_crlb_trace_matches_bounds_module():
    bounds = pytest.importorskip("hexloc.bounds")
    rng = np.random.default_rng(26)
    t, c = 300, 20
    pos = np.concatenate([rng.uniform(-200, 200, (t, c, 2)), rng.uniform(0, 5, (t, c, 1))], 2)
    x = np.concatenate([rng.uniform(-30, 30, (t, 2)), rng.uniform(20, 40, (t, 1))], 1)
    std = rng.uniform(0.3, 5.0, (t, c))
    mask = rng.uniform(size=(t, c)) < 0.5
    mask[:, :4] = True
    for alt in (1.0, None):
        ours = sel.tdoa_crlb_trace(pos, x, std, mask, altitude_std=alt)
        ref = np.trace(bounds.tdoa_crlb(pos, x, std, altitude_std=alt, mask=mask), axis1=1, axis2=2)
        np.testing.assert_allclose(ours, ref, rtol=TOL_CRLB_REL)


@pytest.mark.parametrize(
    ("spacing", "h", "alt"), [(60.0, 20.0, 1.0), (120.0, 30.0, 1.0), (90.0, 25.0, None)]
)
def test_crlb_greedy_never_worse_than_nearest_same_n(spacing, h, alt):
    inputs, _, _ = scenario(
        np.random.default_rng(27), t=1500, spacing=spacing, h=h, altitude_std=alt
    )
    m = sel.get("crlb_greedy")(inputs)
    n = m.sum(axis=1)
    args = (inputs.positions, inputs.x0, inputs.range_std)
    crit = sel.tdoa_crlb_trace(*args, m, altitude_std=alt)
    near = sel.tdoa_crlb_trace(*args, sel.prefix_mask(n, 20), altitude_std=alt)
    assert np.all(np.isfinite(crit))
    assert np.all(crit <= near * (1 + 1e-12))
    assert np.all(n >= (3 if alt is not None else 4))
    assert np.mean(crit < near * (1 - 1e-9)) > 0.5  # it does pick other nodes, usefully


def test_crlb_greedy_first_triplet_is_the_best_pair_with_the_reference():
    inputs, _, _ = scenario(np.random.default_rng(28), t=40, n_max=8)
    m = sel.get("crlb_greedy", n_min=3, n_cap=3)(inputs)
    args = (inputs.positions, inputs.x0, inputs.range_std)
    best = np.full(inputs.n_trials, np.inf)
    for i in range(1, 8):
        for j in range(i + 1, 8):
            mk = np.zeros((inputs.n_trials, 8), dtype=bool)
            mk[:, [0, i, j]] = True
            best = np.minimum(best, sel.tdoa_crlb_trace(*args, mk, altitude_std=1.0))
    got = sel.tdoa_crlb_trace(*args, m, altitude_std=1.0)
    assert np.all(m.sum(axis=1) == 3)
    np.testing.assert_allclose(got, best, rtol=TOL_EXACT)


def test_crlb_greedy_min_gain_controls_size():
    inputs, _, _ = scenario(np.random.default_rng(29), t=300)
    sizes = [
        sel.get("crlb_greedy", min_gain=g)(inputs).sum(axis=1).mean() for g in (0.0, 0.02, 0.2)
    ]
    assert sizes[0] == 20  # no stopping: every addition reduces the trace
    assert sizes[0] > sizes[1] > sizes[2] >= 3


def test_crlb_greedy_pair_search_in_one_pass_equals_the_scan_by_partner() -> None:
    """Step 1 of crlb_greedy has two evaluation orders (all pairs at once for small
    batches, one partner at a time for large ones); both must pick the same pairs and
    traces, also where traces are inf (duplicate nodes) or NaN (guess on a node)."""
    from hexloc.bounds import _sym_products
    from hexloc.selection import crlb_greedy as cg

    rng = np.random.default_rng(8)
    t, c = 60, 12
    pos = rng.uniform(-150.0, 150.0, (t, c, 3))
    pos[:10, 2] = pos[:10, 1]  # duplicates: singular pairs
    x0 = rng.uniform(-50.0, 50.0, (t, 3))
    x0[10:15] = pos[10:15, 4]  # on a node: NaN unit vectors
    with np.errstate(invalid="ignore", divide="ignore"):
        diff = x0[:, None, :] - pos
        u = np.moveaxis(diff / np.linalg.norm(diff, axis=-1, keepdims=True), -1, 0)
        w = 1.0 / rng.uniform(1.0, 5.0, (t, c)) ** 2
        wall = np.concatenate([w[None], w * u, w * _sym_products(u)])
        one = cg._best_pairs_at_once(wall, 1.0)
        scan = cg._best_pairs_by_partner(wall, 1.0)
    for a, b in zip(one, scan, strict=True):
        assert a.tobytes() == b.tobytes()
    assert np.isinf(one[0]).any() or np.isnan(u).any()
    assert (one[1] < one[2]).all() and (one[1] >= 1).all() and (one[2] < c).all()
