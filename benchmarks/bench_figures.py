"""Time of each figure of a run and of its whole rendering, optionally side by side with
another source tree of hexloc (e.g. a git worktree of an earlier commit).

Each figure is drawn and saved (PNG and PDF) in one process, one after the other, and
timed in wall-clock and CPU seconds; then the report's text and summary
(``write_report`` without drawing), and the whole ``render_run`` (figures in parallel with
the default workers, report, summary) from results already read. Every measurement runs in
a fresh subprocess on a copy of the run directory; with ``--baseline-src`` the two trees
alternate run by run so that both see the same machine load, and medians are reported.

    python benchmarks/bench_figures.py RUN_DIR [--repeat K] [--baseline-src TREE]

RUN_DIR is a finished run (e.g. of ``hexloc reproduce``); TREE is a checkout whose ``src``
is put first on ``PYTHONPATH`` (same dependencies as this environment). Writes
``benchmarks/out/figures.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

OUT = Path(__file__).resolve().parent / "out" / "figures.json"


def _child(run_dir: Path) -> dict:
    """Measure in this process (the tree on sys.path decides which hexloc)."""
    import hexloc.render as render
    from hexloc.render import figures_model, figures_run

    jobs_mod = getattr(render, "_jobs", None)
    if jobs_mod is not None:
        jobs_mod.load()  # the study figures register on import
    from hexloc.results import collect

    with tempfile.TemporaryDirectory(prefix="hexloc-bench-fig-") as tmp:
        root = Path(tmp) / "run"
        shutil.copytree(run_dir, root)
        shutil.rmtree(root / "figures", ignore_errors=True)
        out = root / "figures"
        res = collect(root)
        times: dict[str, dict[str, float]] = {}

        def timed(label: str, fn) -> None:
            c, t = time.process_time(), time.perf_counter()
            fn()
            times[label] = {
                "wall_s": time.perf_counter() - t,
                "cpu_s": time.process_time() - c,
            }

        timed("eta_surface", lambda: figures_model.plot_eta_surface(out))
        timed(
            "d2d_differences_R120",
            lambda: figures_model.plot_d2d_curves(out, spacing=120.0, n_draws=5000),
        )
        for name, exp in figures_run.plan_run_figures(res):
            draw = figures_run.RUN_FIGURES[name]
            timed(f"{name} of {exp}", lambda d=draw, e=exp: d(res.subset(e), e, out))
        timed("report (text, summary)", lambda: render.write_report(root, results=res))
        shutil.rmtree(out)
        t = time.perf_counter()
        render.render_run(root, results=res)
        total = time.perf_counter() - t
    return {"per_figure": times, "render_run_s": total}


def _run_child(run_dir: Path, src: Path | None) -> dict:
    env = dict(os.environ)
    if src is not None:
        env["PYTHONPATH"] = str(src / "src") + os.pathsep + env.get("PYTHONPATH", "")
    proc = subprocess.run(
        [sys.executable, __file__, "--child", str(run_dir)],
        capture_output=True,
        text=True,
        env=env,
        check=False,
    )
    if proc.returncode:
        raise SystemExit(f"measurement failed:\n{proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _median(runs: list[dict]) -> dict:
    labels = list(runs[0]["per_figure"])
    per = {
        k: {
            m: statistics.median(r["per_figure"][k][m] for r in runs if k in r["per_figure"])
            for m in ("wall_s", "cpu_s")
        }
        for k in labels
    }
    return {"per_figure": per, "render_run_s": statistics.median(r["render_run_s"] for r in runs)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--repeat", type=int, default=1, help="Measurements of each tree.")
    ap.add_argument("--baseline-src", type=Path, default=None, help="Tree to compare with.")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(_child(args.run_dir)))
        return 0
    cur, base = [], []
    for _ in range(args.repeat):
        if args.baseline_src is not None:
            base.append(_run_child(args.run_dir, args.baseline_src))
        cur.append(_run_child(args.run_dir, None))
    now = _median(cur)
    before = _median(base) if base else None
    head = f"{'figure':<44} {'wall [s]':>9} {'cpu [s]':>8}"
    if before:
        head += f" {'base wall':>10} {'base cpu':>9}"
    print(head)
    for k, v in now["per_figure"].items():
        line = f"{k:<44} {v['wall_s']:>9.3f} {v['cpu_s']:>8.3f}"
        if before and k in before["per_figure"]:
            b = before["per_figure"][k]
            line += f" {b['wall_s']:>10.3f} {b['cpu_s']:>9.3f}"
        print(line)
    tot = {m: sum(v[m] for v in now["per_figure"].values()) for m in ("wall_s", "cpu_s")}
    line = f"{'sum (one process)':<44} {tot['wall_s']:>9.3f} {tot['cpu_s']:>8.3f}"
    if before:
        bt = {m: sum(v[m] for v in before["per_figure"].values()) for m in ("wall_s", "cpu_s")}
        line += f" {bt['wall_s']:>10.3f} {bt['cpu_s']:>9.3f}"
    print(line)
    line = f"{'render_run (parallel figures, report)':<44} {now['render_run_s']:>9.3f}"
    if before:
        line += f" {'':>8} {before['render_run_s']:>10.3f}"
    print(line)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps({"current": now, "baseline": before}, indent=1))
    print("wrote", OUT)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
