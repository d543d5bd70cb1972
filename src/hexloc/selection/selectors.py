"""Selectors behind one interface (:class:`Selector`) and a name registry.

A selector maps a :class:`SelectionInputs` (the ``C`` candidate nodes, nearest by RSSI
distance first) to a boolean mask ``[T, C]``; candidate 0, the strongest RSSI, is always
selected (it is the TDoA reference), so the measurement and solver stages take any
selector's output as is. The registry (:func:`register`, :func:`get`, :func:`available`;
:data:`SELECTORS` maps names to classes) is the one a config's ``selectors`` names; a
user's own selector is one decorated class, see ``docs/plugins.md``.
"""

from __future__ import annotations

import inspect
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from functools import lru_cache
from typing import Any, ClassVar, Literal

import numpy as np
from numpy.typing import NDArray

from hexloc._registry import Registry, signature_options, subclass_hooks
from hexloc.selection.algorithm1 import _rssi_curves, rssi_optimum_finder
from hexloc.selection.inputs import MAX_NODES, NodeCount, SelectionInputs, prefix_mask
from hexloc.selection.objective import EtaSource

__all__ = [
    "SELECTORS",
    "Alg1Selector",
    "EmpiricalSelector",
    "FixedSelector",
    "ObjectiveSelector",
    "Selector",
    "available",
    "get",
    "register",
    "register_selector",
    "selector_class",
]


class Selector(ABC):
    """A node-selection rule: :class:`SelectionInputs` -> boolean mask ``[T, C]``.

    Subclasses implement :meth:`_select`; :meth:`select` (also ``__call__``) checks the
    result: shape ``[T, C]``, boolean, candidate 0 (the reference) selected, and at least
    ``min(3, C)`` candidates per trial.
    """

    #: Registry name, set by :func:`register`.
    name: ClassVar[str] = ""

    #: ``None`` for a rule that maps inputs to a mask. An *evaluation* selector needs
    #: more than a trial's inputs, so the experiment pipeline evaluates it by this key:
    #: ``"oracle"`` (the best fixed N per trial, from the truth and the fixed-N results)
    #: or ``"empirical"`` (a fixed N per configuration, from a source experiment's rows).
    evaluation: ClassVar[str | None] = None

    @abstractmethod
    def _select(self, inputs: SelectionInputs) -> NDArray[np.bool_]:
        """The mask ``[T, C]`` of this rule."""

    def select(self, inputs: SelectionInputs) -> NDArray[np.bool_]:
        """Boolean mask ``[T, C]`` of the selected candidates.

        A plugin's rule that raises or returns the wrong thing is reported as a
        :class:`hexloc.plugins.PluginError` naming the plugin, the selector and the call.
        """
        from hexloc import plugins

        plugin = plugins.plugin_of(type(self))
        what = f"selector {self.name!r}"
        try:
            mask = np.asarray(self._select(inputs))
        except Exception as err:
            if plugin is None:
                raise
            raise plugins.call_failed(type(self), what, "_select(inputs) raised", err) from err
        shape = (inputs.n_trials, inputs.n_candidates)
        problem = None
        if mask.shape != shape or mask.dtype != bool:
            problem = f"returned {mask.dtype} {mask.shape}, expected bool {shape}"
        elif not np.all(mask[:, 0]) or np.any(mask.sum(axis=1) < min(3, shape[1])):
            problem = "dropped the reference or selected fewer than 3 nodes"
        if problem is not None:
            if plugin is not None:
                raise plugins.call_failed(type(self), what, "_select(inputs)", problem)
            raise RuntimeError(f"{self!r} {problem}")
        return mask

    __call__ = select

    def __repr__(self) -> str:
        params = ", ".join(f"{k}={v!r}" for k, v in vars(self).items() if not k.startswith("_"))
        return f"{type(self).__name__}({params})"


class _CountSelector(Selector):
    """A rule that picks the ``n`` nearest candidates; subclasses give ``n`` per trial."""

    @abstractmethod
    def count(self, inputs: SelectionInputs) -> NDArray[np.int64]:
        """Number of nearest candidates to select, ``[T]``, before clipping to C."""

    def _select(self, inputs: SelectionInputs) -> NDArray[np.bool_]:
        c = inputs.n_candidates
        n = np.clip(np.asarray(self.count(inputs)), min(3, c), c)
        return prefix_mask(n, c)


#: Registry name -> selector class; options schema: the constructor's parameters.
SELECTORS: Registry[type[Selector]] = Registry(
    "selector",
    options=signature_options,
    **subclass_hooks(Selector),
    unknown="selector = {name!r} is not one of {names}",
)


def register(name: str, **presentation: Any) -> Callable[[type[Selector]], type[Selector]]:
    """Class decorator adding a :class:`Selector` subclass to the registry as ``name``.

    The name is what a config's ``selectors = [{ name = ... }]`` refers to; the class's
    ``__init__`` keyword parameters are the selector's config parameters, validated from
    their type hints. ``label``, ``marker``, ``colour`` and ``size`` say how figures draw
    it (:class:`hexloc._registry.Presentation`; default: its name, a circle).

    Parameters
    ----------
    name : str
        Registry name.

    Raises
    ------
    ValueError
        If another class is already registered under ``name``.
    TypeError
        If the decorated object is not a :class:`Selector` subclass.

    Examples
    --------
    >>> from hexloc.selection import Selector, prefix_mask, register
    >>> @register("first_five", label="first five", marker="x")
    ... class FirstFive(Selector):
    ...     def _select(self, inputs):
    ...         return prefix_mask([5] * inputs.n_trials, inputs.n_candidates)
    """
    return SELECTORS.register(name, **presentation)


#: The same decorator under the name a user's selector file imports beside ``Selector``
#: (``from hexloc.selection import Selector, register_selector``, docs/plugins.md).
register_selector = register


#: Sorted names of the registered selectors: ``available() -> list[str]``.
available = SELECTORS.available

#: The class registered as ``name``: ``selector_class(name)``; an unknown name raises
#: ``ValueError`` listing the registered ones.
selector_class = SELECTORS.lookup


def get(name: str, **params: Any) -> Selector:
    """Instantiate the selector registered as ``name`` with ``params``.

    Raises
    ------
    ValueError
        Unknown name, or parameters the selector does not take.
    """
    cls = selector_class(name)
    sig = _signature(cls)
    try:
        sig.bind(**params)
    except TypeError as exc:
        raise ValueError(f"selector {name!r} takes {sig}: {exc}") from None
    return cls(**params)


@lru_cache(maxsize=256)
def _signature(cls: type) -> inspect.Signature:
    """A class's call signature (built once per class: ``inspect.signature`` is slow)."""
    return inspect.signature(cls)


def _check_count_bounds(n_min: int, n_cap: int) -> None:
    if not 3 <= n_min <= n_cap <= MAX_NODES:
        raise ValueError(
            f"n_min = {n_min} and n_cap = {n_cap} must satisfy 3 <= n_min <= n_cap <= {MAX_NODES}"
        )


class _RssiCountSelector(_CountSelector):
    """A count from the trial's RSSI distances and an :math:`\\bar\\eta` table, within
    ``[n_min, n_cap]`` (Algorithm 1 and the objective's minimum)."""

    def __init__(
        self, n_min: NodeCount = 3, n_cap: NodeCount = 20, table: EtaSource | None = None
    ) -> None:
        _check_count_bounds(n_min, n_cap)
        self.n_min, self.n_cap, self.table = n_min, n_cap, table


@register("fixed")
class FixedSelector(_CountSelector):
    """The ``n`` nearest candidates by RSSI distance.

    Parameters
    ----------
    n : int
        Number of nodes, at least 3.
    clip : bool
        What ``n`` larger than the C candidates means: False (the default) refuses it
        (a ``ValueError`` naming both numbers), True takes all C (the mask then holds C
        nodes, not ``n``).
    """

    def __init__(self, n: NodeCount, clip: bool = False) -> None:
        if isinstance(n, bool) or int(n) != n or not 3 <= n <= MAX_NODES:
            raise ValueError(f"fixed: n = {n!r} must be an integer in [3, {MAX_NODES}]")
        if not isinstance(clip, bool):
            raise ValueError(f"fixed: clip = {clip!r} must be True or False")
        self.n = int(n)
        self.clip = clip

    def count(self, inputs: SelectionInputs) -> NDArray[np.int64]:
        if self.n > inputs.n_candidates and not self.clip:
            raise ValueError(
                f"fixed: n = {self.n} exceeds the {inputs.n_candidates} candidates "
                "(pass clip=True to take all of them)"
            )
        return np.full(inputs.n_trials, self.n, dtype=np.int64)


@register("alg1", label="Algorithm 1", marker="*", size=13)
class Alg1Selector(_RssiCountSelector):
    """Algorithm 1's number of nodes (:func:`rssi_optimum_finder`), nearest by RSSI.

    :math:`N_m` is the number of candidates C.

    Parameters
    ----------
    n_min, n_cap : int
        Clamp of step 5, default [3, 20].
    table : callable, optional
        :math:`\\bar\\eta` table; default the nominal table of the inputs' mode.
    """

    def count(self, inputs: SelectionInputs) -> NDArray[np.int64]:
        return rssi_optimum_finder(
            inputs.d_rssi,
            inputs.h_meas,
            n_max=inputs.n_candidates,
            table=self.table,
            mode=inputs.mode,
            n_min=self.n_min,
            n_cap=self.n_cap,
        )


@register("empirical", label="empirical N", marker="D")
class EmpiricalSelector(_CountSelector):
    """The paper's empirical solution: a fixed N per configuration, looked up.

    The table is the fixed N that was best at :math:`\\Delta_{LOS} = 0` for each (h, R),
    from a nominal sweep computed by the experiment layer; this selector only looks it up
    with ``(inputs.h_true, inputs.spacing)`` (matched to 1e-6 m).

    In a config it is an *evaluation* selector: ``source`` names the experiment whose
    delta_los = 0 fixed-N rows give the table (per solver and weights, or those of
    ``source_solver``/``source_weights`` for all), and the pipeline builds it per solver.

    Parameters
    ----------
    table : mapping ``(h [m], R [m]) -> N`` or int, optional
        A single int applies to every configuration. Required to select; in a config it
        is built from ``source``.
    source : str, optional
        Config only: the experiment whose fixed-N rows define the table.
    source_solver : str, optional
        Config only: the solver method whose rows define the table for every solver.
    source_weights : {"equal", "rssi", "true"}, optional
        Config only: the weights of ``source_solver``'s rows.
    """

    evaluation: ClassVar[str | None] = "empirical"

    def __init__(
        self,
        table: Mapping[tuple[float, float], int] | int | None = None,
        source: str | None = None,
        source_solver: str | None = None,
        source_weights: Literal["equal", "rssi", "true"] | None = None,
    ) -> None:
        if (source_solver is None) != (source_weights is None):
            raise ValueError("empirical: give both source_solver and source_weights, or neither")
        self.source, self.source_solver, self.source_weights = source, source_solver, source_weights
        if table is None:
            if source is None:
                raise ValueError(
                    "selector 'empirical' needs source (the experiment whose delta_los = 0 "
                    "fixed-N results define the empirical N per (h_uav, spacing)) or a table"
                )
            self.table: dict[tuple[float, float], int] | int | None = None
        elif isinstance(table, Mapping):
            self.table = {(float(h), float(r)): int(n) for (h, r), n in table.items()}
            bad = [k for k, n in self.table.items() if n < 3]
            if bad:
                raise ValueError(f"empirical: N for (h, R) = {bad[0]} must be >= 3")
        else:
            if int(table) != table or table < 3:
                raise ValueError(f"empirical: N = {table!r} must be an integer >= 3")
            self.table = int(table)

    def lookup(self, h: float | None, spacing: float | None) -> int:
        """N for configuration (h, R)."""
        if self.table is None:
            raise ValueError(
                f"empirical: no table yet (source {self.source!r} is evaluated by the "
                "experiment pipeline)"
            )
        if isinstance(self.table, int):
            return self.table
        if h is None or spacing is None:
            raise ValueError("selector 'empirical' needs SelectionInputs.h_true and .spacing")
        for (th, tr), n in self.table.items():
            if abs(th - h) <= 1e-6 and abs(tr - spacing) <= 1e-6:
                return n
        raise ValueError(
            f"empirical: no N for (h, R) = ({h:g}, {spacing:g}) m; table has {sorted(self.table)}"
        )

    def count(self, inputs: SelectionInputs) -> NDArray[np.int64]:
        n = self.lookup(inputs.h_true, inputs.spacing)
        return np.full(inputs.n_trials, n, dtype=np.int64)


@register("objective", label="objective F(N)", marker="s")
class ObjectiveSelector(_RssiCountSelector):
    """The N minimising :math:`F(N)` (Eq. (19) in [1]_) on the trial's own RSSI inputs.

    :math:`d_{2D}` from ``d_rssi`` and ``h_meas`` as in step 2 of Algorithm 1,
    :math:`\\bar\\eta` from the table; the minimum is taken over
    ``[n_min, min(n_cap, C)]`` (the first minimiser on ties).

    Parameters
    ----------
    n_min, n_cap : int
        Search range, default [3, 20].
    table : callable, optional

    References
    ----------
    .. [1] Z. Fang et al., "Lightweight Node Selection in Hexagonal Grid Topology for
       TDoA-Based UAV Localization".
    """

    def count(self, inputs: SelectionInputs) -> NDArray[np.int64]:
        c = inputs.n_candidates
        hi = min(self.n_cap, c)
        if c < 2 or hi < self.n_min:
            return np.full(inputs.n_trials, c, dtype=np.int64)
        curves = _rssi_curves(inputs.d_rssi, inputs.h_meas, self.table, inputs.mode)
        f = curves.F[:, self.n_min - 1 : hi]
        return np.argmin(f, axis=1).astype(np.int64) + self.n_min
