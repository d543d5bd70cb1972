"""Tests of hexloc.measurement: bound formulas re-derived by hand, draw statistics,
waveform-receiver recovery, multipath bias direction, sync error, range differences,
side information and parameter validation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from scipy import integrate, stats

from hexloc import measurement as ms
from hexloc.constants import SPEED_OF_LIGHT as C

B = 10e6  # bandwidth [Hz]
TAU_MAX = 200e-9  # maximum excess delay [s]

# Named tolerances.
REL_TOL_FORMULA = 1e-12  # closed forms against hand calculations
ABS_TOL_HAND = 1e-4  # hand-computed numbers are printed to 5-6 digits [m]
CHI2_ALPHA = 1e-3  # two-sided level of the variance tests
N_SE_MEAN = 3.0  # "unbiased": mean within this many standard errors of 0
CRB_RATIO_RANGE = (0.9, 1.1)  # waveform RMSE / CRB at high SNR, single path
N_SE_LATE = 10.0  # "clearly late": mean error above this many standard errors


def _chi2_bounds(n: int) -> tuple[float, float]:
    """Acceptance interval of (sample variance / true variance) for n zero-mean draws."""
    lo = stats.chi2.ppf(CHI2_ALPHA / 2, n) / n
    hi = stats.chi2.ppf(1 - CHI2_ALPHA / 2, n) / n
    return lo, hi


def _rician_taps(rng, n, k, n_paths=4, tau_max=TAU_MAX):
    """Taps as the link stage draws them: tap 0 at 0 with K/(K+1), the rest share 1/(K+1)."""
    delays = np.concatenate([np.zeros((n, 1)), rng.uniform(0.0, tau_max, (n, n_paths - 1))], axis=1)
    delays[:, 1:] = tau_max - delays[:, 1:]  # in (0, tau_max]
    power = np.concatenate(
        [(k / (k + 1))[:, None], np.repeat((1 / (k + 1) / (n_paths - 1))[:, None], n_paths - 1, 1)],
        axis=1,
    )
    phase = np.exp(2j * np.pi * rng.uniform(size=(n, n_paths)))
    rayleigh = np.abs(rng.standard_normal((n, n_paths)) + 1j * rng.standard_normal((n, n_paths)))
    amp = np.sqrt(power) * np.where(np.arange(n_paths) == 0, 1.0, rayleigh / np.sqrt(2))
    return delays, amp * phase


# --------------------------------------------------------------------------------------
# Bound formulas


def test_crb_hand_value():
    # beta_rms = 10 MHz / sqrt(12) = 2.886751e6 Hz; E/N0 = 100:
    # var = c^2 / (8 pi^2 beta_rms^2 * 100) = 8.987552e16 / 6.579736e16 = 1.365945 m^2
    # std = c sqrt(6) / (2 pi * 10 MHz * 10) = 1.168736 m
    p = ms.MeasurementParams(model="crb")
    std = ms.range_error_std(p, 100.0, bandwidth=B)
    assert std == pytest.approx(1.168736, abs=ABS_TOL_HAND)
    exact = C * math.sqrt(6.0) / (2 * math.pi * B * 10.0)
    assert std == pytest.approx(exact, rel=REL_TOL_FORMULA)


def test_crb_dense_hand_value():
    # K = 1, E/N0 = 100, T_p = 100 ns, tau_max = 200 ns -> min(1, T_p/tau_max) = 0.5
    # SINR = 0.5 / (0.01 + 0.5 * 0.5) = 1.923077; std = 1.168736 * sqrt(100 / 1.923077)
    #      = 1.168736 * 7.211103 = 8.427889 m
    p = ms.MeasurementParams(model="crb_dense")
    std = ms.range_error_std(p, 100.0, bandwidth=B, rician_k=1.0, max_excess_delay=TAU_MAX)
    assert std == pytest.approx(8.427889, abs=ABS_TOL_HAND)


def test_crb_scales_as_inverse_sqrt_ebno():
    p = ms.MeasurementParams(model="crb")
    ebno = np.logspace(-2, 6, 17)
    std = ms.range_error_std(p, ebno, bandwidth=B)
    np.testing.assert_allclose(std * np.sqrt(ebno), std[0] * np.sqrt(ebno[0]), rtol=1e-12)


def test_crb_interference_factor_and_whitening_gain_scale_sinr():
    base = ms.range_error_std(ms.MeasurementParams(), 50.0, bandwidth=B)
    scaled = ms.range_error_std(
        ms.MeasurementParams(interference_factor=0.5, whitening_gain=8.0), 50.0, bandwidth=B
    )
    assert scaled == pytest.approx(base / 2.0, rel=REL_TOL_FORMULA)


def test_crb_bandwidth_scaling():
    p = ms.MeasurementParams()
    assert ms.range_error_std(p, 10.0, bandwidth=2 * B) == pytest.approx(
        ms.range_error_std(p, 10.0, bandwidth=B) / 2, rel=REL_TOL_FORMULA
    )


def test_crb_dense_floor_at_high_ebno():
    # E/N0 -> inf: SINR -> K / min(1, T_p/tau_max) = 2 K at tau_max = 2 T_p.
    p = ms.MeasurementParams(model="crb_dense")
    k = np.array([0.1, 1.0, 3.0])
    floor = ms.range_error_std(ms.MeasurementParams(), 2 * k, bandwidth=B)
    high = ms.range_error_std(p, np.full(3, 1e12), bandwidth=B, rician_k=k)
    np.testing.assert_allclose(high, floor, rtol=1e-9)
    inf = ms.range_error_std(p, np.full(3, np.inf), bandwidth=B, rician_k=k)
    np.testing.assert_allclose(inf, floor, rtol=REL_TOL_FORMULA)


def test_crb_dense_tends_to_crb_as_k_grows():
    ebno = np.logspace(-1, 4, 6)
    crb = ms.range_error_std(ms.MeasurementParams(), ebno, bandwidth=B)
    dense = ms.range_error_std(
        ms.MeasurementParams(model="crb_dense"), ebno, bandwidth=B, rician_k=1e9
    )
    np.testing.assert_allclose(dense, crb, rtol=1e-5)


def test_crb_dense_overlap_saturates_for_short_delay_spread():
    # tau_max <= T_p: all diffuse energy is in the first pulse, SINR = K / (K/ebno + 1) * ...
    p = ms.MeasurementParams(model="crb_dense")
    a = ms.range_error_std(p, 100.0, bandwidth=B, rician_k=2.0, max_excess_delay=0.0)
    b = ms.range_error_std(p, 100.0, bandwidth=B, rician_k=2.0, max_excess_delay=50e-9)
    sinr = (2 / 3) / (0.01 + 1 / 3)
    expected = C / (2 * math.pi * B / math.sqrt(12) * math.sqrt(2 * sinr))
    assert a == pytest.approx(expected, rel=REL_TOL_FORMULA)
    assert b == pytest.approx(expected, rel=REL_TOL_FORMULA)


def test_crb_dense_ignores_interference_factor_but_applies_whitening_gain():
    k, eb = 1.5, 30.0
    base = ms.range_error_std(ms.MeasurementParams(model="crb_dense"), eb, bandwidth=B, rician_k=k)
    rf = ms.MeasurementParams(model="crb_dense", interference_factor=0.1)
    wg = ms.MeasurementParams(model="crb_dense", whitening_gain=4.0)
    assert ms.range_error_std(rf, eb, bandwidth=B, rician_k=k) == pytest.approx(base)
    assert ms.range_error_std(wg, eb, bandwidth=B, rician_k=k) == pytest.approx(base / 2)


def test_crb_dense_requires_rician_k():
    with pytest.raises(ValueError, match="rician_k"):
        ms.range_error_std(ms.MeasurementParams(model="crb_dense"), 10.0, bandwidth=B)


def test_zero_ebno_gives_infinite_std():
    std = ms.range_error_std(ms.MeasurementParams(), [0.0, 1.0], bandwidth=B)
    assert np.isinf(std[0]) and np.isfinite(std[1])


def test_waveform_nominal_std_is_its_own_crb():
    # sinc: flat spectrum, the crb formula itself; rrc: smaller RMS bandwidth, larger std.
    eb = np.array([10.0, 1000.0])
    crb = ms.range_error_std(ms.MeasurementParams(), eb, bandwidth=B)
    sinc = ms.range_error_std(ms.MeasurementParams(model="waveform"), eb, bandwidth=B)
    np.testing.assert_allclose(sinc, crb, rtol=REL_TOL_FORMULA)
    rrc_p = ms.MeasurementParams(model="waveform", pulse="rrc", rolloff=0.5)
    rrc = ms.range_error_std(rrc_p, eb, bandwidth=B)
    beta = ms.pulse_rms_bandwidth(B, "rrc", 0.5)
    np.testing.assert_allclose(rrc, crb * (B / math.sqrt(12)) / beta, rtol=REL_TOL_FORMULA)


def test_rrc_rms_bandwidth_against_quadrature():
    alpha = 0.35
    rate = B / (1 + alpha)
    f1 = (1 - alpha) * rate / 2

    def esd(f):
        a = abs(f)
        if a <= f1:
            return 1.0
        return 0.5 * (1 + math.cos(math.pi / (alpha * rate) * (a - f1)))

    num = integrate.quad(lambda f: f * f * esd(f), -B / 2, B / 2, points=[-f1, f1])[0]
    den = integrate.quad(esd, -B / 2, B / 2, points=[-f1, f1])[0]
    assert ms.pulse_rms_bandwidth(B, "rrc", alpha) == pytest.approx(math.sqrt(num / den), rel=1e-6)
    assert ms.pulse_rms_bandwidth(B, "sinc") == pytest.approx(B / math.sqrt(12), rel=1e-15)


def test_predicted_std():
    eb = np.array([1.0, 30.0, 1e4])
    crb_p = ms.MeasurementParams()
    np.testing.assert_allclose(
        ms.predicted_range_std(crb_p, eb, bandwidth=B), ms.range_error_std(crb_p, eb, bandwidth=B)
    )
    dense = ms.MeasurementParams(model="crb_dense")
    np.testing.assert_allclose(
        ms.predicted_range_std(dense, eb, bandwidth=B),
        ms.range_error_std(dense, eb, bandwidth=B, rician_k=1.55),
    )
    np.testing.assert_allclose(
        ms.predicted_range_std(dense, eb, bandwidth=B, expected_k=3.0),
        ms.range_error_std(dense, eb, bandwidth=B, rician_k=3.0),
    )
    wf = ms.MeasurementParams(model="waveform", pulse="rrc")
    np.testing.assert_allclose(
        ms.predicted_range_std(wf, eb, bandwidth=B), ms.range_error_std(wf, eb, bandwidth=B)
    )
    assert ms.EXPECTED_RICIAN_K == pytest.approx((0.1 + 3.0) / 2)


def test_total_range_std_adds_sync_in_quadrature():
    p = ms.MeasurementParams(sync_std=2e-9)
    got = ms.total_range_std(p, np.array([0.0, 1.0]))
    sync = C * 2e-9
    np.testing.assert_allclose(got, [sync, math.hypot(1.0, sync)], rtol=1e-15)


# --------------------------------------------------------------------------------------
# Gaussian draws


@pytest.mark.parametrize("model", ["crb", "crb_dense"])
def test_gaussian_draws_have_the_model_std(model):
    rng = np.random.default_rng(11)
    n = 40_000
    r = rng.uniform(20, 400, n)
    eb = 10 ** rng.uniform(-1, 4, n)
    k = rng.uniform(0.1, 3.0, n)
    p = ms.MeasurementParams(model=model, sync_std=0.0)
    err = ms.measure_ranges(rng, p, r, eb, bandwidth=B, rician_k=k) - r
    z = err / ms.range_error_std(p, eb, bandwidth=B, rician_k=k)
    lo, hi = _chi2_bounds(n)
    assert lo < np.mean(z**2) < hi
    assert abs(z.mean()) < N_SE_MEAN * math.sqrt(1.0 / n) * 1.5
    assert stats.kstest(z, "norm").pvalue > CHI2_ALPHA


# --------------------------------------------------------------------------------------
# Waveform receiver


@pytest.mark.parametrize(
    ("detector", "pulse"), [("peak", "sinc"), ("first_path", "sinc"), ("peak", "rrc")]
)
def test_waveform_single_path_unbiased_and_efficient(detector, pulse):
    rng = np.random.default_rng(21)
    n = 2000
    r = rng.uniform(10, 1500, n)
    eb = np.full(n, 10**3.0)  # 30 dB
    p = ms.MeasurementParams(model="waveform", sync_std=0.0, detector=detector, pulse=pulse)
    err = ms.measure_ranges(rng, p, r, eb, bandwidth=B) - r
    crb = ms.range_error_std(p, eb[0], bandwidth=B)
    se = err.std(ddof=1) / math.sqrt(n)
    assert abs(err.mean()) < N_SE_MEAN * se
    ratio = math.sqrt(np.mean(err**2)) / crb
    assert CRB_RATIO_RANGE[0] < ratio < CRB_RATIO_RANGE[1]


def test_waveform_errors_stay_inside_the_search_window_at_low_snr():
    rng = np.random.default_rng(22)
    n = 3000
    r = rng.uniform(10, 1500, n)
    p = ms.MeasurementParams(model="waveform", sync_std=0.0, prior_halfwidth=1e-6)
    err = ms.measure_ranges(rng, p, r, np.full(n, 0.3), bandwidth=B) - r
    # window: 8/beta guard + 2 u + tau_max + 8/beta, rounded up to whole bins
    bound = C * (2 * 1e-6 + 16 / B + TAU_MAX + 2 / B)
    assert np.all(np.abs(err) < bound)
    assert np.sqrt(np.mean(err**2)) > 3 * ms.range_error_std(p, 0.3, bandwidth=B)


def test_waveform_detector_is_bitwise_independent_of_the_batch_size():
    # A link's arrival time must not depend on how many links share its batch (the engine
    # promises rows that do not depend on the chunk size). 1000 links of 39 bins are above
    # the size from which numpy reuses temporaries, blocks of 10 links below it.
    from hexloc.measurement.waveform import _detect

    rng = np.random.default_rng(31)
    half, os_ = 19, 4
    n_fft = 2 * half * os_
    k = np.arange(-half, half + 1)
    z = rng.standard_normal((1000, k.size)) + 1j * rng.standard_normal((1000, k.size))
    z[:, half] += 20.0  # a clear peak, so the Newton steps run
    p = ms.MeasurementParams(model="waveform")
    whole = _detect(z, k, n_fft, 10, p)
    blocks = np.concatenate([_detect(z[i : i + 10], k, n_fft, 10, p) for i in range(0, 1000, 10)])
    assert whole.tobytes() == blocks.tobytes()


def test_waveform_signal_duration_enters_only_through_ebno():
    r = np.linspace(30, 300, 50)
    p = ms.MeasurementParams(model="waveform")
    a = ms.measure_ranges(np.random.default_rng(5), p, r, 100.0, bandwidth=B)
    b = ms.measure_ranges(
        np.random.default_rng(5), p, r, 100.0, bandwidth=B, signal_duration=66.7e-6
    )
    np.testing.assert_array_equal(a, b)


def test_waveform_multipath_biases_late_never_early():
    rng = np.random.default_rng(31)
    n = 4000
    r = rng.uniform(20, 500, n)
    k = rng.uniform(0.1, 3.0, n)
    delays, gains = _rician_taps(rng, n, k)
    for detector in ("peak", "first_path"):
        p = ms.MeasurementParams(model="waveform", sync_std=0.0, detector=detector)
        err = (
            ms.measure_ranges(
                rng, p, r, np.full(n, 1e3), bandwidth=B, tap_delays=delays, tap_gains=gains
            )
            - r
        )
        se = err.std(ddof=1) / math.sqrt(n)
        assert err.mean() > -N_SE_MEAN * se, detector
    # Strong late taps (K = 0.1): the peak detector is clearly late.
    k_low = np.full(n, 0.1)
    delays, gains = _rician_taps(rng, n, k_low)
    p = ms.MeasurementParams(model="waveform", sync_std=0.0)
    err = (
        ms.measure_ranges(
            rng, p, r, np.full(n, 1e3), bandwidth=B, tap_delays=delays, tap_gains=gains
        )
        - r
    )
    assert err.mean() > N_SE_LATE * err.std(ddof=1) / math.sqrt(n)


def test_first_path_detector_less_biased_than_peak_under_strong_late_tap():
    rng = np.random.default_rng(41)
    n = 2000
    r = rng.uniform(20, 500, n)
    delays = np.tile([0.0, 200e-9], (n, 1))
    gains = np.sqrt([0.2, 0.8]) * np.exp(2j * np.pi * rng.uniform(size=(n, 2)))
    bias = {}
    for detector in ("peak", "first_path"):
        p = ms.MeasurementParams(model="waveform", sync_std=0.0, detector=detector)
        est = ms.measure_ranges(
            rng, p, r, np.full(n, 1e3), bandwidth=B, tap_delays=delays, tap_gains=gains
        )
        bias[detector] = np.mean(est - r)
    # The peak locks on the late tap, 200 ns = 60 m late.
    assert bias["peak"] == pytest.approx(C * 200e-9, rel=0.05)
    assert abs(bias["first_path"]) < 0.1 * bias["peak"]


def test_waveform_tap_argument_checks():
    r = np.ones((2, 3)) * 100
    p = ms.MeasurementParams(model="waveform")
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="together"):
        ms.measure_ranges(rng, p, r, 10.0, bandwidth=B, tap_delays=np.zeros((2, 3, 4)))
    with pytest.raises(ValueError, match="tap_delays must have shape"):
        ms.measure_ranges(
            rng, p, r, 10.0, bandwidth=B, tap_delays=np.zeros((3, 4)), tap_gains=np.ones((3, 4))
        )
    with pytest.raises(ValueError, match="tap_gains"):
        ms.measure_ranges(
            rng,
            p,
            r,
            10.0,
            bandwidth=B,
            tap_delays=np.zeros((2, 3, 4)),
            tap_gains=np.ones((2, 3, 2)),
        )


# --------------------------------------------------------------------------------------
# Sync error, shapes, reproducibility


def test_sync_error_enters_every_model_the_same_way():
    rng0 = np.random.default_rng(51)
    n = 5000
    r = rng0.uniform(20, 500, n)
    k = rng0.uniform(0.1, 3.0, n)
    delays, gains = _rician_taps(rng0, n, k)
    sync_std = 5e-9
    kwargs = dict(bandwidth=B, rician_k=k, tap_delays=delays, tap_gains=gains)
    diffs = {}
    for model in ("crb", "crb_dense", "waveform"):
        on = ms.MeasurementParams(model=model, sync_std=sync_std)
        off = ms.MeasurementParams(model=model, sync_std=0.0)
        a = ms.measure_ranges(np.random.default_rng(52), on, r, 100.0, **kwargs)
        b = ms.measure_ranges(np.random.default_rng(52), off, r, 100.0, **kwargs)
        diffs[model] = a - b
        # The sync part is independent of the model's error, so the variances add:
        # var(a - r) = var(b - r) + (c sigma_t)^2.
        assert abs(np.corrcoef(a - b, b - r)[0, 1]) < 4.0 / math.sqrt(n), model
    np.testing.assert_allclose(diffs["crb_dense"], diffs["crb"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(diffs["waveform"], diffs["crb"], rtol=0, atol=1e-9)
    lo, hi = _chi2_bounds(n)
    assert lo < np.mean(diffs["crb"] ** 2) / (C * sync_std) ** 2 < hi


@pytest.mark.parametrize("model", ["crb", "crb_dense", "waveform"])
def test_any_leading_shape_and_reproducibility(model):
    r = np.random.default_rng(1).uniform(20, 300, (3, 4, 5))
    p = ms.MeasurementParams(model=model)
    a = ms.measure_ranges(np.random.default_rng(7), p, r, 50.0, bandwidth=B, rician_k=1.0)
    b = ms.measure_ranges(np.random.default_rng(7), p, r, 50.0, bandwidth=B, rician_k=1.0)
    assert a.shape == r.shape
    np.testing.assert_array_equal(a, b)
    empty = ms.measure_ranges(
        np.random.default_rng(7), p, np.zeros((0, 4)), 1.0, bandwidth=B, rician_k=1.0
    )
    assert empty.shape == (0, 4)


# --------------------------------------------------------------------------------------
# Range differences


def test_range_differences_scalar_and_per_trial_reference():
    r = np.array([[10.0, 20.0, 35.0, 50.0], [5.0, 1.0, 2.0, 4.0]])
    np.testing.assert_array_equal(ms.range_differences(r), [[10.0, 25.0, 40.0], [-4.0, -3.0, -1.0]])
    np.testing.assert_array_equal(
        ms.range_differences(r, ref_index=2), [[-25.0, -15.0, 15.0], [3.0, -1.0, 2.0]]
    )
    np.testing.assert_array_equal(
        ms.range_differences(r, ref_index=np.array([3, 1])),
        [[-40.0, -30.0, -15.0], [4.0, 1.0, 3.0]],
    )


def test_range_differences_errors():
    r = np.ones((2, 4))
    with pytest.raises(ValueError, match="ref_index"):
        ms.range_differences(r, ref_index=4)
    with pytest.raises(ValueError, match="ref_index"):
        ms.range_differences(r, ref_index=np.array([0, 1, 2]))
    with pytest.raises(ValueError, match="ref_index"):
        ms.range_differences(r, ref_index=1.0)


@settings(max_examples=60, deadline=None)
@given(
    hnp.arrays(
        np.float64,
        hnp.array_shapes(min_dims=2, max_dims=2, min_side=1, max_side=8),
        elements=st.floats(-1e4, 1e4),
    ),
    st.data(),
)
def test_range_differences_reconstruct_the_ranges(r, data):
    t, n = r.shape
    ref = np.array(data.draw(st.lists(st.integers(0, n - 1), min_size=t, max_size=t)))
    d = ms.range_differences(r, ref)
    assert d.shape == (t, n - 1)
    rows = np.arange(t)
    rebuilt = d + r[rows, ref][:, None]
    keep = np.ones_like(r, dtype=bool)
    keep[rows, ref] = False
    np.testing.assert_allclose(rebuilt, r[keep].reshape(t, n - 1), atol=1e-8)


# --------------------------------------------------------------------------------------
# Side information


def test_side_information_statistics():
    rng = np.random.default_rng(61)
    n = 50_000
    uav = np.column_stack([rng.uniform(-50, 50, n), rng.uniform(-50, 50, n), np.full(n, 30.0)])
    h_meas, x0 = ms.side_information(rng, uav)
    assert h_meas.shape == (n,) and x0.shape == (n, 3)
    lo, hi = _chi2_bounds(n)
    assert lo < np.mean((h_meas - 30.0) ** 2) / 1.0 < hi
    for axis in range(3):
        assert lo < np.mean((x0[:, axis] - uav[:, axis]) ** 2) / 5.0 < hi
        assert abs(np.mean(x0[:, axis] - uav[:, axis])) < N_SE_MEAN * math.sqrt(5.0 / n)
    assert abs(np.mean(h_meas - 30.0)) < N_SE_MEAN * math.sqrt(1.0 / n)
    # GPS noise independent of altimeter noise
    assert abs(np.corrcoef(h_meas - 30.0, x0[:, 2] - 30.0)[0, 1]) < 4 / math.sqrt(n)
    h0, x00 = ms.side_information(rng, uav[:3], altitude_std=0.0, gps_std=0.0)
    np.testing.assert_array_equal(h0, uav[:3, 2])
    np.testing.assert_array_equal(x00, uav[:3])


def test_side_information_rejects_bad_input():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match=r"\[\.\.\., 3\]"):
        ms.side_information(rng, np.zeros((4, 2)))
    with pytest.raises(ValueError, match="gps_std"):
        ms.side_information(rng, np.zeros((4, 3)), gps_std=-1.0)


# --------------------------------------------------------------------------------------
# Parameter validation and registry


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("model", "toa"),
        ("interference_factor", 0.0),
        ("whitening_gain", -1.0),
        ("sync_std", -1e-9),
        ("sync_std", float("nan")),
        ("oversampling", 1),
        ("oversampling", 2.5),
        ("detector", "threshold"),
        ("first_path_threshold_db", 3.0),
        ("first_path_noise_margin_db", float("inf")),
        ("pulse", "gauss"),
        ("rolloff", 0.0),
        ("prior_halfwidth", -1.0),
    ],
)
def test_bad_params_raise_one_line_error_naming_the_field(field, value):
    with pytest.raises(ValueError) as info:
        ms.MeasurementParams(**{field: value})
    message = str(info.value)
    assert field in message
    assert "\n" not in message


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        (dict(bandwidth=0.0), "bandwidth"),
        (dict(bandwidth=B, max_excess_delay=-1.0), "max_excess_delay"),
        (dict(bandwidth=B, signal_duration=0.0), "signal_duration"),
    ],
)
def test_bad_link_arguments_raise(kwargs, name):
    with pytest.raises(ValueError, match=name):
        ms.measure_ranges(np.random.default_rng(0), ms.MeasurementParams(), [1.0], 1.0, **kwargs)


def test_negative_ebno_rejected():
    with pytest.raises(ValueError, match="ebno"):
        ms.range_error_std(ms.MeasurementParams(), -1.0, bandwidth=B)


def test_registry_accepts_a_new_model():
    assert set(ms.MODELS) >= {"crb", "crb_dense", "waveform"}

    @ms.register("_test_double_snr")
    class DoubleSnr(ms.MeasurementModel):
        def effective_sinr(self, ebno, *, bandwidth, rician_k, max_excess_delay):
            return 2.0 * ebno

    try:
        p = ms.MeasurementParams(model="_test_double_snr")
        assert isinstance(ms.get_model(p), DoubleSnr)
        assert ms.range_error_std(p, 10.0, bandwidth=B) == pytest.approx(
            ms.range_error_std(ms.MeasurementParams(), 20.0, bandwidth=B)
        )
        out = ms.measure_ranges(np.random.default_rng(0), p, np.full(10, 50.0), 10.0, bandwidth=B)
        assert out.shape == (10,)
        with pytest.raises(ValueError, match="already registered"):
            ms.register("_test_double_snr")(DoubleSnr)
    finally:
        ms.MODELS.remove("_test_double_snr")


def test_link_kwargs_reads_any_link_params_object():
    class Lp:
        bandwidth = 20e6
        signal_duration = None
        max_excess_delay = 1e-7

    assert ms.link_kwargs(Lp()) == {
        "bandwidth": 20e6,
        "signal_duration": None,
        "max_excess_delay": 1e-7,
    }


# --------------------------------------------------------------------------------------
# NLOS bias

KS_ALPHA_NLOS = 1e-3  # level of the KS test of the NLOS excess-range distribution
MU_B = 10.0  # [m] NLOS bias mean of these tests


def _nlos_case(n_trials=4000, n_links=10, seed=61):
    rng = np.random.default_rng(seed)
    r = rng.uniform(20, 400, (n_trials, n_links))
    eb = 10 ** rng.uniform(1, 4, (n_trials, n_links))
    los = rng.random((n_trials, n_links)) < 0.6
    return r, eb, los


@pytest.mark.parametrize("model", ["crb", "crb_dense"])
def test_nlos_bias_is_exponential_on_nlos_links_only(model):
    r, eb, los = _nlos_case()
    kw = dict(bandwidth=B, rician_k=1.0)
    on = ms.MeasurementParams(model=model, nlos_bias_mean=MU_B)
    off = ms.MeasurementParams(model=model)
    a = ms.measure_ranges(np.random.default_rng(62), on, r, eb, los=los, **kw)
    b = ms.measure_ranges(np.random.default_rng(62), off, r, eb, los=los, **kw)
    bias = a - b  # the model and sync draws come first and are the same
    np.testing.assert_array_equal(bias[los], 0.0)  # LOS links unchanged, bit for bit
    nl = bias[~los]
    assert np.all(nl >= 0)
    # mean within N_SE_MEAN standard errors (an exponential's std equals its mean)
    assert abs(nl.mean() - MU_B) < N_SE_MEAN * MU_B / math.sqrt(nl.size)
    assert stats.kstest(nl, "expon", args=(0.0, MU_B)).pvalue > KS_ALPHA_NLOS


def test_nlos_bias_draws_every_link_trial_first():
    # The bias of link (t, n) is the (t, n)-th of one trial-major exponential block drawn
    # after the model's errors, whatever the LOS pattern: an independent re-draw.
    r, eb, los = _nlos_case(50, 6)
    p = ms.MeasurementParams(nlos_bias_mean=MU_B)
    a = ms.measure_ranges(np.random.default_rng(3), p, r, eb, bandwidth=B, los=los)
    rng = np.random.default_rng(3)
    sync = C * p.sync_std * rng.standard_normal(r.shape)
    err = ms.range_error_std(p, eb, bandwidth=B) * rng.standard_normal(r.shape)
    bias = rng.exponential(MU_B, r.shape)
    np.testing.assert_allclose(a, r + err + sync + np.where(los, 0.0, bias), rtol=0, atol=1e-9)


@pytest.mark.parametrize("model", ["crb", "crb_dense", "waveform"])
def test_zero_nlos_bias_is_the_old_model_bit_for_bit(model):
    r, eb, los = _nlos_case(20, 5)
    kw = dict(bandwidth=B, rician_k=1.0)
    p = ms.MeasurementParams(model=model)
    assert p.nlos_bias_mean == 0.0
    rng_a, rng_b = np.random.default_rng(9), np.random.default_rng(9)
    a = ms.measure_ranges(rng_a, p, r, eb, los=los, **kw)
    b = ms.measure_ranges(rng_b, p, r, eb, **kw)
    np.testing.assert_array_equal(a, b)
    assert rng_a.bit_generator.state == rng_b.bit_generator.state  # nothing extra drawn


def test_nlos_bias_shapes_and_all_los():
    p = ms.MeasurementParams(nlos_bias_mean=MU_B)
    r = np.full((3, 4, 5), 100.0)
    a = ms.measure_ranges(np.random.default_rng(1), p, r, 1e3, bandwidth=B, los=np.ones(r.shape))
    b = ms.measure_ranges(np.random.default_rng(1), ms.MeasurementParams(), r, 1e3, bandwidth=B)
    assert a.shape == r.shape
    np.testing.assert_array_equal(a, b)  # every link LOS: no bias anywhere
    z = ms.measure_ranges(np.random.default_rng(1), p, r, 1e3, bandwidth=B, los=r < 0)
    assert np.all(z > b)  # every link NLOS: every pseudo-range later (Exp > 0 a.s.)


@pytest.mark.parametrize(
    ("los", "mean", "match"),
    [
        (None, MU_B, "los"),
        (np.ones((2, 2), dtype=bool), MU_B, "shape"),
        (np.full((2, 3), 2), MU_B, "boolean"),
        (np.full((2, 3), 2), 0.0, "boolean"),
        (np.ones((2, 3), dtype=bool), -1.0, "nlos_bias_mean"),
        (np.ones((2, 3), dtype=bool), float("nan"), "nlos_bias_mean"),
    ],
)
def test_nlos_bias_bad_arguments(los, mean, match):
    with pytest.raises(ValueError, match=match) as err:  # refused by the params or the call
        p = ms.MeasurementParams(nlos_bias_mean=mean)
        ms.measure_ranges(np.random.default_rng(0), p, np.ones((2, 3)), 1.0, bandwidth=B, los=los)
    assert "\n" not in str(err.value)
