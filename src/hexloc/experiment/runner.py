"""The runner: plans chunks, runs them on an executor, stores them, summarises the run.

A sweep is split into chunks of ``chunk_size`` trials per sweep point. A chunk is a run of
whole random blocks (``rng_block`` trials each) whose streams come from
``SeedSequence(seed, spawn_key=(*scenario_key, block))`` (:mod:`hexloc.experiment.rng`),
so a trial's numbers do not depend on the executor, the worker count, the chunk size, the
order in which chunks run, or on a resumption; points that differ only in the measurement
model or delta_los share their random draws (common random numbers).

Experiments run in dependency order: one with an ``empirical`` selector runs after its
source, whose delta_los = 0 fixed-N results give the empirical N per (h_uav, spacing).
"""

from __future__ import annotations

import json
import time
import warnings
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.dataset as pads
import pyarrow.parquet as pq

from hexloc import plugins
from hexloc.config import (
    ConfigError,
    ExperimentConfig,
    RunConfig,
    sweep_points,
)
from hexloc.experiment.executors import Executor, LocalExecutor
from hexloc.experiment.pipeline import ChunkSpec, simulate
from hexloc.experiment.rng import BlockGenerator, block_seed, scenario_key
from hexloc.experiment.store import RunStore, encode_table

__all__ = [
    "RunWarning",
    "SummaryStep",
    "Task",
    "TaskResult",
    "empirical_table",
    "plan",
    "run",
    "run_task",
    "run_tasks",
]


@dataclass(frozen=True)
class Task:
    """One chunk to compute.

    ``plugins`` are the run's plugins (with a file plugin's text), loaded by
    :func:`run_task` in whichever process computes the chunk.
    """

    key: str
    chunk: int
    seed: int
    rng_block: int
    spec: ChunkSpec
    plugins: tuple[plugins.PluginSpec, ...] = ()


@dataclass(frozen=True)
class TaskResult:
    """Computed chunks: consecutive chunks of one sweep point, their rows encoded by the
    worker in chunk order, and what the store records.

    ``data`` holds the rows as Parquet bytes (see
    :func:`hexloc.experiment.store.encode_table`) so that the parent process only writes
    bytes; ``table`` decodes them. ``key`` and ``chunk`` are the first chunk's; ``keys``,
    ``chunks`` and ``chunk_rows`` list every chunk (one for a single chunk)."""

    key: str
    experiment: str
    point: int
    chunk: int
    n_trials: int
    n_rows: int
    data: bytes
    crc32: int
    keys: tuple[str, ...] = ()
    chunks: tuple[int, ...] = ()
    chunk_rows: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        if not self.keys:
            object.__setattr__(self, "keys", (self.key,))
            object.__setattr__(self, "chunks", (self.chunk,))
            object.__setattr__(self, "chunk_rows", (self.n_rows,))

    @property
    def table(self) -> pa.Table:
        """The chunks' rows."""
        return pq.read_table(pa.BufferReader(self.data))


def _rng(task: Task, key: tuple[int, ...]) -> BlockGenerator:
    """The random streams of one chunk's trials."""
    return _rng_of(task.seed, task.rng_block, key, task.spec.trial_start, task.spec.n_trials)


def _rng_of(seed: int, rng_block: int, key: tuple[int, ...], start: int, n: int) -> BlockGenerator:
    blocks, sizes = [], []
    end = start + n
    b = start // rng_block
    while start < end:
        m = min((b + 1) * rng_block, end) - start
        blocks.append(block_seed(seed, key, b))
        sizes.append(m)
        start += m
        b += 1
    return BlockGenerator(blocks, sizes)


def run_task(task: Task, *, _key: tuple[int, ...] | None = None) -> TaskResult:
    """Compute one chunk (in a worker). Pure: the result depends only on the task.

    The run's plugins are loaded first (once per process), so that a forked, fork-server
    or Dask worker knows the names they register."""
    return _run_group((task,), _key)


def _mergeable(a: Task, b: Task) -> bool:
    """Whether ``b`` continues ``a``: the next chunk of the same sweep point (same
    description but the trials), so both can be simulated as one batch. Flight chunks
    (trials times epochs: heavy already) are computed one by one."""
    sa, sb = a.spec, b.spec
    return (
        sa.flight is None
        and b.chunk == a.chunk + 1
        and sa.trial_start + sa.n_trials == sb.trial_start
        and (a.seed, a.rng_block, a.plugins) == (b.seed, b.rng_block, b.plugins)
        and (sa.experiment, sa.point) == (sb.experiment, sb.point)
        and replace(sa, trial_start=0, n_trials=0) == replace(sb, trial_start=0, n_trials=0)
    )


def _run_group(tasks: tuple[Task, ...], key: tuple[int, ...] | None) -> TaskResult:
    """Consecutive chunks of one sweep point as one batch: every draw comes from the
    chunks' own trial blocks (:class:`~hexloc.experiment.rng.BlockGenerator`) and every
    stage is per trial, so the rows are those each chunk gives alone, bit for bit; they
    are reordered chunk by chunk and encoded once, so the pipeline's and the encoder's
    fixed costs are paid once per group instead of once per chunk."""
    first = tasks[0]
    plugins.ensure_loaded(first.plugins)
    spec = first.spec
    if key is None:
        key = scenario_key(spec.scenario.stream_data())
    n = sum(t.spec.n_trials for t in tasks)
    table = simulate(
        replace(spec, n_trials=n), _rng_of(first.seed, first.rng_block, key, spec.trial_start, n)
    )
    rows = [table.num_rows]
    if len(tasks) > 1:
        starts = np.array([t.spec.trial_start for t in tasks[1:]])
        which = np.searchsorted(starts, table.column("trial").to_numpy(), side="right")
        table = table.take(pa.array(np.argsort(which, kind="stable")))
        rows = np.bincount(which, minlength=len(tasks)).tolist()
    data = encode_table(table)
    return TaskResult(
        first.key,
        spec.experiment,
        spec.point,
        first.chunk,
        n,
        table.num_rows,
        data,
        zlib.crc32(data),
        tuple(t.key for t in tasks),
        tuple(t.chunk for t in tasks),
        tuple(int(r) for r in rows),
    )


def run_tasks(tasks: tuple[Task, ...]) -> list[TaskResult]:
    """Compute a batch of chunks (one submission to a worker, to spread its fixed cost).

    Consecutive chunks of one sweep point run as one batch and come back as one result
    (see :func:`_run_group`); the chunks of one sweep point share their scenario object
    (pickle keeps shared objects shared), so its random-stream key is hashed once per
    batch and point."""
    keys: dict[int, tuple[int, ...]] = {}
    groups: list[list[Task]] = []
    for t in tasks:
        if groups and _mergeable(groups[-1][-1], t):
            groups[-1].append(t)
        else:
            groups.append([t])
    out = []
    for g in groups:
        sc = g[0].spec.scenario
        if id(sc) not in keys:
            keys[id(sc)] = scenario_key(sc.stream_data())
        out.append(_run_group(tuple(g), keys[id(sc)]))
    return out


def plan(
    run: RunConfig,
    experiment: ExperimentConfig,
    empirical: dict[tuple[str, str], dict[tuple[str, float, float], int]] | None = None,
) -> list[Task]:
    """All chunks of one experiment.

    ``empirical`` maps (solver, weights) to the empirical N per (measurement, h_uav,
    spacing) (see :func:`empirical_tables`)."""
    n_total = run.trials_of(experiment)
    tasks = []
    for p in sweep_points(run, experiment):
        emp = None
        if empirical is not None:
            m = p.scenario.measurement.model
            emp = {
                sw: {(h, r): n for (mm, h, r), n in table.items() if mm == m}
                for sw, table in empirical.items()
            }
        for c, start in enumerate(range(0, n_total, run.chunk_size)):
            spec = ChunkSpec(
                experiment=experiment.name,
                point=p.index,
                scenario=p.scenario,
                axes=p.axes,
                selectors=tuple(experiment.selectors),
                solvers=tuple(experiment.solvers),
                trial_start=start,
                n_trials=min(run.chunk_size, n_total - start),
                empirical=emp,
                flight=experiment.flight,
                trackers=tuple(experiment.trackers),
            )
            key = f"{experiment.name}/{p.index:04d}/{c:05d}"
            tasks.append(Task(key, c, run.seed, run.rng_block, spec, tuple(run.plugins)))
    return tasks


def empirical_table(
    store: RunStore, source: str, solver: str, weights: str
) -> dict[tuple[str, float, float], int]:
    """The paper's empirical N: per (measurement, h_uav, spacing), the fixed N with the
    lowest RMSE of error_3d at delta_los = 0 in experiment ``source``.

    Rows of other sweep axes of the source (if it sweeps more than h, R and delta_los)
    are pooled; trials whose solve failed (NaN error) do not enter the RMSE, as in the
    summaries."""
    df = store.read_rows(
        source,
        columns=[
            "measurement",
            "h_uav",
            "spacing",
            "delta_los",
            "selector",
            "n_fixed",
            "solver",
            "weights",
            "error_3d",
        ],
        filter=(pads.field("selector") == "fixed")
        & (pads.field("solver") == solver)
        & (pads.field("weights") == weights),
    )
    df = df[np.isclose(df["delta_los"], 0.0)]
    if df.empty:
        raise ConfigError(
            f"empirical source {source!r} has no fixed-N rows at delta_los = 0 for "
            f"{solver}/{weights}"
        )
    rmse = (
        df.assign(se=df["error_3d"] ** 2)
        .groupby(["measurement", "h_uav", "spacing", "n_fixed"])["se"]
        .mean()
        .reset_index()
    )
    best = rmse.loc[rmse.groupby(["measurement", "h_uav", "spacing"])["se"].idxmin()]
    return {
        (str(r.measurement), float(r.h_uav), float(r.spacing)): int(r.n_fixed)
        for r in best.itertuples()
    }


def empirical_tables(
    store: RunStore, experiment: ExperimentConfig
) -> dict[tuple[str, str], dict[tuple[str, float, float], int]] | None:
    """The empirical N of each solver of ``experiment`` (None without an empirical
    selector): from the source's rows of the same solver and weights, or of the one
    solver the selector names."""
    sel = [s for s in experiment.selectors if s.name == "empirical"]
    if not sel:
        return None
    s = sel[0]
    out = {}
    for sv in experiment.solvers:
        solver = s.source_solver or sv.method
        weights = s.source_weights or sv.weights
        out[(sv.method, sv.weights)] = empirical_table(store, s.source, solver, weights)
    return out


def _phases(run: RunConfig) -> list[list[ExperimentConfig]]:
    """Experiments grouped so that each group needs only the groups before it (an
    ``empirical`` selector needs its source); a group's chunks run as one pool of work."""
    done: set[str] = set()
    phases: list[list[ExperimentConfig]] = []
    pending = list(run.experiments)
    while pending:
        ready = [
            e
            for e in pending
            if all(s.source in done for s in e.selectors if s.name == "empirical")
        ]
        if not ready:
            raise ConfigError("empirical sources form a cycle")
        phases.append(ready)
        done.update(e.name for e in ready)
        pending = [e for e in pending if e not in ready]
    return phases


def _cost(task: Task) -> float:
    """Rough relative cost of a chunk, to start the longest first."""
    spec = task.spec
    n_masks = sum(max(1, len(s.fixed_ns)) for s in spec.selectors)
    factor = 2.0 if spec.scenario.measurement.model == "waveform" else 1.0
    if spec.flight is not None:
        factor *= spec.flight.n_epochs
    return spec.n_trials * n_masks * len(spec.solvers) * factor


#: Most chunks per submission to a worker, and most work: trials times selector masks
#: times solvers (see :func:`_cost`), about 0.2 s on one core (see :func:`_batches`).
BATCH_CHUNKS = 64
BATCH_COST = 10_000


#: Work of a phase (see :func:`_cost`: about 0.4 s on one core) up to which a run on a
#: local executor with ``inline_small`` (the default and the command line's) computes it
#: in this process: forking the workers and their first chunks (their pages copied on
#: write) cost more than a second core saves on so little.
INLINE_COST = 2 * BATCH_COST


#: Seconds between flushes of the chunk journal to disk (``fdatasync``). The lines are
#: written at once, so a killed run loses none; a power cut may lose this much of the
#: latest records, whose chunks a resume then computes again.
SYNC_SECONDS = 0.5


#: A run's last step: ``(store, config, executor) -> summary.json's content`` (the results
#: layer's :func:`hexloc.results.summary_step`; the engine does not import that layer). The
#: executor is None when the run computed every chunk in this process (a small run).
SummaryStep = Callable[[RunStore, RunConfig, Executor | None], dict[str, Any]]


#: Most chunks a run may plan (every chunk is a task in memory and a record on disk).
MAX_CHUNKS = 1_000_000


class RunWarning(UserWarning):
    """Something the run recovered from (e.g. a damaged chunk computed again)."""


def _batches(tasks: list[Task], n_workers: int) -> Iterator[tuple[Task, ...]]:
    """Consecutive tasks grouped into submissions of up to :data:`BATCH_CHUNKS` chunks and
    :data:`BATCH_COST` of work (at least one chunk each).

    Sizes are guided: a submission takes at most half of what is left per worker,
    so submissions shrink towards the end of the run and the last ones are single chunks,
    which keeps the workers busy to the end. Consecutive chunks of one sweep point in a
    submission are computed as one batch and stored in one file; resume stays per chunk.
    The parent's work per submission (about a millisecond) is thus spread over many small
    chunks, and the pipeline's fixed cost is paid once per submission, not per chunk."""
    per = 2 * max(1, n_workers)
    batch: list[Task] = []
    cost = 0.0
    left = len(tasks)
    most = 1
    for t in tasks:
        c = _cost(t)
        if not batch:
            most = min(BATCH_CHUNKS, max(1, left // per))
        elif cost + c > BATCH_COST or len(batch) >= most:
            yield tuple(batch)
            left -= len(batch)
            batch, cost = [], 0.0
            most = min(BATCH_CHUNKS, max(1, left // per))
        batch.append(t)
        cost += c
    if batch:
        yield tuple(batch)


def _warm_up(config: RunConfig) -> None:
    """Compile (or load) the kernels the run needs here, before workers fork: they then
    start with them ready, and a fresh environment compiles each once, several at a time
    (:func:`hexloc._jit.warm_up_all`)."""
    from hexloc import _jit, bounds, solvers

    chosen = [sv for e in config.experiments for sv in e.solvers]
    options = {sv.method: sv.options for sv in chosen}
    jobs: list[tuple[Callable[[], object], list[object]]] = []
    # The solvers in one job, one after another in one process: they share the compiled
    # prepare and most helpers, which a process compiles once (the second solver then
    # compiles in about a third of its time alone; forked apart, each compiled them all).
    methods = [
        m for m in dict.fromkeys(sv.method for sv in chosen) if solvers.kernels(m, options[m])
    ]
    # The compiled prepare in a job of its own: it compiles beside the solvers instead of
    # before them (the solvers' job calls their kernels on the numpy prepare's arrays).
    if methods:
        from hexloc.solvers._kernels import prepare_kernel

        kernels = [k for m in methods for k in solvers.kernels(m, options[m])]
        jobs.append((lambda: solvers.warm_up(methods, options, with_prepare=False), kernels))
        jobs.append((solvers.warm_up_prepare, [prepare_kernel]))
    from hexloc._bounds_jit import crlb_3d_kernel

    jobs.append((bounds.warm_up, [crlb_3d_kernel]))
    cores = [t.to_core() for e in config.experiments for t in e.trackers]
    trackers = [t for t in cores if hasattr(t, "backend")]  # the EKFs
    if len(trackers) < len(cores):  # the localizer's stream filter
        from hexloc.flight import _stream_jit
        from hexloc.flight.stream import warm_up as warm_up_stream

        jobs.append((warm_up_stream, [_stream_jit.epoch_kernel]))
    if any(getattr(t, "backend", None) == "numba" for t in trackers):
        from hexloc.flight import _ekf_jit
        from hexloc.flight.tracking import warm_up as warm_up_trackers

        jobs.append((lambda: warm_up_trackers(trackers), [_ekf_jit.step_kernel]))
    if any(getattr(t, "backend", None) == "numba" and t.clock_states for t in trackers):
        from hexloc.flight import _clock_ekf_jit
        from hexloc.flight.clock_ekf import warm_up as warm_up_clock

        jobs.append((warm_up_clock, [_clock_ekf_jit.clock_step_kernel]))
    _jit.warm_up_all(jobs)


def run(
    config: RunConfig,
    out: str | Path,
    *,
    executor: Executor | None = None,
    resume: bool = False,
    progress: Callable[..., None] | None = None,
    allow_version_change: bool = False,
    notify: Callable[[str], None] | None = None,
    summarize: SummaryStep | None = None,
) -> RunStore:
    """Run every experiment of ``config`` into the directory ``out``.

    Parameters
    ----------
    config : RunConfig
    out : path
        Run directory; created, or continued with ``resume``. Locked for the run: a
        second process is refused.
    executor : Executor, optional
        Default: :class:`LocalExecutor` on all cores (a small run in this process).
    resume : bool
        Continue a run whose directory holds the same config; chunks already stored whole
        are skipped, missing or damaged ones computed again.
    progress : callable(done_trials, total_trials, skipped=False), optional
        Called after stored chunks, and with ``skipped=True`` when chunks stored
        earlier (resume) are counted in without being run.
    allow_version_change : bool
        Resume a run written by another hexloc version (refused by default).
    notify : callable(message), optional
        Receives one-line messages about what the run recovered from (a damaged or
        missing chunk computed again); default: a :class:`RunWarning`.
    summarize : callable(store, config, executor) -> dict, optional
        The run's last step before it is marked complete, whose dict is written to
        ``summary.json``: :func:`hexloc.results.summary_step` (what ``hexloc run`` passes)
        reads the rows once with the executor's workers and keeps them as
        ``RunStore.results`` for the figures and report. Without it the run holds its rows
        and manifest; ``hexloc.results.collect(out)`` reads them any time.

    Returns
    -------
    RunStore

    Raises
    ------
    ConfigError, StoreError, ExecutorError
        One line each. A run that fails before storing any chunk leaves nothing behind
        that it created; one that stored chunks can be resumed.
    """
    phases = _phases(config)  # a cycle is refused before anything is written
    n_chunks = sum(
        -(-config.trials_of(e) // config.chunk_size) * len(sweep_points(config, e))
        for e in config.experiments
    )
    if n_chunks > MAX_CHUNKS:
        raise ConfigError(
            f"the run has {n_chunks:,} chunks (trials per point / chunk_size, times the "
            f"sweep points); at most {MAX_CHUNKS:,} are supported: raise chunk_size or "
            "lower trials"
        )
    store = RunStore(out)
    store.open(config, resume=resume, allow_version_change=allow_version_change)
    own = executor is None
    ex = executor
    ok = False

    def say(msg: str) -> None:
        if notify is not None:
            notify(msg)
        else:
            warnings.warn(msg, RunWarning, stacklevel=3)

    try:
        ex = executor or LocalExecutor(inline_small=True)
        _warm_up(config)
        total = sum(config.trials_of(e) * len(sweep_points(config, e)) for e in config.experiments)
        done_keys: set[str] = set()
        if resume:
            done_keys, problems = store.verify()
            for p in problems:
                say(f"{p}; computing it again")
        done_trials = 0
        inline = True  # every phase computed in this process: so is the summary
        synced = time.monotonic()
        for phase in phases:
            tasks = [t for e in phase for t in plan(config, e, empirical_tables(store, e))]
            todo = sorted((t for t in tasks if t.key not in done_keys), key=_cost, reverse=True)
            done_trials += sum(t.spec.n_trials for t in tasks if t.key in done_keys)
            if progress:
                progress(done_trials, total, skipped=True)
            if getattr(ex, "inline_small", False) and sum(map(_cost, todo)) <= INLINE_COST:
                computed: Iterator[list[TaskResult]] = map(run_tasks, _batches(todo, 1))
            else:
                inline = False
                computed = ex.map_unordered(run_tasks, _batches(todo, ex.n_workers))
            for results in computed:
                for res in results:
                    store.write_chunks(
                        res.keys,
                        res.experiment,
                        res.point,
                        res.chunks,
                        res.data,
                        rows=res.chunk_rows,
                        crc32=res.crc32,
                        sync=False,
                    )
                    done_trials += res.n_trials
                if time.monotonic() - synced >= SYNC_SECONDS:
                    store.sync()
                    synced = time.monotonic()
                if progress:
                    progress(done_trials, total)
        store.sync()
        if summarize is not None:
            summary = summarize(store, config, None if inline else ex)
            store.write_text("summary.json", json.dumps(summary, indent=1))
        store.mark_complete()
        if store.results is not None:  # kept for the figures and report: the final header
            store.results.manifest = store.read_manifest()
        ok = True
    finally:
        try:
            if own and ex is not None:
                if ok:
                    ex.close()
                else:
                    ex.terminate()
        finally:
            if not ok:
                store.remove_if_empty()
            store.close()
    return store
