"""Layout files a config names: paths made relative to the config, and their content
standing for them in the config's hash and random streams."""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from pathlib import Path
from typing import Any


def resolve_layouts(data: dict[str, Any], base: Path) -> None:
    """Make relative ``layout`` paths relative to the config file's folder."""

    def fix(d: Any, key: str = "layout") -> None:
        if isinstance(d, dict) and isinstance(d.get(key), str) and not Path(d[key]).is_absolute():
            d[key] = str((base / d[key]).resolve())

    fix(data.get("scenario"))
    experiments = data.get("experiments")
    if not isinstance(experiments, list):
        return  # the validation reports it
    for e in experiments:
        if isinstance(e, dict):
            fix(e.get("scenario"))
            sweep = e.get("sweep")
            if isinstance(sweep, dict) and isinstance(sweep.get("layout"), list):
                sweep["layout"] = [
                    str((base / v).resolve())
                    if isinstance(v, str) and not Path(v).is_absolute()
                    else v
                    for v in sweep["layout"]
                ]


def _layout_files(obj: Any) -> set[str]:
    if isinstance(obj, dict):
        out = set()
        for k, v in obj.items():
            if k == "layout" and isinstance(v, str):
                out.add(v)
            elif k == "layout" and isinstance(v, list):
                out |= {x for x in v if isinstance(x, str)}
            else:
                out |= _layout_files(v)
        return out
    if isinstance(obj, list):
        return set().union(*(_layout_files(v) for v in obj)) if obj else set()
    return set()


def map_layouts(obj: Any, fn: Callable[[str], str]) -> Any:
    """A copy of a config mapping with every ``layout`` path (also in sweeps) replaced by
    ``fn(path)``."""
    if isinstance(obj, dict):
        out = {}
        for k, v in obj.items():
            if k == "layout" and isinstance(v, str):
                out[k] = fn(v)
            elif k == "layout" and isinstance(v, list):
                out[k] = [fn(x) if isinstance(x, str) else x for x in v]
            else:
                out[k] = map_layouts(v, fn)
        return out
    if isinstance(obj, list):
        return [map_layouts(v, fn) for v in obj]
    return obj


def file_digest(path: str) -> str | None:
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return None
