"""Fixtures shared by the engine tests."""

from __future__ import annotations

import pandas as pd
import pytest

from hexloc.experiment import RunStore
from tiny_run import rows, run_tiny


@pytest.fixture(scope="session")
def reference(tmp_path_factory) -> pd.DataFrame:
    """The tiny run's rows, computed in-process in its 20-trial chunks."""
    out = tmp_path_factory.mktemp("ref") / "run"
    run_tiny(out)
    return rows(RunStore(out))
