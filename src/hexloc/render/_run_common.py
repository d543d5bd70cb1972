"""What the run figures share: one experiment's statistics, labels, colours and panels.

Used by :mod:`hexloc.render.figures_rmse` and :mod:`hexloc.render.figures_dist`, whose
figures :mod:`hexloc.render.figures_run` registers.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import matplotlib.pyplot as plt
import pandas as pd

from hexloc.results import RunResults
from hexloc.selection import SELECTORS


def _shown(sel: str) -> tuple[str, float, str]:
    """(marker, marker size, label) of a selector: its registered presentation."""
    p = SELECTORS.presentation(sel)
    return p.marker, p.size, p.label


_SELECTOR_STYLES = {"alg1": "-", "empirical": "--", "objective": ":", "crlb_greedy": "-."}
_SOLVER_STYLES = ["-", "--", "-.", ":"]


@dataclass
class _FigData:
    """One experiment's results with its statistics computed once."""

    res: RunResults
    stats: pd.DataFrame
    axes: dict[tuple[str, int], dict[str, Any]]


def _data(res: RunResults) -> _FigData:
    st = res.stats()
    # Plain object columns for the text keys: the figures filter these small tables by
    # them hundreds of times, and a comparison of Arrow-backed strings costs several
    # times more (same values, same order).
    text = [c for c in st.columns if pd.api.types.is_string_dtype(st[c])]
    return _FigData(res, st.astype(dict.fromkeys(text, object)), res.axes)


def _curve_label(axes: dict[str, Any], row: Any, exclude: set[str]) -> str:
    parts = []
    for k, v in axes.items():
        if k in exclude:
            continue
        if k == "spacing":
            parts.append(f"R = {v:g} m")
        elif k == "delta_los":
            parts.append(f"ΔLOS = {v:+.1f}")
        elif k == "measurement.model":
            parts.append(str(v))
        else:
            parts.append(f"{k} = {v}")
    if not any(k == "spacing" for k in axes) and "spacing" not in exclude:
        parts.insert(0, f"R = {row.spacing:g} m")
    return ", ".join(parts)


def _colours(labels: list[str]) -> dict[str, Any]:
    cmap = plt.get_cmap("tab10")
    return {lab: cmap(i % 10) for i, lab in enumerate(dict.fromkeys(labels))}


def _pairs(df: pd.DataFrame) -> list[tuple[str, str]]:
    """(solver, weights) pairs present, the paper's (gd, equal) first."""
    pairs = list(dict.fromkeys(zip(df["solver"], df["weights"], strict=True)))
    return sorted(pairs, key=lambda p: p != ("gd", "equal"))


def _panels(n: int, *, rows: int = 1, width: float = 4.6, height: float = 3.6):
    fig, axes = plt.subplots(
        rows, n, figsize=(width * n, height * rows), squeeze=False, sharex="col"
    )
    return fig, axes


def _title_h(h: float) -> str:
    return f"UAV height h = {h:g} m"
