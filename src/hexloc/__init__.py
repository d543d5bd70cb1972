"""hexloc: TDoA-based UAV self-localization from ground nodes on a hexagonal grid.

The subpackages load on first use (``import hexloc; hexloc.selection.rssi_optimum_finder``
works without importing them one by one, and ``import hexloc`` stays cheap):

``channel``, ``deployment``, ``link``, ``selection``, ``measurement``, ``solvers``,
``bounds``
    The physical and algorithmic stages, pure batched functions.
``config``
    Run configs: TOML validated into typed models.
``experiment``
    The scenario pipeline, executors and the results store.
``plugins``
    Loading a user's own selectors, solvers and measurement models.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from hexloc import _lazy


def _installed_version() -> str:
    # importlib.metadata costs more than the rest of ``import hexloc``: only on first use.
    from importlib import metadata as _metadata

    try:
        return _metadata.version("hexloc")
    except _metadata.PackageNotFoundError:  # a source tree on sys.path, not installed
        try:
            from hexloc._version import __version__ as v  # written by setuptools-scm
        except ImportError:
            return "0+unknown"
        return v


#: The installed version, from git via setuptools-scm (PEP 440, e.g. ``0.2.0`` on a tag,
#: ``0.2.1.dev3+g1234abc`` three commits after it, ``.dYYYYMMDD`` with uncommitted edits);
#: looked up on first use of ``hexloc.__version__`` (see ``__getattr__`` below).
__version__: str


def version_info() -> dict[str, str | bool | None]:
    """Version and source commit of the running hexloc, for run manifests.

    The commit is read from git when the package is imported from a git checkout of hexloc
    (an editable install: the commit is the one checked out *now*), else from the version
    file written at build time; it is ``None`` when neither is available.

    Returns
    -------
    dict
        ``{"version": str, "commit": str | None, "dirty": bool | None}``; ``dirty`` is
        ``True`` when the checkout has uncommitted changes to tracked files (``None`` when
        unknown).
    """
    commit, dirty = _git_commit()
    if commit is None:
        try:
            from hexloc._version import __commit_id__ as cid
        except ImportError:
            cid = None
        if cid:
            commit = cid[1:] if cid.startswith("g") else cid
    return {"version": __getattr__("__version__"), "commit": commit, "dirty": dirty}


def version_text() -> str:
    """What ``hexloc --version`` prints: ``hexloc VERSION (commit ABCDEF123456[, modified])``."""
    info = version_info()
    extra = ""
    if info["commit"]:
        extra = f" (commit {str(info['commit'])[:12]}{', modified' if info['dirty'] else ''})"
    return f"hexloc {info['version']}{extra}"


def _git_commit() -> tuple[str | None, bool | None]:
    """``(HEAD commit, dirty)`` if this package lives in a git checkout of hexloc."""
    import shutil
    import subprocess
    from pathlib import Path

    pkg = Path(__file__).resolve().parent
    git = shutil.which("git")
    if git is None:
        return None, None

    def call(*args: str) -> str | None:
        try:
            res = subprocess.run(
                [git, "-C", str(pkg), *args],
                capture_output=True,
                text=True,
                timeout=10,
                check=False,
            )
        except (OSError, subprocess.SubprocessError):
            return None
        return res.stdout.strip() if res.returncode == 0 else None

    # One call for both (each git call is a process start): the checkout's top folder,
    # then the commit.
    found = (call("rev-parse", "--show-toplevel", "HEAD") or "").splitlines()
    if len(found) != 2:
        return None, None
    top, commit = found
    # Only trust git when this package is the checkout's own src/hexloc (not a copy
    # installed into some other repository's virtual environment).
    if Path(top).resolve() / "src" / "hexloc" != pkg:
        return None, None
    status = call("status", "--porcelain", "--untracked-files=no")
    return commit, (None if status is None else bool(status))


__all__ = [
    "SUBMODULES",
    "__version__",
    "bounds",
    "channel",
    "config",
    "constants",
    "deployment",
    "experiment",
    "link",
    "measurement",
    "plugins",
    "selection",
    "solvers",
    "version_info",
    "version_text",
]

#: The subpackages ``hexloc.<name>`` gives on first use: the public names but these four.
SUBMODULES = tuple(
    n for n in __all__ if n not in ("SUBMODULES", "__version__", "version_info", "version_text")
)

if TYPE_CHECKING:
    from hexloc import (
        bounds,
        channel,
        config,
        constants,
        deployment,
        experiment,
        link,
        measurement,
        plugins,
        selection,
        solvers,
    )


__getattr__, __dir__ = _lazy.submodules(
    __name__, SUBMODULES, globals(), {"__version__": _installed_version}
)
