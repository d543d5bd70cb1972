"""Run directory: resolved config, per-chunk Parquet files, a run header and a chunk journal.

Layout of a run directory ``DIR``::

    DIR/config.toml          the resolved config (every default filled in), naming the
                             copies in DIR/inputs/ of the layout files it uses
    DIR/inputs/              those copies (``<hash>-<name>.csv``)
    DIR/manifest.json        run header: store format, hexloc version and git commit,
                             config hash, start and end time, ``complete``; at the end of a
                             run also the table of all stored chunks (compacted journal)
    DIR/chunks.jsonl         append-only journal while a run is going: one line per stored
                             file (its chunk keys, file, rows per chunk, bytes, crc32)
    DIR/.lock                lock file, held (``flock``) by the process running into DIR;
                             holds that process's pid
    DIR/rows/<experiment>/point-<i>/chunk-<c>.parquet   per-trial rows of chunk c
    DIR/rows/<experiment>/point-<i>/chunk-<c>-<d>.parquet   of the chunks c..d, computed
                             in one worker submission, in chunk order
    DIR/summary.json         statistics per sweep point, selector and solver
    DIR/figures/*.png|pdf    figures
    DIR/report.md            setup, summary tables, figures (and the claims of a paper run)

Writing a chunk costs the same whatever the size of the run: its bytes (encoded by the
worker) go to a temporary file in the chunk's folder that is renamed into place, then one
line is appended to the journal. Consecutive chunks of one sweep point that a worker
computed together share one file and one journal line, so they are stored (and, if the
file is damaged, computed again) together: a torn line or a lost file never leaves a
chunk half-recorded. The runner flushes the journal (``fdatasync``) at most every half
second. Nothing is ever rewritten per chunk. When a run ends, the journal is compacted into
``manifest.json`` and removed, and files no record names (left by a damaged run that was
resumed) are deleted.

A chunk counts as stored when its record (journal line or manifest entry) is whole and its
file matches the record (exists, has the recorded size and CRC-32). A run killed at any
moment therefore leaves only chunks that are whole or recomputed: a torn last journal line
is ignored, and on resume a record whose file is missing or damaged is reported (one line)
and its chunk computed again. A record that names a file outside its own place in the run
directory, or a header with wrong types, means the directory was tampered with and is
refused.

Files are created with mode ``0o666`` minus the umask (like any other output); one process
at a time may run into a directory (the lock); a run that fails before storing any chunk
removes what it created.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import itertools
import json
import os
import re
import shutil
import subprocess
import time
import zlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow as pa
import pyarrow.dataset as pads
import pyarrow.parquet as pq
import tomli_w

import hexloc
from hexloc._io.files import (
    atomic_write_bytes,
    atomic_write_text,
    oneline,
    tmp_suffix,
    write_new,
)
from hexloc.config import (
    ConfigError,
    RunConfig,
    config_hash,
    layout_files,
    map_layouts,
)

__all__ = [
    "JOURNAL",
    "LOCK",
    "MANIFEST",
    "STORE_FORMAT",
    "ZSTD_MIN_ROWS",
    "ChunkRecord",
    "RunStore",
    "StoreError",
    "encode_table",
    "git_commit",
]

MANIFEST = "manifest.json"
JOURNAL = "chunks.jsonl"
LOCK = ".lock"
#: Version of the directory layout written by this module.
#: 3: a file may hold several consecutive chunks (``chunk-<c>-<d>.parquet``); format 2
#: directories (one file per chunk) are read and resumed as they are.
STORE_FORMAT = 3

#: errno values of a file system that does not support locks.
_NO_LOCKS = {errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL}
_KEY = re.compile(r"^([A-Za-z0-9_\-]+)/(\d{4})/(\d{5})$")
_GROUP_FILE = re.compile(r"^rows/([A-Za-z0-9_\-]+)/point-(\d{4})/chunk-(\d{5})-(\d{5})\.parquet$")

#: A chunk's record: relative file, row count, byte size and CRC-32 of the file.
ChunkRecord = dict[str, Any]


class StoreError(ValueError):
    """A run directory that cannot be used as asked (locked, tampered, unwritable); the
    message is one line naming the directory."""


#: Folder of a run directory holding copies of the input files its config names (layouts).
INPUTS = "inputs"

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


_CHUNKS_SLOT = "\x00chunks\x00"


def manifest_text(manifest: dict[str, Any]) -> str:
    """The manifest as indented JSON with one line per chunk record.

    The same document as ``json.dumps(manifest, indent=1, sort_keys=True)`` (keys sorted,
    the header indented), but each record is written compactly by the C encoder, which
    indentation would bypass (at 20,000 chunks about a third of the time)."""
    chunks = manifest.get("chunks")
    if not isinstance(chunks, dict) or not chunks:
        return json.dumps(manifest, indent=1, sort_keys=True)
    text = json.dumps({**manifest, "chunks": _CHUNKS_SLOT}, indent=1, sort_keys=True)
    compact = json.JSONEncoder(separators=(",", ":"), sort_keys=True).encode
    body = ",\n".join(f"  {compact(k)}: {compact(v)}" for k, v in sorted(chunks.items()))
    return text.replace(compact(_CHUNKS_SLOT), "{\n" + body + "\n }", 1)


def git_commit() -> str | None:
    """The git commit of the hexloc source in use (``-dirty`` if it has local changes), or
    None outside a git checkout."""
    src = Path(hexloc.__file__).resolve().parent
    try:
        top = subprocess.run(
            ["git", "-C", str(src), "rev-parse", "--show-toplevel", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.split()
        if len(top) != 2 or not src.is_relative_to(Path(top[0]).resolve()):
            return None
        dirty = subprocess.run(
            ["git", "-C", str(src), "status", "--porcelain", "--untracked-files=no", "."],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return top[1] + ("-dirty" if dirty else "")


def _strip_none(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _strip_none(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, list):
        return [_strip_none(v) for v in obj]
    return obj


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 0


class RunStore:
    """A run directory on disk (see the module docstring for its layout).

    Parameters
    ----------
    root : path
        The run directory.
    """

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        self._lock_fd: int | None = None
        self._journal: int | None = None
        self._writing = False  # open for writing: the journal is made at the first chunk
        self._dirs: set[str] = set()
        self._created: Path | None = None  # topmost directory this process created
        self._fresh = False  # this process wrote the header
        self._records_cache: tuple[tuple, dict[str, ChunkRecord]] | None = None
        self._checked_stamp: tuple[Any, ...] | None = None  # of the last check_rows
        #: Chunks stored by this process.
        self.n_written = 0
        #: The run's collected results (:class:`hexloc.results.RunResults`) once the
        #: runner has summarised it, so that figures and report need no second read.
        self.results: Any = None

    # -- paths -------------------------------------------------------------------------

    @property
    def manifest_path(self) -> Path:
        return self.root / MANIFEST

    @property
    def journal_path(self) -> Path:
        return self.root / JOURNAL

    @property
    def lock_path(self) -> Path:
        return self.root / LOCK

    def exists(self) -> bool:
        return self.manifest_path.is_file()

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

    # -- lifecycle ---------------------------------------------------------------------

    def check(self, run: RunConfig, *, resume: bool, allow_version_change: bool = False) -> None:
        """Refuse, with a one-line :class:`ConfigError` or :class:`StoreError`, a directory
        :meth:`open` would refuse (including one another process is running into);
        creates nothing."""
        self._validate(run, resume=resume, allow_version_change=allow_version_change)
        if self.lock_path.is_file():
            fd = self._try_lock()
            if fd is not None:
                os.close(fd)

    def open(self, run: RunConfig, *, resume: bool, allow_version_change: bool = False) -> None:
        """Create the directory for ``run`` or, with ``resume``, check it matches; take
        the directory's lock (held until :meth:`close`)."""
        self._validate(run, resume=resume, allow_version_change=allow_version_change)
        top = self._make_dirs()
        try:
            self._lock()
        except StoreError:
            # Refused: the directory is another process's now, even if this one made it.
            self.close()
            raise
        except OSError as err:
            self.close()
            if top is not None:
                shutil.rmtree(top, ignore_errors=True)
            raise StoreError(
                f"{self.root}: cannot lock the run directory ({oneline(err)})"
            ) from None
        except BaseException:
            self.close()
            raise
        self._created = top
        try:
            # Under the lock: another process may have created a run meanwhile.
            if self._validate(run, resume=resume, allow_version_change=allow_version_change):
                self._reopen(allow_version_change)
            else:
                self._create(run)
            # The journal is made when the first chunk is stored: the resume of a complete
            # run stores none, and a signal during it must leave no journal behind.
            if not os.access(self.root, os.W_OK | os.X_OK):
                raise PermissionError(errno.EACCES, os.strerror(errno.EACCES))
            self._writing = True
        except OSError as err:
            self.remove_if_empty()
            self.close()
            raise StoreError(
                f"{self.root}: cannot write the run directory ({oneline(err)})"
            ) from None
        except BaseException:
            self.remove_if_empty()
            self.close()
            raise

    def _make_dirs(self) -> Path | None:
        """Create the run directory and missing parents; the topmost one this process
        created (None if the directory existed)."""
        missing = []
        p = self.root
        while not p.exists() and p != p.parent:
            missing.append(p)
            p = p.parent
        top = None
        try:
            for d in reversed(missing):
                try:
                    d.mkdir()
                except FileExistsError:
                    continue
                top = top or d
        except OSError as err:
            if top is not None:  # parents made before the failure
                shutil.rmtree(top, ignore_errors=True)
            raise StoreError(
                f"{self.root}: cannot create the run directory ({oneline(err)})"
            ) from None
        if not self.root.is_dir():
            raise StoreError(f"{self.root}: cannot create the run directory (not a directory)")
        return top

    def _create(self, run: RunConfig) -> None:
        self._fresh = True
        atomic_write_text(self.root / "config.toml", tomli_w.dumps(self._own_inputs(run)))
        self._write_manifest(
            {
                "format": STORE_FORMAT,
                "hexloc_version": hexloc.__version__,
                "git_commit": git_commit(),
                "config_hash": config_hash(run),
                "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                "complete": False,
                "chunks": {},
            }
        )

    def _reopen(self, allow_version_change: bool) -> None:
        # A kill during a write can leave a temporary file; it was never recorded.
        for tmp in self.root.rglob(".*.tmp"):
            tmp.unlink(missing_ok=True)
        # A torn last journal line (a kill mid-append) would run into the next line.
        if self.journal_path.is_file():
            data = self.journal_path.read_bytes()
            if data and not data.endswith(b"\n"):
                with open(self.journal_path, "r+b") as f:
                    f.truncate(data.rfind(b"\n") + 1)
        manifest = self._read_header()
        if manifest.get("hexloc_version") != hexloc.__version__ and allow_version_change:
            manifest.setdefault("resumed_by", []).append(
                {
                    "hexloc_version": hexloc.__version__,
                    "git_commit": git_commit(),
                    "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                }
            )
            self._write_manifest(manifest)

    def close(self) -> None:
        """Close the journal and release the lock; a journal that records nothing (left by
        an earlier version, or emptied by a torn first line) is removed."""
        if self._journal is not None:
            os.close(self._journal)
            self._journal = None
        if self._writing and self._lock_fd is not None:
            with contextlib.suppress(OSError):
                if self.journal_path.stat().st_size == 0:
                    self.journal_path.unlink()
        self._writing = False
        if self._lock_fd is not None:
            _HELD_LOCKS.discard(self._lock_fd)
            os.close(self._lock_fd)
            self._lock_fd = None

    def remove_if_empty(self) -> bool:
        """After a failure: remove what this process created if no chunk is stored.

        The directory goes if this process created it (and any parents it created);
        in a directory that existed, the files of a run this process started. A run that
        stored chunks, or one this process only resumed, is left as it is."""
        if not self._fresh and self._created is None:
            return False
        try:
            if self.records():
                return False
        except (ConfigError, StoreError):
            return False
        if self._created is not None:
            shutil.rmtree(self._created, ignore_errors=True)
        else:
            for name in ("config.toml", MANIFEST, JOURNAL, LOCK, "summary.json"):
                (self.root / name).unlink(missing_ok=True)
            shutil.rmtree(self.root / "rows", ignore_errors=True)
            shutil.rmtree(self.root / INPUTS, ignore_errors=True)
        return True

    # -- the lock ----------------------------------------------------------------------

    def _try_lock(self) -> int | None:
        """Take the lock (returns its fd) or raise a one-line StoreError naming the pid."""
        try:
            fd = os.open(self.lock_path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
        except OSError as err:
            if err.errno == errno.ENOENT:  # check() on a directory that does not exist
                return None
            raise
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            if err.errno in _NO_LOCKS:  # a file system without locks: run unlocked
                return fd
            try:
                pid = os.read(fd, 32).decode("ascii", "replace").strip()
            except OSError:
                pid = ""
            os.close(fd)
            if err.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                who = f" (pid {pid})" if pid.isdigit() else ""
                raise StoreError(
                    f"{self.root} is in use by another hexloc process{who}; wait for it to "
                    "finish or choose another --out"
                ) from None
            raise
        return fd

    def _lock(self) -> None:
        fd = self._try_lock()
        if fd is None:  # pragma: no cover - the directory was just created
            raise StoreError(f"{self.root}: cannot create the lock file")
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._lock_fd = fd
        _HELD_LOCKS.add(fd)

    # -- header ------------------------------------------------------------------------

    def _validate(self, run: RunConfig, *, resume: bool, allow_version_change: bool) -> bool:
        """True if ``root`` holds this run and ``resume`` is set; False if it is free."""
        h = config_hash(run)
        if self.root.exists() and not self.root.is_dir():
            raise ConfigError(f"{self.root} exists and is not a directory")
        for parent in self.root.parents:
            if parent.exists() and not parent.is_dir():
                raise ConfigError(f"{self.root}: {parent} is not a directory")
        if self.exists():
            manifest = self._read_header()
            other = manifest["config_hash"] != h
            if not resume:
                # The hint must be one that works: --resume continues only the same config.
                if other:
                    hint = (
                        f"of a different config ({manifest['config_hash']} != {h}); choose "
                        "another --out, or delete that directory to start it anew"
                    )
                elif manifest.get("complete"):
                    hint = (
                        "of this config, complete (--resume computes nothing more, it only "
                        f"redraws the figures and report, as hexloc plot {self.root} does); "
                        "choose another --out for a new run"
                    )
                else:
                    hint = (
                        "of this config, unfinished; pass --resume to continue it or choose "
                        "another --out"
                    )
                raise ConfigError(f"{self.root} already holds a run {hint}")
            if other:
                raise ConfigError(
                    f"{self.root} holds a run of a different config ({manifest['config_hash']} "
                    f"!= {h}); refusing to resume into it: --resume continues only the same "
                    "config, choose another --out"
                )
            if manifest.get("hexloc_version") != hexloc.__version__ and not allow_version_change:
                raise ConfigError(
                    f"{self.root} was written by hexloc {manifest.get('hexloc_version')}, this "
                    f"is {hexloc.__version__}; refusing to mix their results "
                    "(--allow-version-change to resume anyway)"
                )
            return True
        if self.root.is_dir() and any(p.name != LOCK for p in self.root.iterdir()):
            if resume and self._rebuildable(h):
                return False  # a new manifest; the journal's chunks are kept once verified
            raise ConfigError(f"{self.root} exists, is not empty and holds no hexloc run")
        return False

    def _rebuildable(self, h: str) -> bool:
        """A run whose manifest was lost but whose ``config.toml`` (of this config) and
        journal (with chunk records) are here: ``--resume`` writes the manifest again and
        keeps every chunk the journal records whole, rather than refusing the rows."""
        if not (self.root / "config.toml").is_file():
            return False
        try:
            if not self.journal_records()[0]:
                return False
            return config_hash(self.read_config()) == h
        except (ConfigError, StoreError, OSError, ValueError):
            return False

    def _tampered(self, what: str) -> StoreError:
        return StoreError(f"{self.manifest_path}: tampered or not a hexloc manifest: {what}")

    def _read_header(self) -> dict[str, Any]:
        try:
            manifest = json.loads(self.manifest_path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
            raise ConfigError(f"{self.manifest_path}: unreadable manifest ({err})") from None
        if not isinstance(manifest, dict):
            raise self._tampered(f"not a table (got {type(manifest).__name__})")
        types = {"config_hash": str, "chunks": dict, "complete": bool}
        for key, kind in types.items():
            if key not in manifest:
                raise self._tampered(f"no {key!r}")
            if not isinstance(manifest[key], kind):
                raise self._tampered(
                    f"{key!r} must be a {kind.__name__} (got {json.dumps(manifest[key])[:60]})"
                )
        fmt = manifest.get("format")
        if fmt is not None and (not _is_int(fmt) or not 1 <= fmt <= STORE_FORMAT):
            raise StoreError(
                f"{self.manifest_path}: 'format' = {json.dumps(fmt)[:40]} is not a store "
                f"format this hexloc reads (1 to {STORE_FORMAT}): written by a newer hexloc, "
                "or damaged"
            )
        for key in ("hexloc_version", "created", "finished", "git_commit"):
            if manifest.get(key) is not None and not isinstance(manifest[key], str):
                raise self._tampered(f"{key!r} must be a string (got {manifest[key]!r})")
        for key, rec in manifest["chunks"].items():
            self._check_record(key, rec)
        return manifest

    def _check_record(self, key: Any, rec: Any) -> None:
        """Refuse a record whose key or file is not a chunk of this directory."""
        m = _KEY.match(key) if isinstance(key, str) else None
        if m is None:
            raise self._tampered(f"chunk key {key!r} is not <experiment>/<point>/<chunk>")
        if not isinstance(rec, dict) or not isinstance(rec.get("file"), str):
            raise self._tampered(f"chunk {key}: record must be a table with a 'file'")
        expected = self.chunk_file(m.group(1), int(m.group(2)), int(m.group(3)))
        f = rec["file"]
        if f != expected:
            g = _GROUP_FILE.match(f)
            c = int(m.group(3))
            if (
                g is None
                or g.group(1, 2) != m.group(1, 2)
                or not int(g.group(3)) <= c <= int(g.group(4))
            ):
                raise self._tampered(
                    f"chunk {key}: file {f!r} is not {expected!r} or a file of chunks around it"
                )
        for field in ("rows", "bytes", "crc32"):
            if field in rec and not _is_int(rec[field]):
                raise self._tampered(f"chunk {key}: {field} must be an integer >= 0")

    def read_manifest(self) -> dict[str, Any]:
        """The run header with ``chunks``: every chunk record, of the manifest and of the
        journal (see :meth:`records`)."""
        manifest = self._read_header()
        manifest["chunks"] = self.records(manifest)
        return manifest

    def _write_manifest(self, manifest: dict[str, Any]) -> None:
        atomic_write_text(self.manifest_path, manifest_text(manifest))

    def _own_inputs(self, run: RunConfig) -> dict[str, Any]:
        """The resolved config to store, with every layout file it names copied into
        ``DIR/inputs/`` and named by its path relative to ``DIR``, so that the run
        directory alone reruns it (``hexloc run DIR/config.toml``) and a moved or edited
        original does not change what it means."""
        copies: dict[str, str] = {}
        for src in layout_files(run):
            data = Path(src).read_bytes()
            name = f"{hashlib.sha256(data).hexdigest()[:12]}-{Path(src).name}"
            atomic_write_bytes(self.root / INPUTS / name, data)
            copies[src] = f"{INPUTS}/{name}"
        data = map_layouts(run.model_dump(mode="json"), lambda f: copies.get(f, f))
        return _strip_none(data)

    def read_config(self) -> RunConfig:
        import tomllib

        from hexloc.config import parse_config, resolve_layouts

        path = self.root / "config.toml"
        if not path.is_file():
            raise ConfigError(f"{self.root}: no config.toml, not a hexloc run directory")
        data = tomllib.loads(path.read_text(encoding="utf-8"))
        resolve_layouts(data, self.root)  # the copies in DIR/inputs/
        return parse_config(data, source=str(path))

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
            try:
                st = [self.manifest_path.stat()]
            except FileNotFoundError:
                return {}
            with contextlib.suppress(FileNotFoundError):
                st.append(self.journal_path.stat())
            stamp = tuple((x.st_ino, x.st_mtime_ns, x.st_size) for x in st)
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

    def write_text(self, name: str, text: str) -> None:
        """A result file of the run (e.g. ``summary.json``), atomically; one-line error."""
        try:
            atomic_write_text(self.root / name, text)
        except OSError as err:
            raise StoreError(
                f"{self.root / name}: cannot write ({oneline(err)}); the stored chunks are "
                "kept, rerun with --resume once the directory is writable"
            ) from None

    def mark_complete(self, complete: bool = True) -> None:
        """Record the end of the run; compacts the journal into the manifest."""
        manifest = self._read_header()
        manifest["chunks"] = self.records(manifest)
        manifest["complete"] = complete
        manifest["finished"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
        if self._journal is not None:
            os.close(self._journal)
            self._journal = None
        self._writing = False
        try:
            self._write_manifest(manifest)
            self.journal_path.unlink(missing_ok=True)
            self._remove_unrecorded(manifest["chunks"])
        except OSError as err:
            raise StoreError(
                f"{self.manifest_path}: cannot write ({oneline(err)}); the stored chunks are "
                "kept, rerun with --resume once the directory is writable"
            ) from None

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


#: Lock descriptors held by this process; a forked child closes its copies (closing a
#: copy does not release the parent's lock, and a child outliving its parent must not
#: keep the directory locked).
_HELD_LOCKS: set[int] = set()


def _close_inherited_locks() -> None:
    for fd in list(_HELD_LOCKS):
        try:
            os.close(fd)
        except OSError:
            pass
    _HELD_LOCKS.clear()


os.register_at_fork(after_in_child=_close_inherited_locks)
