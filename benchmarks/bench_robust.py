"""Cost and accuracy of the robust solvers (huber, tukey, fde) against gauss_newton.

Run from the repository root::

    .venv/bin/python benchmarks/bench_robust.py --quick     # ~10 s
    .venv/bin/python benchmarks/bench_robust.py             # 20000 trials

Scenario: the paper's geometry as in ``bench_solvers.py`` (hex lattice R = 90 m, the 12
nearest nodes, per-node std 2 m (d / 50 m)^1.25, altimeter 1 m, GPS guess), once without
bias and once with NLOS bias: each node independently NLOS with probability 0.3, its range
then too long by Exp(mean 10 m). Every solver gets the same inputs; all are compiled and
warmed up first, then timed side by side in one process (best of ``--repeats`` runs of the
whole batch). Reported per solver: time per solve and its ratio to gauss_newton (the target
is at most 4x), RMSE, p90 of the 3-D error, converged fraction, mean iterations and mean
nodes down-weighted or excluded.

Two more cases are in the pipeline's own shape: the inputs the engine's solve step gives a
solver (``hexloc.experiment.pipeline``), i.e. the 20 candidates of every trial padded with a
mask per selector (Algorithm 1's N and fixed N = 20 stacked, rssi weights), at h = 30 m,
R = 90 m, delta_los = -0.4, without and with NLOS bias of mean 10 m on the NLOS links (the
same trials). Time per solve there is per row of the stack (trials x masks).

Results go to stdout and ``benchmarks/out/robust.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench_solvers import scenario, timed  # noqa: E402

METHODS = ["gauss_newton", "pseudorange", "huber", "tukey", "fde"]
#: Target: a robust solve costs at most this many gauss_newton solves.
MAX_RATIO = 4.0


def with_nlos_bias(rng, inputs, truth, *, p_nlos=0.3, mean=10.0):
    """Add Exp(mean) excess range to each node's range with probability ``p_nlos``."""
    anchors = inputs["anchors"]
    t, n, _ = anchors.shape
    bias = np.where(rng.uniform(size=(t, n)) < p_nlos, rng.exponential(mean, (t, n)), 0.0)
    out = dict(inputs)
    out["range_diff"] = inputs["range_diff"] + bias[:, 1:] - bias[:, :1]
    return out


def pipeline_case(n_trials: int, seed: int, *, bias: float) -> tuple[dict, np.ndarray]:
    """The solve step's inputs for Algorithm 1 and fixed N = 20 (stacked, rssi weights) and
    the true positions, exactly as :func:`hexloc.experiment.pipeline.solve` builds them."""
    from hexloc.config import ScenarioConfig, SelectorConfig
    from hexloc.experiment import pipeline

    sc = ScenarioConfig.model_validate(
        {"h_uav": 30.0, "spacing": 90.0, "delta_los": -0.4, "measurement": {"nlos_bias_mean": bias}}
    )
    rng = np.random.default_rng(seed)
    st = pipeline.prepare_links(sc, n_trials, rng)
    cand = pipeline.rank_candidates(sc, st)
    meas = pipeline.measure(sc, cand, rng)
    sel = (SelectorConfig(name="alg1"), SelectorConfig(name="fixed", n=20))
    masks = pipeline.select(sel, pipeline.selection_inputs(sc, st, cand, meas))
    s = len(masks)

    def tile(a: np.ndarray) -> np.ndarray:
        return np.broadcast_to(a, (s, *a.shape)).reshape(s * a.shape[0], *a.shape[1:])

    inputs = dict(
        anchors=tile(cand.positions),
        range_diff=tile(meas.range_diff),
        range_std=tile(meas.rssi_std),
        x0=tile(st.x0),
        altitude=tile(st.h_meas),
        altitude_std=sc.altitude_std,
        mask=np.concatenate([m.mask for m in masks], axis=0),
    )
    return inputs, tile(st.uav)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="2000 trials, 3 repeats")
    ap.add_argument("--seed", type=int, default=20240602)
    ap.add_argument("--out", type=Path, default=HERE / "out" / "robust.json")
    args = ap.parse_args(argv)
    if args.quick:
        args.trials, args.repeats = 2000, 3

    from hexloc.solvers import solve, warm_up

    t0 = time.perf_counter()
    warm_up(METHODS)
    compile_s = time.perf_counter() - t0
    rng = np.random.default_rng(args.seed)
    clean, truth = scenario(rng, args.trials)
    cases = {
        "no_bias": (clean, truth),
        "nlos_bias_10m": (with_nlos_bias(rng, clean, truth), truth),
        "pipeline_no_bias": pipeline_case(args.trials, args.seed, bias=0.0),
        "pipeline_nlos_bias_10m": pipeline_case(args.trials, args.seed, bias=10.0),
    }
    report: dict = {
        "trials": args.trials,
        "repeats": args.repeats,
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count()},
        "warm_up_s": compile_s,
        "cases": {},
    }
    for case, (inputs, true_pos) in cases.items():
        rows = {}
        n_solves = true_pos.shape[0]
        for method in METHODS:
            dt, sol = timed(lambda m=method, kw=inputs: solve(m, **kw), args.repeats)
            err = np.linalg.norm(sol.position - true_pos, axis=1)
            ok = np.isfinite(err)
            rows[method] = {
                "us_per_solve": 1e6 * dt / n_solves,
                "rmse_m": float(np.sqrt(np.mean(err[ok] ** 2))),
                "p90_m": float(np.percentile(err[ok], 90)),
                "converged": float(np.mean(sol.converged)),
                "mean_iterations": float(np.mean(sol.iterations)),
                "mean_n_excluded": (
                    None if sol.n_excluded is None else float(np.mean(sol.n_excluded))
                ),
            }
        gn = rows["gauss_newton"]["us_per_solve"]
        for row in rows.values():
            row["ratio_to_gauss_newton"] = row["us_per_solve"] / gn
        report["cases"][case] = rows
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2))
    _print(report)
    return report


def _print(report: dict) -> None:
    w = sys.stdout.write
    w(
        f"{report['trials']} trials, best of {report['repeats']}; warm-up (compile or cache "
        f"load) {report['warm_up_s']:.1f} s\n"
    )
    for case, rows in report["cases"].items():
        w(f"\n{case}\n")
        w(
            f"{'solver':14s} {'us/solve':>9s} {'x GN':>6s} {'RMSE m':>8s} {'p90 m':>8s} "
            f"{'conv':>7s} {'iters':>6s} {'excl':>6s}\n"
        )
        for name, r in rows.items():
            excl = "-" if r["mean_n_excluded"] is None else f"{r['mean_n_excluded']:.2f}"
            w(
                f"{name:14s} {r['us_per_solve']:9.2f} {r['ratio_to_gauss_newton']:6.2f} "
                f"{r['rmse_m']:8.3f} {r['p90_m']:8.3f} {r['converged']:7.4f} "
                f"{r['mean_iterations']:6.1f} {excl:>6s}\n"
            )
    worst = max(
        r["ratio_to_gauss_newton"]
        for rows in report["cases"].values()
        for n, r in rows.items()
        if n in ("huber", "tukey", "fde")
    )
    verdict = "met" if worst <= MAX_RATIO else "NOT met"
    w(f"\nworst robust/gauss_newton cost ratio {worst:.2f} (target <= {MAX_RATIO:g}: {verdict})\n")


if __name__ == "__main__":
    main()
