"""Compiled kernel of :mod:`hexloc.solvers.gauss_newton` (numba).

The same algorithm as the numpy implementation, step for step and in the same floating-point
order (see :mod:`hexloc.solvers._kernels`): the cost, half gradient and Gauss-Newton matrix,
the cancellation-free cost change, the Jacobi-scaled Cholesky solve, and the same
Levenberg-Marquardt damping, acceptance and stopping rules. Each trial is an independent
loop over its used nodes only, so a trial's result does not depend on the batch it is
solved in. The final checks (run-away, identifiability) run inside the kernel.
"""

from __future__ import annotations

import numpy as np

from hexloc._jit import drop_stale_caches, njit
from hexloc.solvers._kernels import (
    SCHEDULE_BOUNDS,
    begin_trial,
    check,
    cost_change,
    evaluate,
    norm3,
    solve3,
)


@njit(cache=True, error_model="numpy")
def gauss_newton_kernel(
    anchors, range_diff, weights, gamma, x0, valid, mask, has_alt, altitude, alt_w,
    max_iter, xtol, lambda_max, runaway, rcond_min,
):  # fmt: skip
    """Per-trial LM-damped Gauss-Newton on reference-centred inputs.

    Returns (position, converged, iterations, cost, normal, checked), the cost and packed
    normal matrix at the returned position (NaN for invalid trials), ``checked`` the result
    of the final checks.
    """
    t_n, n_n = anchors.shape[0], anchors.shape[1]
    pos = x0.copy()
    converged = np.zeros(t_n, dtype=np.bool_)
    checked = np.zeros(t_n, dtype=np.bool_)
    iterations = np.zeros(t_n, dtype=np.int64)
    costs = np.full(t_n, np.nan)
    normals = np.full((t_n, 6), np.nan)
    a = np.empty((n_n, 3))
    rd = np.empty(n_n - 1)
    w = np.empty(n_n - 1)
    d = np.empty((n_n, 3))
    slot = np.empty(n_n, dtype=np.int64)
    order = np.empty(2 * n_n, dtype=np.int64)
    acc = np.empty((4, 8))
    bounds = np.empty(SCHEDULE_BOUNDS, dtype=np.int64)
    buf = np.empty((7, n_n))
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
    for t in range(t_n):
        if not valid[t]:
            continue
        m, alt, aw = begin_trial(t, mask, anchors, range_diff, weights, has_alt, altitude, alt_w,
                                 a, rd, w, slot, order, bounds)  # fmt: skip
        gam = gamma[t]
        x = pos[t]
        cost = evaluate(m, a, rd, w, gam, x, has_alt, alt, aw, d, r, e, grad, normal, slot,
                        order, bounds, buf, acc)  # fmt: skip
        lam = 0.0
        for _ in range(max_iter):
            iterations[t] += 1
            solve3(normal, -grad[0], -grad[1], -grad[2], 0.0, step0)
            tol = xtol * (1.0 + norm3(x[0], x[1], x[2]))
            small = norm3(step0[0], step0[1], step0[2]) <= tol
            if lam > 0 and not small:
                solve3(normal, -grad[0], -grad[1], -grad[2], lam, step)
            else:
                step[0], step[1], step[2] = step0[0], step0[1], step0[2]
            failed = not (np.isfinite(step[0]) and np.isfinite(step[1]) and np.isfinite(step[2]))
            for i in range(3):
                x_new[i] = x[i] + step[i]
            cost_new = evaluate(m, a, rd, w, gam, x_new, has_alt, alt, aw, d_new, r_new, e_new,
                                grad_new, normal_new, slot, order, bounds, buf, acc)  # fmt: skip
            change = cost_change(m, w, gam, has_alt, alt, aw, x, x_new, step, d_new, r, r_new,
                                 e, e_new, slot, bounds, buf, acc)  # fmt: skip
            accept = (change <= 0.0) and not failed
            if accept:
                for i in range(3):
                    x[i] = x_new[i]
                    grad[i] = grad_new[i]
                for k in range(m):
                    r[k] = r_new[k]
                for k in range(m - 1):
                    e[k] = e_new[k]
                for i in range(6):
                    normal[i] = normal_new[i]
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
        checked[t] = check(m, a, x0[t], x, normal, runaway, rcond_min)
    return pos, converged, iterations, costs, normals, checked


# A kernel whose helpers changed must not load its old machine code.
drop_stale_caches(globals())
