r"""A batch of flights end to end: links, selection, TDoA, snapshot fixes and tracking.

Per epoch :math:`e` (time :math:`t_e`), for all trials at once, with the public stage
functions:

1. spatially consistent links at the UAV's position (:class:`~hexloc.flight.channel.
   LinkProcess`), the altimeter reading and a GPS guess
   (:func:`hexloc.measurement.side_information`), optionally an RSSI reading error;
2. node clock offsets (:class:`~hexloc.flight.clock.ClockProcess`);
3. the ``C`` strongest nodes by RSSI as candidates, ranged with
   :func:`hexloc.link.rssi_ranging`; every selector's mask
   (:func:`hexloc.selection.get`);
4. the reference: the strongest candidate, or with hysteresis the current reference
   until another candidate's RSSI exceeds it by ``hysteresis_db`` (a kept reference that a
   selector left out replaces that selector's weakest selected node, so the count is
   the selector's);
5. one pseudo-range per candidate (:func:`hexloc.measurement.measure_ranges` without its
   own sync draw, plus :math:`c\,\theta_n(t_e)` of the node's clock), range differences
   to the reference;
6. the snapshot fix of every solver (:func:`hexloc.solvers.solve`) from the epoch's GPS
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
from hexloc.constants import SPEED_OF_LIGHT
from hexloc.flight.channel import LinkProcess, SpatialParams
from hexloc.flight.clock import ClockParams, ClockProcess, offset_std
from hexloc.flight.clock_ekf import ClockTdoaEkf
from hexloc.flight.stream import StreamFilter, StreamParams
from hexloc.flight.tracking import EkfParams, TdoaEkf
from hexloc.flight.trajectory import Trajectory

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

#: Per-node std a solver and its trackers weight with (see :mod:`hexloc.experiment.pipeline`).
WEIGHTS = ("equal", "rssi", "true")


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
    delta_los: float = 0.0
    mode: str = "paper"
    n_max: int = 20
    altitude_std: float = 1.0
    gps_std: float = math.sqrt(5.0)
    rssi_error_std_db: float = 0.0
    hysteresis_db: float | None = None
    clock_aware: bool = False
    spacing: float | None = None
    h_nominal: float | None = None
    epoch_block: int = 16

    def __post_init__(self) -> None:
        if isinstance(self.n_max, bool) or not isinstance(self.n_max, int) or self.n_max < 3:
            raise ValueError(f"n_max = {self.n_max!r} must be an integer >= 3")
        h = self.hysteresis_db
        if h is not None and not (isinstance(h, int | float) and math.isfinite(h) and h >= 0):
            raise ValueError(f"hysteresis_db = {h!r} must be a number >= 0 [dB] or None")
        b = self.epoch_block
        if isinstance(b, bool) or not isinstance(b, int) or b < 1:
            raise ValueError(f"epoch_block = {b!r} must be a positive integer")
        for name in ("altitude_std", "gps_std"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} = {v!r} must be a positive number [m]")
        if not (isinstance(self.rssi_error_std_db, int | float) and self.rssi_error_std_db >= 0):
            raise ValueError(f"rssi_error_std_db = {self.rssi_error_std_db!r} must be >= 0 [dB]")


def _azimuth_gap(positions: ArrayLike, mask: ArrayLike, uav: ArrayLike) -> NDArray[np.float64]:
    """Largest azimuth gap between the selected nodes seen from the UAV. [deg]

    :func:`hexloc.selection.geometry.azimuth_gap` with this module's argument order.

    Parameters
    ----------
    positions : array_like, [T, N, 3]
        Node positions. [m]
    mask : array_like of bool, [T, N]
        Selected nodes.
    uav : array_like, [T, 3]
        True UAV position. [m]

    Returns
    -------
    ndarray, [T]
        In (0, 360]; 360 for a single node, NaN for none. Above 180 every node lies in
        one half-plane through the UAV.
    """
    return selection.azimuth_gap(positions, uav, np.asarray(mask, dtype=bool))


def position_errors(
    estimate: ArrayLike, truth: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """3-D, horizontal and vertical errors ``[...]`` of estimates ``[..., 3]``. [m]"""
    d = np.asarray(estimate, dtype=float) - np.asarray(truth, dtype=float)
    return np.linalg.norm(d, axis=-1), np.hypot(d[..., 0], d[..., 1]), np.abs(d[..., 2])


@dataclass
class TrackBlock:
    r"""Per-epoch outputs of one (selector, solver) pair over a block of ``B`` epochs.

    Attributes
    ----------
    snapshot : ndarray, [T, B, 3]
        Snapshot fix (NaN where the solver found none). [m]
    snapshot_converged : ndarray of bool, [T, B]
    tracked : dict of str -> ndarray, [T, B, 3]
        Each tracker's position after the epoch's update. [m]
    tdoa_accepted : dict of str -> ndarray of bool, [T, B]
        The tracker's TDoA update was applied (False: gated, unusable, or epoch 0).
    nis : dict of str -> ndarray, [T, B]
        The tracker's normalised innovation squared (NaN at epoch 0). [-]
    resets : dict of str -> ndarray of bool, [T, B]
        The tracker restarted from the snapshot fix (see ``EkfParams.reset_after``).
    n_used, n_los : ndarray of int, [T, B]
        Selected nodes, and how many of them are in LOS.
    azimuth_gap : ndarray, [T, B]
        Of the selected nodes from the true position. [deg]
    crlb_3d : ndarray, [T, B]
        :math:`\sqrt{\mathrm{tr}\,\mathrm{CRLB}}` of the epoch's selected nodes at the true
        position, the bound of the snapshot fix (:func:`hexloc.bounds.tdoa_crlb_3d`); each
        node's std is its ranging std and its clock offset's std at that epoch
        (:func:`hexloc.flight.clock.offset_std`) in quadrature, whatever the solvers are
        told. [m]
    """

    snapshot: NDArray[np.float64]
    snapshot_converged: NDArray[np.bool_]
    tracked: dict[str, NDArray[np.float64]]
    tdoa_accepted: dict[str, NDArray[np.bool_]]
    nis: dict[str, NDArray[np.float64]]
    resets: dict[str, NDArray[np.bool_]]
    n_used: NDArray[np.int_]
    n_los: NDArray[np.int_]
    azimuth_gap: NDArray[np.float64]
    crlb_3d: NDArray[np.float64]


@dataclass
class FlightBlock:
    """Outputs of a block of consecutive epochs.

    Attributes
    ----------
    epochs : ndarray of int, [B]
    times : ndarray, [B]
        [s]
    truth : ndarray, [T, B, 3]
        [m]
    ref_changed : ndarray of bool, [T, B]
        The reference node differs from the previous epoch's (False at epoch 0).
    reference : ndarray of int, [T, B]
        Index of the reference node in the deployment.
    tracks : dict of (selector key, solver method, weights) -> TrackBlock
    """

    epochs: NDArray[np.int_]
    times: NDArray[np.float64]
    truth: NDArray[np.float64]
    ref_changed: NDArray[np.bool_]
    reference: NDArray[np.int_]
    tracks: dict[tuple[str, str, str], TrackBlock]


@dataclass
class FlightResult:
    """A whole flight batch: :class:`FlightBlock` fields concatenated over all epochs."""

    times: NDArray[np.float64]
    truth: NDArray[np.float64]
    ref_changed: NDArray[np.bool_]
    reference: NDArray[np.int_]
    tracks: dict[tuple[str, str, str], TrackBlock]

    def errors(
        self, key: tuple[str, str, str], tracker: str = "snapshot"
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """(error_3d, error_h, error_v), each ``[T, E]``, of ``"snapshot"`` or a tracker. [m]"""
        tb = self.tracks[key]
        est = tb.snapshot if tracker == "snapshot" else tb.tracked[tracker]
        return position_errors(est, self.truth)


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
    trackers : mapping of str -> EkfParams or StreamParams, optional
        Default ``{"ekf": EkfParams()}``; empty for snapshot fixes only. A
        :class:`~hexloc.flight.stream.StreamParams` runs the asynchronous filter of
        :mod:`hexloc.flight.stream` (the localizer's) on the epochs.
    """

    def __init__(
        self,
        nodes: ArrayLike,
        trajectory: Trajectory,
        scenario: FlightScenario | None = None,
        *,
        selectors: Sequence[SelectorSpec] | None = None,
        solvers: Sequence[SolverSpec] | None = None,
        trackers: Mapping[str, EkfParams] | None = None,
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
        self.trackers = dict(trackers) if trackers is not None else {"ekf": EkfParams()}
        keys = [s.key for s in self.selectors]
        if len(set(keys)) != len(keys):
            raise ValueError(f"selector labels must be unique, got {keys}")
        self._sel = [selection.get(s.name, **dict(s.params)) for s in self.selectors]

    # ------------------------------------------------------------------ helpers
    def _own_stds(self, ebno: NDArray, rssi_seen: NDArray, k: NDArray) -> tuple[NDArray, NDArray]:
        """(true std, rssi-predicted std) of the candidates' ranging alone, no clock term.
        [m]"""
        sc = self.sc
        mp = sc.measurement_params
        lp = sc.link_params
        lk = measurement.link_kwargs(lp)
        kw = {"bandwidth": lk["bandwidth"], "max_excess_delay": lk["max_excess_delay"]}
        own = measurement.range_error_std(mp, ebno, rician_k=k, **kw)
        snr_seen = rssi_seen - lp.noise_floor_dbm
        ebno_seen = 10.0 ** (snr_seen / 10.0) * lp.bandwidth * lp.duration
        pred = measurement.predicted_range_std(mp, ebno_seen, **kw)
        return own, pred

    def _stds(
        self, ebno: NDArray, rssi_seen: NDArray, k: NDArray, elapsed: NDArray
    ) -> tuple[NDArray, NDArray]:
        """(true std, rssi-predicted std) of the candidates, clock term included. [m]"""
        sc = self.sc
        mp = sc.measurement_params
        own, pred = self._own_stds(ebno, rssi_seen, k)
        if sc.clock_aware:
            clk = SPEED_OF_LIGHT * offset_std(sc.clock, mp.sync_std, elapsed)[:, None]
            return np.sqrt(own**2 + clk**2), np.sqrt(pred**2 + clk**2)
        return measurement.total_range_std(mp, own), measurement.total_range_std(mp, pred)

    def _track_step(
        self,
        f: TdoaEkf,
        dt: float,
        anchors: NDArray,
        rd: NDArray,
        std: NDArray,
        mask: NDArray,
        h_meas: NDArray,
        fix: NDArray,
    ) -> tuple[NDArray, NDArray, NDArray]:
        """One epoch of one tracker: predict, gated TDoA update, altimeter, track reset
        (:meth:`~hexloc.flight.tracking.TdoaEkf.step`).

        Returns (accepted, nis, reset), each ``[T]``.
        """
        return f.step(
            dt, anchors, rd, std, mask, h_meas, self.sc.altitude_std, fix, self.sc.gps_std
        )

    # ------------------------------------------------------------------ the run
    def blocks(self, rng: np.random.Generator) -> Iterator[FlightBlock]:
        """Run the flight and yield its outputs block by block."""
        sc = self.sc
        traj = self.traj
        n_t, n_e = traj.n_trials, traj.n_epochs
        m = self.nodes.shape[1]
        c = min(sc.n_max, m)
        mp = sc.measurement_params
        mp_no_sync = dataclasses.replace(mp, sync_std=0.0)
        lp = sc.link_params
        lk = measurement.link_kwargs(lp)
        links_proc = LinkProcess(
            self.nodes, lp, spatial=sc.spatial, delta_los=sc.delta_los, mode=sc.mode
        )
        clocks = ClockProcess(n_t, m, sc.clock, mp.sync_std)
        ref_node = np.full(n_t, -1)
        filters: dict[tuple, TdoaEkf | ClockTdoaEkf] = {}
        rows = np.arange(n_t)[:, None]
        hyst = sc.hysteresis_db is not None and sc.hysteresis_db > 0

        for b0 in range(0, n_e, sc.epoch_block):
            ep = np.arange(b0, min(b0 + sc.epoch_block, n_e))
            nb = ep.size
            per: dict[str, list[np.ndarray]] = {}

            # 1-2, 5: random draws, epoch by epoch.
            for e in ep:
                uav = traj.positions[:, e]
                links = links_proc.step(rng, uav)
                h_meas, x0 = measurement.side_information(
                    rng, uav, altitude_std=sc.altitude_std, gps_std=sc.gps_std
                )
                rssi_seen = links.rssi_dbm
                if sc.rssi_error_std_db > 0:
                    rssi_seen = rssi_seen + sc.rssi_error_std_db * rng.standard_normal(
                        rssi_seen.shape
                    )
                theta = clocks.step(rng, float(traj.times[e]))
                idx = np.argsort(-rssi_seen, axis=1, kind="stable")[:, :c]
                d3d = links.d3d[rows, idx]
                ebno = links.ebno[rows, idx]
                k_c = links.rician_k[rows, idx]
                tap_delays = tap_gains = None
                if mp.model == "waveform":
                    tap_delays, tap_gains = link.draw_taps(rng, k_c, lp)
                pseudo = measurement.measure_ranges(
                    rng, mp_no_sync, d3d, ebno, rician_k=k_c, tap_delays=tap_delays,
                    tap_gains=tap_gains, **lk,
                )  # fmt: skip
                pseudo = pseudo + SPEED_OF_LIGHT * theta[rows, idx]
                _append(
                    per,
                    uav=uav,
                    idx=idx,
                    rssi=rssi_seen[rows, idx],
                    pos=self.nodes[rows, idx],
                    ebno=ebno,
                    k=k_c,
                    los=links.los[rows, idx],
                    pseudo=pseudo,
                    h_meas=h_meas,
                    x0=x0,
                    elapsed=clocks.elapsed(float(traj.times[e])),
                )
            st = {name: np.concatenate(v, axis=0) for name, v in per.items()}  # [B*T, ...]

            # 3: ranging, weights, selector masks, batched over the block.
            d_rssi = link.rssi_ranging(st["rssi"], st["h_meas"], lp, mode=sc.mode)
            d_rssi = np.maximum.accumulate(d_rssi, axis=1)
            true_std, rssi_std = self._stds(st["ebno"], st["rssi"], st["k"], st["elapsed"])
            own_std = self._own_stds(st["ebno"], st["rssi"], st["k"])
            clock_trackers = any(getattr(p, "clock_states", False) for p in self.trackers.values())
            # The bound's std: ranging and the clock offset's actual spread at the epoch.
            clk = SPEED_OF_LIGHT * offset_std(sc.clock, mp.sync_std, st["elapsed"])[:, None]
            bound_std = np.sqrt(own_std[0] ** 2 + clk**2)
            inputs = selection.SelectionInputs(
                d_rssi=d_rssi,
                h_meas=st["h_meas"],
                positions=st["pos"],
                x0=st["x0"],
                range_std=rssi_std,
                altitude_std=sc.altitude_std,
                spacing=sc.spacing,
                h_true=sc.h_nominal,
                mode=sc.mode,
            )
            masks = [s.select(inputs) for s in self._sel]

            # 4: the reference, sequential over the epochs.
            ref_col = np.zeros((nb, n_t), dtype=np.intp)
            changed = np.zeros((nb, n_t), dtype=bool)
            refs = np.zeros((nb, n_t), dtype=np.intp)
            for j in range(nb):
                idx = per["idx"][j]
                col = np.zeros(n_t, dtype=np.intp)
                if hyst:
                    hit = idx == ref_node[:, None]
                    present = hit.any(axis=1)
                    jp = np.argmax(hit, axis=1)
                    r = per["rssi"][j]
                    stay = present & (r[:, 0] <= r[np.arange(n_t), jp] + sc.hysteresis_db)
                    col = np.where(stay, jp, 0)
                new = idx[np.arange(n_t), col]
                changed[j] = (ref_node >= 0) & (new != ref_node)
                ref_node = new
                ref_col[j] = col
                refs[j] = new
            rc = ref_col.reshape(-1)  # [B*T]

            # Order: reference first, then the other candidates in RSSI order.
            jj = np.arange(c - 1)
            order = np.concatenate([rc[:, None], jj + (jj >= rc[:, None])], axis=1)
            anchors = np.take_along_axis(st["pos"], order[..., None], axis=1)
            rd = measurement.range_differences(st["pseudo"], rc)
            ids_o = np.take_along_axis(st["idx"], order, axis=1)  # each column's node
            bound_o = np.take_along_axis(bound_std, order, axis=1)
            uav_b = st["uav"]
            tracks: dict[tuple[str, str, str], TrackBlock] = {}

            for spec, mask in zip(self.selectors, masks, strict=True):
                mask = mask.copy()
                missing = ~mask[np.arange(mask.shape[0]), rc]
                if np.any(missing):
                    # Replace the weakest selected node by the kept reference.
                    last = c - 1 - np.argmax(mask[:, ::-1], axis=1)
                    i = np.flatnonzero(missing)
                    mask[i, last[i]] = last[i] == 0
                    mask[i, rc[i]] = True
                mask_o = np.take_along_axis(mask, order, axis=1)
                n_used = mask.sum(axis=1)
                n_los = (st["los"] & mask).sum(axis=1)
                gap = _azimuth_gap(st["pos"], mask, uav_b)
                crlb = bounds.tdoa_crlb_3d(
                    anchors, uav_b, bound_o, mask_o[None], altitude_std=sc.altitude_std
                )[0]
                for sv in self.solvers:
                    w = _weights(sv.weights, true_std, rssi_std, mask, n_used)
                    w_o = np.take_along_axis(w, order, axis=1)
                    if clock_trackers:
                        w_own = _weights(sv.weights, *own_std, mask, n_used)
                        w_own_o = np.take_along_axis(w_own, order, axis=1)
                    sol = _solvers.solve(
                        sv.method,
                        anchors,
                        rd,
                        range_std=w_o,
                        x0=st["x0"],
                        altitude=st["h_meas"],
                        altitude_std=sc.altitude_std,
                        mask=mask_o,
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
                        n_used=_tb(n_used, nb, n_t),
                        n_los=_tb(n_los, nb, n_t),
                        azimuth_gap=_tb(gap, nb, n_t),
                        crlb_3d=_tb(crlb, nb, n_t),
                    )
                    # 6: trackers, sequential over the epochs.
                    for name, params in self.trackers.items():
                        flags = np.zeros((nb, n_t), dtype=bool)
                        out = [
                            np.empty((nb, n_t, 3)),
                            flags,
                            np.full((nb, n_t), np.nan),
                            flags.copy(),
                        ]
                        for j, e in enumerate(ep):
                            s = slice(j * n_t, (j + 1) * n_t)
                            fkey = (key, name)
                            if e == 0:
                                start = sol.position[s]
                                start = np.where(np.isfinite(start), start, st["x0"][s])
                                if isinstance(params, StreamParams):
                                    filters[fkey] = StreamFilter.from_position(
                                        start, sc.gps_std, params
                                    )
                                elif params.clock_states:
                                    filters[fkey] = ClockTdoaEkf.from_position(
                                        start, sc.gps_std, params, m, sc.clock, mp.sync_std,
                                        st["elapsed"][s],
                                    )  # fmt: skip
                                else:
                                    filters[fkey] = TdoaEkf.from_position(start, sc.gps_std, params)
                            elif getattr(params, "clock_states", False):
                                out[1][j], out[2][j], out[3][j] = filters[fkey].step(
                                    traj.times[e] - traj.times[e - 1], anchors[s], rd[s],
                                    w_own_o[s], mask_o[s], st["h_meas"][s], sc.altitude_std,
                                    sol.position[s], sc.gps_std, ids_o[s], st["elapsed"][s],
                                )  # fmt: skip
                            else:
                                step = self._track_step(
                                    filters[fkey], traj.times[e] - traj.times[e - 1],
                                    anchors[s], rd[s], w_o[s], mask_o[s], st["h_meas"][s],
                                    sol.position[s],
                                )  # fmt: skip
                                out[1][j], out[2][j], out[3][j] = step
                            out[0][j] = filters[fkey].position
                        tb.tracked[name] = out[0].transpose(1, 0, 2)
                        tb.tdoa_accepted[name] = out[1].T
                        tb.nis[name] = out[2].T
                        tb.resets[name] = out[3].T
                    tracks[key] = tb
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
        blocks = list(self.blocks(rng))

        def cat(arrs: list[np.ndarray]) -> np.ndarray:
            return np.concatenate(arrs, axis=1)

        tracks = {}
        for key in blocks[0].tracks:
            tbs = [b.tracks[key] for b in blocks]
            names = tbs[0].tracked.keys()
            tracks[key] = TrackBlock(
                snapshot=cat([t.snapshot for t in tbs]),
                snapshot_converged=cat([t.snapshot_converged for t in tbs]),
                tracked={n: cat([t.tracked[n] for t in tbs]) for n in names},
                tdoa_accepted={n: cat([t.tdoa_accepted[n] for t in tbs]) for n in names},
                nis={n: cat([t.nis[n] for t in tbs]) for n in names},
                resets={n: cat([t.resets[n] for t in tbs]) for n in names},
                n_used=cat([t.n_used for t in tbs]),
                n_los=cat([t.n_los for t in tbs]),
                azimuth_gap=cat([t.azimuth_gap for t in tbs]),
                crlb_3d=cat([t.crlb_3d for t in tbs]),
            )
        return FlightResult(
            times=self.traj.times,
            truth=self.traj.positions,
            ref_changed=cat([b.ref_changed for b in blocks]),
            reference=cat([b.reference for b in blocks]),
            tracks=tracks,
        )


def _weights(
    rule: str, true_std: NDArray, rssi_std: NDArray, mask: NDArray, n_used: NDArray
) -> NDArray:
    """The per-node std a solver weights with under ``rule`` (``true``: the true std;
    ``rssi``: the RSSI-predicted one; else the mean predicted std of the selected nodes
    for all), ``[B*T, C]``. [m]"""
    if rule == "true":
        return true_std
    if rule == "rssi":
        return rssi_std
    mean = np.where(mask, rssi_std, 0.0).sum(axis=1) / n_used
    return np.broadcast_to(mean[:, None], mask.shape)


def _append(store: dict[str, list[np.ndarray]], **arrays: np.ndarray) -> None:
    for name, v in arrays.items():
        store.setdefault(name, []).append(v)


def _tb(a: np.ndarray, nb: int, n_t: int) -> np.ndarray:
    """``[B*T, ...]`` (epoch-major) to ``[T, B, ...]``."""
    a = np.asarray(a)
    return np.swapaxes(a.reshape(nb, n_t, *a.shape[1:]), 0, 1)


def block_rows(block: FlightBlock, trial_start: int = 0) -> dict[str, np.ndarray]:
    """Flat per-epoch rows of a block: one per trial, epoch, (selector, solver) and tracker.

    The tracker column is ``"snapshot"`` for the per-epoch fix, else the tracker's name.
    Rows are ordered by (selector, solver), tracker, trial, epoch.

    Parameters
    ----------
    block : FlightBlock
    trial_start : int
        Global index of the block's first trial.

    Returns
    -------
    dict of str -> ndarray, each [R]
        ``selector``, ``solver``, ``weights``, ``tracker`` (str); ``trial``, ``epoch``,
        ``n_used``, ``n_los`` (int); ``t`` [s], ``error_3d``, ``error_h``, ``error_v`` [m],
        ``azimuth_gap`` [deg], ``crlb_3d`` [m] (float; the bound of the snapshot fix,
        :attr:`TrackBlock.crlb_3d`, NaN on a tracker's rows: a filter fuses epochs, the
        bound of one epoch is not its bound); ``ref_changed``, ``converged`` (bool: the
        snapshot solver converged, or the tracker's TDoA update was applied at that epoch).
    """
    n_t, n_b = block.ref_changed.shape
    trial = np.repeat(np.arange(trial_start, trial_start + n_t), n_b)
    epoch = np.tile(block.epochs, n_t)
    t = np.tile(block.times, n_t)
    cols: dict[str, list[np.ndarray]] = {}
    for (sel, method, weights), tb in block.tracks.items():
        estimates = [("snapshot", tb.snapshot, tb.snapshot_converged)]
        estimates += [(n, tb.tracked[n], tb.tdoa_accepted[n]) for n in tb.tracked]
        for name, est, flag in estimates:
            e3, eh, ev = position_errors(est, block.truth)
            n_r = n_t * n_b
            _append(
                cols,
                selector=np.full(n_r, sel, dtype=object),
                solver=np.full(n_r, method, dtype=object),
                weights=np.full(n_r, weights, dtype=object),
                tracker=np.full(n_r, name, dtype=object),
                trial=trial,
                epoch=epoch,
                t=t,
                error_3d=e3.ravel(),
                error_h=eh.ravel(),
                error_v=ev.ravel(),
                n_used=tb.n_used.ravel(),
                n_los=tb.n_los.ravel(),
                azimuth_gap=tb.azimuth_gap.ravel(),
                crlb_3d=tb.crlb_3d.ravel() if name == "snapshot" else np.full(n_r, np.nan),
                ref_changed=block.ref_changed.ravel(),
                converged=np.asarray(flag).ravel(),
            )
    return {k: np.concatenate(v) for k, v in cols.items()}


def simulate_flight(
    rng: np.random.Generator,
    nodes: ArrayLike,
    trajectory: Trajectory,
    scenario: FlightScenario | None = None,
    *,
    selectors: Sequence[SelectorSpec] | None = None,
    solvers: Sequence[SolverSpec] | None = None,
    trackers: Mapping[str, EkfParams] | None = None,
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
