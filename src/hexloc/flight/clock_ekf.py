r"""The TDoA EKF with the nodes' clock offsets and drifts as states.

The plain filter (:mod:`hexloc.flight.tracking`) treats a node's clock offset as
measurement noise: white, of the static sync std or, with clock-aware weights, of the std
grown since the last sync. Between resynchronisations an offset is not white: it drifts
linearly, :math:`\theta_n(t) = \theta_n(s) + \alpha_n (t - s)`, the same from one epoch to
the next. This filter estimates it. State, for a network of ``M`` nodes,

.. math::
    \mathbf{x} = (\mathbf{p}, \mathbf{v}, b_1 .. b_M, \dot b_1 .. \dot b_M), \qquad
    b_n = c\,\theta_n \ [\mathrm{m}], \quad \dot b_n = c\,\alpha_n \ [\mathrm{m/s}],

with :math:`c` the speed of light. Every node of the network has its two states; a node
that is not in use this epoch is only predicted (its states are then unobserved, not
lost, and a node that comes back is used with what the filter knows of it).

Prediction over :math:`\Delta t`: the constant-velocity model of the plain filter for
:math:`(\mathbf{p}, \mathbf{v})` and, per node,

.. math::
    \begin{pmatrix} b \\ \dot b \end{pmatrix} \leftarrow
    \begin{pmatrix} 1 & \Delta t \\ 0 & 1 \end{pmatrix}
    \begin{pmatrix} b \\ \dot b \end{pmatrix}, \qquad
    Q_b = c^2 q_\theta\,\Delta t

(:math:`q_\theta` the white frequency noise intensity of
:class:`~hexloc.flight.clock.ClockParams`).

Resynchronisation: the network knows when it resynchronised; at the first epoch after a
sync (the time since the last sync is shorter than the step, or the filter starts) every
node's clock states are replaced by the prior a time :math:`\tau` after the sync, their
correlations with everything else dropped:

.. math::
    \operatorname{Var} b = (c\sigma_t)^2 + (c\sigma_\alpha)^2\tau^2 + c^2 q_\theta \tau,
    \quad \operatorname{Cov}(b, \dot b) = (c\sigma_\alpha)^2 \tau, \quad
    \operatorname{Var} \dot b = (c\sigma_\alpha)^2,

the moments of the clock model of :mod:`hexloc.flight.clock` (zero means).

TDoA update: the range difference to node :math:`n` against the reference node 0 is
:math:`h_n = \lVert\mathbf{p}-\mathbf{a}_n\rVert - \lVert\mathbf{p}-\mathbf{a}_0\rVert +
b_{id(n)} - b_{id(0)}`, Jacobian rows :math:`(\mathbf{u}_n - \mathbf{u}_0, 0, \mathbf{e}_{id(n)}
- \mathbf{e}_{id(0)}, 0)`; the measurement covariance is the plain filter's
:math:`\operatorname{diag}(s_n^2) + s_0^2 \mathbf{1}\mathbf{1}^T` with the ranging stds
:math:`s_n` *without* any clock term (the clock is in the state). Joseph's form, the same
:math:`\chi^2` gate, manoeuvre fallback, altimeter update and track reset as the plain
filter (:meth:`hexloc.flight.tracking.TdoaEkf.step`); a reset restarts the clock states
from their prior too.

The common part of the offsets is not observable from differences; the prior holds it.

Two implementations, picked by ``EkfParams.backend``: a compiled per-trial kernel
(:mod:`hexloc.flight._clock_ekf_jit`, ``"numba"``, the default), which uses the sparsity
of the transition and of the Jacobian rows (an epoch costs :math:`O(D^2 K)` for
:math:`D = 6 + 2M` states and :math:`K` range differences), and the batched numpy
reference below with dense products (:math:`O(D^3)`). They agree to rounding, not to the
bit (tested on flights whose gate refuses updates and whose tracks reset).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hexloc.constants import SPEED_OF_LIGHT
from hexloc.flight.clock import ClockParams
from hexloc.flight.cv_model import (
    Epoch,
    EpochFilter,
    StepResult,
    _dt,
    _kernel_array,
    gate_threshold,
)
from hexloc.flight.trackers import TRACKERS, TrackerStart
from hexloc.flight.tracking import EkfParams, TdoaEkf

__all__ = ["ClockTdoaEkf", "clock_prior", "warm_up"]


def clock_prior(
    clock: ClockParams, sync_std: float, elapsed: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Prior moments of one node's clock states a time ``elapsed`` after a sync.

    Parameters
    ----------
    clock : ClockParams
    sync_std : float
        :math:`\\sigma_t`. [s]
    elapsed : array_like, [T]
        :math:`\\tau`, time since the last sync. [s]

    Returns
    -------
    var_b : ndarray, [T]
        Variance of :math:`b = c\\theta`. [m^2]
    cov_br : ndarray, [T]
        Covariance of :math:`b` and :math:`\\dot b = c\\alpha`. [m^2/s]
    var_r : ndarray, [T]
        Variance of :math:`\\dot b`. [m^2/s^2]
    """
    tau = np.asarray(elapsed, dtype=float)
    sb = SPEED_OF_LIGHT * sync_std
    sr = SPEED_OF_LIGHT * clock.frequency_error_std
    qb = SPEED_OF_LIGHT**2 * clock.frequency_noise_psd
    var_b = sb**2 + sr**2 * tau**2 + qb * tau
    return var_b, sr**2 * tau, np.full(tau.shape, sr**2)


class ClockTdoaEkf(EpochFilter):
    """Batched TDoA EKF with per-node clock offset and drift states; see the module
    docstring.

    Parameters
    ----------
    state : array_like, [T, 6 + 2M]
        :math:`(\\mathbf{p}, \\mathbf{v}, b_{1..M}, \\dot b_{1..M})`. [m, m/s, m, m/s]
    covariance : array_like, [T, 6 + 2M, 6 + 2M]
    params : EkfParams
        The plain filter's settings (``accel_psd``, gate, manoeuvre model, reset); its
        ``backend`` picks the implementation of :meth:`step` (the other methods are the
        numpy reference's pieces).
    clock : ClockParams
        The network's clock model.
    sync_std : float
        :math:`\\sigma_t`. [s]

    Attributes
    ----------
    x, P, misses, manoeuvre
        As for :class:`~hexloc.flight.tracking.TdoaEkf`.
    """

    #: Its step takes ``node_ids`` and ``elapsed``.
    clock_inputs = True

    def __init__(
        self,
        state: ArrayLike,
        covariance: ArrayLike,
        params: EkfParams,
        clock: ClockParams,
        sync_std: float,
    ) -> None:
        self.x = np.array(state, dtype=float)
        self.P = np.array(covariance, dtype=float)
        d = self.x.shape[1] if self.x.ndim == 2 else -1
        if d < 8 or (d - 6) % 2:
            raise ValueError(f"state must have shape (T, 6 + 2M), got {self.x.shape}")
        if self.P.shape != (self.x.shape[0], d, d):
            raise ValueError(f"covariance must have shape {(self.x.shape[0], d, d)}")
        self.params = params
        self.clock = clock
        self.sync_std = float(sync_std)
        self.misses = np.zeros(self.x.shape[0], dtype=np.int64)
        self.manoeuvre = np.zeros(self.x.shape[0], dtype=bool)

    @property
    def n_trials(self) -> int:
        return self.x.shape[0]

    @property
    def n_nodes(self) -> int:
        return (self.x.shape[1] - 6) // 2

    @property
    def position(self) -> NDArray[np.float64]:
        """``[T, 3]`` [m]"""
        return self.x[:, :3]

    @property
    def clock_bias(self) -> NDArray[np.float64]:
        """:math:`b_n = c\\,\\theta_n`, ``[T, M]``. [m]"""
        return self.x[:, 6 : 6 + self.n_nodes]

    @classmethod
    def from_position(
        cls,
        position: ArrayLike,
        position_std: float,
        params: EkfParams,
        n_nodes: int,
        clock: ClockParams,
        sync_std: float,
        elapsed: ArrayLike,
    ) -> ClockTdoaEkf:
        """Start at ``position`` ``[T, 3]`` with zero velocity, the plain filter's
        kinematic prior and every node's clock prior ``elapsed`` ``[T]`` [s] after the
        last sync."""
        pos = np.asarray(position, dtype=float)
        n = pos.shape[0]
        d = 6 + 2 * int(n_nodes)
        sp = params.position_std if params.position_std is not None else float(position_std)
        f = cls(np.zeros((n, d)), np.zeros((n, d, d)), params, clock, sync_std)
        f.x[:, :3] = pos
        f._kinematic_prior(np.ones(n, dtype=bool), sp)
        f.resync(np.ones(n, dtype=bool), elapsed)
        return f

    def _kinematic_prior(self, where: NDArray[np.bool_], position_std: float) -> None:
        w = where[:, None]
        self.x[:, 3:6] = np.where(w, 0.0, self.x[:, 3:6])
        self.P[:, :6, :] = np.where(w[:, :, None], 0.0, self.P[:, :6, :])
        self.P[:, :, :6] = np.where(w[:, None, :], 0.0, self.P[:, :, :6])
        diag = np.array([position_std**2] * 3 + [self.params.velocity_std**2] * 3)
        i = np.arange(6)
        self.P[:, i, i] = np.where(w, diag, self.P[:, i, i])

    def resync(self, where: ArrayLike, elapsed: ArrayLike) -> None:
        """Replace the clock states of the trials ``where`` ``[T]`` by their prior a time
        ``elapsed`` ``[T]`` [s] after a sync (:func:`clock_prior`), uncorrelated with the
        rest of the state."""
        w = np.asarray(where, dtype=bool)
        if not np.any(w):
            return
        m = self.n_nodes
        vb, cbr, vr = clock_prior(self.clock, self.sync_std, np.broadcast_to(elapsed, w.shape))
        c = slice(6, 6 + 2 * m)
        self.x[:, c] = np.where(w[:, None], 0.0, self.x[:, c])
        self.P[:, c, :] = np.where(w[:, None, None], 0.0, self.P[:, c, :])
        self.P[:, :, c] = np.where(w[:, None, None], 0.0, self.P[:, :, c])
        ib = np.arange(6, 6 + m)
        ir = ib + m
        for a, b, v in ((ib, ib, vb), (ib, ir, cbr), (ir, ib, cbr), (ir, ir, vr)):
            self.P[:, a, b] = np.where(w[:, None], v[:, None], self.P[:, a, b])

    def predict(self, dt: ArrayLike, accel_psd: float | None = None) -> None:
        """Advance by ``dt`` (a float or ``[T]``) [s]; ``accel_psd`` [m^2/s^3] as for
        :meth:`hexloc.flight.tracking.TdoaEkf.predict`."""
        n, m = self.n_trials, self.n_nodes
        q = float(self.params.accel_psd if accel_psd is None else accel_psd)
        d = _dt(dt, n)
        dim = 6 + 2 * m
        f = np.broadcast_to(np.eye(dim), (n, dim, dim)).copy()
        i3 = np.arange(3)
        f[:, i3, i3 + 3] = d[:, None]
        ib = np.arange(6, 6 + m)
        f[:, ib, ib + m] = d[:, None]
        qm = np.zeros((n, dim, dim))
        qm[:, i3, i3] = (q * d**3 / 3.0)[:, None]
        qm[:, i3, i3 + 3] = qm[:, i3 + 3, i3] = (q * d**2 / 2.0)[:, None]
        qm[:, i3 + 3, i3 + 3] = (q * d)[:, None]
        qb = SPEED_OF_LIGHT**2 * self.clock.frequency_noise_psd
        qm[:, ib, ib] = (qb * d)[:, None]
        self.x = np.einsum("tij,tj->ti", f, self.x)
        p = f @ self.P @ f.transpose(0, 2, 1) + qm
        self.P = 0.5 * (p + p.transpose(0, 2, 1))

    def update_tdoa(
        self,
        anchors: ArrayLike,
        range_diff: ArrayLike,
        range_std: ArrayLike,
        mask: ArrayLike | None,
        node_ids: ArrayLike,
    ) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
        """Gated TDoA update with the clock states.

        Parameters
        ----------
        anchors, range_diff, mask
            As for :meth:`hexloc.flight.tracking.TdoaEkf.update_tdoa`.
        range_std : array_like, [T, N]
            Per-node ranging std without any clock term. [m]
        node_ids : array_like of int, [T, N]
            Each column's node in the network, ``0 .. M-1``.

        Returns
        -------
        accepted : ndarray of bool, [T]
        nis : ndarray, [T]
            As for the plain filter. [-]
        """
        x, p = self.x, self.P
        n_t, dim = x.shape
        m_nodes = self.n_nodes
        a = np.asarray(anchors, dtype=float)
        n = a.shape[1]
        z = np.broadcast_to(np.asarray(range_diff, dtype=float), (n_t, n - 1))
        s = np.broadcast_to(np.asarray(range_std, dtype=float), (n_t, n))
        ids = np.broadcast_to(np.asarray(node_ids), (n_t, n)).astype(np.intp)
        if np.any((ids < 0) | (ids >= m_nodes)):
            raise ValueError(f"node_ids must be in 0 .. {m_nodes - 1}")
        msk = np.ones((n_t, n), dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        used = msk & np.all(np.isfinite(a), axis=2) & np.isfinite(s) & (s > 0)
        used[:, 1:] &= np.isfinite(z)
        ok = used[:, 0] & np.all(np.isfinite(x), axis=1)
        u = used[:, 1:] & ok[:, None]  # [T, K]
        dof = u.sum(axis=1)
        ok &= dof > 0
        u &= ok[:, None]
        accept = np.zeros(n_t, dtype=bool)
        nis = np.full(n_t, np.nan)
        if not np.any(ok):
            return accept, nis
        k = n - 1
        rows = np.arange(n_t)
        pos = x[:, :3]
        with np.errstate(divide="ignore", invalid="ignore"):
            diff = pos[:, None, :] - np.where(np.isfinite(a), a, 0.0)
            rng_ = np.sqrt(np.sum(diff * diff, axis=2))
            uv = diff / rng_[..., None]
        hx = (
            rng_[:, 1:]
            - rng_[:, :1]
            + x[rows[:, None], 6 + ids[:, 1:]]
            - x[rows, 6 + ids[:, 0]][:, None]
        )
        h = np.zeros((n_t, k, dim))
        h[..., :3] = np.where(u[..., None], uv[:, 1:] - uv[:, :1], 0.0)
        kk = np.arange(k)
        h[rows[:, None], kk[None, :], 6 + ids[:, 1:]] += np.where(u, 1.0, 0.0)
        h[rows[:, None], kk[None, :], (6 + ids[:, 0])[:, None]] -= np.where(u, 1.0, 0.0)
        y = np.where(u, np.where(np.isfinite(z), z, 0.0) - np.where(u, hx, 0.0), 0.0)
        s0 = np.where(ok, s[:, 0], 0.0) ** 2
        own = np.where(u, s[:, 1:], 1.0) ** 2
        uu = u[:, :, None] & u[:, None, :]
        r = uu * s0[:, None, None]
        r[:, kk, kk] += own
        ps = np.where(np.isfinite(p), p, 0.0)
        ph = ps @ h.transpose(0, 2, 1)  # [T, D, K]
        sm = h @ ph + r
        # An unused row has a zero Jacobian row, a zero innovation and 1 on the diagonal
        # of R: it adds nothing to the update. A trial that cannot update gets S = I.
        sm = np.where(ok[:, None, None], sm, np.eye(k))
        pd = np.ones(n_t, dtype=bool)
        try:
            np.linalg.cholesky(sm)
        except np.linalg.LinAlgError:  # some trial's S is not positive definite
            for t in range(n_t):
                try:
                    np.linalg.cholesky(sm[t])
                except np.linalg.LinAlgError:
                    pd[t] = False
                    sm[t] = np.eye(k)
        sinv_y = np.linalg.solve(sm, y[..., None])[..., 0]
        q = np.einsum("tk,tk->t", y, sinv_y)
        gain = np.linalg.solve(sm, ph.transpose(0, 2, 1)).transpose(0, 2, 1)  # [T, D, K]
        nis = np.where(ok & pd, q, np.nan)
        accept = ok & pd
        gate = self.params.gate_probability
        if gate is not None:
            accept &= nis <= gate_threshold(float(gate), n - 1)[dof]
        ikh = np.eye(dim) - gain @ h
        p_new = ikh @ ps @ ikh.transpose(0, 2, 1) + gain @ r @ gain.transpose(0, 2, 1)
        p_new = 0.5 * (p_new + p_new.transpose(0, 2, 1))
        x_new = x + np.einsum("tdk,tk->td", gain, y)
        self.x = np.where(accept[:, None], x_new, x)
        self.P = np.where(accept[:, None, None], p_new, p)
        return accept, nis

    def _step_compiled(
        self, d: NDArray[np.float64], epoch: Epoch, tau: NDArray[np.float64],
        synced: NDArray[np.bool_],
    ) -> StepResult:  # fmt: skip
        """:meth:`step` by the compiled kernel (:mod:`hexloc.flight._clock_ekf_jit`)."""
        from hexloc.flight._clock_ekf_jit import clock_step_kernel

        range_diff, range_std, mask, altitude, altitude_std, fix, fix_std, node_ids = (
            epoch.range_diff, epoch.range_std, epoch.mask, epoch.altitude, epoch.altitude_std,
            epoch.fix, epoch.fix_std, epoch.node_ids,
        )  # fmt: skip
        n_t, dim = self.x.shape
        a = np.asarray(epoch.anchors, dtype=float)
        if a.ndim != 3 or a.shape[0] != n_t or a.shape[2] != 3 or a.shape[1] < 1:
            raise ValueError(f"anchors must have shape ({n_t}, N, 3), got {a.shape}")
        n = a.shape[1]
        ids = _kernel_array(node_ids, (n_t, n), np.int64)
        if np.any((ids < 0) | (ids >= self.n_nodes)):
            raise ValueError(f"node_ids must be in 0 .. {self.n_nodes - 1}")
        g = self.params.gate_probability
        thr = gate_threshold(float(g), n - 1) if g is not None else np.full(max(n, 1), np.inf)
        vb, cbr, vr = clock_prior(self.clock, self.sync_std, tau)
        p = self.params
        sp = p.position_std if p.position_std is not None else float(fix_std)
        qb = SPEED_OF_LIGHT**2 * self.clock.frequency_noise_psd
        k = _kernel_array
        self.x, self.P, self.misses, acc, nis, reset, self.manoeuvre = clock_step_kernel(
            k(self.x, (n_t, dim)), k(self.P, (n_t, dim, dim)), k(self.misses, (n_t,), np.int64),
            k(d, (n_t,)), float(p.accel_psd), float(p.manoeuvre_psd), float(qb), k(a, a.shape),
            k(range_diff, (n_t, n - 1)), k(range_std, (n_t, n)),
            k(True if mask is None else mask, (n_t, n), np.bool_), ids, g is not None,
            k(thr, thr.shape), k(altitude, (n_t,)), k(altitude_std, (n_t,)),
            0 if p.reset_after is None else int(p.reset_after), k(fix, (n_t, 3)), float(sp),
            float(p.velocity_std), k(synced, (n_t,), np.bool_), k(vb, (n_t,)), k(cbr, (n_t,)),
            k(vr, (n_t,)),
        )  # fmt: skip
        return acc, nis, reset

    def step_epoch(self, epoch: Epoch) -> StepResult:
        """One epoch (:meth:`EpochFilter.step <hexloc.flight.cv_model.EpochFilter.step>`),
        as :meth:`hexloc.flight.tracking.TdoaEkf.step`, with the clock states
        resynchronised where a sync happened since the previous epoch (``epoch.elapsed``
        below ``epoch.dt``) and ``epoch.range_std`` without any clock term."""
        dt, anchors, range_diff, range_std, mask, node_ids = (
            epoch.dt, epoch.anchors, epoch.range_diff, epoch.range_std, epoch.mask,
            epoch.node_ids,
        )  # fmt: skip
        n = self.n_trials
        d = _dt(dt, n)
        tau = np.broadcast_to(np.asarray(epoch.elapsed, dtype=float), (n,))
        synced = tau < d - 1e-12  # a sync in (t - dt, t]
        qm = float(self.params.manoeuvre_psd)
        if self.params.backend == "numba":
            return self._step_compiled(d, epoch, tau, synced)

        def advance(psd: float | None) -> None:
            self.predict(d, psd)
            self.resync(synced, tau)

        acc, nis = self._predict_update(
            advance, lambda: self.update_tdoa(anchors, range_diff, range_std, mask, node_ids),
            qm, epoch,
        )  # fmt: skip
        reset = np.zeros(n, dtype=bool)
        ra = self.params.reset_after
        if ra is not None:
            fx = np.asarray(epoch.fix, dtype=float)
            reset = (self.misses >= ra) & np.all(np.isfinite(fx), axis=1)
            if np.any(reset):
                sp = self.params.position_std
                sp = float(epoch.fix_std) if sp is None else sp
                self.x[:, :3] = np.where(reset[:, None], fx, self.x[:, :3])
                self._kinematic_prior(reset, sp)
                self.resync(reset, tau)
                self.misses = np.where(reset, 0, self.misses)
        return acc, nis, reset


def warm_up() -> bool:
    """Compile (or load from numba's cache) the kernel of :meth:`ClockTdoaEkf.step` in this
    process, so that worker processes forked from it start with it ready.

    Returns
    -------
    bool
        The kernel was warmed up.
    """
    f = ClockTdoaEkf.from_position(
        np.array([[10.0, 10.0, 20.0]]), 5.0, EkfParams(clock_states=True, reset_after=1), 5,
        ClockParams(), 1e-9, [0.0],
    )  # fmt: skip
    a = np.array([[[0.0, 0, 0], [60, 0, 2], [30, 52, 1], [-30, 52, 3], [0, -60, 1]]])
    f.step(0.1, a, np.array([[1.0, 2.0, 3.0, 4.0]]), np.ones((1, 5)), None, 20.0, 1.0,
           np.array([[10.0, 10.0, 20.0]]), 5.0, np.array([[0, 1, 2, 3, 4]]), [0.05])  # fmt: skip
    return True


def _start(params: EkfParams, position: ArrayLike, position_std: float, context: TrackerStart):
    """The engine's start of the ``ekf`` kind (:func:`hexloc.flight.trackers.start_filter`):
    the plain filter, or with ``clock_states`` this one (which needs the network)."""
    if not params.clock_states:
        return TdoaEkf.from_position(position, position_std, params)
    return ClockTdoaEkf.from_position(
        position, position_std, params, context.n_nodes, context.clock, context.sync_std,
        context.elapsed,
    )  # fmt: skip


# The batched vector-update EKF's kind, with or without clock states: registered here, where
# both of its filters are known.
TRACKERS.register("ekf", label="EKF (constant velocity)", start=_start)(EkfParams)
