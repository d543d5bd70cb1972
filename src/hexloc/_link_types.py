"""The link model's parameters (:class:`LinkParams`) and one batch of drawn links
(:class:`Links`), the types :mod:`hexloc.link` draws with and returns; import them from
there."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from hexloc._validate import check_fields, limits

__all__ = ["LinkParams", "Links"]


@dataclass(frozen=True)
class LinkParams:
    r"""Link-budget and multipath parameters (paper Table "Simulation setup 1").

    Every number must be finite and within the physical range given below; the limits are
    declared in the fields' metadata (:func:`hexloc._validate.field_limits` returns them)
    and enforced on construction.

    Attributes
    ----------
    fc : float
        Carrier frequency, within the channel's validity [0.5e9, 100e9]. [Hz]
    tx_power_dbm : float
        Node transmit power :math:`P_t`, within [-200, 200]. [dBm]
    noise_floor_dbm : float
        Noise power over the band :math:`N_o`, within [-200, 200]. [dBm]
    bandwidth : float
        Signal bandwidth :math:`\beta`, within [1e3, 1e10] (1 kHz to 10 GHz). [Hz]
    signal_duration : float or None
        Reference-signal duration :math:`T_s`, within (0, 1]; ``None`` means
        :math:`1/\beta`, for which E/N0 equals the in-band SNR (the paper's analysis). [s]
    rician_k_range : (float, float)
        Bounds ``(lo, hi)`` of the uniform per-link Rician factor, each within (0, 1e6],
        ``lo <= hi``. [-] (linear)
    n_paths : int
        Number of multipath taps :math:`N_p`, an integer within [1, 64].
    max_excess_delay : float
        Largest excess delay :math:`\tau_{max}` of the diffuse taps, within (0, 1e-4]
        (100 us, 30 km of excess path). [s]
    shadowing : bool
        Draw log-normal shadowing (``False``: zero shadowing).

    Raises
    ------
    ValueError
        One line ``LinkParams.<field> = <value> ...`` naming the violated limit.
    """

    fc: float = field(default=3.5e9, metadata=limits(ge=0.5e9, le=100e9, unit="Hz"))
    tx_power_dbm: float = field(default=15.0, metadata=limits(ge=-200.0, le=200.0, unit="dBm"))
    noise_floor_dbm: float = field(default=-91.0, metadata=limits(ge=-200.0, le=200.0, unit="dBm"))
    bandwidth: float = field(default=10e6, metadata=limits(ge=1e3, le=1e10, unit="Hz"))
    signal_duration: float | None = field(
        default=None, metadata=limits(gt=0.0, le=1.0, unit="s", optional=True)
    )
    rician_k_range: tuple[float, float] = field(
        default=(0.1, 3.0), metadata=limits(gt=0.0, le=1e6, unit="-", pair=True)
    )
    n_paths: int = field(default=4, metadata=limits(ge=1, le=64, integer=True))
    max_excess_delay: float = field(default=200e-9, metadata=limits(gt=0.0, le=1e-4, unit="s"))
    shadowing: bool = field(default=True, metadata=limits(boolean=True))

    def __post_init__(self) -> None:
        check_fields(self)

    @property
    def duration(self) -> float:
        r"""Effective reference-signal duration :math:`T_s` (``1/bandwidth`` if unset). [s]"""
        return 1.0 / self.bandwidth if self.signal_duration is None else self.signal_duration


@dataclass(frozen=True)
class Links:
    r"""One batch of UAV-node links; every array is ``[T, M]`` unless stated.

    Attributes
    ----------
    d2d, d3d : ndarray, [T, M]
        Horizontal and 3-D UAV-node distance. [m]
    los : ndarray of bool, [T, M]
        Drawn link state.
    p_los : ndarray, [T, M]
        LOS probability the state was drawn from, ``clip(P_LOS + delta_los, 0, 1)``. [-]
    path_loss_db : ndarray, [T, M]
        TR 36.777 Table B-2 path loss of the drawn state, without shadowing. [dB]
    shadowing_db : ndarray, [T, M]
        Shadowing loss (positive = extra loss); zero if shadowing is off. [dB]
    rssi_dbm : ndarray, [T, M]
        :math:`P_t - PL - X_\sigma`, averaged over fast fading. [dBm]
    snr_db : ndarray, [T, M]
        In-band SNR, ``rssi_dbm - noise_floor_dbm``. [dB]
    ebno : ndarray, [T, M]
        Linear :math:`E/N_0 = SNR \cdot \beta T_s`. [-]
    rician_k : ndarray, [T, M]
        Linear Rician factor. [-]
    tap_delays : ndarray, [T, M, P], or None
        Excess delays, tap 0 at 0, the others ascending in :math:`(0, \tau_{max}]`;
        ``None`` when drawn with ``taps=False``. [s]
    tap_gains : ndarray of complex, [T, M, P], or None
        Tap gains, :math:`E\sum_p |g_p|^2 = 1`, :math:`|g_0|^2 = K/(K+1)` for ``P > 1``.
    """

    d2d: NDArray[np.float64]
    d3d: NDArray[np.float64]
    los: NDArray[np.bool_]
    p_los: NDArray[np.float64]
    path_loss_db: NDArray[np.float64]
    shadowing_db: NDArray[np.float64]
    rssi_dbm: NDArray[np.float64]
    snr_db: NDArray[np.float64]
    ebno: NDArray[np.float64]
    rician_k: NDArray[np.float64]
    tap_delays: NDArray[np.float64] | None
    tap_gains: NDArray[np.complex128] | None

    @property
    def shape(self) -> tuple[int, int]:
        """``(T, M)``."""
        return self.d2d.shape
