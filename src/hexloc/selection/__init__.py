r"""Node selection: the paper's objective :math:`F(N)`, Algorithm 1, and the selectors.

One idea per module, every public name importable from here:

:mod:`~hexloc.selection.objective`
    The objective of Sec. III of [1]_: :func:`phi` and its derivatives, :func:`d2d_difference`,
    :func:`Phi`, :func:`F`, :func:`T1`, :func:`T2`, :func:`objective_curves`,
    :func:`optimum_on_average`.
:mod:`~hexloc.selection.algorithm1`
    Algorithm 1 ("RSSI-based optimum finder") of [1]_: :func:`rssi_optimum_finder` and
    :func:`rssi_optimum_finder_details`.
:mod:`~hexloc.selection.inputs`
    What a selector sees: :class:`SelectionInputs`, :func:`candidates`,
    :func:`prepare_inputs`, :func:`prefix_mask`.
:mod:`~hexloc.selection.selectors`
    The :class:`Selector` interface and the name registry :data:`SELECTORS` (a
    :class:`hexloc._registry.Registry`; :func:`register` is its decorator, also imported
    as :func:`register_selector`; :func:`get`, :func:`available`), with ``fixed``,
    ``alg1``, ``empirical`` and ``objective``.
:mod:`~hexloc.selection.crlb_greedy`
    ``crlb_greedy``: greedy selection by the CRLB trace (:func:`hexloc.bounds.tdoa_crlb_trace`,
    re-exported here).
:mod:`~hexloc.selection.geometry`
    The azimuth-gap metric :func:`azimuth_gap`, :func:`geometry_subset`, and the
    selectors ``alg1_geometry`` and ``alg1_los``.

A selector maps a :class:`SelectionInputs` to a boolean mask ``[T, C]`` over the candidates
(nearest by RSSI distance first); candidate 0, the strongest RSSI, is always selected (it is
the TDoA reference). The oracle selector needs the truth and a solver, so the experiment
layer evaluates it; this package imports neither :mod:`hexloc.solvers` nor anything that
does.

References
----------
.. [1] Z. Fang, B. Han, W. Chen, H. D. Schotten, "Lightweight Node Selection in Hexagonal
       Grid Topology for TDoA-Based UAV Localization", Sec. III-IV, Eqs. (15)-(28),
       Algorithm 1.
"""

from __future__ import annotations

from hexloc import _lazy
from hexloc.bounds import tdoa_crlb_trace
from hexloc.selection.algorithm1 import (
    Alg1Details,
    rssi_optimum_finder,
    rssi_optimum_finder_details,
)
from hexloc.selection.crlb_greedy import WEAK_ALTITUDE_STD, CrlbGreedySelector
from hexloc.selection.geometry import (
    GEOMETRY_WEAK_ALTITUDE_STD,
    LOS_MAX_LOG_RATIO,
    ONE_SIDED_GAP,
    Alg1GeometrySelector,
    Alg1LosSelector,
    azimuth_gap,
    geometry_subset,
    los_consistent,
)
from hexloc.selection.inputs import (
    SelectionInputs,
    candidate_distances,
    candidates,
    prefix_mask,
    prepare_inputs,
    rank_by_rssi,
)
from hexloc.selection.objective import (
    ETA_TABLE_STEP,
    T1,
    T2,
    AverageOptimum,
    EtaSource,
    F,
    ObjectiveCurves,
    Phi,
    d2d_difference,
    objective_curves,
    optimum_on_average,
    phi,
    phi_derivative,
    phi_second_derivative,
)
from hexloc.selection.selectors import (
    SELECTORS,
    Alg1Selector,
    EmpiricalSelector,
    FixedSelector,
    ObjectiveSelector,
    Selector,
    available,
    get,
    register,
    register_selector,
    selector_class,
)

__all__ = [
    "ETA_TABLE_STEP",
    "GEOMETRY_WEAK_ALTITUDE_STD",
    "LOS_MAX_LOG_RATIO",
    "ONE_SIDED_GAP",
    "SELECTORS",
    "T1",
    "T2",
    "WEAK_ALTITUDE_STD",
    "Alg1Details",
    "Alg1GeometrySelector",
    "Alg1LosSelector",
    "Alg1Selector",
    "AverageOptimum",
    "CrlbGreedySelector",
    "EmpiricalSelector",
    "EtaSource",
    "F",
    "FixedSelector",
    "ObjectiveCurves",
    "ObjectiveSelector",
    "Phi",
    "SelectionInputs",
    "Selector",
    "available",
    "azimuth_gap",
    "candidate_distances",
    "candidates",
    "d2d_difference",
    "geometry_subset",
    "get",
    "los_consistent",
    "objective_curves",
    "optimum_on_average",
    "phi",
    "phi_derivative",
    "phi_second_derivative",
    "prefix_mask",
    "prepare_inputs",
    "rank_by_rssi",
    "register",
    "register_selector",
    "rssi_optimum_finder",
    "rssi_optimum_finder_details",
    "selector_class",
    "tdoa_crlb_trace",
]

# A module added to this folder registers its entries when it is imported: import it too.
_lazy.register_all(__name__, __path__)
