"""Executors: where chunks run. Results come back to the caller, which alone writes them.

``local``
    Processes on this machine (``workers`` of them, all cores by default); with one worker
    the chunks run in the calling process.
``dask``
    A dask.distributed cluster: ``scheduler`` joins an existing one; otherwise a
    LocalCluster bound to 127.0.0.1 with ``workers`` single-threaded worker processes is
    started for the run and stopped at its end.

Workers compute and return a chunk's rows; they never touch the run directory. A worker
lost mid-run therefore loses nothing that was written, and since the scheduler hands each
chunk's result back once and the caller writes it under the chunk's key, a recomputed
chunk is never written twice.
"""

from __future__ import annotations

import logging
import os
import sys
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from multiprocessing import get_context
from typing import Any

__all__ = ["DaskExecutor", "Executor", "LocalExecutor", "make_executor"]


def _init_worker() -> None:
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)


class Executor:
    """Runs a function over tasks and yields results as they finish (any order)."""

    name = "base"
    n_workers = 1

    def map_unordered(self, fn: Callable[[Any], Any], tasks: Iterable[Any]) -> Iterator[Any]:
        raise NotImplementedError

    def close(self) -> None:
        pass

    def terminate(self) -> None:
        """Stop at once (interrupt, error): running chunks are abandoned, not awaited."""
        self.close()

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if exc_type is not None:
            self.terminate()
        else:
            self.close()


class LocalExecutor(Executor):
    """Worker processes on this machine (in-process when ``workers == 1``)."""

    name = "local"

    def __init__(self, workers: int | None = None) -> None:
        n = workers if workers is not None else (os.cpu_count() or 1)
        if n < 1:
            raise ValueError(f"--workers must be >= 1 (got {n})")
        self.n_workers = n
        self._pool: ProcessPoolExecutor | None = None

    def map_unordered(self, fn, tasks):
        tasks = list(tasks)
        if self.n_workers == 1 or len(tasks) <= 1:
            for t in tasks:
                yield fn(t)
            return
        if self._pool is None:
            # Workers forked from this process start at once with the pipeline imported;
            # they limit their BLAS threads and use nothing of the caller but the task.
            # Where fork is unavailable or discouraged (Python >= 3.12 warns when the
            # caller has threads), a fork server that has imported the pipeline once
            # does the same, after a one-off start-up.
            if sys.platform.startswith("linux") and sys.version_info < (3, 12):
                ctx = get_context("fork")
            else:
                ctx = get_context("forkserver")
                ctx.set_forkserver_preload(["hexloc.experiment.runner"])
            self._pool = ProcessPoolExecutor(
                max_workers=self.n_workers, mp_context=ctx, initializer=_init_worker
            )
        # Keep a bounded number of chunks in flight so results stream to disk.
        it = iter(tasks)
        pending = set()
        limit = 2 * self.n_workers
        try:
            for t in it:
                pending.add(self._pool.submit(fn, t))
                if len(pending) >= limit:
                    done, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for f in done:
                        yield f.result()
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for f in done:
                    yield f.result()
        finally:
            for f in pending:
                f.cancel()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def terminate(self) -> None:
        if self._pool is not None:
            for proc in list(getattr(self._pool, "_processes", {}).values()):
                proc.terminate()
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None


class DaskExecutor(Executor):
    """A dask.distributed cluster, joined or started for the run."""

    name = "dask"

    def __init__(self, scheduler: str | None = None, workers: int | None = None) -> None:
        from distributed import Client, LocalCluster

        self._cluster = None
        if scheduler:
            try:
                self._client = Client(scheduler, timeout="15s")
            except (OSError, TimeoutError) as err:
                raise ValueError(f"--scheduler {scheduler}: cannot connect ({err})") from None
        else:
            n = workers if workers is not None else (os.cpu_count() or 1)
            if n < 1:
                raise ValueError(f"--workers must be >= 1 (got {n})")
            self._cluster = LocalCluster(
                n_workers=n,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=None,
                silence_logs=logging.ERROR,
            )
            self._client = Client(self._cluster)
        self.n_workers = len(self._client.scheduler_info().get("workers", {})) or (workers or 1)

    def map_unordered(self, fn, tasks):
        import uuid

        from distributed import as_completed

        tasks = list(tasks)
        tag = uuid.uuid4().hex[:8]
        futures = [
            self._client.submit(fn, t, key=f"hexloc-{t.key}-{tag}", pure=False) for t in tasks
        ]
        try:
            for fut in as_completed(futures):
                yield fut.result()
        finally:
            for f in futures:
                f.cancel()

    def close(self) -> None:
        self._client.close()
        if self._cluster is not None:
            self._cluster.close()


def make_executor(
    kind: str = "local", *, workers: int | None = None, scheduler: str | None = None
) -> Executor:
    """An executor by name (``local`` or ``dask``)."""
    if kind == "local":
        if scheduler:
            raise ValueError("--scheduler needs --executor dask")
        return LocalExecutor(workers)
    if kind == "dask":
        return DaskExecutor(scheduler, workers)
    raise ValueError(f"--executor {kind!r} is not one of 'local', 'dask'")
