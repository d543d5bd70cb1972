"""Compiled kernel of :mod:`hexloc.solvers.gauss_newton` (numba).

The same algorithm as the numpy implementation, step for step: the cost, half gradient
and Gauss-Newton matrix of :func:`hexloc.solvers._core.evaluate`, the cancellation-free
cost change of :func:`~hexloc.solvers._core.cost_change`, the Jacobi-scaled Cholesky
solve of :func:`~hexloc.solvers._core.solve3`, and the same Levenberg-Marquardt
damping, acceptance and stopping rules. Each trial is an independent loop in compiled
code, so a trial's result does not depend on the batch it is solved in; the numpy path
agrees with it to rounding (tested).

Used by ``gauss_newton`` with ``backend="numba"`` (numba from the ``fast`` extra).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, fastmath={"contract", "arcp"})
def _evaluate(a, rd, w, gam, x, has_alt, alt, aw, d, r, e, grad, normal):
    """Fill d [N, 3] = x - a_n, r [N], e [N-1], grad [3], normal [6] at x; return the cost."""
    n = a.shape[0]
    for k in range(n):
        d[k, 0] = x[0] - a[k, 0]
        d[k, 1] = x[1] - a[k, 1]
        d[k, 2] = x[2] - a[k, 2]
        r[k] = math.sqrt(d[k, 0] * d[k, 0] + d[k, 1] * d[k, 1] + d[k, 2] * d[k, 2])
    u0x = d[0, 0] / r[0]
    u0y = d[0, 1] / r[0]
    u0z = d[0, 2] / r[0]
    cost = 0.0
    swe = 0.0
    swj0 = swj1 = swj2 = 0.0
    g0 = g1 = g2 = 0.0
    n00 = n01 = n02 = n11 = n12 = n22 = 0.0
    for k in range(1, n):
        jx = d[k, 0] / r[k] - u0x
        jy = d[k, 1] / r[k] - u0y
        jz = d[k, 2] / r[k] - u0z
        ek = (r[k] - r[0]) - rd[k - 1]
        e[k - 1] = ek
        wk = w[k - 1]
        we = wk * ek
        cost += we * ek
        swe += we
        wjx = wk * jx
        wjy = wk * jy
        wjz = wk * jz
        swj0 += wjx
        swj1 += wjy
        swj2 += wjz
        g0 += we * jx
        g1 += we * jy
        g2 += we * jz
        n00 += wjx * jx
        n01 += wjx * jy
        n02 += wjx * jz
        n11 += wjy * jy
        n12 += wjy * jz
        n22 += wjz * jz
    cost -= gam * swe * swe
    grad[0] = g0 - gam * swe * swj0
    grad[1] = g1 - gam * swe * swj1
    grad[2] = g2 - gam * swe * swj2
    normal[0] = n00 - gam * swj0 * swj0
    normal[1] = n01 - gam * swj0 * swj1
    normal[2] = n02 - gam * swj0 * swj2
    normal[3] = n11 - gam * swj1 * swj1
    normal[4] = n12 - gam * swj1 * swj2
    normal[5] = n22 - gam * swj2 * swj2
    if has_alt:
        dz = x[2] - alt
        cost += aw * dz * dz
        grad[2] += aw * dz
        normal[5] += aw
    return cost


@njit(cache=True)
def _solve3(p, b, damping, out):
    """(A + damping diag A) out = b for packed SPD A; NaN if not positive definite."""
    d1, d2, d3 = p[0], p[3], p[5]
    ok = d1 > 0 and d2 > 0 and d3 > 0
    for i in range(6):
        if not math.isfinite(p[i]):
            ok = False
    if not ok:
        out[:] = np.nan
        return
    s1, s2, s3 = 1.0 / math.sqrt(d1), 1.0 / math.sqrt(d2), 1.0 / math.sqrt(d3)
    a12 = p[1] * s1 * s2
    a13 = p[2] * s1 * s3
    a23 = p[4] * s2 * s3
    dia = 1.0 + damping
    b1, b2, b3 = b[0] * s1, b[1] * s2, b[2] * s3
    l11 = math.sqrt(dia)
    l21 = a12 / l11
    l31 = a13 / l11
    p22 = dia - l21 * l21
    if not p22 > 0:
        out[:] = np.nan
        return
    l22 = math.sqrt(p22)
    l32 = (a23 - l31 * l21) / l22
    p33 = dia - l31 * l31 - l32 * l32
    if not p33 > 0:
        out[:] = np.nan
        return
    l33 = math.sqrt(p33)
    y1 = b1 / l11
    y2 = (b2 - l21 * y1) / l22
    y3 = (b3 - l31 * y1 - l32 * y2) / l33
    x3 = y3 / l33
    x2 = (y2 - l32 * x3) / l22
    x1 = (y1 - l21 * x2 - l31 * x3) / l11
    out[0] = x1 * s1
    out[1] = x2 * s2
    out[2] = x3 * s3


@njit(cache=True)
def gauss_newton_kernel(
    anchors, range_diff, weights, gamma, x0, valid, has_alt, altitude, alt_w,
    max_iter, xtol, lambda_max,
):  # fmt: skip
    """Per-trial LM-damped Gauss-Newton; returns (position, converged, iterations, cost,
    normal), the last two at the returned position (NaN for invalid trials)."""
    t_n, n_n = anchors.shape[0], anchors.shape[1]
    pos = x0.copy()
    converged = np.zeros(t_n, dtype=np.bool_)
    iterations = np.zeros(t_n, dtype=np.int64)
    costs = np.full(t_n, np.nan)
    normals = np.full((t_n, 6), np.nan)
    d = np.empty((n_n, 3))
    d_new = np.empty((n_n, 3))
    r = np.empty(n_n)
    e = np.empty(n_n - 1)
    r_new = np.empty(n_n)
    e_new = np.empty(n_n - 1)
    grad = np.empty(3)
    normal = np.empty(6)
    grad_new = np.empty(3)
    normal_new = np.empty(6)
    step = np.empty(3)
    step0 = np.empty(3)
    x_new = np.empty(3)
    neg_g = np.empty(3)
    for t in range(t_n):
        if not valid[t]:
            continue
        a = anchors[t]
        rd = range_diff[t]
        w = weights[t]
        gam = gamma[t]
        alt = altitude[t] if has_alt else 0.0
        aw = alt_w[t] if has_alt else 0.0
        x = pos[t]
        cost = _evaluate(a, rd, w, gam, x, has_alt, alt, aw, d, r, e, grad, normal)
        lam = 0.0
        for _ in range(max_iter):
            iterations[t] += 1
            for i in range(3):
                neg_g[i] = -grad[i]
            _solve3(normal, neg_g, 0.0, step0)
            tol = xtol * (1.0 + math.sqrt(x[0] ** 2 + x[1] ** 2 + x[2] ** 2))
            small = math.sqrt(step0[0] ** 2 + step0[1] ** 2 + step0[2] ** 2) <= tol
            if lam > 0 and not small:
                _solve3(normal, neg_g, lam, step)
            else:
                step[:] = step0
            failed = not (
                math.isfinite(step[0]) and math.isfinite(step[1]) and math.isfinite(step[2])
            )
            for i in range(3):
                x_new[i] = x[i] + step[i]
            cost_new = _evaluate(a, rd, w, gam, x_new, has_alt, alt, aw, d_new, r_new, e_new,
                                 grad_new, normal_new)  # fmt: skip
            # Cost change without cancellation (see _core.cost_change).
            ss = step[0] ** 2 + step[1] ** 2 + step[2] ** 2
            dr0 = (
                2.0 * (step[0] * d_new[0, 0] + step[1] * d_new[0, 1] + step[2] * d_new[0, 2]) - ss
            ) / (r_new[0] + r[0])
            s_wdese = 0.0
            s_wde = 0.0
            s_wse = 0.0
            for k in range(1, n_n):
                drk = (
                    2.0 * (step[0] * d_new[k, 0] + step[1] * d_new[k, 1] + step[2] * d_new[k, 2])
                    - ss
                ) / (r_new[k] + r[k])
                de = drk - dr0
                se = e[k - 1] + e_new[k - 1]
                wk = w[k - 1]
                s_wdese += wk * de * se
                s_wde += wk * de
                s_wse += wk * se
            change = s_wdese - gam * s_wde * s_wse
            if has_alt:
                change += aw * step[2] * (x_new[2] + x[2] - 2.0 * alt)
            accept = (change <= 0.0) and not failed
            if accept:
                for i in range(3):
                    x[i] = x_new[i]
                r[:] = r_new
                e[:] = e_new
                d[:] = d_new
                grad[:] = grad_new
                normal[:] = normal_new
                cost = cost_new
                lam = lam / 10.0
            else:
                lam = max(10.0 * lam, 1e-4)
            if lam < 1e-6:
                lam = 0.0
            if small:
                converged[t] = True
            if small or failed or lam > lambda_max:
                break
        costs[t] = cost
        normals[t] = normal
    return pos, converged, iterations, costs, normals
