"""The one pass over a run's rows: how chunk files make batches, the reader of one file,
and the pass made by workers equal, digit for digit, to the pass made in one process."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.dataset as pads
import pyarrow.parquet as pq
import pytest

from hexloc import results
from hexloc.experiment import RunStore, parse_config
from hexloc.experiment.executors import LocalExecutor
from hexloc.experiment.runner import run
from hexloc.results import io, reduction, streaming


@pytest.fixture(scope="module")
def small_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two sweep points of four 18-row chunk files each (three groups per file)."""
    cfg = {
        "name": "pass",
        "seed": 5,
        "trials": 24,
        "chunk_size": 6,
        "rng_block": 6,
        "experiments": [
            {
                "name": "grid",
                "sweep": {"spacing": [60.0, 120.0]},
                "selectors": [{"name": "fixed", "n": [3, 6]}, {"name": "alg1"}],
                "solvers": [{"method": "gauss_newton", "weights": "rssi"}],
            }
        ],
    }
    root = tmp_path_factory.mktemp("pass") / "run"
    from hexloc.experiment import runner

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(runner, "BATCH_CHUNKS", 1)  # one file per chunk (not grouped)
        run(parse_config(cfg), root, executor=LocalExecutor(1))
    return root


class InProcess:
    """An executor that runs its tasks here, in a shuffled order (as workers finish)."""

    name = "test"

    def __init__(self, n_workers: int, seed: int) -> None:
        self.n_workers = n_workers
        self.seed = seed
        self.calls = 0

    def map_unordered(self, fn, tasks):
        tasks = list(tasks)
        self.calls += len(tasks)
        order = np.random.default_rng(self.seed).permutation(len(tasks))
        for i in order:
            yield fn(tasks[int(i)])


def _no_serial_pass(*args, **kwargs):
    raise AssertionError("the pass was made in this process")


def _assert_same(a: results.RunResults, b: results.RunResults) -> None:
    pd.testing.assert_frame_equal(a.table, b.table, check_exact=True)
    np.testing.assert_array_equal(a.cdf_h, b.cdf_h)
    np.testing.assert_array_equal(a.cdf_v, b.cdf_v)
    np.testing.assert_array_equal(a.n_hist, b.n_hist)
    assert a.n_rows == b.n_rows
    assert a.summary() == b.summary()


# -- batches ----------------------------------------------------------------------------


def test_files_pack_into_batches_by_hand() -> None:
    # 3 | 4 | 2 | 12 | 1 rows: a cut every 5 rows of the point, across files.
    assert io.pack_files([3, 4, 2, 12, 1], 5) == [
        [(0, 0, 3), (1, 0, 2)],
        [(1, 2, 4), (2, 0, 2), (3, 0, 1)],
        [(3, 1, 6)],
        [(3, 6, 11)],
        [(3, 11, 12), (4, 0, 1)],
    ]
    assert io.pack_files([2, 3, 1], 5) == [[(0, 0, 2), (1, 0, 3)], [(2, 0, 1)]]
    assert io.pack_files([5, 5], 5) == [[(0, 0, 5)], [(1, 0, 5)]]  # no empty last batch
    assert io.pack_files([0], 5) == [[(0, 0, 0)]]


def test_batches_do_not_depend_on_how_rows_are_split_into_files() -> None:
    """The same row stream split into files differently (one file per chunk, or several
    chunks per file) gives the same batches of rows."""
    rows = np.arange(97)

    def cut(sizes):
        bounds = np.cumsum([0, *sizes])
        batches = io.pack_files(list(sizes), 10)
        return [
            np.concatenate([rows[bounds[i] + a : bounds[i] + b] for i, a, b in bt])
            for bt in batches
        ]

    one, other = cut([7] * 13 + [6]), cut([21, 35, 14, 27])
    assert len(one) == len(other) == 10
    for a, b in zip(one, other, strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("batch_rows", [1, 7, 18, 40, 10**6])
@pytest.mark.slow
def test_planned_batches_are_the_batches_read_in_one_process(
    small_run: Path, batch_rows: int
) -> None:
    store = RunStore(small_run)
    cfg = store.read_config()
    cols = ["point", "selector", "n_fixed", "error_3d", "trial"]
    plan = io.plan_batches(store, cfg, cols, batch_rows=batch_rows)
    read = list(io.iter_point_batches(store, cfg, cols, batch_rows=batch_rows))
    assert plan is not None
    assert [(b.experiment, b.point, b.last) for b in plan] == [
        (b.experiment, b.point, b.last) for b in read
    ]
    for planned, batch in zip(plan, read, strict=True):
        table = io.read_batch(planned)
        assert table is not None
        assert table.num_rows <= batch_rows or len(planned.slices) == 1
        pd.testing.assert_frame_equal(table.to_pandas(), batch.table.to_pandas())
    # Every row once, in file order.
    rows = sum(b.table.num_rows for b in read)
    assert rows == 2 * 4 * 18


def test_read_file_fills_missing_columns_and_casts(tmp_path: Path) -> None:
    path = tmp_path / "chunk.parquet"
    pq.write_table(pa.table({"point": pa.array([1, 2], pa.int32()), "x": [0.5, 1.5]}), path)
    want = pa.schema([("point", pa.int64()), ("x", pa.float64()), ("n_used", pa.int32())])
    t = io.read_file(path, want.names, want)
    assert t.schema == want
    assert t.column("point").to_pylist() == [1, 2]
    assert t.column("n_used").null_count == 2
    assert io.read_file(path, ["x", "absent"]).column_names == ["x"]


# -- the pass in workers -----------------------------------------------------------------


@pytest.fixture(autouse=True)
def _workers_for_any_size(monkeypatch: pytest.MonkeyPatch) -> None:
    """The small run goes to the workers too (by default only large runs do)."""
    monkeypatch.setattr(streaming, "PARALLEL_MIN_ROWS", 0)


@pytest.mark.slow
def test_a_small_run_reads_here_by_default(
    small_run: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Below PARALLEL_MIN_ROWS rows, starting the workers' reading costs more than it
    saves: the rows are read here."""
    monkeypatch.undo()
    ex = InProcess(2, 0)
    results.collect(small_run, executor=ex)
    assert ex.calls == 0


@pytest.mark.parametrize(
    ("workers", "seed", "batch_rows"), [(2, 0, 7), (3, 1, 7), (5, 2, 40), (2, 4, 10**6)]
)
@pytest.mark.slow
def test_pass_in_workers_equals_the_pass_here(
    small_run: Path, monkeypatch: pytest.MonkeyPatch, workers: int, seed: int, batch_rows: int
) -> None:
    """Batches reduced out of order by any number of workers merge into the same digits."""
    here = results.collect(small_run, batch_rows=batch_rows)
    ex = InProcess(workers, seed)
    monkeypatch.setattr(streaming, "_serial_partials", _no_serial_pass)
    there = results.collect(small_run, batch_rows=batch_rows, executor=ex)
    plan = io.plan_batches(RunStore(small_run), here.config, ["point"], batch_rows=batch_rows)
    # Few batches (one per point at 10**6 rows) are read in parts, at most one per file
    # slice of the batch: tasks for every worker.
    want = streaming.TASKS_PER_WORKER * workers
    per_batch = 1 if len(plan) >= want else -(-want // len(plan))
    assert ex.calls == sum(min(per_batch, len(b.slices)) for b in plan)
    if len(plan) < want:
        assert ex.calls > len(plan) or all(len(b.slices) == 1 for b in plan)
    _assert_same(here, there)


@pytest.mark.slow
def test_pass_in_worker_processes_equals_the_pass_here(
    small_run: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    here = results.collect(small_run, batch_rows=30)
    monkeypatch.setattr(streaming, "_serial_partials", _no_serial_pass)
    with LocalExecutor(2) as ex:
        there = results.collect(small_run, batch_rows=30, executor=ex)
    _assert_same(here, there)


@pytest.mark.slow
def test_one_worker_or_a_row_filter_reads_here(small_run: Path) -> None:
    ex = InProcess(1, 0)
    results.collect(small_run, executor=ex)
    assert ex.calls == 0
    ex = InProcess(2, 0)
    results.collect(small_run, executor=ex, row_filter=pads.field("trial") < 3)
    assert ex.calls == 0


@pytest.mark.slow
def test_pass_falls_back_to_this_process(small_run: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Files that do not match the records, or workers that cannot see the run directory:
    the same results, read here."""
    here = results.collect(small_run, batch_rows=7)
    monkeypatch.setattr(streaming, "read_batch", lambda batch: None)
    _assert_same(here, results.collect(small_run, batch_rows=7, executor=InProcess(2, 0)))

    def unreadable(batch):
        raise FileNotFoundError(batch.files[0])

    monkeypatch.setattr(streaming, "read_batch", unreadable)
    _assert_same(here, results.collect(small_run, batch_rows=7, executor=InProcess(2, 0)))


@pytest.mark.slow
def test_key_texts_read_as_dictionaries_give_the_same_results(
    small_run: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    plain = results.collect(small_run, batch_rows=30)
    monkeypatch.setattr(streaming, "DICTIONARY_MIN_ROWS", 0)
    _assert_same(plain, results.collect(small_run, batch_rows=30))
    _assert_same(plain, results.collect(small_run, batch_rows=30, executor=InProcess(2, 3)))


def test_codes_of_dictionary_texts_by_hand() -> None:
    a = pa.array(["b", None, "a"]).dictionary_encode()
    b = pa.DictionaryArray.from_arrays(pa.array([0, 0], pa.int32()), pa.array(["b", "c"]))
    codes, values = reduction._dictionary_codes(pa.chunked_array([a, b]))
    # A null is "", the unused "c" is dropped; every row's code names its value.
    assert sorted(values) == ["", "a", "b"]
    assert [values[i] for i in codes] == ["b", "", "a", "b", "b"]
    one = pa.chunked_array([b.slice(0, 1), b.slice(1, 1)])
    assert reduction._dictionary_codes(one) == (None, ["b"])
    nulls = pa.chunked_array([pa.nulls(3, pa.dictionary(pa.int32(), pa.string()))])
    assert reduction._dictionary_codes(nulls) == (None, [""])
    # "" and null are one group, as when the text is read plain.
    both = pa.array(["", None, "x"]).dictionary_encode()
    codes, values = reduction._dictionary_codes(pa.chunked_array([both]))
    assert [values[i] for i in codes] == ["", "", "x"]
    assert codes[0] == codes[1]


@pytest.mark.slow
def test_a_batch_in_parts_is_the_batch(small_run: Path) -> None:
    store = RunStore(small_run)
    (b, *_) = io.plan_batches(store, store.read_config(), ["trial", "selector"], batch_rows=10**6)
    parts = [b.part(idx.tolist()) for idx in np.array_split(np.arange(len(b.slices)), 3)]
    whole = io.read_batch(b)
    joined = pa.concat_tables([io.read_batch(p) for p in parts])
    assert whole is not None and len(b.slices) == 4
    assert joined.equals(whole)
