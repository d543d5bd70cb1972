"""Evaluation selectors: rules that need more than a trial's selection inputs.

They sit in the selector registry like any other (so a config names them the same way) but
carry an ``evaluation`` kind that the pipeline (:mod:`hexloc.experiment.pipeline`)
evaluates itself:

``oracle`` (:class:`OracleSelector`, registered here)
    Per trial, the fixed N with the lowest error for each solver: it needs the truth and
    the fixed-N results, so it lives in the experiment layer (node selection never imports
    the solvers).
``empirical`` (:class:`hexloc.selection.EmpiricalSelector`)
    A fixed N per (h_uav, spacing), the best fixed N of a source experiment's
    delta_los = 0 rows; the runner builds its table from the stored rows.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from hexloc import selection

__all__ = ["OracleSelector"]


@selection.register("oracle", label="oracle (per-trial best N)", marker="v", size=8)
class OracleSelector(selection.Selector):
    """Per trial, the fixed N whose solution is closest to the truth (an upper bound on
    any rule that picks a number of nearest nodes). Evaluated by the pipeline from the
    experiment's ``fixed`` rows; it takes no parameters."""

    evaluation: ClassVar[str | None] = "oracle"

    def _select(self, inputs: selection.SelectionInputs) -> NDArray[np.bool_]:
        raise ValueError(
            "selector 'oracle' has no mask of its own: the experiment pipeline picks, per "
            "trial, the fixed N with the lowest error"
        )
