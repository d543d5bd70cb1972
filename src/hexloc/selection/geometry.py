r"""Geometry of the selected nodes: the azimuth-gap metric and a geometry-aware selector.

The paper places the UAV near the centre of the deployment, with references on every
side. Near or beyond the edge every reference lies on one side of the UAV (the
"unilateral reference" geometry the paper leaves to future work), and the horizontal
error grows although Algorithm 1, which only counts nodes, sees nothing unusual. This
module gives

- :func:`azimuth_gap`, the largest angular gap between the selected nodes as seen from
  the UAV: 360 deg for one node, at most 360/N for N evenly spread nodes, above 180 deg
  when every node lies in one half-plane through the UAV (one-sided geometry);
- :func:`geometry_subset`, a greedy choice of exactly ``n`` of the candidates by the trace
  of the TDoA position CRLB (:func:`hexloc.selection.tdoa_crlb_trace`);
- the selector ``alg1_geometry`` (:class:`Alg1GeometrySelector`): Algorithm 1's count
  :math:`N` (RSSI only), but *which* :math:`N` candidates by the CRLB trace at the GPS
  guess, so that the RSSI rule and the geometry rule compare at the same :math:`N`;
- the selector ``alg1_los`` (:class:`Alg1LosSelector`): Algorithm 1's count, skipping
  candidates whose RSSI is weaker than a line-of-sight link at their distance from the
  GPS guess would be (:func:`los_consistent`), a guard against NLOS-biased ranges.

Importing :mod:`hexloc.selection` registers both selectors.

References
----------
.. [1] Z. Fang, B. Han, W. Chen, H. D. Schotten, "Lightweight Node Selection in Hexagonal
       Grid Topology for TDoA-Based UAV Localization", Algorithm 1 and the conclusion
       (the unilateral reference problem).
.. [2] S. M. Kay, *Fundamentals of Statistical Signal Processing, Vol. I: Estimation
       Theory*, Prentice Hall, 1993, Sec. 3.9.
"""

from __future__ import annotations

from itertools import combinations
from typing import Annotated

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hexloc._validate import limits
from hexloc.bounds import tdoa_crlb_trace
from hexloc.selection.algorithm1 import rssi_optimum_finder
from hexloc.selection.inputs import MAX_NODES, NodeCount, SelectionInputs, prefix_mask
from hexloc.selection.selectors import Selector, register

__all__ = [
    "GEOMETRY_WEAK_ALTITUDE_STD",
    "LOS_MAX_LOG_RATIO",
    "ONE_SIDED_GAP",
    "Alg1GeometrySelector",
    "Alg1LosSelector",
    "azimuth_gap",
    "geometry_subset",
    "los_consistent",
]

#: Azimuth gap above which a geometry is one-sided: every selected node lies in one
#: half-plane through the UAV. [deg]
ONE_SIDED_GAP = 180.0

#: Vertical prior of the geometry criterion when there is no altimeter (as in
#: ``crlb_greedy``), so that a three-node start set has a finite CRLB trace. [m]
GEOMETRY_WEAK_ALTITUDE_STD = 1.0e3


def azimuth_gap(
    positions: ArrayLike, uav: ArrayLike, mask: ArrayLike | None = None
) -> NDArray[np.float64]:
    r"""Largest azimuthal gap between the selected nodes, seen from the UAV. [deg]

    With :math:`\alpha_{(1)} \le \dots \le \alpha_{(N)}` the sorted azimuths
    :math:`\operatorname{atan2}(y_n - y, x_n - x)` of the selected nodes,

    .. math:: g = \max\left(\max_i (\alpha_{(i+1)} - \alpha_{(i)}),\;
              360^\circ - (\alpha_{(N)} - \alpha_{(1)})\right)

    so :math:`g = 360^\circ` for one node and :math:`g \ge 360^\circ / N`, with equality
    for evenly spread nodes; :math:`g > 180^\circ` (:data:`ONE_SIDED_GAP`) means every
    node lies in an open half-plane through the UAV. Only horizontal coordinates enter;
    a node exactly above the UAV has azimuth 0 by convention.

    Parameters
    ----------
    positions : array_like, [T, C, 2|3]
        Node coordinates (candidates or selected nodes). [m]
    uav : array_like, [T, 2|3]
        UAV positions (the true ones, for the metric the rows carry). [m]
    mask : array_like of bool, [T, C], optional
        Which nodes count; default all.

    Returns
    -------
    ndarray, [T]
        Largest gap in [0, 360]; NaN for a trial with no selected node. [deg]
    """
    pos = np.asarray(positions, dtype=float)
    x = np.asarray(uav, dtype=float)
    if pos.ndim != 3 or pos.shape[2] not in (2, 3):
        raise ValueError(f"positions must have shape (T, C, 2|3), got {pos.shape}")
    t, c = pos.shape[:2]
    if x.shape not in ((t, 2), (t, 3)):
        raise ValueError(f"uav must have shape ({t}, 2|3), got {x.shape}")
    m = np.ones((t, c), dtype=bool) if mask is None else np.asarray(mask)
    if m.shape != (t, c) or m.dtype != bool:
        raise ValueError(f"mask must be boolean with shape ({t}, {c}), got {m.dtype} {m.shape}")
    if c == 0:
        return np.full(t, np.nan)
    d = pos[:, :, :2] - x[:, None, :2]
    az = np.degrees(np.arctan2(d[..., 1], d[..., 0]))  # (-180, 180]
    az = np.sort(np.where(m, az, np.inf), axis=1)  # selected first, ascending
    k = m.sum(axis=1)
    with np.errstate(invalid="ignore"):  # inf - inf past the selected nodes, masked below
        inner = np.diff(az, axis=1)
        wrap = 360.0 - (az[np.arange(t), np.maximum(k - 1, 0)] - az[:, 0])
    inner = np.where(np.arange(c - 1)[None, :] < (k - 1)[:, None], inner, 0.0)
    gap = np.maximum(inner.max(axis=1, initial=0.0), wrap)
    return np.where(k > 0, gap, np.nan)


def _set_traces(
    pos: NDArray, x0: NDArray, std: NDArray, sets: NDArray, altitude_std: float
) -> NDArray[np.float64]:
    """CRLB trace of node sets ``sets`` [T, S, k] (candidate indices), ``[T, S]``."""
    t, s, k = sets.shape
    p = np.take_along_axis(pos[:, None, :, :], sets[..., None], axis=2)  # [T, S, k, 3]
    w = np.take_along_axis(std[:, None, :], sets, axis=2)  # [T, S, k]
    tr = tdoa_crlb_trace(
        p.reshape(t * s, k, 3),
        np.repeat(x0, s, axis=0),
        w.reshape(t * s, k),
        np.ones((t * s, k), dtype=bool),
        altitude_std=altitude_std,
    )
    return tr.reshape(t, s)


def _finite_rank(tr: NDArray[np.float64]) -> NDArray[np.float64]:
    """Traces for an argmin: singular sets (inf or NaN) rank after every finite one."""
    return np.where(np.isfinite(tr), tr, np.finfo(float).max)


def geometry_subset(
    positions: ArrayLike,
    x: ArrayLike,
    range_std: ArrayLike,
    n: ArrayLike,
    *,
    altitude_std: float | None = None,
) -> NDArray[np.bool_]:
    r"""Choose exactly ``n[t]`` of the ``C`` candidates by the CRLB trace, greedily.

    The criterion is :math:`\operatorname{tr} J^{-1}` of the TDoA Fisher information of
    the chosen nodes at ``x`` (:func:`hexloc.selection.tdoa_crlb_trace`, [2]_), with the
    altimeter prior :math:`1/\sigma_h^2` (or the weak prior
    :data:`GEOMETRY_WEAK_ALTITUDE_STD` without an altimeter). Per trial:

    1. candidate 0 (the reference) and the pair of other candidates that gives the
       smallest trace with it (all pairs are tried: the criterion of fewer than three
       nodes is infinite);
    2. while fewer than ``n[t]`` are chosen, add the candidate that reduces the trace most;
    3. if the ``n[t]`` nearest candidates give a smaller trace, take them instead, so the
       result is never worse than the nearest-``n`` set on this criterion (and equal to it
       when nothing better is found).

    Vectorised over trials: the loop runs over the added nodes, every step evaluates all
    trials still growing and all their remaining candidates at once.

    Parameters
    ----------
    positions : array_like, [T, C, 3]
        Candidate coordinates, nearest by RSSI first (candidate 0 is the reference). [m]
    x : array_like, [T, 3]
        Evaluation point, e.g. the GPS guess. [m]
    range_std : array_like, [T, C]
        Per-candidate range std, finite and positive. [m]
    n : array_like of int, [T]
        Number of nodes per trial, clipped to ``[min(3, C), C]``.
    altitude_std : float, optional
        Altimeter std; ``None``: no altimeter. [m]

    Returns
    -------
    ndarray of bool, [T, C]
        Exactly ``clip(n, min(3, C), C)`` candidates per trial, candidate 0 among them.
    """
    pos = np.asarray(positions, dtype=float)
    if pos.ndim != 3 or pos.shape[2] != 3:
        raise ValueError(f"positions must have shape (T, C, 3), got {pos.shape}")
    t, c = pos.shape[:2]
    x0 = np.asarray(x, dtype=float)
    if x0.shape != (t, 3):
        raise ValueError(f"x must have shape ({t}, 3), got {x0.shape}")
    std = np.asarray(range_std, dtype=float)
    if std.shape != (t, c) or np.any(~(np.isfinite(std) & (std > 0))):
        raise ValueError(f"range_std must be finite, positive and of shape ({t}, {c}) [m]")
    if altitude_std is not None and not altitude_std > 0:
        raise ValueError(f"altitude_std = {altitude_std!r} must be positive or None [m]")
    nn = np.clip(np.asarray(n, dtype=np.int64).reshape(-1), min(3, c), c)
    if nn.shape != (t,):
        raise ValueError(f"n must have shape ({t},), got {np.shape(n)}")
    alt = GEOMETRY_WEAK_ALTITUDE_STD if altitude_std is None else float(altitude_std)
    near = prefix_mask(nn, c)
    if c <= 3:
        return near

    # Step 1: the reference and the best pair, all pairs of all trials at once.
    pairs = np.array(list(combinations(range(1, c), 2)), dtype=np.intp)  # [P, 2]
    sets = np.concatenate([np.zeros((len(pairs), 1), dtype=np.intp), pairs], axis=1)
    tr = _set_traces(pos, x0, std, np.broadcast_to(sets, (t, *sets.shape)), alt)
    best = np.argmin(_finite_rank(tr), axis=1)
    chosen = np.zeros((t, int(nn.max())), dtype=np.intp)
    chosen[:, :3] = sets[best]
    mask = np.zeros((t, c), dtype=bool)
    rows = np.arange(t)
    for j in range(3):
        mask[rows, chosen[:, j]] = True

    # Step 2: greedy additions on the trials still below their n.
    for k in range(3, int(nn.max())):
        act = np.flatnonzero(nn > k)
        rest = np.argsort(mask[act], axis=1, kind="stable")[:, : c - k]  # unchosen, in order
        trial_sets = np.concatenate(
            [np.broadcast_to(chosen[act, None, :k], (act.size, c - k, k)), rest[:, :, None]],
            axis=2,
        )
        tr = _set_traces(pos[act], x0[act], std[act], trial_sets, alt)
        pick = rest[np.arange(act.size), np.argmin(_finite_rank(tr), axis=1)]
        chosen[act, k] = pick
        mask[act, pick] = True

    # Step 3: never worse than the nearest n on the criterion.
    tr_greedy = tdoa_crlb_trace(pos, x0, std, mask, altitude_std=alt)
    tr_near = tdoa_crlb_trace(pos, x0, std, near, altitude_std=alt)
    better = _finite_rank(tr_greedy) < _finite_rank(tr_near)
    return np.where(better[:, None], mask, near)


class _Alg1Count(Selector):
    """Shared part of the selectors that keep Algorithm 1's number of nodes."""

    def __init__(self, n_min: NodeCount = 3, n_cap: NodeCount = 20, table=None) -> None:
        if not 3 <= n_min <= n_cap <= MAX_NODES:
            raise ValueError(
                f"{type(self).name}: n_min = {n_min} and n_cap = {n_cap} must satisfy "
                f"3 <= n_min <= n_cap <= {MAX_NODES}"
            )
        self.n_min, self.n_cap, self.table = int(n_min), int(n_cap), table

    def count(self, inputs: SelectionInputs) -> NDArray[np.int64]:
        """Algorithm 1's number of nodes per trial, ``[T]``, clipped to the candidates."""
        c = inputs.n_candidates
        n = rssi_optimum_finder(
            inputs.d_rssi,
            inputs.h_meas,
            n_max=c,
            table=self.table,
            mode=inputs.mode,
            n_min=self.n_min,
            n_cap=self.n_cap,
        )
        return np.clip(n, min(3, c), c)


@register("alg1_geometry", label="Algorithm 1, geometry-aware", marker="P", size=9)
class Alg1GeometrySelector(_Alg1Count):
    r"""Algorithm 1's number of nodes, chosen among the candidates by geometry.

    :math:`N` is Algorithm 1's (:func:`hexloc.selection.rssi_optimum_finder` on the
    candidates' RSSI distances, :math:`N_m` = C, clamped to ``[n_min, n_cap]``), exactly
    as the ``alg1`` selector counts. Which :math:`N` candidates is decided by
    :func:`geometry_subset` at the GPS guess ``x0`` with the predicted range std
    (``inputs.range_std``) and the altimeter prior (``inputs.altitude_std``): the
    reference (candidate 0) is kept, the rest is chosen greedily by the CRLB trace, and
    the result is never worse on that criterion than ``alg1``'s nearest :math:`N`.

    Unlike ``crlb_greedy``, which also decides how many nodes to take, this keeps the
    count of the RSSI rule, so a comparison with ``alg1`` at the same :math:`N` isolates
    what the geometry adds: near or beyond the edge of the deployment, where the
    strongest nodes crowd one side of the UAV, it trades a strong node for a weaker one
    that closes the angular gap (near the centre the gain is a few per cent of the error,
    beyond the edge about a tenth).

    Parameters
    ----------
    n_min, n_cap : int
        Clamp of Algorithm 1's count, default [3, 20].
    table : callable, optional
        :math:`\bar\eta(d_{2D}, h)` table of Algorithm 1; default the nominal table of
        the inputs' channel mode.
    """

    def _select(self, inputs: SelectionInputs) -> NDArray[np.bool_]:
        inputs.require(self.name, "positions", "x0", "range_std")
        return geometry_subset(
            inputs.positions,
            inputs.x0,
            inputs.range_std,
            self.count(inputs),
            altitude_std=inputs.altitude_std,
        )


#: Default of ``alg1_los``'s ``max_log_ratio``: a candidate whose RSSI distance exceeds its
#: distance from the GPS guess (log ratio above 0) is deferred. [-]
LOS_MAX_LOG_RATIO = 0.0


def los_consistent(
    d_rssi: ArrayLike, positions: ArrayLike, x: ArrayLike, *, max_log_ratio: float = 0.0
) -> NDArray[np.bool_]:
    r"""Whether each candidate's RSSI agrees with a line-of-sight link at its distance.

    The RSSI distance :math:`d^R` comes from the mean path-loss model, which mixes the LOS
    and NLOS exponents; a LOS link is stronger than that mean, so its :math:`d^R` tends to
    fall short of the geometric distance, an NLOS link's to exceed it. With the distance
    :math:`\hat d = \lVert \mathbf x_0 - \mathbf a_n \rVert` from the GPS guess,

    .. math:: \text{consistent} \iff \ln(d^R_n / \hat d_n) \le \rho_{max}

    (a heuristic: shadowing blurs both classes, so it flags likely NLOS links, no more).

    Parameters
    ----------
    d_rssi : array_like, [T, C]
        RSSI distance estimates. [m]
    positions : array_like, [T, C, 3]
        Candidate coordinates. [m]
    x : array_like, [T, 3]
        GPS guess. [m]
    max_log_ratio : float
        :math:`\rho_{max}`. [-]

    Returns
    -------
    ndarray of bool, [T, C]
    """
    d = np.asarray(d_rssi, dtype=float)
    geo = np.linalg.norm(np.asarray(x, dtype=float)[:, None, :] - np.asarray(positions), axis=-1)
    with np.errstate(divide="ignore"):
        return np.log(d / geo) <= max_log_ratio


@register("alg1_los", label="Algorithm 1, LOS-aware", marker="D")
class Alg1LosSelector(_Alg1Count):
    r"""Algorithm 1's number of nodes, preferring candidates whose RSSI looks line-of-sight.

    :math:`N` is Algorithm 1's, as for ``alg1``. The candidates are re-ordered: the
    reference (candidate 0) first, then those :func:`los_consistent` calls consistent
    with LOS, then the others, each group in RSSI order; the first :math:`N` are taken.
    When every candidate looks LOS this is ``alg1``'s choice. Needs ``positions`` and
    ``x0``.

    Parameters
    ----------
    n_min, n_cap, table
        As ``alg1``.
    max_log_ratio : float
        Threshold :math:`\rho_{max}` of :func:`los_consistent` (default
        :data:`LOS_MAX_LOG_RATIO`). [-]
    """

    def __init__(
        self,
        n_min: NodeCount = 3,
        n_cap: NodeCount = 20,
        table=None,
        max_log_ratio: Annotated[float, limits(ge=-10.0, le=10.0)] = LOS_MAX_LOG_RATIO,
    ) -> None:
        super().__init__(n_min=n_min, n_cap=n_cap, table=table)
        if not np.isfinite(max_log_ratio):
            raise ValueError(f"alg1_los: max_log_ratio = {max_log_ratio!r} must be finite")
        self.max_log_ratio = float(max_log_ratio)

    def _select(self, inputs: SelectionInputs) -> NDArray[np.bool_]:
        inputs.require(self.name, "positions", "x0")
        t, c = inputs.n_trials, inputs.n_candidates
        ok = los_consistent(
            inputs.d_rssi, inputs.positions, inputs.x0, max_log_ratio=self.max_log_ratio
        )
        key = np.where(ok, 1, 2)
        key[:, 0] = 0  # the reference stays first
        order = np.argsort(key, axis=1, kind="stable")
        rank = np.empty_like(order)
        np.put_along_axis(rank, order, np.broadcast_to(np.arange(c), (t, c)), axis=1)
        return rank < self.count(inputs)[:, None]
