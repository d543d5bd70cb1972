"""Figure workers: parallel drawing writes what serial drawing writes; failures in a worker
give one error and never a half-written file; early calls; the calling process writes."""

from __future__ import annotations

import errno
import io
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import matplotlib.pyplot as plt
import pytest
from PIL import Image

from hexloc import cli, render
from hexloc.experiment import RunStore, load_config
from hexloc.experiment.executors import LocalExecutor
from hexloc.experiment.runner import run
from hexloc.render import _jobs, _pool, _sink, figures_model, figures_run
from hexloc.render._pool import SHARED, Call, FigureWorkers, RenderError
from hexloc.results import collect

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory) -> Path:
    """A finished run of tests/data/tiny.toml without figures."""
    out = tmp_path_factory.mktemp("tiny") / "run"
    run(load_config(DATA / "tiny.toml"), out, executor=LocalExecutor(1))
    return out


def _copy(run_dir: Path, tmp: Path, name: str = "run") -> Path:
    dst = tmp / name
    shutil.copytree(run_dir, dst)
    shutil.rmtree(dst / "figures", ignore_errors=True)
    (dst / "report.md").unlink(missing_ok=True)
    return dst


def _assert_whole(folder: Path) -> None:
    """No temporary file is left, and every figure file is complete."""
    assert not [p.name for p in folder.iterdir() if p.name.startswith(".")], folder
    for p in folder.iterdir():
        data = p.read_bytes()
        if p.suffix == ".png":
            Image.open(io.BytesIO(data)).load()
        else:
            assert p.suffix == ".pdf"
            assert data.startswith(b"%PDF") and data.rstrip().endswith(b"%%EOF"), p


def _pdf_without_dates(data: bytes) -> bytes:
    return b"\n".join(line for line in data.split(b"\n") if b"CreationDate" not in line)


# -- parallel equals serial ---------------------------------------------------------------


@pytest.mark.slow
def test_parallel_render_writes_what_serial_render_writes(tiny_run, tmp_path):
    serial = _copy(tiny_run, tmp_path, "serial")
    parallel = _copy(tiny_run, tmp_path, "parallel")
    a = render.render_run(serial, d2d_draws=200, workers=1)
    b = render.render_run(parallel, d2d_draws=200, workers=2)
    assert [p.name for p in a.figures] == [p.name for p in b.figures]
    names = sorted(p.name for p in (serial / "figures").iterdir())
    assert names == sorted(p.name for p in (parallel / "figures").iterdir())
    assert {p.name for p in a.figures} == set(names)
    assert len(names) > 8
    for name in names:
        x = (serial / "figures" / name).read_bytes()
        y = (parallel / "figures" / name).read_bytes()
        if name.endswith(".png"):
            assert x == y, name
        else:
            assert _pdf_without_dates(x) == _pdf_without_dates(y), name
    for f in ("report.md", "summary.json"):
        assert (serial / f).read_bytes() == (parallel / f).read_bytes(), f
    _assert_whole(parallel / "figures")
    assert not plt.get_fignums()


@pytest.mark.slow
def test_report_draft_finishes_to_the_one_piece_report(tiny_run, tmp_path):
    root = _copy(tiny_run, tmp_path)
    render.plot_run(root, d2d_draws=100, workers=1)
    res = collect(root)
    from hexloc.render import markdown

    pngs = sorted((root / "figures").glob("*.png"))
    paper = markdown.paper_section(res) if markdown.is_paper_run(res) else None
    draft, _ = _jobs.report_draft(res)
    assert draft.finish(pngs) == markdown.render_markdown(res, pngs, paper=paper)
    assert "## Figures" in draft.finish(pngs) and "## Figures" not in "\n".join(draft.head)


@pytest.mark.slow
def test_figure_workers_started_early_draw_the_model_figures_once(tiny_run, tmp_path):
    """The model figures drawn before the results exist are the ones written."""
    root = _copy(tiny_run, tmp_path)
    config = RunStore(root).read_config()
    with render.figure_workers(2, d2d_draws=200, config=config) as pool:
        out = render.render_run(root, d2d_draws=200, pool=pool)
    names = [p.name for p in out.figures]
    # The tiny run's grids: R = 60 and 120 m.
    assert names[:6] == [
        "eta_surface.png",
        "eta_surface.pdf",
        "d2d_differences_R60.png",
        "d2d_differences_R60.pdf",
        "d2d_differences_R120.png",
        "d2d_differences_R120.pdf",
    ]
    serial = _copy(tiny_run, tmp_path, "serial")
    render.render_run(serial, d2d_draws=200, workers=1)
    for name in names:
        if name.endswith(".png"):
            assert (root / "figures" / name).read_bytes() == (
                serial / "figures" / name
            ).read_bytes()


# -- failures -----------------------------------------------------------------------------


def _boom(res, exp, out):
    raise ValueError(f"cannot draw {exp}: boom")


def _die(res, exp, out):
    os.kill(os.getpid(), signal.SIGKILL)


@pytest.fixture
def extra_figure():
    """Register a run figure for the test (removed after)."""
    added = []

    def add(name, func):
        figures_run.register_run_figure(name, lambda se: True)(func)
        added.append(name)

    yield add
    for name in added:
        figures_run.RUN_FIGURES.remove(name)


@pytest.mark.parametrize("workers", [1, 2])
@pytest.mark.slow
def test_a_failing_figure_raises_its_error_and_leaves_whole_files(
    tiny_run, tmp_path, extra_figure, workers
):
    extra_figure("zz_boom", _boom)
    root = _copy(tiny_run, tmp_path)
    with pytest.raises(ValueError, match="boom") as info:
        render.render_run(root, d2d_draws=100, workers=workers)
    if workers > 1:
        assert "_boom" in str(info.value.__cause__)  # the worker's traceback
    assert not (root / "report.md").exists()
    if (root / "figures").exists():
        _assert_whole(root / "figures")


@pytest.mark.slow
def test_a_dying_figure_worker_gives_one_error_line_and_no_partial_file(
    tiny_run, tmp_path, extra_figure, capsys
):
    if _pool.default_workers() < 2:
        pytest.skip("needs two cores (one worker draws in this process)")
    extra_figure("zz_die", _die)
    root = _copy(tiny_run, tmp_path)
    with pytest.raises(RenderError, match=r"died \(signal 9\) while drawing zz_die of [ab]"):
        render.render_run(root, d2d_draws=100, workers=2)
    _assert_whole(root / "figures")
    assert not (root / "report.md").exists()
    # From the command line: one line, exit code 1, no traceback.
    capsys.readouterr()
    with pytest.raises(SystemExit) as ex:
        cli.main(["plot", str(root)])
    assert ex.value.code == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("hexloc: error:") and "figure worker process died" in err[0]
    _assert_whole(root / "figures")


@pytest.mark.slow
def test_a_failed_save_writes_neither_file(tmp_path, monkeypatch):
    import matplotlib.figure

    real = matplotlib.figure.Figure.savefig

    def savefig(self, fname, **kw):
        if kw.get("format") == "pdf":
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(self, fname, **kw)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", savefig)
    with pytest.raises(OSError):
        figures_model.plot_eta_surface(tmp_path / "figs")
    assert not (tmp_path / "figs").exists() or not list((tmp_path / "figs").iterdir())
    assert not plt.get_fignums()


def test_a_write_error_names_the_figure_not_its_temporary_file(tmp_path, monkeypatch):
    def refuse(path, data, *, sync=True):
        tmp = path.parent / f".{path.name}.123-0.tmp"
        raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(tmp))

    monkeypatch.setattr(_sink, "atomic_write_bytes", refuse)
    with pytest.raises(OSError) as info:
        _sink.write_files(tmp_path, [("a.png", b"x")])
    assert info.value.errno == errno.EROFS
    assert info.value.filename == str(tmp_path / "a.png")


@pytest.mark.slow
def test_an_interrupt_while_writing_stops_the_workers(tiny_run, tmp_path, monkeypatch):
    root = _copy(tiny_run, tmp_path)
    real = _sink.write_files
    seen = []

    def write_then_interrupt(out_dir, files):
        seen.append(files)
        if len(seen) == 3:
            raise KeyboardInterrupt
        return real(out_dir, files)

    import hexloc.render as render_pkg

    monkeypatch.setattr(render_pkg, "write_files", write_then_interrupt)
    pool = FigureWorkers(2)
    with pytest.raises(KeyboardInterrupt), pool:
        render.render_run(root, d2d_draws=100, pool=pool)
    assert pool._procs == []  # killed and reaped
    _assert_whole(root / "figures")


# -- the pool itself ------------------------------------------------------------------------


def _pid_and(x):
    return os.getpid(), x


def _count(path, value):
    with open(path, "a", encoding="utf-8") as f:
        f.write("x")
    return value


def _slow(path, seconds):
    time.sleep(seconds)
    return _count(path, "slow")


def _shared_len(obj, k):
    return len(obj) * k


def test_calls_run_in_workers_and_values_keep_their_order():
    calls = [Call(_pid_and, (i,), cost=float(i)) for i in range(7)]
    done = []
    with FigureWorkers(2) as pool:
        values = pool.run(calls, lambda i, v, files: done.append(i))
        pids = {p.proc.pid for p in pool._procs}
    assert [v[1] for v in values] == list(range(7))
    assert {v[0] for v in values} <= pids and os.getpid() not in pids
    assert sorted(done) == list(range(7))


def test_serial_workers_run_in_this_process():
    with FigureWorkers(1) as pool:
        values = pool.run([Call(_pid_and, (1,))])
    assert values == [(os.getpid(), 1)]


def test_shared_object_is_sent_to_every_worker_and_replaced():
    with FigureWorkers(2) as pool:
        pool.share([1, 2, 3])
        assert pool.run([Call(_shared_len, (SHARED, k)) for k in range(4)]) == [0, 3, 6, 9]
        pool.share("ab")
        assert pool.run([Call(_shared_len, (SHARED, 5))]) == [10]


def test_an_early_call_runs_once(tmp_path):
    counter = tmp_path / "count"
    call = Call(_count, (str(counter), 42))
    with FigureWorkers(2) as pool:
        pool.start([call])
        deadline = time.monotonic() + 60.0
        while not counter.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.2)  # both workers have reported by now
        assert pool.run([call]) == [42]
        assert pool.run([Call(_pid_and, (0,))])[0][1] == 0
    assert counter.read_text() == "x"


@pytest.mark.slow
def test_a_pending_early_call_is_run_again_by_an_idle_worker_and_counted_once(tmp_path):
    counter = tmp_path / "count"
    call = Call(_slow, (str(counter), 1.0))
    done = []
    with FigureWorkers(2) as pool:
        pool.start([call])
        assert pool.run([call], lambda i, v, f: done.append(i)) == ["slow"]
    assert done == [0]


def test_workers_are_gone_after_the_block():
    with FigureWorkers(2) as pool:
        pool.run([Call(_pid_and, (0,))])
        procs = [p.proc for p in pool._procs]
    assert all(p.exitcode is not None for p in procs)
    pool2 = FigureWorkers(2)
    with pytest.raises(ZeroDivisionError), pool2:
        pool2.run([Call(divmod, (1, 0))])
    assert pool2._procs == []


def test_workers_must_be_positive():
    with pytest.raises(ValueError, match="workers must be >= 1"):
        FigureWorkers(0)


def test_shared_placeholder_pickles_to_itself():
    import pickle

    assert pickle.loads(pickle.dumps(SHARED)) is SHARED
    assert Call(_pid_and, (1,), cost=5.0) == Call(_pid_and, (1,), cost=1.0)


@pytest.mark.slow
def test_fork_server_workers(tmp_path):
    with FigureWorkers(2, context="forkserver") as pool:
        pool.share([1, 2])
        assert pool.run([Call(_shared_len, (SHARED, 2))] * 2) == [4, 4]


@pytest.mark.slow
def test_importing_render_loads_no_plotting_library():
    code = "import sys, hexloc.render; print('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
