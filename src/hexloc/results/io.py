"""The one reader of a run directory's per-trial rows.

Rows are read point by point, in record batches, only the needed columns:
memory is bounded by one batch (:data:`BATCH_ROWS`), never by the run.
"""

from __future__ import annotations

import ctypes
import os
import sys
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.dataset as pads
import pyarrow.parquet as pq

from hexloc.config import RunConfig, sweep_points
from hexloc.experiment.store import RunStore

__all__ = [
    "BATCH_ROWS",
    "FileBatch",
    "PointBatch",
    "iter_point_batches",
    "open_run",
    "pack_files",
    "plan_batches",
    "read_batch",
    "read_file",
    "release_memory",
    "row_columns",
]

#: Rows read into memory at once.
BATCH_ROWS = 100_000


@dataclass(frozen=True)
class PointBatch:
    """Some rows of one sweep point of one experiment (``last``: the point's final batch)."""

    experiment: str
    point: int
    table: pa.Table
    last: bool


def open_run(root: str | Path | RunStore) -> RunStore:
    """A :class:`RunStore` for ``root``; ValueError if it holds no run or a row file
    that does not match its record (:meth:`RunStore.check_rows`)."""
    store = root if isinstance(root, RunStore) else RunStore(root)
    if not store.exists():
        raise ValueError(f"{store.root}: not a hexloc run directory (no manifest.json)")
    store.check_rows()  # sizes and checksums against the journal, as --resume checks
    return store


def row_columns(store: RunStore, records: dict[str, Any] | None = None) -> list[str]:
    """The column names of the stored rows: the union of each experiment's first chunk's
    schema (experiments differ in their sweep-axis columns); [] if there are none.
    ``records``: the store's chunk records, if already read."""
    first: dict[str, str] = {}
    for key, meta in sorted((store.records() if records is None else records).items()):
        exp = key.split("/")[0]
        if exp not in first:
            first[exp] = meta["file"]
    return list(
        dict.fromkeys(n for f in first.values() for n in pq.read_schema(store.root / f).names)
    )


def _libc_trim():
    if not sys.platform.startswith("linux"):
        return None
    try:
        return ctypes.CDLL("libc.so.6").malloc_trim
    except (OSError, AttributeError):  # not glibc
        return None


_TRIM = _libc_trim()


def release_memory() -> None:
    """Return freed heap pages to the system (glibc's ``malloc_trim``; a no-op elsewhere).

    A batch's temporaries are freed between the long-lived per-group value arrays, so the
    heap fragments and its size would ratchet up with the rows of a sweep point."""
    if _TRIM is not None:
        _TRIM(0)


def _point_of(path: Path | str) -> int | None:
    parts = str(path).rsplit("/", 2)
    name = parts[-2] if len(parts) > 1 else ""
    if name.startswith("point-"):
        try:
            return int(name[len("point-") :])
        except ValueError:
            return None
    return None


def _unique(files: Sequence[Path]) -> list[Path]:
    """``files`` without repeats, in order (several chunk records may name one file)."""
    return list(dict.fromkeys(files))


def read_file(path: Path, columns: Sequence[str], schema: pa.Schema | None = None) -> pa.Table:
    """One chunk file's ``columns`` (those it has), read whole and in one go.

    A run's chunk files are small and many: a dataset scan costs about 1 ms of set-up per
    file (and keeps every footer it has read), a plain read of the file's bytes and their
    decoding about a quarter of that. With ``schema`` (the experiment's), a column the
    file lacks comes back as nulls and the others are cast to its types, so that the
    files of a point concatenate."""
    with open(path, "rb") as fh:
        data = fh.read()
    # Text columns the schema asks for as dictionaries come as the file stores them (each
    # value once and an index per row), without a string per row.
    text = [f.name for f in schema or [] if pa.types.is_dictionary(f.type)]
    reader = pq.ParquetFile(pa.BufferReader(data), pre_buffer=False, read_dictionary=text or None)
    table = reader.read(columns=list(columns), use_threads=False)
    if schema is not None and table.schema != schema:
        n = table.num_rows
        table = pa.table(
            {
                f.name: (
                    table.column(f.name).cast(f.type)
                    if f.name in table.column_names
                    else pa.nulls(n, f.type)
                )
                for f in schema
            },
            schema=schema,
        )
    return table


def _pieces(table: pa.Table, batch_rows: int) -> Iterator[pa.Table]:
    """A file's rows in slices of at most ``batch_rows`` (a chunk larger than a batch)."""
    if table.num_rows <= batch_rows:
        yield table
        return
    for start in range(0, table.num_rows, batch_rows):
        yield table.slice(start, batch_rows)


def pack_files(rows: Sequence[int], batch_rows: int) -> list[list[tuple[int, int, int]]]:
    """How the files of a point make batches: per batch, ``(file index, first row, stop)``.

    The point's rows, file after file, are cut every ``batch_rows`` rows (a file may end
    one batch and start the next): the batches a point's rows are summed in depend only on
    the rows, not on how they are split into files (one per chunk, or several chunks
    computed together), which makes the sums (and the digits of every statistic) the
    same however the run was chunked into files and however the batches are read."""
    out: list[list[tuple[int, int, int]]] = []
    cur: list[tuple[int, int, int]] = []
    n = 0
    for i, r in enumerate(rows):
        a = 0
        while True:  # at least one slice per file, (i, 0, 0) for an empty one
            if n == batch_rows:
                out.append(cur)
                cur, n = [], 0
            b = min(r, a + batch_rows - n)
            cur.append((i, a, b))
            n += b - a
            a = b
            if a >= r:
                break
    out.append(cur)
    return out


def iter_point_batches(
    store: RunStore,
    config: RunConfig,
    columns: Sequence[str],
    *,
    row_filter: Any = None,
    batch_rows: int = BATCH_ROWS,
    records: dict[str, Any] | None = None,
    dictionary: Sequence[str] = (),
) -> Iterator[PointBatch]:
    """Rows of every sweep point of every experiment, in batches of at most ``batch_rows``.

    A batch is whole chunk files of one point (a file larger than a batch is cut into
    slices of ``batch_rows``), closed before the file that would take it past
    ``batch_rows`` rows (counted after ``row_filter``); every point ends with a batch
    whose ``last`` is set (empty if the point has no rows left).

    Parameters
    ----------
    store, config
        The run directory and its resolved config.
    columns : sequence of str
        Columns to read; those the rows lack are skipped.
    row_filter : pyarrow.dataset.Expression, optional
        Rows to keep (e.g. ``pyarrow.dataset.field("t") >= 2.0``).
    batch_rows : int
        Rows per batch.
    records : dict, optional
        The store's chunk records, if already read (:meth:`RunStore.records`).
    dictionary : sequence of str
        Text columns to read as dictionary arrays (index per row; not with a
        ``row_filter``).
    """
    recs = store.records() if records is None else records
    available = set(row_columns(store, recs))
    cols = [c for c in dict.fromkeys(columns) if c in available]
    for e in config.experiments:
        exp_files = _unique(
            [store.root / m["file"] for k, m in sorted(recs.items()) if k.split("/")[0] == e.name]
        )
        exp_cols: list[str] = []
        schema = read_schema = None
        if exp_files:  # the sweep-axis columns this experiment's rows carry
            full = pq.read_schema(exp_files[0])
            exp_cols = [c for c in cols if c in full.names]
            schema = read_schema = _schema(
                full, exp_cols, () if row_filter is not None else dictionary
            )
            if row_filter is not None and not _applies(row_filter, schema):
                read_schema = full  # the filter needs columns beyond those asked for
        by_point: dict[int | None, list[Path]] = {}
        for f in exp_files:
            by_point.setdefault(_point_of(f), []).append(f)
        for p in sweep_points(config, e):
            if None in by_point:
                yield from _dataset_batches(
                    e.name, p.index, exp_files, exp_cols, row_filter, batch_rows
                )
                continue
            files = by_point.get(p.index, [])
            if not files:
                continue
            pending: list[pa.Table] = []
            n = 0
            for f in files:
                table = read_file(f, read_schema.names, read_schema)
                for piece in _pieces(table, batch_rows):
                    if row_filter is not None:
                        piece = piece.filter(row_filter)
                        if read_schema is not schema:
                            piece = piece.select(exp_cols)
                    # Cut every batch_rows rows of the point, across files (as pack_files).
                    while True:
                        if n == batch_rows and piece.num_rows:
                            yield PointBatch(e.name, p.index, _concat(pending, schema), False)
                            pending, n = [], 0
                            release_memory()
                        take = min(piece.num_rows, batch_rows - n)
                        pending.append(piece.slice(0, take))
                        n += take
                        piece = piece.slice(take)
                        if not piece.num_rows:
                            break
            yield PointBatch(e.name, p.index, _concat(pending, schema), True)
            release_memory()


def _schema(full: pa.Schema, columns: Sequence[str], dictionary: Sequence[str]) -> pa.Schema:
    """``columns`` of ``full``, the text ones named in ``dictionary`` as dictionaries."""
    fields = []
    for c in columns:
        f = full.field(c)
        if c in dictionary and pa.types.is_string(f.type):
            f = f.with_type(pa.dictionary(pa.int32(), f.type))
        fields.append(f)
    return pa.schema(fields)


def _applies(row_filter: Any, schema: pa.Schema) -> bool:
    """Whether ``row_filter`` refers only to columns of ``schema``."""
    try:
        schema.empty_table().filter(row_filter)
    except (pa.ArrowInvalid, KeyError):
        return False
    return True


def _concat(tables: list[pa.Table], schema: pa.Schema | None) -> pa.Table:
    if not tables:
        assert schema is not None
        return schema.empty_table()
    return tables[0] if len(tables) == 1 else pa.concat_tables(tables)


def _dataset_batches(
    experiment: str,
    point: int,
    files: list[Path],
    columns: list[str],
    row_filter: Any,
    batch_rows: int,
) -> Iterator[PointBatch]:
    """A point's rows from files that are not in ``point-<i>`` folders: the point is
    selected by its column (the files' statistics let the scanner skip the other
    points' files)."""
    sel = pads.field("point") == point
    where = sel if row_filter is None else row_filter & sel
    ds = pads.dataset([str(f) for f in files], format="parquet")
    pending: list[pa.RecordBatch] = []
    n = 0
    for rb in ds.to_batches(
        columns=columns,
        filter=where,
        batch_size=batch_rows,
        batch_readahead=1,
        fragment_readahead=1,
        # Threaded scans read ahead into Arrow's pool; one thread keeps the buffers to
        # about one batch, and the system allocator hands freed buffers back.
        use_threads=False,
        memory_pool=pa.system_memory_pool(),
    ):
        if n and n + rb.num_rows > batch_rows:
            yield PointBatch(experiment, point, pa.Table.from_batches(pending), False)
            pending, n = [], 0
            release_memory()
        pending.append(rb)
        n += rb.num_rows
    table = pa.Table.from_batches(pending) if pending else ds.schema.empty_table().select(columns)
    yield PointBatch(experiment, point, table, True)
    release_memory()


@dataclass(frozen=True)
class FileBatch:
    """A batch of one sweep point's rows named by its files, for a worker to read.

    Attributes
    ----------
    experiment, point
        Whose rows.
    index : int
        Position of the batch in the run's pass (batches are merged in this order).
    files : tuple of str
        Absolute paths of the chunk files.
    slices : tuple of (int, int, int)
        The batch's rows: (index into ``files``, first row, stop row), in order.
    rows : tuple of int
        Rows of each file according to the run's records (checked when read).
    schema : pyarrow.Schema
        The columns to read and their types.
    last : bool
        Whether this is the point's final batch.
    """

    experiment: str
    point: int
    index: int
    files: tuple[str, ...]
    slices: tuple[tuple[int, int, int], ...]
    rows: tuple[int, ...]
    schema: pa.Schema
    last: bool

    @property
    def key(self) -> str:
        return f"rows-{self.experiment}-{self.point:04d}-{self.index:05d}"

    def part(self, slices: Sequence[int]) -> FileBatch:
        """The batch of only the slices at positions ``slices`` (in order)."""
        sel = [self.slices[i] for i in slices]
        used = sorted({i for i, _, _ in sel})
        local = {i: k for k, i in enumerate(used)}
        return replace(
            self,
            files=tuple(self.files[i] for i in used),
            slices=tuple((local[i], a, b) for i, a, b in sel),
            rows=tuple(self.rows[i] for i in used),
        )


def plan_batches(
    store: RunStore,
    config: RunConfig,
    columns: Sequence[str],
    *,
    records: dict[str, Any] | None = None,
    batch_rows: int = BATCH_ROWS,
    dictionary: Sequence[str] = (),
) -> list[FileBatch] | None:
    """The batches :func:`iter_point_batches` makes without a row filter, planned from the
    run's records (rows per file) without reading a row, so that workers can read them.

    None if a record lacks its row count or the files are not in ``point-<i>`` folders.
    """
    recs = store.records() if records is None else records
    available = set(row_columns(store, recs))
    cols = [c for c in dict.fromkeys(columns) if c in available]
    per_file: dict[str, dict[str, int]] = {}  # experiment -> file -> rows
    root = os.fspath(store.root)
    for key, meta in sorted(recs.items()):
        if not isinstance(meta.get("rows"), int):
            return None
        files = per_file.setdefault(key.split("/")[0], {})
        path = f"{root}/{meta['file']}"
        files[path] = files.get(path, 0) + meta["rows"]
    out: list[FileBatch] = []
    for e in config.experiments:
        files = per_file.get(e.name, {})
        if not files:
            continue
        full = pq.read_schema(next(iter(files)))
        schema = _schema(full, [c for c in cols if c in full.names], dictionary)
        by_point: dict[int | None, list[str]] = {}
        for f in files:
            by_point.setdefault(_point_of(f), []).append(f)
        if None in by_point:
            return None
        for p in sweep_points(config, e):
            names = by_point.get(p.index, [])
            if not names:
                continue
            rows = [files[f] for f in names]
            packed = pack_files(rows, batch_rows)
            for j, batch in enumerate(packed):
                used = sorted({i for i, _, _ in batch})
                local = {i: k for k, i in enumerate(used)}
                out.append(
                    FileBatch(
                        e.name,
                        p.index,
                        len(out),
                        tuple(names[i] for i in used),
                        tuple((local[i], a, b) for i, a, b in batch),
                        tuple(rows[i] for i in used),
                        schema,
                        j == len(packed) - 1,
                    )
                )
    return out


def read_batch(batch: FileBatch) -> pa.Table | None:
    """A planned batch's rows; None if a file's rows differ from the plan (the records
    do not describe the files: the caller reads the run the plain way)."""
    tables = []
    for f, n in zip(batch.files, batch.rows, strict=True):
        t = read_file(Path(f), batch.schema.names, batch.schema)
        if t.num_rows != n:
            return None
        tables.append(t)
    pieces = [
        tables[i] if (a == 0 and b == tables[i].num_rows) else tables[i].slice(a, b - a)
        for i, a, b in batch.slices
    ]
    return _concat(pieces, batch.schema)
