"""Wall-clock time of ``hexloc reproduce --quick`` and ``hexloc reproduce``, side by side with
an earlier release.

Targets on a 2-core machine: ``--quick`` under 8 s, the full run (1000 trials per point,
with the robustness experiments) at least 2.5x faster than the baseline release. Each
command runs as a subprocess of a ``hexloc`` console script, into a fresh temporary
directory, so the time includes start-up, the sweeps, the figures and the report. The
simulation's own share is read from the command's output ("Run directory: ... (X s)");
the figures and report are then timed again on their own with ``hexloc plot DIR`` (which
redraws every figure and rewrites the report). Prints a table and writes
``benchmarks/out/reproduce.json``.

    python benchmarks/bench_reproduce.py [--skip-full] [--workers N] [--baseline REV] [--repeat K]

``--baseline REV`` (default: the first release's commit) checks REV out into a temporary git
worktree, installs it into a venv of its own (kept in ``benchmarks/.venv-baseline-<rev>``
for the next run) and times the same commands with it, alternating baseline and current run
by run so that both see the same machine load; the ratio baseline / current is reported per
command. ``--baseline none`` skips it.

Run it on an otherwise idle machine: it measures wall-clock time.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

OUT = Path(__file__).resolve().parent / "out" / "reproduce.json"
TARGETS = {"quick": 8.0, "full": 120.0}  # [s]
#: The first release (0.1.0), the reference for the speed-up.
BASELINE = "e30bd3d"
#: Required speed-up of the full reproduce over the baseline.
SPEEDUP_TARGET = 2.5
ROOT = Path(__file__).resolve().parents[1]


def hexloc_exe() -> str:
    """The ``hexloc`` console script of this interpreter's environment."""
    here = Path(sys.executable).parent / "hexloc"
    if here.exists():
        return str(here)
    found = shutil.which("hexloc")
    if found is None:
        raise SystemExit("hexloc console script not found (install the package first)")
    return found


def timed(cmd: list[str]) -> tuple[float, str]:
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    elapsed = time.perf_counter() - t0
    if proc.returncode:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
    return elapsed, proc.stdout + proc.stderr


def baseline_exe(rev: str) -> str:
    """The ``hexloc`` script of ``rev``, installed once into a venv beside this file."""
    sha = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "--short", rev],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    venv = ROOT / "benchmarks" / f".venv-baseline-{sha}"
    exe = venv / "bin" / "hexloc"
    if exe.exists():
        return str(exe)
    src = Path(tempfile.mkdtemp(prefix=f"hexloc-baseline-{sha}-"))
    subprocess.run(
        ["git", "-C", str(ROOT), "worktree", "add", "--detach", str(src), sha], check=True
    )
    try:
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        (venv / ".gitignore").write_text("*\n")
        # A non-editable install, so that removing the worktree keeps it working.
        subprocess.run([str(venv / "bin" / "pip"), "install", "-q", str(src)], check=True)
    finally:
        subprocess.run(
            ["git", "-C", str(ROOT), "worktree", "remove", "--force", str(src)], check=False
        )
    return str(exe)


def bench(kind: str, workers: int | None, exe: str | None = None) -> dict:
    exe = exe or hexloc_exe()
    with tempfile.TemporaryDirectory(prefix=f"hexloc-bench-{kind}-") as tmp:
        out = Path(tmp) / "run"
        cmd = [exe, "reproduce", "--out", str(out)]
        if kind == "quick":
            cmd.insert(2, "--quick")
        if workers is not None:
            cmd += ["--workers", str(workers)]
        total, text = timed(cmd)
        m = re.search(r"Run directory: .*\(([\d.]+) s\)", text.replace("\n", " "))
        sim = float(m.group(1)) if m else None
        plot, _ = timed([exe, "plot", str(out)])
        figs = len(list((out / "figures").glob("*.png")))
        summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
        claims = {c["id"]: c["supported"] for c in summary.get("claims", [])}
    return {
        "kind": kind,
        "total_s": round(total, 2),
        "simulation_s": sim,
        "plot_and_report_s": round(plot, 2),
        "figures": figs,
        "target_s": TARGETS[kind],
        "meets_target": total < TARGETS[kind],
        "claims_supported": claims,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--skip-full", action="store_true", help="Time --quick only.")
    ap.add_argument("--workers", type=int, default=None, help="Worker processes.")
    ap.add_argument("--baseline", default=BASELINE, help="Release to compare with, or none.")
    ap.add_argument("--repeat", type=int, default=1, help="Runs of each command (best kept).")
    args = ap.parse_args()
    kinds = ["quick"] if args.skip_full else ["quick", "full"]
    base = None if args.baseline == "none" else baseline_exe(args.baseline)
    results, baseline = [], []
    for k in kinds:
        runs, base_runs = [], []
        for _ in range(args.repeat):
            if base is not None:
                base_runs.append(bench(k, args.workers, base))
            runs.append(bench(k, args.workers))
        results.append(min(runs, key=lambda r: r["total_s"]))
        if base_runs:
            b = min(base_runs, key=lambda r: r["total_s"])
            cur = results[-1]
            b["speedup"] = round(b["total_s"] / cur["total_s"], 2)
            if b["simulation_s"] and cur["simulation_s"]:
                b["simulation_speedup"] = round(b["simulation_s"] / cur["simulation_s"], 2)
            b["plot_speedup"] = round(b["plot_and_report_s"] / cur["plot_and_report_s"], 2)
            baseline.append(b)
    print(f"{'run':<6} {'total [s]':>10} {'sim [s]':>8} {'plot+report [s]':>16} {'target':>7}")
    for r in results:
        sim = f"{r['simulation_s']:.1f}" if r["simulation_s"] is not None else "-"
        ok = "ok" if r["meets_target"] else "MISSED"
        print(
            f"{r['kind']:<6} {r['total_s']:>10.1f} {sim:>8} {r['plot_and_report_s']:>16.1f} "
            f"{r['target_s']:>5.0f} s {ok}"
        )
    if baseline:
        print(f"\n{'run':<6} {'':<14} {'baseline [s]':>13} {'current [s]':>12} {'speed-up':>9}")
    for b in baseline:
        cur = next(r for r in results if r["kind"] == b["kind"])
        rows = [("total", b["total_s"], cur["total_s"], b["speedup"])]
        if "simulation_speedup" in b:
            rows.append(
                ("simulation", b["simulation_s"], cur["simulation_s"], b["simulation_speedup"])
            )
            # Start-up, figures, report and summary printed after the sweeps.
            rest = (b["total_s"] - b["simulation_s"], cur["total_s"] - cur["simulation_s"])
            rows.append(("the rest", *rest, rest[0] / rest[1] if rest[1] > 0 else math.nan))
        rows.append(
            ("plot + report", b["plot_and_report_s"], cur["plot_and_report_s"], b["plot_speedup"])
        )
        for what, x, y, f in rows:
            print(f"{b['kind']:<6} {what:<14} {x:>13.1f} {y:>12.1f} {f:>8.2f}x")
    for b in baseline:
        ok = "ok" if b["kind"] != "full" or b["speedup"] >= SPEEDUP_TARGET else "MISSED"
        print(
            f"baseline {args.baseline} {b['kind']}: {b['total_s']:.1f} s, "
            f"current is {b['speedup']:.2f}x faster ({ok})"
        )
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(
        json.dumps(
            {
                "machine": {
                    "platform": platform.platform(),
                    "python": platform.python_version(),
                    "cpus": os.cpu_count(),
                },
                "results": results,
                "baseline": {"rev": args.baseline, "results": baseline},
            },
            indent=1,
        )
    )
    print("wrote", OUT)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
