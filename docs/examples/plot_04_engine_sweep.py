r"""
A small sweep with the engine, read back with pandas
====================================================

The engine runs a config (here built as a dictionary, the same structure as a TOML file)
into a run directory: per-trial rows as a Parquet dataset, a manifest and a summary. Its
results do not depend on the executor or the chunking; see :doc:`/models/engine`.
"""

# %%
# The config
# ----------
# Two grid spacings, fixed N against Algorithm 1, the paper's solver with equal weights and
# Gauss-Newton with RSSI weights. 100 trials per point keep this to a few seconds.
import shutil
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from hexloc import experiment, results
from hexloc.experiment.executors import make_executor

config = experiment.parse_config(
    {
        "name": "gallery-sweep",
        "seed": 11,
        "trials": 100,
        "chunk_size": 50,
        "rng_block": 25,
        "scenario": {"h_uav": 30.0, "spacing": 90.0},
        "experiments": [
            {
                "name": "sweep",
                "sweep": {"spacing": [60.0, 120.0]},
                "selectors": [{"name": "fixed", "n": [4, 6, 8, 12, 16, 20]}, {"name": "alg1"}],
                "solvers": [
                    {"method": "gd", "weights": "equal"},
                    {"method": "gauss_newton", "weights": "rssi"},
                ],
            }
        ],
    }
)

# %%
# Run it
# ------
# One in-process worker; on a machine with more cores leave ``executor`` out, or use a
# Dask cluster (:doc:`/dask`).
out = Path(tempfile.mkdtemp(prefix="hexloc-gallery-")) / "run"
with make_executor("local", workers=1) as executor:
    store = experiment.run(config, out, executor=executor, summarize=results.summary_step)
print(sorted(p.name for p in out.iterdir()))

# %%
# Read the rows
# -------------
# Any Parquet reader works on ``DIR/rows``; the store can also pick an experiment and
# columns.
rows = pd.read_parquet(out / "rows")
same = experiment.RunStore(out).read_rows()
assert len(rows) == len(same)
print(f"{len(rows)} rows, columns: {', '.join(rows.columns[:12])}, ...")


def rmse(e):
    return float(np.sqrt(np.nanmean(e**2)))


fixed = rows[rows.selector == "fixed"]
table = fixed.groupby(["spacing", "solver", "weights", "n_fixed"])["error_3d"].agg(rmse)
print(table.unstack("n_fixed").round(2))

alg1 = rows[rows.selector == "alg1"].groupby(["spacing", "solver"])
print(alg1.agg(rmse=("error_3d", rmse), mean_n=("n_used", "mean")).round(2))

# %%
# Error against N, with Algorithm 1
# ---------------------------------
# The paper's unweighted solve (``gd``, ``equal``) has an optimum in N; with RSSI weights
# every node adds information. Algorithm 1's RMSE is drawn at its mean N.
fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.6), sharey=True)
for ax, spacing in zip(axes, (60.0, 120.0), strict=True):
    for (solver, weights), mk in zip(
        [("gd", "equal"), ("gauss_newton", "rssi")], "os", strict=True
    ):
        t = table.loc[(spacing, solver, weights)]
        (line,) = ax.plot(t.index, t.values, mk + "-", mfc="none", label=f"{solver}, {weights}")
        a = rows[(rows.selector == "alg1") & (rows.spacing == spacing) & (rows.solver == solver)]
        ax.plot(a.n_used.mean(), rmse(a.error_3d), "*", ms=14, color=line.get_color())
    ax.set(title=f"R = {spacing:g} m", xlabel="fixed N (stars: Algorithm 1 at its mean N)")
axes[0].set(ylabel="RMSE [m]")
axes[0].legend(fontsize=8)
fig.tight_layout()

# %%
# The run directory was a temporary one.
shutil.rmtree(out.parent)
