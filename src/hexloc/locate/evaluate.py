"""Evaluating fixes and a track against a log's reference positions.

The rule: the reference is interpolated linearly to each estimate's time (motion capture
runs at hundreds of hertz, so the interpolation error is far below a centimetre); only
times inside the reference's span, outside its gaps longer than
:data:`MAX_REFERENCE_GAP` (samples the motion capture lost) and with the reference
height above ``airborne_above`` count. Fixes are scored over the ones reported good
(``converged``), and the share of the airborne windows that were flagged is reported
beside them, as is the error over every airborne window (one without a position counts
as over 1 m). The track is scored at every output time. For each: the median, 90th
percentile and RMSE of the 3-D, horizontal and vertical errors, and the share of errors
above 1 m; and, per axis, the median of ``|error / std|``, which is 0.674 where the reported
stds are right (larger: they are too small).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from hexloc.locate.fixes import Fixes
from hexloc.locate.log import FlightLog

__all__ = [
    "CALIBRATED_MEDIAN",
    "MAX_REFERENCE_GAP",
    "errors",
    "evaluate",
    "statistics",
    "std_check",
    "truth_at",
]


#: Gaps between two reference samples that an estimate's time may fall in: up to this, or
#: up to three times the reference's median sample spacing (a reference that is sparse by
#: design, e.g. a simulation's epochs) if that is longer. Linear interpolation across a gap
#: of length g is off by at most a g^2 / 8 for an acceleration a: 1.2 cm for a 1 g
#: manoeuvre across 0.1 s. [s]
MAX_REFERENCE_GAP = 0.1

#: Median of ``|e / std|`` for Gaussian errors whose std is the reported one (the 75 % point
#: of a standard normal). [-]
CALIBRATED_MEDIAN = 0.6745


def truth_at(log: FlightLog, t: NDArray[np.float64]) -> tuple[NDArray, NDArray[np.bool_]]:
    """Reference positions at times ``t`` [N, 3] and whether each time is inside its span
    and not in a gap of the reference (see :data:`MAX_REFERENCE_GAP`)."""
    tt, tp = log.truth  # type: ignore[misc]
    pos = np.stack([np.interp(t, tt, tp[:, k]) for k in range(3)], axis=1)
    inside = (t >= tt[0]) & (t <= tt[-1])
    if tt.size > 1:
        spacing = np.diff(tt)
        longest = max(MAX_REFERENCE_GAP, 3.0 * float(np.median(spacing)))
        k = np.clip(np.searchsorted(tt, t, side="right"), 1, tt.size - 1)
        on_sample = (tt[k - 1] == t) | (tt[k] == t)
        inside &= on_sample | (spacing[k - 1] <= longest)
    return pos, inside


def errors(est: NDArray, ref: NDArray) -> dict[str, NDArray]:
    """3-D, horizontal and vertical errors [m]."""
    d = est - ref
    return {
        "3d": np.linalg.norm(d, axis=1),
        "h": np.linalg.norm(d[:, :2], axis=1),
        "v": np.abs(d[:, 2]),
    }


def statistics(e: NDArray) -> dict[str, float | int]:
    """Median, p90, RMSE and share above 1 m of the finite errors ``e`` (NaN counts as
    above 1 m in the share)."""
    ok = np.isfinite(e)
    if not ok.any():
        return {"n": int(e.size), "median": None, "p90": None, "rmse": None, "over_1m": None}
    f = e[ok]
    return {
        "n": int(e.size),
        "median": float(np.median(f)),
        "p90": float(np.percentile(f, 90)),
        "rmse": float(np.sqrt(np.mean(f**2))),
        "over_1m": float(np.mean(~(e <= 1.0))),
    }


def std_check(est: NDArray, std: NDArray, ref: NDArray) -> dict[str, float | None]:
    """Median of ``|error / std|`` per axis (``x``, ``y``, ``z``) over the rows with a finite,
    positive std: :data:`CALIBRATED_MEDIAN` where the stds are right."""
    with np.errstate(invalid="ignore", divide="ignore"):
        z = np.abs((est - ref) / std)
    out: dict[str, float | None] = {}
    for k, name in enumerate("xyz"):
        ok = np.isfinite(z[:, k]) & (std[:, k] > 0)
        out[name] = float(np.median(z[ok, k])) if ok.any() else None
    return out


def evaluate(
    log: FlightLog, fixes: Fixes, track: dict | None, *, airborne_above: float = 0.3
) -> dict:
    """The summary of a located flight against its truth (see the module docstring)."""
    ref, inside = truth_at(log, fixes.t)
    air = inside & (ref[:, 2] > airborne_above)
    e_all = errors(fixes.position, ref)
    good = air & fixes.converged
    out: dict = {
        "rule": (
            f"reference interpolated to each estimate's time; times with reference height "
            f"above {airborne_above:g} m and not in a gap of the reference (over "
            f"{MAX_REFERENCE_GAP:g} s and three sample spacings); fixes scored where reported good"
        ),
        "airborne_above": airborne_above,
        "windows": int(fixes.t.size),
        "airborne_windows": int(air.sum()),
        "fixes": {k: statistics(v[good]) for k, v in e_all.items()},
        "fixes_flagged_share": float(1.0 - good.sum() / air.sum()) if air.any() else None,
        "fixes_all": {k: statistics(v[air]) for k, v in e_all.items()},
        "fixes_std_check": std_check(fixes.position[good], fixes.std[good], ref[good]),
        "flagged_over_1m_share": float(np.mean(~(e_all["3d"][air & ~fixes.converged] <= 1.0)))
        if (air & ~fixes.converged).any()
        else None,
    }
    if track is not None:
        rt, ins = truth_at(log, track["t"])
        air_t = ins & (rt[:, 2] > airborne_above)
        e_t = errors(track["position"], rt)
        out["track"] = {k: statistics(v[air_t]) for k, v in e_t.items()}
        out["track_std_check"] = std_check(track["position"][air_t], track["std"][air_t], rt[air_t])
        e_f = errors(track["filtered"], rt)
        out["track_filtered"] = {k: statistics(v[air_t]) for k, v in e_f.items()}
        out["track_resets"] = int(track["resets"])
        out["track_accepted_share"] = track["accepted_share"]
    return out
