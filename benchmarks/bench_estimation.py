"""Estimation quality: Chan & Ho against the bound, FDE without bias, far starts.

Run from the repository root::

    .venv/bin/python benchmarks/bench_estimation.py chan [--trials 4000]
    .venv/bin/python benchmarks/bench_estimation.py fde [--trials 4000]
    .venv/bin/python benchmarks/bench_estimation.py far [--trials 1000]

``chan``: an 8-anchor room (the anchors of a UWB pilot recording if
``--anchors`` points to its ``anchors.csv``, else a synthetic non-coplanar set, see
:func:`room_anchors`), UAV positions uniform in the room box x [-2.5, 3.5], y [-3.5, 3],
z [0.5, 2.5] m, star TDoA against anchor 0, independent range noise sigma per anchor, no
altimeter, x0 = truth + N(0, 1 m^2 I). Per sigma: RMSE of gauss_newton and of chan (each
stage-2 form) over sqrt(mean trace CRLB), and chan over gauss_newton.

``fde``: the solve step's inputs of the NLOS study at h = 30 m, R = 90 m,
delta_los = -0.4 (Algorithm 1's N and fixed N = 20 stacked, rssi weights), without and
with NLOS bias of mean 10 m; RMSE and p90 of fde against gauss_newton.

``far``: 100 sensors uniform in [0, 10]^3 m redrawn per trial, emitter (3, 1, 5), 1 m
independent range noise per sensor, start (9, 8, 2), star TDoA against sensor 0; per solver
the share not converged, non-finite positions flagged converged, and the median error over
gauss_newton's.

Results go to stdout.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from hexloc.bounds import tdoa_crlb  # noqa: E402
from hexloc.solvers import solve  # noqa: E402

#: Room box the UAV positions are drawn in. [m]
ROOM_LO = np.array([-2.5, -3.5, 0.5])
ROOM_HI = np.array([3.5, 3.0, 2.5])


def room_anchors(path: str | None = None) -> np.ndarray:
    """[8, 3] anchors: columns x, y, z of ``path`` (a CSV ``id,x,y,z``) if given, else a
    synthetic set near the corners of a 7 x 8 x 3 m room, heights alternating low and high
    (non-coplanar; anchor 0 at a low corner, as in the recording). [m]"""
    if path is not None:
        return np.loadtxt(path, delimiter=",", skiprows=1)[:, 1:]
    return np.array(
        [
            [-3.1, -4.0, 0.2],
            [-3.2, 3.8, 2.9],
            [3.7, 3.6, 0.2],
            [4.0, -4.3, 3.2],
            [-3.1, -4.4, 3.0],
            [3.9, -3.9, 0.2],
            [4.1, 3.8, 3.2],
            [-3.1, 3.4, 0.2],
        ]
    )


def room_case(anchors: np.ndarray, sigma: float, n_trials: int, seed: int):
    """Solver inputs (no altimeter) and true positions for the room geometry."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(ROOM_LO, ROOM_HI, (n_trials, 3))
    an = np.broadcast_to(anchors, (n_trials, *anchors.shape))
    r = np.linalg.norm(x[:, None] - an, axis=2) + sigma * rng.standard_normal(an.shape[:2])
    kw = dict(
        anchors=an,
        range_diff=r[:, 1:] - r[:, :1],
        range_std=np.full(an.shape[:2], sigma),
        x0=x + rng.standard_normal((n_trials, 3)),
    )
    return kw, x


def rmse(position: np.ndarray, truth: np.ndarray) -> float:
    """RMSE over the trials with a finite position (the NaN share is reported apart). [m]"""
    return float(np.sqrt(np.nanmean(np.sum((position - truth) ** 2, axis=1))))


def bench_chan(args) -> None:
    anchors = room_anchors(args.anchors)
    head = ("sigma", "GN/CRLB", "chan/CRLB", "chan/GN", "lin/GN", "sq/GN", "GN NaN", "chan NaN")
    print(" ".join(f"{h:>9}" for h in head))
    for sigma in args.sigmas:
        kw, x = room_case(anchors, sigma, args.trials, args.seed)
        bound = np.sqrt(np.mean(np.trace(tdoa_crlb(kw["anchors"], x, kw["range_std"]), 0, 1, 2)))
        gn_pos = solve("gauss_newton", **kw).position
        ch_pos = solve("chan", **kw).position
        gn, ch = rmse(gn_pos, x), rmse(ch_pos, x)
        lin = rmse(solve("chan", **kw, stage2="linear").position, x)
        sq = rmse(solve("chan", **kw, stage2="squares").position, x)
        row = (sigma, gn / bound, ch / bound, ch / gn, lin / gn, sq / gn)
        nan = (np.isnan(gn_pos[:, 0]).mean(), np.isnan(ch_pos[:, 0]).mean())
        print(" ".join(f"{v:9.3f}" for v in row), " ".join(f"{v:9.4f}" for v in nan))


def fde_stats(sol, truth, n_alg1: int) -> dict:
    """RMSE and p90 of the 3-D error, per selector block (Algorithm 1's rows first). [m]"""
    err = np.linalg.norm(sol.position - truth, axis=1)
    out = {}
    for name, sl in (
        ("alg1", slice(0, n_alg1)),
        ("fixed20", slice(n_alg1, None)),
        ("all", slice(None)),
    ):
        e = err[sl]
        e = e[np.isfinite(e)]
        out[name] = (float(np.sqrt(np.mean(e**2))), float(np.percentile(e, 90)))
    out["nan"] = float(np.mean(~np.isfinite(err)))
    out["excluded"] = float(np.mean(sol.n_excluded)) if sol.n_excluded is not None else 0.0
    return out


def bench_fde(args) -> None:
    from bench_robust import pipeline_case

    for bias in (0.0, 10.0):
        kw, truth = pipeline_case(args.trials, args.seed, bias=bias)
        n_alg1 = truth.shape[0] // 2
        gn = fde_stats(solve("gauss_newton", **kw), truth, n_alg1)
        rows = {"gauss_newton": gn}
        for method in ("fde", "huber", "tukey"):
            rows[method] = fde_stats(solve(method, **kw), truth, n_alg1)
        print(f"NLOS bias mean {bias} m (h = 30 m, R = 90 m, delta_los = -0.4)")
        for method, st in rows.items():
            cells = " ".join(
                f"{blk}: rmse {st[blk][0]:7.3f} ({st[blk][0] / gn[blk][0]:5.3f}x) "
                f"p90 {st[blk][1]:7.3f} ({st[blk][1] / gn[blk][1]:5.3f}x)"
                for blk in ("alg1", "fixed20")
            )
            print(f"  {method:12s} {cells} nan {st['nan']:.4f} excl {st['excluded']:.2f}")


#: Solvers of the far-start example.
FAR_METHODS = ("gd", "gauss_newton", "chan", "pseudorange", "huber", "tukey", "fde")


def far_case(n_trials: int, seed: int):
    """100 sensors uniform in [0, 10]^3 m per trial, emitter (3, 1, 5), 1 m range noise,
    start (9, 8, 2): solver inputs and the truth."""
    rng = np.random.default_rng(seed)
    sensors = rng.uniform(0.0, 10.0, (n_trials, 100, 3))
    truth = np.broadcast_to(np.array([3.0, 1.0, 5.0]), (n_trials, 3))
    r = np.linalg.norm(sensors - truth[:, None], axis=2) + rng.standard_normal((n_trials, 100))
    kw = dict(
        anchors=sensors,
        range_diff=r[:, 1:] - r[:, :1],
        range_std=np.ones((n_trials, 100)),
        x0=np.broadcast_to(np.array([9.0, 8.0, 2.0]), (n_trials, 3)),
    )
    return kw, truth


def bench_far(args) -> None:
    kw, truth = far_case(args.trials, args.seed)
    sols = {m: solve(m, **kw) for m in FAR_METHODS}
    med_gn = np.nanmedian(np.linalg.norm(sols["gauss_newton"].position - truth, axis=1))
    for m, sol in sols.items():
        err = np.linalg.norm(sol.position - truth, axis=1)
        bad = sol.converged & ~np.isfinite(sol.position).all(axis=1)
        print(
            f"{m:12s} not converged {np.mean(~sol.converged):6.2%}"
            f"  NaN {np.mean(np.isnan(err)):6.2%}"
            f"  non-finite flagged converged {int(bad.sum())}"
            f"  median error / GN {np.nanmedian(err) / med_gn:6.3f}"
        )


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="what", required=True)
    c = sub.add_parser("chan")
    c.add_argument("--trials", type=int, default=4000)
    c.add_argument("--seed", type=int, default=1)
    c.add_argument("--anchors", default=None, help="anchors.csv (id,x,y,z) of a recording")
    c.add_argument(
        "--sigmas", type=float, nargs="+", default=[0.01, 0.03, 0.05, 0.1, 0.2, 0.3, 0.5, 1.0]
    )
    f = sub.add_parser("fde")
    f.add_argument("--trials", type=int, default=4000)
    f.add_argument("--seed", type=int, default=20240602)
    g = sub.add_parser("far")
    g.add_argument("--trials", type=int, default=1000)
    g.add_argument("--seed", type=int, default=3)
    args = ap.parse_args(argv)
    {"chan": bench_chan, "fde": bench_fde, "far": bench_far}[args.what](args)


if __name__ == "__main__":
    main()
