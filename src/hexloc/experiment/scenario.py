"""One batch of trials through the whole pipeline, evaluated with every selector and solver.

deployment -> links -> UAV side information -> RSSI ranging -> candidates -> TDoA
measurement (once per trial, for all candidates) -> every selector's mask -> every solver
on the stacked masks -> errors, bounds, and the per-trial rows.

Paired comparison: within a sweep point, every selector and solver sees the same
deployment, links and measurements of a trial. Measurements are made for all ``C``
candidates once; a selector only chooses which of them the solver uses. The reference is
candidate 0, the strongest RSSI, which every selector keeps.

Weights (SPEC section 6) are the per-node range std a solver is given:

``equal``
    Every selected node gets the same std, the mean of the RSSI-predicted std over the
    selected nodes of that trial (the paper's analysis: sigma_theta^2 proportional to the
    squared mean sigma over N). The TDoA solution is then the unweighted one; the common
    value only balances the TDoA term against the altimeter prior.
``rssi``
    The measurement model's prediction from the UAV's RSSI-based SNR estimate.
``true``
    The model's own std (an oracle).

The position bound stored with every row (``crlb_3d``) is sqrt(trace CRLB) at the true
position with the model's own std of the selected nodes and the altimeter prior.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
import pyarrow as pa

from hexloc import bounds, deployment, link, measurement, selection, solvers
from hexloc.experiment.config import (
    ScenarioConfig,
    SelectorConfig,
    SolverConfig,
    axis_columns,
)

__all__ = ["ChunkSpec", "link_params", "measurement_params", "simulate"]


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


def link_params(sc: ScenarioConfig) -> link.LinkParams:
    lc = sc.link
    return link.LinkParams(
        fc=lc.fc,
        tx_power_dbm=lc.tx_power_dbm,
        noise_floor_dbm=lc.noise_floor_dbm,
        bandwidth=lc.bandwidth,
        signal_duration=lc.signal_duration,
        rician_k_range=(lc.rician_k_min, lc.rician_k_max),
        n_paths=lc.n_paths,
        max_excess_delay=lc.max_excess_delay,
        shadowing=lc.shadowing,
    )


def measurement_params(sc: ScenarioConfig) -> measurement.MeasurementParams:
    """The config's measurement table holds exactly the fields of MeasurementParams."""
    return measurement.MeasurementParams(**sc.measurement.model_dump())


@lru_cache(maxsize=16)
def _layout(
    spacing: float, rings: int | None, layout: str | None, n_max: int
) -> tuple[np.ndarray, tuple[float, float]]:
    """Node layout and the centre of the UAV disc: the hex grid's centre node, or for a
    custom layout the node nearest to the layout's horizontal centroid."""
    if layout is not None:
        xy = deployment.as_layout(layout)
        centroid = xy[:, :2].mean(axis=0)
        c = xy[np.argmin(np.hypot(*(xy[:, :2] - centroid).T)), :2]
        return xy, (float(c[0]), float(c[1]))
    k = rings if rings is not None else deployment.default_rings(n_max)
    return deployment.hex_grid(spacing, k), (0.0, 0.0)


def _selector_masks(
    specs: tuple[SelectorConfig, ...], inputs: selection.SelectionInputs
) -> list[tuple[str, int | None, np.ndarray]]:
    """(selector label, n_fixed, mask [T, C]) for every selector the solvers share.

    The oracle is derived from the fixed-N results and the empirical mask depends on the
    solver (its N comes from that solver's results), so neither is built here.
    """
    out = []
    for s in specs:
        if s.name in ("oracle", "empirical"):
            continue
        if s.name == "fixed":
            for n in s.fixed_ns:
                out.append(("fixed", n, selection.get_selector("fixed", n=n).select(inputs)))
            continue
        kw: dict[str, Any] = {k: getattr(s, k) for k in ("n_min", "n_cap") if getattr(s, k)}
        if s.name == "crlb_greedy" and s.min_gain is not None:
            kw["min_gain"] = s.min_gain
        out.append((s.name, None, selection.get_selector(s.name, **kw).select(inputs)))
    return out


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
        One row per trial, selector (fixed N counted separately) and solver.
    """
    sc = spec.scenario
    t = spec.n_trials
    lp = link_params(sc)
    mp = measurement_params(sc)
    mode = sc.channel_mode

    # Deployment and links (all M nodes).
    layout, centre = _layout(sc.spacing, sc.rings, sc.layout, sc.n_max)
    if layout.shape[1] == 3:
        nodes = np.broadcast_to(layout, (t, *layout.shape)).copy()
    else:
        nodes = deployment.draw_nodes(
            rng, layout, t, height_range=(sc.node_height_min, sc.node_height_max)
        )
    uav = deployment.draw_uav(rng, t, spacing=sc.spacing, height=sc.h_uav, center=centre)
    links = link.draw_links(rng, nodes, uav, lp, delta_los=sc.delta_los, mode=mode, taps=False)
    h_meas, x0 = measurement.side_information(
        rng, uav, altitude_std=sc.altitude_std, gps_std=sc.gps_std
    )
    rssi_seen = links.rssi_dbm
    if sc.rssi_error_std_db > 0:
        rssi_seen = rssi_seen + sc.rssi_error_std_db * rng.standard_normal(rssi_seen.shape)
    # Candidates: the C strongest by RSSI. The mean path-loss model is increasing in
    # distance, so this is the C nearest by RSSI distance; only they are ranged.
    c = min(sc.n_max, rssi_seen.shape[1])
    idx = np.argsort(-rssi_seen, axis=1, kind="stable")[:, :c]

    def take(a: np.ndarray) -> np.ndarray:
        return np.take_along_axis(a, idx.reshape(idx.shape + (1,) * (a.ndim - 2)), axis=1)

    d_rssi = link.rssi_ranging(take(rssi_seen), h_meas, lp, mode=mode)
    # Equal RSSIs map to equal distances up to the root finder's tolerance; keep the
    # candidate axis non-decreasing exactly.
    d_rssi = np.maximum.accumulate(d_rssi, axis=1)

    pos = take(nodes)
    d3d = take(links.d3d)
    ebno = take(links.ebno)
    k_c = take(links.rician_k)
    los_c = take(links.los)
    snr_c = take(links.snr_db)
    lk = measurement.link_kwargs(lp)

    # Multipath taps matter only to the waveform receiver: drawn for the candidates alone.
    tap_delays = tap_gains = None
    if mp.model == "waveform":
        tap_delays, tap_gains = link.draw_taps(rng, k_c, lp)

    # One measurement per candidate link, shared by every selector and solver.
    pseudo = measurement.measure_ranges(
        rng, mp, d3d, ebno, rician_k=k_c, tap_delays=tap_delays, tap_gains=tap_gains, **lk
    )
    range_diff = pseudo[:, 1:] - pseudo[:, :1]
    std_kw = {"bandwidth": lk["bandwidth"], "max_excess_delay": lk["max_excess_delay"]}
    true_std = measurement.total_range_std(
        mp, measurement.range_error_std(mp, ebno, rician_k=k_c, **std_kw)
    )
    snr_seen = take(rssi_seen) - lp.noise_floor_dbm
    ebno_seen = 10.0 ** (snr_seen / 10.0) * lp.bandwidth * lp.duration
    rssi_std = measurement.total_range_std(
        mp, measurement.predicted_range_std(mp, ebno_seen, **std_kw)
    )

    inputs = selection.SelectionInputs(
        d_rssi=d_rssi,
        h_meas=h_meas,
        positions=pos,
        x0=x0,
        range_std=rssi_std,
        altitude_std=sc.altitude_std,
        spacing=sc.spacing,
        h_true=sc.h_uav,
        mode=mode,
    )
    shared = _selector_masks(spec.selectors, inputs)
    empirical = any(x.name == "empirical" for x in spec.selectors)
    oracle = any(x.name == "oracle" for x in spec.selectors)
    delta = np.min(np.hypot(*(nodes[:, :, :2] - uav[:, None, :2]).transpose(2, 0, 1)), axis=1)
    gps_error = np.linalg.norm(x0 - uav, axis=1)
    trials = np.arange(spec.trial_start, spec.trial_start + t)

    # Per-mask statistics, computed once per distinct mask (empirical masks are per solver).
    stats_cache: dict[object, dict[str, np.ndarray]] = {}

    def mask_stats(key: object, mask: np.ndarray) -> dict[str, np.ndarray]:
        if key not in stats_cache:
            crlb = bounds.tdoa_crlb(pos, uav, true_std, altitude_std=sc.altitude_std, mask=mask)
            with np.errstate(invalid="ignore"):
                crlb_3d = np.sqrt(np.trace(crlb, axis1=1, axis2=2))
            n_used = mask.sum(axis=1)
            stats_cache[key] = {
                "n_used": n_used,
                "crlb_3d": crlb_3d,
                "n_los": (los_c & mask).sum(axis=1),
                "mean_snr_db": np.where(mask, snr_c, 0.0).sum(axis=1) / n_used,
                "mean_rssi_std": np.where(mask, rssi_std, 0.0).sum(axis=1) / n_used,
            }
        return stats_cache[key]

    cols: dict[str, list[np.ndarray]] = {}

    def add(**kw: np.ndarray) -> None:
        for k, v in kw.items():
            cols.setdefault(k, []).append(np.asarray(v))

    for sv in spec.solvers:
        chosen = list(shared)
        if empirical:
            table = (spec.empirical or {}).get((sv.method, sv.weights))
            if not table:
                raise ValueError(
                    f"selector 'empirical' has no table for {sv.method}/{sv.weights} "
                    "(its source has not run with that solver)"
                )
            mask = selection.get_selector("empirical", table=table).select(inputs)
            chosen.append(("empirical", None, mask))
        s = len(chosen)
        keys = [*range(len(shared)), ("empirical", sv.method, sv.weights)]
        stats = [mask_stats(k, m) for k, (_, _, m) in zip(keys, chosen, strict=False)]
        masks = np.concatenate([m for _, _, m in chosen], axis=0)  # [S*T, C]

        def tile(a: np.ndarray, s: int = s) -> np.ndarray:
            return np.broadcast_to(a, (s, *a.shape)).reshape(s * a.shape[0], *a.shape[1:])

        if sv.weights == "true":
            w = tile(true_std)
        elif sv.weights == "rssi":
            w = tile(rssi_std)
        else:
            mean_pred = np.concatenate([st["mean_rssi_std"] for st in stats])
            w = np.broadcast_to(mean_pred[:, None], masks.shape)
        sol = solvers.solve(
            sv.method,
            tile(pos),
            tile(range_diff),
            range_std=w,
            x0=tile(x0),
            altitude=tile(h_meas),
            altitude_std=sc.altitude_std,
            mask=masks,
            **sv.options,
        )
        err = sol.position - tile(uav)
        e3 = np.linalg.norm(err, axis=1)
        per_row = {k: np.concatenate([st[k] for st in stats]) for k in stats[0]}
        block = {
            "selector": np.repeat(np.array([lab for lab, _, _ in chosen], dtype=object), t),
            "n_fixed": np.repeat(np.array([-1 if n is None else n for _, n, _ in chosen]), t),
            "solver": np.full(s * t, sv.method, dtype=object),
            "weights": np.full(s * t, sv.weights, dtype=object),
            "trial": np.tile(trials, s),
            "n_used": per_row["n_used"],
            "error_3d": e3,
            "error_h": np.linalg.norm(err[:, :2], axis=1),
            "error_v": np.abs(err[:, 2]),
            "converged": sol.converged,
            "iterations": sol.iterations,
            "cost": sol.cost,
            "crlb_3d": per_row["crlb_3d"],
            "n_los": per_row["n_los"],
            "mean_snr_db": per_row["mean_snr_db"],
            "ref_snr_db": tile(snr_c[:, 0]),
            "uav_delta": tile(delta),
            "gps_error_3d": tile(gps_error),
        }
        add(**block)
        if oracle:
            # Per trial, the fixed N with the lowest error for this solver (an upper bound
            # on any selector that picks a number of nearest nodes).
            fixed = [i for i, (lab, _, _) in enumerate(chosen) if lab == "fixed"]
            e = e3.reshape(s, t)[fixed]
            best = np.argmin(np.where(np.isfinite(e), e, np.inf), axis=0)
            rows = np.asarray(fixed)[best] * t + np.arange(t)
            pick = {k: v[rows] for k, v in block.items()}
            pick["selector"] = np.full(t, "oracle", dtype=object)
            pick["n_fixed"] = np.full(t, -1)
            add(**pick)

    base = {
        "experiment": spec.experiment,
        "point": spec.point,
        "h_uav": sc.h_uav,
        "spacing": sc.spacing,
        "delta_los": sc.delta_los,
        "channel_mode": mode,
        "measurement": sc.measurement.model,
    }
    data: dict[str, Any] = {k: np.concatenate(v) for k, v in cols.items()}
    n_rows = len(data["trial"])
    table_cols: dict[str, Any] = {k: pa.array(np.full(n_rows, v)) for k, v in base.items()}
    for name, value in axis_columns(sc, spec.axes).items():
        if name not in table_cols:
            table_cols[name] = pa.array(np.full(n_rows, value))
    for k, v in data.items():
        if k == "n_fixed":
            table_cols[k] = pa.array(v, mask=v < 0, type=pa.int16())
        elif v.dtype == object:
            table_cols[k] = pa.array(v.astype(str))
        elif k in ("n_used", "n_los", "iterations"):
            table_cols[k] = pa.array(v.astype(np.int32))
        else:
            table_cols[k] = pa.array(v)
    return pa.table(table_cols)
