"""Speed of node selection, and how Algorithm 1's steps behave on the paper's inputs.

Builds (trials x 61 nodes) inputs the way the experiment layer does: a 4-ring hexagonal grid
(61 nodes), the UAV in the R/2 disc, links and RSSI from :mod:`hexloc.link` (nominal
channel, Delta_LOS = 0), RSSI ranging with the altimeter reading, and the ``crb`` model's
predicted range std from the RSSI-based SNR. Then times, best of ``--repeat`` runs:

* ``alg1``: :func:`hexloc.selection.rssi_optimum_finder` on the full ``(T, 61)`` distances
  (it sorts and keeps N_m = 20 itself);
* every registered selector on the prepared ``(T, 20)`` candidates (``crlb_greedy`` the one
  that matters).

It also reports, per (h, R) of the paper's Setup 1, how often step 4's branch
``mean(T2) > 0`` fires and the mean counts N_opt (step 3), N_opt_c (step 4) and the final N.
Prints a table and writes ``benchmarks/out/selection.json``.

    python benchmarks/bench_selection.py [--trials 20000] [--repeat 3] [--seed 1]
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

from hexloc import deployment, link, measurement
from hexloc import selection as sel

OUT = Path(__file__).resolve().parent / "out" / "selection.json"
RINGS = 4  # 61 nodes
ALTITUDE_STD = 1.0  # [m]
GPS_STD = np.sqrt(5.0)  # [m]


def make_inputs(rng: np.random.Generator, n_trials: int, spacing: float, h: float) -> dict:
    """Per-trial RSSI distances (T, 61) and the prepared selection inputs (T, 20)."""
    lp = link.LinkParams()
    mp = measurement.MeasurementParams()
    grid = deployment.hex_grid(spacing, RINGS)
    nodes = deployment.draw_nodes(rng, grid, n_trials)
    uav = deployment.draw_uav(rng, n_trials, spacing=spacing, height=h)
    links = link.draw_links(rng, nodes, uav, lp)
    h_meas, x0 = measurement.side_information(rng, uav, altitude_std=ALTITUDE_STD, gps_std=GPS_STD)
    d_rssi = link.rssi_ranging(links.rssi_dbm, h_meas, lp)
    ebno_seen = 10.0 ** (links.snr_db / 10.0) * lp.bandwidth * lp.duration
    lk = measurement.link_kwargs(lp)
    std = measurement.total_range_std(
        mp,
        measurement.predicted_range_std(
            mp, ebno_seen, bandwidth=lk["bandwidth"], max_excess_delay=lk["max_excess_delay"]
        ),
    )
    inputs, _ = sel.prepare_inputs(
        d_rssi,
        h_meas,
        n_max=20,
        positions=nodes,
        x0=x0,
        range_std=std,
        altitude_std=ALTITUDE_STD,
        spacing=spacing,
        h_true=h,
    )
    return {"d_rssi": d_rssi, "h_meas": h_meas, "inputs": inputs}


def best_of(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=20000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--stats-trials", type=int, default=5000)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)

    # Speed, on h = 25 m, R = 90 m.
    data = make_inputs(rng, args.trials, 90.0, 25.0)
    d_rssi, h_meas, inputs = data["d_rssi"], data["h_meas"], data["inputs"]
    sel.rssi_optimum_finder(d_rssi[:10], h_meas[:10])  # build the eta table once
    speed = {}
    t = best_of(lambda: sel.rssi_optimum_finder(d_rssi, h_meas), args.repeat)
    speed["alg1_full"] = {"seconds": t, "us_per_trial": 1e6 * t / args.trials}
    selectors = {
        "fixed": {"n": 10},
        "alg1": {},
        "empirical": {"table": 10},
        "objective": {},
        "crlb_greedy": {},
    }
    sizes = {}
    for name, params in selectors.items():
        s = sel.get(name, **params)
        t = best_of(lambda s=s: s(inputs), args.repeat)
        speed[name] = {"seconds": t, "us_per_trial": 1e6 * t / args.trials}
        sizes[name] = float(s(inputs).sum(axis=1).mean())

    # Algorithm 1's steps on the paper's Setup 1 configurations.
    steps = []
    for h in (20.0, 30.0):
        for spacing in (60.0, 90.0, 120.0):
            d = make_inputs(rng, args.stats_trials, spacing, h)
            det = sel.rssi_optimum_finder_details(d["d_rssi"], d["h_meas"])
            steps.append(
                {
                    "h": h,
                    "spacing": spacing,
                    "frac_mean_t2_positive": float(np.mean(det.t2_mean > 0)),
                    "mean_n_opt_raw": float(det.n_opt_raw.mean()),
                    "mean_n_opt_compensated": float(det.n_opt_compensated.mean()),
                    "mean_n_opt": float(det.n_opt.mean()),
                    "frac_clamped_low": float(
                        np.mean((det.n_opt_raw + det.n_opt_compensated + 1) // 2 < 3)
                    ),
                    "frac_clamped_high": float(
                        np.mean((det.n_opt_raw + det.n_opt_compensated + 1) // 2 > 20)
                    ),
                }
            )

    print(f"selection on ({args.trials}, 61) inputs, best of {args.repeat}")
    print(f"{'selector':<14}{'s total':>10}{'us/trial':>10}{'mean N':>8}")
    for name, v in speed.items():
        n = sizes.get(name, sizes.get("alg1") if name == "alg1_full" else float("nan"))
        print(f"{name:<14}{v['seconds']:>10.3f}{v['us_per_trial']:>10.2f}{n:>8.2f}")
    print("\nAlgorithm 1 steps (nominal channel)")
    print(
        f"{'h':>5}{'R':>6}{'P(mean T2>0)':>14}{'N_opt':>7}{'N_opt_c':>9}{'N':>6}{'<3':>6}{'>20':>6}"
    )
    for r in steps:
        print(
            f"{r['h']:>5.0f}{r['spacing']:>6.0f}{r['frac_mean_t2_positive']:>14.3f}"
            f"{r['mean_n_opt_raw']:>7.2f}{r['mean_n_opt_compensated']:>9.2f}"
            f"{r['mean_n_opt']:>6.2f}{r['frac_clamped_low']:>6.3f}{r['frac_clamped_high']:>6.3f}"
        )
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(
        json.dumps(
            {
                "trials": args.trials,
                "nodes": int(d_rssi.shape[1]),
                "candidates": int(inputs.n_candidates),
                "repeat": args.repeat,
                "seed": args.seed,
                "machine": platform.platform(),
                "python": platform.python_version(),
                "numpy": np.__version__,
                "speed": speed,
                "mean_selected": sizes,
                "alg1_steps": steps,
            },
            indent=2,
        )
        + "\n"
    )
    print(f"\nwrote {OUT}")


if __name__ == "__main__":
    main()
