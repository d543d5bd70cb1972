r"""Spatially consistent UAV-node links along a flight path.

A snapshot (:func:`hexloc.link.draw_links`) draws every link afresh. Along a path the
large-scale state of a link changes smoothly: :class:`LinkProcess` keeps, per UAV-node
link, two standard-normal Gauss-Markov (first-order autoregressive) processes indexed by
the distance the UAV has moved, and advances them one epoch at a time (memory ``[T, M]``,
flat in the number of epochs):

.. math::
    g_e = \rho_e\, g_{e-1} + \sqrt{1 - \rho_e^2}\; w_e, \qquad
    \rho_e = e^{-\Delta d_e / d_{corr}}, \qquad w_e \sim \mathcal{N}(0, 1)

with :math:`\Delta d_e = \lVert\mathbf{p}_e - \mathbf{p}_{e-1}\rVert` the 3-D distance the
UAV moved between the epochs. Each process is stationary with an :math:`\mathcal{N}(0,1)`
marginal and autocorrelation :math:`e^{-d/d_{corr}}` along the path.

LOS state
    A link is LOS at epoch :math:`e` iff :math:`g^{LOS}_e < \Phi^{-1}(p_e)` with
    :math:`p_e = \mathrm{clip}(P_{LOS}(d_{2D}, h) + \Delta_{LOS}, 0, 1)` at that epoch's
    geometry, so the LOS probability at every epoch is exactly the (modified) snapshot
    probability of :func:`hexloc.channel.los_probability`; :math:`d_{corr} = d_{LOS}`,
    TR 38.901 Sec. 7.6.3.3 [2]_ (UMi: 50 m). This is the Gaussian-copula form of TR
    38.901's spatially correlated uniform variable compared against :math:`P_{LOS}`.
Shadowing
    :math:`X_e = \sigma_{SF}(h, \text{state}_e)\, g^{SF}_e` [dB], one standard-normal
    process per link whatever its state, scaled by the current state's std
    (:func:`hexloc.channel.shadow_fading_std_db`). The step's correlation distance is that
    of the current state, :math:`d_{SF}^{LOS}` or :math:`d_{SF}^{NLOS}`. When a link
    switches state its shadowing keeps its standard-normal value and changes scale
    (e.g. :math:`4.7 \to 8` dB at 20 m), so the marginal at every epoch is the snapshot's
    :math:`\mathcal{N}(0, \sigma^2_{state})` and the dB value stays continuous in the
    normalised sense. Correlation distances: TR 38.901 Table 7.5-6 Part-1 [2]_,
    UMi-Street Canyon, 10 m (LOS) and 13 m (NLOS). TR 36.777 Annex B [1]_ gives UMi-AV
    path loss, LOS probability and shadow-fading std but, in our reading, no separate
    correlation distance for UMi-AV, so its 38.901 base scenario's values are the
    defaults; all three are parameters (:class:`SpatialParams`).
Fast fading
    Rician K, the multipath taps and the measurement noise are drawn independently at
    every epoch: fast fading decorrelates within half a wavelength (about 4 cm at
    3.5 GHz), far less than the UAV moves between epochs.

With all correlation distances 0 every epoch is an independent snapshot draw, and
:meth:`LinkProcess.step` uses the random stream exactly as :func:`hexloc.link.draw_links`
does (LOS uniforms, shadowing normals, Rician factors, taps), so it returns the very same
links for the same generator state; the tests check this.

References
----------
.. [1] 3GPP TR 36.777 V15.0.0, Annex B (UMi-AV channel model).
.. [2] 3GPP TR 38.901 V17.0.0, Table 7.5-6 Part-1 (correlation distances of the large-scale
   parameters) and Sec. 7.6.3.3 (spatially consistent LOS/NLOS state).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hexloc import channel, link
from hexloc._validate import check_fields, limits

__all__ = ["LinkProcess", "SpatialParams", "ar1_coefficient"]

#: Uniforms are clipped into [U_MIN, 1) before the inverse normal CDF (rng.random can
#: return exactly 0, whose quantile is -inf). [-]
_U_MIN = 1e-300


@dataclass(frozen=True)
class SpatialParams:
    """Correlation distances of the spatially consistent link state along a path.

    Attributes
    ----------
    shadowing_los : float
        :math:`d_{SF}` of a LOS link, ``>= 0`` (TR 38.901 UMi: 10 m). [m]
    shadowing_nlos : float
        :math:`d_{SF}` of an NLOS link, ``>= 0`` (TR 38.901 UMi: 13 m). [m]
    los : float
        :math:`d_{LOS}` of the LOS state, ``>= 0`` (TR 38.901 UMi: 50 m). [m]

    0 means independent draws at every epoch.
    """

    shadowing_los: float = field(default=10.0, metadata=limits(ge=0.0, le=1e4, unit="m"))
    shadowing_nlos: float = field(default=13.0, metadata=limits(ge=0.0, le=1e4, unit="m"))
    los: float = field(default=50.0, metadata=limits(ge=0.0, le=1e4, unit="m"))

    def __post_init__(self) -> None:
        check_fields(self)

    @classmethod
    def independent(cls) -> SpatialParams:
        """All correlation distances 0: every epoch an independent snapshot."""
        return cls(0.0, 0.0, 0.0)


def ar1_coefficient(moved: ArrayLike, corr_distance: ArrayLike) -> NDArray[np.float64]:
    r""":math:`\rho = e^{-\Delta d/d_{corr}}`, with :math:`\rho = 0` where :math:`d_{corr} = 0`.

    Parameters
    ----------
    moved : array_like
        Distance moved :math:`\Delta d \ge 0`. [m]
    corr_distance : array_like
        :math:`d_{corr} \ge 0`. [m]
    """
    moved = np.asarray(moved, dtype=float)
    d = np.asarray(corr_distance, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = np.exp(-moved / np.where(d > 0, d, 1.0))
    return np.where(d > 0, rho, 0.0)


class LinkProcess:
    r"""Spatially consistent links of a batch of flights, advanced one epoch at a time.

    Parameters
    ----------
    nodes : array_like, [T, M, 3] or [M, 3]
        Node positions (fixed during the flight). [m]
    params : hexloc.link.LinkParams, optional
    spatial : SpatialParams, optional
        Correlation distances (default: TR 38.901 UMi).
    delta_los : float or array_like broadcasting to [T, M]
        LOS-probability modification :math:`\Delta_{LOS}`. [-]
    mode : {"paper", "3gpp"}
        Channel mode, see :mod:`hexloc.channel`.

    Notes
    -----
    State: the previous UAV position ``[T, 3]`` and the two standard-normal processes
    ``[T, M]``. The first :meth:`step` draws them from their stationary law.
    """

    def __init__(
        self,
        nodes: ArrayLike,
        params: link.LinkParams | None = None,
        *,
        spatial: SpatialParams | None = None,
        delta_los: ArrayLike = 0.0,
        mode: str = "paper",
    ) -> None:
        self.params = link.LinkParams() if params is None else params
        if not isinstance(self.params, link.LinkParams):
            raise ValueError(f"params must be a LinkParams, got {type(self.params).__name__}")
        self.spatial = SpatialParams() if spatial is None else spatial
        if not isinstance(self.spatial, SpatialParams):
            raise ValueError(f"spatial must be a SpatialParams, got {type(self.spatial).__name__}")
        nodes = np.asarray(nodes, dtype=float)
        if nodes.ndim == 2:
            nodes = nodes[None]
        if nodes.ndim != 3 or nodes.shape[2] != 3:
            raise ValueError(f"nodes must have shape (T, M, 3) or (M, 3), got {nodes.shape}")
        self.nodes = nodes
        self.delta_los = delta_los
        self.mode = mode
        self._prev: NDArray[np.float64] | None = None
        self._g_los: NDArray[np.float64] | None = None
        self._g_sf: NDArray[np.float64] | None = None
        self.epoch = 0

    def step(self, rng: np.random.Generator, uav: ArrayLike, *, taps: bool = False) -> link.Links:
        r"""Advance to the next epoch and return its links.

        Parameters
        ----------
        rng : numpy.random.Generator
            Every draw is ``[T, M]`` (trial first).
        uav : array_like, [T, 3]
            UAV positions at this epoch. [m]
        taps : bool
            Draw the multipath taps (only the ``waveform`` measurement model needs them;
            a simulation usually draws them for the candidates alone with
            :func:`hexloc.link.draw_taps`).

        Returns
        -------
        hexloc.link.Links
            ``[T, M]`` arrays as from :func:`hexloc.link.draw_links`.

        Notes
        -----
        Draw order: LOS uniforms, shadowing normals (if shadowing is on), Rician factors,
        then the taps (as :func:`hexloc.link.draw_links`).
        """
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        uav = np.asarray(uav, dtype=float)
        d2d, d3d, h = link._geometry(self.nodes, uav)
        shape = d2d.shape
        p = self.params
        sp = self.spatial
        if self._prev is None:
            moved = np.full((shape[0], 1), np.inf)
        else:
            if self._prev.shape != uav.shape:
                raise ValueError(f"uav has shape {uav.shape}, earlier epochs {self._prev.shape}")
            moved = np.linalg.norm(uav - self._prev, axis=1)[:, None]

        from scipy.special import ndtri  # imported when a flight runs (0.14 s to import)

        p_los = np.broadcast_to(
            channel.los_probability(d2d, h, delta_los=self.delta_los, mode=self.mode), shape
        )
        w = ndtri(np.maximum(rng.random(shape), _U_MIN))
        g = w if self._g_los is None else _ar1(self._g_los, w, ar1_coefficient(moved, sp.los))
        # LOS iff g < Phi^-1(p); for independent epochs (g = w) this is u < p exactly.
        with np.errstate(divide="ignore"):
            los = g < ndtri(p_los)
        z = None
        if p.shadowing:
            n = rng.standard_normal(shape)
            if self._g_sf is None:
                z = n
            else:
                d_sf = np.where(los, sp.shadowing_los, sp.shadowing_nlos)
                z = _ar1(self._g_sf, n, ar1_coefficient(moved, d_sf))
            self._g_sf = z
        self._g_los = g
        self._prev = uav.copy()
        self.epoch += 1
        # The snapshot's link budget and fast fading, with this epoch's states and draws.
        return link.link_budget(rng, d2d, d3d, h, p_los, los, z, p, mode=self.mode, taps=taps)


def _ar1(prev: NDArray, w: NDArray, rho: NDArray) -> NDArray:
    return rho * prev + np.sqrt(1.0 - rho**2) * w
