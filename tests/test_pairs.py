"""Pairwise TDoA: solve_pairs and the pairwise bound."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares

from hexloc.bounds import tdoa_crlb, tdoa_crlb_pairs
from hexloc.solvers import solve, solve_pairs
from hexloc.solvers.pairs import reduce_to_star

#: Relative agreement of a median error with a published value over 1,000 trials (the
#: median's standard error is about 2.5 % of it here).
MEDIAN_RTOL = 0.07
#: RMSE / root trace CRLB of an efficient estimator over 2,000 trials.
EFFICIENCY_RTOL = 0.08

ROOM = np.array(
    [
        [-2.5, -3.5, 0.5],
        [3.5, -3.5, 2.5],
        [3.5, 3.0, 0.5],
        [-2.5, 3.0, 2.5],
        [0.5, -3.5, 2.4],
        [3.5, 0.0, 0.6],
        [0.5, 3.0, 2.3],
        [-2.5, 0.0, 0.7],
    ]
)


def _rd(a, p, pairs):
    r = np.linalg.norm(a - p[:, None, :], axis=-1)
    return r[:, pairs[:, 1]] - r[:, pairs[:, 0]]


def _kit(t_n=1000, seed=0):
    """KIT-ISAS multilateration example: 100 sensors in [0, 10]^3 redrawn per trial,
    emitter (3, 1, 5), 1 m per-sensor range noise, start (9, 8, 2)."""
    rng = np.random.default_rng(seed)
    m = 100
    a = rng.uniform(0, 10, (t_n, m, 3))
    p = np.array([3.0, 1.0, 5.0])
    r = np.linalg.norm(a - p, axis=-1) + rng.normal(0, 1, (t_n, m))
    cons = np.stack([np.arange(m - 1), np.arange(1, m)], -1)
    star = np.stack([np.zeros(m - 1, int), np.arange(1, m)], -1)
    x0 = np.broadcast_to([9.0, 8.0, 2.0], (t_n, 3))
    return a, p, r, cons, star, x0


@pytest.mark.slow
def test_kit_isas_table_medians():
    """Median 3-D errors of the published example: 0.370 weighted, 0.452 unweighted on
    consecutive differences, 0.804 unweighted on the star."""
    a, p, r, cons, star, x0 = _kit()
    t_n = a.shape[0]

    def med(pairs, **kw):
        d = r[:, pairs[:, 1]] - r[:, pairs[:, 0]]
        s = solve_pairs("gauss_newton", a, pairs, d, x0=x0, **kw)
        assert s.converged.mean() > 0.98
        return np.nanmedian(np.linalg.norm(s.position - p, axis=1))

    assert med(cons, range_std=np.ones((t_n, 100))) == pytest.approx(0.370, rel=MEDIAN_RTOL)
    assert med(cons) == pytest.approx(0.452, rel=MEDIAN_RTOL)
    assert med(star) == pytest.approx(0.804, rel=MEDIAN_RTOL)


@pytest.mark.slow
def test_redundant_connected_set_equals_its_star():
    """All 28 ordered pairs of 8 anchors with per-anchor errors give the star's estimate."""
    rng = np.random.default_rng(1)
    t_n = 200
    a = np.broadcast_to(ROOM, (t_n, 8, 3)).copy()
    p = rng.uniform([-2, -3, 0.5], [3, 2.5, 2.2], (t_n, 3))
    s = rng.uniform(0.05, 0.2, (t_n, 8))
    r = np.linalg.norm(a - p[:, None], axis=-1) + s * rng.normal(size=(t_n, 8))
    full = np.array([(i, j) for i in range(8) for j in range(8) if i < j])
    star = np.stack([np.zeros(7, int), np.arange(1, 8)], -1)
    x0 = p + rng.normal(0, 0.5, (t_n, 3))
    for method in ("gauss_newton", "gd", "tukey"):
        one = solve_pairs(method, a, full, r[:, full[:, 1]] - r[:, full[:, 0]], range_std=s, x0=x0)
        ref = solve_pairs(method, a, star, r[:, 1:] - r[:, :1], range_std=s, x0=x0)
        both = one.converged & ref.converged
        assert both.mean() > 0.95
        np.testing.assert_allclose(one.position[both], ref.position[both], atol=2e-6)


@pytest.mark.slow
def test_star_pairs_with_node_errors_are_solve():
    rng = np.random.default_rng(2)
    t_n = 50
    a = np.broadcast_to(ROOM, (t_n, 8, 3)).copy()
    p = rng.uniform([-2, -3, 0.5], [3, 2.5, 2.2], (t_n, 3))
    r = np.linalg.norm(a - p[:, None], axis=-1) + 0.1 * rng.normal(size=(t_n, 8))
    star = np.stack([np.zeros(7, int), np.arange(1, 8)], -1)
    s = np.full((t_n, 8), 0.1)
    got = solve_pairs("gauss_newton", a, star, r[:, 1:] - r[:, :1], range_std=s, x0=p)
    ref = solve("gauss_newton", a, r[:, 1:] - r[:, :1], range_std=s, x0=p)
    np.testing.assert_allclose(got.position, ref.position, atol=1e-9)


def test_reduction_values_are_the_least_squares_star_differences():
    """Consistent pair values (per-node errors only) reduce to the exact star values."""
    rng = np.random.default_rng(3)
    r = rng.uniform(1, 9, (4, 6))
    pairs = np.array([[0, 1], [1, 2], [2, 3], [3, 4], [4, 5], [5, 0], [1, 4]])
    a = rng.uniform(0, 5, (4, 6, 3))
    a_s, d_s, _, m_s, order, groups = reduce_to_star(
        a, pairs, r[:, pairs[:, 1]] - r[:, pairs[:, 0]], np.ones((4, 6))
    )
    assert np.all(groups == 1) and m_s.all()
    rr = np.take_along_axis(r, order, axis=1)
    np.testing.assert_allclose(d_s, rr[:, 1:] - rr[:, :1], atol=1e-12)
    np.testing.assert_allclose(a_s, np.take_along_axis(a, order[..., None], 1))


def test_pair_crlb_node_errors_equals_star_bound():
    rng = np.random.default_rng(4)
    t_n = 20
    a = np.broadcast_to(ROOM, (t_n, 8, 3)).copy()
    p = rng.uniform([-2, -3, 0.5], [3, 2.5, 2.2], (t_n, 3))
    s = rng.uniform(0.05, 0.3, (t_n, 8))
    full = np.array([(i, j) for i in range(8) for j in range(8) if i != j])
    star = np.stack([np.zeros(7, int), np.arange(1, 8)], -1)
    ref = tdoa_crlb(a, p, s, altitude_std=0.05)
    for pairs in (full, star, np.stack([np.arange(7), np.arange(1, 8)], -1)):
        got = tdoa_crlb_pairs(a, pairs, p, range_std=s, altitude_std=0.05)
        np.testing.assert_allclose(got, ref, rtol=1e-8, atol=1e-14)


def test_pair_crlb_per_row_errors_is_the_star_bound_with_an_exact_reference():
    """Independent per-row errors on a star are the star model with a noiseless reference."""
    rng = np.random.default_rng(5)
    t_n = 10
    a = np.broadcast_to(ROOM, (t_n, 8, 3)).copy()
    p = rng.uniform([-2, -3, 0.5], [3, 2.5, 2.2], (t_n, 3))
    sp = rng.uniform(0.05, 0.3, (t_n, 7))
    star = np.stack([np.zeros(7, int), np.arange(1, 8)], -1)
    got = tdoa_crlb_pairs(a, star, p, pair_std=sp)
    ref = tdoa_crlb(a, p, np.concatenate([np.full((t_n, 1), 1e-9), sp], 1))
    np.testing.assert_allclose(got, ref, rtol=1e-6)


def test_per_row_least_squares_matches_scipy():
    rng = np.random.default_rng(6)
    t_n = 8
    pairs = np.array([(i, j) for i in range(8) for j in range(8) if i < j])
    p = rng.uniform([-2, -3, 0.5], [3, 2.5, 2.2], (t_n, 3))
    a = np.broadcast_to(ROOM, (t_n, 8, 3)).copy()
    sd = rng.uniform(0.05, 0.3, (t_n, len(pairs)))
    d = _rd(a, p, pairs) + sd * rng.normal(size=sd.shape)
    got = solve_pairs("gauss_newton", a, pairs, d, pair_std=sd, x0=p + 0.3, altitude=p[:, 2],
                      altitude_std=0.05)  # fmt: skip
    for t in range(t_n):

        def res(x, t=t):
            h = np.linalg.norm(x - ROOM[pairs[:, 1]], axis=1) - np.linalg.norm(
                x - ROOM[pairs[:, 0]], axis=1
            )
            return np.concatenate([(d[t] - h) / sd[t], [(p[t, 2] - x[2]) / 0.05]])

        ref = least_squares(res, p[t] + 0.3, xtol=1e-14, ftol=1e-14, gtol=1e-14).x
        np.testing.assert_allclose(got.position[t], ref, atol=1e-7)
    assert got.converged.all()


def test_per_row_least_squares_is_efficient():
    rng = np.random.default_rng(7)
    t_n = 2000
    pairs = np.array([(i, j) for i in range(8) for j in range(8) if i < j])
    p = np.broadcast_to([0.5, -0.2, 1.4], (t_n, 3))
    a = np.broadcast_to(ROOM, (t_n, 8, 3)).copy()
    sd = np.full((t_n, len(pairs)), 0.1)
    d = _rd(a, p, pairs) + sd * rng.normal(size=sd.shape)
    got = solve_pairs("gauss_newton", a, pairs, d, pair_std=sd, x0=p + 0.5)
    rmse = np.sqrt(np.mean(np.sum((got.position - p) ** 2, axis=1)))
    bound = np.sqrt(np.trace(tdoa_crlb_pairs(a[:1], pairs, p[:1], pair_std=sd[:1])[0]))
    assert rmse / bound == pytest.approx(1.0, rel=EFFICIENCY_RTOL)
    # the reported covariance is the bound at the estimate
    np.testing.assert_allclose(
        np.sqrt(np.trace(got.covariance, axis1=1, axis2=2)).mean(), bound, rtol=0.02
    )


@pytest.mark.parametrize("method", ["gd", "chan"])
@pytest.mark.parametrize("alt_std", [None, 0.02], ids=["no-altimeter", "altimeter"])
@pytest.mark.parametrize("sd", [0.01, 0.1])
def test_gd_and_chan_on_per_row_errors_sit_on_the_bound(method, alt_std, sd):
    """20 arbitrary ordered pairs of the room, independent per-row errors: the descent and
    Chan & Ho on the weighted star values reach the pairwise CRLB (chan within 10 %, its
    closed form's second-order terms; measured 0.98-1.04)."""
    rng = np.random.default_rng(11)
    t_n = 1000
    every = np.array([(i, j) for i in range(8) for j in range(8) if i != j])
    pairs = every[rng.permutation(len(every))[:20]]
    p = rng.uniform([-2, -3, 0.5], [3, 2.5, 2.0], (t_n, 3))
    a = np.broadcast_to(ROOM, (t_n, 8, 3)).copy()
    d = _rd(a, p, pairs) + sd * rng.normal(size=(t_n, len(pairs)))
    alt = None if alt_std is None else p[:, 2] + alt_std * rng.normal(size=t_n)
    x0 = p + rng.normal(0, 0.5, (t_n, 3))
    got = solve_pairs(method, a, pairs, d, pair_std=sd, x0=x0, altitude=alt,
                      altitude_std=alt_std)  # fmt: skip
    assert got.converged.all()
    rmse = np.sqrt(np.mean(np.sum((got.position - p) ** 2, axis=1)))
    crlb = tdoa_crlb_pairs(a, pairs, p, pair_std=sd, altitude_std=alt_std)
    ratio = rmse / np.sqrt(np.mean(np.trace(crlb, axis1=1, axis2=2)))
    assert ratio < (1 + EFFICIENCY_RTOL if method == "gd" else 1.1), ratio
    assert ratio > 1 - EFFICIENCY_RTOL


@pytest.mark.parametrize("method", ["gd", "chan"])
def test_per_row_errors_on_a_star_are_the_star_solver(method):
    """Pairs (0, n) with independent per-row errors are the star problem whose reference
    has no error of its own: the pairwise method gives the star solver's answer."""
    rng = np.random.default_rng(12)
    t_n = 50
    pairs = np.stack([np.zeros(7, int), np.arange(1, 8)], -1)
    p = rng.uniform([-2, -3, 0.5], [3, 2.5, 2.0], (t_n, 3))
    a = np.broadcast_to(ROOM, (t_n, 8, 3)).copy()
    sd = rng.uniform(0.02, 0.1, (t_n, 7))
    d = _rd(a, p, pairs) + sd * rng.normal(size=sd.shape)
    x0 = p + 0.3
    got = solve_pairs(method, a, pairs, d, pair_std=sd, x0=x0)
    std = np.concatenate([np.full((t_n, 1), 1e-9), sd], axis=1)
    ref = solve(method, a, d, range_std=std, x0=x0)
    np.testing.assert_allclose(got.position, ref.position, atol=1e-6)


def test_gd_on_per_row_errors_matches_scipy_and_comes_back_from_far():
    """The descent's minimum is SciPy's; from the KIT-ISAS start (9, 8, 2) on 100
    sensors every trial converges, to Gauss-Newton's estimate."""
    a, _, r, cons, _, x0 = _kit(t_n=200, seed=4)
    d = r[:, cons[:, 1]] - r[:, cons[:, 0]]
    gd = solve_pairs("gd", a, cons, d, pair_std=1.0, x0=x0)
    gn = solve_pairs("gauss_newton", a, cons, d, pair_std=1.0, x0=x0)
    assert gd.converged.mean() >= 0.995 and not np.any(gd.converged & ~np.isfinite(gd.cost))
    both = gd.converged & gn.converged
    np.testing.assert_allclose(gd.position[both], gn.position[both], atol=1e-4)
    for t in range(3):

        def res(x, t=t):
            h = np.linalg.norm(x - a[t, cons[:, 1]], axis=1) - np.linalg.norm(
                x - a[t, cons[:, 0]], axis=1
            )
            return d[t] - h

        ref = least_squares(res, x0[t], xtol=1e-14, ftol=1e-14, gtol=1e-14).x
        np.testing.assert_allclose(gd.position[t], ref, atol=1e-5)


@pytest.mark.parametrize("method", ["huber", "tukey", "fde"])
def test_robust_methods_refuse_gross_rows(method):
    """10 % of rows off by 2-5 m: the robust fix stays near the clean one."""
    rng = np.random.default_rng(8)
    t_n = 300
    pairs = np.array([(i, j) for i in range(8) for j in range(8) if i != j])
    p = rng.uniform([-2, -3, 0.5], [3, 2.5, 2.2], (t_n, 3))
    a = np.broadcast_to(ROOM, (t_n, 8, 3)).copy()
    d = _rd(a, p, pairs) + 0.1 * rng.normal(size=(t_n, len(pairs)))
    bad = rng.random(d.shape) < 0.1
    d = d + bad * rng.choice([-1, 1], d.shape) * rng.uniform(2, 5, d.shape)
    x0 = np.broadcast_to(ROOM.mean(0), (t_n, 3))
    plain = solve_pairs("gauss_newton", a, pairs, d, pair_std=0.1, x0=x0)
    robust = solve_pairs(method, a, pairs, d, pair_std=0.1, x0=x0)
    e_p = np.linalg.norm(plain.position - p, axis=1)
    e_r = np.linalg.norm(robust.position - p, axis=1)
    assert np.nanmedian(e_p) > 0.2
    assert np.nanmedian(e_r) < 0.06
    assert np.nanpercentile(e_r, 95) < 0.15
    assert robust.n_excluded.mean() == pytest.approx(bad.sum(1).mean(), rel=0.25)


@pytest.mark.parametrize("method", ["gauss_newton", "tukey", "fde", "gd", "chan"])
def test_too_few_or_unconnected_rows_are_unconverged_not_an_error(method):
    """One to five random pairs of the room (often fewer rows than unknowns, or pairs in
    unconnected groups): every call returns, and a fix whose rows cannot determine it is
    not reported as converged."""
    rng = np.random.default_rng(13)
    for _ in range(60):
        pairs = np.array([rng.choice(8, 2, replace=False) for _ in range(rng.integers(1, 6))])
        p = rng.uniform([-2, -3, 0.5], [3, 2.5, 2.0], (4, 3))
        a = np.broadcast_to(ROOM, (4, 8, 3))
        got = solve_pairs(method, a, pairs, _rd(a, p, pairs), pair_std=0.1, x0=p + 0.2)
        if len(pairs) < 3:
            assert not got.converged.any()
        assert np.all(np.isfinite(got.covariance[got.converged]))


def test_unbatched_call_and_errors():
    p = np.array([0.5, 0.2, 1.2])
    pairs = np.array([[0, 1], [1, 2], [2, 3], [3, 4], [4, 5], [5, 6], [6, 7]])
    d = _rd(ROOM[None], p[None], pairs)[0]
    sol = solve_pairs("tukey", ROOM, pairs, d, pair_std=np.full(7, 0.1), x0=np.zeros(3))
    assert sol.position.shape == (3,) and sol.covariance.shape == (3, 3)
    np.testing.assert_allclose(sol.position, p, atol=1e-6)
    with pytest.raises(ValueError, match="with itself"):
        solve_pairs("gauss_newton", ROOM, [[0, 0], [1, 2]], [0.0, 1.0], x0=np.zeros(3))
    with pytest.raises(ValueError, match=r"outside 0\.\.7"):
        solve_pairs("gauss_newton", ROOM, [[0, 9], [1, 2]], [0.0, 1.0], x0=np.zeros(3))
    with pytest.raises(ValueError, match="unconnected"):
        solve_pairs("gauss_newton", ROOM, [[0, 1], [2, 3], [4, 5], [6, 7]], np.zeros(4),
                    range_std=np.ones(8), x0=np.zeros(3))  # fmt: skip
    with pytest.raises(ValueError, match="per-anchor errors"):
        solve_pairs("pseudorange", ROOM, pairs, d, pair_std=0.1, x0=np.zeros(3))
    with pytest.raises(ValueError, match="no option 'xtol'"):
        solve_pairs("gd", ROOM, pairs, d, pair_std=0.1, x0=np.zeros(3), xtol=1e-3)
    with pytest.raises(ValueError, match="needs altitude"):
        solve_pairs("chan_altitude", ROOM, pairs, d, pair_std=0.1, x0=np.zeros(3))
    with pytest.raises(ValueError, match="not both"):
        solve_pairs("gauss_newton", ROOM, pairs, d, pair_std=0.1, range_std=np.ones(8),
                    x0=np.zeros(3))  # fmt: skip
