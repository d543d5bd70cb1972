"""The channel model's inputs: the 3GPP tables (from :mod:`hexloc.data`), the valid
ranges of heights, distances and carrier frequencies, and the checks that refuse a value
outside them in one line. :mod:`hexloc.channel` builds the model on them."""

from __future__ import annotations

import json
from importlib import resources

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["MODES", "height_range"]

MODES = ("paper", "3gpp")
_D2D_MAX = 4000.0  # TR 36.777 Table B-2 validity of the aerial formulas [m]
_FC_RANGE = (0.5e9, 100e9)  # TR 38.901 validity [Hz]


def _load(name: str) -> dict:
    with resources.files("hexloc.data").joinpath(name).open("r", encoding="utf-8") as f:
        return json.load(f)


_AERIAL = _load("tr36777_umi_av.json")
_UMI = _load("tr38901_umi_sc.json")
_B1 = _AERIAL["table_b1_los_probability"]
_B2 = _AERIAL["table_b2_path_loss"]
_B3 = _AERIAL["table_b3_shadow_fading"]
_U_LOSP = _UMI["table_7_4_2_1_los_probability"]
_U_PL = _UMI["table_7_4_1_1_path_loss"]
_AERIAL_MIN_H = float(_AERIAL["height_range_m"][0])  # 22.5 m, the TR 36.777 hand-over


def height_range(mode: str = "paper") -> tuple[float, float]:
    """Valid UAV heights of a mode. [m]"""
    _check_mode(mode)
    return (20.0, 300.0) if mode == "paper" else (float(_UMI["height_range_m"][0]), 300.0)


def _check_mode(mode: str) -> None:
    if mode not in MODES:
        raise ValueError(f"mode = {mode!r} is not one of {MODES}")


def _check_h(h: ArrayLike, mode: str) -> NDArray[np.float64]:
    _check_mode(mode)
    h = np.asarray(h, dtype=float)
    lo, hi = height_range(mode)
    bad = ~((h >= lo) & (h <= hi))  # also catches NaN
    if np.any(bad):
        raise ValueError(
            f"h = {h[bad].flat[0]:g} m is outside the valid range [{lo:g}, {hi:g}] m "
            f"of mode {mode!r}"
        )
    return h


def _check_d2d(d2d: ArrayLike) -> NDArray[np.float64]:
    d2d = np.asarray(d2d, dtype=float)
    bad = ~((d2d >= 0.0) & (d2d <= _D2D_MAX))
    if np.any(bad):
        raise ValueError(
            f"d2d = {d2d[bad].flat[0]:g} m is outside the valid range [0, {_D2D_MAX:g}] m"
        )
    return d2d


def _check_fc(fc: ArrayLike) -> NDArray[np.float64]:
    fc = np.asarray(fc, dtype=float)
    bad = ~((fc >= _FC_RANGE[0]) & (fc <= _FC_RANGE[1]))
    if np.any(bad):
        raise ValueError(
            f"fc = {fc[bad].flat[0]:g} Hz is outside the valid range "
            f"[{_FC_RANGE[0]:g}, {_FC_RANGE[1]:g}] Hz"
        )
    return fc


#: Relative slack of the ``d3d >= d2d`` check (floating-point rounding of a hypotenuse).
_D3D_RTOL = 1e-9


def _check_d3d(d3d: ArrayLike, d2d: NDArray[np.float64]) -> NDArray[np.float64]:
    d3d = np.asarray(d3d, dtype=float)
    bad = ~((d3d > 0) & np.isfinite(d3d))  # also catches NaN
    if np.any(bad):
        raise ValueError(f"d3d = {d3d[bad].flat[0]:g} m must be positive and finite")
    try:
        short = d3d < d2d * (1.0 - _D3D_RTOL)
    except ValueError:
        raise ValueError(
            f"d2d {d2d.shape} and d3d {d3d.shape} do not broadcast against each other"
        ) from None
    if np.any(short):
        i = np.argwhere(short)[0]
        dd = np.broadcast_to(d2d, short.shape)[tuple(i)]
        d3 = np.broadcast_to(d3d, short.shape)[tuple(i)]
        raise ValueError(
            f"d3d = {d3:g} m is shorter than its horizontal distance d2d = {dd:g} m "
            "(d3d >= d2d must hold)"
        )
    return d3d


def _check_los(los: ArrayLike) -> NDArray[np.bool_]:
    """Link state as booleans; numbers must be exactly 0 or 1."""
    arr = np.asarray(los)
    if arr.dtype == bool:
        return arr
    if arr.dtype.kind not in "iuf":
        raise ValueError(f"los must be boolean (True/False or 0/1), got dtype {arr.dtype}")
    bad = ~((arr == 0) | (arr == 1))
    if np.any(bad):
        raise ValueError(f"los = {arr[bad].flat[0].item()!r} must be True/False or 0/1")
    return arr.astype(bool)


def _aerial(h: NDArray[np.float64], mode: str) -> NDArray[np.bool_]:
    """True where the TR 36.777 aerial formulas apply."""
    if mode == "paper":
        return np.ones(h.shape, dtype=bool)
    return h > _AERIAL_MIN_H
