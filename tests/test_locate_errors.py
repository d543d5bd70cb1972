"""The localizer's error model: rows that share their anchors' slowly varying biases.

The fixes' covariance (a sandwich over the rows' correlated errors) and the tracker's bias
states, checked against a dense matrix computation, filterpy's EKF, the textbook smoother,
simulated logs with biases, and the recorded flights.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

import hexloc.locate as loc
from hexloc.flight.stream import EVENT_OUTPUT, EVENT_TDOA, StreamParams, track
from hexloc.locate import FixOptions, TrackOptions
from hexloc.locate.fixes import bias_covariance
from hexloc.locate.synthetic import ROOM_ANCHORS, simulate_log

UWB = Path(__file__).resolve().parents[2] / "shared" / "data" / "uwb"

#: The median of |e / std| of calibrated Gaussian errors is 0.674; a log's errors are
#: correlated over the biases' correlation time, so a 30 s log holds only a few dozen
#: independent draws: a calibrated estimator lies in this band, an overconfident one above.
CALIBRATED = (0.45, 1.0)
#: ... the band for the recorded flights, whose biases the model only approximates.
CALIBRATED_REAL = (0.5, 1.2)
#: Without the biases (independent rows) the same estimators are overconfident: above this.
OVERCONFIDENT = 1.2


def _median_z(est, std, t_est, truth_folder):
    import pandas as pd

    tr = pd.read_csv(Path(truth_folder) / "truth.csv")
    ref = np.stack([np.interp(t_est, tr.t, tr[c]) for c in "xyz"], axis=1)
    air = ref[:, 2] > 0.3
    return np.median(np.abs((est - ref)[air] / std[air])[:, :2], axis=0)


def test_bias_covariance_equals_the_dense_sandwich():
    """Against the rows' covariance written out as a matrix, sigma^2 I + s_b^2 (B B^T - 2I),
    and the weighted least-squares sandwich with numpy's inverse; 0 leaves it unchanged."""
    rng = np.random.default_rng(4)
    a = ROOM_ANCHORS
    n_w, k_n, sig, sb = 5, 12, 0.25, 0.15
    pos = rng.uniform(-1, 1, (n_w, 3)) + np.array([0.5, -0.25, 1.2])
    i = rng.integers(0, 8, (n_w, k_n))
    j = (i + rng.integers(1, 8, (n_w, k_n))) % 8
    rho = np.where(rng.random((n_w, k_n)) < 0.2, 0.0, rng.uniform(0.3, 1.0, (n_w, k_n)))
    # 0/1 weights (rows kept or refused), for which the solve's covariance is exact
    w = (rho > 0) / sig**2
    alt_w = 1 / 0.03**2
    cov = np.empty((n_w, 3, 3))
    ref = np.empty((n_w, 3, 3))
    for q in range(n_w):
        g = (pos[q] - a[j[q]]) / np.linalg.norm(pos[q] - a[j[q]], axis=1)[:, None]
        g -= (pos[q] - a[i[q]]) / np.linalg.norm(pos[q] - a[i[q]], axis=1)[:, None]
        b = np.zeros((k_n, 8))
        b[np.arange(k_n), j[q]] += 1
        b[np.arange(k_n), i[q]] -= 1
        sigma = sig**2 * np.eye(k_n) + sb**2 * (b @ b.T - 2 * np.eye(k_n))
        info = g.T @ np.diag(w[q]) @ g
        info[2, 2] += alt_w
        cov[q] = np.linalg.inv(info)
        mid = g.T @ np.diag(w[q]) @ sigma @ np.diag(w[q]) @ g
        mid[2, 2] += alt_w
        ref[q] = cov[q] @ mid @ cov[q]
    pairs = np.stack([i, j], axis=-1)
    got = bias_covariance(pos, cov, a, pairs, w, sb)
    np.testing.assert_allclose(got, ref, rtol=1e-10, atol=1e-14)
    assert np.all(np.diagonal(got, axis1=1, axis2=2) > np.diagonal(cov, axis1=1, axis2=2))
    assert bias_covariance(pos, cov, a, pairs, w, 0.0) is cov


def _biased_log(folder, seed):
    # rows: 0.13 m white + 0.15 m per-anchor biases (2 s), the localizer's default model
    return simulate_log(folder, np.random.default_rng(seed), duration=30.0,
                        tdoa_std=0.25 * np.sqrt(1 - 0.72), anchor_bias_std=0.15)  # fmt: skip


@pytest.mark.slow
def test_fixes_and_track_stds_are_calibrated_on_rows_with_anchor_biases(tmp_path):
    """A simulated log whose rows share per-anchor biases: with the bias model the fixes'
    and the track's horizontal errors match their stds; taking the rows as independent
    makes both overconfident."""
    f = _biased_log(tmp_path / "log", 0)
    alt = FixOptions(altimeter_tilt=0.0)  # the simulated altimeter is not tilted
    r = loc.locate(f, fix_options=alt)
    ok = r.fixes.converged
    zf = _median_z(r.fixes.position[ok], r.fixes.std[ok], r.fixes.t[ok], f)
    zt = _median_z(r.track["position"], r.track["std"], r.track["t"], f)
    assert np.all((zf > CALIBRATED[0]) & (zf < CALIBRATED[1])), zf
    assert np.all((zt > CALIBRATED[0]) & (zt < CALIBRATED[1])), zt
    ind = loc.locate(f, fix_options=dataclasses.replace(alt, bias_share=0.0))
    ok = ind.fixes.converged
    zf0 = _median_z(ind.fixes.position[ok], ind.fixes.std[ok], ind.fixes.t[ok], f)
    zt0 = _median_z(ind.track["position"], ind.track["std"], ind.track["t"], f)
    assert np.all(zt0 > OVERCONFIDENT), zt0
    assert np.mean(zf0) > CALIBRATED[1], zf0
    # the bias states cost the track nothing in accuracy here
    assert r.summary["track"]["3d"]["rmse"] < 1.1 * ind.summary["track"]["3d"]["rmse"]


@pytest.mark.parametrize("name", ["pilot-tdoa2", "pilot-tdoa3"])
@pytest.mark.slow
def test_real_flights_errors_match_the_reported_stds(name):
    """On the recorded flights the default error model's stds match the errors (fixes and
    track, horizontal); independent rows understate them."""
    folder = UWB / name
    if not folder.is_dir():
        pytest.skip(f"the real UWB flights are not here ({folder})")
    for opt in (FixOptions(), FixOptions(use_altimeter=False)):
        r = loc.locate(folder, fix_options=opt)
        ok = r.fixes.converged
        zf = _median_z(r.fixes.position[ok], r.fixes.std[ok], r.fixes.t[ok], folder)
        zt = _median_z(r.track["position"], r.track["std"], r.track["t"], folder)
        lo, hi = CALIBRATED_REAL
        assert np.all((zf > lo) & (zf < hi)) and np.all((zt > lo) & (zt < hi)), (zf, zt)
    ind = loc.locate(folder, fix_options=FixOptions(bias_share=0.0))
    ok = ind.fixes.converged
    zf0 = _median_z(ind.fixes.position[ok], ind.fixes.std[ok], ind.fixes.t[ok], folder)
    zt0 = _median_z(ind.track["position"], ind.track["std"], ind.track["t"], folder)
    assert np.all(zf0 > OVERCONFIDENT) and np.all(zt0 > OVERCONFIDENT), (zf0, zt0)


def _filterpy_aug(x0, p0, dt, q, tau, sb2):
    """filterpy's EKF with the position-velocity state and eight bias states."""
    filterpy = pytest.importorskip("filterpy.kalman")
    from filterpy.common import Q_continuous_white_noise

    n = 14
    ekf = filterpy.ExtendedKalmanFilter(dim_x=n, dim_z=1)
    ekf.x, ekf.P = x0.copy(), p0.copy()
    phi = np.exp(-dt / tau)
    f = np.eye(n)
    f[:6, :6] += np.eye(6, k=3) * dt
    f[6:, 6:] *= phi
    qm = np.zeros((n, n))
    qm[:6, :6] = np.kron(Q_continuous_white_noise(dim=2, dt=dt, spectral_density=q), np.eye(3))
    qm[6:, 6:] = np.eye(8) * sb2 * (1 - phi**2)
    ekf.F, ekf.Q = f, qm
    return ekf


@pytest.mark.parametrize("estimate", [True, False])
@pytest.mark.parametrize("offset", [0.05, 0.9])
@pytest.mark.slow
def test_bias_state_update_matches_filterpy(offset, estimate):
    """One predict and one range-difference update of the 14-state filter against
    filterpy's EKF; beyond Huber's constant (0.9 m off) the update equals filterpy's with
    the measurement variance scaled by |z| / k. Considered biases (Schmidt): filterpy's
    update with the biases and their covariance block put back as they were predicted."""
    a = ROOM_ANCHORS
    # the filter starts its biases at zero, with their prior variance
    x0 = np.concatenate([[0.3, -0.2, 1.1, 0.5, 0.1, 0.0], np.zeros(8)])
    p0 = np.diag(np.concatenate([[0.2, 0.3, 0.1], [0.5] * 3, [0.15] * 8]) ** 2)
    dt, tau, sb, white = 0.02, 2.0, 0.15, 0.13

    def hx(x):
        return np.array([np.linalg.norm(x[:3] - a[4]) - np.linalg.norm(x[:3] - a[1])
                         + x[6 + 4] - x[6 + 1]])  # fmt: skip

    def jac(x):
        g = (x[:3] - a[4]) / np.linalg.norm(x[:3] - a[4])
        g = g - (x[:3] - a[1]) / np.linalg.norm(x[:3] - a[1])
        h = np.zeros((1, 14))
        h[0, :3] = g
        h[0, 6 + 4], h[0, 6 + 1] = 1.0, -1.0
        return h

    ekf2 = _filterpy_aug(x0, p0, dt, 2.0, tau, sb**2)
    ekf2.predict()
    xb, pb = ekf2.x[6:].copy(), ekf2.P[6:, 6:].copy()
    s2 = (jac(ekf2.x) @ ekf2.P @ jac(ekf2.x).T)[0, 0] + white**2
    z2 = hx(ekf2.x)[0] + offset
    from hexloc.solvers.robust import HUBER_K

    k = HUBER_K
    zn = abs(offset) / np.sqrt(s2)
    assert (zn > k) == (offset > 0.5)
    ekf2.R = np.array([[white**2 * max(1.0, zn / k)]])
    ekf2.update(np.array([z2]), jac, hx)
    if not estimate:
        ekf2.x[6:], ekf2.P[6:, 6:] = xb, pb
    params = StreamParams(velocity_std=0.5, accel_psd=2.0, bias_time=tau, huber_k=k,
                          estimate_biases=estimate)  # fmt: skip
    out = track(a, [EVENT_OUTPUT, EVENT_TDOA, EVENT_OUTPUT], [0.0, dt, dt], [0, 1, 0], [0, 4, 0],
                [0, z2, 0], [1, white, 1], x_init=x0[:6], position_std=[0.2, 0.3, 0.1],
                params=params, smooth=False, bias_std=sb)  # fmt: skip
    np.testing.assert_allclose(out.state[1], ekf2.x[:6], atol=1e-12)
    np.testing.assert_allclose(out.std[1], np.sqrt(np.diag(ekf2.P)[:6]), rtol=1e-9)


@pytest.mark.parametrize(("bias_std", "consider"), [(0.0, -1), (0.15, -1), (0.15, 6)])
def test_smoother_equals_the_textbook_rts_pass(bias_std, consider):
    """The compiled backward pass against Rauch-Tung-Striebel written with numpy's inverse
    and the predicted moments formed by numpy: without the bias states, with them
    estimated, and with them considered (their rows of the gain zero, in the forward pass
    and the backward one)."""
    from scipy.special import gammainccinv

    from hexloc.flight._stream_jit import smooth_kernel, stream_kernel

    rng = np.random.default_rng(9)
    n = 400
    t = np.sort(rng.uniform(0, 4, n))
    p = np.stack([np.cos(0.5 * t), np.sin(0.5 * t), np.full(n, 1.2)], 1)
    a = ROOM_ANCHORS
    i = rng.integers(0, 8, n)
    j = (i + rng.integers(1, 8, n)) % 8
    d = np.linalg.norm(p - a[j], axis=1) - np.linalg.norm(p - a[i], axis=1)
    d += 0.1 * rng.normal(size=n)
    m = 6 + (8 if bias_std else 0)
    p0 = np.diag([0.01] * 3 + [1.0] * 3 + [bias_std**2] * (m - 6))
    x0 = np.concatenate([p[0], np.zeros(m - 3)])
    none = (np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)))
    thr = 2 * gammainccinv(0.5, 1e-3)
    q, tau = 2.0, 2.0
    xf, _, pf_rows, pdb, psd, _, _, seg, _ = stream_kernel(
        np.zeros(n, dtype=np.int64), t, i, j, d, np.full(n, 0.1), a, x0, p0, q, 0.0, thr, 0.25,
        10, *none, 1.0, 1.0, True, np.full(n, -1), 16.27, 3, tau, bias_std**2, np.inf, 0.0,
        consider,
    )  # fmt: skip
    assert np.all(psd[1:] == q) and not seg.any()
    # the stored rows: all of them, or, with considered states, the estimated states' rows
    # and the considered ones' diagonal (their block is never touched by an update)
    k_st = m if consider < 0 else consider
    assert pf_rows.shape == (n, k_st, m) and pdb.shape == (n, m - k_st)
    pf = np.zeros((n, m, m))
    pf[:, :k_st] = pf_rows
    pf[:, k_st:, :k_st] = np.transpose(pf_rows[:, :, k_st:], (0, 2, 1))
    pf[:, np.arange(k_st, m), np.arange(k_st, m)] = pdb
    if consider >= 0:  # never estimated: still zero, their block only predicted
        assert np.all(xf[:, 6:] == 0.0)
        np.testing.assert_allclose(pdb, bias_std**2)
    xs, dg = smooth_kernel(t, xf, pf_rows, pdb, psd, seg, tau, bias_std**2, consider)
    ref_x, ref_p = xf[-1].copy(), pf[-1].copy()
    out = [ref_x]
    for k in range(n - 2, -1, -1):
        dt = t[k + 1] - t[k]
        f = np.eye(m)
        f[:6, :6] += np.eye(6, k=3) * dt
        phi = np.exp(-dt / tau)
        f[6:, 6:] *= phi
        qm = np.zeros((m, m))
        q3, q2, q1 = q * dt**3 / 3, q * dt**2 / 2, q * dt
        qm[:6, :6] = np.kron([[q3, q2], [q2, q1]], np.eye(3))
        qm[6:, 6:] = np.eye(m - 6) * bias_std**2 * (1 - phi**2)
        pp = f @ pf[k] @ f.T + qm
        c = pf[k] @ f.T @ np.linalg.inv(pp)
        if consider >= 0:
            c[consider:] = 0.0
        ref_x = xf[k] + c @ (ref_x - f @ xf[k])
        ref_p = pf[k] + c @ (ref_p - pp) @ c.T
        out.append(ref_x)
    np.testing.assert_allclose(xs, np.array(out[::-1]), atol=1e-9)
    np.testing.assert_allclose(dg[0], np.diag(ref_p), rtol=1e-6)


def test_a_track_that_lost_its_lock_restarts_from_a_good_fix():
    """A track whose position std exceeds ``lost_std`` at a good, more precise fix is
    re-initialised there; with the rule off it coasts on."""
    t = np.array([0.0, 1.0, 2.0])
    kind = [EVENT_OUTPUT] * 3
    fix = (np.array([2.0]), np.array([[1.5, 1.0, 1.0]]), np.full((1, 3), 0.01))
    kw = dict(x_init=[0.0, 0.0, 1.0, 0.5, 0.0, 0.0], position_std=[0.3] * 3,
              params=StreamParams(velocity_std=1.0), fixes=fix, smooth=False)  # fmt: skip
    lost = track(ROOM_ANCHORS, kind, t, [0] * 3, [0] * 3, [0.0] * 3, [1.0] * 3,
                 lost_std=0.5, **kw)  # fmt: skip
    on = track(ROOM_ANCHORS, kind, t, [0] * 3, [0] * 3, [0.0] * 3, [1.0] * 3, **kw)
    assert lost.resets == 1 and on.resets == 0
    np.testing.assert_allclose(lost.state[2, :3], [1.5, 1.0, 1.0])
    np.testing.assert_allclose(lost.std[2, :3], 0.1)
    np.testing.assert_allclose(on.state[2, :3], [1.0, 0.0, 1.0])  # coasting at 0.5 m/s


def test_defaults_are_tied_to_their_sources():
    """The tracker's update is the plain Kalman one unless asked; the bias share splits
    the row's 0.25 m into 0.15 m per anchor and the rest white; a share of 1 is refused."""
    assert StreamParams().huber_k == 0.0 and TrackOptions().huber_k == 0.0
    opt = FixOptions()
    assert opt.anchor_bias_std == pytest.approx(0.15, abs=1e-9)
    assert opt.white_std**2 + 2 * opt.anchor_bias_std**2 == pytest.approx(opt.tdoa_std**2)
    assert TrackOptions().bias_time == StreamParams().bias_time
    with pytest.raises(ValueError, match="bias_share"):
        FixOptions(bias_share=1.0)


def test_bad_bias_settings_are_one_line_errors(tmp_path):
    """A correlation time of zero and a negative lost-lock std are named, not tracebacks."""
    with pytest.raises(ValueError, match=r"^bias_time = 0.0 must be > 0"):
        simulate_log(tmp_path, np.random.default_rng(0), anchor_bias_std=0.1, bias_time=0.0)
    with pytest.raises(ValueError, match=r"^lost_std = -1 must be > 0"):
        track(ROOM_ANCHORS, [EVENT_OUTPUT], [0.0], [0], [0], [0.0], [1.0], x_init=[0, 0, 1],
              position_std=[1, 1, 1], lost_std=-1)  # fmt: skip
    with pytest.raises(ValueError, match="bias_time"):
        TrackOptions(bias_time=0.0)
    with pytest.raises(ValueError, match=r"anchor indices i, j must lie in \[0, 8\)"):
        track(ROOM_ANCHORS, [EVENT_TDOA], [0.0], [0], [8], [0.1], [0.1], x_init=[0, 0, 1],
              position_std=[1, 1, 1])  # fmt: skip


def test_std_check_by_hand_and_in_the_report(tmp_path):
    """Median |error / std| per axis by hand (a zero or NaN std is left out), and the
    summary's figure for a simulated log with biases, which the report prints."""
    from hexloc.locate.evaluate import CALIBRATED_MEDIAN, std_check
    from hexloc.locate.output import report_text

    ref = np.zeros((4, 3))
    std = np.array([[1.0, 2.0, 0.5], [1.0, 2.0, 0.0], [2.0, 1.0, np.nan], [1.0, 1.0, 1.0]])
    est = np.array([[0.5, -2.0, 0.5], [-3.0, 1.0, 9.0], [1.0, 0.0, 9.0], [2.0, -4.0, 0.25]])
    got = std_check(est, std, ref)
    assert got == {"x": np.median([0.5, 3.0, 0.5, 2.0]), "y": np.median([1.0, 0.5, 0.0, 4.0]),
                   "z": np.median([1.0, 0.25])}  # fmt: skip
    assert CALIBRATED_MEDIAN == pytest.approx(0.67449, abs=1e-4)
    f = _biased_log(tmp_path / "log", 1)
    r = loc.locate(f, fix_options=FixOptions(altimeter_tilt=0.0))
    ok = r.fixes.converged
    mine = _median_z(r.fixes.position[ok], r.fixes.std[ok], r.fixes.t[ok], f)
    # the evaluation also leaves out the few windows outside the reference's span
    np.testing.assert_allclose([r.summary["fixes_std_check"][a] for a in "xy"], mine, rtol=0.01)
    assert "median |error / std| in x / y / z" in report_text(r)
