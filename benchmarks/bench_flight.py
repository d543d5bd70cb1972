"""Speed and tracking gain of a flight batch (hexloc.flight.simulate_flight).

A straight flight at 10 m/s and 30 m, 10 Hz, from 100 m west of the centre node of a hex
grid (R = 60 m, 4 rings) eastwards, with spatially consistent links (TR 38.901 UMi
correlation distances), synchronised clocks, Algorithm 1 every epoch, Gauss-Newton with
``rssi`` weights and the constant-velocity EKF. The full run is 300 trials x 200 epochs
(60,000 epoch-solves); ``--quick`` runs 60 x 50.

    .venv/bin/python benchmarks/bench_flight.py --quick
    .venv/bin/python benchmarks/bench_flight.py               # the 300 x 200 target, < 30 s

Output: wall time of the whole batch (one process), per epoch-solve, and the snapshot and
tracked RMSE after a 2 s warm-up, on stdout and in ``benchmarks/out/flight.json``.

    .venv/bin/python benchmarks/bench_flight.py --engine --workers 2   # through the engine
    .venv/bin/python benchmarks/bench_flight.py --memory [--quick]     # peak RSS vs epochs

    .venv/bin/python benchmarks/bench_flight.py --tracker [--quick]    # compiled vs numpy EKF

``--tracker`` times the tracking filter alone, compiled (``backend="numba"``, the default)
against the numpy reference, side by side in one process: one
:meth:`hexloc.flight.tracking.TdoaEkf.step` per epoch (predict, gated TDoA update,
altimeter, reset after 5 misses) on the inputs of the flight above (Algorithm 1's masks
over 20 candidates, RSSI-predicted stds, altimeter, snapshot fixes; recorded once from a
flight run), for batches of 50 trials (an engine chunk) and 300; the backends alternate,
``--repeat`` rounds, medians reported per trial-epoch. The first-compile time of the kernel
is measured in a fresh process with an empty numba cache, and the load time from that cache
in another; then the whole flight batch with either tracker (solvers compiled), alternating.

``--engine`` runs the same flight as a config through :func:`hexloc.experiment.run`
(chunks of 50 trials on a local pool, Parquet rows, summary), the way ``hexloc run`` does.
``--memory`` measures, in fresh processes, the peak RSS of the block-wise simulation
(:meth:`hexloc.flight.FlightSimulation.blocks`, every block dropped after use, as the
engine turns it into rows) at 100 and at 400 epochs: flat in the epochs.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from hexloc import deployment
from hexloc.flight import (
    EkfParams,
    FlightScenario,
    FlightSimulation,
    SelectorSpec,
    SolverSpec,
    TdoaEkf,
    make_trajectory,
    simulate_flight,
)


def run(
    n_trials: int,
    n_epochs: int,
    seed: int = 0,
    backend: str = "numpy",
    tracker_backend: str = "numba",
) -> dict:
    rate = 10.0
    traj = make_trajectory(
        "line", None, n_trials, rate=rate, duration=n_epochs / rate, start=[-100.0, 0.0],
        heading=0.0, speed=10.0, height=30.0,
    )  # fmt: skip
    rng = np.random.default_rng(seed)
    nodes = deployment.draw_nodes(rng, deployment.hex_grid(60.0, 4), n_trials)
    sc = FlightScenario(spacing=60.0, h_nominal=30.0)
    solver = SolverSpec("gauss_newton", "rssi", {"backend": backend})
    t0 = time.perf_counter()
    trackers = {"ekf": EkfParams(backend=tracker_backend)}
    res = simulate_flight(
        rng, nodes, traj, sc, selectors=[SelectorSpec("alg1")], solvers=[solver], trackers=trackers
    )
    wall = time.perf_counter() - t0
    key = ("alg1", "gauss_newton", "rssi")
    after = res.times >= 2.0
    snap = res.errors(key)[0][:, after]
    track = res.errors(key, "ekf")[0][:, after]
    rmse_s = float(np.sqrt(np.nanmean(snap**2)))
    rmse_t = float(np.sqrt(np.nanmean(track**2)))
    return {
        "trials": n_trials,
        "epochs": n_epochs,
        "backend": backend,
        "tracker_backend": tracker_backend,
        "wall_s": wall,
        "us_per_epoch_solve": 1e6 * wall / (n_trials * n_epochs),
        "rmse_snapshot_m": rmse_s,
        "rmse_tracked_m": rmse_t,
        "ratio": rmse_t / rmse_s,
        "p90_snapshot_m": float(np.nanpercentile(snap, 90)),
        "p90_tracked_m": float(np.nanpercentile(track, 90)),
        "ref_changes_per_trial": float(res.ref_changed.sum(axis=1).mean()),
        "tdoa_accept_rate": float(res.tracks[key].tdoa_accepted["ekf"][:, 1:].mean()),
    }


def run_engine(n_trials: int, n_epochs: int, workers: int, seed: int = 0) -> dict:
    """The same flight through the engine (config, chunks, executor, Parquet, summary)."""
    from hexloc.experiment import parse_config
    from hexloc.experiment import run as run_config
    from hexloc.experiment.executors import LocalExecutor

    cfg = parse_config(
        {
            "name": "bench-flight",
            "seed": seed,
            "trials": n_trials,
            "chunk_size": 50,
            "rng_block": 10,
            "scenario": {"h_uav": 30.0, "spacing": 60.0, "rings": 4},
            "experiments": [
                {
                    "name": "line",
                    "flight": {
                        "trajectory": "line", "start": [-100.0, 0.0], "heading": 0.0,
                        "speed": 10.0, "rate": 10.0, "duration": n_epochs / 10.0,
                    },
                    "trackers": ["ekf"],
                    "selectors": [{"name": "alg1"}],
                    "solvers": [{"method": "gauss_newton", "weights": "rssi"}],
                }
            ],
        }
    )  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        ex = LocalExecutor(workers)
        try:
            t0 = time.perf_counter()
            store = run_config(cfg, Path(tmp) / "run", executor=ex)
            wall = time.perf_counter() - t0
        finally:
            ex.close()
        summary = json.loads((store.root / "summary.json").read_text())
    rmse = {g["tracker"]: g["rmse"] for g in summary["groups"]}
    return {
        "mode": "engine",
        "trials": n_trials,
        "epochs": n_epochs,
        "workers": workers,
        "wall_s": wall,
        "us_per_epoch_solve": 1e6 * wall / (n_trials * n_epochs),
        "rmse_snapshot_m": rmse.get("snapshot"),
        "rmse_tracked_m": rmse.get("ekf"),
    }


def _blocks_only(n_trials: int, n_epochs: int) -> None:
    """Child of ``--memory``: run the blocks, drop each, print the peak RSS [MB]."""
    rate = 10.0
    traj = make_trajectory(
        "line", None, n_trials, rate=rate, duration=n_epochs / rate, start=[-100.0, 0.0],
        heading=0.0, speed=10.0, height=30.0,
    )  # fmt: skip
    rng = np.random.default_rng(0)
    nodes = deployment.draw_nodes(rng, deployment.hex_grid(60.0, 4), n_trials)
    sim = FlightSimulation(nodes, traj, FlightScenario(spacing=60.0, h_nominal=30.0))
    n = 0
    for block in sim.blocks(rng):
        n += block.epochs.size
    assert n == n_epochs
    print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0)


def run_memory(n_trials: int, epochs: tuple[int, ...] = (100, 400)) -> dict:
    out: dict = {"mode": "memory", "trials": n_trials}
    for e in epochs:
        cmd = [
            sys.executable,
            __file__,
            "--rss-child",
            "--trials",
            str(n_trials),
            "--epochs",
            str(e),
        ]
        res = subprocess.run(cmd, capture_output=True, text=True, check=True)
        out[f"peak_rss_mb_{e}_epochs"] = float(res.stdout.split()[-1])
    return out


def _record_tracker_inputs(n_trials: int, n_epochs: int, seed: int = 0) -> list[tuple]:
    """The arguments of every TdoaEkf.step of one flight run (epochs 1..E-1)."""
    calls: list[tuple] = []
    original = TdoaEkf.step

    def spy(self, *args):
        calls.append(tuple(np.copy(a) if isinstance(a, np.ndarray) else a for a in args))
        return original(self, *args)

    TdoaEkf.step = spy
    try:
        run(n_trials, n_epochs, seed=seed, backend="numba")
    finally:
        TdoaEkf.step = original
    return calls


def _time_tracker(calls: list[tuple], start: np.ndarray, backend: str) -> float:
    """Wall time of one tracker over the recorded epochs [s]."""
    f = TdoaEkf.from_position(start, 5.0, EkfParams(reset_after=5, backend=backend))
    t0 = time.perf_counter()
    for args in calls:
        f.step(*args)
    return time.perf_counter() - t0


_COMPILE_CHILD = """
import time
t0 = time.perf_counter()
import numba  # noqa: F401
from hexloc.flight.tracking import warm_up
t1 = time.perf_counter()
warm_up()
print(t1 - t0, time.perf_counter() - t1)
"""


def _compile_times() -> dict:
    """First compile of the step kernel (empty numba cache), then a load from that cache,
    each in a fresh process (imports timed apart) [s]."""
    import os

    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        for label in ("first_compile_s", "cached_load_s"):
            res = subprocess.run(
                [sys.executable, "-c", _COMPILE_CHILD],
                capture_output=True, text=True, check=True, env=env,
            )  # fmt: skip
            imp, warm = (float(v) for v in res.stdout.split())
            out[label] = warm
            out[label.replace("_s", "_import_s")] = imp
    return out


def run_tracker(quick: bool, repeat: int) -> dict:
    """Compiled vs numpy tracker per trial-epoch, side by side (see the module docstring)."""
    n_e = 50 if quick else 200
    out: dict = {"mode": "tracker", "epochs": n_e, "repeat": repeat}
    out.update(_compile_times())
    for n_t in (50, 300):
        calls = _record_tracker_inputs(n_t, n_e)
        start = calls[0][7]  # any finite start will do: the first epoch's fix
        start = np.where(np.isfinite(start), start, 0.0)
        times: dict[str, list[float]] = {"numba": [], "numpy": []}
        _time_tracker(calls[:2], start, "numba")  # load the kernel outside the timing
        for r in range(repeat):
            for b in ("numba", "numpy") if r % 2 == 0 else ("numpy", "numba"):
                times[b].append(_time_tracker(calls, start, b))
        per = n_t * len(calls)
        for b, ts in times.items():
            out[f"us_per_trial_epoch_{b}_T{n_t}"] = 1e6 * float(np.median(ts)) / per
        out[f"speedup_T{n_t}"] = float(np.median(times["numpy"]) / np.median(times["numba"]))
    # The whole flight batch (solvers compiled) with either tracker, alternating.
    n_t = 60 if quick else 300
    walls: dict[str, list[float]] = {"numba": [], "numpy": []}
    for r in range(max(2, repeat // 3)):
        for b in ("numba", "numpy") if r % 2 == 0 else ("numpy", "numba"):
            walls[b].append(run(n_t, n_e, backend="numba", tracker_backend=b)["wall_s"])
    for b, ws in walls.items():
        out[f"flight_{n_t}x{n_e}_wall_s_tracker_{b}"] = float(np.median(ws))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="60 trials x 50 epochs")
    ap.add_argument("--trials", type=int, default=None)
    ap.add_argument("--epochs", type=int, default=None)
    ap.add_argument("--backend", choices=("numpy", "numba"), default="numpy")
    ap.add_argument("--engine", action="store_true", help="through the engine (hexloc run)")
    ap.add_argument("--workers", type=int, default=2, help="engine worker processes")
    ap.add_argument("--memory", action="store_true", help="peak RSS at 100 vs 400 epochs")
    ap.add_argument("--tracker", action="store_true", help="compiled vs numpy EKF, side by side")
    ap.add_argument("--repeat", type=int, default=7, help="--tracker rounds (medians)")
    ap.add_argument("--rss-child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    n_t = args.trials or (60 if args.quick else 300)
    n_e = args.epochs or (50 if args.quick else 200)
    if args.rss_child:
        _blocks_only(n_t, n_e)
        return
    if args.tracker:
        out = run_tracker(args.quick, args.repeat)
    elif args.memory:
        out = run_memory(n_t)
    elif args.engine:
        out = run_engine(n_t, n_e, args.workers)
    else:
        if args.backend == "numba":
            run(4, 3, backend="numba")  # compile (or load) the kernel outside the timing
        out = run(n_t, n_e, backend=args.backend)
    for k, v in out.items():
        print(f"{k:>24}: {v:.4g}" if isinstance(v, float) else f"{k:>24}: {v}")
    name = {"tracker": "flight_tracker", "memory": "flight_memory", "engine": "flight_engine"}
    name = next((v for k, v in name.items() if getattr(args, k)), "flight")
    path = Path(__file__).parent / "out" / f"{name}.json"
    path.parent.mkdir(exist_ok=True)
    path.write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
