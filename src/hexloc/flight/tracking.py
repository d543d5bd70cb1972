r"""A batched extended Kalman filter tracking a UAV from TDoA range differences.

State :math:`\mathbf{x} = (x, y, z, v_x, v_y, v_z)` [m, m/s], one filter per trial, all
trials advanced together (a loop over epochs only).

Motion model (constant velocity, white acceleration of PSD :math:`q`), TDoA model
(range differences to node 0 with the common reference term in :math:`R`) and gate:
:mod:`hexloc.flight.cv_model`.

A variable number of nodes per trial is handled with a mask: the update is exactly the one
of the used rows (the compiled kernel loops over them only; the numpy path packs them to
the front of the batch's block, behind them zero Jacobian rows, zero innovations and an
identity in :math:`S`, which change no sum). The covariance update is Joseph's form
:math:`P \leftarrow (I - KH) P (I - KH)^T + K R K^T`.

Innovation gate: the normalised innovation squared :math:`\nu = \mathbf{y}^T S^{-1}
\mathbf{y}` is compared with the :math:`\chi^2` quantile of the gate probability (default
99.9 %) for the trial's number of range differences; above it the trial's TDoA update is
skipped for that epoch (the prediction stands) rather than absorbing an outlier.

Altimeter update: :math:`h_{meas} = z + \mathcal{N}(0, \sigma_h^2)`, linear, never gated.

Manoeuvres. The cruise PSD :math:`q` describes a UAV holding its velocity against gusts
(default 1 m²/s³: velocity changes of about 1 m/s within a second, 0.1 g). A turn is far
outside it: a constant-velocity prediction falls metres behind within a few epochs, the
gate refuses the update, the prediction coasts on along the old heading while its
covariance grows far slower than its error, and the gate never lets a measurement in
again. Two mechanisms keep the track:

* manoeuvre fallback (``manoeuvre_psd`` :math:`q_m`, default 100 m²/s³: velocity changes
  of about 10 m/s within a second, a 1 g manoeuvre): when the gate refuses the cruise
  model's update, the epoch's prediction is redone from the previous state with
  :math:`q_m` and the update tried again (a two-model filter whose model is chosen by the
  innovation: the cruise model while its NIS passes the gate, the manoeuvre model when it
  does not). If that update is refused too, the manoeuvre prediction stands: a refused
  epoch widens the covariance as a manoeuvre would, so the next one can be accepted;
* track reset (``reset_after``, default 2): after that many consecutive epochs without an
  accepted TDoA update a trial restarts from the epoch's snapshot fix, zero velocity and
  the initial prior (a turn sharper than any manoeuvre model, e.g. a waypoint path's
  instantaneous change of heading, or a model error such as an unknown clock drift). One
  refused epoch alone (an outlier) does not reset.

One epoch of a tracker (:meth:`TdoaEkf.step`) is the prediction and gated TDoA update with
the manoeuvre fallback, the altimeter update and the track reset.

Two implementations of exactly this filter: compiled per-trial kernels that loop over each
trial's used nodes only (:mod:`hexloc.flight._ekf_jit`, ``backend="numba"``, the default;
one pass per epoch in :meth:`TdoaEkf.step`), and the batched numpy one below
(``backend="numpy"``, the reference the tests compare the compiled one against). Both
factorise :math:`S` by Cholesky and form every product and sum written out, in the same
order and without fused multiply-adds (no matrix product or LAPACK call, whose order
depends on the library and the CPU), so they give the same bits; the tests check both
against filterpy and the dense textbook formulas. The gain and Joseph's form use the
structure of :math:`H` (only its position columns are non-zero): with :math:`G` those
columns, :math:`X = S^{-1} G` and :math:`C = P_{:, 0:3}`, :math:`K = C X^T`,
:math:`KH = [C X^T G, 0]` and :math:`K R K^T = C (X^T R X) C^T`.

References
----------
.. [1] Y. Bar-Shalom, X. R. Li and T. Kirubarajan, *Estimation with Applications to
   Tracking and Navigation*, Wiley, 2001, Sec. 5.2 (EKF), 5.4 (NIS, NEES), 6.2.2.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hexloc._validate import check_fields, limits
from hexloc.flight.cv_model import (
    Epoch,
    EpochFilter,
    StepResult,
    _dt,
    _kernel_array,
    cv_process_noise,
    cv_transition,
    gate_threshold,
    tdoa_covariance,
    tdoa_model,
)

__all__ = [
    "BACKENDS",
    "EkfParams",
    "TdoaEkf",
    "cv_process_noise",
    "cv_transition",
    "gate_threshold",
    "tdoa_covariance",
    "tdoa_model",
    "warm_up",
]


#: The filter's implementations: compiled (the default) and the numpy reference.
BACKENDS = ("numba", "numpy")


@dataclass(frozen=True)
class EkfParams:
    """Settings of the constant-velocity TDoA EKF.

    Attributes
    ----------
    accel_psd : float
        :math:`q`, white-acceleration PSD per axis, ``> 0``. [m^2/s^3]
    velocity_std : float
        Prior std of each velocity component at initialisation (the filter starts at
        zero velocity; 10 m/s makes a 10 m/s cruise a one-sigma prior). [m/s]
    position_std : float or None
        Prior std of each position component at initialisation; None uses the GPS std
        of the simulation (the first snapshot fix is at least as good as the GPS guess).
        [m]
    gate_probability : float or None
        Probability of the :math:`\\chi^2` innovation gate, in (0, 1); None: no gate. [-]
    manoeuvre_psd : float
        :math:`q_m`, white-acceleration PSD per axis of the manoeuvre model tried when the
        gate refuses the cruise model's update (see the module docstring), ``>= 0``; 0:
        no manoeuvre model. Default 100 (a 1 g manoeuvre: about 10 m/s of velocity
        change within a second). [m^2/s^3]
    reset_after : int or None
        Track reset: after this many consecutive epochs without an accepted TDoA update
        a trial's filter restarts from the current snapshot fix (as at initialisation),
        so a filter that the gate has locked out of its measurements recovers. Default 2
        (one refused epoch, an outlier, does not reset); None: never.
    backend : {"numba", "numpy"}
        ``"numba"`` (the default): the compiled per-trial kernels (the first use in a new
        environment compiles them, a few seconds, then numba's on-disk cache serves
        them); ``"numpy"``: the batched reference implementation. Same filter, same
        estimates to rounding.
    clock_states : bool
        Track the clock offset and drift of every node as filter states
        (:class:`hexloc.flight.clock_ekf.ClockTdoaEkf`, in either backend) instead of
        treating them as measurement noise. Default False (the plain filter above).
    """

    accel_psd: float = field(default=1.0, metadata=limits(gt=0.0, le=1e6, unit="m^2/s^3"))
    velocity_std: float = field(default=10.0, metadata=limits(gt=0.0, le=1e3, unit="m/s"))
    position_std: float | None = field(
        default=None, metadata=limits(gt=0.0, le=1e4, unit="m", optional=True)
    )
    gate_probability: float | None = field(
        default=0.999, metadata=limits(gt=0.0, lt=1.0, optional=True)
    )
    reset_after: int | None = field(
        default=2, metadata=limits(ge=1, le=1_000_000, integer=True, optional=True)
    )
    manoeuvre_psd: float = field(default=100.0, metadata=limits(ge=0.0, le=1e6, unit="m^2/s^3"))
    backend: str = field(default="numba", metadata=limits(choices=BACKENDS))
    clock_states: bool = field(default=False, metadata=limits(boolean=True))

    def __post_init__(self) -> None:
        check_fields(self)


class TdoaEkf(EpochFilter):
    """Batched constant-velocity EKF; see the module docstring.

    Parameters
    ----------
    state : array_like, [T, 6]
        Initial state. [m, m/s]
    covariance : array_like, [T, 6, 6]
        Initial covariance.
    params : EkfParams, optional
        Its ``backend`` picks the implementation every method uses.

    Attributes
    ----------
    x : ndarray, [T, 6]
        State. [m, m/s]
    P : ndarray, [T, 6, 6]
        Covariance.
    misses : ndarray of int, [T]
        Consecutive epochs of :meth:`step` without an accepted TDoA update (0 after a
        reset).
    manoeuvre : ndarray of bool, [T]
        The last :meth:`step` used the manoeuvre model (the cruise model's update was
        refused).
    """

    def __init__(
        self, state: ArrayLike, covariance: ArrayLike, params: EkfParams | None = None
    ) -> None:
        self.x = np.array(state, dtype=float)
        self.P = np.array(covariance, dtype=float)
        if self.x.ndim != 2 or self.x.shape[1] != 6:
            raise ValueError(f"state must have shape (T, 6), got {self.x.shape}")
        if self.P.shape != (self.x.shape[0], 6, 6):
            raise ValueError(f"covariance must have shape {(self.x.shape[0], 6, 6)}")
        self.params = EkfParams() if params is None else params
        self.misses = np.zeros(self.x.shape[0], dtype=np.int64)
        self.manoeuvre = np.zeros(self.x.shape[0], dtype=bool)

    @classmethod
    def from_position(
        cls,
        position: ArrayLike,
        position_std: float,
        params: EkfParams | None = None,
    ) -> TdoaEkf:
        r"""Start at ``position`` ``[T, 3]`` with zero velocity and a diagonal prior.

        :math:`P_0 = \operatorname{diag}(\sigma_p^2 I_3, \sigma_v^2 I_3)` with
        :math:`\sigma_p` = ``params.position_std`` or, if None, ``position_std``, and
        :math:`\sigma_v` = ``params.velocity_std``.
        """
        params = EkfParams() if params is None else params
        pos = np.asarray(position, dtype=float)
        n = pos.shape[0]
        sp = params.position_std if params.position_std is not None else float(position_std)
        x = np.concatenate([pos, np.zeros((n, 3))], axis=1)
        diag = np.array([sp**2] * 3 + [params.velocity_std**2] * 3)
        return cls(x, np.broadcast_to(np.diag(diag), (n, 6, 6)), params)

    def reset(self, where: ArrayLike, position: ArrayLike, position_std: float) -> None:
        """Restart the trials ``where`` ``[T]`` as :meth:`from_position` would, at
        ``position`` ``[T, 3]`` (trials whose position is not finite keep their state)."""
        pos = np.asarray(position, dtype=float)
        w = np.asarray(where, dtype=bool) & np.all(np.isfinite(pos), axis=1)
        fresh = TdoaEkf.from_position(np.where(w[:, None], pos, 0.0), position_std, self.params)
        self.x = np.where(w[:, None], fresh.x, self.x)
        self.P = np.where(w[:, None, None], fresh.P, self.P)
        self.misses = np.where(w, 0, self.misses)

    @property
    def n_trials(self) -> int:
        return self.x.shape[0]

    @property
    def position(self) -> NDArray[np.float64]:
        """``[T, 3]`` [m]"""
        return self.x[:, :3]

    @property
    def compiled(self) -> bool:
        """The compiled kernels run (``params.backend == "numba"``)."""
        return self.params.backend == "numba"

    # ----------------------------------------------------------------- the steps
    def predict(self, dt: ArrayLike, accel_psd: float | None = None) -> None:
        """Advance by ``dt`` (a float or ``[T]``) [s] with the PSD ``accel_psd``
        [m^2/s^3] (default: the cruise PSD ``params.accel_psd``)."""
        n = self.n_trials
        q = float(self.params.accel_psd if accel_psd is None else accel_psd)
        if self.compiled:
            from hexloc.flight._ekf_jit import predict_kernel

            d = _kernel_array(_dt(dt, n), (n,))
            self.x, self.P = predict_kernel(*self._state(), d, q)
            return
        # F x, F P F^T + Q written out (the kernel's operations, in its order).
        d = _dt(dt, n)
        x, p = self.x.copy(), self.P.copy()
        x[:, :3] = x[:, :3] + d[:, None] * x[:, 3:]
        p[:, :3, :] = p[:, :3, :] + d[:, None, None] * p[:, 3:, :]
        p[:, :, :3] = p[:, :, :3] + d[:, None, None] * p[:, :, 3:]
        q3, q2, q1 = q * (d * d * d) / 3.0, q * (d * d) / 2.0, q * d
        for i in range(3):
            p[:, i, i] += q3
            p[:, i, i + 3] += q2
            p[:, i + 3, i] += q2
            p[:, i + 3, i + 3] += q1
        self.x, self.P = x, p

    def _state(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        n = self.n_trials
        return _kernel_array(self.x, (n, 6)), _kernel_array(self.P, (n, 6, 6))

    def _gate(self, n: int) -> tuple[bool, NDArray[np.float64]]:
        """(gated, chi-square thresholds for 0..n-1 degrees of freedom)."""
        g = self.params.gate_probability
        if g is None:
            return False, np.full(max(n, 1), np.inf)
        return True, gate_threshold(float(g), n - 1)

    def _tdoa_inputs(
        self,
        anchors: ArrayLike,
        range_diff: ArrayLike,
        range_std: ArrayLike,
        mask: ArrayLike | None,
    ) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """The TDoA inputs as contiguous arrays of the kernels' shapes (checked: a
        compiled kernel does not check its indices)."""
        a = np.asarray(anchors, dtype=float)
        n_t = self.n_trials
        if a.ndim != 3 or a.shape[0] != n_t or a.shape[2] != 3 or a.shape[1] < 1:
            raise ValueError(f"anchors must have shape ({n_t}, N, 3), got {a.shape}")
        n = a.shape[1]
        return (
            _kernel_array(a, a.shape),
            _kernel_array(range_diff, (n_t, n - 1)),
            _kernel_array(range_std, (n_t, n)),
            _kernel_array(True if mask is None else mask, (n_t, n), np.bool_),
        )

    def update_tdoa(
        self,
        anchors: ArrayLike,
        range_diff: ArrayLike,
        range_std: ArrayLike,
        mask: ArrayLike | None = None,
    ) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
        """Gated TDoA update.

        Parameters
        ----------
        anchors : array_like, [T, N, 3]
            Node 0 the reference (must be used). [m]
        range_diff : array_like, [T, N-1]
            Measured :math:`r_n - r_0`. [m]
        range_std : array_like, [T, N]
            Per-node range std the filter assumes. [m]
        mask : array_like of bool, [T, N], optional

        Returns
        -------
        accepted : ndarray of bool, [T]
            The update was applied (it needs the reference, at least one other node,
            finite inputs, and a NIS within the gate).
        nis : ndarray, [T]
            Normalised innovation squared (NaN where it could not be formed). [-]
        """
        if self.compiled:
            from hexloc.flight._ekf_jit import tdoa_kernel

            a, z, s, m = self._tdoa_inputs(anchors, range_diff, range_std, mask)
            gated, thr = self._gate(a.shape[1])
            self.x, self.P, accept, nis = tdoa_kernel(*self._state(), a, z, s, m, gated, thr)
            return accept, nis
        return self._update_tdoa_numpy(*self._tdoa_inputs(anchors, range_diff, range_std, mask))

    def _update_tdoa_numpy(
        self, a: NDArray, z: NDArray, s: NDArray, m: NDArray
    ) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
        """The numpy TDoA update: the compiled kernel's operations in its order, batched
        over trials (each trial's used range differences packed to the front, in node
        order, the rest of the block exact zeros and an identity in S, which changes no
        sum), so the two backends give the same bits."""
        x, p = self.x, self.P
        n_t = x.shape[0]
        used = m & np.all(np.isfinite(a), axis=2) & np.isfinite(s) & (s > 0)
        used[:, 1:] &= np.isfinite(z)
        ok = used[:, 0] & np.all(np.isfinite(x), axis=1)
        dof = np.where(ok, used[:, 1:].sum(axis=1), 0)
        ok &= dof > 0
        accept = np.zeros(n_t, dtype=bool)
        nis = np.full(n_t, np.nan)
        k = int(dof.max(initial=0))
        if k == 0:
            return accept, nis
        # Pack: the used nodes 1..N-1 first, in node order; K = the batch's largest count.
        # From here on the trial axis is last (contiguous vector operations).
        sel = np.argsort(~used[:, 1:], axis=1, kind="stable")[:, :k] + 1  # [T, K]
        u = ((np.arange(k) < dof[:, None]) & ok[:, None]).T  # [K, T]
        an = np.take_along_axis(a, sel[..., None], axis=1).transpose(1, 2, 0)  # [K, 3, T]
        an = np.where(u[:, None, :], an, 0.0)
        zk = np.where(u, np.take_along_axis(z, sel - 1, axis=1).T, 0.0)
        dd = np.where(u, np.take_along_axis(s, sel, axis=1).T, 0.0) ** 2
        s0 = np.where(ok, s[:, 0], 1.0) ** 2
        px = np.where(ok[:, None], x[:, :3], 0.0).T  # [3, T]
        a0 = np.where(ok[:, None], a[:, 0], 1.0).T
        pt = np.ascontiguousarray(p.transpose(1, 2, 0))  # [6, 6, T]
        with np.errstate(divide="ignore", invalid="ignore"):
            d0 = px - a0
            r0 = np.sqrt(d0[0] * d0[0] + d0[1] * d0[1] + d0[2] * d0[2])
            u0 = d0 / r0
            d = px - an
            r = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2])
            g = np.where(u[:, None, :], d / r[:, None, :] - u0, 0.0)  # [K, 3, T]
            y = np.where(u, zk - (r - r0), 0.0)  # [K, T]
        # S = G P_pp G^T + R, the identity outside the used block.
        gp = [g[:, 0] * pt[0, c] + g[:, 1] * pt[1, c] + g[:, 2] * pt[2, c] for c in range(3)]
        eye = np.eye(k, dtype=bool)[:, :, None]
        rr = np.where(eye, (s0 + dd)[:, None, :], s0)
        sm = (gp[0][:, None] * g[None, :, 0] + gp[1][:, None] * g[None, :, 1]
              + gp[2][:, None] * g[None, :, 2] + rr)  # fmt: skip
        lo = np.where(u[:, None] & u[None, :], sm, eye.astype(float))  # [K, K, T]
        # Cholesky S = L L^T, right-looking: entry (i, m) loses L[i, c] L[m, c] for
        # c = 0, 1, ... in turn, the kernel's (left-looking) order.
        pd = np.ones(n_t, dtype=bool)
        for j in range(k):
            djj = lo[j, j]
            pd &= djj > 0.0
            djj = np.sqrt(np.where(djj > 0.0, djj, 1.0))
            lo[j, j] = djj
            lo[j + 1 :, j] /= djj
            lo[j + 1 :, j + 1 :] -= lo[j + 1 :, None, j] * lo[None, j + 1 :, j]
        # S [X, w] = [G, y]: forward, then backward substitution, column by column.
        rhs = np.concatenate([g, y[:, None]], axis=1)  # [K, 4, T]
        for j in range(k):
            rhs[j] /= lo[j, j]
            rhs[j + 1 :] -= lo[j + 1 :, None, j] * rhs[None, j]
        for i in range(k - 1, -1, -1):
            rhs[i] /= lo[i, i]
            rhs[:i] -= lo[i, :i, None] * rhs[None, i]
        # NIS y^T w; W = X^T G, V = X^T R X, b = X^T y: sums over the rows in order.
        q = np.zeros(n_t)
        w = np.zeros((3, 3, n_t))
        v = np.zeros((3, 3, n_t))
        e = np.zeros((3, n_t))
        b = np.zeros((3, n_t))
        for i in range(k):
            q = q + y[i] * rhs[i, 3]
            xi = rhs[i, :3]
            w = w + xi[:, None] * g[i, None]
            v = v + (dd[i] * xi)[:, None] * xi[None]
            e = e + xi
            b = b + xi * y[i]
        v = v + (s0 * e)[:, None] * e[None]
        upper = np.triu(np.ones((3, 3), dtype=bool))[:, :, None]
        v = np.where(upper, v, v.transpose(1, 0, 2))  # the kernel keeps the upper half
        nis = np.where(ok & pd, q, np.nan)
        accept = ok & pd
        gate = self.params.gate_probability
        if gate is not None:
            accept &= nis <= gate_threshold(float(gate), a.shape[1] - 1)[dof]
        # Joseph's form with KH = [C W, 0], K R K^T = C V C^T, K y = C b; C = P[:, :3].
        cm = pt[:, :3]

        def times(lhs: NDArray, rhs3: NDArray) -> NDArray:  # [6, 3, T] x [3, J, T], in order
            return lhs[:, 0, None] * rhs3[0] + lhs[:, 1, None] * rhs3[1] + lhs[:, 2, None] * rhs3[2]

        cw, cv = times(cm, w), times(cm, v)
        mm = pt - times(cw, pt[:3])
        p_new = (mm - times(mm, cw.transpose(1, 0, 2))) + times(cv, cm.transpose(1, 0, 2))
        x_new = x + times(cm, b[:, None])[:, 0].T
        self.x = np.where(accept[:, None], x_new, x)
        self.P = np.where(accept[:, None, None], p_new.transpose(2, 0, 1), p)
        return accept, nis

    def update_altitude(self, altitude: ArrayLike, altitude_std: float | ArrayLike) -> None:
        """Altimeter update with readings ``[T]`` and std :math:`\\sigma_h` [m]
        (a trial whose reading is not finite is left as it is)."""
        n = self.n_trials
        if self.compiled:
            from hexloc.flight._ekf_jit import altitude_kernel

            z, sd = _kernel_array(altitude, (n,)), _kernel_array(altitude_std, (n,))
            self.x, self.P = altitude_kernel(*self._state(), z, sd)
            return
        super().update_altitude(altitude, altitude_std)

    def step_epoch(self, epoch: Epoch) -> StepResult:
        """One epoch (:meth:`EpochFilter.step <hexloc.flight.cv_model.EpochFilter.step>`)
        by the compiled kernel or the numpy reference: :meth:`predict` and
        :meth:`update_tdoa` with the manoeuvre fallback, :meth:`update_altitude`, the
        reset."""
        dt, anchors, range_diff, range_std, mask = (
            epoch.dt, epoch.anchors, epoch.range_diff, epoch.range_std, epoch.mask,
        )  # fmt: skip
        ra = self.params.reset_after
        qm = float(self.params.manoeuvre_psd)
        if not self.compiled:
            acc, nis = self._predict_update(
                lambda psd: self.predict(dt, psd),
                lambda: self.update_tdoa(anchors, range_diff, range_std, mask),
                qm,
                epoch,
            )
            reset = np.zeros(acc.shape, dtype=bool)
            if ra is not None:
                fx = np.asarray(epoch.fix, dtype=float)
                reset = (self.misses >= ra) & np.all(np.isfinite(fx), axis=1)
                self.reset(reset, fx, epoch.fix_std)
            return acc, nis, reset
        from hexloc.flight._ekf_jit import step_kernel

        n_t = self.n_trials
        k = _kernel_array
        a, z, s, m = self._tdoa_inputs(anchors, range_diff, range_std, mask)
        gated, thr = self._gate(a.shape[1])
        p = self.params
        sp = p.position_std if p.position_std is not None else float(epoch.fix_std)
        self.x, self.P, self.misses, acc, nis, reset, self.manoeuvre = step_kernel(
            *self._state(), k(self.misses, (n_t,), np.int64), k(_dt(dt, n_t), (n_t,)),
            float(p.accel_psd), qm, a, z, s, m, gated, thr, k(epoch.altitude, (n_t,)),
            k(epoch.altitude_std, (n_t,)), 0 if ra is None else int(ra), k(epoch.fix, (n_t, 3)),
            float(sp), float(p.velocity_std),
        )  # fmt: skip
        return acc, nis, reset


def warm_up(params: Sequence[EkfParams] = (EkfParams(),)) -> bool:
    """Compile (or load from numba's on-disk cache) the kernel of :meth:`TdoaEkf.step`
    in this process, so that worker processes forked from it start with it ready (and a
    fresh environment compiles once, not once per worker).

    Parameters
    ----------
    params : sequence of EkfParams
        The trackers a run uses; nothing is compiled if none runs compiled.

    Returns
    -------
    bool
        The kernel was warmed up.
    """
    if not any(p.backend == "numba" for p in params):
        return False
    f = TdoaEkf.from_position(np.array([[10.0, 10.0, 20.0]]), 5.0, EkfParams(reset_after=1))
    a = np.array([[[0.0, 0, 0], [60, 0, 2], [30, 52, 1], [-30, 52, 3], [0, -60, 1]]])
    f.step(0.1, a, np.array([[1.0, 2.0, 3.0, 4.0]]), np.ones((1, 5)), None, 20.0, 1.0,
           np.array([[10.0, 10.0, 20.0]]), 5.0)  # fmt: skip
    return True
