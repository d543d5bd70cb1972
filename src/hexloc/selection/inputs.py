"""What a selector sees: the candidate nodes and their data (:class:`SelectionInputs`).

The candidates are the ``C`` nodes nearest by RSSI distance, sorted nearest first, so
candidate 0 (the strongest RSSI) is the TDoA reference; :func:`candidates` picks them,
:func:`prepare_inputs` gathers their data, :func:`prefix_mask` is the mask of the ``n``
nearest.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hexloc import channel, link
from hexloc._validate import limits

__all__ = [
    "MAX_NODES",
    "NodeCount",
    "OptionalNodeCount",
    "SelectionInputs",
    "candidate_distances",
    "candidates",
    "prefix_mask",
    "prepare_inputs",
    "rank_by_rssi",
]

#: The most nodes a selection ranks or picks (a scenario's ``n_max`` is at most this): the
#: 12 to 20 of the paper's objective with room for studies of much larger sets. [-]
MAX_NODES = 100

#: A selector's node count (``n``, ``n_min``, ``n_cap``): an integer in [3, MAX_NODES], the
#: three nodes a TDoA fix with an altimeter needs at the least. A config checks it before
#: anything runs.
NodeCount = Annotated[int, limits(ge=3, le=MAX_NODES, integer=True)]
#: ... or None (a default that depends on the inputs).
OptionalNodeCount = Annotated[int | None, limits(ge=3, le=MAX_NODES, integer=True, optional=True)]


def _check_d_rssi(d_rssi: ArrayLike) -> NDArray[np.float64]:
    d = np.asarray(d_rssi, dtype=float)
    if d.ndim != 2:
        raise ValueError(f"d_rssi must have shape (T, M), got {d.shape}")
    bad = ~(np.isfinite(d) & (d >= 0))
    if np.any(bad):
        raise ValueError(f"d_rssi = {d[bad].flat[0]:g} m must be finite and non-negative")
    return d


def _check_h(h: ArrayLike, n_trials: int) -> NDArray[np.float64]:
    hh = np.asarray(h, dtype=float)
    if hh.ndim == 0:
        hh = np.full(n_trials, float(hh))
    if hh.shape != (n_trials,):
        raise ValueError(f"h must be a float or have shape ({n_trials},), got {hh.shape}")
    if np.any(~(np.isfinite(hh) & (hh > 0))):
        raise ValueError(f"h = {hh[~(np.isfinite(hh) & (hh > 0))][0]:g} m must be positive")
    return hh


def candidates(d_rssi: ArrayLike, n_max: int = 20) -> NDArray[np.intp]:
    """Indices of the ``C = min(n_max, M)`` nearest nodes by RSSI distance, nearest first.

    Ties keep the input order (stable sort).

    Parameters
    ----------
    d_rssi : array_like, [T, M]
        [m]
    n_max : int

    Returns
    -------
    ndarray of int, [T, C]
        Column 0 is the strongest RSSI (the TDoA reference).
    """
    d = _check_d_rssi(d_rssi)
    if n_max < 1:
        raise ValueError(f"n_max = {n_max} must be positive")
    return np.argsort(d, axis=-1, kind="stable")[:, : min(int(n_max), d.shape[1])]


def rank_by_rssi(rssi_dbm: ArrayLike, n_max: int = 20) -> NDArray[np.intp]:
    """Indices of the ``C = min(n_max, M)`` strongest nodes by RSSI, strongest first.

    The mean path-loss model is increasing in distance, so this is the order of
    :func:`candidates` on the RSSI distances, without ranging the nodes that are not
    candidates (and with ties of equal RSSI kept in input order exactly, where ranging
    maps them to distances equal only up to the root finder's tolerance).

    Parameters
    ----------
    rssi_dbm : array_like, [T, M]
        [dBm]
    n_max : int

    Returns
    -------
    ndarray of int, [T, C]
        Column 0 is the strongest RSSI (the TDoA reference).
    """
    r = np.asarray(rssi_dbm, dtype=float)
    if r.ndim != 2:
        raise ValueError(f"rssi_dbm must have shape (T, M), got {r.shape}")
    if n_max < 1:
        raise ValueError(f"n_max = {n_max} must be positive")
    return np.argsort(-r, axis=1, kind="stable")[:, : min(int(n_max), r.shape[1])]


def candidate_distances(
    rssi_ranked: ArrayLike,
    h_meas: ArrayLike,
    params: link.LinkParams,
    *,
    mode: str = "paper",
) -> NDArray[np.float64]:
    """RSSI distances of candidates ranked strongest first (:func:`rank_by_rssi`).

    :func:`hexloc.link.rssi_ranging`, kept non-decreasing along the candidate axis exactly
    (equal RSSIs map to equal distances only up to the root finder's tolerance).

    Parameters
    ----------
    rssi_ranked : array_like, [T, C]
        The RSSI the UAV reads, strongest first. [dBm]
    h_meas : array_like, [T]
        Altimeter reading. [m]
    params : hexloc.link.LinkParams
    mode : {"paper", "3gpp"}

    Returns
    -------
    ndarray, [T, C]
        [m]
    """
    d_rssi = link.rssi_ranging(rssi_ranked, h_meas, params, mode=mode)
    return np.maximum.accumulate(d_rssi, axis=1)


def _optional(
    name: str, value: ArrayLike | None, shape: tuple[int, ...]
) -> NDArray[np.float64] | None:
    if value is None:
        return None
    arr = np.asarray(value, dtype=float)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    return arr


@dataclass(frozen=True)
class SelectionInputs:
    """What a selector may use, per trial, over the ``C`` candidates sorted nearest first.

    Attributes
    ----------
    d_rssi : ndarray, [T, C]
        RSSI distance estimates, ascending along the candidate axis. [m]
    h_meas : ndarray, [T]
        Altimeter reading (a float is broadcast). [m]
    positions : ndarray, [T, C, 3], optional
        Known candidate coordinates. [m]
    x0 : ndarray, [T, 3], optional
        GPS initial guess. [m]
    range_std : ndarray, [T, C], optional
        Predicted per-node range std from the RSSI-based SNR estimate. [m]
    altitude_std : float, optional
        Altimeter std; ``None`` means no altimeter. [m]
    spacing : float, optional
        Grid spacing R of the scenario. [m]
    h_true : float, optional
        Nominal (configured) UAV height of the scenario, for table look-ups. [m]
    mode : {"paper", "3gpp"}
        Channel mode.
    """

    d_rssi: NDArray[np.float64]
    h_meas: NDArray[np.float64]
    positions: NDArray[np.float64] | None = None
    x0: NDArray[np.float64] | None = None
    range_std: NDArray[np.float64] | None = None
    altitude_std: float | None = 1.0
    spacing: float | None = None
    h_true: float | None = None
    mode: str = "paper"

    def __post_init__(self) -> None:
        d = _check_d_rssi(self.d_rssi)
        t, c = d.shape
        if c < 1:
            raise ValueError("d_rssi must hold at least one candidate")
        if np.any(np.diff(d, axis=1) < 0):
            raise ValueError(
                "d_rssi must be sorted ascending along the candidate axis (see candidates())"
            )
        object.__setattr__(self, "d_rssi", d)
        object.__setattr__(self, "h_meas", _check_h(self.h_meas, t))
        object.__setattr__(self, "positions", _optional("positions", self.positions, (t, c, 3)))
        object.__setattr__(self, "x0", _optional("x0", self.x0, (t, 3)))
        rs = _optional("range_std", self.range_std, (t, c))
        if rs is not None and np.any(~(np.isfinite(rs) & (rs > 0))):
            raise ValueError("range_std must be finite and positive [m]")
        object.__setattr__(self, "range_std", rs)
        if self.altitude_std is not None and not self.altitude_std > 0:
            raise ValueError(f"altitude_std = {self.altitude_std} m must be positive or None")
        channel.height_range(self.mode)  # validates the mode

    @property
    def n_trials(self) -> int:
        """T."""
        return self.d_rssi.shape[0]

    @property
    def n_candidates(self) -> int:
        """C."""
        return self.d_rssi.shape[1]

    def require(self, owner: str, *names: str) -> None:
        """Raise a one-line error if a field ``owner`` needs is missing."""
        missing = [n for n in names if getattr(self, n) is None]
        if missing:
            raise ValueError(f"selector {owner!r} needs SelectionInputs.{', '.join(missing)}")


def prepare_inputs(
    d_rssi: ArrayLike,
    h_meas: ArrayLike,
    *,
    n_max: int = 20,
    positions: ArrayLike | None = None,
    x0: ArrayLike | None = None,
    range_std: ArrayLike | None = None,
    altitude_std: float | None = 1.0,
    spacing: float | None = None,
    h_true: float | None = None,
    mode: str = "paper",
) -> tuple[SelectionInputs, NDArray[np.intp]]:
    """Pick the candidates of all ``M`` nodes and gather their data into a SelectionInputs.

    Parameters
    ----------
    d_rssi : array_like, [T, M]
        [m]
    h_meas : float or array_like, [T]
        [m]
    n_max : int
        ``C = min(n_max, M)``.
    positions : array_like, [T, M, 3] or [M, 3], optional
        Node coordinates. [m]
    x0 : array_like, [T, 3], optional
        [m]
    range_std : array_like, [T, M], optional
        Predicted range std of every node. [m]
    altitude_std, spacing, h_true, mode
        Passed through, see :class:`SelectionInputs`.

    Returns
    -------
    inputs : SelectionInputs
    index : ndarray of int, [T, C]
        Node index of each candidate (:func:`candidates`), to map a mask back to nodes.
    """
    d = _check_d_rssi(d_rssi)
    idx = candidates(d, n_max)
    pos = None
    if positions is not None:
        p = np.asarray(positions, dtype=float)
        if p.ndim == 2:
            p = np.broadcast_to(p, (d.shape[0], *p.shape))
        if p.shape != (*d.shape, 3):
            raise ValueError(f"positions must have shape {(*d.shape, 3)} or (M, 3), got {p.shape}")
        pos = np.take_along_axis(p, idx[:, :, None], axis=1)
    rs = None
    if range_std is not None:
        r = np.asarray(range_std, dtype=float)
        if r.shape != d.shape:
            raise ValueError(f"range_std must have shape {d.shape}, got {r.shape}")
        rs = np.take_along_axis(r, idx, axis=1)
    inputs = SelectionInputs(
        d_rssi=np.take_along_axis(d, idx, axis=1),
        h_meas=h_meas,
        positions=pos,
        x0=x0,
        range_std=rs,
        altitude_std=altitude_std,
        spacing=spacing,
        h_true=h_true,
        mode=mode,
    )
    return inputs, idx


def prefix_mask(n: ArrayLike, n_candidates: int) -> NDArray[np.bool_]:
    """Mask selecting the first ``n[t]`` candidates of each trial.

    Parameters
    ----------
    n : array_like of int, [T]
    n_candidates : int
        C.

    Returns
    -------
    ndarray of bool, [T, C]
    """
    n = np.asarray(n)
    return np.arange(n_candidates)[None, :] < n[:, None]
