"""Experiment engine: validated configs, batched scenario chunks, executors, results store."""

from hexloc.experiment.config import ConfigError, RunConfig, load_config, parse_config
from hexloc.experiment.runner import run, summarize
from hexloc.experiment.store import RunStore

__all__ = [
    "ConfigError",
    "RunConfig",
    "RunStore",
    "load_config",
    "parse_config",
    "run",
    "summarize",
]
