"""An experiment's ``flight`` table: the trajectory, its epochs and the flight options."""

from __future__ import annotations

import inspect
import math
import re
from typing import Annotated, Any

from pydantic import ConfigDict, model_validator

from hexloc._validate import limits, value_problem
from hexloc.config.base import _FieldError, _Model
from hexloc.config.derive import core_field_limits
from hexloc.flight.simulate import FlightScenario

#: Largest number of epochs of one flight (rate x duration).
MAX_EPOCHS = 1_000_000
#: Longest flight (a day). [s]
MAX_DURATION = 86_400.0

#: The flight keys FlightScenario owns (their ranges are declared on its fields).
_CORE = core_field_limits(FlightScenario)

_TRAJECTORY_ARGS = 3  # (rng, n_trials, times) come first in every trajectory generator


def _finite_values(value: Any) -> bool:
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, list | tuple):
        return all(_finite_values(v) for v in value)
    return True


class FlightConfig(_Model):
    """An experiment's flight (``flight = { trajectory = "line", speed = 10.0, ... }``).

    ``trajectory`` is a kind of :data:`hexloc.flight.TRAJECTORIES` (``line``,
    ``waypoints``, ``lawnmower``, ``random_waypoint``); every key besides the ones below
    is a parameter of that generator (e.g. ``start`` [m], ``heading`` [deg], ``speed``
    [m/s], ``points``, ``rectangle``, ``lane_spacing``); a parameter left out that the
    generator can draw (a line's ``start`` and ``heading``, the waypoints) is drawn per
    trial, and ``height`` defaults to the scenario's ``h_uav``. Positions are in the
    deployment's frame (the hex grid's centre node at the origin).

    ``rate`` [Hz] and ``duration`` [s] give the epochs (``round(rate * duration)``);
    ``warmup`` [s] the epochs left out of the summaries (a filter's start);
    ``hysteresis_db`` keeps the reference node until another candidate is stronger by
    that margin [dB] (None or 0: the strongest every epoch); ``clock_aware`` lets solvers
    and trackers know the clock model; ``epoch_block`` epochs are batched together (it
    changes no number, only speed and memory).
    """

    model_config = ConfigDict(extra="allow")  # the rest of _Model's settings stand

    trajectory: str = "line"
    """Trajectory kind: ``line``, ``waypoints``, ``lawnmower`` or ``random_waypoint``."""
    rate: Annotated[float, limits(gt=0, le=1000, unit="Hz")] = 10.0
    """Epochs per second. [Hz]"""
    duration: Annotated[float, limits(gt=0, le=MAX_DURATION, unit="s")] = 20.0
    """Flight duration. [s]"""
    warmup: Annotated[float, limits(ge=0, le=MAX_DURATION, unit="s")] = 2.0
    """Start of the flight left out of the summaries (a filter's start). [s]"""
    hysteresis_db: Annotated[float | None, _CORE["hysteresis_db"]] = None
    """Margin another candidate must exceed to replace the reference node; unset or 0: the strongest
    every epoch. [dB]"""
    clock_aware: bool = False
    """Whether solvers and trackers know the clock model."""
    epoch_block: Annotated[int, _CORE["epoch_block"]] = 16
    """Epochs batched together (speed and memory only; no number changes). [-]"""

    @model_validator(mode="after")
    def _check(self) -> FlightConfig:
        from hexloc.flight import TRAJECTORIES, epoch_times, make_trajectory
        from hexloc.flight.trajectory import PARAM_LIMITS

        if self.trajectory not in TRAJECTORIES:
            raise _FieldError(
                "trajectory",
                f"trajectory {self.trajectory!r} is not one of {sorted(TRAJECTORIES)}",
                show=False,
            )
        if self.rate * self.duration > MAX_EPOCHS:
            raise _FieldError(
                "duration",
                f"rate x duration = {self.rate * self.duration:g} epochs exceeds {MAX_EPOCHS:,}",
                self.duration,
            )
        times = epoch_times(self.rate, self.duration)
        if self.warmup >= times[-1] + 1.0 / self.rate:
            raise _FieldError(
                "warmup", f"warmup leaves no epoch of the {self.duration:g} s flight", self.warmup
            )
        func = TRAJECTORIES[self.trajectory]
        params = list(inspect.signature(func).parameters)[_TRAJECTORY_ARGS:]
        for key, value in self.options.items():
            if key not in params:
                raise _FieldError(
                    key,
                    f"trajectory {self.trajectory!r} takes no parameter {key!r} (it takes "
                    f"{params})",
                    show=False,
                )
            if not _finite_values(value):
                raise _FieldError(key, "must be finite", value)
            md = PARAM_LIMITS.get(key)
            problem = None if md is None else value_problem(value, md)
            if problem is not None:
                raise _FieldError(key, problem, value)
        import numpy as np

        try:  # the generator's own checks, on one trial
            make_trajectory(
                self.trajectory,
                np.random.default_rng(0),
                1,
                rate=self.rate,
                duration=self.duration,
                **self.options,
            )
        except (ValueError, TypeError) as err:
            text = " ".join(str(err).split())
            m = re.match(r"^(\w+)\s*=", text)
            key = m.group(1) if m and m.group(1) in self.options else "trajectory"
            raise _FieldError(key, text, show=False) from None
        return self

    @property
    def options(self) -> dict[str, Any]:
        """The trajectory generator's parameters as given."""
        return dict(self.__pydantic_extra__ or {})

    @property
    def n_epochs(self) -> int:
        """Epochs of the flight."""
        from hexloc.flight import epoch_times

        return int(epoch_times(self.rate, self.duration).size)
