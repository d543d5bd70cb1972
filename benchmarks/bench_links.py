"""Speed of the link stage and accuracy of RSSI ranging.

Measures, on the paper's deployment (hex grid R = 120 m with the default 4 rings, 61 nodes,
node heights U(0, 5) m, UAV in the R/2 disc at 30 m), best of ``--repeat`` runs after a
warm-up:

* :func:`hexloc.link.draw_links` for (trials x 61) links (default 20000 x 61);
* :func:`hexloc.link.rssi_ranging` on all of those links (the drawn RSSIs, with a per-row
  altimeter reading), and on the 20 strongest per trial (what the experiments range);
* ranging accuracy on the nominal mean model (shadowing off, path loss equal to
  :func:`hexloc.channel.mean_path_loss_db`), with the UAV's eta_bar table and with the exact
  eta: the largest relative distance error.

Prints a table and writes ``benchmarks/out/links.json``.

    python benchmarks/bench_links.py [--trials 20000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import time
from pathlib import Path

import numpy as np

from hexloc import channel, deployment, link

OUT = Path(__file__).resolve().parent / "out" / "links.json"
SPACING = 120.0  # [m]
HEIGHT = 30.0  # [m]


def best_time(fn, repeat: int) -> float:
    """Best wall time of ``repeat`` calls of ``fn()`` [s], after one warm-up call."""
    fn()
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=20000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    t = args.trials

    rng = np.random.default_rng(20240611)
    rings = deployment.default_rings(20)
    grid = deployment.hex_grid(SPACING, rings)
    nodes = deployment.draw_nodes(rng, grid, t)
    uav = deployment.draw_uav(rng, t, SPACING, HEIGHT)
    m = grid.shape[0]
    params = link.LinkParams()
    channel.eta_bar_table("paper")  # build the cached table outside the timings

    t_draw = best_time(lambda: link.draw_links(np.random.default_rng(1), nodes, uav), args.repeat)
    links = link.draw_links(np.random.default_rng(1), nodes, uav)
    h_meas = uav[:, 2] + rng.standard_normal(t)  # altimeter, sigma_h = 1 m

    t_rng_all = best_time(lambda: link.rssi_ranging(links.rssi_dbm, h_meas), args.repeat)
    idx = np.argsort(-links.rssi_dbm, axis=1)[:, :20]
    rssi20 = np.take_along_axis(links.rssi_dbm, idx, axis=1)
    t_rng_20 = best_time(lambda: link.rssi_ranging(rssi20, h_meas), args.repeat)

    # Accuracy on the nominal mean model: nodes on the ground, log-uniform d2d.
    n_acc = min(t, 20000)
    h = rng.uniform(20.0, 120.0, n_acc)
    d2d = np.exp(rng.uniform(math.log(1.0), math.log(3900.0), (n_acc, 20)))
    d3d = np.hypot(d2d, h[:, None])
    rssi = params.tx_power_dbm - channel.mean_path_loss_db(d2d, d3d, h[:, None], params.fc)
    d_tab = link.rssi_ranging(rssi, h)

    def exact(d, hh):
        return channel.path_loss_exponent(np.minimum(d, 4000.0), hh)

    d_ex = link.rssi_ranging(rssi, h, table=exact)
    err_tab = float(np.max(np.abs(d_tab / d3d - 1)))
    err_ex = float(np.max(np.abs(d_ex / d3d - 1)))

    res = {
        "trials": t,
        "nodes": m,
        "links": t * m,
        "draw_links_s": t_draw,
        "draw_links_per_s": t * m / t_draw,
        "rssi_ranging_all_s": t_rng_all,
        "rssi_ranging_all_per_s": t * m / t_rng_all,
        "rssi_ranging_20_s": t_rng_20,
        "rssi_ranging_20_per_s": t * 20 / t_rng_20,
        "ranging_max_rel_error_table": err_tab,
        "ranging_max_rel_error_exact_eta": err_ex,
        "accuracy_links": int(rssi.size),
        "repeat": args.repeat,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "machine": platform.machine(),
    }
    print(f"links: {t} trials x {m} nodes = {t * m} (best of {args.repeat})")
    print(f"  draw_links            {t_draw:8.3f} s   {t * m / t_draw / 1e6:6.2f} M links/s")
    print(f"  rssi_ranging (all)    {t_rng_all:8.3f} s   {t * m / t_rng_all / 1e6:6.2f} M links/s")
    print(f"  rssi_ranging (20/row) {t_rng_20:8.3f} s   {t * 20 / t_rng_20 / 1e6:6.2f} M links/s")
    print(f"ranging on the nominal mean model ({rssi.size} links, d2d 1..3900 m, h 20..120 m)")
    print(f"  max relative error, eta_bar table {err_tab:.2e}")
    print(f"  max relative error, exact eta     {err_ex:.2e}")
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(res, indent=2) + "\n", encoding="utf-8")
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
