"""The end-to-end flight batch: invariances, hysteresis, geometry metric, tracking gain."""

import math

import numpy as np
import pytest

from flight_paths import PATHS
from hexloc import deployment
from hexloc.experiment.rng import BlockGenerator
from hexloc.flight import (
    ClockParams,
    EkfParams,
    FlightScenario,
    FlightSimulation,
    SelectorSpec,
    SolverSpec,
    block_rows,
    make_trajectory,
    simulate_flight,
)
from hexloc.selection import azimuth_gap as _gap


def azimuth_gap(positions, mask, uav):
    return _gap(positions, uav, mask)


TOL_SAME = 1e-9  # [m]: the same computation batched differently
TOL_SOLVER = 1e-5  # [m]: weights equal up to rounding; Gauss-Newton stops within ~1e-6 m

LAYOUT = deployment.hex_grid(60.0, 3)


def _flight(n_t, duration=1.5, seed=0, **scenario):
    traj = make_trajectory(
        "line", None, n_t, rate=10, duration=duration, start=[-40.0, 5.0], heading=0.0,
        speed=10.0, height=30.0,
    )  # fmt: skip
    nodes = deployment.draw_nodes(np.random.default_rng(seed), LAYOUT, n_t)
    return nodes, traj, FlightScenario(spacing=60.0, h_nominal=30.0, **scenario)


def _assert_same(a, b, tol=TOL_SAME):
    np.testing.assert_array_equal(a.ref_changed, b.ref_changed)
    for key in a.tracks:
        ta, tb = a.tracks[key], b.tracks[key]
        np.testing.assert_allclose(ta.snapshot, tb.snapshot, atol=tol, rtol=0)
        np.testing.assert_array_equal(ta.n_used, tb.n_used)
        for name in ta.tracked:
            np.testing.assert_allclose(ta.tracked[name], tb.tracked[name], atol=tol, rtol=0)


@pytest.mark.slow
def test_shapes_and_fields():
    nodes, traj, sc = _flight(5)
    res = simulate_flight(
        np.random.default_rng(1), nodes, traj, sc,
        selectors=[SelectorSpec("alg1"), SelectorSpec("fixed", {"n": 5})],
        solvers=[SolverSpec("gauss_newton", "rssi"), SolverSpec("chan", "equal")],
    )  # fmt: skip
    assert set(res.tracks) == {
        ("alg1", "gauss_newton", "rssi"), ("alg1", "chan", "equal"),
        ("fixed5", "gauss_newton", "rssi"), ("fixed5", "chan", "equal"),
    }  # fmt: skip
    tb = res.tracks[("fixed5", "gauss_newton", "rssi")]
    assert tb.snapshot.shape == (5, 15, 3) and tb.tracked["ekf"].shape == (5, 15, 3)
    assert np.all(tb.n_used == 5)
    assert res.ref_changed.shape == (5, 15) and not res.ref_changed[:, 0].any()
    assert not tb.tdoa_accepted["ekf"][:, 0].any()  # epoch 0 initialises
    np.testing.assert_allclose(tb.tracked["ekf"][:, 0], tb.snapshot[:, 0])
    e3, eh, ev = res.errors(("alg1", "gauss_newton", "rssi"), "ekf")
    np.testing.assert_allclose(e3**2, eh**2 + ev**2, rtol=1e-12)


@pytest.mark.slow
def test_epoch_blocks_change_no_number():
    nodes, traj, sc = _flight(6, duration=1.3)
    a = simulate_flight(np.random.default_rng(3), nodes, traj, sc)
    sc7 = FlightScenario(spacing=60.0, h_nominal=30.0, epoch_block=7)
    sc1 = FlightScenario(spacing=60.0, h_nominal=30.0, epoch_block=1)
    _assert_same(a, simulate_flight(np.random.default_rng(3), nodes, traj, sc7))
    _assert_same(a, simulate_flight(np.random.default_rng(3), nodes, traj, sc1))


def test_trial_blocks_are_independent_of_chunking():
    """Every draw is trial-first: two chunks give the numbers of one batch of both."""
    nodes, traj, sc = _flight(6, duration=1.0, clock=ClockParams(sync_interval=0.5))
    seeds = [np.random.SeedSequence(9, spawn_key=(k,)) for k in range(2)]
    whole = simulate_flight(BlockGenerator(seeds, [3, 3]), nodes, traj, sc)
    for k, part in enumerate((slice(0, 3), slice(3, 6))):
        sub_traj = type(traj)(traj.times, traj.positions[part], traj.velocities[part])
        one = simulate_flight(BlockGenerator([seeds[k]], [3]), nodes[part], sub_traj, sc)
        key = next(iter(one.tracks))
        np.testing.assert_allclose(
            whole.tracks[key].snapshot[part], one.tracks[key].snapshot, atol=TOL_SAME, rtol=0
        )
        np.testing.assert_allclose(
            whole.tracks[key].tracked["ekf"][part], one.tracks[key].tracked["ekf"], atol=TOL_SAME
        )


def test_hysteresis_keeps_the_reference_and_the_selector_count():
    nodes, traj, sc0 = _flight(20, duration=2.0)
    spec = [SelectorSpec("fixed", {"n": 4})]
    plain = simulate_flight(np.random.default_rng(4), nodes, traj, sc0, selectors=spec)
    # Every node a candidate (a kept reference in deep NLOS can drop out of the strongest
    # 20, which forces a change), and a margin no RSSI difference reaches.
    m = LAYOUT.shape[0]
    sc_big = FlightScenario(spacing=60.0, h_nominal=30.0, hysteresis_db=100.0, n_max=m)
    held = simulate_flight(np.random.default_rng(4), nodes, traj, sc_big, selectors=spec)
    assert plain.ref_changed.sum() > 0  # the strongest node changes along 20 m
    assert held.ref_changed.sum() == 0
    assert np.all(held.reference == held.reference[:, :1])
    assert np.all(held.tracks[("fixed4", "gauss_newton", "rssi")].n_used == 4)
    # Without hysteresis the reference is the strongest-RSSI node, with it the first one.
    np.testing.assert_array_equal(held.reference[:, 0], plain.reference[:, 0])
    sc3 = FlightScenario(spacing=60.0, h_nominal=30.0, hysteresis_db=3.0)
    some = simulate_flight(np.random.default_rng(4), nodes, traj, sc3, selectors=spec)
    assert 0 < some.ref_changed.sum() < plain.ref_changed.sum()


def test_reference_choice_does_not_move_the_fix():
    """With the full range-difference covariance, the same node set gives the same fix and
    track whichever node is the reference: hysteresis changes the reference, not the answer
    (this also checks that anchors, range differences and weights are reordered together)."""
    nodes, traj, sc0 = _flight(20, duration=2.0)
    # the vector-update EKF: the sequential filter relinearises between rows, so its track
    # depends on the order of the rows (and so on the reference) to second order
    vec = {"ekf": EkfParams()}
    plain = simulate_flight(np.random.default_rng(4), nodes, traj, sc0, trackers=vec)
    sc3 = FlightScenario(spacing=60.0, h_nominal=30.0, hysteresis_db=3.0)
    held = simulate_flight(np.random.default_rng(4), nodes, traj, sc3, trackers=vec)
    key = ("alg1", "gauss_newton", "rssi")
    a, b = plain.tracks[key], held.tracks[key]
    differs = plain.reference != held.reference
    assert differs.mean() > 0.05
    same_n = a.n_used == b.n_used
    assert same_n.mean() > 0.95  # Algorithm 1's prefix almost always holds the kept node
    np.testing.assert_allclose(a.snapshot[same_n], b.snapshot[same_n], atol=TOL_SOLVER)
    whole = same_n.all(axis=1)  # trials whose node sets agree at every epoch
    assert whole.sum() >= 5
    np.testing.assert_allclose(a.tracked["ekf"][whole], b.tracked["ekf"][whole], atol=TOL_SOLVER)


def test_azimuth_gap():
    uav = np.zeros((4, 3))
    ang = np.radians([[0, 90, 180, 270], [0, 10, 20, 200], [0, 10, 20, 30], [45, 0, 0, 0]])
    pos = np.stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)], axis=2) * 50
    mask = np.array([[1, 1, 1, 1], [1, 1, 1, 1], [1, 1, 1, 0], [1, 0, 0, 0]], dtype=bool)
    np.testing.assert_allclose(azimuth_gap(pos, mask, uav), [90, 180, 340, 360], atol=1e-9)
    assert math.isnan(azimuth_gap(pos[:1], np.zeros((1, 4), dtype=bool), uav[:1])[0])


def test_tracking_beats_the_snapshot_on_a_straight_line():
    nodes, traj, sc = _flight(30, duration=4.0, seed=2)
    res = simulate_flight(np.random.default_rng(6), nodes, traj, sc)
    key = ("alg1", "gauss_newton", "rssi")
    after = res.times >= 2.0  # warm-up
    snap = np.sqrt(np.nanmean(res.errors(key)[0][:, after] ** 2))
    track = np.sqrt(np.nanmean(res.errors(key, "ekf")[0][:, after] ** 2))
    assert track < 0.8 * snap


def test_clock_drift_degrades_the_snapshot_fix():
    nodes, traj, _ = _flight(30, duration=3.0, seed=3)
    out = []
    for ts in (0.0, 3.0):
        sc = FlightScenario(clock=ClockParams(sync_interval=ts, frequency_error_std=1e-7))
        res = simulate_flight(np.random.default_rng(7), nodes, traj, sc, trackers={})
        e = res.errors(("alg1", "gauss_newton", "rssi"))[0]
        out.append(np.sqrt(np.nanmean(e[:, traj.times >= 1.0] ** 2)))
    assert out[1] > 2 * out[0]  # 100 ppb for ~1.5 s: ~45 m of clock range error


def test_nlos_bias_reaches_the_nlos_links_of_a_flight():
    """A flight with an NLOS bias runs (it needs the links' LOS state) and the bias moves
    the snapshot fix when every link is NLOS, but not when every link is LOS."""
    from hexloc.measurement import MeasurementParams

    nodes, traj, _ = _flight(20, duration=2.0, seed=5)

    def rmse(delta_los: float, bias: float) -> float:
        sc = FlightScenario(
            spacing=60.0, h_nominal=30.0, delta_los=delta_los,
            measurement_params=MeasurementParams(nlos_bias_mean=bias),
        )  # fmt: skip
        res = simulate_flight(np.random.default_rng(9), nodes, traj, sc, trackers={})
        e = res.errors(("alg1", "gauss_newton", "rssi"))[0]
        return float(np.sqrt(np.nanmean(e**2)))

    # every link NLOS: a 20 m mean excess on each range moves the fix by metres
    assert rmse(-1.0, 20.0) > 3 * rmse(-1.0, 0.0)
    # every link LOS: the bias draws change the stream, not the error's scale (20 trials x
    # 20 epochs; a factor 1.5 is far outside the run-to-run spread of the RMSE)
    assert rmse(1.0, 20.0) < 1.5 * rmse(1.0, 0.0)


def test_errors():
    nodes, traj, sc = _flight(2)
    with pytest.raises(ValueError, match="weights"):
        SolverSpec("gauss_newton", "bogus")
    with pytest.raises(ValueError, match="method"):
        SolverSpec("newton")
    with pytest.raises(ValueError, match="hysteresis_db"):
        FlightScenario(hysteresis_db=-1.0)
    with pytest.raises(ValueError, match="labels"):
        simulate_flight(
            np.random.default_rng(0), nodes, traj, sc,
            selectors=[SelectorSpec("alg1"), SelectorSpec("alg1")],
        )  # fmt: skip


def test_block_rows():
    nodes, traj, _ = _flight(3, duration=1.0)
    sim = FlightSimulation(nodes, traj, FlightScenario(epoch_block=4))
    blocks = list(sim.blocks(np.random.default_rng(2)))
    rows = block_rows(blocks[1], trial_start=10)
    n = 3 * 4 * 2  # trials x epochs x (snapshot, ekf)
    assert all(len(v) == n for v in rows.values())
    assert set(rows["tracker"]) == {"snapshot", "ekf"}
    assert set(rows["trial"]) == {10, 11, 12} and set(rows["epoch"]) == {4, 5, 6, 7}
    tb = blocks[1].tracks[("alg1", "gauss_newton", "rssi")]
    snap = rows["tracker"] == "snapshot"
    e3 = np.linalg.norm(tb.snapshot - blocks[1].truth, axis=2).ravel()
    np.testing.assert_allclose(rows["error_3d"][snap], e3)
    np.testing.assert_allclose(rows["t"][snap], np.tile(traj.times[4:8], 3))


def test_clock_aware_weights():
    """Synchronised every epoch, knowing the clock model changes nothing; with drift, the
    filter that knows it is consistent (NIS per degree of freedom near 1), the other not."""
    nodes, traj, _ = _flight(20, duration=2.5, seed=3)
    key = ("alg1", "gauss_newton", "rssi")
    vec = {"ekf": EkfParams()}  # the vector update's NIS, chi-square with N-1 dof
    a, b = (
        simulate_flight(
            np.random.default_rng(5), nodes, traj, FlightScenario(clock_aware=f), trackers=vec
        )
        for f in (False, True)
    )
    _assert_same(a, b, TOL_SOLVER)
    nis_dof = []
    for aware in (False, True):
        clock = ClockParams(sync_interval=1.0, frequency_error_std=1e-8)
        sc = FlightScenario(clock=clock, clock_aware=aware)
        tb = simulate_flight(np.random.default_rng(5), nodes, traj, sc, trackers=vec).tracks[key]
        nis_dof.append(np.nanmean(tb.nis["ekf"][:, 1:] / (tb.n_used[:, 1:] - 1)))
    assert nis_dof[0] > 2.0 and 0.7 < nis_dof[1] < 1.3, nis_dof


def test_track_reset_recovers_a_filter_locked_out_by_the_gate():
    """Clocks drifting unknown to the filter: the gate rejects the biased updates and the
    filter without the recovery (no reset, no manoeuvre model) coasts away; restarting it
    from the snapshot fix after 5 misses bounds that."""
    nodes, traj, _ = _flight(30, duration=4.0, seed=4)
    sc = FlightScenario(clock=ClockParams(sync_interval=1.0, frequency_error_std=1e-8))
    key = ("alg1", "gauss_newton", "rssi")
    rmse, n_reset = [], []
    for params in (EkfParams(reset_after=None, manoeuvre_psd=0.0), EkfParams(reset_after=5)):
        res = simulate_flight(np.random.default_rng(8), nodes, traj, sc, trackers={"ekf": params})
        e = res.errors(key, "ekf")[0][:, res.times >= 2.0]
        rmse.append(np.sqrt(np.nanmean(e**2)))
        n_reset.append(res.tracks[key].resets["ekf"].sum())
    assert n_reset[0] == 0 and n_reset[1] > 0
    assert rmse[1] < 0.5 * rmse[0], rmse


def test_compiled_tracker_equals_the_numpy_reference_in_a_flight():
    """The same flight tracked by the compiled and the numpy filter, with clocks drifting
    unknown to them (the gate refuses updates, tracks reset): the same bits."""
    nodes, traj, _ = _flight(30, duration=4.0, seed=4)
    sc = FlightScenario(clock=ClockParams(sync_interval=1.0, frequency_error_std=1e-8))
    trackers = {b: EkfParams(reset_after=3, backend=b) for b in ("numba", "numpy")}
    res = simulate_flight(np.random.default_rng(8), nodes, traj, sc, trackers=trackers)
    tb = res.tracks[("alg1", "gauss_newton", "rssi")]
    assert tb.resets["numpy"].sum() > 0 and not tb.tdoa_accepted["numpy"][:, 1:].all()
    np.testing.assert_array_equal(tb.tdoa_accepted["numba"], tb.tdoa_accepted["numpy"])
    np.testing.assert_array_equal(tb.resets["numba"], tb.resets["numpy"])
    np.testing.assert_array_equal(tb.tracked["numba"], tb.tracked["numpy"])
    np.testing.assert_array_equal(tb.nis["numba"], tb.nis["numpy"])


# -- the vector EKF through manoeuvres (the default filter: tests/test_locate.py) -------------

MAX_TRACKED_RMSE = 0.9  # tracked RMSE / snapshot RMSE on a turning path
MAX_TRACKED_P99 = 1.5  # tracked p99 / snapshot p99 of the 3-D error on a turning path
MAX_LINE_RMSE = 0.5  # tracked RMSE / snapshot RMSE on a straight line (the filter's gain)
MIN_LOST = 5.0  # the filter without recovery, RMSE / snapshot RMSE: it loses the track


def _tracked_vs_snapshot(path, n_t, seed):
    """(RMSE, p99) of the 3-D error after the 2 s warm-up, of the snapshot fix, the vector
    EKF (kind ``ekf``, with its manoeuvre model and reset) and the filter without recovery,
    over a batch of flights of ``path``."""
    rng = np.random.default_rng(seed)
    nodes = deployment.draw_nodes(rng, LAYOUT, n_t)
    opts = dict(PATHS[path])
    traj = make_trajectory(path, rng, n_t, height=30.0, **opts)
    trackers = {"ekf": EkfParams(), "plain": EkfParams(reset_after=None, manoeuvre_psd=0.0)}
    sc = FlightScenario(spacing=60.0, h_nominal=30.0)
    res = simulate_flight(rng, nodes, traj, sc, trackers=trackers)
    key = ("alg1", "gauss_newton", "rssi")
    out = {}
    for name in ("snapshot", "ekf", "plain"):
        e = res.errors(key, name)[0][:, res.times >= 2.0]
        e = e[np.isfinite(e)]
        out[name] = (np.sqrt(np.mean(e**2)), np.percentile(e, 99))
    return out


@pytest.mark.parametrize(
    ("path", "n_t"), [("random_waypoint", 16), ("lawnmower", 4)], ids=["waypoints", "lawnmower"]
)
@pytest.mark.slow
def test_the_vector_ekf_keeps_track_through_turns(path, n_t):
    """Abrupt turns (random waypoints at 5-15 m/s, 10 Hz; a lawnmower survey, lanes 30 m
    apart, 10 m/s, 5 Hz): the vector EKF beats the snapshot fix in RMSE and keeps its
    tail near the snapshot's, where the filter without recovery loses the UAV."""
    m = _tracked_vs_snapshot(path, n_t, seed=11)
    (snap, snap99), (ekf, ekf99), (plain, _) = m["snapshot"], m["ekf"], m["plain"]
    assert ekf <= MAX_TRACKED_RMSE * snap, m
    assert ekf99 <= MAX_TRACKED_P99 * snap99, m
    assert plain >= MIN_LOST * snap, m


@pytest.mark.slow
def test_the_vector_ekf_keeps_its_gain_on_a_straight_line():
    m = _tracked_vs_snapshot("line", 40, seed=12)
    assert m["ekf"][0] <= MAX_LINE_RMSE * m["snapshot"][0], m


#: |RMSE / RMS CRLB - 1| of Gauss-Newton with the true weights over 900 epochs (the
#: delta-method 95 % interval is about +-4 %; measured 1.02 and 1.01). [-]
EFFICIENT_TOL = 0.12


def test_snapshot_rows_carry_the_bound_the_true_weights_attain():
    """The snapshot fix's crlb_3d: Gauss-Newton told each node's true std (the clock's
    spread since the sync included) sits on it, synchronised every epoch or drifting for a
    second; the bound does not depend on what the solver is told, and a solver that is
    not told about the drift falls well short of it. A tracker's rows carry no bound."""
    import pandas as pd

    from hexloc.results import stats

    nodes, traj, _ = _flight(30, duration=3.0, seed=3)
    out = {}
    for ts, aware in ((0.0, False), (1.0, True), (1.0, False)):
        sc = FlightScenario(
            spacing=60.0, h_nominal=30.0, clock=ClockParams(sync_interval=ts), clock_aware=aware
        )
        sim = FlightSimulation(
            nodes,
            traj,
            sc,
            solvers=[SolverSpec("gauss_newton", "true")],
            trackers={"ekf": EkfParams()},
        )
        rows = pd.concat(
            [pd.DataFrame(block_rows(b)) for b in sim.blocks(np.random.default_rng(5))]
        )
        assert rows.loc[rows["tracker"] == "ekf", "crlb_3d"].isna().all()
        snap = rows[rows["tracker"] == "snapshot"]
        assert np.isfinite(snap["crlb_3d"]).all()
        out[(ts, aware)] = stats.rmse_summary(snap, ["tracker"]).iloc[0]
    for k in ((0.0, False), (1.0, True)):
        assert abs(out[k]["ratio"] - 1.0) < EFFICIENT_TOL, (k, out[k]["ratio"])
    assert out[(1.0, True)]["crlb_rms"] == out[(1.0, False)]["crlb_rms"]
    assert out[(1.0, True)]["crlb_rms"] > 1.5 * out[(0.0, False)]["crlb_rms"]
    assert out[(1.0, False)]["ratio"] > 1.0 + 2 * EFFICIENT_TOL
