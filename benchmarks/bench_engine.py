"""Engine benchmarks: constant cost per chunk, small chunks, worker scaling, parent load.

Every ratio is measured side by side in one run of this script (same machine, same load):

1. **Run size.** Per-trial cost of a run of N and of 5 N trials (N = 40,000 in 1000-trial
   chunks; ``--quick`` 4,000 in 200-trial chunks), 2 local workers. The store's work per
   chunk does not grow with the run, so the ratio should be about 1.
2. **Small chunks.** The same trials in 50-trial and in 1000-trial chunks, 2 local
   workers: per-trial time ratio (fixed overhead per chunk = extra time / extra chunks).
3. **Local workers.** 1 vs 2 local worker processes on a many-chunk run (100,000 trials in
   2,000 chunks of 50; ``--quick`` 20,000 in 400), and what bounds more workers: the
   parent's CPU per submission against one worker's time per submission.
4. **Dask workers.** 1 vs 2 workers of the engine's local TLS cluster, same run.
5. **Parent load.** A large run in 50-trial chunks with the cheapest meaningful scenario
   (one fixed selector, gauss_newton, crb), 2 local workers: CPU seconds of the parent
   process (all its threads) over the wall time (1,000,000 trials in 20,000 chunks;
   ``--quick`` 100,000), also without the final summary (which reads every row once).
6. **Where a small chunk's time goes**, in one process: the pipeline
   (``scenario.simulate``) of one chunk alone, the worker's Parquet encoding, and the
   parent's store write (file + journal line), per 50-trial chunk; and the same chunks
   as the runner submits them (grouped and computed together), per chunk.

Scenarios 1-4 use five selector masks (fixed N = 4, 8, 12, Algorithm 1, CRLB greedy) and
gauss_newton with rssi weights at h = 30 m, R = 90 m.

Run: ``.venv/bin/python benchmarks/bench_engine.py [--quick]``; results are printed and
written to ``benchmarks/out/engine.json``. The full version takes about five minutes on two
cores; ``--quick`` about one.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

from hexloc import results
from hexloc.experiment import parse_config, run, runner
from hexloc.experiment.executors import DaskExecutor, LocalExecutor
from hexloc.experiment.pipeline import simulate
from hexloc.experiment.rng import scenario_key
from hexloc.experiment.runner import _rng, plan, run_tasks
from hexloc.experiment.store import RunStore, encode_table

ROOT = Path(__file__).resolve().parent
OUT = ROOT / "out"

FIVE = [{"name": "fixed", "n": [4, 8, 12]}, {"name": "alg1"}, {"name": "crlb_greedy"}]
CHEAP = [{"name": "fixed", "n": [8]}]


def config(trials: int, chunk: int, selectors: list[dict]) -> dict:
    return {
        "name": "bench",
        "seed": 1,
        "trials": trials,
        "chunk_size": chunk,
        "rng_block": 50,
        "scenario": {"h_uav": 30.0, "spacing": 90.0, "n_max": 20},
        "experiments": [
            {
                "name": "pipeline",
                "selectors": selectors,
                "solvers": [{"method": "gauss_newton", "weights": "rssi"}],
            }
        ],
    }


_summary_cpu: list[float] = []
_summarize = results.summary_step


def _timed_summarize(*args, **kwargs):
    c0 = time.process_time()
    try:
        return _summarize(*args, **kwargs)
    finally:
        _summary_cpu.append(time.process_time() - c0)


def timed_run(cfg: dict, executor) -> dict:
    """Wall time, parent CPU time and per-trial time of one run into a fresh directory;
    the parent's CPU share of the chunk loop and of the final summary apart."""
    with tempfile.TemporaryDirectory() as d:
        _summary_cpu.clear()
        c0, t0 = time.process_time(), time.perf_counter()
        run(parse_config(cfg), Path(d) / "run", executor=executor, summarize=_timed_summarize)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    n = cfg["trials"]
    return {
        "trials": n,
        "chunk_size": cfg["chunk_size"],
        "chunks": -(-n // cfg["chunk_size"]),
        "seconds": wall,
        "us_per_trial": wall / n * 1e6,
        "parent_cpu_seconds": cpu,
        "parent_cpu_share": cpu / wall,
        "parent_cpu_seconds_summary": sum(_summary_cpu),
        "parent_cpu_share_without_summary": (cpu - sum(_summary_cpu)) / wall,
    }


def local(workers: int) -> LocalExecutor:
    ex = LocalExecutor(workers)
    timed_run(config(200, 50, CHEAP), ex)  # start the pool and warm its caches
    return ex


def chunk_profile(n_chunks: int = 40) -> dict:
    """Per 50-trial chunk, in this process: pipeline, Parquet encoding, store write
    (CPU time of this process, which a loaded machine disturbs less than wall time)."""
    cfg = parse_config(config(50 * n_chunks, 50, FIVE))
    tasks = plan(cfg, cfg.experiments[0])
    key = scenario_key(tasks[0].spec.scenario.model_dump(mode="json"))
    simulate(tasks[0].spec, _rng(tasks[0], key))  # warm caches
    t_sim = t_enc = t_write = 0.0
    with tempfile.TemporaryDirectory() as d:
        store = RunStore(Path(d) / "run")
        store.open(cfg, resume=False)
        for t in tasks:
            t0 = time.process_time()
            table = simulate(t.spec, _rng(t, key))
            t1 = time.process_time()
            data = encode_table(table)
            t2 = time.process_time()
            store.write_chunk(t.key, "pipeline", t.spec.point, t.chunk, data, rows=len(table))
            t3 = time.process_time()
            t_sim, t_enc, t_write = t_sim + t1 - t0, t_enc + t2 - t1, t_write + t3 - t2
        store.close()
    n = len(tasks)
    return {
        "simulate_ms": t_sim / n * 1e3,
        "encode_parquet_ms": t_enc / n * 1e3,
        "store_write_ms": t_write / n * 1e3,
    }


def in_process_chunk_ratio(trials: int) -> dict:
    """CPU time per trial of whole submissions (pipeline, encoding, CRC) run in this
    process as a 2-worker run groups them, 50- vs 1000-trial chunks: the chunk-size ratio
    without any executor or load noise."""
    out = {}
    for chunk in (50, 1000):
        cfg = parse_config(config(trials, chunk, FIVE))
        tasks = plan(cfg, cfg.experiments[0])
        run_tasks(tuple(tasks[:1]))
        c0 = time.process_time()
        for batch in runner._batches(tasks, 2):  # submissions as a 2-worker run makes them
            run_tasks(batch)
        out[f"us_per_trial_{chunk}"] = (time.process_time() - c0) / trials * 1e6
    out["ratio"] = out["us_per_trial_50"] / out["us_per_trial_1000"]
    out["overhead_ms_per_chunk"] = (out["us_per_trial_50"] - out["us_per_trial_1000"]) * 50 / 1e3
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="smaller sizes (about two minutes)")
    args = ap.parse_args()
    q = args.quick
    n = 4_000 if q else 40_000
    many = 20_000 if q else 100_000  # the many-chunk runs: 400 or 2,000 chunks of 50 trials
    big = 100_000 if q else 1_000_000  # the parent-load run: 2,000 or 20,000 chunks
    res: dict = {"cores": os.cpu_count(), "quick": q}

    res["chunk_profile"] = p = chunk_profile(20 if q else 100)
    print(
        "one 50-trial chunk (5 masks, gauss_newton): simulate {simulate_ms:.2f} ms, "
        "Parquet encoding {encode_parquet_ms:.2f} ms, store write {store_write_ms:.2f} ms".format(
            **p
        )
    )

    res["chunk_size_in_process"] = r = in_process_chunk_ratio(2_000 if q else 20_000)
    print(
        f"in one process (CPU time): 50-trial chunks {r['us_per_trial_50']:.1f} us/trial, "
        f"1000-trial {r['us_per_trial_1000']:.1f}: ratio {r['ratio']:.2f}, "
        f"{r['overhead_ms_per_chunk']:.2f} ms per chunk"
    )

    ex2 = local(2)
    big_chunk = 200 if q else 1000  # enough chunks to keep both workers busy
    a = timed_run(config(n, big_chunk, FIVE), ex2)
    b = timed_run(config(5 * n, big_chunk, FIVE), ex2)
    res["run_size"] = {"small": a, "large": b, "ratio": b["us_per_trial"] / a["us_per_trial"]}
    print(
        f"run size: {a['us_per_trial']:.1f} us/trial at {n} trials, "
        f"{b['us_per_trial']:.1f} at {5 * n}: ratio {res['run_size']['ratio']:.2f} "
        "(target <= 1.15)"
    )

    s50 = timed_run(config(n, 50, FIVE), ex2)
    s1k = timed_run(config(n, 1000, FIVE), ex2)
    extra = (s50["seconds"] - s1k["seconds"]) / (s50["chunks"] - s1k["chunks"])
    res["chunk_size"] = {
        "chunks_50": s50,
        "chunks_1000": s1k,
        "ratio": s50["us_per_trial"] / s1k["us_per_trial"],
        "overhead_ms_per_chunk_wall_2_workers": extra * 1e3,
        "overhead_ms_per_chunk_cpu": extra * 2 * 1e3,
    }
    print(
        f"chunk size: 50-trial chunks {s50['us_per_trial']:.1f} us/trial, 1000-trial "
        f"{s1k['us_per_trial']:.1f}: ratio {res['chunk_size']['ratio']:.2f} (target <= 1.25), "
        f"about {extra * 2e3:.2f} ms per extra chunk of one worker's time"
    )

    ex1 = local(1)
    one = timed_run(config(many, 50, FIVE), ex1)
    two = timed_run(config(many, 50, FIVE), ex2)
    ex1.close()
    res["local_workers"] = {"one": one, "two": two, "speedup": one["seconds"] / two["seconds"]}
    # Beyond two workers the parent is the shared resource: its CPU per submission against
    # one worker's time per submission bounds how many workers it can keep busy.
    many_cfg = parse_config(config(many, 50, FIVE))
    subs = len(list(runner._batches(runner.plan(many_cfg, many_cfg.experiments[0]), 2)))
    parent_per_sub = (two["parent_cpu_seconds"] - two["parent_cpu_seconds_summary"]) / subs
    worker_per_sub = one["seconds"] / subs
    res["local_workers"]["submissions"] = subs
    res["local_workers"]["parent_ms_per_submission"] = parent_per_sub * 1e3
    res["local_workers"]["worker_ms_per_submission"] = worker_per_sub * 1e3
    res["local_workers"]["workers_one_parent_can_feed"] = worker_per_sub / parent_per_sub
    print(
        f"local workers, {many // 50} chunks: 2 vs 1 = {res['local_workers']['speedup']:.2f}x "
        f"(target >= 1.7); {subs} submissions of {worker_per_sub * 1e3:.0f} ms of one worker, "
        f"{parent_per_sub * 1e3:.2f} ms of the parent each: one parent feeds about "
        f"{worker_per_sub / parent_per_sub:.0f} workers"
    )

    times = {}
    for w in (1, 2):
        with DaskExecutor(workers=w) as dex:
            timed_run(config(200, 50, CHEAP), dex)  # warm the workers
            times[w] = timed_run(config(many, 50, FIVE), dex)
    res["dask_workers"] = {
        "one": times[1],
        "two": times[2],
        "speedup": times[1]["seconds"] / times[2]["seconds"],
    }
    print(
        f"dask workers, {many // 50} chunks: 2 vs 1 = {res['dask_workers']['speedup']:.2f}x "
        "(target >= 1.6)"
    )

    large = timed_run(config(big, 50, CHEAP), ex2)
    ex2.close()
    res["parent_load"] = large
    print(
        f"parent load, {big} trials in {large['chunks']} chunks (fixed N = 8, gauss_newton, "
        f"crb), 2 workers: {large['parent_cpu_share'] * 100:.1f} % of a core "
        f"({large['seconds']:.1f} s, target < 10 %); without the final summary "
        f"{large['parent_cpu_share_without_summary'] * 100:.1f} %"
    )

    OUT.mkdir(exist_ok=True)
    (OUT / "engine.json").write_text(json.dumps(res, indent=1))
    print(f"written {OUT / 'engine.json'}")


if __name__ == "__main__":
    main()
