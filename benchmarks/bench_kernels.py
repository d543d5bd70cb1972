"""Per-solve time of the compiled kernels, and what they cost to compile on an empty cache.

Run from the repository root, one thread::

    NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/bench_kernels.py            # ~5 min
    NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/bench_kernels.py --quick    # ~40 s
    NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/bench_kernels.py --no-compile

The paper's geometry of ``bench_solvers.py`` (hex lattice, R = 90 m, the 12 nearest
nodes, unequal per-node range std, altimeter std 1 m, GPS guess), 200,000 trials, one
batch per call. Timed, each through its public function (the batch's validation and
preparation included), ``--repeat`` times interleaved, medians reported:

* ``gauss_newton`` (compiled), and beside it the kernel alone (the compiled prepare and
  the solver kernel, no Python validation);
* a plain batched numpy Gauss-Newton written here (:func:`numpy_gn`: dense inverse of the
  range-difference covariance, ``np.linalg.solve`` of the 3x3 normal equations, undamped,
  an active set of unconverged trials), on the same trials (``--numpy-trials`` fewer);
* ``gd``, ``huber``, ``tukey``, ``fde``;
* the bound (:func:`hexloc.bounds.tdoa_crlb_3d`, one mask per trial);
* the tracker's update (:meth:`hexloc.flight.tracking.TdoaEkf.step`: prediction, gated
  TDoA update of the 11 range differences, altimeter), per trial-epoch.

Ratios are to the numpy Gauss-Newton's per-solve time measured in the same run.

Compile time on an empty cache: each kernel's first call in a fresh subprocess with its
own empty ``NUMBA_CACHE_DIR`` (what a fresh install pays; helpers shared between kernels
count for each), then a second subprocess on the cache that wrote (the load time), and
the hexloc kernel modules such a process imports; and the first run's compile phase of
three small configs (the engine's warm-up, :data:`FIRST_RUNS`: the kernels a run uses,
several compiled at a time on a multi-core machine).

Output: a table on stdout and ``benchmarks/out/kernels.json``. Times depend on the machine
and its load; the JSON records the host.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench_solvers import scenario  # noqa: E402


# --------------------------------------------------------------------------------------------
# the plain batched numpy Gauss-Newton (the yardstick)
# --------------------------------------------------------------------------------------------
def numpy_gn(anchors, range_diff, range_std, x0, altitude, altitude_std, *, max_iter=50,
             xtol=1e-8):  # fmt: skip
    """Undamped Gauss-Newton on the weighted TDoA cost with the altimeter row, batched.

    The range-difference covariance ``C = diag(s_n^2) + s_0^2 11^T`` is inverted densely
    once per trial (``np.linalg.inv``); each iteration forms the residuals, the Jacobian
    ``G`` [K, N-1, 3], ``A = G^T C^-1 G + e_z e_z^T / s_h^2`` and solves the 3x3 system
    with ``np.linalg.solve``, on the trials not yet converged.
    """
    t_n, n_n, _ = anchors.shape
    s2 = range_std**2
    cov = np.einsum("ti,ij->tij", s2[:, 1:], np.eye(n_n - 1)) + s2[:, :1, None]
    cinv = np.linalg.inv(cov)
    aw = 1.0 / altitude_std**2
    x = x0.copy()
    conv = np.zeros(t_n, dtype=bool)
    idx = np.arange(t_n)
    for _ in range(max_iter):
        if idx.size == 0:
            break
        xa = x[idx]
        d = xa[:, None, :] - anchors[idx]
        r = np.linalg.norm(d, axis=2)
        u = d / r[..., None]
        g = u[:, 1:] - u[:, :1]
        e = (r[:, 1:] - r[:, :1]) - range_diff[idx]
        ci = cinv[idx]
        cg = ci @ g
        a = np.swapaxes(g, 1, 2) @ cg
        b = np.einsum("tnc,tn->tc", cg, e)
        a[:, 2, 2] += aw[idx]
        b[:, 2] += aw[idx] * (xa[:, 2] - altitude[idx])
        step = -np.linalg.solve(a, b[..., None])[..., 0]
        x[idx] = xa + step
        small = np.linalg.norm(step, axis=1) <= xtol * (1.0 + np.linalg.norm(xa, axis=1))
        conv[idx[small]] = True
        idx = idx[~small]
    return x, conv


# --------------------------------------------------------------------------------------------
# timing
# --------------------------------------------------------------------------------------------
def _batch(inputs: dict, n: int) -> dict:
    return {k: (v[:n] if isinstance(v, np.ndarray) else v) for k, v in inputs.items()}


def cases(inputs: dict, truth: np.ndarray, n_numpy: int) -> dict:
    """name -> (callable, number of solves per call)."""
    from hexloc.bounds import tdoa_crlb_3d
    from hexloc.flight.tracking import EkfParams, TdoaEkf
    from hexloc.solvers import solve
    from hexloc.solvers._core import compiled_arrays, prepare
    from hexloc.solvers._gn_jit import gauss_newton_kernel

    t_n = inputs["anchors"].shape[0]
    kw = {k: v for k, v in inputs.items() if k not in ("anchors", "range_diff")}
    a, rd = inputs["anchors"], inputs["range_diff"]

    def solver(method):
        return lambda: solve(method, a, rd, **kw)

    def gn_kernel():
        p = prepare(a, rd, compiled=True, **kw)
        return gauss_newton_kernel(*compiled_arrays(p), 100, 1e-8, 1e10, 100.0, 1e-10)

    sub = _batch(inputs, n_numpy)
    alt_std = np.full(n_numpy, 1.0)

    def gn_numpy():
        return numpy_gn(sub["anchors"], sub["range_diff"], sub["range_std"], sub["x0"],
                        sub["altitude"], alt_std)  # fmt: skip

    masks = np.ones((1, *a.shape[:2]), dtype=bool)

    def crlb():
        return tdoa_crlb_3d(a, truth, inputs["range_std"], masks, altitude_std=1.0)

    params = EkfParams()
    dt = 0.1
    prior = truth + 3.0 * np.random.default_rng(7).standard_normal(truth.shape)
    fix = np.full((t_n, 3), np.nan)

    def tracker():
        f = TdoaEkf.from_position(prior, 5.0, params)
        t0 = time.perf_counter()
        f.step(dt, a, rd, inputs["range_std"], None, inputs["altitude"], 1.0, fix, 5.0)
        return time.perf_counter() - t0

    tracker.self_timed = True
    return {
        "gauss_newton": (solver("gauss_newton"), t_n),
        "gauss_newton kernel": (gn_kernel, t_n),
        "numpy GN (plain)": (gn_numpy, n_numpy),
        "gd": (solver("gd"), t_n),
        "huber": (solver("huber"), t_n),
        "tukey": (solver("tukey"), t_n),
        "fde": (solver("fde"), t_n),
        "crlb (tdoa_crlb_3d)": (crlb, t_n),
        "tracker step (EKF)": (tracker, t_n),
    }


def time_cases(table: dict, repeat: int) -> dict:
    for fn, _ in table.values():  # warm-up: compile or load
        fn()
    runs: dict[str, list[float]] = {k: [] for k in table}
    for _ in range(repeat):
        for name, (fn, n) in table.items():
            if getattr(fn, "self_timed", False):
                dt = fn()
            else:
                t0 = time.perf_counter()
                fn()
                dt = time.perf_counter() - t0
            runs[name].append(dt / n * 1e6)
    return {k: {"median_us": float(np.median(v)), "runs_us": v} for k, v in runs.items()}


# --------------------------------------------------------------------------------------------
# cold-cache compile time
# --------------------------------------------------------------------------------------------
_COMPILE_SNIPPET = r"""
import json, sys, time
import numpy as np
which = sys.argv[1]
a = np.array([[[0.0, 0, 0], [60, 0, 2], [30, 52, 1], [-30, 52, 3], [0, -60, 1]]])
rd = np.array([[1.0, 2.0, 3.0, 4.0]])
std = np.ones((1, 5))
x0 = np.array([[10.0, 10, 20]])
if which == "ekf":
    from hexloc.flight.tracking import EkfParams, TdoaEkf
    f = TdoaEkf.from_position(x0, 5.0, EkfParams())
    call = lambda: f.step(0.1, a, rd, std, None, np.array([20.0]), 1.0, x0, 5.0)
elif which == "crlb":
    from hexloc.bounds import tdoa_crlb_3d
    call = lambda: tdoa_crlb_3d(a, x0, std, np.ones((1, 1, 5), bool), altitude_std=1.0)
else:
    from hexloc.solvers import solve
    call = lambda: solve(which, a, rd, range_std=std, x0=x0, altitude=np.array([20.0]),
                         altitude_std=1.0)
t0 = time.perf_counter()
call()
t1 = time.perf_counter()
call()
mods = sorted(m for m in sys.modules if m.startswith("hexloc") and m.endswith("_jit"))
print(json.dumps({"first": t1 - t0, "second": time.perf_counter() - t1, "modules": mods}))
"""

COMPILE_TARGETS = ("gauss_newton", "gd", "huber", "crlb", "ekf")

_FIRST_RUN_SNIPPET = r"""
import json, sys, time
from hexloc.experiment import load_config
from hexloc.experiment.runner import _warm_up
config = load_config(sys.argv[1])
t0 = time.perf_counter()
_warm_up(config)
print(json.dumps({"first": time.perf_counter() - t0, "modules": []}))
"""

#: Configs whose first run's compile phase (the engine's warm-up) is timed on an empty cache.
FIRST_RUNS = ("tests/data/tiny.toml", "tests/data/nlos_tiny.toml", "tests/data/flight_tiny.toml")


def compile_times(repeat: int) -> dict:
    src = str(HERE.parent / "src")
    out = {}
    targets = [(w, _COMPILE_SNIPPET, w) for w in COMPILE_TARGETS]
    targets += [(f"first run {Path(c).stem}", _FIRST_RUN_SNIPPET, str(HERE.parent / c))
                for c in FIRST_RUNS]  # fmt: skip
    for which, snippet, arg in targets:
        cold, warm, mods = [], [], []
        for _ in range(repeat):
            with tempfile.TemporaryDirectory(prefix="hexloc-numba-") as cache:
                env = dict(os.environ, NUMBA_CACHE_DIR=cache, NUMBA_NUM_THREADS="1",
                           PYTHONPATH=src)  # fmt: skip
                for sink in (cold, warm):
                    res = subprocess.run(
                        [sys.executable, "-c", snippet, arg],
                        env=env, capture_output=True, text=True, check=True,
                    )  # fmt: skip
                    rec = json.loads(res.stdout.strip().splitlines()[-1])
                    sink.append(rec["first"])
                    mods = rec["modules"]
        out[which] = {
            "cold_s": float(np.median(cold)),
            "cold_runs_s": cold,
            "cached_load_s": float(np.median(warm)),
            "modules": mods,
        }
    return out


# --------------------------------------------------------------------------------------------
def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=200_000)
    ap.add_argument("--numpy-trials", type=int, default=200_000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--compile-repeat", type=int, default=1)
    ap.add_argument("--quick", action="store_true", help="20,000 trials, 3 repeats")
    ap.add_argument("--no-compile", action="store_true", help="skip the cold-cache compiles")
    ap.add_argument("--only-compile", action="store_true")
    ap.add_argument("--out", default=str(HERE / "out" / "kernels.json"))
    args = ap.parse_args(argv)
    if args.quick:
        args.trials, args.numpy_trials, args.repeat = 20_000, 5_000, 3
    report: dict = {
        "host": platform.node(),
        "cpu_count": os.cpu_count(),
        "numba_num_threads": os.environ.get("NUMBA_NUM_THREADS"),
        "trials": args.trials,
        "numpy_trials": args.numpy_trials,
        "repeat": args.repeat,
    }
    if not args.only_compile:
        inputs, truth = scenario(np.random.default_rng(2024), args.trials, n_nodes=12)
        res = time_cases(cases(inputs, truth, min(args.numpy_trials, args.trials)), args.repeat)
        ref = res["numpy GN (plain)"]["median_us"]
        for v in res.values():
            v["ratio_to_numpy_gn"] = v["median_us"] / ref
        report["per_solve"] = res
        print(f"{'kernel':24s} {'us/solve':>10s} {'x numpy GN':>11s}   runs [us]")
        for k, v in res.items():
            runs = " ".join(f"{x:.3g}" for x in v["runs_us"])
            print(f"{k:24s} {v['median_us']:10.3f} {v['ratio_to_numpy_gn']:11.4f}   {runs}")
    if not args.no_compile:
        comp = compile_times(args.compile_repeat)
        report["compile"] = comp
        print(f"\n{'first call, empty cache':24s} {'cold [s]':>9s} {'cached [s]':>11s}  modules")
        for k, v in comp.items():
            mods = ", ".join(m.rsplit(".", 1)[-1] for m in v["modules"])
            print(f"{k:24s} {v['cold_s']:9.2f} {v['cached_load_s']:11.3f}  {mods}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(report, indent=1))
    return report


if __name__ == "__main__":
    main()
