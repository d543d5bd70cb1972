"""The dispatcher of the star solvers: :func:`solve` (by registry name), its options
check, the kernels' warm-up and :class:`Solution`. :mod:`hexloc.solvers` offers all of it;
the pairwise front end (:mod:`hexloc.solvers.pairs`) calls it for per-anchor errors."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hexloc._registry import keyword_options
from hexloc.bounds import _add_trial_axis, identifiable
from hexloc.solvers._core import RUNAWAY_FACTOR, TdoaProblem, evaluate, prepare, unpack
from hexloc.solvers._registry import SOLVERS, RawResult, SolverFunc, get

__all__ = [
    "MAX_ITERATIONS",
    "MAX_TOLERANCE",
    "Solution",
    "check_options",
    "kernels",
    "solve",
    "warm_up",
    "warm_up_prepare",
]


@dataclass(frozen=True)
class Solution:
    """Result of a batched solve (of one problem: a position [3] and plain scalars).

    Attributes
    ----------
    position : ndarray, [T, 3] or [3]
        Estimated position; NaN for trials that could not be solved. [m]
    converged : ndarray of bool, [T], or bool
        The solver's stopping rule was met and the problem is identifiable at the solution.
    iterations : ndarray of int, [T], or int
        Iterations used (cost/gradient evaluations for ``gd``, stages for ``chan``).
    cost : ndarray, [T], or float
        Weighted least-squares cost at ``position`` (NaN where the position is). [-]
    n_excluded : ndarray of int, [T], or int, optional
        Robust solvers only (``None`` otherwise): nodes the solver down-weighted or
        excluded in each trial.
    """

    position: NDArray[np.float64]
    converged: NDArray[np.bool_] | bool
    iterations: NDArray[np.int_] | int
    cost: NDArray[np.float64] | float
    n_excluded: NDArray[np.int_] | int | None = None


def kernels(method: str, options: dict | None = None) -> list[object]:
    """The numba dispatchers a compiled solver runs with ``options`` (empty for the others
    and for ``backend="numpy"``): what :func:`warm_up` compiles, and what
    :func:`hexloc._jit.is_cached` checks."""
    func = SOLVERS.get(method)
    if func is None or not getattr(func, "compiled", False):
        return []
    if _backend(func, options or {}) == "numpy":
        return []
    module = getattr(func, "__module__", "")
    if module == "hexloc.solvers.gauss_newton":
        from hexloc.solvers._gn_jit import gauss_newton_kernel

        return [gauss_newton_kernel]
    if module == "hexloc.solvers.gd":
        from hexloc.solvers._gd_jit import gd_kernel

        return [gd_kernel]
    if module == "hexloc.solvers.robust":
        from hexloc.solvers._robust_jit import robust_kernel

        return [robust_kernel]
    return []


#: The warm-ups' problem: one trial of 5 nodes with the altimeter.
_WARM = {
    "anchors": np.array([[[0.0, 0, 0], [60, 0, 2], [30, 52, 1], [-30, 52, 3], [0, -60, 1]]]),
    "range_diff": np.array([[1.0, 2.0, 3.0, 4.0]]),
    "range_std": np.ones((1, 5)),
    "x0": np.array([[10.0, 10, 20]]),
    "altitude": np.array([20.0]),
    "altitude_std": 1.0,
}


def warm_up(
    methods: list[str] | tuple[str, ...], options: dict | None = None, *, with_prepare: bool = True
) -> list[str]:
    """Compile (or load from numba's on-disk cache) the kernels ``methods`` use, in this
    process, so that worker processes forked from it start with them ready (and a fresh
    environment compiles once, not once per worker).

    Parameters
    ----------
    methods : sequence of str
        Registry names; unknown names and solvers without a compiled path are skipped.
    options : dict, optional
        ``{method: options}``; a method run with ``backend="numpy"`` is skipped.
    with_prepare : bool
        Also the compiled prepare every compiled solve starts with; ``False`` leaves it to
        :func:`warm_up_prepare` (in another process, at the same time: the engine's
        warm-up).

    Returns
    -------
    list of str
        The methods warmed up.
    """
    options = options or {}
    done = []
    for method in dict.fromkeys(methods):
        func = SOLVERS.get(method)
        if func is None or not getattr(func, "compiled", False):
            continue
        if _backend(func, options.get(method, {})) == "numpy":
            continue
        if with_prepare:
            solve(method, **_WARM)
        else:  # the same kernel call, its inputs from the numpy prepare (same types)
            func(prepare(**_WARM))
        done.append(method)
    return done


def warm_up_prepare() -> None:
    """Compile (or load) the compiled prepare of the star solvers (see :func:`warm_up`)."""
    prepare(**_WARM, compiled=True)


#: Options that are tolerances: finite and non-negative.
_TOLERANCES = ("xtol", "ftol", "gtol")
#: Largest iteration cap (``max_*`` options): far beyond any solver's convergence, and it
#: bounds a chunk's time. [-]
MAX_ITERATIONS = 100_000
#: Largest tolerance (``xtol``, ``ftol``, ``gtol``): a larger one stops at the start. [-]
MAX_TOLERANCE = 1.0e6


def check_options(method: str, func: SolverFunc, options: dict[str, object]) -> None:
    """Reject an unknown option, ``max_iter`` below 1 or a bad tolerance (one-line
    ValueError naming the option and its value)."""
    allowed = list(_keyword_defaults(func))
    for key, value in options.items():
        if key not in allowed:
            raise ValueError(f"solver {method!r} has no option {key!r} (it takes {allowed})")
        if key == "max_iter" or key.startswith("max_"):
            if isinstance(value, bool) or not isinstance(value, int | np.integer):
                raise ValueError(f"solver option {key} = {value!r} must be an integer >= 1")
            if value < 1:
                raise ValueError(f"solver option {key} = {value!r} must be >= 1")
            if value > MAX_ITERATIONS:
                raise ValueError(
                    f"solver option {key} = {value!r} is outside [1, {MAX_ITERATIONS}]"
                )
        if key in _TOLERANCES:
            ok = isinstance(value, int | float | np.floating | np.integer) and not isinstance(
                value, bool
            )
            if not ok or not math.isfinite(float(value)) or float(value) < 0:
                raise ValueError(f"solver option {key} = {value!r} must be a finite number >= 0")
            if float(value) > MAX_TOLERANCE:
                raise ValueError(
                    f"solver option {key} = {value!r} is outside [0, {MAX_TOLERANCE:g}]"
                )


@functools.lru_cache(maxsize=256)
def _keyword_defaults(func: SolverFunc) -> dict[str, object]:
    """A solver's options and their defaults: its options schema
    (:func:`hexloc._registry.keyword_options`), cached: solve() is called per chunk, and
    small chunks must stay cheap."""
    return {k: p.default for k, p in keyword_options(func).items()}


def _backend(func: SolverFunc, options: dict[str, object]) -> object:
    """The backend a solve will use (the option, else the solver's default, else None)."""
    if "backend" in options:
        return options["backend"]
    return _keyword_defaults(func).get("backend")


def solve(
    method: str,
    anchors: ArrayLike,
    range_diff: ArrayLike,
    *,
    range_std: ArrayLike,
    x0: ArrayLike,
    altitude: ArrayLike | None = None,
    altitude_std: float | ArrayLike | None = None,
    mask: ArrayLike | None = None,
    **options: object,
) -> Solution:
    r"""Estimate UAV positions from TDoA range differences, batched over trials.

    One problem needs no trial axis: with ``anchors`` of shape [N, 3] the other arguments
    drop theirs too (``range_diff`` [N-1], ``range_std`` [N], ``x0`` [3], ``altitude`` and
    ``altitude_std`` floats, ``mask`` [N]), and so does the :class:`Solution` (a position
    [3], ``converged`` a bool, ``iterations`` an int, ``cost`` a float).

    Parameters
    ----------
    method : str
        Registry name: ``"gd"``, ``"gauss_newton"`` (``"lm"``), ``"chan"``,
        ``"chan_altitude"``, ``"pseudorange"``, ``"huber"``, ``"tukey"``, ``"fde"``, or one
        registered with :func:`register`.
    anchors : array_like, [T, N, 3] or [N, 3]
        Node positions; node 0 is the reference and must be used. [m]
    range_diff : array_like, [T, N-1] or [N-1]
        Measured range differences :math:`r_n - r_0`, :math:`n = 1..N-1`. [m]
    range_std : array_like, [T, N] or [N]
        Each node's own, independent range-error std used for weighting; the range-difference
        covariance is :math:`C = \operatorname{diag}(s_1^2..s_{N-1}^2) + s_0^2
        \mathbf{1}\mathbf{1}^T`. [m]
    x0 : array_like, [T, 3] or [3]
        Initial guess (GPS); also disambiguates the minimal-case roots of ``chan``. [m]
    altitude : array_like, [T], or float, optional
        Altimeter reading, a prior :math:`(z - h)^2/\sigma_h^2` in the cost. [m]
    altitude_std : float or array_like [T], optional
        Altimeter std :math:`\sigma_h`; required with ``altitude``. [m]
    mask : array_like of bool, [T, N] or [N], optional
        Used nodes (``None``: all). Masked entries may hold anything, NaN included; a padded
        batch gives the same answers as each trial solved alone.
    **options
        Passed to the solver (e.g. ``max_iter``, ``backend``); see each solver's docstring.

    Returns
    -------
    Solution
        Unusable or unidentifiable trials have a NaN position and ``converged=False``.
        Without a trial axis in, none out.

    Raises
    ------
    ValueError
        On an unknown method or option, a bad option value (``max_iter`` < 1, a tolerance
        that is NaN, infinite or negative, an unknown ``backend``), a wrong shape, or an
        altimeter reading without its std.
    """
    func = get(method)
    check_options(method, func, options)
    a = np.asarray(anchors, dtype=float)
    if a.ndim == 2 and a.shape[-1] == 3:  # one problem, no trial axis
        n = a.shape[0]
        one = solve(
            method,
            a[None],
            _add_trial_axis("range_diff", range_diff, (n - 1,)),
            range_std=_add_trial_axis("range_std", range_std, (n,)),
            x0=_add_trial_axis("x0", x0, (3,)),
            altitude=_add_trial_axis("altitude", altitude, ()),
            altitude_std=_add_trial_axis("altitude_std", altitude_std, ()),
            mask=_add_trial_axis("mask", mask, (n,)),
            **options,
        )
        return Solution(
            position=one.position[0],
            converged=bool(one.converged[0]),
            iterations=int(one.iterations[0]),
            cost=float(one.cost[0]),
            n_excluded=None if one.n_excluded is None else int(one.n_excluded[0]),
        )
    problem = prepare(
        anchors,
        range_diff,
        range_std=range_std,
        x0=x0,
        altitude=altitude,
        altitude_std=altitude_std,
        mask=mask,
        compiled=_backend(func, options) != "numpy",
    )
    from hexloc import plugins

    if plugins.plugin_of(func) is None:
        return _finish(problem, func(problem, **options))
    # A plugin's solver: what it raises or returns is reported naming it, in one line.
    what, call = f"solver {method!r}", f"{getattr(func, '__name__', method)}(problem)"
    try:
        raw = func(problem, **options)
    except Exception as err:
        raise plugins.call_failed(func, what, f"{call} raised", err) from err
    if not isinstance(raw, RawResult):
        got = "None" if raw is None else type(raw).__name__
        raise plugins.call_failed(func, what, call, f"returned {got}, expected a RawResult")
    try:
        return _finish(problem, raw)
    except Exception as err:
        raise plugins.call_failed(func, what, f"{call} returned a RawResult that", err) from err


def _finish(p: TdoaProblem, raw: RawResult) -> Solution:
    """Identifiability and run-away checks at the solution, cost, back to world coordinates.

    An inconsistent minimal problem (e.g. 3 nodes whose measured range differences exceed
    what any point can produce) can have its least-squares minimum at infinity; a solver
    then walks outwards. A position more than :data:`RUNAWAY_FACTOR` times the problem's
    extent from the reference node is reported as no solution (NaN, ``converged=False``),
    like an unidentifiable one.

    A compiled solver applies these checks in its kernel (``raw.checked``); then only the
    shift back to world coordinates is left.
    """
    n_excl = None if raw.n_excluded is None else np.asarray(raw.n_excluded, dtype=int)
    if raw.checked is not None:
        ok = p.valid & raw.checked
        return Solution(
            position=np.where(ok[:, None], raw.position + p.origin, np.nan),
            converged=ok & raw.converged,
            iterations=np.asarray(raw.iterations, dtype=int),
            cost=np.where(ok, raw.cost, np.nan),
            n_excluded=n_excl,
        )
    ok = p.valid & np.all(np.isfinite(raw.position), axis=1)
    spread = np.max(np.linalg.norm(p.anchors, axis=2), axis=1)  # reference-centred
    extent = spread + np.linalg.norm(p.x0, axis=1) + 1.0
    with np.errstate(invalid="ignore"):
        ok &= np.linalg.norm(raw.position, axis=1) <= RUNAWAY_FACTOR * extent
    pos = np.where(ok[:, None], raw.position, 1.0)
    idx = np.flatnonzero(ok)
    cost = np.full(p.n_trials, np.nan)
    if idx.size and raw.cost is not None and raw.normal is not None:
        ok[idx] = identifiable(unpack(raw.normal[idx]))
        cost[idx] = raw.cost[idx]
    elif idx.size:
        final = evaluate(p, idx, pos[idx])
        ok[idx] = identifiable(unpack(final.normal))
        cost[idx] = final.cost
    cost[~ok] = np.nan
    position = np.where(ok[:, None], pos + p.origin, np.nan)
    converged = ok & raw.converged
    iterations = np.asarray(raw.iterations, dtype=int)
    return Solution(
        position=position,
        converged=converged,
        iterations=iterations,
        cost=cost,
        n_excluded=n_excl,
    )
