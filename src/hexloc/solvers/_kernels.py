r"""Compiled (numba) building blocks shared by the solver kernels.

Every function here is the per-trial, written-out counterpart of a vectorised numpy
function of :mod:`hexloc.solvers._core` or :mod:`hexloc.bounds`, with the same operations in
the same order and no fast-math flags, so that a compiled solver reproduces the numpy
reference bit for bit:

* :func:`prepare_kernel` - :func:`hexloc.solvers._core.prepare` after its shape checks
  (sanitising, centring, weights; the sum of weights in numpy's pairwise order);
* :func:`compact` - a trial's used nodes packed to the front (kernels loop over the ``m``
  used nodes only, not over the padded ``N``); :func:`begin_trial`, the prologue every
  compiled solver runs per trial, calls it and :func:`schedule`;
* :func:`schedule` - where each used node's terms enter the sums over nodes: at its padded
  position in the orders of :func:`hexloc.solvers._core.node_sum` and
  :func:`~hexloc.solvers._core.node_dot` (the masked nodes' exact zeros are left out,
  which changes no bit);
* :func:`evaluate` and :func:`cost_change` - their namesakes in ``_core``;
* :func:`solve3` - ``_core.solve3`` for one trial; :func:`cholesky`, the factor of a small
  dense matrix (the robust solvers' 4 x 4 system, the smoother's 6 x 6 covariance);
* :func:`check` - the run-away and identifiability checks of the final solution
  (``hexloc.solvers._solve._finish`` and :func:`hexloc.bounds.identifiable`);
* the scaffolding the kernels share, inlined into each: :func:`trial_outputs` and
  :func:`workspace` (the arrays, allocated once per batch), :func:`take_point` (the
  state moved to an accepted trial point), :func:`finish_trial` (a trial's outputs) and
  :func:`next_damping` (the Levenberg-Marquardt damping rule).

Compiled with ``cache=True``: the first use in an environment compiles and stores the
machine code next to this file (``__pycache__``); later processes load it. Each kernel
compiles on first use only (a run that uses ``gd`` never compiles the robust solvers).
"""

from __future__ import annotations

import math

import numpy as np

from hexloc._bounds_jit import identifiable
from hexloc._jit import drop_stale_caches, njit
from hexloc.solvers import _triangular


@njit(cache=True, error_model="numpy")
def pairwise_sum(a, n):
    """Sum of ``a[:n]`` in the order of numpy's ``add.reduce`` over a contiguous axis."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[i]
        return res
    if n <= 128:
        r0, r1, r2, r3 = a[0], a[1], a[2], a[3]
        r4, r5, r6, r7 = a[4], a[5], a[6], a[7]
        i = 8
        stop = n - (n % 8)
        while i < stop:
            r0 += a[i]
            r1 += a[i + 1]
            r2 += a[i + 2]
            r3 += a[i + 3]
            r4 += a[i + 4]
            r5 += a[i + 5]
            r6 += a[i + 6]
            r7 += a[i + 7]
            i += 8
        res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
        while i < n:
            res += a[i]
            i += 1
        return res
    half = n // 2
    half -= half % 8
    return pairwise_sum(a, half) + pairwise_sum(a[half:], n - half)


@njit(cache=True, error_model="numpy")
def prepare_kernel(anchors, range_diff, range_std, x0, mask, has_alt, altitude, altitude_std):
    """Sanitise, centre and weight a shape-checked batch (see ``_core.prepare``).

    Returns
    -------
    centred [T, N, 3], rd [T, N-1], weights [T, N-1], gamma [T], ref_weight [T],
    x0c [T, 3], alt [T], alt_w [T], origin [T, 3], valid [T]
    """
    t_n, n_n = anchors.shape[0], anchors.shape[1]
    centred = np.empty((t_n, n_n, 3))
    rd = np.empty((t_n, n_n - 1))
    weights = np.empty((t_n, n_n - 1))
    gamma = np.empty(t_n)
    ref_weight = np.empty(t_n)
    x0c = np.empty((t_n, 3))
    alt = np.empty(t_n)
    alt_w = np.empty(t_n)
    origin = np.empty((t_n, 3))
    valid = np.empty(t_n, dtype=np.bool_)
    clean = np.empty((n_n, 3))
    for t in range(t_n):
        ok = mask[t, 0]
        n_used = 0
        for n in range(n_n):
            if mask[t, n]:
                n_used += 1
                for c in range(3):
                    if not math.isfinite(anchors[t, n, c]):
                        ok = False
                s = range_std[t, n]
                if not (math.isfinite(s) and s > 0):
                    ok = False
                if n > 0 and not math.isfinite(range_diff[t, n - 1]):
                    ok = False
        for c in range(3):
            if not math.isfinite(x0[t, c]):
                ok = False
        for n in range(n_n):
            src = n if mask[t, n] else 0
            for c in range(3):
                v = anchors[t, src, c]
                clean[n, c] = v if math.isfinite(v) else 0.0
        if has_alt:
            h = altitude[t]
            sh = altitude_std[t]
            ok = ok and math.isfinite(h) and math.isfinite(sh) and sh > 0 and n_used >= 3
        else:
            ok = ok and n_used >= 4
        valid[t] = ok
        for c in range(3):
            origin[t, c] = clean[0, c]
        if has_alt:
            alt[t] = altitude[t] - origin[t, 2] if ok else 0.0
            sh = altitude_std[t] if ok else 1.0
            alt_w[t] = 1.0 / (sh * sh)
        else:
            alt[t] = 0.0
            alt_w[t] = 0.0
        s0 = range_std[t, 0]
        if not (mask[t, 0] and math.isfinite(s0) and s0 > 0):
            s0 = 1.0
        for n in range(1, n_n):
            if mask[t, n]:
                s = range_std[t, n]
                if not (math.isfinite(s) and s > 0):
                    s = 1.0  # an invalid trial; the value only has to be harmless
                weights[t, n - 1] = 1.0 / (s * s)
            else:
                weights[t, n - 1] = 0.0
            rd[t, n - 1] = range_diff[t, n - 1] if (mask[t, n] and ok) else 0.0
        s0sq = s0 * s0
        gamma[t] = s0sq / (1.0 + s0sq * pairwise_sum(weights[t], n_n - 1))
        ref_weight[t] = 1.0 / s0sq
        for n in range(n_n):
            for c in range(3):
                centred[t, n, c] = clean[n, c] - origin[t, c]
        for c in range(3):
            x0c[t, c] = x0[t, c] - origin[t, c] if ok else 1.0
    return centred, rd, weights, gamma, ref_weight, x0c, alt, alt_w, origin, valid


@njit(cache=True, error_model="numpy", helper=True)
def compact(mask_t, anchors_t, rd_t, w_t, a, rd, w):
    """Pack trial's used nodes (reference first) into ``a [m, 3]``, ``rd``, ``w [m-1]``.

    Returns ``m``, the number of used nodes.
    """
    m = 0
    for n in range(mask_t.shape[0]):
        if mask_t[n]:
            a[m, 0] = anchors_t[n, 0]
            a[m, 1] = anchors_t[n, 1]
            a[m, 2] = anchors_t[n, 2]
            if m > 0:
                rd[m - 1] = rd_t[n - 1]
                w[m - 1] = w_t[n - 1]
            m += 1
    return m


@njit(cache=True, error_model="numpy", inline="always", helper=True)
def begin_trial(t, mask, anchors, range_diff, weights, has_alt, altitude, alt_w, a, rd, w, slot,
                order, bounds):  # fmt: skip
    """The per-trial prologue of the compiled solvers (``gd``, ``gauss_newton``, the
    robust ones): trial ``t``'s used nodes packed (:func:`compact`) and, if ``slot`` is
    not empty, their places in the sums over nodes (:func:`schedule`).

    Returns ``(m, alt, aw)``: the number of used nodes, the altimeter reading and its
    weight (0 without the altimeter).
    """
    m = compact(mask[t], anchors[t], range_diff[t], weights[t], a, rd, w)
    if slot.shape[0] > 0:
        schedule(mask[t], slot, order, bounds)
    if has_alt:
        return m, altitude[t], alt_w[t]
    return m, 0.0, 0.0


#: Length of the ``bounds`` array of :func:`schedule`.
SCHEDULE_BOUNDS = 4


@njit(cache=True, error_model="numpy", inline="always", helper=True)
def trial_outputs(x0):
    """The per-trial outputs of a solver kernel, before any trial is solved: position
    (a copy of the start ``x0`` [T, 3], updated in place), converged [T], checked [T],
    iterations [T], cost [T] (NaN) and packed normal matrix [T, 6] (NaN).

    Filled by loops, all allocated by ``np.empty`` of the shapes the kernels allocate
    anyway: ``np.zeros``, ``np.full`` and ``copy`` compile an implementation per dtype
    and shape (about 0.07 s each at the first compile)."""
    t_n = x0.shape[0]
    pos = np.empty((t_n, 3))
    converged = np.empty(t_n, dtype=np.bool_)
    checked = np.empty(t_n, dtype=np.bool_)
    iterations = np.empty(t_n, dtype=np.int64)
    costs = np.empty(t_n)
    normals = np.empty((t_n, 6))
    for t in range(t_n):
        for c in range(3):
            pos[t, c] = x0[t, c]
        converged[t] = False
        checked[t] = False
        iterations[t] = 0
        costs[t] = np.nan
        for i in range(6):
            normals[t, i] = np.nan
    return pos, converged, checked, iterations, costs, normals


@njit(cache=True, error_model="numpy", inline="always", helper=True)
def workspace(n_n):
    """The scratch arrays of a star solver kernel (``gd``, ``gauss_newton``) for ``n_n``
    padded nodes, allocated once per batch: the packed trial (``a, rd, w``), its schedule
    (``slot, order, bounds``), the sums' scratch (``buf, acc``), the state at the current
    point (``d, r, e, grad, normal``) and at the trial point (``d_new, r_new, e_new,
    grad_new, normal_new``), the ``step`` and the trial point ``x_new`` [3].

    Kernels unpack it once, before the trial loop: a workspace passed around as a tuple
    and read inside the loop made a solve about twice as slow (measured); so did a helper
    wrapping the :func:`evaluate` and :func:`cost_change` calls of a trial point."""
    return (
        np.empty((n_n, 3)),  # a
        np.empty(n_n - 1),  # rd
        np.empty(n_n - 1),  # w
        np.empty(n_n, dtype=np.int64),  # slot
        np.empty(2 * n_n, dtype=np.int64),  # order
        np.empty(SCHEDULE_BOUNDS, dtype=np.int64),  # bounds
        np.empty((7, n_n)),  # buf
        np.empty((4, 8)),  # acc
        np.empty((n_n, 3)),  # d
        np.empty(n_n),  # r
        np.empty(n_n - 1),  # e
        np.empty(3),  # grad
        np.empty(6),  # normal
        np.empty((n_n, 3)),  # d_new
        np.empty(n_n),  # r_new
        np.empty(n_n - 1),  # e_new
        np.empty(3),  # grad_new
        np.empty(6),  # normal_new
        np.empty(3),  # step
        np.empty(3),  # x_new
    )


@njit(cache=True, error_model="numpy", inline="always", helper=True)
def take_point(m, x, x_new, grad, grad_new, r, r_new, e, e_new, normal, normal_new):
    """Move a star solver's state to its accepted trial point: ``x``, the half gradient,
    the ranges of the ``m`` used nodes, the residuals and the normal matrix."""
    for i in range(3):
        x[i] = x_new[i]
        grad[i] = grad_new[i]
    for k in range(m):
        r[k] = r_new[k]
    for k in range(m - 1):
        e[k] = e_new[k]
    for i in range(6):
        normal[i] = normal_new[i]


@njit(cache=True, error_model="numpy", inline="always", helper=True)
def finish_trial(t, m, a, x0, x, cost, normal, costs, normals, checked, runaway, rcond_min):
    """A star solver's outputs of trial ``t`` at its final ``x``: the cost, the normal
    matrix and the final checks (:func:`check`)."""
    costs[t] = cost
    for i in range(6):  # element-wise: a row assigned whole compiles numba's shape-error path
        normals[t, i] = normal[i]
    checked[t] = check(m, a, x0[t], x, normal, runaway, rcond_min)


@njit(cache=True, error_model="numpy", inline="always", helper=True)
def next_damping(lam, accept):
    """The Levenberg-Marquardt damping after a step trial: /10 after an accepted step (0
    below 1e-6), x10 (at least 1e-4) after a refused one."""
    if accept:
        lam = lam / 10.0
    else:  # max(10 lam, 1e-4), as numba's max selects (no max overload to compile)
        lam = 10.0 * lam
        lam = 1e-4 if 1e-4 > lam else lam
    return 0.0 if lam < 1e-6 else lam


@njit(cache=True, error_model="numpy", helper=True)
def schedule(mask_t, slot, order, bounds):
    """Where a trial's used nodes enter its sums over nodes.

    The sums over nodes are those of :func:`hexloc.solvers._core.node_sum` and
    :func:`hexloc.solvers._core.node_dot` over the padded node axis (``N - 1`` positions
    ``i``, node ``i + 1``; masked positions add exact zeros there, which are left out here
    without changing a bit). For the used nodes, as indices ``k`` into the packed arrays
    of :func:`compact` (``e``, ``w``):

    * ``slot[k]``: the accumulator of the pairwise sum, ``i % 8`` below the last whole
      group of eight, 8 for the tail (which is added after the accumulators are combined;
      the tail nodes are ``k >= bounds[0]``); 8 for all when ``N - 1 < 8`` or ``N - 1 >
      128`` (the sum is then one sequential run in position order);
    * ``order[bounds[1]:bounds[2]]`` and ``order[bounds[2]:bounds[3]]``: the two lanes of
      the dot product (even and odd positions; each group of eight taken as 6, 4, 2, 0 and
      7, 5, 3, 1, then the rest ascending).

    ``slot`` needs ``N`` entries, ``order`` ``2 N``, ``bounds`` :data:`SCHEDULE_BOUNDS`.
    """
    n_pad = mask_t.shape[0]
    n = n_pad - 1
    full = n - n % 8
    seq = n < 8 or n > 128
    comp = order[n_pad:]  # position -> packed index (or -1), in the spare half of order
    k = 0
    bounds[0] = -1
    for i in range(n):
        if mask_t[i + 1]:
            comp[i] = k
            if seq:  # one sequential run in position order: all "tail", added last
                slot[k] = 8
                if bounds[0] < 0:
                    bounds[0] = k
            elif i < full:
                slot[k] = i % 8
            else:
                slot[k] = 8
                if bounds[0] < 0:
                    bounds[0] = k
            k += 1
        else:
            comp[i] = -1
    if bounds[0] < 0:
        bounds[0] = k
    q = 0
    for lane in range(2):
        bounds[1 + lane] = q
        for b in range(0, full, 8):
            for j in (6, 4, 2, 0):
                i = b + j + lane
                if comp[i] >= 0:
                    order[q] = comp[i]
                    q += 1
        for i in range(full + lane, n, 2):
            if comp[i] >= 0:
                order[q] = comp[i]
                q += 1
    bounds[3] = q


@njit(cache=True, error_model="numpy", inline="always", helper=True)
def _combine(acc, c, buf, row, start, m1):
    """Pairwise-sum result of accumulator row ``c`` plus the tail ``buf[row, start:m1]``."""
    res = ((acc[c, 0] + acc[c, 1]) + (acc[c, 2] + acc[c, 3])) + (
        (acc[c, 4] + acc[c, 5]) + (acc[c, 6] + acc[c, 7])
    )
    for k in range(start, m1):
        res += buf[row, k]
    return 0.0 + res


@njit(cache=True, error_model="numpy", helper=True)
def evaluate(
    m, a, rd, w, gam, x, has_alt, alt, aw, d, r, e, grad, normal, slot, order, bounds, buf, acc
):
    """``_core.evaluate`` for one trial of ``m`` used nodes; fills d [m, 3] = x - a_n,
    r [m], e [m-1], grad [3], normal [6] and returns the cost. ``slot, order, bounds``
    from :func:`schedule`; ``buf`` [4, N - 1] and ``acc`` [4, 8] are scratch."""
    for k in range(m):
        d[k, 0] = x[0] - a[k, 0]
        d[k, 1] = x[1] - a[k, 1]
        d[k, 2] = x[2] - a[k, 2]
        r[k] = math.sqrt(d[k, 0] * d[k, 0] + d[k, 1] * d[k, 1] + d[k, 2] * d[k, 2])
    u0x = d[0, 0] / r[0]
    u0y = d[0, 1] / r[0]
    u0z = d[0, 2] / r[0]
    for c in range(4):
        for g in range(8):
            acc[c, g] = 0.0
    # One pass per lane of the dot products, in its order; each used node's terms also go
    # into its accumulator of the pairwise sums (a slot's positions come in ascending
    # order there too) or, for the tail, into buf (rows 0-3) to be added last.
    l0 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    l1 = l0
    for lane in range(2):
        c0 = c1 = c2 = c3 = c4 = c5 = c6 = c7 = c8 = c9 = 0.0
        for q in range(bounds[1 + lane], bounds[2 + lane]):
            k = order[q]
            jx = d[k + 1, 0] / r[k + 1] - u0x
            jy = d[k + 1, 1] / r[k + 1] - u0y
            jz = d[k + 1, 2] / r[k + 1] - u0z
            ek = (r[k + 1] - r[0]) - rd[k]
            e[k] = ek
            wk = w[k]
            wjx = wk * jx
            wjy = wk * jy
            wjz = wk * jz
            we = wk * ek
            g = slot[k]
            if g < 8:
                acc[0, g] += wjx
                acc[1, g] += wjy
                acc[2, g] += wjz
                acc[3, g] += we
            else:
                buf[0, k] = wjx
                buf[1, k] = wjy
                buf[2, k] = wjz
                buf[3, k] = we
            c0 = we * ek + c0
            c1 = we * jx + c1
            c2 = we * jy + c2
            c3 = we * jz + c3
            c4 = wjx * jx + c4
            c5 = wjx * jy + c5
            c6 = wjx * jz + c6
            c7 = wjy * jy + c7
            c8 = wjy * jz + c8
            c9 = wjz * jz + c9
        if lane == 0:
            l0 = (c0, c1, c2, c3, c4, c5, c6, c7, c8, c9)
        else:
            l1 = (c0, c1, c2, c3, c4, c5, c6, c7, c8, c9)
    tail = bounds[0]
    swj0 = _combine(acc, 0, buf, 0, tail, m - 1)
    swj1 = _combine(acc, 1, buf, 1, tail, m - 1)
    swj2 = _combine(acc, 2, buf, 2, tail, m - 1)
    swe = _combine(acc, 3, buf, 3, tail, m - 1)
    cost = (0.0 + (l0[0] + l1[0])) - gam * (swe * swe)
    grad[0] = (0.0 + (l0[1] + l1[1])) - gam * swe * swj0
    grad[1] = (0.0 + (l0[2] + l1[2])) - gam * swe * swj1
    grad[2] = (0.0 + (l0[3] + l1[3])) - gam * swe * swj2
    normal[0] = (0.0 + (l0[4] + l1[4])) - gam * swj0 * swj0
    normal[1] = (0.0 + (l0[5] + l1[5])) - gam * swj0 * swj1
    normal[2] = (0.0 + (l0[6] + l1[6])) - gam * swj0 * swj2
    normal[3] = (0.0 + (l0[7] + l1[7])) - gam * swj1 * swj1
    normal[4] = (0.0 + (l0[8] + l1[8])) - gam * swj1 * swj2
    normal[5] = (0.0 + (l0[9] + l1[9])) - gam * swj2 * swj2
    if has_alt:
        dz = x[2] - alt
        cost += aw * (dz * dz)
        grad[2] += aw * dz
        normal[5] += aw
    return cost


@njit(cache=True, error_model="numpy", helper=True)
def cost_change(
    m, w, gam, has_alt, alt, aw, x, x_new, step, d_new, r, r_new, e, e_new, slot, bounds, buf, acc
):
    """``_core.cost_change`` for one trial: f(x_new) - f(x) without cancellation."""
    ss = step[0] * step[0] + step[1] * step[1] + step[2] * step[2]
    dr0 = (2.0 * (step[0] * d_new[0, 0] + step[1] * d_new[0, 1] + step[2] * d_new[0, 2]) - ss) / (
        r_new[0] + r[0]
    )
    for c in range(3):
        for g in range(8):
            acc[c, g] = 0.0
    for k in range(1, m):
        drk = (
            2.0 * (step[0] * d_new[k, 0] + step[1] * d_new[k, 1] + step[2] * d_new[k, 2]) - ss
        ) / (r_new[k] + r[k])
        de = drk - dr0
        se = e[k - 1] + e_new[k - 1]
        wk = w[k - 1]
        wde = wk * de
        p0 = wde * se
        p2 = wk * se
        g = slot[k - 1]
        if g < 8:
            acc[0, g] += p0
            acc[1, g] += wde
            acc[2, g] += p2
        else:
            buf[0, k - 1] = p0
            buf[1, k - 1] = wde
            buf[2, k - 1] = p2
    tail = bounds[0]
    change = _combine(acc, 0, buf, 0, tail, m - 1) - gam * _combine(
        acc, 1, buf, 1, tail, m - 1
    ) * _combine(acc, 2, buf, 2, tail, m - 1)
    if has_alt:
        s_z = x_new[2] - x[2]
        change = change + aw * s_z * (x_new[2] + x[2] - 2.0 * alt)
    return change


#: :func:`hexloc.solvers._triangular.back_substitute3`, compiled.
back_substitute3 = njit(cache=True, error_model="numpy", inline="always")(
    _triangular.back_substitute3
)


@njit(cache=True, error_model="numpy", helper=True)
def solve3(p, b0, b1, b2, damping, out):
    """``_core.solve3`` for one trial: (A + damping diag A) out = b, NaN if not SPD."""
    d1, d2, d3 = p[0], p[3], p[5]
    ok = d1 > 0 and d2 > 0 and d3 > 0
    for i in range(6):
        if not math.isfinite(p[i]):
            ok = False
    if not ok:
        out[0] = out[1] = out[2] = np.nan
        return
    s1, s2, s3 = 1.0 / math.sqrt(d1), 1.0 / math.sqrt(d2), 1.0 / math.sqrt(d3)
    a12 = p[1] * s1 * s2
    a13 = p[2] * s1 * s3
    a23 = p[4] * s2 * s3
    dia = 1.0 + damping
    b1s, b2s, b3s = b0 * s1, b1 * s2, b2 * s3
    l11 = math.sqrt(dia)
    l21 = a12 / l11
    l31 = a13 / l11
    p22 = dia - l21 * l21
    l22 = math.sqrt(p22) if p22 > 0 else np.nan
    l32 = (a23 - l31 * l21) / l22
    p33 = dia - l31 * l31 - l32 * l32
    if not (p22 > 0 and p33 > 0):
        out[0] = out[1] = out[2] = np.nan
        return
    l33 = math.sqrt(p33)
    x1, x2, x3 = back_substitute3(l11, l21, l31, l22, l32, l33, b1s, b2s, b3s)
    out[0] = x1 * s1
    out[1] = x2 * s2
    out[2] = x3 * s3


@njit(cache=True, error_model="numpy", helper=True)
def cholesky(low, n):
    """In-place Cholesky factor of the leading ``n`` x ``n`` block of ``low``: on entry its
    lower triangle holds a symmetric matrix, on return the factor; False (the block partly
    overwritten) if the matrix is not positive definite."""
    for i in range(n):
        for j in range(i + 1):
            v = low[i, j]
            for k in range(j):
                v -= low[i, k] * low[j, k]
            if i == j:
                if not v > 0.0:
                    return False
                low[i, i] = math.sqrt(v)
            else:
                low[i, j] = v / low[j, j]
    return True


@njit(cache=True, error_model="numpy", helper=True)
def norm3(v0, v1, v2):
    """Euclidean norm in numpy's order (sequential sum of squares)."""
    return math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)


@njit(cache=True, error_model="numpy", helper=True)
def check(m, a, x0c, x, normal, runaway, rcond_min):
    """The final checks of ``hexloc.solvers._solve._finish``: finite, not run away (farther than
    ``runaway`` times the problem's extent from the reference), identifiable."""
    if not (math.isfinite(x[0]) and math.isfinite(x[1]) and math.isfinite(x[2])):
        return False
    spread = 0.0
    for k in range(m):
        nk = norm3(a[k, 0], a[k, 1], a[k, 2])
        spread = nk if nk > spread else spread  # max(spread, nk), as numba selects
    extent = spread + norm3(x0c[0], x0c[1], x0c[2]) + 1.0
    if not norm3(x[0], x[1], x[2]) <= runaway * extent:
        return False
    return identifiable(normal, rcond_min)


# A kernel whose helpers changed must not load its old machine code.
drop_stale_caches(globals())
