r"""The paper's solver: gradient descent on the weighted TDoA cost plus altimeter term.

The paper takes its solver from [GD2025fang] without publishing the step rule. Plain
steepest descent is badly conditioned here (the height is observed far more weakly than the
horizontal position, and their curvatures differ by orders of magnitude), so this is a
*diagonally scaled* gradient method:

.. math:: \mathbf{x}_{k+1} = \mathbf{x}_k - \alpha_k P\,\nabla f(\mathbf{x}_k)/2, \qquad
          P = \operatorname{diag}(A(\mathbf{x}_0))^{-1}

with :math:`A` the Gauss-Newton matrix (so :math:`P` is a fixed Jacobi preconditioner
computed once at the GPS guess, and :math:`\alpha = 1` is the step a Newton method with a
diagonal Hessian would take). Only gradients are used after the first evaluation.

Step length: Barzilai-Borwein in the metric of :math:`P^{-1}`,
:math:`\alpha_k = \mathbf{s}^T P^{-1} \mathbf{s} / \mathbf{s}^T \mathbf{y}` with
:math:`\mathbf{s} = \mathbf{x}_k - \mathbf{x}_{k-1}`, :math:`\mathbf{y}` the change of the
half gradient (:math:`\alpha_0 = 1`; :math:`\alpha = 1` whenever :math:`\mathbf{s}^T\mathbf{y}
\le 0`; clipped to [1e-3, 1e3]), safeguarded by Armijo backtracking: a trial step is accepted
iff :math:`f(\mathbf{x}+\alpha\mathbf{d}) \le f(\mathbf{x}) + c_1 \alpha \nabla f^T\mathbf{d}`
with :math:`c_1 = 10^{-4}` (cost difference computed without cancellation), else
:math:`\alpha` is halved. Each loop pass costs one cost-and-gradient evaluation, and
``iterations`` counts passes (accepted and rejected trial steps).

Stopping: converged when the scaled gradient is small,
:math:`\lVert P\mathbf{g}\rVert \le g_{tol}(1 + \lVert\mathbf{x} - \mathbf{a}_0\rVert/1\,
\mathrm{m})` (this is the length of the unit step, in metres); unconverged on ``max_iter``
passes or when backtracking shrinks the step below 1e-14 of the position.

**Restart.** From a far start the descent can follow a valley of the cost outwards, towards
its asymptotes, instead of into the minimum (on 100 sensors in a 10 m cube started 10 m
from the emitter, 3.4 % of the trials ended unconverged tens to thousands of metres away).
A trial that ends unconverged *outside* the region the problem spans (farther from the used
nodes' centroid than their spread plus the start's distance from it; converged fixes there
stay within half of that) is rerun from Chan & Ho's closed form, which needs no start, and
the rerun is kept if it converges. Converged trials and trials that stop inside the region
are untouched, so the paper's geometry (where no descent leaves it) gives the same numbers.

Two implementations of exactly these rules: a compiled per-trial loop over the used nodes
(:mod:`hexloc.solvers._gd_jit`, ``backend="numba"``, the default) and the vectorised numpy
one below (``backend="numpy"``, the reference the tests compare the compiled one against),
with every sum in the same order, so that they agree to the last bit (tested).

References
----------
.. [1] J. Barzilai and J. M. Borwein, "Two-point step size gradient methods", IMA J.
   Numerical Analysis, 8(1), 141-148, 1988.
.. [2] J. Nocedal and S. J. Wright, *Numerical Optimization*, 2nd ed., Springer, 2006,
   Sec. 3.1 (Armijo condition, backtracking).
.. [3] Z. Fang et al., "Lightweight Node Selection in Hexagonal Grid Topology for TDoA-Based
   UAV Localization" (the paper reproduced here), solver reference [GD2025fang].
"""

from __future__ import annotations

from dataclasses import fields

import numpy as np

from hexloc.solvers._core import (
    TdoaProblem,
    check_backend,
    cost_change,
    evaluate,
    merge,
    run_kernel,
)
from hexloc.solvers._registry import RawResult, register
from hexloc.solvers.chan import chan as _chan_solver

__all__ = ["gradient_descent"]


def _walked_away(p: TdoaProblem, raw: RawResult) -> np.ndarray:
    """Trials [T] that ended unconverged outside the region the problem spans: not finite,
    or farther from the used nodes' centroid than their spread plus the start's distance
    from it (converged fixes stay well inside; a descent from a far start can follow a
    valley of the cost outwards, towards its asymptotes)."""
    m = p.mask[:, :, None]
    count = np.maximum(p.mask.sum(axis=1), 1)[:, None]
    centre = np.sum(np.where(m, p.anchors, 0.0), axis=1) / count
    spread = np.max(np.where(p.mask, np.linalg.norm(p.anchors - centre[:, None], axis=2), 0.0), 1)
    extent = spread + np.linalg.norm(p.x0 - centre, axis=1)
    with np.errstate(invalid="ignore"):
        far = ~(np.linalg.norm(raw.position - centre, axis=1) <= extent)
    return p.valid & ~np.asarray(raw.converged, dtype=bool) & far


def _subset(p: TdoaProblem, idx: np.ndarray, x0: np.ndarray) -> TdoaProblem:
    """Trials ``idx`` of ``p`` with the start ``x0`` [K, 3] (reference-centred)."""

    def take(a):
        return None if a is None else np.ascontiguousarray(a[idx])

    rows = {f.name: take(getattr(p, f.name)) for f in fields(p) if f.name != "x0"}
    return TdoaProblem(x0=np.ascontiguousarray(x0), **rows)


def _restart(p: TdoaProblem, raw: RawResult, run) -> RawResult:
    """Rerun ``run`` (a problem to a RawResult) from Chan & Ho's closed form (which needs
    no start) on the trials that walked away (:func:`_walked_away`); keep a rerun that
    converged. Iterations of both runs are counted."""
    idx = np.flatnonzero(_walked_away(p, raw))
    if idx.size == 0:
        return raw
    start = _chan_solver(_subset(p, idx, p.x0[idx])).position
    ok = np.all(np.isfinite(start), axis=1)
    idx, start = idx[ok], start[ok]
    if idx.size == 0:
        return raw
    again = run(_subset(p, idx, start))
    take = np.asarray(again.converged, dtype=bool)
    rows, new = idx[take], np.flatnonzero(take)
    fields = {}
    for name in ("position", "converged", "iterations", "cost", "normal", "checked"):
        old_v, new_v = getattr(raw, name), getattr(again, name)
        if old_v is None:
            fields[name] = None
            continue
        out = np.array(old_v, copy=True)
        out[rows] = new_v[new]
        fields[name] = out
    its = np.array(raw.iterations, copy=True)
    its[idx] += np.asarray(again.iterations)
    fields["iterations"] = its
    return RawResult(**fields)


@register("gd")
def gradient_descent(
    p: TdoaProblem,
    *,
    max_iter: int = 1000,
    gtol: float = 1e-10,
    c1: float = 1e-4,
    alpha_range: tuple[float, float] = (1e-3, 1e3),
    backend: str = "numba",
) -> RawResult:
    """Jacobi-preconditioned Barzilai-Borwein gradient descent with Armijo backtracking.

    Parameters
    ----------
    p : TdoaProblem
    max_iter : int
        Cost-and-gradient evaluations per trial.
    gtol : float
        Relative tolerance on the scaled gradient step, see the module docstring. [-]
    c1 : float
        Armijo sufficient-decrease constant.
    alpha_range : (float, float)
        Clip range of the Barzilai-Borwein step. [-]
    backend : {"numba", "numpy"}
        ``"numba"``: the compiled per-trial kernel (:mod:`hexloc.solvers._gd_jit`, compiled
        on first use in an environment, then served from numba's on-disk cache);
        ``"numpy"``: the vectorised reference implementation below. Same rules, same
        floating-point order.

    Returns
    -------
    RawResult
    """
    check_backend(backend)
    lo, hi = (float(v) for v in alpha_range)
    if not (0.0 < lo <= hi and np.isfinite(hi)):
        raise ValueError(f"alpha_range = {alpha_range!r} must be finite with 0 < low <= high")

    def run(q: TdoaProblem) -> RawResult:
        return _descend(q, max_iter, gtol, c1, lo, hi, backend)

    return _restart(p, run(p), run)


def next_step(step, y, precond, accept, alpha, lo, hi):
    r"""The next step lengths [K]: Barzilai-Borwein in the preconditioner's metric after an
    accepted step (``step`` [K, 3], ``y`` the change of the half gradient [K, 3], ``1`` where
    :math:`s^T y \le 0`, clipped to ``[lo, hi]``), half the last one after a refused step."""
    sy = np.sum(step * y, axis=1)
    s_ps = np.sum(step**2 / precond, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        bb = np.where(sy > 0, s_ps / sy, 1.0)
    bb = np.clip(np.where(np.isfinite(bb), bb, 1.0), lo, hi)
    return np.where(accept, bb, 0.5 * alpha)


def stop_rule(precond, grad, x, accept, alpha, gtol):
    """The descent's next direction and stopping rule after a step trial, on the active
    trials: ``direction = -precond * grad`` [K, 3]; ``conv`` [K], an accepted step after
    which the scaled gradient step is within ``gtol`` relative to ``x`` [K, 3]; ``keep``
    [K], neither converged nor stalled (the next step below 1e-14 relative, or a direction
    not finite)."""
    direction = -precond * grad
    xnorm = np.linalg.norm(x, axis=1)
    conv = accept & (np.linalg.norm(direction, axis=1) <= gtol * (1.0 + xnorm))
    stalled = alpha * np.linalg.norm(direction, axis=1) < 1e-14 * (1.0 + xnorm)
    stalled |= ~np.all(np.isfinite(direction), axis=1)
    return direction, conv, ~(conv | stalled)


def _descend(p: TdoaProblem, max_iter, gtol, c1, lo, hi, backend) -> RawResult:
    """One descent from ``p.x0`` (the rules of :func:`gradient_descent`)."""
    if backend == "numba":
        from hexloc.solvers._gd_jit import gd_kernel

        return run_kernel(gd_kernel, p, int(max_iter), float(gtol), float(c1), lo, hi)
    n = p.n_trials
    x = p.x0.copy()
    converged = np.zeros(n, dtype=bool)
    iterations = np.zeros(n, dtype=int)
    idx = np.flatnonzero(p.valid)
    state = evaluate(p, idx, x[idx])
    with np.errstate(divide="ignore", invalid="ignore"):
        precond = 1.0 / state.normal[:, [0, 3, 5]]
    bad = ~np.all(np.isfinite(precond) & (precond > 0), axis=1)
    precond = np.where(bad[:, None], 1.0, precond)
    direction = -precond * state.grad
    alpha = np.ones(idx.size)
    # Trials with an unusable preconditioner stop at once (they are degenerate).
    keep = ~bad
    conv0 = np.linalg.norm(direction, axis=1) <= gtol * (1.0 + np.linalg.norm(x[idx], axis=1))
    converged[idx[conv0 & keep]] = True
    keep &= ~conv0
    idx, state, precond, direction, alpha = (
        idx[keep],
        merge(state, state, keep, keep),
        precond[keep],
        direction[keep],
        alpha[keep],
    )
    for _ in range(max_iter):
        if idx.size == 0:
            break
        iterations[idx] += 1
        xa = x[idx]
        step = alpha[:, None] * direction
        x_new = xa + step
        new = evaluate(p, idx, x_new, step=step, old=state)
        change = cost_change(p, idx, xa, state, new, x_new)
        slope = 2.0 * np.sum(state.grad * direction, axis=1)  # directional derivative, < 0
        accept = (change <= c1 * alpha * slope) & np.isfinite(new.cost)

        # Accepted: Barzilai-Borwein step for the next direction.
        alpha = next_step(step, new.grad - state.grad, precond, accept, alpha, lo, hi)
        x[idx[accept]] = x_new[accept]
        grad = np.where(accept[:, None], new.grad, state.grad)
        direction, conv, keep = stop_rule(precond, grad, x[idx], accept, alpha, gtol)
        converged[idx[conv]] = True
        state = merge(state, new, accept, keep)
        idx, precond, direction, alpha = idx[keep], precond[keep], direction[keep], alpha[keep]
    return RawResult(position=x, converged=converged, iterations=iterations)


#: Has a compiled kernel (see :func:`hexloc.solvers.warm_up`).
gradient_descent.compiled = True
