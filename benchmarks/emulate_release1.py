"""Can compiled kernels reproduce the first release's numpy gd and gauss_newton bit for bit?

The first release's numpy solvers summed over the padded node axis with ``np.sum`` and
``einsum`` on arrays whose node axis is contiguous in memory (``components[:, :, idx]``
puts the indexed trial axis outermost), for every batch size. On this numpy (x86-64,
baseline build of einsum) that means, per trial:

* ``add.reduce``: numpy's pairwise summation, eight accumulators over positions i mod 8,
  the tail added one by one, the result added to 0;
* ``einsum('nk,nk->k')``: two lanes (even / odd positions), four-fold unrolled with the
  blocks of a group of eight taken last first (6, 4, 2, 0 / 7, 5, 3, 1), no fused
  multiply-add, the rest in pairs, the lanes added at the end, then added to 0;
* sums over the three coordinates and everything else: left to right, no fused
  multiply-add.

The kernels below do exactly that on the used nodes only: each used node is visited in
the order, and added into the accumulator, that its padded position had (masked nodes
added exact zeros there). ``node_order=True`` runs the same kernels with plain node-order
sums, to separate the cost of the order from that of the rest of this (untuned) code.

Subcommands (the first two in the baseline's interpreter, the last in this tree's):

``capture CONFIG OUT``   run CONFIG, keep every solver call's inputs and results (pickle);
``compare CALLS``        the baseline's own solvers and these kernels on the captured calls;
``alone CALLS``          the baseline's solver on each problem alone and twice (first calls);
``time CALLS``           this tree's compiled kernels against these kernels, same problems.

Run all three: ``.venv/bin/python benchmarks/emulate_release1.py --baseline /tmp/rel1``
(a worktree of the first release with its own .venv). Takes about a minute.
"""

from __future__ import annotations

import argparse
import math
import pickle
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
from numba import njit

SOLVE_KEYS = ("range_std", "x0", "altitude", "altitude_std", "mask")


# --------------------------------------------------------------------------- kernels


@njit(error_model="numpy")
def _norm3(v):
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


@njit(error_model="numpy")
def _solve3(nm, b, lam, damped):
    out = np.empty(3)
    d1, d2, d3 = nm[0], nm[3], nm[5]
    ok = (d1 > 0) and (d2 > 0) and (d3 > 0)
    for k in range(6):
        if not np.isfinite(nm[k]):
            ok = False
    s1 = 1.0 / math.sqrt(d1) if d1 >= 0 else np.nan
    s2 = 1.0 / math.sqrt(d2) if d2 >= 0 else np.nan
    s3 = 1.0 / math.sqrt(d3) if d3 >= 0 else np.nan
    a12 = nm[1] * s1 * s2
    a13 = nm[2] * s1 * s3
    a23 = nm[4] * s2 * s3
    dia = 1.0 + lam if damped else 1.0
    b1, b2, b3 = b[0] * s1, b[1] * s2, b[2] * s3
    l11 = (math.sqrt(dia) if dia >= 0 else np.nan) * 1.0
    l21 = a12 / l11
    l31 = a13 / l11
    p22 = dia - l21**2
    l22 = math.sqrt(p22) if p22 >= 0 else np.nan
    l32 = (a23 - l31 * l21) / l22
    p33 = dia - l31**2 - l32**2
    l33 = math.sqrt(p33) if p33 >= 0 else np.nan
    ok = ok and (p22 > 0) and (p33 > 0)
    y1 = b1 / l11
    y2 = (b2 - l21 * y1) / l22
    y3 = (b3 - l31 * y1 - l32 * y2) / l33
    x3 = y3 / l33
    x2 = (y2 - l32 * x3) / l22
    x1 = (y1 - l21 * x2 - l31 * x3) / l11
    if ok:
        out[0] = x1 * s1
        out[1] = x2 * s2
        out[2] = x3 * s3
    else:
        out[:] = np.nan
    return out


@njit(error_model="numpy")
def schedule(mask_t, n_pad, pw, pwb, ln, lnb):
    """Visit orders over the used nodes j=1..N-1 (compact index k = 0..m-1).

    pw/pwb: pairwise groups (8 slots then the tail; or one sequential group if n < 8);
    ln/lnb: einsum lanes (lane 0 then lane 1), each in its visit order."""
    n = n_pad - 1
    comp = np.full(n, -1)
    m = 0
    for i in range(n):
        if mask_t[i + 1]:
            comp[i] = m
            m += 1
    k = 0
    if n < 8:
        for i in range(n):
            if comp[i] >= 0:
                pw[k] = comp[i]
                k += 1
        pwb[0] = 0
        for g in range(1, 10):
            pwb[g] = k  # one group (sequential); the others empty
        pwb[9] = k
    else:
        n8 = n - (n % 8)
        for g in range(8):
            pwb[g] = k
            i = g
            while i < n8:
                if comp[i] >= 0:
                    pw[k] = comp[i]
                    k += 1
                i += 8
        pwb[8] = k
        for i in range(n8, n):
            if comp[i] >= 0:
                pw[k] = comp[i]
                k += 1
        pwb[9] = k
    # einsum lanes: full blocks of 8 (6,4,2,0 / 7,5,3,1), then the rest ascending
    k = 0
    nb = (n // 8) * 8
    for lane in range(2):
        lnb[lane] = k
        b = 0
        while b < nb:
            for q in (6, 4, 2, 0):
                i = b + q + lane
                if comp[i] >= 0:
                    ln[k] = comp[i]
                    k += 1
            b += 8
        i = nb + lane
        while i < n:
            if comp[i] >= 0:
                ln[k] = comp[i]
                k += 1
            i += 2
    lnb[2] = k
    return m, n < 8


@njit(error_model="numpy", inline="always")
def gsum(v, pw, a, b):
    s = 0.0
    for q in range(a, b):
        s += v[pw[q]]
    return s


@njit(error_model="numpy", inline="always")
def pws(v, pw, pwb, seq):
    if seq:
        return 0.0 + gsum(v, pw, pwb[0], pwb[9])
    s0 = gsum(v, pw, pwb[0], pwb[1])
    s1 = gsum(v, pw, pwb[1], pwb[2])
    s2 = gsum(v, pw, pwb[2], pwb[3])
    s3 = gsum(v, pw, pwb[3], pwb[4])
    s4 = gsum(v, pw, pwb[4], pwb[5])
    s5 = gsum(v, pw, pwb[5], pwb[6])
    s6 = gsum(v, pw, pwb[6], pwb[7])
    s7 = gsum(v, pw, pwb[7], pwb[8])
    res = ((s0 + s1) + (s2 + s3)) + ((s4 + s5) + (s6 + s7))
    for q in range(pwb[8], pwb[9]):
        res += v[pw[q]]
    return 0.0 + res


@njit(error_model="numpy")
def _evaluate(
    A0,
    A,
    rd,
    w,
    m,
    gam,
    has_alt,
    alt,
    aw,
    x,
    st,
    old_r,
    r,
    e,
    dr,
    out,
    buf,
    we,
    pw,
    pwb,
    seq,
    ln,
    lnb,
    scr,
):
    """As emulate._evaluate on the m used nodes (A0 the reference, A [m, 3] the others)."""
    d0 = x[0] - A0[0]
    d1 = x[1] - A0[1]
    d2 = x[2] - A0[2]
    r0 = math.sqrt(0.0 + d0 * d0 + d1 * d1 + d2 * d2)
    u00, u01, u02 = d0 / r0, d1 / r0, d2 / r0
    jac = buf[0]
    wj = buf[1]
    if st is not None:
        ss = 0.0 + st[0] * st[0] + st[1] * st[1] + st[2] * st[2]
        num = 2.0 * (0.0 + st[0] * d0 + st[1] * d1 + st[2] * d2) - ss
        dr[0] = num / (r0 + old_r[0])
    r[0] = r0
    for j in range(m):
        a0 = x[0] - A[j, 0]
        a1 = x[1] - A[j, 1]
        a2 = x[2] - A[j, 2]
        rj = math.sqrt(0.0 + a0 * a0 + a1 * a1 + a2 * a2)
        r[j + 1] = rj
        if st is not None:
            num = 2.0 * (0.0 + st[0] * a0 + st[1] * a1 + st[2] * a2) - ss
            dr[j + 1] = num / (rj + old_r[j + 1])
        jac[0, j] = a0 / rj - u00
        jac[1, j] = a1 / rj - u01
        jac[2, j] = a2 / rj - u02
        ej = (rj - r0) - rd[j]
        e[j] = ej
        wj[0, j] = w[j] * jac[0, j]
        wj[1, j] = w[j] * jac[1, j]
        wj[2, j] = w[j] * jac[2, j]
        we[j] = w[j] * ej
    # pairwise sums of wj0, wj1, wj2, we: all four per group in one pass
    g = scr[0:36].reshape((9, 4))
    for grp in range(9):
        a0 = 0.0
        a1 = 0.0
        a2 = 0.0
        a3 = 0.0
        for q in range(pwb[grp], pwb[grp + 1]):
            k = pw[q]
            a0 += wj[0, k]
            a1 += wj[1, k]
            a2 += wj[2, k]
            a3 += we[k]
        g[grp, 0] = a0
        g[grp, 1] = a1
        g[grp, 2] = a2
        g[grp, 3] = a3
    sums = scr[36:40]
    for c in range(4):
        if seq:
            sums[c] = 0.0 + g[0, c]
        else:
            res = ((g[0, c] + g[1, c]) + (g[2, c] + g[3, c])) + (
                (g[4, c] + g[5, c]) + (g[6, c] + g[7, c])
            )
            # the tail is added element by element
            for q in range(pwb[8], pwb[9]):
                k = pw[q]
                res += (wj[0, k], wj[1, k], wj[2, k], we[k])[c]
            sums[c] = 0.0 + res
    swj0, swj1, swj2, swe = sums[0], sums[1], sums[2], sums[3]
    # einsum dots: ten accumulators per lane in one pass
    acc = scr[40:60].reshape((2, 10))
    for lane in range(2):
        c0 = 0.0
        c1 = 0.0
        c2 = 0.0
        c3 = 0.0
        c4 = 0.0
        c5 = 0.0
        c6 = 0.0
        c7 = 0.0
        c8 = 0.0
        c9 = 0.0
        for q in range(lnb[lane], lnb[lane + 1]):
            k = ln[q]
            j0 = jac[0, k]
            j1 = jac[1, k]
            j2 = jac[2, k]
            wk = we[k]
            c0 = wk * e[k] + c0
            c1 = wk * j0 + c1
            c2 = wk * j1 + c2
            c3 = wk * j2 + c3
            c4 = wj[0, k] * j0 + c4
            c5 = wj[0, k] * j1 + c5
            c6 = wj[0, k] * j2 + c6
            c7 = wj[1, k] * j1 + c7
            c8 = wj[1, k] * j2 + c8
            c9 = wj[2, k] * j2 + c9
        acc[lane, 0] = c0
        acc[lane, 1] = c1
        acc[lane, 2] = c2
        acc[lane, 3] = c3
        acc[lane, 4] = c4
        acc[lane, 5] = c5
        acc[lane, 6] = c6
        acc[lane, 7] = c7
        acc[lane, 8] = c8
        acc[lane, 9] = c9
    dots = scr[60:70]
    for c in range(10):
        dots[c] = 0.0 + (acc[0, c] + acc[1, c])
    cost = dots[0] - gam * swe**2
    out[1] = dots[1] - gam * swe * swj0
    out[2] = dots[2] - gam * swe * swj1
    out[3] = dots[3] - gam * swe * swj2
    out[4] = dots[4] - gam * swj0 * swj0
    out[5] = dots[5] - gam * swj0 * swj1
    out[6] = dots[6] - gam * swj0 * swj2
    out[7] = dots[7] - gam * swj1 * swj1
    out[8] = dots[8] - gam * swj1 * swj2
    out[9] = dots[9] - gam * swj2 * swj2
    if has_alt:
        dz = x[2] - alt
        cost = cost + aw * dz**2
        out[3] += aw * dz
        out[9] += aw
    out[0] = cost


@njit(error_model="numpy")
def _cost_change(w, m, gam, has_alt, alt, aw, x, xn, dr, e_old, e_new, pb, pw, pwb, seq):
    p1 = pb[0]
    p2 = pb[1]
    p3 = pb[2]
    for j in range(m):
        de = dr[j + 1] - dr[0]
        se = e_old[j] + e_new[j]
        wde = w[j] * de
        p1[j] = wde * se
        p2[j] = wde
        p3[j] = w[j] * se
    change = pws(p1, pw, pwb, seq) - gam * pws(p2, pw, pwb, seq) * pws(p3, pw, pwb, seq)
    if has_alt:
        s_z = xn[2] - x[2]
        change = change + aw * s_z * (xn[2] + x[2] - 2.0 * alt)
    return change


@njit(error_model="numpy")
def _setup(t, anchors, range_diff, weights, mask, pw, pwb, ln, lnb, A, rd, w, node_order):
    n_pad = anchors.shape[1]
    m, seq = schedule(mask[t], n_pad, pw, pwb, ln, lnb)
    if node_order:  # for the cost attribution only: plain node-order sums
        for q in range(m):
            pw[q] = q
            ln[q] = q
        pwb[0] = 0
        for g in range(1, 10):
            pwb[g] = m
        lnb[0] = 0
        lnb[1] = m
        lnb[2] = m
        seq = True
    k = 0
    for j in range(1, n_pad):
        if mask[t, j]:
            A[k, 0] = anchors[t, j, 0]
            A[k, 1] = anchors[t, j, 1]
            A[k, 2] = anchors[t, j, 2]
            rd[k] = range_diff[t, j - 1]
            w[k] = weights[t, j - 1]
            k += 1
    return m, seq


@njit(error_model="numpy")
def gd_kernel(
    anchors,
    range_diff,
    weights,
    gamma,
    x0,
    valid,
    mask,
    has_alt,
    alt,
    alt_w,
    max_iter,
    gtol,
    c1,
    a_lo,
    a_hi,
    node_order,
):
    T, n, _ = anchors.shape
    pos = x0.copy()
    conv = np.zeros(T, dtype=np.bool_)
    its = np.zeros(T, dtype=np.int64)
    r = np.empty(n)
    r_new = np.empty(n)
    e = np.empty(n)
    e_new = np.empty(n)
    dr = np.empty(n)
    ev = np.empty(10)
    ev_new = np.empty(10)
    buf = np.empty((2, 3, n))
    we = np.empty(n)
    pb = np.empty((3, n))
    pw = np.empty(n, dtype=np.int64)
    pwb = np.empty(10, dtype=np.int64)
    ln = np.empty(n, dtype=np.int64)
    lnb = np.empty(3, dtype=np.int64)
    A = np.empty((n, 3))
    rd = np.empty(n)
    w = np.empty(n)
    scr = np.empty(70)
    step = np.empty(3)
    xn = np.empty(3)
    pre = np.empty(3)
    grad = np.empty(3)
    direc = np.empty(3)
    for t in range(T):
        if not valid[t]:
            continue
        m, seq = _setup(
            t, anchors, range_diff, weights, mask, pw, pwb, ln, lnb, A, rd, w, node_order
        )
        A0 = anchors[t, 0]
        gam = gamma[t]
        al = alt[t]
        aw = alt_w[t]
        x = pos[t].copy()
        _evaluate(
            A0,
            A,
            rd,
            w,
            m,
            gam,
            has_alt,
            al,
            aw,
            x,
            None,
            r,
            r,
            e,
            dr,
            ev,
            buf,
            we,
            pw,
            pwb,
            seq,
            ln,
            lnb,
            scr,
        )
        bad = False
        for c in range(3):
            pre[c] = 1.0 / ev[4 + (0, 3, 5)[c]]
            if not (np.isfinite(pre[c]) and pre[c] > 0):
                bad = True
        if bad:
            pre[:] = 1.0
        for c in range(3):
            grad[c] = ev[1 + c]
            direc[c] = -pre[c] * grad[c]
        alpha = 1.0
        if bad:
            continue
        if _norm3(direc) <= gtol * (1.0 + _norm3(x)):
            conv[t] = True
            continue
        for _ in range(max_iter):
            its[t] += 1
            for c in range(3):
                step[c] = alpha * direc[c]
                xn[c] = x[c] + step[c]
            _evaluate(
                A0,
                A,
                rd,
                w,
                m,
                gam,
                has_alt,
                al,
                aw,
                xn,
                step,
                r,
                r_new,
                e_new,
                dr,
                ev_new,
                buf,
                we,
                pw,
                pwb,
                seq,
                ln,
                lnb,
                scr,
            )
            change = _cost_change(w, m, gam, has_alt, al, aw, x, xn, dr, e, e_new, pb, pw, pwb, seq)
            slope = 2.0 * (ev[1] * direc[0] + ev[2] * direc[1] + ev[3] * direc[2])
            accept = (change <= c1 * alpha * slope) and np.isfinite(ev_new[0])
            sy = (
                step[0] * (ev_new[1] - ev[1])
                + step[1] * (ev_new[2] - ev[2])
                + step[2] * (ev_new[3] - ev[3])
            )
            sps = step[0] ** 2 / pre[0] + step[1] ** 2 / pre[1] + step[2] ** 2 / pre[2]
            bb = sps / sy if sy > 0 else 1.0
            if not np.isfinite(bb):
                bb = 1.0
            bb = min(max(bb, a_lo), a_hi)
            alpha = bb if accept else 0.5 * alpha
            if accept:
                for c in range(3):
                    x[c] = xn[c]
                    grad[c] = ev_new[1 + c]
            for c in range(3):
                direc[c] = -pre[c] * grad[c]
            xnorm = _norm3(x)
            dn = _norm3(direc)
            cv = accept and (dn <= gtol * (1.0 + xnorm))
            stalled = alpha * dn < 1e-14 * (1.0 + xnorm)
            if not (np.isfinite(direc[0]) and np.isfinite(direc[1]) and np.isfinite(direc[2])):
                stalled = True
            if cv:
                conv[t] = True
            if accept:
                r, r_new = r_new, r
                e, e_new = e_new, e
                ev, ev_new = ev_new, ev
            if cv or stalled:
                break
        pos[t] = x
    return pos, conv, its


@njit(error_model="numpy")
def gn_kernel(
    anchors,
    range_diff,
    weights,
    gamma,
    x0,
    valid,
    mask,
    has_alt,
    alt,
    alt_w,
    max_iter,
    xtol,
    lambda_max,
    node_order,
):
    T, n, _ = anchors.shape
    pos = x0.copy()
    conv = np.zeros(T, dtype=np.bool_)
    its = np.zeros(T, dtype=np.int64)
    r = np.empty(n)
    r_new = np.empty(n)
    e = np.empty(n)
    e_new = np.empty(n)
    dr = np.empty(n)
    ev = np.empty(10)
    ev_new = np.empty(10)
    buf = np.empty((2, 3, n))
    we = np.empty(n)
    pb = np.empty((3, n))
    pw = np.empty(n, dtype=np.int64)
    pwb = np.empty(10, dtype=np.int64)
    ln = np.empty(n, dtype=np.int64)
    lnb = np.empty(3, dtype=np.int64)
    A = np.empty((n, 3))
    rd = np.empty(n)
    w = np.empty(n)
    scr = np.empty(70)
    xn = np.empty(3)
    mg = np.empty(3)
    for t in range(T):
        if not valid[t]:
            continue
        m, seq = _setup(
            t, anchors, range_diff, weights, mask, pw, pwb, ln, lnb, A, rd, w, node_order
        )
        A0 = anchors[t, 0]
        gam = gamma[t]
        al = alt[t]
        aw = alt_w[t]
        x = pos[t].copy()
        lam = 0.0
        _evaluate(
            A0,
            A,
            rd,
            w,
            m,
            gam,
            has_alt,
            al,
            aw,
            x,
            None,
            r,
            r,
            e,
            dr,
            ev,
            buf,
            we,
            pw,
            pwb,
            seq,
            ln,
            lnb,
            scr,
        )
        for _ in range(max_iter):
            its[t] += 1
            mg[0] = -ev[1]
            mg[1] = -ev[2]
            mg[2] = -ev[3]
            step0 = _solve3(ev[4:10], mg, 0.0, False)
            small = _norm3(step0) <= xtol * (1.0 + _norm3(x))
            step = step0
            if lam > 0 and not small:
                step = _solve3(ev[4:10], mg, lam, True)
            for c in range(3):
                xn[c] = x[c] + step[c]
            _evaluate(
                A0,
                A,
                rd,
                w,
                m,
                gam,
                has_alt,
                al,
                aw,
                xn,
                step,
                r,
                r_new,
                e_new,
                dr,
                ev_new,
                buf,
                we,
                pw,
                pwb,
                seq,
                ln,
                lnb,
                scr,
            )
            change = _cost_change(w, m, gam, has_alt, al, aw, x, xn, dr, e, e_new, pb, pw, pwb, seq)
            failed = not (np.isfinite(step[0]) and np.isfinite(step[1]) and np.isfinite(step[2]))
            accept = (change <= 0.0) and not failed
            if accept:
                for c in range(3):
                    x[c] = xn[c]
            lam = lam / 10.0 if accept else max(10.0 * lam, 1e-4)
            if lam < 1e-6:
                lam = 0.0
            if small:
                conv[t] = True
            if accept:
                r, r_new = r_new, r
                e, e_new = e_new, e
                ev, ev_new = ev_new, ev
            if small or failed or lam > lambda_max:
                break
        pos[t] = x
    return pos, conv, its


def run_kernel(method: str, p, *, node_order: bool = False, **opts):
    """Solve a prepared problem (either tree's ``TdoaProblem``) with these kernels."""
    z = np.zeros(p.n_trials)
    c = np.ascontiguousarray
    args = (c(p.anchors), c(p.range_diff), c(p.weights), c(p.gamma), c(p.x0), c(p.valid))
    args += (c(p.mask), p.has_altitude)
    args += (p.altitude if p.has_altitude else z, p.altitude_weight if p.has_altitude else z)
    if method == "gd":
        gtol = float(opts.get("gtol", 1e-10))
        lo, hi = opts.get("alpha_range", (1e-3, 1e3))
        rest = (int(opts.get("max_iter", 1000)), gtol, float(opts.get("c1", 1e-4)), lo, hi)
        return gd_kernel(*args, *rest, node_order)
    rest = (int(opts.get("max_iter", 100)), float(opts.get("xtol", 1e-8)))
    return gn_kernel(*args, *rest, float(opts.get("lambda_max", 1e10)), node_order)


# --------------------------------------------------------------------------- driver


def capture(config: Path, out: Path) -> None:
    import tomllib

    import hexloc.experiment.scenario as scenario
    import hexloc.solvers as solvers
    from hexloc.experiment import parse_config, run
    from hexloc.experiment.executors import LocalExecutor

    calls = []
    solve = solvers.solve

    def recording(method, anchors, range_diff, **kw):
        sol = solve(method, anchors, range_diff, **kw)
        kw = {k: (np.array(v) if isinstance(v, np.ndarray) else v) for k, v in kw.items()}
        calls.append(
            {
                "method": method,
                "anchors": np.array(anchors),
                "range_diff": np.array(range_diff),
                "kw": kw,
                "position": sol.position.copy(),
            }
        )
        return sol

    scenario.solvers.solve = recording
    cfg = parse_config(tomllib.loads(config.read_text()))
    with tempfile.TemporaryDirectory() as tmp:
        run(cfg, Path(tmp) / "run", executor=LocalExecutor(1))
    out.write_bytes(pickle.dumps(calls))
    print(f"{len(calls)} solver calls, {sum(c['anchors'].shape[0] for c in calls)} problems")


def _problems(calls):
    from hexloc.solvers._core import prepare

    for c in calls:
        kw = {k: v for k, v in c["kw"].items() if k in SOLVE_KEYS}
        opts = {k: v for k, v in c["kw"].items() if k not in SOLVE_KEYS}
        yield c, prepare(c["anchors"], c["range_diff"], **kw), opts


def _bits(a, b):
    return (a.view(np.int64) != b.view(np.int64)) & ~(np.isnan(a) & np.isnan(b))


def compare(path: Path) -> None:
    from hexloc.solvers import SOLVERS

    calls = pickle.loads(path.read_bytes())
    agg: dict[str, list[int]] = {}
    for c, p, opts in _problems(calls):
        raw = SOLVERS[c["method"]](p, **opts)
        pos, conv, its = run_kernel(c["method"], p, **opts)
        v = p.valid
        ok = np.isfinite(c["position"]).all(axis=1)
        a = agg.setdefault(c["method"], [0] * 5)
        a[0] += int(v.sum())
        a[1] += int(_bits(pos[v], raw.position[v]).any(axis=1).sum())
        a[2] += int((conv[v] != raw.converged[v]).sum())
        a[3] += int((its[v] != raw.iterations[v]).sum())
        a[4] += int(_bits(pos[ok] + p.origin[ok], c["position"][ok]).any(axis=1).sum())
    for m, a in agg.items():
        print(
            f"{m:>12}: {a[0]} solves; these kernels differ from the baseline's own solver in "
            f"position {a[1]} (any bit), converged {a[2]}, iterations {a[3]}; "
            f"row positions differing {a[4]}"
        )


def alone(path: Path, limit: int) -> None:
    """The baseline's own solver on each problem alone and on it twice, against its batch."""
    import hexloc.solvers as solvers

    calls = pickle.loads(path.read_bytes())[:limit]
    for c in calls:
        t_n = c["anchors"].shape[0]

        def sub(idx, c=c, t_n=t_n):
            kw = {
                k: (v[idx] if isinstance(v, np.ndarray) and v.ndim and v.shape[0] == t_n else v)
                for k, v in c["kw"].items()
            }
            return solvers.solve(c["method"], c["anchors"][idx], c["range_diff"][idx], **kw)

        full = sub(np.arange(t_n)).position
        one = np.array([sub(np.array([i])).position[0] for i in range(t_n)])
        two = np.array([sub(np.array([i, i])).position[0] for i in range(t_n)])
        print(
            f"{c['method']:>12} batch of {t_n}: alone differs in {_bits(one, full).any(1).sum()}, "
            f"twice in {_bits(two, full).any(1).sum()} (any bit)"
        )


def timing(path: Path, rounds: int) -> None:
    from hexloc.bounds import RCOND_MIN
    from hexloc.solvers._core import RUNAWAY_FACTOR, compiled_arrays
    from hexloc.solvers._gd_jit import gd_kernel as cur_gd
    from hexloc.solvers._gn_jit import gauss_newton_kernel as cur_gn

    def current(m, p, o):
        a = compiled_arrays(p)
        if m == "gd":
            return cur_gd(*a, int(o["max_iter"]), 1e-10, 1e-4, 1e-3, 1e3, RUNAWAY_FACTOR, RCOND_MIN)
        return cur_gn(*a, 100, 1e-8, 1e10, RUNAWAY_FACTOR, RCOND_MIN)

    kinds = {
        "this tree's kernels": current,
        "first-release order": lambda m, p, o: run_kernel(m, p, **o),
        "same code, node order": lambda m, p, o: run_kernel(m, p, node_order=True, **o),
    }
    probs = list(_problems(pickle.loads(path.read_bytes())))
    for c, p, o in probs:  # compile
        for f in kinds.values():
            f(c["method"], p, o)
    res: dict[tuple[str, str], list[float]] = {}
    for rnd in range(rounds):
        for k in list(kinds) if rnd % 2 == 0 else list(kinds)[::-1]:
            for m in ("gd", "gauss_newton"):
                t0 = time.process_time()
                for c, p, o in probs:
                    if c["method"] == m:
                        kinds[k](m, p, o)
                res.setdefault((m, k), []).append(time.process_time() - t0)
    for m in ("gd", "gauss_newton"):
        n = sum(p.n_trials for c, p, o in probs if c["method"] == m)
        base = statistics.median(res[(m, "this tree's kernels")])
        for k in kinds:
            t = statistics.median(res[(m, k)])
            print(f"{m:>12} {k:<24} {t:.3f} s  {1e6 * t / n:6.2f} us/solve  x{t / base:.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd")
    s = sub.add_parser("capture")
    s.add_argument("config", type=Path)
    s.add_argument("out", type=Path)
    s = sub.add_parser("compare")
    s.add_argument("calls", type=Path)
    s = sub.add_parser("alone")
    s.add_argument("calls", type=Path)
    s.add_argument("--limit", type=int, default=6)
    s = sub.add_parser("time")
    s.add_argument("calls", type=Path)
    s.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--baseline", metavar="DIR[=PYTHON]")
    ap.add_argument("--calls", type=Path, default=Path("/tmp/release1_calls.pkl"))
    ap.add_argument("--rounds", type=int, default=5)
    a = ap.parse_args()
    if a.cmd == "capture":
        capture(a.config, a.out)
    elif a.cmd == "compare":
        compare(a.calls)
    elif a.cmd == "alone":
        alone(a.calls, a.limit)
    elif a.cmd == "time":
        timing(a.calls, a.rounds)
    elif a.baseline:
        d, _, py = a.baseline.partition("=")
        tree = Path(d).resolve()
        py = py or str(tree / ".venv" / "bin" / "python")
        me = str(Path(__file__).resolve())
        config = str(tree / "configs" / "quick.toml")
        subprocess.run([py, me, "capture", config, str(a.calls)], check=True, cwd=tree)
        subprocess.run([py, me, "compare", str(a.calls)], check=True, cwd=tree)
        timing(a.calls, a.rounds)
    else:
        ap.error("give --baseline DIR or a subcommand")


if __name__ == "__main__":
    main()
