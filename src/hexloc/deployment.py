r"""Reference-node deployment: hexagonal lattice, custom layouts, UAV placement, d2d(N).

The paper's reference deployment (sec. "Reference deployment", Eqs. ``eq:Dnaps`` and
``eq:Dnaps2`` in [1]_) puts ground nodes on a hexagonal lattice with
nearest-neighbour spacing ``R`` (the paper's "coverage"), ``K`` rings around a centre node,
node heights uniform in [0, 5] m, and the UAV horizontally uniform in the disc of radius
``R/2`` around the centre node, so that :math:`\Delta`, the horizontal distance to the
nearest node, lies in :math:`[0, R/2]`.

Arbitrary layouts (an ``(M, 2)`` or ``(M, 3)`` array, or a CSV file of node coordinates)
are accepted wherever a hex grid is: see :func:`as_layout` and :func:`load_layout`. The
lattice itself is built in :mod:`hexloc.lattice`, layouts are read in :mod:`hexloc.layouts`;
this module offers their names.

Beyond the paper, :func:`draw_uav` can move the disc off the centre (by a fraction of the
layout radius :math:`r_K`, :func:`layout_radius`, toward and past the edge, where every
reference lies on one side of the UAV) or draw the UAV uniformly over the whole
deployment area.

Shapes: ``T`` trials, ``M`` nodes. Positions are in metres, ``x, y`` horizontal and ``z``
up. Everything here is a pure function; randomness enters only through an explicit
``rng: numpy.random.Generator``.

References
----------
.. [1] Z. Fang, B. Han, W. Chen, H. D. Schotten, "Lightweight Node Selection in Hexagonal
       Grid Topology for TDoA-Based UAV Localization", sec. "Reference deployment".
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hexloc.lattice import (
    _check_count,
    _check_spacing,
    _geometric_rings,
    default_rings,
    hex_grid,
    hex_node_count,
    rings_for,
)
from hexloc.layouts import as_layout, load_layout

__all__ = [
    "PLACEMENTS",
    "D2DCurves",
    "as_layout",
    "d2d_differences",
    "default_rings",
    "draw_nodes",
    "draw_uav",
    "hex_grid",
    "hex_node_count",
    "horizontal_distances",
    "layout_centre",
    "layout_radius",
    "load_layout",
    "mean_d2d_curves",
    "rings_for",
    "sorted_horizontal_distances",
]

#: UAV placements :func:`draw_uav` knows: the paper's disc (optionally moved off the centre)
#: and the whole deployment area.
PLACEMENTS = ("disc", "area")


# ----------------------------------------------------------------------------------------
# Random draws
# ----------------------------------------------------------------------------------------


def _check_rng(rng: object) -> np.random.Generator:
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    return rng


def draw_nodes(
    rng: np.random.Generator,
    layout_xy: ArrayLike,
    n_trials: int,
    height_range: tuple[float, float] = (0.0, 5.0),
) -> NDArray[np.float64]:
    r"""Node positions for a batch of trials, heights drawn per trial and node.

    .. math:: z_{t,m} \sim \mathcal{U}(z_{lo}, z_{hi})

    (the paper's node heights: uniform in [0, 5] m). The horizontal layout is the same
    in every trial.

    Parameters
    ----------
    rng : numpy.random.Generator
        Random stream.
    layout_xy : array_like, [M, 2] or [M, 3]
        Node ``x, y`` (heights drawn) or ``x, y, z`` (heights given and kept in every
        trial, nothing drawn). Validated by :func:`as_layout`. [m]
    n_trials : int
        Number of trials ``T``, ``>= 1``.
    height_range : (float, float)
        Bounds of the uniform height distribution, ``0 <= lo <= hi``. [m]

    Returns
    -------
    ndarray, [T, M, 3]
        Node positions. [m]
    """
    rng = _check_rng(rng)
    layout = as_layout(layout_xy)
    t = _check_count(n_trials, "n_trials", 1)
    m = layout.shape[0]
    out = np.empty((t, m, 3))
    out[:, :, :2] = layout[None, :, :2]
    if layout.shape[1] == 3:
        out[:, :, 2] = layout[None, :, 2]
        return out
    try:
        lo, hi = (float(v) for v in height_range)
    except (TypeError, ValueError):
        raise ValueError(f"height_range = {height_range!r} must be two numbers [m]") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo <= hi):
        raise ValueError(f"height_range = {height_range!r} must satisfy 0 <= lo <= hi [m]")
    out[:, :, 2] = rng.uniform(lo, hi, size=(t, m))
    return out


def _draw_disc(rng: np.random.Generator, n: int, radius: float) -> NDArray[np.float64]:
    """``n`` points area-uniform in the disc of ``radius`` around the origin, (n, 2)."""
    r = radius * np.sqrt(rng.random(n))
    a = rng.uniform(0.0, 2.0 * np.pi, size=n)
    return np.stack([r * np.cos(a), r * np.sin(a)], axis=1)


def layout_centre(layout: ArrayLike | str | os.PathLike) -> NDArray[np.float64]:
    """Horizontal centre of a layout: the node nearest to its horizontal centroid.

    For a hex grid this is the centre node (the origin); it is the centre of the paper's
    UAV disc and the point the disc moves from under an offset (:func:`draw_uav`). Ties
    go to the first such node in layout order.

    Parameters
    ----------
    layout : array_like, [M, 2] or [M, 3], or str or path-like
        Node coordinates, validated by :func:`as_layout`. [m]

    Returns
    -------
    ndarray, [2]
        ``x, y`` of the centre node. [m]
    """
    xy = as_layout(layout)[:, :2]
    centroid = xy.mean(axis=0)
    return xy[int(np.argmin(np.hypot(*(xy - centroid).T)))].copy()


def layout_radius(layout: ArrayLike | str | os.PathLike) -> float:
    r"""Radius :math:`r_K` of a layout: the largest horizontal node distance from its centroid.

    For a hex grid of :math:`K` rings and spacing :math:`R` this is :math:`KR`, the
    distance of the outer ring's corner nodes (up to rounding of the centroid, ~1e-13 m).
    It is the unit of the UAV offset of :func:`draw_uav`: an offset of 1 puts the disc
    centre on the outer ring (at a corner along a lattice axis), above 1 outside the
    deployment.

    Parameters
    ----------
    layout : array_like, [M, 2] or [M, 3], or str or path-like
        Node coordinates, validated by :func:`as_layout`. [m]

    Returns
    -------
    float
        :math:`r_K`. [m]
    """
    xy = as_layout(layout)[:, :2]
    return float(np.max(np.hypot(*(xy - xy.mean(axis=0)).T)))


@lru_cache(maxsize=32)
def _hull_triangles(xy_bytes: bytes, m: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Triangles ``(n_tri, 3, 2)`` covering the convex hull of ``m`` points and their
    cumulative area share ``(n_tri,)`` (last entry 1)."""
    from scipy.spatial import ConvexHull, Delaunay, QhullError

    xy = np.frombuffer(xy_bytes, dtype=float).reshape(m, 2)
    try:
        hull = xy[ConvexHull(xy).vertices]
        tri = hull[Delaunay(hull).simplices]  # (n_tri, 3, 2)
    except QhullError:
        raise ValueError("placement 'area': the layout's nodes are collinear (no area)") from None
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    cum = np.cumsum(area) / area.sum()
    cum[-1] = 1.0
    return tri, cum


def _draw_in_hull(rng: np.random.Generator, n: int, xy: NDArray[np.float64]) -> NDArray:
    """``n`` points area-uniform in the convex hull of ``xy`` (M, 2), (n, 2).

    One ``(n, 3)`` uniform draw, trial-major: column 0 picks a triangle with probability
    proportional to its area, columns 1-2 a point in it (reflected into the triangle).
    """
    tri, cum = _hull_triangles(np.ascontiguousarray(xy, dtype=float).tobytes(), xy.shape[0])
    u = rng.random((n, 3))
    k = np.minimum(np.searchsorted(cum, u[:, 0], side="right"), len(cum) - 1)
    a, b = u[:, 1], u[:, 2]
    flip = a + b > 1.0
    a, b = np.where(flip, 1.0 - a, a), np.where(flip, 1.0 - b, b)
    t = tri[k]
    return t[:, 0] + a[:, None] * (t[:, 1] - t[:, 0]) + b[:, None] * (t[:, 2] - t[:, 0])


def _check_finite_non_negative(value: object, name: str, unit: str) -> float:
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r} must be a number {unit}") from None
    if not (math.isfinite(v) and v >= 0):
        raise ValueError(f"{name} = {value!r} must be finite and >= 0 {unit}")
    return v


def draw_uav(
    rng: np.random.Generator,
    n_trials: int,
    spacing: float,
    height: ArrayLike,
    *,
    center: tuple[float, float] | None = None,
    placement: str = "disc",
    offset: float = 0.0,
    bearing: float = 0.0,
    layout: ArrayLike | str | os.PathLike | None = None,
    area_scale: float = 1.0,
) -> NDArray[np.float64]:
    r"""UAV positions: in the paper's :math:`R/2` disc, an offset disc, or over the deployment.

    ``placement="disc"`` (the paper's, default): horizontally area-uniform in the disc of
    radius :math:`R/2`,

    .. math:: r = \frac{R}{2}\sqrt{U}, \quad \theta \sim \mathcal{U}(0, 2\pi), \quad
              U \sim \mathcal{U}(0, 1)

    so that :math:`P(r \le \rho) = \rho^2 / (R/2)^2`. Around the centre node of a hex
    grid this keeps :math:`\Delta`, the horizontal distance to the nearest node, in
    :math:`[0, R/2]` (``docs/architecture.md``, deployment). With ``offset`` > 0 the disc
    centre moves from ``center`` by :math:`o\,r_K` along ``bearing``,

    .. math:: \mathbf c' = \mathbf c + o\,r_K\,(\cos\beta, \sin\beta)

    with :math:`r_K` = :func:`layout_radius` (``K R`` for a hex grid of ``K`` rings):
    ``offset = 1`` along a lattice axis (bearing 0, 60, ...) centres the disc on an outer
    corner node, values above 1 move it outside the deployment, where every reference
    lies on one side of the UAV.

    ``placement="area"``: horizontally area-uniform over the convex hull of the layout,
    scaled by ``area_scale`` about ``center`` (by default the centre node) and moved like
    the disc if ``offset`` > 0. The hull is triangulated (``scipy.spatial``) and a
    triangle is drawn with probability proportional to its area, then a point uniformly
    inside it.

    Draws (trial axis first): ``disc`` draws ``T`` uniforms for the radius, then ``T``
    for the angle, exactly as without the placement options (so ``offset = 0`` gives the
    same positions bit for bit); ``area`` draws one ``(T, 3)`` block of uniforms.

    Parameters
    ----------
    rng : numpy.random.Generator
        Random stream.
    n_trials : int
        Number of trials ``T``.
    spacing : float
        Grid spacing :math:`R`; the disc radius is :math:`R/2`. [m]
    height : float or array_like, [T]
        UAV height above ground, finite and ``>= 0``. [m] Not checked against a channel
        mode here; the channel functions do that.
    center : (float, float), optional
        Centre of the paper's disc (the centre node of the grid). [m] Default:
        :func:`layout_centre` of ``layout`` if one is given, else the origin.
    placement : {"disc", "area"}
        Where the UAV is drawn, see above.
    offset : float
        Offset of the placement from ``center`` in units of :math:`r_K`, ``>= 0``; needs
        ``layout`` when non-zero. [-]
    bearing : float
        Direction of the offset, counter-clockwise from the +x lattice axis. [deg]
    layout : array_like, [M, 2] or [M, 3], or str or path-like, optional
        The node layout (for :math:`r_K` and the hull); needed by ``offset`` > 0 and by
        ``placement="area"``. [m]
    area_scale : float
        ``area``: linear scale of the hull about ``center``, ``> 0`` (1: the hull itself,
        above 1: beyond the outer nodes). [-]

    Returns
    -------
    ndarray, [T, 3]
        UAV ``x, y, z``. [m]

    Raises
    ------
    ValueError
        One line naming the argument: a negative or non-finite height, a non-finite
        centre or bearing, a negative offset, a non-positive ``area_scale``, an unknown
        placement, or a missing ``layout``.
    """
    rng = _check_rng(rng)
    t = _check_count(n_trials, "n_trials", 1)
    s = _check_spacing(spacing)
    if placement not in PLACEMENTS:
        raise ValueError(f"placement = {placement!r} is not one of {PLACEMENTS}")
    o = _check_finite_non_negative(offset, "offset", "[r_K]")
    try:
        b = float(bearing)
    except (TypeError, ValueError):
        raise ValueError(f"bearing = {bearing!r} must be a number [deg]") from None
    if not math.isfinite(b):
        raise ValueError(f"bearing = {bearing!r} must be finite [deg]")
    lay = None if layout is None else as_layout(layout)
    if lay is None and (o > 0 or placement == "area"):
        need = "placement 'area'" if placement == "area" else f"offset = {o:g}"
        raise ValueError(f"{need} needs the layout (layout = None)")
    if center is None:
        c = np.zeros(2) if lay is None else layout_centre(lay)
    else:
        c = np.asarray(center, dtype=float)
        if c.shape != (2,) or not np.all(np.isfinite(c)):
            raise ValueError(f"center = {center!r} must be two finite numbers [m]")
    h = np.asarray(height, dtype=float)
    if h.ndim > 1 or (h.ndim == 1 and h.shape[0] != t):
        raise ValueError(f"height must be a scalar or have shape ({t},), got {h.shape}")
    if not np.all(np.isfinite(h)):
        raise ValueError("height must be finite [m]")
    if np.any(h < 0):
        raise ValueError(f"height = {float(np.min(h))!r} must be >= 0 [m]")
    shift = np.zeros(2)
    if o > 0:
        rad = math.radians(b)
        shift = o * layout_radius(lay) * np.array([math.cos(rad), math.sin(rad)])
    out = np.empty((t, 3))
    if placement == "disc":
        out[:, :2] = (c + shift if o > 0 else c) + _draw_disc(rng, t, s / 2)
    else:
        scale = _check_finite_non_negative(area_scale, "area_scale", "[-]")
        if scale == 0:
            raise ValueError(f"area_scale = {area_scale!r} must be > 0 [-]")
        xy = _draw_in_hull(rng, t, lay[:, :2])
        out[:, :2] = c + shift + scale * (xy - c)
    out[:, 2] = h
    return out


# ----------------------------------------------------------------------------------------
# Horizontal distances and d2d(N)
# ----------------------------------------------------------------------------------------


def horizontal_distances(nodes: ArrayLike, uav: ArrayLike) -> NDArray[np.float64]:
    r"""Horizontal UAV-node distances :math:`d_{2D} = \lVert (x, y)_m - (x, y)_{UAV} \rVert`.

    Parameters
    ----------
    nodes : array_like, [T, M, 2|3] or [M, 2|3]
        Node positions (only ``x, y`` are used); a 2-D layout is shared by all trials. [m]
    uav : array_like, [T, 2|3]
        UAV positions (only ``x, y`` are used). [m]

    Returns
    -------
    ndarray, [T, M]
        Horizontal distances, in node order. [m]
    """
    nodes = np.asarray(nodes, dtype=float)
    uav = np.asarray(uav, dtype=float)
    if uav.ndim != 2 or uav.shape[1] not in (2, 3):
        raise ValueError(f"uav must have shape (T, 2) or (T, 3), got {uav.shape}")
    if nodes.ndim == 2:
        nodes = nodes[None]
    if nodes.ndim != 3 or nodes.shape[2] not in (2, 3):
        raise ValueError(f"nodes must have shape (T, M, 2|3) or (M, 2|3), got {nodes.shape}")
    if nodes.shape[0] not in (1, uav.shape[0]):
        raise ValueError(
            f"nodes has {nodes.shape[0]} trials but uav has {uav.shape[0]}; they must match"
        )
    diff = nodes[:, :, :2] - uav[:, None, :2]
    return np.hypot(diff[..., 0], diff[..., 1])


def sorted_horizontal_distances(nodes: ArrayLike, uav: ArrayLike) -> NDArray[np.float64]:
    r""":math:`d_{2D}(N)`, the horizontal distance to the :math:`N`-th nearest node.

    Column ``N - 1`` holds :math:`d_{2D}(N)`, ``N = 1..M``, ascending; column 0 is
    :math:`\Delta` (Eq. ``eq:Dnaps`` in [1]_). For a UAV in the :math:`R/2` disc around the
    centre node of a hex grid, :math:`\Delta` is the distance to the centre node and
    :math:`d_{2D}(N) \in [R - \Delta, R + \Delta]` for :math:`1 < N \le 7`, as the paper
    states. Its interval :math:`[kR - \Delta, kR + \Delta]` for ring :math:`k \ge 2` is
    only approximate: the nodes along a ring's sides are as close as
    :math:`kR\sqrt{3}/2` to the centre node, so rings also interleave in :math:`N`.

    Parameters
    ----------
    nodes, uav
        As :func:`horizontal_distances`.

    Returns
    -------
    ndarray, [T, M]
        Sorted horizontal distances. [m]
    """
    return np.sort(horizontal_distances(nodes, uav), axis=-1)


_SCHEMES = ("backward", "forward")


def d2d_differences(
    d2d_sorted: ArrayLike, *, scheme: str = "backward"
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    r"""Discrete first and second differences of :math:`d_{2D}(N)` along :math:`N`.

    With :math:`d(N)` = ``d2d_sorted[..., N - 1]``, ``N = 1..M``:

    ``scheme="backward"`` (default, the paper's convention: Eq. ``eq:Dnaps2`` in [1]_ has
    :math:`d'_{2D}(1) = \Delta`, i.e. :math:`d(0) = 0`, the UAV's own horizontal position):

    .. math::
        d'(N) &= d(N) - d(N - 1), \quad N = 1..M, \quad d(0) := 0 \\
        d''(N) &= d(N + 1) - 2d(N) + d(N - 1) = d'(N + 1) - d'(N), \quad N = 1..M-1

    ``first`` has length ``M`` (entry ``N - 1`` is :math:`d'(N)`), ``second`` length
    ``M - 1`` (entry ``N - 1`` is :math:`d''(N)`, a central difference).

    ``scheme="forward"``:

    .. math::
        d'(N) &= d(N + 1) - d(N), \quad N = 1..M-1 \\
        d''(N) &= d(N + 1) - 2d(N) + d(N - 1), \quad N = 2..M-1

    ``first`` has length ``M - 1`` (entry ``N - 1`` is :math:`d'(N)`), ``second`` length
    ``M - 2`` (entry ``N - 2`` is :math:`d''(N)`).

    Since :math:`d(N)` is sorted, :math:`d'(N) \ge 0` in both schemes.

    Parameters
    ----------
    d2d_sorted : array_like, [..., M]
        Sorted horizontal distances, e.g. from :func:`sorted_horizontal_distances`. [m]
    scheme : {"backward", "forward"}

    Returns
    -------
    (ndarray, ndarray)
        ``first`` [..., M] or [..., M-1] and ``second`` [..., M-1] or [..., M-2]. [m]
    """
    d = np.asarray(d2d_sorted, dtype=float)
    if scheme not in _SCHEMES:
        raise ValueError(f"scheme = {scheme!r} is not one of {_SCHEMES}")
    if d.ndim < 1 or d.shape[-1] < 3:
        raise ValueError(f"d2d_sorted needs at least 3 entries along its last axis, {d.shape}")
    if scheme == "backward":
        first = np.diff(d, axis=-1, prepend=0.0)
    else:
        first = np.diff(d, axis=-1)
    return first, np.diff(first, axis=-1)


@dataclass(frozen=True)
class D2DCurves:
    r"""Mean :math:`d_{2D}(N)` curves over random UAV positions (paper Fig. ``fig:d2dd``).

    Attributes
    ----------
    n : ndarray, [n_max]
        :math:`N = 1..n_{max}`.
    d2d : ndarray, [n_max]
        Mean :math:`d_{2D}(N)`. [m]
    first : ndarray, [n_max]
        Mean :math:`d'_{2D}(N)` in the chosen scheme (see :func:`d2d_differences`). [m]
    second : ndarray, [n_max]
        Mean :math:`d''_{2D}(N)`; NaN at :math:`N = 1` for the forward scheme, where it is
        undefined. [m]
    spacing : float
        Grid spacing :math:`R`. [m]
    scheme : str
        Difference scheme.
    """

    n: NDArray[np.int_]
    d2d: NDArray[np.float64]
    first: NDArray[np.float64]
    second: NDArray[np.float64]
    spacing: float
    scheme: str


def mean_d2d_curves(
    rng: np.random.Generator,
    spacing: float,
    n_draws: int = 5000,
    n_max: int = 20,
    rings: int | None = None,
    *,
    scheme: str = "backward",
) -> D2DCurves:
    r"""Mean :math:`d_{2D}(N)`, :math:`d'_{2D}(N)`, :math:`d''_{2D}(N)` over UAV draws.

    Reproduces the paper's Fig. "d'_2D(N) and d''_2D(N) when R = 120 m" (5000 draws,
    [1]_): the UAV is drawn with :func:`draw_uav` in the :math:`R/2` disc around the
    centre node of :func:`hex_grid`, the horizontal distances are sorted, differenced with
    :func:`d2d_differences` and averaged over draws, for :math:`N = 1..n_{max}`. Node
    heights do not enter horizontal distances and are not drawn.

    Parameters
    ----------
    rng : numpy.random.Generator
        Random stream.
    spacing : float
        Grid spacing :math:`R`. [m]
    n_draws : int
        Number of UAV positions.
    n_max : int
        Largest :math:`N`.
    rings : int, optional
        Grid rings. Default: the smallest grid in which the :math:`n_{max} + 1` nearest
        nodes of every UAV position are those of the infinite lattice (the differences at
        :math:`N = n_{max}` use :math:`d(n_{max} + 1)`), so the curves are exact lattice
        statistics. A given ``rings`` must hold at least :math:`n_{max} + 1` nodes.
    scheme : {"backward", "forward"}
        See :func:`d2d_differences`.

    Returns
    -------
    D2DCurves
    """
    rng = _check_rng(rng)
    s = _check_spacing(spacing)
    t = _check_count(n_draws, "n_draws", 1)
    n = _check_count(n_max, "n_max", 2)
    k = _geometric_rings(n + 1) if rings is None else _check_count(rings, "rings", 0)
    if hex_node_count(k) < n + 1:
        raise ValueError(f"rings = {k} holds {hex_node_count(k)} nodes; n_max + 1 = {n + 1}")
    if scheme not in _SCHEMES:
        raise ValueError(f"scheme = {scheme!r} is not one of {_SCHEMES}")
    grid = hex_grid(s, k)
    uav = _draw_disc(rng, t, s / 2)
    d = np.sort(horizontal_distances(grid, uav), axis=-1)[:, : n + 1]  # d(1..n+1)
    first, second = d2d_differences(d, scheme=scheme)
    m_first = first.mean(axis=0)[:n]
    m_second = second.mean(axis=0)
    if scheme == "backward":
        m_second = m_second[:n]  # d''(1..n)
    else:
        m_second = np.concatenate([[np.nan], m_second[: n - 1]])  # d''(2..n), none at N=1
    return D2DCurves(
        n=np.arange(1, n + 1),
        d2d=d.mean(axis=0)[:n],
        first=m_first,
        second=m_second,
        spacing=s,
        scheme=scheme,
    )
