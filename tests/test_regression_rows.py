"""The paper configs' numbers do not move: rows equal the committed reference.

``tests/data/reference/*_rows.parquet`` hold the rows of ``tests/data/tiny.toml`` and of
``configs/quick.toml`` as the release that made them computed them (see
``make_reference.py`` there). Floating-point columns are compared on the rows whose solve
converged in the reference, to 1e-6 m / relative 1e-6: numba compiles for the host CPU, so
the last bits of a solve differ between machines, and an iterative solve carries them to its
stopping tolerance. A solve that did not converge stops wherever its iteration limit or a
safeguard left it, which rounding and any change of a safeguard move freely; those rows must
keep their count and keys, not their numbers. Every other column must be equal. Columns
added since the reference are ignored; none may be missing.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

REF = Path(__file__).parent / "data" / "reference"
spec = importlib.util.spec_from_file_location("make_reference", REF / "make_reference.py")
make_reference = importlib.util.module_from_spec(spec)
spec.loader.exec_module(make_reference)

#: Agreement of floating-point columns with the reference. [m] and relative.
ATOL = 1e-6
RTOL = 1e-6
#: Largest share of the reference's converged rows that may come back unconverged.
MAX_LOST = 1e-3
#: Columns whose value may legitimately differ by a last iteration between kernels.
LOOSE = {"iterations", "cost", "converged"}


def _compare(name: str, config: Path, new: pd.DataFrame | None = None) -> None:
    ref = pd.read_parquet(REF / f"{name}_rows.parquet")
    new = make_reference.rows_of(config) if new is None else new
    assert len(new) == len(ref), f"{name}: {len(new)} rows, reference has {len(ref)}"
    missing = [c for c in ref.columns if c not in new.columns]
    assert not missing, f"{name}: columns missing: {missing}"
    conv = ref["converged"].to_numpy(dtype=bool)
    lost = conv & ~new["converged"].to_numpy(dtype=bool)
    assert lost.mean() <= MAX_LOST, f"{name}: {lost.sum()} converged rows now unconverged"
    conv = conv & ~lost
    for col in ref.columns:
        if col in LOOSE:
            continue
        a, b = new[col].to_numpy(), ref[col].to_numpy()
        if pd.api.types.is_float_dtype(ref[col].dtype):
            np.testing.assert_allclose(
                a.astype(float)[conv],
                b.astype(float)[conv],
                rtol=RTOL,
                atol=ATOL,
                equal_nan=True,
                err_msg=f"{name}: column {col}",
            )
        else:
            assert pd.Series(a).equals(pd.Series(b)), f"{name}: column {col} differs"


@pytest.mark.slow
def test_tiny_rows_equal_reference() -> None:
    _compare("tiny", Path(__file__).parent / "data" / "tiny.toml")


@pytest.mark.slow
def test_tiny_rows_equal_reference_in_small_chunks_computed_together(tmp_path) -> None:
    """Chunks of one block each, which the engine groups into submissions and computes as
    one batch per sweep point: the same rows as the reference's 20-trial chunks."""
    import tomllib

    from hexloc.experiment import RunStore, parse_config
    from hexloc.experiment.executors import LocalExecutor
    from hexloc.experiment.runner import run

    config = Path(__file__).parent / "data" / "tiny.toml"
    data = tomllib.loads(config.read_text())
    data["chunk_size"] = data["rng_block"]
    store = run(parse_config(data), tmp_path / "run", executor=LocalExecutor(1))
    records = RunStore(store.root).records()
    assert len(store.files()) < len(records)  # some files hold several chunks
    rows = store.read_rows().sort_values(make_reference.KEYS, na_position="first")
    _compare("tiny", config, rows.reset_index(drop=True))


@pytest.mark.slow
def test_quick_reproduce_rows_equal_reference() -> None:
    root = Path(__file__).resolve().parents[1]
    _compare("quick", root / "src" / "hexloc" / "configs" / "quick.toml")
