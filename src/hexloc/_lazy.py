"""The one mechanism by which a hexloc package loads its submodules lazily.

A package that should import fast (``hexloc`` itself: ``hexloc --version`` loads no
numerical library; ``hexloc.render``: the engine process never loads matplotlib) lists
the submodules it offers as attributes and installs the module ``__getattr__`` and
``__dir__`` this module makes::

    SUBMODULES = ("figures_run", "markdown")
    __getattr__, __dir__ = _lazy.submodules(__name__, SUBMODULES, globals())

``package.figures_run`` then imports ``package.figures_run`` on first use (PEP 562). Type
checkers see the names through an ``if TYPE_CHECKING:`` import beside it. No other
module of hexloc imports one of hexloc's own modules by a name in a string (plugins,
which are the user's modules, aside: :mod:`hexloc.plugins`); the import-graph test checks
it.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterable
from typing import Any

__all__ = ["submodules"]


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
