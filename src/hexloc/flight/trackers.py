"""The tracker registry: the filter kinds a config's ``trackers`` can name.

An entry is a tracker's parameter class (a frozen dataclass whose fields are its options,
the options schema a config checks, and whose ``__post_init__`` refuses bad values in one
line); the flight engine (:mod:`hexloc.flight.simulate`) runs the filter that goes with the
parameters it is given. A new tracker is one module that defines both and registers the
parameters::

    from hexloc.flight.trackers import TRACKERS

    @TRACKERS.register("ukf", label="UKF")
    @dataclass(frozen=True)
    class UkfParams: ...

hexloc's own: ``ekf`` (:mod:`hexloc.flight.tracking`) and ``stream``
(:mod:`hexloc.flight.stream`).
"""

from __future__ import annotations

from typing import Any

from hexloc._registry import Registry, signature_options

__all__ = ["TRACKERS"]

#: Tracker kind -> parameter class; options schema: the class's fields.
TRACKERS: Registry[type[Any]] = Registry(
    "tracker", options=signature_options, unknown="tracker kind {name!r} is not one of {names}"
)
