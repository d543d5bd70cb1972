r"""The solver registry: names to solver functions, and what a solver function must do.

A solver is a function registered with :func:`register`, the same decorator hexloc's own
solvers use::

    import numpy as np
    from hexloc.solvers import RawResult, TdoaProblem, register

    @register("my_solver", "my_alias")
    def my_solver(p: TdoaProblem, *, max_iter: int = 50, xtol: float = 1e-8) -> RawResult:
        x = p.x0.copy()                     # [T, 3] reference-centred starting point
        ...                                 # batched over the trial axis, no loop over trials
        return RawResult(position=x, converged=np.ones(p.n_trials, bool),
                         iterations=np.zeros(p.n_trials, int))

Contract of a solver function ``f(p, **options) -> RawResult``:

* ``p`` is a :class:`hexloc.solvers._core.TdoaProblem`: a validated batch of trials in
  reference-centred coordinates (each trial's reference node is its origin), with a padded
  node axis, the mask of used nodes, the Sherman-Morrison weights of the range-difference
  covariance and ``p.valid`` (trials worth solving). The solver must not modify it.
* Options are keyword-only parameters with defaults; their names and defaults are the
  solver's configuration schema (the experiment config checks option names and types
  against the signature). :func:`hexloc.solvers.solve` rejects an unknown option, a
  ``max_iter`` below 1 and a tolerance (``xtol``, ``ftol``, ``gtol``) that is not a finite,
  non-negative number before the solver is called.
* The solver returns a :class:`RawResult` with reference-centred positions ``[T, 3]`` (any
  value for trials with ``p.valid`` false), its own converged flags and iteration counts.
  :func:`hexloc.solvers.solve` then checks every position (run-away and identifiability at
  the solution), computes the cost, shifts back to world coordinates and returns a
  :class:`hexloc.solvers.Solution`; the solver need not do any of that.
* Optionally ``cost`` and ``normal`` (the cost and packed Gauss-Newton matrix at the
  returned position) save the final evaluation; ``checked`` says the solver already applied
  the run-away and identifiability checks (compiled solvers do it inside their kernel);
  ``n_excluded`` is the per-trial number of nodes a robust solver down-weighted or dropped.

Registration is global to the process (the only global state of the core); a plugin file
that registers a solver is imported in every worker process.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hexloc._registry import Registry, keyword_options, same_object

__all__ = ["SOLVERS", "RawResult", "SolverFunc", "available", "get", "register"]


@dataclass(frozen=True)
class RawResult:
    """What a registered solver returns: reference-centred positions and its own flags.

    Attributes
    ----------
    position : ndarray, [T, 3]
        Reference-centred estimate (anything for invalid trials). [m]
    converged : ndarray of bool, [T]
        Stopping rule met.
    iterations : ndarray of int, [T]
    cost, normal : ndarray, [T] and [T, 6], optional
        The cost and the packed Gauss-Newton matrix at ``position``, if the solver has
        them (saves re-evaluating them in the final checks).
    checked : ndarray of bool, [T], optional
        The solver applied the run-away and identifiability checks itself: True where the
        position passed them (``cost`` must then be given).
    n_excluded : ndarray of int, [T], optional
        Nodes the solver down-weighted or excluded (robust solvers).
    """

    position: NDArray[np.float64]
    converged: NDArray[np.bool_]
    iterations: NDArray[np.int_]
    cost: NDArray[np.float64] | None = None
    normal: NDArray[np.float64] | None = None
    checked: NDArray[np.bool_] | None = None
    n_excluded: NDArray[np.int_] | None = None


#: A solver function ``f(problem: TdoaProblem, **options) -> RawResult``.
SolverFunc = Callable[..., RawResult]

#: Name -> solver function (aliases map to the same function); options schema: the
#: function's keyword-only parameters.
SOLVERS: Registry[SolverFunc] = Registry(
    "solver",
    options=keyword_options,
    replaces=same_object,
    unknown="method must be one of {names}, got {name!r}",
    taken="solver name {name!r} is already registered",
)


def register(name: str, *aliases: str, **presentation: Any) -> Callable[[SolverFunc], SolverFunc]:
    """Decorator adding a solver ``f(problem, **options) -> RawResult`` to the registry.

    Parameters
    ----------
    name : str
        Registry name.
    *aliases : str
        Further names for the same solver.
    **presentation
        ``label``, ``marker``, ``colour``, ``size`` of its curves in figures
        (:class:`hexloc._registry.Presentation`).

    Raises
    ------
    ValueError
        If a name is already taken by another function.
    """
    return SOLVERS.register(name, *aliases, **presentation)


def get(name: str) -> SolverFunc:
    """The solver registered as ``name``.

    Raises
    ------
    ValueError
        On an unknown name (the message lists the registered ones).
    """
    return SOLVERS.lookup(name)


def available() -> list[str]:
    """Sorted registry names."""
    return SOLVERS.available()
