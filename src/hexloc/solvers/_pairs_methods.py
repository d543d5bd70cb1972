r"""Chan & Ho and the paper's gradient descent on pairs with independent per-pair errors.

*Chan & Ho.* With per-pair errors :math:`\mathbf{d} = A\mathbf{s} + \mathbf{e}`,
:math:`\operatorname{cov}\mathbf{e} = \operatorname{diag}(s_k^2) = W^{-1}`, where
:math:`\mathbf{s}` are the star differences :math:`r_n - r_{ref}` of the anchors in use and
:math:`A` the incidence matrix without the reference's column. The model is linear in
:math:`\mathbf{s}`, so for a connected pair set the weighted least-squares star values
:math:`\hat{\mathbf{s}} = (A^T W A)^{-1} A^T W \mathbf{d}` are a sufficient statistic with
information matrix :math:`A^T W A`: the position's likelihood depends on the data only
through them. Chan & Ho's two stages (:mod:`hexloc.solvers.chan`) then run on
:math:`\hat{\mathbf{s}}` with that dense information matrix in place of the inverse star
covariance: stage 1's rows :math:`[\mathbf{a}_n, \hat s_n]/r_n` and right-hand sides
:math:`(\lVert\mathbf{a}_n\rVert^2 - \hat s_n^2)/(2 r_n)` (reference-centred anchors, the
:math:`r_n` from the previous estimate), the same stage-2 forms and the same rule for the
minimal case. A pair set that falls into unconnected groups has no star form: those trials
come back unconverged.

*Gradient descent* (``gd``): the rules of :func:`hexloc.solvers.gd.gradient_descent` on the
pairwise cost :math:`\sum_k w_k (d_k - h_k(\mathbf{p}))^2` plus the altimeter term: a Jacobi
preconditioner from the Gauss-Newton matrix at the start, Barzilai-Borwein steps in its
metric clipped to ``alpha_range``, Armijo backtracking, the scaled-gradient stop, and the
restart from Chan & Ho of a trial that ends unconverged outside the region its anchors span.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from hexloc.bounds import spd_solve
from hexloc.solvers.chan import _minimal, _stage2_linear, _stage2_squares
from hexloc.solvers.gd import next_step, stop_rule

__all__ = ["chan_pairs", "cost_change", "gd_pairs", "pair_cost"]


def pair_cost(anchors, pi, pj, d, w, alt, alt_w, x, *, full=False):
    """Cost [T], half gradient [T, 3] and Gauss-Newton matrix [T, 3, 3] at ``x`` [T, 3]
    (anchors and ``x`` in one frame; ``alt`` in it too, ``alt_w`` 0 where unused); with
    ``full`` also the residuals [T, K] and the ranges to the pairs' anchors [T, K] (i, j)
    that :func:`cost_change` needs."""
    t = np.arange(anchors.shape[0])[:, None]
    vi, vj = x[:, None, :] - anchors[t, pi], x[:, None, :] - anchors[t, pj]
    ri, rj = np.linalg.norm(vi, axis=-1), np.linalg.norm(vj, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        g = vj / rj[..., None] - vi / ri[..., None]
    e = np.where(w > 0, (rj - ri) - d, 0.0)
    g = np.where((w > 0)[..., None], g, 0.0)
    ez = x[:, 2] - alt
    cost = np.sum(w * e * e, axis=1) + alt_w * ez * ez
    grad = ((w * e)[:, None, :] @ g)[:, 0]
    grad[:, 2] += alt_w * ez
    normal = np.swapaxes(g, 1, 2) @ (w[..., None] * g)
    normal[:, 2, 2] += alt_w
    if full:
        return cost, grad, normal, e, ri, rj
    return cost, grad, normal


def cost_change(anchors, pi, pj, w, alt_w, x_new, step, e, ri, rj, ez):
    """The cost's change [T] from ``x_new - step`` to ``x_new``, without the cancellation
    of a difference of two costs: each range's change is
    :math:`(2\\,\\mathbf{s}\\cdot(\\mathbf{x}_{new} - \\mathbf{a}) - \\lVert\\mathbf{s}\rVert^2)
    / (r_{new} + r_{old})`."""
    t = np.arange(anchors.shape[0])[:, None]
    vi, vj = x_new[:, None, :] - anchors[t, pi], x_new[:, None, :] - anchors[t, pj]
    ri2, rj2 = np.linalg.norm(vi, axis=-1), np.linalg.norm(vj, axis=-1)
    ss = np.sum(step * step, axis=1)[:, None]
    with np.errstate(invalid="ignore", divide="ignore"):
        dri = (2.0 * (vi @ step[..., None])[..., 0] - ss) / (ri2 + ri)
        drj = (2.0 * (vj @ step[..., None])[..., 0] - ss) / (rj2 + rj)
    de = np.where(w > 0, drj - dri, 0.0)
    dz = step[:, 2]
    return np.sum(w * de * (2.0 * e + de), axis=1) + alt_w * dz * (2.0 * ez + dz)


def _star_information(pi, pj, d, w, m_n, ref, connected):
    """Weighted least-squares star values [T, M] (0 at the reference and unused anchors)
    and their information matrix [T, M, M] (zero rows and columns there), per trial: the
    weighted Laplacian of the pair graph without the reference's row and column."""
    t_n, k_n = d.shape
    tt = np.broadcast_to(np.arange(t_n)[:, None], (t_n, k_n))
    used = w > 0
    info = np.zeros((t_n, m_n, m_n))
    np.add.at(info, (tt, pi, pi), w)
    np.add.at(info, (tt, pj, pj), w)
    np.add.at(info, (tt, pi, pj), -w)
    np.add.at(info, (tt, pj, pi), -w)
    rhs = np.zeros((t_n, m_n))
    wd = np.where(used, w * d, 0.0)
    np.add.at(rhs, (tt, pj), wd)
    np.add.at(rhs, (tt, pi), -wd)
    free = np.zeros((t_n, m_n), dtype=bool)
    free[tt[used], pi[used]] = True
    free[tt[used], pj[used]] = True
    free[np.arange(t_n), ref] = False
    info = np.where(free[:, :, None] & free[:, None, :], info, 0.0)
    rhs = np.where(free, rhs, 0.0)
    reg = info + np.where(free, 0.0, 1.0)[:, :, None] * np.eye(m_n)
    reg[~connected] = np.eye(m_n)  # no star form: these trials come back unconverged
    s = np.linalg.solve(reg, rhs[..., None])[..., 0]
    return np.where(free, s, 0.0), info, free


def chan_pairs(anchors, pi, pj, d, w, x0, alt, alt_w, ref, connected, *, n_reweight=3):
    """Chan & Ho on per-pair errors (see the module docstring).

    ``anchors`` [T, M, 3] (finite), ``pi``/``pj``/``d``/``w`` [T, K] (``w`` 0 on unused
    rows), ``x0`` [T, 3] (picks the root of the minimal case), ``alt``/``alt_w`` [T],
    ``ref`` [T] the reference anchor, ``connected`` [T] bool. Returns (position [T, 3],
    converged [T]) in the anchors' frame.
    """
    t_n, m_n, _ = anchors.shape
    has_alt = bool(np.any(alt_w > 0))
    s, info, free = _star_information(pi, pj, d, w, m_n, ref, connected)
    a0 = anchors[np.arange(t_n), ref]
    a = np.where(free[..., None], anchors - a0[:, None, :], 0.0)
    ranges = np.ones((t_n, m_n))
    n_eq = free.sum(axis=1) + (alt_w > 0)
    minimal = n_eq == 3
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for k in range(n_reweight + 1):
            m = np.concatenate([a, s[..., None]], axis=-1) / ranges[..., None]
            b = 0.5 * (np.sum(a**2, axis=-1) - s**2) / ranges
            m = np.where(free[..., None], m, 0.0)
            b = np.where(free, b, 0.0)
            im = info @ m
            fim = np.swapaxes(m, 1, 2) @ im
            rhs = (np.swapaxes(im, 1, 2) @ b[..., None])[..., 0]
            fim[:, 2, 2] += alt_w
            rhs[:, 2] += alt_w * np.where(alt_w > 0, alt - a0[:, 2], 0.0)
            if k == 0:
                x_min = _minimal(SimpleNamespace(x0=x0 - a0), fim, rhs)
            theta = spd_solve(fim, rhs[:, :, None])[:, :, 0]
            if k < n_reweight:
                est = np.where(minimal[:, None], x_min, theta[:, :3])
                r = np.linalg.norm(est[:, None, :] - a, axis=-1)
                ranges = np.where(free & np.isfinite(r) & (r > 0), r, 1.0)
        if has_alt:
            x = _stage2_linear(theta, fim, 1)
        else:
            lin = _stage2_linear(theta, fim, 3)
            sq = _stage2_squares(theta, fim)
            costs = []
            for cand in (lin, sq):
                fin = np.all(np.isfinite(cand), axis=1)
                c = pair_cost(anchors, pi, pj, d, w, alt, alt_w,
                              np.where(fin[:, None], cand + a0, 0.0))[0]  # fmt: skip
                costs.append(np.where(fin & np.isfinite(c), c, np.inf))
            x = np.where((costs[1] < costs[0])[:, None], sq, lin)
    x = np.where(minimal[:, None], x_min, x) + a0
    ok = connected & (n_eq >= 3) & np.all(np.isfinite(x), axis=1)
    return np.where(ok[:, None], x, np.nan), ok


def _descend(anchors, pi, pj, d, w, alt, alt_w, x0, valid, max_iter, gtol, c1, lo, hi):
    """One preconditioned Barzilai-Borwein descent per trial, all trials at once."""
    t_n = x0.shape[0]
    x = x0.copy()
    converged = np.zeros(t_n, dtype=bool)
    iterations = np.zeros(t_n, dtype=int)

    def at(idx, xa):
        return pair_cost(anchors[idx], pi[idx], pj[idx], d[idx], w[idx], alt[idx], alt_w[idx],
                         xa, full=True)  # fmt: skip

    idx = np.flatnonzero(valid & np.all(np.isfinite(x0), axis=1))
    cost, grad, normal, e, ri, rj = at(idx, x[idx])
    with np.errstate(divide="ignore", invalid="ignore"):
        precond = 1.0 / np.stack([normal[:, 0, 0], normal[:, 1, 1], normal[:, 2, 2]], axis=1)
    keep = np.all(np.isfinite(precond) & (precond > 0), axis=1) & np.isfinite(cost)
    direction = -precond * grad
    done = np.linalg.norm(direction, axis=1) <= gtol * (1.0 + np.linalg.norm(x[idx], axis=1))
    converged[idx[done & keep]] = True
    keep &= ~done
    idx, cost, grad = idx[keep], cost[keep], grad[keep]
    e, ri, rj = e[keep], ri[keep], rj[keep]
    precond, direction = precond[keep], direction[keep]
    alpha = np.ones(idx.size)
    for _ in range(max_iter):
        if idx.size == 0:
            break
        iterations[idx] += 1
        step = alpha[:, None] * direction
        x_new = x[idx] + step
        c_new, g_new, _, e_new, ri_new, rj_new = at(idx, x_new)
        change = cost_change(anchors[idx], pi[idx], pj[idx], w[idx], alt_w[idx], x_new, step,
                             e, ri, rj, x[idx, 2] - alt[idx])  # fmt: skip
        slope = 2.0 * np.sum(grad * direction, axis=1)
        accept = (change <= c1 * alpha * slope) & np.isfinite(c_new)
        alpha = next_step(step, g_new - grad, precond, accept, alpha, lo, hi)
        x[idx[accept]] = x_new[accept]
        cost = np.where(accept, c_new, cost)
        grad = np.where(accept[:, None], g_new, grad)
        e = np.where(accept[:, None], e_new, e)
        ri = np.where(accept[:, None], ri_new, ri)
        rj = np.where(accept[:, None], rj_new, rj)
        direction, conv, keep = stop_rule(precond, grad, x[idx], accept, alpha, gtol)
        converged[idx[conv]] = True
        idx, cost, grad = idx[keep], cost[keep], grad[keep]
        e, ri, rj = e[keep], ri[keep], rj[keep]
        precond, direction, alpha = precond[keep], direction[keep], alpha[keep]
    return x, converged, iterations


def gd_pairs(anchors, pi, pj, d, w, x0, alt, alt_w, restart_from, *, max_iter=1000,
             gtol=1e-10, c1=1e-4, alpha_range=(1e-3, 1e3)):  # fmt: skip
    """The paper's descent on per-pair errors (see the module docstring), in the frame of
    ``anchors`` (centre it for conditioning). ``restart_from()`` gives Chan & Ho's
    positions [T, 3] for the restart. Returns (position, converged, iterations)."""
    lo, hi = (float(v) for v in alpha_range)
    if not (0.0 < lo <= hi and np.isfinite(hi)):
        raise ValueError(f"alpha_range = {alpha_range!r} must be finite with 0 < low <= high")
    valid = np.any(w > 0, axis=1)
    x, conv, its = _descend(anchors, pi, pj, d, w, alt, alt_w, x0, valid, max_iter, gtol, c1,
                            lo, hi)  # fmt: skip
    # the restart rule: unconverged outside the region the used anchors span
    t = np.arange(anchors.shape[0])[:, None]
    node = np.zeros(anchors.shape[:2], dtype=bool)
    node[np.broadcast_to(t, pi.shape)[w > 0], pi[w > 0]] = True
    node[np.broadcast_to(t, pj.shape)[w > 0], pj[w > 0]] = True
    count = np.maximum(node.sum(axis=1), 1)[:, None]
    centre = np.sum(np.where(node[..., None], anchors, 0.0), axis=1) / count
    spread = np.max(np.where(node, np.linalg.norm(anchors - centre[:, None], axis=2), 0.0), 1)
    extent = spread + np.linalg.norm(np.where(np.isfinite(x0), x0, centre) - centre, axis=1)
    with np.errstate(invalid="ignore"):
        far = valid & ~conv & ~(np.linalg.norm(x - centre, axis=1) <= extent)
    rows = np.flatnonzero(far)
    if rows.size:
        start = restart_from()[rows]
        fin = np.all(np.isfinite(start), axis=1)
        rows, start = rows[fin], start[fin]
        sub = (a[rows] for a in (anchors, pi, pj, d, w, alt, alt_w))
        x2, c2, i2 = _descend(*sub, start, np.ones(rows.size, dtype=bool), max_iter, gtol, c1,
                              lo, hi)  # fmt: skip
        its[rows] += i2
        x[rows[c2]] = x2[c2]
        conv[rows[c2]] = True
    return x, conv, its
