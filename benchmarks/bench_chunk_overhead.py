"""Fixed cost per chunk of the pipeline (``scenario.simulate``), in one process.

The scenario is the engine benchmark's (:mod:`bench_engine`): five selector masks (fixed
N = 4, 8, 12, Algorithm 1, CRLB greedy), gauss_newton with rssi weights, h = 30 m,
R = 90 m, C = 20 candidates. For T in {50, 100, 200, 500, 1000} trials, one chunk of T
trials is simulated many times (the sizes alternate, so load changes hit all alike); the
median time per size is fitted by ``time = a + b * T``: ``a`` is the fixed cost per chunk,
``b`` the cost per trial. Also printed: the per-trial ratio of 50- to 1000-trial chunks
and, with ``--stages``, where a chunk's time goes (the pipeline's steps and the core calls
inside them, by wrapping them with timers). Written to ``benchmarks/out/chunk_overhead.json``.

``--compare DIR`` runs this script alternately on the ``src`` tree of DIR (e.g. an export
of the previous commit: ``git archive main src | tar -x -C /tmp/base``) and on this
checkout, in separate processes, several rounds, and prints the medians side by side.

Run: ``.venv/bin/python benchmarks/bench_chunk_overhead.py [--quick] [--stages]
[--compare DIR]``. ``--quick`` takes well under a minute.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

SIZES = (50, 100, 200, 500, 1000)
FIVE = [{"name": "fixed", "n": [4, 8, 12]}, {"name": "alg1"}, {"name": "crlb_greedy"}]


def config(trials: int) -> dict:
    return {
        "name": "bench",
        "seed": 1,
        "trials": trials,
        "chunk_size": trials,
        "rng_block": 50,
        "scenario": {"h_uav": 30.0, "spacing": 90.0, "n_max": 20},
        "experiments": [
            {
                "name": "pipeline",
                "selectors": FIVE,
                "solvers": [{"method": "gauss_newton", "weights": "rssi"}],
            }
        ],
    }


def _task(trials: int):
    from hexloc.experiment import parse_config
    from hexloc.experiment.rng import scenario_key
    from hexloc.experiment.runner import plan

    cfg = parse_config(config(trials))
    task = plan(cfg, cfg.experiments[0])[0]
    return task, scenario_key(task.spec.scenario.stream_data())


def measure(reps: int) -> dict:
    """Median CPU time per chunk of each size, the fit and the 50/1000 ratio."""
    from hexloc.experiment.pipeline import simulate
    from hexloc.experiment.runner import _rng

    tasks = {t: _task(t) for t in SIZES}
    for task, key in tasks.values():  # warm caches and compiled kernels
        simulate(task.spec, _rng(task, key))
    times: dict[int, list[float]] = {t: [] for t in SIZES}
    for r in range(reps):
        order = SIZES if r % 2 == 0 else SIZES[::-1]
        for t in order:
            # small chunks are repeated so every sample is a comparable amount of work
            k = max(1, 1000 // t // 2)
            task, key = tasks[t]
            c0 = time.process_time()
            for _ in range(k):
                simulate(task.spec, _rng(task, key))
            times[t].append((time.process_time() - c0) / k)
    med = {t: statistics.median(v) for t, v in times.items()}
    b, a = np.polyfit(np.array(SIZES, float), np.array([med[t] for t in SIZES]), 1)
    return {
        "ms_per_chunk": {str(t): med[t] * 1e3 for t in SIZES},
        "fixed_ms_per_chunk": a * 1e3,
        "us_per_trial_fit": b * 1e6,
        "ratio_50_1000": (med[50] / 50) / (med[1000] / 1000),
        "python": sys.executable,
    }


def stages(reps: int) -> dict:
    """CPU time per call of the pipeline's steps and of core calls inside them, at 50
    and 1000 trials (ms per chunk)."""
    import hexloc.experiment.pipeline as pl
    from hexloc import bounds, link, selection, solvers
    from hexloc.experiment.runner import _rng

    acc: dict[str, float] = {}

    def wrap(mod, name, label):
        f = getattr(mod, name)

        def timed(*a, **k):
            c0 = time.process_time()
            try:
                return f(*a, **k)
            finally:
                acc[label] = acc.get(label, 0.0) + time.process_time() - c0

        setattr(mod, name, timed)
        return mod, name, f

    saved = [wrap(pl, s, s) for s in ("prepare_links", "rank_candidates", "measure", "select")]
    saved += [wrap(pl, "solve", "solve"), wrap(pl, "_mask_stats", "mask_stats")]
    saved += [wrap(pl, "score", "score"), wrap(pl.schema, "to_table", "to_table")]
    saved += [
        wrap(link, "rssi_ranging", "  rank: link.rssi_ranging"),
        wrap(bounds, "tdoa_crlb", "  mask_stats: bounds.tdoa_crlb"),
        wrap(solvers, "solve", "  solve: solvers.solve"),
    ]
    orig_get = selection.get

    def get(name, **kw):
        sel = orig_get(name, **kw)

        def timed(inputs):
            c0 = time.process_time()
            try:
                return sel(inputs)
            finally:
                lab = f"  select: {name}"
                acc[lab] = acc.get(lab, 0.0) + time.process_time() - c0

        return timed

    selection.get = get
    out = {}
    try:
        for t in (50, 1000):
            task, key = _task(t)
            pl.simulate(task.spec, _rng(task, key))
            acc.clear()
            n = reps * max(1, 200 // t)
            c0 = time.process_time()
            for _ in range(n):
                pl.simulate(task.spec, _rng(task, key))
            total = time.process_time() - c0
            d = {k: v / n * 1e3 for k, v in acc.items()}
            d["total"] = total / n * 1e3
            d["other"] = d["total"] - sum(
                v for k, v in d.items() if not k.startswith(" ") and k != "total"
            )
            out[str(t)] = d
    finally:
        for mod, name, f in saved:
            setattr(mod, name, f)
        selection.get = orig_get
    return out


def compare(base: Path, rounds: int, reps: int) -> dict:
    """This script on ``base/src`` and on this checkout, alternately in fresh processes."""
    here = Path(__file__).resolve().parent.parent
    res: dict[str, list[dict]] = {"before": [], "after": []}
    for _ in range(rounds):
        for label, root in (("before", base), ("after", here)):
            env = {**os.environ, "PYTHONPATH": str(root / "src")}
            p = subprocess.run(
                [sys.executable, __file__, "--json", "--reps", str(reps)],
                env=env,
                capture_output=True,
                text=True,
                check=True,
            )
            res[label].append(json.loads(p.stdout))
    summary = {}
    for label, runs in res.items():
        summary[label] = {
            "fixed_ms_per_chunk": statistics.median(r["fixed_ms_per_chunk"] for r in runs),
            "us_per_trial_fit": statistics.median(r["us_per_trial_fit"] for r in runs),
            "ratio_50_1000": statistics.median(r["ratio_50_1000"] for r in runs),
            "ms_per_chunk": {
                t: statistics.median(r["ms_per_chunk"][t] for r in runs)
                for t in runs[0]["ms_per_chunk"]
            },
            "hexloc": runs[0]["hexloc"],
        }
    return summary


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer repetitions")
    ap.add_argument("--reps", type=int, default=None)
    ap.add_argument("--stages", action="store_true", help="per-step breakdown")
    ap.add_argument("--compare", type=Path, default=None, help="a base tree with src/")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--json", action="store_true", help="print the measurement as JSON")
    args = ap.parse_args()
    reps = args.reps or (5 if args.quick else 15)
    if args.compare is not None:
        s = compare(args.compare, args.rounds, reps)
        for label, r in s.items():
            print(
                f"{label:6s} fixed {r['fixed_ms_per_chunk']:6.2f} ms/chunk, "
                f"{r['us_per_trial_fit']:6.1f} us/trial, ratio 50/1000 {r['ratio_50_1000']:.2f}, "
                "ms per chunk " + " ".join(f"{t}:{v:.1f}" for t, v in r["ms_per_chunk"].items())
            )
        return
    import hexloc

    r = measure(reps)
    r["hexloc"] = str(Path(hexloc.__file__).parent)
    if args.json:
        print(json.dumps(r))
        return
    print(
        f"fixed cost {r['fixed_ms_per_chunk']:.2f} ms per chunk, {r['us_per_trial_fit']:.1f} "
        f"us per trial; per-trial ratio 50/1000 {r['ratio_50_1000']:.2f} (target <= 1.25)"
    )
    print("ms per chunk: " + ", ".join(f"{t}: {v:.2f}" for t, v in r["ms_per_chunk"].items()))
    if args.stages:
        r["stages_ms_per_chunk"] = stages(max(2, reps // 3))
        for t, d in r["stages_ms_per_chunk"].items():
            print(f"-- {t} trials, ms per chunk")
            for k, v in sorted(d.items(), key=lambda kv: -kv[1]):
                print(f"   {k:40s} {v:8.3f}")
    out = Path(__file__).resolve().parent / "out"
    out.mkdir(exist_ok=True)
    (out / "chunk_overhead.json").write_text(json.dumps(r, indent=2))


if __name__ == "__main__":
    main()
