"""Config tables derived from the core parameter dataclasses.

:func:`derive_config` makes a config model from a frozen dataclass such as
:class:`hexloc.link.LinkParams`: its fields, types, defaults and meanings (the numpydoc
``Attributes``), and each field's ``limits()`` metadata, the single statement of its range
and unit, which the model checks strictly and the reference and bounds tables read.
"""

from __future__ import annotations

import dataclasses
import inspect
import re
from collections.abc import Callable, Mapping
from typing import Annotated, Any, get_type_hints

from pydantic import Field, create_model, model_validator

from hexloc._validate import Limits
from hexloc.config.base import _FieldError, _Model

# ----------------------------------------------------------------------------------------
# Config tables derived from the core parameter dataclasses
# ----------------------------------------------------------------------------------------

_CORE_FIELD = re.compile(r"^(?:\w+Params)\.(\w+)(?:\s*=\s*.*?)?\s+(must\b.*|is\b.*)$")


def _core_error(err: ValueError, config_fields: Mapping[str, str]) -> _FieldError | ValueError:
    """Map a core dataclass's ``ValueError`` (``"LinkParams.fc = ... must be ..."``) to the
    config key it concerns, with the core's own words for what is wrong."""
    text = " ".join(str(err).split())
    m = _CORE_FIELD.match(text)
    if not m or m.group(1) not in config_fields:
        return ValueError(text)
    what = re.sub(r",? got .*$", "", m.group(2))
    return _FieldError(config_fields[m.group(1)], what)


def core_field_limits(core: type) -> dict[str, Limits]:
    """Field name -> its ``limits()`` metadata, for the keys of a hand-written config model
    that a core dataclass owns (``Annotated[int, core_field_limits(FlightScenario)["n_max"]]``):
    the range is declared once, on the core field."""
    return {f.name: Limits(f.metadata) for f in dataclasses.fields(core) if f.metadata}


def derive_config(
    core: type,
    name: str,
    doc: str,
    *,
    module: str,
    split: Mapping[str, tuple[str, str]] | None = None,
    check: Callable[[Any], None] | None = None,
) -> type[_Model]:
    """A config model with the fields (names, types, defaults) of the dataclass ``core``.

    Types and defaults come from the dataclass, and each field's range and unit from its
    ``limits()`` metadata, the one statement of them: the model checks it strictly before
    anything is coerced, and the reference and bounds tables read it (the model's
    ``__core_limits__``, config key -> limits). The core object is then built (its
    ``__post_init__`` enforces the same metadata, and any check across fields), and its
    ``ValueError`` becomes an error at the key it names. ``split`` turns a tuple field
    into two config keys (``rician_k_range`` -> ``rician_k_min``, ``rician_k_max``);
    ``check`` validates further (e.g. a measurement model's options by its signature).
    """
    split = dict(split or {})
    meanings = attribute_docs(core)
    hints = get_type_hints(core)
    fields: dict[str, Any] = {}
    core_limits: dict[str, Limits] = {}  # config key -> its core field's limits
    owner: dict[str, str] = {}  # core field -> config key its errors are reported at
    for f in dataclasses.fields(core):
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        # The field's own limits (the core's single statement of its range and unit),
        # checked strictly before the core object is built.
        md = Limits(f.metadata) if f.metadata else None
        if f.name in split:
            lo_key, hi_key = split[f.name]
            lo, hi = default
            one = Limits({k: v for k, v in (md or {}).items() if k != "pair"})
            what = meanings.get(f.name, "")
            fields[lo_key] = (Annotated[float, one], Field(lo, description=f"Lower end: {what}"))
            fields[hi_key] = (Annotated[float, one], Field(hi, description=f"Upper end: {what}"))
            owner[f.name] = lo_key
            if md is not None:
                core_limits[lo_key] = core_limits[hi_key] = md
            continue
        tp = hints[f.name]
        if md is not None:
            tp = Annotated[tp, md]
            core_limits[f.name] = md
        fields[f.name] = (tp, Field(default, description=meanings.get(f.name)))
        owner[f.name] = f.name

    def build(values: dict[str, Any]) -> Any:
        kw = dict(values)
        for core_name, (lo_key, hi_key) in split.items():
            kw[core_name] = (kw.pop(lo_key), kw.pop(hi_key))
        return core(**kw)

    def _check(self: _Model) -> _Model:
        try:
            build(self.model_dump())
        except ValueError as err:
            mapped = _core_error(err, owner)
            if isinstance(mapped, _FieldError):
                mapped.value = getattr(self, mapped.field)
                if mapped.field in {lo for lo, _ in split.values()}:
                    pair = next(p for p in split.values() if p[0] == mapped.field)
                    mapped.value = (getattr(self, pair[0]), getattr(self, pair[1]))
            raise mapped from None
        if check is not None:
            check(self)
        return self

    model = create_model(
        name,
        __base__=_Model,
        __module__=module,
        __doc__=doc,
        __validators__={"_check_core": model_validator(mode="after")(_check)},
        **fields,
    )
    model.to_core = lambda self: build(self.model_dump())  # type: ignore[attr-defined]
    model.__core__ = core  # type: ignore[attr-defined]
    model.__core_limits__ = core_limits  # type: ignore[attr-defined]
    return model


def attribute_docs(cls: type) -> dict[str, str]:
    """Attribute name -> its meaning, from the numpydoc ``Attributes`` section of ``cls``'s
    docstring (lines joined, inline markup kept)."""
    doc = inspect.cleandoc(cls.__doc__ or "")
    m = re.search(
        r"^(?:Attributes|Parameters)\n-+\n(.*?)(?:\n\n[A-Z][a-z]+\n-+\n|\Z)", doc, re.S | re.M
    )
    if not m:
        return {}
    out: dict[str, str] = {}
    name = None
    for line in m.group(1).splitlines():
        head = re.match(r"^(\w+)\s*:", line)
        if head and not line.startswith(" "):
            name = head.group(1)
            out[name] = ""
        elif name is not None and line.strip():
            out[name] = (out[name] + " " + line.strip()).strip()
    return out
