r"""Compiled kernels of :class:`hexloc.flight.tracking.TdoaEkf` (numba).

The same filter as the numpy implementation (``backend="numpy"``, the reference the tests
compare these kernels against), one trial at a time, each trial an independent loop over
its own used nodes only (no padded rows, no identity blocks):

* :func:`predict_kernel` - :math:`x \leftarrow F x`, :math:`P \leftarrow F P F^T + Q`,
  with :math:`F` and :math:`Q` written out (no 6x6 products with zeros);
* :func:`tdoa_kernel` - the gated TDoA update on the :math:`K` used range differences:
  :math:`S = G P_{pp} G^T + R` (:math:`G` the position columns of the Jacobian, the only
  non-zero ones), a Cholesky factorisation of :math:`S` and one solve
  :math:`S [X, \mathbf{w}] = [G, \mathbf{y}]`; then the NIS :math:`\mathbf{y}^T\mathbf{w}`,
  the gain :math:`K = P_{:,p} X^T`, :math:`KH = P_{:,p} X^T G`, :math:`K R K^T = P_{:,p}
  (X^T R X) P_{:,p}^T` with :math:`R = \operatorname{diag}(s_n^2) + s_0^2 \mathbf{1}
  \mathbf{1}^T` applied through its structure, and Joseph's form;
* :func:`altitude_kernel` - the scalar altimeter update, in the numpy path's operation order;
* :func:`step_kernel` - one epoch of a tracker: predict and TDoA update with the manoeuvre
  fallback (:func:`_predict_tdoa1`), altimeter, the count of epochs without an accepted
  TDoA update and the reset, fused in one pass.

The per-trial pieces (:func:`_predict1`, :func:`_tdoa1`, :func:`_predict_tdoa1`,
:func:`_altitude1`, :func:`_reset1`) work in place on one trial's state and covariance and
take their scratch arrays from the caller, so that other filters can call them.

The numpy path does the same operations in the same order, batched over trials, with each
trial's used rows packed to the front of the block and exact zeros (an identity in
:math:`S`) behind them, which change no sum: the two give the same bits (tested on random
batches and on whole flights). A trial whose :math:`S` is not numerically positive definite
(only possible with non-finite or overflowing inputs) is not updated.

Compiled with ``cache=True`` and ``error_model="numpy"``, no fast-math flags: the first
use in an environment compiles and stores the machine code next to this file; later
processes load it (:func:`hexloc.flight.tracking.warm_up` does it before the engine forks workers).
"""

from __future__ import annotations

import math

import numpy as np

from hexloc._jit import drop_stale_caches, njit

_JIT = {"cache": True, "error_model": "numpy"}


@njit(**_JIT, helper=True)
def _finite_row(v):
    """All of ``v`` [n] finite (the length from the array, so one compiled version)."""
    for i in range(v.shape[0]):
        if not math.isfinite(v[i]):
            return False
    return True


@njit(**_JIT, helper=True)
def _copy_state(x_to, p_to, x_from, p_from):
    """``x_to[:6], p_to[:6, :6] = x_from, p_from`` element by element."""
    for i in range(6):
        x_to[i] = x_from[i]
        for j in range(6):
            p_to[i, j] = p_from[i, j]


@njit(**_JIT, helper=True)
def _predict1(x, p, dt, q):
    """One trial's constant-velocity prediction, in place."""
    for i in range(3):
        x[i] = x[i] + dt * x[i + 3]
    for i in range(3):  # F P: rows 0-2 gain dt times rows 3-5
        for j in range(6):
            p[i, j] = p[i, j] + dt * p[i + 3, j]
    for i in range(6):  # (F P) F^T: columns 0-2 gain dt times columns 3-5
        for j in range(3):
            p[i, j] = p[i, j] + dt * p[i, j + 3]
    q3 = q * (dt * dt * dt) / 3.0
    q2 = q * (dt * dt) / 2.0
    q1 = q * dt
    for i in range(3):
        p[i, i] += q3
        p[i, i + 3] += q2
        p[i + 3, i] += q2
        p[i + 3, i + 3] += q1


@njit(**_JIT, helper=True)
def _tdoa1(x, p, anchors, z, s, mask, has_gate, thr, idx, g, y, dd, ls, rhs, c, cw, cv, m):
    """One trial's gated TDoA update, in place; returns (accepted, nis).

    ``idx`` .. ``m`` are scratch arrays (``[N]``, ``[N, 3]``, ``[N]``, ``[N]``, ``[N, N]``,
    ``[N, 4]``, ``[6, 3]`` x 3, ``[6, 6]``).
    """
    n = anchors.shape[0]
    if not (mask[0] and _finite_row(anchors[0]) and math.isfinite(s[0]) and s[0] > 0):
        return False, np.nan
    if not _finite_row(x):
        return False, np.nan
    k = 0
    for j in range(1, n):
        if (
            mask[j]
            and _finite_row(anchors[j])
            and math.isfinite(s[j])
            and s[j] > 0
            and math.isfinite(z[j - 1])
        ):
            idx[k] = j
            k += 1
    if k == 0:
        return False, np.nan
    # Range differences and the position block G of the Jacobian, used rows only.
    d0x, d0y, d0z = x[0] - anchors[0, 0], x[1] - anchors[0, 1], x[2] - anchors[0, 2]
    r0 = math.sqrt(d0x * d0x + d0y * d0y + d0z * d0z)
    u0x, u0y, u0z = d0x / r0, d0y / r0, d0z / r0
    s0 = s[0] ** 2
    for i in range(k):
        j = idx[i]
        dx, dy, dz = x[0] - anchors[j, 0], x[1] - anchors[j, 1], x[2] - anchors[j, 2]
        r = math.sqrt(dx * dx + dy * dy + dz * dz)
        g[i, 0] = dx / r - u0x
        g[i, 1] = dy / r - u0y
        g[i, 2] = dz / r - u0z
        y[i] = z[j - 1] - (r - r0)
        dd[i] = s[j] ** 2
    # S = G P_pp G^T + R (lower triangle), factorised in place: S = L L^T.
    for i in range(k):
        gp0 = g[i, 0] * p[0, 0] + g[i, 1] * p[1, 0] + g[i, 2] * p[2, 0]
        gp1 = g[i, 0] * p[0, 1] + g[i, 1] * p[1, 1] + g[i, 2] * p[2, 1]
        gp2 = g[i, 0] * p[0, 2] + g[i, 1] * p[1, 2] + g[i, 2] * p[2, 2]
        for j in range(i + 1):
            rr = s0 + dd[i] if i == j else s0
            ls[i, j] = gp0 * g[j, 0] + gp1 * g[j, 1] + gp2 * g[j, 2] + rr
    for j in range(k):
        acc = ls[j, j]
        for c_ in range(j):
            acc -= ls[j, c_] * ls[j, c_]
        if not acc > 0.0:  # not positive definite (or NaN)
            return False, np.nan
        djj = math.sqrt(acc)
        ls[j, j] = djj
        for i in range(j + 1, k):
            acc = ls[i, j]
            for c_ in range(j):
                acc -= ls[i, c_] * ls[j, c_]
            ls[i, j] = acc / djj
    # Solve S [X, w] = [G, y]: forward, then backward substitution.
    for i in range(k):
        for col in range(3):
            rhs[i, col] = g[i, col]
        rhs[i, 3] = y[i]
    for col in range(4):
        for i in range(k):
            acc = rhs[i, col]
            for j in range(i):
                acc -= ls[i, j] * rhs[j, col]
            rhs[i, col] = acc / ls[i, i]
        for i in range(k - 1, -1, -1):
            acc = rhs[i, col]
            for j in range(k - 1, i, -1):  # descending: the numpy path's column order
                acc -= ls[j, i] * rhs[j, col]
            rhs[i, col] = acc / ls[i, i]
    nis = 0.0
    for i in range(k):
        nis += y[i] * rhs[i, 3]
    if has_gate and not nis <= thr[k]:
        return False, nis
    # W = X^T G (KH = C W), V = X^T R X (K R K^T = C V C^T), b = X^T y (K y = C b).
    w00 = w01 = w02 = w10 = w11 = w12 = w20 = w21 = w22 = 0.0
    v00 = v01 = v02 = v11 = v12 = v22 = 0.0
    e0 = e1 = e2 = 0.0
    b0 = b1 = b2 = 0.0
    for i in range(k):
        x0_, x1_, x2_ = rhs[i, 0], rhs[i, 1], rhs[i, 2]
        w00 += x0_ * g[i, 0]
        w01 += x0_ * g[i, 1]
        w02 += x0_ * g[i, 2]
        w10 += x1_ * g[i, 0]
        w11 += x1_ * g[i, 1]
        w12 += x1_ * g[i, 2]
        w20 += x2_ * g[i, 0]
        w21 += x2_ * g[i, 1]
        w22 += x2_ * g[i, 2]
        v00 += dd[i] * x0_ * x0_
        v01 += dd[i] * x0_ * x1_
        v02 += dd[i] * x0_ * x2_
        v11 += dd[i] * x1_ * x1_
        v12 += dd[i] * x1_ * x2_
        v22 += dd[i] * x2_ * x2_
        e0 += x0_
        e1 += x1_
        e2 += x2_
        b0 += x0_ * y[i]
        b1 += x1_ * y[i]
        b2 += x2_ * y[i]
    v00 += s0 * e0 * e0
    v01 += s0 * e0 * e1
    v02 += s0 * e0 * e2
    v11 += s0 * e1 * e1
    v12 += s0 * e1 * e2
    v22 += s0 * e2 * e2
    for i in range(6):
        ci0, ci1, ci2 = p[i, 0], p[i, 1], p[i, 2]
        c[i, 0], c[i, 1], c[i, 2] = ci0, ci1, ci2
        cw[i, 0] = ci0 * w00 + ci1 * w10 + ci2 * w20
        cw[i, 1] = ci0 * w01 + ci1 * w11 + ci2 * w21
        cw[i, 2] = ci0 * w02 + ci1 * w12 + ci2 * w22
        cv[i, 0] = ci0 * v00 + ci1 * v01 + ci2 * v02
        cv[i, 1] = ci0 * v01 + ci1 * v11 + ci2 * v12
        cv[i, 2] = ci0 * v02 + ci1 * v12 + ci2 * v22
    # Joseph's form: (I - KH) P (I - KH)^T + K R K^T; KH = [C W, 0].
    for i in range(6):
        for j in range(6):
            m[i, j] = p[i, j] - (cw[i, 0] * p[0, j] + cw[i, 1] * p[1, j] + cw[i, 2] * p[2, j])
    for i in range(6):
        for j in range(6):
            p[i, j] = (
                m[i, j]
                - (m[i, 0] * cw[j, 0] + m[i, 1] * cw[j, 1] + m[i, 2] * cw[j, 2])
                + (cv[i, 0] * c[j, 0] + cv[i, 1] * c[j, 1] + cv[i, 2] * c[j, 2])
            )
    for i in range(6):
        x[i] = x[i] + (c[i, 0] * b0 + c[i, 1] * b1 + c[i, 2] * b2)
    return True, nis


@njit(**_JIT, helper=True)
def _predict_tdoa1(
    x, p, dt, q, qm, anchors, z, s, mask, has_gate, thr,
    idx, g, y, dd, ls, rhs, c, cw, cv, m, xs, ps,
):  # fmt: skip
    """One trial's prediction and gated TDoA update with the manoeuvre fallback, in place;
    returns (accepted, nis, manoeuvre).

    The cruise model (PSD ``q``) first; if the gate refuses its update and ``qm > 0``, the
    prediction is redone from the previous state with the manoeuvre PSD ``qm`` and the
    update tried again. The manoeuvre prediction stands if that one is refused too (its
    wider covariance lets the next epoch's update in). ``manoeuvre``: the manoeuvre model
    was used. ``xs`` [6] and ``ps`` [6, 6] are scratch (the state before the step); the
    others are :func:`_tdoa1`'s.
    """
    if qm > 0.0:
        _copy_state(xs, ps, x, p)
    _predict1(x, p, dt, q)
    acc, nis = _tdoa1(
        x, p, anchors, z, s, mask, has_gate, thr, idx, g, y, dd, ls, rhs, c, cw, cv, m
    )
    if acc or not qm > 0.0 or not math.isfinite(nis):
        return acc, nis, False
    _copy_state(x, p, xs, ps)
    _predict1(x, p, dt, qm)
    acc, nis = _tdoa1(
        x, p, anchors, z, s, mask, has_gate, thr, idx, g, y, dd, ls, rhs, c, cw, cv, m
    )
    return acc, nis, True


@njit(**_JIT, helper=True)
def _altitude1(x, p, z, sd, k, row):
    """One trial's altimeter update, in place, in the numpy path's operation order."""
    if not (math.isfinite(z) and _finite_row(x)):
        return
    var = sd**2
    s = p[2, 2] + var
    for i in range(6):
        k[i] = p[i, 2] / s
    y = z - x[2]
    for j in range(6):  # A = P - k P[2, :]
        row[j] = p[2, j]
    for i in range(6):
        for j in range(6):
            p[i, j] = p[i, j] - k[i] * row[j]
    for i in range(6):  # A - A[:, 2] k^T + var k k^T
        a2 = p[i, 2]
        for j in range(6):
            p[i, j] = p[i, j] - a2 * k[j] + var * k[i] * k[j]
    for i in range(6):
        x[i] = x[i] + k[i] * y


@njit(**_JIT, helper=True)
def _reset1(x, p, pos, sp, sv):
    """Restart one trial at ``pos`` with zero velocity and the diagonal prior."""
    for i in range(6):
        for j in range(6):
            p[i, j] = 0.0
    for i in range(3):
        x[i] = pos[i]
        x[i + 3] = 0.0
        p[i, i] = sp**2
        p[i + 3, i + 3] = sv**2


@njit(**_JIT)
def predict_kernel(x, p, dt, q):
    """``x`` [T, 6], ``p`` [T, 6, 6], ``dt`` [T] [s], ``q`` [m^2/s^3] -> new (x, p)."""
    xo, po = x.copy(), p.copy()
    for t in range(x.shape[0]):
        _predict1(xo[t], po[t], dt[t], q)
    return xo, po


@njit(**_JIT, helper=True)
def _tdoa_scratch(n):
    """:func:`_tdoa1`'s scratch arrays for ``n`` nodes: idx, g, y, dd, ls, rhs, c, cw, cv,
    m."""
    idx = np.empty(n, dtype=np.int64)
    g, y, dd = np.empty((n, 3)), np.empty(n), np.empty(n)
    ls, rhs = np.empty((n, n)), np.empty((n, 4))
    c, cw, cv, m = np.empty((6, 3)), np.empty((6, 3)), np.empty((6, 3)), np.empty((6, 6))
    return idx, g, y, dd, ls, rhs, c, cw, cv, m


@njit(**_JIT)
def tdoa_kernel(x, p, anchors, z, s, mask, has_gate, thr):
    """Gated TDoA update of every trial -> new (x, p), accepted [T], nis [T]."""
    t_n, n = anchors.shape[0], anchors.shape[1]
    xo, po = x.copy(), p.copy()
    acc = np.empty(t_n, dtype=np.bool_)  # set for every trial below
    nis = np.empty(t_n)
    idx, g, y, dd, ls, rhs, c, cw, cv, m = _tdoa_scratch(n)
    for t in range(t_n):
        acc[t], nis[t] = _tdoa1(
            xo[t], po[t], anchors[t], z[t], s[t], mask[t], has_gate, thr,
            idx, g, y, dd, ls, rhs, c, cw, cv, m,
        )  # fmt: skip
    return xo, po, acc, nis


@njit(**_JIT)
def altitude_kernel(x, p, z, sd):
    """Altimeter update of every trial (readings ``z`` [T], std ``sd`` [T]) -> (x, p)."""
    xo, po = x.copy(), p.copy()
    k, row = np.empty(6), np.empty(6)
    for t in range(x.shape[0]):
        _altitude1(xo[t], po[t], z[t], sd[t], k, row)
    return xo, po


@njit(**_JIT)
def step_kernel(
    x, p, misses, dt, q, qm, anchors, z, s, mask, has_gate, thr, alt, alt_sd,
    reset_after, fix, sp, sv,
):  # fmt: skip
    """One epoch of every trial: predict and gated TDoA update with the manoeuvre fallback
    (PSD ``qm``, 0: none; :func:`_predict_tdoa1`), altimeter update, then the count of
    consecutive epochs without an accepted TDoA update and, if ``reset_after`` > 0, the
    restart at ``fix`` [T, 3] of the trials that reached it (a finite fix only).

    Returns new (x, p, misses), accepted [T], nis [T], reset [T], manoeuvre [T].
    """
    t_n, n = anchors.shape[0], anchors.shape[1]
    xo, po, mo = x.copy(), p.copy(), misses.copy()
    # np.empty and loops: np.zeros and np.full compile an implementation each (see
    # hexloc.solvers._kernels.trial_outputs); acc, nis and man are set for every trial.
    acc = np.empty(t_n, dtype=np.bool_)
    reset = np.empty(t_n, dtype=np.bool_)
    man = np.empty(t_n, dtype=np.bool_)
    nis = np.empty(t_n)
    idx, g, y, dd, ls, rhs, c, cw, cv, m = _tdoa_scratch(n)
    k, row = np.empty(6), np.empty(6)
    xs, ps = np.empty(6), np.empty((6, 6))
    for t in range(t_n):
        reset[t] = False
        xt, pt = xo[t], po[t]
        acc[t], nis[t], man[t] = _predict_tdoa1(
            xt, pt, dt[t], q, qm, anchors[t], z[t], s[t], mask[t], has_gate, thr,
            idx, g, y, dd, ls, rhs, c, cw, cv, m, xs, ps,
        )  # fmt: skip
        _altitude1(xt, pt, alt[t], alt_sd[t], k, row)
        mo[t] = 0 if acc[t] else mo[t] + 1
        if reset_after > 0 and mo[t] >= reset_after and _finite_row(fix[t]):
            _reset1(xt, pt, fix[t], sp, sv)
            reset[t] = True
            mo[t] = 0
    return xo, po, mo, acc, nis, reset, man


# A kernel whose helpers changed must not load its old machine code.
drop_stale_caches(globals())
