r"""Link budget, shadowing, Rician multipath taps and RSSI ranging.

:func:`draw_links` draws, for every UAV-node link of a batch, the LOS state from the
(modified) LOS probability of TR 36.777 UMi-AV, the path loss of that state, log-normal
shadowing, the RSSI, SNR and E/N0 of the link budget, and an :math:`N_p`-path Rician
channel. :func:`rssi_ranging` is the UAV's inversion of the nominal mean path-loss model
that turns an RSSI into a distance estimate (Algorithm 1's input :math:`d^R_n`).

Shapes: ``T`` trials, ``M`` nodes, ``P`` multipath taps. All draws are batched over
``(T, M)``; randomness enters only through an explicit ``rng: numpy.random.Generator``.

Height convention: the channel's ``h`` is the UAV height above ground (TR 36.777's
:math:`h_{UT}`, the paper's :math:`h`), used for the LOS probability, the path-loss slopes
and the shadow-fading std. The ground nodes' own 0-5 m heights enter only through the
3-D distance :math:`d_{3D} = \sqrt{d_{2D}^2 + (h - z_n)^2}`.

References
----------
.. [1] 3GPP TR 36.777 V15.0.0, Annex B, Tables B-1 to B-3.
.. [2] Z. Fang, B. Han, W. Chen, H. D. Schotten, "Lightweight Node Selection in Hexagonal
       Grid Topology for TDoA-Based UAV Localization", Table "Simulation setup 1" and
       Algorithm 1.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hexloc import channel
from hexloc._link_types import LinkParams, Links
from hexloc._ranging import _D2D_TABLE_MAX, _model_at_heights, _solve_increasing

__all__ = [
    "LinkParams",
    "Links",
    "draw_links",
    "draw_taps",
    "ebno_from_rssi",
    "link_budget",
    "mean_path_loss_model_db",
    "read_rssi",
    "rssi_ranging",
]


def _check_rng(rng: object) -> np.random.Generator:
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    return rng


def _geometry(nodes: ArrayLike, uav: ArrayLike) -> tuple[NDArray, NDArray, NDArray]:
    """Validated (d2d, d3d, h) with d2d, d3d [T, M] and h [T, 1]."""
    nodes = np.asarray(nodes, dtype=float)
    uav = np.asarray(uav, dtype=float)
    if uav.ndim != 2 or uav.shape[1] != 3:
        raise ValueError(f"uav must have shape (T, 3), got {uav.shape}")
    if nodes.ndim == 2:
        nodes = nodes[None]
    if nodes.ndim != 3 or nodes.shape[2] != 3:
        raise ValueError(f"nodes must have shape (T, M, 3) or (M, 3), got {nodes.shape}")
    if nodes.shape[0] not in (1, uav.shape[0]):
        raise ValueError(
            f"nodes has {nodes.shape[0]} trials but uav has {uav.shape[0]}; they must match"
        )
    if not (np.all(np.isfinite(nodes)) and np.all(np.isfinite(uav))):
        raise ValueError("nodes and uav positions must be finite [m]")
    diff = nodes - uav[:, None, :]
    d2d = np.hypot(diff[..., 0], diff[..., 1])
    d3d = np.hypot(d2d, diff[..., 2])
    if np.any(d3d <= 0):
        raise ValueError("a node coincides with the UAV (d3d = 0)")
    return d2d, d3d, uav[:, 2:3]


def draw_taps(
    rng: np.random.Generator, rician_k: ArrayLike, params: LinkParams | None = None
) -> tuple[NDArray, NDArray]:
    """Rician multipath taps for links with factors ``rician_k`` (see :func:`draw_links`).

    Parameters
    ----------
    rng : numpy.random.Generator
    rician_k : array_like, [T, M]
        Linear Rician factors. [-]
    params : LinkParams, optional

    Returns
    -------
    tap_delays : ndarray, [T, M, P]
        [s]
    tap_gains : ndarray of complex, [T, M, P]
    """
    params = LinkParams() if params is None else params
    k = np.asarray(rician_k, dtype=float)
    shape = (*k.shape, params.n_paths)
    p = params.n_paths
    delays = np.zeros(shape)
    gains = np.empty(shape, dtype=np.complex128)
    theta = rng.uniform(0.0, 2.0 * np.pi, size=k.shape)
    gains[..., 0] = np.sqrt(k / (k + 1.0)) * np.exp(1j * theta)
    diffuse = 1.0 / (k + 1.0)  # total diffuse power
    if p == 1:
        # Flat Rician fading: the diffuse part joins the single tap, so E|g|^2 = 1 still.
        w = rng.standard_normal((*k.shape, 2))
        gains[..., 0] += np.sqrt(diffuse / 2) * w.view(np.complex128)[..., 0]
        return delays, gains
    # (0, tau_max]: 1 - U with U in [0, 1) lies in (0, 1].
    delays[..., 1:] = np.sort(params.max_excess_delay * (1.0 - rng.random((*k.shape, p - 1))))
    w = rng.standard_normal((*k.shape, p - 1, 2))
    scale = np.sqrt(diffuse / (2 * (p - 1)))[..., None]
    gains[..., 1:] = scale * w.view(np.complex128)[..., 0]  # (re, im) pairs
    return delays, gains


def draw_links(
    rng: np.random.Generator,
    nodes: ArrayLike,
    uav: ArrayLike,
    params: LinkParams | None = None,
    *,
    delta_los: ArrayLike = 0.0,
    mode: str = "paper",
    taps: bool = True,
) -> Links:
    r"""Draw every UAV-node link of a batch (docs/models/links.md).

    Per link, with :math:`h` the UAV height (see the module docstring):

    .. math::
        \text{LOS} &\sim \text{Bernoulli}\big(\text{clip}(P_{LOS}(d_{2D}, h)
                      + \Delta_{LOS}, 0, 1)\big) \\
        X_\sigma &\sim \mathcal{N}(0, \sigma_{SF}^2(h, \text{state})) \\
        RSSI &= P_t - PL_{\text{state}}(d_{2D}, d_{3D}, h, f_c) - X_\sigma \quad [dBm] \\
        SNR &= RSSI - N_o \quad [dB], \qquad E/N_0 = 10^{SNR/10}\,\beta T_s

    (TR 36.777 Tables B-1 to B-3 [1]_; :func:`hexloc.channel.los_probability`,
    :func:`~hexloc.channel.path_loss_db`, :func:`~hexloc.channel.shadow_fading_std_db`).
    The RSSI is the mean over fast fading, so the taps do not enter it.

    Fast fading (paper Table "Simulation setup 1" [2]_): :math:`K \sim \mathcal{U}(k_{lo},
    k_{hi})` (linear) per link; tap 0 is the specular path at excess delay 0 with gain
    :math:`\sqrt{K/(K+1)}\,e^{j\vartheta}`, :math:`\vartheta \sim \mathcal{U}(0, 2\pi)`;
    taps :math:`1..P-1` are diffuse, at excess delays i.i.d. uniform in
    :math:`(0, \tau_{max}]` sorted ascending, with gains
    :math:`\mathcal{CN}(0, 1/((K+1)(P-1)))`, i.e. the diffuse power :math:`1/(K+1)`
    split equally, so :math:`E\sum_p |g_p|^2 = 1`. With ``n_paths = 1`` the single tap is
    flat Rician fading: the specular term plus :math:`\mathcal{CN}(0, 1/(K+1))`.

    Parameters
    ----------
    rng : numpy.random.Generator
        Random stream.
    nodes : array_like, [T, M, 3] or [M, 3]
        Node positions; a 2-D layout is shared by all trials. [m]
    uav : array_like, [T, 3]
        UAV positions; ``z`` is the height :math:`h` the channel uses. [m]
    params : LinkParams, optional
        Link parameters (default ``LinkParams()``).
    delta_los : float or array_like broadcasting to [T, M]
        LOS-probability modification :math:`\Delta_{LOS}` of the environment. [-]
    mode : {"paper", "3gpp"}
        Channel mode, see :mod:`hexloc.channel`.
    taps : bool
        Draw the multipath taps. Only the ``waveform`` measurement model uses them; the
        experiment engine draws them later, with :func:`draw_taps`, for the candidate
        links alone.

    Returns
    -------
    Links

    Raises
    ------
    ValueError
        For malformed shapes, non-finite positions, a node at the UAV position, and (from
        the channel) UAV heights outside the mode's validity or ``d2d`` beyond 4000 m.

    Notes
    -----
    Draw order (fixes the random stream's use): LOS uniforms, shadowing normals, Rician
    factors, specular phases, diffuse delays, diffuse gains.
    """
    rng = _check_rng(rng)
    params = LinkParams() if params is None else params
    if not isinstance(params, LinkParams):
        raise ValueError(f"params must be a LinkParams, got {type(params).__name__}")
    d2d, d3d, h = _geometry(nodes, uav)
    shape = d2d.shape

    p_los = np.broadcast_to(channel.los_probability(d2d, h, delta_los=delta_los, mode=mode), shape)
    los = rng.random(shape) < p_los
    z = rng.standard_normal(shape) if params.shadowing else None
    return link_budget(rng, d2d, d3d, h, p_los, los, z, params, mode=mode, taps=taps)


def link_budget(
    rng: np.random.Generator,
    d2d: NDArray[np.float64],
    d3d: NDArray[np.float64],
    h: NDArray[np.float64],
    p_los: NDArray[np.float64],
    los: NDArray[np.bool_],
    shadow_normal: NDArray[np.float64] | None,
    params: LinkParams,
    *,
    mode: str = "paper",
    taps: bool = True,
) -> Links:
    r"""The links of a batch whose LOS states and shadowing draws are given.

    The second half of :func:`draw_links`: the path loss of each link's state, the
    shadowing :math:`X_\sigma = \sigma_{SF}(h, \text{state})\,z`, the link budget (RSSI,
    SNR, E/N0) and the fast fading (Rician factors, then the taps). :func:`draw_links`
    draws the states and ``z`` independently per link; a flight
    (:class:`hexloc.flight.channel.LinkProcess`) gives its spatially correlated ones.

    Parameters
    ----------
    rng : numpy.random.Generator
        For the Rician factors and the taps.
    d2d, d3d : ndarray, [T, M]
        Horizontal and 3-D UAV-node distance. [m]
    h : ndarray, [T, 1]
        UAV height. [m]
    p_los : ndarray, [T, M]
        LOS probability the states follow. [-]
    los : ndarray of bool, [T, M]
        Link states.
    shadow_normal : ndarray, [T, M], or None
        Standard-normal shadowing draws; None when ``params.shadowing`` is off. [-]
    params : LinkParams
    mode : {"paper", "3gpp"}
    taps : bool
        Draw the multipath taps.

    Returns
    -------
    Links
    """
    shape = d2d.shape
    pl = channel.path_loss_db(d2d, d3d, h, params.fc, los=los, mode=mode)
    if shadow_normal is not None:
        sigma = channel.shadow_fading_std_db(h, los=los, mode=mode)
        shadow = sigma * shadow_normal
    else:
        shadow = np.zeros(shape)
    rssi = params.tx_power_dbm - pl - shadow
    snr_db = rssi - params.noise_floor_dbm
    ebno = 10.0 ** (snr_db / 10.0) * (params.bandwidth * params.duration)

    lo, hi = params.rician_k_range
    k = rng.uniform(lo, hi, size=shape)
    delays, gains = draw_taps(rng, k, params) if taps else (None, None)
    return Links(
        d2d=d2d,
        d3d=d3d,
        los=los,
        p_los=np.array(p_los),
        path_loss_db=pl,
        shadowing_db=shadow,
        rssi_dbm=rssi,
        snr_db=snr_db,
        ebno=ebno,
        rician_k=k,
        tap_delays=delays,
        tap_gains=gains,
    )


def read_rssi(
    rng: np.random.Generator, rssi_dbm: NDArray[np.float64], error_std_db: float
) -> NDArray[np.float64]:
    """The RSSI the UAV reads: the links' RSSI plus a Gaussian reading error.

    Parameters
    ----------
    rng : numpy.random.Generator
        One ``rssi_dbm.shape`` block of standard normals, drawn only if
        ``error_std_db > 0``.
    rssi_dbm : ndarray, [T, M]
        The links' RSSI. [dBm]
    error_std_db : float
        Std of the reading error (0: exact, nothing drawn). [dB]

    Returns
    -------
    ndarray, [T, M]
        [dBm]
    """
    if error_std_db > 0:
        return rssi_dbm + error_std_db * rng.standard_normal(rssi_dbm.shape)
    return rssi_dbm


def ebno_from_rssi(rssi_dbm: ArrayLike, params: LinkParams) -> NDArray[np.float64]:
    r"""Linear E/N0 of a link from its RSSI, the link budget's own conversion.

    .. math:: E/N_0 = 10^{(P_r - N_o)/10}\,\beta T_s

    Applied to the RSSI the UAV sees, it is the UAV's estimate of each link's E/N0 (the
    input of the ``rssi`` weights).

    Parameters
    ----------
    rssi_dbm : array_like, [...]
        Received power. [dBm]
    params : LinkParams
        Noise floor, bandwidth and signal duration.

    Returns
    -------
    ndarray, [...]
        Linear E/N0. [-]
    """
    snr_db = np.asarray(rssi_dbm, dtype=float) - params.noise_floor_dbm
    # Evaluated left to right: the order the stored rows' numbers are fixed by.
    return 10.0 ** (snr_db / 10.0) * params.bandwidth * params.duration


# ----------------------------------------------------------------------------------------
# RSSI ranging
# ----------------------------------------------------------------------------------------

RANGING_MAX_DISTANCE = 1e5  # upper end of the ranging search [m]
_GRID = 33  # bracketing grid points per height row [-]
_CHUNK = 1 << 23  # elements per chunk of the bracketing compare [-]

EtaFunction = Callable[[ArrayLike, ArrayLike], NDArray[np.float64]]


def mean_path_loss_model_db(
    d3d: ArrayLike,
    h: ArrayLike,
    fc: float = 3.5e9,
    *,
    table: EtaFunction | None = None,
    mode: str = "paper",
) -> NDArray[np.float64]:
    r"""The mean path-loss model the UAV inverts in :func:`rssi_ranging`. [dB]

    .. math::
        \overline{PL}(d_{3D}) = A(d_{2D}, h, f_c) + 10\,\overline{\eta}(d_{2D}, h)
        \log_{10} d_{3D}, \qquad d_{2D} = \sqrt{\max(d_{3D}^2 - h^2, 0)}

    with :math:`\overline{\eta}` from ``table`` (default
    :func:`hexloc.channel.eta_bar_table`) and :math:`A` from
    :func:`hexloc.channel.mean_path_loss_constant_db` (weighted with the nominal
    :math:`P_{LOS}`). Beyond the channel's validity (:math:`d_{2D} > 4000` m) both
    :math:`\overline{\eta}` and :math:`A` are held at their 4000 m values, so the model
    keeps rising with slope :math:`10\overline{\eta}(4000)` per decade. The geometry uses
    ``h`` as given; the table and :math:`A` are consulted at ``h`` clamped into the mode's
    height range (an altimeter reading may lie just outside it).

    Parameters
    ----------
    d3d : array_like, [...]
        3-D distance, ``> 0``. [m]
    h : array_like, [...]
        UAV height, broadcasting against ``d3d``. [m]
    fc : float
        Carrier frequency. [Hz]
    table : callable ``(d2d, h) -> eta``, optional
        :math:`\overline{\eta}` source.
    mode : {"paper", "3gpp"}

    Returns
    -------
    ndarray, [...]
        Mean path loss. [dB]
    """
    d3d = np.asarray(d3d, dtype=float)
    h = np.asarray(h, dtype=float)
    table = channel.eta_bar_table(mode) if table is None else table
    d2d = np.minimum(np.sqrt(np.maximum(d3d**2 - h**2, 0.0)), _D2D_TABLE_MAX)
    h_tab = np.clip(h, *channel.height_range(mode))
    eta = table(d2d, h_tab)
    a = channel.mean_path_loss_constant_db(d2d, h_tab, fc, mode=mode)
    return a + 10.0 * eta * np.log10(d3d)


def rssi_ranging(
    rssi_dbm: ArrayLike,
    h_meas: ArrayLike,
    params: LinkParams | None = None,
    *,
    table: EtaFunction | None = None,
    mode: str = "paper",
    h_tolerance: float = 10.0,
) -> NDArray[np.float64]:
    r"""RSSI-based distance estimates :math:`d^R_n` (Algorithm 1's input, docs/models/links.md).

    The UAV converts each RSSI to a measured path loss :math:`PL_m = P_t - RSSI` and solves

    .. math::
        A(d_{2D}, h_m, f_c) + 10\,\overline{\eta}(d_{2D}, h_m)\log_{10} d_{3D} = PL_m,
        \qquad d_{2D} = \sqrt{\max(d_{3D}^2 - h_m^2, 0)}

    for :math:`d_{3D}` (:func:`mean_path_loss_model_db`). The left side is increasing in
    :math:`d_{3D}` for :math:`d_{3D} \ge 1` m (:math:`P_{LOS}` falls with distance, so
    :math:`\overline\eta` and :math:`A` rise, and :math:`\log_{10} d_{3D} \ge 0`), so the
    root in :math:`[\max(h_m, 1\,\text{m}), 10^5\,\text{m}]` is unique. It is found on
    :math:`u = \ln d_{3D}`, vectorised over all links: links sharing a height reading (a
    row, for ``h_meas`` of shape ``(T,)``) share a 33-point grid of the model over
    :math:`u`, which brackets each root in one grid cell; Chandrupatla's bracketing method
    (inverse quadratic interpolation, bisection as the fallback) then refines it until the
    path-loss residual is at most :math:`10^{-8}` dB or the bracket is narrower than
    :math:`10^{-9}` in :math:`u`. With a model slope of at least
    :math:`10\,\eta/\ln 10 > 9` dB per unit of :math:`u` that is a relative distance
    error below :math:`10^{-9}`, far below the error the :math:`\overline\eta` table
    itself causes (its ~1e-5 error in :math:`\eta` moves the root by ~3e-5 relative).

    Out of range: a path loss below the model's value at :math:`\max(h_m, 1)` m returns
    that lower bound (the node cannot be closer than the UAV's height); one above its value
    at :math:`10^5` m returns :math:`10^5` m. Between 4000 m horizontal (the channel's
    validity) and :math:`10^5` m the model is extrapolated with :math:`\overline\eta` and
    :math:`A` held at 4000 m (the table clips there). Deep-NLOS links thus range far,
    which is what the paper relies on.

    The measured height is an altimeter reading and may be slightly out of the mode's
    height range (:func:`hexloc.channel.height_range`): readings up to ``h_tolerance``
    outside it are clamped into it for the table and :math:`A` look-ups only (the geometry
    :math:`d_{2D} = \sqrt{d_{3D}^2 - h_m^2}` uses the reading itself, as Algorithm 1
    does); beyond that they raise.

    Parameters
    ----------
    rssi_dbm : array_like, [T, M] (or any [..., M])
        Measured RSSI. [dBm]
    h_meas : float or array_like, [T]
        Measured UAV height. A scalar applies to every link; shape ``(T,)`` is applied per
        row (broadcast as ``(T, 1)``) when ``rssi_dbm`` has more than one dimension and
        ``T`` matches its first axis; any other shape must broadcast against ``rssi_dbm``
        under NumPy's rules. [m]
    params : LinkParams, optional
        Provides ``tx_power_dbm`` and ``fc`` (default ``LinkParams()``).
    table : callable ``(d2d, h) -> eta``, optional
        :math:`\overline\eta` source; default :func:`hexloc.channel.eta_bar_table` of the
        mode (what the UAV has on board).
    mode : {"paper", "3gpp"}
    h_tolerance : float
        How far outside the mode's height range a reading may lie and still be clamped. [m]

    Returns
    -------
    ndarray, same shape as ``rssi_dbm`` broadcast against ``h_meas``
        Estimated 3-D distances :math:`d^R`. [m]

    Raises
    ------
    ValueError
        If an RSSI is not finite, or a height reading is not finite or further than
        ``h_tolerance`` outside the mode's range.
    """
    params = LinkParams() if params is None else params
    if not isinstance(params, LinkParams):
        raise ValueError(f"params must be a LinkParams, got {type(params).__name__}")
    rssi = np.asarray(rssi_dbm, dtype=float)
    if not np.all(np.isfinite(rssi)):
        raise ValueError("rssi_dbm must be finite [dBm]")
    h = np.asarray(h_meas, dtype=float)
    if h.ndim == 1 and rssi.ndim > 1 and h.shape[0] == rssi.shape[0]:
        h = h.reshape((h.shape[0],) + (1,) * (rssi.ndim - 1))
    try:
        shape = np.broadcast_shapes(rssi.shape, h.shape)
    except ValueError:
        raise ValueError(
            f"h_meas of shape {np.shape(h_meas)} does not broadcast against rssi_dbm "
            f"of shape {rssi.shape}"
        ) from None
    if not (isinstance(h_tolerance, int | float) and h_tolerance >= 0):
        raise ValueError(f"h_tolerance = {h_tolerance!r} must be a non-negative number [m]")
    lo, hi = channel.height_range(mode)
    bad = ~((h >= lo - h_tolerance) & (h <= hi + h_tolerance))
    if np.any(bad):
        raise ValueError(
            f"h_meas = {h[bad].flat[0]:g} m is more than {h_tolerance:g} m outside the "
            f"valid range [{lo:g}, {hi:g}] m of mode {mode!r}"
        )
    table = channel.eta_bar_table(mode) if table is None else table
    pl_meas = np.broadcast_to(params.tx_power_dbm - rssi, shape).ravel()

    def model(u: NDArray, hh: NDArray) -> NDArray:
        return mean_path_loss_model_db(np.exp(u), hh, params.fc, table=table, mode=mode)

    # Rows of links that share one height: per row, the model is tabulated on a grid of
    # log-distances between the search bounds; each link's root is bracketed by the grid
    # cell its path loss falls in (or is clipped to a bound), then refined.
    if h.size == 1:
        h_rows = h.reshape(1, 1)
    elif h.ndim == len(shape) and h.shape == (*shape[:-1], 1):
        h_rows = h.reshape(-1, 1)
    else:
        h_rows = np.broadcast_to(h, shape).reshape(-1, 1)
    pl_rows = pl_meas.reshape(h_rows.shape[0], -1)
    n_rows, n_cols = pl_rows.shape
    n_grid = _GRID if n_rows * _GRID <= pl_rows.size else 2
    u_lo = np.log(np.maximum(h_rows, 1.0))
    ug = u_lo + np.linspace(0.0, 1.0, n_grid) * (math.log(RANGING_MAX_DISTANCE) - u_lo)
    fast = type(table) is channel.EtaTable
    if fast:
        # The model at fixed heights: what depends on the height alone is computed once
        # (the same arithmetic as mean_path_loss_model_db, element by element).
        fg, args_g = _model_at_heights(
            np.broadcast_to(h_rows, ug.shape).ravel(), params.fc, table, mode
        )
        plg = fg(ug.ravel(), *args_g).reshape(ug.shape)  # (R, G), increasing along G
    else:
        plg = model(ug, np.broadcast_to(h_rows, ug.shape))
    j = np.empty(pl_rows.shape, dtype=np.intp)  # grid points at or below each path loss
    step = max(1, _CHUNK // (n_cols * n_grid))
    for r0 in range(0, n_rows, step):  # chunks of rows, bounding the (rows, M, G) compare
        sl = slice(r0, r0 + step)
        j[sl] = np.count_nonzero(plg[sl, None, :] <= pl_rows[sl, :, None], axis=-1)
    rows = np.broadcast_to(np.arange(n_rows)[:, None], pl_rows.shape)
    ja = np.clip(j - 1, 0, n_grid - 2)
    a, b = ug[rows, ja], ug[rows, ja + 1]
    fa, fb = plg[rows, ja] - pl_rows, plg[rows, ja + 1] - pl_rows
    h_links = np.broadcast_to(h_rows, pl_rows.shape).ravel()
    if fast:
        f, args = _model_at_heights(h_links, params.fc, table, mode)
    else:
        f, args = model, (h_links,)
    u = _solve_increasing(
        lambda x, pl, *rest: f(x, *rest) - pl,
        a.ravel(),
        b.ravel(),
        fa.ravel(),
        fb.ravel(),
        pl_rows.ravel(),
        *args,
    )
    return np.exp(u).reshape(shape)
