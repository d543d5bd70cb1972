"""User plugins: a config's ``plugins = [...]`` loads the user's own selectors, solvers and
measurement models before the config is validated, in the client and in every worker.

An entry is a Python file (``"my_rules.py"``, relative to the config file) or an importable
module (``"package.module"``). A file is loaded under a stable module name derived from its
content hash (``hexloc_plugin_<stem>_<sha256[:12]>``), so loading it twice in a process is a
no-op and two different versions never share a name; a module is imported with
:func:`importlib.import_module`. What a plugin registers (with
:func:`hexloc.selection.register`, :func:`hexloc.solvers.register`,
:func:`hexloc.measurement.register`) a config can then name.

The resolved config records every plugin with its path and the SHA-256 of its content, so
that a run's config hash changes when a plugin does (``--resume`` refuses a changed plugin).
A file plugin also carries its text: a worker that cannot read the file (a Dask cluster
without a shared file system) loads the recorded text instead, and one whose file has
changed since the run was planned does too, so every worker runs the code the client
validated.

See ``docs/plugins.md`` for a tutorial.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.abc
import importlib.util
import re
import sys
import threading
import types
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from hexloc._validate import limits  # a plugin's parameter ranges: Annotated[float, limits()]

__all__ = [
    "MAX_PLUGIN_BYTES",
    "PluginError",
    "PluginSpec",
    "ensure_loaded",
    "limits",
    "load",
    "loaded",
    "module_name",
    "resolve",
]

#: Largest plugin file accepted (its text travels with every task). [bytes]
MAX_PLUGIN_BYTES = 1_000_000

_MODULE_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$")


class PluginError(ValueError):
    """A plugin that cannot be found or loaded; the message is one line naming it."""


class PluginSpec(BaseModel):
    """One resolved plugin: a file (absolute path) or a module name, with its content hash.

    Attributes
    ----------
    file : str, optional
        Absolute path of a plugin file.
    module : str, optional
        Dotted name of an importable plugin module.
    sha256 : str, optional
        SHA-256 of the file's bytes (of the module's source file, where it has one).
    content : str, optional
        The file's text, shipped with every task; not part of the recorded config.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    file: str | None = None
    module: str | None = None
    sha256: str | None = None
    content: str | None = Field(default=None, exclude=True, repr=False)

    @property
    def label(self) -> str:
        """How error messages name the plugin."""
        return self.file if self.file is not None else str(self.module)


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def module_name(spec: PluginSpec) -> str:
    """The ``sys.modules`` name a plugin is loaded under."""
    if spec.module is not None:
        return spec.module
    stem = re.sub(r"\W", "_", Path(str(spec.file)).stem) or "plugin"
    return f"hexloc_plugin_{stem}_{str(spec.sha256)[:12]}"


def _read_file(path: Path, label: str) -> bytes:
    if path.is_dir():
        raise PluginError(f"plugin {label}: is a directory, not a Python file ({path})")
    if path.exists() and not path.is_file():
        raise PluginError(f"plugin {label}: not a regular file ({path})")
    if not path.is_file():
        raise PluginError(f"plugin {label}: no such file ({path})")
    try:
        data = path.read_bytes()
    except OSError as err:
        raise PluginError(f"plugin {label}: cannot read it ({err.strerror or err})") from None
    if len(data) > MAX_PLUGIN_BYTES:
        raise PluginError(f"plugin {label}: {len(data)} bytes exceeds {MAX_PLUGIN_BYTES}")
    return data


def _module_source_hash(name: str) -> str | None:
    try:
        found = importlib.util.find_spec(name)
    except (ImportError, ValueError) as err:
        raise PluginError(f"plugin {name}: cannot find module ({err})") from None
    if found is None:
        raise PluginError(f"plugin {name}: no module of that name is importable")
    origin = found.origin
    if origin and origin not in ("built-in", "frozen") and Path(origin).is_file():
        return _sha256(Path(origin).read_bytes())
    return None


def resolve(entries: Any, base: str | Path | None = None) -> tuple[PluginSpec, ...]:
    """Turn a config's ``plugins`` entries into :class:`PluginSpec` records.

    Parameters
    ----------
    entries : list of str or mapping
        ``"file.py"`` (a path: it ends in ``.py`` or holds a path separator),
        ``"package.module"``, or a recorded ``{ file = ..., sha256 = ... }`` /
        ``{ module = ... }`` table (as a resolved config writes them).
    base : path, optional
        Folder relative file paths are taken from (the config file's); default the
        current directory.

    Returns
    -------
    tuple of PluginSpec

    Raises
    ------
    PluginError
        A malformed entry, a missing or unreadable file, a recorded hash that no longer
        matches the file, an unknown module, or the same plugin listed twice.
    """
    if entries is None:
        return ()
    if isinstance(entries, str | Mapping) or not isinstance(entries, Sequence):
        raise PluginError(f"plugins must be a list of file or module names (got {entries!r})")
    root = Path(base) if base is not None else Path.cwd()
    out: list[PluginSpec] = []
    for entry in entries:
        recorded: str | None = None
        if isinstance(entry, Mapping):
            keys = set(entry)
            if not keys <= {"file", "module", "sha256"} or len(keys & {"file", "module"}) != 1:
                raise PluginError(
                    f"plugins: a table entry takes file or module and optionally sha256 "
                    f"(got {dict(entry)!r})"
                )
            recorded = entry.get("sha256")
            if recorded is not None and not isinstance(recorded, str):
                raise PluginError(f"plugins: sha256 must be a string (got {recorded!r})")
            if "file" in entry:
                value, is_file = entry["file"], True
            else:
                value, is_file = entry["module"], False
        elif isinstance(entry, str):
            value = entry
            is_file = value.endswith(".py") or "/" in value or "\\" in value
        else:
            raise PluginError(f"plugins: an entry must be a string (got {entry!r})")
        if not isinstance(value, str) or not value.strip():
            raise PluginError(f"plugins: an entry must be a non-empty string (got {value!r})")
        if is_file:
            path = Path(value)
            path = (path if path.is_absolute() else root / path).resolve()
            data = _read_file(path, value)
            digest = _sha256(data)
            if recorded is not None and recorded != digest:
                raise PluginError(
                    f"plugin {value}: its content changed since it was recorded "
                    f"(sha256 {digest[:12]} != {recorded[:12]})"
                )
            try:
                text = data.decode("utf-8")
            except UnicodeDecodeError:
                raise PluginError(f"plugin {value}: not UTF-8 text") from None
            spec = PluginSpec(file=str(path), sha256=digest, content=text)
        else:
            if not _MODULE_RE.match(value):
                raise PluginError(f"plugin {value!r}: not a file (.py) or a dotted module name")
            spec = PluginSpec(module=value, sha256=_module_source_hash(value))
        if any(s.label == spec.label for s in out):
            raise PluginError(f"plugin {spec.label} is listed twice")
        out.append(spec)
    return tuple(out)


class _TextLoader(importlib.abc.SourceLoader):
    """Loads a plugin from its recorded text (the file is not on this machine)."""

    def __init__(self, path: str, text: str) -> None:
        self._path, self._data = path, text.encode("utf-8")

    def get_filename(self, fullname: str) -> str:
        return self._path

    def get_data(self, path: str) -> bytes:
        return self._data

    def path_stats(self, path: str) -> dict[str, Any]:
        raise OSError  # no bytecode caching for recorded text


_LOCK = threading.RLock()
_LOADED: dict[tuple[str | None, str | None, str | None], types.ModuleType] = {}


def _describe(err: BaseException) -> str:
    if isinstance(err, SyntaxError):
        where = f" (line {err.lineno})" if err.lineno else ""
        return f"SyntaxError: {err.msg}{where}"
    text = " ".join(str(err).split())
    return f"{type(err).__name__}: {text}" if text else type(err).__name__


def load(spec: PluginSpec) -> types.ModuleType:
    """Load one plugin (once per process) and return its module.

    A file whose content still has the recorded hash is loaded from the file; otherwise
    (missing on this machine, or changed) from the recorded text.

    Raises
    ------
    PluginError
        One line naming the plugin: missing, a syntax error, or any exception its code
        raised on import (e.g. registering a name that another plugin holds).
    """
    key = (spec.file, spec.module, spec.sha256)
    with _LOCK:
        if key in _LOADED:
            return _LOADED[key]
        if spec.module is not None:
            try:
                mod = importlib.import_module(spec.module)
            except SystemExit as err:
                raise PluginError(
                    f"plugin {spec.module}: called sys.exit({err.code!r}) while being imported"
                ) from None
            except Exception as err:
                raise PluginError(f"plugin {spec.module}: {_describe(err)}") from None
            _LOADED[key] = mod
            return mod
        name = module_name(spec)
        if name in sys.modules:
            _LOADED[key] = sys.modules[name]
            return sys.modules[name]
        path = Path(str(spec.file))
        try:
            same = path.is_file() and _sha256(path.read_bytes()) == spec.sha256
        except OSError:
            same = False
        if same:
            found = importlib.util.spec_from_file_location(name, path)
        elif spec.content is not None:
            found = importlib.util.spec_from_loader(
                name, _TextLoader(str(path), spec.content), origin=str(path)
            )
        else:
            raise PluginError(f"plugin {spec.file}: no such file and no recorded content")
        if found is None or found.loader is None:
            raise PluginError(f"plugin {spec.file}: cannot be loaded as a Python module")
        mod = importlib.util.module_from_spec(found)
        sys.modules[name] = mod
        try:
            found.loader.exec_module(mod)
        except SystemExit as err:  # would end the run "successfully", having done nothing
            sys.modules.pop(name, None)
            raise PluginError(
                f"plugin {spec.file}: called sys.exit({err.code!r}) while being imported"
            ) from None
        except Exception as err:
            sys.modules.pop(name, None)
            raise PluginError(f"plugin {spec.file}: {_describe(err)}") from None
        _LOADED[key] = mod
        return mod


def plugin_of(obj: Any) -> str | None:
    """The plugin (its file, or its module name) that defined ``obj`` (a class or a
    function), or None when hexloc or another library did."""
    mod = getattr(obj, "__module__", None)
    if mod is None:
        return None
    with _LOCK:
        for (file, module, _), m in _LOADED.items():
            if m.__name__ == mod:
                return str(file) if file is not None else str(module)
    return None


def call_failed(obj: Any, what: str, call: str, problem: str | BaseException) -> PluginError:
    """The one-line error of a plugin's ``call`` that raised or returned the wrong thing:
    ``plugin FILE: selector 'x': _select(inputs) returned ...``."""
    text = _describe(problem) if isinstance(problem, BaseException) else problem
    return PluginError(f"plugin {plugin_of(obj)}: {what}: {call} {text}")


def ensure_loaded(specs: Iterable[PluginSpec] | None) -> None:
    """Load every plugin of ``specs`` not yet loaded in this process (cheap when all are).

    Called by the client when it reads a config and by every worker before it simulates a
    chunk, so that forked, fork-server and Dask workers alike know the plugins' names.
    """
    for spec in specs or ():
        load(spec)


def loaded() -> list[str]:
    """Module names of the plugins loaded in this process."""
    with _LOCK:
        return sorted(m.__name__ for m in _LOADED.values())
