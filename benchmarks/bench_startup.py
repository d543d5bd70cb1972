"""Fixed costs of the ``hexloc`` command, in units of a reference start-up measured in the
same run.

The unit is **U**, the wall time of ``python -c "import numpy, pandas, pyarrow.parquet"``
(the interpreter and the three libraries every run needs); it absorbs the machine's speed
and, since it is measured in every round beside the commands, much of its load. Each
command runs as a fresh subprocess (``python -m hexloc ...`` with the tree's ``src`` first
on ``PYTHONPATH``), into a fresh temporary folder:

``version``, ``help``
    ``hexloc --version``, ``hexloc --help``.
``sweep``, ``sweep+fig``
    ``hexloc run`` of a small sweep (2 spacings x 5 selector masks, gauss_newton, 100
    trials: 1,000 rows; the config is written to the temporary folder), with
    ``--no-figures`` and with its figures.
``quick``
    ``hexloc reproduce --quick``.
``par1``, ``par2``
    The small sweep at ``--parallel-trials`` trials (default 100,000) with ``--workers 1``
    and ``--workers 2``, without figures; their ratio is the parallel speed-up.

Every round runs every command once (the trees alternating with ``--baseline``) and U
once; a command's ratio is taken against the same round's U, and the table shows the
median time, the median ratio and the target. ``--baseline DIR`` measures another tree
(any folder with ``src/hexloc``, e.g. ``git worktree add --detach /tmp/base main``) in the
same rounds, for a before/after table. Writes ``benchmarks/out/startup.json``.

    python benchmarks/bench_startup.py [--repeat 5] [--baseline DIR] [--skip quick,par]

Wall times on a shared machine move with its load: compare ratios of one run, and repeat.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "out" / "startup.json"

#: The reference start-up.
UNIT = [sys.executable, "-c", "import numpy, pandas, pyarrow.parquet"]

#: Targets in U (upper bounds); the parallel speed-up's is a lower bound.
TARGETS = {"version": 0.3, "help": 0.3, "sweep": 1.5, "sweep+fig": 3.0, "quick": 8.0}
SPEEDUP_TARGET = 1.8

SMALL_SWEEP = """\
# bench_startup.py: 2 spacings x 5 selector masks, gauss_newton; 100 trials = 1,000 rows.
name = "small"
seed = 1
trials = 100

[scenario]
h_uav = 30.0
spacing = 90.0

[[experiments]]
name = "sweep"
sweep = { spacing = [60.0, 120.0] }
selectors = [{ name = "fixed", n = [4, 8, 12] }, { name = "alg1" }, { name = "crlb_greedy" }]
solvers = [{ method = "gauss_newton", weights = "rssi" }]
"""


def commands(cfg: Path, parallel_trials: int) -> dict[str, list[str]]:
    """Arguments after ``python -m hexloc`` per case; ``{out}`` is a fresh folder."""
    run = ["run", str(cfg), "--out", "{out}"]
    par = [*run, "--no-figures", "--trials", str(parallel_trials)]
    return {
        "version": ["--version"],
        "help": ["--help"],
        "sweep": [*run, "--no-figures"],
        "sweep+fig": run,
        "quick": ["reproduce", "--quick", "--out", "{out}"],
        "par1": [*par, "--workers", "1"],
        "par2": [*par, "--workers", "2"],
    }


def timed(cmd: list[str], env: dict[str, str] | None, tmp: Path) -> float:
    out = Path(tempfile.mkdtemp(dir=tmp))
    shutil.rmtree(out)  # hexloc creates it
    cmd = [str(out) if c == "{out}" else c for c in cmd]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
    elapsed = time.perf_counter() - t0
    shutil.rmtree(out, ignore_errors=True)
    if proc.returncode:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
    return elapsed


def tree_env(tree: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(tree / "src"), *filter(None, [os.environ.get("PYTHONPATH")])]
    )
    env.pop("HEXLOC_DEBUG", None)
    env["COLUMNS"] = "150"
    return env


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=5, help="rounds (medians over them)")
    ap.add_argument("--par-repeat", type=int, default=3, help="rounds of the parallel pair")
    ap.add_argument("--baseline", type=Path, help="another tree (with src/hexloc) to compare")
    ap.add_argument("--parallel-trials", type=int, default=100_000)
    ap.add_argument(
        "--skip", default="", help="comma-separated cases to skip (quick, par, fig, ...)"
    )
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args()

    skip = {s.strip() for s in args.skip.split(",") if s.strip()}
    trees = {"current": ROOT}
    if args.baseline is not None:
        if not (args.baseline / "src" / "hexloc").is_dir():
            raise SystemExit(f"--baseline {args.baseline}: no src/hexloc in it")
        trees = {"baseline": args.baseline.resolve(), **trees}
    envs = {name: tree_env(t) for name, t in trees.items()}

    tmp = Path(tempfile.mkdtemp(prefix="hexloc-startup-"))
    cfg = tmp / "small.toml"
    cfg.write_text(SMALL_SWEEP, encoding="utf-8")
    cases = {
        k: [sys.executable, "-m", "hexloc", *v]
        for k, v in commands(cfg, args.parallel_trials).items()
        if k not in skip
        and not (k.startswith("par") and "par" in skip)
        and not (k == "sweep+fig" and "fig" in skip)
    }
    serial = [k for k in cases if not k.startswith("par")]
    parallel = [k for k in cases if k.startswith("par")]

    times: dict[str, dict[str, list[float]]] = {t: {k: [] for k in cases} for t in trees}
    ratios: dict[str, dict[str, list[float]]] = {t: {k: [] for k in cases} for t in trees}
    units: list[float] = []
    try:
        # Warm the interpreter's and numba's caches once per tree (not timed).
        for name in trees:
            for k in serial:
                if k != "quick":
                    timed(cases[k], envs[name], tmp)
        rounds = max(args.repeat, args.par_repeat if parallel else 0)
        for r in range(rounds):
            u = timed(UNIT, None, tmp)
            units.append(u)
            order = list(trees) if r % 2 == 0 else list(trees)[::-1]
            for k in serial if r < args.repeat else []:
                for name in order:
                    t = timed(cases[k], envs[name], tmp)
                    times[name][k].append(t)
                    ratios[name][k].append(t / u)
            for k in parallel if r < args.par_repeat else []:
                for name in order:
                    t = timed(cases[k], envs[name], tmp)
                    times[name][k].append(t)
                    ratios[name][k].append(t / u)
            u2 = timed(UNIT, None, tmp)  # U at the round's end too: load drifts
            units[-1] = statistics.median([u, u2])
            print(f"round {r + 1}/{rounds}: U = {units[-1]:.3f} s", file=sys.stderr, flush=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    med = statistics.median
    result: dict = {
        "unit_command": " ".join(UNIT[1:]),
        "U_s": med(units),
        "U_rounds_s": units,
        "machine": {
            "cpus": os.cpu_count(),
            "platform": platform.platform(),
            "python": sys.version.split()[0],
            "load_avg": os.getloadavg() if hasattr(os, "getloadavg") else None,
        },
        "trees": {name: str(t) for name, t in trees.items()},
        "parallel_trials": args.parallel_trials,
        "cases": {},
    }
    for name in trees:
        for k in cases:
            if not times[name][k]:
                continue
            result["cases"].setdefault(k, {})[name] = {
                "median_s": med(times[name][k]),
                "median_U": med(ratios[name][k]),
                "times_s": times[name][k],
                "target_U": TARGETS.get(k),
            }
        if "par1" in cases and "par2" in cases and times[name]["par2"]:
            sp = [a / b for a, b in zip(times[name]["par1"], times[name]["par2"], strict=True)]
            result.setdefault("speedup_2_workers", {})[name] = {
                "median": med(sp),
                "rounds": sp,
                "target": SPEEDUP_TARGET,
            }

    print(f"\nU = {result['U_s']:.3f} s (median of {len(units)}; {UNIT[-1]!r})")
    names = list(trees)
    head = f"{'case':<11}" + "".join(f"{n + ' [s]':>15}{n + ' [U]':>15}" for n in names)
    print(head + f"{'target [U]':>12}  met")
    for k, per in result["cases"].items():
        line = f"{k:<11}"
        for n in names:
            c = per.get(n)
            line += f"{c['median_s']:>15.3f}{c['median_U']:>15.2f}" if c else " " * 30
        tgt = TARGETS.get(k)
        cur = per.get("current")
        met = "" if tgt is None or cur is None else ("yes" if cur["median_U"] <= tgt else "no")
        print(line + (f"{tgt:>12.2f}" if tgt is not None else " " * 12) + f"  {met}")
    for n, sp in result.get("speedup_2_workers", {}).items():
        ok = "yes" if sp["median"] >= SPEEDUP_TARGET else "no"
        print(
            f"2 workers / 1 at {args.parallel_trials:,} trials ({n}): {sp['median']:.2f}x "
            f"(target >= {SPEEDUP_TARGET}x: {ok})"
        )
    load = result["machine"]["load_avg"]
    if load:
        print(f"load average at the end: {load[0]:.2f} on {os.cpu_count()} cores")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1), encoding="utf-8")
    print(f"written {args.out}")


if __name__ == "__main__":
    main()
