"""Compiled kernel of :func:`hexloc.solvers.solve_pairs` with independent per-pair errors.

One range difference per row, ``d_k = |p - a_j| - |p - a_i|`` for the row's pair
``(i_k, j_k)``, each row with its own weight ``w_k = 1 / s_k^2``; an optional altimeter row
``z = h``. The position minimises the M-estimation objective

.. math:: F(\\mathbf{p}) = \\sum_k \\rho\\big(\\sqrt{w_k}\\, e_k(\\mathbf{p})\\big)
          + \\rho\\big(\\sqrt{w_h}\\,(h - z)\\big)

with :math:`\\rho` the least-squares, Huber or Tukey loss on the rows (the height term
takes least squares, or Huber's loss at 1.345 under either robust loss: a window cannot
discard its altimeter), by iteratively reweighted
Gauss-Newton steps with Levenberg-Marquardt damping: a step is accepted only if it lowers
:math:`F` itself, so every loss descends to a stationary point. Fault detection and
exclusion (``loss = FDE``) runs least squares, tests the weighted residual sum against the
chi-square quantile of its degrees of freedom and drops the row with the largest
standardised residual while the test fails and enough rows remain.

Each trial is an independent loop over its own rows, so a trial's answer does not depend on
the batch it is solved in.
"""

from __future__ import annotations

import math

import numpy as np

from hexloc._bounds_jit import add_outer, identifiable
from hexloc._jit import drop_stale_caches, njit
from hexloc.solvers._kernels import next_damping, solve3, trial_outputs

#: Loss codes of :func:`pairs_kernel`.
LS, HUBER, TUKEY, FDE = 0, 1, 2, 3
#: Huber constant of the height prior under a robust loss (in units of its std).
ALT_HUBER = 1.345


@njit(cache=True, error_model="numpy", inline="always", helper=True)
def _rho(z, loss, c):
    a = abs(z)
    if loss == HUBER:
        return 0.5 * z * z if a <= c else c * a - 0.5 * c * c
    if loss == TUKEY:
        if a >= c:
            return c * c / 6.0
        u = 1.0 - (z / c) ** 2
        return c * c / 6.0 * (1.0 - u * u * u)
    return 0.5 * z * z


@njit(cache=True, error_model="numpy", inline="always", helper=True)
def _psi_weight(z, loss, c):
    a = abs(z)
    if loss == HUBER:
        return 1.0 if a <= c else c / a
    if loss == TUKEY:
        if a >= c:
            return 0.0
        u = 1.0 - (z / c) ** 2
        return u * u
    return 1.0


@njit(cache=True, error_model="numpy", helper=True)
def _evaluate(x, a, pi, pj, d, w, use, has_alt, alt, aw, loss, c, grad, nrm, e):
    """Objective at ``x``; fills the IRLS gradient ``J^T W e``, the packed normal matrix
    ``J^T W J`` (robust weights at ``x``) and the residuals ``e``."""
    cost = 0.0
    for i in range(3):
        grad[i] = 0.0
    for i in range(6):
        nrm[i] = 0.0
    for k in range(d.shape[0]):
        if not use[k]:
            e[k] = np.nan
            continue
        ii, jj = pi[k], pj[k]
        di0, di1, di2 = x[0] - a[ii, 0], x[1] - a[ii, 1], x[2] - a[ii, 2]
        dj0, dj1, dj2 = x[0] - a[jj, 0], x[1] - a[jj, 1], x[2] - a[jj, 2]
        ri = math.sqrt(di0 * di0 + di1 * di1 + di2 * di2)
        rj = math.sqrt(dj0 * dj0 + dj1 * dj1 + dj2 * dj2)
        ek = d[k] - (rj - ri)
        e[k] = ek
        sw = math.sqrt(w[k])
        z = ek * sw
        cost += _rho(z, loss, c)
        om = _psi_weight(z, loss, c) * w[k]
        if ri > 0.0 and rj > 0.0:
            g0 = dj0 / rj - di0 / ri
            g1 = dj1 / rj - di1 / ri
            g2 = dj2 / rj - di2 / ri
        else:
            g0 = g1 = g2 = 0.0
        grad[0] += om * ek * g0
        grad[1] += om * ek * g1
        grad[2] += om * ek * g2
        add_outer(nrm, om, g0, g1, g2)
    if has_alt:
        # the height prior is never refused outright: under a robust loss it takes
        # Huber's (convex) loss, so a window whose rows fit a mirror image far from the
        # altimeter's height cannot simply discard the altimeter
        ez = alt - x[2]
        z = ez * math.sqrt(aw)
        la = LS if loss == LS else HUBER
        cost += _rho(z, la, ALT_HUBER)
        om = _psi_weight(z, la, ALT_HUBER) * aw
        grad[2] += om * ez
        nrm[5] += om
    return cost


@njit(cache=True, error_model="numpy", helper=True)
def _minimise(x, a, pi, pj, d, w, use, has_alt, alt, aw, loss, c, max_iter, xtol, lambda_max,
              grad, nrm, e, x_new, g_new, n_new, e_new, step):  # fmt: skip
    """Damped IRLS Gauss-Newton from ``x`` (updated in place). Returns (cost, converged,
    iterations)."""
    cost = _evaluate(x, a, pi, pj, d, w, use, has_alt, alt, aw, loss, c, grad, nrm, e)
    lam = 0.0
    it = 0
    converged = False
    ftol = 1e-12
    for _ in range(max_iter):
        stalled = False
        it += 1
        solve3(nrm, grad[0], grad[1], grad[2], lam, step)
        if not (math.isfinite(step[0]) and math.isfinite(step[1]) and math.isfinite(step[2])):
            if lam == 0.0:
                lam = 1e-4
                solve3(nrm, grad[0], grad[1], grad[2], lam, step)
            if not (math.isfinite(step[0]) and math.isfinite(step[1]) and math.isfinite(step[2])):
                break
        size = math.sqrt(step[0] ** 2 + step[1] ** 2 + step[2] ** 2)
        tol = xtol * (1.0 + math.sqrt(x[0] ** 2 + x[1] ** 2 + x[2] ** 2))
        for i in range(3):
            x_new[i] = x[i] + step[i]
        cost_new = _evaluate(x_new, a, pi, pj, d, w, use, has_alt, alt, aw, loss, c,
                             g_new, n_new, e_new)  # fmt: skip
        accept = cost_new <= cost or size <= tol
        if accept:
            # a full Gauss-Newton step that no longer lowers the objective measurably
            stalled = lam == 0.0 and cost - cost_new <= ftol * cost_new
            for i in range(3):
                x[i] = x_new[i]
                grad[i] = g_new[i]
            for i in range(6):
                nrm[i] = n_new[i]
            for k in range(e.shape[0]):
                e[k] = e_new[k]
            cost = cost_new
        lam = next_damping(lam, accept)
        if size <= tol or stalled:
            converged = True
            break
        if lam > lambda_max:
            break
    return cost, converged, it


@njit(cache=True, error_model="numpy")
def pairs_kernel(
    anchors, pi, pj, d, w, use, x0, has_alt, altitude, alt_w, loss, c_huber, c_tukey,
    chi2, min_rows, max_iter, xtol, lambda_max, runaway, rcond_min,
):  # fmt: skip
    """Per-trial robust pairwise solve.

    Parameters are batched over trials: ``anchors`` [T, M, 3], ``pi``/``pj`` [T, K] int,
    ``d``/``w`` [T, K], ``use`` [T, K] bool, ``x0`` [T, 3], ``altitude``/``alt_w`` [T];
    ``loss`` one of :data:`LS`, :data:`HUBER`, :data:`TUKEY`, :data:`FDE`; ``chi2`` [D] the
    fault-detection thresholds by degrees of freedom; ``min_rows`` the fewest rows fault
    exclusion may leave.

    Returns
    -------
    position [T, 3], converged [T], iterations [T], cost [T] (the final stage's objective),
    normal [T, 6] (packed ``J^T W J`` with the final robust weights), row_weight [T, K]
    (final robust weight of each row in [0, 1], 0 for excluded or unused rows), residual
    [T, K], checked [T] (finite, not run away, identifiable).
    """
    t_n, k_n = anchors.shape[0], d.shape[1]
    pos, converged, checked, iterations, costs, normals = trial_outputs(x0)
    row_w = np.empty((t_n, k_n))  # zeros and NaN, filled per trial (see trial_outputs)
    resid = np.empty((t_n, k_n))
    grad = np.empty(3)
    nrm = np.empty(6)
    e = np.empty(k_n)
    x_new = np.empty(3)
    g_new = np.empty(3)
    n_new = np.empty(6)
    e_new = np.empty(k_n)
    step = np.empty(3)
    use_t = np.empty(k_n, dtype=np.bool_)
    for t in range(t_n):
        for k in range(k_n):
            row_w[t, k] = 0.0
            resid[t, k] = np.nan
        a = anchors[t]
        x = pos[t]
        alt = altitude[t] if has_alt else 0.0
        aw = alt_w[t] if has_alt else 0.0
        n_use = 0
        for k in range(k_n):
            use_t[k] = use[t, k]
            if use_t[k]:
                n_use += 1
        if n_use == 0:
            continue
        cost, conv, it = _minimise(x, a, pi[t], pj[t], d[t], w[t], use_t, has_alt, alt, aw,
                                   LS, 0.0, max_iter, xtol, lambda_max, grad, nrm, e, x_new,
                                   g_new, n_new, e_new, step)  # fmt: skip
        total = it
        final_loss = LS
        final_c = 0.0
        # Huber from the least-squares fit, then (for TUKEY) Tukey from Huber's
        for stage in (HUBER, TUKEY):
            if (loss == HUBER or loss == TUKEY) and stage <= loss:
                c_stage = c_huber if stage == HUBER else c_tukey
                cost, conv, it = _minimise(x, a, pi[t], pj[t], d[t], w[t], use_t, has_alt, alt,
                                           aw, stage, c_stage, max_iter, xtol, lambda_max,
                                           grad, nrm, e, x_new, g_new, n_new, e_new,
                                           step)  # fmt: skip
                total += it
                final_loss, final_c = stage, c_stage
        if loss == FDE:
            while True:
                stat = 0.0
                worst = -1
                worst_z = 0.0
                n_in = 0
                for k in range(k_n):
                    if use_t[k]:
                        z2 = e[k] * e[k] * w[t, k]
                        stat += z2
                        n_in += 1
                        if z2 > worst_z:
                            worst_z = z2
                            worst = k
                if has_alt:
                    ez = alt - x[2]
                    stat += ez * ez * aw
                dof = n_in + (1 if has_alt else 0) - 3
                if dof < 1 or dof >= chi2.shape[0] or stat <= chi2[dof]:
                    break
                if n_in - 1 < min_rows or worst < 0:
                    break
                use_t[worst] = False
                cost, conv, it = _minimise(x, a, pi[t], pj[t], d[t], w[t], use_t, has_alt,
                                           alt, aw, LS, 0.0, max_iter, xtol, lambda_max, grad,
                                           nrm, e, x_new, g_new, n_new, e_new,
                                           step)  # fmt: skip
                total += it
        iterations[t] = total
        costs[t] = cost
        converged[t] = conv
        for i in range(6):
            normals[t, i] = nrm[i]
        for k in range(k_n):
            resid[t, k] = e[k] if use[t, k] else np.nan
            if use_t[k]:
                row_w[t, k] = _psi_weight(e[k] * math.sqrt(w[t, k]), final_loss, final_c)
        # final checks: finite, not run away from the anchors, identifiable
        ok = math.isfinite(x[0]) and math.isfinite(x[1]) and math.isfinite(x[2])
        if ok:
            cx = cy = cz = 0.0
            n_a = 0
            for k in range(k_n):
                if use[t, k]:
                    for mm in (pi[t, k], pj[t, k]):
                        cx += a[mm, 0]
                        cy += a[mm, 1]
                        cz += a[mm, 2]
                        n_a += 1
            cx, cy, cz = cx / n_a, cy / n_a, cz / n_a
            spread = 0.0
            for k in range(k_n):
                if use[t, k]:
                    for mm in (pi[t, k], pj[t, k]):
                        r_a = (a[mm, 0] - cx) ** 2 + (a[mm, 1] - cy) ** 2 + (a[mm, 2] - cz) ** 2
                        r_a = math.sqrt(r_a)
                        spread = r_a if r_a > spread else spread  # max, as numba selects
            start = math.sqrt((x0[t, 0] - cx) ** 2 + (x0[t, 1] - cy) ** 2 + (x0[t, 2] - cz) ** 2)
            far = math.sqrt((x[0] - cx) ** 2 + (x[1] - cy) ** 2 + (x[2] - cz) ** 2)
            ok = far <= runaway * (spread + start + 1.0)
        if ok:
            ok = identifiable(nrm, rcond_min)
        checked[t] = ok
    return pos, converged, iterations, costs, normals, row_w, resid, checked


# A kernel whose helpers changed must not load its old machine code.
drop_stale_caches(globals())
