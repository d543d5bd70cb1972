"""Numbers as report text, shared by the report's modules."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def fmt(x: Any, nd: int = 3) -> str:
    """``x`` with ``nd`` decimals ("-" for None, NaN or inf); anything else as ``str``."""
    if x is None:
        return "-"
    if isinstance(x, float | np.floating):
        return f"{x:.{nd}f}" if math.isfinite(x) else "-"
    return str(x)
