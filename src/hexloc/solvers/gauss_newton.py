r"""Gauss-Newton / Levenberg-Marquardt on the weighted TDoA cost, batched.

Each iteration, for every not-yet-finished trial, with :math:`\mathbf{g} = G^T C^{-1}
\mathbf{e} + \mathbf{e}_z (z-h)/\sigma_h^2` (half the gradient) and :math:`A = G^T C^{-1} G
+ \mathbf{e}_z\mathbf{e}_z^T/\sigma_h^2` (the Gauss-Newton matrix):

1. the Gauss-Newton step :math:`\boldsymbol\delta_0 = -A^{-1}\mathbf{g}`; if
   :math:`\lVert\boldsymbol\delta_0\rVert \le x_{tol}(1 + \lVert\mathbf{x}\rVert/1\,\mathrm{m})`
   the trial has converged (the step is taken when it does not increase the cost);
2. otherwise the damped step :math:`(A + \lambda\,\operatorname{diag} A)\boldsymbol\delta =
   -\mathbf{g}` (:math:`\lambda = 0` is plain Gauss-Newton) is tried and accepted iff the
   cost decreases (computed without cancellation, see
   :func:`hexloc.solvers._core.cost_change`); on acceptance :math:`\lambda \leftarrow
   \lambda/10` (set to 0 below 1e-6), on rejection :math:`\lambda \leftarrow
   \max(10\lambda, 10^{-4})`;
3. a trial whose :math:`\lambda` exceeds 1e10 has stalled and stops unconverged; so does one
   that reaches ``max_iter``.

Starting from the GPS guess with :math:`\lambda = 0` the damping is only switched on where
Gauss-Newton overshoots. The 3x3 systems are solved by a batched, Jacobi-scaled Cholesky
(:func:`hexloc.solvers._core.solve3`).

Two implementations of exactly these rules: the vectorised numpy one below (the default)
and a compiled per-trial loop (:mod:`hexloc.solvers._gn_jit`, ``backend="numba"``, about
3x faster per solve). They agree to rounding (tested).

References
----------
.. [1] J. Nocedal and S. J. Wright, *Numerical Optimization*, 2nd ed., Springer, 2006,
   Sec. 10.3 (Gauss-Newton and Levenberg-Marquardt).
"""

from __future__ import annotations

import numpy as np

from hexloc.solvers import RawResult, register
from hexloc.solvers._core import TdoaProblem, cost_change, evaluate, merge, solve3

__all__ = ["gauss_newton"]


def _jit_kernel():
    try:
        from hexloc.solvers._gn_jit import gauss_newton_kernel
    except ImportError:  # numba not installed
        return None
    return gauss_newton_kernel


def warm_up() -> bool:
    """Compile (or load from numba's on-disk cache) the kernel in this process, so that
    worker processes forked from it start with it ready. Returns whether it is in use."""
    kernel = _jit_kernel()
    if kernel is None:
        return False
    a = np.array([[[0.0, 0, 0], [60, 0, 2], [30, 52, 1], [-30, 52, 3]]])
    kernel(a, np.zeros((1, 3)), np.ones((1, 3)), np.zeros(1), np.array([[10.0, 10, 20]]),
           np.ones(1, dtype=bool), True, np.array([20.0]), np.ones(1), 5, 1e-8, 1e10)  # fmt: skip
    return True


@register("gauss_newton", "lm")
def gauss_newton(
    p: TdoaProblem,
    *,
    max_iter: int = 100,
    xtol: float = 1e-8,
    lambda_max: float = 1e10,
    backend: str = "numpy",
) -> RawResult:
    """Levenberg-Marquardt-damped Gauss-Newton from ``p.x0``; see the module docstring.

    Parameters
    ----------
    p : TdoaProblem
    max_iter : int
        Iterations (step trials, accepted or not) per trial.
    xtol : float
        Relative step tolerance, in units of :math:`1 + \\lVert x - a_0 \\rVert/(1 m)`, the
        convention of ``scipy.optimize.least_squares`` (whose default is also 1e-8): ~1e-6 m
        for a UAV 100 m from its reference. Near the solution the error after the last
        (taken) step is far below the step itself. [-]
    lambda_max : float
        Damping beyond which a trial counts as stalled.
    backend : {"numpy", "numba"}
        ``"numba"``: the compiled per-trial kernel (needs numba, the ``fast`` extra; about
        3x faster per solve once compiled; the first call in a new environment compiles
        it, about 10 s, then numba's on-disk cache serves it).

    Returns
    -------
    RawResult
    """
    if backend not in ("numba", "numpy"):
        raise ValueError(f"backend = {backend!r} is not one of 'numpy', 'numba'")
    kernel = None if backend == "numpy" else _jit_kernel()
    if kernel is None and backend == "numba":
        raise ValueError("backend = 'numba' needs numba (pip install 'hexloc[fast]')")
    if kernel is not None:
        zeros = np.zeros(p.n_trials)
        pos, conv, its, cost, normal = kernel(
            np.ascontiguousarray(p.anchors),
            np.ascontiguousarray(p.range_diff),
            np.ascontiguousarray(p.weights),
            np.ascontiguousarray(p.gamma),
            np.ascontiguousarray(p.x0),
            np.ascontiguousarray(p.valid),
            p.has_altitude,
            p.altitude if p.has_altitude else zeros,
            p.altitude_weight if p.has_altitude else zeros,
            int(max_iter),
            float(xtol),
            float(lambda_max),
        )
        return RawResult(position=pos, converged=conv, iterations=its, cost=cost, normal=normal)
    n = p.n_trials
    x = p.x0.copy()
    converged = np.zeros(n, dtype=bool)
    iterations = np.zeros(n, dtype=int)
    lam = np.zeros(n)
    idx = np.flatnonzero(p.valid)
    state = evaluate(p, idx, x[idx])
    # Per-trial state for the active set only, kept aligned with ``idx``.
    for _ in range(max_iter):
        if idx.size == 0:
            break
        iterations[idx] += 1
        xa = x[idx]
        g = state.grad
        step0 = solve3(state.normal, -g)
        tol = xtol * (1.0 + np.linalg.norm(xa, axis=1))
        small = np.linalg.norm(step0, axis=1) <= tol
        la = lam[idx]
        step = step0
        if np.any(la > 0):
            step = np.where(((la > 0) & ~small)[:, None], solve3(state.normal, -g, la), step0)
        x_new = xa + step
        new = evaluate(p, idx, x_new, step=step, old=state)
        change = cost_change(p, idx, xa, state, new, x_new)
        failed = ~np.all(np.isfinite(step), axis=1)
        accept = (change <= 0.0) & ~failed
        x[idx[accept]] = x_new[accept]
        la = np.where(accept, la / 10.0, np.maximum(10.0 * la, 1e-4))
        la = np.where(la < 1e-6, 0.0, la)
        lam[idx] = la
        converged[idx[small]] = True
        keep = ~(small | failed | (la > lambda_max))
        state = merge(state, new, accept, keep)
        idx = idx[keep]
    return RawResult(position=x, converged=converged, iterations=iterations)
