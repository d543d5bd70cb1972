"""Engine benchmarks (issue 5): pipeline throughput, Dask scaling, peak memory.

1. Full pipeline (deployment -> links -> RSSI ranging -> Algorithm 1 -> `crb` TDoA ->
   `gauss_newton` with `rssi` weights, 20 candidate nodes, h = 30 m, R = 90 m), through the
   runner with the local executor on all cores: trials/s for the whole run and for the
   chunks alone (without process start-up).
2. Dask: a 20,000-trial sweep on a LocalCluster with 1 worker and with 2 workers.
3. Peak memory (max RSS of any process of the run, from getrusage of waited-for children)
   for `hexloc run` at two trial counts a decade apart: chunks stream to disk, so it should
   not grow with the trial count.

Run: ``.venv/bin/python benchmarks/bench_engine.py [--quick]``; results are printed and
written to ``benchmarks/out/engine.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from hexloc.experiment import parse_config, run
from hexloc.experiment.executors import DaskExecutor, LocalExecutor
from hexloc.experiment.runner import plan, run_task

ROOT = Path(__file__).resolve().parent
OUT = ROOT / "out"


def config(trials: int, chunk: int = 5000) -> dict:
    return {
        "name": "bench",
        "seed": 1,
        "trials": trials,
        "chunk_size": chunk,
        "rng_block": 500,
        "scenario": {"h_uav": 30.0, "spacing": 90.0, "n_max": 20},
        "experiments": [
            {
                "name": "pipeline",
                "selectors": [{"name": "alg1"}],
                "solvers": [{"method": "gauss_newton", "weights": "rssi"}],
            }
        ],
    }


def chunk_rate(trials: int) -> float:
    cfg = parse_config(config(trials, chunk=trials))
    task = plan(cfg, cfg.experiments[0])[0]
    run_task(task)  # warm caches (eta table, imports)
    t0 = time.perf_counter()
    run_task(task)
    return trials / (time.perf_counter() - t0)


def timed_run(cfg: dict, executor) -> float:
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        run(parse_config(cfg), Path(d) / "run", executor=executor)
        return time.perf_counter() - t0


def peak_rss(trials: int) -> float:
    """Max RSS [MiB] of any process of a `hexloc run` subprocess (and its workers)."""
    with tempfile.TemporaryDirectory() as d:
        cfg = Path(d) / "c.toml"
        import tomli_w

        cfg.write_text(tomli_w.dumps(config(trials)))
        code = (
            "import resource, subprocess, sys;"
            "subprocess.run(sys.argv[1:], check=True, stdout=subprocess.DEVNULL);"
            "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)"
        )
        hexloc = [
            sys.executable,
            "-m",
            "hexloc",
            "run",
            str(cfg),
            "--out",
            str(Path(d) / "o"),
            "--no-figures",
        ]
        out = subprocess.run(
            [sys.executable, "-c", code, *hexloc], capture_output=True, text=True, check=True
        )
        return int(out.stdout.strip().splitlines()[-1]) / 1024.0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="smaller sizes")
    args = ap.parse_args()
    n = 20_000 if args.quick else 100_000
    res: dict = {"cores": os.cpu_count()}

    res["chunk_trials_per_s_1core"] = chunk_rate(5000)
    print(f"one chunk of 5000 trials, one core: {res['chunk_trials_per_s_1core']:,.0f} trials/s")

    ex = LocalExecutor()
    dt = timed_run(config(n), ex)
    ex.close()
    res["local_all_cores"] = {"trials": n, "seconds": dt, "trials_per_s": n / dt}
    print(
        f"local executor, {os.cpu_count()} workers, {n} trials: {n / dt:,.0f} trials/s "
        f"({dt:.2f} s incl. worker start-up)"
    )

    times = {}
    for w in (1, 2):
        with DaskExecutor(workers=w) as dex:
            timed_run(config(2000, 1000), dex)  # warm the workers
            times[w] = timed_run(config(20_000, 2500), dex)
        print(
            f"dask LocalCluster, {w} worker(s), 20000 trials: {times[w]:.2f} s "
            f"({20_000 / times[w]:,.0f} trials/s)"
        )
    res["dask"] = {
        "seconds_1_worker": times[1],
        "seconds_2_workers": times[2],
        "speedup": times[1] / times[2],
    }
    print(f"dask speed-up 2 vs 1 workers: {times[1] / times[2]:.2f}x")

    small, big = (10_000, 100_000) if args.quick else (20_000, 200_000)
    rss = {small: peak_rss(small), big: peak_rss(big)}
    res["peak_rss_mib"] = {str(k): v for k, v in rss.items()}
    print(f"peak RSS: {small} trials {rss[small]:.0f} MiB, {big} trials {rss[big]:.0f} MiB")

    OUT.mkdir(exist_ok=True)
    (OUT / "engine.json").write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
