"""The one mechanism by which a hexloc package loads its submodules lazily.

A package that should import fast (``hexloc`` itself: ``hexloc --version`` loads no
numerical library; ``hexloc.render``: the engine process never loads matplotlib) lists
the submodules it offers as attributes and installs the module ``__getattr__`` and
``__dir__`` this module makes::

    SUBMODULES = ("figures_run", "markdown")
    __getattr__, __dir__ = _lazy.submodules(__name__, SUBMODULES, globals())

``package.figures_run`` then imports ``package.figures_run`` on first use (PEP 562). Type
checkers see the names through an ``if TYPE_CHECKING:`` import beside it.

A package whose modules register themselves finds them by name with :func:`discover` (a
listing of its folder, nothing imported): :mod:`hexloc.render` loads its ``figures_*``
modules (run figures) and ``markdown_*`` modules (report sections) when it draws or writes
(:func:`load`); :mod:`hexloc.solvers`, :mod:`hexloc.selection` and :mod:`hexloc.flight`
import every public module of theirs on import (:func:`register_all`), after the ones they
import by name. Adding a solver, selector, tracker or figure is adding its file. No other
module of hexloc imports one of hexloc's own modules by a name in a string (plugins,
which are the user's modules, aside: :mod:`hexloc.plugins`); the import-graph test checks
it.
"""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Callable, Iterable
from typing import Any

__all__ = ["discover", "load", "register_all", "submodules"]


def discover(path: Iterable[str], prefixes: tuple[str, ...] | None = None) -> tuple[str, ...]:
    """Names of the modules in a package's folder (its ``__path__``), sorted: those that
    start with one of ``prefixes``, or without them every public one (no leading
    underscore); nothing is imported."""
    names = (m.name for m in pkgutil.iter_modules(list(path)))
    if prefixes is None:
        return tuple(sorted(n for n in names if not n.startswith("_")))
    return tuple(sorted(n for n in names if n.startswith(prefixes)))


def register_all(package: str, path: Iterable[str]) -> None:
    """Import every public module of ``package`` not imported yet (last, in name order):
    the modules of a registering package (solvers, selectors, trackers) register their
    entries on import, so a new one is its file alone."""
    load(package, discover(path))


def load(package: str, names: Iterable[str]) -> None:
    """Import ``package.name`` for each of ``names`` (modules that register themselves)."""
    for name in names:
        importlib.import_module(f"{package}.{name}")


def submodules(
    package: str,
    names: Iterable[str],
    namespace: dict[str, Any],
    computed: dict[str, Callable[[], Any]] | None = None,
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """Module ``__getattr__`` and ``__dir__`` of ``package`` offering ``names`` lazily,
    and the attributes of ``computed`` (name -> function), each computed on first use and
    then kept in ``namespace`` (``hexloc.__version__``: the package metadata costs more to
    load than the rest of ``import hexloc``)."""
    offered = frozenset(names)
    later = dict(computed or {})

    def __getattr__(name: str) -> Any:
        if name in offered:
            return importlib.import_module(f"{package}.{name}")
        if name in later:
            value = namespace[name] = later[name]()
            return value
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__() -> list[str]:
        return sorted({*namespace, *offered, *later})

    return __getattr__, __dir__
