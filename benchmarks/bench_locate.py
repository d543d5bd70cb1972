"""Speed of the localizer's compiled parts, and of `hexloc locate` end to end.

    python benchmarks/bench_locate.py [--rows 1000000] [--windows 20000]

Prints the asynchronous tracker's rate (filter only, and filter with the smoother's
storage and backward pass; without and with the eight anchors' bias states) in
measurements per second, the snapshot fixes' rate (windows
of 30 rows, Tukey loss, altimeter, two starts) in fixes per second, and the wall time of
`hexloc locate` on a simulated 30,000-row flight against that flight's duration. Each rate
is the best of three runs after a warm-up call (compilation excluded).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from hexloc.flight.stream import EVENT_TDOA, track
from hexloc.locate.synthetic import ROOM_ANCHORS, simulate_log
from hexloc.solvers import solve_pairs


def best(fn, n=3):
    fn()
    times = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rows", type=int, default=1_000_000)
    ap.add_argument("--windows", type=int, default=20_000)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    n = args.rows
    t = np.sort(rng.uniform(0, n / 300.0, n))
    p = np.stack([np.cos(0.5 * t), np.sin(0.5 * t), np.full(n, 1.2)], 1)
    i = rng.integers(0, 8, n)
    j = (i + rng.integers(1, 8, n)) % 8
    a = ROOM_ANCHORS
    d = np.linalg.norm(p - a[j], axis=1) - np.linalg.norm(p - a[i], axis=1)
    d += 0.1 * rng.normal(size=n)
    kind = np.full(n, EVENT_TDOA)
    std = np.full(n, 0.1)
    kw = dict(x_init=p[0], position_std=[0.1] * 3)
    for bias in (0.0, 0.15):
        for smooth in (False, True):
            sec = best(
                lambda s=smooth, b=bias: track(a, kind, t, i, j, d, std, **kw, smooth=s, bias_std=b)
            )
            label = ("tracker + smoother" if smooth else "tracker (filter)") + (
                ", 8 biases" if bias else ""
            )
            print(f"{label:30s} {n / sec / 1e6:6.2f} M measurements/s ({sec:.3f} s for {n})")

    w, k = args.windows, 30
    pos = rng.uniform([-2, -3, 0.5], [3, 2.5, 2.2], (w, 3))
    pi = rng.integers(0, 8, (w, k))
    pj = (pi + rng.integers(1, 8, (w, k))) % 8
    pairs = np.stack([pi, pj], -1)
    ab = np.broadcast_to(a, (w, 8, 3))
    rows = np.arange(w)[:, None]
    dd = np.linalg.norm(pos[:, None] - ab[rows, pj], axis=-1)
    dd -= np.linalg.norm(pos[:, None] - ab[rows, pi], axis=-1)
    dd += 0.1 * rng.normal(size=dd.shape)
    x0 = np.broadcast_to(a.mean(0), (w, 3))

    def fixes() -> None:
        solve_pairs("tukey", ab, pairs, dd, pair_std=0.1, x0=x0, altitude=pos[:, 2],
                    altitude_std=0.03)  # fmt: skip

    sec = best(fixes)
    print(f"{'snapshot fixes':30s} {w / sec:8.0f} fixes/s (one start; {w} windows of {k} rows)")

    with tempfile.TemporaryDirectory() as tmp:
        folder = simulate_log(Path(tmp) / "f", rng, duration=100.0, rate=300.0)
        out = Path(tmp) / "out"
        cmd = [sys.executable, "-m", "hexloc", "locate", str(folder), "--out", str(out), "-q"]
        subprocess.run(cmd, check=True)  # warm the numba cache
        for extra in ([], ["--no-figures"]):
            t0 = time.perf_counter()
            subprocess.run(cmd + extra, check=True)
            sec = time.perf_counter() - t0
            print(
                f"hexloc locate {' '.join(extra) or '(figures)':16s} {sec:5.2f} s for a 100 s, "
                f"30,000-row flight ({sec / 100.0:.3f} of its duration, start-up included)"
            )


if __name__ == "__main__":
    main()
