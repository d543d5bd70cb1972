"""The back substitution of the star solvers' 3 x 3 Cholesky solve, written once.

It is plain arithmetic, so the same function runs elementwise on arrays (the numpy
reference, :func:`hexloc.solvers._core.solve3`) and, compiled with ``njit``, on one trial's
scalars (:func:`hexloc.solvers._kernels.solve3`): the two give the same bits.
"""

from __future__ import annotations

from typing import Any

__all__ = ["back_substitute3"]


def back_substitute3(
    l11: Any, l21: Any, l31: Any, l22: Any, l32: Any, l33: Any, b1: Any, b2: Any, b3: Any
) -> tuple[Any, Any, Any]:
    """``x`` with :math:`L L^T x = b` for the lower-triangular factor
    ``L = [[l11], [l21, l22], [l31, l32, l33]]``, elementwise (floats or arrays)."""
    y1 = b1 / l11
    y2 = (b2 - l21 * y1) / l22
    y3 = (b3 - l31 * y1 - l32 * y2) / l33
    x3 = y3 / l33
    x2 = (y2 - l32 * x3) / l22
    x1 = (y1 - l21 * x2 - l31 * x3) / l11
    return x1, x2, x3
