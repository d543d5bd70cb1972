r"""
Locating a flight from its measurement log
==========================================

A flight that hexloc simulates and writes in the log format of :doc:`/locate` (8 anchors
in a room, range differences between random anchor pairs at 300 Hz with 10 cm errors and
5 % of rows 1-5 m off, a downward altimeter, the reference path), located as a recorded
flight would be: robust windowed fixes, the asynchronous tracker, the smoothed track.
"""

# %%
# Write the log, then locate it
# -----------------------------
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import hexloc.locate as loc
from hexloc.locate.evaluate import truth_at
from hexloc.locate.synthetic import simulate_log

folder = simulate_log(Path(tempfile.mkdtemp()) / "flight", np.random.default_rng(7), duration=20.0)
result = loc.locate(folder, fix_options=loc.FixOptions(tdoa_std=0.1))
s = result.summary
for key in ("fixes", "track"):
    st = s[key]["3d"]
    print(
        f"{key}: median {st['median']:.3f} m, p90 {st['p90']:.3f} m, over 1 m {st['over_1m']:.1%}"
    )
print(f"flagged windows: {s['fixes_flagged_share']:.1%}, tracker resets: {s['track_resets']}")

# %%
# Fixes, track and reference
# --------------------------
f, tr = result.fixes, result.track
ref, _ = truth_at(result.log, f.t)
fig, ax = plt.subplots(1, 2, figsize=(10, 4), layout="constrained")
ax[0].plot(*result.log.truth[1][:, :2].T, c="0.6", label="reference")
ax[0].plot(*f.position[f.converged, :2].T, ".", ms=3, label="fixes")
ax[0].plot(*tr["position"][:, :2].T, c="C1", lw=1, label="track")
ax[0].scatter(*result.log.anchors[:, :2].T, marker="^", c="k", label="anchors")
ax[0].set(xlabel="x [m]", ylabel="y [m]", aspect="equal", title="Top view")
ax[0].legend(fontsize=8)
ax[1].plot(f.t, np.linalg.norm(f.position - ref, axis=1), ".", ms=3, label="fixes")
rt, _ = truth_at(result.log, tr["t"])
ax[1].plot(tr["t"], np.linalg.norm(tr["position"] - rt, axis=1), c="C1", label="track")
ax[1].set(xlabel="t [s]", ylabel="3-D error [m]", yscale="log", title="Error against time")
ax[1].legend(fontsize=8)
plt.show()
