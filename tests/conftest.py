"""Fixtures shared by the engine tests."""

from __future__ import annotations

import pandas as pd
import pytest

from hexloc.experiment import RunStore, parse_config, run
from hexloc.experiment.executors import LocalExecutor
from hexloc.results import summary_step
from tiny_run import rows, tiny


@pytest.fixture(scope="session")
def reference(tmp_path_factory) -> pd.DataFrame:
    """The tiny run's rows, computed in-process in its 20-trial chunks."""
    out = tmp_path_factory.mktemp("ref") / "run"
    run(parse_config(tiny()), out, executor=LocalExecutor(1), summarize=summary_step)
    return rows(RunStore(out))
