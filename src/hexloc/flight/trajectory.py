r"""UAV trajectories for flight studies, batched over trials.

Every generator returns a :class:`Trajectory` with positions ``[T, E, 3]`` sampled at the
epoch times ``[E]`` of :func:`epoch_times`: ``E = round(rate * duration)`` epochs at
:math:`t_k = k / f`, :math:`k = 0 .. E-1`. Shapes: ``T`` trials, ``E`` epochs.

Motion is piecewise straight at a constant speed along a polyline (the ``line`` kind is a
polyline of one segment). A UAV that reaches the end of its polyline before the end of the
flight hovers there (velocity 0). Heights are constant unless the waypoints carry them,
in which case the height is interpolated along the 3-D path.

Headings are in degrees, counter-clockwise from the +x axis (the hex lattice's first
axis), as the UAV placement's bearing.

Randomness (only where the caller leaves a quantity as ``None``) enters through an
explicit ``rng`` with the trial axis first in every draw, and the number of draws depends
only on the arguments, never on the values drawn.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hexloc._validate import interval, limits

__all__ = [
    "TRAJECTORIES",
    "Trajectory",
    "epoch_times",
    "lawnmower",
    "line",
    "make_trajectory",
    "random_waypoint",
    "waypoints",
]


@dataclass(frozen=True)
class Trajectory:
    """Sampled UAV flights.

    Attributes
    ----------
    times : ndarray, [E]
        Epoch times, starting at 0. [s]
    positions : ndarray, [T, E, 3]
        UAV position at each epoch; ``z`` is the height above ground. [m]
    velocities : ndarray, [T, E, 3]
        Velocity of the segment the UAV is on at each epoch (0 while hovering). [m/s]
    """

    times: NDArray[np.float64]
    positions: NDArray[np.float64]
    velocities: NDArray[np.float64]

    @property
    def n_trials(self) -> int:
        return self.positions.shape[0]

    @property
    def n_epochs(self) -> int:
        return self.positions.shape[1]


#: Fastest UAV a flight may simulate (a racing quadcopter's top speed). [m/s]
MAX_SPEED = 100.0
#: Most lanes of a lawnmower survey (rectangle height / lane_spacing + 1).
MAX_LANES = 10_000

#: Bounds of the generators' parameters, by name: the generators enforce them, and the
#: config layer checks a flight's parameters against the same table before anything runs.
PARAM_LIMITS = {
    "speed": limits(gt=0.0, le=MAX_SPEED, unit="m/s"),
    "speed_range": limits(gt=0.0, le=MAX_SPEED, unit="m/s", pair=True),
    "height": limits(gt=0.0, le=300.0, unit="m"),
    "heading": limits(ge=-360.0, le=360.0, unit="deg", optional=True),
    "lane_spacing": limits(gt=0.0, le=1.0e5, unit="m"),
    "n_points": limits(ge=2, le=MAX_LANES, integer=True),
    "n_legs": limits(ge=1, le=MAX_LANES, integer=True, optional=True),
}


def _positive(name: str, value: object) -> float:
    if isinstance(value, bool):
        raise ValueError(f"{name} = {value!r} must be a positive number")
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r} must be a positive number") from None
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} = {value!r} must be a positive number")
    md = PARAM_LIMITS.get(name)
    if md is not None and "le" in md and v > md["le"]:
        raise ValueError(f"{name} = {v:g} {md['unit']} is outside {interval(md)}")
    return v


def _count(name: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ValueError(f"{name} = {value!r} must be a positive integer")
    return int(value)


def _check_rng(rng: object) -> np.random.Generator:
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    return rng


def _area(area: ArrayLike, name: str = "area") -> NDArray[np.float64]:
    """``(xmin, xmax, ymin, ymax)`` validated. [m]"""
    a = np.asarray(area, dtype=float)
    if a.shape != (4,) or not np.all(np.isfinite(a)) or a[0] >= a[1] or a[2] >= a[3]:
        raise ValueError(
            f"{name} = {area!r} must be (xmin, xmax, ymin, ymax) with xmin < xmax, ymin < ymax"
        )
    return a


def epoch_times(rate: float = 10.0, duration: float = 20.0) -> NDArray[np.float64]:
    """Epoch times :math:`t_k = k/f`, :math:`k = 0..E-1`, :math:`E = \\mathrm{round}(f\\,D)`.

    Parameters
    ----------
    rate : float
        Epoch rate :math:`f`. [Hz]
    duration : float
        Flight duration :math:`D`. [s]

    Returns
    -------
    ndarray, [E]
        [s]
    """
    rate = _positive("rate", rate)
    duration = _positive("duration", duration)
    n = round(rate * duration)
    if n < 1:
        raise ValueError(f"duration = {duration:g} s at rate = {rate:g} Hz gives no epoch")
    return np.arange(n) / rate


def _along_polyline(
    vertices: NDArray[np.float64], seg_speed: NDArray[np.float64], times: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Positions and velocities of UAVs flying polylines, batched.

    Parameters
    ----------
    vertices : ndarray, [T, K, 3]
        Polyline vertices, the first one at ``t = 0``. [m]
    seg_speed : ndarray, [T, K-1]
        Speed on each segment. [m/s]
    times : ndarray, [E]
        [s]

    Returns
    -------
    positions, velocities : ndarray, [T, E, 3]
    """
    seg = np.diff(vertices, axis=1)  # [T, K-1, 3]
    length = np.linalg.norm(seg, axis=2)
    dur = np.where(length > 0, length / seg_speed, 0.0)
    t_end = np.cumsum(dur, axis=1)  # [T, K-1]
    t_start = t_end - dur
    # Segment index of each epoch: the number of segments already finished (ties go on).
    k = np.count_nonzero(t_end[:, None, :] <= times[None, :, None], axis=2)  # [T, E]
    n_seg = seg.shape[1]
    hover = k >= n_seg
    kk = np.minimum(k, n_seg - 1)
    take = np.take_along_axis
    ts = take(t_start, kk, axis=1)
    d = take(dur, kk, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(d > 0, (times[None, :] - ts) / d, 1.0)
    frac = np.where(hover, 1.0, np.clip(frac, 0.0, 1.0))
    p0 = take(vertices, kk[..., None], axis=1)
    sv = take(seg, kk[..., None], axis=1)
    pos = p0 + frac[..., None] * sv
    with np.errstate(divide="ignore", invalid="ignore"):
        vel = np.where((d > 0)[..., None], sv / d[..., None], 0.0)
    vel = np.where(hover[..., None], 0.0, vel)
    return pos, vel


def _heights(n_trials: int, n_vertices: int, height: float) -> NDArray[np.float64]:
    return np.full((n_trials, n_vertices, 1), _positive("height", height))


def line(
    rng: np.random.Generator | None,
    n_trials: int,
    times: ArrayLike,
    *,
    start: ArrayLike | None = None,
    heading: float | None = None,
    speed: float = 10.0,
    height: float = 30.0,
    area: ArrayLike = (-50.0, 50.0, -50.0, 50.0),
) -> Trajectory:
    r"""Straight flights at constant speed and height.

    .. math:: \mathbf{p}(t) = (x_0 + v t \cos\psi,\ y_0 + v t \sin\psi,\ h)

    Parameters
    ----------
    rng : numpy.random.Generator or None
        Needed only if ``start`` or ``heading`` is None.
    n_trials : int
    times : array_like, [E]
        Epoch times, e.g. :func:`epoch_times`. [s]
    start : array_like, [2] or [T, 2], optional
        Start point :math:`(x_0, y_0)`; None draws it uniformly in ``area`` per trial. [m]
    heading : float, optional
        :math:`\psi`, counter-clockwise from +x; None draws it uniformly in
        [0, 360) per trial. [deg]
    speed : float
        :math:`v`. [m/s]
    height : float
        :math:`h`. [m]
    area : (xmin, xmax, ymin, ymax)
        Where random start points are drawn. [m]

    Returns
    -------
    Trajectory

    Notes
    -----
    Draw order: start x, y (``[T, 2]`` uniforms), then the heading (``[T]``).
    """
    n = _count("n_trials", n_trials)
    times = _times(times)
    speed = _positive("speed", speed)
    xy0 = _start_points(rng, n, start, area)
    if heading is None:
        psi = 2.0 * np.pi * _check_rng(rng).random(n)
    else:
        psi = np.full(n, math.radians(float(heading)))
    u = np.stack([np.cos(psi), np.sin(psi), np.zeros(n)], axis=1)  # [T, 3]
    p0 = np.concatenate([xy0, np.full((n, 1), _positive("height", height))], axis=1)
    pos = p0[:, None, :] + speed * times[None, :, None] * u[:, None, :]
    vel = np.broadcast_to(speed * u[:, None, :], pos.shape).copy()
    return Trajectory(times=times, positions=pos, velocities=vel)


def _times(times: ArrayLike) -> NDArray[np.float64]:
    t = np.asarray(times, dtype=float)
    if t.ndim != 1 or t.size < 1 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise ValueError("times must be a non-empty, strictly increasing 1-D array [s]")
    if t[0] < 0:
        raise ValueError(f"times must start at or after 0 s, got {t[0]:g}")
    return t


def _start_points(
    rng: np.random.Generator | None, n: int, start: ArrayLike | None, area: ArrayLike
) -> NDArray[np.float64]:
    if start is None:
        a = _area(area)
        u = _check_rng(rng).random((n, 2))
        return np.stack([a[0] + (a[1] - a[0]) * u[:, 0], a[2] + (a[3] - a[2]) * u[:, 1]], axis=1)
    s = np.asarray(start, dtype=float)
    if s.shape == (2,):
        s = np.broadcast_to(s, (n, 2))
    if s.shape != (n, 2) or not np.all(np.isfinite(s)):
        raise ValueError(f"start must be finite with shape (2,) or ({n}, 2), got {s.shape}")
    return np.array(s)


def waypoints(
    rng: np.random.Generator | None,
    n_trials: int,
    times: ArrayLike,
    *,
    points: ArrayLike | None = None,
    speed: float = 10.0,
    height: float = 30.0,
    n_points: int = 4,
    area: ArrayLike = (-50.0, 50.0, -50.0, 50.0),
) -> Trajectory:
    """Flights through a list of waypoints at constant speed.

    Parameters
    ----------
    rng : numpy.random.Generator or None
        Needed only if ``points`` is None.
    n_trials : int
    times : array_like, [E]
        [s]
    points : array_like, [K, 2], [K, 3], [T, K, 2] or [T, K, 3], optional
        Waypoints, ``K >= 2``, the first one the start. With a third column the height is
        interpolated along the 3-D path; otherwise it is ``height``. None draws ``n_points``
        waypoints uniformly in ``area`` per trial. [m]
    speed : float
        Speed along the path. [m/s]
    height : float
        Height of 2-D waypoints. [m]
    n_points : int
        Number of random waypoints (``points`` None), ``>= 2``.
    area : (xmin, xmax, ymin, ymax)
        Where random waypoints are drawn. [m]

    Returns
    -------
    Trajectory
    """
    n = _count("n_trials", n_trials)
    times = _times(times)
    speed = _positive("speed", speed)
    verts = _waypoint_array(rng, n, points, height, n_points, area)
    pos, vel = _along_polyline(verts, np.full((n, verts.shape[1] - 1), speed), times)
    return Trajectory(times=times, positions=pos, velocities=vel)


def _waypoint_array(
    rng: np.random.Generator | None,
    n: int,
    points: ArrayLike | None,
    height: float,
    n_points: int,
    area: ArrayLike,
) -> NDArray[np.float64]:
    if points is None:
        k = _count("n_points", n_points)
        if k < 2:
            raise ValueError(f"n_points = {k} must be at least 2")
        a = _area(area)
        u = _check_rng(rng).random((n, k, 2))
        xy = np.stack([a[0] + (a[1] - a[0]) * u[..., 0], a[2] + (a[3] - a[2]) * u[..., 1]], -1)
        return np.concatenate([xy, _heights(n, k, height)], axis=2)
    p = np.asarray(points, dtype=float)
    if p.ndim == 2:
        p = np.broadcast_to(p, (n, *p.shape))
    if p.ndim != 3 or p.shape[0] != n or p.shape[2] not in (2, 3) or p.shape[1] < 2:
        raise ValueError(
            f"points must have shape (K, 2|3) or ({n}, K, 2|3) with K >= 2, got {np.shape(points)}"
        )
    if not np.all(np.isfinite(p)):
        raise ValueError("points must be finite [m]")
    if p.shape[2] == 2:
        p = np.concatenate([p, _heights(n, p.shape[1], height)], axis=2)
    elif np.any(p[..., 2] <= 0):
        raise ValueError("waypoint heights must be positive [m]")
    return np.array(p)


def lawnmower(
    rng: np.random.Generator | None,
    n_trials: int,
    times: ArrayLike,
    *,
    rectangle: ArrayLike = (-100.0, 100.0, -100.0, 100.0),
    lane_spacing: float = 20.0,
    speed: float = 10.0,
    height: float = 30.0,
) -> Trajectory:
    """A survey of a rectangle in lanes parallel to x (boustrophedon), the same for every trial.

    Lanes lie at :math:`y = y_{min} + k\\,s` for :math:`k = 0, 1, ..` up to
    :math:`y_{max}`; the UAV starts at :math:`(x_{min}, y_{min})`, flies lane 0 towards
    +x, steps up by :math:`s`, flies back, and so on.

    Parameters
    ----------
    rng : ignored
        Accepted for a uniform signature; the pattern is deterministic.
    n_trials : int
    times : array_like, [E]
        [s]
    rectangle : (xmin, xmax, ymin, ymax)
        [m]
    lane_spacing : float
        :math:`s`. [m]
    speed : float
        [m/s]
    height : float
        [m]

    Returns
    -------
    Trajectory
    """
    del rng
    n = _count("n_trials", n_trials)
    r = _area(rectangle, "rectangle")
    s = _positive("lane_spacing", lane_spacing)
    span = (r[3] - r[2]) / s
    if span + 1 > MAX_LANES:  # bounded before the lanes are listed
        raise ValueError(
            f"lane_spacing = {s:g} m gives {span + 1:.3g} lanes over the rectangle's "
            f"{r[3] - r[2]:g} m, more than {MAX_LANES:,}"
        )
    lanes = math.floor(span + 1e-9) + 1
    verts = []
    for k in range(lanes):
        y = r[2] + k * s
        xs = (r[0], r[1]) if k % 2 == 0 else (r[1], r[0])
        verts += [(xs[0], y), (xs[1], y)]
    return waypoints(None, n, times, points=np.array(verts), speed=speed, height=height)


def random_waypoint(
    rng: np.random.Generator,
    n_trials: int,
    times: ArrayLike,
    *,
    area: ArrayLike = (-100.0, 100.0, -100.0, 100.0),
    speed_range: Sequence[float] = (5.0, 15.0),
    height: float = 30.0,
    n_legs: int | None = None,
) -> Trajectory:
    r"""The random-waypoint mobility model without pauses.

    Each trial starts at a uniform point of ``area`` and flies to a sequence of uniform
    destinations, each leg at a speed drawn uniformly in ``speed_range``.

    The number of legs drawn is fixed by the arguments (not by the values drawn), so that
    draws stay aligned across trial batches: by default
    :math:`\lceil 3\,v_{max} D / \bar\ell\rceil + 8` with :math:`D` the last epoch time
    and :math:`\bar\ell` a lower estimate of the mean leg length (0.5 times the shorter
    side; the mean distance of two uniform points in a square of side :math:`a` is
    :math:`0.52 a`). A trial that still runs out of legs hovers at its last waypoint.

    Parameters
    ----------
    rng : numpy.random.Generator
    n_trials : int
    times : array_like, [E]
        [s]
    area : (xmin, xmax, ymin, ymax)
        [m]
    speed_range : (float, float)
        ``0 < v_min <= v_max``. [m/s]
    height : float
        [m]
    n_legs : int, optional
        Override the number of legs.

    Returns
    -------
    Trajectory

    Notes
    -----
    Draw order: the waypoints (``[T, K+1, 2]`` uniforms), then the leg speeds (``[T, K]``).
    """
    rng = _check_rng(rng)
    n = _count("n_trials", n_trials)
    times = _times(times)
    a = _area(area)
    try:
        lo, hi = (float(v) for v in speed_range)
    except (TypeError, ValueError):
        raise ValueError(f"speed_range = {speed_range!r} must be two numbers [m/s]") from None
    if not (math.isfinite(hi) and 0 < lo <= hi):
        raise ValueError(f"speed_range = {speed_range!r} must satisfy 0 < min <= max [m/s]")
    if n_legs is None:
        mean_leg = 0.5 * min(a[1] - a[0], a[3] - a[2])
        k = math.ceil(3.0 * hi * times[-1] / mean_leg) + 8
    else:
        k = _count("n_legs", n_legs)
    verts = _waypoint_array(rng, n, None, height, k + 1, a)
    speeds = lo + (hi - lo) * rng.random((n, k))
    pos, vel = _along_polyline(verts, speeds, times)
    return Trajectory(times=times, positions=pos, velocities=vel)


#: Trajectory kind -> generator ``f(rng, n_trials, times, **options) -> Trajectory``.
TRAJECTORIES = {
    "line": line,
    "waypoints": waypoints,
    "lawnmower": lawnmower,
    "random_waypoint": random_waypoint,
}


def make_trajectory(
    kind: str,
    rng: np.random.Generator | None,
    n_trials: int,
    *,
    rate: float = 10.0,
    duration: float = 20.0,
    **options: object,
) -> Trajectory:
    """Build a trajectory by kind name, sampled at :func:`epoch_times` ``(rate, duration)``.

    Parameters
    ----------
    kind : {"line", "waypoints", "lawnmower", "random_waypoint"}
    rng : numpy.random.Generator or None
    n_trials : int
    rate : float
        [Hz]
    duration : float
        [s]
    **options
        The generator's keyword arguments.
    """
    try:
        func = TRAJECTORIES[kind]
    except KeyError:
        raise ValueError(f"trajectory = {kind!r} is not one of {sorted(TRAJECTORIES)}") from None
    return func(rng, n_trials, epoch_times(rate, duration), **options)  # type: ignore[operator]
