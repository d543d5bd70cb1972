r"""The hexagonal lattice of reference nodes and its size in rings.

The paper's reference deployment (sec. "Reference deployment", Eqs. ``eq:Dnaps`` and
``eq:Dnaps2`` in [1]_) puts ground nodes on a hexagonal lattice with nearest-neighbour
spacing ``R``, ``K`` rings around a centre node. :mod:`hexloc.deployment` draws the nodes'
heights and the UAV on it and offers these names too.

References
----------
.. [1] Z. Fang, B. Han, W. Chen, H. D. Schotten, "Lightweight Node Selection in Hexagonal
       Grid Topology for TDoA-Based UAV Localization", sec. "Reference deployment".
"""

from __future__ import annotations

import math
import numbers
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

__all__ = ["default_rings", "hex_grid", "hex_node_count", "rings_for"]


def _check_spacing(spacing: float) -> float:
    try:
        s = float(spacing)
    except (TypeError, ValueError):
        raise ValueError(f"spacing = {spacing!r} must be a positive number [m]") from None
    if not (math.isfinite(s) and s > 0):
        raise ValueError(f"spacing = {spacing!r} must be positive and finite [m]")
    return s


def _check_count(value: object, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ValueError(f"{name} = {value!r} must be an integer")
    v = int(value)
    if v < minimum:
        raise ValueError(f"{name} = {v} must be >= {minimum}")
    return v


def hex_node_count(rings: int) -> int:
    r"""Number of nodes of a hexagonal grid with ``rings`` rings: :math:`1 + 3K(K + 1)`."""
    k = _check_count(rings, "rings", 0)
    return 1 + 3 * k * (k + 1)


def _hex_grid_unit(rings: int) -> tuple[NDArray[np.float64], NDArray[np.intp]]:
    """Unit-spacing hex grid and the ring index of each node."""
    corners = np.stack(
        [np.cos(np.arange(7) * np.pi / 3), np.sin(np.arange(7) * np.pi / 3)], axis=1
    )  # (7, 2): corner 6 == corner 0, closes the walk
    pts = [np.zeros((1, 2))]
    ring = [np.zeros(1, dtype=np.intp)]
    for k in range(1, rings + 1):
        j = np.arange(k)[:, None] / k  # (k, 1): steps along one side
        sides = [k * (corners[i] + j * (corners[i + 1] - corners[i])) for i in range(6)]
        pts.append(np.concatenate(sides, axis=0))
        ring.append(np.full(6 * k, k, dtype=np.intp))
    return np.concatenate(pts, axis=0), np.concatenate(ring)


def hex_grid(spacing: float, rings: int) -> NDArray[np.float64]:
    r"""Horizontal node positions of a hexagonal lattice around a centre node at the origin.

    The lattice has nearest-neighbour spacing :math:`R` and :math:`K` rings, so
    :math:`M = 1 + 3K(K + 1)` nodes. Ring :math:`k` is the hexagon with corners
    :math:`c_i = kR\,(\cos 60^\circ i, \sin 60^\circ i)`, :math:`i = 0..5`, and :math:`k`
    nodes per side.

    Order (deterministic): the centre node first, then ring by ring (``k = 1..K``); within
    ring :math:`k` counter-clockwise from the corner on the positive x axis, side by side,
    node :math:`j = 0..k-1` of side :math:`i` at :math:`c_i + (j/k)(c_{i+1} - c_i)`. Ring
    :math:`k` therefore occupies indices :math:`3k(k-1) + 1 .. 3k(k+1)`, and a rotation
    by 60 degrees maps ring node ``q`` to ring node ``(q + k) mod 6k``.

    Parameters
    ----------
    spacing : float
        Nearest-neighbour distance :math:`R` (the paper's coverage). [m]
    rings : int
        Number of rings :math:`K` around the centre node, ``>= 0``.

    Returns
    -------
    ndarray, [M, 2]
        Node ``x, y``. [m]

    Raises
    ------
    ValueError
        If ``spacing <= 0`` or ``rings`` is negative or not an integer.

    References
    ----------
    .. [1] Fang et al., Eq. ``eq:Dnaps`` (ring :math:`k` holds nodes
           :math:`3k^2 - 3k + 1 < N \le 3k^2 + 3k + 1`).
    """
    s = _check_spacing(spacing)
    k = _check_count(rings, "rings", 0)
    xy, _ = _hex_grid_unit(k)
    return s * xy


def rings_for(n_nodes: int, spacing: float | None = None) -> int:
    r"""Smallest number of rings :math:`K` with :math:`1 + 3K(K + 1) \ge` ``n_nodes``.

    Parameters
    ----------
    n_nodes : int
        Number of nodes the grid must hold, ``>= 1``.
    spacing : float, optional
        Grid spacing. [m] The count is scale-free, so it does not change the answer; it is
        accepted (and validated) so that call sites can pass a scenario's spacing through.

    Returns
    -------
    int
        :math:`K = \lceil (\sqrt{(4n - 1)/3} - 1)/2 \rceil`, computed exactly.

    See Also
    --------
    default_rings : the grid size the experiments use (geometric need plus a margin).
    """
    n = _check_count(n_nodes, "n_nodes", 1)
    if spacing is not None:
        _check_spacing(spacing)
    k = max(0, math.ceil((math.sqrt((4 * n - 1) / 3) - 1) / 2) - 1)
    while hex_node_count(k) < n:  # exact integer fix-up of the float estimate
        k += 1
    return k


@lru_cache(maxsize=64)
def _geometric_rings(n_nearest: int) -> int:
    """Smallest K such that, for every UAV position in the R/2 disc, the ``n_nearest``
    nearest nodes of the infinite lattice (ties included) all lie within ring K.

    Scale-free, so computed at R = 1 on a dense polar grid of UAV positions over the
    30-degree sector that the lattice's symmetry (6-fold rotation and mirror) maps onto
    the whole disc, boundary included.
    """
    big = rings_for(n_nearest) + 3
    xy, ring = _hex_grid_unit(big)
    r = np.linspace(0.0, 0.5, 101)
    a = np.linspace(0.0, np.pi / 6, 61)
    rr, aa = np.meshgrid(r, a, indexing="ij")
    p = np.stack([rr.ravel() * np.cos(aa.ravel()), rr.ravel() * np.sin(aa.ravel())], axis=1)
    d = np.linalg.norm(p[:, None, :] - xy[None, :, :], axis=-1)  # (P, M)
    d_n = np.partition(d, n_nearest - 1, axis=1)[:, n_nearest - 1]
    within = d <= d_n[:, None] + 1e-9
    need = int(np.max(np.where(within, ring[None, :], 0)))
    if need >= big:  # pragma: no cover - the big grid is far larger than needed
        raise RuntimeError("geometric ring search grid too small")
    return need


def default_rings(n_max: int = 20, margin_rings: int = 1) -> int:
    r"""Number of rings the experiments use for at most ``n_max`` selected nodes.

    The deployment needs :math:`K` "large enough that at least :math:`N_m` + a margin of
    nodes surround the UAV". The choice here is geometric: :math:`K_g`, the smallest
    :math:`K` such that for every UAV position in the :math:`R/2` disc the ``n_max``
    geometrically nearest nodes of the infinite lattice all lie inside the grid, plus
    ``margin_rings`` whole rings. The margin matters because selection ranks nodes by RSSI,
    not by distance: a near node in deep NLOS (or with strong shadowing) ranks behind
    farther ones, so the ``n_max`` strongest must still have alternatives beyond the
    ``n_max`` nearest, all around the UAV.

    For ``n_max = 20``: :math:`K_g = 3` (37 nodes), so the default is :math:`K = 4`
    (61 nodes). The result is scale-free (it does not depend on :math:`R`).

    Parameters
    ----------
    n_max : int
        Largest number of nodes a selector may pick (:math:`N_m`, default 20), ``>= 1``.
    margin_rings : int
        Extra rings beyond the geometric need, ``>= 0``.

    Returns
    -------
    int
        :math:`K_g + ` ``margin_rings``.
    """
    n = _check_count(n_max, "n_max", 1)
    m = _check_count(margin_rings, "margin_rings", 0)
    return _geometric_rings(n) + m
