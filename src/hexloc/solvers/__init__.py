r"""Batched TDoA position solvers, selected by name.

All solvers take the same inputs (a batch of trials with a padded node axis and a mask),
minimise or approximate the minimiser of the same weighted least-squares cost (see
:mod:`hexloc.solvers._core`) and return a :class:`Solution`. There is no Python loop over
trials on a hot path: the compiled solvers (numba, the default) loop over trials and over
each trial's used nodes in machine code; the numpy reference implementations loop over
iterations with converged trials frozen.

Registered methods (:func:`register` adds more, see :mod:`hexloc.solvers._registry` for the
contract a solver function follows):

``"gauss_newton"`` (alias ``"lm"``)
    Gauss-Newton with Levenberg-Marquardt damping, :mod:`hexloc.solvers.gauss_newton`.
    Compiled by default (``backend="numba"``), ``backend="numpy"`` the reference.
``"gd"``
    The paper's solver: Jacobi-preconditioned gradient descent with Barzilai-Borwein steps
    and Armijo backtracking, :mod:`hexloc.solvers.gd`. Compiled by default, as above.
``"chan"``
    Chan & Ho's two-stage weighted closed form; altitude-aided when an altimeter reading is
    given, plain 3-D otherwise, :mod:`hexloc.solvers.chan`.
``"chan_altitude"``
    The altitude-aided Chan & Ho estimator; requires the altimeter.
``"pseudorange"``, ``"huber"``, ``"tukey"``, ``"fde"``
    Weighted least squares on the pseudo-range form (every node its own residual and a
    common offset) and its robust variants against NLOS bias: Huber and Tukey
    M-estimates, chi-square fault detection and exclusion; :mod:`hexloc.solvers.robust`.
    Compiled. Their :attr:`Solution.n_excluded` counts the nodes each down-weighted or
    dropped.

Every returned position is checked afterwards: a trial whose Fisher information at the
solution is not numerically full rank (:func:`hexloc.bounds.identifiable`), or whose inputs
were unusable (see :func:`hexloc.solvers._core.prepare`), gets a NaN position and
``converged=False``; the other trials of the batch are unaffected.
"""

from __future__ import annotations

from hexloc import _lazy
from hexloc.solvers._core import RUNAWAY_FACTOR, TdoaProblem
from hexloc.solvers._registry import SOLVERS, RawResult, SolverFunc, available, get, register
from hexloc.solvers._solve import (
    MAX_ITERATIONS,
    MAX_TOLERANCE,
    Solution,
    check_options,
    kernels,
    solve,
    warm_up,
    warm_up_prepare,
)

__all__ = [
    "MAX_ITERATIONS",
    "MAX_TOLERANCE",
    "RUNAWAY_FACTOR",
    "SOLVERS",
    "RawResult",
    "Solution",
    "SolverFunc",
    "TdoaProblem",
    "available",
    "check_options",
    "get",
    "kernels",
    "register",
    "solve",
    "warm_up",
    "warm_up_prepare",
]

# Registration happens on import of the solver modules (they import only _registry and
# _core, never this module, so there is no import cycle; solve_pairs calls _solve.solve).
from hexloc.solvers import chan, gauss_newton, gd, robust
from hexloc.solvers.pairs import PairSolution, solve_pairs

__all__ += ["PairSolution", "chan", "gauss_newton", "gd", "robust", "solve_pairs"]

# A module added to this folder registers its entries when it is imported: import it too.
_lazy.register_all(__name__, __path__)
