"""Tests of the TDoA position CRLB (hexloc.bounds.tdoa_crlb)."""

from __future__ import annotations

import numpy as np
import pytest

from hexloc.bounds import tdoa_crlb

#: Relative agreement with the independently computed (dense covariance, finite-difference
#: Jacobian) bound; central differences with h = 1e-5 m have relative error ~h^2/r^2.
FD_RTOL = 1e-6
#: Loewner-order slack for "adding a node never increases the bound" (rounding only). [m^2]
MONOTONE_ATOL = 1e-10


def random_geometry(rng, n_trials, n_nodes):
    anchors = np.concatenate(
        [rng.uniform(-150, 150, (n_trials, n_nodes, 2)), rng.uniform(0, 5, (n_trials, n_nodes, 1))],
        axis=2,
    )
    position = np.concatenate(
        [rng.uniform(-40, 40, (n_trials, 2)), rng.uniform(20, 30, (n_trials, 1))], axis=1
    )
    std = rng.uniform(0.5, 5.0, (n_trials, n_nodes))
    return anchors, position, std


def reference_crlb(anchors, position, std, altitude_std=None, h=1e-5):
    """Independent bound: dense C, finite-difference Jacobian of the range differences."""
    out = []
    for a, x, s in zip(anchors, position, std, strict=True):

        def rd(p, a=a):
            r = np.linalg.norm(p - a, axis=1)
            return r[1:] - r[0]

        jac = np.stack([(rd(x + h * e) - rd(x - h * e)) / (2 * h) for e in np.eye(3)], axis=1)
        cov = np.diag(s[1:] ** 2) + s[0] ** 2 * np.ones((len(s) - 1, len(s) - 1))
        fim = jac.T @ np.linalg.inv(cov) @ jac
        if altitude_std is not None:
            fim[2, 2] += 1.0 / altitude_std**2
        out.append(np.linalg.inv(fim))
    return np.array(out)


@pytest.mark.parametrize("altitude_std", [None, 1.0, 0.3])
def test_matches_finite_difference_fisher(altitude_std):
    rng = np.random.default_rng(20)
    anchors, position, std = random_geometry(rng, 50, 9)
    got = tdoa_crlb(anchors, position, std, altitude_std=altitude_std)
    want = reference_crlb(anchors, position, std, altitude_std)
    assert got.shape == (50, 3, 3)
    np.testing.assert_allclose(got, want, rtol=FD_RTOL, atol=FD_RTOL * np.abs(want).max())
    np.testing.assert_allclose(got, np.swapaxes(got, 1, 2), rtol=0, atol=1e-12)


def test_adding_a_node_never_increases_the_bound():
    rng = np.random.default_rng(21)
    anchors, position, std = random_geometry(rng, 200, 10)
    for alt in (None, 1.0):
        prev = tdoa_crlb(anchors[:, :5], position, std[:, :5], altitude_std=alt)
        for n in range(6, 11):
            cur = tdoa_crlb(anchors[:, :n], position, std[:, :n], altitude_std=alt)
            eig = np.linalg.eigvalsh(prev - cur)
            assert eig.min() >= -MONOTONE_ATOL * np.abs(prev).max()
            prev = cur


def test_equal_std_scales_as_variance():
    rng = np.random.default_rng(22)
    anchors, position, _ = random_geometry(rng, 30, 8)
    ones = np.ones((30, 8))
    base = tdoa_crlb(anchors, position, ones)
    for s in (0.1, 3.0, 17.0):
        np.testing.assert_allclose(tdoa_crlb(anchors, position, s * ones), s**2 * base, rtol=1e-10)
        # with the altimeter the bound scales when its std scales alike
        np.testing.assert_allclose(
            tdoa_crlb(anchors, position, s * ones, altitude_std=s),
            s**2 * tdoa_crlb(anchors, position, ones, altitude_std=1.0),
            rtol=1e-10,
        )


def test_mask_equals_subset_and_ignores_garbage():
    rng = np.random.default_rng(23)
    anchors, position, std = random_geometry(rng, 4, 10)
    mask = np.ones((4, 10), dtype=bool)
    mask[0, [3, 7]] = False
    mask[2, 5:] = False
    a = np.where(mask[..., None], anchors, np.nan)
    s = np.where(mask, std, np.inf)
    got = tdoa_crlb(a, position, s, altitude_std=1.0, mask=mask)
    for t in range(4):
        cols = np.flatnonzero(mask[t])
        alone = tdoa_crlb(
            anchors[t : t + 1, cols], position[t : t + 1], std[t : t + 1, cols], altitude_std=1.0
        )
        np.testing.assert_allclose(got[t], alone[0], rtol=1e-12)


def test_unidentifiable_trials_are_nan_only():
    rng = np.random.default_rng(24)
    anchors, position, std = random_geometry(rng, 6, 6)
    anchors[1, 1:] = anchors[1, 1]  # all non-reference nodes coincide
    anchors[2, :, 1:] = 0.0  # collinear along x (no altimeter: rotation about the line)
    std[3, 2] = np.nan  # NaN in a used entry
    anchors[4, 0] = np.nan  # NaN reference
    mask = np.ones((6, 6), dtype=bool)
    mask[5, 3:] = False  # 3 nodes, no altimeter
    got = tdoa_crlb(anchors, position, std, mask=mask)
    bad = np.array([False, True, True, True, True, True])
    assert np.isnan(got[bad]).all()
    assert np.isfinite(got[~bad]).all()
    # with the altimeter 3 nodes suffice
    got_alt = tdoa_crlb(anchors, position, std, mask=mask, altitude_std=1.0)
    assert np.isfinite(got_alt[5]).all()


def test_altitude_std_array_and_shape_errors():
    rng = np.random.default_rng(25)
    anchors, position, std = random_geometry(rng, 5, 6)
    np.testing.assert_allclose(
        tdoa_crlb(anchors, position, std, altitude_std=np.full(5, 2.0)),
        tdoa_crlb(anchors, position, std, altitude_std=2.0),
    )
    with pytest.raises(ValueError, match="position"):
        tdoa_crlb(anchors, position[:, :2], std)
    with pytest.raises(ValueError, match="range_std"):
        tdoa_crlb(anchors, position, std[:, :3])
    with pytest.raises(ValueError, match="altitude_std"):
        tdoa_crlb(anchors, position, std, altitude_std=np.ones(4))


def test_schur_sym_and_sym_products_small_and_large_paths_agree_bit_for_bit(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Small inputs take one indexed product over the 6 entries, large ones 6 separate
    products; the arithmetic is the same, so are the bits, and both equal the 3x3 form."""
    from hexloc import bounds as b

    rng = np.random.default_rng(4)
    s0, s1, s2 = rng.random((40, 9)) + 0.5, rng.normal(size=(3, 40, 9)), rng.normal(size=(6, 40, 9))
    small = b._schur_sym(s0, s1, s2), b._sym_products(s1)
    monkeypatch.setattr(b, "_SMALL", 0)
    large = b._schur_sym(s0, s1, s2), b._sym_products(s1)
    for x, y in zip(small, large, strict=True):
        assert x.tobytes() == y.tobytes()
    # entry (0, 1) of u u^T and of s2 - s1 s1^T / s0, by hand
    assert np.array_equal(small[1][3], s1[0] * s1[1])
    assert np.array_equal(small[0][4], s2[4] - s1[0] * s1[2] * (1.0 / s0))


# -- the compiled sqrt(trace CRLB) of several masks ------------------------------------------

#: Agreement of the compiled bound with the numpy path: the same algorithm with sums in node
#: order; ill-conditioned 3-node geometries amplify rounding to ~1e-10 relative.
CRLB_3D_RTOL = 1e-9


def _masks(rng, n_masks, n_trials, n_nodes, smallest=2):
    k = rng.integers(smallest, n_nodes + 1, (n_masks, n_trials))
    return np.arange(n_nodes)[None, None, :] < k[:, :, None]


@pytest.mark.parametrize("altitude_std", [None, 1.0])
@pytest.mark.slow
def test_crlb_3d_compiled_equals_the_numpy_bound_per_mask(altitude_std):
    from hexloc.bounds import tdoa_crlb_3d

    rng = np.random.default_rng(31)
    anchors, position, std = random_geometry(rng, 400, 20)
    masks = _masks(rng, 6, 400, 20)
    masks[0, :4, 0] = False  # reference unused
    std[5, 3] = np.nan  # garbage in used and in unused entries
    anchors[6, 2, 0] = np.inf
    anchors[7, 19] = np.nan
    position[8] = anchors[8, 0]  # on the reference
    anchors[9, 1] = anchors[9, 0]  # duplicate node
    got = tdoa_crlb_3d(anchors, position, std, masks, altitude_std=altitude_std)
    ref = tdoa_crlb_3d(anchors, position, std, masks, altitude_std=altitude_std, backend="numpy")
    assert got.shape == (6, 400)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(ref))
    np.testing.assert_allclose(got, ref, rtol=CRLB_3D_RTOL, equal_nan=True)
    # ... and the numpy path is sqrt(trace) of tdoa_crlb, mask by mask.
    direct = np.sqrt(np.trace(tdoa_crlb(anchors, position, std, mask=masks[2],
                                        altitude_std=altitude_std), axis1=1, axis2=2))  # fmt: skip
    np.testing.assert_array_equal(ref[2], direct)
    assert np.isfinite(got).mean() > 0.5  # most masks have a bound


def test_crlb_3d_of_a_trial_does_not_depend_on_its_batch():
    from hexloc.bounds import tdoa_crlb_3d

    rng = np.random.default_rng(32)
    anchors, position, std = random_geometry(rng, 50, 12)
    masks = _masks(rng, 3, 50, 12, smallest=3)
    whole = tdoa_crlb_3d(anchors, position, std, masks, altitude_std=1.0)
    part = tdoa_crlb_3d(anchors[7:9], position[7:9], std[7:9], masks[:, 7:9], altitude_std=1.0)
    np.testing.assert_array_equal(whole[:, 7:9], part)


def test_fewer_equations_than_unknowns_is_nan_in_both_paths():
    """2 nodes give one range difference: with or without the altimeter the bound does not
    exist (a rank-1 information matrix, whose normalised determinant test is 0/0)."""
    from hexloc.bounds import tdoa_crlb_3d

    rng = np.random.default_rng(33)
    anchors, position, std = random_geometry(rng, 200, 5)
    masks = np.zeros((3, 200, 5), dtype=bool)
    masks[0, :, :2] = True  # 2 nodes
    masks[1, :, :3] = True  # 3 nodes
    masks[2] = True
    for backend in ("numba", "numpy"):
        no_alt = tdoa_crlb_3d(anchors, position, std, masks, backend=backend)
        alt = tdoa_crlb_3d(anchors, position, std, masks, altitude_std=1.0, backend=backend)
        assert np.isnan(no_alt[:2]).all() and np.isfinite(no_alt[2]).all()
        assert np.isnan(alt[0]).all() and np.isfinite(alt[1:]).all()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"backend": "fortran"}, "backend must be 'numba' or 'numpy'"),
        ({"masks": np.ones((4, 5), bool)}, r"masks must have shape \(S, 4, 5\)"),
        ({"masks": np.ones((1, 4, 5))}, "masks must be boolean"),
    ],
)
def test_crlb_3d_bad_arguments_are_one_line(kwargs, match):
    from hexloc.bounds import tdoa_crlb_3d

    anchors, position, std = random_geometry(np.random.default_rng(34), 4, 5)
    args = {"masks": np.ones((1, 4, 5), bool), **kwargs}
    with pytest.raises(ValueError, match=match) as info:
        tdoa_crlb_3d(anchors, position, std, args.pop("masks"), **args)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("altitude_std", [None, 1.5])
def test_one_problem_without_a_trial_axis(altitude_std):
    rng = np.random.default_rng(26)
    anchors, position, std = random_geometry(rng, 3, 6)
    mask = np.ones((3, 6), dtype=bool)
    mask[1, 4:] = False
    batch = tdoa_crlb(anchors, position, std, altitude_std=altitude_std, mask=mask)
    for t in range(3):
        one = tdoa_crlb(anchors[t], position[t], std[t], altitude_std=altitude_std, mask=mask[t])
        assert one.shape == (3, 3)
        np.testing.assert_array_equal(one, batch[t])
    with pytest.raises(ValueError, match=r"position must have shape \(3,\) for one problem"):
        tdoa_crlb(anchors[0], position, std[0])
    with pytest.raises(ValueError, match=r"range_std must have shape \(6,\)"):
        tdoa_crlb(anchors[0], position[0], std[0, :4])


#: Agreement of the structured (diagonal plus rank-one, Sherman-Morrison) inverse of the
#: range-difference covariance with the dense inverse, relative to its largest entry:
#: rounding of a matrix with condition number below ~1e3.
STRUCTURED_INVERSE_RTOL = 1e-12


@pytest.mark.parametrize("compiled", [False, True])
def test_structured_inverse_of_the_star_covariance_equals_the_dense_one(compiled):
    """C = diag(s_n^2) + s_0^2 11^T over the used nodes; the solvers and the bound apply
    C^-1 = W - gamma W11^TW (W = diag(s_n^-2)) instead of inverting C."""
    from hexloc.bounds import range_difference_weights
    from hexloc.solvers._core import prepare

    rng = np.random.default_rng(11)
    n_trials, n_nodes = 200, 12
    anchors, position, std = random_geometry(rng, n_trials, n_nodes)
    mask = rng.random((n_trials, n_nodes)) < 0.7
    mask[:, 0] = True
    if compiled:  # the solvers' compiled prologue
        p = prepare(anchors, np.zeros((n_trials, n_nodes - 1)), range_std=std, x0=position,
                    mask=mask, compiled=True)  # fmt: skip
        w, gamma = p.weights, p.gamma
    else:
        w, gamma = range_difference_weights(std, mask)
    for t in range(n_trials):
        used = np.flatnonzero(mask[t, 1:])
        s2 = std[t, 1:][used] ** 2
        dense = np.linalg.inv(np.diag(s2) + std[t, 0] ** 2)
        wt = w[t, used]
        structured = np.diag(wt) - gamma[t] * np.outer(wt, wt)
        scale = np.max(np.abs(dense))
        np.testing.assert_allclose(structured, dense, rtol=0, atol=STRUCTURED_INVERSE_RTOL * scale)
        assert np.all(w[t][~mask[t, 1:]] == 0.0)  # masked nodes carry no weight
