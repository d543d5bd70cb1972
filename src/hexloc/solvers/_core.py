r"""Shared machinery of the TDoA solvers: validated problem, residuals, Jacobian, cost.

Every solver minimises (or, for the closed forms, approximates the minimiser of) the same
weighted least-squares cost

.. math:: f(\mathbf{x}) = \mathbf{e}^T C^{-1} \mathbf{e}
          + \frac{(z - h_{meas})^2}{\sigma_h^2}, \qquad
          e_n = \lVert\mathbf{x} - \mathbf{a}_n\rVert - \lVert\mathbf{x} - \mathbf{a}_0\rVert
          - \hat d_n

(the altimeter term only when an altimeter reading is given), which is twice the negative
Gaussian log-likelihood up to a constant, so its minimiser is the ML estimate and its value at
the truth is :math:`\chi^2`-distributed. :math:`C^{-1}` is applied in the Sherman-Morrison
form of :mod:`hexloc.bounds` (:math:`O(N)` per trial).

Internally each trial is shifted so that its reference node is the origin (the altimeter
reading shifted with it). That makes every solver exactly translation invariant and keeps the
numbers small. Masked nodes are replaced by copies of the reference node, so their residuals
and Jacobian rows are exactly zero, and get weight 0.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hexloc.bounds import (
    RCOND_MIN,
    _as_altitude_std,
    _as_batch,
    _as_mask,
    range_difference_weights,
    sanitize_nodes,
)
from hexloc.solvers._registry import RawResult
from hexloc.solvers._triangular import back_substitute3

__all__ = [
    "BACKENDS",
    "PACKED",
    "RUNAWAY_FACTOR",
    "Evaluation",
    "TdoaProblem",
    "check_backend",
    "compiled_arrays",
    "cost_change",
    "evaluate",
    "merge",
    "prepare",
    "run_kernel",
    "solve3",
    "unpack",
]


@dataclass(frozen=True)
class TdoaProblem:
    """A validated, sanitised batch of TDoA problems in reference-centred coordinates.

    Attributes
    ----------
    anchors : ndarray, [T, N, 3]
        Node positions minus the reference node's; masked nodes equal the reference (0). [m]
    range_diff : ndarray, [T, N-1]
        Measured :math:`r_n - r_0`, 0 where masked. [m]
    weights : ndarray, [T, N-1]
        :math:`s_n^{-2}`, 0 where masked. [m^-2]
    gamma : ndarray, [T]
        Sherman-Morrison coefficient of the reference's variance. [m^2]
    x0 : ndarray, [T, 3]
        Initial guess, reference-centred. [m]
    altitude : ndarray or None, [T]
        Altimeter reading minus the reference node's height. [m]
    altitude_weight : ndarray or None, [T]
        :math:`\\sigma_h^{-2}`. [m^-2]
    origin : ndarray, [T, 3]
        Reference node position (add it back to get world coordinates). [m]
    mask : ndarray of bool, [T, N]
        Used nodes.
    valid : ndarray of bool, [T]
        Trials with enough usable, finite inputs; the others are never solved.
    ref_weight : ndarray, [T]
        :math:`s_0^{-2}`, the reference node's own weight (the pseudo-range form of the
        robust solvers weights every node, the reference included). [m^-2]
    """

    anchors: NDArray[np.float64]
    range_diff: NDArray[np.float64]
    weights: NDArray[np.float64]
    gamma: NDArray[np.float64]
    x0: NDArray[np.float64]
    altitude: NDArray[np.float64] | None
    altitude_weight: NDArray[np.float64] | None
    origin: NDArray[np.float64]
    mask: NDArray[np.bool_]
    valid: NDArray[np.bool_]
    ref_weight: NDArray[np.float64] | None = None

    @functools.cached_property
    def components(self) -> NDArray[np.float64]:
        """Anchor coordinates as one contiguous [3, N, T] array. [m]"""
        return np.ascontiguousarray(self.anchors.transpose(2, 1, 0))

    @functools.cached_property
    def weights_t(self) -> NDArray[np.float64]:
        """``weights`` transposed to [N-1, T], contiguous. [m^-2]"""
        return np.ascontiguousarray(self.weights.T)

    @functools.cached_property
    def range_diff_t(self) -> NDArray[np.float64]:
        """``range_diff`` transposed to [N-1, T], contiguous. [m]"""
        return np.ascontiguousarray(self.range_diff.T)

    @property
    def n_trials(self) -> int:
        return self.anchors.shape[0]

    @property
    def has_altitude(self) -> bool:
        return self.altitude is not None


def prepare(
    anchors: ArrayLike,
    range_diff: ArrayLike,
    *,
    range_std: ArrayLike,
    x0: ArrayLike,
    altitude: ArrayLike | None = None,
    altitude_std: float | ArrayLike | None = None,
    mask: ArrayLike | None = None,
    compiled: bool = False,
) -> TdoaProblem:
    """Validate shapes (raising) and per-trial usability (flagging), sanitise, centre.

    A trial is flagged invalid, never raised on, when its reference is masked, a used entry
    of ``anchors``, ``range_diff``, ``range_std`` (also non-positive), ``x0``, ``altitude`` or
    ``altitude_std`` (also non-positive) is not finite, or it uses fewer than 4 nodes without
    an altimeter or fewer than 3 with one.

    ``compiled=True`` does everything after the shape checks in one compiled pass
    (:func:`hexloc.solvers._kernels.prepare_kernel`, the same numbers to the last bit);
    the default is the vectorised numpy reference.

    Raises
    ------
    ValueError
        On a wrong shape or dtype, or an altimeter reading without its std (or vice versa).
    """
    anchors = np.asarray(anchors, dtype=float)
    if anchors.ndim != 3 or anchors.shape[-1] != 3 or anchors.shape[1] < 2:
        raise ValueError(f"anchors must have shape (T, N, 3) with N >= 2, got {anchors.shape}")
    n_trials, n_nodes, _ = anchors.shape
    range_diff = _as_batch("range_diff", range_diff, (n_trials, n_nodes - 1))
    range_std = _as_batch("range_std", range_std, (n_trials, n_nodes))
    x0 = _as_batch("x0", x0, (n_trials, 3))
    mask = _as_mask(mask, (n_trials, n_nodes))
    if (altitude is None) != (altitude_std is None):
        raise ValueError("altitude and altitude_std must be given together")
    h = sh = None
    if altitude is not None:
        h = _as_batch("altitude", altitude, (n_trials,))
        sh = _as_altitude_std(altitude_std, n_trials)
    if compiled:
        from hexloc.solvers._kernels import prepare_kernel

        has_alt = altitude is not None
        zeros = np.zeros(n_trials)
        c = np.ascontiguousarray
        out = prepare_kernel(
            c(anchors),
            c(range_diff),
            c(range_std),
            c(x0),
            c(mask),
            has_alt,
            c(h) if has_alt else zeros,
            c(sh) if has_alt else zeros,
        )
        centred, rd, weights, gamma, ref_weight, x0c, alt, alt_w, origin, valid = out
        if not has_alt:
            alt = alt_w = None
    else:
        centred, rd, weights, gamma, ref_weight, x0c, alt, alt_w, origin, valid = _prepare_numpy(
            anchors, range_diff, range_std, x0, mask, altitude, h, sh
        )
    return TdoaProblem(
        anchors=centred,
        range_diff=rd,
        weights=weights,
        gamma=gamma,
        x0=x0c,
        altitude=alt,
        altitude_weight=alt_w,
        origin=origin,
        mask=mask,
        valid=valid,
        ref_weight=ref_weight,
    )


def _prepare_numpy(anchors, range_diff, range_std, x0, mask, altitude, h, sh):
    """The numpy reference of the compiled ``prepare_kernel`` (same outputs, same order)."""
    clean, std, valid = sanitize_nodes(anchors, range_std, mask)
    valid &= np.all(np.isfinite(range_diff) | ~mask[:, 1:], axis=1)
    valid &= np.all(np.isfinite(x0), axis=1)
    n_used = mask.sum(axis=1)

    origin = clean[:, 0].copy()
    alt = alt_w = None
    if altitude is not None:
        valid &= np.isfinite(h) & np.isfinite(sh) & (sh > 0)
        valid &= n_used >= 3
        alt = np.where(valid, h - origin[:, 2], 0.0)
        alt_w = 1.0 / np.where(valid, sh, 1.0) ** 2
    else:
        valid &= n_used >= 4

    weights, gamma = range_difference_weights(std, mask)
    rd = np.where(mask[:, 1:] & valid[:, None], range_diff, 0.0)
    centred = clean - origin[:, None, :]
    x0c = np.where(valid[:, None], x0 - origin, 1.0)
    ref_weight = 1.0 / std[:, 0] ** 2
    return centred, rd, weights, gamma, ref_weight, x0c, alt, alt_w, origin, valid


#: A solution farther from the reference node than this many times the extent of the
#: problem (anchor spread plus the initial guess's distance) has run away.
RUNAWAY_FACTOR = 100.0

#: Implementations of the compiled solvers: the numba kernel (default) and the numpy
#: reference.
BACKENDS = ("numba", "numpy")


def check_backend(backend: str) -> None:
    """Raise a one-line ValueError unless ``backend`` is one of :data:`BACKENDS`."""
    if backend not in BACKENDS:
        raise ValueError(f"backend = {backend!r} is not one of 'numba', 'numpy'")


def compiled_arrays(p: TdoaProblem) -> tuple:
    """The problem's arrays, contiguous, in the argument order of the compiled kernels:
    anchors, range_diff, weights, gamma, x0, valid, mask, has_altitude, altitude,
    altitude_weight (zeros without the altimeter)."""
    c = np.ascontiguousarray
    zeros = np.zeros(p.n_trials)
    return (
        c(p.anchors),
        c(p.range_diff),
        c(p.weights),
        c(p.gamma),
        c(p.x0),
        c(p.valid),
        c(p.mask),
        p.has_altitude,
        c(p.altitude) if p.has_altitude else zeros,
        c(p.altitude_weight) if p.has_altitude else zeros,
    )


def run_kernel(kernel, p: TdoaProblem, *options: object) -> RawResult:
    """Solve ``p`` with a compiled star solver kernel (``gauss_newton``, ``gd``): its
    arrays (:func:`compiled_arrays`), the solver's ``options`` in the kernel's order, then
    the final checks' :data:`RUNAWAY_FACTOR` and :data:`hexloc.bounds.RCOND_MIN`."""
    pos, conv, its, cost, normal, checked = kernel(
        *compiled_arrays(p), *options, RUNAWAY_FACTOR, RCOND_MIN
    )
    return RawResult(pos, conv, its, cost=cost, normal=normal, checked=checked)


#: Order of the packed symmetric 3x3 entries: xx, xy, xz, yy, yz, zz.
PACKED = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))


@dataclass(frozen=True)
class Evaluation:
    """Cost and its local quadratic model at a batch of points (a subset of trials).

    Attributes
    ----------
    ranges : ndarray, [N, K]
        Trial axis last (so sums over nodes are contiguous row additions):
        :math:`\\lVert \\mathbf{x} - \\mathbf{a}_n \\rVert`. [m]
    residual : ndarray, [N-1, K]
        :math:`\\mathbf{e}`, trial axis last. [m]
    cost : ndarray, [K]
        :math:`f(\\mathbf{x})`. [-]
    grad : ndarray, [K, 3]
        Half gradient :math:`G^T C^{-1}\\mathbf{e} + \\mathbf{e}_z (z-h)/\\sigma_h^2`. [m^-1]
    normal : ndarray, [K, 6]
        Gauss-Newton matrix :math:`G^T C^{-1} G + \\mathbf{e}_z\\mathbf{e}_z^T/\\sigma_h^2`
        (the Fisher information at :math:`\\mathbf{x}`), packed in :data:`PACKED` order.
        [m^-2]
    range_change : ndarray or None, [N, K]
        :math:`r_n(\\mathbf{x}) - r_n(\\mathbf{x} - \\mathbf{s})` computed without
        cancellation when :func:`evaluate` was given the step :math:`\\mathbf{s}`. [m]
    """

    ranges: NDArray[np.float64]
    residual: NDArray[np.float64]
    cost: NDArray[np.float64]
    grad: NDArray[np.float64]
    normal: NDArray[np.float64]
    range_change: NDArray[np.float64] | None = None


def node_sum(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """Sum over the first (node) axis in the order of numpy's pairwise summation.

    For ``n = a.shape[0]`` from 8 to 128: eight accumulators, ``r_g = a[g] + a[g + 8] +
    ...`` over the whole groups of eight, combined as ``((r0 + r1) + (r2 + r3)) + ((r4 +
    r5) + (r6 + r7))``, then the tail added one by one; otherwise one sequential run. The
    result is added to 0. This is the order in which ``numpy.add.reduce`` sums an axis
    that is contiguous in memory (the order the rows' numbers are fixed by), written out, so
    that it does not depend on the layout of ``a`` or on numpy's internals, and the
    compiled kernels can repeat it (:func:`hexloc.solvers._kernels.schedule`).
    """
    n = a.shape[0]
    if n < 8 or n > 128:
        res = np.zeros(a.shape[1:])
        for i in range(n):
            res = res + a[i]
        return res
    r = [a[g] for g in range(8)]
    full = n - n % 8
    for i in range(8, full, 8):
        r = [r[g] + a[i + g] for g in range(8)]
    res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    for i in range(full, n):
        res = res + a[i]
    return 0.0 + res


def node_dot(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """``sum_i a[i] * b[i]`` over the first (node) axis in two lanes.

    Lane 0 adds the even positions, lane 1 the odd ones; within each whole group of eight
    the positions are taken as 6, 4, 2, 0 (7, 5, 3, 1), the rest ascending; each product
    is rounded before it is added (no fused multiply-add); the result is ``0 + (lane 0 +
    lane 1)``. This is the order of numpy's ``einsum`` dot-product loop on x86-64 builds
    for an axis contiguous in memory (the order the rows' numbers are fixed by), written out.
    """
    n = a.shape[0]
    full = n - n % 8
    lanes = []
    for lane in range(2):
        acc = np.zeros(a.shape[1:])
        for g in range(0, full, 8):
            for j in (6, 4, 2, 0):
                i = g + j + lane
                acc = a[i] * b[i] + acc
        for i in range(full + lane, n, 2):
            acc = a[i] * b[i] + acc
        lanes.append(acc)
    return 0.0 + (lanes[0] + lanes[1])


def evaluate(
    p: TdoaProblem,
    idx: NDArray[np.intp],
    x: NDArray[np.float64],
    *,
    step: NDArray[np.float64] | None = None,
    old: Evaluation | None = None,
) -> Evaluation:
    r"""Residual, cost, half gradient and Gauss-Newton matrix for trials ``idx`` at ``x``.

    The Jacobian of :math:`e_n` is :math:`G_n = (\mathbf{u}_n - \mathbf{u}_0)^T`,
    :math:`\mathbf{u}_n = (\mathbf{x} - \mathbf{a}_n)/r_n`. Everything is computed per
    coordinate-major [3, N, K] arrays; sums over the padded node axis are :func:`node_sum`
    (sums) and :func:`node_dot` (dot products), in orders fixed by the node positions
    alone, so that no batch size or memory layout changes a bit and
    the compiled kernels repeat them. This function is the solvers' inner loop.

    Parameters
    ----------
    p : TdoaProblem
    idx : ndarray of int, [K]
        Trials to evaluate.
    x : ndarray, [K, 3]
        Reference-centred positions. [m]
    step, old : ndarray [K, 3] and Evaluation, optional
        The step that led to ``x`` and the evaluation before it; then ``range_change`` is
        filled in (for :func:`cost_change`).
    """
    xt = np.ascontiguousarray(x.T)
    diffs = xt[:, None, :] - p.components[:, :, idx]  # [3, N, K]
    r = np.sqrt(diffs[0] * diffs[0] + diffs[1] * diffs[1] + diffs[2] * diffs[2])
    with np.errstate(divide="ignore", invalid="ignore"):
        dr = None
        if step is not None and old is not None:
            st = np.ascontiguousarray(step.T)
            sd = st[0] * diffs[0] + st[1] * diffs[1] + st[2] * diffs[2]
            dr = (2.0 * sd - (st[0] * st[0] + st[1] * st[1] + st[2] * st[2])) / (r + old.ranges)
        u = diffs / r
    jac = u[:, 1:] - u[:, :1]  # [3, N-1, K]
    e = (r[1:] - r[0]) - p.range_diff_t[:, idx]
    w = p.weights_t[:, idx]
    gam = p.gamma[idx]
    wj = w * jac
    we = w * e
    swj = np.stack([node_sum(wj[c]) for c in range(3)])
    swe = node_sum(we)
    cost = node_dot(we, e) - gam * (swe * swe)
    grad = np.stack([node_dot(we, jac[c]) - gam * swe * swj[c] for c in range(3)], axis=1)
    normal = np.stack([node_dot(wj[i], jac[j]) - gam * swj[i] * swj[j] for i, j in PACKED], axis=1)
    if p.altitude is not None:
        aw = p.altitude_weight[idx]
        dz = x[:, 2] - p.altitude[idx]
        cost = cost + aw * (dz * dz)
        grad[:, 2] += aw * dz
        normal[:, 5] += aw
    return Evaluation(ranges=r, residual=e, cost=cost, grad=grad, normal=normal, range_change=dr)


def cost_change(
    p: TdoaProblem,
    idx: NDArray[np.intp],
    x: NDArray[np.float64],
    old: Evaluation,
    new: Evaluation,
    x_new: NDArray[np.float64],
) -> NDArray[np.float64]:
    r""":math:`f(\mathbf{x}_{new}) - f(\mathbf{x})` without cancellation.

    Uses :math:`r'_n - r_n = \mathbf{s}\cdot(2(\mathbf{x}'-\mathbf{a}_n) - \mathbf{s})/(r'_n
    + r_n)` with :math:`\mathbf{s} = \mathbf{x}' - \mathbf{x}` (``new.range_change``) and
    :math:`f' - f = (\mathbf{e}'-\mathbf{e})^T C^{-1} (\mathbf{e}'+\mathbf{e})`, so the
    difference is accurate relative to itself even when both costs agree to 15 digits. This
    keeps line searches and step acceptance reliable right down to the solution.
    ``new`` must come from :func:`evaluate` with ``step`` and ``old``.
    """
    dr = new.range_change
    de = dr[1:] - dr[0]
    se = old.residual + new.residual
    w = p.weights_t[:, idx]
    wde = w * de
    change = node_sum(wde * se) - p.gamma[idx] * node_sum(wde) * node_sum(w * se)
    if p.altitude is not None:
        aw = p.altitude_weight[idx]
        s_z = x_new[:, 2] - x[:, 2]
        change = change + aw * s_z * (x_new[:, 2] + x[:, 2] - 2.0 * p.altitude[idx])
    return change


def merge(
    old: Evaluation, new: Evaluation, accept: NDArray[np.bool_], keep: NDArray[np.bool_]
) -> Evaluation:
    """Per-trial state after an iteration: ``new`` where ``accept``, then only ``keep`` rows.

    Parameters
    ----------
    old, new : Evaluation
        Current state and the candidate's evaluation, [K, ...] each.
    accept, keep : ndarray of bool, [K]
    """

    def pick(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
        shape = (-1,) + (1,) * (a.ndim - 1)
        return np.where(accept.reshape(shape), b, a)[keep]

    def pick_t(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.where(accept, b, a)[:, keep]

    return Evaluation(
        ranges=pick_t(old.ranges, new.ranges),
        residual=pick_t(old.residual, new.residual),
        cost=pick(old.cost, new.cost),
        grad=pick(old.grad, new.grad),
        normal=pick(old.normal, new.normal),
    )


def unpack(packed: NDArray[np.float64]) -> NDArray[np.float64]:
    """Packed symmetric [K, 6] (:data:`PACKED` order) to full [K, 3, 3]."""
    full = np.empty((packed.shape[0], 3, 3))
    for k, (i, j) in enumerate(PACKED):
        full[:, i, j] = packed[:, k]
        full[:, j, i] = packed[:, k]
    return full


def solve3(
    packed: NDArray[np.float64],
    rhs: NDArray[np.float64],
    damping: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    r"""Solve :math:`(A + \lambda \operatorname{diag} A)\,\mathbf{x} = \mathbf{b}`, batched 3x3 SPD.

    Jacobi scaling and a written-out 3x3 Cholesky factorisation on [K] arrays: no LAPACK
    call per trial, never raises; trials whose matrix is not finite or not numerically
    positive definite get NaN.

    Parameters
    ----------
    packed : ndarray, [K, 6]
        :math:`A` in :data:`PACKED` order.
    rhs : ndarray, [K, 3]
    damping : ndarray, [K], optional
        Levenberg-Marquardt :math:`\lambda \ge 0`.

    Returns
    -------
    ndarray, [K, 3]
    """
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        d1, d2, d3 = packed[:, 0], packed[:, 3], packed[:, 5]
        ok = (d1 > 0) & (d2 > 0) & (d3 > 0) & np.all(np.isfinite(packed), axis=1)
        s1, s2, s3 = 1.0 / np.sqrt(d1), 1.0 / np.sqrt(d2), 1.0 / np.sqrt(d3)
        a12 = packed[:, 1] * s1 * s2
        a13 = packed[:, 2] * s1 * s3
        a23 = packed[:, 4] * s2 * s3
        dia = 1.0 if damping is None else 1.0 + damping
        b1, b2, b3 = rhs[:, 0] * s1, rhs[:, 1] * s2, rhs[:, 2] * s3
        l11 = np.sqrt(dia) * np.ones_like(d1)
        l21 = a12 / l11
        l31 = a13 / l11
        p22 = dia - l21**2
        l22 = np.sqrt(p22)
        l32 = (a23 - l31 * l21) / l22
        p33 = dia - l31**2 - l32**2
        l33 = np.sqrt(p33)
        ok &= (p22 > 0) & (p33 > 0)
        x1, x2, x3 = back_substitute3(l11, l21, l31, l22, l32, l33, b1, b2, b3)
        out = np.stack([x1 * s1, x2 * s2, x3 * s3], axis=1)
    out[~ok] = np.nan
    return out
