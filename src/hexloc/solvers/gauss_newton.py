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

Two implementations of exactly these rules: a compiled per-trial loop over the used nodes
(:mod:`hexloc.solvers._gn_jit`, ``backend="numba"``, the default) and the vectorised numpy
one below (``backend="numpy"``, the reference the tests compare the compiled one against).
They agree to rounding, in the same floating-point order (tested).

References
----------
.. [1] J. Nocedal and S. J. Wright, *Numerical Optimization*, 2nd ed., Springer, 2006,
   Sec. 10.3 (Gauss-Newton and Levenberg-Marquardt).
"""

from __future__ import annotations

import numpy as np

from hexloc.solvers._core import (
    TdoaProblem,
    check_backend,
    cost_change,
    evaluate,
    merge,
    run_kernel,
    solve3,
)
from hexloc.solvers._registry import RawResult, register

__all__ = ["gauss_newton"]


@register("gauss_newton", "lm")
def gauss_newton(
    p: TdoaProblem,
    *,
    max_iter: int = 100,
    xtol: float = 1e-8,
    lambda_max: float = 1e10,
    backend: str = "numba",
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
    backend : {"numba", "numpy"}
        ``"numba"``: the compiled per-trial kernel (the first call in a new environment
        compiles it, a few seconds, then numba's on-disk cache serves it); ``"numpy"``: the
        vectorised reference implementation.

    Returns
    -------
    RawResult
    """
    check_backend(backend)
    if backend == "numba":
        from hexloc.solvers._gn_jit import gauss_newton_kernel

        return run_kernel(gauss_newton_kernel, p, int(max_iter), float(xtol), float(lambda_max))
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


#: Has a compiled kernel (see :func:`hexloc.solvers.warm_up`).
gauss_newton.compiled = True
