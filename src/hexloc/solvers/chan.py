r"""Chan & Ho's two-stage weighted closed form for TDoA, with an altitude-aided variant.

In coordinates centred on the reference node (:math:`\mathbf{a}_0 = 0`, which
:mod:`hexloc.solvers._core` arranges), squaring :math:`r_n = r_0 + d_n` gives equations that
are linear in :math:`\boldsymbol\theta = (\mathbf{x}, r_0)`:

.. math:: \mathbf{a}_n^T\mathbf{x} + d_n r_0 = \tfrac12\left(\lVert\mathbf{a}_n\rVert^2
          - d_n^2\right), \qquad n = 1..N-1

(Eq. (9)-(11) in [1]_). Their error is :math:`-B\boldsymbol\epsilon` to first order, with
:math:`B = \operatorname{diag}(r_1..r_{N-1})`, so the weight is :math:`(BCB)^{-1}` (Eq. (12)),
applied here in Sherman-Morrison form after scaling each row by :math:`1/r_n`.

**Stage 1** solves the weighted least squares with :math:`B = I`, then recomputes
:math:`B` from the estimate and solves again (``n_reweight`` times, default 3; [1]_ suggests
repeating, and on the benchmark geometry 3 is ~1.5 % closer to the bound than 1). Its
information matrix :math:`F_1 = M^T B^{-1} C^{-1} B^{-1} M` is the inverse covariance of
:math:`\boldsymbol\theta_1`.

**Altitude aid.** Ground nodes at 0-5 m height are nearly coplanar, so the column
:math:`a_{n,z}` of stage 1 is tiny and plain 3-D Chan is ill-conditioned in height. With an
altimeter reading the height is *added as an extra equation* of stage 1,
:math:`z = h_{meas}` with weight :math:`\sigma_h^{-2}` (independent of the TDoA errors), so
:math:`F_1` gains :math:`\mathbf{e}_z\mathbf{e}_z^T/\sigma_h^2`; stage 2 is unchanged. This
keeps the estimator one closed form for any node count and makes the noiseless altimeter case
exact. ``"chan"`` uses this path whenever an altimeter reading is given and the plain 3-D
form otherwise; ``"chan_altitude"`` requires the reading.

**Stage 2** imposes the dependence :math:`r_0 = \lVert\mathbf{x}\rVert` by weighted least
squares with the stage-1 covariance :math:`F_1^{-1}`, in one of two forms or the better of both:

``stage2="linear"`` (default with the altimeter)
    :math:`\boldsymbol\theta_1 \approx (\mathbf{x}, \lVert\mathbf{x}\rVert)`, linearised
    about :math:`\mathbf{x}_1`: :math:`\mathbf{x} = \mathbf{x}_1 + (J^T F_1 J)^{-1} J^T F_1
    (0, 0, 0, r_{0,1} - \lVert\mathbf{x}_1\rVert)^T` with :math:`J = [I;\ \mathbf{v}^T]`,
    :math:`\mathbf{v} = \mathbf{x}_1/\lVert\mathbf{x}_1\rVert`; ``stage2_iter`` > 1
    relinearises about the new estimate (Gauss-Newton on the stage-2 cost). To first order in
    the noise this is the same estimator as Chan & Ho's (both attain the CRLB at small
    noise), but it does not divide by the coordinates, so it has no singularity when a
    coordinate of :math:`\mathbf{x} - \mathbf{a}_0` is near zero (here common: the
    reference is the nearest node, often almost below the UAV), and it is exactly rotation
    equivariant.
``stage2="squares"``
    Chan & Ho's own Eq. (19)-(22): unknowns :math:`\mathbf{x}^{\circ 2}`,
    :math:`h' = (\mathbf{x}_1^{\circ 2}, r_{0,1}^2)`, :math:`G' = [I;\ \mathbf{1}^T]`,
    :math:`W_2 = (4 B' F_1^{-1} B')^{-1}`, :math:`B' = \operatorname{diag}(\mathbf{x}_1,
    r_{0,1})`, :math:`\mathbf{x} = \operatorname{sign}(\mathbf{x}_1)\sqrt{|\boldsymbol\phi|}`
    (entries of :math:`B'` are floored at 1e-6 of :math:`\lVert\mathbf{x}_1\rVert`).
``stage2="best"`` (default without the altimeter)
    Both of the above (the linear form relinearised ``stage2_iter`` times), and of the two
    the one with the smaller weighted least-squares cost (the cost every solver minimises,
    :mod:`hexloc.solvers._core`).

The default (``stage2="auto"``) is ``"linear"`` with the altimeter (stage 1 is then
accurate; both forms are within 2 % of the bound, and the linear one is exactly rotation
equivariant) and ``"best"`` without it. The squared form is tied to the coordinate axes (it
is not rotation equivariant), as in [1]_.

**Why the squared form alone is not efficient.** Its first-order error is Chan & Ho's, but
squaring the stage-1 estimate adds :math:`(\delta x_{1,i})^2`, a second-order term that is
negligible only while the stage-1 error is small against the coordinate itself,
:math:`|\delta x_{1,i}| \ll |x_i - a_{0,i}|`. Stage 1 ignores the dependence of
:math:`r_0` on :math:`\mathbf{x}`, and when the reference is at a corner of the anchor set
:math:`r_0` and :math:`\mathbf{x}` are nearly collinear, so the stage-1 error is several
times the final one (3 to 9 times per coordinate on an 8-anchor room with a corner
reference); stage 2 removes it to first order only. With UAV positions less than a metre
from a coordinate plane of the reference, the squared form's RMSE there was 2.2 times the
CRLB at 0.03 m range noise and 7 times at 0.1 m (wrong signs, and square roots of negative
estimates, where the stage-1 error exceeds the coordinate). The linear form's second-order
term is relative to the distance to the reference, not to a coordinate: it stays within
0.5 % of the bound up to 0.05 m there. Where the stage-1 height error is tens of metres
(coplanar ground nodes without an altimeter) neither form is near the bound and the squared
one is the better on average (about 3.4 against 3.7 times the bound); choosing per trial
by the cost keeps the better of both (``benchmarks/bench_estimation.py chan``).

**Minimal case** (exactly three equations: 4 nodes without, 3 with the altimeter): stage 1
is underdetermined, so, as in Sec. IV of [1]_, :math:`\mathbf{x}` is solved as a linear
function of :math:`r_0` and substituted into :math:`r_0^2 = \lVert\mathbf{x}\rVert^2`; of the
non-negative roots the one whose position is nearest to ``x0`` (the GPS guess) is returned
(a negative discriminant, caused by noise, is clamped to 0).

References
----------
.. [1] Y. T. Chan and K. C. Ho, "A simple and efficient estimator for hyperbolic location",
   IEEE Trans. Signal Processing, 42(8), 1905-1915, 1994.
"""

from __future__ import annotations

import functools

import numpy as np
from numpy.typing import NDArray

from hexloc.bounds import spd_solve, weighted_gram
from hexloc.solvers._core import TdoaProblem, evaluate
from hexloc.solvers._registry import RawResult, register

__all__ = ["chan", "chan_altitude"]


def _stage1_system(
    p: TdoaProblem, ranges: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Stage-1 information matrix [T,4,4] and right-hand side [T,4] for row scales 1/r_n."""
    a = p.anchors[:, 1:]
    d = p.range_diff
    m = np.concatenate([a, d[..., None]], axis=-1) / ranges[..., None]
    b = 0.5 * (np.sum(a**2, axis=-1) - d**2) / ranges
    fim = weighted_gram(m, m, p.weights, p.gamma)
    rhs = weighted_gram(m, b[..., None], p.weights, p.gamma)[..., 0]
    if p.altitude is not None:
        fim[:, 2, 2] += p.altitude_weight
        rhs[:, 2] += p.altitude_weight * p.altitude
    return fim, rhs


def _stage2_linear(theta: NDArray[np.float64], fim: NDArray[np.float64], n_iter: int):
    x = theta[:, :3].copy()
    f_pp, f_pr, f_rr = fim[:, :3, :3], fim[:, :3, 3], fim[:, 3, 3]
    for _ in range(n_iter):
        rho_norm = np.linalg.norm(x, axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            v = x / rho_norm[:, None]
        jfj = (
            f_pp
            + v[:, :, None] * f_pr[:, None, :]
            + f_pr[:, :, None] * v[:, None, :]
            + f_rr[:, None, None] * v[:, :, None] * v[:, None, :]
        )
        # residual of theta_1 against (x, |x|)
        res_p = theta[:, :3] - x
        res_r = theta[:, 3] - rho_norm
        jf_res = (
            np.einsum("tij,tj->ti", f_pp, res_p)
            + f_pr * res_r[:, None]
            + v * (np.einsum("ti,ti->t", f_pr, res_p) + f_rr * res_r)[:, None]
        )
        x = x + spd_solve(jfj, jf_res[:, :, None])[:, :, 0]
    return x


def _stage2_squares(theta: NDArray[np.float64], fim: NDArray[np.float64]):
    scale = np.linalg.norm(theta[:, :3], axis=1, keepdims=True)
    floor = 1e-6 * np.maximum(scale, 1e-300)
    bprime = np.where(np.abs(theta) < floor, np.where(theta < 0, -floor, floor), theta)
    w2 = fim / (4.0 * bprime[:, :, None] * bprime[:, None, :])
    gp = np.vstack([np.eye(3), np.ones((1, 3))])
    hp = theta**2
    lhs = np.einsum("ki,tkl,lj->tij", gp, w2, gp)
    rhs = np.einsum("ki,tkl,tl->ti", gp, w2, hp)
    phi = spd_solve(lhs, rhs[:, :, None])[:, :, 0]
    return np.where(theta[:, :3] < 0, -1.0, 1.0) * np.sqrt(np.abs(phi))


def _minimal(p: TdoaProblem, fim: NDArray[np.float64], rhs: NDArray[np.float64]):
    """Exactly determined case: x = P1 + P2 r0 on the quadratic r0^2 = |x|^2."""
    cols = np.concatenate([rhs[:, :3, None], fim[:, :3, 3:4]], axis=2)
    sol = spd_solve(fim[:, :3, :3], cols)
    p1, p2 = sol[:, :, 0], -sol[:, :, 1]
    qa = np.sum(p2**2, axis=1) - 1.0
    qb = 2.0 * np.sum(p1 * p2, axis=1)
    qc = np.sum(p1**2, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        disc = np.sqrt(np.maximum(qb**2 - 4.0 * qa * qc, 0.0))
        near_linear = np.abs(qa) < 1e-12 * (np.abs(qb) + np.abs(qc) + 1.0)
        roots = np.stack([(-qb + disc) / (2.0 * qa), (-qb - disc) / (2.0 * qa)], axis=1)
        lin = -qc / qb
    roots = np.where(near_linear[:, None], lin[:, None], roots)
    cand = p1[:, None, :] + roots[:, :, None] * p2[:, None, :]
    dist = np.linalg.norm(cand - p.x0[:, None, :], axis=2)
    dist = np.where((roots >= 0) & np.isfinite(dist), dist, np.inf)
    best = np.argmin(dist, axis=1)
    x = cand[np.arange(cand.shape[0]), best]
    return np.where(np.isfinite(dist.min(axis=1))[:, None], x, np.nan)


def _chan(p: TdoaProblem, n_reweight: int, stage2: str, stage2_iter: int | None) -> RawResult:
    if stage2 not in STAGE2:
        raise ValueError(f"stage2 must be one of {', '.join(map(repr, STAGE2))}, got {stage2!r}")
    if stage2 == "auto":
        stage2 = "linear" if p.has_altitude else "best"
    if stage2_iter is None:
        stage2_iter = 1 if p.has_altitude else 3
    n_eq = p.mask[:, 1:].sum(axis=1) + (1 if p.has_altitude else 0)
    minimal = n_eq == 3
    ranges = np.ones_like(p.range_diff)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for k in range(n_reweight + 1):
            fim, rhs = _stage1_system(p, ranges)
            if k == 0:
                x_min = _minimal(p, fim, rhs)
            theta = spd_solve(fim, rhs[:, :, None])[:, :, 0]
            if k < n_reweight:
                est = np.where(minimal[:, None], x_min, theta[:, :3])
                r = np.linalg.norm(est[:, None, :] - p.anchors[:, 1:], axis=-1)
                # Masked rows carry no weight; keep their scale finite.
                r = np.where(p.mask[:, 1:] & np.isfinite(r) & (r > 0), r, 1.0)
                ranges = r
        if stage2 == "linear":
            x = _stage2_linear(theta, fim, stage2_iter)
        elif stage2 == "squares":
            x = _stage2_squares(theta, fim)
        else:
            x = _lower_cost(p, _stage2_linear(theta, fim, stage2_iter), _stage2_squares(theta, fim))
    x = np.where(minimal[:, None], x_min, x)
    ok = p.valid & np.all(np.isfinite(x), axis=1)
    return RawResult(position=x, converged=ok, iterations=np.where(p.valid, 2, 0))


def _lower_cost(p: TdoaProblem, a: NDArray[np.float64], b: NDArray[np.float64]):
    """Per trial, whichever of the positions ``a``, ``b`` [T, 3] has the smaller weighted
    least-squares cost (a non-finite position or cost never wins). [m]"""
    idx = np.arange(p.n_trials)
    costs = []
    for x in (a, b):
        finite = np.all(np.isfinite(x), axis=1)
        c = evaluate(p, idx, np.where(finite[:, None], x, 1.0)).cost
        costs.append(np.where(finite & np.isfinite(c), c, np.inf))
    return np.where((costs[1] < costs[0])[:, None], b, a)


#: Accepted values of the ``stage2`` option.
STAGE2 = ("auto", "linear", "squares", "best")


@register("chan")
def chan(
    p: TdoaProblem,
    *,
    n_reweight: int = 3,
    stage2: str = "auto",
    stage2_iter: int | None = None,
) -> RawResult:
    """Chan & Ho two-stage estimator; altitude-aided when an altimeter reading is given.

    Parameters
    ----------
    p : TdoaProblem
    n_reweight : int
        Stage-1 re-solves with :math:`B` from the previous estimate.
    stage2 : {"auto", "linear", "squares", "best"}
        Stage-2 form, see the module docstring; ``"auto"`` is ``"linear"`` with the
        altimeter and ``"best"`` (the linear or the squared form, whichever has the smaller
        cost) without.
    stage2_iter : int, optional
        Linearisations of the ``"linear"`` stage 2 (1 is the closed form); default 1 with
        the altimeter and 3 without (where the stage-1 estimate is farther off).

    Returns
    -------
    RawResult
    """
    return _chan(p, n_reweight, stage2, stage2_iter)


def _options_of(solver):
    """Decorator: the decorated solver takes the options of ``solver`` (its signature and
    annotations, which the registry and the config read), one definition for both."""

    def decorate(func):
        return functools.update_wrapper(func, solver, assigned=("__annotations__",), updated=())

    return decorate


@register("chan_altitude")
@_options_of(chan)
def chan_altitude(p: TdoaProblem, **options: object) -> RawResult:
    """Altitude-aided Chan & Ho (the altimeter as an extra stage-1 equation); the options
    of :func:`chan`.

    Raises
    ------
    ValueError
        If no altimeter reading is given.
    """
    if not p.has_altitude:
        raise ValueError("method 'chan_altitude' needs altitude and altitude_std")
    return chan(p, **options)
