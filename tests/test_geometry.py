"""Tests of hexloc.selection.geometry: the azimuth-gap metric and the alg1_geometry selector.

The metric is checked on hand-built geometries and against an independent per-node
definition; the selector on geometries whose answer is known, against a brute-force
(N = 3) and a plain-loop greedy reference built on hexloc.bounds.tdoa_crlb, and for its
guarantees (reference kept, Algorithm 1's N, never worse than the nearest N).
"""

from __future__ import annotations

from itertools import combinations

import numpy as np
import pytest

from hexloc import bounds, deployment, selection
from hexloc.selection import geometry as sg

ANGLE_ATOL = 1e-9  # [deg] floating-point tolerance on azimuth gaps
TRACE_RTOL = 1e-9  # relative tolerance when two CRLB traces are compared [-]
H_UAV = 30.0  # [m]
ALT_STD = 1.0  # [m]


def _ring(angles_deg, radius=50.0, z=2.0):
    a = np.radians(np.asarray(angles_deg, dtype=float))
    return np.stack([radius * np.cos(a), radius * np.sin(a), np.full(a.shape, z)], axis=-1)


def _uav(t=1):
    return np.tile([0.0, 0.0, H_UAV], (t, 1))


# ---------------------------------------------------------------------------------------
# azimuth_gap
# ---------------------------------------------------------------------------------------


def test_gap_of_a_square_around_the_uav_is_90():
    pos = _ring([45, 135, 225, 315])[None]
    assert sg.azimuth_gap(pos, _uav())[0] == pytest.approx(90.0, abs=ANGLE_ATOL)


@pytest.mark.parametrize("n", [2, 3, 5, 7, 12])
def test_gap_of_evenly_spread_nodes_is_360_over_n(n):
    pos = _ring(np.arange(n) * 360.0 / n + 17.0)[None]
    assert sg.azimuth_gap(pos, _uav())[0] == pytest.approx(360.0 / n, abs=ANGLE_ATOL)


def test_gap_of_one_node_is_360_and_of_none_nan():
    pos = _ring([30, 100])[None]
    assert sg.azimuth_gap(pos, _uav(), np.array([[True, False]]))[0] == 360.0
    assert np.isnan(sg.azimuth_gap(pos, _uav(), np.array([[False, False]]))[0])


def test_one_sided_geometry_exceeds_180():
    # nodes at 0, 30, 60 deg: the gap from 60 round to 360 is 300 deg
    gap = sg.azimuth_gap(_ring([0, 30, 60])[None], _uav())[0]
    assert gap == pytest.approx(300.0, abs=ANGLE_ATOL)
    assert gap > sg.ONE_SIDED_GAP


def test_gap_across_the_branch_cut_and_with_a_mask():
    # -170 and 170 deg are 20 deg apart through 180: the big gap is 340 deg
    pos = _ring([-170, 170])[None]
    assert sg.azimuth_gap(pos, _uav())[0] == pytest.approx(340.0, abs=ANGLE_ATOL)
    # a square with one corner masked leaves a 180 deg gap: not one-sided yet
    sq = _ring([45, 135, 225, 315])[None]
    gap = sg.azimuth_gap(sq, _uav(), np.array([[True, False, True, True]]))[0]
    assert gap == pytest.approx(180.0, abs=ANGLE_ATOL)


def test_gap_uses_horizontal_offsets_from_the_uav():
    # the same square seen from a UAV displaced far to -x: every node lies ahead (+x)
    pos = _ring([45, 135, 225, 315])[None]
    uav = np.array([[-1000.0, 0.0]])  # a 2-column UAV is accepted
    gap = sg.azimuth_gap(pos, uav)[0]
    # the two nodes at x = -50 cos 45 deg subtend the widest angle
    half_width = np.degrees(np.arctan2(50 * np.sin(np.pi / 4), 1000 - 50 * np.cos(np.pi / 4)))
    assert gap == pytest.approx(360.0 - 2 * half_width, abs=1e-6)


def _gap_reference(az_deg):
    """Independent definition: for each node, the counter-clockwise angle to the next."""
    az = np.asarray(az_deg, dtype=float)
    if az.size == 1:
        return 360.0
    out = 0.0
    for i in range(az.size):
        ccw = np.mod(np.delete(az, i) - az[i], 360.0)
        out = max(out, float(np.min(ccw)))
    return out


def test_gap_matches_the_per_node_definition_on_random_trials():
    rng = np.random.default_rng(21)
    t, c = 300, 9
    pos = np.concatenate([rng.uniform(-200, 200, (t, c, 2)), np.zeros((t, c, 1))], axis=2)
    uav = np.concatenate([rng.uniform(-100, 100, (t, 2)), np.full((t, 1), H_UAV)], axis=1)
    mask = rng.random((t, c)) < 0.6
    mask[:, 0] = True
    gap = sg.azimuth_gap(pos, uav, mask)
    d = pos[:, :, :2] - uav[:, None, :2]
    az = np.degrees(np.arctan2(d[..., 1], d[..., 0]))
    ref = [_gap_reference(az[i][mask[i]]) for i in range(t)]
    np.testing.assert_allclose(gap, ref, atol=ANGLE_ATOL)


def test_gap_is_invariant_to_node_order_and_rotation():
    rng = np.random.default_rng(5)
    pos = np.concatenate([rng.uniform(-90, 90, (50, 7, 2)), np.zeros((50, 7, 1))], axis=2)
    uav = _uav(50)
    g = sg.azimuth_gap(pos, uav)
    perm = rng.permutation(7)
    np.testing.assert_allclose(sg.azimuth_gap(pos[:, perm], uav), g, atol=ANGLE_ATOL)
    c, s = np.cos(1.0), np.sin(1.0)
    rot = pos @ np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]])
    np.testing.assert_allclose(sg.azimuth_gap(rot, uav), g, atol=1e-7)


def test_gap_bad_shapes():
    pos = _ring([0, 90, 180])[None]
    with pytest.raises(ValueError, match="positions"):
        sg.azimuth_gap(pos[0], _uav())
    with pytest.raises(ValueError, match="uav"):
        sg.azimuth_gap(pos, _uav(2))
    with pytest.raises(ValueError, match="mask"):
        sg.azimuth_gap(pos, _uav(), np.ones((1, 3)))


# ---------------------------------------------------------------------------------------
# geometry_subset and alg1_geometry
# ---------------------------------------------------------------------------------------


def _trace(pos, x, std, mask, alt=ALT_STD):
    """CRLB trace from hexloc.bounds (an implementation independent of the selector's)."""
    return np.trace(bounds.tdoa_crlb(pos, x, std, altitude_std=alt, mask=mask), axis1=1, axis2=2)


def _one_sided_case():
    """A UAV at the origin: the reference and four strong nodes crowded on the +x side
    (within 12 deg), one weaker node far on the -x side (candidate 5, last by RSSI)."""
    pos = np.concatenate(
        [
            np.array([[20.0, 0.0, 2.0]]),
            _ring([-12, -5, 5, 12], radius=60.0),
            _ring([180], radius=140.0),
        ]
    )[None]
    std = np.array([[0.3, 0.5, 0.5, 0.5, 0.5, 1.2]])
    return pos, _uav(), std


def _exhaustive_best(pos, x, std, n):
    """The best set of n candidates containing candidate 0, by brute force on bounds."""
    c = pos.shape[1]
    best, best_tr = None, np.inf
    for rest in combinations(range(1, c), n - 1):
        m = np.zeros((1, c), dtype=bool)
        m[0, [0, *rest]] = True
        tr = _trace(pos, x, std, m)[0]
        if tr < best_tr:
            best, best_tr = m, tr
    return best


@pytest.mark.parametrize("n", [4, 5])
def test_geometry_subset_takes_the_far_node_that_closes_the_gap(n):
    # Four or more nodes: the far node on the other side is worth more than any strong
    # one (with three, two wide cluster nodes beat a nearly collinear far node; see the
    # exhaustive test below).
    pos, x, std = _one_sided_case()
    mask = sg.geometry_subset(pos, x, std, [n], altitude_std=ALT_STD)
    assert mask[0, 0] and mask[0, 5] and mask.sum() == n
    # the optimum (up to the mirror symmetry of the cluster about the x axis)
    best = _exhaustive_best(pos, x, std, n)
    assert _trace(pos, x, std, mask)[0] == pytest.approx(_trace(pos, x, std, best)[0], TRACE_RTOL)
    near = selection.prefix_mask(np.array([n]), 6)
    assert _trace(pos, x, std, mask)[0] < 0.7 * _trace(pos, x, std, near)[0]
    assert sg.azimuth_gap(pos, x, near)[0] > sg.ONE_SIDED_GAP
    assert sg.azimuth_gap(pos, x, mask)[0] < sg.ONE_SIDED_GAP


def test_geometry_subset_keeps_the_nearest_when_they_surround_the_uav():
    # Six nearest candidates evenly around the UAV, far ones beyond with larger std: no
    # other triple (or set) can beat the nearest one's geometry and noise at once.
    pos = np.concatenate([_ring(np.arange(6) * 60.0, 50.0), _ring([0, 20, 40], 300.0)])[None]
    std = np.concatenate([np.full(6, 0.5), np.full(3, 5.0)])[None]
    for n in (3, 6):
        mask = sg.geometry_subset(pos, _uav(), std, [n], altitude_std=ALT_STD)
        ref = np.zeros((1, 9), dtype=bool)
        ref[0, :6] = True  # all six nearest are equivalent up to symmetry
        assert mask[0, 0] and mask.sum() == n and np.all(mask <= ref)


def _random_case(seed, t=40, c=10):
    rng = np.random.default_rng(seed)
    uav = np.concatenate([rng.uniform(-150, 150, (t, 2)), np.full((t, 1), H_UAV)], axis=1)
    pos = np.concatenate([rng.uniform(-250, 250, (t, c, 2)), rng.uniform(0, 5, (t, c, 1))], 2)
    d = np.linalg.norm(pos - uav[:, None], axis=-1)
    order = np.argsort(d, axis=1)
    pos = np.take_along_axis(pos, order[..., None], axis=1)
    d = np.take_along_axis(d, order, axis=1)
    std = 0.2 * (d / 50.0) ** 1.2 * np.exp(0.3 * rng.standard_normal((t, c)))
    x0 = uav + np.sqrt(5.0) * rng.standard_normal((t, 3))
    return pos, uav, x0, std, d


@pytest.mark.slow
def test_three_nodes_are_the_exhaustive_optimum():
    pos, _, x0, std, _ = _random_case(31)
    t, c = std.shape
    mask = sg.geometry_subset(pos, x0, std, np.full(t, 3), altitude_std=ALT_STD)
    for i in range(t):
        best, best_tr = None, np.inf
        for a, b in combinations(range(1, c), 2):
            m = np.zeros((1, c), dtype=bool)
            m[0, [0, a, b]] = True
            tr = _trace(pos[i : i + 1], x0[i : i + 1], std[i : i + 1], m)[0]
            if tr < best_tr:
                best, best_tr = m[0], tr
        np.testing.assert_array_equal(mask[i], best)


def _greedy_reference(pos, x0, std, n, alt):
    """Plain-loop greedy on hexloc.bounds: best triple, then one node at a time, then the
    nearest-n fallback; one trial."""
    c = pos.shape[0]

    def tr(nodes):
        m = np.zeros((1, c), dtype=bool)
        m[0, list(nodes)] = True
        return _trace(pos[None], x0[None], std[None], m, alt)[0]

    sel = list(min(([0, a, b] for a, b in combinations(range(1, c), 2)), key=tr))
    while len(sel) < n:
        rest = [j for j in range(c) if j not in sel]
        sel.append(min(rest, key=lambda j: tr([*sel, j])))
    return sel if tr(sel) < tr(range(n)) else list(range(n))


@pytest.mark.parametrize("alt", [ALT_STD, None])
@pytest.mark.slow
def test_greedy_matches_a_plain_loop_reference(alt):
    pos, _, x0, std, _ = _random_case(32, t=25, c=9)
    n = np.random.default_rng(0).integers(3, 10, 25)
    mask = sg.geometry_subset(pos, x0, std, n, altitude_std=alt)
    alt_ref = sg.GEOMETRY_WEAK_ALTITUDE_STD if alt is None else alt
    for i in range(25):
        ref = np.zeros(9, dtype=bool)
        ref[_greedy_reference(pos[i], x0[i], std[i], n[i], alt_ref)] = True
        np.testing.assert_array_equal(mask[i], ref, err_msg=f"trial {i}")


@pytest.mark.parametrize("seed", [41, 42, 43])
def test_never_worse_than_the_nearest_n_and_reference_kept(seed):
    pos, _, x0, std, _ = _random_case(seed, t=200, c=12)
    n = np.random.default_rng(seed).integers(3, 13, 200)
    mask = sg.geometry_subset(pos, x0, std, n, altitude_std=ALT_STD)
    assert np.all(mask[:, 0])
    np.testing.assert_array_equal(mask.sum(axis=1), n)
    tr_geo = _trace(pos, x0, std, mask)
    tr_near = _trace(pos, x0, std, selection.prefix_mask(n, 12))
    assert np.all(tr_geo <= tr_near * (1 + TRACE_RTOL))
    assert np.mean(tr_geo < tr_near * (1 - 1e-6)) > 0.2  # and it does find better sets


def _inputs(pos, x0, std, d, alt=ALT_STD):
    return selection.SelectionInputs(
        d_rssi=d,
        h_meas=np.full(d.shape[0], H_UAV),
        positions=pos,
        x0=x0,
        range_std=std,
        altitude_std=alt,
    )


def test_selector_uses_algorithm_1s_n():
    pos, _, x0, std, d = _random_case(51, t=150, c=20)
    inputs = _inputs(pos, x0, std, d)
    geo = selection.get("alg1_geometry")
    alg1 = selection.get("alg1")
    m_geo, m_alg1 = geo.select(inputs), alg1.select(inputs)
    np.testing.assert_array_equal(m_geo.sum(axis=1), m_alg1.sum(axis=1))
    np.testing.assert_array_equal(geo.count(inputs), alg1.count(inputs))
    assert np.all(m_geo[:, 0])
    # the clamp is Algorithm 1's
    geo46 = selection.get("alg1_geometry", n_min=4, n_cap=6).select(inputs)
    alg46 = selection.get("alg1", n_min=4, n_cap=6).select(inputs)
    np.testing.assert_array_equal(geo46.sum(axis=1), alg46.sum(axis=1))


def test_selector_beyond_the_edge_closes_the_gap_on_average():
    # UAV drawn outside a K = 4 grid (offset 1.25): the nearest N see the grid from one
    # side only; the geometry choice must, per trial, not raise the CRLB trace and, on
    # average, lower it clearly.
    rng = np.random.default_rng(8)
    g = deployment.hex_grid(90.0, 4)
    t = 200
    uav = deployment.draw_uav(rng, t, 90.0, H_UAV, layout=g, offset=1.25)
    nodes = deployment.draw_nodes(rng, g, t)
    d = np.linalg.norm(nodes - uav[:, None], axis=-1)
    idx = np.argsort(d, axis=1)[:, :20]
    pos = np.take_along_axis(nodes, idx[..., None], axis=1)
    d = np.take_along_axis(d, idx, axis=1)
    std = 0.3 * (d / 90.0) ** 1.5
    x0 = uav + np.sqrt(5.0) * rng.standard_normal((t, 3))
    inputs = _inputs(pos, x0, std, d)
    m_geo = selection.get("alg1_geometry").select(inputs)
    m_alg1 = selection.get("alg1").select(inputs)
    tr_geo, tr_alg1 = _trace(pos, uav, std, m_geo), _trace(pos, uav, std, m_alg1)
    assert np.mean(tr_geo) < 0.9 * np.mean(tr_alg1)
    assert np.mean(sg.azimuth_gap(pos, uav, m_geo)) < np.mean(sg.azimuth_gap(pos, uav, m_alg1))


def test_selector_without_altimeter_and_small_candidate_sets():
    pos, _, x0, std, d = _random_case(61, t=30, c=8)
    m = selection.get("alg1_geometry").select(_inputs(pos, x0, std, d, alt=None))
    assert m.shape == (30, 8) and np.all(m[:, 0])
    tr_geo = _trace(pos, x0, std, m, alt=sg.GEOMETRY_WEAK_ALTITUDE_STD)
    tr_near = _trace(
        pos, x0, std, selection.prefix_mask(m.sum(1), 8), sg.GEOMETRY_WEAK_ALTITUDE_STD
    )
    assert np.all(tr_geo <= tr_near * (1 + TRACE_RTOL))
    # three candidates or fewer: all of them
    small = _inputs(pos[:, :3], x0, std[:, :3], d[:, :3])
    assert selection.get("alg1_geometry").select(small).all()


def test_selector_errors():
    pos, _, x0, std, d = _random_case(62, t=5, c=8)
    with pytest.raises(ValueError, match="positions"):
        selection.get("alg1_geometry").select(selection.SelectionInputs(d_rssi=d, h_meas=H_UAV))
    with pytest.raises(ValueError, match="n_min"):
        selection.get("alg1_geometry", n_min=2)
    with pytest.raises(ValueError, match="range_std"):
        sg.geometry_subset(pos, x0, -std, np.full(5, 3))
    assert "alg1_geometry" in selection.SELECTORS


# ---------------------------------------------------------------------------------------
# alg1_los
# ---------------------------------------------------------------------------------------


def _los_case(t=20, c=12, flagged=(1, 2)):
    """d_rssi ascending; geometric distances twice d_rssi (consistent: log ratio -ln 2)
    except for the flagged candidates, at half d_rssi (log ratio +ln 2)."""
    d = np.tile(100.0 + 15.0 * np.arange(c), (t, 1))
    geo = 2.0 * d
    geo[:, list(flagged)] = d[:, list(flagged)] / 2.0
    ang = np.linspace(0, 2 * np.pi, c, endpoint=False)
    horiz = np.sqrt(geo**2 - H_UAV**2)
    pos = np.stack([horiz * np.cos(ang), horiz * np.sin(ang), np.zeros((t, c))], axis=-1)
    return _inputs(pos, _uav(t), np.ones((t, c)), d)


def test_los_consistent_on_known_ratios():
    inputs = _los_case(flagged=(1, 2))
    ok = sg.los_consistent(inputs.d_rssi, inputs.positions, inputs.x0)
    expect = np.ones(12, dtype=bool)
    expect[[1, 2]] = False
    np.testing.assert_array_equal(ok, np.broadcast_to(expect, ok.shape))
    # the threshold moves the decision: at ln 3 every ratio (at most 2) is accepted
    assert sg.los_consistent(
        inputs.d_rssi, inputs.positions, inputs.x0, max_log_ratio=np.log(3.0)
    ).all()


@pytest.mark.parametrize("flagged", [(1, 2), (0, 3), (5,)])
def test_alg1_los_defers_flagged_candidates_and_keeps_n(flagged):
    inputs = _los_case(flagged=flagged)
    m = selection.get("alg1_los").select(inputs)
    n = selection.get("alg1").count(inputs)
    np.testing.assert_array_equal(m.sum(axis=1), n)
    for i in range(m.shape[0]):
        order = [0] + [j for j in range(1, 12) if j not in flagged]
        order += [j for j in range(1, 12) if j in flagged]
        expect = np.zeros(12, dtype=bool)
        expect[order[: n[i]]] = True  # the reference first, even when flagged
        np.testing.assert_array_equal(m[i], expect)


def test_alg1_los_is_alg1_when_every_candidate_looks_los():
    inputs = _los_case(flagged=())
    np.testing.assert_array_equal(
        selection.get("alg1_los").select(inputs),
        selection.get("alg1").select(inputs),
    )


NLOS_SHARE_GAIN = 0.85  # alg1_los selects at most this share of alg1's NLOS links (~0.77 seen)


def test_alg1_los_selects_fewer_nlos_links_in_a_blocked_channel():
    from hexloc import link, measurement

    rng = np.random.default_rng(17)
    lp = link.LinkParams()
    g = deployment.hex_grid(90.0, 4)
    t = 400
    nodes = deployment.draw_nodes(rng, g, t)
    uav = deployment.draw_uav(rng, t, 90.0, H_UAV)
    links = link.draw_links(rng, nodes, uav, lp, delta_los=-0.4, taps=False)
    h_meas, x0 = measurement.side_information(rng, uav)
    idx = np.argsort(-links.rssi_dbm, axis=1, kind="stable")[:, :20]
    d = np.maximum.accumulate(
        link.rssi_ranging(np.take_along_axis(links.rssi_dbm, idx, 1), h_meas, lp), axis=1
    )
    pos = np.take_along_axis(nodes, idx[..., None], axis=1)
    los = np.take_along_axis(links.los, idx, axis=1)
    inputs = selection.SelectionInputs(d_rssi=d, h_meas=h_meas, positions=pos, x0=x0)
    m_los = selection.get("alg1_los").select(inputs)
    m_alg1 = selection.get("alg1").select(inputs)
    np.testing.assert_array_equal(m_los.sum(1), m_alg1.sum(1))
    nlos_los = (m_los & ~los)[:, 1:].sum()  # the reference is common to both
    nlos_alg1 = (m_alg1 & ~los)[:, 1:].sum()
    assert nlos_los < NLOS_SHARE_GAIN * nlos_alg1
