"""Run configuration: a TOML file validated into typed models.

A config has run-wide settings (seed, trials, chunk size), a base ``[scenario]`` and a list
of ``[[experiments]]``. Each experiment overrides scenario fields, sweeps any of them over
lists, and names the selectors and solvers (with their weighting) that every trial of a
sweep point is evaluated with. Example::

    name = "example"
    seed = 1
    trials = 200
    chunk_size = 100

    [scenario]
    h_uav = 20.0
    spacing = 90.0

    [[experiments]]
    name = "demo"
    sweep = { spacing = [60.0, 120.0], "measurement.model" = ["crb", "waveform"] }
    selectors = [{ name = "fixed", n = [4, 8, 12] }, { name = "alg1" }]
    solvers = [{ method = "gauss_newton", weights = "rssi" }]

``plugins = ["my_rules.py", "package.module"]`` loads a user's own selectors, solvers and
measurement models first (files relative to the config; see :mod:`hexloc.plugins` and
``docs/plugins.md``), so the rest of the config can name them.

One source of truth per parameter: the ``link`` and ``measurement`` tables are derived from
:class:`hexloc.link.LinkParams` and :class:`hexloc.measurement.MeasurementParams` (their
fields, types, defaults and checks); selector parameters, solver options and measurement
model options are validated from the registered class's or function's own signature.

Every mistake (TOML syntax, empty file, unknown key, wrong type, NaN or inf, value out of
range, missing file, an unknown registry name) is reported as a one-line
:class:`ConfigError`: ``<file>: <key>: <what is wrong> (got <value>)``.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import inspect
import itertools
import json
import math
import re
import tomllib
import types
import typing
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Annotated, Any, Literal, get_type_hints

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    create_model,
    field_validator,
    model_validator,
)

from hexloc import plugins as _plugins
from hexloc._validate import Limits, limits, value_problem
from hexloc.errors import ConfigError
from hexloc.flight.channel import SpatialParams
from hexloc.flight.clock import ClockParams
from hexloc.flight.stream import StreamParams
from hexloc.flight.trackers import TRACKERS
from hexloc.flight.tracking import EkfParams
from hexloc.link import LinkParams
from hexloc.measurement import MeasurementParams
from hexloc.plugins import PluginSpec

__all__ = [
    "ENGINE_LIMITS",
    "MAX_COORDINATE",
    "MAX_EPOCHS",
    "MAX_ROWS",
    "MAX_TRIALS",
    "ClockConfig",
    "ConfigError",
    "EkfConfig",
    "ExperimentConfig",
    "FlightConfig",
    "LinkConfig",
    "MeasurementConfig",
    "RunConfig",
    "ScenarioConfig",
    "SelectorConfig",
    "SolverConfig",
    "SpatialConfig",
    "StreamConfig",
    "SweepPoint",
    "TrackerConfig",
    "attribute_docs",
    "config_hash",
    "config_reference",
    "empirical_sources",
    "load_config",
    "parse_config",
]


class _FieldError(ValueError):
    """A validator's error that belongs to one field of the model it validates."""

    def __init__(self, field: str, message: str, value: Any = None, *, show: bool = True):
        super().__init__(message)
        self.field, self.value, self.show = field, value, show


def _limits_of(annotation: Any, metadata: list[Any] | tuple[Any, ...] = ()) -> Limits | None:
    """A field's limits: the :func:`~hexloc._validate.limits` in its ``Annotated``
    metadata, or, for a plain number or flag (``float``, ``int``, ``bool``, optional or
    not), the strict type alone (so ``true`` is not taken as 1.0 m)."""
    for m in metadata:
        if isinstance(m, Limits):
            return m
    args: list[Any] = [annotation]
    found: set[Any] = set()
    while args:
        a = args.pop()
        origin = typing.get_origin(a)
        if origin is Annotated:
            inner, *extra = typing.get_args(a)
            for m in extra:
                if isinstance(m, Limits):
                    return m
            args.append(inner)
        elif origin in (typing.Union, types.UnionType):
            args.extend(typing.get_args(a))
        else:
            found.add(a)
    optional = type(None) in found
    found.discard(type(None))
    if found == {bool}:
        return limits(boolean=True, optional=optional)
    if found == {int}:
        return limits(integer=True, optional=optional)
    if found in ({float}, {float, int}):
        return limits(optional=optional)
    return None


def _check_limits(model: type[BaseModel], data: Any) -> Any:
    """Refuse a value that breaks its field's type or bounds, before pydantic coerces it
    (it would take ``true`` as 1.0 and ``4.0`` as 4); the error names key, value, bound
    and unit."""
    if not isinstance(data, dict):
        return data
    for key, value in data.items():
        info = model.model_fields.get(key)
        if info is None:
            continue
        md = _limits_of(info.annotation, info.metadata)
        if md is None:
            continue
        problem = value_problem(value, md)
        if problem is not None:
            raise _FieldError(key, problem, value)
    return data


class _Model(BaseModel):
    # A string under a field is its meaning (``model_fields[name].description``), read by
    # :func:`config_reference` and the docs' config reference page.
    model_config = ConfigDict(
        extra="forbid",
        frozen=True,
        validate_default=True,
        allow_inf_nan=False,
        use_attribute_docstrings=True,
    )

    @model_validator(mode="before")
    @classmethod
    def _limits(cls, data: Any) -> Any:
        return _check_limits(cls, data)


_PARAM_KINDS = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)


@functools.lru_cache(maxsize=256)
def _signature_model(func: Callable[..., Any], label: str, skip: int) -> type[BaseModel]:
    """A pydantic model of ``func``'s keyword parameters (types from its hints, defaults
    from its signature), NaN and inf refused, unknown keys forbidden."""
    sig = inspect.signature(func)
    try:
        hints = get_type_hints(func)
    except Exception:  # a plugin's hints may not resolve; validate those as Any
        hints = {}
    fields: dict[str, Any] = {}
    for i, (pname, par) in enumerate(sig.parameters.items()):
        if i < skip or par.kind not in _PARAM_KINDS:
            continue
        default = ... if par.default is inspect.Parameter.empty else par.default
        fields[pname] = (hints.get(pname, Any), default)
    return create_model(
        f"{label}_params",
        __config__=ConfigDict(extra="forbid", allow_inf_nan=False, arbitrary_types_allowed=True),
        **fields,
    )


@functools.lru_cache(maxsize=256)
def _signature_limits(func: Callable[..., Any]) -> dict[str, Limits]:
    """Limits of ``func``'s parameters: ``Annotated[float, limits(...)]`` hints, and the
    strict type of a plain number or flag (a plugin's parameters included)."""
    try:
        hints = get_type_hints(func, include_extras=True)
    except Exception:
        return {}
    out = {}
    for name, hint in hints.items():
        md = _limits_of(hint)
        if md is not None and name != "return":
            out[name] = md
    return out


def _validate_params(
    func: Callable[..., Any], label: str, params: Mapping[str, Any], *, skip: int = 0
) -> dict[str, Any]:
    """Validate ``params`` against ``func``'s signature; return the given ones, coerced.

    Raises :class:`_FieldError` at the offending parameter.
    """
    model = _signature_model(func, label, skip)
    unknown = [k for k in params if k not in model.model_fields]
    if unknown:
        raise _FieldError(
            unknown[0],
            f"{label} takes no parameter {unknown[0]!r} (it takes {list(model.model_fields)})",
            show=False,
        )
    bounds = _signature_limits(func)
    for key, value in params.items():
        md = bounds.get(key)
        problem = None if md is None else value_problem(value, md)
        if problem is not None:
            raise _FieldError(key, f"{label}: {key} {problem}", value)
    try:
        obj = model.model_validate(dict(params))
    except ValidationError as err:
        e = err.errors()[0]
        key = str(e["loc"][0]) if e["loc"] else label
        msg = _pydantic_text(e, model, e["loc"])
        raise _FieldError(
            key, f"{label}: {msg}", e.get("input"), show=e["type"] != "missing"
        ) from None
    return {k: getattr(obj, k) for k in params}


# ----------------------------------------------------------------------------------------
# Config tables derived from the core parameter dataclasses
# ----------------------------------------------------------------------------------------

#: Bounds the engine adds to fields the core accepts unbounded: they size arrays (taps,
#: correlator samples, the receiver's search window) and so bound a chunk's memory.
ENGINE_LIMITS: dict[str, dict[str, dict[str, float]]] = {
    "LinkParams": {"n_paths": {"le": 64}},
    "MeasurementParams": {"oversampling": {"le": 64}, "prior_halfwidth": {"le": 1e-3}},
}

_CORE_FIELD = re.compile(r"^(?:\w+Params)\.(\w+)(?:\s*=\s*.*?)?\s+(must\b.*|is\b.*)$")


def _core_error(err: ValueError, config_fields: Mapping[str, str]) -> _FieldError | ValueError:
    """Map a core dataclass's ``ValueError`` (``"LinkParams.fc = ... must be ..."``) to the
    config key it concerns, with the core's own words for what is wrong."""
    text = " ".join(str(err).split())
    m = _CORE_FIELD.match(text)
    if not m or m.group(1) not in config_fields:
        return ValueError(text)
    what = re.sub(r",? got .*$", "", m.group(2))
    return _FieldError(config_fields[m.group(1)], what)


def _derive_config(
    core: type,
    name: str,
    doc: str,
    *,
    split: Mapping[str, tuple[str, str]] | None = None,
    check: Callable[[Any], None] | None = None,
) -> type[_Model]:
    """A config model with the fields (names, types, defaults) of the dataclass ``core``.

    Types and defaults come from the dataclass; values are checked by building the core
    object (its ``__post_init__`` is the one place a field's range is stated), and its
    ``ValueError`` becomes an error at the key it names. ``split`` turns a tuple field
    into two config keys (``rician_k_range`` -> ``rician_k_min``, ``rician_k_max``);
    ``check`` validates further (e.g. a measurement model's options by its signature).
    """
    split = dict(split or {})
    meanings = attribute_docs(core)
    hints = get_type_hints(core)
    engine = ENGINE_LIMITS.get(core.__name__, {})
    fields: dict[str, Any] = {}
    owner: dict[str, str] = {}  # core field -> config key its errors are reported at
    for f in dataclasses.fields(core):
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        # The field's own limits (the core's single statement of its range and unit),
        # tightened by the engine's; checked strictly before the core object is built.
        md = Limits({**f.metadata, **engine.get(f.name, {})}) if f.metadata else None
        if f.name in split:
            lo_key, hi_key = split[f.name]
            lo, hi = default
            one = Limits({k: v for k, v in (md or {}).items() if k != "pair"})
            what = meanings.get(f.name, "")
            fields[lo_key] = (Annotated[float, one], Field(lo, description=f"Lower end: {what}"))
            fields[hi_key] = (Annotated[float, one], Field(hi, description=f"Upper end: {what}"))
            owner[f.name] = lo_key
            continue
        tp = hints[f.name]
        if md is not None:
            tp = Annotated[tp, md]
        elif f.name in engine:
            tp = Annotated[tp, Field(**engine[f.name])]
        fields[f.name] = (tp, Field(default, description=meanings.get(f.name)))
        owner[f.name] = f.name

    def build(values: dict[str, Any]) -> Any:
        kw = dict(values)
        for core_name, (lo_key, hi_key) in split.items():
            kw[core_name] = (kw.pop(lo_key), kw.pop(hi_key))
        return core(**kw)

    def _check(self: _Model) -> _Model:
        try:
            build(self.model_dump())
        except ValueError as err:
            mapped = _core_error(err, owner)
            if isinstance(mapped, _FieldError):
                mapped.value = getattr(self, mapped.field)
                if mapped.field in {lo for lo, _ in split.values()}:
                    pair = next(p for p in split.values() if p[0] == mapped.field)
                    mapped.value = (getattr(self, pair[0]), getattr(self, pair[1]))
            raise mapped from None
        if check is not None:
            check(self)
        return self

    model = create_model(
        name,
        __base__=_Model,
        __module__=__name__,
        __doc__=doc,
        __validators__={"_check_core": model_validator(mode="after")(_check)},
        **fields,
    )
    model.to_core = lambda self: build(self.model_dump())  # type: ignore[attr-defined]
    model.__core__ = core  # type: ignore[attr-defined]
    return model


def attribute_docs(cls: type) -> dict[str, str]:
    """Attribute name -> its meaning, from the numpydoc ``Attributes`` section of ``cls``'s
    docstring (lines joined, inline markup kept)."""
    doc = inspect.cleandoc(cls.__doc__ or "")
    m = re.search(
        r"^(?:Attributes|Parameters)\n-+\n(.*?)(?:\n\n[A-Z][a-z]+\n-+\n|\Z)", doc, re.S | re.M
    )
    if not m:
        return {}
    out: dict[str, str] = {}
    name = None
    for line in m.group(1).splitlines():
        head = re.match(r"^(\w+)\s*:", line)
        if head and not line.startswith(" "):
            name = head.group(1)
            out[name] = ""
        elif name is not None and line.strip():
            out[name] = (out[name] + " " + line.strip()).strip()
    return out


LinkConfig = _derive_config(
    LinkParams,
    "LinkConfig",
    """Link budget and multipath: the fields of :class:`hexloc.link.LinkParams` (paper,
    Table I), with ``rician_k_range`` written as ``rician_k_min`` and ``rician_k_max``.
    ``to_core()`` gives the :class:`~hexloc.link.LinkParams`.""",
    split={"rician_k_range": ("rician_k_min", "rician_k_max")},
)


def _check_model_options(cfg: Any) -> None:
    """A measurement model's ``options``, typed by its class's ``__init__``."""
    from hexloc import measurement

    cls = measurement.get(cfg.model)
    try:
        _validate_params(cls.__init__, f"measurement model {cfg.model!r}", cfg.options, skip=2)
    except _FieldError as err:
        raise _FieldError(f"options.{err.field}", str(err), err.value, show=err.show) from None
    try:
        cls(cfg.to_core(), **cfg.options)  # the model's own checks of its settings
    except (ValueError, TypeError) as err:
        raise _FieldError("options", " ".join(str(err).split()), dict(cfg.options)) from None


MeasurementConfig = _derive_config(
    MeasurementParams,
    "MeasurementConfig",
    """TDoA measurement model: the fields of :class:`hexloc.measurement.MeasurementParams`;
    ``model`` is any registered measurement model (a plugin's included), ``options`` the
    keyword parameters of its class. ``to_core()`` gives the
    :class:`~hexloc.measurement.MeasurementParams`.""",
    check=_check_model_options,
)


ClockConfig = _derive_config(
    ClockParams,
    "ClockConfig",
    """Node clocks of a flight (``scenario.clock``): the fields of
    :class:`hexloc.flight.ClockParams` (``sync_interval`` [s], ``frequency_error_std``
    [-], ``frequency_noise_psd`` [s^2/s]); ``sync_interval = 0`` synchronises every epoch
    (the snapshot model). Sweepable as ``"clock.sync_interval"``.""",
)

SpatialConfig = _derive_config(
    SpatialParams,
    "SpatialConfig",
    """Correlation distances of a flight's links along the path (``scenario.spatial``):
    the fields of :class:`hexloc.flight.SpatialParams` [m]; 0 draws every epoch
    independently.""",
)

EkfConfig = _derive_config(
    EkfParams,
    "EkfConfig",
    """Options of the constant-velocity TDoA EKF: the fields of
    :class:`hexloc.flight.EkfParams`.""",
)

StreamConfig = _derive_config(
    StreamParams,
    "StreamConfig",
    """Options of the localizer's filter (a tracker's default kind, ``stream``): the fields
    of :class:`hexloc.flight.stream.StreamParams`.""",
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

    model_config = ConfigDict(
        extra="allow",
        frozen=True,
        validate_default=True,
        allow_inf_nan=False,
        use_attribute_docstrings=True,
    )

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


#: Largest number of rows a run may plan (trials x points x selectors x solvers).
MAX_ROWS = 2_000_000_000
#: Largest number of trials of one experiment.
MAX_TRIALS = 1_000_000_000
#: Largest chunk (trials per stored file) and random-stream block.
MAX_CHUNK = 1_000_000
#: Largest number of epochs of one flight (rate x duration).
MAX_EPOCHS = 1_000_000
#: Longest flight (a day). [s]
MAX_DURATION = 86_400.0

_TRAJECTORY_ARGS = 3  # (rng, n_trials, times) come first in every trajectory generator


def _finite_values(value: Any) -> bool:
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, list | tuple):
        return all(_finite_values(v) for v in value)
    return True


class FlightConfig(_Model):
    """An experiment's flight (``flight = { trajectory = "line", speed = 10.0, ... }``).

    ``trajectory`` is a kind of :data:`hexloc.flight.TRAJECTORIES` (``line``,
    ``waypoints``, ``lawnmower``, ``random_waypoint``); every key besides the ones below
    is a parameter of that generator (e.g. ``start`` [m], ``heading`` [deg], ``speed``
    [m/s], ``points``, ``rectangle``, ``lane_spacing``); a parameter left out that the
    generator can draw (a line's ``start`` and ``heading``, the waypoints) is drawn per
    trial, and ``height`` defaults to the scenario's ``h_uav``. Positions are in the
    deployment's frame (the hex grid's centre node at the origin).

    ``rate`` [Hz] and ``duration`` [s] give the epochs (``round(rate * duration)``);
    ``warmup`` [s] the epochs left out of the summaries (a filter's start);
    ``hysteresis_db`` keeps the reference node until another candidate is stronger by
    that margin [dB] (None or 0: the strongest every epoch); ``clock_aware`` lets solvers
    and trackers know the clock model; ``epoch_block`` epochs are batched together (it
    changes no number, only speed and memory).
    """

    model_config = ConfigDict(
        extra="allow",
        frozen=True,
        validate_default=True,
        allow_inf_nan=False,
        use_attribute_docstrings=True,
    )

    trajectory: str = "line"
    """Trajectory kind: ``line``, ``waypoints``, ``lawnmower`` or ``random_waypoint``."""
    rate: Annotated[float, limits(gt=0, le=1000, unit="Hz")] = 10.0
    """Epochs per second. [Hz]"""
    duration: Annotated[float, limits(gt=0, le=MAX_DURATION, unit="s")] = 20.0
    """Flight duration. [s]"""
    warmup: Annotated[float, limits(ge=0, le=MAX_DURATION, unit="s")] = 2.0
    """Start of the flight left out of the summaries (a filter's start). [s]"""
    hysteresis_db: Annotated[float | None, limits(ge=0, le=100, unit="dB", optional=True)] = None
    """Margin another candidate must exceed to replace the reference node; unset or 0: the strongest
    every epoch. [dB]"""
    clock_aware: bool = False
    """Whether solvers and trackers know the clock model."""
    epoch_block: Annotated[int, limits(ge=1, le=1024, integer=True)] = 16
    """Epochs batched together (speed and memory only; no number changes). [-]"""

    @model_validator(mode="after")
    def _check(self) -> FlightConfig:
        from hexloc.flight import TRAJECTORIES, epoch_times, make_trajectory
        from hexloc.flight.trajectory import PARAM_LIMITS

        if self.trajectory not in TRAJECTORIES:
            raise _FieldError(
                "trajectory",
                f"trajectory {self.trajectory!r} is not one of {sorted(TRAJECTORIES)}",
                show=False,
            )
        if self.rate * self.duration > MAX_EPOCHS:
            raise _FieldError(
                "duration",
                f"rate x duration = {self.rate * self.duration:g} epochs exceeds {MAX_EPOCHS:,}",
                self.duration,
            )
        times = epoch_times(self.rate, self.duration)
        if self.warmup >= times[-1] + 1.0 / self.rate:
            raise _FieldError(
                "warmup", f"warmup leaves no epoch of the {self.duration:g} s flight", self.warmup
            )
        func = TRAJECTORIES[self.trajectory]
        params = list(inspect.signature(func).parameters)[_TRAJECTORY_ARGS:]
        for key, value in self.options.items():
            if key not in params:
                raise _FieldError(
                    key,
                    f"trajectory {self.trajectory!r} takes no parameter {key!r} (it takes "
                    f"{params})",
                    show=False,
                )
            if not _finite_values(value):
                raise _FieldError(key, "must be finite", value)
            md = PARAM_LIMITS.get(key)
            problem = None if md is None else value_problem(value, md)
            if problem is not None:
                raise _FieldError(key, problem, value)
        import numpy as np

        try:  # the generator's own checks, on one trial
            make_trajectory(
                self.trajectory,
                np.random.default_rng(0),
                1,
                rate=self.rate,
                duration=self.duration,
                **self.options,
            )
        except (ValueError, TypeError) as err:
            text = " ".join(str(err).split())
            m = re.match(r"^(\w+)\s*=", text)
            key = m.group(1) if m and m.group(1) in self.options else "trajectory"
            raise _FieldError(key, text, show=False) from None
        return self

    @property
    def options(self) -> dict[str, Any]:
        """The trajectory generator's parameters as given."""
        return dict(self.__pydantic_extra__ or {})

    @property
    def n_epochs(self) -> int:
        """Epochs of the flight."""
        from hexloc.flight import epoch_times

        return int(epoch_times(self.rate, self.duration).size)


#: Largest node coordinate a layout may hold (100 km): beyond it the links leave every
#: model's validity and the geometry loses precision. [m]
MAX_COORDINATE = 1.0e5

#: Largest ``scenario.uav_offset`` and ``scenario.uav_area_scale``: ten deployment radii
#: out, every node is in one narrow cone and the links leave the models' range. [-]
MAX_UAV_OFFSET = 10.0

#: Highest node (antenna) height: the tallest rooftop mast the channel models cover. [m]
MAX_NODE_HEIGHT = 300.0

#: The base scenario fields: they always enter a scenario's random-stream key. Any other
#: field enters only when it differs from its default, so adding a field never moves the
#: numbers of a config that does not use it.
_STREAM_BASE_FIELDS = {
    "": {
        "h_uav", "spacing", "rings", "layout", "node_height_min", "node_height_max",
        "delta_los", "channel_mode", "n_max", "altitude_std", "gps_std",
        "rssi_error_std_db", "link", "measurement",
    },
    "link": {
        "fc", "tx_power_dbm", "noise_floor_dbm", "bandwidth", "signal_duration",
        "rician_k_min", "rician_k_max", "n_paths", "max_excess_delay", "shadowing",
    },
    "measurement": {
        "model", "interference_factor", "whitening_gain", "sync_std", "oversampling",
        "detector", "first_path_threshold_db", "first_path_noise_margin_db", "pulse",
        "rolloff", "prior_halfwidth",
    },
}  # fmt: skip


class ScenarioConfig(_Model):
    """One scenario: deployment, channel, link, measurement and UAV side information.

    ``layout`` names a CSV of node coordinates (x, y[, z]) to use instead of the hex grid
    (a relative path is taken relative to the config file); the UAV is then drawn in the
    disc of radius ``spacing / 2`` around the node nearest to the layout's centroid.
    ``rings`` (default: enough for ``n_max`` plus a margin) sizes the hex grid.

    The UAV placement (:func:`hexloc.deployment.draw_uav`, ``docs/models/geometry.md``):
    ``uav_placement = "disc"`` (default) draws in that disc, its centre moved by
    ``uav_offset`` x r_K [-] along ``uav_bearing`` [deg, counter-clockwise from +x], r_K
    the largest node distance from the layout's centroid (K R for the hex grid):
    ``uav_offset = 1`` centres it on an outer corner node, above 1 outside the deployment.
    ``"area"`` draws uniformly over the layout's convex hull scaled by ``uav_area_scale``
    [-] about the centre node (and moved by the offset likewise; the disc ignores the
    scale). At their defaults these fields draw exactly what the paper's disc draws.
    """

    h_uav: Annotated[float, limits(gt=0, le=300, unit="m")] = 20.0
    """UAV height above the ground. [m]"""
    spacing: Annotated[float, limits(gt=0, le=2000, unit="m")] = 90.0
    """Hex-grid spacing R between neighbouring nodes. [m]"""
    rings: Annotated[int | None, limits(ge=1, le=30, integer=True, optional=True)] = None
    """Rings K of the hex grid around the centre node; unset: enough for ``n_max`` plus a margin.
    [-]"""
    layout: str | None = None
    """CSV of node coordinates (x, y[, z]) used instead of the hex grid, relative to the config
    file; unset: the hex grid."""
    node_height_min: Annotated[float, limits(ge=0, le=MAX_NODE_HEIGHT, unit="m")] = 0.0
    """Lowest node antenna height (heights are drawn uniformly between min and max). [m]"""
    node_height_max: Annotated[float, limits(ge=0, le=MAX_NODE_HEIGHT, unit="m")] = 5.0
    """Highest node antenna height. [m]"""
    delta_los: Annotated[float, limits(ge=-1, le=1)] = 0.0
    """Shift added to every link's LOS probability (clipped to [0, 1]). [-]"""
    channel_mode: Literal["paper", "3gpp"] = "paper"
    """Channel model: the paper's or the 3GPP one."""
    n_max: Annotated[int, limits(ge=3, le=100, integer=True)] = 20
    """Candidate nodes per trial: the ``n_max`` strongest by RSSI. [-]"""
    altitude_std: Annotated[float, limits(gt=0, le=100, unit="m")] = 1.0
    """Standard deviation of the UAV's altimeter reading. [m]"""
    gps_std: Annotated[float, limits(gt=0, le=1e4, unit="m")] = math.sqrt(5.0)
    """Standard deviation per axis of the GPS guess the solver starts from. [m]"""
    rssi_error_std_db: Annotated[float, limits(ge=0, le=30, unit="dB")] = 0.0
    """Standard deviation of the RSSI measurement error the selectors see. [dB]"""
    link: LinkConfig = LinkConfig()
    """Link budget and multipath (the table below)."""
    measurement: MeasurementConfig = MeasurementConfig()
    """TDoA measurement model (the table below)."""
    clock: ClockConfig = ClockConfig()  # type: ignore[valid-type]
    """Node clocks of a flight (the table below)."""
    spatial: SpatialConfig = SpatialConfig()  # type: ignore[valid-type]
    """Correlation distances of a flight's links (the table below)."""
    # Where the UAV is (docs/models/geometry.md): the paper's disc, moved by uav_offset x r_K
    # along uav_bearing, or uniform over the deployment (uav_placement = "area").
    uav_placement: Literal["disc", "area"] = "disc"
    """Where the UAV is drawn: the disc of radius R/2 around the central node, or uniformly over the
    deployment."""
    uav_offset: Annotated[float, limits(ge=0, le=MAX_UAV_OFFSET)] = 0.0
    """Shift of the UAV's draw area from the centre, in units of the largest
    node distance r_K. [-]"""
    uav_bearing: Annotated[float, limits(ge=-360, le=360, unit="deg")] = 0.0
    """Direction of that shift, counter-clockwise from +x. [deg]"""
    uav_area_scale: Annotated[float, limits(gt=0, le=MAX_UAV_OFFSET)] = 1.0
    """Scale of the deployment's convex hull for ``uav_placement = "area"``. [-]"""

    @field_validator("layout")
    @classmethod
    def _layout_readable(cls, value: str | None) -> str | None:
        if value is not None:
            from hexloc.deployment import as_layout

            try:
                xy = as_layout(value)
            except (ValueError, OSError) as err:
                raise ValueError(str(err)) from None
            far = float(abs(xy).max())
            if far > MAX_COORDINATE:
                raise ValueError(
                    f"layout {value}: a coordinate of {far:g} m lies beyond {MAX_COORDINATE:g} m"
                )
        return value

    @model_validator(mode="after")
    def _check(self) -> ScenarioConfig:
        from hexloc.channel import height_range

        lo, hi = height_range(self.channel_mode)
        if not lo <= self.h_uav <= hi:
            raise ValueError(
                f"h_uav = {self.h_uav:g} m is outside [{lo:g}, {hi:g}] m of channel_mode "
                f"{self.channel_mode!r}"
            )
        if self.node_height_min > self.node_height_max:
            raise ValueError("node_height_min must not exceed node_height_max")
        return self

    def n_nodes(self) -> int:
        """Number of nodes of the deployment (the layout's rows or the hex grid's)."""
        if self.layout is not None:
            from hexloc.deployment import as_layout

            return int(as_layout(self.layout).shape[0])
        from hexloc.deployment import default_rings

        k = self.rings if self.rings is not None else default_rings(self.n_max)
        return 1 + 3 * k * (k + 1)

    def stream_data(self) -> dict[str, Any]:
        """What a scenario's random streams are keyed by: its JSON dump, without the fields
        outside the base set (:data:`_STREAM_BASE_FIELDS`) that are at their default. A
        layout file stands for its content, so a copy of it at another path draws the same
        numbers."""
        data = map_layouts(self.model_dump(mode="json"), lambda f: f"sha256:{_file_digest(f)}")
        default = type(self)().model_dump(mode="json")
        keep = _STREAM_BASE_FIELDS

        def prune(d: dict[str, Any], ref: dict[str, Any], part: str) -> dict[str, Any]:
            out = {}
            for k, v in d.items():
                if isinstance(v, dict) and k in keep:
                    out[k] = prune(v, ref.get(k, {}), k)
                elif k in keep.get(part, set()) or v != ref.get(k):
                    out[k] = v
            return out

        return prune(data, default, "")

    def link_params(self) -> LinkParams:
        """The core :class:`~hexloc.link.LinkParams` of this scenario."""
        return self.link.to_core()

    def measurement_params(self) -> MeasurementParams:
        """The core :class:`~hexloc.measurement.MeasurementParams` of this scenario."""
        return self.measurement.to_core()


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

    model_config = ConfigDict(
        extra="allow",
        frozen=True,
        validate_default=True,
        allow_inf_nan=False,
        use_attribute_docstrings=True,
    )

    name: str
    """A registered selector (``fixed``, ``alg1``, ``objective``, ``crlb_greedy``,
    ``oracle``, ``empirical``, a plugin's); every other key is one of its parameters
    (``fixed``: ``n``; ``empirical``: ``source``)."""

    @model_validator(mode="after")
    def _check(self) -> SelectorConfig:
        # The oracle is registered by hexloc.experiment.evaluation, which the package
        # imports (through the pipeline) before any config can be validated.
        from hexloc import selection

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
    options: dict[str, Any] = {}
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


def _sweep_value_key(value: Any) -> str:
    return json.dumps(value, sort_keys=True)


class ExperimentConfig(_Model):
    """One experiment: scenario overrides, sweep axes, selectors and solvers."""

    name: Annotated[str, Field(min_length=1, pattern=r"^[A-Za-z0-9_\-]+$")]
    """Name of the experiment (column ``experiment``; letters, digits, ``_`` and ``-``)."""
    description: str = ""
    """One line on what the experiment shows (report)."""
    trials: Annotated[int | None, limits(ge=1, le=MAX_TRIALS, integer=True, optional=True)] = None
    """Trials per sweep point of this experiment; unset: the run's ``trials``. [-]"""
    scenario: dict[str, Any] = {}
    """Scenario keys this experiment overrides (dotted for tables: ``"measurement.model"``)."""
    sweep: dict[str, list[Any]] = {}
    """Scenario keys (dotted for tables: ``"link.bandwidth"``) and the list of values each takes;
    the sweep points are their product."""
    selectors: Annotated[list[SelectorConfig], Field(min_length=1)]
    """The selectors every trial is evaluated with (``{ name = ..., <parameters> }``)."""
    solvers: Annotated[list[SolverConfig], Field(min_length=1)]
    """The solvers and weightings every selection is solved with."""
    flight: FlightConfig | None = None
    """A flight along a trajectory instead of snapshot trials (the table
    below); unset: snapshots."""
    trackers: list[TrackerConfig] = []
    """Tracking filters run beside a flight's per-epoch fix."""

    @model_validator(mode="after")
    def _check_flight(self) -> ExperimentConfig:
        if self.flight is None:
            if self.trackers:
                raise ValueError("trackers need a flight table (they track along a path)")
            return self
        names = [t.name for t in self.trackers]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"tracker {dup[0]!r} is listed twice")
        height = self.flight.options.get("height")
        if height is not None:
            # One height per flight: the flight's own ``height`` would fly every point of an
            # h_uav sweep at that height while the rows said otherwise.
            if "h_uav" in self.sweep:
                raise _FieldError(
                    "flight.height",
                    f"flight height = {height:g} m conflicts with the h_uav sweep "
                    f"{self.sweep['h_uav']} (set one: the sweep flies each point at its h_uav)",
                    show=False,
                )
            h = self.scenario.get("h_uav")
            if h is not None and h != height:
                raise _FieldError(
                    "flight.height",
                    f"flight height = {height:g} m disagrees with scenario.h_uav = {h:g} m "
                    "(set one: the flight flies at h_uav when it has no height)",
                    show=False,
                )
        evaluation = [s.name for s in self.selectors if s.evaluation is not None]
        if evaluation:
            raise ValueError(
                f"selector {evaluation[0]!r} cannot run in a flight (choose per epoch with "
                "fixed, alg1 or another mask selector)"
            )
        return self

    @model_validator(mode="after")
    def _check(self) -> ExperimentConfig:
        for key, values in self.sweep.items():
            if not values:
                raise ValueError(f"sweep.{key} must be a non-empty list")
            for v in values:
                if isinstance(v, dict | list):
                    raise _FieldError(
                        f"sweep.{key}",
                        "a sweep value must be a single value, not a table or a list "
                        "(sweep the table's own keys, e.g. 'link.bandwidth')",
                        v,
                    )
            seen = [_sweep_value_key(v) for v in values]
            dup = next((v for v, k in zip(values, seen, strict=True) if seen.count(k) > 1), None)
            if dup is not None:
                raise _FieldError(f"sweep.{key}", "the sweep lists a value twice", dup)
        names = [s.name for s in self.selectors]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"selector {dup[0]!r} is listed twice (list all fixed N in one n)")
        solvers = [sv.label for sv in self.solvers]
        dup = sorted({n for n in solvers if solvers.count(n) > 1})
        if dup:
            raise ValueError(f"solver {dup[0]!r} is listed twice")
        if any(s.evaluation == "oracle" for s in self.selectors) and "fixed" not in names:
            raise ValueError("selector 'oracle' needs a 'fixed' selector in the same experiment")
        return self

    def masks_per_solver(self) -> int:
        """Rows per trial and solver: one per selector, one per fixed N."""
        return sum(max(1, len(s.fixed_ns)) for s in self.selectors)

    def rows_per_mask(self) -> int:
        """Rows per trial, mask and solver: 1, or for a flight one per epoch and estimate
        (the snapshot fix and each tracker)."""
        if self.flight is None:
            return 1
        return self.flight.n_epochs * (1 + len(self.trackers))


class RunConfig(_Model):
    """A whole run: seed, trials, chunking, plugins, the base scenario and the experiments.

    ``plugins`` lists the user's files (relative to the config file) or modules that
    register selectors, solvers or measurement models (see :mod:`hexloc.plugins`); the
    resolved config records each with its path and content hash.
    """

    name: str = "run"
    """Name of the run (reports, summaries)."""
    seed: Annotated[int, limits(ge=0, le=2**63 - 1, integer=True)] = 0
    """Seed of every random stream of the run. [-]"""
    trials: Annotated[int, limits(ge=1, le=MAX_TRIALS, integer=True)] = 1000
    """Trials per sweep point (an experiment's ``trials`` overrides it). [-]"""
    chunk_size: Annotated[int, limits(ge=1, le=MAX_CHUNK, integer=True)] = 1000
    """Trials per stored chunk (a multiple of ``rng_block``). [-]"""
    rng_block: Annotated[int, limits(ge=1, le=MAX_CHUNK, integer=True)] = 100
    """Trials per random-stream block: results do not depend on chunking or workers. [-]"""
    plugins: tuple[PluginSpec, ...] = ()
    """Files (relative to the config) or modules that register selectors, solvers or measurement
    models."""
    scenario: ScenarioConfig = ScenarioConfig()
    """The base scenario every experiment starts from (the table below)."""
    experiments: Annotated[list[ExperimentConfig], Field(min_length=1)]
    """The experiments (``[[experiments]]``, the table below)."""

    @model_validator(mode="after")
    def _check(self) -> RunConfig:
        if self.chunk_size % self.rng_block:
            raise ValueError(
                f"chunk_size = {self.chunk_size} must be a multiple of rng_block = "
                f"{self.rng_block} (random streams are per block of trials)"
            )
        names = [e.name for e in self.experiments]
        if len(set(names)) != len(names):
            raise ValueError("experiment names must be unique")
        for e in self.experiments:
            if e.trials is not None and e.trials > MAX_TRIALS:
                raise ValueError(
                    f"experiments.{e.name}.trials = {e.trials} exceeds {MAX_TRIALS:.0e}"
                )
            for s in e.selectors:
                if s.evaluation != "empirical" or s.source is None:
                    continue
                if s.source not in names:
                    raise ValueError(
                        f"experiments.{e.name}: empirical source {s.source!r} is not an experiment"
                    )
                if s.source == e.name:
                    raise ValueError(f"experiments.{e.name}: empirical source cannot be itself")
                src = next(x for x in self.experiments if x.name == s.source)
                have = {sv.label for sv in src.solvers}
                if not any(x.name == "fixed" for x in src.selectors):
                    raise ValueError(
                        f"experiments.{e.name}: empirical source {s.source!r} has no "
                        "'fixed' selector"
                    )
                need = (
                    [f"{s.source_solver}/{s.source_weights}"]
                    if s.source_solver
                    else [sv.label for sv in e.solvers]
                )
                missing = [n for n in need if n not in have]
                if missing:
                    raise ValueError(
                        f"experiments.{e.name}: empirical source {s.source!r} does not run "
                        f"solver {missing[0]}"
                    )
        cycle = _source_cycle(self)
        if cycle:
            raise ValueError(f"empirical sources form a cycle: {' -> '.join(cycle)}")
        return self

    def trials_of(self, experiment: ExperimentConfig) -> int:
        return experiment.trials if experiment.trials is not None else self.trials


def empirical_sources(experiment: ExperimentConfig) -> list[str]:
    """The experiments whose rows ``experiment``'s empirical selectors need."""
    return [
        s.source
        for s in experiment.selectors
        if s.evaluation == "empirical" and s.source is not None
    ]


def _source_cycle(run: RunConfig) -> list[str] | None:
    """A cycle of empirical sources (as a path a -> b -> a), or None."""
    deps = {e.name: empirical_sources(e) for e in run.experiments}
    state: dict[str, int] = {}

    def visit(n: str, path: list[str]) -> list[str] | None:
        state[n] = 1
        for m in deps.get(n, []):
            if state.get(m) == 1:
                return [*path[path.index(m) :], m] if m in path else [*path, m]
            if state.get(m) is None:
                found = visit(m, [*path, m])
                if found:
                    return found
        state[n] = 2
        return None

    for name in deps:
        if state.get(name) is None:
            found = visit(name, [name])
            if found:
                return found
    return None


class SweepPoint(_Model):
    """One point of an experiment's sweep: its index and fully resolved scenario."""

    experiment: str
    index: int
    scenario: ScenarioConfig
    axes: dict[str, Any]

    def axis_columns(self) -> dict[str, Any]:
        """Sweep axes as row columns (``link.bandwidth`` -> ``link_bandwidth``), with the
        validated values (an int in a float axis becomes a float); axes that already are
        standard columns (h_uav, spacing, delta_los, channel_mode, measurement.model) are
        left out."""
        return axis_columns(self.scenario, self.axes)


#: Scenario fields that every row already carries as a column of its own.
_ROW_FIELDS = {"h_uav", "spacing", "delta_los", "channel_mode", "measurement.model"}


def axis_columns(scenario: ScenarioConfig, axes: dict[str, Any]) -> dict[str, Any]:
    """See :meth:`SweepPoint.axis_columns`."""
    out = {}
    for key in axes:
        if key in _ROW_FIELDS:
            continue
        value: Any = scenario
        for part in key.split("."):
            value = getattr(value, part)
        out[key.replace(".", "_")] = value
    return out


def field_bounds() -> list[tuple[str, Limits]]:
    """Every bounded config key and its limits, in the config's own order: the run-wide
    keys, ``scenario`` and its tables (``link``, ``measurement``, ``clock``,
    ``spatial``), an experiment's ``flight`` and the trajectory parameters, and a
    tracker's options. The single source the checks and the documentation's table read."""
    from hexloc.flight.trajectory import PARAM_LIMITS

    out: list[tuple[str, Limits]] = []

    def visit(model: type[BaseModel], prefix: str) -> None:
        for name, info in model.model_fields.items():
            ann = info.annotation
            if isinstance(ann, type) and issubclass(ann, BaseModel):
                visit(ann, f"{prefix}{name}.")
                continue
            md = _limits_of(ann, info.metadata)
            if md is not None and set(md) - {"unit", "optional"}:
                out.append((f"{prefix}{name}", md))

    visit(RunConfig, "")
    visit(ExperimentConfig, "experiments.")
    visit(FlightConfig, "flight.")
    out += [(f"flight.{k}", md) for k, md in PARAM_LIMITS.items()]
    visit(StreamConfig, "trackers.")
    visit(EkfConfig, "trackers.")
    return out


def bounds_markdown() -> str:
    """The table of :func:`field_bounds` as Markdown (``docs/reliability.md`` includes it)."""
    from hexloc._validate import interval

    rows = ["| config key | allowed values |", "| --- | --- |"]
    for key, md in field_bounds():
        if md.get("boolean"):
            text = "true or false"
        elif "choices" in md:
            text = " or ".join(f"`{c}`" for c in md["choices"])
        else:
            text = interval(md) or "any number"
            if md.get("integer"):
                text = "an integer in " + text
            if md.get("pair"):
                text = "two numbers, each in " + text + ", lo <= hi"
        if md.get("optional"):
            text += ", or unset"
        rows.append(f"| `{key}` | {text} |")
    rows.append(f"| layout coordinates | within {MAX_COORDINATE:g} m of the origin |")
    rows.append(f"| planned rows of a run | at most {MAX_ROWS:,} |")
    rows.append(f"| epochs of a flight (rate x duration) | at most {MAX_EPOCHS:,} |")
    return "\n".join(rows) + "\n"


def _set_dotted(d: dict[str, Any], key: str, value: Any) -> None:
    parts = key.split(".")
    for p in parts[:-1]:
        d = d.setdefault(p, {})
        if not isinstance(d, dict):
            raise ConfigError(f"sweep key {key!r}: {p!r} is not a table")
    d[parts[-1]] = value


def sweep_points(run: RunConfig, experiment: ExperimentConfig) -> list[SweepPoint]:
    """Expand an experiment's sweep (cartesian product, in key order) into points."""
    base = run.scenario.model_dump()
    for k, v in experiment.scenario.items():
        _set_dotted(base, k, v)
    keys = list(experiment.sweep)
    points = []
    for i, combo in enumerate(itertools.product(*(experiment.sweep[k] for k in keys))):
        d = json.loads(json.dumps(base))
        for k, v in zip(keys, combo, strict=True):
            _set_dotted(d, k, v)
        try:
            sc = ScenarioConfig.model_validate(d)
        except ValidationError as err:
            where = dict(zip(keys, combo, strict=True))
            raise ConfigError(
                f"experiments.{experiment.name}: sweep point {where}: "
                f"{_first_error(err, ScenarioConfig)}"
            ) from None
        points.append(
            SweepPoint(
                experiment=experiment.name,
                index=i,
                scenario=sc,
                axes=dict(zip(keys, combo, strict=True)),
            )
        )
    return points


def _field_at(model: type[BaseModel], loc: Sequence[Any]) -> tuple[Any, dict[str, Any]] | None:
    """The model field a validation error's ``loc`` names, with the core dataclass's
    limits of that field (``{}`` for a model's own field); None where ``loc`` leaves
    the models (a dict's key, an option)."""
    from hexloc._validate import field_limits

    cur: Any = model
    field = None
    md: dict[str, Any] = {}
    for part in loc:
        if isinstance(part, int):
            continue
        if cur is None or part not in cur.model_fields:
            return None
        field = cur.model_fields[part]
        core = getattr(cur, "__core__", None)
        if core is not None:
            name = "rician_k_range" if part in ("rician_k_min", "rician_k_max") else part
            md = {
                **field_limits(core).get(name, {}),
                **ENGINE_LIMITS.get(core.__name__, {}).get(name, {}),
            }
        else:
            md = {}
        cur = _nested_model(field.annotation)
    return (field, md) if field is not None else None


#: Pydantic's error types, rewritten in this module's words (``{allowed}``: the field's
#: range or choices, ``{unit}``: its unit).
_TYPE_TEXT = {
    "greater_than": "is outside {allowed}{unit}",
    "greater_than_equal": "is outside {allowed}{unit}",
    "less_than": "is outside {allowed}{unit}",
    "less_than_equal": "is outside {allowed}{unit}",
    "float_parsing": "must be a number{unit}",
    "float_type": "must be a number{unit}",
    "int_parsing": "must be an integer{unit}",
    "int_type": "must be an integer{unit}",
    "int_from_float": "must be a whole number{unit}",
    "finite_number": "must be a finite number{unit}",
    "bool_parsing": "must be true or false",
    "bool_type": "must be true or false",
    "string_type": "must be a text",
    "literal_error": "must be {allowed}",
    "too_short": "must hold at least {min_length} item(s)",
    "list_type": "must be a list",
    "dict_type": "must be a table",
    "model_type": "must be a table",
    "missing": "is required",
    "string_pattern_mismatch": "must be letters, digits, '_' and '-' only",
    "string_too_short": "must not be empty",
}


def _pydantic_text(e: Mapping[str, Any], model: type[BaseModel], loc: Sequence[Any]) -> str:
    """A pydantic error's message in the documented style, with the field's range and
    unit (``is outside (0, 300] m``) where the models know them."""
    template = _TYPE_TEXT.get(e["type"])
    if template is None:
        return str(e["msg"]).removeprefix("Value error, ").replace("Input should be", "must be")
    found = _field_at(model, loc)
    allowed, unit = _bounds_of(*found) if found is not None else ("", "")
    if found is not None and not unit:
        unit = _described_unit(found[0].description or "")
    allowed = allowed.replace("`", "'")
    if allowed.startswith("an integer in "):
        allowed = allowed.removeprefix("an integer in ")
    if e["type"] == "literal_error" and not allowed:
        return str(e["msg"]).replace("Input should be", "must be")
    if template.startswith("is outside") and not allowed:
        return str(e["msg"]).replace("Input should be", "must be")
    ctx = dict(e.get("ctx") or {})
    unit_text = f" {unit}" if unit and unit != "-" else ""
    if not template.startswith("is outside") and unit_text:
        unit_text = f", in{unit_text}"
    return template.format(allowed=allowed, unit=unit_text, **ctx)


def _first_error(
    err: ValidationError, model: type[BaseModel] | None = None, prefix: str = ""
) -> str:
    """``<key>: <what is wrong> (got <value>)`` of a validation error, on one line, in
    this module's words with the key's range and unit (``model``: the model validated,
    the run config by default; ``prefix``: the key's path to it)."""
    model = RunConfig if model is None else model
    e = err.errors()[0]
    parts = [str(p) for p in e["loc"]]
    msg = _pydantic_text(e, model, e["loc"])
    got = e.get("input")
    if isinstance(got, dict) and parts and parts[-1] in got and e["type"] != "missing":
        got = got[parts[-1]]
    show = e["type"] not in ("extra_forbidden", "missing") and not isinstance(got, dict)
    cause = (e.get("ctx") or {}).get("error")
    if isinstance(cause, _FieldError):
        parts.append(cause.field)
        got, show = cause.value, cause.show and cause.value is not None
        msg = str(cause)
    if e["type"] == "extra_forbidden":
        msg = "unknown key"
    loc = prefix + ".".join(parts) if parts else prefix.rstrip(".")
    # The value once: not again when the message already quotes it (as a whole token).
    quoted = re.search(rf"(?<![\w.+-]){re.escape(repr(got))}(?![\w.])", msg) is not None
    tail = f" (got {got!r})" if show and not quoted else ""
    text = f"{loc}: {msg}{tail}" if loc else f"{msg}{tail}"
    return " ".join(text.split())


def _check_plan(run: RunConfig, points: dict[str, list[SweepPoint]]) -> None:
    """Checks that need the expanded sweep: fixed N against the candidates and nodes, the
    empirical coverage, the planned number of rows."""
    total_rows = 0
    for e in run.experiments:
        n_fixed = max((n for s in e.selectors for n in s.fixed_ns), default=0)
        for p in points[e.name]:
            if n_fixed > p.scenario.n_max:
                raise ConfigError(
                    f"experiments.{e.name}: fixed n = {n_fixed} exceeds scenario.n_max = "
                    f"{p.scenario.n_max} (the candidates a selector chooses from)"
                )
            nodes = p.scenario.n_nodes()
            if n_fixed > nodes:
                where = (
                    f"layout {p.scenario.layout}"
                    if p.scenario.layout is not None
                    else f"rings = {p.scenario.rings}"
                    if p.scenario.rings is not None
                    else "the default grid"
                )
                raise ConfigError(
                    f"experiments.{e.name}: selectors: fixed n = {n_fixed} exceeds the "
                    f"{nodes} nodes of the deployment ({where}) (got n = {n_fixed})"
                )
        for s in e.selectors:
            if s.evaluation != "empirical" or s.source is None:
                continue
            have = {
                (p.scenario.measurement.model, p.scenario.h_uav, p.scenario.spacing)
                for p in points[s.source]
                if p.scenario.delta_los == 0
            }
            for p in points[e.name]:
                need = (p.scenario.measurement.model, p.scenario.h_uav, p.scenario.spacing)
                if need not in have:
                    raise ConfigError(
                        f"experiments.{e.name}: empirical source {s.source!r} has no "
                        f"delta_los = 0 point with measurement.model = {need[0]!r}, "
                        f"h_uav = {need[1]:g}, spacing = {need[2]:g}"
                    )
        oracle = sum(1 for s in e.selectors if s.evaluation == "oracle")
        total_rows += (
            (run.trials_of(e) * len(points[e.name]) * (e.masks_per_solver() + oracle))
            * len(e.solvers)
            * e.rows_per_mask()
        )
    if total_rows > MAX_ROWS:
        raise ConfigError(
            f"the run plans {total_rows:,} rows (trials x points x selectors x solvers), more "
            f"than {MAX_ROWS:,} (got {total_rows})"
        )


def parse_config(
    data: dict[str, Any], *, source: str = "config", base: str | Path | None = None
) -> RunConfig:
    """Validate a config mapping; raise :class:`ConfigError` with a one-line message.

    Parameters
    ----------
    data : dict
        The parsed TOML.
    source : str
        How messages name the config (its path).
    base : path, optional
        Folder that relative plugin files are taken from (the config file's); default
        the current directory.
    """
    if not data:
        raise ConfigError(f"{source}: empty config (it needs at least one [[experiments]])")
    if "plugins" in data:
        # Plugins register names the rest of the config uses: load them first.
        try:
            specs = _plugins.resolve(data["plugins"], base)
            _plugins.ensure_loaded(specs)
        except _plugins.PluginError as err:
            raise ConfigError(f"{source}: plugins: {err}") from None
        data = {**data, "plugins": specs}
    try:
        run = RunConfig.model_validate(data)
    except ValidationError as err:
        raise ConfigError(f"{source}: {_first_error(err)}") from None
    try:
        for e in run.experiments:
            for key in e.sweep:
                if key.split(".")[0] not in ScenarioConfig.model_fields:
                    raise ConfigError(f"experiments.{e.name}.sweep.{key}: unknown scenario key")
            for key in e.scenario:
                if key.split(".")[0] not in ScenarioConfig.model_fields:
                    raise ConfigError(f"experiments.{e.name}.scenario.{key}: unknown scenario key")
        points = {e.name: sweep_points(run, e) for e in run.experiments}
        _check_plan(run, points)
    except ConfigError as err:
        raise ConfigError(f"{source}: {err}") from None
    return run


#: Largest config file read (a config is a few kB; a bigger file is not one).
MAX_CONFIG_BYTES = 16 * 1024 * 1024


def load_config(path: str | Path, *, trials: int | None = None) -> RunConfig:
    """Read and validate a TOML config; ``trials`` overrides every experiment's count."""
    path = Path(path)
    if not path.exists():
        raise ConfigError(f"{path}: no such config file")
    if path.is_dir():
        raise ConfigError(f"{path}: is a directory, not a config file")
    if not path.is_file():  # a FIFO, a device (/dev/zero), a socket: may never end
        raise ConfigError(
            f"{path}: not a regular file (a pipe, device or socket); give a TOML file"
        )
    if path.stat().st_size > MAX_CONFIG_BYTES:
        raise ConfigError(f"{path}: {path.stat().st_size:,} bytes is too large for a config")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"{path}: cannot read: {err}") from None
    text = text.removeprefix("\ufeff")  # a byte-order mark some editors write
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: invalid TOML: {err}") from None
    if trials is not None:
        if trials < 1:
            raise ConfigError(f"--trials must be >= 1 (got {trials})")
        data["trials"] = trials
        for e in data.get("experiments", []) or []:
            if isinstance(e, dict):
                e.pop("trials", None)
    _resolve_layouts(data, path.parent)
    return parse_config(data, source=str(path), base=path.parent)


def _resolve_layouts(data: dict[str, Any], base: Path) -> None:
    """Make relative ``layout`` paths relative to the config file's folder."""

    def fix(d: Any, key: str = "layout") -> None:
        if isinstance(d, dict) and isinstance(d.get(key), str) and not Path(d[key]).is_absolute():
            d[key] = str((base / d[key]).resolve())

    fix(data.get("scenario"))
    experiments = data.get("experiments")
    if not isinstance(experiments, list):
        return  # the validation reports it
    for e in experiments:
        if isinstance(e, dict):
            fix(e.get("scenario"))
            sweep = e.get("sweep")
            if isinstance(sweep, dict) and isinstance(sweep.get("layout"), list):
                sweep["layout"] = [
                    str((base / v).resolve())
                    if isinstance(v, str) and not Path(v).is_absolute()
                    else v
                    for v in sweep["layout"]
                ]


def _layout_files(obj: Any) -> set[str]:
    if isinstance(obj, dict):
        out = set()
        for k, v in obj.items():
            if k == "layout" and isinstance(v, str):
                out.add(v)
            elif k == "layout" and isinstance(v, list):
                out |= {x for x in v if isinstance(x, str)}
            else:
                out |= _layout_files(v)
        return out
    if isinstance(obj, list):
        return set().union(*(_layout_files(v) for v in obj)) if obj else set()
    return set()


def map_layouts(obj: Any, fn: Callable[[str], str]) -> Any:
    """A copy of a config mapping with every ``layout`` path (also in sweeps) replaced by
    ``fn(path)``."""
    if isinstance(obj, dict):
        out = {}
        for k, v in obj.items():
            if k == "layout" and isinstance(v, str):
                out[k] = fn(v)
            elif k == "layout" and isinstance(v, list):
                out[k] = [fn(x) if isinstance(x, str) else x for x in v]
            else:
                out[k] = map_layouts(v, fn)
        return out
    if isinstance(obj, list):
        return [map_layouts(v, fn) for v in obj]
    return obj


def layout_files(run: RunConfig) -> list[str]:
    """The layout files a config names (sorted)."""
    return sorted(_layout_files(run.model_dump(mode="json")))


def _file_digest(path: str) -> str | None:
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return None


def config_hash(run: RunConfig) -> str:
    """Stable hash of the resolved config, with each layout file it names standing for its
    content (what the results depend on): the same layout at another path, e.g. the copy
    a run directory keeps, gives the same hash."""
    data = map_layouts(run.model_dump(mode="json"), lambda f: f"sha256:{_file_digest(f)}")
    blob = json.dumps({"config": data}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


# -- the reference of every key ------------------------------------------------------------


def _bounds_of(field: Any, core_md: Mapping[str, Any] | None = None) -> tuple[str, str]:
    """(allowed values, unit) of a model field: pydantic constraints, a Literal's choices,
    the core dataclass's limits (``core_md``)."""
    import typing

    md: dict[str, Any] = dict(core_md or {})

    def visit(items: Any) -> None:
        for m in items:
            if isinstance(m, Limits):  # this module's own limits (the config's single source)
                for key, value in m.items():
                    if key == "unit" and value == "-":
                        continue
                    md.setdefault(key, value)
                continue
            for key in ("ge", "gt", "le", "lt"):
                if getattr(m, key, None) is not None:
                    md.setdefault(key, getattr(m, key))
            if hasattr(m, "metadata"):
                visit(m.metadata)

    visit(field.metadata)
    choices: list[Any] = []

    def visit_type(t: Any) -> None:
        if typing.get_origin(t) is Literal:
            choices.extend(typing.get_args(t))
        for arg in typing.get_args(t):
            if hasattr(arg, "metadata"):
                visit(arg.metadata)
            if typing.get_origin(arg) is Annotated:
                visit(arg.__metadata__)
            visit_type(arg)

    visit_type(field.annotation)
    if "le" in md and "lt" in md:
        md.pop("lt")
    unit = md.get("unit", "")
    if md.get("boolean") or field.annotation is bool:
        return "true or false", unit
    if choices or "choices" in md:
        return " or ".join(f"`{c}`" for c in (choices or md["choices"])), unit
    lo = md.get("ge", md.get("gt"))
    hi = md.get("le", md.get("lt"))
    if lo is None and hi is None:
        return "", unit
    left = "(" if "gt" in md or lo is None else "["
    right = ")" if "lt" in md or hi is None else "]"
    text = (
        f"{left}{'-inf' if lo is None else f'{lo:g}'}, {'inf' if hi is None else f'{hi:g}'}{right}"
    )
    if md.get("integer"):
        text = "an integer in " + text
    return text, unit


_UNIT_AT_END = re.compile(r"\s*\[([^\],\s]{1,10})\](?: \(linear\))?\.?$")


def _described_unit(description: str) -> str:
    """The unit a field's meaning ends with (``... [m]`` -> ``m``), or ``""``."""
    m = _UNIT_AT_END.search(" ".join(description.split()))
    return m.group(1) if m else ""


def _default_text(field: Any) -> str:
    if field.is_required():
        return "required"
    v = field.get_default(call_default_factory=True)
    if v is None:
        return "unset"
    if isinstance(v, BaseModel):
        return "(table)"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, str):
        return f'"{v}"'
    return json.dumps(v) if isinstance(v, list | dict | tuple) else str(v)


def _nested_model(annotation: Any) -> type[BaseModel] | None:
    import typing

    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in typing.get_args(annotation):
        found = _nested_model(arg)
        if found is not None:
            return found
    return None


def config_reference() -> list[dict[str, str]]:
    """Every key of a config with its default, unit, allowed values and meaning, in the
    order of the models (the run, ``[scenario]`` and its tables, ``[[experiments]]`` and
    its lists), from the models' own fields: their constraints, their attribute
    docstrings and, for the tables derived from a core dataclass, that class's field
    limits and documented attributes.

    Returns
    -------
    list of dict
        ``table`` (``""`` for the run's top level, else e.g. ``scenario.link`` or
        ``experiments[].selectors[]``), ``key``, ``default``, ``unit`` (the limits' unit
        or the meaning's trailing ``[unit]``; ``-`` for a pure number), ``allowed`` and
        ``meaning``.
    """
    from hexloc._validate import field_limits

    out: list[dict[str, str]] = []

    def walk(model: type[BaseModel], table: str) -> None:
        core = getattr(model, "__core__", None)
        limits = field_limits(core) if core is not None else {}
        extra = ENGINE_LIMITS.get(core.__name__, {}) if core is not None else {}
        nested: list[tuple[type[BaseModel], str]] = []
        for name, field in model.model_fields.items():
            core_name = "rician_k_range" if name in ("rician_k_min", "rician_k_max") else name
            md = {**limits.get(core_name, {}), **extra.get(core_name, {})}
            allowed, unit = _bounds_of(field, md)
            meaning = " ".join((field.description or "").split())
            m = _UNIT_AT_END.search(meaning)
            if m and not unit:
                unit = m.group(1)
            if m:
                meaning = meaning[: m.start()].rstrip()
            meaning = re.sub(r":math:`([^`]*)`", r"{math}`\1`", meaning)
            meaning = re.sub(r":(?:func|class|data|mod):`~?([^`]*)`", r"`\1`", meaning)
            meaning = meaning.replace("``", "`")
            sub = _nested_model(field.annotation)
            is_list = "list[" in str(field.annotation) or "tuple[" in str(field.annotation)
            out.append(
                {
                    "table": table,
                    "key": name,
                    "default": _default_text(field),
                    "unit": unit,
                    "allowed": allowed,
                    "meaning": meaning,
                }
            )
            if sub is not None and sub is not PluginSpec:
                prefix = f"{table}.{name}" if table else name
                nested.append((sub, prefix + ("[]" if is_list else "")))
        for sub, prefix in nested:
            walk(sub, prefix)
            if sub is TrackerConfig:  # every other key of a tracker is an option of its kind
                walk(StreamConfig, f"{prefix} (kind = stream)")
                walk(EkfConfig, f"{prefix} (kind = ekf)")

    walk(RunConfig, "")
    return out
