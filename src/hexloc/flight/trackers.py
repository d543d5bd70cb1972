"""The tracker registry: the filter kinds a config's ``trackers`` can name.

An entry is a tracker's parameter class (a frozen dataclass whose fields are its options,
the options schema a config checks, and whose ``__post_init__`` refuses bad values in one
line) with, as ``start``, the function that starts its filter for a batch of flights:
``start(params, position [T, 3], position_std, context: TrackerStart) -> filter``. The
flight engine (:mod:`hexloc.flight.simulate`) calls only :func:`start_filter` and then the
filter's ``step(...)`` every epoch (:class:`hexloc.flight.cv_model.EpochFilter`: the
epoch's range differences, stds, mask, altimeter and snapshot fix; with ``clock_inputs``
also the nodes' ids and the time since the last sync) and reads its ``position``. A new
tracker is one module that defines the three and registers the parameters::

    from hexloc.flight.trackers import TRACKERS

    def _start(params, position, position_std, context):
        return UkfFilter.from_position(position, position_std, params)

    @TRACKERS.register("ukf", label="UKF", start=_start)
    @dataclass(frozen=True)
    class UkfParams: ...

hexloc's own: ``stream`` (:mod:`hexloc.flight.stream`, the default) and ``ekf``
(:mod:`hexloc.flight.tracking`, registered with its clock-state variant by
:mod:`hexloc.flight.clock_ekf`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from hexloc._registry import Registry, signature_options

__all__ = ["TRACKERS", "TrackerStart", "start_filter"]

#: Tracker kind -> parameter class; options schema: the class's fields.
TRACKERS: Registry[type[Any]] = Registry(
    "tracker", options=signature_options, unknown="tracker kind {name!r} is not one of {names}"
)


@dataclass(frozen=True)
class TrackerStart:
    """What a filter may start from beside its position: the network's size, its clock
    model, the static synchronisation std and each trial's time since the last sync.

    Attributes
    ----------
    n_nodes : int
        Nodes of the network (clock states: two per node). [-]
    clock : ClockParams
        The nodes' clock model.
    sync_std : float
        Residual synchronisation std right after a sync. [s]
    elapsed : ndarray, [T]
        Time since each trial's last sync at the first epoch. [s]
    """

    n_nodes: int
    clock: Any
    sync_std: float
    elapsed: Any


def start_filter(params: Any, position: Any, position_std: float, context: TrackerStart) -> Any:
    """The filter of the registered kind whose parameters ``params`` are, started at
    ``position`` ``[T, 3]`` with std ``position_std`` [m]."""
    for name in TRACKERS.names():
        if type(params) is TRACKERS[name]:
            start = TRACKERS.meta(name).get("start")
            if start is None:
                raise ValueError(f"tracker kind {name!r} was registered without a start function")
            return start(params, position, position_std, context)
    raise ValueError(f"{type(params).__name__} is not the parameters of a registered tracker kind")
