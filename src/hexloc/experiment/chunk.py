"""What both pipelines build a chunk from: the deployment, the selectors' masks, the rows'
constant columns.

The snapshot pipeline (:mod:`hexloc.experiment.pipeline`) and the flight pipeline
(:mod:`hexloc.experiment.flight_pipeline`) build a chunk from the same config objects
through these functions: the node layout and the centre of the UAV disc
(:func:`layout`), the nodes of every trial (:func:`draw_nodes`), one mask per selector
and fixed N (:func:`expand_selectors`), and the columns every row of a chunk shares
(:func:`row_constants`).
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np

from hexloc import deployment
from hexloc.config import ScenarioConfig, SelectorConfig
from hexloc.config import row_constants as scenario_row_constants

__all__ = ["draw_nodes", "expand_selectors", "layout", "row_constants"]


@lru_cache(maxsize=16)
def _layout(
    spacing: float, rings: int | None, layout: str | None, n_max: int
) -> tuple[np.ndarray, tuple[float, float]]:
    """Node layout and the centre of the UAV disc: the hex grid's centre node, or for a
    custom layout the node nearest to the layout's horizontal centroid."""
    if layout is not None:
        xy = deployment.as_layout(layout)
        centroid = xy[:, :2].mean(axis=0)
        c = xy[np.argmin(np.hypot(*(xy[:, :2] - centroid).T)), :2]
        return xy, (float(c[0]), float(c[1]))
    k = rings if rings is not None else deployment.default_rings(n_max)
    return deployment.hex_grid(spacing, k), (0.0, 0.0)


def layout(sc: ScenarioConfig) -> tuple[np.ndarray, tuple[float, float]]:
    """The scenario's node layout ``[M, 2]`` or ``[M, 3]`` (the hex grid or the layout
    file) and the centre of the UAV disc. [m]"""
    return _layout(sc.spacing, sc.rings, sc.layout, sc.n_max)


def draw_nodes(sc: ScenarioConfig, n_trials: int, rng: np.random.Generator) -> np.ndarray:
    """The deployment of every trial ``[T, M, 3]``: the layout, with node heights drawn
    per trial unless the layout gives them. [m]"""
    xy, _ = layout(sc)
    if xy.shape[1] == 3:
        return np.broadcast_to(xy, (n_trials, *xy.shape)).copy()
    return deployment.draw_nodes(
        rng, xy, n_trials, height_range=(sc.node_height_min, sc.node_height_max)
    )


def expand_selectors(
    specs: tuple[SelectorConfig, ...],
) -> list[tuple[SelectorConfig, int | None, dict[str, Any]]]:
    """One ``(selector, n_fixed, params)`` per mask: a ``fixed`` selector once per N (its
    ``params`` with that ``n``), every other selector once (``n_fixed`` None)."""
    out: list[tuple[SelectorConfig, int | None, dict[str, Any]]] = []
    for s in specs:
        if s.name == "fixed":
            out += [(s, n, {**s.params, "n": n}) for n in s.fixed_ns]
        else:
            out.append((s, None, s.params))
    return out


def row_constants(experiment: str, point: int, sc: ScenarioConfig) -> dict[str, Any]:
    """The row columns every row of a chunk shares: the experiment, the sweep point and
    the scenario's settings the rows are grouped by
    (:data:`hexloc.config.ROW_SCENARIO_COLUMNS`)."""
    return {"experiment": experiment, "point": point, **scenario_row_constants(sc)}
