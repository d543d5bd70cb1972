r"""The filters' models: constant-velocity motion, TDoA measurement, innovation gate.

Shared by the batched EKF (:mod:`hexloc.flight.tracking`), its clock-state variant
(:mod:`hexloc.flight.clock_ekf`) and the asynchronous filter (:mod:`hexloc.flight.stream`).
State :math:`(x, y, z, v_x, v_y, v_z)` [m, m/s]; ``T`` trials, ``N`` nodes (node 0 the
reference).

Motion model: constant velocity driven by white acceleration of PSD :math:`q`
[m²/s³] per axis (the discretised continuous white-noise acceleration model, Bar-Shalom,
Li & Kirubarajan, Sec. 6.2.2), for any step :math:`\Delta t` (per trial if needed):

.. math::
    F = \begin{pmatrix} I & \Delta t\, I \\ 0 & I \end{pmatrix}, \qquad
    Q = q \begin{pmatrix} \tfrac{\Delta t^3}{3} I & \tfrac{\Delta t^2}{2} I \\
    \tfrac{\Delta t^2}{2} I & \Delta t\, I \end{pmatrix}

TDoA update: the epoch's range differences :math:`d_n = r_n - r_0` to the selected nodes
(node 0 the reference), :math:`h_n(\mathbf{x}) = \lVert\mathbf{p} - \mathbf{a}_n\rVert -
\lVert\mathbf{p} - \mathbf{a}_0\rVert`, Jacobian rows :math:`(\mathbf{u}_n -
\mathbf{u}_0)^T` (unit vectors from the nodes to the UAV) and zeros for the velocity, and
the full covariance with the common reference term

.. math:: R = \operatorname{diag}(s_1^2 .. s_{N-1}^2) + s_0^2\,\mathbf{1}\mathbf{1}^T.

References: Bar-Shalom, Li & Kirubarajan, *Estimation with Applications to Tracking and
Navigation*, Wiley, 2001, Sec. 6.2.2.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "Epoch",
    "EpochFilter",
    "altitude_update",
    "cv_process_noise",
    "cv_transition",
    "gate_threshold",
    "tdoa_covariance",
    "tdoa_model",
]


def _dt(dt: ArrayLike, n: int) -> NDArray[np.float64]:
    d = np.broadcast_to(np.asarray(dt, dtype=float), (n,))
    if not np.all(np.isfinite(d) & (d >= 0)):
        raise ValueError("dt must be finite and >= 0 [s]")
    return d


def _kernel_array(value: ArrayLike, shape: tuple[int, ...], dtype: type = np.float64) -> NDArray:
    """``value`` broadcast to ``shape`` as a writable C-contiguous array (a view where it
    already is one), so that every call gives the compiled kernels the same argument
    types (numba compiles a separate version for read-only or strided arrays)."""
    a = np.asarray(value, dtype=dtype)
    if a.shape != shape:
        a = np.broadcast_to(a, shape)
    if not (a.flags.c_contiguous and a.flags.writeable):
        a = np.array(a, dtype=dtype, order="C")
    return a


def cv_transition(dt: ArrayLike, n_trials: int = 1) -> NDArray[np.float64]:
    """Constant-velocity transition matrices ``F`` ``[T, 6, 6]`` for steps ``dt`` [s]."""
    d = _dt(dt, n_trials)
    f = np.broadcast_to(np.eye(6), (n_trials, 6, 6)).copy()
    for i in range(3):
        f[:, i, i + 3] = d
    return f


def cv_process_noise(dt: ArrayLike, accel_psd: float, n_trials: int = 1) -> NDArray[np.float64]:
    """White-acceleration process noise ``Q`` ``[T, 6, 6]`` for steps ``dt`` [s], PSD q."""
    d = _dt(dt, n_trials)
    q = np.zeros((n_trials, 6, 6))
    for i in range(3):
        q[:, i, i] = accel_psd * d**3 / 3.0
        q[:, i, i + 3] = q[:, i + 3, i] = accel_psd * d**2 / 2.0
        q[:, i + 3, i + 3] = accel_psd * d
    return q


def tdoa_model(
    position: NDArray[np.float64], anchors: NDArray[np.float64], mask: NDArray[np.bool_]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Predicted range differences and their Jacobian with respect to the state.

    Parameters
    ----------
    position : ndarray, [T, 3]
        [m]
    anchors : ndarray, [T, N, 3]
        Node 0 the reference. [m]
    mask : ndarray of bool, [T, N]

    Returns
    -------
    hx : ndarray, [T, N-1]
        :math:`\\lVert p - a_n\\rVert - \\lVert p - a_0\\rVert`, 0 where masked. [m]
    jac : ndarray, [T, N-1, 6]
        Rows :math:`(u_n - u_0, 0, 0, 0)`, zero where masked. [-]
    """
    diff = position[:, None, :] - anchors  # [T, N, 3]
    rng_ = np.linalg.norm(diff, axis=2)
    u = diff / rng_[..., None]
    used = mask[:, 1:]
    hx = np.where(used, rng_[:, 1:] - rng_[:, :1], 0.0)
    jac = np.zeros((*hx.shape, 6))
    jac[..., :3] = np.where(used[..., None], u[:, 1:] - u[:, :1], 0.0)
    return hx, jac


def tdoa_covariance(range_std: NDArray[np.float64], mask: NDArray[np.bool_]) -> NDArray[np.float64]:
    r"""Range-difference covariance ``[T, N-1, N-1]``, identity rows/columns where masked.

    .. math:: R_{ij} = s_0^2 + \delta_{ij} s_{i}^2 \text{ for used } i, j. \quad [m^2]
    """
    used = mask[:, 1:]
    s0 = np.where(mask[:, 0], range_std[:, 0], 0.0) ** 2
    own = np.where(used, range_std[:, 1:] ** 2, 1.0)
    r = (used[:, :, None] & used[:, None, :]) * s0[:, None, None]
    idx = np.arange(used.shape[1])
    r[:, idx, idx] += own
    return r


@lru_cache(maxsize=64)
def gate_threshold(probability: float, max_dof: int) -> NDArray[np.float64]:
    """:math:`\\chi^2` quantiles of ``probability`` for 0..max_dof degrees of freedom
    (index 0 holds ``inf``: nothing to gate)."""
    out = np.full(max_dof + 1, np.inf)
    if max_dof >= 1:
        from scipy.stats import chi2  # imported when needed: scipy.stats costs 0.4 s

        out[1:] = chi2.ppf(probability, np.arange(1, max_dof + 1))
    return out


def altitude_update(
    x: NDArray[np.float64], p: NDArray[np.float64], altitude: ArrayLike, altitude_std: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    r"""The batched altimeter update of a state whose third component is the height.

    Scalar update, :math:`H = e_z`: :math:`S = P_{zz} + \sigma_h^2`, :math:`K = P e_z / S`,
    Joseph's form :math:`(I - K e_z^T) P (I - K e_z^T)^T + \sigma_h^2 K K^T` written out.
    A trial whose reading or state is not finite is left as it is.

    Parameters
    ----------
    x : ndarray, [T, D]
    p : ndarray, [T, D, D]
    altitude, altitude_std : array_like, [T] or scalar
        Readings and their std. [m]

    Returns
    -------
    (x, P), the updated state and covariance.
    """
    n = x.shape[0]
    z = np.broadcast_to(np.asarray(altitude, dtype=float), (n,))
    var = np.broadcast_to(np.asarray(altitude_std, dtype=float), (n,)) ** 2
    ok = np.isfinite(z) & np.all(np.isfinite(x), axis=1)
    s = p[:, 2, 2] + var
    k = p[:, :, 2] / s[:, None]  # [T, D]
    y = np.where(ok, z - x[:, 2], 0.0)
    a = p - k[:, :, None] * p[:, None, 2, :]
    p_new = a - a[:, :, 2:3] * k[:, None, :] + var[:, None, None] * k[:, :, None] * k[:, None, :]
    return np.where(ok[:, None], x + k * y[:, None], x), np.where(ok[:, None, None], p_new, p)


@dataclass(frozen=True)
class Epoch:
    """One epoch's inputs to a tracker, as :meth:`EpochFilter.step` takes them.

    Attributes
    ----------
    dt, anchors, range_diff, range_std, mask, altitude, altitude_std, fix, fix_std
        As for :meth:`EpochFilter.step`.
    node_ids, elapsed
        The clock-state filter's two further inputs (``None`` for the others).
    """

    dt: ArrayLike
    anchors: ArrayLike
    range_diff: ArrayLike
    range_std: ArrayLike
    mask: ArrayLike | None
    altitude: ArrayLike
    altitude_std: float | ArrayLike
    fix: ArrayLike
    fix_std: float
    node_ids: ArrayLike | None = None
    elapsed: ArrayLike | None = None


StepResult = tuple[NDArray[np.bool_], NDArray[np.float64], NDArray[np.bool_]]


class EpochFilter:
    """What the flight engine calls on every tracker: :meth:`step`, one epoch.

    A tracker implements :meth:`step_epoch` on the :class:`Epoch` record; ``clock_inputs``
    says whether it takes the clock states' ``node_ids`` and ``elapsed``. The EKFs'
    numpy references share :meth:`_predict_update`, the cruise-then-manoeuvre update.
    """

    #: The filter takes ``node_ids`` and ``elapsed`` (it has clock states).
    clock_inputs = False
    x: NDArray[np.float64]
    P: NDArray[np.float64]
    misses: NDArray[np.int64]
    manoeuvre: NDArray[np.bool_]

    def step(
        self,
        dt: ArrayLike,
        anchors: ArrayLike,
        range_diff: ArrayLike,
        range_std: ArrayLike,
        mask: ArrayLike | None,
        altitude: ArrayLike,
        altitude_std: float | ArrayLike,
        fix: ArrayLike,
        fix_std: float,
        node_ids: ArrayLike | None = None,
        elapsed: ArrayLike | None = None,
    ) -> StepResult:
        """One epoch: predict by ``dt``, the gated TDoA update with the manoeuvre fallback
        (``params.manoeuvre_psd``: if the gate refuses the update, predict again from the
        previous state with that PSD and retry; that prediction stands if the retry is
        refused too), the altimeter update, then the track reset (``params.reset_after``).
        :attr:`manoeuvre` says which trials used the manoeuvre model.

        Parameters
        ----------
        dt : float or array_like [T]
            Time since the previous epoch. [s]
        anchors : array_like, [T, N, 3]
            The epoch's nodes, node 0 the reference. [m]
        range_diff : array_like, [T, N-1]
            Range differences :math:`r_n - r_0`. [m]
        range_std : array_like, [T, N]
            Each node's ranging std (the clock-state filter: without any clock term). [m]
        mask : array_like of bool, [T, N], optional
            The nodes used (``None``: all).
        altitude : array_like, [T]
            Altimeter readings (NaN: none this epoch). [m]
        altitude_std : float or array_like [T]
            [m]
        fix : array_like, [T, 3]
            The epoch's snapshot fix a reset restarts from (NaN: no fix, no reset). [m]
        fix_std : float
            The reset's position prior std unless ``params.position_std`` is set. [m]
        node_ids : array_like of int, [T, N]
            The clock-state filter only: each column's node in the network.
        elapsed : array_like, [T]
            The clock-state filter only: time since the last sync at this epoch. [s]

        Returns
        -------
        accepted : ndarray of bool, [T]
            The TDoA update was applied.
        nis : ndarray, [T]
            Its normalised innovation squared (NaN where it could not be formed; the
            asynchronous filter: the mean over the epoch's rows). [-]
        reset : ndarray of bool, [T]
            The trial restarted from ``fix`` after ``reset_after`` consecutive epochs
            without an accepted TDoA update (:attr:`misses`).

        Raises
        ------
        ValueError
            ``node_ids`` and ``elapsed`` missing for the clock-state filter, or given to
            another.
        """
        clock = (node_ids is not None, elapsed is not None)
        if clock != (self.clock_inputs,) * 2:
            need = "needs" if self.clock_inputs else "takes no"
            raise ValueError(f"{type(self).__name__}.step {need} node_ids and elapsed")
        return self.step_epoch(
            Epoch(
                dt, anchors, range_diff, range_std, mask, altitude, altitude_std, fix,
                fix_std, node_ids, elapsed,
            )
        )  # fmt: skip

    def step_epoch(self, epoch: Epoch) -> StepResult:
        """:meth:`step` on its inputs as one record."""
        raise NotImplementedError

    def update_altitude(self, altitude: ArrayLike, altitude_std: float | ArrayLike) -> None:
        """Altimeter update with readings ``[T]`` and std :math:`\\sigma_h` [m]
        (a trial whose reading is not finite is left as it is)."""
        self.x, self.P = altitude_update(self.x, self.P, altitude, altitude_std)

    def _predict_update(
        self,
        advance: Callable[[float | None], None],
        update: Callable[[], tuple[NDArray[np.bool_], NDArray[np.float64]]],
        manoeuvre_psd: float,
        epoch: Epoch,
    ) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
        """The numpy references' epoch up to the reset: ``advance(psd)`` (``None``: the
        cruise PSD) and ``update()`` -> (accepted, NIS), then the retry with the
        manoeuvre PSD where the gate refused (every trial retried, batched; the others'
        results dropped), the altimeter update and :attr:`misses`. Returns
        (accepted, NIS)."""
        x0, p0 = self.x, self.P
        advance(None)
        acc, nis = update()
        man = ~acc & np.isfinite(nis) & (manoeuvre_psd > 0.0)
        if np.any(man):
            xc, pc = self.x, self.P
            self.x, self.P = x0, p0
            advance(manoeuvre_psd)
            acc_m, nis_m = update()
            self.x = np.where(man[:, None], self.x, xc)
            self.P = np.where(man[:, None, None], self.P, pc)
            acc = np.where(man, acc_m, acc)
            nis = np.where(man, nis_m, nis)
        self.manoeuvre = man
        self.update_altitude(epoch.altitude, epoch.altitude_std)
        self.misses = np.where(acc, 0, self.misses + 1)
        return acc, nis
