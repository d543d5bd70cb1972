"""Field limits of the core parameter dataclasses, and the check that enforces them.

A limit lives in the ``metadata`` of the dataclass field it constrains, so that one
declaration serves three readers: :func:`check_fields` (called by ``__post_init__``), the
docstrings, and the config layer (which can turn the same mapping into schema constraints,
e.g. pydantic's ``Field(ge=..., le=...)``; :func:`field_limits` hands it out).

Metadata keys
-------------
``ge``, ``gt``, ``le``, ``lt`` : float
    Inclusive / exclusive lower and upper bounds (pydantic's names).
``unit`` : str
    Unit printed after the value in the docs and in error messages (``"-"``: none).
``integer`` : bool
    The value must be an integer (``bool`` is not one).
``optional`` : bool
    ``None`` is allowed (the field documents what it means).
``choices`` : tuple of str
    The value must be one of these strings.
``pair`` : bool
    The value is an ordered pair ``(lo, hi)`` with ``lo <= hi``; the bounds apply to both.
``boolean`` : bool
    The value must be ``True`` or ``False``.

Every numeric field rejects NaN and infinity (no field documents them as meaningful).
Violations raise a one-line :class:`ValueError` that names the class, the field, the value
and the allowed range, e.g. ``LinkParams.bandwidth = 1e+300 Hz is outside [1000, 1e+10] Hz``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

__all__ = ["Limits", "check_fields", "field_limits", "limits", "value_problem"]

_BOUND_KEYS = ("ge", "gt", "le", "lt")


class Limits(dict):  # type: ignore[type-arg]
    """A field's limit metadata (what :func:`limits` returns): a plain mapping, also usable
    as ``Annotated[float, limits(...)]`` metadata, where the config layer finds it."""


def limits(
    *,
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    lt: float | None = None,
    unit: str = "-",
    integer: bool = False,
    optional: bool = False,
    pair: bool = False,
    choices: tuple[str, ...] | None = None,
    boolean: bool = False,
) -> dict[str, Any]:
    """Metadata mapping for ``dataclasses.field(metadata=...)`` (only the keys given)."""
    md: Limits = Limits(unit=unit)
    for key, value in (("ge", ge), ("gt", gt), ("le", le), ("lt", lt)):
        if value is not None:
            md[key] = value
    for key, flag in (
        ("integer", integer),
        ("optional", optional),
        ("pair", pair),
        ("boolean", boolean),
    ):
        if flag:
            md[key] = True
    if choices is not None:
        md["choices"] = tuple(choices)
    return md


def field_limits(cls_or_obj: Any) -> dict[str, dict[str, Any]]:
    """Field name -> limit metadata of a dataclass (only the fields that declare limits).

    Parameters
    ----------
    cls_or_obj : dataclass type or instance

    Returns
    -------
    dict
        ``{name: {"ge": ..., "le": ..., "unit": ..., ...}}``, a copy that callers may modify.
    """
    return {f.name: dict(f.metadata) for f in dataclasses.fields(cls_or_obj) if f.metadata}


def _fmt(value: object) -> str:
    if isinstance(value, float | np.floating):
        return f"{float(value):g}"
    return repr(value)


def _b(x: float) -> str:
    return str(x) if isinstance(x, int) and abs(x) < 10**20 else f"{x:g}"


def _interval(md: dict[str, Any]) -> str | None:
    lo = ("[" + _b(md["ge"])) if "ge" in md else ("(" + _b(md["gt"])) if "gt" in md else None
    hi = (_b(md["le"]) + "]") if "le" in md else (_b(md["lt"]) + ")") if "lt" in md else None
    if lo is None and hi is None:
        return None
    return f"{lo or '(-inf'}, {hi or 'inf)'}"


def _is_real(value: object) -> bool:
    return isinstance(value, int | float | np.integer | np.floating) and not isinstance(
        value, bool | np.bool_
    )


def _check_number(where: str, value: object, md: dict[str, Any]) -> float | int:
    unit = md.get("unit", "-")
    u = "" if unit == "-" else f" {unit}"
    if md.get("integer"):
        if not isinstance(value, int | np.integer) or isinstance(value, bool | np.bool_):
            raise ValueError(f"{where} = {_fmt(value)} must be an integer")
        out: float | int = int(value)
    else:
        if not _is_real(value):
            raise ValueError(f"{where} = {_fmt(value)} must be a number{u and ' [' + unit + ']'}")
        out = float(value)
        if not math.isfinite(out):
            raise ValueError(f"{where} = {_fmt(value)} must be finite{u and ' [' + unit + ']'}")
    ok = (
        ("ge" not in md or out >= md["ge"])
        and ("gt" not in md or out > md["gt"])
        and ("le" not in md or out <= md["le"])
        and ("lt" not in md or out < md["lt"])
    )
    if not ok:
        raise ValueError(f"{where} = {_fmt(out)}{u} is outside {_interval(md)}{u}")
    return out


def check_fields(obj: Any) -> None:
    """Enforce the metadata limits of every field of a (frozen) dataclass instance.

    Numbers are normalised in place (``float`` for real fields, ``int`` for integer
    fields, a tuple of floats for pairs), so a frozen instance holds plain Python values.

    Parameters
    ----------
    obj : dataclass instance

    Raises
    ------
    ValueError
        One line ``Class.field = value ...`` naming the limit that is violated.
    """
    cls = type(obj).__name__
    for f in dataclasses.fields(obj):
        md = f.metadata
        if not md:
            continue
        where = f"{cls}.{f.name}"
        value = getattr(obj, f.name)
        if value is None and md.get("optional"):
            continue
        if md.get("boolean"):
            if not isinstance(value, bool | np.bool_):
                raise ValueError(f"{where} = {_fmt(value)} must be True or False")
            new: Any = bool(value)
        elif "choices" in md:
            if not isinstance(value, str) or value not in md["choices"]:
                raise ValueError(f"{where} = {_fmt(value)} must be one of {list(md['choices'])}")
            new = value
        elif md.get("pair"):
            if isinstance(value, str) or not hasattr(value, "__len__") or len(value) != 2:
                raise ValueError(f"{where} = {_fmt(value)} must be two numbers (lo, hi)")
            lo = _check_number(where, value[0], md)
            hi = _check_number(where, value[1], md)
            if lo > hi:
                raise ValueError(f"{where} = ({lo:g}, {hi:g}) must satisfy lo <= hi")
            new = (lo, hi)
        elif any(k in md for k in _BOUND_KEYS) or md.get("integer") or "unit" in md:
            new = _check_number(where, value, md)
        else:
            continue
        object.__setattr__(obj, f.name, new)


def interval(md: dict[str, Any]) -> str:
    """The allowed range of ``md`` as text (``(0, 300] m``), or ``""`` without bounds."""
    iv = _interval(md)
    unit = md.get("unit", "-")
    return "" if iv is None else iv + ("" if unit == "-" else f" {unit}")


def value_problem(value: object, md: dict[str, Any]) -> str | None:
    """What is wrong with ``value`` under the limits ``md``, on one line, or None.

    Types are strict: ``True`` is not a number, ``4.0`` not an integer, ``"90"`` not a
    number. The text names the bound and the unit, not the value (``is outside [0, 300]
    m``): callers add the value as given.
    """
    unit = md.get("unit", "-")
    u = "" if unit == "-" else f" [{unit}]"
    if value is None:
        return None if md.get("optional") else "must be given"
    if md.get("boolean"):
        return None if isinstance(value, bool | np.bool_) else "must be true or false"
    if "choices" in md:
        ok = isinstance(value, str) and value in md["choices"]
        return None if ok else f"must be one of {list(md['choices'])}"
    values = [value]
    if md.get("pair"):
        if isinstance(value, str | bytes) or not hasattr(value, "__len__") or len(value) != 2:
            return f"must be two numbers (lo, hi){u}"
        values = list(value)
    for v in values:
        if md.get("integer"):
            if not isinstance(v, int | np.integer) or isinstance(v, bool | np.bool_):
                return f"must be an integer{u}"
        elif not _is_real(v):
            return f"must be a number{u}"
        elif not math.isfinite(float(v)):  # type: ignore[arg-type]
            return f"must be finite{u}"
        x = float(v)  # type: ignore[arg-type]
        ok = (
            ("ge" not in md or x >= md["ge"])
            and ("gt" not in md or x > md["gt"])
            and ("le" not in md or x <= md["le"])
            and ("lt" not in md or x < md["lt"])
        )
        if not ok:
            return f"is outside {interval(md)}"
    if md.get("pair") and float(values[0]) > float(values[1]):  # type: ignore[arg-type]
        return "must satisfy lo <= hi"
    return None
