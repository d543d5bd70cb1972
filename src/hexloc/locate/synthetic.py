"""A simulated flight written as a measurement log, for examples and tests.

The tag flies a horizontal circle (optionally climbing) inside a room of anchors; range
differences between random ordered anchor pairs arrive at ``rate`` per second with
Gaussian errors of ``tdoa_std`` and, in a share ``outlier_share`` of the rows, an extra
error of 1-5 m of either sign (multipath); optionally each anchor has a slowly varying
bias (``anchor_bias_std``, a Gauss-Markov process of correlation time ``bias_time``) that a
row ``(i, j)`` carries as ``b_j - b_i``, the antenna delays' dependence on direction; a
downward altimeter reads the height above the
floor at ``altimeter_rate``; ``truth.csv`` holds the path at 200 Hz.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["ROOM_ANCHORS", "simulate_log"]

#: Eight anchors around a 6 x 6.5 x 2.5 m room, alternately high and low. [m]
ROOM_ANCHORS = np.array(
    [
        [-2.5, -3.5, 0.3],
        [3.5, -3.5, 2.6],
        [3.5, 3.0, 0.3],
        [-2.5, 3.0, 2.6],
        [0.5, -3.5, 2.6],
        [3.5, 0.0, 0.3],
        [0.5, 3.0, 2.6],
        [-2.5, 0.0, 0.3],
    ]
)


def simulate_log(
    folder: str | Path,
    rng: np.random.Generator,
    *,
    duration: float = 30.0,
    rate: float = 300.0,
    tdoa_std: float = 0.1,
    outlier_share: float = 0.05,
    radius: float = 1.5,
    speed: float = 1.0,
    height: float = 1.2,
    altimeter_rate: float = 25.0,
    altimeter_std: float = 0.01,
    anchors: np.ndarray = ROOM_ANCHORS,
    anchor_bias_std: float = 0.0,
    bias_time: float = 2.0,
) -> Path:
    """Write ``anchors``, ``tdoa``, ``altimeter`` and ``truth`` CSV files into ``folder``.

    Returns the folder."""
    from scipy.signal import lfilter

    if not anchor_bias_std >= 0:
        raise ValueError(f"anchor_bias_std = {anchor_bias_std!r} must be >= 0 [m]")
    if not bias_time > 0:
        raise ValueError(f"bias_time = {bias_time!r} must be > 0 [s]")

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    centre = anchors[:, :2].mean(axis=0)
    omega = speed / radius

    def path(t: np.ndarray) -> np.ndarray:
        return np.stack(
            [
                centre[0] + radius * np.cos(omega * t),
                centre[1] + radius * np.sin(omega * t),
                np.full_like(t, height) + 0.2 * np.sin(0.3 * t),
            ],
            axis=1,
        )

    n = int(duration * rate)
    t = np.sort(rng.uniform(0.0, duration, n))
    m = len(anchors)
    i = rng.integers(0, m, n)
    j = (i + rng.integers(1, m, n)) % m
    p = path(t)
    d = np.linalg.norm(p - anchors[j], axis=1) - np.linalg.norm(p - anchors[i], axis=1)
    d += tdoa_std * rng.normal(size=n)
    bad = rng.random(n) < outlier_share
    d[bad] += rng.choice([-1.0, 1.0], bad.sum()) * rng.uniform(1.0, 5.0, bad.sum())
    ta = np.arange(0.0, duration, 1.0 / altimeter_rate)
    ra = path(ta)[:, 2] + altimeter_std * rng.normal(size=ta.size)
    if anchor_bias_std > 0:  # drawn last: the other draws do not depend on it
        step = min(0.01, bias_time / 10.0)
        grid = np.arange(0.0, duration + step, step)
        phi = np.exp(-step / bias_time)
        w = anchor_bias_std * np.sqrt(1.0 - phi**2) * rng.normal(size=(m, grid.size))
        w[:, 0] = anchor_bias_std * rng.normal(size=m)  # stationary from the start
        b = lfilter([1.0], [1.0, -phi], w, axis=1)  # b_k = phi b_(k-1) + w_k
        k = np.minimum(np.round(t / step).astype(np.int64), grid.size - 1)
        d += b[j, k] - b[i, k]
    fmt_a = ["%d", "%.4f", "%.4f", "%.4f"]
    np.savetxt(folder / "anchors.csv", np.column_stack([np.arange(m), anchors]),
               delimiter=",", header="id,x,y,z", comments="", fmt=fmt_a)  # fmt: skip
    np.savetxt(folder / "tdoa.csv", np.column_stack([t, i, j, d]), delimiter=",",
               header="t,i,j,tdoa", comments="", fmt=["%.6f", "%d", "%d", "%.6f"])  # fmt: skip
    np.savetxt(folder / "altimeter.csv", np.column_stack([ta, ra]), delimiter=",",
               header="t,range", comments="", fmt="%.6f")  # fmt: skip
    tt = np.arange(0.0, duration, 1.0 / 200.0)
    np.savetxt(folder / "truth.csv", np.column_stack([tt, path(tt)]), delimiter=",",
               header="t,x,y,z", comments="", fmt="%.6f")  # fmt: skip
    return folder
