"""The config models' base: the strict field checks, one-line error texts, and keyword
parameters validated from a signature.

Every config model derives from :class:`_Model` (unknown keys forbidden, NaN and inf
refused, a field's string docstring its meaning). A field's range is a
:func:`~hexloc._validate.limits` mapping in its ``Annotated`` metadata (for the tables
derived from a core dataclass, the dataclass field's own ``limits()``, see
:mod:`hexloc.config.derive`); :func:`_check_limits` enforces it strictly before pydantic
coerces anything, and :func:`_first_error` turns the first validation error into the
documented ``<key>: <what is wrong> (got <value>)``.
"""

from __future__ import annotations

import ast
import functools
import inspect
import re
import sys
import types
import typing
from collections.abc import Callable, Mapping, Sequence
from typing import Annotated, Any, Literal, get_type_hints

from pydantic import BaseModel, ConfigDict, ValidationError, create_model, model_validator

from hexloc._validate import Limits, limits, value_problem


class _FieldError(ValueError):
    """A validator's error that belongs to one field of the model it validates."""

    def __init__(self, field: str, message: str, value: Any = None, *, show: bool = True):
        super().__init__(message)
        self.field, self.value, self.show = field, value, show


def _limits_of(annotation: Any, metadata: list[Any] | tuple[Any, ...] = ()) -> Limits | None:
    """A field's limits: the :func:`~hexloc._validate.limits` in its ``Annotated``
    metadata, or, for a plain number or flag (``float``, ``int``, ``bool``, optional or
    not), the strict type alone (so ``true`` is not taken as 1.0 m)."""
    for m in metadata:
        if isinstance(m, Limits):
            return m
    args: list[Any] = [annotation]
    found: set[Any] = set()
    while args:
        a = args.pop()
        origin = typing.get_origin(a)
        if origin is Annotated:
            inner, *extra = typing.get_args(a)
            for m in extra:
                if isinstance(m, Limits):
                    return m
            args.append(inner)
        elif origin in (typing.Union, types.UnionType):
            args.extend(typing.get_args(a))
        else:
            found.add(a)
    optional = type(None) in found
    found.discard(type(None))
    if found == {bool}:
        return limits(boolean=True, optional=optional)
    if found == {int}:
        return limits(integer=True, optional=optional)
    if found in ({float}, {float, int}):
        return limits(optional=optional)
    return None


def _check_limits(model: type[BaseModel], data: Any) -> Any:
    """Refuse a value that breaks its field's type or bounds, before pydantic coerces it
    (it would take ``true`` as 1.0 and ``4.0`` as 4); the error names key, value, bound
    and unit."""
    if not isinstance(data, dict):
        return data
    for key, value in data.items():
        info = model.model_fields.get(key)
        if info is None:
            continue
        md = _limits_of(info.annotation, info.metadata)
        if md is None:
            continue
        problem = value_problem(value, md)
        if problem is not None:
            raise _FieldError(key, problem, value)
    return data


class _Model(BaseModel):
    # A string under a field is its meaning (``model_fields[name].description`` once
    # :func:`_describe` has read it from the source), read by :func:`config_reference`,
    # the docs' config reference page and the error texts' units. Not pydantic's
    # ``use_attribute_docstrings``: that reads the source of every model when it is
    # defined (about 0.1 s of every run's start-up), while only the reference and an
    # error text need the meanings.
    model_config = ConfigDict(
        extra="forbid",
        frozen=True,
        validate_default=True,
        allow_inf_nan=False,
    )

    @model_validator(mode="before")
    @classmethod
    def _limits(cls, data: Any) -> Any:
        return _check_limits(cls, data)


@functools.cache
def _class_docstrings(module: str) -> dict[str, dict[str, str]]:
    """Per class of ``module`` (by qualified name), the string under each annotated
    attribute of its body (what pydantic's ``use_attribute_docstrings`` reads)."""
    try:
        tree = ast.parse(inspect.getsource(sys.modules[module]))
    except (KeyError, OSError, TypeError, SyntaxError):
        return {}
    out: dict[str, dict[str, str]] = {}

    def visit(body: list[ast.stmt], prefix: str) -> None:
        for node in body:
            if isinstance(node, ast.ClassDef):
                attrs: dict[str, str] = {}
                prev: ast.stmt | None = None
                for stmt in node.body:
                    if (
                        isinstance(prev, ast.AnnAssign)
                        and isinstance(prev.target, ast.Name)
                        and isinstance(stmt, ast.Expr)
                        and isinstance(stmt.value, ast.Constant)
                        and isinstance(stmt.value.value, str)
                    ):
                        attrs[prev.target.id] = inspect.cleandoc(stmt.value.value)
                    prev = stmt
                out.setdefault(prefix + node.name, attrs)
                visit(node.body, f"{prefix}{node.name}.")
            elif isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                visit(node.body, f"{prefix}{node.name}.<locals>.")

    visit(tree.body, "")
    return out


_DESCRIBED: set[type[BaseModel]] = set()


def _describe(model: type[BaseModel]) -> type[BaseModel]:
    """``model`` with the meaning of each field that has no explicit description set from
    the string under it in the class that declares it (a base class for an inherited
    field); the source is read once per module."""
    if model in _DESCRIBED:
        return model
    for name, info in model.model_fields.items():
        if info.description is not None:
            continue
        for cls in model.__mro__:
            if name in inspect.get_annotations(cls):
                doc = _class_docstrings(cls.__module__).get(cls.__qualname__, {}).get(name)
                if doc is not None:
                    info.description = doc
                break
    _DESCRIBED.add(model)
    return model


_PARAM_KINDS = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)


@functools.lru_cache(maxsize=256)
def _signature_model(func: Callable[..., Any], label: str, skip: int) -> type[BaseModel]:
    """A pydantic model of ``func``'s keyword parameters (types from its hints, defaults
    from its signature), NaN and inf refused, unknown keys forbidden."""
    sig = inspect.signature(func)
    try:
        hints = get_type_hints(func)
    except Exception:  # a plugin's hints may not resolve; validate those as Any
        hints = {}
    fields: dict[str, Any] = {}
    for i, (pname, par) in enumerate(sig.parameters.items()):
        if i < skip or par.kind not in _PARAM_KINDS:
            continue
        default = ... if par.default is inspect.Parameter.empty else par.default
        fields[pname] = (hints.get(pname, Any), default)
    return create_model(
        f"{label}_params",
        __config__=ConfigDict(extra="forbid", allow_inf_nan=False, arbitrary_types_allowed=True),
        **fields,
    )


@functools.lru_cache(maxsize=256)
def _signature_limits(func: Callable[..., Any]) -> dict[str, Limits]:
    """Limits of ``func``'s parameters: ``Annotated[float, limits(...)]`` hints, and the
    strict type of a plain number or flag (a plugin's parameters included)."""
    try:
        hints = get_type_hints(func, include_extras=True)
    except Exception:
        return {}
    out = {}
    for name, hint in hints.items():
        md = _limits_of(hint)
        if md is not None and name != "return":
            out[name] = md
    return out


def _validate_params(
    func: Callable[..., Any], label: str, params: Mapping[str, Any], *, skip: int = 0
) -> dict[str, Any]:
    """Validate ``params`` against ``func``'s signature; return the given ones, coerced.

    Raises :class:`_FieldError` at the offending parameter.
    """
    model = _signature_model(func, label, skip)
    unknown = [k for k in params if k not in model.model_fields]
    if unknown:
        raise _FieldError(
            unknown[0],
            f"{label} takes no parameter {unknown[0]!r} (it takes {list(model.model_fields)})",
            show=False,
        )
    bounds = _signature_limits(func)
    for key, value in params.items():
        md = bounds.get(key)
        problem = None if md is None else value_problem(value, md)
        if problem is not None:
            raise _FieldError(key, f"{label}: {key} {problem}", value)
    try:
        obj = model.model_validate(dict(params))
    except ValidationError as err:
        e = err.errors()[0]
        key = str(e["loc"][0]) if e["loc"] else label
        msg = _pydantic_text(e, model, e["loc"])
        raise _FieldError(
            key, f"{label}: {msg}", e.get("input"), show=e["type"] != "missing"
        ) from None
    return {k: getattr(obj, k) for k in params}


def _field_at(model: type[BaseModel], loc: Sequence[Any]) -> tuple[Any, dict[str, Any]] | None:
    """The model field a validation error's ``loc`` names, with the core dataclass's
    limits of that field (``{}`` for a model's own field); None where ``loc`` leaves
    the models (a dict's key, an option)."""
    cur: Any = model
    field = None
    md: dict[str, Any] = {}
    for part in loc:
        if isinstance(part, int):
            continue
        if cur is None or part not in cur.model_fields:
            return None
        field = _describe(cur).model_fields[part]
        md = dict(getattr(cur, "__core_limits__", {}).get(part, {}))
        cur = _nested_model(field.annotation)
    return (field, md) if field is not None else None


#: Pydantic's error types, rewritten in this module's words (``{allowed}``: the field's
#: range or choices, ``{unit}``: its unit).
_TYPE_TEXT = {
    "greater_than": "is outside {allowed}{unit}",
    "greater_than_equal": "is outside {allowed}{unit}",
    "less_than": "is outside {allowed}{unit}",
    "less_than_equal": "is outside {allowed}{unit}",
    "float_parsing": "must be a number{unit}",
    "float_type": "must be a number{unit}",
    "int_parsing": "must be an integer{unit}",
    "int_type": "must be an integer{unit}",
    "int_from_float": "must be a whole number{unit}",
    "finite_number": "must be a finite number{unit}",
    "bool_parsing": "must be true or false",
    "bool_type": "must be true or false",
    "string_type": "must be a text",
    "literal_error": "must be {allowed}",
    "too_short": "must hold at least {min_length} item(s)",
    "list_type": "must be a list",
    "dict_type": "must be a table",
    "model_type": "must be a table",
    "missing": "is required",
    "string_pattern_mismatch": "must be letters, digits, '_' and '-' only",
    "string_too_short": "must not be empty",
}


def _pydantic_text(e: Mapping[str, Any], model: type[BaseModel], loc: Sequence[Any]) -> str:
    """A pydantic error's message in the documented style, with the field's range and
    unit (``is outside (0, 300] m``) where the models know them."""
    template = _TYPE_TEXT.get(e["type"])
    if template is None:
        return str(e["msg"]).removeprefix("Value error, ").replace("Input should be", "must be")
    found = _field_at(model, loc)
    allowed, unit = _bounds_of(*found) if found is not None else ("", "")
    if found is not None and not unit:
        unit = _described_unit(found[0].description or "")
    allowed = allowed.replace("`", "'")
    if allowed.startswith("an integer in "):
        allowed = allowed.removeprefix("an integer in ")
    if e["type"] == "literal_error" and not allowed:
        return str(e["msg"]).replace("Input should be", "must be")
    if template.startswith("is outside") and not allowed:
        return str(e["msg"]).replace("Input should be", "must be")
    ctx = dict(e.get("ctx") or {})
    unit_text = f" {unit}" if unit and unit != "-" else ""
    if not template.startswith("is outside") and unit_text:
        unit_text = f", in{unit_text}"
    return template.format(allowed=allowed, unit=unit_text, **ctx)


def _first_error(err: ValidationError, model: type[BaseModel], prefix: str = "") -> str:
    """``<key>: <what is wrong> (got <value>)`` of a validation error, on one line, in
    this module's words with the key's range and unit (``model``: the model validated,
    ``prefix``: the key's path to it)."""
    e = err.errors()[0]
    parts = [str(p) for p in e["loc"]]
    msg = _pydantic_text(e, model, e["loc"])
    got = e.get("input")
    if isinstance(got, dict) and parts and parts[-1] in got and e["type"] != "missing":
        got = got[parts[-1]]
    show = e["type"] not in ("extra_forbidden", "missing") and not isinstance(got, dict)
    cause = (e.get("ctx") or {}).get("error")
    if isinstance(cause, _FieldError):
        parts.append(cause.field)
        got, show = cause.value, cause.show and cause.value is not None
        msg = str(cause)
    if e["type"] == "extra_forbidden":
        msg = "unknown key"
    loc = prefix + ".".join(parts) if parts else prefix.rstrip(".")
    # The value once: not again when the message already quotes it (as a whole token).
    quoted = re.search(rf"(?<![\w.+-]){re.escape(repr(got))}(?![\w.])", msg) is not None
    tail = f" (got {got!r})" if show and not quoted else ""
    text = f"{loc}: {msg}{tail}" if loc else f"{msg}{tail}"
    return " ".join(text.split())


# -- the reference of every key ------------------------------------------------------------


def _bounds_of(field: Any, core_md: Mapping[str, Any] | None = None) -> tuple[str, str]:
    """(allowed values, unit) of a model field: pydantic constraints, a Literal's choices,
    the core dataclass's limits (``core_md``)."""
    import typing

    md: dict[str, Any] = dict(core_md or {})

    def visit(items: Any) -> None:
        for m in items:
            if isinstance(m, Limits):  # this module's own limits (the config's single source)
                for key, value in m.items():
                    if key == "unit" and value == "-":
                        continue
                    md.setdefault(key, value)
                continue
            for key in ("ge", "gt", "le", "lt"):
                if getattr(m, key, None) is not None:
                    md.setdefault(key, getattr(m, key))
            if hasattr(m, "metadata"):
                visit(m.metadata)

    visit(field.metadata)
    choices: list[Any] = []

    def visit_type(t: Any) -> None:
        if typing.get_origin(t) is Literal:
            choices.extend(typing.get_args(t))
        for arg in typing.get_args(t):
            if hasattr(arg, "metadata"):
                visit(arg.metadata)
            if typing.get_origin(arg) is Annotated:
                visit(arg.__metadata__)
            visit_type(arg)

    visit_type(field.annotation)
    if "le" in md and "lt" in md:
        md.pop("lt")
    unit = md.get("unit", "")
    if md.get("boolean") or field.annotation is bool:
        return "true or false", unit
    if choices or "choices" in md:
        return " or ".join(f"`{c}`" for c in (choices or md["choices"])), unit
    lo = md.get("ge", md.get("gt"))
    hi = md.get("le", md.get("lt"))
    if lo is None and hi is None:
        return "", unit
    left = "(" if "gt" in md or lo is None else "["
    right = ")" if "lt" in md or hi is None else "]"
    text = (
        f"{left}{'-inf' if lo is None else f'{lo:g}'}, {'inf' if hi is None else f'{hi:g}'}{right}"
    )
    if md.get("integer"):
        text = "an integer in " + text
    return text, unit


_UNIT_AT_END = re.compile(r"\s*\[([^\],\s]{1,10})\](?: \(linear\))?\.?$")


def _described_unit(description: str) -> str:
    """The unit a field's meaning ends with (``... [m]`` -> ``m``), or ``""``."""
    m = _UNIT_AT_END.search(" ".join(description.split()))
    return m.group(1) if m else ""


def _nested_model(annotation: Any) -> type[BaseModel] | None:
    import typing

    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in typing.get_args(annotation):
        found = _nested_model(arg)
        if found is not None:
            return found
    return None
