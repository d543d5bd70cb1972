"""Flight studies: trajectories, spatially consistent links, drifting clocks and tracking.

The paper localises a UAV that stands still; here it flies. The modules, each one idea:

:mod:`hexloc.flight.trajectory`
    ``line``, ``waypoints``, ``lawnmower`` and ``random_waypoint`` flights, positions
    ``[T, E, 3]``.
:mod:`hexloc.flight.channel`
    Links along the path: LOS state and shadowing as spatially correlated processes
    (:class:`LinkProcess`, advanced one epoch at a time).
:mod:`hexloc.flight.clock`
    Node clock offsets between resynchronisations (:class:`ClockProcess`).
:mod:`hexloc.flight.tracking`
    A batched constant-velocity EKF on the TDoA range differences (:class:`TdoaEkf`).
:mod:`hexloc.flight.clock_ekf`
    The same EKF with the nodes' clock offsets and drifts as states
    (:class:`ClockTdoaEkf`).
:mod:`hexloc.flight.simulate`
    A whole flight batch through the stage functions (:func:`simulate_flight`).
"""

from hexloc import _lazy
from hexloc.flight.channel import LinkProcess, SpatialParams
from hexloc.flight.clock import ClockParams, ClockProcess
from hexloc.flight.clock_ekf import ClockTdoaEkf
from hexloc.flight.simulate import (
    FlightResult,
    FlightScenario,
    FlightSimulation,
    SelectorSpec,
    SolverSpec,
    block_rows,
    position_errors,
    simulate_flight,
)
from hexloc.flight.tracking import EkfParams, TdoaEkf
from hexloc.flight.trajectory import TRAJECTORIES, Trajectory, epoch_times, make_trajectory

__all__ = [
    "TRAJECTORIES",
    "ClockParams",
    "ClockProcess",
    "ClockTdoaEkf",
    "EkfParams",
    "FlightResult",
    "FlightScenario",
    "FlightSimulation",
    "LinkProcess",
    "SelectorSpec",
    "SolverSpec",
    "SpatialParams",
    "TdoaEkf",
    "Trajectory",
    "block_rows",
    "epoch_times",
    "make_trajectory",
    "position_errors",
    "simulate_flight",
]

# A module added to this folder registers its entries when it is imported: import it too.
_lazy.register_all(__name__, __path__)
