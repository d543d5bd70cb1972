"""The batched linear algebra that the bound (:mod:`hexloc.bounds`) and the solvers
share: the star covariance's weights (Sherman-Morrison), weighted Gram matrices, SPD
solves, the identifiability test and the checks of the bound's inputs."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "RCOND_MIN",
    "identifiable",
    "range_difference_weights",
    "sanitize_nodes",
    "spd_solve",
    "weighted_gram",
]

#: Smallest accepted eigenvalue of the Jacobi-normalised (unit-diagonal) Fisher information.
#: A rank-deficient geometry (duplicate or collinear nodes, too few nodes) gives values at
#: the rounding level (~1e-16); the flattest legitimate geometry of the paper (nodes at 0-5 m,
#: no altimeter) stays above ~1e-4. The threshold sits between the two.
RCOND_MIN = 1e-10


def _as_batch(name: str, value: ArrayLike, shape: tuple[int, ...]) -> NDArray[np.float64]:
    arr = np.asarray(value, dtype=float)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    return arr


def _add_trial_axis(
    name: str, value: ArrayLike | None, shape: tuple[int, ...]
) -> np.ndarray | None:
    """One problem's input, checked against its unbatched ``shape``, with a trial axis of
    length 1 in front (``None`` stays ``None``).

    Raises
    ------
    ValueError
        If ``value`` does not have ``shape``.
    """
    if value is None:
        return None
    arr = np.asarray(value)
    if arr.shape != shape:
        raise ValueError(
            f"{name} must have shape {shape} for one problem (anchors of shape (N, 3)), "
            f"got {arr.shape}"
        )
    return arr[None]


def _as_mask(mask: ArrayLike | None, shape: tuple[int, int]) -> NDArray[np.bool_]:
    if mask is None:
        return np.ones(shape, dtype=bool)
    m = np.asarray(mask)
    if m.shape != shape:
        raise ValueError(f"mask must have shape {shape}, got {m.shape}")
    if m.dtype != bool:
        raise ValueError(f"mask must be boolean, got dtype {m.dtype}")
    return m


def _as_altitude_std(altitude_std: ArrayLike, n_trials: int) -> NDArray[np.float64]:
    s = np.asarray(altitude_std, dtype=float)
    if s.ndim == 0:
        # One std for every trial is a caller's setting, not a trial's bad data: refuse it
        # rather than flag every trial (per-trial arrays still flag their bad entries).
        if not (math.isfinite(float(s)) and float(s) > 0):
            raise ValueError(f"altitude_std = {float(s):g} m must be finite and > 0")
        return np.full(n_trials, float(s))
    if s.shape != (n_trials,):
        raise ValueError(f"altitude_std must be a float or have shape ({n_trials},), got {s.shape}")
    return s


def sanitize_nodes(
    anchors: NDArray[np.float64], range_std: NDArray[np.float64], mask: NDArray[np.bool_]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Replace masked entries by harmless values and flag trials with unusable used entries.

    Masked anchors become copies of the reference node, so their range differences and
    Jacobian rows are exactly zero; masked stds become 1 (their weight is zeroed anyway).

    Parameters
    ----------
    anchors : ndarray, [T, N, 3]
        [m]
    range_std : ndarray, [T, N]
        [m]
    mask : ndarray of bool, [T, N]

    Returns
    -------
    anchors : ndarray, [T, N, 3]
        Finite everywhere (non-finite used entries of invalid trials are set to 0). [m]
    range_std : ndarray, [T, N]
        Finite and positive everywhere. [m]
    valid : ndarray of bool, [T]
        Reference used, and every used anchor and std finite (std > 0).
    """
    valid = mask[:, 0].copy()
    valid &= np.all(np.isfinite(anchors) | ~mask[:, :, None], axis=(1, 2))
    valid &= np.all((np.isfinite(range_std) & (range_std > 0)) | ~mask, axis=1)
    clean = np.where(mask[:, :, None], anchors, anchors[:, :1])
    clean = np.where(np.isfinite(clean), clean, 0.0)
    std = np.where(mask & np.isfinite(range_std) & (range_std > 0), range_std, 1.0)
    return clean, std, valid


def range_difference_weights(
    range_std: NDArray[np.float64], mask: NDArray[np.bool_]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    r"""Sherman-Morrison factors of the inverse range-difference covariance.

    Parameters
    ----------
    range_std : ndarray, [T, N]
        Per-node range-error std, finite and positive where ``mask``. [m]
    mask : ndarray of bool, [T, N]
        Used nodes; node 0 is the reference.

    Returns
    -------
    weights : ndarray, [T, N-1]
        :math:`s_n^{-2}` for used nodes, 0 for masked ones. [m^-2]
    gamma : ndarray, [T]
        :math:`s_0^2 / (1 + s_0^2 \sum_n s_n^{-2})`, so that
        :math:`C^{-1} = W - \gamma\, W\mathbf{1}\mathbf{1}^T W`. [m^2]
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        w = np.where(mask[:, 1:], 1.0 / range_std[:, 1:] ** 2, 0.0)
        s0sq = range_std[:, 0] ** 2
        gamma = s0sq / (1.0 + s0sq * w.sum(axis=-1))
    return w, gamma


def weighted_gram(
    a: NDArray[np.float64],
    b: NDArray[np.float64],
    weights: NDArray[np.float64],
    gamma: NDArray[np.float64],
) -> NDArray[np.float64]:
    r""":math:`A^T C^{-1} B` per trial, with :math:`C^{-1}` in Sherman-Morrison form.

    Parameters
    ----------
    a : ndarray, [T, N-1, p]
    b : ndarray, [T, N-1, q]
    weights, gamma : ndarray, [T, N-1] and [T]
        From :func:`range_difference_weights`.

    Returns
    -------
    ndarray, [T, p, q]
    """
    wa = weights[..., None] * a
    swa = wa.sum(axis=1)
    swb = (weights[..., None] * b).sum(axis=1)
    return (
        np.einsum("tnp,tnq->tpq", wa, b) - gamma[:, None, None] * swa[:, :, None] * swb[:, None, :]
    )


def spd_solve(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Solve small symmetric positive-definite systems, batched, without ever raising.

    Jacobi scaling followed by a Cholesky factorisation written out over the (small) matrix
    dimension, vectorised over the trial axis. Trials whose matrix is not finite or not
    numerically positive definite get NaN.

    Parameters
    ----------
    a : ndarray, [T, k, k]
    b : ndarray, [T, k, m]

    Returns
    -------
    ndarray, [T, k, m]
    """
    k = a.shape[-1]
    diag = np.diagonal(a, axis1=-2, axis2=-1)
    ok = np.all(np.isfinite(a), axis=(-2, -1)) & np.all(np.isfinite(b), axis=(-2, -1))
    ok &= np.all(diag > 0, axis=-1)
    scale = 1.0 / np.sqrt(np.where(ok[:, None], diag, 1.0))
    a_s = np.where(ok[:, None, None], a, np.eye(k)) * scale[:, :, None] * scale[:, None, :]
    b_s = np.where(ok[:, None, None], b, 0.0) * scale[:, :, None]
    low = np.zeros_like(a_s)
    for j in range(k):
        piv = a_s[:, j, j] - np.sum(low[:, j, :j] ** 2, axis=-1)
        ok &= piv > 0
        ljj = np.sqrt(np.where(piv > 0, piv, 1.0))
        low[:, j, j] = ljj
        for i in range(j + 1, k):
            low[:, i, j] = (a_s[:, i, j] - np.sum(low[:, i, :j] * low[:, j, :j], axis=-1)) / ljj
    y = np.empty_like(b_s)
    for i in range(k):
        y[:, i] = (b_s[:, i] - np.einsum("tj,tjm->tm", low[:, i, :i], y[:, :i])) / low[
            :, i, i, None
        ]
    x = np.empty_like(b_s)
    for i in reversed(range(k)):
        acc = np.einsum("tj,tjm->tm", low[:, i + 1 :, i], x[:, i + 1 :])
        x[:, i] = (y[:, i] - acc) / low[:, i, i, None]
    x *= scale[:, :, None]
    x[~ok] = np.nan
    return x


def identifiable(fim: NDArray[np.float64], rcond_min: float = RCOND_MIN) -> NDArray[np.bool_]:
    r"""Whether each trial's Fisher information is numerically full rank.

    The matrix is normalised to unit diagonal, :math:`\tilde J = S J S` with
    :math:`S = \operatorname{diag}(J_{ii}^{-1/2})`, which makes the test independent of units
    and of the relative size of the TDoA and altimeter terms. Its smallest eigenvalue is
    estimated in closed form by :math:`\lambda = 1/\operatorname{tr}(\tilde J^{-1}) =
    \det\tilde J / \sum_i \operatorname{cof}_{ii}\tilde J`; since
    :math:`\lambda_{max}(\tilde J^{-1}) \le \operatorname{tr}(\tilde J^{-1}) \le
    3\lambda_{max}(\tilde J^{-1})`, :math:`\lambda_{min}/3 \le \lambda \le \lambda_{min}`.
    The trial is identifiable when
    :math:`\lambda \ge` ``rcond_min``.

    Parameters
    ----------
    fim : ndarray, [T, 3, 3]
        Fisher information (or Gauss-Newton normal matrix). [m^-2]
    rcond_min : float
        Threshold on the normalised smallest-eigenvalue estimate, default :data:`RCOND_MIN`.

    Returns
    -------
    ndarray of bool, [T]
    """
    diag = np.diagonal(fim, axis1=-2, axis2=-1)
    ok = np.all(np.isfinite(fim), axis=(-2, -1)) & np.all(diag > 0, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = 1.0 / np.sqrt(np.where(ok[:, None], diag, 1.0))
        a12 = fim[:, 0, 1] * s[:, 0] * s[:, 1]
        a13 = fim[:, 0, 2] * s[:, 0] * s[:, 2]
        a23 = fim[:, 1, 2] * s[:, 1] * s[:, 2]
        det = 1.0 + 2.0 * a12 * a13 * a23 - a12**2 - a13**2 - a23**2
        cof = 3.0 - a12**2 - a13**2 - a23**2
        lam = det / cof
    return ok & np.isfinite(lam) & (lam >= rcond_min)
