r"""Algorithm 1 of [1]_ ("RSSI-based optimum finder"): the number of nodes to use.

:func:`rssi_optimum_finder` returns the count per trial; :func:`rssi_optimum_finder_details`
the intermediate results of every step.

References
----------
.. [1] The paper of :mod:`hexloc.selection.objective` (Fang et al., "Lightweight Node
       Selection ..."), Algorithm 1 and Eqs. (15)-(28), numbered as there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hexloc import channel
from hexloc.selection.inputs import _check_d_rssi, _check_h
from hexloc.selection.objective import EtaSource, ObjectiveCurves, objective_curves

__all__ = ["Alg1Details", "rssi_optimum_finder", "rssi_optimum_finder_details"]


@dataclass(frozen=True)
class Alg1Details:
    """Diagnostics of :func:`rssi_optimum_finder_details`, per trial.

    Attributes
    ----------
    n_opt : ndarray of int, [T]
        Final count, rounded and clamped (what :func:`rssi_optimum_finder` returns).
    n_opt_raw : ndarray of int, [T]
        Step 3: number of :math:`T_2 < 0`.
    n_opt_compensated : ndarray of int, [T]
        Step 4: number of :math:`T_2^\\circ < 0`.
    t2_mean : ndarray, [T]
        :math:`\\overline{T_2}` over the kept nodes; its sign picks the branch of step 4.
    curves : ObjectiveCurves
        The curves, ``[T, N_m]``, on the kept, sorted RSSI distances.
    t2_compensated : ndarray, [T, N_m]
        :math:`T_2^\\circ`.
    """

    n_opt: NDArray[np.int64]
    n_opt_raw: NDArray[np.int64]
    n_opt_compensated: NDArray[np.int64]
    t2_mean: NDArray[np.float64]
    curves: ObjectiveCurves
    t2_compensated: NDArray[np.float64]


def _rssi_curves(
    d_sorted: NDArray, h: NDArray, table: EtaSource | None, mode: str
) -> ObjectiveCurves:
    """Algorithm 1, step 2, on distances already sorted and cut to N_m."""
    if table is None:
        table = channel.eta_bar_table(mode)
    d2d = np.sqrt(np.maximum(d_sorted**2 - h[:, None] ** 2, 0.0))
    return objective_curves(d2d, h, table=table, mode=mode)


def rssi_optimum_finder_details(
    d_rssi: ArrayLike,
    h: ArrayLike,
    *,
    n_max: int = 20,
    table: EtaSource | None = None,
    mode: str = "paper",
    n_min: int = 3,
    n_cap: int = 20,
) -> Alg1Details:
    r"""Algorithm 1 of [1]_ ("RSSI-based optimum finder") with its intermediate results.

    Per trial:

    1. sort :math:`d^R_n` ascending and keep the first :math:`N_m` = ``n_max`` (all ``M``
       if ``M < n_max``);
    2. :math:`d_{2D,n} = \sqrt{\max((d^R_n)^2 - h^2, 0)}`; :math:`\bar\eta` from the table
       (heights clipped into its range for the look-up, see :func:`objective_curves`);
       :math:`\phi_n`, :math:`\Phi_n`, :math:`T_{2,n}` (:func:`T2`, with the true
       :math:`\partial\phi/\partial d_{2D}`, the table's central-difference
       :math:`\bar\eta'` and forward differences of the sorted :math:`d_{2D}`,
       :func:`d2d_difference`, for :math:`d'_{2D}`);
    3. :math:`N_{opt} = |\{n \in [1, N_m] : T_{2,n} < 0\}|`;
    4. compensation for :math:`\eta` mismatch, with :math:`\overline{T_2}` the mean over
       :math:`n \in [1, N_m]`:

       .. math:: T_2^\circ = \begin{cases} T_2 - \overline{T_2} & \overline{T_2} > 0 \\
                 T_2 + |\overline{T_2}| & \text{otherwise} \end{cases}

       and :math:`N^\circ_{opt} = |\{n : T^\circ_{2,n} < 0\}|`. Note that both branches
       are the same operation, :math:`T_2 - \overline{T_2}` (for
       :math:`\overline{T_2} \le 0`, :math:`|\overline{T_2}| = -\overline{T_2}`): the step
       always centres :math:`T_2`, so :math:`N^\circ_{opt}` counts the values below the mean.
       It is implemented as printed;
    5. :math:`N_{opt} = \operatorname{round}(N_{opt}/2 + N^\circ_{opt}/2)`, **rounding half
       up** (``(N_opt + N_opt_c + 1) // 2``, as MATLAB's ``round`` does for these
       non-negative values; numpy's half-to-even would turn 4.5 into 4 but 5.5 into 6), then
       clamped to ``[n_min, n_cap]`` = [3, 20] by default (the paper's bounds).

    The result does not depend on the order of the nodes in ``d_rssi``.

    Parameters
    ----------
    d_rssi : array_like, [T, M]
        RSSI-based distance estimates :math:`d^R_n`, any order. [m]
    h : float or array_like, [T]
        Measured UAV height (altimeter). [m]
    n_max : int
        :math:`N_m`, the maximum number of references.
    table : callable ``(d2d, h) -> eta``, optional
        The :math:`\bar\eta` table; default :func:`hexloc.channel.eta_bar_table` of ``mode``.
    mode : {"paper", "3gpp"}
    n_min, n_cap : int
        Bounds of the final clamp. [nodes]

    Returns
    -------
    Alg1Details

    Raises
    ------
    ValueError
        If ``d_rssi`` is not ``(T, M)`` with finite non-negative values, fewer than
        ``max(n_min, 2)`` nodes are available, or the bounds are inconsistent.
    """
    d = _check_d_rssi(d_rssi)
    n_trials, m = d.shape
    hh = _check_h(h, n_trials)
    if not 1 <= n_min <= n_cap:
        raise ValueError(f"n_min = {n_min} and n_cap = {n_cap} must satisfy 1 <= n_min <= n_cap")
    n_keep = min(int(n_max), m)
    if n_keep < max(n_min, 2):
        raise ValueError(
            f"d_rssi has M = {m} nodes (n_max = {n_max}); at least {max(n_min, 2)} are needed"
        )
    d_sorted = np.sort(d, axis=-1)[:, :n_keep]
    curves = _rssi_curves(d_sorted, hh, table, mode)
    t2 = curves.T2
    n_raw = np.sum(t2 < 0, axis=-1)
    t2_mean = t2.mean(axis=-1)
    t2c = np.where((t2_mean > 0)[:, None], t2 - t2_mean[:, None], t2 + np.abs(t2_mean)[:, None])
    n_comp = np.sum(t2c < 0, axis=-1)
    n_opt = np.clip((n_raw + n_comp + 1) // 2, n_min, n_cap)
    return Alg1Details(
        n_opt=n_opt.astype(np.int64),
        n_opt_raw=n_raw.astype(np.int64),
        n_opt_compensated=n_comp.astype(np.int64),
        t2_mean=t2_mean,
        curves=curves,
        t2_compensated=t2c,
    )


def rssi_optimum_finder(
    d_rssi: ArrayLike,
    h: ArrayLike,
    *,
    n_max: int = 20,
    table: EtaSource | None = None,
    mode: str = "paper",
    n_min: int = 3,
    n_cap: int = 20,
) -> NDArray[np.int64]:
    r"""Number of nodes chosen by Algorithm 1 of [1]_, per trial.

    See :func:`rssi_optimum_finder_details` for the steps, the rounding rule (half up) and
    the clamp to ``[n_min, n_cap]``; the selected nodes are the returned number nearest by
    :math:`d^R`.

    Parameters
    ----------
    d_rssi : array_like, [T, M]
        RSSI-based distance estimates, any order; ``M < n_max`` uses all ``M``. [m]
    h : float or array_like, [T]
        Measured UAV height. [m]
    n_max : int
        :math:`N_m`.
    table : callable, optional
        :math:`\bar\eta(d_{2D}, h)`; default :func:`hexloc.channel.eta_bar_table`.
    mode : {"paper", "3gpp"}
    n_min, n_cap : int
        Final clamp, default the paper's [3, 20].

    Returns
    -------
    ndarray of int, [T]
    """
    return rssi_optimum_finder_details(
        d_rssi, h, n_max=n_max, table=table, mode=mode, n_min=n_min, n_cap=n_cap
    ).n_opt
