"""One batch of trials through the whole pipeline, as a short sequence of named steps.

:func:`simulate` runs, for one chunk (:class:`ChunkSpec`):

1. :func:`prepare_links` - deployment, UAV (:func:`hexloc.deployment.draw_uav` with the
   scenario's placement, ``uav_offset``, ``uav_bearing``, ``uav_area_scale``), links, the
   UAV's side information and the RSSI it sees (:mod:`hexloc.deployment`,
   :func:`hexloc.link.draw_links`, :func:`hexloc.measurement.side_information`,
   :func:`hexloc.link.read_rssi`; the nodes from :mod:`hexloc.experiment.chunk`);
2. :func:`rank_candidates` - the ``C`` strongest nodes and their RSSI distances
   (:func:`hexloc.selection.rank_by_rssi`, :func:`hexloc.selection.candidate_distances`);
3. :func:`measure` - one measurement per candidate link, shared by every selector and
   solver, and the per-node std of the ``true`` and ``rssi`` weights
   (:func:`hexloc.measurement.links.measure_links`,
   :func:`~hexloc.measurement.links.ranging_stds`,
   :func:`~hexloc.measurement.range_differences`);
4. :func:`select` - every selector's mask (:func:`hexloc.selection.get`); evaluation
   selectors (``oracle``, ``empirical``, see :mod:`hexloc.experiment.evaluation`) are left
   to the later steps;
5. :func:`solve` - per solver, every mask at once (:func:`hexloc.solvers.solve`);
6. :func:`score` - the row columns of :mod:`hexloc.experiment.schema`, with the bound
   (:func:`hexloc.bounds.tdoa_crlb`) per distinct mask; the oracle's rows are picked from
   the fixed-N rows.

Paired comparison: within a sweep point, every selector and solver sees the same
deployment, links and measurements of a trial. The reference is candidate 0, the strongest
RSSI, which every selector keeps.

Weights are the per-node range std a solver is given:

``equal``
    Every selected node gets the same std, the mean of the RSSI-predicted std over the
    selected nodes of that trial (the paper's analysis: the position variance proportional
    to the squared mean std over N). The TDoA solution is then the unweighted one; the
    common value only balances the TDoA term against the altimeter prior.
``rssi``
    The measurement model's prediction from the UAV's RSSI-based E/N0 estimate.
``true``
    The model's own std (an oracle).

A flight (:mod:`hexloc.flight.simulate`) runs the same stage functions per epoch.

The position bound stored with every row (``crlb_3d``) is sqrt(trace CRLB) at the true
position with the model's own std of the selected nodes and the altimeter prior
(:func:`hexloc.bounds.tdoa_crlb_3d`, compiled).

Adding a row column: declare it in :data:`hexloc.experiment.schema.ROW_COLUMNS` and add its
array to the dict :func:`score` (per mask: :func:`_mask_stats`) returns.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pyarrow as pa

from hexloc import bounds, deployment, link, measurement, selection, solvers
from hexloc.config import (
    FlightConfig,
    ScenarioConfig,
    SelectorConfig,
    SolverConfig,
    TrackerConfig,
    axis_columns,
)
from hexloc.experiment import evaluation, schema
from hexloc.experiment.chunk import draw_nodes, expand_selectors, layout, row_constants
from hexloc.measurement import links as measure_links

__all__ = [
    "STEPS",
    "Candidates",
    "ChunkSpec",
    "LinkStage",
    "Mask",
    "Measured",
    "Solved",
    "draw_nodes",
    "expand_selectors",
    "layout",
    "measure",
    "oracle_rows",
    "prepare_links",
    "rank_candidates",
    "score",
    "select",
    "selection_inputs",
    "simulate",
    "solve",
]

#: The named steps of :func:`simulate`, in order.
STEPS = ("prepare_links", "rank_candidates", "measure", "select", "solve", "score")

_ = evaluation  # the oracle is registered on import


@dataclass(frozen=True)
class ChunkSpec:
    """What a chunk simulates: a scenario, its selectors and solvers, and which trials."""

    experiment: str
    point: int
    scenario: ScenarioConfig
    axes: dict[str, Any]
    selectors: tuple[SelectorConfig, ...]
    solvers: tuple[SolverConfig, ...]
    trial_start: int
    n_trials: int
    #: (solver, weights) -> {(h_uav, spacing): N} for the ``empirical`` selector.
    empirical: dict[tuple[str, str], dict[tuple[float, float], int]] | None = None
    #: A flight experiment's flight and trackers (:mod:`hexloc.experiment.flight_pipeline`).
    flight: FlightConfig | None = None
    trackers: tuple[TrackerConfig, ...] = ()


# ----------------------------------------------------------------------------------------
# The steps
# ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LinkStage:
    """Every node of the deployment, ``[T, M]`` arrays.

    Attributes
    ----------
    nodes : ndarray, [T, M, 3]
    uav : ndarray, [T, 3]
        True UAV position. [m]
    links : hexloc.link.Links
    h_meas : ndarray, [T]
        Altimeter reading. [m]
    x0 : ndarray, [T, 3]
        GPS initial guess. [m]
    rssi_seen : ndarray, [T, M]
        The RSSI the UAV measures (with its RSSI error). [dBm]
    """

    nodes: np.ndarray
    uav: np.ndarray
    links: link.Links
    h_meas: np.ndarray
    x0: np.ndarray
    rssi_seen: np.ndarray


def prepare_links(sc: ScenarioConfig, n_trials: int, rng: np.random.Generator) -> LinkStage:
    """Draw the deployment, the UAV, its links and side information (in this order)."""
    lp = sc.link_params()
    xy, centre = layout(sc)
    nodes = draw_nodes(sc, n_trials, rng)
    uav = deployment.draw_uav(
        rng,
        n_trials,
        spacing=sc.spacing,
        height=sc.h_uav,
        center=centre,
        placement=sc.uav_placement,
        offset=sc.uav_offset,
        bearing=sc.uav_bearing,
        layout=xy,
        area_scale=sc.uav_area_scale,
    )
    links = link.draw_links(
        rng, nodes, uav, lp, delta_los=sc.delta_los, mode=sc.channel_mode, taps=False
    )
    h_meas, x0 = measurement.side_information(
        rng, uav, altitude_std=sc.altitude_std, gps_std=sc.gps_std
    )
    rssi_seen = link.read_rssi(rng, links.rssi_dbm, sc.rssi_error_std_db)
    return LinkStage(nodes, uav, links, h_meas, x0, rssi_seen)


@dataclass(frozen=True)
class Candidates:
    """The ``C`` candidates of every trial, strongest RSSI first; ``[T, C]`` arrays.

    Attributes
    ----------
    index : ndarray of int, [T, C]
        Node index of each candidate.
    d_rssi : ndarray, [T, C]
        RSSI distance, non-decreasing along the candidate axis. [m]
    positions : ndarray, [T, C, 3]
    d3d, ebno, rician_k, los, snr_db, rssi_seen : ndarray, [T, C]
        The candidate links' true range [m], E/N0 [-], K [-], LOS state, SNR [dB] and
        the RSSI the UAV sees [dBm].
    """

    index: np.ndarray
    d_rssi: np.ndarray
    positions: np.ndarray
    d3d: np.ndarray
    ebno: np.ndarray
    rician_k: np.ndarray
    los: np.ndarray
    snr_db: np.ndarray
    rssi_seen: np.ndarray

    def take(self, a: np.ndarray) -> np.ndarray:
        """The candidates' entries of a node array ``[T, M, ...]``."""
        idx = self.index
        return np.take_along_axis(a, idx.reshape(idx.shape + (1,) * (a.ndim - 2)), axis=1)


def rank_candidates(sc: ScenarioConfig, st: LinkStage) -> Candidates:
    """The ``n_max`` strongest nodes by RSSI and their RSSI distances (only they are
    ranged: the mean path-loss model is increasing in distance)."""
    lp = sc.link_params()
    idx = selection.rank_by_rssi(st.rssi_seen, sc.n_max)

    def take(a: np.ndarray) -> np.ndarray:
        return np.take_along_axis(a, idx.reshape(idx.shape + (1,) * (a.ndim - 2)), axis=1)

    seen = take(st.rssi_seen)
    d_rssi = selection.candidate_distances(seen, st.h_meas, lp, mode=sc.channel_mode)
    lk = st.links
    return Candidates(
        index=idx,
        d_rssi=d_rssi,
        positions=take(st.nodes),
        d3d=take(lk.d3d),
        ebno=take(lk.ebno),
        rician_k=take(lk.rician_k),
        los=take(lk.los),
        snr_db=take(lk.snr_db),
        rssi_seen=seen,
    )


@dataclass(frozen=True)
class Measured:
    """One measurement per candidate link and the std the weights use.

    Attributes
    ----------
    range_diff : ndarray, [T, C-1]
        Range differences to candidate 0. [m]
    true_std, rssi_std : ndarray, [T, C]
        The model's own total std and the UAV's prediction from its E/N0 estimate, both
        with the clock sync error. [m]
    """

    range_diff: np.ndarray
    true_std: np.ndarray
    rssi_std: np.ndarray


def measure(sc: ScenarioConfig, cand: Candidates, rng: np.random.Generator) -> Measured:
    """Measure every candidate link once (taps drawn only for the ``waveform`` model)."""
    lp, mp = sc.link_params(), sc.measurement_params()
    pseudo = measure_links.measure_links(
        rng, mp, lp, cand.d3d, cand.ebno, cand.rician_k, los=cand.los
    )
    own, predicted = measure_links.ranging_stds(mp, lp, cand.ebno, cand.rician_k, cand.rssi_seen)
    true_std = measurement.total_range_std(mp, own)
    rssi_std = measurement.total_range_std(mp, predicted)
    return Measured(measurement.range_differences(pseudo), true_std, rssi_std)


@dataclass(frozen=True)
class Mask:
    """One selector's choice: the row label, ``n_fixed`` (None for dynamic rules) and the
    mask ``[T, C]``."""

    selector: str
    n_fixed: int | None
    mask: np.ndarray


def selection_inputs(
    sc: ScenarioConfig, st: LinkStage, cand: Candidates, meas: Measured
) -> selection.SelectionInputs:
    """What every selector sees (the predicted std, never the truth)."""
    return selection.SelectionInputs(
        d_rssi=cand.d_rssi,
        h_meas=st.h_meas,
        positions=cand.positions,
        x0=st.x0,
        range_std=meas.rssi_std,
        altitude_std=sc.altitude_std,
        spacing=sc.spacing,
        h_true=sc.h_uav,
        mode=sc.channel_mode,
    )


def select(specs: tuple[SelectorConfig, ...], inputs: selection.SelectionInputs) -> list[Mask]:
    """The masks every solver shares, one per selector and per fixed N; evaluation
    selectors are evaluated later (the empirical N depends on the solver, the oracle on
    the results)."""
    return [
        Mask(s.name, n, selection.get(s.name, **params)(inputs))
        for s, n, params in expand_selectors(specs)
        if s.evaluation is None
    ]


def _empirical_mask(
    spec: ChunkSpec, sel: SelectorConfig, sv: SolverConfig, inputs: selection.SelectionInputs
) -> Mask:
    table = (spec.empirical or {}).get((sv.method, sv.weights))
    if not table:
        given = sel.params.get("table")
        if given is None:
            raise ValueError(
                f"selector 'empirical' has no table for {sv.method}/{sv.weights} "
                "(its source has not run with that solver)"
            )
        table = given
    return Mask(sel.name, None, selection.get(sel.name, table=table)(inputs))


@dataclass(frozen=True)
class Solved:
    """One solver over the stacked masks ``[S*T]`` (mask-major)."""

    solver: SolverConfig
    masks: list[Mask]
    solution: solvers.Solution


def solve(
    sv: SolverConfig,
    masks: list[Mask],
    st: LinkStage,
    cand: Candidates,
    meas: Measured,
    altitude_std: float,
    mean_rssi_std: np.ndarray,
) -> Solved:
    """Run one solver on every mask at once, weighted as ``sv.weights`` says.

    ``mean_rssi_std`` ``[S*T]`` is each row's mean predicted std over its selected nodes
    (the ``equal`` weight)."""
    s = len(masks)
    stacked = np.concatenate([m.mask for m in masks], axis=0)  # [S*T, C]

    def tile(a: np.ndarray) -> np.ndarray:
        return np.broadcast_to(a, (s, *a.shape)).reshape(s * a.shape[0], *a.shape[1:])

    w = measure_links.weight_std(sv.weights, meas.true_std, meas.rssi_std, mean_rssi_std)
    if w.shape[0] != stacked.shape[0]:
        w = tile(w)
    sol = solvers.solve(
        sv.method,
        tile(cand.positions),
        tile(meas.range_diff),
        range_std=w,
        x0=tile(st.x0),
        altitude=tile(st.h_meas),
        altitude_std=altitude_std,
        mask=stacked,
        **sv.options,
    )
    return Solved(sv, masks, sol)


def _mask_stats(
    sc: ScenarioConfig, st: LinkStage, cand: Candidates, meas: Measured, mask: np.ndarray
) -> dict[str, np.ndarray]:
    """Row columns that depend on the mask only (computed once per distinct mask)."""
    crlb_3d = bounds.tdoa_crlb_3d(
        cand.positions, st.uav, meas.true_std, mask[None], altitude_std=sc.altitude_std
    )[0]
    n_used = mask.sum(axis=1)
    return {
        "n_used": n_used,
        "crlb_3d": crlb_3d,
        "n_los": (cand.los & mask).sum(axis=1),
        "n_nlos": (~cand.los & mask).sum(axis=1),
        "mean_snr_db": np.where(mask, cand.snr_db, 0.0).sum(axis=1) / n_used,
        "mean_rssi_std": measure_links.mean_selected_std(meas.rssi_std, mask),
        "azimuth_gap": selection.azimuth_gap(cand.positions, st.uav, mask),
    }


#: ``n_excluded`` of a solver that does not down-weight or exclude nodes (stored as null:
#: such a solver made no decision about outliers, which is not the same as 0).
NO_EXCLUSION = -1


def _n_excluded(sol: solvers.Solution, n_rows: int) -> np.ndarray:
    """Per row, the nodes a robust solver down-weighted or excluded; :data:`NO_EXCLUSION`
    for the others."""
    if sol.n_excluded is None:
        return np.full(n_rows, NO_EXCLUSION, dtype=np.int64)
    return np.asarray(sol.n_excluded, dtype=np.int64)


def score(
    solved: Solved,
    per_mask: list[dict[str, np.ndarray]],
    st: LinkStage,
    cand: Candidates,
    trials: np.ndarray,
) -> dict[str, np.ndarray]:
    """The row columns of one solver's rows ``[S*T]``."""
    t = trials.size
    s = len(solved.masks)
    sol = solved.solution

    def tile(a: np.ndarray) -> np.ndarray:
        return np.broadcast_to(a, (s, *a.shape)).reshape(s * a.shape[0], *a.shape[1:])

    err = sol.position - tile(st.uav)
    delta = np.min(deployment.horizontal_distances(st.nodes, st.uav), axis=1)
    per_row = {k: np.concatenate([m[k] for m in per_mask]) for k in per_mask[0]}
    return {
        "selector": np.repeat(np.array([m.selector for m in solved.masks], dtype=object), t),
        "n_fixed": np.repeat(
            np.array([-1 if m.n_fixed is None else m.n_fixed for m in solved.masks]), t
        ),
        "solver": np.full(s * t, solved.solver.method, dtype=object),
        "weights": np.full(s * t, solved.solver.weights, dtype=object),
        "trial": np.tile(trials, s),
        "n_used": per_row["n_used"],
        "error_3d": np.linalg.norm(err, axis=1),
        "error_h": np.linalg.norm(err[:, :2], axis=1),
        "error_v": np.abs(err[:, 2]),
        "converged": sol.converged,
        "iterations": sol.iterations,
        "cost": sol.cost,
        "crlb_3d": per_row["crlb_3d"],
        "n_los": per_row["n_los"],
        "n_nlos": per_row["n_nlos"],
        "n_excluded": _n_excluded(sol, s * t),
        "mean_snr_db": per_row["mean_snr_db"],
        "ref_snr_db": tile(cand.snr_db[:, 0]),
        "uav_delta": tile(delta),
        "gps_error_3d": tile(np.linalg.norm(st.x0 - st.uav, axis=1)),
        "azimuth_gap": per_row["azimuth_gap"],
    }


def oracle_rows(block: dict[str, np.ndarray], n_trials: int, label: str) -> dict[str, np.ndarray]:
    """Per trial, the fixed-N row with the lowest finite error of one solver's rows."""
    sel = block["selector"].reshape(-1, n_trials)[:, 0]
    fixed = np.flatnonzero(sel == "fixed")
    e = block["error_3d"].reshape(-1, n_trials)[fixed]
    best = np.argmin(np.where(np.isfinite(e), e, np.inf), axis=0)
    rows = fixed[best] * n_trials + np.arange(n_trials)
    pick = {k: v[rows] for k, v in block.items()}
    pick["selector"] = np.full(n_trials, label, dtype=object)
    pick["n_fixed"] = np.full(n_trials, -1)
    return pick


# ----------------------------------------------------------------------------------------
# The sequence
# ----------------------------------------------------------------------------------------


@dataclass
class _Rows:
    columns: dict[str, list[np.ndarray]] = field(default_factory=dict)

    def add(self, block: dict[str, np.ndarray]) -> None:
        for k, v in block.items():
            self.columns.setdefault(k, []).append(np.asarray(v))

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.concatenate(v) for k, v in self.columns.items()}


def simulate(spec: ChunkSpec, rng: np.random.Generator) -> pa.Table:
    """Simulate ``spec.n_trials`` trials and return their per-trial rows.

    Parameters
    ----------
    spec : ChunkSpec
    rng : numpy.random.Generator
        Usually a :class:`hexloc.experiment.rng.BlockGenerator`; every draw has the trial
        axis first.

    Returns
    -------
    pyarrow.Table
        One row per trial, selector (fixed N counted separately) and solver, with the
        columns of :func:`hexloc.experiment.schema.schema`; for a flight, one row per
        trial, epoch, selector, solver and estimate
        (:func:`hexloc.experiment.flight_pipeline.simulate_flight_chunk`).
    """
    if spec.flight is not None:
        from hexloc.experiment import flight_pipeline

        return flight_pipeline.simulate_flight_chunk(spec, rng)
    sc = spec.scenario
    st = prepare_links(sc, spec.n_trials, rng)
    cand = rank_candidates(sc, st)
    meas = measure(sc, cand, rng)
    inputs = selection_inputs(sc, st, cand, meas)
    shared = select(spec.selectors, inputs)
    trials = np.arange(spec.trial_start, spec.trial_start + spec.n_trials)
    empirical = [s for s in spec.selectors if s.evaluation == "empirical"]
    oracle = [s for s in spec.selectors if s.evaluation == "oracle"]

    stats: dict[object, dict[str, np.ndarray]] = {}  # per distinct mask

    def mask_stats(key: object, mask: np.ndarray) -> dict[str, np.ndarray]:
        if key not in stats:
            stats[key] = _mask_stats(sc, st, cand, meas, mask)
        return stats[key]

    rows = _Rows()
    for sv in spec.solvers:
        masks = list(shared)
        keys: list[object] = list(range(len(shared)))
        for e in empirical:
            masks.append(_empirical_mask(spec, e, sv, inputs))
            keys.append((e.name, sv.method, sv.weights))
        per_mask = [mask_stats(k, m.mask) for k, m in zip(keys, masks, strict=True)]
        mean_std = np.concatenate([m["mean_rssi_std"] for m in per_mask])
        solved = solve(sv, masks, st, cand, meas, sc.altitude_std, mean_std)
        block = score(solved, per_mask, st, cand, trials)
        rows.add(block)
        for o in oracle:
            rows.add(oracle_rows(block, spec.n_trials, o.name))

    constants = {
        **row_constants(spec.experiment, spec.point, sc),
        "uav_offset": sc.uav_offset,
    }
    return schema.to_table(constants, rows.arrays(), axis_columns(sc, spec.axes))
