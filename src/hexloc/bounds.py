r"""Cramér-Rao lower bound of TDoA positioning with an altimeter prior.

The measurements are range differences :math:`d_n = r_n - r_0`, :math:`n = 1..N-1`, with
node 0 the reference and each node's range error independent with std :math:`s_n`. Their
covariance is correlated through the reference:

.. math:: C = \operatorname{diag}(s_1^2, \dots, s_{N-1}^2) + s_0^2\,\mathbf{1}\mathbf{1}^T

so that, with :math:`D = \operatorname{diag}(s_n^2)` and the Sherman-Morrison formula,

.. math:: C^{-1} = D^{-1} - \gamma\, D^{-1}\mathbf{1}\mathbf{1}^T D^{-1}, \qquad
          \gamma = \frac{s_0^2}{1 + s_0^2 \sum_n s_n^{-2}}

which costs :math:`O(N)` per trial instead of a Cholesky factorisation. Masked (unused)
nodes get weight :math:`s_n^{-2} = 0` and zero rows in every residual and Jacobian; this is
exactly the trial's own covariance with the padded rows and columns replaced by the
identity, so a padded batch gives the same numbers as each trial on its own.

The helpers in this module (weights, weighted Gram matrices, batched SPD solves and the
identifiability test) are shared with :mod:`hexloc.solvers`; this module imports nothing
from the solvers, so node selection may use the bound without depending on them.

References
----------
.. [1] S. M. Kay, *Fundamentals of Statistical Signal Processing, Vol. I: Estimation
   Theory*, Prentice Hall, 1993, Sec. 3.9 (vector parameter CRLB) and Eq. (3.31).
.. [2] Y. T. Chan and K. C. Ho, "A simple and efficient estimator for hyperbolic location",
   IEEE Trans. Signal Processing, 42(8), 1905-1915, 1994, Eq. (7) (TDoA covariance).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hexloc._fisher import (
    RCOND_MIN,
    _add_trial_axis,
    _as_altitude_std,
    _as_batch,
    _as_mask,
    identifiable,
    range_difference_weights,
    sanitize_nodes,
    spd_solve,
    weighted_gram,
)

__all__ = [
    "RCOND_MIN",
    "fisher_information",
    "tdoa_crlb",
    "tdoa_crlb_3d",
    "tdoa_crlb_pairs",
    "tdoa_crlb_trace",
    "warm_up",
]


def fisher_information(
    anchors: NDArray[np.float64],
    position: NDArray[np.float64],
    weights: NDArray[np.float64],
    gamma: NDArray[np.float64],
    altitude_weight: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    r"""TDoA Fisher information on sanitised inputs (masked anchors equal to the reference).

    .. math:: J = H^T C^{-1} H + \mathbf{e}_z\mathbf{e}_z^T \sigma_h^{-2}, \qquad
              H_n = (\mathbf{u}_n - \mathbf{u}_0)^T, \quad
              \mathbf{u}_n = (\mathbf{x} - \mathbf{a}_n)/\lVert \mathbf{x} - \mathbf{a}_n \rVert

    Parameters
    ----------
    anchors : ndarray, [T, N, 3]
        Node positions, masked nodes replaced by the reference node. [m]
    position : ndarray, [T, 3]
        Where the information is evaluated. [m]
    weights, gamma : ndarray, [T, N-1] and [T]
        From :func:`range_difference_weights`.
    altitude_weight : ndarray, [T], optional
        :math:`\sigma_h^{-2}`. [m^-2]

    Returns
    -------
    ndarray, [T, 3, 3]
        [m^-2]
    """
    diff = position[:, None, :] - anchors
    with np.errstate(divide="ignore", invalid="ignore"):
        u = diff / np.linalg.norm(diff, axis=-1, keepdims=True)
    h = u[:, 1:] - u[:, :1]
    fim = weighted_gram(h, h, weights, gamma)
    if altitude_weight is not None:
        fim[:, 2, 2] += altitude_weight
    return fim


def tdoa_crlb(
    anchors: ArrayLike,
    position: ArrayLike,
    range_std: ArrayLike,
    *,
    altitude_std: float | ArrayLike | None = None,
    mask: ArrayLike | None = None,
) -> NDArray[np.float64]:
    r"""Position CRLB of TDoA localisation with an optional altimeter prior.

    .. math:: \operatorname{CRLB}(\mathbf{x}) = J^{-1}, \qquad
              J = H^T C^{-1} H + \frac{\mathbf{e}_z \mathbf{e}_z^T}{\sigma_h^2}

    with :math:`H` the rows :math:`(\mathbf{u}_n - \mathbf{u}_0)^T` of unit vectors from the
    nodes to the position and :math:`C = \operatorname{diag}(s_1^2..s_{N-1}^2) + s_0^2
    \mathbf{1}\mathbf{1}^T` the range-difference covariance (Eq. (3.31) in [1]_; the
    covariance is Eq. (7) in [2]_). The altimeter reading is a Gaussian prior on the height, so
    strictly this is the Bayesian information of a flat-prior-in-x, y problem; it is the bound
    every solver in :mod:`hexloc.solvers` is measured against.

    One problem needs no trial axis: with ``anchors`` of shape [N, 3] the other arguments
    drop theirs too (``position`` [3], ``range_std`` [N], ``altitude_std`` a float,
    ``mask`` [N]) and so does the result ([3, 3]).

    Parameters
    ----------
    anchors : array_like, [T, N, 3] or [N, 3]
        Node positions; node 0 is the reference (must be used). [m]
    position : array_like, [T, 3] or [3]
        True UAV position. [m]
    range_std : array_like, [T, N] or [N]
        Each node's own, independent range-error std. [m]
    altitude_std : float or array_like [T], optional
        Altimeter std :math:`\sigma_h`; ``None`` for no altimeter. [m]
    mask : array_like of bool, [T, N] or [N], optional
        Used nodes (``None``: all). Masked entries may hold anything, NaN included.

    Returns
    -------
    ndarray, [T, 3, 3] or [3, 3]
        Covariance bound. [m^2] Trials whose information matrix is not numerically full rank
        (too few nodes, duplicate or collinear nodes, non-finite or non-positive inputs in
        used entries, a masked reference, the position on a node) are NaN.

    Raises
    ------
    ValueError
        If an argument has the wrong shape.

    References
    ----------
    .. [1] S. M. Kay, *Fundamentals of Statistical Signal Processing, Vol. I*, 1993.
    .. [2] Y. T. Chan and K. C. Ho, IEEE Trans. Signal Processing, 42(8), 1994.
    """
    anchors = np.asarray(anchors, dtype=float)
    if anchors.ndim == 2 and anchors.shape[-1] == 3:  # one problem, no trial axis
        n = anchors.shape[0]
        alt = None if altitude_std is None or np.ndim(altitude_std) == 0 else altitude_std
        return tdoa_crlb(
            anchors[None],
            _add_trial_axis("position", position, (3,)),
            _add_trial_axis("range_std", range_std, (n,)),
            altitude_std=altitude_std if alt is None else _add_trial_axis("altitude_std", alt, ()),
            mask=_add_trial_axis("mask", mask, (n,)),
        )[0]
    if anchors.ndim != 3 or anchors.shape[-1] != 3 or anchors.shape[1] < 2:
        raise ValueError(
            f"anchors must have shape (T, N, 3) or, for one problem, (N, 3), with N >= 2; "
            f"got {anchors.shape}"
        )
    n_trials, n_nodes, _ = anchors.shape
    position = _as_batch("position", position, (n_trials, 3))
    range_std = _as_batch("range_std", range_std, (n_trials, n_nodes))
    mask = _as_mask(mask, (n_trials, n_nodes))

    clean_anchors, clean_std, valid = sanitize_nodes(anchors, range_std, mask)
    valid &= np.all(np.isfinite(position), axis=1)
    clean_pos = np.where(valid[:, None], position, 1.0)
    altitude_weight = None
    if altitude_std is not None:
        sh = _as_altitude_std(altitude_std, n_trials)
        valid &= np.isfinite(sh) & (sh > 0)
        altitude_weight = 1.0 / np.where(valid, sh, 1.0) ** 2
    # Fewer equations (range differences, the altimeter) than the 3 unknowns: singular,
    # whatever the rounding makes of the normalised determinant of a rank-1 matrix.
    valid &= mask.sum(axis=1) - 1 + (altitude_std is not None) >= 3
    weights, gamma = range_difference_weights(clean_std, mask)
    fim = fisher_information(clean_anchors, clean_pos, weights, gamma, altitude_weight)
    valid &= identifiable(fim)
    eye = np.broadcast_to(np.eye(3), fim.shape).copy()
    crlb = spd_solve(np.where(valid[:, None, None], fim, np.eye(3)), eye)
    crlb[~valid] = np.nan
    return 0.5 * (crlb + np.swapaxes(crlb, -1, -2))


def tdoa_crlb_pairs(
    anchors: ArrayLike,
    pairs: ArrayLike,
    position: ArrayLike,
    *,
    range_std: ArrayLike | None = None,
    pair_std: ArrayLike | None = None,
    altitude_std: float | ArrayLike | None = None,
    mask: ArrayLike | None = None,
) -> NDArray[np.float64]:
    r"""Position CRLB from range differences between arbitrary anchor pairs.

    .. math:: \operatorname{CRLB} = \big(G^T C^+ G + \mathbf{e}_z\mathbf{e}_z^T/\sigma_h^2\big)^{-1}

    with :math:`G` the rows :math:`(\mathbf{u}_{j_k} - \mathbf{u}_{i_k})^T` and :math:`C`
    either :math:`B\operatorname{diag}(s^2)B^T` (independent per-anchor errors, singular for a
    redundant pair set, hence the pseudo-inverse) or :math:`\operatorname{diag}(s_k^2)`
    (independent per-row errors).

    Parameters
    ----------
    anchors : array_like, [T, M, 3]
        Anchor positions. [m]
    pairs : array_like of int, [T, K, 2] or [K, 2]
        ``(i, j)`` per row: ``d = |p - a_j| - |p - a_i|``.
    position : array_like, [T, 3]
        True position. [m]
    range_std : array_like, [T, M], optional
        Per-anchor range-error std. [m]
    pair_std : array_like, [T, K], optional
        Per-row error std (the default: all 1 m). [m]
    altitude_std : float or array_like [T], optional
        Altimeter std. [m]
    mask : array_like of bool, [T, K], optional
        Used rows.

    Returns
    -------
    ndarray, [T, 3, 3]
        Covariance bound [m^2]; NaN where the information is not numerically full rank.
    """
    from hexloc._pairs import _batch, _inputs, _model

    anchors = np.asarray(anchors, dtype=float)
    if anchors.ndim == 2:
        one = tdoa_crlb_pairs(
            anchors[None],
            np.asarray(pairs)[None] if np.ndim(pairs) == 2 else pairs,
            np.asarray(position, dtype=float)[None],
            range_std=None if range_std is None else np.asarray(range_std, dtype=float)[None],
            pair_std=None if pair_std is None else np.asarray(pair_std, dtype=float)[None],
            altitude_std=altitude_std,
            mask=None if mask is None else np.asarray(mask, dtype=bool)[None],
        )
        return one[0]
    if range_std is not None and pair_std is not None:
        raise ValueError("give range_std (per-anchor errors) or pair_std (per-row), not both")
    anchors, pi, pj, _, used = _inputs(anchors, pairs, np.zeros(np.shape(pairs)[-2]), mask)
    t_n, m_n, _ = anchors.shape
    k_n = pi.shape[1]
    position = _as_batch("position", position, (t_n, 3))
    _, g = _model(anchors, pi, pj, position)
    used = used & np.all(np.isfinite(g), axis=-1)
    g = np.where(used[..., None], g, 0.0)
    if range_std is not None:
        s2 = _batch("range_std", range_std, (t_n, m_n)) ** 2
        rows = np.arange(t_n)[:, None]
        kk = np.arange(k_n)[None, :]
        b = np.zeros((t_n, k_n, m_n))
        b[rows, kk, pj] += used
        b[rows, kk, pi] -= used
        cov = (b * s2[:, None, :]) @ np.swapaxes(b, 1, 2)
        fim = np.swapaxes(g, 1, 2) @ np.linalg.pinv(cov, hermitian=True) @ g
    else:
        std = np.ones((t_n, k_n)) if pair_std is None else _batch("pair_std", pair_std, (t_n, k_n))
        w = np.where(used, 1.0 / np.where(used, std, 1.0) ** 2, 0.0)
        fim = np.einsum("tk,tki,tkj->tij", w, g, g)
    if altitude_std is not None:
        sh = _as_altitude_std(altitude_std, t_n)
        fim[:, 2, 2] += np.where(np.isfinite(sh) & (sh > 0), 1.0 / sh**2, 0.0)
    valid = identifiable(fim) & np.all(np.isfinite(position), axis=1)
    crlb = np.full((t_n, 3, 3), np.nan)
    if valid.any():
        crlb[valid] = np.linalg.inv(fim[valid])
    return 0.5 * (crlb + np.swapaxes(crlb, -1, -2))


def tdoa_crlb_3d(
    anchors: ArrayLike,
    position: ArrayLike,
    range_std: ArrayLike,
    masks: ArrayLike,
    *,
    altitude_std: float | ArrayLike | None = None,
    backend: str = "numba",
) -> NDArray[np.float64]:
    r"""Root of the trace of :func:`tdoa_crlb` (the 3-D position error bound) for several
    node selections of the same trials at once. [m]

    :math:`\sqrt{\operatorname{tr}\operatorname{CRLB}}`, NaN where :func:`tdoa_crlb` is
    NaN. The compiled path (default) loops over the used nodes of every trial and mask; it
    agrees with ``backend="numpy"`` (:func:`tdoa_crlb` per mask) to rounding, about 1e-15
    relative (tested).

    Parameters
    ----------
    anchors : array_like, [T, N, 3]
        Node positions; node 0 is the reference (must be used). [m]
    position : array_like, [T, 3]
        True UAV position. [m]
    range_std : array_like, [T, N]
        Each node's own range-error std. [m]
    masks : array_like of bool, [S, T, N]
        S selections of used nodes.
    altitude_std : float or array_like [T], optional
        Altimeter std; ``None`` for no altimeter. [m]
    backend : {"numba", "numpy"}

    Returns
    -------
    ndarray, [S, T]
        [m]
    """
    anchors = np.asarray(anchors, dtype=float)
    if anchors.ndim != 3 or anchors.shape[-1] != 3 or anchors.shape[1] < 2:
        raise ValueError(f"anchors must have shape (T, N, 3) with N >= 2, got {anchors.shape}")
    n_trials, n_nodes, _ = anchors.shape
    masks = np.asarray(masks)
    if masks.ndim != 3 or masks.shape[1:] != (n_trials, n_nodes):
        raise ValueError(f"masks must have shape (S, {n_trials}, {n_nodes}), got {masks.shape}")
    if masks.dtype != bool:
        raise ValueError(f"masks must be boolean, got {masks.dtype}")
    if backend == "numpy":
        out = np.empty(masks.shape[:2])
        for i, m in enumerate(masks):
            crlb = tdoa_crlb(anchors, position, range_std, altitude_std=altitude_std, mask=m)
            with np.errstate(invalid="ignore"):
                out[i] = np.sqrt(np.trace(crlb, axis1=1, axis2=2))
        return out
    if backend != "numba":
        raise ValueError(f"backend must be 'numba' or 'numpy' (got {backend!r})")
    from hexloc._bounds_jit import crlb_3d_kernel

    position = _as_batch("position", position, (n_trials, 3))
    range_std = _as_batch("range_std", range_std, (n_trials, n_nodes))
    has_alt = altitude_std is not None
    if has_alt:
        sh = _as_altitude_std(altitude_std, n_trials)
        with np.errstate(divide="ignore", invalid="ignore"):
            alt_w = np.where(np.isfinite(sh) & (sh > 0), 1.0 / sh**2, np.nan)
    else:
        alt_w = np.zeros(n_trials)
    return crlb_3d_kernel(
        np.ascontiguousarray(anchors),
        np.ascontiguousarray(position),
        np.ascontiguousarray(range_std),
        np.ascontiguousarray(masks),
        has_alt,
        alt_w,
        RCOND_MIN,
    )


def warm_up() -> None:
    """Compile (or load from numba's on-disk cache) the compiled bound in this process, so
    that workers forked from it start with it ready."""
    a = np.array([[[0.0, 0, 0], [60, 0, 2], [30, 52, 1], [-30, 52, 3], [0, -60, 1]]])
    # With or without the altimeter the kernel has the same argument types: one version.
    tdoa_crlb_3d(
        a, np.array([[10.0, 10, 20]]), np.ones((1, 5)), np.ones((1, 1, 5), bool), altitude_std=1.0
    )


# ----------------------------------------------------------------------------------------
# The trace of the 3x3 bound from running sums (what greedy node selection needs)
# ----------------------------------------------------------------------------------------


_SYM = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))  # unique entries of a 3x3
_SYM_P = np.array([p for p, _ in _SYM])
_SYM_Q = np.array([q for _, q in _SYM])
# Below this many elements per entry, one indexed product over the 6 entries costs less
# than 6 separate ones (call overhead); above, the separate ones (no gathered copies). The
# arithmetic is the same either way.
_SMALL = 4096


def _trace_inv_sym(j: NDArray[np.float64], prior_z: float) -> NDArray[np.float64]:
    """Trace of the inverse of symmetric 3x3 matrices given as their 6 unique entries.

    ``j`` is ``[6, ...]`` in the order of ``_SYM``; ``prior_z`` is added to entry (2, 2).
    Singular (or numerically singular) matrices give inf.
    """
    a, b, c = j[0], j[1], j[2] + prior_z
    d, e, f = j[3], j[4], j[5]
    m_a = b * c - f * f
    minors = m_a + (a * c - e * e) + (a * b - d * d)
    det = a * m_a - d * (d * c - f * e) + e * (d * f - b * e)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(det > 1e-12 * np.abs(a * b * c), minors / det, np.inf)


def _schur_sym(s0: NDArray, s1: NDArray, s2: NDArray) -> NDArray[np.float64]:
    """TDoA information (6 unique entries) from the sums of w [...], w u [3, ...] and
    w u u^T [6, ...] over the selected nodes: the common range offset eliminated."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / s0
    if inv.size <= _SMALL:  # the 6 entries in one indexed product (fewer calls)
        return s2 - s1[_SYM_P] * s1[_SYM_Q] * inv
    return np.stack([s2[k] - s1[p] * s1[q] * inv for k, (p, q) in enumerate(_SYM)])


def _sym_products(u: NDArray[np.float64]) -> NDArray[np.float64]:
    """The 6 unique entries of u u^T, ``[6, ...]`` from ``u`` ``[3, ...]``."""
    if u[0].size <= _SMALL:
        return u[_SYM_P] * u[_SYM_Q]
    return np.stack([u[p] * u[q] for p, q in _SYM])


def tdoa_crlb_trace(
    positions: ArrayLike,
    x: ArrayLike,
    range_std: ArrayLike,
    mask: ArrayLike,
    *,
    altitude_std: float | None = None,
) -> NDArray[np.float64]:
    r"""Trace of the TDoA position CRLB of the selected nodes, evaluated at ``x``. [m^2]

    For independent per-node range errors :math:`s_n`, the Fisher information of range
    differences to any reference equals that of the ranges with an unknown common offset,
    with the offset eliminated (Schur complement):

    .. math::
        J = \sum_n w_n \mathbf u_n \mathbf u_n^T
            - \frac{(\sum_n w_n \mathbf u_n)(\sum_n w_n \mathbf u_n)^T}{\sum_n w_n}
            + \frac{\mathbf e_z \mathbf e_z^T}{\sigma_h^2}, \qquad w_n = s_n^{-2}

    which is :math:`H^T C^{-1} H + \mathbf e_z\mathbf e_z^T/\sigma_h^2` of :func:`tdoa_crlb`
    ([1]_, Sec. 3.9), with sums a node can be added to in :math:`O(1)` (what a greedy
    selector needs). The ``crlb_greedy`` selector uses this at the GPS guess;
    :func:`tdoa_crlb` gives the same matrix (tested).

    Parameters
    ----------
    positions : array_like, [T, C, 3]
        [m]
    x : array_like, [T, 3]
        Evaluation point. [m]
    range_std : array_like, [T, C]
        [m]
    mask : array_like of bool, [T, C]
    altitude_std : float, optional
        [m]; ``None``: no altimeter.

    Returns
    -------
    ndarray, [T]
        :math:`\operatorname{tr} J^{-1}`; inf where :math:`J` is singular. [m^2]
    """
    pos = np.asarray(positions, dtype=float)
    x = np.asarray(x, dtype=float)
    diff = x[:, None, :] - pos
    u = np.moveaxis(diff / np.linalg.norm(diff, axis=-1, keepdims=True), -1, 0)  # [3, T, C]
    w = np.where(np.asarray(mask, dtype=bool), 1.0 / np.asarray(range_std, dtype=float) ** 2, 0)
    j = _schur_sym(w.sum(axis=-1), (w * u).sum(axis=-1), (w * _sym_products(u)).sum(axis=-1))
    return _trace_inv_sym(j, 0.0 if altitude_std is None else 1.0 / altitude_std**2)
