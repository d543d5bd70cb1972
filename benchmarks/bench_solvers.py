"""Accuracy and speed of hexloc's batched TDoA solvers against the CRLB, SciPy and ewgeo.

Run from the repository root::

    .venv/bin/python benchmarks/bench_solvers.py --quick    # ~10 s, no ewgeo
    .venv/bin/python benchmarks/bench_solvers.py            # ~30-60 s
    .venv/bin/python benchmarks/bench_solvers.py --trials 20000 --scipy-trials 2000

Compiled against numpy (the section ``compiled``): ``gauss_newton`` and ``gd`` (max_iter
300, as in the paper configs) on a batch shaped like the pipeline's, padded to N = 20 nodes
with 4-20 used per trial (about 12 on average), each with ``backend="numba"`` (the
default) and ``backend="numpy"`` (the reference), timed side by side in one process, with
the largest position difference between the two. Next to them the *physical floor of a
solve*: the time of one residual + Jacobian + normal-matrix pass over the used nodes at the
initial guess (the compiled ``evaluate`` of the kernels, in a loop over trials that does
nothing else), times the passes a solve needs (its iterations plus the initial one). No
implementation of the same algorithm can do less arithmetic per solve; the gap between it
and the measured time is the kernel's bookkeeping (step solve, acceptance, copies, the
final checks and the compiled prepare).

Scenario (the paper's; docs/models/deployment.md and measurement.md): hex lattice,
spacing R = 90 m, node heights U(0, 5) m, UAV uniform in the R/2 disc around the centre
node at U(20, 30) m height, the 12 nearest nodes (node 0, the nearest, is the reference),
per-node range std 2 m * (d/50 m)^1.25
(distance^(eta/2) with eta = 2.5), altimeter std 1 m, GPS guess x0 = truth + N(0, 5 m^2 I).

Reported per solver: RMSE / sqrt(mean trace CRLB), the fraction of trials whose error exceeds 6
times their own sqrt(trace CRLB), convergence rate, and time per solve. The SciPy baseline
solves the same trials one by one with ``scipy.optimize.least_squares`` on the whitened
residuals (plus the altimeter row), both with its defaults (TRF, finite-difference Jacobian)
and tuned (``method="lm"`` with the analytic Jacobian). ewgeo (PyPI ``ewgeo``) runs in its own
venv (``benchmarks/.venv-bench``) in a subprocess on the same inputs; it has no altimeter prior,
so it is compared with hexloc's solvers without the altimeter, against the no-altimeter bound.

Results go to stdout and ``benchmarks/out/solvers.json``.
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
BENCH_VENV_PY = HERE / ".venv-bench" / "bin" / "python"


# --------------------------------------------------------------------------------------------
# scenario
# --------------------------------------------------------------------------------------------
def _hex_grid(spacing: float, rings: int) -> np.ndarray:
    try:
        from hexloc.deployment import hex_grid

        return np.asarray(hex_grid(spacing, rings), dtype=float)
    except ImportError:  # the deployment module is written in parallel
        pts = [
            (spacing * (q + r / 2), spacing * r * np.sqrt(3) / 2)
            for q in range(-rings, rings + 1)
            for r in range(max(-rings, -q - rings), min(rings, -q + rings) + 1)
        ]
        return np.array(pts)


def scenario(rng: np.random.Generator, n_trials: int, *, spacing=90.0, n_nodes=12, rings=4):
    xy = _hex_grid(spacing, rings)
    m = xy.shape[0]
    nodes = np.concatenate(
        [np.broadcast_to(xy, (n_trials, m, 2)), rng.uniform(0, 5, (n_trials, m, 1))], axis=2
    )
    rho = spacing / 2 * np.sqrt(rng.uniform(0, 1, n_trials))
    phi = rng.uniform(0, 2 * np.pi, n_trials)
    uav = np.stack([rho * np.cos(phi), rho * np.sin(phi), rng.uniform(20, 30, n_trials)], axis=1)
    dist = np.linalg.norm(nodes - uav[:, None], axis=2)
    order = np.argsort(dist, axis=1)[:, :n_nodes]
    anchors = np.take_along_axis(nodes, order[..., None], axis=1)
    d = np.take_along_axis(dist, order, axis=1)
    std = 2.0 * (d / 50.0) ** 1.25
    meas = d + std * rng.standard_normal(d.shape)
    inputs = dict(
        anchors=anchors,
        range_diff=meas[:, 1:] - meas[:, :1],
        range_std=std,
        x0=uav + np.sqrt(5.0) * rng.standard_normal((n_trials, 3)),
        altitude=uav[:, 2] + rng.standard_normal(n_trials),
        altitude_std=1.0,
    )
    return inputs, uav


def no_altitude(inputs: dict) -> dict:
    return {k: v for k, v in inputs.items() if k not in ("altitude", "altitude_std")}


def metrics(position, truth, crlb, converged=None) -> dict:
    err2 = np.sum((position - truth) ** 2, axis=1)
    tr = np.trace(crlb, axis1=1, axis2=2)
    finite = np.isfinite(err2)
    inlier = finite & (err2 <= 36.0 * tr)
    out = {
        "n": len(err2),
        "rmse_over_crlb_within_6x": float(np.sqrt(np.mean(err2[inlier]) / np.mean(tr[inlier]))),
        "rmse_m": float(np.sqrt(np.mean(err2[finite]))),
        "sqrt_mean_trace_crlb_m": float(np.sqrt(np.mean(tr[finite]))),
        "rmse_over_crlb": float(np.sqrt(np.mean(err2[finite]) / np.mean(tr[finite]))),
        "frac_beyond_6x_bound": float(np.mean(~finite | (err2 > 36.0 * tr))),
        "frac_nan": float(np.mean(~finite)),
    }
    if converged is not None:
        out["converged_rate"] = float(np.mean(converged))
    return out


def timed(fn, repeats=3):
    """Best of ``repeats`` runs, in CPU seconds of this process (the solvers are single
    threaded; CPU time is far less disturbed than wall time by other load on a shared
    machine)."""
    best, result = np.inf, None
    for _ in range(repeats):
        t0 = time.process_time()
        result = fn()
        best = min(best, time.process_time() - t0)
    return best, result


# --------------------------------------------------------------------------------------------
# SciPy per-trial baseline
# --------------------------------------------------------------------------------------------
def scipy_loop(inputs: dict, idx: np.ndarray, *, tuned: bool) -> np.ndarray:
    from scipy.optimize import least_squares

    out = np.empty((idx.size, 3))
    alt = inputs.get("altitude")
    for k, t in enumerate(idx):
        a = inputs["anchors"][t]
        rd = inputs["range_diff"][t]
        s = inputs["range_std"][t]
        cov = np.diag(s[1:] ** 2) + s[0] ** 2
        whiten = np.linalg.cholesky(np.linalg.inv(cov)).T  # W^T W = C^-1
        h = None if alt is None else alt[t]

        def fun(x, a=a, rd=rd, whiten=whiten, h=h):
            r = np.linalg.norm(x - a, axis=1)
            res = whiten @ ((r[1:] - r[0]) - rd)
            return res if h is None else np.append(res, x[2] - h)

        def jac(x, a=a, whiten=whiten, h=h):
            d = x - a
            u = d / np.linalg.norm(d, axis=1)[:, None]
            g = whiten @ (u[1:] - u[0])
            return g if h is None else np.vstack([g, [0.0, 0.0, 1.0]])

        if tuned:
            sol = least_squares(fun, inputs["x0"][t], jac=jac, method="lm")
        else:
            sol = least_squares(fun, inputs["x0"][t])
        out[k] = sol.x
    return out


# --------------------------------------------------------------------------------------------
# ewgeo, in its own venv
# --------------------------------------------------------------------------------------------
EWGEO_WORKER = r"""
import json, sys, time, warnings
import numpy as np
from ewgeo.tdoa import TDOAPassiveSurveillanceSystem
from ewgeo.tdoa.solvers import chan_ho
from ewgeo.utils.covariance import CovarianceMatrix
d = np.load(sys.argv[1])
A, RD, S, X0 = d["anchors"], d["range_diff"], d["range_std"], d["x0"]
T = A.shape[0]
ls = np.full((T, 3), np.nan); ch = np.full((T, 3), np.nan)
t_ls = t_ch = 0.0
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    for t in range(T):
        cov = np.diag(S[t] ** 2)
        t0 = time.perf_counter()
        pss = TDOAPassiveSurveillanceSystem(x=A[t].T, cov=cov, variance_is_toa=False, ref_idx=0)
        x, _ = pss.least_square(zeta=RD[t], x_init=X0[t], max_num_iterations=100)
        t_ls += time.perf_counter() - t0
        ls[t] = x
        t0 = time.perf_counter()
        ch[t] = chan_ho(A[t].T, RD[t], CovarianceMatrix(cov), ref_idx=0, do_resample=True)
        t_ch += time.perf_counter() - t0
import ewgeo, importlib.metadata as md
np.savez(sys.argv[2], least_square=ls, chan_ho=ch)
info = {"least_square_s": t_ls / T, "chan_ho_s": t_ch / T, "version": md.version("ewgeo")}
print(json.dumps(info))
"""


def run_ewgeo(inputs: dict, idx: np.ndarray) -> dict:
    if not BENCH_VENV_PY.exists():
        return {"error": f"benchmark venv not found at {BENCH_VENV_PY}; see benchmarks/README.md"}
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "in.npz"
        dst = Path(tmp) / "out.npz"
        np.savez(src, **{k: inputs[k][idx] for k in ("anchors", "range_diff", "range_std", "x0")})
        proc = subprocess.run(
            [str(BENCH_VENV_PY), "-c", EWGEO_WORKER, str(src), str(dst)],
            capture_output=True,
            text=True,
            timeout=300,
        )
        if proc.returncode != 0:
            return {"error": proc.stderr.strip().splitlines()[-1] if proc.stderr else "failed"}
        info = json.loads(proc.stdout.strip().splitlines()[-1])
        res = np.load(dst)
        return {**info, "least_square": res["least_square"], "chan_ho": res["chan_ho"]}


# --------------------------------------------------------------------------------------------
# compiled against numpy, and the floor
# --------------------------------------------------------------------------------------------
def padded(rng: np.random.Generator, n_trials: int, n_max: int = 20):
    """The pipeline's shape: N = n_max nodes per trial, a random 4..n_max of them used."""
    inputs, truth = scenario(rng, n_trials, n_nodes=n_max)
    k = rng.integers(4, n_max + 1, n_trials)
    mask = np.arange(n_max)[None, :] < k[:, None]
    return {**inputs, "mask": mask}, truth


def _pass_kernel():
    from numba import njit

    from hexloc.solvers._kernels import SCHEDULE_BOUNDS, compact, evaluate, schedule

    @njit
    def one_pass(anchors, range_diff, weights, gamma, x0, valid, mask, has_alt, alt, alt_w):
        t_n, n_n = anchors.shape[0], anchors.shape[1]
        a, rd, w = np.empty((n_n, 3)), np.empty(n_n - 1), np.empty(n_n - 1)
        d, r, e = np.empty((n_n, 3)), np.empty(n_n), np.empty(n_n - 1)
        g, nm = np.empty(3), np.empty(6)
        slot = np.empty(n_n, dtype=np.int64)
        order = np.empty(2 * n_n, dtype=np.int64)
        bounds = np.empty(SCHEDULE_BOUNDS, dtype=np.int64)
        buf, acc = np.empty((7, n_n)), np.empty((4, 8))
        total = 0.0
        for t in range(t_n):
            m = compact(mask[t], anchors[t], range_diff[t], weights[t], a, rd, w)
            schedule(mask[t], slot, order, bounds)
            total += evaluate(
                m, a, rd, w, gamma[t], x0[t], has_alt, alt[t], alt_w[t], d, r, e, g, nm,
                slot, order, bounds, buf, acc,
            )  # fmt: skip
        return total

    return one_pass


def compiled_section(rng: np.random.Generator, n_trials: int, repeats: int) -> dict:
    from hexloc.solvers import solve
    from hexloc.solvers._core import compiled_arrays, prepare

    inputs, _ = padded(rng, n_trials)
    out: dict = {"trials": n_trials, "mean_used_nodes": float(inputs["mask"].sum(1).mean())}
    p = prepare(**inputs, compiled=True)
    arrays = compiled_arrays(p)
    one_pass = _pass_kernel()
    one_pass(*arrays)
    pass_s, _ = timed(lambda: one_pass(*arrays), repeats)
    pass_us = 1e6 * pass_s / n_trials
    out["one_pass_us"] = pass_us
    prep_s, _ = timed(lambda: prepare(**inputs, compiled=True), repeats)
    out["compiled_prepare_us"] = 1e6 * prep_s / n_trials
    for method, opts in (("gauss_newton", {}), ("gd", {"max_iter": 300})):
        row = {}
        sols = {}
        for backend in ("numba", "numpy"):
            solve(method, **{k: v[:50] for k, v in inputs.items() if k != "altitude_std"},
                  altitude_std=1.0, backend=backend, **opts)  # fmt: skip
            dt, sol = timed(lambda b=backend, m=method, o=opts: solve(m, **inputs, backend=b, **o),
                            repeats)  # fmt: skip
            sols[backend] = sol
            row[f"{backend}_us"] = 1e6 * dt / n_trials
        a, b = sols["numba"], sols["numpy"]
        passes = float(np.mean(a.iterations + 1))
        row.update(
            speedup=row["numpy_us"] / row["numba_us"],
            mean_passes=passes,
            floor_us=passes * pass_us,
            numba_over_floor=row["numba_us"] / (passes * pass_us),
            max_position_diff_m=float(np.nanmax(np.abs(a.position - b.position))),
            same_iterations=bool(np.array_equal(a.iterations, b.iterations)),
            same_converged=bool(np.array_equal(a.converged, b.converged)),
            at_pass_cap=int(np.sum(a.iterations >= opts.get("max_iter", 100))),
        )
        out[method] = row
    return out


# --------------------------------------------------------------------------------------------
def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=5000)
    ap.add_argument("--scipy-trials", type=int, default=500)
    ap.add_argument("--ewgeo-trials", type=int, default=500)
    ap.add_argument("--seed", type=int, default=20240601)
    ap.add_argument("--no-ewgeo", action="store_true")
    ap.add_argument("--out", type=Path, default=HERE / "out" / "solvers.json")
    ap.add_argument("--quick", action="store_true", help="2000 trials, 100 for SciPy, no ewgeo")
    args = ap.parse_args(argv)
    if args.quick:
        args.trials, args.scipy_trials, args.no_ewgeo = 2000, 100, True

    from hexloc.bounds import tdoa_crlb
    from hexloc.solvers import solve

    t_start = time.perf_counter()
    rng = np.random.default_rng(args.seed)
    inputs, truth = scenario(rng, args.trials)
    crlb = tdoa_crlb(inputs["anchors"], truth, inputs["range_std"], altitude_std=1.0)
    crlb_noalt = tdoa_crlb(inputs["anchors"], truth, inputs["range_std"])
    report: dict = {
        "scenario": {
            "trials": args.trials,
            "seed": args.seed,
            "spacing_m": 90.0,
            "n_nodes": 12,
            "node_height_m": [0, 5],
            "uav_height_m": [20, 30],
            "range_std": "2 m * (d / 50 m)^1.25",
            "altitude_std_m": 1.0,
            "gps_var_m2": 5.0,
        },
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count()},
        "hexloc": {},
    }

    report["compiled"] = compiled_section(rng, args.trials, 3)
    runs = {
        "gauss_newton": ("gauss_newton", inputs, {}, crlb),
        "gauss_newton_numpy": ("gauss_newton", inputs, {"backend": "numpy"}, crlb),
        "gd": ("gd", inputs, {}, crlb),
        "gd_numpy": ("gd", inputs, {"backend": "numpy"}, crlb),
        "pseudorange": ("pseudorange", inputs, {}, crlb),
        "chan": ("chan", inputs, {}, crlb),
        "chan_squares_stage2": ("chan", inputs, {"stage2": "squares"}, crlb),
        "gd_no_altimeter": ("gd", no_altitude(inputs), {}, crlb_noalt),
        "gauss_newton_no_altimeter": ("gauss_newton", no_altitude(inputs), {}, crlb_noalt),
        "chan_no_altimeter": ("chan", no_altitude(inputs), {}, crlb_noalt),
        "chan_no_altimeter_linear_stage2": (
            "chan",
            no_altitude(inputs),
            {"stage2": "linear"},
            crlb_noalt,
        ),
    }
    sols = {}
    for name, (method, kw, opts, bound) in runs.items():
        solve(
            method,
            **{k: (v[:50] if isinstance(v, np.ndarray) else v) for k, v in kw.items()},
            **opts,
        )
        dt, sol = timed(lambda method=method, kw=kw, opts=opts: solve(method, **kw, **opts))
        sols[name] = sol
        m = metrics(sol.position, truth, bound, sol.converged)
        m["time_per_solve_us"] = 1e6 * dt / args.trials
        m["mean_iterations"] = float(np.mean(sol.iterations))
        report["hexloc"][name] = m

    gn, gd = sols["gauss_newton"], sols["gd"]
    both = gn.converged & gd.converged
    report["gd_vs_gauss_newton"] = {
        "gd_converged_rate": float(np.mean(gd.converged)),
        "max_distance_m": float(
            np.max(np.linalg.norm(gd.position[both] - gn.position[both], axis=1))
        ),
    }

    # SciPy baseline on the first scipy-trials trials (same inputs)
    idx = np.arange(min(args.scipy_trials, args.trials))
    scipy_rep = {}
    gn_us = report["hexloc"]["gauss_newton"]["time_per_solve_us"]
    for tuned in (False, True):
        key = "least_squares_lm_analytic_jac" if tuned else "least_squares_default"
        t0 = time.perf_counter()
        pos = scipy_loop(inputs, idx, tuned=tuned)
        us = 1e6 * (time.perf_counter() - t0) / idx.size
        m = metrics(pos, truth[idx], crlb[idx])
        m["time_per_solve_us"] = us
        m["gauss_newton_speedup"] = us / gn_us
        np_us = report["hexloc"]["gauss_newton_numpy"]["time_per_solve_us"]
        m["gauss_newton_numpy_speedup"] = us / np_us
        m["max_distance_to_gauss_newton_m"] = float(
            np.max(np.linalg.norm(pos - gn.position[idx], axis=1))
        )
        scipy_rep[key] = m
    report["scipy"] = scipy_rep

    # ewgeo on identical inputs, without the altimeter (it has no altimeter prior)
    if not args.no_ewgeo:
        eidx = np.arange(min(args.ewgeo_trials, args.trials))
        ew = run_ewgeo(inputs, eidx)
        if "error" in ew:
            report["ewgeo"] = {"error": ew["error"]}
        else:
            report["ewgeo"] = {"version": ew["version"], "trials": int(eidx.size)}
            for key, ref in (
                ("least_square", "gauss_newton_no_altimeter"),
                ("chan_ho", "chan_no_altimeter"),
            ):
                m = metrics(ew[key], truth[eidx], crlb_noalt[eidx])
                m["time_per_solve_us"] = 1e6 * ew[f"{key}_s"]
                hx = sols[ref]
                m["hexloc_counterpart"] = ref
                m["hexloc_counterpart_on_same_trials"] = metrics(
                    hx.position[eidx], truth[eidx], crlb_noalt[eidx]
                )
                m["hexloc_speedup"] = (
                    m["time_per_solve_us"] / report["hexloc"][ref]["time_per_solve_us"]
                )
                report["ewgeo"][key] = m
    report["wall_time_s"] = time.perf_counter() - t_start

    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2))
    _print(report)
    return report


def _print(report: dict) -> None:
    w = sys.stdout.write
    sc = report["scenario"]
    w(
        f"hex R={sc['spacing_m']} m, {sc['n_nodes']} nodes, {sc['trials']} trials, "
        f"seed {sc['seed']}\n"
    )
    w(f"{'solver':32s} {'RMSE/CRLB':>9s} {'>6x':>7s} {'conv':>7s} {'us/solve':>9s} {'iters':>6s}\n")
    for name, m in report["hexloc"].items():
        w(
            f"{name:32s} {m['rmse_over_crlb']:9.4f} {m['frac_beyond_6x_bound']:7.4f} "
            f"{m['converged_rate']:7.4f} {m['time_per_solve_us']:9.2f} "
            f"{m['mean_iterations']:6.2f}\n"
        )
    c = report["compiled"]
    w(
        f"\ncompiled vs numpy, padded N = 20, {c['mean_used_nodes']:.1f} used nodes on average, "
        f"{c['trials']} trials (CPU time per solve):\n"
        f"  one residual+Jacobian+normal pass over the used nodes: {c['one_pass_us']:.3f} us; "
        f"compiled prepare {c['compiled_prepare_us']:.3f} us\n"
    )
    w(
        f"  {'solver':14s} {'numpy us':>9s} {'numba us':>9s} {'speedup':>8s} {'passes':>7s} "
        f"{'floor us':>9s} {'/floor':>7s} {'max diff m':>11s} {'same its':>9s} {'at cap':>7s}\n"
    )
    for name in ("gauss_newton", "gd"):
        r = c[name]
        w(
            f"  {name:14s} {r['numpy_us']:9.2f} {r['numba_us']:9.2f} {r['speedup']:8.1f} "
            f"{r['mean_passes']:7.1f} {r['floor_us']:9.3f} {r['numba_over_floor']:7.2f} "
            f"{r['max_position_diff_m']:11.1e} {r['same_iterations']!s:>9s} {r['at_pass_cap']:7d}\n"
        )
    g = report["gd_vs_gauss_newton"]
    w(
        f"gd converged {g['gd_converged_rate']:.4f}, "
        f"max |gd - gauss_newton| = {g['max_distance_m']:.2e} m\n"
    )
    for name, m in report["scipy"].items():
        w(
            f"scipy {name:26s} {m['rmse_over_crlb']:9.4f} {m['frac_beyond_6x_bound']:7.4f} "
            f"{'':7s} {m['time_per_solve_us']:9.1f}  -> gauss_newton "
            f"{m['gauss_newton_speedup']:.0f}x "
            f"faster (n={m['n']}, max dist {m['max_distance_to_gauss_newton_m']:.1e} m)\n"
        )
        w(
            f"{'':42s}-> gauss_newton, numpy reference "
            f"{m['gauss_newton_numpy_speedup']:.0f}x faster\n"
        )
    ew = report.get("ewgeo")
    if ew is not None:
        if "error" in ew:
            w(f"ewgeo: not run: {ew['error']}\n")
        else:
            w(f"ewgeo {ew['version']} (no altimeter; bound without altimeter), n={ew['trials']}\n")
            for key in ("least_square", "chan_ho"):
                m = ew[key]
                h = m["hexloc_counterpart_on_same_trials"]
                w(
                    f"  ewgeo {key:12s} RMSE/CRLB {m['rmse_over_crlb']:.4g} "
                    f"(within 6x: {m['rmse_over_crlb_within_6x']:.4f}) "
                    f">6x {m['frac_beyond_6x_bound']:.4f} "
                    f"{m['time_per_solve_us']:.0f} us/solve | hexloc {m['hexloc_counterpart']} "
                    f"RMSE/CRLB {h['rmse_over_crlb']:.4f} >6x {h['frac_beyond_6x_bound']:.4f}, "
                    f"{m['hexloc_speedup']:.0f}x faster\n"
                )
    w(f"wall time {report['wall_time_s']:.1f} s; written {Path(HERE / 'out' / 'solvers.json')}\n")


if __name__ == "__main__":
    main()
