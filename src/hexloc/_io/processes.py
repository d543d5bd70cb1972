"""How worker processes live and die: with their parent, deaf to the run's interrupts.

Shared by the local pool (:mod:`hexloc.experiment.executors`), the local Dask cluster's
worker class (:mod:`hexloc.experiment._dask`) and the figure workers
(:mod:`hexloc.render._pool`); :class:`WorkerPool` is how the two pools end as context
managers.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import sys
import threading
import time
from typing import Self

__all__ = ["WATCHDOG_INTERVAL", "WorkerPool", "die_with_parent", "ignore_interrupts"]

#: Seconds between two checks of a worker's watchdog that its parent is still alive.
WATCHDOG_INTERVAL = 0.2
_PR_SET_PDEATHSIG = 1


class WorkerPool:
    """A pool's life as a context manager: on an exception its workers are killed
    (:meth:`terminate`), else stopped in order (:meth:`close`)."""

    def close(self) -> None:
        pass

    def terminate(self) -> None:
        """Stop at once (interrupt, error): running work is abandoned, not awaited."""
        self.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if exc_type is not None:
            self.terminate()
        else:
            self.close()


def die_with_parent(parent_pid: int) -> None:
    """Make this process exit when ``parent_pid`` (its parent) dies.

    Linux: the kernel sends SIGKILL when the parent exits (``PR_SET_PDEATHSIG``);
    everywhere: a daemon thread checks every :data:`WATCHDOG_INTERVAL` s that the parent
    pid has not changed (re-parenting means the parent died)."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    if os.getppid() != parent_pid:  # died before the request took effect
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(WATCHDOG_INTERVAL)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watch, name="hexloc-watchdog", daemon=True).start()


def ignore_interrupts() -> None:
    """Leave SIGINT and SIGTERM to the parent (which stops the workers)."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
