"""The reference of every config key and the table of every bound, from the models."""

from __future__ import annotations

import json
import re
from typing import Any

from pydantic import BaseModel

from hexloc._validate import Limits
from hexloc.config.algorithms import EkfConfig, StreamConfig, TrackerConfig
from hexloc.config.base import _UNIT_AT_END, _bounds_of, _describe, _limits_of, _nested_model
from hexloc.config.flight import MAX_EPOCHS, FlightConfig
from hexloc.config.run import MAX_ROWS, ExperimentConfig, RunConfig
from hexloc.config.scenario import MAX_COORDINATE
from hexloc.plugins import PluginSpec


def field_bounds() -> list[tuple[str, Limits]]:
    """Every bounded config key and its limits, in the config's own order: the run-wide
    keys, ``scenario`` and its tables (``link``, ``measurement``, ``clock``,
    ``spatial``), an experiment's ``flight`` and the trajectory parameters, and a
    tracker's options. The single source the checks and the documentation's table read."""
    from hexloc.flight.trajectory import PARAM_LIMITS

    out: list[tuple[str, Limits]] = []

    def visit(model: type[BaseModel], prefix: str) -> None:
        for name, info in model.model_fields.items():
            ann = info.annotation
            if isinstance(ann, type) and issubclass(ann, BaseModel):
                visit(ann, f"{prefix}{name}.")
                continue
            md = _limits_of(ann, info.metadata)
            if md is not None and set(md) - {"unit", "optional"}:
                out.append((f"{prefix}{name}", md))

    visit(RunConfig, "")
    visit(ExperimentConfig, "experiments.")
    visit(FlightConfig, "flight.")
    out += [(f"flight.{k}", md) for k, md in PARAM_LIMITS.items()]
    visit(StreamConfig, "trackers.")
    visit(EkfConfig, "trackers.")
    return out


def bounds_markdown() -> str:
    """The table of :func:`field_bounds` as Markdown (``docs/reliability.md`` includes it)."""
    from hexloc._validate import interval

    rows = ["| config key | allowed values |", "| --- | --- |"]
    for key, md in field_bounds():
        if md.get("boolean"):
            text = "true or false"
        elif "choices" in md:
            text = " or ".join(f"`{c}`" for c in md["choices"])
        else:
            text = interval(md) or "any number"
            if md.get("integer"):
                text = "an integer in " + text
            if md.get("pair"):
                text = "two numbers, each in " + text + ", lo <= hi"
        if md.get("optional"):
            text += ", or unset"
        rows.append(f"| `{key}` | {text} |")
    rows.append(f"| layout coordinates | within {MAX_COORDINATE:g} m of the origin |")
    rows.append(f"| planned rows of a run | at most {MAX_ROWS:,} |")
    rows.append(f"| epochs of a flight (rate x duration) | at most {MAX_EPOCHS:,} |")
    return "\n".join(rows) + "\n"


def _default_text(field: Any) -> str:
    if field.is_required():
        return "required"
    v = field.get_default(call_default_factory=True)
    if v is None:
        return "unset"
    if isinstance(v, BaseModel):
        return "(table)"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, str):
        return f'"{v}"'
    return json.dumps(v) if isinstance(v, list | dict | tuple) else str(v)


def config_reference() -> list[dict[str, str]]:
    """Every key of a config with its default, unit, allowed values and meaning, in the
    order of the models (the run, ``[scenario]`` and its tables, ``[[experiments]]`` and
    its lists), from the models' own fields: their constraints, their attribute
    docstrings and, for the tables derived from a core dataclass, that class's field
    limits and documented attributes.

    Returns
    -------
    list of dict
        ``table`` (``""`` for the run's top level, else e.g. ``scenario.link`` or
        ``experiments[].selectors[]``), ``key``, ``default``, ``unit`` (the limits' unit
        or the meaning's trailing ``[unit]``; ``-`` for a pure number), ``allowed`` and
        ``meaning``.
    """
    out: list[dict[str, str]] = []

    def walk(model: type[BaseModel], table: str) -> None:
        core_limits = getattr(model, "__core_limits__", {})
        nested: list[tuple[type[BaseModel], str]] = []
        for name, field in _describe(model).model_fields.items():
            md = dict(core_limits.get(name, {}))
            allowed, unit = _bounds_of(field, md)
            meaning = " ".join((field.description or "").split())
            m = _UNIT_AT_END.search(meaning)
            if m and not unit:
                unit = m.group(1)
            if m:
                meaning = meaning[: m.start()].rstrip()
            meaning = re.sub(r":math:`([^`]*)`", r"{math}`\1`", meaning)
            meaning = re.sub(r":(?:func|class|data|mod):`~?([^`]*)`", r"`\1`", meaning)
            meaning = meaning.replace("``", "`")
            sub = _nested_model(field.annotation)
            is_list = "list[" in str(field.annotation) or "tuple[" in str(field.annotation)
            out.append(
                {
                    "table": table,
                    "key": name,
                    "default": _default_text(field),
                    "unit": unit,
                    "allowed": allowed,
                    "meaning": meaning,
                }
            )
            if sub is not None and sub is not PluginSpec:
                prefix = f"{table}.{name}" if table else name
                nested.append((sub, prefix + ("[]" if is_list else "")))
        for sub, prefix in nested:
            walk(sub, prefix)
            if sub is TrackerConfig:  # every other key of a tracker is an option of its kind
                walk(StreamConfig, f"{prefix} (kind = stream)")
                walk(EkfConfig, f"{prefix} (kind = ekf)")

    walk(RunConfig, "")
    return out
