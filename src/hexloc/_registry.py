"""One name -> callable registry type for solvers, selectors, measurement models, trackers
and figures.

Every extensible part of hexloc is a :class:`Registry`: a config names an entry, the
engine looks it up, a plugin adds one with the same decorator hexloc's own modules use.
An entry holds, in one place,

* the name (and any further names for the same entry),
* the callable (a function, or a class whose instances do the work),
* its options schema, derived from the callable's signature (the single source the
  config checks read; nothing repeats a parameter list), and
* its presentation in figures and reports (:class:`Presentation`: label, marker,
  colour, marker size),

plus whatever a registry of one kind needs beside (a figure's predicate and cost), in
:attr:`Entry.meta`.

A registry is a read-only :class:`~collections.abc.Mapping` of name -> callable
(``SOLVERS["gd"]``, ``"alg1" in SELECTORS``, ``SOLVERS.get(name)`` is ``None`` for an
unknown name); :meth:`Registry.lookup` raises the registry's one-line error instead.
Registration is global to the process; a plugin file that registers is imported in every
worker process (:mod:`hexloc.plugins`).

This module imports nothing of hexloc, so every layer can hold a registry.
"""

from __future__ import annotations

import inspect
import re
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import Any, Generic, TypeVar

__all__ = [
    "Entry",
    "Presentation",
    "Registry",
    "keyword_options",
    "plugin_reload",
    "same_object",
    "signature_options",
    "subclass_hooks",
]

T = TypeVar("T")


@dataclass(frozen=True)
class Presentation:
    """How figures and reports show an entry.

    Attributes
    ----------
    label : str
        Legend and table text (default: the name).
    marker : str
        Matplotlib marker. [-]
    colour : str, optional
        Matplotlib colour; ``None`` lets the figure pick from its palette.
    size : float
        Marker size. [pt]
    """

    label: str
    marker: str = "o"
    colour: str | None = None
    size: float = 7.0


@dataclass(frozen=True)
class Entry(Generic[T]):
    """One registered entry: name, callable, presentation and kind-specific metadata."""

    name: str
    obj: T
    aliases: tuple[str, ...] = ()
    presentation: Presentation | None = None
    meta: Mapping[str, Any] = field(default_factory=dict)


def _origin(obj: Any) -> tuple[str, str]:
    """Where an object was defined, with a plugin module's content hash left out (a plugin
    file loaded again after an edit redefines its objects under a new module name)."""
    module = re.sub(r"_[0-9a-f]{12}$", "", str(getattr(obj, "__module__", "")))
    return module, str(getattr(obj, "__qualname__", repr(obj)))


def plugin_reload(old: Any, new: Any) -> bool:
    """Replacement rule of the class registries: a name may be taken again only by the same
    definition loaded again (a plugin file re-imported under a new content hash)."""
    return old is not new and _origin(old) == _origin(new)


def same_object(old: Any, new: Any) -> bool:
    """Replacement rule of the function registries: registering the same object twice is a
    no-op, another object under a taken name is refused."""
    return old is new


@lru_cache(maxsize=512)
def signature_options(obj: Callable[..., Any]) -> dict[str, inspect.Parameter]:
    """The named parameters of ``obj`` (a class: of its constructor), ``*args`` and
    ``**kwargs`` left out: the options schema of a class registry."""
    params = inspect.signature(obj).parameters
    skip = (inspect.Parameter.VAR_POSITIONAL, inspect.Parameter.VAR_KEYWORD)
    return {k: p for k, p in params.items() if p.kind not in skip}


@lru_cache(maxsize=512)
def keyword_options(obj: Callable[..., Any]) -> dict[str, inspect.Parameter]:
    """The keyword-only parameters of ``obj``: the options schema of a function registry
    whose positional arguments are the data (``solver(problem, *, max_iter=...)``)."""
    params = inspect.signature(obj).parameters
    return {k: p for k, p in params.items() if p.kind is inspect.Parameter.KEYWORD_ONLY}


def subclass_hooks(base: type) -> dict[str, Callable[..., None]]:
    """``accepts`` and ``on_register`` of a registry of ``base``'s subclasses (selectors,
    measurement models): it holds subclasses only, and each learns its name as
    ``cls.name``."""

    def accepts(obj: Any) -> None:
        if not (isinstance(obj, type) and issubclass(obj, base)):
            raise TypeError(f"{obj!r} is not a {base.__name__} subclass")

    def named(name: str, cls: type) -> None:
        cls.name = name  # type: ignore[attr-defined]

    return {"accepts": accepts, "on_register": named}


def _no_options(obj: Any) -> dict[str, inspect.Parameter]:
    return {}


class Registry(Mapping[str, T]):
    """Name -> callable, with options schema and presentation per entry.

    Parameters
    ----------
    kind : str
        What the entries are (``"solver"``, ``"selector"``, ...), for messages.
    options : callable, optional
        ``options(obj) -> {name: inspect.Parameter}``, the entry's options schema
        (default: none).
    accepts : callable, optional
        ``accepts(obj)`` raises ``TypeError`` for an object this registry cannot hold.
    replaces : callable
        ``replaces(old, new) -> bool``: whether ``new`` may take a name ``old`` holds
        (default :func:`plugin_reload`).
    on_register : callable, optional
        ``on_register(name, obj)``, called once per registration (e.g. sets ``cls.name``).
    unknown : str
        Message of :meth:`lookup` for an unknown name, formatted with ``kind``, ``name``
        and ``names`` (the sorted registered names).
    taken : str
        Message for a name already taken, formatted with ``kind`` and ``name``.
    """

    def __init__(
        self,
        kind: str,
        *,
        options: Callable[[T], dict[str, inspect.Parameter]] | None = None,
        accepts: Callable[[Any], None] | None = None,
        replaces: Callable[[Any, Any], bool] = plugin_reload,
        on_register: Callable[[str, T], None] | None = None,
        unknown: str = "{kind} {name!r} is not one of {names}",
        taken: str = "{kind} name {name!r} is already registered",
    ) -> None:
        self.kind = kind
        self._options = options or _no_options
        self._accepts = accepts
        self._replaces = replaces
        self._on_register = on_register
        self._unknown = unknown
        self._taken = taken
        self._objs: dict[str, T] = {}
        self._entries: dict[str, Entry[T]] = {}

    # -- the Mapping -----------------------------------------------------------------------

    def __getitem__(self, name: str) -> T:
        return self._objs[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._objs)

    def __len__(self) -> int:
        return len(self._objs)

    def __repr__(self) -> str:
        return f"Registry({self.kind!r}, {list(self._objs)})"

    # -- registration ----------------------------------------------------------------------

    def register(
        self,
        name: str,
        *aliases: str,
        label: str | None = None,
        marker: str | None = None,
        colour: str | None = None,
        size: float | None = None,
        **meta: Any,
    ) -> Callable[[T], T]:
        """Decorator adding ``obj`` under ``name`` (and ``aliases``), with its presentation
        and kind-specific ``meta``; returns ``obj`` unchanged.

        Raises
        ------
        ValueError
            A name that is not a non-empty string, or one another object holds.
        TypeError
            An object this registry does not hold.
        """
        for key in (name, *aliases):
            if not isinstance(key, str) or not key:
                raise ValueError(f"{self.kind} name must be a non-empty string, got {key!r}")
        shown = None
        if any(v is not None for v in (label, marker, colour, size)):
            shown = Presentation(label or name)
            shown = replace(
                shown,
                **{
                    k: v
                    for k, v in (("marker", marker), ("colour", colour), ("size", size))
                    if v is not None
                },
            )

        def deco(obj: T) -> T:
            if self._accepts is not None:
                self._accepts(obj)
            for key in (name, *aliases):
                old = self._objs.get(key)
                if old is not None and not self._replaces(old, obj):
                    raise ValueError(self._taken.format(kind=self.kind, name=key))
            entry = Entry(name, obj, tuple(aliases), shown, dict(meta))
            for key in (name, *aliases):
                self._objs[key] = obj
                self._entries[key] = entry
            if self._on_register is not None:
                self._on_register(name, obj)
            return obj

        return deco

    def remove(self, name: str) -> None:
        """Drop ``name`` and its aliases (a test's temporary entry)."""
        entry = self._entries.get(name)
        if entry is None:
            return
        for key in (entry.name, *entry.aliases):
            self._objs.pop(key, None)
            self._entries.pop(key, None)

    # -- lookup ----------------------------------------------------------------------------

    def lookup(self, name: str) -> T:
        """The object registered as ``name``.

        Raises
        ------
        ValueError
            Unknown name (one line listing the registered ones).
        """
        try:
            return self._objs[name]
        except (KeyError, TypeError):
            raise ValueError(
                self._unknown.format(kind=self.kind, name=name, names=self.available())
            ) from None

    def entry(self, name: str) -> Entry[T]:
        """The :class:`Entry` of ``name`` (raises as :meth:`lookup`)."""
        self.lookup(name)
        return self._entries[name]

    def available(self) -> list[str]:
        """Sorted registered names (aliases included)."""
        return sorted(self._objs)

    def names(self) -> list[str]:
        """Primary names in registration order (no aliases)."""
        return list(dict.fromkeys(e.name for e in self._entries.values()))

    def options(self, name: str) -> dict[str, inspect.Parameter]:
        """The options schema of ``name``: parameter name -> :class:`inspect.Parameter`
        (its default and annotation), from the callable's signature."""
        return self._options(self.lookup(name))

    def presentation(self, name: str) -> Presentation:
        """How figures show ``name``; an unknown or undecorated name is its own label with
        the default marker."""
        entry = self._entries.get(name)
        if entry is None or entry.presentation is None:
            return Presentation(name)
        return entry.presentation

    def meta(self, name: str) -> Mapping[str, Any]:
        """The kind-specific metadata of ``name`` (e.g. a figure's ``applies``)."""
        return self.entry(name).meta
