r"""Pairwise TDoA: range differences between arbitrary anchor pairs.

A deployed system measures range differences between whatever anchor pairs its protocol
pairs up, not a star against one reference: consecutive anchors (UWB "TDoA2"), arbitrary
ordered pairs ("TDoA3"), several values of one pair in a window. For :math:`K` pairs
:math:`(i_k, j_k)` among :math:`M` anchors,

.. math:: \mathbf{d} = B\,\mathbf{r} + \mathbf{e}, \qquad
          d_k = \lVert\mathbf{p} - \mathbf{a}_{j_k}\rVert
              - \lVert\mathbf{p} - \mathbf{a}_{i_k}\rVert,

with :math:`B` the :math:`K \times M` incidence matrix (+1 at :math:`j_k`, -1 at :math:`i_k`).
Two error models, as the data say:

*Per-node errors* (``range_std``, :math:`s_m`): each anchor's arrival time carries its own
error, so :math:`\operatorname{cov}\mathbf{d} = B\,\operatorname{diag}(s^2)B^T`; pairs that share
an anchor are correlated and a redundant set (more pairs than independent ones) has a
singular covariance. The weighted least-squares cost with the pseudo-inverse depends on the
data only through the least-squares star differences :math:`\hat{\mathbf{s}} = A^+\mathbf{d}`
(:math:`A` is :math:`B` without the reference's column): the component of :math:`\mathbf{d}`
outside the column space of :math:`B` is invisible to :math:`C^+`, and
:math:`A^T (A C_\star A^T)^+ A = C_\star^{-1}` for the star covariance :math:`C_\star`. So a
connected pair set is *exactly* the star problem of its anchors with the values
:math:`\hat{\mathbf{s}}`, and every registered star solver (compiled or a plugin) solves it.

*Per-pair errors* (``pair_std``, :math:`s_k`): each value comes from its own packets, so
:math:`\operatorname{cov}\mathbf{d} = \operatorname{diag}(s_k^2)`. The compiled pairwise kernel
(:mod:`hexloc.solvers._pairs_jit`) solves it: least squares (``gauss_newton``/``lm``), the
M-estimators ``huber`` and ``tukey`` (each row its own residual, so one multipath row is
down-weighted alone), and fault detection and exclusion (``fde``) on the rows; ``gd`` and
Chan & Ho (``chan``, ``chan_altitude``) run on the weighted star values that a connected
pair set is a sufficient statistic for (:mod:`hexloc.solvers._pairs_methods`).

The Jacobian row of pair :math:`k` is :math:`(\mathbf{u}_{j_k} - \mathbf{u}_{i_k})^T`, the
bound :func:`hexloc.bounds.tdoa_crlb_pairs`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hexloc._pairs import _batch, _inputs, _model

__all__ = ["PAIR_METHODS", "PairSolution", "reduce_to_star", "solve_pairs"]

#: Methods of the per-pair-error kernel and their loss codes.
PAIR_METHODS = {"gauss_newton": 0, "lm": 0, "huber": 1, "tukey": 2, "fde": 3}

#: Methods solved on per-pair errors outside the kernel, with their options and defaults
#: (:mod:`hexloc.solvers._pairs_methods`).
OTHER_PAIR_METHODS = {
    "gd": {"max_iter": 1000, "gtol": 1e-10, "c1": 1e-4, "alpha_range": (1e-3, 1e3)},
    "chan": {"n_reweight": 3},
    "chan_altitude": {"n_reweight": 3},
}

#: Options of the per-pair kernel and their defaults.
PAIR_OPTIONS = {
    "max_iter": 100,
    "xtol": 1e-9,
    "huber_k": 1.345,
    "tukey_c": 4.685,
    "alpha": 0.01,
    "lambda_max": 1e10,
}


@dataclass(frozen=True)
class PairSolution:
    """Result of :func:`solve_pairs`: the fields of :class:`hexloc.solvers.Solution` and
    what a localizer reports per fix.

    Attributes
    ----------
    position : ndarray, [T, 3]
        Estimate; NaN where there is none. [m]
    converged : ndarray of bool, [T]
        Stopping rule met and the problem identifiable at the estimate.
    iterations : ndarray of int, [T]
    cost : ndarray, [T]
        The objective at ``position`` (the final loss for robust methods). [-]
    n_excluded : ndarray of int, [T]
        Rows excluded (``fde``) or down-weighted below one half (``huber``, ``tukey``).
    covariance : ndarray, [T, 3, 3]
        Gauss-Newton covariance at the estimate, the inverse of :math:`J^T W J` with the
        final robust weights (refused rows carry no information). [m^2]
    row_weight : ndarray, [T, K]
        Final weight of each row in [0, 1] (1 for least squares, 0 for unused or excluded
        rows).
    residual : ndarray, [T, K]
        Measured minus modelled range difference at the estimate (NaN for unused rows). [m]
    """

    position: NDArray[np.float64]
    converged: NDArray[np.bool_]
    iterations: NDArray[np.int_]
    cost: NDArray[np.float64]
    n_excluded: NDArray[np.int_]
    covariance: NDArray[np.float64]
    row_weight: NDArray[np.float64]
    residual: NDArray[np.float64]


def _pair_graph(pi, pj, used, m_n):
    """Per trial: the anchors in a used pair [T, M], the number of unconnected groups they
    form [T] (0 without used rows) and the reference, the anchor in the most pairs [T]."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    t_n = pi.shape[0]
    rows = np.arange(t_n)[:, None]
    deg = np.zeros((t_n, m_n))
    np.add.at(deg, (np.broadcast_to(rows, pi.shape)[used], pi[used]), 1.0)
    np.add.at(deg, (np.broadcast_to(rows, pj.shape)[used], pj[used]), 1.0)
    node_used = deg > 0
    # groups: connected components of the block-diagonal graph of all trials
    off = (np.arange(t_n) * m_n)[:, None]
    gi, gj = (pi + off)[used], (pj + off)[used]
    graph = coo_matrix((np.ones(gi.size), (gi, gj)), shape=(t_n * m_n, t_n * m_n))
    _, labels = connected_components(graph, directed=False)
    srt = np.sort(np.where(node_used, labels.reshape(t_n, m_n), -1), axis=1)
    new = (srt[:, 1:] != srt[:, :-1]) & (srt[:, 1:] >= 0)
    groups = new.sum(axis=1) + (srt[:, 0] >= 0)
    return node_used, groups, np.argmax(deg, axis=1)


def reduce_to_star(
    anchors: ArrayLike,
    pairs: ArrayLike,
    range_diff: ArrayLike,
    range_std: ArrayLike,
    mask: ArrayLike | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_],
           NDArray[np.int_], NDArray[np.int_]]:  # fmt: skip
    r"""The star problem that a pair set with independent per-node errors is equal to.

    Each trial's used pairs must connect their anchors (one group); the reference is the
    anchor in the most pairs, and the star values are the least-squares solution
    :math:`\hat{\mathbf{s}} = A^+\mathbf{d}` of the pair equations
    :math:`d_k = s_{j_k} - s_{i_k}`, :math:`s_{ref} = 0`.

    Parameters
    ----------
    anchors : array_like, [T, M, 3]
        Anchor positions. [m]
    pairs : array_like of int, [T, K, 2] or [K, 2]
        ``(i, j)`` per row: ``range_diff = |p - a_j| - |p - a_i|``.
    range_diff : array_like, [T, K]
        Measured range differences. [m]
    range_std : array_like, [T, M]
        Each anchor's own range-error std. [m]
    mask : array_like of bool, [T, K], optional
        Used rows.

    Returns
    -------
    anchors_star : ndarray, [T, M, 3]
        Anchors reordered, the reference first; unused anchors last (masked). [m]
    range_diff_star : ndarray, [T, M-1]
        :math:`r_n - r_{ref}` of the reordered anchors 1..M-1. [m]
    range_std_star : ndarray, [T, M]
        ``range_std`` reordered. [m]
    mask_star : ndarray of bool, [T, M]
        Anchors in at least one used pair.
    order : ndarray of int, [T, M]
        ``anchors_star[t] = anchors[t, order[t]]``.
    groups : ndarray of int, [T]
        Number of unconnected groups among each trial's used anchors (1 is required for the
        reduction to be exact; 0 for a trial without used rows).
    """
    anchors, pi, pj, d, used = _inputs(anchors, pairs, range_diff, mask)
    t_n, m_n, _ = anchors.shape
    range_std = _batch("range_std", range_std, (t_n, m_n))
    rows = np.arange(t_n)[:, None]
    node_used, groups, ref = _pair_graph(pi, pj, used, m_n)
    # Laplacian L = B^T B and B^T d over the used rows
    b = np.zeros((t_n, pi.shape[1], m_n))
    kk = np.arange(pi.shape[1])[None, :]
    b[rows, kk, pj] += used
    b[rows, kk, pi] -= used
    lap = np.swapaxes(b, 1, 2) @ b
    rhs = np.einsum("tkm,tk->tm", b, np.where(used, d, 0.0))
    fix = ~node_used.copy()
    fix[np.arange(t_n), ref] = True
    lap = np.where(fix[:, :, None] | fix[:, None, :], 0.0, lap)
    lap[:, np.arange(m_n), np.arange(m_n)] += fix
    rhs = np.where(fix, 0.0, rhs)
    ok = groups == 1
    lap[~ok] = np.eye(m_n)
    s = np.linalg.solve(lap, rhs[..., None])[..., 0]
    key = np.where(node_used, 1, 2)
    key[np.arange(t_n), ref] = 0
    order = np.argsort(key, axis=1, kind="stable")
    a_star = np.take_along_axis(anchors, order[..., None], axis=1)
    s_star = np.take_along_axis(s, order, axis=1)
    std_star = np.take_along_axis(range_std, order, axis=1)
    mask_star = np.take_along_axis(node_used, order, axis=1)
    return a_star, s_star[:, 1:], std_star, mask_star, order, groups


def solve_pairs(
    method: str,
    anchors: ArrayLike,
    pairs: ArrayLike,
    range_diff: ArrayLike,
    *,
    range_std: ArrayLike | None = None,
    pair_std: ArrayLike | None = None,
    x0: ArrayLike,
    altitude: ArrayLike | None = None,
    altitude_std: float | ArrayLike | None = None,
    mask: ArrayLike | None = None,
    **options: object,
) -> PairSolution:
    r"""Estimate positions from range differences between arbitrary anchor pairs.

    Parameters
    ----------
    method : str
        With ``range_std``: any registered solver (the pair set is reduced exactly to its
        star problem, see :func:`reduce_to_star`). With ``pair_std`` (or neither, which
        means equal per-pair errors): ``"gauss_newton"`` (``"lm"``), ``"huber"``,
        ``"tukey"`` (least squares, then Huber, then Tukey from the Huber estimate),
        ``"fde"``, ``"gd"`` or ``"chan"`` (``"chan_altitude"``; on the weighted star values
        the pairs are a sufficient statistic for, see
        :mod:`hexloc.solvers._pairs_methods`).
    anchors : array_like, [T, M, 3] or [M, 3]
        Anchor positions. [m]
    pairs : array_like of int, [T, K, 2] or [K, 2]
        ``(i, j)`` per row, meaning ``range_diff = |p - a_j| - |p - a_i|``.
    range_diff : array_like, [T, K]
        Measured range differences. [m]
    range_std : array_like, [T, M], optional
        Independent per-anchor range errors (pairs sharing an anchor are correlated). [m]
    pair_std : array_like, [T, K], optional
        Independent per-row errors. [m]
    x0 : array_like, [T, 3]
        Start point. [m]
    altitude : array_like, [T], optional
        Height prior :math:`(z - h)^2/\sigma_h^2` (under Huber's loss for ``huber`` and
        ``tukey``, never Tukey's). [m]
    altitude_std : float or array_like [T], optional
        Its std; required with ``altitude``. [m]
    mask : array_like of bool, [T, K], optional
        Used rows.
    **options
        Star solvers: their own options. Per-pair kernel: ``max_iter`` (100, per stage),
        ``xtol`` (1e-9, relative step), ``huber_k`` (1.345), ``tukey_c`` (4.685, both in
        units of the row's std), ``alpha`` (0.01, the fault test's false-alarm
        probability), ``lambda_max``.

    Returns
    -------
    PairSolution
        Without a trial axis if ``anchors`` had none.

    Raises
    ------
    ValueError
        On a wrong shape, an anchor index out of range or ``i == j`` in a used row, both or
        a non-positive error std, a method the error model cannot use, or (with
        ``range_std``) a trial whose used pairs fall into unconnected groups.
    """
    single = np.ndim(anchors) == 2
    if single:
        anchors = np.asarray(anchors, dtype=float)[None]
        pairs = np.asarray(pairs)[None] if np.ndim(pairs) == 2 else pairs
        range_diff = np.asarray(range_diff, dtype=float)[None]
        x0 = np.asarray(x0, dtype=float)[None]
        range_std = None if range_std is None else np.asarray(range_std, dtype=float)[None]
        pair_std = None if pair_std is None else np.asarray(pair_std, dtype=float)[None]
        mask = None if mask is None else np.asarray(mask, dtype=bool)[None]
        altitude = None if altitude is None else np.atleast_1d(np.asarray(altitude, float))
    if range_std is not None and pair_std is not None:
        raise ValueError("give range_std (per-anchor errors) or pair_std (per-row), not both")
    if (altitude is None) != (altitude_std is None):
        raise ValueError("altitude and altitude_std must be given together")
    if range_std is not None:
        from hexloc.solvers._solve import solve as star_solve  # the registry's solvers

        sol = _solve_node_errors(star_solve, method, anchors, pairs, range_diff, range_std, x0,
                                 altitude, altitude_std, mask, options)  # fmt: skip
    else:
        sol = _solve_pair_errors(method, anchors, pairs, range_diff, pair_std, x0, altitude,
                                 altitude_std, mask, options)  # fmt: skip
    if single:
        sol = PairSolution(*(np.asarray(getattr(sol, f))[0] for f in sol.__dataclass_fields__))
    return sol


def _solve_node_errors(solve, method, anchors, pairs, range_diff, range_std, x0, altitude,
                       altitude_std, mask, options):  # fmt: skip
    from hexloc.bounds import tdoa_crlb

    a_star, rd_star, std_star, mask_star, _, groups = reduce_to_star(
        anchors, pairs, range_diff, range_std, mask
    )
    split = np.flatnonzero(groups > 1)
    if split.size:
        raise ValueError(
            f"the used pairs of trial {split[0]} fall into {groups[split[0]]} unconnected "
            "groups of anchors; with per-anchor errors (range_std) every pair must connect "
            "to the others (or give per-row errors, pair_std)"
        )
    sol = solve(method, a_star, rd_star, range_std=std_star, x0=x0, altitude=altitude,
                altitude_std=altitude_std, mask=mask_star, **options)  # fmt: skip
    anchors_, pi, pj, d, used = _inputs(anchors, pairs, range_diff, mask)
    pos = np.where(np.isfinite(sol.position), sol.position, 0.0)
    # the star problem's bound at the estimate: the same information as the pairs'
    cov = tdoa_crlb(a_star, pos, std_star, altitude_std=altitude_std, mask=mask_star)
    cov[~np.all(np.isfinite(sol.position), axis=1)] = np.nan
    h, _ = _model(anchors_, pi, pj, pos)
    resid = np.where(used & np.isfinite(sol.position[:, :1]), d - h, np.nan)
    n_ex = sol.n_excluded if sol.n_excluded is not None else np.zeros(len(pos), dtype=int)
    return PairSolution(
        position=sol.position,
        converged=sol.converged,
        iterations=sol.iterations,
        cost=sol.cost,
        n_excluded=np.asarray(n_ex, dtype=int),
        covariance=cov,
        row_weight=used.astype(float),
        residual=resid,
    )


def _row_inputs(anchors, pairs, range_diff, pair_std, x0, mask):
    """The inputs of a solve with per-row errors, checked: anchors, pair indices, values,
    the used rows (finite values and anchors), the rows' stds and the start."""
    anchors, pi, pj, d, used = _inputs(anchors, pairs, range_diff, mask)
    t_n, k_n = d.shape
    std = np.ones((t_n, k_n)) if pair_std is None else _batch("pair_std", pair_std, (t_n, k_n))
    if np.any(used & ~(std > 0)):
        raise ValueError("pair_std must be positive and finite in every used row")
    x0 = _batch("x0", x0, (t_n, 3))
    t = np.arange(t_n)[:, None]
    used &= np.isfinite(d) & np.isfinite(std)
    used &= np.all(np.isfinite(anchors[t, pi]), -1) & np.all(np.isfinite(anchors[t, pj]), -1)
    return anchors, pi, pj, d, used, std, x0


def _solve_pair_errors(method, anchors, pairs, range_diff, pair_std, x0, altitude, altitude_std,
                       mask, options):  # fmt: skip
    from scipy.special import gammainccinv

    from hexloc.solvers._core import RUNAWAY_FACTOR
    from hexloc.solvers._pairs_jit import pairs_kernel

    if method in OTHER_PAIR_METHODS:
        return _solve_pair_errors_other(method, anchors, pairs, range_diff, pair_std, x0,
                                        altitude, altitude_std, mask, options)  # fmt: skip
    if method not in PAIR_METHODS:
        raise ValueError(
            f"solver {method!r} takes pairs with per-anchor errors (range_std) only; with "
            f"per-row errors use one of {sorted([*PAIR_METHODS, *OTHER_PAIR_METHODS])}"
        )
    for key in options:
        if key not in PAIR_OPTIONS:
            raise ValueError(
                f"solver {method!r} on pairs has no option {key!r} (it takes {list(PAIR_OPTIONS)})"
            )
    opt = {**PAIR_OPTIONS, **options}
    if isinstance(opt["max_iter"], bool) or int(opt["max_iter"]) < 1:  # type: ignore[arg-type]
        raise ValueError(f"solver option max_iter = {opt['max_iter']!r} must be an integer >= 1")
    anchors, pi, pj, d, used, std, x0 = _row_inputs(anchors, pairs, range_diff, pair_std, x0,
                                                    mask)  # fmt: skip
    t_n, k_n = d.shape
    has_alt = altitude is not None
    if has_alt:
        h = _batch("altitude", altitude, (t_n,))
        sh = _batch("altitude_std", altitude_std, (t_n,))
        alt_ok = np.isfinite(h) & np.isfinite(sh) & (sh > 0)
    # centre each trial on its used anchors, for conditioning
    t = np.arange(t_n)[:, None]
    w_a = np.zeros(anchors.shape[:2])
    np.add.at(w_a, (np.broadcast_to(t, pi.shape)[used], pi[used]), 1.0)
    np.add.at(w_a, (np.broadcast_to(t, pj.shape)[used], pj[used]), 1.0)
    clean = np.where(np.isfinite(anchors), anchors, 0.0)
    n_w = np.maximum(w_a.sum(1, keepdims=True), 1.0)
    origin = (clean * w_a[..., None]).sum(1) / n_w
    origin[:, 2] = 0.0  # heights stay as they are (the altimeter's frame)
    good_x0 = np.all(np.isfinite(x0), axis=1)
    c = np.ascontiguousarray
    dof_max = k_n + 2
    thr = 2.0 * gammainccinv(np.maximum(np.arange(dof_max), 1) / 2.0, float(opt["alpha"]))  # type: ignore[arg-type]
    wts = np.where(used, 1.0 / np.where(used, std, 1.0) ** 2, 0.0)
    alt_in = np.where(alt_ok, h, 0.0) if has_alt else np.zeros(t_n)
    alt_w = np.where(alt_ok, 1.0 / np.where(alt_ok, sh, 1.0) ** 2, 0.0) if has_alt else alt_in

    def run(rows: NDArray[np.int_], start: NDArray[np.float64]) -> tuple:
        return pairs_kernel(
            c((clean - origin[:, None, :])[rows]),
            c(pi[rows]),
            c(pj[rows]),
            c(np.where(used, d, 0.0)[rows]),
            c(wts[rows]),
            c((used & good_x0[:, None])[rows]),
            c(start),
            has_alt,
            c(alt_in[rows]),
            c(alt_w[rows]),
            PAIR_METHODS[method],
            float(opt["huber_k"]),  # type: ignore[arg-type]
            float(opt["tukey_c"]),  # type: ignore[arg-type]
            thr,
            3 if has_alt else 4,
            int(opt["max_iter"]),  # type: ignore[call-overload]
            float(opt["xtol"]),  # type: ignore[arg-type]
            float(opt["lambda_max"]),  # type: ignore[arg-type]
            RUNAWAY_FACTOR,
            1e-10,
        )

    every = np.arange(t_n)
    out = list(run(every, np.where(good_x0[:, None], x0 - origin, 0.0)))
    # A start far from the anchors can leave a solve in a valley that runs outwards (a
    # misweighted or inconsistent problem): such trials start again from the centre of
    # their anchors (at the altimeter's height) and keep whichever answer is better.
    again = np.flatnonzero(good_x0 & ~(out[0 + 7] & out[1]))
    if again.size:
        centre = np.zeros((again.size, 3))
        centre[:, 2] = (clean[again] * w_a[again, :, None]).sum(1)[:, 2] / n_w[again, 0]
        if has_alt:
            centre[:, 2] = np.where(alt_ok[again], alt_in[again], centre[:, 2])
        retry = run(again, centre)
        better = (retry[7] & retry[1]) | (~out[7][again] & retry[7])
        better |= retry[7] & out[7][again] & (retry[3] < out[3][again])
        take = again[better]
        for n in range(len(out)):
            out[n][take] = retry[n][better]
        out[2][again] += retry[2]
    pos, conv, iters, cost, normal, row_w, resid, checked = out
    ok = checked & good_x0
    position = np.where(ok[:, None], pos + origin, np.nan)
    n_info = np.empty((t_n, 3, 3))
    idx = [(0, 1, 2), (1, 3, 4), (2, 4, 5)]
    for r in range(3):
        for q in range(3):
            n_info[:, r, q] = normal[:, idx[r][q]]
    # a normal matrix that is not numerically full rank (too few rows left for the
    # unknowns) has no covariance: such a fix is reported, unconverged, without one
    eig = np.linalg.eigvalsh(np.where(np.isfinite(n_info), n_info, 0.0))
    ok &= eig[:, 0] > 1e-12 * np.maximum(eig[:, 2], 1e-300)
    cov = np.full((t_n, 3, 3), np.nan)
    if ok.any():
        cov[ok] = np.linalg.inv(n_info[ok])
    excluded = (row_w < 0.5) & used if method != "gauss_newton" and method != "lm" else used & False
    return PairSolution(
        position=position,
        converged=ok & conv,
        iterations=iters.astype(int),
        cost=np.where(ok, cost, np.nan),
        n_excluded=excluded.sum(axis=1).astype(int),
        covariance=cov,
        row_weight=np.where(ok[:, None], row_w, 0.0),
        residual=np.where(ok[:, None], resid, np.nan),
    )


def _solve_pair_errors_other(method, anchors, pairs, range_diff, pair_std, x0, altitude,
                             altitude_std, mask, options):  # fmt: skip
    """``gd`` and Chan & Ho on per-pair errors (:mod:`hexloc.solvers._pairs_methods`)."""
    from hexloc.solvers._pairs_methods import chan_pairs, gd_pairs, pair_cost

    defaults = OTHER_PAIR_METHODS[method]
    for key in options:
        if key not in defaults:
            raise ValueError(
                f"solver {method!r} on pairs has no option {key!r} (it takes {list(defaults)})"
            )
    opt = {**defaults, **options}
    for key, low in (("max_iter", 1), ("n_reweight", 0)):
        v = opt.get(key, low)
        if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < low:
            raise ValueError(f"solver option {key} = {v!r} must be an integer >= {low}")
    if method == "chan_altitude" and altitude is None:
        raise ValueError("method 'chan_altitude' needs altitude and altitude_std")
    anchors, pi, pj, d, used, std, x0 = _row_inputs(anchors, pairs, range_diff, pair_std, x0,
                                                    mask)  # fmt: skip
    t_n = d.shape[0]
    w = np.where(used, 1.0 / np.where(used, std, 1.0) ** 2, 0.0)
    if altitude is not None:
        h = _batch("altitude", altitude, (t_n,))
        sh = _batch("altitude_std", altitude_std, (t_n,))
        alt_ok = np.isfinite(h) & np.isfinite(sh) & (sh > 0)
        alt = np.where(alt_ok, h, 0.0)
        alt_w = np.where(alt_ok, 1.0 / np.where(alt_ok, sh, 1.0) ** 2, 0.0)
    else:
        alt, alt_w = np.zeros(t_n), np.zeros(t_n)
    clean = np.where(np.isfinite(anchors), anchors, 0.0)
    _, groups, ref = _pair_graph(pi, pj, used, anchors.shape[1])
    connected = groups == 1
    # centre each trial on its reference anchor, for conditioning (heights as they are)
    origin = clean[np.arange(t_n), ref].copy()
    origin[:, 2] = 0.0
    a = clean - origin[:, None, :]
    x0c = x0 - origin
    good_x0 = np.all(np.isfinite(x0), axis=1)

    def closed_form():
        return chan_pairs(a, pi, pj, d, w, np.where(good_x0[:, None], x0c, 0.0), alt, alt_w,
                          ref, connected, n_reweight=int(opt.get("n_reweight", 3)))[0]  # fmt: skip

    if method == "gd":
        pos, conv, iters = gd_pairs(
            a, pi, pj, d, w, np.where(good_x0[:, None], x0c, np.nan), alt, alt_w, closed_form,
            max_iter=int(opt["max_iter"]), gtol=float(opt["gtol"]), c1=float(opt["c1"]),
            alpha_range=opt["alpha_range"],
        )  # fmt: skip
        conv &= good_x0
    else:
        pos = closed_form()
        conv = np.all(np.isfinite(pos), axis=1)
        iters = np.where(conv, 2, 0)
    fin = np.all(np.isfinite(pos), axis=1)
    safe = np.where(fin[:, None], pos, 0.0)
    cost, _, normal = pair_cost(a, pi, pj, d, w, alt, alt_w, safe)
    # identifiable at the estimate: the information matrix is well conditioned
    eig = np.linalg.eigvalsh(np.where(fin[:, None, None], normal, np.eye(3)))
    ident = fin & (eig[:, 0] > 1e-12 * np.maximum(eig[:, 2], 1e-300))
    cov = np.full((t_n, 3, 3), np.nan)
    if ident.any():
        cov[ident] = np.linalg.inv(normal[ident])
    position = np.where(fin[:, None], pos + origin, np.nan)
    h_mod, _ = _model(anchors, pi, pj, np.where(fin[:, None], position, 0.0))
    return PairSolution(
        position=position,
        converged=conv & ident,
        iterations=np.asarray(iters, dtype=int),
        cost=np.where(fin, cost, np.nan),
        n_excluded=np.zeros(t_n, dtype=int),
        covariance=cov,
        row_weight=np.where(fin[:, None], used.astype(float), 0.0),
        residual=np.where(fin[:, None] & used, d - h_mod, np.nan),
    )
