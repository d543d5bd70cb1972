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

The package, by concern: ``base`` (the model base, the strict field
checks and the error texts), ``derive`` (config tables made from the
core dataclasses), ``scenario`` (``[scenario]`` with its ``link``,
``measurement``, ``clock`` and ``spatial`` tables), ``algorithms``
(selectors, solvers, trackers), ``flight``, ``run``
(the run, its experiments and their sweep points), ``loading``
(:func:`load_config`, :func:`parse_config`, :func:`config_hash`),
``layouts`` and ``reference`` (the reference of every
key and the table of every bound). Import from ``hexloc.config`` itself.
"""

from __future__ import annotations

from hexloc.config.algorithms import (
    TRACKER_KINDS,
    EkfConfig,
    SelectorConfig,
    SolverConfig,
    StreamConfig,
    TrackerConfig,
)
from hexloc.config.derive import attribute_docs
from hexloc.config.flight import MAX_EPOCHS, FlightConfig
from hexloc.config.layouts import map_layouts, resolve_layouts
from hexloc.config.loading import config_hash, layout_files, load_config, parse_config
from hexloc.config.reference import bounds_markdown, config_reference, field_bounds
from hexloc.config.run import (
    MAX_ROWS,
    MAX_TRIALS,
    ROW_SCENARIO_COLUMNS,
    ExperimentConfig,
    RunConfig,
    SweepPoint,
    axis_columns,
    empirical_sources,
    row_constants,
    sweep_points,
)
from hexloc.config.scenario import (
    MAX_COORDINATE,
    ClockConfig,
    LinkConfig,
    MeasurementConfig,
    ScenarioConfig,
    SpatialConfig,
)
from hexloc.errors import ConfigError

__all__ = [
    "MAX_COORDINATE",
    "MAX_EPOCHS",
    "MAX_ROWS",
    "MAX_TRIALS",
    "ROW_SCENARIO_COLUMNS",
    "TRACKER_KINDS",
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
    "axis_columns",
    "bounds_markdown",
    "config_hash",
    "config_reference",
    "empirical_sources",
    "field_bounds",
    "layout_files",
    "load_config",
    "map_layouts",
    "parse_config",
    "resolve_layouts",
    "row_constants",
    "sweep_points",
]
