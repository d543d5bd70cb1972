"""Compiling the numba kernels once per environment, in parallel when the cache is cold.

Every kernel is compiled with ``cache=True``: the first run in an environment compiles it
(seconds per kernel) and writes numba's cache next to the module (or under
``NUMBA_CACHE_DIR``); later runs load it in a fraction of a second. Where numba finds no
writable place for its cache (a read-only installation, ``NUMBA_CACHE_DIR`` and the home
directory not writable), :func:`njit` compiles without it, with one
:class:`KernelCacheWarning` per process: everything runs, each process compiling what it
uses. The engine warms the kernels a run needs up in its own process before it starts
workers, so forked workers inherit them. :func:`warm_up_all` does that; when several
kernels are not in the cache yet and the machine has more than one core, it compiles all
but one of them in forked child processes at the same time (each writes the cache),
compiles the last one itself, and then loads the others from the cache (without a cache,
all in its own process). Kernels whose cache exists are loaded directly.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import os
import signal
import sys
import threading
import time
import warnings
from collections.abc import Callable, Sequence

__all__ = [
    "KernelCacheWarning",
    "caching",
    "drop_stale_caches",
    "is_cached",
    "njit",
    "sources_digest",
    "warm_up_all",
]

#: Every module of compiled kernels, relative to the package (see :func:`drop_stale_caches`).
KERNEL_SOURCES = (
    "_bounds_jit.py",
    "solvers/_kernels.py",
    "solvers/_gd_jit.py",
    "solvers/_gn_jit.py",
    "solvers/_robust_jit.py",
    "solvers/_triangular.py",
    "solvers/_pairs_jit.py",
    "flight/_ekf_jit.py",
    "flight/_clock_ekf_jit.py",
    "flight/_stream_jit.py",
)


class KernelCacheWarning(UserWarning):
    """numba's on-disk cache cannot be written: kernels compile in every process."""


#: Set when a kernel had to be compiled without the on-disk cache (see :func:`njit`).
_UNCACHED: list[str] = []


def caching() -> bool:
    """False once a kernel of this process had to be compiled without numba's cache."""
    return not _UNCACHED


def njit(*args: object, helper: bool = False, **options: object) -> Callable:
    """``numba.njit`` that falls back to no on-disk cache when none can be written.

    With ``cache=True`` numba looks for a writable cache directory when the function is
    decorated (``NUMBA_CACHE_DIR``, the package's ``__pycache__``, the user's cache
    directory) and raises if there is none. Then this compiles the function without the
    cache and warns once per process (:class:`KernelCacheWarning`): a read-only
    installation still runs, paying the compile time in every process.

    No kernel is passed as a first-class function, so none gets numba's C-callable
    wrapper; a ``helper`` (called from other kernels only, never from Python) gets no
    Python wrapper either. Both wrappers are compiled with every function otherwise:
    leaving them out took about 0.4 s off a solver's first compile (of about 3.5 s).
    """
    import numba

    options.setdefault("no_cfunc_wrapper", True)
    if helper:
        options["no_cpython_wrapper"] = True

    def decorate(func: Callable) -> Callable:
        if not options.get("cache"):
            return numba.njit(**options)(func)
        try:
            return numba.njit(**options)(func)
        except RuntimeError as err:
            if "no locator available" not in str(err):
                raise
        if not _UNCACHED:
            where = os.environ.get("NUMBA_CACHE_DIR") or "unset"
            warnings.warn(
                "numba cannot write its cache (NUMBA_CACHE_DIR="
                f"{where}, the package directory and the user cache are not writable): "
                "compiled kernels are compiled again in every process",
                KernelCacheWarning,
                stacklevel=3,
            )
        _UNCACHED.append(getattr(func, "__qualname__", "?"))
        return numba.njit(**{**options, "cache": False})(func)

    if len(args) == 1 and callable(args[0]):
        return decorate(args[0])
    if args:
        raise TypeError("njit takes keyword options only (no explicit signatures)")
    return decorate


def is_cached(dispatcher: object) -> bool:
    """Whether a numba dispatcher's on-disk cache index exists (False if unknown)."""
    try:
        return os.path.exists(dispatcher._cache._cache_file._index_path)  # type: ignore[attr-defined]
    except (AttributeError, OSError):
        return False


#: Longest wait for a compiling child before it is killed (the parent then compiles). [s]
CHILD_TIMEOUT = 600.0


@functools.cache
def sources_digest() -> str:
    """SHA-256 of the source of every kernel module (:data:`KERNEL_SOURCES`)."""
    root = os.path.dirname(os.path.abspath(__file__))
    h = hashlib.sha256()
    for rel in KERNEL_SOURCES:
        h.update(rel.encode())
        with contextlib.suppress(OSError), open(os.path.join(root, rel), "rb") as f:
            h.update(f.read())
    return h.hexdigest()


def drop_stale_caches(namespace: dict) -> None:
    """Forget the on-disk cache of the kernels in ``namespace`` (a module's globals) when
    any kernel module changed since it was written.

    numba checks a cached kernel only against the file that defines it, so a kernel whose
    helpers (in another module) changed would load its old machine code. Next to each
    kernel's cache index this writes the digest of all kernel sources
    (:func:`sources_digest`); an index without the current digest is removed, and the
    kernel compiles again at its first call. Call it at the end of a kernel module."""
    digest = sources_digest()
    for obj in list(namespace.values()):
        try:
            index = obj._cache._cache_file._index_path
        except AttributeError:
            continue
        marker = index + ".sources"
        with contextlib.suppress(OSError):
            with open(marker, encoding="ascii") as f:
                if f.read() == digest:
                    continue
        with contextlib.suppress(OSError):
            os.remove(index)
        with contextlib.suppress(OSError):
            os.makedirs(os.path.dirname(marker), exist_ok=True)
            tmp = f"{marker}.{os.getpid()}.tmp"
            with open(tmp, "w", encoding="ascii") as f:
                f.write(digest)
            os.replace(tmp, marker)


def _fork_ok() -> bool:
    """Fork only a single-threaded process on Linux with more than one core (a thread
    holding a lock at the fork would leave it held in the child)."""
    return (
        hasattr(os, "fork")
        and sys.platform.startswith("linux")
        and (os.cpu_count() or 1) > 1
        and threading.active_count() == 1
        and os.environ.get("HEXLOC_SERIAL_COMPILE") is None
        and caching()  # a child's compiled kernels reach the parent only through the cache
    )


def _wait(pid: int, deadline: float) -> None:
    while True:
        try:
            done, _ = os.waitpid(pid, os.WNOHANG)
        except ChildProcessError:
            return
        if done:
            return
        if time.monotonic() > deadline:
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)
            with contextlib.suppress(ChildProcessError):
                os.waitpid(pid, 0)
            return
        time.sleep(0.02)


def warm_up_all(jobs: Sequence[tuple[Callable[[], object], Sequence[object]]]) -> None:
    """Run warm-up callables, compiling cold ones in parallel.

    A cold job whose kernels an earlier cold job compiles too (``huber``, ``tukey`` and
    ``fde`` share one kernel) is not compiled beside it: it runs after, on the cache.

    Parameters
    ----------
    jobs : sequence of (callable, dispatchers)
        Each callable compiles (or loads) the kernels ``dispatchers`` by calling them.
    """
    cold: list[Callable[[], object]] = []
    warm: list[Callable[[], object]] = []
    covered: set[int] = set()
    for fn, disps in jobs:
        ids = {id(d) for d in disps}
        if all(is_cached(d) for d in disps) or (ids and ids <= covered):
            warm.append(fn)
        else:
            cold.append(fn)
            covered |= ids
    children: list[int] = []
    if len(cold) > 1 and _fork_ok():
        for fn in cold[1:]:
            try:
                pid = os.fork()
            except OSError:
                break
            if pid == 0:  # the child: compile, write the cache, leave without cleanup
                code = 1
                with contextlib.suppress(BaseException):
                    with open(os.devnull, "w") as null:
                        os.dup2(null.fileno(), 1)
                        os.dup2(null.fileno(), 2)
                    fn()
                    code = 0
                os._exit(code)
            children.append(pid)
    try:
        for fn in cold[:1]:
            fn()
    except BaseException:  # interrupted or failed: the children's work is not wanted
        for pid in children:
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)
        raise
    finally:
        deadline = time.monotonic() + CHILD_TIMEOUT
        for pid in children:
            _wait(pid, deadline)
    # What the children compiled is now in the cache (or, if a child failed, compiled here).
    for fn in cold[1:] + warm:
        fn()
