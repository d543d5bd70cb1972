"""Figure workers: processes that draw figures in parallel and hand the files back as bytes.

A :class:`Call` names a module-level function and its arguments; :meth:`FigureWorkers.run`
runs calls over the workers, the most expensive first, each on the next idle worker, and
hands every call's files (captured by :mod:`hexloc.render._sink`) to the calling process,
which alone writes them, each atomically. So a worker that dies, a failed draw or a Ctrl-C
never leaves a half-written figure, and a read-only folder fails in the calling process with
the figure's own path.

Workers may start before they have anything to draw (:meth:`FigureWorkers.start`): they
import the drawing code and draw what needs no run (the model figures) at once, e.g. while
a simulation runs. They do so at normal priority: a lower one (a nice value) would let
other users' processes on a loaded machine starve them, and the calls that follow wait for
it. What a run's figures need (its compact results) is pickled once and sent to each worker
(:meth:`FigureWorkers.share`); a call refers to it as :data:`SHARED`. Nothing else of the
caller's is sent.

Workers are forked on Linux (before Python 3.12, as the engine's local executor does) and
come from a fork server elsewhere; they ignore SIGINT and SIGTERM (the calling process
stops them) and die with their parent. With ``workers=1`` every call runs in the calling
process, through the same capture, so serial and parallel drawing write the same files.

This module imports no plotting library.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import sys
import traceback
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from multiprocessing import connection, get_context
from typing import Any

from hexloc._io.processes import WorkerPool, die_with_parent, ignore_interrupts
from hexloc.render import _sink

__all__ = [
    "MAX_DEFAULT_WORKERS",
    "SHARED",
    "Call",
    "FigureWorkers",
    "RenderError",
    "default_workers",
]

#: Most workers started by default (one per core up to this).
MAX_DEFAULT_WORKERS = 4
#: Seconds a worker gets to exit after being asked, before it is killed.
_STOP_TIMEOUT = 2.0


class RenderError(ValueError):
    """A figure worker died (killed, or out of memory); one line."""


class _Shared:
    """Placeholder for the object sent with :meth:`FigureWorkers.share` (a singleton that
    pickles by reference)."""

    def __reduce__(self) -> str:
        return "SHARED"

    def __repr__(self) -> str:
        return "SHARED"


#: Stands, in a call's arguments, for the object last sent with :meth:`FigureWorkers.share`.
SHARED = _Shared()


@dataclass(frozen=True)
class Call:
    """A module-level function and its (hashable) arguments.

    ``cost`` (relative, any unit) orders the calls of a run, the most expensive first;
    ``label`` names the call in messages. Neither takes part in equality.
    """

    fn: Callable[..., Any]
    args: tuple[Any, ...] = ()
    cost: float = field(default=1.0, compare=False)
    label: str = field(default="", compare=False)

    def name(self) -> str:
        return self.label or getattr(self.fn, "__name__", repr(self.fn))


class _RemoteTraceback(Exception):
    def __init__(self, tb: str) -> None:
        super().__init__(tb)
        self.tb = tb

    def __str__(self) -> str:
        return self.tb


def default_workers() -> int:
    """One worker per core, at most :data:`MAX_DEFAULT_WORKERS`."""
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cores = os.cpu_count() or 1
    return max(1, min(cores, MAX_DEFAULT_WORKERS))


def _execute(call: Call, shared: Any) -> tuple[Any, list[tuple[str, bytes]]]:
    args = tuple(shared if a is SHARED else a for a in call.args)
    with _sink.capture() as files:
        value = call.fn(*args)
    return value, files


def _failure(err: BaseException) -> tuple[str, bytes, str]:
    tb = "".join(traceback.format_exception(type(err), err, err.__traceback__))
    try:
        data = pickle.dumps(err)
        pickle.loads(data)
    except Exception:
        data = pickle.dumps(RuntimeError(f"{type(err).__name__}: {err}"))
    return ("error", data, tb)


def _raise_failure(msg: tuple[str, bytes, str]) -> None:
    err = pickle.loads(msg[1])
    err.__cause__ = _RemoteTraceback(msg[2])
    raise err


def _worker(conn: Any, warm_up: Call | None, early: list[Call], inherited: list[Any]) -> None:
    """A figure worker: run ``warm_up`` and ``early``, report them, then answer the
    caller's messages one by one."""
    for c in inherited:  # the other workers' pipe ends (forked copies)
        with contextlib.suppress(OSError):
            c.close()
    ignore_interrupts()
    die_with_parent(os.getppid())
    done: list[tuple] = []
    if warm_up is not None:
        with contextlib.suppress(Exception):
            _execute(warm_up, None)
    for call in early:
        try:
            done.append(("ok", *_execute(call, None)))
        except BaseException as err:
            done.append(_failure(err))
    shared = None
    try:
        conn.send(("ready", done))
        while True:
            msg = conn.recv()
            if msg[0] == "stop":
                return
            try:
                if msg[0] == "share":
                    shared = pickle.loads(msg[1])
                    reply: tuple = ("ok", None, [])
                else:
                    reply = ("ok", *_execute(msg[1], shared))
            except BaseException as err:
                reply = _failure(err)
            conn.send(reply)
    except (EOFError, OSError):
        return  # the caller went away


@dataclass
class _Proc:
    proc: Any
    conn: Any
    early: list[Call]
    state: str = "early"  # early (until its "ready"), idle, busy
    job: tuple[int, int] | None = None  # (run, index of the call) it runs; None: a share
    shared: int = 0  # generation of the shared object it holds
    sharing: int = 0  # generation of the shared object last sent to it


class FigureWorkers(WorkerPool):
    """Worker processes that run :class:`Call` s and hand back the files they draw.

    Parameters
    ----------
    workers : int, optional
        Processes (default :func:`default_workers`); 1 runs every call in this process.
    warm_up : Call, optional
        Run first by every worker (e.g. importing the drawing code); its errors are
        ignored (the calls that need it fail in their own right).
    context : {"fork", "forkserver", "spawn"}, optional
        How workers start (default: fork on Linux before Python 3.12, else a fork server).

    Use as a context manager: on an exception the workers are killed, else stopped.
    """

    def __init__(
        self,
        workers: int | None = None,
        *,
        warm_up: Call | None = None,
        context: str | None = None,
    ) -> None:
        n = default_workers() if workers is None else workers
        if n < 1:
            raise ValueError(f"workers must be >= 1 (got {n})")
        self.workers = n
        self._warm_up = warm_up
        if context is None:
            fork = sys.platform.startswith("linux") and sys.version_info < (3, 12)
            context = "fork" if fork else "forkserver"
        self._context = context
        self._early: list[Call] = []
        self._early_done: dict[Call, tuple] = {}
        self._procs: list[_Proc] = []
        self._started = False
        self._closed = False
        self._shared: Any = None
        self._payload: bytes | None = None
        self._generation = 0
        self._run_id = 0

    # -- life cycle ----------------------------------------------------------------------

    @property
    def parallel(self) -> bool:
        return self.workers > 1

    def start(self, early: Sequence[Call] = ()) -> FigureWorkers:
        """Start the workers and run ``early`` (calls that need no shared object) at once;
        :meth:`run` picks up their results.

        Where workers are forked, they start now; a fork server starts them at the first
        :meth:`run` (started earlier, it would miss the modules a simulation's own fork
        server is asked to preload). With one worker, early calls run in :meth:`run`.
        """
        if self._started or self._closed:
            raise RuntimeError("figure workers already started")
        self._early = list(dict.fromkeys(early))
        if self.parallel and self._context == "fork":
            self._launch()
        return self

    def _launch(self) -> None:
        self._started = True
        ctx = get_context(self._context)
        # Early calls go round-robin, the most expensive first.
        shares: list[list[Call]] = [[] for _ in range(self.workers)]
        for i, call in enumerate(sorted(self._early, key=lambda c: -c.cost)):
            shares[i % self.workers].append(call)
        fork = self._context == "fork"
        for i in range(self.workers):
            mine, theirs = ctx.Pipe(duplex=True)
            inherited = [p.conn for p in self._procs] + [mine] if fork else []
            proc = ctx.Process(
                target=_worker,
                args=(theirs, self._warm_up, shares[i], inherited),
                name=f"hexloc-figures-{i}",
                daemon=True,
            )
            proc.start()
            theirs.close()
            self._procs.append(_Proc(proc, mine, shares[i]))

    def close(self) -> None:
        """Stop the workers (idle ones are asked to exit, busy ones killed)."""
        if self._closed:
            return
        self._closed = True
        for p in self._procs:
            if p.state == "idle":
                with contextlib.suppress(OSError):
                    p.conn.send(("stop",))
            else:
                with contextlib.suppress(OSError, AttributeError):
                    p.proc.kill()
        self._reap(_STOP_TIMEOUT)

    def terminate(self) -> None:
        """Kill the workers at once (an interrupt, an error)."""
        if self._closed:
            return
        self._closed = True
        for p in self._procs:
            with contextlib.suppress(OSError, AttributeError):
                p.proc.kill()
        self._reap(_STOP_TIMEOUT)

    def _reap(self, timeout: float) -> None:
        for p in self._procs:
            p.proc.join(timeout)
            if p.proc.exitcode is None:
                with contextlib.suppress(OSError, AttributeError):
                    p.proc.kill()
                p.proc.join(timeout)
            with contextlib.suppress(OSError):
                p.conn.close()
        self._procs = []

    # -- work ----------------------------------------------------------------------------

    def share(self, obj: Any) -> None:
        """Send ``obj`` (pickled once) to every worker, for the calls that name
        :data:`SHARED`."""
        self._shared = obj
        if self.parallel:
            self._payload = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
            self._generation += 1

    def run(
        self,
        calls: Sequence[Call],
        on_done: Callable[[int, Any, list[tuple[str, bytes]]], None] | None = None,
    ) -> list[Any]:
        """Run ``calls``; return their values in the order of ``calls``.

        ``on_done(index, value, files)`` is called in this process as each call finishes
        (in the order they finish), with the ``(file name, bytes)`` pairs it drew. A call
        that was started early is not run again, unless a worker falls idle while it is
        still pending (its first result is used). An exception raised by a call is raised
        here (with the worker's traceback as its cause); a worker that dies raises
        :class:`RenderError`.
        """
        if self._closed:
            raise RuntimeError("figure workers are closed")
        calls = list(calls)
        values: list[Any] = [None] * len(calls)
        finished: set[int] = set()

        def finish(i: int, msg: tuple) -> None:
            if i in finished:
                return  # an early call also run again: the first result counts
            if msg[0] != "ok":
                _raise_failure(msg)
            finished.add(i)
            values[i] = msg[1]
            if on_done is not None:
                on_done(i, msg[1], msg[2])

        if not self.parallel:
            for i, call in enumerate(calls):
                finish(i, ("ok", *_execute(call, self._shared)))
            return values
        if not self._started:
            self._launch()
        self._run_id += 1
        waiting: dict[Call, int] = {}  # early calls whose results are still to come
        todo: list[int] = []
        for i, call in enumerate(calls):
            if call in self._early_done:
                finish(i, self._early_done.pop(call))
            elif call not in waiting and self._early_pending(call):
                waiting[call] = i
            else:
                todo.append(i)
        queue = deque(sorted(todo, key=lambda i: -calls[i].cost))
        spare = deque(waiting.values())  # early calls another worker may run meanwhile
        while len(finished) < len(calls):
            for p in self._procs:
                if p.state != "idle":
                    continue
                if self._payload is not None and p.shared != self._generation:
                    p.sharing = self._generation
                    self._send(p, ("share", self._payload), None, calls)
                    continue
                while spare and spare[0] in finished:
                    spare.popleft()
                if queue or spare:
                    i = queue.popleft() if queue else spare.popleft()
                    self._send(p, ("call", calls[i]), (self._run_id, i), calls)
            busy = [p for p in self._procs if p.state != "idle"]
            if not busy:
                raise RenderError("no figure worker left to draw with")
            ready = set(connection.wait([p.conn for p in busy] + [p.proc.sentinel for p in busy]))
            for p in busy:
                if p.conn not in ready and p.proc.sentinel not in ready:
                    continue
                msg = self._receive(p, calls)
                if p.state == "early":
                    p.state = "idle"
                    for call, result in zip(p.early, msg[1], strict=True):
                        if call in waiting:
                            finish(waiting.pop(call), result)
                        else:
                            self._early_done[call] = result
                    continue
                job, p.state, p.job = p.job, "idle", None
                if job is None:
                    p.shared = p.sharing
                elif job[0] == self._run_id:
                    finish(job[1], msg)
        return values

    def _early_pending(self, call: Call) -> bool:
        return any(p.state == "early" and call in p.early for p in self._procs)

    def _send(self, p: _Proc, msg: tuple, job: tuple[int, int] | None, calls: list[Call]) -> None:
        p.state, p.job = "busy", job
        try:
            p.conn.send(msg)
        except OSError:
            raise self._died(p, calls) from None

    def _receive(self, p: _Proc, calls: list[Call]) -> tuple:
        try:
            if p.conn.poll(0):
                return p.conn.recv()
        except (EOFError, OSError):
            pass
        raise self._died(p, calls)

    def _died(self, p: _Proc, calls: list[Call]) -> RenderError:
        p.proc.join(0.5)
        code = p.proc.exitcode
        how = f" (signal {-code})" if code is not None and code < 0 else ""
        what = ""
        if p.job is not None and p.job[0] == self._run_id:
            what = f" while drawing {calls[p.job[1]].name()}"
        elif p.state == "early" and p.early:
            what = f" while drawing {p.early[0].name()}"
        return RenderError(
            f"a figure worker process died{how}{what} (killed, or out of memory); "
            "no figure file is half-written"
        )
