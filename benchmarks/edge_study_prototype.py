"""Prototype of the edge study: error versus UAV offset, RSSI rule versus geometry rule.

Uses the library stages directly (not the experiment engine), in the engine's order:
a K-ring hex grid, node heights U(0, 5) m, the UAV in the R/2 disc moved by
``offset x r_K`` along the +x lattice axis (``deployment.draw_uav(..., offset=...)``),
links and RSSI, the 20 strongest candidates, RSSI ranging with the altimeter reading,
one ``crb`` measurement per candidate (optionally with an NLOS excess range), the
predicted (``rssi``) range std, then every selector's mask solved by ``gauss_newton``
with ``rssi`` weights. Selectors:

* ``alg1``: Algorithm 1's N, the nearest N by RSSI;
* ``alg1_geometry``: the same N per trial, chosen by the CRLB trace at the GPS guess;
* ``crlb_greedy``: its own N, chosen by the CRLB trace;
* ``alg1_los``: Algorithm 1's N, preferring candidates whose RSSI looks line-of-sight;
* ``fixed N``: the nearest N for the fixed counts given (default 6 and 20).

Prints, per offset and selector, the mean N, RMSE and p90 of the horizontal error, the
mean azimuth gap (true UAV), the share of one-sided trials (gap > 180 deg) and the mean
number of selected NLOS links; RMSE and p90 over the solves that returned a position,
the share that did not in the last column.

    python benchmarks/edge_study_prototype.py [--trials 400] [--quick] [--nlos-bias 0]
        [--delta-los 0] [--offsets 0 0.5 1]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from hexloc import deployment, link, measurement, selection, solvers
from hexloc.selection import geometry as sg

ALTITUDE_STD = 1.0  # [m]
GPS_STD = np.sqrt(5.0)  # [m]
N_CAND = 20  # candidates ranged (N_m)
OFFSETS = (0.0, 0.25, 0.5, 0.75, 1.0, 1.25)  # [r_K]


def simulate(rng, t, *, offset, h, spacing, rings, fixed, nlos_bias, delta_los=0.0):
    """Horizontal errors, N, azimuth gaps per selector for one offset."""
    lp = link.LinkParams()
    mp = measurement.MeasurementParams(nlos_bias_mean=nlos_bias)
    grid = deployment.hex_grid(spacing, rings)
    nodes = deployment.draw_nodes(rng, grid, t)
    uav = deployment.draw_uav(rng, t, spacing, h, layout=grid, offset=offset)
    links = link.draw_links(rng, nodes, uav, lp, delta_los=delta_los, taps=False)
    h_meas, x0 = measurement.side_information(rng, uav, altitude_std=ALTITUDE_STD, gps_std=GPS_STD)
    idx = np.argsort(-links.rssi_dbm, axis=1, kind="stable")[:, :N_CAND]

    def take(a):
        return np.take_along_axis(a, idx.reshape(idx.shape + (1,) * (a.ndim - 2)), axis=1)

    d_rssi = np.maximum.accumulate(link.rssi_ranging(take(links.rssi_dbm), h_meas, lp), axis=1)
    pos, ebno = take(nodes), take(links.ebno)
    lk = measurement.link_kwargs(lp)
    pseudo = measurement.measure_ranges(rng, mp, take(links.d3d), ebno, los=take(links.los), **lk)
    range_diff = pseudo[:, 1:] - pseudo[:, :1]
    snr_seen = take(links.rssi_dbm) - lp.noise_floor_dbm
    ebno_seen = 10.0 ** (snr_seen / 10.0) * lp.bandwidth * lp.duration
    std_kw = {"bandwidth": lk["bandwidth"], "max_excess_delay": lk["max_excess_delay"]}
    rssi_std = measurement.total_range_std(
        mp, measurement.predicted_range_std(mp, ebno_seen, **std_kw)
    )
    inputs = selection.SelectionInputs(
        d_rssi=d_rssi,
        h_meas=h_meas,
        positions=pos,
        x0=x0,
        range_std=rssi_std,
        altitude_std=ALTITUDE_STD,
        spacing=spacing,
        h_true=h,
    )
    masks = {
        "alg1": selection.get("alg1").select(inputs),
        "alg1_geometry": selection.get("alg1_geometry").select(inputs),
        "crlb_greedy": selection.get("crlb_greedy").select(inputs),
        "alg1_los": selection.get("alg1_los").select(inputs),
    }
    for n in fixed:
        masks[f"fixed {n}"] = selection.get("fixed", n=n).select(inputs)
    out = {}
    for name, mask in masks.items():
        sol = solvers.solve(
            "gauss_newton",
            pos,
            range_diff,
            range_std=rssi_std,
            x0=x0,
            altitude=h_meas,
            altitude_std=ALTITUDE_STD,
            mask=mask,
        )
        e_h = np.linalg.norm(sol.position[:, :2] - uav[:, :2], axis=1)
        out[name] = {
            "n": mask.sum(axis=1),
            "n_nlos": (mask & ~take(links.los)).sum(axis=1),
            "e_h": e_h,
            "gap": sg.azimuth_gap(pos, uav, mask),
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=400)
    ap.add_argument("--quick", action="store_true", help="100 trials")
    ap.add_argument("--h", type=float, default=30.0, help="UAV height [m]")
    ap.add_argument("--spacing", type=float, default=90.0, help="grid spacing R [m]")
    ap.add_argument("--rings", type=int, default=4)
    ap.add_argument("--fixed", type=int, nargs="*", default=[6, 20])
    ap.add_argument("--nlos-bias", type=float, default=0.0, help="NLOS bias mean [m]")
    ap.add_argument("--delta-los", type=float, default=0.0, help="LOS probability change")
    ap.add_argument("--offsets", type=float, nargs="*", default=list(OFFSETS))
    ap.add_argument("--seed", type=int, default=12)
    args = ap.parse_args()
    t = 100 if args.quick else args.trials
    print(
        f"h = {args.h:g} m, R = {args.spacing:g} m, K = {args.rings}, {t} trials, "
        f"gauss_newton/rssi, delta_los {args.delta_los:g}, NLOS bias mean {args.nlos_bias:g} m"
    )
    print(
        f"{'offset':>6}  {'selector':<14} {'mean N':>6} {'RMSE_h':>7} {'p90_h':>7} "
        f"{'gap':>6} {'1-sided':>7} {'n_nlos':>6} {'failed':>6}"
    )
    start = time.perf_counter()
    for i, off in enumerate(args.offsets):
        rng = np.random.default_rng([args.seed, i])
        res = simulate(
            rng,
            t,
            offset=off,
            h=args.h,
            spacing=args.spacing,
            rings=args.rings,
            fixed=args.fixed,
            nlos_bias=args.nlos_bias,
            delta_los=args.delta_los,
        )
        for name, r in res.items():
            ok = np.isfinite(r["e_h"])  # a solve that failed returns NaN: counted apart
            e = r["e_h"][ok]
            print(
                f"{off:>6.2f}  {name:<14} {r['n'].mean():>6.1f} {np.sqrt(np.mean(e**2)):>7.2f} "
                f"{np.percentile(e, 90):>7.2f} {r['gap'].mean():>6.1f} "
                f"{np.mean(r['gap'] > sg.ONE_SIDED_GAP):>7.2f} {r['n_nlos'].mean():>6.2f} "
                f"{1 - ok.mean():>6.3f}"
            )
    print(f"({time.perf_counter() - start:.1f} s)")


if __name__ == "__main__":
    main()
