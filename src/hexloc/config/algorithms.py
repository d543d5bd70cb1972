"""An experiment's selectors, solvers and trackers: names from the registries,
parameters from their signatures (or, for hexloc's tracker kinds, from their dataclasses)."""

from __future__ import annotations

import math
import re
from typing import Annotated, Any, Literal

from pydantic import ConfigDict, Field, ValidationError, model_validator

from hexloc._validate import value_problem
from hexloc.config.base import _FieldError, _Model, _signature_limits, _validate_params
from hexloc.config.derive import derive_config
from hexloc.flight.stream import StreamParams
from hexloc.flight.trackers import TRACKERS
from hexloc.flight.tracking import EkfParams

EkfConfig = derive_config(
    EkfParams,
    "EkfConfig",
    """Options of the constant-velocity TDoA EKF: the fields of
    :class:`hexloc.flight.EkfParams`.""",
    module=__name__,
)

StreamConfig = derive_config(
    StreamParams,
    "StreamConfig",
    """Options of the localizer's filter (a tracker's default kind, ``stream``): the fields
    of :class:`hexloc.flight.stream.StreamParams`.""",
    module=__name__,
)

#: The tracker kinds and the config model of each one's options.
TRACKER_KINDS: dict[str, type[_Model]] = {"stream": StreamConfig, "ekf": EkfConfig}


class TrackerConfig(_Model):
    """A tracking filter run beside the per-epoch snapshot fix (``trackers = ["ekf"]`` or
    ``{ name = "ekf_slow", accel_psd = 0.1 }``): ``name`` labels its rows (column
    ``tracker``), ``kind`` is the filter (``"stream"``, the default: the localizer's
    filter, an EKF with one scalar update per range difference, every other key a field of
    :class:`hexloc.flight.stream.StreamParams`; or ``"ekf"``, the batched vector-update
    EKF, every other key an option of :class:`EkfConfig`, which also offers clock states
    and a numpy backend)."""

    model_config = ConfigDict(extra="allow")  # the rest of _Model's settings stand

    name: Annotated[str, Field(min_length=1, pattern=r"^[A-Za-z0-9_\-]+$")] = "ekf"
    """Label of the tracker's rows (column ``tracker``)."""
    kind: str = "stream"
    """The filter, a registered tracker kind (:data:`hexloc.flight.trackers.TRACKERS`):
    ``stream`` (the default), the localizer's filter, one scalar update per range
    difference (every other key a field of its parameters); or ``ekf``, the batched
    vector-update EKF (every other key an EKF option: clock states, the numpy backend)."""

    @model_validator(mode="before")
    @classmethod
    def _from_name(cls, value: Any) -> Any:
        return {"name": value} if isinstance(value, str) else value

    @model_validator(mode="after")
    def _check(self) -> TrackerConfig:
        if self.name == "snapshot":
            raise _FieldError(
                "name", "'snapshot' labels the per-epoch fix; name the tracker otherwise", self.name
            )
        if self.kind not in TRACKERS:
            allowed = " or ".join(repr(k) for k in TRACKERS.available())
            raise _FieldError("kind", f"must be {allowed}", self.kind)
        model = self._config_model()
        if model is None:
            self._registered_params()
            return self
        try:
            model.model_validate(self.params)
        except ValidationError as err:
            e = err.errors()[0]
            cause = (e.get("ctx") or {}).get("error")
            if isinstance(cause, _FieldError):
                raise _FieldError(cause.field, str(cause), cause.value) from None
            key = str(e["loc"][0]) if e["loc"] else "kind"
            if e["type"] == "extra_forbidden":
                other = [
                    k for k, m in TRACKER_KINDS.items() if k != self.kind and key in m.model_fields
                ]
                hint = f" (an option of kind = {other[0]!r})" if other else ""
                raise _FieldError(
                    key,
                    f"tracker kind {self.kind!r} has no option {key!r}{hint}; it takes "
                    f"{list(model.model_fields)}",
                    show=False,
                ) from None
            raise _FieldError(key, e["msg"].removeprefix("Value error, "), e.get("input")) from None
        return self

    @property
    def params(self) -> dict[str, Any]:
        """The filter's options as given."""
        return dict(self.__pydantic_extra__ or {})

    def _config_model(self) -> type[_Model] | None:
        """hexloc's own kinds have a config model derived from their parameters."""
        model = TRACKER_KINDS.get(self.kind)
        if model is None or getattr(model, "__core__", None) is not TRACKERS[self.kind]:
            return None
        return model

    def _registered_params(self) -> Any:
        """The parameters of a plugin's tracker kind, checked by its own class (its options
        schema from the registry, its ranges by its ``__post_init__``)."""
        allowed = list(TRACKERS.options(self.kind))
        for key in self.params:
            if key not in allowed:
                raise _FieldError(
                    key,
                    f"tracker kind {self.kind!r} has no option {key!r}; it takes {allowed}",
                    show=False,
                )
        try:
            return TRACKERS[self.kind](**self.params)
        except ValueError as err:
            m = re.match(r"(?:tracker|\w+Params)\.(\w+)", str(err))
            key = m.group(1) if m else "kind"
            text = re.sub(r"^\S+\s*(=\s*\S+\s*)?", "", str(err))
            raise _FieldError(key, text, show=False) from None

    def to_core(self) -> Any:
        """The core parameters: :class:`~hexloc.flight.stream.StreamParams`,
        :class:`~hexloc.flight.EkfParams` or a plugin kind's."""
        model = self._config_model()
        if model is None:
            return self._registered_params()
        return model.model_validate(self.params).to_core()  # type: ignore[attr-defined]


# ----------------------------------------------------------------------------------------
# Selectors and solvers: names from the registries, parameters from their signatures
# ----------------------------------------------------------------------------------------


class SelectorConfig(_Model):
    """A registered selector and its parameters, validated from the class's ``__init__``.

    Every key but ``name`` is a parameter of the selector (``{ name = "alg1", n_cap = 15 }``).
    ``fixed`` takes ``n`` as an int or a list of ints (one selector per value, rows told
    apart by ``n_fixed``). ``empirical`` takes its N per (h_uav, spacing) from the
    delta_los = 0 fixed-N rows of experiment ``source``: by default those of the same
    solver and weights as the row it is evaluated with (each solver gets its own empirical
    N), or, with ``source_solver`` and ``source_weights``, those of one named solver for
    all. ``oracle`` takes, per trial, the fixed N with the lowest error.
    """

    model_config = ConfigDict(extra="allow")  # the rest of _Model's settings stand

    name: str
    """A registered selector (``fixed``, ``alg1``, ``objective``, ``crlb_greedy``,
    ``oracle``, ``empirical``, a plugin's); every other key is one of its parameters
    (``fixed``: ``n``; ``empirical``: ``source``)."""

    @model_validator(mode="after")
    def _check(self) -> SelectorConfig:
        from hexloc import selection
        from hexloc.experiment import evaluation  # noqa: F401 (registers the oracle)

        try:
            cls = selection.SELECTORS.lookup(self.name)
        except ValueError as err:
            raise _FieldError("name", str(err), self.name) from None
        params = dict(self.__pydantic_extra__ or {})
        label = f"selector {self.name!r}"
        variants = [params]
        if self.name == "fixed" and isinstance(params.get("n"), list):
            ns = params["n"]
            if not ns:
                raise _FieldError("n", "selector 'fixed': n must not be an empty list", ns)
            dup = sorted({repr(v) for v in ns if ns.count(v) > 1})
            if dup:
                raise _FieldError("n", f"selector 'fixed': n lists {dup[0]} twice", ns)
            variants = [{**params, "n": v} for v in ns]
        checked = []
        for kw in variants:
            good = _validate_params(cls.__init__, label, kw, skip=1)
            try:
                cls(**good)
            except (ValueError, TypeError) as err:
                raise ValueError(" ".join(str(err).split())) from None
            checked.append(good)
        extra = self.__pydantic_extra__
        if extra is not None:
            if len(checked) > 1:
                extra.update({**checked[0], "n": [c["n"] for c in checked]})
            else:
                extra.update(checked[0])
        return self

    @property
    def params(self) -> dict[str, Any]:
        """The selector's parameters as given (``fixed``'s ``n`` may be a list)."""
        return dict(self.__pydantic_extra__ or {})

    @property
    def evaluation(self) -> str | None:
        """The selector class's evaluation kind (``"oracle"``, ``"empirical"``) or None."""
        from hexloc import selection

        return selection.SELECTORS.lookup(self.name).evaluation

    @property
    def fixed_ns(self) -> list[int]:
        """``fixed``'s N values (empty for every other selector)."""
        n = self.params.get("n") if self.name == "fixed" else None
        if n is None:
            return []
        return list(n) if isinstance(n, list) else [n]

    @property
    def n(self) -> int | list[int] | None:
        return self.params.get("n")

    @property
    def source(self) -> str | None:
        return self.params.get("source")

    @property
    def source_solver(self) -> str | None:
        return self.params.get("source_solver")

    @property
    def source_weights(self) -> str | None:
        return self.params.get("source_weights")


def _type_ok(default: Any, value: Any) -> bool:
    if isinstance(default, bool) or isinstance(value, bool):
        return isinstance(default, bool) and isinstance(value, bool)
    if isinstance(default, int):
        return isinstance(value, int)
    if isinstance(default, float):
        return isinstance(value, int | float)
    if isinstance(default, str):
        return isinstance(value, str)
    return False


class SolverConfig(_Model):
    """A registered solver, the per-node std it weights with (``equal``, ``rssi`` or
    ``true``; see ``docs/architecture.md``), and its options (keyword-only arguments of the
    solver function, e.g. ``{ max_iter = 300 }``, checked against their defaults' types)."""

    method: str = "gauss_newton"
    """A registered solver (``gauss_newton``, ``gd``, ``huber``, ``tukey``, ``fde``,
    ``pseudorange``, a plugin's)."""
    weights: Literal["equal", "rssi", "true"] = "equal"
    """Per-node standard deviation the solver weights with: equal, from the
    RSSI, or the true one."""
    options: dict[str, Any] = {}  # noqa: RUF012 (a pydantic field: copied per model)
    """Keyword options of the solver function (e.g. ``max_iter``), checked against their defaults'
    types."""

    @model_validator(mode="after")
    def _check_options(self) -> SolverConfig:
        from hexloc import solvers

        if self.method not in solvers.SOLVERS:
            raise _FieldError(
                "method", f"solver {self.method!r} is not one of {solvers.available()}", self.method
            )
        params = solvers.SOLVERS.options(self.method)  # the options schema: keyword-only
        allowed = list(params)
        for key, value in self.options.items():
            where = f"solver {self.method!r} option {key!r}"
            if key not in allowed:
                raise ValueError(
                    f"solver {self.method!r} has no option {key!r} (it takes {allowed})"
                )
            default = params[key].default
            if not _type_ok(default, value):
                raise ValueError(
                    f"{where} = {value!r} must be of the type of its default {default!r}"
                )
            if isinstance(value, float) and not math.isfinite(value):
                raise ValueError(f"{where} = {value!r} must be finite")
            if isinstance(value, int | float) and not isinstance(value, bool):
                if value < 0 or (key.startswith("max_") and value < 1):
                    least = 1 if key.startswith("max_") else 0
                    raise ValueError(f"{where} = {value!r} must be >= {least}")
        solvers.check_options(self.method, solvers.SOLVERS[self.method], self.options)
        bounds = _signature_limits(solvers.SOLVERS[self.method])  # a plugin's limits(...)
        for key, value in self.options.items():
            problem = value_problem(value, bounds[key]) if key in bounds else None
            if problem is not None:
                raise ValueError(f"solver {self.method!r} option {key} {problem} (got {value!r})")
        option_check = getattr(solvers.SOLVERS[self.method], "option_check", None)
        if option_check is not None:  # the solver's own ranges (e.g. the robust ones)
            option_check(self.options)
        backend = self.options.get("backend")
        if backend is not None:
            if backend not in ("numpy", "numba"):
                raise ValueError(f"solver option backend = {backend!r} is not 'numpy' or 'numba'")
            if backend == "numba":
                import importlib.util

                if importlib.util.find_spec("numba") is None:
                    raise ValueError(
                        "solver option backend = 'numba' needs numba (pip install 'hexloc[fast]')"
                    )
        return self

    @property
    def label(self) -> str:
        return f"{self.method}/{self.weights}"
