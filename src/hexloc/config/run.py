"""The run config and its ``[[experiments]]``, and an experiment's sweep points."""

from __future__ import annotations

import itertools
import json
import weakref
from typing import Annotated, Any

from pydantic import Field, ValidationError, model_validator

from hexloc._validate import limits
from hexloc.config.algorithms import SelectorConfig, SolverConfig, TrackerConfig
from hexloc.config.base import _FieldError, _first_error, _Model
from hexloc.config.flight import FlightConfig
from hexloc.config.scenario import ScenarioConfig
from hexloc.errors import ConfigError
from hexloc.plugins import PluginSpec

#: Largest number of rows a run may plan (trials x points x selectors x solvers).
MAX_ROWS = 2_000_000_000
#: Largest number of trials of one experiment.
MAX_TRIALS = 1_000_000_000
#: Largest chunk (trials per stored file) and random-stream block.
MAX_CHUNK = 1_000_000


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
    scenario: dict[str, Any] = {}  # noqa: RUF012
    """Scenario keys this experiment overrides (dotted for tables: ``"measurement.model"``)."""
    sweep: dict[str, list[Any]] = {}  # noqa: RUF012
    """Scenario keys (dotted for tables: ``"link.bandwidth"``) and the list of values each takes;
    the sweep points are their product."""
    selectors: Annotated[list[SelectorConfig], Field(min_length=1)]
    """The selectors every trial is evaluated with (``{ name = ..., <parameters> }``)."""
    solvers: Annotated[list[SolverConfig], Field(min_length=1)]
    """The solvers and weightings every selection is solved with."""
    flight: FlightConfig | None = None
    """A flight along a trajectory instead of snapshot trials (the table
    below); unset: snapshots."""
    trackers: list[TrackerConfig] = []  # noqa: RUF012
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


#: The scenario's own row columns, snapshot and flight alike: column -> the scenario key
#: it holds. A sweep over one of these keys adds no axis column.
ROW_SCENARIO_COLUMNS = {
    "h_uav": "h_uav",
    "spacing": "spacing",
    "delta_los": "delta_los",
    "channel_mode": "channel_mode",
    "measurement": "measurement.model",
}


def row_constants(scenario: ScenarioConfig) -> dict[str, Any]:
    """The columns of :data:`ROW_SCENARIO_COLUMNS` with ``scenario``'s values (the same
    for every row of a sweep point)."""
    out = {}
    for column, key in ROW_SCENARIO_COLUMNS.items():
        value: Any = scenario
        for part in key.split("."):
            value = getattr(value, part)
        out[column] = value
    return out


def axis_columns(scenario: ScenarioConfig, axes: dict[str, Any]) -> dict[str, Any]:
    """See :meth:`SweepPoint.axis_columns`."""
    row_keys = set(ROW_SCENARIO_COLUMNS.values())
    out = {}
    for key in axes:
        if key in row_keys:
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


#: The points of the latest expanded experiments, by the identities of the (frozen) run
#: and experiment they come from, which the entry keeps weak references to: a run asks
#: for them several times (its check, its chunk count, its plan, its summary, its model
#: figures), and validating every point's scenario anew cost ``reproduce --quick`` 0.2 s.
_POINTS: dict[tuple[int, int], tuple[weakref.ref, weakref.ref, tuple[SweepPoint, ...]]] = {}
_POINTS_KEPT = 64


def sweep_points(run: RunConfig, experiment: ExperimentConfig) -> list[SweepPoint]:
    """Expand an experiment's sweep (cartesian product, in key order) into points."""
    key = (id(run), id(experiment))
    hit = _POINTS.get(key)
    if hit is not None and hit[0]() is run and hit[1]() is experiment:
        return list(hit[2])
    points = _expand(run, experiment)
    if len(_POINTS) >= _POINTS_KEPT:
        _POINTS.clear()
    _POINTS[key] = (weakref.ref(run), weakref.ref(experiment), tuple(points))
    return points


def _expand(run: RunConfig, experiment: ExperimentConfig) -> list[SweepPoint]:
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
