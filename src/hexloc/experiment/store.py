"""Run directory: resolved config, per-chunk Parquet files and a manifest.

Layout of a run directory ``DIR``::

    DIR/config.toml          the resolved config (every default filled in)
    DIR/manifest.json        config hash, package version, chunks done
    DIR/rows/<experiment>/point-<i>/chunk-<c>.parquet   per-trial rows
    DIR/summary.json         statistics per sweep point, selector and solver
    DIR/figures/*.png|pdf    figures
    DIR/report.md            (reproduce only) the claims report

Each chunk is written to a temporary file in its final folder and renamed into place,
then the manifest is rewritten the same way; a run killed at any moment leaves only whole
chunk files, and the manifest lists only chunks whose file is complete.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow as pa
import pyarrow.dataset as pads
import pyarrow.parquet as pq
import tomli_w

from hexloc import __version__
from hexloc.experiment.config import ConfigError, RunConfig, config_hash

__all__ = ["RunStore", "atomic_write_text"]

MANIFEST = "manifest.json"


def atomic_write_text(path: Path, text: str) -> None:
    """Write a text file so that readers see the old or the new content, never a part."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _strip_none(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _strip_none(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, list):
        return [_strip_none(v) for v in obj]
    return obj


class RunStore:
    """A run directory on disk."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)

    # -- lifecycle ---------------------------------------------------------------------

    @property
    def manifest_path(self) -> Path:
        return self.root / MANIFEST

    def exists(self) -> bool:
        return self.manifest_path.is_file()

    def check(self, run: RunConfig, *, resume: bool) -> None:
        """Refuse, with a one-line :class:`ConfigError`, a directory :meth:`open` would
        refuse; creates nothing."""
        self._validate(run, resume=resume)

    def open(self, run: RunConfig, *, resume: bool) -> None:
        """Create the directory for ``run`` or, with ``resume``, check it matches."""
        if self._validate(run, resume=resume):
            # A kill during a write can leave a temporary file; it was never recorded.
            for tmp in self.root.rglob(".*.tmp"):
                tmp.unlink(missing_ok=True)
            return
        h = config_hash(run)
        self.root.mkdir(parents=True, exist_ok=True)
        atomic_write_text(
            self.root / "config.toml", tomli_w.dumps(_strip_none(run.model_dump(mode="json")))
        )
        self._write_manifest(
            {
                "hexloc_version": __version__,
                "config_hash": h,
                "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                "complete": False,
                "chunks": {},
            }
        )

    def _validate(self, run: RunConfig, *, resume: bool) -> bool:
        """True if ``root`` holds this run and ``resume`` is set; False if it is free."""
        h = config_hash(run)
        if self.root.exists() and not self.root.is_dir():
            raise ConfigError(f"{self.root} exists and is not a directory")
        for parent in self.root.parents:
            if parent.exists() and not parent.is_dir():
                raise ConfigError(f"{self.root}: {parent} is not a directory")
        if self.exists():
            manifest = self.read_manifest()
            if "config_hash" not in manifest or "chunks" not in manifest:
                raise ConfigError(f"{self.manifest_path} is not a hexloc manifest")
            if not resume:
                raise ConfigError(
                    f"{self.root} already holds a run (config {manifest['config_hash']}); "
                    "pass --resume to continue it or choose another --out"
                )
            if manifest["config_hash"] != h:
                raise ConfigError(
                    f"{self.root} holds a run of a different config ({manifest['config_hash']} "
                    f"!= {h}); refusing to resume into it"
                )
            if manifest.get("hexloc_version") != __version__:
                raise ConfigError(
                    f"{self.root} was written by hexloc {manifest.get('hexloc_version')}, this "
                    f"is {__version__}; refusing to mix their results"
                )
            return True
        if self.root.exists() and any(self.root.iterdir()):
            raise ConfigError(f"{self.root} exists, is not empty and holds no hexloc run")
        return False

    def read_manifest(self) -> dict[str, Any]:
        try:
            manifest = json.loads(self.manifest_path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as err:
            raise ConfigError(f"{self.manifest_path}: unreadable manifest ({err})") from None
        if not isinstance(manifest, dict):
            raise ConfigError(f"{self.manifest_path} is not a hexloc manifest")
        return manifest

    def _write_manifest(self, manifest: dict[str, Any]) -> None:
        atomic_write_text(self.manifest_path, json.dumps(manifest, indent=1, sort_keys=True))

    def read_config(self) -> RunConfig:
        import tomllib

        from hexloc.experiment.config import parse_config

        path = self.root / "config.toml"
        if not path.is_file():
            raise ConfigError(f"{self.root}: no config.toml, not a hexloc run directory")
        return parse_config(tomllib.loads(path.read_text(encoding="utf-8")), source=str(path))

    # -- chunks ------------------------------------------------------------------------

    def done(self) -> set[str]:
        return set(self.read_manifest()["chunks"]) if self.exists() else set()

    def chunk_path(self, experiment: str, point: int, chunk: int) -> Path:
        return self.root / "rows" / experiment / f"point-{point:04d}" / f"chunk-{chunk:05d}.parquet"

    def write_chunk(
        self, key: str, experiment: str, point: int, chunk: int, table: pa.Table
    ) -> None:
        """Write one chunk's rows atomically and record it in the manifest."""
        path = self.chunk_path(experiment, point, chunk)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".chunk-", suffix=".tmp")
        os.close(fd)
        try:
            pq.write_table(table, tmp, compression="zstd")
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        manifest = self.read_manifest()
        manifest["chunks"][key] = {
            "file": str(path.relative_to(self.root)),
            "rows": table.num_rows,
        }
        self._write_manifest(manifest)

    def mark_complete(self, complete: bool = True) -> None:
        manifest = self.read_manifest()
        manifest["complete"] = complete
        manifest["finished"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
        self._write_manifest(manifest)

    # -- reading -----------------------------------------------------------------------

    def files(self, experiment: str | None = None) -> list[Path]:
        """Files of the chunks recorded in the manifest (never a stray partial file)."""
        chunks = self.read_manifest()["chunks"]
        out = []
        for key, meta in sorted(chunks.items()):
            if experiment is None or key.split("/")[0] == experiment:
                out.append(self.root / meta["file"])
        return out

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
