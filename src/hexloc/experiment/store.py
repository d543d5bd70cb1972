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
import hashlib
import json
import os
import re
import shutil
import subprocess
import time
from pathlib import Path
from typing import Any

import tomli_w

import hexloc
from hexloc._io.files import atomic_write_bytes, atomic_write_text, oneline
from hexloc.config import (
    ConfigError,
    RunConfig,
    config_hash,
    layout_files,
    map_layouts,
)
from hexloc.errors import StoreError
from hexloc.experiment._store_lock import HELD_LOCKS, take_lock, try_lock
from hexloc.experiment.store_chunks import (
    ZSTD_MIN_ROWS,
    ChunkFiles,
    ChunkRecord,
    encode_table,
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

_KEY = re.compile(r"^([A-Za-z0-9_\-]+)/(\d{4})/(\d{5})$")
_GROUP_FILE = re.compile(r"^rows/([A-Za-z0-9_\-]+)/point-(\d{4})/chunk-(\d{5})-(\d{5})\.parquet$")

#: A chunk's record: relative file, row count, byte size and CRC-32 of the file.

#: Folder of a run directory holding copies of the input files its config names (layouts).
INPUTS = "inputs"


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


def _cannot_write(path: Path, err: OSError) -> StoreError:
    return StoreError(
        f"{path}: cannot write ({oneline(err)}); the stored chunks are kept, rerun with "
        "--resume once the directory is writable"
    )


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 0


class RunStore(ChunkFiles):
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

    # -- lifecycle ---------------------------------------------------------------------

    def check(self, run: RunConfig, *, resume: bool, allow_version_change: bool = False) -> None:
        """Refuse, with a one-line :class:`ConfigError` or :class:`StoreError`, a directory
        :meth:`open` would refuse (including one another process is running into);
        creates nothing."""
        self._validate(run, resume=resume, allow_version_change=allow_version_change)
        if self.lock_path.is_file():
            fd = try_lock(self.root, self.lock_path)
            if fd is not None:
                os.close(fd)

    def open(self, run: RunConfig, *, resume: bool, allow_version_change: bool = False) -> None:
        """Create the directory for ``run`` or, with ``resume``, check it matches; take
        the directory's lock (held until :meth:`close`)."""
        self._validate(run, resume=resume, allow_version_change=allow_version_change)
        top = self._make_dirs()
        try:
            self._lock_fd = take_lock(self.root, self.lock_path)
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
            HELD_LOCKS.discard(self._lock_fd)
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

    def write_text(self, name: str, text: str) -> None:
        """A result file of the run (e.g. ``summary.json``), atomically; one-line error."""
        try:
            atomic_write_text(self.root / name, text)
        except OSError as err:
            raise _cannot_write(self.root / name, err) from None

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
            raise _cannot_write(self.manifest_path, err) from None
