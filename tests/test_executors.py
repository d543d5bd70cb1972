"""Executors under faults: signals, killed parents and workers, Dask security and a lost
scheduler. Each fault ends with one line, keeps every stored chunk and leaves no process."""

from __future__ import annotations

import os
import pickle
import signal
import socket
import ssl
import subprocess
import sys
import time
import zlib
from pathlib import Path

import pandas as pd
import psutil
import pyarrow as pa
import pytest

from hexloc.experiment import RunStore, parse_config, run
from hexloc.experiment.executors import DaskExecutor, ExecutorError, LocalExecutor
from hexloc.experiment.runner import (
    BATCH_CHUNKS,
    BATCH_COST,
    _batches,
    _cost,
    plan,
    run_task,
    run_tasks,
)
from hexloc.results import summary_step
from tiny_run import TINY, rows, tiny

#: How long processes may take to go after their parent is killed [s] (the watchdog
#: checks every 0.2 s; PR_SET_PDEATHSIG is immediate).
GONE_WITHIN = 5.0
#: Upper bound on a pickled task [bytes]: a chunk's description, no arrays or tables.
MAX_TASK_BYTES = 4096


def _long_config(tmp_path: Path) -> Path:
    """The tiny config with many small chunks: long enough to be interrupted (tens of
    seconds; 4,000 trials took under 3 s once chunks were computed together, and a
    signal could come after the run had ended)."""
    path = tmp_path / "long.toml"
    text = TINY.read_text().replace("trials = 60", "trials = 40000")
    path.write_text(text.replace("chunk_size = 20", "chunk_size = 10"))
    return path


def _sigint_default() -> None:
    """In the child: SIGINT to its default, which a shell that starts a job in the
    background sets to ignored (Python then never raises KeyboardInterrupt)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start(tmp_path: Path, out: Path, *extra: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "hexloc", "run", str(_long_config(tmp_path)), "--out", str(out)]
    return subprocess.Popen(
        [*cmd, "--no-figures", *extra],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group, as a shell job has
        preexec_fn=_sigint_default,
        env={**os.environ, "COLUMNS": "200"},
    )


def _wait_for_chunks(proc: subprocess.Popen, out: Path, n: int = 2, timeout: float = 180) -> None:
    journal = out / "chunks.jsonl"
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        if journal.exists() and journal.read_bytes().count(b"\n") >= n:
            return
        time.sleep(0.05)
    _reap(proc)
    pytest.fail(f"no {n} chunks stored in time (exit {proc.poll()})")


def _reap(proc: subprocess.Popen) -> None:
    proc.kill()
    proc.wait(30)
    if proc.stderr is not None and not proc.stderr.closed:
        proc.stderr.close()


def _gone(pids: list[int], within: float = GONE_WITHIN) -> list[int]:
    deadline = time.monotonic() + within
    alive = pids
    while alive and time.monotonic() < deadline:
        alive = [p for p in alive if psutil.pid_exists(p) and _not_zombie(p)]
        time.sleep(0.05)
    return alive


def _not_zombie(pid: int) -> bool:
    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def _error_lines(stderr: str) -> list[str]:
    """Non-empty stderr lines that are not the progress bar."""
    lines = [ln.strip() for ln in stderr.replace("\r", "\n").splitlines() if ln.strip()]
    return [ln for ln in lines if not ln.startswith("tiny ")]


# -- tasks are small, results are bytes ---------------------------------------------------


@pytest.mark.slow
def test_tasks_are_small_and_results_are_parquet_bytes(reference):
    cfg = parse_config(tiny())
    tasks = plan(cfg, cfg.experiments[0])
    assert len(pickle.dumps(tasks[0])) < MAX_TASK_BYTES
    res = run_task(tasks[0])
    assert isinstance(res.data, bytes) and res.data[:4] == b"PAR1"
    assert zlib.crc32(res.data) == res.crc32
    assert res.table.num_rows == res.n_rows
    # A batch of consecutive chunks of one point is simulated as one batch and comes back
    # as one result holding exactly the single tasks' rows, chunk by chunk, in order.
    batch = run_tasks(tuple(tasks[:3]))
    singles = [run_task(t) for t in tasks[:3]]
    assert len(batch) == 1
    (group,) = batch
    assert group.keys == tuple(t.key for t in tasks[:3])
    assert group.chunks == (0, 1, 2)
    assert group.chunk_rows == tuple(r.n_rows for r in singles)
    assert group.n_trials == sum(t.spec.n_trials for t in tasks[:3])
    assert zlib.crc32(group.data) == group.crc32
    assert group.table.equals(pa.concat_tables([r.table for r in singles]))


def test_a_batch_across_points_gives_one_result_per_point_with_the_same_rows():
    cfg = parse_config(tiny(trials=40, chunk_size=10))
    tasks = plan(cfg, cfg.experiments[0])  # 2 points x 4 chunks
    mixed = (tasks[2], tasks[3], tasks[4], tasks[0])  # point 0: 2, 3; point 1: 0; point 0: 0
    out = run_tasks(mixed)
    assert [r.keys for r in out] == [
        (tasks[2].key, tasks[3].key),
        (tasks[4].key,),
        (tasks[0].key,),
    ]
    for r in out:
        alone = pa.concat_tables([run_task(t).table for t in tasks if t.key in r.keys])
        assert r.table.equals(alone)


def test_a_small_run_computes_in_this_process_with_the_same_rows_and_summary(reference, tmp_path):
    """A local executor with ``inline_small`` (the command line's) starts no workers for a
    run of little work; the rows and the summary are those of the workers'."""
    cfg = parse_config(tiny())
    inline, pool = LocalExecutor(2, inline_small=True), LocalExecutor(2)
    try:
        a = run(cfg, tmp_path / "inline", executor=inline, summarize=summary_step)
        assert inline._pool is None
        b = run(cfg, tmp_path / "pool", executor=pool, summarize=summary_step)
        assert pool._pool is not None
    finally:
        inline.close()
        pool.close()
    pd.testing.assert_frame_equal(rows(a), reference)
    pd.testing.assert_frame_equal(rows(b), reference)
    assert (a.root / "summary.json").read_bytes() == (b.root / "summary.json").read_bytes()


def test_batches_keep_every_chunk_once_and_balance_load():
    cfg = parse_config(tiny(trials=400, chunk_size=10))
    tasks = plan(cfg, cfg.experiments[0])  # 2 points x 40 chunks
    batches = list(_batches(tasks, 2))
    assert [t.key for b in batches for t in b] == [t.key for t in tasks]
    sizes = [len(b) for b in batches]
    assert max(sizes) <= BATCH_CHUNKS and len(batches) >= 8
    assert all(len(b) == 1 or sum(_cost(t) for t in b) <= BATCH_COST for b in batches)
    # Guided: a submission takes at most half of what is left per worker, so they shrink
    # to single chunks at the end and no worker waits on a large last one.
    left = len(tasks)
    for n in sizes:
        assert n <= max(1, left // 4)
        left -= n
    assert sizes[-4:] == [1, 1, 1, 1]
    assert sizes == sorted(sizes, reverse=True)
    assert list(_batches(tasks[:3], 2)) == [(t,) for t in tasks[:3]]


# -- local workers ---------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("executor", ["local", "dask"])
def test_kill_9_of_the_parent_leaves_no_worker(tmp_path, executor):
    out = tmp_path / "run"
    proc = _start(tmp_path, out, "--executor", executor, "--workers", "2")
    try:
        _wait_for_chunks(proc, out)
        workers = [c.pid for c in psutil.Process(proc.pid).children(recursive=True)]
        assert len(workers) >= 2
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
        assert _gone(workers) == []
    finally:
        _reap(proc)
    # The killed run stays resumable: its lock died with it.
    store = RunStore(out)
    assert not store.read_manifest()["complete"] and store.done()


def _group_interrupt_gives_one_line(tmp_path, sig, args, timeout):
    """Send ``sig`` to the run's process group once chunks are stored: one error line,
    exit 128 + sig, no worker left, the stored chunks kept."""
    out = tmp_path / "run"
    proc = _start(tmp_path, out, *args)
    try:
        _wait_for_chunks(proc, out)
        workers = [c.pid for c in psutil.Process(proc.pid).children(recursive=True)]
        os.killpg(proc.pid, sig)
        _, err = proc.communicate(timeout=timeout)
    finally:
        _reap(proc)
    assert proc.returncode == 128 + sig, err
    assert "Traceback" not in err
    lines = _error_lines(err)
    assert len(lines) == 1, err
    assert lines[0].startswith(f"hexloc: error: interrupted by {signal.Signals(sig).name}; ")
    assert f"rerun with --resume --out {out}" in lines[0]
    assert _gone(workers) == []
    assert len(RunStore(out).done()) >= 2


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_to_the_process_group_gives_one_line(tmp_path, sig):
    _group_interrupt_gives_one_line(tmp_path, sig, ("--workers", "2"), timeout=60)


def test_terminate_leaves_no_pool_manager_thread_for_exit_to_race():
    """terminate() joins the pool's manager thread (shutdown() forgets it): at interpreter
    exit no manager is still closing its pipes while exit wakes it (a rare "Exception
    ignored ... Bad file descriptor" traceback after Ctrl-C or SIGTERM)."""
    import threading
    from concurrent.futures.process import _ExecutorManagerThread

    ex = LocalExecutor(2)
    it = ex.map_unordered(abs, range(-8, 0))
    assert next(it) > 0
    assert any(isinstance(t, _ExecutorManagerThread) for t in threading.enumerate())
    ex.terminate()
    assert not any(isinstance(t, _ExecutorManagerThread) for t in threading.enumerate())


@pytest.mark.slow
def test_a_dead_local_worker_ends_the_run_in_one_line_and_resume_completes(reference, tmp_path):
    out = tmp_path / "run"
    cfg = parse_config(tiny(chunk_size=10))
    ex = LocalExecutor(2)
    killed = []

    def progress(done: int, total: int, skipped: bool = False) -> None:
        if done and not killed:
            pid = next(iter(ex._pool._processes))
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

    with pytest.raises(ExecutorError, match="a worker process died") as info:
        run(cfg, out, executor=ex, progress=progress, summarize=summary_step)
    ex.terminate()
    assert "\n" not in str(info.value)
    stored = RunStore(out).done()
    assert stored  # nothing stored is lost
    run(cfg, out, executor=LocalExecutor(1), resume=True, summarize=summary_step)
    pd.testing.assert_frame_equal(rows(RunStore(out)), reference)


# -- Dask ------------------------------------------------------------------------------


def _listening_ports(pids: list[int]) -> set[int]:
    ports = set()
    for pid in pids:
        for c in psutil.Process(pid).net_connections(kind="inet"):
            if c.status == psutil.CONN_LISTEN:
                ports.add(c.laddr.port)
    return ports


def _speaks_http(port: int) -> bool:
    with socket.create_connection(("127.0.0.1", port), timeout=5) as s:
        s.sendall(b"GET / HTTP/1.0\r\nHost: localhost\r\n\r\n")
        s.settimeout(5)
        try:
            data = s.recv(64)
        except (TimeoutError, OSError):
            return False
    return data.startswith(b"HTTP/")


@pytest.mark.slow
def test_local_dask_cluster_is_tls_only_without_http(tmp_path):
    with DaskExecutor(workers=1) as ex:
        info = ex._client.scheduler_info()
        addresses = [info["address"], *info["workers"]]
        addresses += [w["nanny"] for w in info["workers"].values() if w.get("nanny")]
        assert all(a.startswith("tls://127.0.0.1:") for a in addresses), addresses
        comm_ports = {int(a.rsplit(":", 1)[1]) for a in addresses}
        pids = [os.getpid(), *ex._client.run(os.getpid).values()]
        ports = _listening_ports(pids)
        assert ports == comm_ports  # no dashboard, no metrics or health endpoint
        assert not any(_speaks_http(p) for p in ports)
        # More tasks than are kept in flight: every one comes back once.
        assert sorted(ex.map_unordered(abs, range(-40, 0))) == list(range(1, 41))
        # A client without the run's credentials is turned away.
        with socket.create_connection(("127.0.0.1", min(comm_ports)), timeout=5) as s:
            ctx = ssl.create_default_context()
            with pytest.raises(ssl.SSLError):
                ctx.wrap_socket(s, server_hostname="localhost").do_handshake()


@pytest.mark.slow
def test_tls_scheduler_without_credentials_is_one_line(monkeypatch):
    for v in ("CA_FILE", "CLIENT__CERT", "CLIENT__KEY"):
        monkeypatch.delenv(f"DASK_DISTRIBUTED__COMM__TLS__{v}", raising=False)
    with pytest.raises(ValueError, match="DASK_DISTRIBUTED__COMM__TLS__CA_FILE") as info:
        DaskExecutor("tls://127.0.0.1:1")
    assert "\n" not in str(info.value)


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupt_under_dask_gives_one_line_and_no_worker_traceback(tmp_path, sig):
    args = ("--executor", "dask", "--workers", "2")
    _group_interrupt_gives_one_line(tmp_path, sig, args, timeout=90)


@pytest.mark.slow
def test_vanished_dask_scheduler_is_one_line_and_the_run_resumes(reference, tmp_path):
    port = _free_port()
    env = {**os.environ, "DASK_DISTRIBUTED__LOGGING__DISTRIBUTED": "critical"}
    bin_dir = Path(sys.executable).parent
    sched = subprocess.Popen(
        [
            str(bin_dir / "dask"),
            "scheduler",
            "--host",
            "127.0.0.1",
            "--port",
            str(port),
            "--no-dashboard",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=env,
    )
    addr = f"tcp://127.0.0.1:{port}"
    worker = subprocess.Popen(
        [str(bin_dir / "dask"), "worker", addr, "--nthreads", "1", "--no-dashboard"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=env,
    )
    out = tmp_path / "run"
    try:
        ex = _connect(addr)
        killed = []

        def progress(done: int, total: int, skipped: bool = False) -> None:
            if done and not killed:
                sched.kill()
                killed.append(True)

        with pytest.raises(ExecutorError, match="went away") as info:
            run(
                parse_config(tiny(chunk_size=10)),
                out,
                executor=ex,
                progress=progress,
                summarize=summary_step,
            )
        assert "\n" not in str(info.value)
        ex.terminate()
    finally:
        sched.kill()
        worker.kill()
        worker.wait(30)
    assert RunStore(out).done()
    run(
        parse_config(tiny(chunk_size=10)),
        out,
        executor=LocalExecutor(1),
        resume=True,
        summarize=summary_step,
    )
    pd.testing.assert_frame_equal(rows(RunStore(out)), reference)


@pytest.mark.slow
def test_external_tls_scheduler_with_credentials_from_the_environment(
    reference, tmp_path, monkeypatch
):
    from distributed.security import Security

    sec = Security.temporary()
    files = {}
    for name, pem in (
        ("ca", sec.tls_ca_file),
        ("cert", sec.tls_scheduler_cert),
        ("key", sec.tls_scheduler_key),
    ):
        files[name] = tmp_path / f"{name}.pem"
        files[name].write_text(pem)
    tls = ["--tls-ca-file", str(files["ca"]), "--tls-cert", str(files["cert"])]
    tls += ["--tls-key", str(files["key"])]
    port = _free_port()
    bin_dir = Path(sys.executable).parent
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    cmd = [str(bin_dir / "dask"), "scheduler", "--protocol", "tls", "--host", "127.0.0.1"]
    sched = subprocess.Popen([*cmd, "--port", str(port), "--no-dashboard", *tls], **quiet)
    addr = f"tls://127.0.0.1:{port}"
    worker = subprocess.Popen(
        [str(bin_dir / "dask"), "worker", addr, "--nthreads", "1", "--no-dashboard", *tls],
        **quiet,
    )
    monkeypatch.setenv("DASK_DISTRIBUTED__COMM__TLS__CA_FILE", str(files["ca"]))
    monkeypatch.setenv("DASK_DISTRIBUTED__COMM__TLS__CLIENT__CERT", str(files["cert"]))
    monkeypatch.setenv("DASK_DISTRIBUTED__COMM__TLS__CLIENT__KEY", str(files["key"]))
    import dask

    dask.config.refresh()
    out = tmp_path / "run"
    try:
        ex = _connect(addr)
        with ex:
            run(parse_config(tiny(chunk_size=30)), out, executor=ex, summarize=summary_step)
    finally:
        for p in (worker, sched):
            p.kill()
            p.wait(30)
        monkeypatch.undo()
        dask.config.refresh()
    pd.testing.assert_frame_equal(rows(RunStore(out)), reference)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _connect(addr: str) -> DaskExecutor:
    deadline = time.monotonic() + 60
    while True:
        try:
            ex = DaskExecutor(addr)
        except ValueError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.5)
            continue
        if ex._client.scheduler_info().get("workers"):
            return ex
        ex.close()
        time.sleep(0.5)


def test_local_dask_cluster_that_cannot_start_is_one_line(monkeypatch):
    from hexloc.experiment import executors

    def fail(n):
        raise RuntimeError("Nanny failed to start.\nworker process died")

    monkeypatch.setattr(executors, "_local_cluster", fail)
    with pytest.raises(ExecutorError, match="cannot start the local Dask cluster") as info:
        DaskExecutor(workers=1)
    assert "\n" not in str(info.value)
