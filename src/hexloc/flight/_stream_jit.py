"""Compiled kernel of :mod:`hexloc.flight.stream`: one scalar update per measurement.

The state is ``[x, y, z, vx, vy, vz]`` with a constant-velocity model driven by white
acceleration, predicted by the flight filter's own prediction
(:mod:`hexloc.flight._ekf_jit`, one motion model for both filters), optionally followed by
one bias per anchor (first-order Gauss-Markov; a range difference ``(i, j)`` carries
``b_j - b_i``); each event is predicted to its own time and then

* kind 0, a range difference ``|p - a_j| - |p - a_i|`` with its std;
* kind 1, a height reading ``z`` with its std;
* kind 2, an output time (no information; the state is recorded there).

The prediction uses the cruise PSD while the gate accepts the rows and the manoeuvre PSD
while more than :data:`MANOEUVRE_SHARE` of the recent ones were refused. A
normalised-innovation gate refuses a measurement whose squared innovation exceeds the
threshold in units of its predicted variance. When more than :data:`RECOVER_SHARE` of the
range differences of the last ``recover_time`` (an exponential average) were refused, at
least ``recover_rows`` rows and ``recover_time`` after the last (re-)initialisation, the
filter has drifted, not the measurements: the state is re-initialised from the nearest
good snapshot fix (or, if none is near, the position covariance is inflated) and the
smoother treats the re-initialisation as the start of a new segment.
"""

from __future__ import annotations

import math

import numpy as np

from hexloc._jit import drop_stale_caches, njit
from hexloc.flight._ekf_jit import _predict1 as _predict
from hexloc.solvers._kernels import cholesky

#: Share of refused range differences (averaged over the recovery time) above which the
#: filter counts as locked out.
RECOVER_SHARE = 0.75
#: ... and above which the prediction uses the manoeuvre model.
MANOEUVRE_SHARE = 0.5


@njit(cache=True, error_model="numpy", inline="always", helper=True)
def _apply(x, p, ph, nu, s, n, m=-1):
    """The accepted scalar update of the first ``n`` states: ``x += ph nu / s`` and the
    symmetric rank-one downdate ``P -= ph ph^T / s``, ``ph = P H^T``. With ``0 <= m < n``,
    states ``m`` to ``n`` are considered, not estimated (Schmidt): they keep their value
    and their own covariance block, which is the exact covariance of that gain."""
    e = n if m < 0 else m
    for i in range(e):
        x[i] += ph[i] * nu / s
    for i in range(e):  # the considered block (i, j >= e) is left as it is
        for j in range(i, n):
            v = p[i, j] - ph[i] * ph[j] / s
            p[i, j] = v
            p[j, i] = v


@njit(cache=True, error_model="numpy", inline="always", helper=True)
def _update(x, p, g, nu, r2, gate, ph, n, bi, bj, huber, m=-1):
    """Scalar update of the first ``n`` states with H = [g, 0, ...] and, for ``bj >= 0``,
    +1 at state ``bj`` and -1 at state ``bi`` (the two anchors' biases); returns (accepted,
    normalised innovation squared). With ``huber > 0``, an accepted innovation beyond
    ``huber`` predicted stds has its measurement variance scaled by ``|z| / huber``
    (Huber's weight on the measurement's own part of the innovation variance), so it
    pulls less than at full weight."""
    for i in range(n):
        ph[i] = p[i, 0] * g[0] + p[i, 1] * g[1] + p[i, 2] * g[2]
    if bj >= 0:
        for i in range(n):
            ph[i] += p[i, bj] - p[i, bi]
    s = g[0] * ph[0] + g[1] * ph[1] + g[2] * ph[2] + r2
    if bj >= 0:
        s += ph[bj] - ph[bi]
    if not (s > 0.0):
        return False, np.inf
    nis = nu * nu / s
    if nis > gate:
        return False, nis
    if huber > 0.0 and nis > huber * huber:
        s += r2 * (math.sqrt(nis) / huber - 1.0)
    _apply(x, p, ph, nu, s, n, m)
    return True, nis


@njit(cache=True, error_model="numpy", inline="always", helper=True)
def _reset(x, p, pos, var, vel_var, n, bias_var):
    """Re-initialise at ``pos`` (variances ``var``) at rest, the biases (states 6 to
    ``n``) back to their prior: zero, variance ``bias_var``, uncorrelated."""
    for i in range(3):
        x[i] = pos[i]
        x[i + 3] = 0.0
    for i in range(6, n):
        x[i] = 0.0
    for i in range(n):
        for j in range(n):
            p[i, j] = 0.0
    for i in range(3):
        p[i, i] = var[i]
        p[i + 3, i + 3] = vel_var
    for i in range(6, n):
        p[i, i] = bias_var


@njit(cache=True, error_model="numpy", inline="always", helper=True)
def _predict_all(x, p, dt, q, n, bias_tau, bias_var):
    """The constant-velocity prediction of the first six states and, for ``n > 6``, the
    anchors' biases as first-order Gauss-Markov processes (correlation time ``bias_tau``,
    variance ``bias_var``): ``F = diag(F_cv, phi I)``, ``phi = exp(-dt / tau)``."""
    _predict(x, p, dt, q)
    if n == 6:
        return
    phi = math.exp(-dt / bias_tau)
    for i in range(3):  # F P: position rows gain dt times the velocity rows
        for j in range(6, n):
            p[i, j] = p[i, j] + dt * p[i + 3, j]
    for i in range(6):
        for j in range(6, n):
            v = phi * p[i, j]
            p[i, j] = v
            p[j, i] = v
    for i in range(6, n):
        x[i] = phi * x[i]
        for j in range(6, n):
            p[i, j] = phi * phi * p[i, j]
        p[i, i] += bias_var * (1.0 - phi * phi)


@njit(cache=True, error_model="numpy")
def stream_kernel(
    kind, t, ii, jj, value, std, anchors, x_init, p_init, accel_psd, q_m, gate, recover_time,
    recover_rows, fix_t, fix_pos, fix_var, vel_var, inflate_var, store, out_fix, fix_gate,
    recover_fixes, bias_tau, bias_var, lost_var, huber, consider,
):  # fmt: skip
    """Run the filter over time-sorted events.

    Parameters
    ----------
    kind, t, ii, jj, value, std : [E]
        Events (see the module docstring), times [s], anchor indices, measured value [m]
        and its std [m] (of a range difference: its white part, without the biases).
    anchors : [M, 3]
    x_init : [n], p_init : [n, n]
        State at the first event: ``n = 6``, or ``6 + M`` with the anchors' biases.
    accel_psd : float
        White-acceleration PSD q. [m^2/s^3]
    q_m : float
        The manoeuvre model's PSD, used instead while more than :data:`MANOEUVRE_SHARE`
        of the recent rows were refused (0: never). [m^2/s^3]
    gate : float
        NIS threshold (chi-square, one degree of freedom).
    recover_time : float, recover_rows : int
        The re-initialisation rule.
    fix_t [F], fix_pos [F, 3], fix_var [F, 3]
        Good snapshot fixes to re-initialise from (sorted by time).
    vel_var, inflate_var : float
        Velocity variance after a re-initialisation; position variance added when no fix
        is near.
    store : bool
        Keep what the smoother needs (the filtered moments of every event and the PSD of
        the prediction into it).
    out_fix : [E] int
        At an output event, the index of the good fix of that time (-1: none).
    fix_gate : float, recover_fixes : int
        A track that disagrees with ``recover_fixes`` good fixes in a row (squared
        distance over the summed variances, per axis, above ``fix_gate`` in total) is
        re-initialised from the last of them: the filter has locked onto a wrong branch
        that its own rows cannot tell from the right one.
    bias_tau, bias_var : float
        With ``n > 6``: the correlation time [s] and variance [m^2] of each anchor's bias
        (state ``6 + a``), which a range difference ``(i, j)`` carries as ``b_j - b_i``.
    lost_var : float
        A track whose position variance (the trace) exceeds this at a good fix whose own
        is smaller has lost its lock and is re-initialised from the fix (``inf``: never).
        [m^2]
    huber : float
        Huber's constant of the range differences' update (0: the plain Kalman update).
    consider : int
        The first considered state (6: the biases are considered, a Schmidt filter, never
        moved from zero nor their covariance block reduced by an update); -1: every state
        is estimated.

    Returns
    -------
    xf [E, n], pdiag [E, 6], pf [E, m, n] (the filtered covariance's rows of the ``m``
    estimated states; empty without ``store``), pdb [E, n - m] (the considered states'
    variances: their block is diagonal), psd [E] (the PSD of the prediction into each
    event, -1 where none), accepted [E] bool, nis [E], segment_start [E] bool, resets int.
    """
    e_n = kind.shape[0]
    n = x_init.shape[0]
    x = x_init.copy()
    p = p_init.copy()
    n_store = e_n if store else 0
    xf = np.empty((e_n, n))
    pdiag = np.empty((e_n, 6))
    # considered states keep a diagonal block of their own (an update never touches it,
    # their prior is uncorrelated): only the estimated states' rows and that diagonal
    m_st = n if consider < 0 else consider
    pf = np.empty((n_store, m_st, n))
    pdb = np.empty((n_store, n - m_st))
    psd = np.empty(n_store)
    accepted = np.empty(e_n, dtype=np.bool_)  # False, NaN, False (see epoch_kernel)
    nis_out = np.empty(e_n)
    seg = np.empty(e_n, dtype=np.bool_)
    for k in range(e_n):
        accepted[k], nis_out[k], seg[k] = False, np.nan, False
    g = np.empty(3)
    ph = np.empty(n)
    t_prev = t[0] if e_n else 0.0
    last_ok = t_prev  # the last (re-)initialisation
    t_row = t_prev
    rate = 0.0
    refused = 0
    resets = 0
    f_ptr = 0
    f_n = fix_t.shape[0]
    disagree = 0
    for k in range(e_n):
        dt = t[k] - t_prev
        q_k = -1.0
        if dt > 0.0:
            q_k = q_m if q_m > 0.0 and rate > MANOEUVRE_SHARE else accel_psd
            _predict_all(x, p, dt, q_k, n, bias_tau, bias_var)
        t_prev = t[k]
        if store:
            psd[k] = q_k
        kd = kind[k]
        if kd == 0:
            a_i = anchors[ii[k]]
            a_j = anchors[jj[k]]
            di0, di1, di2 = x[0] - a_i[0], x[1] - a_i[1], x[2] - a_i[2]
            dj0, dj1, dj2 = x[0] - a_j[0], x[1] - a_j[1], x[2] - a_j[2]
            ri = math.sqrt(di0 * di0 + di1 * di1 + di2 * di2)
            rj = math.sqrt(dj0 * dj0 + dj1 * dj1 + dj2 * dj2)
            if ri > 0.0 and rj > 0.0:
                g[0] = dj0 / rj - di0 / ri
                g[1] = dj1 / rj - di1 / ri
                g[2] = dj2 / rj - di2 / ri
                bi, bj, h = -1, -1, rj - ri
                if n > 6:
                    bi, bj = 6 + ii[k], 6 + jj[k]
                    h += x[bj] - x[bi]
                r2 = std[k] * std[k]
                ok, nis = _update(x, p, g, value[k] - h, r2, gate, ph, n, bi, bj, huber, consider)
                accepted[k] = ok
                nis_out[k] = nis
                # share of refused rows, averaged over about recover_time
                decay = math.exp(-(t[k] - t_row) / recover_time)
                rate = decay * rate + (1.0 - decay) * (0.0 if ok else 1.0)
                t_row = t[k]
                refused += 1
            if refused >= recover_rows and rate > RECOVER_SHARE and t[k] - last_ok >= recover_time:
                # the nearest good fix in time
                while f_ptr + 1 < f_n and abs(fix_t[f_ptr + 1] - t[k]) <= abs(fix_t[f_ptr] - t[k]):
                    f_ptr += 1
                if f_n > 0 and abs(fix_t[f_ptr] - t[k]) <= recover_time:
                    _reset(x, p, fix_pos[f_ptr], fix_var[f_ptr], vel_var, n, bias_var)
                else:
                    for i in range(3):
                        p[i, i] += inflate_var
                refused = 0
                rate = 0.0
                last_ok = t[k]
                resets += 1
                seg[k] = True  # the smoother does not cross it
        elif kd == 2 and out_fix[k] >= 0:
            q = out_fix[k]
            dist = 0.0
            for i in range(3):
                dist += (x[i] - fix_pos[q, i]) ** 2 / (p[i, i] + fix_var[q, i])
            disagree = disagree + 1 if dist > fix_gate else 0
            tv = p[0, 0] + p[1, 1] + p[2, 2]
            lost = tv > lost_var and fix_var[q, 0] + fix_var[q, 1] + fix_var[q, 2] < tv
            if disagree >= recover_fixes or lost:
                _reset(x, p, fix_pos[q], fix_var[q], vel_var, n, bias_var)
                disagree = 0
                refused = 0
                rate = 0.0
                last_ok = t[k]
                resets += 1
                seg[k] = True
        elif kd == 1:
            g[0] = 0.0
            g[1] = 0.0
            g[2] = 1.0
            ok, nis = _update(
                x, p, g, value[k] - x[2], std[k] * std[k], gate, ph, n, -1, -1, 0.0, consider
            )
            accepted[k] = ok
            nis_out[k] = nis
        for i in range(n):
            xf[k, i] = x[i]
        for i in range(6):
            pdiag[k, i] = p[i, i]
        if store:
            for i in range(m_st):
                for j in range(n):
                    pf[k, i, j] = p[i, j]
            for i in range(m_st, n):
                pdb[k, i - m_st] = p[i, i]
    return xf, pdiag, pf, pdb, psd, accepted, nis_out, seg, resets


@njit(cache=True, error_model="numpy", inline="always", helper=True)
def _filtered(pf, pdb, k, pk):
    """Event ``k``'s filtered covariance [n, n] from its stored rows and diagonal."""
    m, n = pf.shape[1], pf.shape[2]
    for i in range(m):
        for j in range(n):
            pk[i, j] = pf[k, i, j]
    for i in range(m, n):
        for j in range(m):
            pk[i, j] = pf[k, j, i]
        for j in range(m, n):
            pk[i, j] = 0.0
        pk[i, i] = pdb[k, i - m]


@njit(cache=True, error_model="numpy")
def smooth_kernel(t, xf, pf, pdb, psd, seg, bias_tau, bias_var, consider=-1):
    """Rauch-Tung-Striebel pass over the stored moments; a segment start ends the pass
    backwards (the state there was re-initialised, not predicted). Returns the smoothed
    states [E, n] and covariance diagonals [E, n]. States from ``consider`` on (``>= 0``)
    are considered here too: their rows of the gain are zero.

    The predicted moments are formed again from the filtered ones of the event before, by
    the same prediction (``psd``, the PSD the forward pass used), so only the filtered
    ones are stored. The gain :math:`C_k = P_{f,k} F^T P_{p,k+1}^{-1}` is found from the
    Cholesky factor of :math:`P_{p,k+1}` (no inverse), with :math:`P_{f,k} F^T` written
    out for :math:`F = \\mathrm{diag}(F_{cv}, \\phi I)`."""
    e_n = t.shape[0]
    n = xf.shape[1]
    e = n if consider < 0 else consider  # the states estimated backwards
    xs = np.empty((e_n, n))
    dg = np.empty((e_n, n))
    if e_n == 0:
        return xs, dg
    pk = np.empty((n, n))
    ps_next = np.empty((n, n))
    _filtered(pf, pdb, e_n - 1, ps_next)
    ps = np.empty((n, n))
    xs[e_n - 1] = xf[e_n - 1]
    xp = np.empty(n)
    pp = np.empty((n, n))
    pft = np.empty((n, n))
    c = np.empty((n, n))
    low = np.empty((n, n))
    y = np.empty(n)
    dlt = np.empty((n, n))
    tmp = np.empty((n, n))
    for i in range(n):
        dg[e_n - 1, i] = ps_next[i, i]
    for k in range(e_n - 2, -1, -1):
        dt = t[k + 1] - t[k]
        _filtered(pf, pdb, k, pk)
        for i in range(n):
            xp[i] = xf[k, i]
            for j in range(n):
                pp[i, j] = pk[i, j]
        if psd[k + 1] >= 0.0:
            _predict_all(xp, pp, dt, psd[k + 1], n, bias_tau, bias_var)
        for i in range(n):
            for j in range(i + 1):
                low[i, j] = pp[i, j]
        if seg[k + 1] or not cholesky(low, n):
            for i in range(n):
                xs[k, i] = xf[k, i]
                for j in range(n):
                    ps_next[i, j] = pk[i, j]
                dg[k, i] = pk[i, i]
            continue
        # P_f F^T: column j of F^T is row j of F (rows of the estimated states only: the
        # considered states' rows of the gain are zero, they are not estimated backwards
        # either, so their smoothed moments are the filtered ones)
        phi = math.exp(-dt / bias_tau) if n > 6 else 1.0
        for i in range(e):
            for j in range(3):
                pft[i, j] = pk[i, j] + dt * pk[i, j + 3]
                pft[i, j + 3] = pk[i, j + 3]
            for j in range(6, n):
                pft[i, j] = phi * pk[i, j]
        # C = pft Pp^-1: solve Pp C^T = pft^T row by row of C
        for i in range(e):
            for j in range(n):
                acc = pft[i, j]
                for q in range(j):
                    acc -= low[j, q] * y[q]
                y[j] = acc / low[j, j]
            for j in range(n - 1, -1, -1):
                acc = y[j]
                for q in range(j + 1, n):
                    acc -= low[q, j] * c[i, q]
                c[i, j] = acc / low[j, j]
        for i in range(e):
            acc = 0.0
            for j in range(n):
                acc += c[i, j] * (xs[k + 1, j] - xp[j])
            xs[k, i] = xf[k, i] + acc
        for i in range(e, n):
            xs[k, i] = xf[k, i]
        for i in range(n):
            for j in range(n):
                dlt[i, j] = ps_next[i, j] - pp[i, j]
        for i in range(e):
            for j in range(n):
                acc = 0.0
                for q in range(n):
                    acc += c[i, q] * dlt[q, j]
                tmp[i, j] = acc
        for i in range(n):
            for j in range(i, n):
                v = pk[i, j]
                if j < e:  # then i < e too
                    acc = 0.0
                    for q in range(n):
                        acc += tmp[i, q] * c[j, q]
                    v += acc
                ps[i, j] = v
                ps[j, i] = v
        for i in range(n):
            dg[k, i] = ps[i, i]
            for j in range(n):
                ps_next[i, j] = ps[i, j]
    return xs, dg


@njit(cache=True, error_model="numpy", inline="always", helper=True)
def _epoch_rows(xt, pt, a, rd, s, mask, gate, xa, pa, ph):
    """The epoch's star rows on the predicted ``xt``, ``pt`` (in place), the reference's
    error a seventh state; returns (rows accepted, rows tried, sum of their NIS)."""
    n_n = a.shape[0]
    for i in range(6):
        xa[i] = xt[i]
        for j in range(6):
            pa[i, j] = pt[i, j]
        pa[i, 6] = 0.0
        pa[6, i] = 0.0
    xa[6] = 0.0
    pa[6, 6] = s[0] * s[0]
    a0 = a[0]
    n_ok = 0
    n_rows = 0
    nis_sum = 0.0
    for n in range(1, n_n):
        if not mask[n] or not (s[n] > 0.0) or not math.isfinite(rd[n - 1]):
            continue
        an = a[n]
        d0 = math.sqrt((xa[0] - a0[0]) ** 2 + (xa[1] - a0[1]) ** 2 + (xa[2] - a0[2]) ** 2)
        dn = math.sqrt((xa[0] - an[0]) ** 2 + (xa[1] - an[1]) ** 2 + (xa[2] - an[2]) ** 2)
        if not (d0 > 0.0 and dn > 0.0):
            continue
        g0 = (xa[0] - an[0]) / dn - (xa[0] - a0[0]) / d0
        g1 = (xa[1] - an[1]) / dn - (xa[1] - a0[1]) / d0
        g2 = (xa[2] - an[2]) / dn - (xa[2] - a0[2]) / d0
        # H = [g, 0, 0, 0, -1]: the reference's error enters with a minus sign
        for i in range(7):
            ph[i] = pa[i, 0] * g0 + pa[i, 1] * g1 + pa[i, 2] * g2 - pa[i, 6]
        sv = g0 * ph[0] + g1 * ph[1] + g2 * ph[2] - ph[6] + s[n] * s[n]
        nu = rd[n - 1] - (dn - d0 - xa[6])
        n_rows += 1
        if not (sv > 0.0):
            continue
        nis = nu * nu / sv
        nis_sum += nis
        if nis > gate:
            continue
        n_ok += 1
        _apply(xa, pa, ph, nu, sv, 7)
    for i in range(6):
        xt[i] = xa[i]
        for j in range(6):
            pt[i, j] = pa[i, j]
    return n_ok, n_rows, nis_sum


@njit(cache=True, error_model="numpy")
def epoch_kernel(
    x, p, dt, anchors, rd, s, mask, alt, alt_std, fix, fix_std, vel_std, q, q_m, gate,
    epoch_gate, reset_after, misses,
):  # fmt: skip
    """One epoch of star range differences for a batch of trials (the flight engine's use
    of this filter), in place on ``x`` [T, 6], ``p`` [T, 6, 6] and ``misses`` [T].

    Node 0 is the reference: ``rd[t, n-1] = r_n - r_0`` with independent per-node errors
    ``s``. The rows share the reference's error, so they are processed one at a time with
    that error as a seventh state (zero mean, variance ``s_0^2``, uncorrelated with the
    rest), each row then carrying only its own node's error: the sequential scalar updates
    are the exact Kalman update of the correlated vector. The reference state is dropped
    after the epoch. Each row is gated alone (``gate``, one degree of freedom). The sum of
    the rows' NIS under the cruise PSD ``q`` is the NIS of the epoch's vector (the
    innovations of sequential updates are independent); when it exceeds ``epoch_gate[n]``
    for ``n`` rows, the epoch is predicted again from the previous state with the
    manoeuvre PSD ``q_m`` (``> 0``) and its rows processed again: the innovations choose
    the motion model, as in :class:`hexloc.flight.tracking.TdoaEkf`. An epoch without an
    accepted row counts as a miss, and ``reset_after`` misses in a row restart the trial
    from its snapshot ``fix``.

    Returns accepted [T] (some row passed), nis [T] (mean over the epoch's rows), reset [T],
    manoeuvre [T] (the manoeuvre model was used).
    """
    t_n = anchors.shape[0]
    # np.empty and loops: np.zeros and np.full compile an implementation each (see
    # hexloc.solvers._kernels.trial_outputs).
    accepted = np.empty(t_n, dtype=np.bool_)
    nis_out = np.empty(t_n)
    reset = np.empty(t_n, dtype=np.bool_)
    manoeuvre = np.empty(t_n, dtype=np.bool_)
    xa = np.empty(7)
    pa = np.empty((7, 7))
    ph = np.empty(7)
    xb = np.empty(6)
    pb = np.empty((6, 6))
    var = np.empty(3)
    ph6 = np.empty(6)
    g = np.empty(3)
    g[0], g[1], g[2] = 0.0, 0.0, 1.0
    for t in range(t_n):
        accepted[t], nis_out[t], reset[t], manoeuvre[t] = False, np.nan, False, False
        xt, pt = x[t], p[t]
        for i in range(6):
            xb[i] = xt[i]
            for j in range(6):
                pb[i, j] = pt[i, j]
        _predict(xt, pt, dt[t], q)
        if mask[t, 0] and s[t, 0] > 0.0:
            n_ok, n_rows, nis_sum = _epoch_rows(
                xt, pt, anchors[t], rd[t], s[t], mask[t], gate, xa, pa, ph
            )
            if q_m > 0.0 and n_rows > 0 and nis_sum > epoch_gate[n_rows]:
                for i in range(6):
                    xt[i] = xb[i]
                    for j in range(6):
                        pt[i, j] = pb[i, j]
                _predict(xt, pt, dt[t], q_m)
                n_ok, n_rows, nis_sum = _epoch_rows(
                    xt, pt, anchors[t], rd[t], s[t], mask[t], gate, xa, pa, ph
                )
                manoeuvre[t] = True
            accepted[t] = n_ok > 0
            if n_rows > 0:
                nis_out[t] = nis_sum / n_rows
        if math.isfinite(alt[t]) and alt_std[t] > 0.0:
            _update(xt, pt, g, alt[t] - xt[2], alt_std[t] * alt_std[t], gate, ph6, 6, -1, -1, 0.0)
        misses[t] = 0 if accepted[t] else misses[t] + 1
        if reset_after > 0 and misses[t] >= reset_after:
            ok = math.isfinite(fix[t, 0]) and math.isfinite(fix[t, 1]) and math.isfinite(fix[t, 2])
            if ok:
                for i in range(3):
                    var[i] = fix_std * fix_std
                _reset(xt, pt, fix[t], var, vel_std * vel_std, 6, 0.0)
                misses[t] = 0
                reset[t] = True
    return accepted, nis_out, reset, manoeuvre


# A kernel whose helpers changed must not load its old machine code.
drop_stale_caches(globals())
