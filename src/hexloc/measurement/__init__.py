r"""TDoA measurement models: per-link ranging errors, clock sync error, side information.

Inputs come from the link stage as arrays with any leading shape, typically ``[T, C]``
(trials x candidate links): the true 3-D range, the linear E/N0 of the link's reference
signal (``ebno = SNR * bandwidth * signal_duration``), the Rician K factor and the multipath
taps (excess delays, tap 0 = 0, and complex gains). Link parameters enter as plain floats
(``bandwidth``, ``signal_duration``, ``max_excess_delay``) so this module does not depend
on :mod:`hexloc.link`; ``link_kwargs(link_params)`` extracts them from any object with
those attributes.

Models (registry :func:`register`, :func:`get`, :func:`available`; :data:`MODELS`
maps names to classes), selected by :attr:`MeasurementParams.model`:

``"crb"``
    The paper's: Gaussian ranging error with the TOA Cramer-Rao bound at
    SINR = R_f E/N0 (:class:`CrbModel`).
``"crb_dense"``
    The same bound with dense-multipath interference, a distance-independent floor
    (:class:`CrbDenseModel`).
``"waveform"``
    A correlation receiver on a simulated band-limited signal through the link's taps;
    multipath bias appears by itself (:class:`WaveformModel`).

Every model's pseudo-range is

.. math:: \tilde r_n = r_n + e_n + c\,b_n + \nu_n, \qquad b_n \sim N(0, \sigma_t^2),

with :math:`e_n` the model's ranging error and :math:`b_n` the node's clock sync error,
which enters every model the same way. A common UAV clock offset would cancel in the
range differences and is not modelled. :math:`\nu_n` is the NLOS excess range: 0 on
line-of-sight links and :math:`\nu_n \sim \mathrm{Exp}(\mu_b)` on NLOS links
(``MeasurementParams.nlos_bias_mean`` = :math:`\mu_b`, default 0: the paper's model, in
which an NLOS link only loses SNR).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hexloc.constants import SPEED_OF_LIGHT
from hexloc.measurement.models import (
    DETECTORS,
    EXPECTED_RICIAN_K,
    MODELS,
    PULSES,
    CrbDenseModel,
    CrbModel,
    MeasurementModel,
    MeasurementParams,
    _as_ebno,
    _check_non_negative,
    _check_positive,
    available,
    crb_range_std,
    dense_multipath_sinr,
    get,
    get_model,
    register,
    register_functions,
)
from hexloc.measurement.waveform import WaveformModel, pulse_esd, pulse_rms_bandwidth

__all__ = [
    "DETECTORS",
    "EXPECTED_RICIAN_K",
    "MODELS",
    "PULSES",
    "CrbDenseModel",
    "CrbModel",
    "MeasurementModel",
    "MeasurementParams",
    "WaveformModel",
    "available",
    "crb_range_std",
    "dense_multipath_sinr",
    "get",
    "get_model",
    "link_kwargs",
    "measure_ranges",
    "predicted_range_std",
    "pulse_esd",
    "pulse_rms_bandwidth",
    "range_differences",
    "range_error_std",
    "register",
    "register_functions",
    "side_information",
    "total_range_std",
]

_DEFAULT_MAX_EXCESS_DELAY = 200e-9  # tau_max of the link model [s]


def link_kwargs(link_params: Any) -> dict[str, float | None]:
    """Keyword arguments of :func:`measure_ranges` taken from a link-parameter object.

    Parameters
    ----------
    link_params : object
        Anything with ``bandwidth``, ``signal_duration`` and ``max_excess_delay``
        attributes, e.g. :class:`hexloc.link.LinkParams`.

    Returns
    -------
    dict
        ``{"bandwidth": ..., "signal_duration": ..., "max_excess_delay": ...}``. Pass
        ``bandwidth`` and ``max_excess_delay`` to :func:`range_error_std` and
        :func:`predicted_range_std`, all three to :func:`measure_ranges`.
    """
    return {
        "bandwidth": float(link_params.bandwidth),
        "signal_duration": link_params.signal_duration,
        "max_excess_delay": float(link_params.max_excess_delay),
    }


def range_error_std(
    params: MeasurementParams,
    ebno: ArrayLike,
    *,
    bandwidth: float,
    rician_k: ArrayLike | None = None,
    max_excess_delay: float = _DEFAULT_MAX_EXCESS_DELAY,
) -> NDArray[np.float64]:
    r"""The model's own per-link ranging std (the ``true`` weights), sync excluded.

    .. math:: \sigma_d = \frac{c}{2\pi\beta_{rms}\sqrt{2\gamma\,\mathrm{SINR}}}

    ``crb``: SINR = R_f E/N0, :math:`\beta_{rms} = \beta/\sqrt{12}`.
    ``crb_dense``: SINR from :func:`dense_multipath_sinr` (needs ``rician_k``).
    ``waveform``: SINR = E/N0 and the RMS bandwidth of its pulse: the CRB of the waveform
    actually simulated, without its multipath bias. Add the sync error with
    :func:`total_range_std`.

    The paper prints the Fisher information with :math:`c^{-1}`; a distance variance
    needs :math:`c^{-2}`, which is used here (see :mod:`hexloc.measurement.models`).

    Parameters
    ----------
    params : MeasurementParams
        Measurement settings.
    ebno : array_like, [...]
        Linear E/N0 of each link's reference signal (not dB). [-]
    bandwidth : float
        Signal bandwidth :math:`\beta`. [Hz]
    rician_k : array_like, [...], optional
        Linear Rician K per link; required by ``crb_dense``, ignored otherwise. [-]
    max_excess_delay : float
        Maximum excess delay :math:`\tau_{max}` (``crb_dense``). [s]

    Returns
    -------
    ndarray, [...]
        Ranging std; ``inf`` where E/N0 is 0. [m]

    Raises
    ------
    ValueError
        If ``bandwidth`` or ``max_excess_delay`` is out of range, ``ebno`` negative, or
        ``rician_k`` missing for ``crb_dense``.

    References
    ----------
    .. [1] Z. Fang et al., "Lightweight Node Selection ...", Eq. (eq:toacrb).
    .. [2] K. Witrisal et al., IEEE WCL 5(4), 2016.
    """
    model = get_model(params)
    bandwidth = _check_positive("bandwidth", bandwidth)
    max_excess_delay = _check_non_negative("max_excess_delay", max_excess_delay)
    ebno = _as_ebno(ebno)
    k = None if rician_k is None else np.asarray(rician_k, dtype=float)
    std = model.range_error_std(
        ebno, bandwidth=bandwidth, rician_k=k, max_excess_delay=max_excess_delay
    )
    return np.asarray(std, dtype=float)


def predicted_range_std(
    params: MeasurementParams,
    ebno_est: ArrayLike,
    *,
    bandwidth: float,
    max_excess_delay: float = _DEFAULT_MAX_EXCESS_DELAY,
    expected_k: float = EXPECTED_RICIAN_K,
) -> NDArray[np.float64]:
    r"""Ranging std the UAV can predict from its RSSI-based E/N0 estimate (``rssi`` weights).

    ``crb``: the bound at the estimated E/N0. ``crb_dense``: the bound at the estimated
    E/N0 with K set to ``expected_k`` (the UAV does not know each link's K; the default
    1.55 is the mean of the paper's K ~ U(0.1, 3.0); the std at the mean K is not the mean
    std, the SINR being nonlinear in K). ``waveform``: its CRB at the estimated E/N0.
    Sync error excluded, as in :func:`range_error_std`.

    Parameters
    ----------
    params : MeasurementParams
        Measurement settings.
    ebno_est : array_like, [...]
        Estimated linear E/N0, e.g. ``10**((rssi_dbm - noise_floor_dbm)/10) * beta * T_s``. [-]
    bandwidth : float
        Signal bandwidth. [Hz]
    max_excess_delay : float
        Maximum excess delay (``crb_dense``). [s]
    expected_k : float
        Rician K assumed for every link (``crb_dense``). [-]

    Returns
    -------
    ndarray, [...]
        Predicted ranging std. [m]
    """
    model = get_model(params)
    bandwidth = _check_positive("bandwidth", bandwidth)
    max_excess_delay = _check_non_negative("max_excess_delay", max_excess_delay)
    expected_k = _check_non_negative("expected_k", expected_k)
    ebno_est = _as_ebno(ebno_est, "ebno_est")
    std = model.predicted_range_std(
        ebno_est, bandwidth=bandwidth, max_excess_delay=max_excess_delay, expected_k=expected_k
    )
    return np.asarray(std, dtype=float)


def total_range_std(params: MeasurementParams, range_std: ArrayLike) -> NDArray[np.float64]:
    r"""A model's ranging std with the clock sync error added in quadrature.

    .. math:: \sigma_{tot} = \sqrt{\sigma_d^2 + (c\,\sigma_t)^2}

    Parameters
    ----------
    params : MeasurementParams
        Measurement settings (``sync_std`` is used).
    range_std : array_like, [...]
        Ranging std from :func:`range_error_std` or :func:`predicted_range_std`. [m]

    Returns
    -------
    ndarray, [...]
        Total per-node pseudo-range std. [m]
    """
    range_std = np.asarray(range_std, dtype=float)
    return np.sqrt(range_std**2 + (SPEED_OF_LIGHT * params.sync_std) ** 2)


def measure_ranges(
    rng: np.random.Generator,
    params: MeasurementParams,
    true_range: ArrayLike,
    ebno: ArrayLike,
    *,
    bandwidth: float,
    signal_duration: float | None = None,
    rician_k: ArrayLike | None = None,
    tap_delays: ArrayLike | None = None,
    tap_gains: ArrayLike | None = None,
    max_excess_delay: float = _DEFAULT_MAX_EXCESS_DELAY,
    los: ArrayLike | None = None,
) -> NDArray[np.float64]:
    r"""Measured pseudo-ranges: true range + ranging error + clock sync error + NLOS bias.

    .. math:: \tilde r = r + e + c\,b + (1 - \mathrm{LOS})\,\nu, \qquad
              b \sim N(0, \sigma_t^2), \quad \nu \sim \mathrm{Exp}(\mu_b)

    ``crb`` and ``crb_dense`` draw :math:`e \sim N(0, \sigma_d^2)` with the std of
    :func:`range_error_std`. ``waveform`` simulates the reference signal through the
    link's taps at its E/N0 and estimates the arrival time by correlation (see
    :mod:`hexloc.measurement.waveform`); without ``tap_delays`` it is a single path.

    The sync errors ``b`` (one per link, i.e. per node) are drawn first, as
    ``sync_std * rng.standard_normal(true_range.shape)``, so for a given generator state
    they are the same for every model and every ``sync_std``; the model's draws follow.

    NLOS bias: with ``params.nlos_bias_mean`` :math:`\mu_b > 0`, one exponential excess
    range of mean :math:`\mu_b` is drawn per link, after the model's draws, as
    ``rng.exponential(mu_b, true_range.shape)`` (trial axis first, every link, so the
    stream does not depend on which links are NLOS), and added to the NLOS links
    (``los`` False) only; the blocked direct path arrives late. With :math:`\mu_b = 0`
    nothing is drawn, so results and the generator state are those of the model without
    bias.

    Parameters
    ----------
    rng : numpy.random.Generator
        The only source of randomness.
    params : MeasurementParams
        Measurement settings.
    true_range : array_like, [...]
        True 3-D UAV-node distance. [m]
    ebno : array_like, [...]
        Linear E/N0 of each link's reference signal; broadcasts against ``true_range``. [-]
    bandwidth : float
        Signal bandwidth. [Hz]
    signal_duration : float, optional
        Reference-signal duration :math:`T_s`; None means ``1 / bandwidth``. It is already
        contained in ``ebno`` (E/N0 = SNR beta T_s) and the correlator depends on the
        signal only through its spectrum and energy, so it is validated but does not
        change the result. [s]
    rician_k : array_like, [...], optional
        Linear Rician K per link; required by ``crb_dense``. [-]
    tap_delays : array_like, [..., P], optional
        Excess delays of the taps, tap 0 = 0 (``waveform``). [s]
    tap_gains : array_like, [..., P], optional
        Complex tap gains, :math:`\sum_p E|g_p|^2 = 1` (``waveform``). [-]
    max_excess_delay : float
        :math:`\tau_{max}`: ``crb_dense``'s interference share; for ``waveform`` the
        delay spread the search window and the ``first_path`` look-back (``tau_max +
        2/beta`` before the peak) allow for, raised to the largest tap delay in the batch
        if that is longer. [s]
    los : array_like of bool, [...], optional
        Line-of-sight state of each link, same shape as ``true_range`` (e.g.
        :attr:`hexloc.link.Links.los` of the ranged links); needed when
        ``params.nlos_bias_mean > 0``, validated but unused otherwise.

    Returns
    -------
    ndarray, [...]
        Pseudo-ranges, same shape as ``true_range``. [m]

    Raises
    ------
    ValueError
        If an argument is out of range or the tap arrays do not match ``true_range``.
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    model = get_model(params)
    bandwidth = _check_positive("bandwidth", bandwidth)
    max_excess_delay = _check_non_negative("max_excess_delay", max_excess_delay)
    if signal_duration is None:
        signal_duration = 1.0 / bandwidth
    signal_duration = _check_positive("signal_duration", signal_duration)
    r = np.asarray(true_range, dtype=float)
    if not np.all(np.isfinite(r)) or np.any(r < 0):
        raise ValueError("true_range must be finite and >= 0")
    ebno = np.broadcast_to(_as_ebno(ebno), r.shape)
    k = None if rician_k is None else np.broadcast_to(np.asarray(rician_k, dtype=float), r.shape)
    delays, gains = _check_taps(tap_delays, tap_gains, r.shape)
    bias_mean = _check_non_negative("nlos_bias_mean", params.nlos_bias_mean)
    los_arr = _check_los(los, r.shape)
    if bias_mean > 0 and los_arr is None:
        raise ValueError(f"nlos_bias_mean = {bias_mean:g} m needs the links' los state (los)")

    sync = SPEED_OF_LIGHT * params.sync_std * rng.standard_normal(r.shape)
    err = model.range_errors(
        rng,
        r,
        ebno,
        bandwidth=bandwidth,
        signal_duration=signal_duration,
        rician_k=k,
        tap_delays=delays,
        tap_gains=gains,
        max_excess_delay=max_excess_delay,
    )
    out = r + err + sync
    if bias_mean > 0:
        bias = rng.exponential(bias_mean, size=r.shape)
        out = out + np.where(los_arr, 0.0, bias)
    return out


def _check_los(los: ArrayLike | None, shape: tuple[int, ...]) -> NDArray[np.bool_] | None:
    if los is None:
        return None
    arr = np.asarray(los)
    if arr.shape != shape:
        raise ValueError(f"los must have shape {shape} like true_range, got {arr.shape}")
    if arr.dtype != bool:
        if not np.issubdtype(arr.dtype, np.number) or not np.all((arr == 0) | (arr == 1)):
            raise ValueError("los must be boolean (True = line of sight), got other values")
        arr = arr.astype(bool)
    return arr


def _check_taps(
    tap_delays: ArrayLike | None, tap_gains: ArrayLike | None, shape: tuple[int, ...]
) -> tuple[NDArray[np.float64] | None, NDArray[np.complex128] | None]:
    if tap_delays is None and tap_gains is None:
        return None, None
    if tap_delays is None or tap_gains is None:
        raise ValueError("tap_delays and tap_gains must be given together")
    delays = np.asarray(tap_delays, dtype=float)
    gains = np.asarray(tap_gains, dtype=complex)
    if delays.ndim != len(shape) + 1 or delays.shape[:-1] != shape:
        raise ValueError(f"tap_delays must have shape {shape} + (P,), got {delays.shape}")
    if gains.shape != delays.shape:
        raise ValueError(f"tap_gains must have shape {delays.shape}, got {gains.shape}")
    if not np.all(np.isfinite(delays)) or np.any(delays < 0):
        raise ValueError("tap_delays must be finite excess delays >= 0")
    return delays, gains


def range_differences(
    pseudo_ranges: ArrayLike, ref_index: int | ArrayLike = 0
) -> NDArray[np.float64]:
    r"""TDoA observations: range differences to the reference node.

    .. math:: \Delta r_n = \tilde r_n - \tilde r_{ref}, \qquad n \ne ref

    Parameters
    ----------
    pseudo_ranges : array_like, [..., N]
        Pseudo-ranges of the nodes. [m]
    ref_index : int or array_like of int, [...]
        Index of the reference node along the last axis, one for all or one per trial.

    Returns
    -------
    ndarray, [..., N-1]
        :math:`\tilde r_n - \tilde r_{ref}` for the non-reference nodes, in their original
        order. [m]

    Raises
    ------
    ValueError
        If ``ref_index`` is not an integer in [0, N) or does not broadcast.
    """
    r = np.asarray(pseudo_ranges, dtype=float)
    if r.ndim < 1 or r.shape[-1] < 1:
        raise ValueError("pseudo_ranges must have at least one node on its last axis")
    n = r.shape[-1]
    ref = np.asarray(ref_index)
    if not np.issubdtype(ref.dtype, np.integer):
        raise ValueError(f"ref_index must be an integer index, got dtype {ref.dtype}")
    if np.any(ref < 0) or np.any(ref >= n):
        raise ValueError(f"ref_index must lie in [0, {n}), got values outside")
    try:
        ref = np.broadcast_to(ref, r.shape[:-1])
    except ValueError:
        raise ValueError(
            f"ref_index of shape {ref.shape} does not broadcast to {r.shape[:-1]}"
        ) from None
    j = np.arange(n - 1)
    cols = j + (j >= ref[..., None])
    others = np.take_along_axis(r, cols, axis=-1)
    return others - np.take_along_axis(r, ref[..., None], axis=-1)


def side_information(
    rng: np.random.Generator,
    uav: ArrayLike,
    *,
    altitude_std: float = 1.0,
    gps_std: float = math.sqrt(5.0),
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    r"""The UAV's altimeter reading and GPS initial guess.

    .. math:: h_{meas} = h + N(0, \sigma_h^2), \qquad
              \mathbf{x}_0 = \mathbf{x} + N(\mathbf{0}, \sigma_{GPS}^2 \mathbf{I}_3)

    The paper's table gives "altitude measurement error power 1" and "initial GPS error
    power 5"; power is read as variance, so :math:`\sigma_h = 1` m and
    :math:`\sigma_{GPS} = \sqrt 5` m per coordinate. The altitude noise
    is drawn first, then the GPS noise.

    Parameters
    ----------
    rng : numpy.random.Generator
        The only source of randomness.
    uav : array_like, [..., 3]
        True UAV position (x, y, z = height). [m]
    altitude_std : float
        Altimeter error std :math:`\sigma_h`. [m]
    gps_std : float
        GPS error std per coordinate :math:`\sigma_{GPS}`. [m]

    Returns
    -------
    h_meas : ndarray, [...]
        Measured height. [m]
    x0 : ndarray, [..., 3]
        Initial position guess. [m]
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    altitude_std = _check_non_negative("altitude_std", altitude_std)
    gps_std = _check_non_negative("gps_std", gps_std)
    x = np.asarray(uav, dtype=float)
    if x.ndim < 1 or x.shape[-1] != 3:
        raise ValueError(f"uav must have shape [..., 3], got {x.shape}")
    h_meas = x[..., 2] + altitude_std * rng.standard_normal(x.shape[:-1])
    x0 = x + gps_std * rng.standard_normal(x.shape)
    return h_meas, x0
