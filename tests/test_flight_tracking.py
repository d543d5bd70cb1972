"""The batched TDoA EKF: filterpy equivalence, model matrices, consistency (NEES), the gate."""

import dataclasses

import numpy as np
import pytest
import scipy.linalg
from scipy import stats

from hexloc.flight.tracking import (
    BACKENDS,
    EkfParams,
    TdoaEkf,
    cv_process_noise,
    cv_transition,
    gate_threshold,
    tdoa_covariance,
    tdoa_model,
    warm_up,
)

TOL_FILTERPY = 1e-9  # [m], [m/s] and covariance entries: same filter, two implementations
TOL_VAN_LOAN = 1e-12  # Q from the matrix exponential vs the closed form
TOL_FD = 1e-6  # central finite difference of the range differences
MIN_IN_BAND = 0.85  # share of epochs whose mean NEES lies in the chi-square 95 % band

NODES = np.array(
    [[0.0, 0, 2], [300, 0, 1], [150, 260, 3], [-150, 260, 0], [-300, 0, 4], [-150, -260, 2],
     [150, -260, 5]]
)  # fmt: skip
STD = np.array([0.5, 0.6, 0.4, 0.7, 0.5, 0.8, 0.6])  # per-node range std [m]


def _tdoa_ref(x, anchors):
    """Range differences and their Jacobian for one trial, written out loop by loop."""
    p = x[:3]
    r = [np.sqrt(np.sum((p - a) ** 2)) for a in anchors]
    hx = np.array([[r[n] - r[0]] for n in range(1, len(anchors))])
    jac = np.zeros((len(anchors) - 1, 6))
    for n in range(1, len(anchors)):
        jac[n - 1, :3] = (p - anchors[n]) / r[n] - (p - anchors[0]) / r[0]
    return hx, jac


def _r_ref(std):
    return np.diag(std[1:] ** 2) + std[0] ** 2 * np.ones((len(std) - 1, len(std) - 1))


def _measure(rng, x, anchors, std, alt_std=1.0):
    r = np.linalg.norm(x[:3] - anchors, axis=1) + std * rng.standard_normal(len(anchors))
    return r[1:] - r[0], x[2] + alt_std * rng.standard_normal()


def test_transition_and_process_noise_against_van_loan():
    dt, q = 0.37, 2.5
    f = cv_transition(dt)[0]
    a = np.zeros((6, 6))
    a[:3, 3:] = np.eye(3)
    np.testing.assert_allclose(f, scipy.linalg.expm(a * dt), atol=TOL_VAN_LOAN)
    g = np.zeros((6, 3))
    g[3:] = np.eye(3)
    m = np.block([[-a, q * g @ g.T], [np.zeros((6, 6)), a.T]]) * dt
    e = scipy.linalg.expm(m)
    q_vl = e[6:, 6:].T @ e[:6, 6:]
    np.testing.assert_allclose(cv_process_noise(dt, q)[0], q_vl, atol=TOL_VAN_LOAN)


def test_tdoa_jacobian_finite_difference():
    x = np.array([[20.0, -35.0, 30.0, 1, 2, 3]])
    mask = np.ones((1, 7), dtype=bool)
    hx, jac = tdoa_model(x[:, :3], NODES[None], mask)
    h_ref, j_ref = _tdoa_ref(x[0], NODES)
    np.testing.assert_allclose(hx[0], h_ref[:, 0], atol=1e-12)
    np.testing.assert_allclose(jac[0], j_ref, atol=1e-12)
    eps = 1e-4
    for i in range(3):
        d = np.zeros(3)
        d[i] = eps
        fd = (tdoa_model(x[:, :3] + d, NODES[None], mask)[0]
              - tdoa_model(x[:, :3] - d, NODES[None], mask)[0]) / (2 * eps)  # fmt: skip
        np.testing.assert_allclose(jac[0, :, i], fd[0], atol=TOL_FD)


def test_covariance_has_the_common_reference_term_and_masks():
    mask = np.array([[True, True, False, True]])
    std = np.array([[2.0, 1.0, 9.0, 3.0]])
    r = tdoa_covariance(std, mask)[0]
    want = np.array([[4 + 1, 0, 4], [0, 1, 0], [4, 0, 4 + 9]])
    np.testing.assert_allclose(r, want, atol=0)


H_ALT = np.array([[0, 0, 1.0, 0, 0, 0]])


def _filterpy_run(x0, p0, steps, anchors, std, q, alt_std):
    from filterpy.common import Q_continuous_white_noise
    from filterpy.kalman import ExtendedKalmanFilter

    kf = ExtendedKalmanFilter(dim_x=6, dim_z=len(anchors) - 1)
    kf.x = x0.reshape(6, 1).copy()
    kf.P = p0.copy()
    out = []
    for dt, rd, h in steps:
        f = np.eye(6)
        f[:3, 3:] = dt * np.eye(3)
        kf.F = f
        kf.Q = Q_continuous_white_noise(2, dt, q, block_size=3, order_by_dim=False)
        kf.predict()
        kf.update(
            rd.reshape(-1, 1),
            lambda x: _tdoa_ref(x[:, 0], anchors)[1],
            lambda x: _tdoa_ref(x[:, 0], anchors)[0],
            R=_r_ref(std),
        )
        kf.update(np.array([[h]]), lambda x: H_ALT, lambda x: x[2:3], R=np.array([[alt_std**2]]))
        out.append((kf.x[:, 0].copy(), kf.P.copy()))
    return out


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.slow
def test_single_trial_equals_filterpy_and_masks_equal_the_reduced_problem(backend):
    """Trial 0 uses all 7 nodes, trial 1 only 5 (padding holds NaN): each equals filterpy."""
    rng = np.random.default_rng(12)
    q, alt_std = 0.8, 1.0
    x_true = np.array([10.0, -20.0, 30.0, 8.0, 3.0, 0.0])
    x0 = x_true + np.array([1.5, -2.0, 1.0, -3.0, 2.0, 1.0])
    p0 = np.diag([5.0, 5, 5, 100, 100, 100])
    keep = np.array([0, 1, 3, 4, 6])
    params = EkfParams(q, gate_probability=None, backend=backend)
    ekf = TdoaEkf(np.stack([x0, x0]), np.stack([p0, p0]), params)
    steps_full, steps_sub = [], []
    t_dt = [0.1, 0.1, 0.25, 0.05, 0.1, 0.3, 0.1, 0.1]  # variable steps [s]
    results = []
    for dt in t_dt:
        x_true = cv_transition(dt)[0] @ x_true
        rd_full, h = _measure(rng, x_true, NODES, STD)
        rd_sub, _ = _measure(rng, x_true, NODES[keep], STD[keep])
        steps_full.append((dt, rd_full, h))
        steps_sub.append((dt, rd_sub, h))
        anchors = np.stack([NODES, NODES])
        anchors[1, : len(keep)] = NODES[keep]
        anchors[1, len(keep) :] = np.nan
        rd = np.stack([rd_full, np.r_[rd_sub, np.full(2, np.nan)]])
        std = np.stack([STD, np.r_[STD[keep], np.full(2, np.nan)]])
        mask = np.ones((2, 7), dtype=bool)
        mask[1, len(keep) :] = False
        ekf.predict(dt)
        acc, _ = ekf.update_tdoa(anchors, rd, std, mask)
        assert acc.all()
        ekf.update_altitude(np.array([h, h]), alt_std)
        results.append((ekf.x.copy(), ekf.P.copy()))
    ref_full = _filterpy_run(x0, p0, steps_full, NODES, STD, q, alt_std)
    ref_sub = _filterpy_run(x0, p0, steps_sub, NODES[keep], STD[keep], q, alt_std)
    for (x, p), (xf, pf), (xs, ps) in zip(results, ref_full, ref_sub, strict=True):
        np.testing.assert_allclose(x[0], xf, atol=TOL_FILTERPY, rtol=0)
        np.testing.assert_allclose(p[0], pf, atol=TOL_FILTERPY, rtol=0)
        np.testing.assert_allclose(x[1], xs, atol=TOL_FILTERPY, rtol=0)
        np.testing.assert_allclose(p[1], ps, atol=TOL_FILTERPY, rtol=0)


def _simulate_truth_and_filter(rng, n_t, n_e, dt, q, p0, outlier=None):
    """Truth drawn from the filter's own model; returns NEES [E, T] and the gate flags."""
    m0 = np.array([0.0, 0.0, 30.0, 5.0, 0.0, 0.0])
    x = m0 + rng.standard_normal((n_t, 6)) @ np.linalg.cholesky(p0).T
    ekf = TdoaEkf(np.tile(m0, (n_t, 1)), np.tile(p0, (n_t, 1, 1)), EkfParams(q))
    lq = np.linalg.cholesky(cv_process_noise(dt, q)[0])
    f = cv_transition(dt)[0]
    anchors = np.broadcast_to(NODES, (n_t, *NODES.shape))
    std = np.broadcast_to(STD, (n_t, 7))
    nees, accepted = [], []
    for e in range(n_e):
        x = x @ f.T + rng.standard_normal((n_t, 6)) @ lq.T
        r = np.linalg.norm(x[:, None, :3] - NODES, axis=2) + STD * rng.standard_normal((n_t, 7))
        rd = r[:, 1:] - r[:, :1]
        if outlier is not None and e == outlier:
            rd[0, 0] += 100.0
        h = x[:, 2] + rng.standard_normal(n_t)
        ekf.predict(dt)
        before = (ekf.x.copy(), ekf.P.copy())
        acc, _ = ekf.update_tdoa(anchors, rd, std)
        accepted.append(acc)
        if outlier is not None and e == outlier:
            np.testing.assert_array_equal(ekf.x[~acc], before[0][~acc])
            np.testing.assert_array_equal(ekf.P[~acc], before[1][~acc])
        ekf.update_altitude(h, 1.0)
        err = x - ekf.x
        nees.append(np.einsum("ti,ti->t", err, np.linalg.solve(ekf.P, err[..., None])[..., 0]))
    return np.array(nees), np.array(accepted)


def test_nees_consistency():
    n_t, n_e = 400, 40
    p0 = np.diag([4.0, 4, 4, 9, 9, 9])
    nees, acc = _simulate_truth_and_filter(np.random.default_rng(21), n_t, n_e, 0.1, 1.0, p0)
    lo, hi = stats.chi2.ppf([0.025, 0.975], 6 * n_t) / n_t
    mean = nees.mean(axis=1)
    assert np.mean((mean >= lo) & (mean <= hi)) >= MIN_IN_BAND, mean
    # The gate at 99.9 % rejects about 0.1 % of consistent updates.
    assert acc.mean() > 0.995


def test_gate_rejects_an_injected_outlier():
    p0 = np.diag([4.0, 4, 4, 9, 9, 9])
    _, acc = _simulate_truth_and_filter(np.random.default_rng(5), 50, 8, 0.1, 1.0, p0, outlier=6)
    assert not acc[6, 0]
    assert acc[6, 1:].mean() > 0.95
    assert acc[:6, 0].all()  # the same trial was accepted before


def test_gate_threshold_values():
    thr = gate_threshold(0.999, 4)
    assert thr[0] == np.inf
    np.testing.assert_allclose(thr[1:], [10.8276, 13.8155, 16.2662, 18.4668], atol=1e-4)


def test_from_position_prior_and_errors():
    f = TdoaEkf.from_position(np.zeros((2, 3)), 2.0, EkfParams(velocity_std=5.0))
    np.testing.assert_allclose(np.diag(f.P[1]), [4, 4, 4, 25, 25, 25])
    assert np.all(f.x[:, 3:] == 0)
    with pytest.raises(ValueError, match="accel_psd"):
        EkfParams(accel_psd=0.0)
    with pytest.raises(ValueError, match="gate_probability"):
        EkfParams(gate_probability=1.0)
    with pytest.raises(ValueError, match="manoeuvre_psd"):
        EkfParams(manoeuvre_psd=-1.0)
    assert EkfParams().reset_after == 2 and EkfParams(manoeuvre_psd=0).manoeuvre_psd == 0


def test_reset_restarts_only_the_chosen_trials():
    f = TdoaEkf(np.arange(12.0).reshape(2, 6), np.tile(np.eye(6) * 7, (2, 1, 1)))
    f.reset(np.array([False, True]), np.array([[1.0, 2, 3], [4.0, 5, 6]]), 2.0)
    np.testing.assert_array_equal(f.x[0], np.arange(6.0))
    np.testing.assert_array_equal(f.x[1], [4, 5, 6, 0, 0, 0])
    np.testing.assert_array_equal(np.diag(f.P[1]), [4, 4, 4, 100, 100, 100])
    np.testing.assert_array_equal(f.P[0], np.eye(6) * 7)
    f.reset(np.array([True, False]), np.array([[np.nan, 0, 0], [0.0, 0, 0]]), 2.0)
    np.testing.assert_array_equal(f.x[0], np.arange(6.0))  # no fix, no reset
    with pytest.raises(ValueError, match="reset_after"):
        EkfParams(reset_after=0)


# ----------------------------------------------------- compiled kernels vs numpy reference


def _random_epochs(rng, n_t, n, n_e):
    """Random epochs of a batch: used-node masks of every size (0 to N-1 range
    differences, the reference masked in a few trials), NaN in the padding of half the
    trials, 5 % outliers of 10-60 m, per-trial steps, missing altimeter readings and fixes."""
    nodes = rng.uniform(-250.0, 250.0, (n_t, n, 3))
    nodes[..., 2] = rng.uniform(0.0, 6.0, (n_t, n))
    pos = np.c_[rng.uniform(-60, 60, (n_t, 2)), rng.uniform(20, 60, n_t)]
    truth = np.c_[pos, rng.normal(0.0, 6.0, (n_t, 3))]
    for _ in range(n_e):
        dt = rng.uniform(0.02, 0.5, n_t)
        truth[:, :3] += dt[:, None] * truth[:, 3:]
        mask = rng.random((n_t, n)) < rng.uniform(0.1, 1.0, n_t)[:, None]
        mask[:, 0] = rng.random(n_t) < 0.95
        std = rng.uniform(0.2, 3.0, (n_t, n))
        r = np.linalg.norm(truth[:, None, :3] - nodes, axis=2) + std * rng.standard_normal((n_t, n))
        rd = r[:, 1:] - r[:, :1]
        out = rng.random(rd.shape) < 0.05
        rd[out] += rng.uniform(10.0, 60.0, out.sum())
        a = nodes.copy()
        pad = ~mask & (np.arange(n_t) % 2 == 1)[:, None]
        a[pad] = np.nan
        std[pad] = np.nan
        rd[pad[:, 1:]] = np.nan
        h = truth[:, 2] + rng.standard_normal(n_t)
        h[rng.random(n_t) < 0.25] = np.nan
        fix = truth[:, :3] + rng.standard_normal((n_t, 3))
        fix[rng.random(n_t) < 0.1] = np.nan
        yield dt, a, rd, std, mask, h, fix


def _pair(params, n_t, rng):
    start = np.c_[rng.uniform(-60, 60, (n_t, 2)), rng.uniform(20, 60, n_t)]
    return [
        TdoaEkf.from_position(start, 3.0, dataclasses.replace(params, backend=b)) for b in BACKENDS
    ]


def _assert_same(fa, fb):
    """Bit for bit: both backends do the same operations in the same order."""
    np.testing.assert_array_equal(fa.x, fb.x)
    np.testing.assert_array_equal(fa.P, fb.P)


@pytest.mark.parametrize(
    "params",
    [
        EkfParams(reset_after=2),
        EkfParams(gate_probability=None),
        EkfParams(accel_psd=5.0, position_std=2.0, gate_probability=0.9, reset_after=1),
        EkfParams(manoeuvre_psd=0.0, reset_after=None),
    ],
    ids=["gate-reset", "no-gate", "tight-gate-position-std", "no-manoeuvre-no-reset"],
)
@pytest.mark.slow
def test_compiled_step_equals_the_numpy_reference(params):
    """Epoch after epoch on random batches: the same gate decisions, resets and miss
    counts, and the same bits of states, covariances and NIS; and the batch did exercise
    every branch."""
    rng = np.random.default_rng(31)
    n_t, n = 120, 9
    fa, fb = _pair(params, n_t, rng)
    assert fa.compiled and not fb.compiled
    seen = dict(rejected=0, reset=0, no_nis=0, no_alt=0, manoeuvre=0)
    for dt, a, rd, std, mask, h, fix in _random_epochs(rng, n_t, n, 30):
        ra, na, sa = fa.step(dt, a, rd, std, mask, h, 1.5, fix, 3.0)
        rb, nb, sb = fb.step(dt, a, rd, std, mask, h, 1.5, fix, 3.0)
        np.testing.assert_array_equal(ra, rb)
        np.testing.assert_array_equal(sa, sb)
        np.testing.assert_array_equal(fa.misses, fb.misses)
        np.testing.assert_array_equal(fa.manoeuvre, fb.manoeuvre)
        np.testing.assert_array_equal(na, nb)  # NaN where NaN
        _assert_same(fa, fb)
        seen["rejected"] += int(np.sum(~ra & np.isfinite(na)))
        seen["reset"] += int(sa.sum())
        seen["no_nis"] += int(np.isnan(na).sum())
        seen["no_alt"] += int(np.isnan(h).sum())
        seen["manoeuvre"] += int(fa.manoeuvre.sum())
    gated = params.gate_probability is not None
    assert (seen["manoeuvre"] > 0) == (gated and params.manoeuvre_psd > 0), seen
    assert seen["no_nis"] > 0 and seen["no_alt"] > 0, seen
    assert (seen["rejected"] > 0) == (params.gate_probability is not None), seen
    assert (seen["reset"] > 0) == (params.reset_after is not None), seen


def test_compiled_methods_equal_the_numpy_reference():
    """predict (per-trial steps), update_tdoa and update_altitude called one by one."""
    rng = np.random.default_rng(32)
    fa, fb = _pair(EkfParams(), 80, rng)
    for dt, a, rd, std, mask, h, _ in _random_epochs(rng, 80, 7, 10):
        for f in (fa, fb):
            f.predict(dt)
        _assert_same(fa, fb)
        ra, na = fa.update_tdoa(a, rd, std, mask)
        rb, nb = fb.update_tdoa(a, rd, std, mask)
        np.testing.assert_array_equal(ra, rb)
        np.testing.assert_array_equal(na, nb)
        _assert_same(fa, fb)
        alt_std = rng.uniform(0.5, 2.0, 80)
        for f in (fa, fb):
            f.update_altitude(h, alt_std)
        _assert_same(fa, fb)
    # No mask and a scalar step: every node used.
    fa.predict(0.1), fb.predict(0.1)
    ra, na = fa.update_tdoa(np.nan_to_num(a), np.nan_to_num(rd), np.nan_to_num(std, nan=1.0))
    rb, nb = fb.update_tdoa(np.nan_to_num(a), np.nan_to_num(rd), np.nan_to_num(std, nan=1.0))
    np.testing.assert_array_equal(ra, rb)
    _assert_same(fa, fb)


def _textbook_update(x, p, a, z, s, mask):
    """One trial's TDoA update from the textbook formulas on its used rows (dense H, R,
    S^-1 by numpy.linalg), or None if it has no usable range difference."""
    ok = mask & np.all(np.isfinite(a), axis=1) & np.isfinite(s) & (s > 0)
    ok[1:] &= np.isfinite(z)
    if not ok[0] or ok[1:].sum() == 0:
        return None
    idx = np.flatnonzero(ok[1:]) + 1
    hx, h = _tdoa_ref(x, a[np.r_[0, idx]])
    r = _r_ref(s[np.r_[0, idx]])
    y = z[idx - 1] - hx[:, 0]
    sm = h @ p @ h.T + r
    k = p @ h.T @ np.linalg.inv(sm)
    ikh = np.eye(6) - k @ h
    return x + k @ y, ikh @ p @ ikh.T + k @ r @ k.T, y @ np.linalg.solve(sm, y)


@pytest.mark.parametrize("backend", BACKENDS)
def test_tdoa_update_equals_the_textbook_formulas(backend):
    """Every trial of a random batch (masks of every size, NaN padding) against the dense
    textbook update of its used rows."""
    rng = np.random.default_rng(36)
    n_t = 60
    _, a, rd, std, mask, _, _ = next(_random_epochs(rng, n_t, 8, 1))
    x = np.c_[rng.uniform(-60, 60, (n_t, 2)), rng.uniform(20, 60, n_t), rng.normal(0, 5, (n_t, 3))]
    l = rng.normal(0.0, 1.0, (n_t, 6, 6))
    p = l @ l.transpose(0, 2, 1) + np.eye(6)
    f = TdoaEkf(x, p, EkfParams(gate_probability=None, backend=backend))
    acc, nis = f.update_tdoa(a, rd, std, mask)
    n_ref = 0
    for t in range(n_t):
        ref = _textbook_update(x[t], p[t], a[t], rd[t], std[t], mask[t])
        assert acc[t] == (ref is not None)
        if ref is None:
            np.testing.assert_array_equal(f.x[t], x[t])
            assert np.isnan(nis[t])
            continue
        n_ref += 1
        np.testing.assert_allclose(f.x[t], ref[0], atol=TOL_FILTERPY, rtol=0)
        np.testing.assert_allclose(f.P[t], ref[1], atol=TOL_FILTERPY, rtol=0)
        np.testing.assert_allclose(nis[t], ref[2], rtol=TOL_FILTERPY)
    assert 0 < n_ref < n_t


@pytest.mark.parametrize("backend", BACKENDS)
def test_padding_changes_no_bit(backend):
    """The same trials with masked nodes (NaN) interleaved give the same bits: the kernel
    loops over the used nodes only, the numpy path packs them to the front."""
    rng = np.random.default_rng(33)
    n_t, n, extra = 40, 6, 5
    epochs = list(_random_epochs(rng, n_t, n, 8))
    start = rng.uniform(-50, 50, (n_t, 3))
    f_a = TdoaEkf.from_position(start, 3.0, EkfParams(reset_after=2, backend=backend))
    f_b = TdoaEkf.from_position(start, 3.0, EkfParams(reset_after=2, backend=backend))
    # Node 0 stays first, the others keep their order, the padding goes between them.
    where = np.r_[0, np.sort(rng.choice(np.arange(1, n + extra), n - 1, replace=False))]
    for dt, a, rd, std, mask, h, fix in epochs:
        ap = np.full((n_t, n + extra, 3), np.nan)
        sp = np.full((n_t, n + extra), np.nan)
        mp = np.zeros((n_t, n + extra), dtype=bool)
        zp = np.full((n_t, n + extra), np.nan)
        ap[:, where], sp[:, where], mp[:, where] = a, std, mask
        zp[:, where] = np.c_[np.zeros(n_t), rd]
        out_a = f_a.step(dt, a, rd, std, mask, h, 1.0, fix, 3.0)
        out_b = f_b.step(dt, ap, zp[:, 1:], sp, mp, h, 1.0, fix, 3.0)
        for u, v in zip(out_a, out_b, strict=True):
            np.testing.assert_array_equal(u, v)
        np.testing.assert_array_equal(f_a.x, f_b.x)
        np.testing.assert_array_equal(f_a.P, f_b.P)


@pytest.mark.parametrize("manoeuvre_psd", [0.0, 100.0], ids=["cruise-only", "manoeuvre"])
def test_numpy_step_is_the_composition_of_the_methods(manoeuvre_psd):
    """step = predict, update_tdoa, and where the gate refused a formed update the
    manoeuvre retry (predict from the previous state with the manoeuvre PSD, update
    again; its prediction stands if refused), update_altitude, reset."""
    rng = np.random.default_rng(34)
    params = EkfParams(reset_after=1, manoeuvre_psd=manoeuvre_psd, backend="numpy")
    start = rng.uniform(-50, 50, (30, 3))
    f, g = (TdoaEkf.from_position(start, 3.0, params) for _ in range(2))
    retried = 0
    for dt, a, rd, std, mask, h, fix in _random_epochs(rng, 30, 6, 6):
        acc, nis, reset = f.step(dt, a, rd, std, mask, h, 1.0, fix, 3.0)
        x0, p0 = g.x.copy(), g.P.copy()
        g.predict(dt)
        acc_g, nis_g = g.update_tdoa(a, rd, std, mask)
        man = ~acc_g & np.isfinite(nis_g) & (manoeuvre_psd > 0)
        for t in np.flatnonzero(man):
            h1 = TdoaEkf(x0[t : t + 1], p0[t : t + 1], params)
            h1.predict(dt[t], manoeuvre_psd)
            acc_g[t], nis_g[t] = (
                v[0]
                for v in h1.update_tdoa(
                    a[t : t + 1], rd[t : t + 1], std[t : t + 1], mask[t : t + 1]
                )
            )
            g.x[t], g.P[t] = h1.x[0], h1.P[0]
        retried += man.sum()
        g.update_altitude(h, 1.0)
        np.testing.assert_array_equal(f.manoeuvre, man)
        np.testing.assert_array_equal(acc, acc_g)
        np.testing.assert_array_equal(nis, nis_g)
        np.testing.assert_array_equal(reset, ~acc & np.all(np.isfinite(fix), axis=1))
        g.reset(reset, fix, 3.0)
        np.testing.assert_array_equal(f.x, g.x)
        np.testing.assert_array_equal(f.P, g.P)
    assert (retried > 0) == (manoeuvre_psd > 0)


def test_backend_default_errors_and_warm_up():
    assert EkfParams().backend == "numba"
    assert TdoaEkf.from_position(np.zeros((1, 3)), 1.0).compiled
    with pytest.raises(
        ValueError, match=r"^EkfParams.backend = 'cuda' must be one of \['numba', 'numpy'\]$"
    ):
        EkfParams(backend="cuda")
    f = TdoaEkf.from_position(np.zeros((2, 3)), 1.0)
    with pytest.raises(ValueError, match=r"^anchors must have shape \(2, N, 3\), got \(3, 4, 3\)$"):
        f.update_tdoa(np.zeros((3, 4, 3)), np.zeros((3, 3)), np.ones((3, 4)))
    with pytest.raises(ValueError, match="broadcast"):
        f.update_tdoa(np.ones((2, 4, 3)), np.zeros((2, 5)), np.ones((2, 4)))
    assert warm_up([EkfParams(backend="numpy")]) is False
    assert warm_up([]) is False
    assert warm_up([EkfParams(backend="numpy"), EkfParams()]) is True


def test_the_step_kernel_is_compiled_for_one_set_of_argument_types():
    """Read-only, broadcast or strided inputs are normalised before the kernel, so the
    warm-up's compile serves every later call (numba would compile again per new type)."""
    from hexloc.flight._ekf_jit import step_kernel

    warm_up()
    rng = np.random.default_rng(35)
    f = TdoaEkf.from_position(rng.uniform(-50, 50, (10, 3)), 3.0, EkfParams(reset_after=2))
    for dt, a, rd, std, mask, h, fix in _random_epochs(rng, 10, 6, 3):
        f.step(dt, a, rd, std, mask, h, 1.0, fix, 3.0)
        f.step(0.1, np.broadcast_to(a[:1], a.shape), rd[:, ::1].T.copy().T, std, None,
               np.broadcast_to(h[0], h.shape), np.ones(10), fix[::-1], 3.0)  # fmt: skip
    assert len(step_kernel.signatures) == 1, step_kernel.signatures


def test_a_tracker_kind_is_one_registration():
    """A new tracker kind is its parameters registered with a start function: the engine
    starts and steps it through the registry alone, and a config can name it."""
    from dataclasses import dataclass

    from hexloc import deployment
    from hexloc.config import TrackerConfig
    from hexloc.flight import FlightScenario, make_trajectory, simulate_flight
    from hexloc.flight.trackers import TRACKERS

    class HoldFix:
        """Reports the epoch's snapshot fix (a tracker that trusts every fix)."""

        clock_inputs = False

        def __init__(self, position):
            self.position = np.array(position, dtype=float)

        def step(self, dt, anchors, rd, std, mask, alt, alt_std, fix, fix_std):
            self.position = np.where(np.isfinite(fix), fix, self.position)
            n = self.position.shape[0]
            return np.ones(n, bool), np.full(n, np.nan), np.zeros(n, bool)

    @dataclass(frozen=True)
    class HoldParams:
        lag: int = 0

    TRACKERS.register("hold_test", start=lambda p, pos, std, ctx: HoldFix(pos))(HoldParams)
    try:
        assert TrackerConfig.model_validate({"name": "h", "kind": "hold_test"}).to_core() == (
            HoldParams()
        )
        rng = np.random.default_rng(0)
        nodes = deployment.draw_nodes(rng, deployment.hex_grid(60.0, 2), 2)
        traj = make_trajectory("line", rng, 2, height=30.0, rate=10.0, duration=2.0,
                               start=[-30.0, 0.0], heading=0.0, speed=10.0)  # fmt: skip
        sc = FlightScenario(spacing=60.0, h_nominal=30.0)
        res = simulate_flight(rng, nodes, traj, sc, trackers={"hold": HoldParams()})
        key = ("alg1", "gauss_newton", "rssi")
        snap = res.errors(key, "snapshot")[0][:, 1:]
        held = res.errors(key, "hold")[0][:, 1:]
        np.testing.assert_allclose(held, snap)
    finally:
        TRACKERS.remove("hold_test")
