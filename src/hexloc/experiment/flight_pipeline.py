"""Flight experiments in the engine: one chunk of trials flown block of epochs by block.

An experiment with a ``flight`` table (:class:`hexloc.config.FlightConfig`)
runs, per chunk, the flight core (:class:`hexloc.flight.FlightSimulation`) instead of the
snapshot pipeline (:func:`hexloc.experiment.pipeline.simulate` hands the chunk here):

1. the deployment, drawn as for a snapshot (the hex grid or the layout, node heights per
   trial);
2. the trajectories of the chunk's trials (:func:`hexloc.flight.make_trajectory`;
   parameters the config leaves out are drawn per trial, ``height`` defaults to the
   scenario's ``h_uav``);
3. the flight epoch by epoch: spatially consistent links, clocks, per-epoch selection
   with the optional reference hysteresis, every solver's snapshot fix and every
   tracker's filter step, yielded in blocks of ``flight.epoch_block`` epochs
   (:meth:`~hexloc.flight.FlightSimulation.blocks`), so memory is flat in the epochs
   apart from the rows themselves.

Every draw has the trial axis first (the engine's
:class:`~hexloc.experiment.rng.BlockGenerator` gives each block of trials its own
stream), so a trial's rows do not depend on the chunk size, the executor or the number of
workers.

Rows: one per trial, epoch, selector (fixed N counted separately), solver and estimate
(``tracker`` is ``"snapshot"`` for the epoch's own fix, else the tracker's name), with
``epoch``, ``t`` [s], ``ref_changed``, the errors, ``n_used``, ``n_los``,
``azimuth_gap``, ``uav_delta``, ``converged`` (the snapshot solver converged, or the
tracker applied that epoch's TDoA update) and, on the snapshot fix's rows, ``crlb_3d``
(the epoch's bound, with the clock offsets' spread at that epoch; NaN on a tracker's
rows). Columns without a flight meaning here (``iterations``, ``cost``, the SNRs,
``gps_error_3d``) are null or NaN.
Trial 0 of every sweep point also carries its path (``true_x``, ``true_y``), its
estimates (``est_x``, ``est_y``) and its reference node (``ref_node``) for the map figure
(:mod:`hexloc.render.figures_flight`); the other trials leave them empty.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pyarrow as pa

from hexloc.config import (
    FlightConfig,
    ScenarioConfig,
    SelectorConfig,
    SolverConfig,
    axis_columns,
)
from hexloc.experiment import chunk, schema
from hexloc.flight import (
    FlightScenario,
    FlightSimulation,
    SelectorSpec,
    SolverSpec,
    Trajectory,
    block_rows,
    make_trajectory,
)
from hexloc.flight.outputs import FlightBlock

__all__ = [
    "MAP_TRIAL",
    "draw_flight",
    "flight_scenario",
    "layout_of",
    "selector_specs",
    "simulate_flight_chunk",
]

#: The trial of each sweep point whose path, estimates and references the rows carry.
MAP_TRIAL = 0


def selector_specs(
    selectors: Sequence[SelectorConfig],
) -> tuple[list[SelectorSpec], dict[str, tuple[str, int]]]:
    """The flight core's selectors (one per fixed N) and, per selector key, the row's
    ``(selector, n_fixed)`` (-1: not a fixed N)."""
    specs: list[SelectorSpec] = []
    labels: dict[str, tuple[str, int]] = {}
    for s, n, params in chunk.expand_selectors(tuple(selectors)):
        sp = SelectorSpec(s.name, params, label=None if n is None else f"{s.name}{n}")
        specs.append(sp)
        labels[sp.key] = (s.name, -1 if n is None else n)
    return specs, labels


def flight_scenario(sc: ScenarioConfig, fl: FlightConfig) -> FlightScenario:
    """The flight core's scenario of a sweep point."""
    return FlightScenario(
        link_params=sc.link_params(),
        measurement_params=sc.measurement_params(),
        spatial=sc.spatial.to_core(),
        clock=sc.clock.to_core(),
        delta_los=sc.delta_los,
        mode=sc.channel_mode,
        n_max=sc.n_max,
        altitude_std=sc.altitude_std,
        gps_std=sc.gps_std,
        rssi_error_std_db=sc.rssi_error_std_db,
        hysteresis_db=fl.hysteresis_db,
        clock_aware=fl.clock_aware,
        spacing=sc.spacing,
        h_nominal=sc.h_uav,
        epoch_block=fl.epoch_block,
    )


def layout_of(sc: ScenarioConfig) -> np.ndarray:
    """The deployment's node layout ``[M, 2]`` or ``[M, 3]``, the snapshot's
    (:func:`hexloc.experiment.chunk.layout`). [m]"""
    return chunk.layout(sc)[0]


def draw_flight(
    sc: ScenarioConfig, fl: FlightConfig, n_trials: int, rng: np.random.Generator
) -> tuple[np.ndarray, Trajectory]:
    """Draw the nodes ``[T, M, 3]`` as a snapshot does
    (:func:`hexloc.experiment.chunk.draw_nodes`), then the trajectories of ``n_trials``
    flights."""
    nodes = chunk.draw_nodes(sc, n_trials, rng)
    options = {"height": sc.h_uav, **fl.options}
    traj = make_trajectory(
        fl.trajectory, rng, n_trials, rate=fl.rate, duration=fl.duration, **options
    )
    return nodes, traj


def _solver_spec(sv: SolverConfig) -> SolverSpec:
    return SolverSpec(sv.method, sv.weights, dict(sv.options))


def _block_columns(
    block: FlightBlock,
    nodes: np.ndarray,
    trial_start: int,
    labels: dict[str, tuple[str, int]],
) -> dict[str, np.ndarray]:
    """The row columns of one block of epochs."""
    cols = block_rows(block, trial_start=trial_start)
    n_t, n_b = block.ref_changed.shape
    n_rows = cols["trial"].size
    per_seg = n_t * n_b  # rows per (selector, solver, estimate), trial-major
    n_seg = n_rows // per_seg
    keys, inverse = np.unique(cols["selector"].astype(str), return_inverse=True)
    cols["selector"] = np.array([labels[k][0] for k in keys], dtype=object)[inverse]
    cols["n_fixed"] = np.array([labels[k][1] for k in keys], dtype=np.int64)[inverse]
    d = nodes[:, None, :, :2] - block.truth[:, :, None, :2]  # [T, B, M, 2]
    delta = np.sqrt(np.min(np.sum(d * d, axis=-1), axis=-1))  # [T, B]
    cols["uav_delta"] = np.tile(delta.ravel(), n_seg)
    cols["epoch"] = cols["epoch"].astype(np.int32)
    for name in ("true_x", "true_y", "est_x", "est_y"):
        cols[name] = np.full(n_rows, np.nan)
    cols["ref_node"] = np.full(n_rows, -1, dtype=np.int64)
    if trial_start <= MAP_TRIAL < trial_start + n_t:
        i = MAP_TRIAL - trial_start
        seg = 0
        for tb in block.tracks.values():
            for est in [tb.snapshot, *tb.tracked.values()]:
                s = slice(seg * per_seg + i * n_b, seg * per_seg + (i + 1) * n_b)
                cols["true_x"][s] = block.truth[i, :, 0]
                cols["true_y"][s] = block.truth[i, :, 1]
                cols["est_x"][s] = est[i, :, 0]
                cols["est_y"][s] = est[i, :, 1]
                cols["ref_node"][s] = block.reference[i]
                seg += 1
    return cols


def simulate_flight_chunk(spec, rng: np.random.Generator) -> pa.Table:
    """Fly the trials of one chunk of a flight experiment and return their rows.

    Parameters
    ----------
    spec : hexloc.experiment.pipeline.ChunkSpec
        With ``flight`` set.
    rng : numpy.random.Generator
        Usually the engine's :class:`~hexloc.experiment.rng.BlockGenerator`.

    Returns
    -------
    pyarrow.Table
        The rows described in the module docstring, in the declared schema.
    """
    sc, fl = spec.scenario, spec.flight
    nodes, traj = draw_flight(sc, fl, spec.n_trials, rng)
    specs, labels = selector_specs(spec.selectors)
    sim = FlightSimulation(
        nodes,
        traj,
        flight_scenario(sc, fl),
        selectors=specs,
        solvers=[_solver_spec(sv) for sv in spec.solvers],
        trackers={t.name: t.to_core() for t in spec.trackers},
    )
    parts: dict[str, list[np.ndarray]] = {}
    for block in sim.blocks(rng):
        for k, v in _block_columns(block, nodes, spec.trial_start, labels).items():
            parts.setdefault(k, []).append(v)
    columns = {k: np.concatenate(v) for k, v in parts.items()}
    # A flight starts where its trajectory says: no uav_offset (null in its rows).
    constants = chunk.row_constants(spec.experiment, spec.point, sc)
    n = columns["trial"].size
    for c in schema.ROW_COLUMNS:
        # Per-trial columns without a flight meaning (iterations, cost, the SNRs,
        # gps_error_3d, and any a study adds): NaN, or null when not a float.
        if c.name not in columns and c.name not in constants and not c.optional:
            floating = pa.types.is_floating(c.type)
            columns[c.name] = np.full(n, np.nan) if floating else np.full(n, None, dtype=object)
    return schema.to_table(constants, columns, axis_columns(sc, spec.axes))
