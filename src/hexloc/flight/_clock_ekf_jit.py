r"""Compiled kernel of :class:`hexloc.flight.clock_ekf.ClockTdoaEkf` (numba).

The same filter as the numpy implementation, one trial at a time and without its dense
products: the prediction adds the transition's few non-zero entries row by row and column
by column; the TDoA update forms :math:`C = P H^T` from the :math:`K` used rows only (each
row of :math:`H` has three position entries and two clock entries), :math:`S = H C + R`,
its Cholesky factor, the gain :math:`K = C S^{-1}` and Joseph's form expanded,
:math:`P - K C^T - C K^T + K (H P H^T + R) K^T`, which holds for any gain; so an epoch
costs :math:`O(D^2 K)` for :math:`D = 6 + 2M` states instead of :math:`O(D^3)`. The two
backends agree to rounding, not to the bit (tested).

Compiled with ``cache=True`` and ``error_model="numpy"``, no fast-math flags.
"""

from __future__ import annotations

import math

import numpy as np

from hexloc._jit import drop_stale_caches, njit

_JIT = {"cache": True, "error_model": "numpy"}


@njit(**_JIT, helper=True)
def _predict1(x, p, dt, q, qb, m):
    """One trial's prediction in place: constant velocity and b += rate dt per node."""
    d = x.shape[0]
    for i in range(3):
        x[i] += dt * x[i + 3]
    for i in range(m):
        x[6 + i] += dt * x[6 + m + i]
    # P <- F P: rows
    for i in range(3):
        for j in range(d):
            p[i, j] += dt * p[i + 3, j]
    for i in range(m):
        for j in range(d):
            p[6 + i, j] += dt * p[6 + m + i, j]
    # (F P) F^T: columns
    for j in range(3):
        for i in range(d):
            p[i, j] += dt * p[i, j + 3]
    for j in range(m):
        for i in range(d):
            p[i, 6 + j] += dt * p[i, 6 + m + j]
    q3, q2, q1 = q * dt * dt * dt / 3.0, q * dt * dt / 2.0, q * dt
    for i in range(3):
        p[i, i] += q3
        p[i, i + 3] += q2
        p[i + 3, i] += q2
        p[i + 3, i + 3] += q1
    for i in range(m):
        p[6 + i, 6 + i] += qb * dt


@njit(**_JIT, helper=True)
def _resync1(x, p, vb, cbr, vr, m):
    """One trial's clock states to their prior after a sync, in place."""
    d = x.shape[0]
    for i in range(6, d):
        x[i] = 0.0
        for j in range(d):
            p[i, j] = 0.0
            p[j, i] = 0.0
    for i in range(m):
        p[6 + i, 6 + i] = vb
        p[6 + i, 6 + m + i] = cbr
        p[6 + m + i, 6 + i] = cbr
        p[6 + m + i, 6 + m + i] = vr


@njit(**_JIT, helper=True)
def _tdoa1(x, p, a, z, s, mask, ids, has_gate, thr):
    """One trial's gated TDoA update in place -> (accepted, nis)."""
    n = a.shape[0]
    d = x.shape[0]
    for i in range(d):
        if not math.isfinite(x[i]):
            return False, np.nan
    if not mask[0] or not (math.isfinite(s[0]) and s[0] > 0):
        return False, np.nan
    for c in range(3):
        if not math.isfinite(a[0, c]):
            return False, np.nan
    use = np.empty(n - 1, dtype=np.int64)
    k = 0
    for j in range(1, n):
        ok = mask[j] and math.isfinite(s[j]) and s[j] > 0 and math.isfinite(z[j - 1])
        for c in range(3):
            ok = ok and math.isfinite(a[j, c])
        if ok:
            use[k] = j
            k += 1
    if k == 0:
        return False, np.nan
    # Unit vector from the reference, Jacobian position entries, innovations.
    d0 = x[:3] - a[0]
    r0 = math.sqrt(d0[0] * d0[0] + d0[1] * d0[1] + d0[2] * d0[2])
    g = np.empty((k, 3))
    y = np.empty(k)
    col1 = np.empty(k, dtype=np.int64)
    col0 = 6 + ids[0]
    for r in range(k):
        j = use[r]
        dj = x[:3] - a[j]
        rj = math.sqrt(dj[0] * dj[0] + dj[1] * dj[1] + dj[2] * dj[2])
        for c in range(3):
            g[r, c] = dj[c] / rj - d0[c] / r0
        col1[r] = 6 + ids[j]
        y[r] = z[j - 1] - (rj - r0 + x[col1[r]] - x[col0])
    # C = P H^T [D, K]
    cm = np.empty((d, k))
    for i in range(d):
        for r in range(k):
            cm[i, r] = (
                p[i, 0] * g[r, 0] + p[i, 1] * g[r, 1] + p[i, 2] * g[r, 2]
                + p[i, col1[r]] - p[i, col0]
            )  # fmt: skip
    # S = H C + R
    sm = np.empty((k, k))
    s0 = s[0] * s[0]
    for r in range(k):
        for c in range(k):
            hc = g[r, 0] * cm[0, c] + g[r, 1] * cm[1, c] + g[r, 2] * cm[2, c]
            hc += cm[col1[r], c] - cm[col0, c]
            sm[r, c] = hc + s0
        sm[r, r] += s[use[r]] * s[use[r]]
    for r in range(k):  # symmetric by construction up to rounding
        for c in range(r):
            v = 0.5 * (sm[r, c] + sm[c, r])
            sm[r, c] = v
            sm[c, r] = v
    # Cholesky S = L L^T
    lo = np.zeros((k, k))
    for j in range(k):
        v = sm[j, j]
        for c in range(j):
            v -= lo[j, c] * lo[j, c]
        if not v > 0.0:
            return False, np.nan
        lo[j, j] = math.sqrt(v)
        for i in range(j + 1, k):
            w = sm[i, j]
            for c in range(j):
                w -= lo[i, c] * lo[j, c]
            lo[i, j] = w / lo[j, j]
    # w = S^-1 y; the gain's transpose K^T = S^-1 C^T, column by column of C^T.
    rhs = np.empty((k, d + 1))
    for r in range(k):
        for i in range(d):
            rhs[r, i] = cm[i, r]
        rhs[r, d] = y[r]
    for j in range(k):
        for i in range(d + 1):
            rhs[j, i] /= lo[j, j]
        for r in range(j + 1, k):
            f = lo[r, j]
            for i in range(d + 1):
                rhs[r, i] -= f * rhs[j, i]
    for j in range(k - 1, -1, -1):
        for i in range(d + 1):
            rhs[j, i] /= lo[j, j]
        for r in range(j):
            f = lo[j, r]
            for i in range(d + 1):
                rhs[r, i] -= f * rhs[j, i]
    nis = 0.0
    for r in range(k):
        nis += y[r] * rhs[r, d]
    if has_gate and not nis <= thr[k]:
        return False, nis
    # Joseph's form expanded: P - K C^T - C K^T + K S K^T, with K = C S^-1 (K^T = rhs).
    ks = np.empty((d, k))  # K S
    for i in range(d):
        for c in range(k):
            v = 0.0
            for r in range(k):
                v += rhs[r, i] * sm[r, c]
            ks[i, c] = v
    for i in range(d):
        for j in range(i, d):
            v = p[i, j]
            for r in range(k):
                v += -rhs[r, i] * cm[j, r] - cm[i, r] * rhs[r, j] + ks[i, r] * rhs[r, j]
            p[i, j] = v
            p[j, i] = v
    for i in range(d):
        v = 0.0
        for r in range(k):
            v += rhs[r, i] * y[r]
        x[i] += v
    return True, nis


@njit(**_JIT, helper=True)
def _altitude1(x, p, z, sd):
    """One trial's altimeter update in place (a reading that is not finite: none)."""
    d = x.shape[0]
    if not math.isfinite(z):
        return
    for i in range(d):
        if not math.isfinite(x[i]):
            return
    var = sd * sd
    s = p[2, 2] + var
    kv = np.empty(d)
    for i in range(d):
        kv[i] = p[i, 2] / s
    yv = z - x[2]
    row = p[2].copy()
    for i in range(d):
        for j in range(d):
            p[i, j] -= kv[i] * row[j]
    col = p[:, 2].copy()
    for i in range(d):
        for j in range(d):
            p[i, j] += -col[i] * kv[j] + var * kv[i] * kv[j]
    for i in range(d):
        x[i] += kv[i] * yv


@njit(**_JIT)
def clock_step_kernel(
    x, p, misses, dt, q, qm, qb, anchors, z, s, mask, ids, has_gate, thr, alt, alt_sd,
    reset_after, fix, sp, sv, synced, vb, cbr, vr,
):  # fmt: skip
    """One epoch of every trial, as :meth:`ClockTdoaEkf.step` -> new (x, p, misses),
    accepted [T], nis [T], reset [T], manoeuvre [T]."""
    t_n, d = x.shape
    m = (d - 6) // 2
    xo, po, mo = x.copy(), p.copy(), misses.copy()
    # np.empty and loops: np.zeros and np.full compile an implementation each (see
    # hexloc.solvers._kernels.trial_outputs); acc and nis are set for every trial.
    acc = np.empty(t_n, dtype=np.bool_)
    reset = np.empty(t_n, dtype=np.bool_)
    man = np.empty(t_n, dtype=np.bool_)
    nis = np.empty(t_n)
    for t in range(t_n):
        reset[t] = False
        man[t] = False
        xt, pt = xo[t], po[t]
        _predict1(xt, pt, dt[t], q, qb, m)
        if synced[t]:
            _resync1(xt, pt, vb[t], cbr[t], vr[t], m)
        acc[t], nis[t] = _tdoa1(xt, pt, anchors[t], z[t], s[t], mask[t], ids[t], has_gate, thr)
        if not acc[t] and math.isfinite(nis[t]) and qm > 0.0:
            man[t] = True
            for i in range(d):  # element-wise: xt[:] = compiles numba's shape-error path
                xt[i] = x[t, i]
                for j in range(d):
                    pt[i, j] = p[t, i, j]
            _predict1(xt, pt, dt[t], qm, qb, m)
            if synced[t]:
                _resync1(xt, pt, vb[t], cbr[t], vr[t], m)
            acc[t], nis[t] = _tdoa1(xt, pt, anchors[t], z[t], s[t], mask[t], ids[t], has_gate, thr)
        _altitude1(xt, pt, alt[t], alt_sd[t])
        mo[t] = 0 if acc[t] else mo[t] + 1
        fin = math.isfinite(fix[t, 0]) and math.isfinite(fix[t, 1]) and math.isfinite(fix[t, 2])
        if reset_after > 0 and mo[t] >= reset_after and fin:
            for i in range(3):
                xt[i] = fix[t, i]
                xt[i + 3] = 0.0
            for i in range(6):
                for j in range(d):
                    pt[i, j] = 0.0
                    pt[j, i] = 0.0
            for i in range(3):
                pt[i, i] = sp * sp
                pt[i + 3, i + 3] = sv * sv
            _resync1(xt, pt, vb[t], cbr[t], vr[t], m)
            reset[t] = True
            mo[t] = 0
    return xo, po, mo, acc, nis, reset, man


# A kernel whose helpers changed must not load its old machine code.
drop_stale_caches(globals())
