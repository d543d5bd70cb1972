r"""Greedy node selection by the trace of the TDoA position CRLB (``crlb_greedy``).

The criterion, :func:`hexloc.bounds.tdoa_crlb_trace`, is evaluated at the GPS guess with
the predicted range std; nodes are added one at a time from running sums, so a step costs
:math:`O(C)` per trial.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Annotated

import numpy as np
from numpy.typing import NDArray

from hexloc._validate import limits
from hexloc.bounds import _schur_sym, _sym_products, _trace_inv_sym
from hexloc.selection.inputs import (
    MAX_NODES,
    NodeCount,
    OptionalNodeCount,
    SelectionInputs,
    prefix_mask,
)
from hexloc.selection.selectors import Selector, _check_count_bounds, register

__all__ = ["WEAK_ALTITUDE_STD", "CrlbGreedySelector"]

#: Up to this many (trial, pair) evaluations, step 1 evaluates all pairs in one pass
#: (fewer calls); above it, one partner at a time (smaller temporaries). Same result. [-]
_ALL_PAIRS_MAX = 1 << 14

#: Vertical prior used by ``crlb_greedy`` when there is no altimeter, so that the 3-node
#: starting sets have a finite criterion (they are rank deficient without it). [m]
WEAK_ALTITUDE_STD = 1.0e3


@register("crlb_greedy", label="CRLB greedy", marker="^", size=8)
class CrlbGreedySelector(Selector):
    r"""Greedy selection minimising the trace of the TDoA position CRLB at the GPS guess.

    Geometry is evaluated at ``x0`` (the UAV does not know its true position) and the
    range-error std is the predicted one, ``inputs.range_std``; the criterion is
    :func:`hexloc.bounds.tdoa_crlb_trace`, with the altimeter prior :math:`1/\sigma_h^2` when
    ``inputs.altitude_std`` is set. Per trial:

    1. start from candidate 0 (the strongest RSSI, the reference) and the pair of other
       candidates that, with it, gives the smallest trace (all pairs are tried);
    2. add, one at a time, the candidate that reduces the trace most;
    3. stop when the relative gain :math:`(\mathrm{tr}_{k} - \mathrm{tr}_{k+1})/\mathrm{tr}_k`
       of the best addition falls below ``min_gain`` (but never below ``n_min`` nodes), or
       at ``n_cap`` nodes;
    4. if the ``n`` nearest candidates (``n`` the size reached) give a smaller trace than
       the greedy set, take them instead, so the result is never worse than the nearest-N
       rule of the same size on this criterion.

    Without an altimeter a weak vertical prior (std :data:`WEAK_ALTITUDE_STD` = 1 km) is
    added to :math:`J` throughout, so that the rank-2 three-node sets of step 1 have a
    finite, comparable criterion; it changes the trace of sets that fix the height by
    geometry negligibly. ``n_min`` then defaults to 4.

    Vectorised over trials; the loops run over the candidates (step 1) and the greedy
    steps (at most ``n_cap - 3``).

    Parameters
    ----------
    min_gain : float
        Relative trace reduction below which the greedy search stops. [-]
    n_min : int, optional
        Minimum size; default 3 with an altimeter, 4 without.
    n_cap : int
        Maximum size (clipped to C).
    """

    def __init__(
        self,
        min_gain: Annotated[float, limits(ge=0.0, lt=1.0)] = 0.02,
        n_min: OptionalNodeCount = None,
        n_cap: NodeCount = 20,
    ) -> None:
        if not 0 <= min_gain < 1:
            raise ValueError(f"crlb_greedy: min_gain = {min_gain!r} must be in [0, 1)")
        if n_min is not None:
            _check_count_bounds(n_min, n_cap)
        elif not 3 <= n_cap <= MAX_NODES:
            raise ValueError(f"crlb_greedy: n_cap = {n_cap} must be in [3, {MAX_NODES}]")
        self.min_gain, self.n_min, self.n_cap = float(min_gain), n_min, int(n_cap)

    def _select(self, inputs: SelectionInputs) -> NDArray[np.bool_]:
        inputs.require(self.name, "positions", "x0", "range_std")
        t, c = inputs.n_trials, inputs.n_candidates
        if c <= 3:
            return np.ones((t, c), dtype=bool)
        alt = inputs.altitude_std
        n_min = self.n_min if self.n_min is not None else (3 if alt is not None else 4)
        n_min = min(n_min, c)
        n_cap = min(self.n_cap, c)
        prior = 1.0 / (alt if alt is not None else WEAK_ALTITUDE_STD) ** 2
        diff = inputs.x0[:, None, :] - inputs.positions
        u = np.moveaxis(diff / np.linalg.norm(diff, axis=-1, keepdims=True), -1, 0)
        w = 1.0 / inputs.range_std**2  # [T, C]
        # w, w u and w u u^T stacked, so every step sums and indexes them at once
        wall = np.concatenate([w[None], w * u, w * _sym_products(u)])  # [10, T, C]
        rows = np.arange(t)

        # Step 1: reference + best pair (loop over the first partner i, all j > i at once).
        if t * (c - 1) * (c - 2) // 2 <= _ALL_PAIRS_MAX:
            best_tr, best_i, best_j = _best_pairs_at_once(wall, prior)
        else:
            best_tr, best_i, best_j = _best_pairs_by_partner(wall, prior)
        mask = np.zeros((t, c), dtype=bool)
        mask[:, 0] = True
        mask[rows, best_i] = True
        mask[rows, best_j] = True
        sums = wall[:, :, 0] + wall[:, rows, best_i] + wall[:, rows, best_j]  # [10, T]
        cur = best_tr
        count = np.full(t, 3)

        # Steps 2-3: greedy additions, on the trials still growing only.
        act = rows[count < n_cap]
        while act.size:
            sm = sums[:, act, None] + wall[:, act]
            tr = _trace_inv_sym(_schur_sym(sm[0], sm[1:4], sm[4:]), prior)
            tr[mask[act]] = np.inf
            k = np.argmin(tr, axis=1)
            val = tr[np.arange(act.size), k]
            prev = cur[act]
            with np.errstate(invalid="ignore", divide="ignore"):
                gain = np.where(np.isfinite(prev), (prev - val) / prev, 1.0)
            take = np.isfinite(val) & ((count[act] < n_min) | (gain >= self.min_gain))
            a, k = act[take], k[take]
            mask[a, k] = True
            sums[:, a] += wall[:, a, k]
            cur[a] = val[take]
            count[a] += 1
            act = a[count[a] < n_cap]

        # Step 4: never worse than the nearest-N set of the same size.
        near = prefix_mask(count, c)
        wn = np.where(near, w, 0.0)
        tr_near = _trace_inv_sym(
            _schur_sym(wn.sum(axis=-1), (wn * u).sum(axis=-1), (wn * _sym_products(u)).sum(-1)),
            prior,
        )
        use_near = tr_near < cur
        return np.where(use_near[:, None], near, mask)


def _best_pairs_by_partner(
    wall: NDArray[np.float64], prior: float
) -> tuple[NDArray[np.float64], NDArray[np.intp], NDArray[np.intp]]:
    """Step 1: per trial the partners ``i < j`` of the reference with the smallest trace
    and that trace (inf and ``i, j = 1, 2`` if none is finite). ``wall`` ``[10, T, C]``
    holds w, w u, w u u^T. Scans ``i = 1 .. C-2``, takes per ``i`` the first smallest ``j``
    (``argmin``: the first NaN if there is one) and keeps it if strictly smaller than the
    best so far."""
    t, c = wall.shape[1:]
    rows = np.arange(t)
    best_tr = np.full(t, np.inf)
    best_i = np.ones(t, dtype=np.intp)
    best_j = np.full(t, 2, dtype=np.intp)
    for i in range(1, c - 1):
        sm = wall[..., :1] + wall[..., i : i + 1] + wall[..., i + 1 :]
        tr = _trace_inv_sym(_schur_sym(sm[0], sm[1:4], sm[4:]), prior)  # [T, C-1-i]
        k = np.argmin(tr, axis=1)
        val = tr[rows, k]
        better = val < best_tr
        best_tr = np.where(better, val, best_tr)
        best_i = np.where(better, i, best_i)
        best_j = np.where(better, k + i + 1, best_j)
    return best_tr, best_i, best_j


@lru_cache(maxsize=32)
def _pair_index(c: int) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """The partner pairs ``(i, j)``, ``1 <= i < j < c``, i-major (read-only)."""
    i, j = np.triu_indices(c - 1, k=1)
    i, j = i + 1, j + 1
    i.flags.writeable = j.flags.writeable = False
    return i, j


def _best_pairs_at_once(
    wall: NDArray[np.float64], prior: float
) -> tuple[NDArray[np.float64], NDArray[np.intp], NDArray[np.intp]]:
    """:func:`_best_pairs_by_partner` with the traces of all pairs evaluated in one pass
    (the same sums and trace per pair), then the same choice: per ``i`` the first
    smallest ``j`` of an inf-padded ``[T, i, j]`` grid, NaN rows never kept, the first
    ``i`` with the smallest value."""
    t, c = wall.shape[1:]
    pi, pj = _pair_index(c)
    sm = wall[..., :1] + wall[..., pi] + wall[..., pj]  # [10, T, P]
    tr = _trace_inv_sym(_schur_sym(sm[0], sm[1:4], sm[4:]), prior)  # [T, P]
    grid = np.full((t, c - 2, c - 2), np.inf)  # [T, i-1, j-i-1]
    grid[:, pi - 1, pj - pi - 1] = tr
    k = np.argmin(grid, axis=2)  # per i, the first smallest j (or the first NaN)
    val = np.take_along_axis(grid, k[..., None], axis=2)[..., 0]  # [T, C-2]
    val = np.where(np.isnan(val), np.inf, val)  # an i whose best is NaN is never kept
    first = np.argmin(val, axis=1)  # the first i reaching the smallest value
    rows = np.arange(t)
    v = val[rows, first]
    better = v < np.inf
    return (
        np.where(better, v, np.inf),
        np.where(better, first + 1, 1),
        np.where(better, k[rows, first] + first + 2, 2),
    )
