"""Compiled kernel of :mod:`hexloc.solvers.gauss_newton` (numba).

The same algorithm as the numpy implementation, step for step and in the same floating-point
order (see :mod:`hexloc.solvers._kernels`): the cost, half gradient and Gauss-Newton matrix,
the cancellation-free cost change, the Jacobi-scaled Cholesky solve, and the same
Levenberg-Marquardt damping, acceptance and stopping rules. Each trial is an independent
loop over its used nodes only, so a trial's result does not depend on the batch it is
solved in. The final checks (run-away, identifiability) run inside the kernel.
"""

from __future__ import annotations

import math

import numpy as np

from hexloc._jit import drop_stale_caches, njit
from hexloc.solvers import _kernels as kern
from hexloc.solvers._kernels import begin_trial, cost_change, evaluate, next_damping, norm3, solve3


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
    pos, converged, checked, iterations, costs, normals = kern.trial_outputs(x0)
    (a, rd, w, slot, order, bounds, buf, acc, d, r, e, grad, normal, d_new, r_new, e_new,
     grad_new, normal_new, step, x_new) = kern.workspace(anchors.shape[1])  # fmt: skip
    step0 = np.empty(3)
    for t in range(x0.shape[0]):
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
            fin = math.isfinite(step[0]) and math.isfinite(step[1]) and math.isfinite(step[2])
            failed = not fin
            for i in range(3):
                x_new[i] = x[i] + step[i]
            cost_new = evaluate(m, a, rd, w, gam, x_new, has_alt, alt, aw, d_new, r_new, e_new,
                                grad_new, normal_new, slot, order, bounds, buf, acc)  # fmt: skip
            change = cost_change(m, w, gam, has_alt, alt, aw, x, x_new, step, d_new, r, r_new,
                                 e, e_new, slot, bounds, buf, acc)  # fmt: skip
            accept = (change <= 0.0) and not failed
            if accept:
                kern.take_point(m, x, x_new, grad, grad_new, r, r_new, e, e_new, normal, normal_new)
                cost = cost_new
            lam = next_damping(lam, accept)
            if small:
                converged[t] = True
            if small or failed or lam > lambda_max:
                break
        kern.finish_trial(t, m, a, x0, x, cost, normal, costs, normals, checked, runaway, rcond_min)
    return pos, converged, iterations, costs, normals, checked


# A kernel whose helpers changed must not load its old machine code.
drop_stale_caches(globals())
