"""The root finder behind :func:`hexloc.link.rssi_ranging`: the mean path-loss model at
fixed heights, and Chandrupatla's bracketing method, vectorised over links."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from hexloc import channel

_D2D_TABLE_MAX = 4000.0  # the channel's distance validity; the eta table clips there [m]
_XTOL = 1e-9  # bracket width on log(d3d) at which the root finder stops [-]
_FTOL = 1e-8  # path-loss residual at which the root finder stops [dB]


def _model_at_heights(
    h: NDArray[np.float64], fc: float, table: channel.EtaTable, mode: str
) -> tuple[Callable[..., NDArray[np.float64]], tuple[NDArray, NDArray]]:
    """:func:`mean_path_loss_model_db` at ``u = ln d3d`` for links of fixed heights ``h``
    ``[n]``, split into what depends on the height alone (computed here, once) and a
    function ``f(u, fl, ix)`` of the per-link rows of the returned arrays ``fl`` ``[n, 8]``
    and ``ix`` ``[n, 2]``, which a root finder subsets as it converges.

    Every element gets exactly the operations of :func:`mean_path_loss_model_db` with the
    default table calls (:meth:`hexloc.channel.EtaTable.__call__`,
    :func:`hexloc.channel.mean_path_loss_constant_db`), in the same order."""
    h_tab = channel._check_h(np.clip(h, *channel.height_range(mode)), mode)
    base0, base1, w, w1, d1_eta = table._prepare(h_tab)
    d1, p1 = channel.d1_p1(h_tab, mode=mode)
    a_los, a_nlos = channel._constant_terms_db(h_tab, channel._check_fc(fc), mode)
    fl = np.stack(np.broadcast_arrays(h**2, w, w1, d1_eta, d1, p1, a_los, a_nlos), axis=1)
    ix = np.stack([base0, base1], axis=1)

    def f(u: NDArray, fl: NDArray, ix: NDArray) -> NDArray:
        h2, w, w1, d1_eta, d1, p1, a_los, a_nlos = (fl[:, k] for k in range(8))
        d3d = np.exp(u)
        d2d = np.minimum(np.sqrt(np.maximum(d3d**2 - h2, 0.0)), _D2D_TABLE_MAX)
        eta = table._evaluate(
            (ix[:, 0], ix[:, 1], w, w1, d1_eta), np.minimum(d2d, channel._D2D_MAX)
        )
        p = channel._los_probability_d1_p1(d2d, d1, p1)
        a = a_nlos * (1.0 - p) + a_los * p
        return a + 10.0 * eta * np.log10(d3d)

    return f, (fl, ix)


def _solve_increasing(
    f: Callable[..., NDArray],
    a: NDArray,
    b: NDArray,
    fa: NDArray,
    fb: NDArray,
    *args: NDArray,
    xtol: float = _XTOL,
    ftol: float = _FTOL,
    max_iter: int = 200,
) -> NDArray:
    """Vectorised root of an increasing ``f(u, *args)`` on ``[a, b]``, elementwise (1-D).

    ``fa``, ``fb`` are ``f`` at ``a`` and ``b``. Chandrupatla's bracketing method
    (inverse quadratic interpolation where it is safe, bisection otherwise;
    T. R. Chandrupatla, Adv. Eng. Softw. 28, 1997), the first step regula falsi, on the
    shrinking set of unconverged elements. Where ``f(a) >= 0`` the result is ``a``, where
    ``f(b) <= 0`` it is ``b``. Otherwise it stops when the bracket is narrower than about
    ``2 xtol`` or a residual is at most ``ftol``, and returns the bracket end with the
    smaller residual; the worst case is bisection's.
    """
    out = np.empty(a.shape)
    low = fa >= 0
    high = ~low & (fb <= 0)
    out[low] = a[low]
    out[high] = b[high]
    idx = np.flatnonzero(~(low | high))
    x1, x2, f1, f2 = b[idx], a[idx], fb[idx], fa[idx]  # x1 newest point, [x1, x2] brackets
    x3, f3 = x2, f2
    args = tuple(x[idx] for x in args)
    t = np.clip(f1 / (f1 - f2), 0.01, 0.99)  # first step: regula falsi
    for _ in range(max_iter):
        if idx.size == 0:
            break
        xt = x1 + t * (x2 - x1)
        ft = f(xt, *args)
        same = np.sign(ft) == np.sign(f1)
        x3 = np.where(same, x1, x2)
        f3 = np.where(same, f1, f2)
        x2 = np.where(same, x2, x1)
        f2 = np.where(same, f2, f1)
        x1, f1 = xt, ft
        best1 = np.abs(f1) < np.abs(f2)
        xm = np.where(best1, x1, x2)
        fm = np.where(best1, f1, f2)
        tol = 4 * np.finfo(float).eps * np.abs(xm) + xtol
        with np.errstate(divide="ignore", invalid="ignore"):  # NaN/inf steps are not taken
            tl = tol / np.abs(x2 - x1)
            done = (tl > 0.5) | (np.abs(fm) <= ftol)
            xi = (x1 - x2) / (x3 - x2)
            phi = (f1 - f2) / (f3 - f2)
            iqi = (phi**2 < xi) & ((1 - phi) ** 2 < 1 - xi)
            t_iqi = f1 / (f2 - f1) * f3 / (f2 - f3) + (x3 - x1) / (x2 - x1) * f1 / (
                f3 - f1
            ) * f2 / (f3 - f2)
        t = np.clip(np.where(iqi & np.isfinite(t_iqi), t_iqi, 0.5), tl, 1 - tl)
        if np.any(done):
            out[idx[done]] = xm[done]
            keep = ~done
            idx, x1, x2, x3, f1, f2, f3, t = (x[keep] for x in (idx, x1, x2, x3, f1, f2, f3, t))
            args = tuple(x[keep] for x in args)
    if idx.size:  # pragma: no cover - bisection alone converges well within max_iter
        raise RuntimeError("rssi_ranging root finder did not converge")
    return out
