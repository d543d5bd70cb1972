"""The paper's model figures: the path-loss exponent surface and the d2d differences.

Each function writes PNG and PDF into a folder and returns the written paths; nothing here
reads a run directory.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Patch

from hexloc import channel, deployment
from hexloc.render._style import fit, save, styled

__all__ = ["plot_d2d_curves", "plot_eta_surface"]


@styled
def plot_eta_surface(
    out_dir: str | Path,
    *,
    mode: str = "paper",
    d2d_max: float = 1000.0,
    h_range: tuple[float, float] = (20.0, 120.0),
    name: str = "eta_surface",
) -> list[Path]:
    r"""The paper's Fig. "Path loss component :math:`\eta`" over :math:`d_{2D}` and h.

    Area A1 (:math:`d_{2D} \le d_1`, all LOS) is drawn black, area A2 as a coloured
    surface, as in the paper; the legend says which is which. ``name`` is the files'
    stem (``name.png``, ``name.pdf``).
    """
    d = np.linspace(0.0, d2d_max, 126)
    h = np.linspace(*h_range, 61)
    dd, hh = np.meshgrid(d, h)
    eta = channel.path_loss_exponent(dd, hh, mode=mode)
    d1, _ = channel.d1_p1(hh, mode=mode)
    a2 = np.where(dd > d1, eta, np.nan)
    a1 = np.where(dd <= d1, eta, np.nan)
    fig = plt.figure(figsize=(7.0, 5.0))
    ax = fig.add_subplot(projection="3d")
    # Rasterised in the PDF: thousands of vector facets would dominate its writing time.
    surf = ax.plot_surface(
        dd, hh, a2, cmap="viridis", linewidth=0, antialiased=True, rasterized=True
    )
    ax.plot_surface(dd, hh, a1, color="black", linewidth=0, rasterized=True)
    ax.set_xlabel(r"$d_{2D}$ [m]")
    ax.set_ylabel(r"$h$ [m]")
    # Upright: matplotlib turns a z label along the projected axis, which at this view
    # reads mirrored.
    ax.zaxis.set_rotate_label(False)
    ax.set_zlabel(r"$\eta$ [-]", rotation=90)
    ax.set_title(r"Path loss exponent $\eta$ over $d_{2D}$ and $h$, TR 36.777 UMi-AV")
    fig.legend(
        handles=[
            Patch(color="black", label=r"A1: $d_{2D} \leq d_1$ (every link LOS)"),
            Patch(
                color=plt.get_cmap("viridis")(0.6), label=r"A2: $d_{2D} > d_1$, coloured by $\eta$"
            ),
        ],
        loc="lower right",
        bbox_to_anchor=(0.99, 0.01),
        fontsize=8,
    )
    fig.colorbar(surf, ax=ax, shrink=0.6, pad=0.1, label=r"$\eta$ in A2 [-]")
    ax.view_init(elev=25, azim=-130)
    return save(fig, out_dir, name)


@styled
def plot_d2d_curves(
    out_dir: str | Path,
    *,
    spacing: float = 120.0,
    n_draws: int = 5000,
    n_max: int = 20,
    seed: int = 0,
) -> list[Path]:
    r"""The paper's Fig. ":math:`d'_{2D}(N)` and :math:`d''_{2D}(N)` when R = 120 m".

    Means over ``n_draws`` UAV positions (uniform in the R/2 disc), with 95 % confidence
    bands of the mean (normal approximation).
    """
    rng = np.random.default_rng(seed)
    grid = deployment.hex_grid(spacing, deployment.rings_for(4 * (n_max + 1)))
    uav = deployment.draw_uav(rng, n_draws, spacing=spacing, height=0.0)
    d = np.sort(deployment.horizontal_distances(grid, uav), axis=-1)[:, : n_max + 1]
    first, second = deployment.d2d_differences(d)  # backward scheme, d(0) = 0
    first, second = first[:, :n_max], second[:, :n_max]
    n = np.arange(1, n_max + 1)
    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.6))
    for ax, per_draw, label in (
        (axes[0], first, r"$d'_{2D}(N) = d_{2D}(N) - d_{2D}(N-1)$"),
        (axes[1], second, r"$d''_{2D}(N) = d'_{2D}(N+1) - d'_{2D}(N)$"),
    ):
        mean = per_draw.mean(axis=0)
        half = 1.96 * per_draw.std(axis=0, ddof=1) / np.sqrt(per_draw.shape[0])
        ax.plot(n, mean, "o-", ms=3, label=f"mean of {n_draws} draws")
        ax.fill_between(n, mean - half, mean + half, alpha=0.3, label="95 % CI of the mean")
        ax.axhline(0.0, color="0.6", lw=0.8)
        ax.set_xlabel("N (N-th nearest node)")
        ax.set_ylabel("[m]")
        ax.set_title(label, fontsize=10)
        ax.set_xticks(n[::2])
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"Discrete differences of $d_{{2D}}(N)$, hexagonal grid R = {spacing:g} m")
    fit(fig, top=0.6, wspace=0.7)
    return save(fig, out_dir, f"d2d_differences_R{spacing:g}", tight=False)
