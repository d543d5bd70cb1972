"""One streaming pass over a run's rows into a compact :class:`RunResults`.

The rows are read point by point, a batch of chunk files at a time, only the columns the
statistics need (:func:`hexloc.results.io.iter_point_batches`). Per group the pass keeps

* the additive moments of :mod:`hexloc.results.stats` (RMSE, its interval, CRLB, ...),
* a histogram of ``n_used`` (for the distribution of the N a selector chose),
* the group's finite ``error_3d``, ``error_h``, ``error_v`` values until its sweep point
  is done; then their percentiles, the 95 % order-statistic intervals of the 90 % points
  and the quantile functions on :data:`~hexloc.results.schema.CDF_PROBS` (for CDF
  figures) are computed and the values dropped.

So memory is bounded by one sweep point, not by the run. Exactness: percentiles are
exact (numpy's linear interpolation) while a point holds at most
:data:`EXACT_ROWS_PER_POINT` rows; a larger point switches its groups to a log-histogram
sketch whose quantiles are accurate to 0.1 % of their value
(:class:`~hexloc.results.stats.QuantileAccumulator`), in constant memory per group.

Summaries (``summary.json``), every run figure and ``report.md`` are made from the
:class:`RunResults` this pass returns.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa

from hexloc.config import RunConfig, sweep_points
from hexloc.experiment.store import RunStore
from hexloc.results import schema, stats
from hexloc.results.io import (
    BATCH_ROWS,
    FileBatch,
    iter_point_batches,
    open_run,
    plan_batches,
    read_batch,
    release_memory,
    row_columns,
)
from hexloc.results.reduction import _Group, _merge, _Partial, _reduce_batch

__all__ = ["EXACT_ROWS_PER_POINT", "PAIR_SIDES", "RunResults", "collect", "summarize"]

#: The group columns that tell two groups of one sweep point apart in a paired comparison
#: (each appears twice in :attr:`RunResults.paired`, as ``<name>_a`` and ``<name>_b``).
PAIR_SIDES = ["selector", "n_fixed", "solver", "weights"]

#: Rows of one sweep point up to which percentiles are exact; beyond, a sketch (0.1 %).
EXACT_ROWS_PER_POINT = 3_000_000

#: Mean rows per chunk file from which key texts are read as dictionaries.
DICTIONARY_MIN_ROWS = 1000
#: Fewest stored rows the executor's workers reduce (each worker first imports this
#: layer, about 0.3 s of one core; below this many rows, reading them here is quicker).
PARALLEL_MIN_ROWS = 200_000

_Q_COLUMNS = ["median", "p90", *schema.percentile_keys(), *schema.EFFICIENCY_KEYS[1:]]


@dataclass
class RunResults:
    """Everything the summaries, figures and report use, from one pass over the rows.

    Attributes
    ----------
    config : RunConfig
        The run's resolved config.
    manifest : dict
        The run's manifest (version, config hash, dates, ``complete``).
    keys : list of str
        Group columns of this run (:data:`~hexloc.results.schema.GROUP_COLUMNS` and the
        optional ones the rows carry).
    table : DataFrame, [G, ...]
        One row per group: ``keys`` (a null ``n_fixed`` stored as -1), the additive
        moments (:data:`~hexloc.results.stats.MOMENT_COLUMNS`) and the percentiles
        (``median``, ``p90`` of error_3d; ``p50_h`` .. ``p95_v`` and the 90 % points'
        intervals ``p90_h_lo`` .. ``p90_v_hi``) [m], and the median of each trial's error
        over its own bound with its 95 % interval (``ratio_median``, ``ratio_median_lo``,
        ``ratio_median_hi``) [-].
    cdf_h, cdf_v : ndarray, [G, len(CDF_PROBS)]
        Quantiles of error_h / error_v at :data:`~hexloc.results.schema.CDF_PROBS` [m].
    n_hist : ndarray, [G, n_max + 1]
        Per group, how many trials used each number of nodes.
    axes : dict
        (experiment, point) -> the point's sweep axes (name -> value).
    extra : dict
        (experiment, point) -> sweep-axis values that are not group columns (e.g.
        ``link.bandwidth``), for the summary.
    has_azimuth : bool
        Whether the rows carry ``azimuth_gap``.
    mean_columns : list of str
        ``mean_<name>`` columns of :attr:`table`, one per registered mean column the rows
        carry (:func:`~hexloc.results.schema.register_mean_column`).
    n_rows : int
        Rows read.
    paired : DataFrame, [P, ...]
        Paired comparisons of groups that share their trials (same experiment, sweep point
        and measurement; :func:`_pairs_of_point` says which pairs): the group columns but
        :data:`PAIR_SIDES`, those as ``<name>_a`` and ``<name>_b``, and the sums
        :data:`~hexloc.results.stats.PAIRED_COLUMNS` of a minus b. Empty when the rows
        carry no trial index or a group repeats one (flight epochs).
    """

    config: RunConfig
    manifest: dict[str, Any]
    keys: list[str]
    table: pd.DataFrame
    cdf_h: np.ndarray
    cdf_v: np.ndarray
    n_hist: np.ndarray
    axes: dict[tuple[str, int], dict[str, Any]]
    extra: dict[tuple[str, int], dict[str, Any]] = field(default_factory=dict)
    has_azimuth: bool = False
    mean_columns: list[str] = field(default_factory=list)
    n_rows: int = 0
    root: Path | None = None
    paired: pd.DataFrame = field(default_factory=pd.DataFrame)

    # -- views -------------------------------------------------------------------------

    @property
    def moments(self) -> pd.DataFrame:
        """Group keys and moments (input of :func:`hexloc.results.stats.pool`)."""
        return self.table[[*self.keys, *stats.MOMENT_COLUMNS]]

    def stats(self) -> pd.DataFrame:
        """Per group: keys, every moment statistic (:func:`~hexloc.results.stats.finalize`)
        and the percentiles; same row order as :attr:`table`."""
        out = stats.finalize(self.moments)
        for c in [*_Q_COLUMNS, *self.mean_columns]:
            out[c] = self.table[c].to_numpy()
        return out

    def pooled(self, keys: list[str], mask: np.ndarray | pd.Series | None = None) -> pd.DataFrame:
        """Moment statistics per group of ``keys`` over the groups selected by ``mask``."""
        m = self.moments if mask is None else self.moments[np.asarray(mask, dtype=bool)]
        return stats.pool(m, keys)

    def subset(self, experiment: str) -> RunResults:
        """The groups of one experiment (what a figure worker needs)."""
        sel = (self.table["experiment"] == experiment).to_numpy()
        idx = np.flatnonzero(sel)
        return RunResults(
            config=self.config,
            manifest=self.manifest,
            keys=self.keys,
            table=self.table.iloc[idx].reset_index(drop=True),
            cdf_h=self.cdf_h[idx],
            cdf_v=self.cdf_v[idx],
            n_hist=self.n_hist[idx],
            axes={k: v for k, v in self.axes.items() if k[0] == experiment},
            extra={k: v for k, v in self.extra.items() if k[0] == experiment},
            has_azimuth=self.has_azimuth,
            mean_columns=self.mean_columns,
            n_rows=int(self.table["trials"].iloc[idx].sum()) if idx.size else 0,
            root=self.root,
            paired=(
                self.paired[self.paired["experiment"] == experiment].reset_index(drop=True)
                if "experiment" in self.paired
                else self.paired
            ),
        )

    def paired_stats(self) -> pd.DataFrame:
        """Per paired comparison: its keys and the paired statistics
        (:func:`~hexloc.results.stats.paired_finalize`: ``mse_diff`` with its 95 % interval
        [m^2], ``rmse_diff`` with its half-width [m]); a null ``n_fixed`` as None."""
        if self.paired.empty:
            return pd.DataFrame()
        out = stats.paired_finalize(self.paired)
        for c in ("n_fixed_a", "n_fixed_b"):
            out[c] = pd.Series([None if v < 0 else int(v) for v in out[c]], dtype=object)
        return out

    def summary_groups(self) -> pd.DataFrame:
        """The ``groups`` table of ``summary.json``: group keys, the statistics it has
        always held (:data:`~hexloc.results.schema.SUMMARY_KEYS`), sweep axes that are not
        columns, then the percentiles, the RMSE interval, the efficiency against the bound
        (:data:`~hexloc.results.schema.EFFICIENCY_KEYS`) and (with ``azimuth_gap``) the
        share of one-sided trials and the mean gap."""
        st = self.stats()
        out = st[[*self.keys, *schema.SUMMARY_KEYS]].copy()
        out["trials"] = out["trials"].astype(int)
        out["failed"] = out["failed"].astype(int)
        if "n_fixed" in out:
            out["n_fixed"] = pd.Series(
                [None if v < 0 else int(v) for v in out["n_fixed"]], dtype=object
            )
        names = list(dict.fromkeys(k for ex in self.extra.values() for k in ex))
        for name in names:
            if name in out.columns:
                continue
            out[name] = [
                self.extra.get((e, int(p)), {}).get(name)
                for e, p in zip(st["experiment"], st["point"], strict=True)
            ]
        for c in [*schema.percentile_keys(), "rmse_lo", "rmse_hi", *schema.EFFICIENCY_KEYS]:
            out[c] = st[c].to_numpy()
        if self.has_azimuth:
            out["one_sided"] = st["one_sided"].to_numpy()
            out["mean_azimuth_gap"] = st["mean_azimuth_gap"].to_numpy()
        for c in self.mean_columns:
            out[c] = st[c].to_numpy()
        return out

    def summary(self) -> dict[str, Any]:
        """``summary.json``'s content: ``config`` (name), ``groups`` (records) and, where
        groups share trials, ``paired`` (:meth:`paired_stats` records: a minus b)."""
        table = self.summary_groups()
        records = json.loads(table.to_json(orient="records", double_precision=15))
        out: dict[str, Any] = {"config": self.config.name, "groups": records}
        pst = self.paired_stats()
        if not pst.empty:
            out["paired"] = json.loads(pst.to_json(orient="records", double_precision=15))
        return out


#: Tasks per worker the pass in workers aims at: with fewer batches than that, batches
#: are read in parts (whose rows this process then reduces, a batch at a time).
TASKS_PER_WORKER = 4


def _pass_task(task: tuple[FileBatch, int, list[str], list[str]]) -> tuple[int, int, Any]:
    """A worker's share of the pass: read a planned batch and reduce it (``part`` -1), or
    read one part of a batch (its rows, as a table). None: the files do not match the
    run's records."""
    batch, part, keys, mean_columns = task
    table = read_batch(batch)
    if table is None:
        return batch.index, part, None
    if part >= 0:  # one buffer per column: cheap to send and to unpack
        return batch.index, part, table.combine_chunks()
    res = _reduce_batch(table, keys, mean_columns)
    release_memory()
    return batch.index, part, res


class _Replan(Exception):
    """The planned batches do not match the files: read the run the plain way."""


def _serial_partials(
    store: RunStore,
    cfg: RunConfig,
    cols: list[str],
    keys: list[str],
    row_filter: Any,
    batch_rows: int,
    records: dict[str, Any],
    text: list[str],
) -> Iterator[tuple[_Partial, bool]]:
    batches = iter_point_batches(
        store,
        cfg,
        cols,
        row_filter=row_filter,
        batch_rows=batch_rows,
        records=records,
        dictionary=text,
    )
    for batch in batches:
        yield _reduce_batch(batch.table, keys), batch.last


def _parallel_partials(
    plan: list[FileBatch], keys: list[str], executor: Any
) -> Iterator[tuple[_Partial, bool]]:
    """The planned batches reduced by ``executor``'s workers, in plan order (results that
    come early wait for their turn). With fewer batches than
    :data:`TASKS_PER_WORKER` per worker, the workers read the batches in parts and this
    process reduces each batch from its parts, in order: the same rows, the same sums."""
    means = list(schema.MEAN_COLUMNS)
    want = TASKS_PER_WORKER * max(1, int(executor.n_workers))
    per_batch = 1 if len(plan) >= want else -(-want // len(plan))
    tasks: list[tuple[FileBatch, int, list[str], list[str]]] = []
    n_parts: dict[int, int] = {}
    for b in plan:
        k = min(per_batch, len(b.slices))
        if k <= 1:
            tasks.append((b, -1, keys, means))
            continue
        n_parts[b.index] = k
        for j, idx in enumerate(np.array_split(np.arange(len(b.slices)), k)):
            tasks.append((b.part(idx.tolist()), j, keys, means))
    waiting: dict[int, _Partial] = {}
    pieces: dict[int, dict[int, pa.Table]] = {}
    nxt = 0
    for index, part, res in executor.map_unordered(_pass_task, tasks):
        if res is None:
            raise _Replan
        if part < 0:
            waiting[index] = res
        else:
            got = pieces.setdefault(index, {})
            got[part] = res
            if len(got) == n_parts[index]:
                del pieces[index]
                table = pa.concat_tables([got[j] for j in range(n_parts[index])])
                waiting[index] = _reduce_batch(table, keys, means)
        while nxt in waiting:
            yield waiting.pop(nxt), plan[nxt].last
            nxt += 1
    if nxt != len(plan):  # an executor that lost results
        raise _Replan


def _pairs_of_point(groups: dict[tuple, _Group], keys: list[str]) -> list[dict[str, Any]]:
    """Paired sums of the groups of one sweep point that share their trials.

    Groups pair up within the same values of every group column but
    :data:`PAIR_SIDES`. Compared: with the same solver and weights, two selectors other
    than ``fixed`` (a before b alphabetically), such a selector against the largest fixed
    N, and every fixed N against the largest (a minus b: the smaller N minus the largest);
    with the same selector, every two solver/weights. A group without a trial index or
    with a trial index twice (flight epochs) is not paired.
    """
    if any(k not in keys for k in PAIR_SIDES):
        return []
    side = [keys.index(k) for k in PAIR_SIDES]
    rest = [i for i in range(len(keys)) if i not in side]
    parts: dict[tuple, list[tuple[tuple, np.ndarray, np.ndarray]]] = {}
    for g in groups.values():
        if not g.trials:
            continue
        t = np.concatenate(g.trials)
        e = np.concatenate(g.errors)
        order = np.argsort(t, kind="stable")
        ts = t[order]
        if ts.size > 1 and np.any(ts[1:] == ts[:-1]):  # a trial twice: not pairable
            continue
        sk = tuple(g.key[i] for i in side)
        parts.setdefault(tuple(g.key[i] for i in rest), []).append((sk, ts, e[order]))
    out = []
    for pk, members in parts.items():
        members.sort(key=lambda m: (m[0][0] == "fixed", str(m[0][0]), m[0][1], *map(str, m[0][2:])))
        n_max: dict[tuple, Any] = {}
        for (sel, nf, sv, w), _, _ in members:
            if sel == "fixed":
                n_max[(sv, w)] = max(n_max.get((sv, w), nf), nf)
        for i, a in enumerate(members):
            for b in members[i + 1 :]:
                first, second = a, b
                ka, kb = a[0], b[0]
                if ka[2:] == kb[2:]:
                    top = n_max.get(ka[2:])
                    fa, fb = ka[0] == "fixed", kb[0] == "fixed"
                    if fb and kb[1] != top and (not fa or ka[1] != top):
                        continue
                    if fa and fb and ka[1] == top:
                        first, second = b, a
                elif ka[:2] != kb[:2]:
                    continue
                _, ia, ib = np.intersect1d(
                    first[1], second[1], assume_unique=True, return_indices=True
                )
                rec = {keys[j]: v for j, v in zip(rest, pk, strict=True)}
                for name, va, vb in zip(PAIR_SIDES, first[0], second[0], strict=True):
                    rec[f"{name}_a"], rec[f"{name}_b"] = va, vb
                sums = stats.paired_sums(first[2][ia], second[2][ib])
                rec.update(zip(stats.PAIRED_COLUMNS, sums, strict=True))
                out.append(rec)
    return out


def _accumulate(
    partials: Iterator[tuple[_Partial, bool]], exact_rows_per_point: int, keys: list[str]
) -> tuple[list[tuple], int, list[dict[str, Any]]]:
    done: list[tuple] = []
    pairs: list[dict[str, Any]] = []
    groups: dict[tuple, _Group] = {}
    rows_in_point = 0
    n_rows = 0
    for part, last in partials:
        _merge(part, groups)
        rows_in_point += part.rows
        n_rows += part.rows
        if rows_in_point > exact_rows_per_point:
            for g in groups.values():
                for acc in g.acc.values():
                    acc.to_sketch()
        if last:
            done += _finish_point(groups)
            pairs += _pairs_of_point(groups, keys)
            groups = {}
            rows_in_point = 0
    return done, n_rows, pairs


def _finish_point(
    groups: dict[tuple, _Group],
) -> list[tuple[tuple, np.ndarray, dict, np.ndarray, np.ndarray, np.ndarray]]:
    out = []
    probs = np.asarray(schema.CDF_PROBS)
    pct = np.asarray(schema.PERCENTILES, dtype=float) / 100.0
    for g in groups.values():
        q: dict[str, float] = {}
        a3 = g.acc["error_3d"]
        q["median"], q["p90"] = (float(x) for x in a3.quantiles([0.5, 0.9]))
        ar = g.acc["ratio"]
        q["ratio_median"] = float(ar.quantiles([0.5])[0])
        q["ratio_median_lo"], q["ratio_median_hi"] = ar.interval(0.5)
        for axis in ("h", "v"):
            acc = g.acc[f"error_{axis}"]
            vals = acc.quantiles(pct)
            for p, v in zip(schema.PERCENTILES, vals, strict=True):
                q[f"p{p}_{axis}"] = float(v)
            q[f"p90_{axis}_lo"], q[f"p90_{axis}_hi"] = acc.interval(0.9)
        for name, (total, count) in g.extra.items():
            q[f"mean_{name}"] = total / count if count else np.nan
        out.append(
            (
                g.key,
                g.moments,
                q,
                g.acc["error_h"].quantiles(probs),
                g.acc["error_v"].quantiles(probs),
                g.hist,
            )
        )
    return out


def collect(
    root: str | Path | RunStore,
    config: RunConfig | None = None,
    *,
    row_filter: Any = None,
    batch_rows: int = BATCH_ROWS,
    exact_rows_per_point: int = EXACT_ROWS_PER_POINT,
    executor: Any = None,
) -> RunResults:
    """Read a run directory once into a :class:`RunResults`.

    Parameters
    ----------
    root : path or RunStore
        A run directory.
    config : RunConfig, optional
        Its resolved config (read from the directory by default).
    row_filter : pyarrow.dataset.Expression, optional
        Only rows matching it enter (e.g. flight rows after a warm-up); default: the
        filters registered with :func:`hexloc.results.schema.register_row_filter`.
    batch_rows : int
        Rows read at once.
    exact_rows_per_point : int
        Rows of a sweep point up to which percentiles are exact (then a 0.1 % sketch).
    executor : hexloc.experiment.executors.Executor, optional
        With more than one worker (and no row filter), the workers read and reduce the
        batches (planned from the run's records, :func:`~hexloc.results.io.plan_batches`)
        and this process merges them in the plan's order: the same batches summed in the
        same order as a pass in this process, so the same digits whatever the workers.
        Workers must see the run directory; if the files do not match the records the
        pass is made here.

    Raises
    ------
    ValueError
        If ``root`` holds no run.
    """
    store = open_run(root)
    cfg = config if config is not None else store.read_config()
    manifest = store.read_manifest()
    records = manifest["chunks"]
    names = set(row_columns(store, records))
    keys = [k for k in [*schema.GROUP_COLUMNS, *schema.OPTIONAL_GROUP_COLUMNS] if k in names]
    if not keys:
        keys = list(schema.GROUP_COLUMNS)
    cols = [*keys, *schema.VALUE_COLUMNS, *schema.OPTIONAL_VALUE_COLUMNS, *schema.MEAN_COLUMNS]
    if "trial" in names:
        cols.append("trial")
    if row_filter is None:
        parts = [f(cfg, names) for f in schema.ROW_FILTERS]
        parts = [p for p in parts if p is not None]
        for p in parts:
            row_filter = p if row_filter is None else row_filter & p
    # Key texts as dictionaries where chunk files are large: no string per row to make
    # and hash (a tenth faster at 2,500 rows per file, a few % slower at 50).
    n_files = len({m["file"] for m in records.values()})
    n_stored = sum(m.get("rows", 0) for m in records.values())
    text = keys if n_files and n_stored >= DICTIONARY_MIN_ROWS * n_files else []
    args = (store, cfg, cols, keys, row_filter, batch_rows, records, text)
    plan = None
    if (
        row_filter is None
        and executor is not None
        and getattr(executor, "n_workers", 1) > 1
        and n_stored >= PARALLEL_MIN_ROWS
    ):
        plan = plan_batches(
            store, cfg, cols, records=records, batch_rows=batch_rows, dictionary=text
        )
    if plan:
        try:
            done, n_rows, pairs = _accumulate(
                _parallel_partials(plan, keys, executor), exact_rows_per_point, keys
            )
        except Exception:
            # Files that do not match the records, workers that cannot see the run
            # directory (a remote cluster) or went away: this process reads the rows
            # (and meets any error of its own again).
            done, n_rows, pairs = _accumulate(_serial_partials(*args), exact_rows_per_point, keys)
    else:
        done, n_rows, pairs = _accumulate(_serial_partials(*args), exact_rows_per_point, keys)
    axes: dict[tuple[str, int], dict[str, Any]] = {}
    extra: dict[tuple[str, int], dict[str, Any]] = {}
    for e in cfg.experiments:
        for p in sweep_points(cfg, e):
            axes[(e.name, p.index)] = dict(p.axes)
            extra[(e.name, p.index)] = dict(p.axis_columns())
    n_p = len(schema.CDF_PROBS)
    if done:
        table = pd.DataFrame([d[0] for d in done], columns=keys)
        mom = pd.DataFrame(np.stack([d[1] for d in done]), columns=stats.MOMENT_COLUMNS)
        means = sorted({k for d in done for k in d[2]} - set(_Q_COLUMNS))
        qs = pd.DataFrame([d[2] for d in done], columns=[*_Q_COLUMNS, *means])
        table = pd.concat([table, mom, qs], axis=1)
        # Experiments in config order, then the group keys (the order summary.json has).
        rank = {e.name: i for i, e in enumerate(cfg.experiments)}
        exp_rank = table["experiment"].map(rank).fillna(len(rank)) if "experiment" in table else 0
        order = (
            table.assign(_rank=exp_rank)
            .sort_values(["_rank", *keys], kind="stable")
            .index.to_numpy()
        )
        table = table.iloc[order].reset_index(drop=True)
        # Optional group and mean columns that no row of this run fills (a run without
        # flights stores ``tracker`` as nulls) are left out, as if the rows lacked them.
        for k in [k for k in schema.OPTIONAL_GROUP_COLUMNS if k in keys]:
            if (table[k].isin(["", -1]) | table[k].isna()).all():
                keys = [x for x in keys if x != k]
                table = table.drop(columns=k)
        empty = [m for m in means if not table[m].notna().any()]
        table = table.drop(columns=empty)
        means = [m for m in means if m not in empty]
        cdf_h = np.stack([d[3] for d in done])[order]
        cdf_v = np.stack([d[4] for d in done])[order]
        width = max(d[5].size for d in done)
        n_hist = np.stack([np.pad(d[5], (0, width - d[5].size)) for d in done])[order]
    else:
        means = []
        table = pd.DataFrame(columns=[*keys, *stats.MOMENT_COLUMNS, *_Q_COLUMNS])
        cdf_h = cdf_v = np.zeros((0, n_p))
        n_hist = np.zeros((0, 0), dtype=np.int64)
    return RunResults(
        config=cfg,
        manifest=manifest,
        keys=keys,
        table=table,
        cdf_h=cdf_h,
        cdf_v=cdf_v,
        n_hist=n_hist,
        axes=axes,
        extra=extra,
        has_azimuth="azimuth_gap" in names and bool(table["az_n"].sum() > 0) if done else False,
        mean_columns=means,
        n_rows=n_rows,
        root=store.root,
        paired=_paired_table(pairs, keys),
    )


def _paired_table(pairs: list[dict[str, Any]], keys: list[str]) -> pd.DataFrame:
    """:attr:`RunResults.paired` from the point's pair records (group-key order, the
    experiments as in the config since points come in that order)."""
    if not pairs:
        return pd.DataFrame()
    rest = [k for k in keys if k not in PAIR_SIDES]
    sides = [f"{k}_{s}" for s in ("a", "b") for k in PAIR_SIDES]
    df = pd.DataFrame(pairs)
    return df[[*[k for k in rest if k in df], *sides, *stats.PAIRED_COLUMNS]]


def summarize(store: RunStore | str | Path, config: RunConfig | None = None) -> dict[str, Any]:
    """``summary.json``'s content for a run: statistics per sweep point, selector and
    solver (:meth:`RunResults.summary`), from one streaming pass over the rows."""
    return collect(store, config).summary()


def summary_step(store: RunStore, config: RunConfig, executor: Any = None) -> dict[str, Any]:
    """The last step of a run (``hexloc.experiment.run(..., summarize=summary_step)``, as
    ``hexloc run`` does): the rows read once, by ``executor``'s workers where it has several,
    into ``store.results`` (kept for the figures and the report); returns ``summary.json``'s
    content."""
    store.results = collect(store, config, executor=executor)
    return store.results.summary()
