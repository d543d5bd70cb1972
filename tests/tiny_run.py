"""The engine tests' small run: ``tests/data/tiny.toml`` and its rows in a fixed order."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pandas as pd

from hexloc.experiment import RunStore, parse_config, run
from hexloc.experiment.executors import LocalExecutor
from hexloc.results import summary_step

TINY = Path(__file__).parent / "data" / "tiny.toml"
#: Columns that identify a row.
KEYS = ["experiment", "point", "selector", "n_fixed", "solver", "weights", "trial"]


def tiny(**overrides) -> dict:
    """The tiny config as a dict, with top-level keys replaced by ``overrides``."""
    data = tomllib.loads(TINY.read_text())
    data.update(overrides)
    return data


def rows(store: RunStore) -> pd.DataFrame:
    """A run's rows sorted by :data:`KEYS` (a null ``n_fixed`` as -1)."""
    df = store.read_rows()
    df["n_fixed"] = df["n_fixed"].fillna(-1).astype(int)
    return df.sort_values(KEYS).reset_index(drop=True)


def run_tiny(out: Path, **options) -> RunStore:
    """The tiny run (``tiny()``) into ``out`` in this process, summary included, as
    ``hexloc run`` makes it; ``options`` go to :func:`hexloc.experiment.run`."""
    return run(
        parse_config(tiny()), out, executor=LocalExecutor(1), summarize=summary_step, **options
    )
