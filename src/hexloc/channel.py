r"""Air-to-ground channel: 3GPP TR 36.777 UMi-AV and TR 38.901 UMi-Street-Canyon.

Everything here is a pure function of arrays that broadcast against each other. Heights
``h`` are the UAV height above ground [m], ``d2d`` the horizontal and ``d3d`` the 3-D
distance between UAV and ground node [m]; carrier frequencies are in hertz.

Two modes select which formulas apply at a given height:

``"paper"``
    The aerial formulas of TR 36.777 (Tables B-1 to B-3) for every height in
    [20, 300] m. The paper extends them below their 22.5 m validity on purpose
    (its constraint C1, h in [20, 120] m); this is the default of every paper experiment.
``"3gpp"``
    Strict TR 36.777: the aerial formulas for 22.5 m < h <= 300 m and TR 38.901
    UMi-Street-Canyon for 1.5 m <= h <= 22.5 m, as TR 36.777 prescribes.

A height outside the chosen mode's range, or a horizontal distance outside
[0, 4000] m, raises :class:`ValueError` naming the value and the valid range.

The coefficients are read from the packaged data files ``data/tr36777_umi_av.json`` and
``data/tr38901_umi_sc.json``, each naming the table it transcribes.

References
----------
.. [1] 3GPP TR 36.777 V15.0.0, "Enhanced LTE support for aerial vehicles", Annex B.
.. [2] 3GPP TR 38.901 V16.1.0, "Study on channel model for frequencies from 0.5 to
       100 GHz", Tables 7.4.1-1 and 7.4.2-1.
.. [3] Z. Fang, B. Han, W. Chen, H. D. Schotten, "Lightweight Node Selection in Hexagonal
       Grid Topology for TDoA-Based UAV Localization", Eqs. (1)-(5).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hexloc._channel_inputs import (
    _AERIAL_MIN_H,
    _B1,
    _B2,
    _B3,
    _D2D_MAX,
    _U_LOSP,
    _U_PL,
    _UMI,
    MODES,
    _aerial,
    _check_d2d,
    _check_d3d,
    _check_fc,
    _check_h,
    _check_los,
    _check_mode,
    height_range,
)
from hexloc.constants import SPEED_OF_LIGHT

__all__ = [
    "MODES",
    "EtaTable",
    "d1_p1",
    "eta_bar_table",
    "height_range",
    "los_probability",
    "mean_path_loss_constant_db",
    "mean_path_loss_db",
    "path_loss_db",
    "path_loss_exponent",
    "path_loss_exponent_derivatives",
    "shadow_fading_std_db",
]


def d1_p1(h: ArrayLike, *, mode: str = "paper") -> tuple[NDArray, NDArray]:
    r"""Parameters :math:`d_1` and :math:`p_1` of the LOS probability. [m]

    .. math::
        d_1 = \max(294.05 \log_{10} h - 432.94,\ 18), \qquad p_1 = 233.98 \log_{10} h - 0.95

    (Eq. 2 in [3]_, TR 36.777 Table B-1). In ``"3gpp"`` mode below 22.5 m the TR 38.901
    UMi values :math:`d_1 = 18`, :math:`p_1 = 36` apply.
    """
    h = _check_h(h, mode)
    lh = np.log10(h)
    d1 = np.maximum(
        _B1["d1"]["log10_h_coefficient"] * lh + _B1["d1"]["constant"], _B1["d1"]["minimum"]
    )
    p1 = _B1["p1"]["log10_h_coefficient"] * lh + _B1["p1"]["constant"]
    aer = _aerial(h, mode)
    d1 = np.where(aer, d1, _U_LOSP["d1"])
    p1 = np.where(aer, p1, _U_LOSP["p1"])
    return d1, p1


def _slopes(h: NDArray[np.float64], mode: str) -> tuple[NDArray, NDArray]:
    """Path-loss slopes over log10(d3d) divided by 10: (NLOS ``a``, LOS ``b``)."""
    lh = np.log10(h)
    a = (
        _B2["nlos"]["log10_d3d"]["constant"] + _B2["nlos"]["log10_d3d"]["log10_h_coefficient"] * lh
    ) / 10
    b = (
        _B2["los"]["log10_d3d"]["constant"] + _B2["los"]["log10_d3d"]["log10_h_coefficient"] * lh
    ) / 10
    aer = _aerial(h, mode)
    a = np.where(aer, a, _U_PL["nlos"]["log10_d3d"] / 10)
    b = np.where(aer, b, _U_PL["los_before_breakpoint"]["log10_d3d"] / 10)
    return a, b


def los_probability(
    d2d: ArrayLike, h: ArrayLike, *, delta_los: ArrayLike = 0.0, mode: str = "paper"
) -> NDArray[np.float64]:
    r"""Line-of-sight probability between a UAV and a ground node, TR 36.777 UMi-AV.

    .. math::
        P_{LOS} = \begin{cases} 1 & d_{2D} \le d_1 \\
        \frac{d_1}{d_{2D}} + e^{-d_{2D}/p_1}\left(1 - \frac{d_1}{d_{2D}}\right) & d_{2D} > d_1
        \end{cases}

    Eq. 1 in [3]_ (TR 36.777 Table B-1). The environment's probability is
    ``clip(P_LOS + delta_los, 0, 1)`` (the paper's LOS modification, Table I).

    Parameters
    ----------
    d2d : array_like, [...]
        Horizontal UAV-node distance. [m]
    h : array_like, [...]
        UAV height; broadcasts against ``d2d``. [m]
    delta_los : array_like
        Additive change of the probability, then clipped to [0, 1]. [-]
    mode : {"paper", "3gpp"}
        See the module docstring.

    Returns
    -------
    ndarray, [...]
        Probability in [0, 1].

    Raises
    ------
    ValueError
        If a height or distance lies outside the mode's validity.
    """
    p = _los_probability_nominal(_check_d2d(d2d), h, mode)
    if np.any(np.asarray(delta_los) != 0):
        p = np.clip(p + np.asarray(delta_los, dtype=float), 0.0, 1.0)
    return p


def _los_probability_nominal(d2d: NDArray, h: ArrayLike, mode: str) -> NDArray:
    """Nominal P_LOS with the height checked but not the distance (tables extend past it)."""
    d1, p1 = d1_p1(h, mode=mode)
    return _los_probability_d1_p1(d2d, d1, p1)


def _los_probability_d1_p1(d2d: NDArray, d1: NDArray, p1: NDArray) -> NDArray:
    """Nominal P_LOS from the height's :func:`d1_p1` (for callers that keep them)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(d2d > d1, d1 / np.where(d2d > 0, d2d, 1.0), 1.0)
        p = ratio + np.exp(-d2d / p1) * (1.0 - ratio)
    return np.where(d2d <= d1, 1.0, p)


def path_loss_exponent(
    d2d: ArrayLike, h: ArrayLike, *, delta_los: ArrayLike = 0.0, mode: str = "paper"
) -> NDArray[np.float64]:
    r"""Averaged path-loss component :math:`\eta` (Eq. 3-4 in [3]_).

    .. math::
        \eta = a(h)\,(1 - P_{LOS}) + b(h)\,P_{LOS}, \quad
        a = 4.32 - 0.76 \log_{10} h, \quad b = 2.225 - 0.05 \log_{10} h

    :math:`a` and :math:`b` are the :math:`\log_{10} d_{3D}` slopes of TR 36.777 Table
    B-2 (NLOS and LOS) divided by 10. In ``"3gpp"`` mode below 22.5 m they are the TR
    38.901 UMi slopes, :math:`a = 3.53`, :math:`b = 2.1`.

    Parameters
    ----------
    d2d : array_like, [...]
        Horizontal distance. [m]
    h : array_like, [...]
        UAV height. [m]
    delta_los : array_like
        LOS-probability modification, see :func:`los_probability`. [-]
    mode : {"paper", "3gpp"}

    Returns
    -------
    ndarray, [...]
        :math:`\eta` [-], between ``b`` (all LOS) and ``a`` (all NLOS).
    """
    p = los_probability(d2d, h, delta_los=delta_los, mode=mode)
    a, b = _slopes(np.asarray(h, dtype=float), mode)
    return a * (1.0 - p) + b * p


def path_loss_exponent_derivatives(
    d2d: ArrayLike, h: ArrayLike, *, mode: str = "paper"
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    r"""First and second derivative of the nominal :math:`\eta` with respect to :math:`d_{2D}`.

    Derived from the definition: with :math:`x = d_{2D}` and
    :math:`E = e^{-x/p_1}`, in area A2 (:math:`x > d_1`)

    .. math::
        \eta' &= (b - a)\left[-\frac{d_1}{x^2} + E\left(\frac{d_1}{x^2}
                 - \frac{1 - d_1/x}{p_1}\right)\right] \\
        \eta'' &= (b - a)\left[\frac{2 d_1}{x^3} + E\left(\frac{1 - d_1/x}{p_1^2}
                 - \frac{2 d_1}{p_1 x^2} - \frac{2 d_1}{x^3}\right)\right]

    and both are 0 in A1 (:math:`x \le d_1`; at :math:`x = d_1` the left derivative).
    Here :math:`b - a = 0.71 \log_{10} h - 2.095`.

    The paper's printed forms (Eqs. 5 and 6 in [3]_) differ: they write the factor as
    :math:`0.71\log_{10}h - 2.07`, give the :math:`d_1/x^2` term inside the bracket of
    :math:`\eta'` a minus sign, and drop the :math:`-2d_1/(p_1 x^2) - 2d_1/x^3` terms of
    :math:`\eta''`. The signs the paper concludes (:math:`\eta' \ge 0`,
    :math:`\eta'' \le 0` for h in [20, 120] m) hold for the true derivatives too, as the
    tests check.

    Returns
    -------
    (ndarray, ndarray), [...]
        :math:`d\eta/dd_{2D}` [1/m] and :math:`d^2\eta/dd_{2D}^2` [1/m^2].
    """
    x = _check_d2d(d2d)
    d1, p1 = d1_p1(h, mode=mode)
    a, b = _slopes(np.asarray(h, dtype=float), mode)
    area2 = x > d1
    xs = np.where(area2, x, 1.0)  # avoid 0-division where the value is not used
    e = np.exp(-xs / p1)
    q = 1.0 - d1 / xs
    dp = -d1 / xs**2 + e * (d1 / xs**2 - q / p1)
    ddp = 2 * d1 / xs**3 + e * (q / p1**2 - 2 * d1 / (p1 * xs**2) - 2 * d1 / xs**3)
    k = b - a
    return np.where(area2, k * dp, 0.0), np.where(area2, k * ddp, 0.0)


def path_loss_db(
    d2d: ArrayLike,
    d3d: ArrayLike,
    h: ArrayLike,
    fc: ArrayLike,
    *,
    los: ArrayLike,
    mode: str = "paper",
) -> NDArray[np.float64]:
    r"""Path loss of a LOS or NLOS link, without shadowing. [dB]

    Aerial (TR 36.777 Table B-2), with :math:`f_c` in GHz:

    .. math::
        PL_{LOS} &= \max\left(FSPL,\ 30.9 + (22.25 - 0.5\log_{10}h)\log_{10}d_{3D}
                    + 20\log_{10}f_c\right) \\
        PL_{NLOS} &= \max\left(PL_{LOS},\ 32.4 + (43.2 - 7.6\log_{10}h)\log_{10}d_{3D}
                    + 20\log_{10}f_c\right) \\
        FSPL &= 32.45 + 20\log_{10}f_c + 20\log_{10}d_{3D}

    TR 38.901 UMi-Street-Canyon (``"3gpp"`` mode below 22.5 m), with the breakpoint
    :math:`d'_{BP} = 4 (h_{BS} - 1)(h - 1) f_c / c` for the nominal UMi base-station
    height :math:`h_{BS} = 10` m (the ground nodes' own 0-5 m heights would put
    :math:`h_{BS} - 1` below zero):

    .. math::
        PL_{LOS} &= 32.4 + 21\log_{10}d_{3D} + 20\log_{10}f_c \quad (d_{2D} \le d'_{BP}) \\
        PL_{LOS} &= 32.4 + 40\log_{10}d_{3D} + 20\log_{10}f_c
                    - 9.5\log_{10}\left(d'^2_{BP} + (h_{BS} - h)^2\right) \\
        PL_{NLOS} &= \max\left(PL_{LOS},\ 22.4 + 35.3\log_{10}d_{3D} + 21.3\log_{10}f_c
                     - 0.3(h - 1.5)\right)

    Parameters
    ----------
    d2d, d3d : array_like, [...]
        Horizontal and 3-D distance. [m]
    h : array_like, [...]
        UAV height. [m]
    fc : array_like
        Carrier frequency. [Hz]
    los : array_like of bool, [...]
        Link state.
    mode : {"paper", "3gpp"}

    Returns
    -------
    ndarray, [...]
        Path loss. [dB]
    """
    d2d = _check_d2d(d2d)
    h = _check_h(h, mode)
    fc = _check_fc(fc)
    d3d = _check_d3d(d3d, d2d)
    los = _check_los(los)
    lf = np.log10(fc / 1e9)
    ld = np.log10(d3d)

    fspl = _B2["free_space"]["constant_db"] + _B2["free_space"]["log10_fc_ghz"] * lf + 20 * ld
    a, b = _slopes(h, "paper")  # aerial slopes / 10
    pl_los_a = np.maximum(
        fspl, _B2["los"]["constant_db"] + 10 * b * ld + _B2["los"]["log10_fc_ghz"] * lf
    )
    pl_nlos_a = np.maximum(
        pl_los_a, _B2["nlos"]["constant_db"] + 10 * a * ld + _B2["nlos"]["log10_fc_ghz"] * lf
    )
    pl_a = np.where(los, pl_los_a, pl_nlos_a)
    if mode == "paper":
        return pl_a

    h_bs = _UMI["bs_height_m"]
    h_e = _UMI["effective_environment_height_m"]
    d_bp = 4 * (h_bs - h_e) * np.maximum(h - h_e, 0.0) * fc / SPEED_OF_LIGHT
    c1, c2, cn = _U_PL["los_before_breakpoint"], _U_PL["los_after_breakpoint"], _U_PL["nlos"]
    pl1 = c1["constant_db"] + c1["log10_d3d"] * ld + c1["log10_fc_ghz"] * lf
    with np.errstate(divide="ignore"):
        pl2 = (
            c2["constant_db"]
            + c2["log10_d3d"] * ld
            + c2["log10_fc_ghz"] * lf
            + c2["log10_bp_term"] * np.log10(d_bp**2 + (h_bs - h) ** 2)
        )
    pl_los_u = np.where(d2d <= d_bp, pl1, pl2)
    pl_nlos_u = np.maximum(
        pl_los_u,
        cn["constant_db"]
        + cn["log10_d3d"] * ld
        + cn["log10_fc_ghz"] * lf
        + cn["h_ut_coefficient"] * (h - cn["h_ut_offset_m"]),
    )
    pl_u = np.where(los, pl_los_u, pl_nlos_u)
    return np.where(_aerial(h, mode), pl_a, pl_u)


def shadow_fading_std_db(
    h: ArrayLike, *, los: ArrayLike, mode: str = "paper"
) -> NDArray[np.float64]:
    r"""Log-normal shadow-fading standard deviation. [dB]

    Aerial (TR 36.777 Table B-3): LOS :math:`\max(5 e^{-0.01 h}, 2)`, NLOS 8.
    TR 38.901 UMi-Street-Canyon (``"3gpp"`` mode below 22.5 m): LOS 4, NLOS 7.82.

    Parameters
    ----------
    h : array_like, [...]
        UAV height. [m]
    los : array_like of bool, [...]
        Link state; broadcasts against ``h``.
    mode : {"paper", "3gpp"}
    """
    h = _check_h(h, mode)
    los = _check_los(los)
    s_los = np.maximum(
        _B3["los"]["scale_db"] * np.exp(-_B3["los"]["height_decay_per_m"] * h),
        _B3["los"]["minimum_db"],
    )
    s_a = np.where(los, s_los, _B3["nlos"]["std_db"])
    sf = _U_PL["shadow_fading_std_db"]
    s_u = np.where(los, sf["los"], sf["nlos"])
    return np.where(_aerial(h, mode), s_a, s_u)


def mean_path_loss_constant_db(
    d2d: ArrayLike, h: ArrayLike, fc: ArrayLike, *, mode: str = "paper"
) -> NDArray[np.float64]:
    r"""Constant term :math:`A(f_c)` of the mean path-loss model, weighted like :math:`\eta`.

    .. math:: A = A_{NLOS}\,(1 - P_{LOS}) + A_{LOS}\,P_{LOS}

    with the nominal :math:`P_{LOS}`. Aerial: :math:`A_{LOS} = 30.9 + 20\log_{10}f_c`,
    :math:`A_{NLOS} = 32.4 + 20\log_{10}f_c` (docs/models/channel.md). TR 38.901 UMi:
    :math:`A_{LOS} = 32.4 + 20\log_{10}f_c`,
    :math:`A_{NLOS} = 22.4 + 21.3\log_{10}f_c - 0.3(h - 1.5)`. [dB]
    """
    h = _check_h(h, mode)
    fc = _check_fc(fc)
    p = los_probability(d2d, h, mode=mode)
    a_los, a_nlos = _constant_terms_db(h, fc, mode)
    return a_nlos * (1.0 - p) + a_los * p


def _constant_terms_db(
    h: NDArray[np.float64], fc: NDArray[np.float64], mode: str
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """:math:`A_{LOS}` and :math:`A_{NLOS}` of :func:`mean_path_loss_constant_db` on
    checked ``h`` and ``fc``. [dB]"""
    lf = np.log10(fc / 1e9)
    a_los = _B2["los"]["constant_db"] + _B2["los"]["log10_fc_ghz"] * lf
    a_nlos = _B2["nlos"]["constant_db"] + _B2["nlos"]["log10_fc_ghz"] * lf
    c1, cn = _U_PL["los_before_breakpoint"], _U_PL["nlos"]
    u_los = c1["constant_db"] + c1["log10_fc_ghz"] * lf
    u_nlos = (
        cn["constant_db"]
        + cn["log10_fc_ghz"] * lf
        + cn["h_ut_coefficient"] * (h - cn["h_ut_offset_m"])
    )
    aer = _aerial(h, mode)
    a_los = np.where(aer, a_los, u_los)
    a_nlos = np.where(aer, a_nlos, u_nlos)
    return a_los, a_nlos


def mean_path_loss_db(
    d2d: ArrayLike, d3d: ArrayLike, h: ArrayLike, fc: ArrayLike, *, mode: str = "paper"
) -> NDArray[np.float64]:
    r"""Mean path-loss model the UAV inverts for RSSI ranging. [dB]

    .. math:: \overline{PL}(d_{3D}) = A(f_c) + 10\,\eta(d_{2D}, h)\log_{10} d_{3D}

    with the nominal :math:`\eta` and :math:`A` of :func:`mean_path_loss_constant_db`.
    The free-space and LOS floors of Table B-2 are not part of this mean model.
    """
    eta = path_loss_exponent(d2d, h, mode=mode)
    return mean_path_loss_constant_db(d2d, h, fc, mode=mode) + 10 * eta * np.log10(d3d)


# ----------------------------------------------------------------------------------------
# The eta_bar(d2d, h) look-up table of Algorithm 1
# ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Segment:
    h_grid: NDArray[np.float64]  # (n_h,) ascending heights [m]
    d1: NDArray[np.float64]  # (n_h,) d1 at each grid height [m]
    values: NDArray[np.float64]  # (n_h, n_u) eta at (h, d1(h) + L expm1(u))


class EtaTable:
    r"""Precomputed :math:`\overline{\eta}(d_{2D}, h)`, interpolated (Algorithm 1's table).

    The table is built from the nominal model (``delta_los = 0``), as the UAV knows only
    that. Its distance axis is :math:`u = \log(1 + \max(d_{2D} - d_1(h), 0)/L)` with
    ``L = 10 m``, uniform in ``u``: the kink of :math:`\eta` at :math:`d_1` lies on a grid
    line and the points crowd where :math:`\eta` bends most. Its height axis is uniform
    in :math:`\log_{10} h` and includes the height at which :math:`d_1` leaves its 18 m
    floor (about 34.2 m), the other kink. Interpolation is linear in ``u`` along the two
    bracketing height rows, then linear in height. Distances above 4000 m are clipped to
    4000 m; heights outside the mode's range raise.

    With the default grid (400 heights x 400 distances per segment) the measured maximum
    absolute error against :func:`path_loss_exponent` over random points in
    d2d in [0, 4000] m and the mode's height range is about 1e-5 in both modes, i.e.
    below 0.001 % of :math:`\eta`; ``tests/test_channel.py`` checks it.

    Parameters
    ----------
    mode : {"paper", "3gpp"}
    n_h, n_u : int
        Grid points per height segment and along the distance axis.
    """

    _L = 10.0

    def __init__(self, mode: str = "paper", *, n_h: int = 400, n_u: int = 400) -> None:
        _check_mode(mode)
        self.mode = mode
        lo, hi = height_range(mode)
        h_kink = 10 ** (
            (_B1["d1"]["minimum"] - _B1["d1"]["constant"]) / _B1["d1"]["log10_h_coefficient"]
        )
        if mode == "paper":
            bounds = [(lo, h_kink), (h_kink, hi)]
        else:
            # Two regimes, kept apart so nothing is interpolated across the hand-over.
            bounds = [
                (lo, _AERIAL_MIN_H),
                (np.nextafter(_AERIAL_MIN_H, np.inf), h_kink),
                (h_kink, hi),
            ]
        self._u_max = np.log1p(_D2D_MAX / self._L)
        self._u = np.linspace(0.0, self._u_max, n_u)
        segments = []
        for s_lo, s_hi in bounds:
            hg = np.logspace(np.log10(s_lo), np.log10(s_hi), n_h)
            hg[0], hg[-1] = s_lo, s_hi
            d1, _ = d1_p1(hg, mode=mode)
            d = d1[:, None] + self._L * np.expm1(self._u)[None, :]
            a, b = _slopes(hg[:, None], mode)
            p = _los_probability_nominal(d, hg[:, None], mode)
            vals = a * (1.0 - p) + b * p
            segments.append(_Segment(hg, d1, vals))
        self._segments = segments
        self._seg_lo = np.array([s.h_grid[0] for s in segments])
        # every segment's values in one flat array, segment k from _seg_start[k]
        self._flat = np.concatenate([s.values.ravel() for s in segments])
        self._seg_start = np.cumsum([0] + [s.values.size for s in segments[:-1]])
        self._flat.flags.writeable = False
        self._segments = [
            _Segment(s.h_grid, s.d1, self._flat[k : k + s.values.size].reshape(s.values.shape))
            for s, k in zip(segments, self._seg_start, strict=True)
        ]

    def __call__(self, d2d: ArrayLike, h: ArrayLike) -> NDArray[np.float64]:
        """Interpolated eta_bar at (d2d, h); arrays broadcast. [-]"""
        d2d = np.asarray(d2d, dtype=float)
        h = _check_h(h, self.mode)
        bad = ~(d2d >= 0)
        if np.any(bad):
            raise ValueError(f"d2d = {d2d[bad].flat[0]:g} m must be non-negative")
        d2d, h = np.broadcast_arrays(np.minimum(d2d, _D2D_MAX), h)
        return self._evaluate(self._prepare(h.ravel()), d2d.ravel()).reshape(d2d.shape)

    def _call_many(self, ds: tuple[ArrayLike, ...], h: ArrayLike) -> list[NDArray[np.float64]]:
        """:meth:`__call__` for several distance arrays at the same heights, with the
        height look-up done once (same values as separate calls). [-]"""
        h = _check_h(h, self.mode)
        ds = tuple(np.asarray(d, dtype=float) for d in ds)
        for d in ds:
            bad = ~(d >= 0)
            if np.any(bad):
                raise ValueError(f"d2d = {d[bad].flat[0]:g} m must be non-negative")
        shape = np.broadcast_shapes(h.shape, *(d.shape for d in ds))
        prep = self._prepare(np.broadcast_to(h, shape).ravel())
        return [
            self._evaluate(prep, np.broadcast_to(np.minimum(d, _D2D_MAX), shape).ravel()).reshape(
                shape
            )
            for d in ds
        ]

    def _prepare(self, h: NDArray[np.float64]) -> tuple[NDArray, ...]:
        """What the interpolation needs of the heights ``h`` ``[n]`` (checked) alone:
        per element the flat indices of the two bracketing height rows, the height weight
        and :math:`d_1(h)`, so that :meth:`_evaluate` can be called for many distances
        at the same heights (a root finder) without redoing it."""
        base = np.empty(h.shape, dtype=np.intp)
        w = np.empty(h.shape)
        seg_idx = np.searchsorted(self._seg_lo, h, side="right") - 1
        n_u = len(self._u)
        for k, seg in enumerate(self._segments):
            sel = seg_idx == k
            if np.any(sel):
                hg, hk = seg.h_grid, h[sel]
                i = np.clip(np.searchsorted(hg, hk, side="right") - 1, 0, len(hg) - 2)
                w[sel] = (hk - hg[i]) / (hg[i + 1] - hg[i])
                base[sel] = self._seg_start[k] + i * n_u
        d1, _ = d1_p1(h, mode=self.mode)
        return base, base + n_u, w, 1 - w, d1

    def _evaluate(self, prep: tuple[NDArray, ...], d: NDArray[np.float64]) -> NDArray[np.float64]:
        """eta_bar at distances ``d`` ``[n]`` (``0 <= d <= 4000`` m) and the heights of
        ``prep`` (:meth:`_prepare`), elementwise. [-]

        Linear in ``u`` along the two bracketing height rows, then linear in height.
        Both rows are read at the query's own offset beyond d1(h), so the A1/A2 kink is
        never interpolated across even where d1 moves quickly with h."""
        base0, base1, w, w1, d1 = prep
        du = self._u[1] - self._u[0]
        n_u = len(self._u)
        u = np.log1p(np.maximum(d - d1, 0.0) / self._L)
        t = np.clip(u / du, 0.0, n_u - 1 - 1e-9)
        k = t.astype(np.intp)
        f = t - k
        f1 = 1 - f
        flat = self._flat
        row0 = flat[base0 + k] * f1 + flat[base0 + k + 1] * f
        row1 = flat[base1 + k] * f1 + flat[base1 + k + 1] * f
        return row0 * w1 + row1 * w


def eta_bar_table(mode: str = "paper") -> EtaTable:
    """The nominal eta_bar table of a mode, built once per process and reused (immutable)."""
    _check_mode(mode)
    return _cached_table(mode)


@lru_cache(maxsize=len(MODES))
def _cached_table(mode: str) -> EtaTable:
    return EtaTable(mode)
