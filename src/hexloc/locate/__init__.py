"""Localizing from a recorded (or simulated) measurement log.

``hexloc.locate(folder)`` (or :func:`locate`) reads a flight's log (:mod:`hexloc.locate.log`),
computes robust windowed snapshot fixes (:mod:`hexloc.locate.fixes`), tracks through the
stream of measurements with the asynchronous filter (:mod:`hexloc.flight.stream`), smooths
the track offline and, where the log holds reference positions, evaluates both
(:mod:`hexloc.locate.evaluate`). :func:`write` stores the result: ``fixes.parquet``,
``track.parquet`` and, with truth, ``summary.json``, ``report.md`` and figures.

The estimators never see ``truth``: :func:`locate` strips it before anything is computed.
"""

from __future__ import annotations

import dataclasses
import sys
import types
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hexloc._validate import check_fields, limits
from hexloc.flight.stream import StreamParams
from hexloc.locate.fixes import MAX_INIT_WINDOW, Fixes, FixOptions, snapshot_fixes
from hexloc.locate.log import FlightLog, LogError, read_log

__all__ = [
    "FixOptions",
    "Fixes",
    "FlightLog",
    "LocateResult",
    "LogError",
    "TrackOptions",
    "locate",
    "read_log",
    "write",
]


def _filter_field(name: str) -> Any:
    """A field of :class:`hexloc.flight.stream.StreamParams` (its default and limits)."""
    f = next(f for f in dataclasses.fields(StreamParams) if f.name == name)
    return field(default=f.default, metadata=f.metadata)


@dataclass(frozen=True)
class TrackOptions:
    """Settings of the track (see :class:`hexloc.flight.stream.StreamParams` for the
    filter's own).

    Attributes
    ----------
    enabled : bool
        Track at all.
    smooth : bool
        Report the smoothed (offline, forward-backward) track; ``False`` the causal one.
    accel_psd, manoeuvre_psd, gate_probability, recover_time, bias_time, huber_k : float
        The filter's cruise and manoeuvre white-acceleration PSDs [m^2/s^3], gate
        probability [-], lock-out recovery time [s], the anchor biases' correlation time
        [s] (their std is :attr:`FixOptions.anchor_bias_std`) and Huber's constant of its
        update [-]: the filter's own fields, with their defaults and ranges.
    estimate_biases : bool
        Estimate the anchors' biases instead of considering them (the filter's field).
    """

    enabled: bool = field(default=True, metadata=limits(boolean=True))
    smooth: bool = field(default=True, metadata=limits(boolean=True))
    accel_psd: float = _filter_field("accel_psd")
    manoeuvre_psd: float = _filter_field("manoeuvre_psd")
    gate_probability: float = _filter_field("gate_probability")
    recover_time: float = _filter_field("recover_time")
    bias_time: float = _filter_field("bias_time")
    huber_k: float = _filter_field("huber_k")
    estimate_biases: bool = _filter_field("estimate_biases")

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True)
class LocateResult:
    """What :func:`locate` returns.

    Attributes
    ----------
    log : FlightLog
        The log as read (truth included, if it had one).
    fixes : Fixes
    track : dict of arrays or None
        ``t`` [N], ``position`` [N, 3], ``velocity`` [N, 3], ``std`` [N, 3] and the causal
        ``filtered`` position [N, 3]; ``resets``, ``accepted_share``; ``start_window``,
        the window of the fixes the track started and restarts from [s] (wider than the
        fixes' own where fewer than half of those are good).
    summary : dict or None
        The evaluation against the truth (see :func:`hexloc.locate.evaluate.evaluate`).
    options : dict
    """

    log: FlightLog
    fixes: Fixes
    track: dict | None
    summary: dict | None
    options: dict = field(default_factory=dict)


def _events(log: FlightLog, outputs: np.ndarray, fix_opt: FixOptions):
    """The time-sorted event stream of a log (TDoA rows, altimeter readings, outputs at
    the times ``outputs``)."""
    from hexloc.flight.stream import EVENT_ALTITUDE, EVENT_OUTPUT, EVENT_TDOA

    parts_t = [log.t, outputs]
    parts_k = [np.full(log.t.size, EVENT_TDOA), np.full(outputs.size, EVENT_OUTPUT)]
    parts_i = [log.i, np.zeros(outputs.size, dtype=np.int64)]
    parts_j = [log.j, np.zeros(outputs.size, dtype=np.int64)]
    parts_v = [log.tdoa, np.zeros(outputs.size)]
    # the filter carries the anchors' biases as states: a row's own error is the rest
    parts_s = [np.full(log.t.size, fix_opt.white_std), np.ones(outputs.size)]
    if log.altimeter is not None and fix_opt.use_altimeter:
        ta, ra = log.altimeter
        th2 = np.deg2rad(fix_opt.altimeter_tilt) ** 2
        parts_t.append(ta)
        parts_k.append(np.full(ta.size, EVENT_ALTITUDE))
        parts_i.append(np.zeros(ta.size, dtype=np.int64))
        parts_j.append(np.zeros(ta.size, dtype=np.int64))
        parts_v.append(fix_opt.floor_z + fix_opt.altimeter_bias + ra * (1 - th2 / 2))
        parts_s.append(np.hypot(fix_opt.altimeter_std, ra * th2 / 2))
    t = np.concatenate(parts_t)
    # outputs after the measurements of the same instant
    kind = np.concatenate(parts_k)
    order = np.lexsort((kind == EVENT_OUTPUT, t))
    cat = [np.concatenate(p)[order] for p in (parts_i, parts_j, parts_v, parts_s)]
    return kind[order], t[order], *cat


#: The track starts and restarts from fixes of a window at which at least this share of
#: the windows give a good fix (a filter far from every fix has no way back). [-]
START_SHARE = 0.5


def _start_fixes(log: FlightLog, fixes: Fixes, fix_opt: FixOptions) -> tuple[Fixes, float]:
    """The fixes a track starts and restarts from, and their window [s].

    These are ``fixes`` when at least :data:`START_SHARE` of them are good. In a log too
    sparse for that (windows holding about as many rows as a fix needs, or fewer), the
    window is doubled until that share of its fixes is good, up to
    :data:`hexloc.locate.fixes.MAX_INIT_WINDOW` (failing that, the shortest window with
    any good fix is used). Such a fix is averaged over the vehicle's motion in its
    window, so its std is widened by the distance covered at the filter's initial
    velocity std in half a window. Without a good fix at any width the fixes are returned
    as they are (and no track is made)."""
    if fixes.converged.mean() >= START_SHARE:
        return fixes, fix_opt.window
    some = (fixes, fix_opt.window) if fixes.converged.any() else None
    w = fix_opt.window
    while w < MAX_INIT_WINDOW:
        w = min(2.0 * w, MAX_INIT_WINDOW)
        wide = snapshot_fixes(log, dataclasses.replace(fix_opt, window=w))
        if wide.converged.mean() >= START_SHARE:
            return wide, w
        if some is None and wide.converged.any():
            some = (wide, w)
    return some if some is not None else (fixes, fix_opt.window)


def _track(log: FlightLog, fixes: Fixes, fix_opt: FixOptions, opt: TrackOptions) -> dict | None:
    from hexloc.flight.stream import EVENT_TDOA, track

    params = StreamParams(
        accel_psd=opt.accel_psd,
        manoeuvre_psd=opt.manoeuvre_psd,
        gate_probability=opt.gate_probability,
        recover_time=opt.recover_time,
        bias_time=opt.bias_time,
        huber_k=opt.huber_k,
        estimate_biases=opt.estimate_biases,
    )
    init, init_window = _start_fixes(log, fixes, fix_opt)
    good = np.flatnonzero(init.converged)
    if good.size == 0:
        return None
    first = good[0]
    wide = init_window > fix_opt.window
    # with wide start fixes, the track is also checked against them at their own times
    outputs = np.union1d(fixes.t, init.t[good]) if wide else fixes.t
    kind, t, i, j, v, s = _events(log, outputs, fix_opt)
    start = np.searchsorted(t, init.t[first], side="left")
    sl = slice(start, None)
    init_std = np.maximum(init.std[first], 0.05)
    var = init.std[good] ** 2
    if wide:  # the vehicle's motion during the wide window
        blur = params.velocity_std * init_window / 2.0
        init_std = np.hypot(init_std, blur)
        var = var + blur**2
    res = track(
        log.anchors,
        kind[sl],
        t[sl],
        i[sl],
        j[sl],
        v[sl],
        s[sl],
        x_init=init.position[first],
        position_std=init_std,
        params=params,
        fixes=(init.t[good], init.position[good], var),
        smooth=opt.smooth,
        bias_std=fix_opt.anchor_bias_std,
        lost_std=fix_opt.max_fix_std,
    )
    keep = np.isin(res.t, fixes.t) if wide else slice(None)  # the fixes' own times
    state = (res.smoothed if opt.smooth else res.state)[keep]
    std = (res.smoothed_std if opt.smooth else res.std)[keep]
    is_tdoa = kind[sl] == EVENT_TDOA
    acc = res.accepted[is_tdoa]
    return {
        "t": res.t[keep],
        "position": state[:, :3],
        "velocity": state[:, 3:],
        "std": std[:, :3],
        "filtered": res.state[keep][:, :3],
        "resets": res.resets,
        "accepted_share": float(acc.mean()) if acc.size else float("nan"),
        "start_window": init_window,
    }


def locate(
    flight: str | Path | FlightLog,
    *,
    fix_options: FixOptions | None = None,
    track_options: TrackOptions | None = None,
    sort_time: bool = False,
    airborne_above: float = 0.3,
) -> LocateResult:
    """Fixes and a track from a flight's measurement log.

    Parameters
    ----------
    flight : str, Path or FlightLog
        The log folder (or a log already read).
    fix_options : FixOptions, optional
        Window, robust loss, measurement std, altimeter model.
    track_options : TrackOptions, optional
        The tracker's settings.
    sort_time : bool
        Sort rows whose times go backwards instead of refusing the log.
    airborne_above : float
        The evaluation counts the times when the reference height exceeds this (flights
        start and end on the floor, where an altimeter reads nothing useful). [m]

    Returns
    -------
    LocateResult

    Raises
    ------
    LogError
        A log that cannot be used (one line naming file, line and field).
    """
    from hexloc.locate.evaluate import evaluate

    fix_options = FixOptions() if fix_options is None else fix_options
    track_options = TrackOptions() if track_options is None else track_options
    log = flight if isinstance(flight, FlightLog) else read_log(flight, sort_time=sort_time)
    blind = log.without_truth()
    fixes = snapshot_fixes(blind, fix_options)
    trk = _track(blind, fixes, fix_options, track_options) if track_options.enabled else None
    summary = None
    if log.truth is not None:
        summary = evaluate(log, fixes, trk, airborne_above=airborne_above)
        if trk is not None and trk["start_window"] > fix_options.window:
            summary["track_start_window"] = trk["start_window"]
        summary["options"] = {
            "fix": dict(fix_options.__dict__),
            "track": dict(track_options.__dict__),
        }
    options = {"fix": dict(fix_options.__dict__), "track": dict(track_options.__dict__)}
    return LocateResult(log=log, fixes=fixes, track=trk, summary=summary, options=options)


def write(result: LocateResult, out: str | Path, *, figures: bool = True) -> list[Path]:
    """Store a :class:`LocateResult` in ``out`` (created; existing outputs replaced).

    Returns the paths written."""
    from hexloc.locate.output import write_result

    return write_result(result, Path(out), figures=figures)


class _CallableModule(types.ModuleType):
    """``hexloc.locate(...)`` calls :func:`locate`; the module's names stay reachable."""

    def __call__(self, *args: object, **kwargs: object) -> LocateResult:
        return locate(*args, **kwargs)  # type: ignore[arg-type]


sys.modules[__name__].__class__ = _CallableModule
