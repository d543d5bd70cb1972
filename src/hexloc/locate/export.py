"""A simulated flight of the paper's system, written as a measurement log.

One hexagonal deployment, a UAV flying a trajectory; every epoch is one trial of the
snapshot pipeline's own stages (:mod:`hexloc.experiment.pipeline`): links at the epoch's
position, the altimeter and GPS readings, the ``n_max`` strongest nodes by RSSI as
candidates, one measurement per candidate, the selector's choice and the solve with the
RSSI-predicted weights. The log holds what the UAV saw (the range differences of all
candidates to the strongest one, every candidate's RSSI, the altimeter, the GPS guess) and
the truth; the returned dictionary holds the simulation's own snapshot errors, which
:func:`hexloc.locate.locate` must give back from the log alone.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["export_snapshot_flight"]


def export_snapshot_flight(
    folder: str | Path,
    rng: np.random.Generator,
    path: ArrayLike,
    times: ArrayLike,
    *,
    scenario: object | None = None,
    selector: str = "alg1",
    solver: str = "gauss_newton",
) -> dict[str, np.ndarray]:
    """Simulate the epochs of a flight with the snapshot stages and write their log.

    Parameters
    ----------
    folder : str or Path
        Created; receives ``anchors``, ``tdoa``, ``rssi``, ``altimeter``, ``gnss`` and
        ``truth`` CSV files.
    rng : numpy.random.Generator
    path : array_like, [E, 3]
        UAV positions of the epochs. [m]
    times : array_like, [E]
        Epoch times. [s]
    scenario : hexloc.config.ScenarioConfig, optional
        Deployment, channel, link and measurement (default: the paper's defaults).
    selector, solver : str
        The node selection and the solver of the simulation's own fixes (RSSI weights).

    Returns
    -------
    dict
        ``position`` [E, 3] (the simulation's fixes), ``converged`` [E], ``mask`` [E, C]
        (selected candidates), ``index`` [E, C] (their node indices), ``truth`` [E, 3].
    """
    from hexloc import deployment, link, measurement, selection, solvers
    from hexloc.config import ScenarioConfig
    from hexloc.experiment import pipeline

    sc = ScenarioConfig() if scenario is None else scenario
    uav = np.asarray(path, dtype=float)
    t = np.asarray(times, dtype=float)
    e_n = uav.shape[0]
    lp = sc.link_params()
    layout, _ = pipeline.layout(sc)
    one = deployment.draw_nodes(
        rng, layout, 1, height_range=(sc.node_height_min, sc.node_height_max)
    )
    nodes = np.broadcast_to(one, (e_n, *one.shape[1:])).copy()
    links = link.draw_links(
        rng, nodes, uav, lp, delta_los=sc.delta_los, mode=sc.channel_mode, taps=False
    )
    h_meas, x0 = measurement.side_information(
        rng, uav, altitude_std=sc.altitude_std, gps_std=sc.gps_std
    )
    st = pipeline.LinkStage(nodes, uav, links, h_meas, x0, links.rssi_dbm)
    cand = pipeline.rank_candidates(sc, st)
    meas = pipeline.measure(sc, cand, rng)
    inputs = pipeline.selection_inputs(sc, st, cand, meas)
    mask = selection.get(selector)(inputs)
    sol = solvers.solve(
        solver,
        cand.positions,
        meas.range_diff,
        range_std=meas.rssi_std,
        x0=x0,
        altitude=h_meas,
        altitude_std=sc.altitude_std,
        mask=mask,
    )

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    m = one.shape[1]
    np.savetxt(folder / "anchors.csv", np.column_stack([np.arange(m), one[0]]), delimiter=",",
               header="id,x,y,z", comments="", fmt=["%d", "%.9g", "%.9g", "%.9g"])  # fmt: skip
    c = cand.index.shape[1]
    ref = np.repeat(cand.index[:, :1], c - 1, axis=1)
    rows = np.column_stack(
        [np.repeat(t, c - 1), ref.ravel(), cand.index[:, 1:].ravel(), meas.range_diff.ravel()]
    )
    np.savetxt(folder / "tdoa.csv", rows, delimiter=",", header="t,i,j,tdoa", comments="",
               fmt=["%.9f", "%d", "%d", "%.17g"])  # fmt: skip
    rs = np.column_stack([np.repeat(t, c), cand.index.ravel(), cand.rssi_seen.ravel()])
    np.savetxt(folder / "rssi.csv", rs, delimiter=",", header="t,node,rssi_dbm", comments="",
               fmt=["%.9f", "%d", "%.17g"])  # fmt: skip
    np.savetxt(folder / "altimeter.csv", np.column_stack([t, h_meas]), delimiter=",",
               header="t,range", comments="", fmt=["%.9f", "%.17g"])  # fmt: skip
    gn = np.column_stack([t, x0, np.full(e_n, sc.gps_std)])
    np.savetxt(folder / "gnss.csv", gn, delimiter=",", header="t,x,y,z,std", comments="",
               fmt=["%.9f", "%.17g", "%.17g", "%.17g", "%.17g"])  # fmt: skip
    np.savetxt(folder / "truth.csv", np.column_stack([t, uav]), delimiter=",",
               header="t,x,y,z", comments="", fmt=["%.9f", "%.17g", "%.17g", "%.17g"])  # fmt: skip
    return {
        "position": sol.position,
        "converged": sol.converged,
        "mask": mask,
        "index": cand.index,
        "truth": uav,
    }
