"""The run directory: constant work per chunk, resume from whatever is whole, and every
file-system fault or tampered record refused in one line with nothing stored lost."""

from __future__ import annotations

import errno
import json
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

import hexloc
from hexloc.experiment import ConfigError, RunStore, parse_config, run
from hexloc.experiment import store as store_mod
from hexloc.experiment import store_chunks as store_chunks_mod
from hexloc.experiment.executors import LocalExecutor
from hexloc.experiment.runner import RunWarning
from hexloc.experiment.store import StoreError, encode_table
from hexloc.results import summary_step
from tiny_run import TINY, rows, run_tiny, tiny

N_CHUNKS = 2 * 3 + 2 * 2  # tiny.toml: points x chunks of experiments a and b


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    """A finished tiny run, copied by the tests that damage it."""
    out = tmp_path_factory.mktemp("fin") / "run"
    run_tiny(out)
    return out


def _copy(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst)
    return dst


def _incomplete(finished: Path, dst: Path) -> Path:
    """A copy of a finished run as a killed run leaves it: header plus journal."""
    out = _copy(finished, dst)
    manifest = json.loads((out / "manifest.json").read_text())
    lines = [json.dumps({"key": k, **v}) + "\n" for k, v in sorted(manifest["chunks"].items())]
    (out / "chunks.jsonl").write_text("".join(lines))
    manifest.update(chunks={}, complete=False)
    (out / "manifest.json").write_text(json.dumps(manifest))
    (out / "summary.json").unlink()
    return out


class _Fault:
    """Make the n-th chunk file write (0-based) raise an OSError."""

    def __init__(self, monkeypatch, at: int, err: int) -> None:
        self.calls = 0
        real = store_chunks_mod.write_new

        def write(path, data, *, sync=False):
            if os.path.basename(path).startswith(".chunk-"):
                if self.calls == at:
                    self.calls += 1
                    raise OSError(err, os.strerror(err), str(path))
                self.calls += 1
            return real(path, data, sync=sync)

        monkeypatch.setattr(store_chunks_mod, "write_new", write)


# -- constant cost per chunk ---------------------------------------------------------------


@pytest.mark.slow
def test_work_per_chunk_does_not_grow_with_the_run(tmp_path, monkeypatch):
    """Bytes written and files touched per stored chunk are the same for the 1st and the
    500th chunk: the header is written once, the journal only appended to."""
    cfg = parse_config(tiny())
    store = RunStore(tmp_path / "run")
    store.open(cfg, resume=False)
    header = store.manifest_path.stat()
    data = encode_table(
        __import__("pyarrow").table({"trial": list(range(10)), "error_3d": [1.0] * 10})
    )
    written: list[int] = []
    real_write = os.write

    def counting_write(fd, b):
        written.append(len(b))
        return real_write(fd, b)

    monkeypatch.setattr(store_mod.os, "write", counting_write)
    per_chunk = []
    for c in range(500):
        written.clear()
        store.write_chunk(f"a/0000/{c:05d}", "a", 0, c, data, rows=10)
        per_chunk.append(sum(written))
    monkeypatch.undo()
    # The same bytes for every chunk (the key's digits have fixed width) ...
    assert len(set(per_chunk)) == 1
    assert per_chunk[0] == len(data) + len(store.journal_path.read_bytes().splitlines()[0]) + 1
    # ... and the header was never rewritten.
    after = store.manifest_path.stat()
    assert (after.st_ino, after.st_mtime_ns, after.st_size) == (
        header.st_ino,
        header.st_mtime_ns,
        header.st_size,
    )
    assert len(store.records()) == 500 and len(store.done()) == 500
    store.mark_complete()
    store.close()
    assert not store.journal_path.exists()
    assert len(json.loads(store.manifest_path.read_text())["chunks"]) == 500


@pytest.mark.parametrize("n", [0, 1, 3])
def test_manifest_text_is_the_indented_json_with_a_line_per_chunk(n):
    m = {
        "format": 3,
        "config_hash": "ab",
        "complete": False,
        "note": '\x00chunks\x00 and "chunks": {}',
        "chunks": {
            f"a/0000/{i:05d}": {"file": f"rows/a/point-0000/chunk-{i:05d}.parquet", "rows": 5}
            for i in range(n)
        },
    }
    text = store_mod.manifest_text(m)
    assert json.loads(text) == m
    lines = text.splitlines()
    assert sum('"rows":5' in ln for ln in lines) == n
    if n == 0:
        assert text == json.dumps(m, indent=1, sort_keys=True)


@pytest.mark.slow
def test_finished_run_layout_and_header(finished):
    names = {p.name for p in finished.iterdir()}
    assert names == {"config.toml", "manifest.json", ".lock", "rows", "summary.json"}
    m = json.loads((finished / "manifest.json").read_text())
    assert m["format"] == store_mod.STORE_FORMAT and m["complete"] is True
    assert m["hexloc_version"] == hexloc.__version__
    assert m["git_commit"] is None or len(m["git_commit"].split("-")[0]) == 40
    assert len(m["chunks"]) == N_CHUNKS
    for key, rec in m["chunks"].items():
        path = finished / rec["file"]
        assert path.stat().st_size == rec["bytes"]
        assert key.split("/")[0] == rec["file"].split("/")[1]


# -- resume sees exactly the whole chunks -----------------------------------------------


@pytest.mark.slow
def test_resume_ignores_a_torn_last_line_and_recomputes_its_chunk(finished, reference, tmp_path):
    out = _incomplete(finished, tmp_path / "run")
    journal = out / "chunks.jsonl"
    data = journal.read_bytes()
    journal.write_bytes(data[: len(data) - 20])  # the last record torn mid-line
    store = RunStore(out)
    done, problems = store.verify()
    assert len(done) == N_CHUNKS - 1 and problems == []
    run_tiny(out, resume=True)
    pd.testing.assert_frame_equal(rows(RunStore(out)), reference)
    assert len(RunStore(out).read_manifest()["chunks"]) == N_CHUNKS


@pytest.mark.parametrize("damage", ["delete", "truncate", "flip", "bad-line"])
@pytest.mark.slow
def test_resume_recomputes_a_missing_or_damaged_chunk_with_one_line(
    finished, reference, tmp_path, damage
):
    out = _incomplete(finished, tmp_path / "run")
    rec = json.loads((out / "chunks.jsonl").read_text().splitlines()[3])
    path = out / rec["file"]
    if damage == "delete":
        path.unlink()
    elif damage == "truncate":
        path.write_bytes(path.read_bytes()[:-100])
    elif damage == "flip":
        b = bytearray(path.read_bytes())
        b[len(b) // 2] ^= 0xFF
        path.write_bytes(bytes(b))
    else:
        lines = (out / "chunks.jsonl").read_text().splitlines(keepends=True)
        lines[3] = '{"key": "a/00'[:10] + "\n"
        (out / "chunks.jsonl").write_text("".join(lines))
    said: list[str] = []
    run_tiny(out, resume=True, notify=said.append)
    assert len(said) == 1 and "\n" not in said[0]
    if damage == "bad-line":
        assert "1 damaged line(s) ignored" in said[0]
    else:
        assert rec["file"] in said[0] and "computing it again" in said[0]
    pd.testing.assert_frame_equal(rows(RunStore(out)), reference)


@pytest.mark.slow
def test_resume_warns_by_default(finished, tmp_path):
    out = _incomplete(finished, tmp_path / "run")
    rec = json.loads((out / "chunks.jsonl").read_text().splitlines()[0])
    (out / rec["file"]).unlink()
    with pytest.warns(RunWarning, match="is missing; computing it again"):
        run_tiny(out, resume=True)


# -- chunks computed together share a file ------------------------------------------------


def _group_store(tmp_path: Path) -> tuple[RunStore, bytes]:
    import pyarrow as pa

    cfg = parse_config(tiny())
    store = RunStore(tmp_path / "run")
    store.open(cfg, resume=False)
    data = encode_table(pa.table({"trial": list(range(30)), "error_3d": [1.0] * 30}))
    return store, data


def test_chunks_stored_together_share_one_file_and_one_journal_line(tmp_path):
    store, data = _group_store(tmp_path)
    keys = ("a/0000/00001", "a/0000/00002", "a/0000/00003")
    store.write_chunks(keys, "a", 0, (1, 2, 3), data, rows=(10, 10, 10))
    lines = store.journal_path.read_bytes().splitlines()
    assert len(lines) == 1 and json.loads(lines[0])["keys"] == list(keys)
    recs = store.records()
    assert sorted(recs) == list(keys)
    assert {r["file"] for r in recs.values()} == {"rows/a/point-0000/chunk-00001-00003.parquet"}
    assert [r["rows"] for r in recs.values()] == [10, 10, 10]
    assert store.files() == [store.root / "rows/a/point-0000/chunk-00001-00003.parquet"]
    assert store.verify() == (set(keys), [])
    assert len(store.read_rows()) == 30
    # Compaction keeps a record per chunk, all naming the one file.
    store.mark_complete()
    store.close()
    m = json.loads(store.manifest_path.read_text())
    assert sorted(m["chunks"]) == list(keys)
    assert len(RunStore(store.root).files()) == 1


def test_chunks_stored_together_are_whole_or_absent_together(tmp_path):
    store, data = _group_store(tmp_path)
    store.write_chunk("a/0000/00000", "a", 0, 0, data, rows=30)
    store.write_chunks(("a/0000/00001", "a/0000/00002"), "a", 0, (1, 2), data, rows=(15, 15))
    journal = store.journal_path
    whole = journal.read_bytes()
    journal.write_bytes(whole[:-7])  # the group's line torn: neither chunk is recorded
    assert store.verify() == ({"a/0000/00000"}, [])
    journal.write_bytes(whole)
    (store.root / "rows/a/point-0000/chunk-00001-00002.parquet").unlink()
    done, problems = store.verify()
    assert done == {"a/0000/00000"} and len(problems) == 1
    assert "a/0000/00001..a/0000/00002 (2 chunks)" in problems[0] and "missing" in problems[0]
    store.close()


@pytest.mark.parametrize(
    ("chunks", "ok"), [((1, 2), True), ((1, 3), False), ((2, 1), False), ((), False)]
)
def test_chunks_stored_together_must_be_consecutive(tmp_path, chunks, ok):
    store, data = _group_store(tmp_path)
    keys = tuple(f"a/0000/{c:05d}" for c in chunks)
    if ok:
        store.write_chunks(keys, "a", 0, chunks, data, rows=(15,) * len(chunks))
    else:
        with pytest.raises(ValueError, match=r"consecutive|one key"):
            store.write_chunks(keys, "a", 0, chunks, data, rows=(15,) * len(chunks))
    store.close()


@pytest.mark.slow
def test_a_record_naming_a_group_file_around_another_chunk_is_refused(finished, tmp_path):
    out = _copy(finished, tmp_path / "run")
    m = json.loads((out / "manifest.json").read_text())
    m["chunks"]["a/0000/00000"]["file"] = "rows/a/point-0000/chunk-00001-00002.parquet"
    (out / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(StoreError, match="or a file of chunks around it"):
        RunStore(out).files()


@pytest.mark.slow
def test_grouping_of_chunks_changes_no_row_and_no_summary(tmp_path, monkeypatch):
    from hexloc.experiment import runner as runner_mod

    cfg = parse_config(tiny(trials=200, chunk_size=10))  # 20 chunks per point of a
    run(cfg, tmp_path / "grouped", executor=LocalExecutor(1), summarize=summary_step)
    monkeypatch.setattr(runner_mod, "BATCH_CHUNKS", 1)
    run(cfg, tmp_path / "single", executor=LocalExecutor(1), summarize=summary_step)
    grouped, single = RunStore(tmp_path / "grouped"), RunStore(tmp_path / "single")
    assert len(grouped.files()) < len(single.files()) == 2 * 20 + 2 * 4
    assert len(grouped.records()) == len(single.records())
    pd.testing.assert_frame_equal(rows(grouped), rows(single))
    # Files hold the rows in chunk order, so even the unsorted row streams agree.
    pd.testing.assert_frame_equal(grouped.read_rows(), single.read_rows())
    summary = [(tmp_path / d / "summary.json").read_text() for d in ("grouped", "single")]
    assert summary[0] == summary[1]


@pytest.mark.slow
def test_completion_removes_row_files_no_record_names(finished, reference, tmp_path):
    out = _incomplete(finished, tmp_path / "run")
    stray = out / "rows/a/point-0000/chunk-00097-00098.parquet"  # no such chunks
    stray.write_bytes((out / "rows/a/point-0000").iterdir().__next__().read_bytes())
    partial = out / "rows/a/point-0000/.chunk-00001.parquet.123-4.tmp"
    partial.write_bytes(b"PAR1")
    run_tiny(out, resume=True)
    assert not stray.exists() and not partial.exists()
    pd.testing.assert_frame_equal(rows(RunStore(out)), reference)
    on_disk = {p.relative_to(out).as_posix() for p in (out / "rows").rglob("*") if p.is_file()}
    named = {r["file"] for r in RunStore(out).read_manifest()["chunks"].values()}
    assert on_disk == named


# -- tampered manifests --------------------------------------------------------------------


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda m: m.update(chunks=[]), r"'chunks' must be a dict \(got \[\]\)"),
        (lambda m: m.update(complete="yes"), r"'complete' must be a bool"),
        (lambda m: m.pop("config_hash"), r"no 'config_hash'"),
        (
            lambda m: m["chunks"]["a/0000/00000"].update(file="/etc/passwd"),
            r"file '/etc/passwd' is not 'rows/a/point-0000/chunk-00000.parquet'",
        ),
        (
            lambda m: m["chunks"]["a/0000/00000"].update(file="../x"),
            r"file '../x' is not",
        ),
        (
            lambda m: m["chunks"].update({"../../etc/0000/00000": {"file": "x"}}),
            r"chunk key '../../etc/0000/00000' is not",
        ),
        (lambda m: m["chunks"]["a/0000/00000"].update(rows=-1), r"rows must be an integer"),
    ],
)
@pytest.mark.slow
def test_tampered_manifest_is_refused_in_one_line(finished, tmp_path, edit, match):
    out = _copy(finished, tmp_path / "run")
    m = json.loads((out / "manifest.json").read_text())
    edit(m)
    (out / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(StoreError, match=match) as info:
        run_tiny(out, resume=True)
    assert "\n" not in str(info.value) and "tampered" in str(info.value)
    # Readers refuse it too, and nothing was changed or removed.
    with pytest.raises(StoreError, match="tampered"):
        RunStore(out).files()
    assert json.loads((out / "manifest.json").read_text()) == m


@pytest.mark.slow
def test_tampered_journal_line_is_refused(finished, tmp_path):
    out = _incomplete(finished, tmp_path / "run")
    with open(out / "chunks.jsonl", "a") as f:
        f.write(json.dumps({"key": "a/0000/00009", "file": "/etc/passwd", "rows": 1}) + "\n")
    with pytest.raises(StoreError, match="'/etc/passwd' is not"):
        run_tiny(out, resume=True)


@pytest.mark.slow
def test_manifest_that_is_not_json_is_one_line(finished, tmp_path):
    out = _copy(finished, tmp_path / "run")
    (out / "manifest.json").write_text("{not json")
    with pytest.raises(ConfigError, match="unreadable manifest") as info:
        run_tiny(out, resume=True)
    assert "\n" not in str(info.value)


# -- the lock ------------------------------------------------------------------------------


@pytest.mark.slow
def test_second_process_is_refused_with_the_folder_and_pid(finished, tmp_path):
    out = _incomplete(finished, tmp_path / "run")
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import fcntl, os, sys, time\n"
            "fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT)\n"
            "fcntl.flock(fd, fcntl.LOCK_EX)\n"
            "os.ftruncate(fd, 0); os.write(fd, str(os.getpid()).encode())\n"
            "print('locked', flush=True); time.sleep(60)\n",
            str(out / ".lock"),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "locked"
        before = sorted(p.name for p in out.rglob("*"))
        with pytest.raises(StoreError) as info:
            run_tiny(out, resume=True)
        msg = str(info.value)
        assert "\n" not in msg and str(out) in msg and f"pid {holder.pid}" in msg
        with pytest.raises(StoreError, match="in use by another hexloc process"):
            RunStore(out).check(parse_config(tiny()), resume=True)
        cli = subprocess.run(
            [sys.executable, "-m", "hexloc", "run", str(TINY), "--out", str(out), "--resume"],
            capture_output=True,
            text=True,
            timeout=120,
        )
        lines = [ln for ln in cli.stderr.splitlines() if ln.strip()]
        assert cli.returncode == 2 and len(lines) == 1, cli.stderr
        assert lines[0].startswith("hexloc: error:") and f"pid {holder.pid}" in lines[0]
        assert sorted(p.name for p in out.rglob("*")) == before
    finally:
        holder.kill()
        holder.wait()
        holder.stdout.close()
    # Once the holder is gone, the run resumes.
    run_tiny(out, resume=True)
    assert RunStore(out).read_manifest()["complete"]


# -- disk full, read-only, permission ------------------------------------------------------


@pytest.mark.parametrize("err", [errno.ENOSPC, errno.EROFS, errno.EACCES])
@pytest.mark.slow
def test_write_fault_is_one_line_keeps_stored_chunks_and_resumes(
    reference, tmp_path, monkeypatch, err
):
    out = tmp_path / "run"
    _Fault(monkeypatch, at=4, err=err)
    with pytest.raises(StoreError) as info:
        run_tiny(out)
    msg = str(info.value)
    assert "\n" not in msg and os.strerror(err) in msg and "--resume" in msg
    monkeypatch.undo()
    store = RunStore(out)
    recs = store.records()
    assert len({r["file"] for r in recs.values()}) == 4  # the four files stored before it
    assert store.done() == set(recs)
    assert not list(out.rglob("*.tmp"))
    run_tiny(out, resume=True)
    pd.testing.assert_frame_equal(rows(RunStore(out)), reference)


def test_failed_run_that_stored_nothing_leaves_no_folder(tmp_path, monkeypatch):
    out = tmp_path / "new" / "deeper" / "run"
    _Fault(monkeypatch, at=0, err=errno.ENOSPC)
    with pytest.raises(StoreError, match="No space left on device"):
        run_tiny(out)
    assert not (tmp_path / "new").exists()  # every folder this run created is gone


def test_failed_run_in_an_existing_empty_folder_leaves_it_empty(tmp_path, monkeypatch):
    out = tmp_path / "given"
    out.mkdir()
    (tmp_path / "sibling.txt").write_text("keep")
    _Fault(monkeypatch, at=0, err=errno.EROFS)
    with pytest.raises(StoreError, match="Read-only file system"):
        run_tiny(out)
    assert out.is_dir() and list(out.iterdir()) == []
    assert (tmp_path / "sibling.txt").read_text() == "keep"


def test_interrupt_before_any_chunk_leaves_no_folder(tmp_path):
    out = tmp_path / "run"

    def progress(done: int, total: int, skipped: bool = False) -> None:
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_tiny(out, progress=progress)
    assert not out.exists()


@pytest.mark.slow
def test_interrupted_resume_of_a_complete_run_leaves_no_journal(finished, tmp_path):
    """A signal (SIGINT, or SIGTERM, which the CLI turns into the same interrupt) during
    ``--resume`` of a run that is already complete: the run stays as it was, with no
    ``chunks.jsonl`` (the journal is made only when a chunk is stored)."""
    out = _copy(finished, tmp_path / "run")
    before = json.loads((out / "manifest.json").read_text())
    calls = []

    def progress(done: int, total: int, skipped: bool = False) -> None:
        calls.append(done)
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_tiny(out, resume=True, progress=progress)
    assert calls, "the resume reported progress, so the interrupt came during it"
    assert not (out / "chunks.jsonl").exists()
    assert json.loads((out / "manifest.json").read_text())["complete"] is True
    assert RunStore(out).records() == before["chunks"]


@pytest.mark.slow
def test_an_empty_journal_is_removed_when_the_store_closes(finished, tmp_path):
    out = _copy(finished, tmp_path / "run")
    (out / "chunks.jsonl").write_bytes(b"")  # as an earlier version left it
    store = RunStore(out)
    store.open(parse_config(tiny()), resume=True)
    store.close()
    assert not (out / "chunks.jsonl").exists()


@pytest.mark.slow
def test_failed_resume_leaves_the_run_as_it_was(finished, tmp_path, monkeypatch):
    out = _incomplete(finished, tmp_path / "run")
    rec = json.loads((out / "chunks.jsonl").read_text().splitlines()[0])
    (out / rec["file"]).unlink()
    _Fault(monkeypatch, at=0, err=errno.ENOSPC)
    with pytest.raises(StoreError):
        run_tiny(out, resume=True, notify=print)
    lost = [k for k, r in RunStore(out).records().items() if r["file"] == rec["file"]]
    assert len(RunStore(out).done()) == N_CHUNKS - len(lost)  # only the deleted file's


def test_empirical_cycle_is_refused_before_anything_is_written(tmp_path):
    data = tiny()
    data["experiments"][0]["sweep"] = {"spacing": [60.0]}
    data["experiments"][0]["selectors"].append({"name": "empirical", "source": "b"})
    data["experiments"][1]["selectors"].append({"name": "fixed", "n": [4]})
    out = tmp_path / "run"
    with pytest.raises(ConfigError, match="cycle"):
        run(parse_config(data), out, executor=LocalExecutor(1), summarize=summary_step)
    assert not out.exists()


# -- permissions and versions ---------------------------------------------------------------


@pytest.mark.parametrize("umask", [0o022, 0o027])
@pytest.mark.slow
def test_results_respect_the_umask(tmp_path, umask):
    old = os.umask(umask)
    try:
        out = tmp_path / "run"
        run(parse_config(tiny(trials=20)), out, executor=LocalExecutor(1), summarize=summary_step)
    finally:
        os.umask(old)
    files = [p for p in out.rglob("*") if p.is_file()]
    assert {p.name for p in files} >= {"config.toml", "manifest.json", "summary.json"}
    assert any(p.suffix == ".parquet" for p in files)
    for p in files:
        assert p.stat().st_mode & 0o777 == 0o666 & ~umask, p


@pytest.mark.slow
def test_resume_after_a_version_change_needs_consent(finished, reference, tmp_path):
    out = _incomplete(finished, tmp_path / "run")
    m = json.loads((out / "manifest.json").read_text())
    m["hexloc_version"] = "0.0.1"
    (out / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(ConfigError, match=r"written by hexloc 0.0.1.*--allow-version-change"):
        run_tiny(out, resume=True)
    run_tiny(out, resume=True, allow_version_change=True)
    m = json.loads((out / "manifest.json").read_text())
    assert m["hexloc_version"] == "0.0.1" and m["complete"]
    assert m["resumed_by"][0]["hexloc_version"] == hexloc.__version__
    pd.testing.assert_frame_equal(rows(RunStore(out)), reference)


@pytest.mark.slow
def test_cli_resume_version_consent_and_recompute_warning(finished, tmp_path):
    out = _incomplete(finished, tmp_path / "run")
    m = json.loads((out / "manifest.json").read_text())
    m["hexloc_version"] = "0.0.1"
    (out / "manifest.json").write_text(json.dumps(m))
    rec = json.loads((out / "chunks.jsonl").read_text().splitlines()[2])
    (out / rec["file"]).unlink()
    cmd = [sys.executable, "-m", "hexloc", "run", str(TINY), "--out", str(out), "--resume"]
    cmd += ["--workers", "1", "--no-figures"]

    def stderr_lines(proc):
        return [ln for ln in proc.stderr.replace("\r", "\n").splitlines() if "hexloc:" in ln]

    refused = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert refused.returncode == 2
    assert [ln.split(":")[1] for ln in stderr_lines(refused)] == [" error"]
    assert "--allow-version-change" in refused.stderr
    ok = subprocess.run(
        [*cmd, "--allow-version-change"], capture_output=True, text=True, timeout=300
    )
    assert ok.returncode == 0, ok.stderr
    (line,) = stderr_lines(ok)
    assert line.startswith("hexloc: warning:") and "is missing; computing it again" in line
    assert len(RunStore(out).done()) == N_CHUNKS


def test_a_run_of_too_many_chunks_is_refused_up_front(tmp_path):
    out = tmp_path / "run"
    # Within the config's own bounds on trials and planned rows, but too many chunks.
    cfg = parse_config(tiny(trials=5 * 10**7, chunk_size=10))
    with pytest.raises(ConfigError, match=r"the run has 10,000,008 chunks") as info:
        run(cfg, out, executor=LocalExecutor(1), summarize=summary_step)
    assert "\n" not in str(info.value) and not out.exists()


@pytest.mark.slow
def test_lock_file_that_cannot_be_written_is_one_line(finished, tmp_path, monkeypatch):
    out = _incomplete(finished, tmp_path / "run")
    real_open = os.open

    def ro_open(path, flags, *args):
        if str(path).endswith(".lock"):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(path))
        return real_open(path, flags, *args)

    monkeypatch.setattr(store_mod.os, "open", ro_open)
    with pytest.raises(StoreError, match=r"cannot lock the run directory \(Read-only") as info:
        run_tiny(out, resume=True)
    monkeypatch.undo()
    assert "\n" not in str(info.value)
    assert len(RunStore(out).done()) == N_CHUNKS  # the stored run is untouched
