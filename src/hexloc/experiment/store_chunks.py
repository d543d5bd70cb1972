"""The chunk files of a run directory: encoding, storing, checking and reading them.

Each chunk's rows are one Parquet file (or consecutive chunks of one sweep point share
one), written to a temporary file renamed into place and then named by one journal line;
a chunk counts as stored when its record is whole and its file matches it (size and
CRC-32). The layout of the directory, its manifest and its journal are described in
:mod:`hexloc.experiment.store`, whose :class:`~hexloc.experiment.store.RunStore` is these
methods plus the run's header, lock and life cycle.
"""

from __future__ import annotations

import contextlib
import errno
import itertools
import json
import os
import zlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow as pa
import pyarrow.dataset as pads
import pyarrow.parquet as pq

from hexloc._io.files import oneline, tmp_suffix, write_new
from hexloc.errors import StoreError

__all__ = ["ZSTD_MIN_ROWS", "ChunkFiles", "ChunkRecord", "encode_table"]

#: A chunk's record: relative file, row count, byte size and CRC-32 of the file.
ChunkRecord = dict[str, Any]

#: Rows from which a chunk is compressed with zstd; smaller chunks use lz4 (see
#: :func:`encode_table`).
ZSTD_MIN_ROWS = 2000


def encode_table(table: pa.Table) -> bytes:
    """One chunk's rows as Parquet bytes.

    zstd for chunks of :data:`ZSTD_MIN_ROWS` rows or more; below, lz4, which gives files
    about 5 % larger at a third of the time (zstd sets up a context per column page, about
    1 ms for a chunk of 25 columns: for the small chunks that load balancing needs, more
    than the rest of the engine's work per chunk). Dictionary encoding only for the text
    columns, for the same reason. Every Parquet reader (pyarrow, pandas, polars, duckdb)
    reads both codecs."""
    sink = pa.BufferOutputStream()
    text = [f.name for f in table.schema if pa.types.is_string(f.type)]
    codec = "zstd" if table.num_rows >= ZSTD_MIN_ROWS else "lz4"
    pq.write_table(table, sink, compression=codec, use_dictionary=text)
    return sink.getvalue().to_pybytes()


class ChunkFiles:
    """The chunk files of a run directory at ``self.root``: the part of
    :class:`~hexloc.experiment.store.RunStore` that stores, checks and reads them.

    Uses the run store's paths, its header (``_read_header``) and its check of a record
    (``_check_record``)."""

    root: Path
    _journal: int | None
    _writing: bool
    _dirs: set[str]
    _lock_fd: int | None
    _checked_stamp: tuple[Any, ...] | None
    _records_cache: tuple[tuple, dict[str, ChunkRecord]] | None
    n_written: int

    def chunk_path(self, experiment: str, point: int, chunk: int) -> Path:
        return self.root / self.chunk_file(experiment, point, chunk)

    @staticmethod
    def chunk_file(experiment: str, point: int, chunk: int, last: int | None = None) -> str:
        """A chunk's file relative to the run directory; with ``last``, the file of the
        consecutive chunks ``chunk..last`` stored together."""
        folder = f"rows/{experiment}/point-{point:04d}"
        if last is None or last == chunk:
            return f"{folder}/chunk-{chunk:05d}.parquet"
        return f"{folder}/chunk-{chunk:05d}-{last:05d}.parquet"

    # -- chunk records -----------------------------------------------------------------

    def journal_records(self) -> tuple[dict[str, ChunkRecord], int]:
        """The journal's whole records and the number of damaged lines (a torn last line,
        which a kill mid-append leaves, is ignored without counting)."""
        try:
            data = self.journal_path.read_bytes()
        except FileNotFoundError:
            return {}, 0
        except OSError as err:
            raise StoreError(f"{self.journal_path}: unreadable ({oneline(err)})") from None
        out: dict[str, ChunkRecord] = {}
        bad = 0
        lines = data.split(b"\n")
        lines.pop()  # empty, or a torn last line (a kill mid-append): not a record
        for line in lines:
            try:
                rec = json.loads(line)
                if "keys" in rec:  # several chunks in one file: one record per chunk
                    keys, rows = rec.pop("keys"), rec.pop("rows")
                    if not isinstance(keys, list) or not isinstance(rows, list):
                        raise TypeError
                    if len(keys) != len(rows) or not keys:
                        raise ValueError
                    group = [(k, {**rec, "rows": n}) for k, n in zip(keys, rows, strict=True)]
                else:
                    group = [(rec.pop("key"), rec)]
            except (ValueError, AttributeError, KeyError, TypeError):
                bad += 1
                continue
            for key, r in group:
                self._check_record(key, r)
                out[key] = r
        return out, bad

    def records(self, manifest: dict[str, Any] | None = None) -> dict[str, ChunkRecord]:
        """Every chunk record (compacted in the manifest or in the journal), by key; not
        checked against the files (see :meth:`verify`)."""
        if manifest is None:
            # Readers ask often (per experiment, per point): parse again only on change.
            stamp = self._stamp()
            if stamp is None:
                return {}
            if self._records_cache is not None and self._records_cache[0] == stamp:
                return dict(self._records_cache[1])
            manifest = self._read_header()
        else:
            stamp = None
        out = dict(manifest["chunks"])
        out.update(self.journal_records()[0])
        if stamp is not None:
            self._records_cache = (stamp, dict(out))
        return out

    # -- checking chunk files ----------------------------------------------------------

    def _file_ok(self, rec: ChunkRecord) -> str | None:
        """Why the chunk file does not match its record (None if it does)."""
        path = self.root / rec["file"]
        try:
            if path.is_symlink():
                return "is a symbolic link"
            size = path.stat().st_size
            if "bytes" in rec and size != rec["bytes"]:
                return f"has {size} bytes, the record {rec['bytes']}"
            if "crc32" in rec:
                if zlib.crc32(path.read_bytes()) != rec["crc32"]:
                    return "fails its checksum"
            else:  # a record without checksum: the Parquet footer must be whole
                if pq.ParquetFile(path).metadata.num_rows != rec.get("rows"):
                    return "has another row count than its record"
        except FileNotFoundError:
            return "is missing"
        except (OSError, pa.ArrowException) as err:
            return f"is unreadable ({err})"
        return None

    def verify(self) -> tuple[set[str], list[str]]:
        """The keys of the chunks that are whole, and one message per file that is not
        (missing or damaged, naming the chunks it holds) and for damaged journal lines:
        those chunks are computed again."""
        manifest = self._read_header()
        recs = dict(manifest["chunks"])
        journal, bad = self.journal_records()
        recs.update(journal)
        done: set[str] = set()
        failed: dict[tuple[Any, ...], tuple[str, list[str]]] = {}
        checked: dict[tuple[Any, ...], str | None] = {}  # a file of several chunks once
        for key, rec in sorted(recs.items()):
            fid = (rec["file"], rec.get("bytes"), rec.get("crc32"))
            if fid not in checked or "crc32" not in rec:
                checked[fid] = self._file_ok(rec)
            why = checked[fid]
            if why is None:
                done.add(key)
            else:
                failed.setdefault(fid, (why, []))[1].append(key)
        problems = []
        for fid, (why, keys) in failed.items():
            what = keys[0] if len(keys) == 1 else f"{keys[0]}..{keys[-1]} ({len(keys)} chunks)"
            problems.append(f"chunk {what}: {fid[0]} {why}")
        if bad:
            problems.append(f"{self.journal_path}: {bad} damaged line(s) ignored")
        return done, problems

    def check_rows(self) -> None:
        """Refuse to read a run whose row files do not match the journal: the check
        ``--resume`` makes (each file's size and checksum against its record), for every
        reader of a run (``plot``, the summaries, the report), so that a damaged, swapped
        or rewritten chunk is never read as results.

        Raises
        ------
        StoreError
            One line naming the first damaged chunk and its file.
        """
        if self._lock_fd is not None:
            return  # this process is writing the run (and checked what it resumed)
        stamp = self._stamp()
        if stamp is not None and stamp == self._checked_stamp:
            return
        _, problems = self.verify()
        if problems:
            more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
            raise StoreError(
                f"{self.root}: {problems[0]}{more}; the rows are not read as results "
                "(hexloc run CONFIG --out DIR --resume computes them again)"
            )
        self._checked_stamp = stamp

    def _stamp(self) -> tuple[Any, ...] | None:
        try:
            st = [self.manifest_path.stat()]
        except FileNotFoundError:
            return None
        with contextlib.suppress(FileNotFoundError):
            st.append(self.journal_path.stat())
        return tuple((x.st_ino, x.st_mtime_ns, x.st_size) for x in st)

    def done(self) -> set[str]:
        """Keys of the chunks stored whole (see :meth:`verify`)."""
        return self.verify()[0] if self.exists() else set()

    # -- writing chunks ----------------------------------------------------------------

    def write_chunk(
        self,
        key: str,
        experiment: str,
        point: int,
        chunk: int,
        data: bytes | pa.Table,
        *,
        rows: int | None = None,
        crc32: int | None = None,
        sync: bool = True,
    ) -> None:
        """Store one chunk (see :meth:`write_chunks`)."""
        if isinstance(data, pa.Table):
            rows = data.num_rows
            data = encode_table(data)
        if rows is None:
            rows = pq.ParquetFile(pa.BufferReader(data)).metadata.num_rows
        self.write_chunks(
            (key,), experiment, point, (chunk,), data, rows=(rows,), crc32=crc32, sync=sync
        )

    def write_chunks(
        self,
        keys: Sequence[str],
        experiment: str,
        point: int,
        chunks: Sequence[int],
        data: bytes,
        *,
        rows: Sequence[int],
        crc32: int | None = None,
        sync: bool = True,
    ) -> None:
        """Store consecutive chunks of one sweep point computed together: their Parquet
        bytes (the chunks' rows in chunk order) to a temporary file renamed into place,
        then one journal line naming every chunk (flushed to disk unless ``sync`` is
        False, for a batch whose last line is flushed). Constant work per call; an
        ``OSError`` (disk full, read-only, permission) becomes a one-line
        :class:`StoreError` and loses no stored chunk.

        Parameters
        ----------
        keys, chunks : sequence
            The chunks' keys and numbers, consecutive and in order.
        data : bytes
            The rows of all of them.
        rows : sequence of int
            Rows of each chunk.
        """
        if not keys or len(keys) != len(chunks) or len(rows) != len(keys):
            raise ValueError("write_chunks needs one key, chunk number and row count per chunk")
        if any(b != a + 1 for a, b in itertools.pairwise(chunks)):
            raise ValueError(f"chunks stored together must be consecutive (got {list(chunks)})")
        rel = self.chunk_file(experiment, point, chunks[0], chunks[-1])
        # Plain strings: pathlib's parsing would be a third of this method's time.
        folder, name = f"{os.fspath(self.root)}/{rel}".rsplit("/", 1)
        common = {
            "file": rel,
            "bytes": len(data),
            "crc32": zlib.crc32(data) if crc32 is None else int(crc32),
        }
        if len(keys) == 1:
            rec = {"key": keys[0], "rows": int(rows[0]), **common}
        else:
            rec = {"keys": list(keys), "rows": [int(n) for n in rows], **common}
        line = (json.dumps(rec, separators=(",", ":")) + "\n").encode()
        tmp = None
        try:
            if self._journal is None:
                if not self._writing:
                    raise StoreError(f"{self.root}: the store is not open for writing")
                self._journal = os.open(
                    self.journal_path,
                    os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_CLOEXEC,
                    0o666,
                )
            if folder not in self._dirs:
                os.makedirs(folder, exist_ok=True)
                self._dirs.add(folder)
            tmp = f"{folder}/.{name}.{tmp_suffix()}.tmp"
            write_new(tmp, data)
            os.replace(tmp, f"{folder}/{name}")
            tmp = None
            n = os.write(self._journal, line)
            if n != len(line):
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            if sync:
                os.fdatasync(self._journal)
        except OSError as err:
            if tmp is not None:
                with contextlib.suppress(OSError):
                    os.unlink(tmp)
            what = keys[0] if len(keys) == 1 else f"{keys[0]}..{keys[-1]}"
            raise StoreError(
                f"{self.root}: cannot store chunk {what} ({oneline(err)}); the chunks stored "
                "so far are kept, rerun with --resume once the directory is writable"
            ) from None
        self.n_written += len(keys)

    def sync(self) -> None:
        """Flush the journal to disk."""
        if self._journal is not None:
            try:
                os.fdatasync(self._journal)
            except OSError as err:
                raise StoreError(f"{self.journal_path}: cannot flush ({oneline(err)})") from None

    def _remove_unrecorded(self, records: dict[str, ChunkRecord]) -> None:
        """Delete row files no record names (a damaged file whose chunks a resume stored
        anew, possibly grouped otherwise) and temporary files of an interrupted write, so
        that ``DIR/rows`` holds every stored row exactly once."""
        rows = self.root / "rows"
        if not rows.is_dir():
            return
        named = {rec["file"] for rec in records.values()}
        for path in rows.glob("*/point-*/*"):
            rel = path.relative_to(self.root).as_posix()
            if (
                rel not in named
                and path.is_file()
                and (path.suffix == ".parquet" or path.name.endswith(".tmp"))
            ):
                path.unlink(missing_ok=True)

    # -- reading -----------------------------------------------------------------------

    def files(self, experiment: str | None = None) -> list[Path]:
        """Files of the chunks recorded (never a stray partial file), sorted by key."""
        out: dict[str, Path] = {}  # a file of several chunks once
        for key, meta in sorted(self.records().items()):
            if experiment is None or key.split("/")[0] == experiment:
                out.setdefault(meta["file"], self.root / meta["file"])
        return list(out.values())

    def read_rows(
        self,
        experiment: str | None = None,
        *,
        columns: list[str] | None = None,
        filter: Any = None,
    ) -> pd.DataFrame:
        """Per-trial rows as a DataFrame (optionally one experiment, some columns)."""
        files = self.files(experiment)
        if not files:
            return pd.DataFrame(columns=columns or [])
        ds = pads.dataset([str(f) for f in files], format="parquet")
        return ds.to_table(columns=columns, filter=filter).to_pandas()
