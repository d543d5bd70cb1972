"""The localizer: log checks, fixes, the asynchronous tracker, outputs, the real flights."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import hexloc.locate as loc
from flight_paths import PATHS
from hexloc.bounds import tdoa_crlb_pairs
from hexloc.flight.stream import EVENT_OUTPUT, EVENT_TDOA, StreamParams, track
from hexloc.locate import FixOptions, LogError, TrackOptions, read_log
from hexloc.locate.synthetic import ROOM_ANCHORS, simulate_log

UWB = Path(__file__).resolve().parents[2] / "shared" / "data" / "uwb"

#: RMSE of the fixes over root-mean trace of the pairwise CRLB of their windows, clean rows.
FIX_EFFICIENCY_MAX = 1.25
#: The smoothed track is at least this much better than the fixes (RMSE ratio).
TRACK_GAIN_MAX = 0.8


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    return simulate_log(tmp_path_factory.mktemp("log"), np.random.default_rng(11), duration=20.0)


def _copy(src: Path, dst: Path) -> Path:
    dst.mkdir()
    for p in src.iterdir():
        (dst / p.name).write_bytes(p.read_bytes())
    return dst


@pytest.mark.parametrize(
    ("table", "edit", "match"),
    [
        ("tdoa", lambda s: s.replace("\n", "\n0.0,0,9,0.5\n", 1), "anchor 9 is not in anchors"),
        ("tdoa", lambda s: s.replace("\n", "\n0.0,3,3,0.5\n", 1), r"line 2: j: pairs anchor 3"),
        ("tdoa", lambda s: s.replace("\n", "\n0.0,0,1,abc\n", 1), r"line 2: tdoa: is not a fin"),
        ("tdoa", lambda s: s.replace("\n", "\n0.0,0,1,nan\n", 1), r"line 2: tdoa: is not a fin"),
        ("tdoa", lambda s: s.split("\n")[0] + "\n", "no rows after the header"),
        ("anchors", lambda s: s + "3,0,0,0\n", r"anchor 3 appears twice"),
        ("tdoa", lambda s: s.replace("\n", "\n99999.0,0,1,0.5\n", 1), "t: goes backwards"),
        ("tdoa", lambda s: s.replace("t,i,j,tdoa", "t,i,j,diff"), "header lacks tdoa"),
    ],
)
@pytest.mark.slow
def test_bad_logs_get_one_line_naming_file_line_and_field(flight, tmp_path, table, edit, match):
    bad = _copy(flight, tmp_path / "bad")
    f = bad / f"{table}.csv"
    f.write_text(edit(f.read_text()))
    with pytest.raises(LogError, match=match) as err:
        read_log(bad)
    assert str(f) in str(err.value) and "\n" not in str(err.value)


def test_backwards_time_can_be_sorted(flight, tmp_path):
    bad = _copy(flight, tmp_path / "bad")
    f = bad / "tdoa.csv"
    lines = f.read_text().splitlines()
    lines[5], lines[6] = lines[6], lines[5]
    f.write_text("\n".join(lines) + "\n")
    log = read_log(bad, sort_time=True)
    assert np.all(np.diff(log.t) >= 0)


def _blank_truth_rows(text: str, rows: range) -> str:
    """``truth.csv`` with the positions of data rows ``rows`` (from 0) left empty."""
    lines = text.splitlines()
    for r in rows:
        lines[r + 1] = lines[r + 1].split(",")[0] + ",,,"
    return "\n".join(lines) + "\n"


def test_truth_rows_without_a_position_are_dropped_and_their_gap_left_out(flight, tmp_path):
    """Samples the motion capture lost (empty x, y, z) are dropped; estimates in a gap of
    the reference longer than 0.1 s are not scored; a half-empty row is still refused,
    and a later error names its line in the file."""
    ok = _copy(flight, tmp_path / "ok")
    f = ok / "truth.csv"
    full = read_log(flight)
    f.write_text(_blank_truth_rows(f.read_text(), range(1000, 1600)))  # 3 s at 200 Hz
    log = read_log(ok)
    assert log.truth[0].size == full.truth[0].size - 600
    np.testing.assert_array_equal(log.truth[0][999:1001], full.truth[0][[999, 1600]])
    r = loc.locate(log, track_options=TrackOptions(enabled=False))
    whole = loc.locate(full, track_options=TrackOptions(enabled=False))
    gap = (whole.fixes.t > full.truth[0][999]) & (whole.fixes.t < full.truth[0][1600])
    assert gap.sum() > 20
    z_ref = np.interp(whole.fixes.t, full.truth[0], full.truth[1][:, 2])
    assert r.summary["airborne_windows"] == whole.summary["airborne_windows"] - int(
        (gap & (z_ref > 0.3)).sum()
    )
    half = _copy(flight, tmp_path / "half")
    lines = (half / "truth.csv").read_text().splitlines()
    lines[11] = ",".join(lines[11].split(",")[:2]) + ",,"
    (half / "truth.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(LogError, match=r"truth.csv: line 12: y: is empty"):
        read_log(half)
    back = _copy(flight, tmp_path / "back")
    text = _blank_truth_rows((back / "truth.csv").read_text(), range(3, 5))
    lines = text.splitlines()
    lines[21] = "0.0" + lines[21][lines[21].index(",") :]  # data row 20: time goes back
    (back / "truth.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(LogError, match=r"truth.csv: line 22: t: goes backwards"):
        read_log(back)


def test_reference_gap_rule_by_hand():
    """Interpolation counts inside gaps up to 0.1 s (or three median spacings) and at the
    samples themselves."""
    from hexloc.locate.evaluate import truth_at

    tt = np.array([0.0, 0.02, 0.04, 0.06, 0.08, 0.10, 0.50, 0.55])
    log = loc.FlightLog(folder=Path("."), anchor_ids=np.arange(4), anchors=ROOM_ANCHORS[:4],
                        t=np.zeros(1), i=np.zeros(1, int), j=np.ones(1, int), tdoa=np.zeros(1),
                        truth=(tt, np.column_stack([tt, tt, tt])))  # fmt: skip
    pos, inside = truth_at(log, np.array([-0.01, 0.02, 0.10, 0.30, 0.50, 0.52, 0.55, 0.6]))
    np.testing.assert_array_equal(inside, [False, True, True, False, True, True, True, False])
    np.testing.assert_allclose(pos[1:3, 0], [0.02, 0.10])
    sparse = dataclasses.replace(log, truth=(tt * 10, np.column_stack([tt, tt, tt]) * 10))
    _, inside = truth_at(sparse, np.array([0.3, 3.0]))  # spacing 0.2 s: 0.2 counts, 4 not
    np.testing.assert_array_equal(inside, [True, False])


def test_a_table_that_is_not_a_file_is_refused(flight, tmp_path):
    bad = _copy(flight, tmp_path / "bad")
    (bad / "gnss.csv").symlink_to(tmp_path / "nowhere.csv")
    with pytest.raises(LogError, match=r"gnss.csv: is not a readable file"):
        read_log(bad)
    (bad / "gnss.csv").unlink()
    (bad / "rssi.csv").mkdir()
    with pytest.raises(LogError, match=r"rssi.csv: is not a readable file"):
        read_log(bad)


def test_parquet_null_in_an_id_column_is_one_line(flight, tmp_path):
    bad = _copy(flight, tmp_path / "bad")
    rows = pd.read_csv(bad / "tdoa.csv")
    rows["i"] = rows["i"].astype("Int64")
    rows.loc[9, "i"] = pd.NA
    (bad / "tdoa.csv").unlink()
    rows.to_parquet(bad / "tdoa.parquet", index=False)
    with pytest.raises(LogError, match=r"tdoa.parquet: row 9: i: is empty"):
        read_log(bad)


def test_rssi_the_model_cannot_use_is_named_and_can_be_ignored(flight, tmp_path):
    """The paper's link model (heights 20-300 m) refuses an indoor flight's RSSI: one line
    naming the log's RSSI and the way out, which gives the fixes without RSSI."""
    log = _copy(flight, tmp_path / "rssi")
    t = pd.read_csv(log / "tdoa.csv")["t"].to_numpy()[::20]
    nodes = np.arange(t.size) % len(ROOM_ANCHORS)
    pd.DataFrame({"t": t, "node": nodes, "rssi_dbm": -70.0}).to_csv(log / "rssi.csv", index=False)
    with pytest.raises(LogError, match=r"rssi: the RSSI selection \(alg1\) cannot use this log"):
        loc.locate(log)
    off = TrackOptions(enabled=False)
    r = loc.locate(log, fix_options=FixOptions(selector=None), track_options=off)
    plain = loc.locate(flight, track_options=off)
    np.testing.assert_array_equal(r.fixes.position, plain.fixes.position)


def test_parquet_log_equals_csv(flight, tmp_path):
    pq = tmp_path / "pq"
    pq.mkdir()
    for p in flight.glob("*.csv"):
        pd.read_csv(p).to_parquet(pq / f"{p.stem}.parquet")
    a, b = read_log(flight), read_log(pq)
    np.testing.assert_array_equal(a.tdoa, b.tdoa)
    np.testing.assert_array_equal(a.i, b.i)


@pytest.mark.slow
def test_estimators_never_read_truth(flight, tmp_path):
    """The same log without truth.csv gives the same fixes and track."""
    bare = _copy(flight, tmp_path / "bare")
    (bare / "truth.csv").unlink()
    a, b = loc.locate(flight), loc.locate(bare)
    np.testing.assert_array_equal(a.fixes.position, b.fixes.position)
    np.testing.assert_array_equal(a.track["position"], b.track["position"])
    assert b.summary is None


@pytest.mark.slow
def test_fixes_efficient_on_a_clean_log_and_robust_with_outliers(tmp_path):
    rng = np.random.default_rng(3)
    clean = simulate_log(tmp_path / "clean", rng, duration=15.0, outlier_share=0.0)
    dirty = simulate_log(tmp_path / "dirty", np.random.default_rng(3), duration=15.0,
                         outlier_share=0.08)  # fmt: skip
    opt = FixOptions(tdoa_std=0.1, use_altimeter=False)
    rc = loc.locate(clean, fix_options=opt, track_options=TrackOptions(enabled=False))
    log = rc.log
    from hexloc.locate.evaluate import truth_at

    ref, _ = truth_at(log, rc.fixes.t)
    err = np.linalg.norm(rc.fixes.position - ref, axis=1)
    # the bound of each window's own rows (pairs and per-row std as the solve saw them)
    idx = rc.fixes.row_index
    used = idx >= 0
    pairs = np.stack([log.i[np.maximum(idx, 0)], log.j[np.maximum(idx, 0)]], -1)
    crlb = tdoa_crlb_pairs(np.broadcast_to(log.anchors, (len(idx), 8, 3)), pairs, ref,
                           pair_std=0.1, mask=used)  # fmt: skip
    ratio = np.sqrt(np.mean(err**2) / np.mean(np.trace(crlb, axis1=1, axis2=2)))
    assert 0.8 < ratio < FIX_EFFICIENCY_MAX
    rd = loc.locate(dirty, fix_options=opt, track_options=TrackOptions(enabled=False))
    e_d = np.linalg.norm(rd.fixes.position - ref, axis=1)
    assert np.sqrt(np.mean(e_d[rd.fixes.converged] ** 2)) < 1.3 * np.sqrt(np.mean(err**2))
    assert rd.fixes.converged.mean() > 0.97


def test_track_beats_fixes_and_smoother_beats_filter(flight):
    r = loc.locate(flight)
    s = r.summary
    assert s["track"]["3d"]["rmse"] < TRACK_GAIN_MAX * s["fixes"]["3d"]["rmse"]
    assert s["track"]["3d"]["rmse"] < s["track_filtered"]["3d"]["rmse"]
    assert s["track_resets"] == 0
    assert s["fixes"]["3d"]["over_1m"] == 0.0


def _room_stream(rng, n, path, tf):
    """The event stream of ``n`` range differences between random ordered pairs of the
    room's anchors along ``path(t)`` (0.1 m noise, times uniform in [0, 10] s), with
    output events at ``tf``: the arguments of :func:`track` after ``anchors``."""
    t = np.sort(rng.uniform(0, 10, n))
    i = rng.integers(0, 8, n)
    j = (i + rng.integers(1, 8, n)) % 8
    a, p = ROOM_ANCHORS, path(t)
    d = np.linalg.norm(p - a[j], axis=1) - np.linalg.norm(p - a[i], axis=1)
    d += 0.1 * rng.normal(size=n)
    kind = np.concatenate([np.full(n, EVENT_TDOA), np.full(tf.size, EVENT_OUTPUT)])
    tt = np.concatenate([t, tf])
    o = np.argsort(tt, kind="stable")
    return [kind[o], tt[o], np.concatenate([i, 0 * tf])[o].astype(int),
            np.concatenate([j, 0 * tf])[o].astype(int), np.concatenate([d, 0 * tf])[o],
            np.full(tt.size, 0.1)]  # fmt: skip


def test_tracker_recovers_from_a_lockout():
    """Started 5 m off with a tight covariance, the gate refuses every row: the filter must
    re-initialise from the fixes instead of coasting away."""
    rng = np.random.default_rng(5)

    def path(t):
        return np.stack([np.cos(0.5 * t), np.sin(0.5 * t), np.full(t.size, 1.2)], 1)

    tf = np.arange(0.05, 10, 0.1)
    args = _room_stream(rng, 3000, path, tf)
    a, pf = ROOM_ANCHORS, path(tf)
    fixes = (tf, pf + 0.05 * rng.normal(size=pf.shape), np.full(pf.shape, 0.05**2))
    kw = dict(x_init=[6.0, 0.0, 1.2], position_std=[0.05] * 3)
    # a filter that is sure of itself: tiny process noise and velocity uncertainty, so the
    # predicted covariance never grows enough to let a row through by itself
    tight = {"accel_psd": 1e-3, "velocity_std": 0.01}
    ok = track(a, *args, **kw, params=StreamParams(**tight, recover_fixes=10**6), fixes=fixes)
    e = np.linalg.norm(ok.smoothed[:, :3] - pf, axis=1)
    assert ok.resets >= 1 and np.median(e[tf > 1.0]) < 0.1
    never = StreamParams(**tight, recover_time=1e3, recover_fixes=10**6)
    stuck = track(a, *args, **kw, params=never, fixes=fixes)
    assert np.median(np.linalg.norm(stuck.state[:, :3] - pf, axis=1)) > 1.0
    # the check against the fixes alone also brings it back
    by_fixes = track(a, *args, **kw, params=StreamParams(**tight, recover_time=1e3), fixes=fixes)
    e = np.linalg.norm(by_fixes.smoothed[:, :3] - pf, axis=1)
    assert by_fixes.resets >= 1 and np.median(e[tf > 1.0]) < 0.1


def test_manoeuvre_model_keeps_track_through_reversals():
    """Back and forth at 4 m/s with instant reversals every second, 200 rows/s, recovery
    off: the cruise model alone (q = 1) falls behind at the first reversal and its gate
    locks it out; with the manoeuvre model the refused rows switch the prediction to q_m
    and the rows get in again."""
    rng = np.random.default_rng(3)
    n = 2000

    def path(t):
        ph = np.mod(t, 2.0)
        x = np.where(ph < 1, -2 + 4 * ph, 2 - 4 * (ph - 1))
        return np.stack([x, np.zeros_like(t), np.full_like(t, 1.2)], 1)

    tf = np.arange(0.05, 10, 0.05)
    args = _room_stream(rng, n, path, tf)
    a = ROOM_ANCHORS
    kw = dict(x_init=path(tf[:1])[0], position_std=[0.05] * 3, smooth=False)
    err = {}
    for qm in (100.0, 0.0):
        ps = StreamParams(manoeuvre_psd=qm, recover_rows=10**6, recover_fixes=10**6)
        r = track(a, *args, **kw, params=ps)
        err[qm] = np.median(np.linalg.norm(r.state[:, :3] - path(tf), axis=1)[tf > 1.0])
    assert err[100.0] < 1.0 and err[0.0] > 3.0, err


@pytest.mark.slow
def test_scalar_update_matches_filterpy():
    """One predict and one scalar range-difference update against filterpy's EKF."""
    filterpy = pytest.importorskip("filterpy.kalman")
    from filterpy.common import Q_continuous_white_noise

    a = ROOM_ANCHORS
    x0 = np.array([0.3, -0.2, 1.1, 0.5, 0.1, 0.0])
    ekf = filterpy.ExtendedKalmanFilter(dim_x=6, dim_z=1)
    ekf.x = x0.copy()
    ekf.P = np.diag([0.2, 0.3, 0.1, 0.5, 0.5, 0.2]) ** 2
    dt = 0.02
    ekf.F = np.eye(6) + np.eye(6, k=3) * dt
    q1 = Q_continuous_white_noise(dim=2, dt=dt, spectral_density=2.0)
    ekf.Q = np.kron(q1, np.eye(3))
    ekf.R = np.array([[0.1**2]])
    ekf.predict()

    def hx(x):
        return np.array([np.linalg.norm(x[:3] - a[4]) - np.linalg.norm(x[:3] - a[1])])

    def jac(x):
        g = (x[:3] - a[4]) / np.linalg.norm(x[:3] - a[4]) - (x[:3] - a[1]) / np.linalg.norm(
            x[:3] - a[1]
        )
        return np.concatenate([g, np.zeros(3)])[None]

    z = hx(ekf.x)[0] + 0.05  # inside the gate
    ekf.update(np.array([z]), jac, hx)
    out = track(a, [EVENT_OUTPUT, EVENT_TDOA, EVENT_OUTPUT], [0.0, dt, dt], [0, 1, 0],
                [0, 4, 0], [0, z, 0], [1, 0.1, 1], x_init=x0,
                position_std=[0.2, 0.3, 0.1], params=StreamParams(velocity_std=0.5, accel_psd=2.0),
                smooth=False)  # fmt: skip
    # filterpy's P had velocity stds 0.5, 0.5, 0.2; redo with the same initial covariance
    assert out.state.shape == (2, 6)
    ekf2 = filterpy.ExtendedKalmanFilter(dim_x=6, dim_z=1)
    ekf2.x, ekf2.F, ekf2.Q, ekf2.R = x0.copy(), ekf.F, ekf.Q, ekf.R
    ekf2.P = np.diag([0.2, 0.3, 0.1, 0.5, 0.5, 0.5]) ** 2
    ekf2.predict()
    ekf2.update(np.array([z]), jac, hx)
    np.testing.assert_allclose(out.state[1], ekf2.x, atol=1e-12)
    np.testing.assert_allclose(out.std[1], np.sqrt(np.diag(ekf2.P)), rtol=1e-9)


@pytest.mark.slow
def test_cli_writes_the_outputs(flight, tmp_path):
    out = tmp_path / "out"
    res = subprocess.run([sys.executable, "-m", "hexloc", "locate", str(flight), "--out",
                          str(out)], capture_output=True, text=True)  # fmt: skip
    assert res.returncode == 0, res.stderr
    for name in ("fixes.parquet", "track.parquet", "summary.json", "report.md", "top_view.png",
                 "error_time.png", "error_cdf.png", "residuals.png"):  # fmt: skip
        assert (out / name).is_file(), name
    fx = pd.read_parquet(out / "fixes.parquet")
    assert {"t", "x", "y", "z", "std_x", "n_meas", "converged", "residual_rms"} <= set(fx)
    tr = pd.read_parquet(out / "track.parquet")
    assert {"t", "x", "y", "z", "vx", "vy", "vz", "std_x", "std_y", "std_z"} <= set(tr)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["fixes"]["3d"]["median"] < 0.2
    cmd = [sys.executable, "-m", "hexloc", "locate", str(tmp_path / "none"), "--out"]
    bad = subprocess.run([*cmd, str(tmp_path / "o2")], capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "hexloc: error:" in bad.stderr
    assert not (tmp_path / "o2").exists()
    bad = subprocess.run([*cmd[:4], str(flight), "--out", str(tmp_path / "o3"), "--tdoa-std",
                          "-1"], capture_output=True, text=True)  # fmt: skip
    assert bad.returncode == 2 and bad.stderr.startswith("hexloc: error: --tdoa-std = -1 m is")
    assert not (tmp_path / "o3").exists()


@pytest.mark.parametrize("altimeter", [True, False])
@pytest.mark.parametrize("name", ["pilot-tdoa2", "pilot-tdoa3"])
@pytest.mark.slow
def test_real_uwb_flights(name, altimeter):
    """Recorded flights: beat a plain unweighted Gauss-Newton fix on the same windows, keep
    the good fixes' share over 1 m small and the track locked."""
    folder = UWB / name
    if not folder.is_dir():
        pytest.skip(f"the real UWB flights are not here ({folder})")
    r = loc.locate(folder, fix_options=FixOptions(use_altimeter=altimeter))
    plain = loc.locate(folder, fix_options=FixOptions(loss="gauss_newton", use_altimeter=altimeter),
                       track_options=TrackOptions(enabled=False))  # fmt: skip
    s, p = r.summary, plain.summary
    assert s["fixes"]["3d"]["median"] < (0.25 if altimeter else 0.4)
    assert s["fixes"]["3d"]["over_1m"] < (0.01 if altimeter else 0.03)
    assert s["fixes_all"]["3d"]["over_1m"] <= p["fixes_all"]["3d"]["over_1m"]
    assert s["track"]["3d"]["median"] < (0.25 if altimeter else 0.35)
    assert s["track"]["3d"]["over_1m"] < 0.01
    assert s["track"]["3d"]["p90"] <= s["fixes"]["3d"]["p90"]


def _thinned(log, keep: int):
    """The log with every ``keep``-th TDoA row only (in memory)."""
    sl = slice(None, None, keep)
    return dataclasses.replace(log, t=log.t[sl], i=log.i[sl], j=log.j[sl], tdoa=log.tdoa[sl])


def test_fixes_that_disagree_with_the_altimeter_are_flagged(flight):
    """An altimeter 1 m off for 4 s against clean rows: the rows pull the fixes more than
    3.29 prior stds from it, and those windows are flagged; the others stay good."""
    log = read_log(flight)
    ta, ra = log.altimeter
    span = (ta > 8.0) & (ta < 12.0)
    off = dataclasses.replace(log, altimeter=(ta, ra + np.where(span, 1.0, 0.0)))
    r = loc.locate(off, track_options=TrackOptions(enabled=False))
    inside = (r.fixes.t > 8.2) & (r.fixes.t < 11.8)
    assert r.fixes.converged[inside].mean() < 0.5
    assert r.fixes.converged[~inside].mean() > 0.95


def test_sparse_log_still_gets_a_track(flight, tmp_path):
    """Rows too sparse for any 0.1 s window's fix: the track starts from a wider window's
    fix, says so, and still follows the path; the report lists only figures drawn."""
    log = _thinned(read_log(flight), 40)  # 300 Hz -> 7.5 Hz: at most 1-2 rows a window
    r = loc.locate(log)
    assert not r.fixes.converged.any()
    assert r.track is not None and r.track["start_window"] > 0.1
    assert r.summary["track_start_window"] == r.track["start_window"]
    assert r.summary["track"]["3d"]["median"] < 0.3
    loc.write(r, tmp_path / "a", figures=False)
    text = (tmp_path / "a" / "report.md").read_text()
    assert "No window of 0.1 s gave a good fix" in text
    assert "the track started and restarts from fixes over" in text
    assert "Figures:" not in text and not list((tmp_path / "a").glob("*.png"))
    written = loc.write(r, tmp_path / "b", figures=True)
    listed = (tmp_path / "b" / "report.md").read_text().split("Figures: ")[1]
    assert sorted(p.name for p in written if p.suffix == ".png") == sorted(
        n.strip("`.\n ") for n in listed.split(", ")
    )
    dense = loc.locate(flight)
    assert "track_start_window" not in dense.summary
    assert dense.track["start_window"] == 0.1
    # a tenth of the rows: some windows give a good fix, but fewer than half, so the track
    # starts and restarts from doubled windows; with an eighth, more than half do, and it
    # uses the fixes' own
    few = loc.locate(_thinned(read_log(flight), 10))
    assert 0.0 < few.fixes.converged.mean() < 0.5 and few.track["start_window"] == 0.2
    assert few.summary["track"]["3d"]["p90"] < 0.2
    most = loc.locate(_thinned(read_log(flight), 8))
    assert most.fixes.converged.mean() >= 0.5 and most.track["start_window"] == 0.1


def test_outputs_replace_a_folder_whole_or_not_at_all(flight, tmp_path, monkeypatch):
    """A write that fails part-way leaves the previous run's outputs, and no temporary
    file; a run that writes fewer files removes the previous run's others."""
    import os

    from hexloc.locate import output

    out = tmp_path / "out"
    first = loc.locate(flight)
    loc.write(first, out, figures=True)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert set(before) == set(output.OUTPUTS)
    second = loc.locate(flight, fix_options=FixOptions(window=0.2))
    real = os.replace

    def failing(src, dst):  # placing the new summary fails
        if str(src).endswith(".summary.json.tmp"):
            raise OSError(28, "No space left on device", str(dst))
        return real(src, dst)

    monkeypatch.setattr(output.os, "replace", failing)
    with pytest.raises(OSError, match="No space left"):
        loc.write(second, out, figures=True)
    monkeypatch.undo()
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    loc.write(second, out, figures=False)
    assert sorted(p.name for p in out.iterdir()) == sorted(
        ["fixes.parquet", "track.parquet", "summary.json", "report.md"]
    )
    assert len(pd.read_parquet(out / "fixes.parquet")) == len(second.fixes.t)
    loc.write(loc.locate(read_log(flight).without_truth()), out)
    assert sorted(p.name for p in out.iterdir()) == ["fixes.parquet", "track.parquet"]
    # a write killed after moving an output aside: the next write puts it back first
    kept = (out / "fixes.parquet").read_bytes()
    os.replace(out / "fixes.parquet", out / ".fixes.parquet.old")
    (out / ".track.parquet.tmp").write_bytes(b"half")
    monkeypatch.setattr(output.os, "replace", failing)
    with pytest.raises(OSError, match="No space left"):
        loc.write(second, out, figures=False)
    monkeypatch.undo()
    assert sorted(p.name for p in out.iterdir()) == ["fixes.parquet", "track.parquet"]
    assert (out / "fixes.parquet").read_bytes() == kept


def test_an_output_path_that_is_a_dangling_link_is_refused(tmp_path):
    from hexloc._cli_output import UserError
    from hexloc.cli import _check_out_dir

    (tmp_path / "d").symlink_to(tmp_path / "nowhere")
    for out in (tmp_path / "d", tmp_path / "d" / "sub"):
        with pytest.raises(UserError, match="is not a directory"):
            _check_out_dir(out)


def test_reference_that_scores_nothing_and_an_altimeter_that_rarely_reads(flight, tmp_path):
    """A reference outside the log's times scores nothing and says so (not "100 % of 0
    windows flagged"); an altimeter with one reading is reported as used in one window."""
    from hexloc.locate.output import report_text, warning_lines

    log = read_log(flight)
    tt, tp = log.truth
    late = dataclasses.replace(log, truth=(tt + 1000.0, tp))
    r = loc.locate(late, track_options=TrackOptions(enabled=False))
    assert r.summary["airborne_windows"] == 0 and r.summary["fixes_flagged_share"] is None
    assert any("No window was scored" in w for w in warning_lines(r))
    assert "No window was scored" in report_text(r) and "% of the 0" not in report_text(r)
    ta, ra = log.altimeter
    once = dataclasses.replace(log, altimeter=(ta[100:101], ra[100:101]))
    r = loc.locate(once, track_options=TrackOptions(enabled=False))
    assert r.fixes.has_altimeter.sum() == 1
    assert f"altimeter used in 1 of the {r.fixes.t.size} windows" in report_text(r)


@pytest.mark.parametrize("name", ["pilot-tdoa2", "pilot-tdoa3"])
@pytest.mark.slow
def test_real_flights_thinned_to_a_tenth_keep_track(name):
    """A tenth of a recorded flight's rows (40 and 23 Hz instead of 400 and 230): the
    asynchronous tracker, which needs no full window, stays within the full log's bounds."""
    folder = UWB / name
    if not folder.is_dir():
        pytest.skip(f"the real UWB flights are not here ({folder})")
    r = loc.locate(_thinned(read_log(folder), 10))
    assert r.track is not None
    assert r.summary["track"]["3d"]["median"] < 0.25
    assert r.summary["track"]["3d"]["over_1m"] < 0.01


def test_round_trip_simulated_flight_of_the_paper_system(tmp_path):
    """A flight simulated with the snapshot stages (RSSI, Algorithm 1, RSSI weights) and
    written as a log is located with the same selection and weights: the fixes are the
    simulation's own, to the solver's tolerance."""
    from hexloc.config import ScenarioConfig
    from hexloc.locate.export import export_snapshot_flight

    rng = np.random.default_rng(4)
    e_n = 120
    t = np.arange(e_n) / 10.0
    path = np.stack([-40 + 8 * t, 5 * np.sin(t / 3), np.full(e_n, 20.0)], 1)
    sc = ScenarioConfig()
    ref = export_snapshot_flight(tmp_path / "sim", rng, path, t, scenario=sc)
    opt = FixOptions(window=0.1, loss="gauss_newton", altimeter_std=sc.altitude_std,
                     altimeter_tilt=0.0, scenario=sc, max_fix_std=1e3)  # fmt: skip
    r = loc.locate(tmp_path / "sim", fix_options=opt, track_options=TrackOptions(enabled=False))
    assert len(r.fixes.t) == e_n
    np.testing.assert_allclose(r.fixes.position, ref["position"], atol=1e-5)
    e_sim = np.linalg.norm(ref["position"] - path, axis=1)
    assert r.summary["fixes_all"]["3d"]["rmse"] == pytest.approx(np.sqrt(np.mean(e_sim**2)))
    # every anchor used is one Algorithm 1 chose from the RSSI
    assert np.mean(r.fixes.converged == ref["converged"]) > 0.95
    # without the selection every candidate is used: another answer
    every = FixOptions(**{**opt.__dict__, "selector": None})
    allc = loc.locate(
        tmp_path / "sim", fix_options=every, track_options=TrackOptions(enabled=False)
    )
    assert np.nanmax(np.abs(allc.fixes.position - ref["position"])) > 1e-3


@pytest.mark.parametrize("sd", [0.05, 0.005])
def test_epoch_of_scalar_updates_is_the_vector_update(sd):
    """With the reference's error as a seventh state, the rows one at a time give the
    flight EKF's vector update with the star covariance, up to the relinearisation between
    rows (which vanishes quadratically with the prior's spread)."""
    from hexloc.flight.stream import StreamFilter
    from hexloc.flight.tracking import EkfParams, TdoaEkf

    rng = np.random.default_rng(0)
    t_n, n_n = 50, 8
    anch = np.concatenate(
        [rng.uniform(-100, 100, (t_n, n_n, 2)), rng.uniform(0, 5, (t_n, n_n, 1))], 2
    )
    pos = np.concatenate([rng.uniform(-30, 30, (t_n, 2)), np.full((t_n, 1), 30.0)], 1)
    std = rng.uniform(0.5, 2, (t_n, n_n))
    r = np.linalg.norm(anch - pos[:, None], axis=2) + std * rng.normal(size=(t_n, n_n))
    rd = r[:, 1:] - r[:, :1]
    start = pos + rng.normal(0, sd, (t_n, 3))
    pe = EkfParams(gate_probability=None, manoeuvre_psd=0.0, reset_after=None,
                   backend="numpy", velocity_std=0.01)  # fmt: skip
    ps = StreamParams(
        gate_probability=1 - 1e-12, velocity_std=0.01, accel_psd=pe.accel_psd, manoeuvre_psd=0.0,
        reset_after=0,
    )  # fmt: skip
    vec = TdoaEkf.from_position(start, sd, pe)
    seq = StreamFilter.from_position(start, sd, ps)
    none = np.full(t_n, np.nan)
    vec.step(0.1, anch, rd, std, None, none, 1.0, np.full((t_n, 3), np.nan), 1.0)
    seq.step(0.1, anch, rd, std, None, none, 1.0, np.full((t_n, 3), np.nan), 1.0)
    moved = np.abs(vec.position - start).max()
    assert np.abs(vec.position - seq.position).max() < 0.06 * moved * sd / 0.05
    np.testing.assert_allclose(seq.P, vec.P, atol=1e-5 * sd / 0.05)


#: (path, trials, RMSE ratio, p99 ratio) to the snapshot fix. The targets are 0.9 / 1.5 on
#: turning paths and 0.5 on the straight line; on 40 trials the default filter measured
#: 0.62 / 0.81, 0.64 / 0.64 and 0.47 / 0.44; the bounds here leave room for the fewer
#: trials (the line's spread over seeds at 16 trials is about 0.02).
FLIGHTS = [
    ("random_waypoint", 16, 0.8, 1.2),
    ("lawnmower", 4, 0.8, 1.2),
    ("line", 16, 0.55, 0.6),
]


@pytest.mark.parametrize(("path", "n_t", "ratio", "ratio_p99"), FLIGHTS)
def test_stream_filter_tracks_simulated_flights(path, n_t, ratio, ratio_p99):
    """The localizer's filter with its defaults, the flight engine's default tracker: it
    keeps track through the turns of waypoint and lawnmower paths (the manoeuvre model)
    and keeps its gain on a straight line."""
    from hexloc import deployment
    from hexloc.flight import FlightScenario, make_trajectory, simulate_flight

    layout = deployment.hex_grid(60.0, 3)
    rng = np.random.default_rng(0)
    nodes = deployment.draw_nodes(rng, layout, n_t)
    traj = make_trajectory(path, rng, n_t, height=30.0, **PATHS[path])
    sc = FlightScenario(spacing=60.0, h_nominal=30.0)
    res = simulate_flight(rng, nodes, traj, sc, trackers={"stream": StreamParams()})
    key = ("alg1", "gauss_newton", "rssi")
    rmse, p99 = {}, {}
    for name in ("snapshot", "stream"):
        e = res.errors(key, name)[0][:, res.times >= 2.0]
        rmse[name] = np.sqrt(np.nanmean(e**2))
        p99[name] = np.nanpercentile(e, 99)
    assert rmse["stream"] < ratio * rmse["snapshot"], rmse
    assert p99["stream"] < ratio_p99 * p99["snapshot"], p99


@pytest.mark.slow
def test_stream_tracker_in_a_flight_config(tmp_path):
    """A config names the stream filter as a tracker kind; its options are checked."""
    cfg = tmp_path / "f.toml"
    text = """name = "s"
seed = 1
trials = 4
chunk_size = 4
rng_block = 4
[scenario]
spacing = 60.0
[[experiments]]
name = "line"
selectors = [{ name = "alg1" }]
solvers = [{ method = "gauss_newton", weights = "rssi" }]
[experiments.flight]
trajectory = "line"
start = [-100.0, 0.0]
heading = 0.0
speed = 10.0
rate = 10.0
duration = 10.0
[[experiments.trackers]]
name = "stream"
kind = "stream"
accel_psd = ACCEL
"""
    cfg.write_text(text.replace("ACCEL", "30.0"))
    cmd = [sys.executable, "-m", "hexloc", "run", str(cfg), "--no-figures", "--out"]
    res = subprocess.run([*cmd, str(tmp_path / "run")], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    rmse = {g["tracker"]: g["rmse"] for g in summary["groups"]}
    assert rmse["stream"] < rmse["snapshot"]
    cfg.write_text(text.replace("ACCEL", "-3.0"))
    bad = subprocess.run([*cmd, str(tmp_path / "bad")], capture_output=True, text=True)
    assert bad.returncode == 2
    assert "trackers.0.accel_psd: is outside (0, 1e+06] m^2/s^3 (got -3.0)" in bad.stderr


def test_options_declare_their_ranges_once() -> None:
    """The track options are the stream filter's fields (defaults and ranges); both option
    tables refuse a value out of range in one line naming the field, and the command
    names its option instead."""
    from hexloc.flight.stream import StreamParams
    from hexloc.locate import FixOptions, TrackOptions

    sp = {f.name: f for f in dataclasses.fields(StreamParams)}
    for f in dataclasses.fields(TrackOptions):
        if f.name in sp:
            assert f.default == sp[f.name].default and f.metadata == sp[f.name].metadata
    with pytest.raises(ValueError, match=r"^TrackOptions\.gate_probability = 1 is outside"):
        TrackOptions(gate_probability=1.0)
    with pytest.raises(ValueError, match=r"^FixOptions\.loss = 'l1' must be one of"):
        FixOptions(loss="l1")
    with pytest.raises(ValueError, match=r"^FixOptions\.tdoa_std = 0 m is outside"):
        FixOptions(tdoa_std=0.0)
