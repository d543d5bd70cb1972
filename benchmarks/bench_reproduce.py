"""Wall-clock time of ``hexloc reproduce --quick`` and ``hexloc reproduce`` (issue 6).

Targets on a 2-core machine: ``--quick`` under 15 s, the full run (1000 trials per point,
with the robustness experiments) under 120 s. Each command runs as a subprocess of the
``hexloc`` console script next to this interpreter, into a fresh temporary directory, so the
time includes start-up, the sweeps, the figures and the report. The simulation's own share
is read from the command's output ("Run directory: ... (X s)"); the figures and report are
then timed again on their own with ``hexloc plot DIR`` (which redraws every figure and
rewrites the report). Prints a table and writes ``benchmarks/out/reproduce.json``.

    python benchmarks/bench_reproduce.py [--skip-full] [--workers N]

Run it on an otherwise idle machine: it measures wall-clock time.
"""

from __future__ import annotations

import argparse
import json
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
TARGETS = {"quick": 15.0, "full": 120.0}  # [s], issue 6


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


def bench(kind: str, workers: int | None) -> dict:
    exe = hexloc_exe()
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
    args = ap.parse_args()
    kinds = ["quick"] if args.skip_full else ["quick", "full"]
    results = [bench(k, args.workers) for k in kinds]
    print(f"{'run':<6} {'total [s]':>10} {'sim [s]':>8} {'plot+report [s]':>16} {'target':>7}")
    for r in results:
        sim = f"{r['simulation_s']:.1f}" if r["simulation_s"] is not None else "-"
        ok = "ok" if r["meets_target"] else "MISSED"
        print(
            f"{r['kind']:<6} {r['total_s']:>10.1f} {sim:>8} {r['plot_and_report_s']:>16.1f} "
            f"{r['target_s']:>5.0f} s {ok}"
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
            },
            indent=1,
        )
    )
    print("wrote", OUT)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
