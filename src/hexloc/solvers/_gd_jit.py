"""Compiled kernel of :mod:`hexloc.solvers.gd` (numba).

The same rules as the numpy implementation, in the same floating-point order (see
:mod:`hexloc.solvers._kernels`): Jacobi preconditioner from the Gauss-Newton matrix at the
start, Barzilai-Borwein steps in its metric, Armijo backtracking by halving, the scaled
gradient stopping rule, the stall rule and the pass cap. Each trial is an independent loop
over its used nodes only; the final checks (run-away, identifiability) run inside.
"""

from __future__ import annotations

import math

import numpy as np

from hexloc._jit import drop_stale_caches, njit
from hexloc.solvers import _kernels as kern
from hexloc.solvers._kernels import begin_trial, cost_change, evaluate, norm3


@njit(cache=True, error_model="numpy")
def gd_kernel(
    anchors, range_diff, weights, gamma, x0, valid, mask, has_alt, altitude, alt_w,
    max_iter, gtol, c1, alpha_lo, alpha_hi, runaway, rcond_min,
):  # fmt: skip
    """Per-trial preconditioned Barzilai-Borwein gradient descent on reference-centred inputs.

    Returns (position, converged, iterations, cost, normal, checked) as
    :func:`hexloc.solvers._gn_jit.gauss_newton_kernel`.
    """
    pos, converged, checked, iterations, costs, normals = kern.trial_outputs(x0)
    pre = np.empty(3)
    dirn = np.empty(3)
    (a, rd, w, slot, order, bounds, buf, acc, d, r, e, grad, normal, d_new, r_new, e_new,
     grad_new, normal_new, step, x_new) = kern.workspace(anchors.shape[1])  # fmt: skip
    for t in range(x0.shape[0]):
        if not valid[t]:
            continue
        m, alt, aw = begin_trial(t, mask, anchors, range_diff, weights, has_alt, altitude, alt_w,
                                 a, rd, w, slot, order, bounds)  # fmt: skip
        gam = gamma[t]
        x = pos[t]
        cost = evaluate(m, a, rd, w, gam, x, has_alt, alt, aw, d, r, e, grad, normal, slot,
                        order, bounds, buf, acc)  # fmt: skip
        pre[0] = 1.0 / normal[0]
        pre[1] = 1.0 / normal[3]
        pre[2] = 1.0 / normal[5]
        bad = False
        for i in range(3):
            if not (math.isfinite(pre[i]) and pre[i] > 0):
                bad = True
        if bad:
            pre[0] = pre[1] = pre[2] = 1.0
        for i in range(3):
            dirn[i] = -pre[i] * grad[i]
        alpha = 1.0
        conv0 = norm3(dirn[0], dirn[1], dirn[2]) <= gtol * (1.0 + norm3(x[0], x[1], x[2]))
        run = not bad
        if conv0 and not bad:
            converged[t] = True
            run = False
        if run:
            for _ in range(max_iter):
                iterations[t] += 1
                for i in range(3):
                    step[i] = alpha * dirn[i]
                    x_new[i] = x[i] + step[i]
                cost_new = evaluate(m, a, rd, w, gam, x_new, has_alt, alt, aw, d_new, r_new,
                                    e_new, grad_new, normal_new, slot, order, bounds, buf,
                                    acc)  # fmt: skip
                change = cost_change(m, w, gam, has_alt, alt, aw, x, x_new, step, d_new, r,
                                     r_new, e, e_new, slot, bounds, buf, acc)  # fmt: skip
                slope = 2.0 * (grad[0] * dirn[0] + grad[1] * dirn[1] + grad[2] * dirn[2])
                accept = (change <= c1 * alpha * slope) and math.isfinite(cost_new)
                y0 = grad_new[0] - grad[0]
                y1 = grad_new[1] - grad[1]
                y2 = grad_new[2] - grad[2]
                sy = step[0] * y0 + step[1] * y1 + step[2] * y2
                s_ps = (
                    step[0] * step[0] / pre[0]
                    + step[1] * step[1] / pre[1]
                    + step[2] * step[2] / pre[2]
                )
                bb = s_ps / sy if sy > 0 else 1.0
                if not math.isfinite(bb):
                    bb = 1.0
                # min(max(bb, alpha_lo), alpha_hi), selected as numba's min and max do
                bb = alpha_lo if alpha_lo > bb else bb
                bb = alpha_hi if alpha_hi < bb else bb
                if accept:
                    alpha = bb
                    kern.take_point(
                        m, x, x_new, grad, grad_new, r, r_new, e, e_new, normal, normal_new
                    )
                    cost = cost_new
                else:
                    alpha = 0.5 * alpha
                for i in range(3):
                    dirn[i] = -pre[i] * grad[i]
                xnorm = norm3(x[0], x[1], x[2])
                dnorm = norm3(dirn[0], dirn[1], dirn[2])
                conv = accept and dnorm <= gtol * (1.0 + xnorm)
                stalled = alpha * dnorm < 1e-14 * (1.0 + xnorm)
                if not (
                    math.isfinite(dirn[0]) and math.isfinite(dirn[1]) and math.isfinite(dirn[2])
                ):
                    stalled = True
                if conv:
                    converged[t] = True
                if conv or stalled:
                    break
        kern.finish_trial(t, m, a, x0, x, cost, normal, costs, normals, checked, runaway, rcond_min)
    return pos, converged, iterations, costs, normals, checked


# A kernel whose helpers changed must not load its old machine code.
drop_stale_caches(globals())
