r"""Node clock offsets between network resynchronisations ("dynamic synchronisation").

Every node :math:`n` has a clock offset :math:`\theta_n(t)` [s]; its pseudo-range carries
:math:`c\,\theta_n(t)`. The network resynchronises every :math:`T_{sync}` seconds, at the
instants :math:`s_k = \varphi + k\,T_{sync}` with a random phase
:math:`\varphi \sim \mathcal{U}(0, T_{sync})` per trial. At a sync the offset is reset to
the synchronisation error and the node's residual fractional frequency error is redrawn:

.. math::
    \theta_n(s_k) \sim \mathcal{N}(0, \sigma_t^2), \qquad
    \alpha_n \sim \mathcal{N}(0, \sigma_\alpha^2)

and in between

.. math::
    \theta_n(t) = \theta_n(s_k) + \alpha_n (t - s_k) + W_n(t - s_k)

with :math:`W_n` a Wiener process of intensity :math:`q_\theta` [s²/s] (white frequency
noise), so :math:`\operatorname{Var}\theta_n(t) = \sigma_t^2 + \sigma_\alpha^2 (t-s_k)^2 +
q_\theta (t - s_k)`. :math:`T_{sync} = 0` means a sync at every epoch: the offsets are then
i.i.d. :math:`\mathcal{N}(0, \sigma_t^2)` per epoch, the snapshot model of
:func:`hexloc.measurement.measure_ranges`.

Defaults: :math:`T_{sync} = 0`; :math:`\sigma_\alpha = 10^{-8}` (10 ppb, a disciplined
oscillator; a free-running TCXO is around 100-500 ppb, and a base station must hold
50 ppb, 3GPP TS 38.104); :math:`q_\theta = 0`. :math:`\sigma_t` is the measurement's
``sync_std`` (1 ns by default).

:class:`ClockProcess` holds the ``[T, M]`` state and advances it epoch by epoch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hexloc._validate import check_fields, limits

__all__ = ["ClockParams", "ClockProcess", "offset_std"]


@dataclass(frozen=True)
class ClockParams:
    """Resynchronisation and oscillator parameters.

    Attributes
    ----------
    sync_interval : float
        :math:`T_{sync}`, ``>= 0``; 0 synchronises at every epoch. [s]
    frequency_error_std : float
        :math:`\\sigma_\\alpha`, residual fractional frequency error after a sync. [-]
    frequency_noise_psd : float
        :math:`q_\\theta`, white frequency noise intensity. [s^2/s]
    """

    sync_interval: float = field(default=0.0, metadata=limits(ge=0.0, le=3600.0, unit="s"))
    frequency_error_std: float = field(default=1e-8, metadata=limits(ge=0.0, le=1e-3))
    frequency_noise_psd: float = field(default=0.0, metadata=limits(ge=0.0, le=1e-6, unit="s^2/s"))

    def __post_init__(self) -> None:
        check_fields(self)


def offset_std(params: ClockParams, sync_std: float, elapsed: ArrayLike) -> NDArray[np.float64]:
    r"""Std of a node's offset a time ``elapsed`` after its last sync. [s]

    .. math:: \sqrt{\sigma_t^2 + \sigma_\alpha^2 \tau^2 + q_\theta \tau}
    """
    tau = np.asarray(elapsed, dtype=float)
    return np.sqrt(
        sync_std**2 + (params.frequency_error_std * tau) ** 2 + params.frequency_noise_psd * tau
    )


class ClockProcess:
    r"""Clock offsets of ``M`` nodes in ``T`` trials, advanced one epoch at a time.

    Parameters
    ----------
    n_trials, n_nodes : int
    params : ClockParams
    sync_std : float
        :math:`\sigma_t`. [s]

    Notes
    -----
    Every :meth:`step` draws, in this order and whether or not it uses them (so that the
    stream's use does not depend on the values drawn): at the first step the sync phases
    (``[T]`` uniforms); then the reset offsets and the reset frequency errors (``[T, M]``
    normals each) and, if :math:`q_\theta > 0`, the random-walk increments (``[T, M]``).
    """

    def __init__(self, n_trials: int, n_nodes: int, params: ClockParams, sync_std: float) -> None:
        if not isinstance(params, ClockParams):
            raise ValueError(f"params must be a ClockParams, got {type(params).__name__}")
        if not (math.isfinite(sync_std) and sync_std >= 0):
            raise ValueError(f"sync_std = {sync_std!r} s must be >= 0")
        self.params = params
        self.sync_std = float(sync_std)
        self.shape = (int(n_trials), int(n_nodes))
        self.theta: NDArray[np.float64] | None = None  # [T, M] [s]
        self.alpha: NDArray[np.float64] | None = None  # [T, M] [-]
        self.last_sync: NDArray[np.float64] | None = None  # [T] [s]
        self.phase: NDArray[np.float64] | None = None  # [T] [s]
        self._t: float | None = None

    def _last_sync_before(self, t: float) -> NDArray[np.float64]:
        """Latest sync instant ``<= t`` per trial. [s]"""
        ts = self.params.sync_interval
        assert self.phase is not None
        return self.phase + np.floor((t - self.phase) / ts) * ts

    def step(self, rng: np.random.Generator, t: float) -> NDArray[np.float64]:
        r"""Offsets at time ``t`` (later than the previous step's).

        Parameters
        ----------
        rng : numpy.random.Generator
        t : float
            Epoch time. [s]

        Returns
        -------
        ndarray, [T, M]
            :math:`\theta_n(t)`. [s]
        """
        t = float(t)
        if self._t is not None and not t > self._t:
            raise ValueError(f"clock times must increase: {t:g} s after {self._t:g} s")
        p = self.params
        n_t, _ = self.shape
        ts = p.sync_interval
        if self._t is None:
            self.phase = ts * rng.random(n_t) if ts > 0 else np.zeros(n_t)
        theta0 = self.sync_std * rng.standard_normal(self.shape)
        alpha0 = p.frequency_error_std * rng.standard_normal(self.shape)
        walk = rng.standard_normal(self.shape) if p.frequency_noise_psd > 0 else None
        if ts == 0:
            self.theta, self.alpha = theta0, alpha0
            self.last_sync = np.full(n_t, t)
            self._t = t
            return self.theta
        s = self._last_sync_before(t)
        if self._t is None:
            synced = np.ones(n_t, dtype=bool)
        else:
            synced = s > self._t
        # Synced trials start from the reset at s; the others continue from the last epoch.
        prev_t = t if self._t is None else self._t
        since = np.where(synced, t - s, t - prev_t)[:, None]
        start = np.where(synced[:, None], theta0, self.theta if self.theta is not None else 0.0)
        alpha = np.where(synced[:, None], alpha0, self.alpha if self.alpha is not None else 0.0)
        theta = start + alpha * since
        if walk is not None:
            theta = theta + np.sqrt(p.frequency_noise_psd * since) * walk
        self.theta, self.alpha = theta, alpha
        self.last_sync = np.where(synced, s, self.last_sync if self.last_sync is not None else s)
        self._t = t
        return theta

    def elapsed(self, t: float) -> NDArray[np.float64]:
        """Time since each trial's last sync at the current epoch ``t``, ``[T]``. [s]"""
        assert self.last_sync is not None
        return t - self.last_sync
