"""Run every benchmark of this folder, one after the other, and print a table of them.

    .venv/bin/python benchmarks/run_all.py            # every bench_*.py
    .venv/bin/python benchmarks/run_all.py solvers links   # those whose name contains a word

Each script prints its own numbers and writes ``benchmarks/out/<name>.json``; this prints,
at the end, one line per script: how it ended, its wall time and its output file. A
script that needs an input (a run directory, a sub-command) is run with the arguments
listed in :data:`ARGS`. Run on an otherwise idle machine: the scripts measure wall time.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
OUT = HERE / "out"

#: Arguments of the scripts that need some; a string skips the script and says why.
ARGS: dict[str, list[str] | str] = {
    "bench_estimation.py": ["chan"],
    "bench_figures.py": "needs a finished run directory: bench_figures.py RUN_DIR",
}


def scripts(words: list[str]) -> list[Path]:
    """The bench_*.py scripts, in name order, those matching any of ``words`` if given."""
    found = sorted(HERE.glob("bench_*.py"))
    return [p for p in found if not words or any(w in p.stem for w in words)]


def table(rows: list[tuple[str, str, float | None, str]]) -> str:
    """The summary as an aligned text table."""
    head = ("benchmark", "result", "wall [s]", "output")
    cells = [head] + [(n, r, "-" if t is None else f"{t:.1f}", o) for n, r, t, o in rows]
    widths = [max(len(c[i]) for c in cells) for i in range(len(head))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)) for row in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    rows = []
    for path in scripts(argv):
        extra = ARGS.get(path.name, [])
        if isinstance(extra, str):
            rows.append((path.name, f"skipped ({extra})", None, ""))
            continue
        print(f"== {path.name} {' '.join(extra)}".rstrip(), flush=True)
        t0 = time.perf_counter()
        code = subprocess.run([sys.executable, str(path), *extra], check=False).returncode
        wall = time.perf_counter() - t0
        out = OUT / f"{path.stem.removeprefix('bench_')}.json"
        rows.append(
            (path.name, "ok" if code == 0 else f"failed (exit {code})", wall,
             str(out.relative_to(HERE.parent)) if out.exists() else "stdout")
        )  # fmt: skip
    print()
    print(table(rows))
    return 1 if any(r[1].startswith("failed") for r in rows) else 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
