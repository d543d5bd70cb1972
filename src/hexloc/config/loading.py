"""Reading a config: TOML to a validated :class:`~hexloc.config.RunConfig`, the checks
that need the expanded sweep, and the config's stable hash."""

from __future__ import annotations

import hashlib
import json
import tomllib
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from hexloc import plugins as _plugins
from hexloc.config.base import _first_error
from hexloc.config.layouts import _layout_files, file_digest, map_layouts, resolve_layouts
from hexloc.config.run import MAX_ROWS, RunConfig, SweepPoint, sweep_points
from hexloc.config.scenario import ScenarioConfig
from hexloc.errors import ConfigError


def _check_plan(run: RunConfig, points: dict[str, list[SweepPoint]]) -> None:
    """Checks that need the expanded sweep: fixed N against the candidates and nodes, the
    empirical coverage, the planned number of rows."""
    total_rows = 0
    for e in run.experiments:
        n_fixed = max((n for s in e.selectors for n in s.fixed_ns), default=0)
        for p in points[e.name]:
            if n_fixed > p.scenario.n_max:
                raise ConfigError(
                    f"experiments.{e.name}: fixed n = {n_fixed} exceeds scenario.n_max = "
                    f"{p.scenario.n_max} (the candidates a selector chooses from)"
                )
            nodes = p.scenario.n_nodes()
            if n_fixed > nodes:
                where = (
                    f"layout {p.scenario.layout}"
                    if p.scenario.layout is not None
                    else f"rings = {p.scenario.rings}"
                    if p.scenario.rings is not None
                    else "the default grid"
                )
                raise ConfigError(
                    f"experiments.{e.name}: selectors: fixed n = {n_fixed} exceeds the "
                    f"{nodes} nodes of the deployment ({where}) (got n = {n_fixed})"
                )
        for s in e.selectors:
            if s.evaluation != "empirical" or s.source is None:
                continue
            have = {
                (p.scenario.measurement.model, p.scenario.h_uav, p.scenario.spacing)
                for p in points[s.source]
                if p.scenario.delta_los == 0
            }
            for p in points[e.name]:
                need = (p.scenario.measurement.model, p.scenario.h_uav, p.scenario.spacing)
                if need not in have:
                    raise ConfigError(
                        f"experiments.{e.name}: empirical source {s.source!r} has no "
                        f"delta_los = 0 point with measurement.model = {need[0]!r}, "
                        f"h_uav = {need[1]:g}, spacing = {need[2]:g}"
                    )
        oracle = sum(1 for s in e.selectors if s.evaluation == "oracle")
        total_rows += (
            (run.trials_of(e) * len(points[e.name]) * (e.masks_per_solver() + oracle))
            * len(e.solvers)
            * e.rows_per_mask()
        )
    if total_rows > MAX_ROWS:
        raise ConfigError(
            f"the run plans {total_rows:,} rows (trials x points x selectors x solvers), more "
            f"than {MAX_ROWS:,} (got {total_rows})"
        )


def parse_config(
    data: dict[str, Any], *, source: str = "config", base: str | Path | None = None
) -> RunConfig:
    """Validate a config mapping; raise :class:`ConfigError` with a one-line message.

    Parameters
    ----------
    data : dict
        The parsed TOML.
    source : str
        How messages name the config (its path).
    base : path, optional
        Folder that relative plugin files are taken from (the config file's); default
        the current directory.
    """
    if not data:
        raise ConfigError(f"{source}: empty config (it needs at least one [[experiments]])")
    if "plugins" in data:
        # Plugins register names the rest of the config uses: load them first.
        try:
            specs = _plugins.resolve(data["plugins"], base)
            _plugins.ensure_loaded(specs)
        except _plugins.PluginError as err:
            raise ConfigError(f"{source}: plugins: {err}") from None
        data = {**data, "plugins": specs}
    try:
        run = RunConfig.model_validate(data)
    except ValidationError as err:
        raise ConfigError(f"{source}: {_first_error(err, RunConfig)}") from None
    try:
        for e in run.experiments:
            for key in e.sweep:
                if key.split(".")[0] not in ScenarioConfig.model_fields:
                    raise ConfigError(f"experiments.{e.name}.sweep.{key}: unknown scenario key")
            for key in e.scenario:
                if key.split(".")[0] not in ScenarioConfig.model_fields:
                    raise ConfigError(f"experiments.{e.name}.scenario.{key}: unknown scenario key")
        points = {e.name: sweep_points(run, e) for e in run.experiments}
        _check_plan(run, points)
    except ConfigError as err:
        raise ConfigError(f"{source}: {err}") from None
    return run


#: Largest config file read (a config is a few kB; a bigger file is not one).
MAX_CONFIG_BYTES = 16 * 1024 * 1024


def load_config(path: str | Path, *, trials: int | None = None) -> RunConfig:
    """Read and validate a TOML config; ``trials`` overrides every experiment's count."""
    path = Path(path)
    if not path.exists():
        raise ConfigError(f"{path}: no such config file")
    if path.is_dir():
        raise ConfigError(f"{path}: is a directory, not a config file")
    if not path.is_file():  # a FIFO, a device (/dev/zero), a socket: may never end
        raise ConfigError(
            f"{path}: not a regular file (a pipe, device or socket); give a TOML file"
        )
    if path.stat().st_size > MAX_CONFIG_BYTES:
        raise ConfigError(f"{path}: {path.stat().st_size:,} bytes is too large for a config")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"{path}: cannot read: {err}") from None
    text = text.removeprefix("\ufeff")  # a byte-order mark some editors write
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: invalid TOML: {err}") from None
    if trials is not None:
        if trials < 1:
            raise ConfigError(f"--trials must be >= 1 (got {trials})")
        data["trials"] = trials
        for e in data.get("experiments", []) or []:
            if isinstance(e, dict):
                e.pop("trials", None)
    resolve_layouts(data, path.parent)
    return parse_config(data, source=str(path), base=path.parent)


def layout_files(run: RunConfig) -> list[str]:
    """The layout files a config names (sorted)."""
    return sorted(_layout_files(run.model_dump(mode="json")))


def config_hash(run: RunConfig) -> str:
    """Stable hash of the resolved config, with each layout file it names standing for its
    content (what the results depend on): the same layout at another path, e.g. the copy
    a run directory keeps, gives the same hash."""
    data = map_layouts(run.model_dump(mode="json"), lambda f: f"sha256:{file_digest(f)}")
    blob = json.dumps({"config": data}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:16]
