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

Every mistake (TOML syntax, empty file, unknown key, wrong type, value out of range,
missing file) is reported as a one-line :class:`ConfigError` naming the key.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

__all__ = [
    "ConfigError",
    "ExperimentConfig",
    "LinkConfig",
    "MeasurementConfig",
    "RunConfig",
    "ScenarioConfig",
    "SelectorConfig",
    "SolverConfig",
    "SweepPoint",
    "config_hash",
    "load_config",
    "parse_config",
]


class ConfigError(ValueError):
    """A user's configuration mistake; the message is one line naming the key."""


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)


class LinkConfig(_Model):
    """Link budget and multipath (SPEC section 2, paper Table I)."""

    fc: Annotated[float, Field(ge=0.5e9, le=100e9)] = 3.5e9
    tx_power_dbm: float = 15.0
    noise_floor_dbm: float = -91.0
    bandwidth: Annotated[float, Field(gt=0)] = 10e6
    signal_duration: Annotated[float, Field(gt=0)] | None = None
    rician_k_min: Annotated[float, Field(gt=0)] = 0.1
    rician_k_max: Annotated[float, Field(gt=0)] = 3.0
    n_paths: Annotated[int, Field(ge=1, le=64)] = 4
    max_excess_delay: Annotated[float, Field(gt=0)] = 200e-9
    shadowing: bool = True

    @model_validator(mode="after")
    def _k_order(self) -> LinkConfig:
        if self.rician_k_min > self.rician_k_max:
            raise ValueError("rician_k_min must not exceed rician_k_max")
        return self


class MeasurementConfig(_Model):
    """TDoA measurement model (SPEC section 5)."""

    model: Literal["crb", "crb_dense", "waveform"] = "crb"
    interference_factor: Annotated[float, Field(gt=0)] = 1.0
    whitening_gain: Annotated[float, Field(gt=0)] = 1.0
    sync_std: Annotated[float, Field(ge=0)] = 1e-9
    oversampling: Annotated[int, Field(ge=2, le=64)] = 4
    detector: Literal["peak", "first_path"] = "peak"
    first_path_threshold_db: Annotated[float, Field(lt=0)] = -10.0
    first_path_noise_margin_db: float = 10.0
    pulse: Literal["sinc", "rrc"] = "sinc"
    rolloff: Annotated[float, Field(gt=0, le=1)] = 0.25
    prior_halfwidth: Annotated[float, Field(ge=0, le=1e-3)] = 1e-6


class ScenarioConfig(_Model):
    """One scenario: deployment, channel, link, measurement and UAV side information.

    ``layout`` names a CSV of node coordinates (x, y[, z]) to use instead of the hex grid
    (a relative path is taken relative to the config file); the UAV is then drawn in the
    disc of radius ``spacing / 2`` around the node nearest to the layout's centroid.
    ``rings`` (default: enough for ``n_max`` plus a margin) sizes the hex grid.
    """

    h_uav: Annotated[float, Field(gt=0, le=300)] = 20.0
    spacing: Annotated[float, Field(gt=0, le=2000)] = 90.0
    rings: Annotated[int, Field(ge=1, le=30)] | None = None
    layout: str | None = None
    node_height_min: Annotated[float, Field(ge=0)] = 0.0
    node_height_max: Annotated[float, Field(ge=0)] = 5.0
    delta_los: Annotated[float, Field(ge=-1, le=1)] = 0.0
    channel_mode: Literal["paper", "3gpp"] = "paper"
    n_max: Annotated[int, Field(ge=3, le=100)] = 20
    altitude_std: Annotated[float, Field(gt=0)] = 1.0
    gps_std: Annotated[float, Field(gt=0)] = math.sqrt(5.0)
    rssi_error_std_db: Annotated[float, Field(ge=0)] = 0.0
    link: LinkConfig = LinkConfig()
    measurement: MeasurementConfig = MeasurementConfig()

    @field_validator("layout")
    @classmethod
    def _layout_readable(cls, value: str | None) -> str | None:
        if value is not None:
            from hexloc.deployment import as_layout

            try:
                as_layout(value)
            except (ValueError, OSError) as err:
                raise ValueError(str(err)) from None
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


_SELECTOR_PARAMS: dict[str, set[str]] = {
    "fixed": {"n"},
    "alg1": {"n_min", "n_cap"},
    "objective": {"n_min", "n_cap"},
    "crlb_greedy": {"min_gain", "n_min", "n_cap"},
    "empirical": {"source", "source_solver", "source_weights"},
    "oracle": set(),
}


class SelectorConfig(_Model):
    """A selector and its parameters. ``fixed`` takes ``n`` as an int or a list.

    ``empirical`` takes its N per (h_uav, spacing) from the delta_los = 0 fixed-N rows of
    experiment ``source``: by default those of the same solver and weights as the row it
    is evaluated with (each solver gets its own empirical N), or, with ``source_solver``
    and ``source_weights``, those of one named solver for all.
    """

    name: Literal["fixed", "alg1", "objective", "crlb_greedy", "empirical", "oracle"]
    n: int | list[int] | None = None
    n_min: Annotated[int, Field(ge=3)] | None = None
    n_cap: Annotated[int, Field(ge=3)] | None = None
    min_gain: Annotated[float, Field(ge=0, lt=1)] | None = None
    source: str | None = None
    source_solver: str | None = None
    source_weights: Literal["equal", "rssi", "true"] | None = None

    @model_validator(mode="after")
    def _check(self) -> SelectorConfig:
        given = {
            k for k in ("n", "n_min", "n_cap", "min_gain", "source") if getattr(self, k) is not None
        }
        extra = given - _SELECTOR_PARAMS[self.name]
        if extra:
            raise ValueError(f"selector {self.name!r} takes no parameter {sorted(extra)[0]!r}")
        if self.name == "fixed":
            if self.n is None:
                raise ValueError("selector 'fixed' needs n (an int or a list of ints)")
            ns = self.n if isinstance(self.n, list) else [self.n]
            if not ns or any(k < 3 for k in ns):
                raise ValueError("selector 'fixed': every n must be >= 3")
        if self.name == "empirical" and self.source is None:
            raise ValueError(
                "selector 'empirical' needs source (the experiment whose delta_los = 0 "
                "fixed-N results define the empirical N per (h_uav, spacing))"
            )
        if (self.source_solver is None) != (self.source_weights is None):
            raise ValueError("give both source_solver and source_weights, or neither")
        if self.name in ("alg1", "objective", "crlb_greedy"):
            lo = self.n_min if self.n_min is not None else 3
            hi = self.n_cap if self.n_cap is not None else 20
            if lo > hi:
                raise ValueError(
                    f"selector {self.name!r}: n_min = {lo} must not exceed n_cap = {hi}"
                )
        return self

    @property
    def fixed_ns(self) -> list[int]:
        if self.n is None:
            return []
        return list(self.n) if isinstance(self.n, list) else [self.n]


class SolverConfig(_Model):
    """A solver, the per-node std it weights with (SPEC section 6), and its options
    (keyword arguments of the solver function, e.g. ``{ max_iter = 300 }``)."""

    method: Literal["gd", "gauss_newton", "chan", "chan_altitude"] = "gauss_newton"
    weights: Literal["equal", "rssi", "true"] = "equal"
    options: dict[str, float | int | str | bool] = {}

    @model_validator(mode="after")
    def _check_options(self) -> SolverConfig:
        import inspect

        from hexloc.solvers import SOLVERS

        params = inspect.signature(SOLVERS[self.method]).parameters
        allowed = [k for k, p in params.items() if p.kind is inspect.Parameter.KEYWORD_ONLY]
        for key, value in self.options.items():
            if key not in allowed:
                raise ValueError(
                    f"solver {self.method!r} has no option {key!r} (it takes {allowed})"
                )
            default = params[key].default
            where = f"solver {self.method!r} option {key!r}"
            if isinstance(default, bool) or isinstance(value, bool):
                ok = isinstance(default, bool) and isinstance(value, bool)
            elif isinstance(default, int):
                ok = isinstance(value, int)
            elif isinstance(default, float):
                ok = isinstance(value, int | float)
            elif isinstance(default, str):
                ok = isinstance(value, str)
            else:
                ok = False
            if not ok:
                raise ValueError(
                    f"{where} = {value!r} must be of the type of its default {default!r}"
                )
            if isinstance(value, int | float) and not isinstance(value, bool):
                if value < 0 or (key.startswith("max_") and value < 1):
                    least = 1 if key.startswith("max_") else 0
                    raise ValueError(f"{where} = {value!r} must be >= {least}")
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


class ExperimentConfig(_Model):
    """One experiment: scenario overrides, sweep axes, selectors and solvers."""

    name: Annotated[str, Field(min_length=1, pattern=r"^[A-Za-z0-9_\-]+$")]
    description: str = ""
    trials: Annotated[int, Field(ge=1)] | None = None
    scenario: dict[str, Any] = {}
    sweep: dict[str, list[Any]] = {}
    selectors: Annotated[list[SelectorConfig], Field(min_length=1)]
    solvers: Annotated[list[SolverConfig], Field(min_length=1)]

    @model_validator(mode="after")
    def _check(self) -> ExperimentConfig:
        for key, values in self.sweep.items():
            if not values:
                raise ValueError(f"sweep.{key} must be a non-empty list")
        names = [s.name for s in self.selectors]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"selector {dup[0]!r} is listed twice (list all fixed N in one n)")
        solvers = [sv.label for sv in self.solvers]
        dup = sorted({n for n in solvers if solvers.count(n) > 1})
        if dup:
            raise ValueError(f"solver {dup[0]!r} is listed twice")
        if "oracle" in names and "fixed" not in names:
            raise ValueError("selector 'oracle' needs a 'fixed' selector in the same experiment")
        return self


class RunConfig(_Model):
    """A whole run: seed, trials, chunking, the base scenario and the experiments."""

    name: str = "run"
    seed: Annotated[int, Field(ge=0)] = 0
    trials: Annotated[int, Field(ge=1)] = 1000
    chunk_size: Annotated[int, Field(ge=1)] = 1000
    rng_block: Annotated[int, Field(ge=1)] = 100
    scenario: ScenarioConfig = ScenarioConfig()
    experiments: Annotated[list[ExperimentConfig], Field(min_length=1)]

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
            for s in e.selectors:
                if s.name == "empirical" and s.source not in names:
                    raise ValueError(
                        f"experiments.{e.name}: empirical source {s.source!r} is not an experiment"
                    )
                if s.name == "empirical" and s.source == e.name:
                    raise ValueError(f"experiments.{e.name}: empirical source cannot be itself")
                if s.name == "empirical":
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
        return self

    def trials_of(self, experiment: ExperimentConfig) -> int:
        return experiment.trials if experiment.trials is not None else self.trials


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
                f"experiments.{experiment.name}: sweep point {where}: {_first_error(err)}"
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


def _first_error(err: ValidationError) -> str:
    e = err.errors()[0]
    loc = ".".join(str(p) for p in e["loc"])
    msg = e["msg"].removeprefix("Value error, ")
    if e["type"] == "extra_forbidden":
        msg = "unknown key"
    got = e.get("input")
    tail = (
        ""
        if e["type"] in ("extra_forbidden", "missing") or isinstance(got, dict)
        else f" (got {got!r})"
    )
    text = f"{loc}: {msg}{tail}" if loc else f"{msg}{tail}"
    return " ".join(text.split())


def parse_config(data: dict[str, Any], *, source: str = "config") -> RunConfig:
    """Validate a config mapping; raise :class:`ConfigError` with a one-line message."""
    if not data:
        raise ConfigError(f"{source}: empty config (it needs at least one [[experiments]])")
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
        for e in run.experiments:
            n_fixed = max((n for s in e.selectors for n in s.fixed_ns), default=0)
            for p in points[e.name]:
                if n_fixed > p.scenario.n_max:
                    raise ConfigError(
                        f"experiments.{e.name}: fixed n = {n_fixed} exceeds scenario.n_max = "
                        f"{p.scenario.n_max} (the candidates a selector chooses from)"
                    )
            for s in e.selectors:
                if s.name != "empirical":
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
    except ConfigError as err:
        raise ConfigError(f"{source}: {err}") from None
    return run


def load_config(path: str | Path, *, trials: int | None = None) -> RunConfig:
    """Read and validate a TOML config; ``trials`` overrides every experiment's count."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such config file")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"{path}: cannot read: {err}") from None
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
    return parse_config(data, source=str(path))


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


def config_hash(run: RunConfig) -> str:
    """Stable hash of the resolved config and of the layout files it names (what the
    results depend on)."""
    data = run.model_dump(mode="json")
    files = {}
    for f in sorted(_layout_files(data)):
        try:
            files[f] = hashlib.sha256(Path(f).read_bytes()).hexdigest()
        except OSError:
            files[f] = None
    blob = json.dumps({"config": data, "layouts": files}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:16]
