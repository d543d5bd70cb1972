r"""Compiled kernel of the pseudo-range solvers (:mod:`hexloc.solvers.robust`, numba).

One kernel for the four methods (``kind`` 0 plain, 1 Huber, 2 Tukey, 3 fault detection and
exclusion), so it compiles once, on first use of any of them. Per trial it packs the used
nodes (:func:`hexloc.solvers._kernels.begin_trial`, the solvers' shared prologue), works on
:math:`\boldsymbol\theta = (x, y, z, b_0)` with the residuals
:math:`e_n = \rho_n - \lVert\mathbf{x} - \mathbf{a}_n\rVert - b_0` of every used node
(:math:`\rho_0 = 0`, :math:`\rho_n = r_n - r_0` measured) and the weighted cost

.. math:: f(\boldsymbol\theta) = \sum_n \omega_n s_n^{-2} e_n^2
          + (z - h_{meas})^2 / \sigma_h^2

with robust weights :math:`\omega_n` (1, Huber's, Tukey's, or 0/1 for excluded nodes),
minimised by Levenberg-Marquardt-damped Gauss-Newton with the rules of
:mod:`hexloc.solvers.gauss_newton` (cancellation-free cost change, acceptance iff the cost
does not increase, damping x10 / /10, stop on a small step, a stall or ``max_iter``).
For the M-estimators the weights are recomputed from the current residuals before every
step (iteratively reweighted least squares); each step is accepted or rejected under
fixed weights. Then the final checks (run-away, identifiability of the position after
eliminating :math:`b_0`) as for every solver.
"""

from __future__ import annotations

import math

import numpy as np

from hexloc._jit import drop_stale_caches, njit
from hexloc.solvers._kernels import (
    begin_trial,
    cholesky,
    identifiable,
    next_damping,
    norm3,
    trial_outputs,
)

#: Method codes of :func:`robust_kernel`.
PLAIN, HUBER, TUKEY, FDE = 0, 1, 2, 3


@njit(cache=True, error_model="numpy", helper=True)
def _ranges(m, a, rho, x, d, r, e):
    """d = x - a_n, r = |d|, e = rho - r - b for the m used nodes."""
    for k in range(m):
        d[k, 0] = x[0] - a[k, 0]
        d[k, 1] = x[1] - a[k, 1]
        d[k, 2] = x[2] - a[k, 2]
        r[k] = math.sqrt(d[k, 0] * d[k, 0] + d[k, 1] * d[k, 1] + d[k, 2] * d[k, 2])
        e[k] = rho[k] - r[k] - x[3]


@njit(cache=True, error_model="numpy", helper=True)
def _restore(m, a, rho, x, x_keep, d, r, e):
    """Undo an exclusion's fit: the state back to ``x_keep`` and its ranges (element-wise:
    a slice assignment compiles numba's shape-error path)."""
    for i in range(4):
        x[i] = x_keep[i]
    _ranges(m, a, rho, x, d, r, e)


@njit(cache=True, error_model="numpy", helper=True)
def _sums(m, d, r, e, ww, x, has_alt, alt, aw, g, big):
    """Cost, half gradient g [4] and Gauss-Newton matrix big [4, 4] for the weights
    ``ww`` (robust weight times s_n^-2) from stored d, r, e."""
    cost = 0.0
    g0 = g1 = g2 = g3 = 0.0
    a00 = a01 = a02 = a03 = a11 = a12 = a13 = a22 = a23 = a33 = 0.0
    for k in range(m):
        wk = ww[k]
        if wk == 0.0:
            continue
        inv = -1.0 / r[k]
        j0 = d[k, 0] * inv
        j1 = d[k, 1] * inv
        j2 = d[k, 2] * inv
        ek = e[k]
        we = wk * ek
        cost += we * ek
        g0 += we * j0
        g1 += we * j1
        g2 += we * j2
        g3 -= we
        wj0 = wk * j0
        wj1 = wk * j1
        wj2 = wk * j2
        a00 += wj0 * j0
        a01 += wj0 * j1
        a02 += wj0 * j2
        a03 -= wj0
        a11 += wj1 * j1
        a12 += wj1 * j2
        a13 -= wj1
        a22 += wj2 * j2
        a23 -= wj2
        a33 += wk
    if has_alt:
        dz = x[2] - alt
        cost += aw * dz * dz
        g2 += aw * dz
        a22 += aw
    g[0], g[1], g[2], g[3] = g0, g1, g2, g3
    big[0, 0], big[0, 1], big[0, 2], big[0, 3] = a00, a01, a02, a03
    big[1, 0], big[1, 1], big[1, 2], big[1, 3] = a01, a11, a12, a13
    big[2, 0], big[2, 1], big[2, 2], big[2, 3] = a02, a12, a22, a23
    big[3, 0], big[3, 1], big[3, 2], big[3, 3] = a03, a13, a23, a33
    return cost


@njit(cache=True, error_model="numpy", helper=True)
def _factor4(big, damping, low, sc):
    """Cholesky factor of the Jacobi-scaled (A + damping diag A) into ``low``, the scale
    diag(A)^-1/2 into ``sc``; False if A is not finite and positive definite."""
    for i in range(4):
        if not (big[i, i] > 0 and math.isfinite(big[i, i])):
            return False
        sc[i] = 1.0 / math.sqrt(big[i, i])
    for i in range(4):
        for j in range(i + 1):
            low[i, j] = 1.0 + damping if i == j else big[i, j] * sc[i] * sc[j]
    return cholesky(low, 4)


@njit(cache=True, error_model="numpy", helper=True)
def _back4(low, sc, b, out):
    """out = (scaled factor) solve of A out = b, after :func:`_factor4`."""
    y0 = b[0] * sc[0] / low[0, 0]
    y1 = (b[1] * sc[1] - low[1, 0] * y0) / low[1, 1]
    y2 = (b[2] * sc[2] - low[2, 0] * y0 - low[2, 1] * y1) / low[2, 2]
    y3 = (b[3] * sc[3] - low[3, 0] * y0 - low[3, 1] * y1 - low[3, 2] * y2) / low[3, 3]
    x3 = y3 / low[3, 3]
    x2 = (y2 - low[3, 2] * x3) / low[2, 2]
    x1 = (y1 - low[2, 1] * x2 - low[3, 1] * x3) / low[1, 1]
    x0 = (y0 - low[1, 0] * x1 - low[2, 0] * x2 - low[3, 0] * x3) / low[0, 0]
    out[0] = x0 * sc[0]
    out[1] = x1 * sc[1]
    out[2] = x2 * sc[2]
    out[3] = x3 * sc[3]
    return (
        math.isfinite(out[0])
        and math.isfinite(out[1])
        and math.isfinite(out[2])
        and math.isfinite(out[3])
    )


@njit(cache=True, error_model="numpy", helper=True)
def _solve4(big, g, damping, low, sc, neg, out):
    """(A + damping diag A) out = -g, Jacobi-scaled Cholesky; False if not SPD/finite."""
    if not _factor4(big, damping, low, sc):
        return False
    for i in range(4):
        neg[i] = -g[i]
    return _back4(low, sc, neg, out)


@njit(cache=True, error_model="numpy", helper=True)
def _weights(kind, m, e, wn, sn, active, tune, ww):
    """ww = robust weight * s_n^-2 from the residuals e (sn = s_n^-1); returns the number
    of nodes with ww > 0."""
    n_pos = 0
    for k in range(m):
        om = 1.0 if active[k] else 0.0
        if active[k] and kind != PLAIN:
            z = abs(e[k]) * sn[k]
            if kind == HUBER:
                om = 1.0 if z <= tune else tune / z
            else:
                u = z / tune
                om = (1.0 - u * u) ** 2 if u < 1.0 else 0.0
        ww[k] = om * wn[k]
        if ww[k] > 0.0:
            n_pos += 1
    return n_pos


@njit(cache=True, error_model="numpy", helper=True)
def _fit(kind, tune, m, a, rho, wn, sn, active, x, has_alt, alt, aw, max_iter, xtol, lambda_max,
         min_nodes, bufs):  # fmt: skip
    """LM-damped Gauss-Newton (IRLS for Huber/Tukey) from x [4], updated in place.

    The buffers d, r, e (``bufs[:3]``) must hold the ranges and residuals at x on entry,
    and hold them at the returned x on exit.

    Returns (iterations, status): status 1 converged, 0 not (max_iter, stall), -1 too few
    nodes with positive weight (x is then left where that happened).
    """
    d, r, e, d_new, r_new, e_new, ww, g, big, low, step0, step, x_new, sc, neg = bufs
    lam = 0.0
    its = 0
    if _weights(kind, m, e, wn, sn, active, tune, ww) < min_nodes:
        return its, -1
    for it in range(max_iter):
        if kind != PLAIN and it > 0:
            if _weights(kind, m, e, wn, sn, active, tune, ww) < min_nodes:
                return its, -1
        _sums(m, d, r, e, ww, x, has_alt, alt, aw, g, big)
        its += 1
        ok0 = _solve4(big, g, 0.0, low, sc, neg, step0)
        tol = xtol * (1.0 + math.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2] + x[3] * x[3]))
        small = (
            ok0 and math.sqrt(step0[0] ** 2 + step0[1] ** 2 + step0[2] ** 2 + step0[3] ** 2) <= tol
        )
        ok = ok0
        if lam > 0 and not small:
            ok = _solve4(big, g, lam, low, sc, neg, step)
        else:
            for i in range(4):
                step[i] = step0[i]
        if not ok:
            return its, 0
        for i in range(4):
            x_new[i] = x[i] + step[i]
        _ranges(m, a, rho, x_new, d_new, r_new, e_new)
        # f(x_new) - f(x) under the same weights, without cancellation:
        # e' - e = -(r' - r) - step_b, r' - r = s.(2(x' - a) - s)/(r' + r).
        ss = step[0] * step[0] + step[1] * step[1] + step[2] * step[2]
        change = 0.0
        for k in range(m):
            if ww[k] == 0.0:
                continue
            sd = step[0] * d_new[k, 0] + step[1] * d_new[k, 1] + step[2] * d_new[k, 2]
            de = -(2.0 * sd - ss) / (r_new[k] + r[k]) - step[3]
            change += ww[k] * de * (e_new[k] + e[k])
        if has_alt:
            s_z = x_new[2] - x[2]
            change += aw * s_z * (x_new[2] + x[2] - 2.0 * alt)
        accept = change <= 0.0
        if accept:
            for i in range(4):
                x[i] = x_new[i]
            for k in range(m):
                r[k] = r_new[k]
                e[k] = e_new[k]
                for c in range(3):
                    d[k, c] = d_new[k, c]
        lam = next_damping(lam, accept)
        if small:
            return its, 1
        if lam > lambda_max:
            return its, 0
    return its, 0


@njit(cache=True, error_model="numpy", helper=True)
def _position_trace(big):
    """Trace of the position block of big^-1 [m^2]: tr((A_xx - a_xb a_xb^T / a_bb)^-1),
    the common offset eliminated; inf where that matrix is not positive definite."""
    bb = big[3, 3]
    if not bb > 0:
        return np.inf
    n00 = big[0, 0] - big[0, 3] * big[0, 3] / bb
    n01 = big[0, 1] - big[0, 3] * big[1, 3] / bb
    n02 = big[0, 2] - big[0, 3] * big[2, 3] / bb
    n11 = big[1, 1] - big[1, 3] * big[1, 3] / bb
    n12 = big[1, 2] - big[1, 3] * big[2, 3] / bb
    n22 = big[2, 2] - big[2, 3] * big[2, 3] / bb
    c00 = n11 * n22 - n12 * n12
    c11 = n00 * n22 - n02 * n02
    c22 = n00 * n11 - n01 * n01
    det = n00 * c00 - n01 * (n01 * n22 - n12 * n02) + n02 * (n01 * n12 - n11 * n02)
    if not (det > 0 and math.isfinite(det)):
        return np.inf
    return (c00 + c11 + c22) / det


@njit(cache=True, error_model="numpy")
def robust_kernel(
    kind, anchors, range_diff, weights, ref_weight, x0, valid, mask, has_alt, altitude,
    alt_w, max_iter, xtol, start_tol, lambda_max, k_huber, c_tukey, chi2_thr, weight_tol,
    runaway, rcond_min, dilution_max,
):  # fmt: skip
    """Pseudo-range solves of a reference-centred batch.

    Parameters (beyond the problem's arrays)
    ----------
    kind : int
        PLAIN, HUBER, TUKEY or FDE.
    chi2_thr : ndarray, [D]
        ``chi2_thr[dof]``: the test threshold of the fault detection for ``dof`` degrees of
        freedom (index 0 unused).
    start_tol : float
        Step tolerance of a fit that only provides the next fit's start (the plain fit of
        Huber and Tukey, the Huber fit of Tukey).
    weight_tol : float
        A node counts as down-weighted when its final standardised residual exceeds
        ``k_huber / (1 - weight_tol)`` (Huber's weight below 1 - weight_tol).
    dilution_max : float
        FDE: an exclusion is undone when the trace of the position covariance of the nodes
        left exceeds ``dilution_max**2`` times that of all nodes (at the plain solution).

    Returns
    -------
    position [T, 3], converged [T], iterations [T], cost [T], checked [T], n_excluded [T]
    """
    t_n, n_n = anchors.shape[0], anchors.shape[1]
    pos, converged, checked, iterations, costs, _ = trial_outputs(x0)
    n_excluded = np.empty(t_n, dtype=np.int64)
    for t in range(t_n):
        n_excluded[t] = 0
    a = np.empty((n_n, 3))
    rd = np.empty(n_n - 1)
    w = np.empty(n_n - 1)
    rho = np.empty(n_n)
    wn = np.empty(n_n)
    sn = np.empty(n_n)
    hcol = np.empty(4)
    jrow = np.empty(4)
    active = np.empty(n_n, dtype=np.bool_)
    bufs = (
        np.empty((n_n, 3)), np.empty(n_n), np.empty(n_n), np.empty((n_n, 3)), np.empty(n_n),
        np.empty(n_n), np.empty(n_n), np.empty(4), np.empty((4, 4)), np.empty((4, 4)),
        np.empty(4), np.empty(4), np.empty(4), np.empty(4), np.empty(4),
    )  # fmt: skip
    d, r, e = bufs[0], bufs[1], bufs[2]
    ww, g, big = bufs[6], bufs[7], bufs[8]
    x = np.empty(4)
    x_keep = np.empty(4)
    last = -1
    # The method codes as run-time integers: literal arguments would compile a copy of
    # _fit and _weights per code (numba specialises on literal values).
    plain, huber, tukey = np.int64(PLAIN), np.int64(HUBER), np.int64(TUKEY)
    final, tune = plain, 0.0
    normal = np.empty(6)
    no_slots = np.empty(0, dtype=np.int64)  # the pseudo-range sums need no schedule
    for t in range(t_n):
        if not valid[t]:
            continue
        m, alt, aw = begin_trial(t, mask, anchors, range_diff, weights, has_alt, altitude, alt_w,
                                 a, rd, w, no_slots, no_slots, no_slots)  # fmt: skip
        min_nodes = 3 if has_alt else 4
        rho[0] = 0.0
        wn[0] = ref_weight[t]
        for k in range(1, m):
            rho[k] = rd[k - 1]
            wn[k] = w[k - 1]
        for k in range(m):
            active[k] = True
            sn[k] = math.sqrt(wn[k])
        # Start: the GPS guess and the best common offset there.
        x[0], x[1], x[2] = x0[t, 0], x0[t, 1], x0[t, 2]
        x[3] = 0.0
        _ranges(m, a, rho, x, d, r, e)
        num = 0.0
        den = 0.0
        for k in range(m):
            num += wn[k] * e[k]
            den += wn[k]
        x[3] = num / den
        for k in range(m):
            e[k] = e[k] - x[3]  # = rho - r - b0, the fits' state at x
        # A fit that only starts the next one stops at the looser start_tol.
        tol = start_tol if (kind == HUBER or kind == TUKEY) else xtol
        its, status = _fit(plain, 0.0, m, a, rho, wn, sn, active, x, has_alt, alt, aw, max_iter,
                           tol, lambda_max, min_nodes, bufs)  # fmt: skip
        total = its
        conv = status == 1
        if kind == HUBER or kind == TUKEY:
            tol = start_tol if kind == TUKEY else xtol
            its, status = _fit(huber, k_huber, m, a, rho, wn, sn, active, x, has_alt, alt, aw,
                               max_iter, tol, lambda_max, min_nodes, bufs)  # fmt: skip
            total += its
            conv = conv and status == 1
            final, tune = huber, k_huber
            if kind == TUKEY:
                for i in range(4):  # element-wise: x[:] = compiles numba's shape-error path
                    x_keep[i] = x[i]
                its, status = _fit(tukey, c_tukey, m, a, rho, wn, sn, active, x, has_alt, alt,
                                   aw, max_iter, xtol, lambda_max, min_nodes, bufs)  # fmt: skip
                total += its
                if status == 1:
                    final, tune = tukey, c_tukey
                else:
                    # The redescending fit left too few nodes or did not settle: keep the
                    # Huber solution it started from.
                    for i in range(4):
                        x[i] = x_keep[i]
                    _ranges(m, a, rho, x, d, r, e)
            # Down-weighted: standardised residual beyond Huber's k, where Huber's weight
            # k/|u| falls below 1 - weight_tol (the biweight is below 1 for any residual,
            # so the same threshold serves both).
            limit = k_huber / (1.0 - weight_tol)
            n_down = 0
            for k in range(m):
                if abs(e[k]) * sn[k] > limit:
                    n_down += 1
            n_excluded[t] = n_down
        elif kind == FDE:
            n_act = m
            trace_all = -1.0
            while True:
                _weights(plain, m, e, wn, sn, active, 0.0, ww)
                _sums(m, d, r, e, ww, x, has_alt, alt, aw, g, big)
                trace_now = _position_trace(big)
                if trace_all < 0.0:
                    trace_all = trace_now
                elif not trace_now <= dilution_max * dilution_max * trace_all:
                    # The nodes left fix the position far worse than all of them: an
                    # exclusion there trades a suspected fault for a wild estimate. Undo.
                    active[last] = True
                    n_act += 1
                    _restore(m, a, rho, x, x_keep, d, r, e)
                    break
                low, sc = bufs[9], bufs[13]
                fit_ok = _factor4(big, 0.0, low, sc)
                stat = 0.0
                worst = -1
                zmax = -1.0
                for k in range(m):
                    if active[k]:
                        stat += ww[k] * e[k] * e[k]
                        # Standardised residual e_n / (s_n sqrt(1 - h_nn)), h_nn the
                        # leverage s_n^-2 J_n A^-1 J_n^T (Baarda's w-test statistic).
                        jrow[0] = -d[k, 0] / r[k]
                        jrow[1] = -d[k, 1] / r[k]
                        jrow[2] = -d[k, 2] / r[k]
                        jrow[3] = -1.0
                        lev = 0.0
                        if fit_ok and _back4(low, sc, jrow, hcol):
                            for i in range(4):
                                lev += jrow[i] * hcol[i]
                            lev *= wn[k]
                        q = 1.0 - lev
                        z = abs(e[k]) * sn[k] / math.sqrt(q) if q > 1e-12 else 0.0
                        if z > zmax:
                            zmax = z
                            worst = k
                if has_alt:
                    stat += aw * (x[2] - alt) ** 2
                dof = n_act + (1 if has_alt else 0) - 4
                if dof < 1 or dof >= chi2_thr.shape[0] or stat <= chi2_thr[dof]:
                    break
                if n_act <= min_nodes:
                    break
                active[worst] = False
                last = worst
                n_act -= 1
                for i in range(4):
                    x_keep[i] = x[i]
                its, status = _fit(plain, 0.0, m, a, rho, wn, sn, active, x, has_alt, alt, aw,
                                   max_iter, xtol, lambda_max, min_nodes, bufs)  # fmt: skip
                total += its
                if status != 1:
                    # The nodes left do not give a converged fix (too few, or a degenerate
                    # geometry): undo this exclusion and keep the last converged solution.
                    active[worst] = True
                    n_act += 1
                    _restore(m, a, rho, x, x_keep, d, r, e)
                    break
            n_excluded[t] = m - n_act
        # Final cost, weights and the position's information with b_0 eliminated (d, r, e
        # are at x: every fit leaves them so).
        if kind == HUBER or kind == TUKEY:
            n_pos = _weights(final, m, e, wn, sn, active, tune, ww)
        else:
            n_pos = _weights(plain, m, e, wn, sn, active, 0.0, ww)
        cost = _sums(m, d, r, e, ww, x, has_alt, alt, aw, g, big)
        bb = big[3, 3]
        normal[0] = big[0, 0] - big[0, 3] * big[0, 3] / bb
        normal[1] = big[0, 1] - big[0, 3] * big[1, 3] / bb
        normal[2] = big[0, 2] - big[0, 3] * big[2, 3] / bb
        normal[3] = big[1, 1] - big[1, 3] * big[1, 3] / bb
        normal[4] = big[1, 2] - big[1, 3] * big[2, 3] / bb
        normal[5] = big[2, 2] - big[2, 3] * big[2, 3] / bb
        ok = n_pos >= min_nodes and math.isfinite(x[0] + x[1] + x[2] + x[3])
        if ok:
            spread = 0.0
            for k in range(m):
                nk = norm3(a[k, 0], a[k, 1], a[k, 2])
                spread = nk if nk > spread else spread  # max(spread, nk), as numba selects
            extent = spread + norm3(x0[t, 0], x0[t, 1], x0[t, 2]) + 1.0
            ok = norm3(x[0], x[1], x[2]) <= runaway * extent
        ok = ok and identifiable(normal, rcond_min)
        pos[t, 0], pos[t, 1], pos[t, 2] = x[0], x[1], x[2]
        converged[t] = conv
        iterations[t] = total
        costs[t] = cost
        checked[t] = ok
    return pos, converged, iterations, costs, checked, n_excluded


# A kernel whose helpers changed must not load its old machine code.
drop_stale_caches(globals())
