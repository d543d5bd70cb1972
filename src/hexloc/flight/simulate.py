r"""A batch of flights end to end: links, selection, TDoA, snapshot fixes and tracking.

Per epoch :math:`e` (time :math:`t_e`), for all trials at once, with the stage functions
a snapshot runs (:mod:`hexloc.experiment.pipeline`) and the flight's own processes; the
named steps of :meth:`FlightSimulation.blocks` are ``_draw_epoch`` (1, 2, 5: every draw),
``_weigh_and_select`` (3), ``_references`` (4) and ``_pair`` / ``_track`` (6):

1. spatially consistent links at the UAV's position (:class:`~hexloc.flight.channel.
   LinkProcess`), the altimeter reading and a GPS guess
   (:func:`hexloc.measurement.side_information`), optionally an RSSI reading error;
2. node clock offsets (:class:`~hexloc.flight.clock.ClockProcess`);
3. the ``C`` strongest nodes by RSSI as candidates
   (:func:`hexloc.selection.rank_by_rssi`), ranged with
   :func:`hexloc.selection.candidate_distances`, their std
   (:func:`hexloc.measurement.links.ranging_stds`); every selector's mask
   (:func:`hexloc.selection.get`);
4. the reference: the strongest candidate, or with hysteresis the current reference
   until another candidate's RSSI exceeds it by ``hysteresis_db`` (a kept reference that a
   selector left out replaces that selector's weakest selected node, so the count is
   the selector's);
5. one pseudo-range per candidate (:func:`hexloc.measurement.links.measure_links` without
   its own sync draw, plus :math:`c\,\theta_n(t_e)` of the node's clock), range differences
   to the reference;
6. the snapshot fix of every solver (:func:`hexloc.solvers.solve`, weighted by
   :func:`hexloc.measurement.links.weight_std`) from the epoch's GPS
   guess, and every tracker's EKF step (:class:`~hexloc.flight.tracking.TdoaEkf`:
   predict, gated TDoA update, altimeter update). A tracker starts at epoch 0 from that
   epoch's snapshot fix (the GPS guess where the fix failed) and updates from epoch 1.

The solvers and filters know only the static sync std :math:`\sigma_t` (it is part of the
per-node std they weight with), unless ``clock_aware`` is set: then the std grows with the
time since the last sync as :func:`hexloc.flight.clock.offset_std` says. A tracker with
``clock_states`` (:class:`~hexloc.flight.clock_ekf.ClockTdoaEkf`) carries the clocks in
its state instead: it weights with the ranging std without any clock term, by the same
weights rule as its solver, and is told each column's node and the time since the sync.

Random draws happen epoch by epoch, trial axis first, in the order of the steps above;
the deterministic work (ranging, selection, solving) is batched over blocks of
``epoch_block`` epochs, which changes no number (tested). Memory is flat in the number of
epochs: only ``[T, epoch_block, C]`` arrays and the ``[T, E]`` outputs are held.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hexloc import bounds, link, measurement, selection
from hexloc import solvers as _solvers
from hexloc._validate import check_fields, limits
from hexloc.constants import SPEED_OF_LIGHT
from hexloc.flight import clock_ekf as _clock_ekf  # noqa: F401 (registers the ekf kind)
from hexloc.flight.channel import LinkProcess, SpatialParams
from hexloc.flight.clock import ClockParams, ClockProcess, offset_std
from hexloc.flight.outputs import (
    FlightBlock,
    FlightResult,
    TrackBlock,
    _append,
    _tb,
    block_rows,
    position_errors,
)
from hexloc.flight.stream import StreamParams
from hexloc.flight.trackers import TrackerStart, start_filter
from hexloc.flight.trajectory import Trajectory
from hexloc.measurement import links as measure_links
from hexloc.measurement.links import WEIGHTS
from hexloc.selection.inputs import MAX_NODES

__all__ = [
    "WEIGHTS",
    "FlightBlock",
    "FlightResult",
    "FlightScenario",
    "FlightSimulation",
    "SelectorSpec",
    "SolverSpec",
    "TrackBlock",
    "block_rows",
    "position_errors",
    "simulate_flight",
]


@dataclass(frozen=True)
class SelectorSpec:
    """A registered selector and its parameters; ``label`` names it in the outputs."""

    name: str = "alg1"
    params: Mapping[str, Any] = field(default_factory=dict)
    label: str | None = None

    @property
    def key(self) -> str:
        if self.label is not None:
            return self.label
        if self.name == "fixed" and "n" in self.params:
            return f"fixed{self.params['n']}"
        return self.name


@dataclass(frozen=True)
class SolverSpec:
    """A registered solver, the weights it (and the trackers fed with it) uses, options."""

    method: str = "gauss_newton"
    weights: str = "rssi"
    options: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.weights not in WEIGHTS:
            raise ValueError(f"weights = {self.weights!r} is not one of {list(WEIGHTS)}")
        if self.method not in _solvers.SOLVERS:
            raise ValueError(f"method = {self.method!r} is not one of {_solvers.available()}")


@dataclass(frozen=True)
class FlightScenario:
    """Everything physical about a flight batch besides the nodes and the trajectory.

    Attributes
    ----------
    link_params : hexloc.link.LinkParams
    measurement_params : hexloc.measurement.MeasurementParams
        ``sync_std`` is the clocks' :math:`\\sigma_t`.
    spatial : SpatialParams
        Correlation distances of the links along the path.
    clock : ClockParams
    delta_los : float
        :math:`\\Delta_{LOS}`. [-]
    mode : {"paper", "3gpp"}
    n_max : int
        Candidates ``C`` (the strongest by RSSI).
    altitude_std, gps_std : float
        Altimeter and GPS std. [m]
    rssi_error_std_db : float
        Std of the UAV's RSSI reading error (0: exact). [dB]
    hysteresis_db : float or None
        Reference hysteresis margin; None (or 0) takes the strongest node every epoch. [dB]
    clock_aware : bool
        Let solvers and trackers know the clock model (see the module docstring).
    spacing, h_nominal : float, optional
        Grid spacing and nominal height handed to selectors that look tables up. [m]
    epoch_block : int
        Epochs whose deterministic work is batched together.
    """

    link_params: link.LinkParams = field(default_factory=link.LinkParams)
    measurement_params: measurement.MeasurementParams = field(
        default_factory=measurement.MeasurementParams
    )
    spatial: SpatialParams = field(default_factory=SpatialParams)
    clock: ClockParams = field(default_factory=ClockParams)
    delta_los: float = field(default=0.0, metadata=limits(ge=-1.0, le=1.0))
    mode: str = field(default="paper", metadata=limits(choices=("paper", "3gpp")))
    n_max: int = field(default=20, metadata=limits(ge=3, le=MAX_NODES, integer=True))
    altitude_std: float = field(default=1.0, metadata=limits(gt=0.0, le=100.0, unit="m"))
    gps_std: float = field(default=math.sqrt(5.0), metadata=limits(gt=0.0, le=1e4, unit="m"))
    rssi_error_std_db: float = field(default=0.0, metadata=limits(ge=0.0, le=30.0, unit="dB"))
    hysteresis_db: float | None = field(
        default=None, metadata=limits(ge=0.0, le=100.0, unit="dB", optional=True)
    )
    clock_aware: bool = field(default=False, metadata=limits(boolean=True))
    spacing: float | None = None
    h_nominal: float | None = None
    epoch_block: int = field(default=16, metadata=limits(ge=1, le=1024, integer=True))

    def __post_init__(self) -> None:
        check_fields(self)


def _clock_inputs(params: Any) -> bool:
    """Whether a tracker's filter takes the clock inputs (node ids, time since the sync,
    weights without the clock's term): its parameters say so (``clock_states`` or
    ``clock_inputs``)."""
    return bool(getattr(params, "clock_states", False) or getattr(params, "clock_inputs", False))


class FlightSimulation:
    """A flight batch, run block by block (see the module docstring).

    Parameters
    ----------
    nodes : array_like, [T, M, 3] or [M, 3]
        Node positions. [m]
    trajectory : Trajectory
        ``T`` flights of ``E`` epochs.
    scenario : FlightScenario, optional
    selectors : sequence of SelectorSpec, optional
        Default: Algorithm 1.
    solvers : sequence of SolverSpec, optional
        Default: Gauss-Newton with ``rssi`` weights.
    trackers : mapping of str -> a registered tracker kind's parameters, optional
        Default ``{"ekf": StreamParams()}``, the localizer's filter
        (:mod:`hexloc.flight.stream`), as a config's ``trackers = ["ekf"]``; an
        :class:`~hexloc.flight.tracking.EkfParams` runs the batched vector-update EKF;
        empty for snapshot fixes only.
    """

    def __init__(
        self,
        nodes: ArrayLike,
        trajectory: Trajectory,
        scenario: FlightScenario | None = None,
        *,
        selectors: Sequence[SelectorSpec] | None = None,
        solvers: Sequence[SolverSpec] | None = None,
        trackers: Mapping[str, Any] | None = None,
    ) -> None:
        self.sc = FlightScenario() if scenario is None else scenario
        self.traj = trajectory
        t = trajectory.n_trials
        nodes = np.asarray(nodes, dtype=float)
        if nodes.ndim == 2:
            nodes = np.broadcast_to(nodes, (t, *nodes.shape))
        if nodes.ndim != 3 or nodes.shape[0] != t or nodes.shape[2] != 3:
            raise ValueError(f"nodes must have shape ({t}, M, 3) or (M, 3), got {nodes.shape}")
        if nodes.shape[1] < 3:
            raise ValueError(f"nodes has {nodes.shape[1]} nodes; TDoA needs at least 3")
        self.nodes = nodes
        self.selectors = tuple(selectors) if selectors is not None else (SelectorSpec(),)
        self.solvers = tuple(solvers) if solvers is not None else (SolverSpec(),)
        self.trackers = dict(trackers) if trackers is not None else {"ekf": StreamParams()}
        keys = [s.key for s in self.selectors]
        if len(set(keys)) != len(keys):
            raise ValueError(f"selector labels must be unique, got {keys}")
        self._sel = [selection.get(s.name, **dict(s.params)) for s in self.selectors]
        # The clocks' offsets replace the measurement's own sync draw (drawn all the same).
        self._mp_no_sync = dataclasses.replace(self.sc.measurement_params, sync_std=0.0)

    # ------------------------------------------------------------------ the steps
    def _draw_epoch(
        self, rng: np.random.Generator, e: int, links: LinkProcess, clocks: ClockProcess
    ) -> dict[str, NDArray]:
        """Steps 1, 2 and 5 of epoch ``e``, every random draw of it (trial axis first): the
        links, the side information and the RSSI read as a snapshot draws them, the
        clocks, the candidates by RSSI and their pseudo-ranges with the clock offsets."""
        sc = self.sc
        uav = self.traj.positions[:, e]
        t = float(self.traj.times[e])
        lk = links.step(rng, uav)
        h_meas, x0 = measurement.side_information(
            rng, uav, altitude_std=sc.altitude_std, gps_std=sc.gps_std
        )
        rssi_seen = link.read_rssi(rng, lk.rssi_dbm, sc.rssi_error_std_db)
        theta = clocks.step(rng, t)
        idx = selection.rank_by_rssi(rssi_seen, sc.n_max)
        rows = np.arange(idx.shape[0])[:, None]
        ebno, k = lk.ebno[rows, idx], lk.rician_k[rows, idx]
        pseudo = measure_links.measure_links(
            rng, self._mp_no_sync, sc.link_params, lk.d3d[rows, idx], ebno, k, los=lk.los[rows, idx]
        )
        return {
            "uav": uav,
            "idx": idx,
            "rssi": rssi_seen[rows, idx],
            "pos": self.nodes[rows, idx],
            "ebno": ebno,
            "k": k,
            "los": lk.los[rows, idx],
            "pseudo": pseudo + SPEED_OF_LIGHT * theta[rows, idx],
            "h_meas": h_meas,
            "x0": x0,
            "elapsed": clocks.elapsed(t),
        }

    def _weigh_and_select(self, st: dict[str, NDArray]) -> _Weighed:
        """Step 3, batched over the block's ``[B*T]`` rows: the RSSI distances, the std of
        the weights rules and the bound, and every selector's mask."""
        sc = self.sc
        mp = sc.measurement_params
        own = measure_links.ranging_stds(mp, sc.link_params, st["ebno"], st["k"], st["rssi"])
        # The clock offset's actual spread at the epoch (the bound's, and the weights' if
        # the solvers know the clock model).
        clk = SPEED_OF_LIGHT * offset_std(sc.clock, mp.sync_std, st["elapsed"])[:, None]
        if sc.clock_aware:
            told = (np.sqrt(own[0] ** 2 + clk**2), np.sqrt(own[1] ** 2 + clk**2))
        else:
            told = (
                measurement.total_range_std(mp, own[0]),
                measurement.total_range_std(mp, own[1]),
            )
        d_rssi = selection.candidate_distances(
            st["rssi"], st["h_meas"], sc.link_params, mode=sc.mode
        )
        inputs = selection.SelectionInputs(
            d_rssi, st["h_meas"], st["pos"], st["x0"], told[1], sc.altitude_std,
            spacing=sc.spacing, h_true=sc.h_nominal, mode=sc.mode,
        )  # fmt: skip
        masks = [s.select(inputs) for s in self._sel]
        return _Weighed(told, own, np.sqrt(own[0] ** 2 + clk**2), masks)

    def _references(
        self, per: dict[str, list[NDArray]], ref_node: NDArray
    ) -> tuple[NDArray, NDArray, NDArray]:
        """Step 4, sequential over the block's epochs: each epoch's reference column
        ``[B, T]``, whether it changed and its node; ``ref_node`` ``[T]`` (-1 before the
        first epoch) is updated in place."""
        n_b, n_t = len(per["idx"]), ref_node.shape[0]
        h = self.sc.hysteresis_db
        ref_col = np.zeros((n_b, n_t), dtype=np.intp)
        changed = np.zeros((n_b, n_t), dtype=bool)
        refs = np.zeros((n_b, n_t), dtype=np.intp)
        for j in range(n_b):
            idx = per["idx"][j]
            col = np.zeros(n_t, dtype=np.intp)
            if h is not None and h > 0:
                hit = idx == ref_node[:, None]
                present = hit.any(axis=1)
                jp = np.argmax(hit, axis=1)
                r = per["rssi"][j]
                stay = present & (r[:, 0] <= r[np.arange(n_t), jp] + h)
                col = np.where(stay, jp, 0)
            new = idx[np.arange(n_t), col]
            changed[j] = (ref_node >= 0) & (new != ref_node)
            ref_node[:] = new
            ref_col[j] = col
            refs[j] = new
        return ref_col, changed, refs

    def _track(
        self,
        key: tuple[str, str, str],
        name: str,
        params: Any,
        ep: NDArray,
        filters: dict[tuple, Any],
        g: _Geometry,
        sol: _solvers.Solution,
        w_o: NDArray,
        w_own_o: NDArray | None,
    ) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """Step 6 for one tracker, sequential over the block's epochs: (position
        ``[T, B, 3]``, TDoA accepted, NIS, reset ``[T, B]``). At epoch 0 the filter starts
        from the snapshot fix (the GPS guess where it failed)."""
        sc, times, st = self.sc, self.traj.times, g.st
        n_b, n_t = ep.size, self.traj.n_trials
        pos = np.empty((n_b, n_t, 3))
        accepted = np.zeros((n_b, n_t), dtype=bool)
        nis = np.full((n_b, n_t), np.nan)
        reset = np.zeros((n_b, n_t), dtype=bool)
        fkey = (key, name)
        for j, e in enumerate(ep):
            s = slice(j * n_t, (j + 1) * n_t)
            if e == 0:
                start = sol.position[s]
                start = np.where(np.isfinite(start), start, st["x0"][s])
                context = TrackerStart(
                    self.nodes.shape[1], sc.clock, sc.measurement_params.sync_std,
                    st["elapsed"][s],
                )  # fmt: skip
                filters[fkey] = start_filter(params, start, sc.gps_std, context)
            else:
                f = filters[fkey]
                clock = bool(getattr(f, "clock_inputs", False)) and w_own_o is not None
                dt = times[e] - times[e - 1]
                args = (
                    dt, g.anchors[s], g.rd[s], (w_own_o if clock else w_o)[s],
                    g.mask_o[s], st["h_meas"][s], sc.altitude_std, sol.position[s], sc.gps_std,
                )  # fmt: skip
                if clock:
                    args += (g.ids_o[s], st["elapsed"][s])
                accepted[j], nis[j], reset[j] = f.step(*args)
            pos[j] = filters[fkey].position
        return pos.transpose(1, 0, 2), accepted.T, nis.T, reset.T

    def _pair(
        self,
        spec: SelectorSpec,
        sv: SolverSpec,
        g: _Geometry,
        wt: _Weighed,
        stats: dict[str, NDArray],
        ep: NDArray,
        filters: dict[tuple, Any],
    ) -> TrackBlock:
        """Step 6 for one (selector, solver) pair: the snapshot fix of every row of the
        block, then every tracker's steps."""
        sc = self.sc
        nb, n_t = ep.size, self.traj.n_trials
        mean = measure_links.mean_selected_std(wt.told[1], g.mask)
        w_o = np.take_along_axis(
            measure_links.weight_std(sv.weights, *wt.told, mean), g.order, axis=1
        )
        w_own_o = None
        if any(_clock_inputs(p) for p in self.trackers.values()):
            mean_own = measure_links.mean_selected_std(wt.own[1], g.mask)
            w_own = measure_links.weight_std(sv.weights, *wt.own, mean_own)
            w_own_o = np.take_along_axis(w_own, g.order, axis=1)
        sol = _solvers.solve(
            sv.method,
            g.anchors,
            g.rd,
            range_std=w_o,
            x0=g.st["x0"],
            altitude=g.st["h_meas"],
            altitude_std=sc.altitude_std,
            mask=g.mask_o,
            **dict(sv.options),
        )
        key = (spec.key, sv.method, sv.weights)
        tb = TrackBlock(
            snapshot=_tb(sol.position, nb, n_t),
            snapshot_converged=_tb(sol.converged, nb, n_t),
            tracked={},
            tdoa_accepted={},
            nis={},
            resets={},
            **{k: _tb(v, nb, n_t) for k, v in stats.items()},
        )
        for name, params in self.trackers.items():
            out = self._track(key, name, params, ep, filters, g, sol, w_o, w_own_o)
            tb.tracked[name], tb.tdoa_accepted[name], tb.nis[name], tb.resets[name] = out
        return tb

    # ------------------------------------------------------------------ the run
    def blocks(self, rng: np.random.Generator) -> Iterator[FlightBlock]:
        """Run the flight and yield its outputs block by block."""
        sc, traj = self.sc, self.traj
        n_t, n_e = traj.n_trials, traj.n_epochs
        links = LinkProcess(
            self.nodes, sc.link_params, spatial=sc.spatial, delta_los=sc.delta_los, mode=sc.mode
        )
        clocks = ClockProcess(n_t, self.nodes.shape[1], sc.clock, sc.measurement_params.sync_std)
        ref_node = np.full(n_t, -1)
        filters: dict[tuple, Any] = {}
        for b0 in range(0, n_e, sc.epoch_block):
            ep = np.arange(b0, min(b0 + sc.epoch_block, n_e))
            per: dict[str, list[NDArray]] = {}
            for e in ep:
                _append(per, **self._draw_epoch(rng, e, links, clocks))
            st = {name: np.concatenate(v, axis=0) for name, v in per.items()}  # [B*T, ...]
            wt = self._weigh_and_select(st)
            ref_col, changed, refs = self._references(per, ref_node)
            tracks: dict[tuple[str, str, str], TrackBlock] = {}
            for spec, mask in zip(self.selectors, wt.masks, strict=True):
                g = _Geometry.of(st, _keep_reference(mask, ref_col.reshape(-1)))
                stats = {
                    "n_used": g.mask.sum(axis=1),
                    "n_los": (st["los"] & g.mask).sum(axis=1),
                    "azimuth_gap": selection.azimuth_gap(st["pos"], st["uav"], g.mask),
                    "crlb_3d": bounds.tdoa_crlb_3d(
                        g.anchors,
                        st["uav"],
                        np.take_along_axis(wt.bound, g.order, axis=1),
                        g.mask_o[None],
                        altitude_std=sc.altitude_std,
                    )[0],
                }
                for sv in self.solvers:
                    tb = self._pair(spec, sv, g, wt, stats, ep, filters)
                    tracks[(spec.key, sv.method, sv.weights)] = tb
            yield FlightBlock(
                epochs=ep,
                times=traj.times[ep],
                truth=traj.positions[:, ep],
                ref_changed=changed.T,
                reference=refs.T,
                tracks=tracks,
            )

    def run(self, rng: np.random.Generator) -> FlightResult:
        """Run all epochs and concatenate the blocks."""
        return FlightResult.from_blocks(
            self.traj.times, self.traj.positions, list(self.blocks(rng))
        )


@dataclass(frozen=True)
class _Weighed:
    """Step 3's outputs, ``[B*T, C]``: the (true, rssi) std the solvers are told, the
    ranging's own (true, rssi) std without the clock term, the bound's std, the masks."""

    told: tuple[NDArray, NDArray]
    own: tuple[NDArray, NDArray]
    bound: NDArray
    masks: list[NDArray]


@dataclass(frozen=True)
class _Geometry:
    """One selector's solve inputs over the block, ``[B*T, ...]``: the candidates reordered
    reference first (``order``), then the others in RSSI order."""

    st: dict[str, NDArray]
    mask: NDArray
    order: NDArray
    anchors: NDArray
    rd: NDArray
    ids_o: NDArray
    mask_o: NDArray

    @classmethod
    def of(cls, st: dict[str, NDArray], mask_ref: tuple[NDArray, NDArray]) -> _Geometry:
        mask, rc = mask_ref
        jj = np.arange(mask.shape[1] - 1)
        order = np.concatenate([rc[:, None], jj + (jj >= rc[:, None])], axis=1)
        return cls(
            st=st,
            mask=mask,
            order=order,
            anchors=np.take_along_axis(st["pos"], order[..., None], axis=1),
            rd=measurement.range_differences(st["pseudo"], rc),
            ids_o=np.take_along_axis(st["idx"], order, axis=1),
            mask_o=np.take_along_axis(mask, order, axis=1),
        )


def _keep_reference(mask: NDArray, rc: NDArray) -> tuple[NDArray, NDArray]:
    """A selector's mask ``[B*T, C]`` with the reference column ``rc`` ``[B*T]`` in it: a
    kept reference the selector left out replaces its weakest selected node (so the count
    is the selector's)."""
    mask = mask.copy()
    c = mask.shape[1]
    missing = ~mask[np.arange(mask.shape[0]), rc]
    if np.any(missing):
        last = c - 1 - np.argmax(mask[:, ::-1], axis=1)
        i = np.flatnonzero(missing)
        mask[i, last[i]] = last[i] == 0
        mask[i, rc[i]] = True
    return mask, rc


def simulate_flight(
    rng: np.random.Generator,
    nodes: ArrayLike,
    trajectory: Trajectory,
    scenario: FlightScenario | None = None,
    *,
    selectors: Sequence[SelectorSpec] | None = None,
    solvers: Sequence[SolverSpec] | None = None,
    trackers: Mapping[str, Any] | None = None,
) -> FlightResult:
    """Run a batch of flights end to end; see :class:`FlightSimulation`.

    Parameters
    ----------
    rng : numpy.random.Generator
        Every draw has the trial axis first.
    nodes : array_like, [T, M, 3] or [M, 3]
        [m]
    trajectory : Trajectory
    scenario : FlightScenario, optional
    selectors, solvers, trackers : optional
        See :class:`FlightSimulation`.

    Returns
    -------
    FlightResult
    """
    sim = FlightSimulation(
        nodes, trajectory, scenario, selectors=selectors, solvers=solvers, trackers=trackers
    )
    return sim.run(rng)
