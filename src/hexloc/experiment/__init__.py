"""Experiment engine: batched scenario chunks, executors, results store.

The engine's entry points include the config's (:func:`~hexloc.config.load_config`,
:func:`~hexloc.config.parse_config`), whose models live in :mod:`hexloc.config`.
"""

from hexloc.config import ConfigError, RunConfig, load_config, parse_config
from hexloc.experiment.runner import run
from hexloc.experiment.store import RunStore

__all__ = [
    "ConfigError",
    "RunConfig",
    "RunStore",
    "load_config",
    "parse_config",
    "run",
]
