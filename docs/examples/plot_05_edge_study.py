r"""
The edge study: off-centre placements and the azimuth gap
=========================================================

The paper keeps the UAV near the centre, with references all around. Moving its placement
disc towards and past the outer ring (``scenario.uav_offset``, a fraction of the outer
ring's radius) leaves it with references on one side only. Algorithm 1 only counts nodes;
``alg1_geometry`` keeps its count but chooses which nodes by the CRLB trace. See
:doc:`/models/geometry`.
"""

# %%
# The sweep
# ---------
import json
import shutil
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from hexloc import experiment, results
from hexloc.experiment.executors import make_executor

config = experiment.parse_config(
    {
        "name": "gallery-edge",
        "seed": 5,
        "trials": 100,
        "chunk_size": 100,
        "rng_block": 50,
        "scenario": {"h_uav": 30.0, "spacing": 90.0},
        "experiments": [
            {
                "name": "edge",
                "sweep": {"uav_offset": [0.0, 0.5, 0.75, 1.0, 1.25]},
                "selectors": [
                    {"name": "fixed", "n": [6, 12]},
                    {"name": "alg1"},
                    {"name": "alg1_geometry"},
                ],
                "solvers": [{"method": "gauss_newton", "weights": "rssi"}],
            }
        ],
    }
)
out = Path(tempfile.mkdtemp(prefix="hexloc-gallery-")) / "run"
with make_executor("local", workers=1) as executor:
    store = experiment.run(config, out, executor=executor, summarize=results.summary_step)
rows = store.read_rows()

# %%
# Error and geometry against the offset
# -------------------------------------
rows["label"] = np.where(
    rows.selector == "fixed", "fixed " + rows.n_fixed.astype("Int64").astype(str), rows.selector
)
g = rows.groupby(["uav_offset", "label"])
stats = g.agg(
    rmse=("error_3d", lambda e: float(np.sqrt(np.nanmean(e**2)))),
    gap=("azimuth_gap", "mean"),
    one_sided=("azimuth_gap", lambda a: float(np.mean(a > 180.0))),
    n=("n_used", "mean"),
)
print(stats.round(2))

fig, (a1, a2) = plt.subplots(1, 2, figsize=(9.0, 3.6))
for label, s in stats.reset_index().groupby("label"):
    a1.plot(s.uav_offset, s.rmse, "o-", label=label)
    a2.plot(s.uav_offset, s.one_sided, "o-", label=label)
a1.set(xlabel="uav_offset [x r_K]", ylabel="RMSE [m]", yscale="log")
a2.set(xlabel="uav_offset [x r_K]", ylabel="share with azimuth gap > 180 deg")
a1.legend(fontsize=8)
fig.tight_layout()

# %%
# The same statistics in the run's summary
# -----------------------------------------
# The results layer reports, per group, the mean gap and the share of one-sided trials
# whenever the rows carry ``azimuth_gap``, beside the RMSE and the percentiles.
groups = json.loads((out / "summary.json").read_text())["groups"]
for g in groups:
    if g["selector"] == "alg1":
        print(
            f"offset {g['uav_offset']:4.2f}: RMSE {g['rmse']:5.2f} m, p90_h {g['p90_h']:5.2f} m, "
            f"mean gap {g['mean_azimuth_gap']:5.1f} deg, one-sided {g['one_sided']:.2f}"
        )

shutil.rmtree(out.parent)
