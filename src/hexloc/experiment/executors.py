"""Executors: where chunks run. Results come back to the caller, which alone writes them.

``local``
    Processes on this machine (``workers`` of them, all cores by default); with one worker
    the chunks run in the calling process.
``dask``
    A dask.distributed cluster. Without ``scheduler``, a local cluster bound to 127.0.0.1
    with ``workers`` single-threaded worker processes is started for the run and stopped at
    its end; it talks TLS (``tls://``) with temporary credentials made for the run
    (``distributed.security.Security.temporary()``), so no other local user can submit
    work to it, and it opens no HTTP port (no dashboard, no metrics endpoint). With
    ``scheduler``, an existing cluster is joined; for a ``tls://`` address the client's
    credentials come from ``security`` or, from the command line, from Dask's own settings,
    e.g. the environment variables ``DASK_DISTRIBUTED__COMM__TLS__CA_FILE``,
    ``DASK_DISTRIBUTED__COMM__TLS__CLIENT__CERT`` and ``DASK_DISTRIBUTED__COMM__TLS__CLIENT__KEY``
    (file paths of the CA certificate and of the client's certificate and key).

Workers compute a chunk and return its rows already encoded (Parquet bytes, see
:class:`hexloc.experiment.runner.TaskResult`); they never touch the run directory, so a
worker lost mid-run loses nothing that was written, and since the scheduler hands each
result back once and the caller writes it under the chunk's key, a recomputed chunk is
never written twice. Tasks carry only their chunk's description (about a kilobyte), and the
results are bytes: nothing a user wrote is ever unpickled.

Workers die with the process that started them: local pool workers ask the kernel to kill
them when their parent dies (Linux ``PR_SET_PDEATHSIG``) and also watch their parent pid;
they ignore SIGINT and SIGTERM, which the parent handles for the whole run (a Ctrl-C or a
SIGTERM to the process group ends the run with one line, not one traceback per worker).
A worker that dies under the local executor, or a Dask scheduler that goes away, ends the
run with one line (:class:`ExecutorError`); every chunk stored so far is kept.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import get_context
from typing import Any

from hexloc._io.processes import WorkerPool, die_with_parent, ignore_interrupts

__all__ = ["DaskExecutor", "Executor", "ExecutorError", "LocalExecutor", "make_executor"]


class ExecutorError(ValueError):
    """Workers or the cluster failed during a run (one line; stored chunks are kept)."""


def _init_worker(parent_pid: int) -> None:
    from threadpoolctl import threadpool_limits

    ignore_interrupts()
    die_with_parent(parent_pid)
    threadpool_limits(1)


class Executor(WorkerPool):
    """Runs a function over tasks and yields results as they finish (any order)."""

    name = "base"
    n_workers = 1

    def map_unordered(self, fn: Callable[[Any], Any], tasks: Iterable[Any]) -> Iterator[Any]:
        raise NotImplementedError


class LocalExecutor(Executor):
    """Worker processes on this machine (in-process when ``workers == 1``).

    With ``inline_small``, the runner computes a phase of little work (a fraction of a
    second, :data:`hexloc.experiment.runner.INLINE_COST`) and its summary in the calling
    process, without starting the workers (what ``hexloc run`` does)."""

    name = "local"

    def __init__(self, workers: int | None = None, *, inline_small: bool = False) -> None:
        cores = os.cpu_count() or 1
        n = workers if workers is not None else cores
        if n < 1:
            raise ValueError(f"--workers must be >= 1 (got {n})")
        #: What was asked for, when more than the cores (processes beyond them only
        #: compete for the same cores and each costs a start-up): the caller may say so.
        self.capped_from: int | None = n if n > cores else None
        self.n_workers = min(n, cores)
        self.inline_small = inline_small
        self._pool: ProcessPoolExecutor | None = None

    def _start(self, n_tasks: int | None = None) -> ProcessPoolExecutor:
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
            parent = os.getpid()
            if ctx.get_start_method() != "fork":
                parent = -1  # set in the worker: the fork server is its parent
            self._pool = ProcessPoolExecutor(  # no more processes than tasks to give them
                max_workers=max(1, min(self.n_workers, n_tasks or self.n_workers)),
                mp_context=ctx,
                initializer=_init_worker if parent > 0 else _init_forkserver_worker,
                initargs=(parent,) if parent > 0 else (),
            )
        return self._pool

    def map_unordered(self, fn, tasks):
        tasks = list(tasks)
        if self.n_workers == 1 or len(tasks) <= 1:
            for t in tasks:
                yield fn(t)
            return
        pool = self._start(len(tasks))
        # Keep a bounded number of tasks in flight so results stream to disk.
        it = iter(tasks)
        pending: set = set()
        limit = 2 * self.n_workers
        try:
            for t in it:
                pending.add(pool.submit(fn, t))
                if len(pending) >= limit:
                    done, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for f in done:
                        yield f.result()
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for f in done:
                    yield f.result()
        except BrokenProcessPool:
            raise ExecutorError(
                "a worker process died (killed, or out of memory); the chunks stored so far "
                "are kept, rerun with --resume"
            ) from None
        finally:
            for f in pending:
                f.cancel()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def terminate(self) -> None:
        if self._pool is not None:
            # Workers ignore SIGTERM (the parent handles it for the run): kill them.
            procs = list((getattr(self._pool, "_processes", None) or {}).values())
            for proc in procs:
                with contextlib.suppress(OSError, AttributeError):
                    proc.kill()
            for proc in procs:
                with contextlib.suppress(OSError, AttributeError, ValueError):
                    proc.join(5)
            # A worker killed while sending a result (a batch's Parquet bytes exceed a
            # pipe's buffer) leaves the pool's result reader waiting for the rest of the
            # message, and this process holds the pipe's other end: close it, so the reader
            # sees the end of the pipe and the pool's manager thread (which interpreter
            # exit joins) finishes.
            # Likewise the task queue's reading end: its feeder thread must not wait on a
            # pipe nobody reads.
            with contextlib.suppress(Exception):
                self._pool._result_queue._writer.close()
            with contextlib.suppress(Exception):
                self._pool._call_queue._reader.close()
            # taken before shutdown(), which forgets it even with wait=False: a manager
            # thread still closing its pipes at interpreter exit races the exit's own wake-up
            # of it (an "Exception ignored ... Bad file descriptor" traceback on stderr)
            manager = getattr(self._pool, "_executor_manager_thread", None)
            self._pool.shutdown(wait=False, cancel_futures=True)
            if manager is not None:
                manager.join(10)
            self._pool = None


def _init_forkserver_worker() -> None:
    _init_worker(os.getppid())


def _silence_distributed(level: int = logging.CRITICAL) -> None:
    """Dask's own log lines (reconnect attempts, workers stopping) are not for the user of
    a run: its outcome is reported in one line."""
    names = [n for n in logging.root.manager.loggerDict if n.split(".")[0] == "distributed"]
    for name in {"distributed", "tornado", "asyncio", *names}:
        logging.getLogger(name).setLevel(level)


class DaskExecutor(Executor):
    """A dask.distributed cluster, joined or started for the run.

    Parameters
    ----------
    scheduler : str, optional
        Address of a running scheduler (``tcp://`` or ``tls://``); default: start a
        local TLS cluster for the run.
    workers : int, optional
        Worker processes of the local cluster (default: all cores).
    security : distributed.Security, optional
        Credentials for ``scheduler``; default for a ``tls://`` address: Dask's
        settings (``distributed.comm.tls.*``, e.g. from the environment variables named
        in the module docstring).
    """

    name = "dask"

    def __init__(
        self,
        scheduler: str | None = None,
        workers: int | None = None,
        *,
        security: Any = None,
    ) -> None:
        try:
            from distributed import Client
        except ImportError as err:  # the optional extra is not installed
            raise ValueError(
                f"--executor dask needs Dask's distributed ({err.name or err}: not "
                "installed; pip install 'hexloc[dask]')"
            ) from None

        self._cluster = None
        self._address = scheduler
        _silence_distributed()
        if scheduler:
            if scheduler.startswith("tls://") and security is None:
                security = _security_from_config(scheduler)
            try:
                self._client = Client(scheduler, timeout="15s", security=security)
            except (OSError, TimeoutError, ValueError) as err:
                msg = " ".join(str(err).split()) or type(err).__name__
                raise ValueError(f"--scheduler {scheduler}: cannot connect ({msg})") from None
        else:
            n = workers if workers is not None else (os.cpu_count() or 1)
            if n < 1:
                raise ValueError(f"--workers must be >= 1 (got {n})")
            try:
                self._cluster, security = _local_cluster(n)
            except (RuntimeError, OSError, TimeoutError) as err:
                msg = " ".join(str(err).split()) or type(err).__name__
                raise ExecutorError(f"cannot start the local Dask cluster ({msg})") from None
            self._address = self._cluster.scheduler_address
            self._client = Client(self._cluster, security=security)
        self.security = security
        self.n_workers = len(self._client.scheduler_info().get("workers", {})) or (workers or 1)

    def map_unordered(self, fn, tasks):
        import uuid
        from concurrent.futures import CancelledError

        from distributed import as_completed

        tag = uuid.uuid4().hex[:8]
        it = iter(tasks)
        futures: set = set()
        done = as_completed()
        # A bounded number in flight: the scheduler holds only what the workers can start
        # soon (tasks of a big run would otherwise all sit in the scheduler's memory).
        limit = 4 * max(1, self.n_workers) + 4

        count = itertools.count()

        def submit(t: Any) -> None:
            key = f"hexloc-{_task_key(t)}-{tag}-{next(count)}"
            f = self._client.submit(fn, t, key=key, pure=False)
            futures.add(f)
            done.add(f)

        try:
            for t in itertools.islice(it, limit):
                submit(t)
            for fut in done:
                futures.discard(fut)
                res = fut.result()
                nxt = next(it, None)
                if nxt is not None:
                    submit(nxt)
                yield res
        except (CancelledError, OSError, TimeoutError) as err:
            # Only this loop cancels its futures (below, once it is left), so a cancelled
            # future means the cluster dropped it: the scheduler connection was lost.
            if not isinstance(err, CancelledError) and not _comm_error(err):
                raise
            raise ExecutorError(
                f"the Dask scheduler {self._address} went away ({type(err).__name__}); the "
                "chunks stored so far are kept, rerun with --resume"
            ) from None
        finally:
            if futures:
                with contextlib.suppress(Exception):
                    self._client.cancel(list(futures))

    def close(self) -> None:
        _silence_distributed()
        with contextlib.suppress(Exception):
            self._client.close(timeout=10)
        if self._cluster is not None:
            with contextlib.suppress(Exception):
                self._cluster.close(timeout=10)

    def terminate(self) -> None:
        self.close()


def _comm_error(err: BaseException) -> bool:
    from distributed.comm.core import CommClosedError

    return isinstance(err, CommClosedError | OSError | TimeoutError)


def _task_key(task: Any) -> str:
    if isinstance(task, tuple | list) and task:
        return f"{task[0].key}+{len(task) - 1}".replace("/", "-")
    return str(getattr(task, "key", "task")).replace("/", "-")


def _security_from_config(address: str):
    """Client credentials for an external TLS scheduler, from Dask's settings."""
    from distributed.security import Security

    sec = Security(require_encryption=True)
    missing = [
        env
        for attr, env in (
            ("tls_ca_file", "DASK_DISTRIBUTED__COMM__TLS__CA_FILE"),
            ("tls_client_cert", "DASK_DISTRIBUTED__COMM__TLS__CLIENT__CERT"),
        )
        if not getattr(sec, attr)
    ]
    if missing:
        raise ValueError(
            f"--scheduler {address}: a tls:// scheduler needs the client's credentials; "
            f"set {' and '.join(missing)} (and DASK_DISTRIBUTED__COMM__TLS__CLIENT__KEY if "
            "the key is a separate file)"
        )
    return sec


def _local_cluster(n: int):
    """A TLS cluster on 127.0.0.1 with ``n`` single-threaded workers and no HTTP port."""
    from distributed import Nanny, SpecCluster
    from distributed.security import Security

    from hexloc.experiment import _dask

    sec = Security.temporary()
    common = {"host": "127.0.0.1", "protocol": "tls://", "security": sec}
    worker = {
        "cls": Nanny,
        "options": {
            **common,
            "nthreads": 1,
            "worker_class": _dask.QuietWorker,
            "silence_logs": logging.CRITICAL,
            "dashboard": False,
            "dashboard_address": None,
            "env": {"HEXLOC_PARENT_PID": str(os.getpid())},
        },
    }
    # Worker processes start with SIGINT and SIGTERM ignored: the parent handles them
    # (and stops the cluster); otherwise every worker prints its own KeyboardInterrupt.
    with _interrupts_ignored():
        cluster = SpecCluster(
            scheduler={
                "cls": _dask.QuietScheduler,
                "options": {**common, "dashboard": False, "dashboard_address": None},
            },
            workers={i: worker for i in range(n)},
            worker=worker,
            security=sec,
            silence_logs=logging.CRITICAL,
            name="hexloc",
        )
    return cluster, sec


@contextlib.contextmanager
def _interrupts_ignored():
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        for s in old:
            signal.signal(s, signal.SIG_IGN)
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def make_executor(
    kind: str = "local", *, workers: int | None = None, scheduler: str | None = None
) -> Executor:
    """An executor by name (``local`` or ``dask``; a local one computes small runs in
    the calling process)."""
    if kind == "local":
        if scheduler:
            raise ValueError("--scheduler needs --executor dask")
        return LocalExecutor(workers, inline_small=True)
    if kind == "dask":
        return DaskExecutor(scheduler, workers)
    raise ValueError(f"--executor {kind!r} is not one of 'local', 'dask'")
