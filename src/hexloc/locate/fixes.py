"""Snapshot fixes from windows of a measurement log.

Rows are grouped into consecutive windows of ``window`` seconds; each window is one trial
of :func:`hexloc.solvers.solve_pairs` with independent per-row errors (each row of a UWB
TDoA log comes from its own packets), under a robust loss, with the altimeter as a height
prior. All windows are solved together (the trial axis), twice: from the start point
(a GNSS reading within 1 s if logged, else the anchors' centroid at the altimeter's
height), and from the previous window's converged first solution; each window keeps the
answer with the lower robust cost.

A fix the data cannot support is flagged (``converged = False``), not reported as good:
the solve did not converge or is not identifiable; fewer anchors remain among the rows it
kept than the unknowns need (4, or 3 with the altimeter), or fewer than two rows beyond
the unknowns (then a bad row cannot be told from a good one); the solve refused more than
half of the window's rows (it may have locked onto the outliers); its 1-sigma 3-D
uncertainty exceeds ``max_fix_std``; or its height lies more than :data:`ALT_GATE` stds of
the height prior from the altimeter's (the rows and the altimeter disagree).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from hexloc._validate import check_fields, limits
from hexloc.locate.log import FlightLog, LogError

__all__ = [
    "FixOptions",
    "Fixes",
    "altimeter_prior",
    "bias_covariance",
    "snapshot_fixes",
    "window_rows",
]


#: The robust losses a fix can use (registered solver names).
LOSSES = ("tukey", "huber", "fde", "gauss_newton")
#: A good fix's height lies within this many of its height prior's stds of the prior: the
#: 99.9 % point of a normal (beyond it the altimeter and the rows disagree). [-]
ALT_GATE = 3.29

#: Widest window tried for the fixes a track starts and restarts from when fewer than half
#: of the fixes' own windows give a good one (a sparse log): the window is doubled up to
#: this, the last step cut to it (see :func:`hexloc.locate.locate`). [s]
MAX_INIT_WINDOW = 10.0


@dataclass(frozen=True)
class FixOptions:
    """Settings of the snapshot fixes (defaults from the sensors, see the localizer docs).

    Attributes
    ----------
    window : float
        Window length; default 0.1 s (the tag moves 10 cm at 1 m/s, less than the rows'
        error, while 20-40 rows of a 200-400 Hz log fall in it). [s]
    loss : {"tukey", "huber", "fde", "gauss_newton"}
        Robust loss of the solve (Tukey: least squares, then Huber, then Tukey's biweight,
        which gives a row beyond 4.685 standard deviations no weight at all).
    tdoa_std : float
        Std of one range difference. Default 0.25 m: a UWB timestamp is good to about
        10 cm (DW1000-class transceivers) and the antenna delay moves with the direction of
        arrival by 10-20 cm; a difference of two arrivals carries both twice. [m]
    bias_share : float
        The share of that variance which each anchor's rows share: the antenna delay
        towards the current direction, which changes only as the direction does (over
        seconds), so the rows of one window do not average it away. A row ``(i, j)``
        carries its anchors' biases as ``b_j - b_i``, each of std ``tdoa_std *
        sqrt(bias_share / 2)``; the rest is the row's own white noise. Default 0.72: biases
        of 0.15 m (the middle of 10-20 cm) against the 0.25 m of a row, which leaves 0.13 m
        of white noise, about the two timestamps' 10 cm each. The solve weights every row
        alike either way; the share sets the fix's covariance and the track's bias states
        (:attr:`anchor_bias_std`). 0: independent rows. [-]
    use_altimeter : bool
        Use ``altimeter`` as a height prior when the log has it.
    altimeter_std : float
        Sensor noise of one reading (a time-of-flight laser: 1-2 cm indoors). [m]
    altimeter_tilt : float
        RMS tilt of the vehicle, which the reading is not corrected for: a tilt theta
        lengthens the slant range by 1/cos theta. Default 10 deg. [deg]
    altimeter_bias : float
        Constant offset added to the reading (mounting, sensor bias). [m]
    floor_z : float
        Height of the floor the altimeter sees, in the anchors' frame. [m]
    max_fix_std : float
        Largest 1-sigma 3-D uncertainty of a good fix. [m]
    selector : str or None
        With RSSI in the log: the registered node selector that picks each window's anchors
        from their RSSI (Algorithm 1, ``"alg1"``, by default; ``None`` uses every anchor).
    weights : {"rssi", "equal"}
        With RSSI: each anchor's range std predicted from its RSSI by the measurement
        model (the rows then carry per-anchor errors), or one common std.
    scenario : hexloc.config.ScenarioConfig, optional
        With RSSI: the link budget and measurement model that turn RSSI into a distance and
        a predicted std, the grid spacing and the nominal height Algorithm 1 uses (default:
        the paper's link and model, the spacing estimated as the median distance between
        neighbouring anchors, the height the altimeter's median).
    """

    window: float = field(default=0.1, metadata=limits(ge=1e-3, le=60.0, unit="s"))
    loss: str = field(default="tukey", metadata=limits(choices=LOSSES))
    tdoa_std: float = field(default=0.25, metadata=limits(ge=1e-4, le=100.0, unit="m"))
    bias_share: float = field(default=0.72, metadata=limits(ge=0.0, lt=1.0))
    use_altimeter: bool = field(default=True, metadata=limits(boolean=True))
    altimeter_std: float = field(default=0.02, metadata=limits(ge=1e-4, le=10.0, unit="m"))
    altimeter_tilt: float = field(default=10.0, metadata=limits(ge=0.0, le=60.0, unit="deg"))
    altimeter_bias: float = field(default=0.0, metadata=limits(ge=-10.0, le=10.0, unit="m"))
    floor_z: float = field(default=0.0, metadata=limits(ge=-1e4, le=1e4, unit="m"))
    max_fix_std: float = field(default=0.5, metadata=limits(ge=1e-3, le=1e4, unit="m"))
    selector: str | None = "alg1"
    weights: str = field(default="rssi", metadata=limits(choices=("rssi", "equal")))
    scenario: object | None = None

    def __post_init__(self) -> None:
        check_fields(self)

    @property
    def anchor_bias_std(self) -> float:
        """Std of one anchor's bias, ``tdoa_std * sqrt(bias_share / 2)``. [m]"""
        return self.tdoa_std * float(np.sqrt(self.bias_share / 2.0))

    @property
    def white_std(self) -> float:
        """Std of a row's own (white) error, ``tdoa_std * sqrt(1 - bias_share)``. [m]"""
        return self.tdoa_std * float(np.sqrt(1.0 - self.bias_share))


@dataclass(frozen=True)
class Fixes:
    """One row per window.

    Attributes
    ----------
    t : [W] window centre [s]; position [W, 3] [m] (NaN where no solve); std [W, 3] [m];
    n_meas [W] rows in the window; n_used [W] rows kept (weight >= 0.5); n_anchors [W]
    anchors among the kept rows; residual_rms [W] RMS of the kept rows' residuals [m];
    converged [W] bool, the fix is good (see the module docstring); cost [W];
    has_altimeter [W] bool, an altimeter reading gave the window a height prior.
    """

    t: NDArray[np.float64]
    position: NDArray[np.float64]
    std: NDArray[np.float64]
    n_meas: NDArray[np.int64]
    n_used: NDArray[np.int64]
    n_anchors: NDArray[np.int64]
    residual_rms: NDArray[np.float64]
    converged: NDArray[np.bool_]
    cost: NDArray[np.float64]
    row_weight: NDArray[np.float64]
    residual: NDArray[np.float64]
    row_index: NDArray[np.int64]
    has_altimeter: NDArray[np.bool_]


def window_rows(t: NDArray[np.float64], window: float, t0: float | None = None) -> tuple:
    """Pack time-sorted rows into windows.

    Returns
    -------
    centre [W] [s], row_index [W, K] (index into the rows, -1 for padding), counts [W].
    """
    t0 = float(t[0]) if t0 is None else t0
    w = np.floor((t - t0) / window).astype(np.int64)
    n_w = int(w[-1]) + 1 if t.size else 0
    counts = np.bincount(w, minlength=n_w)
    k_max = max(int(counts.max()) if counts.size else 0, 1)
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    slot = np.arange(t.size) - start[w]
    index = np.full((n_w, k_max), -1, dtype=np.int64)
    index[w, slot] = np.arange(t.size)
    centre = t0 + (np.arange(n_w) + 0.5) * window
    return centre, index, counts


def altimeter_prior(
    log: FlightLog, t_centre: NDArray[np.float64], window: float, opt: FixOptions
) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """Height prior (mean [W], std [W]; NaN where no reading falls in the window).

    The reading r is a slant range to the floor; with the vehicle tilted by theta the
    height is r cos theta ~ r (1 - theta^2 / 2). With an RMS tilt theta_r the prior is
    h = floor + bias + r (1 - theta_r^2 / 2) with std sqrt(s^2 + (r theta_r^2 / 2)^2)."""
    if log.altimeter is None or not opt.use_altimeter:
        return None
    ta, ra = log.altimeter
    lo = np.searchsorted(ta, t_centre - window / 2)
    hi = np.searchsorted(ta, t_centre + window / 2)
    csum = np.concatenate([[0.0], np.cumsum(ra)])
    n = hi - lo
    with np.errstate(invalid="ignore", divide="ignore"):
        r = (csum[hi] - csum[lo]) / n
    # a window without a reading takes the nearest one within a window's length
    near = np.clip(np.searchsorted(ta, t_centre), 1, len(ta) - 1) if len(ta) > 1 else None
    if near is not None:
        prev, nxt = near - 1, near
        pick = np.where(np.abs(ta[prev] - t_centre) <= np.abs(ta[nxt] - t_centre), prev, nxt)
        close = np.abs(ta[pick] - t_centre) <= window
        r = np.where((n == 0) & close, ra[pick], r)
    th2 = np.deg2rad(opt.altimeter_tilt) ** 2
    h = opt.floor_z + opt.altimeter_bias + r * (1.0 - th2 / 2.0)
    std = np.hypot(opt.altimeter_std, r * th2 / 2.0)
    return h, np.where(np.isfinite(h), std, np.nan)


def _select_by_rssi(
    log: FlightLog,
    centre: NDArray[np.float64],
    opt: FixOptions,
    h_meas: NDArray[np.float64],
    x0: NDArray[np.float64],
) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """Each window's anchors chosen by ``opt.selector`` from their RSSI, and each anchor's
    RSSI-predicted range std ([W, M] each; NaN where an anchor has no RSSI)."""
    from hexloc import link, measurement, selection
    from hexloc.config import ScenarioConfig

    sc = ScenarioConfig() if opt.scenario is None else opt.scenario
    lp, mp = sc.link_params(), sc.measurement_params()
    tr, node, val = log.rssi  # type: ignore[misc]
    n_w, m = centre.size, log.anchors.shape[0]
    lo = np.searchsorted(tr, centre - opt.window / 2)
    hi = np.searchsorted(tr, centre + opt.window / 2)
    w_of = np.repeat(np.arange(n_w), hi - lo)
    rows = np.concatenate([np.arange(a, b) for a, b in zip(lo, hi, strict=True)])
    total = np.zeros((n_w, m))
    count = np.zeros((n_w, m))
    np.add.at(total, (w_of, node[rows]), val[rows])
    np.add.at(count, (w_of, node[rows]), 1.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        rssi = total / count  # [W, M], NaN without a reading
    seen = np.isfinite(rssi)
    c = int(min(sc.n_max, max(seen.sum(axis=1).min(), 1)))
    order = np.argsort(np.where(seen, -rssi, np.inf), axis=1, kind="stable")[:, :c]
    r_c = np.take_along_axis(rssi, order, axis=1)
    ok_w = np.all(np.isfinite(r_c), axis=1) & np.isfinite(h_meas)
    r_c = np.where(ok_w[:, None], r_c, -50.0)
    h = np.where(ok_w, h_meas, sc.h_uav)
    d_rssi = link.rssi_ranging(r_c, h, lp, mode=sc.channel_mode)
    d_rssi = np.maximum.accumulate(d_rssi, axis=1)
    lk = measurement.link_kwargs(lp)
    kw = {"bandwidth": lk["bandwidth"], "max_excess_delay": lk["max_excess_delay"]}
    std_c = measurement.total_range_std(
        mp, measurement.predicted_range_std(mp, link.ebno_from_rssi(r_c, lp), **kw)
    )
    if opt.scenario is not None:
        spacing, h_nom = sc.spacing, sc.h_uav
    else:
        a = log.anchors[:, :2]
        dist = np.linalg.norm(a[:, None] - a[None], axis=-1)
        np.fill_diagonal(dist, np.inf)
        spacing = float(np.median(dist.min(axis=1)))
        h_nom = float(np.nanmedian(h_meas))
    inputs = selection.SelectionInputs(
        d_rssi=d_rssi,
        h_meas=h,
        positions=log.anchors[order],
        x0=x0,
        range_std=std_c,
        altitude_std=sc.altitude_std,
        spacing=spacing,
        h_true=h_nom,
        mode=sc.channel_mode,
    )
    mask = selection.get(opt.selector)(inputs) & ok_w[:, None]
    chosen = np.zeros((n_w, m), dtype=bool)
    node_std = np.full((n_w, m), np.nan)
    wi = np.broadcast_to(np.arange(n_w)[:, None], order.shape)
    chosen[wi, order] = mask
    node_std[wi, order] = std_c
    return chosen, node_std


def bias_covariance(
    position: NDArray[np.float64],
    covariance: NDArray[np.float64],
    anchors: NDArray[np.float64],
    pairs: NDArray[np.int64],
    weight: NDArray[np.float64],
    bias_std: float,
) -> NDArray[np.float64]:
    r"""The covariance of weighted least-squares fixes whose rows share per-anchor biases.

    A row ``(i, j)`` carries the biases of its two anchors, :math:`b_j - b_i` (each of std
    ``bias_std``, the same for all rows of a window), on top of white noise; its total
    variance is the one the solve weighted it with. With the rows' weights :math:`W`
    (``weight``, 0 for refused rows), their gradients :math:`G` at ``position`` and the
    anchor incidence :math:`B` (+1 at ``j``, -1 at ``i``), the rows' covariance is
    :math:`\Sigma = \sigma^2 I + \sigma_b^2 (B B^T - 2 I)`, and the estimate's is the
    sandwich :math:`C G^T W \Sigma W G C` with :math:`C` = ``covariance``, the solve's
    :math:`(G^T W G)^{-1}` (which holds the altimeter's term as well):

    .. math:: C + \sigma_b^2 C \Big(\sum_a m_a m_a^T - 2 \sum_k W_k^2 g_k g_k^T\Big) C,
        \qquad m_a = \sum_k W_k B_{ka} g_k.

    Parameters
    ----------
    position : [W, 3]; covariance : [W, 3, 3]; anchors : [M, 3]
    pairs : [W, K, 2] anchor indices ``(i, j)`` of each row.
    weight : [W, K] the rows' final weights over their variances, 0 where unused. [m^-2]
    bias_std : float [m]

    Returns
    -------
    [W, 3, 3] [m^2]
    """
    if bias_std == 0.0:
        return covariance
    with np.errstate(invalid="ignore", divide="ignore"):
        ui = position[:, None, :] - anchors[pairs[..., 0]]
        uj = position[:, None, :] - anchors[pairs[..., 1]]
        g = uj / np.linalg.norm(uj, axis=-1, keepdims=True)
        g -= ui / np.linalg.norm(ui, axis=-1, keepdims=True)
    # rows without weight (unused, refused) may have no gradient (NaN padding): zero
    wg = np.where(weight[..., None] > 0, weight[..., None] * g, 0.0)
    n_w = position.shape[0]
    m = np.zeros((n_w, anchors.shape[0], 3))
    rows = np.broadcast_to(np.arange(n_w)[:, None], weight.shape)
    np.add.at(m, (rows, pairs[..., 1]), wg)
    np.add.at(m, (rows, pairs[..., 0]), -wg)
    inner = np.einsum("wai,waj->wij", m, m) - 2.0 * np.einsum("wki,wkj->wij", wg, wg)
    return covariance + bias_std**2 * (covariance @ inner @ covariance)


def snapshot_fixes(log: FlightLog, opt: FixOptions = FixOptions()) -> Fixes:
    """Robust windowed fixes of a log (see the module docstring)."""
    from hexloc.solvers import solve_pairs

    # windows centred on the first row's time, so rows stamped at whole epochs never
    # straddle a window edge
    centre, index, counts = window_rows(log.t, opt.window, float(log.t[0]) - opt.window / 2)
    keep = counts > 0
    centre, index, counts = centre[keep], index[keep], counts[keep]
    n_w, k_n = index.shape
    used = index >= 0
    safe = np.where(used, index, 0)
    pairs = np.stack([log.i[safe], log.j[safe]], axis=-1)
    pairs = np.where(used[..., None], pairs, np.array([0, 1]))
    d = np.where(used, log.tdoa[safe], 0.0)
    anchors = np.broadcast_to(log.anchors, (n_w, *log.anchors.shape))
    prior = altimeter_prior(log, centre, opt.window, opt)
    kw: dict[str, object] = {}
    z0 = np.full(n_w, float(np.mean(log.anchors[:, 2])))
    if prior is not None:
        kw = {"altitude": prior[0], "altitude_std": prior[1]}
        z0 = np.where(np.isfinite(prior[0]), prior[0], z0)
    x0 = np.empty((n_w, 3))
    x0[:, :2] = log.anchors[:, :2].mean(axis=0)
    x0[:, 2] = z0
    if log.gnss is not None:
        tg, pg, _ = log.gnss
        k = np.clip(np.searchsorted(tg, centre), 0, len(tg) - 1)
        x0 = np.where((np.abs(tg[k] - centre) <= 1.0)[:, None], pg[k], x0)
    std = np.full((n_w, k_n), opt.tdoa_std)
    err: dict[str, object] = {"pair_std": std}
    if log.rssi is not None and opt.selector is not None:
        h = kw.get("altitude", x0[:, 2])
        try:
            chosen, node_std = _select_by_rssi(log, centre, opt, np.asarray(h), x0)
        except ValueError as err:  # the RSSI model's own range (e.g. its heights)
            raise LogError(
                f"{log.folder}: rssi: the RSSI selection ({opt.selector}) cannot use this "
                f"log: {err}; ignore the RSSI with --no-rssi (FixOptions(selector=None))"
            ) from None
        used = used & chosen[np.arange(n_w)[:, None], pairs[..., 0]]
        used &= chosen[np.arange(n_w)[:, None], pairs[..., 1]]
        if opt.weights == "rssi":
            err = {"range_std": np.where(np.isfinite(node_std), node_std, 1.0)}

    def run(start: NDArray[np.float64]):
        return solve_pairs(opt.loss, anchors, pairs, d, x0=start, mask=used, **kw, **err)

    sol = run(x0)
    # second start: the previous window's converged fix (carried forward)
    good = sol.converged
    last = np.where(good, np.arange(n_w), -1)
    last = np.maximum.accumulate(last)
    prev = np.concatenate([[-1], last[:-1]])
    has_prev = prev >= 0
    if has_prev.any():
        start2 = np.where(has_prev[:, None], sol.position[np.maximum(prev, 0)], x0)
        sol2 = run(start2)
        c1 = np.where(sol.converged, sol.cost, np.inf)
        c2 = np.where(sol2.converged & has_prev, sol2.cost, np.inf)
        take = (c2 < c1) | (~sol.converged & sol2.converged & has_prev)
        fields = {}
        for f in sol.__dataclass_fields__:
            a, b = getattr(sol, f), getattr(sol2, f)
            shape = (-1,) + (1,) * (np.ndim(a) - 1)
            fields[f] = np.where(take.reshape(shape), b, a)
        sol = type(sol)(**fields)

    kept = (sol.row_weight >= 0.5) & used
    n_used = kept.sum(axis=1)
    m = log.anchors.shape[0]
    seen = np.zeros((n_w, m), dtype=bool)
    w_idx = np.broadcast_to(np.arange(n_w)[:, None], kept.shape)
    seen[w_idx[kept], pairs[..., 0][kept]] = True
    seen[w_idx[kept], pairs[..., 1][kept]] = True
    n_anchors = seen.sum(axis=1)
    has_alt = np.zeros(n_w, dtype=bool) if prior is None else np.isfinite(prior[0])
    unknowns = np.where(has_alt, 2, 3)  # the altimeter carries the height
    with np.errstate(invalid="ignore"):
        rms = np.sqrt(np.nansum(np.where(kept, sol.residual**2, 0.0), 1) / np.maximum(n_used, 1))
    cov = sol.covariance
    if "pair_std" in err:  # per-anchor RSSI errors already tie the rows of an anchor
        cov = bias_covariance(
            sol.position, cov, log.anchors, pairs, sol.row_weight * used / std**2,
            opt.anchor_bias_std,
        )  # fmt: skip
    var = np.diagonal(cov, axis1=1, axis2=2)
    sd = np.sqrt(np.where(var >= 0, var, np.nan))
    total = np.sqrt(np.nansum(var, axis=1))
    ok = sol.converged.copy()
    ok &= n_anchors >= np.where(has_alt, 3, 4)
    ok &= n_used >= unknowns + 2
    ok &= n_used >= 0.5 * used.sum(axis=1)  # rows the selection left to the solve
    ok &= total <= opt.max_fix_std
    if prior is not None:  # the fix must agree with its height prior
        with np.errstate(invalid="ignore"):
            off = np.abs(sol.position[:, 2] - prior[0]) > ALT_GATE * prior[1]
        ok &= ~(has_alt & off)
    return Fixes(
        t=centre,
        position=sol.position,
        std=sd,
        n_meas=counts.astype(np.int64),
        n_used=n_used.astype(np.int64),
        n_anchors=n_anchors.astype(np.int64),
        residual_rms=np.where(np.isfinite(sol.position[:, 0]), rms, np.nan),
        converged=ok,
        cost=sol.cost,
        row_weight=sol.row_weight,
        residual=sol.residual,
        row_index=index,
        has_altimeter=has_alt,
    )
