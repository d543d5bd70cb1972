r"""Robust solvers on the pseudo-range form: ``pseudorange``, ``huber``, ``tukey``, ``fde``.

A link whose direct path is blocked (NLOS) measures a range that is too long. In the TDoA
form every observation :math:`r_n - r_0` shares the reference's error, so one biased
reference corrupts all of them. The equivalent pseudo-range form gives every used node,
the reference included, its own residual

.. math:: e_n = \rho_n - \lVert\mathbf{x} - \mathbf{a}_n\rVert - b_0, \qquad
          \rho_0 = 0,\ \rho_n = \hat d_n = r_n - r_0\ \text{(measured)}

with one more unknown, the common offset :math:`b_0` (it absorbs the reference's unknown
range :math:`r_0`). Weighted least squares on it,

.. math:: \min_{\mathbf{x}, b_0} \sum_n \omega_n \frac{e_n^2}{s_n^2}
          + \frac{(z - h_{meas})^2}{\sigma_h^2},

with :math:`\omega_n = 1` gives exactly the TDoA estimate with the full range-difference
covariance (minimising over :math:`b_0` leaves the TDoA cost; registered as
``pseudorange``). The robust solvers change the weights :math:`\omega_n`:

``huber``
    Iteratively reweighted least squares with Huber's weights
    :math:`\omega = \min(1, k/|u|)`, :math:`k = 1.345`, on the standardised residuals
    :math:`u_n = e_n / s_n`, started from the plain weighted solution.
``tukey``
    The same with Tukey's biweight :math:`\omega = (1 - (u/c)^2)^2` for :math:`|u| < c`,
    else 0, :math:`c = 4.685`, started from the Huber solution (a redescending loss
    started far away can settle on a wrong fit). If the biweight leaves fewer nodes with
    positive weight than the position needs, or does not settle, the Huber solution stays.
``fde``
    Fault detection and exclusion (RAIM-style): the plain solution's weighted residual sum
    (the cost above, altimeter term included) is tested against the
    :math:`\chi^2_{1-\alpha}` quantile with (residuals - 4) degrees of freedom,
    :math:`\alpha = 0.01`; while the test fails and more than 4 nodes remain (3 with the
    altimeter), the node with the largest standardised residual
    :math:`|e_n| / (s_n\sqrt{1 - h_{nn}})` is dropped and the rest re-solved from the
    current estimate; :math:`h_{nn}` is the node's leverage (the diagonal of the weighted
    hat matrix), so this is Baarda's w-test statistic. Without the leverage a heavily
    weighted node (the reference is usually the nearest, best one) would hide its own
    bias: the fit follows it, and its plain residual is small. An exclusion after which
    the remaining nodes give no converged fix (too few, or a degenerate geometry) is undone,
    and the last converged solution is kept. So is one after which the nodes left fix the
    position much worse than all of them: when :math:`\sqrt{\operatorname{tr} P}` (the
    position block of the inverse Gauss-Newton matrix, the offset eliminated) exceeds
    ``dilution`` = 1.5 times that of all nodes at the plain solution. With few nodes
    (Algorithm 1 often picks 5-8) the chi-square test fails by chance in about ``alpha``
    of the clean trials, and an exclusion there left ill-conditioned subsets with errors
    of tens of metres: fde's RMSE without bias was 1.03-1.16 times the plain solution's on
    Algorithm 1's selections at delta_los = -0.4 (by seed); with the limit it is within 1.03 times,
    and its gain under NLOS bias is kept (``benchmarks/bench_estimation.py fde``).

**Scale.** The residuals are standardised by the given per-node std :math:`s_n` (the
weights the experiment chose, see ``docs/architecture.md``), not by a scale estimated from
the residuals (such as the MAD): the noise model is known, and with 4-20 residuals per
trial a data-driven scale is itself too noisy and would be inflated by the very bias it
should expose. With ``rssi`` or ``true`` weights :math:`u_n` is unit-variance Gaussian for a
LOS node, so :math:`k` and :math:`c` keep their usual 95 % Gaussian efficiency.

Each step of each fit is a Levenberg-Marquardt-damped Gauss-Newton step on
:math:`(x, y, z, b_0)` with the acceptance, damping and stopping rules of
:mod:`hexloc.solvers.gauss_newton` (the M-estimators recompute their weights from the
current residuals before every step). A fit that only starts the next one stops at the
looser :data:`START_TOL`. ``iterations`` counts the steps of all stages;
``converged`` needs every stage to have met its stopping rule. ``cost`` is the weighted
cost above at the solution, robust weights (and exclusions) included.
``Solution.n_excluded`` counts per trial, for ``huber`` and ``tukey``, the nodes whose final
standardised residual exceeds Huber's :math:`k` (where Huber's weight falls below
``1 - weight_tol``; the biweight is below 1 for every non-zero residual, so "below 1" would
count every node), and for ``fde`` the dropped nodes.

Compiled (numba, :mod:`hexloc.solvers._robust_jit`), one loop per trial over its used nodes.

References
----------
.. [1] P. J. Huber and E. M. Ronchetti, *Robust Statistics*, 2nd ed., Wiley, 2009
   (Huber's weights, k = 1.345 for 95 % efficiency).
.. [2] F. Mosteller and J. W. Tukey, *Data Analysis and Regression*, Addison-Wesley, 1977
   (the biweight, c = 4.685).
.. [3] R. G. Brown, "A baseline GPS RAIM scheme and a note on the equivalence of three
   RAIM methods", Navigation 39(3), 301-316, 1992 (residual-based fault detection).
"""

from __future__ import annotations

import functools

import numpy as np
from numpy.typing import NDArray

from hexloc.bounds import RCOND_MIN
from hexloc.solvers._core import RUNAWAY_FACTOR, TdoaProblem, compiled_arrays
from hexloc.solvers._registry import RawResult, register

__all__ = [
    "FDE_DILUTION",
    "HUBER_K",
    "TUKEY_C",
    "check_options",
    "fde",
    "huber",
    "pseudorange",
    "tukey",
]

#: Huber's tuning constant (95 % efficiency at the Gaussian). [-]
HUBER_K = 1.345
#: Tukey's biweight tuning constant (95 % efficiency at the Gaussian). [-]
TUKEY_C = 4.685
#: fde's default limit on the growth of the position's error bound by exclusions
#: (:math:`\sqrt{\operatorname{tr} P}` of the nodes left over that of all nodes). [-]
FDE_DILUTION = 1.5
#: Relative step tolerance of a fit that only starts the next one (the plain fit before
#: Huber's, Huber's before Tukey's): ~0.1 m at 100 m. Huber's loss is convex, so its answer
#: does not depend on the start; Tukey's basin around the right fit is metres wide (c times
#: the node std); the next fit's own ``xtol`` then decides the answer. [-]
START_TOL = 1e-3


@functools.lru_cache(maxsize=32)
def _chi2_thresholds(alpha: float, n_max: int) -> NDArray[np.float64]:
    """``out[dof]`` = the (1 - alpha) quantile of chi-square with dof degrees of freedom."""
    from scipy.stats import chi2

    out = np.full(n_max + 1, np.inf)
    out[1:] = chi2.isf(alpha, np.arange(1, n_max + 1))
    return out


def check_options(options: dict[str, object]) -> None:
    """The ranges of the robust solvers' own options (a one-line ValueError naming the
    option and its value): ``k`` and ``c`` finite and > 0, ``alpha`` in (0, 1),
    ``weight_tol`` in [0, 1), ``dilution`` >= 1 (``inf`` allowed). Options not given are
    not checked."""
    for name in ("k", "c"):
        if name in options:
            value = options[name]
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"solver option {name} = {value!r} must be a finite number > 0")
    if "alpha" in options and not 0.0 < options["alpha"] < 1.0:
        raise ValueError(f"solver option alpha = {options['alpha']!r} must be in (0, 1)")
    if "dilution" in options and not options["dilution"] >= 1.0:
        raise ValueError(f"solver option dilution = {options['dilution']!r} must be >= 1")
    if "weight_tol" in options and not 0.0 <= options["weight_tol"] < 1.0:
        raise ValueError(f"solver option weight_tol = {options['weight_tol']!r} must be in [0, 1)")


def _run(
    kind: int,
    p: TdoaProblem,
    *,
    max_iter: int,
    xtol: float,
    lambda_max: float,
    k: float = HUBER_K,
    c: float = TUKEY_C,
    alpha: float = 0.01,
    weight_tol: float = 1e-6,
    dilution: float = np.inf,
) -> RawResult:
    from hexloc.solvers._robust_jit import robust_kernel

    check_options({"k": k, "c": c, "alpha": alpha, "weight_tol": weight_tol, "dilution": dilution})
    arrays = compiled_arrays(p)
    ref_weight = p.ref_weight
    if ref_weight is None:  # a problem built by hand; 1/s_0^2 from the Sherman-Morrison factor
        with np.errstate(divide="ignore", invalid="ignore"):
            ref_weight = 1.0 / p.gamma - p.weights.sum(axis=1)
    thresholds = _chi2_thresholds(float(alpha), p.anchors.shape[1] + 1)
    pos, conv, its, cost, checked, n_excl = robust_kernel(
        kind,
        *arrays[:3],
        np.ascontiguousarray(ref_weight, dtype=float),
        *arrays[4:],
        int(max_iter),
        float(xtol),
        max(float(xtol), START_TOL),
        float(lambda_max),
        float(k),
        float(c),
        thresholds,
        float(weight_tol),
        RUNAWAY_FACTOR,
        RCOND_MIN,
        float(dilution),
    )
    return RawResult(pos, conv, its, cost=cost, checked=checked, n_excluded=n_excl)


@register("pseudorange")
def pseudorange(
    p: TdoaProblem, *, max_iter: int = 100, xtol: float = 1e-8, lambda_max: float = 1e10
) -> RawResult:
    """Plain weighted least squares on the pseudo-range form (the TDoA estimate).

    Parameters
    ----------
    p : TdoaProblem
    max_iter : int
        Gauss-Newton steps.
    xtol : float
        Relative step tolerance on :math:`(x, y, z, b_0)`, in units of
        :math:`1 + \\lVert(\\mathbf{x}, b_0)\\rVert/(1 m)`. [-]
    lambda_max : float
        Damping beyond which a fit counts as stalled.
    """
    return _run(0, p, max_iter=max_iter, xtol=xtol, lambda_max=lambda_max)


@register("huber")
def huber(
    p: TdoaProblem,
    *,
    max_iter: int = 5000,
    xtol: float = 1e-8,
    lambda_max: float = 1e10,
    k: float = HUBER_K,
    weight_tol: float = 1e-6,
) -> RawResult:
    """Huber M-estimate by IRLS from the plain weighted solution; see the module docstring.

    Parameters
    ----------
    p : TdoaProblem
    max_iter, xtol, lambda_max
        Per fit, as for :func:`pseudorange`. Iteratively reweighted least squares converges
        linearly; with a gross outlier on the most heavily weighted node (a biased
        reference) it can take a thousand steps or more, hence the large cap (it costs
        nothing where the fit converges early, which is nearly everywhere).
    k : float
        Huber's constant on the standardised residuals. [-]
    weight_tol : float
        A node counts as down-weighted when its final weight is below ``1 - weight_tol``
        (its standardised residual beyond ``k / (1 - weight_tol)``). [-]
    """
    return _run(
        1, p, max_iter=max_iter, xtol=xtol, lambda_max=lambda_max, k=k, weight_tol=weight_tol
    )


@register("tukey")
def tukey(
    p: TdoaProblem,
    *,
    max_iter: int = 5000,
    xtol: float = 1e-8,
    lambda_max: float = 1e10,
    k: float = HUBER_K,
    c: float = TUKEY_C,
) -> RawResult:
    """Tukey biweight M-estimate by IRLS from the Huber solution; see the module docstring.

    Parameters
    ----------
    p : TdoaProblem
    max_iter, xtol, lambda_max
        Per fit, as for :func:`huber`.
    k : float
        Huber's constant of the starting fit. [-]
    c : float
        Tukey's constant on the standardised residuals. [-]
    """
    return _run(
        2,
        p,
        max_iter=max_iter,
        xtol=xtol,
        lambda_max=lambda_max,
        k=k,
        c=c,
    )


@register("fde")
def fde(
    p: TdoaProblem,
    *,
    max_iter: int = 100,
    xtol: float = 1e-8,
    lambda_max: float = 1e10,
    alpha: float = 0.01,
    dilution: float = FDE_DILUTION,
) -> RawResult:
    r"""Chi-square fault detection and exclusion; see the module docstring.

    Parameters
    ----------
    p : TdoaProblem
    max_iter, xtol, lambda_max
        Per fit, as for :func:`pseudorange`.
    alpha : float
        False-alarm probability of the chi-square test. [-]
    dilution : float
        Largest growth of the position's error bound an exclusion may cost: an exclusion
        after which :math:`\sqrt{\operatorname{tr} P}` of the nodes left exceeds
        ``dilution`` times that of all nodes is undone (``inf``: no limit). [-]
    """
    return _run(
        3,
        p,
        max_iter=max_iter,
        xtol=xtol,
        lambda_max=lambda_max,
        alpha=alpha,
        dilution=dilution,
    )


# Compiled kernels (see :func:`hexloc.solvers.warm_up`).
for _func in (pseudorange, huber, tukey, fde):
    _func.compiled = True
    # Checked when a config names the solver, before anything runs.
    _func.option_check = check_options
