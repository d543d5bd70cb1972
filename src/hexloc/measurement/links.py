r"""Measuring a batch of candidate links, and the per-node std a solver weights with.

The steps every simulation shares between its links and its solver, whether one snapshot
(:mod:`hexloc.experiment.pipeline`) or the epochs of a flight
(:mod:`hexloc.flight.simulate`):

:func:`measure_links`
    One pseudo-range per link (the ``waveform`` model's multipath taps drawn first).
:func:`ranging_stds`
    Each link's ranging std, the model's own (the ``true`` weights) and the UAV's
    prediction from the E/N0 it estimates from its RSSI (the ``rssi`` weights), both
    without the clock term.
:func:`weight_std`
    The std a solver is given under a weights rule (``equal``, ``rssi``, ``true``).

Shapes: ``T`` rows (trials, or trials x epochs), ``C`` candidate links.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hexloc import link
from hexloc.measurement import (
    MeasurementParams,
    link_kwargs,
    measure_ranges,
    predicted_range_std,
    range_error_std,
)

__all__ = ["WEIGHTS", "mean_selected_std", "measure_links", "ranging_stds", "weight_std"]

#: The weights rules: the per-node std a solver (and the filter fed with it) is given.
WEIGHTS = ("equal", "rssi", "true")


def measure_links(
    rng: np.random.Generator,
    params: MeasurementParams,
    link_params: link.LinkParams,
    d3d: NDArray[np.float64],
    ebno: NDArray[np.float64],
    rician_k: NDArray[np.float64],
    *,
    los: NDArray[np.bool_] | None = None,
) -> NDArray[np.float64]:
    """One pseudo-range per link (:func:`hexloc.measurement.measure_ranges`).

    The ``waveform`` model's taps are drawn first (:func:`hexloc.link.draw_taps`, for
    these links alone), then the measurement's own draws.

    Parameters
    ----------
    rng : numpy.random.Generator
    params : MeasurementParams
    link_params : hexloc.link.LinkParams
    d3d, ebno, rician_k : ndarray, [T, C]
        True range [m], E/N0 [-] and Rician K [-] of each link.
    los : ndarray of bool, [T, C], optional
        Link states (the NLOS bias goes to the NLOS links); None: no bias.

    Returns
    -------
    ndarray, [T, C]
        Pseudo-ranges. [m]
    """
    tap_delays = tap_gains = None
    if params.model == "waveform":
        tap_delays, tap_gains = link.draw_taps(rng, rician_k, link_params)
    return measure_ranges(
        rng,
        params,
        d3d,
        ebno,
        rician_k=rician_k,
        tap_delays=tap_delays,
        tap_gains=tap_gains,
        los=los,
        **link_kwargs(link_params),
    )


def ranging_stds(
    params: MeasurementParams,
    link_params: link.LinkParams,
    ebno: ArrayLike,
    rician_k: ArrayLike,
    rssi_seen: ArrayLike,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The links' ranging std, without the clock term.

    Parameters
    ----------
    params : MeasurementParams
    link_params : hexloc.link.LinkParams
    ebno, rician_k : array_like, [T, C]
        The links' true E/N0 and Rician K. [-]
    rssi_seen : array_like, [T, C]
        The RSSI the UAV reads (:func:`hexloc.link.read_rssi`). [dBm]

    Returns
    -------
    own : ndarray, [T, C]
        The model's own std (:func:`hexloc.measurement.range_error_std`). [m]
    predicted : ndarray, [T, C]
        The UAV's prediction from the E/N0 it estimates from its RSSI
        (:func:`hexloc.link.ebno_from_rssi`, :func:`hexloc.measurement.predicted_range_std`).
        [m]
    """
    lk = link_kwargs(link_params)
    kw = {"bandwidth": lk["bandwidth"], "max_excess_delay": lk["max_excess_delay"]}
    own = range_error_std(params, ebno, rician_k=rician_k, **kw)
    predicted = predicted_range_std(params, link.ebno_from_rssi(rssi_seen, link_params), **kw)
    return own, predicted


def mean_selected_std(std: NDArray[np.float64], mask: NDArray[np.bool_]) -> NDArray[np.float64]:
    """Per row, the mean std of the selected links (the ``equal`` weight), ``[T]``. [m]"""
    return np.where(mask, std, 0.0).sum(axis=1) / mask.sum(axis=1)


def weight_std(
    rule: str,
    true_std: NDArray[np.float64],
    rssi_std: NDArray[np.float64],
    mean_std: NDArray[np.float64] | Any,
) -> NDArray[np.float64]:
    """The per-node std a solver is given under a weights rule.

    Parameters
    ----------
    rule : {"equal", "rssi", "true"}
        ``true``: the model's own std (an oracle); ``rssi``: the UAV's prediction from its
        RSSI; ``equal``: every node the mean predicted std of the row's selected nodes
        (:func:`mean_selected_std`), so the TDoA solution is the unweighted one.
    true_std, rssi_std : ndarray, [T, C]
        [m]
    mean_std : ndarray, [R]
        The ``equal`` weight of each of ``R`` rows (``R`` may be a multiple of ``T``:
        several masks of the same links, stacked). [m]

    Returns
    -------
    ndarray, [T, C] (``true``, ``rssi``) or [R, C] (``equal``)
        [m]
    """
    if rule == "true":
        return true_std
    if rule == "rssi":
        return rssi_std
    return np.broadcast_to(mean_std[:, None], (mean_std.shape[0], true_std.shape[-1]))
