"""Shared input handling of pairwise TDoA (``hexloc.solvers.pairs`` and
``hexloc.bounds.tdoa_crlb_pairs``): shapes, anchor indices, the model and its Jacobian."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


def _batch(name: str, value: ArrayLike | None, shape: tuple[int, ...]) -> NDArray[np.float64]:
    arr = np.asarray(value, dtype=float)
    try:
        return np.broadcast_to(arr, shape).copy()
    except ValueError:
        raise ValueError(f"{name} must broadcast to shape {shape}, got {arr.shape}") from None


def _inputs(anchors, pairs, range_diff, mask):
    anchors = np.asarray(anchors, dtype=float)
    if anchors.ndim != 3 or anchors.shape[-1] != 3 or anchors.shape[1] < 2:
        raise ValueError(f"anchors must have shape (T, M, 3) with M >= 2, got {anchors.shape}")
    t_n, m_n, _ = anchors.shape
    pairs = np.asarray(pairs)
    if pairs.ndim not in (2, 3) or pairs.shape[-1] != 2:
        raise ValueError(f"pairs must have shape (T, K, 2) or (K, 2), got {pairs.shape}")
    if pairs.size and not np.issubdtype(pairs.dtype, np.integer):
        if not np.all(np.isfinite(pairs)) or np.any(pairs != np.round(pairs)):
            raise ValueError("pairs must hold integer anchor indices")
    pairs = pairs.astype(np.int64)
    if pairs.ndim == 2:
        pairs = np.broadcast_to(pairs, (t_n, *pairs.shape))
    if pairs.shape[0] != t_n:
        raise ValueError(f"pairs has {pairs.shape[0]} trials, anchors {t_n}")
    k_n = pairs.shape[1]
    if k_n < 1:
        raise ValueError("pairs must hold at least one pair")
    range_diff = _batch("range_diff", range_diff, (t_n, k_n))
    used = (
        np.ones((t_n, k_n), dtype=bool)
        if mask is None
        else np.broadcast_to(np.asarray(mask, dtype=bool), (t_n, k_n)).copy()
    )
    pi, pj = pairs[..., 0], pairs[..., 1]
    bad = used & ((pi < 0) | (pi >= m_n) | (pj < 0) | (pj >= m_n))
    if bad.any():
        t, k = np.argwhere(bad)[0]
        raise ValueError(
            f"pairs[{t}, {k}] = ({pi[t, k]}, {pj[t, k]}) names an anchor outside 0..{m_n - 1}"
        )
    same = used & (pi == pj)
    if same.any():
        t, k = np.argwhere(same)[0]
        raise ValueError(f"pairs[{t}, {k}] = ({pi[t, k]}, {pj[t, k]}) pairs an anchor with itself")
    pi = np.where(used, pi, 0)
    pj = np.where(used, pj, 1)
    return anchors, pi, pj, range_diff, used


def _model(anchors, pi, pj, position):
    """Modelled range differences [T, K] and Jacobian rows [T, K, 3]."""
    t = np.arange(anchors.shape[0])[:, None]
    ai, aj = anchors[t, pi], anchors[t, pj]
    vi, vj = position[:, None, :] - ai, position[:, None, :] - aj
    ri, rj = np.linalg.norm(vi, axis=-1), np.linalg.norm(vj, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        g = vj / rj[..., None] - vi / ri[..., None]
    return rj - ri, g
