"""Results-layer benchmark: peak memory and time of summary, figures and report.md.

Synthesises a run directory of N rows in the real row schema (the schema of one real
chunk, the values random: many chunk files per sweep point, 40 groups per point like the
paper's setup 1), then, in a fresh process, times

1. ``hexloc.results.summarize`` (what the runner writes into summary.json),
2. ``hexloc.render.render_run`` (every figure and report.md from one more read),

and reports the peak RSS of that process and of its figure workers (``getrusage`` of
waited-for children). The results layer streams point by point, so the peak should not
grow with the row count.

Run::

    .venv/bin/python benchmarks/bench_results.py --quick          # 200,000 rows
    .venv/bin/python benchmarks/bench_results.py                  # 1,000,000 rows
    .venv/bin/python benchmarks/bench_results.py --rows 10000000  # 10 M (minutes)

Results are printed and written to ``benchmarks/out/results_<rows>.json``.

``--final-pass`` measures instead what a run's parent spends on its final pass (the
summary, and the results kept for figures and report) on runs of many small chunk files,
like a run of 50-trial chunks: (a) 20,000 files of 50 rows, (b) 2,500 files of 400 rows
(eight 50-trial chunks per file), (b8) the same with each chunk its own row group, (c)
800 files of 250 rows (five groups per file); 1 M, 1 M, 1 M and 200,000 rows. It times
the pass of this checkout in one process and with 2 local workers, and with
``--compare DIR`` that of another tree's ``src`` (e.g. ``git archive main src | tar -x
-C DIR``), alternately, and checks that the summaries are the same bytes::

    .venv/bin/python benchmarks/bench_results.py --final-pass --compare /tmp/base \
        [--rounds 3] [--quick] [--keep DIR]

``--quick`` builds a tenth of the files; ``--keep`` keeps (and reuses) the run
directories. Output: ``benchmarks/out/final_pass.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from hexloc.config import sweep_points
from hexloc.experiment import RunStore, parse_config
from hexloc.experiment.runner import plan, run_task
from hexloc.experiment.store import encode_table

ROOT = Path(__file__).resolve().parent
OUT = ROOT / "out"

FIXED_N = list(range(3, 21))
SOLVERS = [("gd", "equal"), ("gauss_newton", "rssi")]
GROUPS_PER_POINT = (len(FIXED_N) + 2) * len(SOLVERS)  # fixed N, alg1, oracle


def config(trials: int, n_points: int, chunk: int) -> dict:
    hs = [20.0, 30.0]
    n_r = max(1, n_points // len(hs))
    spacing = [60.0 + 10.0 * i for i in range(n_r)]
    return {
        "name": "bench-results",
        "seed": 3,
        "trials": trials,
        "chunk_size": chunk,
        "rng_block": chunk,
        "experiments": [
            {
                "name": "bench",
                "sweep": {"h_uav": hs, "spacing": spacing},
                "selectors": [
                    {"name": "fixed", "n": FIXED_N},
                    {"name": "alg1"},
                    {"name": "oracle"},
                ],
                "solvers": [{"method": s, "weights": w} for s, w in SOLVERS],
            }
        ],
    }


def real_schema(cfg) -> pa.Schema:
    """The schema of one real (tiny) chunk of this config."""
    task = plan(cfg, cfg.experiments[0])[0]
    spec = dataclasses.replace(task.spec, n_trials=2)
    return run_task(dataclasses.replace(task, spec=spec)).table.schema


def synth_chunk(
    schema: pa.Schema,
    rng: np.random.Generator,
    point,
    trial0: int,
    n_trials: int,
    *,
    experiment: str = "bench",
    labels: list[tuple[str, int]] | None = None,
    solvers: list[tuple[str, str]] = SOLVERS,
) -> pa.Table:
    """Rows of one chunk: ``n_trials`` trials of every (selector, n) label and solver."""
    if labels is None:
        labels = [("fixed", n) for n in FIXED_N] + [("alg1", -1), ("oracle", -1)]
    groups = [(sel, n, s, w) for s, w in solvers for sel, n in labels]
    g = len(groups)
    rows = g * n_trials
    sel = np.repeat([x[0] for x in groups], n_trials)
    nfix = np.repeat([x[1] for x in groups], n_trials)
    used = np.where(nfix > 0, nfix, rng.integers(3, 21, rows))
    e3 = rng.lognormal(0.0, 0.8, rows) * 10.0 / np.sqrt(used)
    e3[rng.random(rows) < 0.002] = np.nan
    frac = rng.random(rows)
    sc = point.scenario
    values = {
        "experiment": np.full(rows, experiment),
        "point": np.full(rows, point.index),
        "h_uav": np.full(rows, sc.h_uav),
        "spacing": np.full(rows, sc.spacing),
        "delta_los": np.full(rows, sc.delta_los),
        "selector": sel,
        "n_fixed": nfix,
        "solver": np.repeat([x[2] for x in groups], n_trials),
        "weights": np.repeat([x[3] for x in groups], n_trials),
        "trial": np.tile(np.arange(trial0, trial0 + n_trials), g),
        "n_used": used,
        "error_3d": e3,
        "error_h": e3 * np.sqrt(frac),
        "error_v": e3 * np.sqrt(1 - frac),
        "converged": rng.random(rows) > 0.01,
        "crlb_3d": e3 * 0.9,
        "gps_error_3d": rng.lognormal(1.0, 0.5, rows),
        "azimuth_gap": rng.uniform(30.0, 250.0, rows),
    }
    cols = {}
    for f in schema:
        if f.name in values:
            v = values[f.name]
        elif pa.types.is_string(f.type):
            v = np.full(rows, "x")
        elif pa.types.is_integer(f.type):
            v = rng.integers(0, 50, rows)
        elif pa.types.is_boolean(f.type):
            v = rng.random(rows) > 0.5
        else:
            v = rng.normal(size=rows)
        if f.name == "n_fixed":
            cols[f.name] = pa.array(v, mask=v < 0, type=f.type)
        else:
            cols[f.name] = pa.array(v).cast(f.type)
    return pa.table(cols, schema=schema)


def build(root: Path, n_rows: int, rows_per_point: int, chunk_rows: int) -> dict:
    trials = max(1, rows_per_point // GROUPS_PER_POINT)
    n_points = max(1, round(n_rows / (trials * GROUPS_PER_POINT)))
    chunk = max(1, chunk_rows // GROUPS_PER_POINT)
    cfg = parse_config(config(trials, n_points, chunk))
    schema = real_schema(cfg)
    store = RunStore(root)
    store.open(cfg, resume=False)
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    total = files = 0
    e = cfg.experiments[0]
    for p in sweep_points(cfg, e):
        for c, start in enumerate(range(0, trials, chunk)):
            n = min(chunk, trials - start)
            table = synth_chunk(schema, rng, p, start, n)
            store.write_chunk(f"{e.name}/{p.index:04d}/{c:05d}", e.name, p.index, c, table)
            total += table.num_rows
            files += 1
    store.mark_complete()
    return {
        "rows": total,
        "files": files,
        "points": len(sweep_points(cfg, e)),
        "rows_per_point": trials * GROUPS_PER_POINT,
        "write_s": round(time.perf_counter() - t0, 2),
    }


CHILD = r"""
import json, resource, sys, time
from pathlib import Path
root = Path(sys.argv[1])
t0 = time.perf_counter()
from hexloc import render, results
t1 = time.perf_counter()
summary = results.summarize(root)
(root / "summary.json").write_text(json.dumps(summary))
t2 = time.perf_counter()
out = render.render_run(root, workers=int(sys.argv[2]))
t3 = time.perf_counter()
print(json.dumps({
    "import_s": t1 - t0, "summarize_s": t2 - t1, "render_s": t3 - t2,
    "figures": len(out.figures), "groups": len(summary["groups"]),
    "self_maxrss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    "workers_maxrss_mb": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024,
}))
"""


def measure(root: Path, workers: int) -> dict:
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    proc = subprocess.run(
        [sys.executable, "-c", CHILD, str(root), str(workers)],
        check=True,
        capture_output=True,
        text=True,
    )
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    after = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    out["peak_any_process_mb"] = max(after, before) / 1024
    return {k: round(v, 2) if isinstance(v, float) else v for k, v in out.items()}


# -- the final pass over a run of many small files ----------------------------------------

#: The engine benchmark's selectors (one fixed N; five masks) and solver.
CHEAP_LABELS = [("fixed", 8)]
FIVE_LABELS = [("fixed", 4), ("fixed", 8), ("fixed", 12), ("alg1", -1), ("crlb_greedy", -1)]
ENGINE_SOLVERS = [("gauss_newton", "rssi")]

#: name -> (files, trials per file, selector labels, row groups per file); rows per file
#: = trials x labels. ``b8`` is ``b`` with each file's eight 50-trial chunks in their own
#: row groups (one file per worker submission written chunk by chunk).
PASS_VARIANTS = {
    "a_20000x50": (20_000, 50, CHEAP_LABELS, 1),
    "b_2500x400": (2_500, 400, CHEAP_LABELS, 1),
    "b8_2500x400_8rg": (2_500, 400, CHEAP_LABELS, 8),
    "c_800x250_five": (800, 50, FIVE_LABELS, 1),
}


def engine_config(trials: int, chunk: int, labels: list[tuple[str, int]]) -> dict:
    """bench_engine.py's config (h 30 m, R 90 m, gauss_newton with rssi weights)."""
    fixed = [n for s, n in labels if s == "fixed"]
    selectors = [{"name": "fixed", "n": fixed}] if fixed else []
    selectors += [{"name": s} for s, _ in labels if s != "fixed"]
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
                "solvers": [{"method": m, "weights": w} for m, w in ENGINE_SOLVERS],
            }
        ],
    }


def _encode(table: pa.Table, row_groups: int) -> bytes:
    """The engine's chunk encoding (:func:`hexloc.experiment.store.encode_table`), with
    ``row_groups`` row groups."""
    if row_groups == 1:
        return encode_table(table)
    sink = pa.BufferOutputStream()
    text = [f.name for f in table.schema if pa.types.is_string(f.type)]
    pq.write_table(
        table,
        sink,
        compression="lz4",
        use_dictionary=text,
        row_group_size=-(-table.num_rows // row_groups),
    )
    return sink.getvalue().to_pybytes()


def build_pass(root: Path, files: int, tpf: int, labels, row_groups: int) -> dict:
    """A finished run directory of ``files`` chunk files of ``tpf`` trials per label."""
    cfg = parse_config(engine_config(files * tpf, tpf, labels))
    schema = real_schema(cfg)
    store = RunStore(root)
    store.open(cfg, resume=False)
    rng = np.random.default_rng(0)
    e = cfg.experiments[0]
    (p,) = sweep_points(cfg, e)
    rows = 0
    for c in range(files):
        table = synth_chunk(
            schema, rng, p, c * tpf, tpf, experiment=e.name, labels=labels, solvers=ENGINE_SOLVERS
        )
        data = _encode(table, row_groups)
        key = f"{e.name}/{p.index:04d}/{c:05d}"
        store.write_chunk(key, e.name, p.index, c, data, rows=table.num_rows, sync=False)
        rows += table.num_rows
    store.sync()
    store.mark_complete()
    store.close()
    return {"files": files, "rows": rows, "rows_per_file": rows // files}


CHILD_PASS = r"""
import hashlib, json, resource, sys, time
from pathlib import Path
import hexloc
from hexloc import results
from hexloc.experiment import RunStore
store = RunStore(sys.argv[1])
cfg = store.read_config()
kw = {}
if int(sys.argv[2]) > 1:  # the run's executor, started (as when a run ends)
    from hexloc.experiment.executors import LocalExecutor
    kw["executor"] = ex = LocalExecutor(int(sys.argv[2]))
    list(ex.map_unordered(abs, [1, 2, 3]))
c0, t0 = time.process_time(), time.perf_counter()
summary = results.collect(store, cfg, **kw).summary()
cpu, wall = time.process_time() - c0, time.perf_counter() - t0
text = json.dumps(summary, indent=1)
print(json.dumps({
    "cpu_s": cpu, "wall_s": wall,
    "maxrss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    "summary_sha256": hashlib.sha256(text.encode()).hexdigest()[:16],
    "hexloc": str(Path(hexloc.__file__).parent),
}))
"""


def final_pass(base: Path | None, rounds: int, scale: float, keep: Path | None) -> dict:
    """Parent CPU of the final pass (``collect`` + ``summary``, what the runner does when a
    run ends) on each of :data:`PASS_VARIANTS`, in fresh processes: this checkout in one
    process and with 2 local workers, and ``base/src``, alternately; medians over
    ``rounds``. The summary's SHA-256 must be the same for all."""
    here = ROOT.parent
    # (label, source tree, workers of the pass: 1 = in this process)
    codes = [("after", here, 1), ("after_2_workers", here, 2)]
    if base is not None:
        codes.append(("before", base, 1))
    out: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        top = keep or Path(tmp)
        dirs = {}
        for name, (files, tpf, labels, rgs) in PASS_VARIANTS.items():
            files = max(1, round(files * scale))
            d = top / name
            if not (d / "manifest.json").exists():
                t0 = time.perf_counter()
                info = build_pass(d, files, tpf, labels, rgs)
                info["build_s"] = round(time.perf_counter() - t0, 1)
                print(f"built {name}: {info}", flush=True)
            dirs[name] = d
        runs: dict[tuple[str, str], list[dict]] = {}
        for _ in range(rounds):
            for name, d in dirs.items():
                for label, src, workers in codes:
                    env = {**os.environ, "PYTHONPATH": str(src / "src")}
                    proc = subprocess.run(
                        [sys.executable, "-c", CHILD_PASS, str(d), str(workers)],
                        env=env,
                        check=True,
                        capture_output=True,
                        text=True,
                    )
                    r = json.loads(proc.stdout.strip().splitlines()[-1])
                    runs.setdefault((name, label), []).append(r)
                    print(f"  {name:18s} {label:6s} cpu {r['cpu_s']:6.3f} s", flush=True)
        for name, d in dirs.items():
            files, tpf, labels, _ = PASS_VARIANTS[name]
            rows = sum(m["rows"] for m in RunStore(d).read_manifest()["chunks"].values())
            n_files = len(RunStore(d).files())
            res: dict = {"files": n_files, "rows": rows}
            for label, _, _ in codes:
                rs = runs[(name, label)]
                cpu = statistics.median(r["cpu_s"] for r in rs)
                res[label] = {
                    "cpu_s": round(cpu, 3),
                    "wall_s": round(statistics.median(r["wall_s"] for r in rs), 3),
                    "us_per_file": round(cpu / n_files * 1e6, 1),
                    "us_per_row": round(cpu / rows * 1e6, 3),
                    "maxrss_mb": round(max(r["maxrss_mb"] for r in rs), 1),
                    "summary_sha256": sorted({r["summary_sha256"] for r in rs}),
                }
            shas = {tuple(res[label]["summary_sha256"]) for label, _, _ in codes}
            res["same_summary"] = len(shas) == 1 and len(next(iter(shas))) == 1
            if base is not None:
                for label in ("after", "after_2_workers"):
                    res[f"speedup_{label}"] = round(res["before"]["cpu_s"] / res[label]["cpu_s"], 2)
            out[name] = res
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rows", type=int, default=1_000_000)
    ap.add_argument("--quick", action="store_true", help="200,000 rows")
    ap.add_argument("--rows-per-point", type=int, default=50_000)
    ap.add_argument("--chunk-rows", type=int, default=2_500)
    ap.add_argument("--workers", type=int, default=2, help="figure worker processes")
    ap.add_argument("--keep", type=Path, help="build the run directory here and keep it")
    ap.add_argument(
        "--final-pass",
        action="store_true",
        help="parent CPU of the final pass on runs of many small chunk files",
    )
    ap.add_argument("--compare", type=Path, help="with --final-pass: a base tree with src/")
    ap.add_argument("--rounds", type=int, default=3, help="with --final-pass: repetitions")
    args = ap.parse_args()
    if args.final_pass:
        res = final_pass(args.compare, args.rounds, 0.1 if args.quick else 1.0, args.keep)
        print(json.dumps(res, indent=1))
        OUT.mkdir(exist_ok=True)
        (OUT / f"final_pass{'_quick' if args.quick else ''}.json").write_text(
            json.dumps(res, indent=1)
        )
        return
    n = 200_000 if args.quick else args.rows
    with tempfile.TemporaryDirectory() as tmp:
        root = args.keep or Path(tmp) / "run"
        built = build(root, n, args.rows_per_point, args.chunk_rows)
        print(f"built {built}", flush=True)
        res = {"built": built, **measure(root, args.workers)}
    print(json.dumps(res, indent=1))
    OUT.mkdir(exist_ok=True)
    (OUT / f"results_{built['rows']}.json").write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
