"""Compiled kernel of :func:`hexloc.bounds.tdoa_crlb_3d` (numba).

The same computation as the numpy path (:func:`hexloc.bounds.tdoa_crlb`, then the square
root of the trace), per trial and mask, looping over the used nodes only: the
Sherman-Morrison form of the range-difference information, the altimeter prior, the same
identifiability test (:func:`hexloc.bounds.identifiable`) and the same Jacobi-scaled
Cholesky inverse (:func:`hexloc.bounds.spd_solve`), with the same NaN rules. Sums run in node
order, so values agree with the numpy path to rounding (about 1e-15 relative), and a trial's
value does not depend on the batch it is computed in.
"""

from __future__ import annotations

import math

import numpy as np

from hexloc._jit import drop_stale_caches, njit


@njit(cache=True, error_model="numpy", helper=True)
def identifiable(n, rcond_min):
    """:func:`hexloc.bounds.identifiable` of one packed matrix ``n`` (entries 00 01 02 11
    12 22)."""
    for i in range(6):
        if not math.isfinite(n[i]):
            return False
    if not (n[0] > 0 and n[3] > 0 and n[5] > 0):
        return False
    s0 = 1.0 / math.sqrt(n[0])
    s1 = 1.0 / math.sqrt(n[3])
    s2 = 1.0 / math.sqrt(n[5])
    a12 = n[1] * s0 * s1
    a13 = n[2] * s0 * s2
    a23 = n[4] * s1 * s2
    det = 1.0 + 2.0 * a12 * a13 * a23 - a12 * a12 - a13 * a13 - a23 * a23
    cof = 3.0 - a12 * a12 - a13 * a13 - a23 * a23
    lam = det / cof
    return math.isfinite(lam) and lam >= rcond_min


@njit(cache=True, error_model="numpy", inline="always", helper=True)
def add_outer(f, w, g0, g1, g2):
    """``f += w g g^T`` for the packed symmetric 3x3 ``f`` (entries 00 01 02 11 12 22)."""
    f[0] += w * g0 * g0
    f[1] += w * g0 * g1
    f[2] += w * g0 * g2
    f[3] += w * g1 * g1
    f[4] += w * g1 * g2
    f[5] += w * g2 * g2


@njit(cache=True, error_model="numpy", helper=True)
def _inverse_trace(f, rcond_min, a, low, y, x):
    """Trace of the inverse of the symmetric 3x3 ``f`` (packed: 00 01 02 11 12 22), NaN
    if it fails :func:`identifiable` or its Cholesky factorisation."""
    if not identifiable(f, rcond_min):
        return np.nan
    s1, s2, s3 = 1.0 / math.sqrt(f[0]), 1.0 / math.sqrt(f[3]), 1.0 / math.sqrt(f[5])
    # spd_solve(f, I) in its order of operations: Jacobi scaling, Cholesky by columns,
    # forward and back substitution per right-hand side, then the scaling back.
    sc = y  # the scale factors, in the work vector the substitution overwrites later
    sc[0], sc[1], sc[2] = s1, s2, s3
    a[0, 0] = f[0] * s1 * s1
    a[1, 1] = f[3] * s2 * s2
    a[2, 2] = f[5] * s3 * s3
    a[0, 1] = a[1, 0] = f[1] * s1 * s2
    a[0, 2] = a[2, 0] = f[2] * s1 * s3
    a[1, 2] = a[2, 1] = f[4] * s2 * s3
    for i in range(3):
        for j in range(3):
            low[i, j] = 0.0
    for j in range(3):
        acc = 0.0
        for k in range(j):
            acc += low[j, k] ** 2
        piv = a[j, j] - acc
        if not piv > 0:
            return np.nan
        ljj = math.sqrt(piv)
        low[j, j] = ljj
        for i in range(j + 1, 3):
            acc = 0.0
            for k in range(j):
                acc += low[i, k] * low[j, k]
            low[i, j] = (a[i, j] - acc) / ljj
    total = 0.0
    for col in range(3):
        for i in range(3):
            acc = 0.0
            for k in range(i):
                acc += low[i, k] * x[3 + k]
            b = (s1 if i == 0 else (s2 if i == 1 else s3)) if i == col else 0.0
            x[3 + i] = (b - acc) / low[i, i]
        for i in range(2, -1, -1):
            acc = 0.0
            for k in range(i + 1, 3):
                acc += low[k, i] * x[k]
            x[i] = (x[3 + i] - acc) / low[i, i]
        total += x[col] * sc[col]
    return total


@njit(cache=True, error_model="numpy")
def crlb_3d_kernel(anchors, position, range_std, masks, has_alt, alt_w, rcond_min):
    """sqrt(trace CRLB) per mask and trial.

    Parameters
    ----------
    anchors : [T, N, 3]; position : [T, 3]; range_std : [T, N]
    masks : bool [S, T, N]
    has_alt : bool; alt_w : [T] altimeter weight sigma_h^-2 (ignored without)
    rcond_min : float

    Returns
    -------
    [S, T], NaN where the bound does not exist.
    """
    n_s, n_t, n_n = masks.shape
    out = np.empty((n_s, n_t))  # NaN; a loop, not np.full (one implementation less to compile)
    for s in range(n_s):
        for t in range(n_t):
            out[s, t] = np.nan
    f = np.empty(6)
    a = np.empty((3, 3))
    low = np.empty((3, 3))
    y = np.empty(3)
    x = np.empty(6)  # the solution and, in 3..5, the forward substitution
    for t in range(n_t):
        x0, x1, x2 = position[t, 0], position[t, 1], position[t, 2]
        if not (math.isfinite(x0) and math.isfinite(x1) and math.isfinite(x2)):
            continue
        aw = 0.0
        if has_alt:
            aw = alt_w[t]
            if not (math.isfinite(aw) and aw > 0):
                continue
        for s in range(n_s):
            m = masks[s, t]
            if not m[0]:
                continue
            ok = True
            for n in range(n_n):
                if m[n]:
                    sd = range_std[t, n]
                    if not (math.isfinite(sd) and sd > 0):
                        ok = False
                    for k in range(3):
                        if not math.isfinite(anchors[t, n, k]):
                            ok = False
            used = 0
            for n in range(n_n):
                if m[n]:
                    used += 1
            if not ok or used - 1 + (1 if has_alt else 0) < 3:  # fewer equations than unknowns
                continue
            d0 = x0 - anchors[t, 0, 0]
            d1 = x1 - anchors[t, 0, 1]
            d2 = x2 - anchors[t, 0, 2]
            r0 = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            u0, u1, u2 = d0 / r0, d1 / r0, d2 / r0
            s0sq = range_std[t, 0] ** 2
            sw = 0.0
            for n in range(1, n_n):
                if m[n]:
                    sw += 1.0 / range_std[t, n] ** 2
            gamma = s0sq / (1.0 + s0sq * sw)
            for i in range(6):
                f[i] = 0.0
            h0 = h1 = h2 = 0.0
            for n in range(1, n_n):
                if not m[n]:
                    continue
                w = 1.0 / range_std[t, n] ** 2
                e0 = x0 - anchors[t, n, 0]
                e1 = x1 - anchors[t, n, 1]
                e2 = x2 - anchors[t, n, 2]
                rn = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
                g0, g1, g2 = e0 / rn - u0, e1 / rn - u1, e2 / rn - u2
                add_outer(f, w, g0, g1, g2)
                h0 += w * g0
                h1 += w * g1
                h2 += w * g2
            f[0] -= gamma * h0 * h0
            f[1] -= gamma * h0 * h1
            f[2] -= gamma * h0 * h2
            f[3] -= gamma * h1 * h1
            f[4] -= gamma * h1 * h2
            f[5] -= gamma * h2 * h2
            f[5] += aw
            tr = _inverse_trace(f, rcond_min, a, low, y, x)
            out[s, t] = math.sqrt(tr) if tr >= 0 else np.nan
    return out


# A kernel whose helpers changed must not load its old machine code.
drop_stale_caches(globals())
