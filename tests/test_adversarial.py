"""Adversarial inputs and faults: every one refused or survived with ONE error line.

Table-driven: malformed configs and layouts (``tests/data/adversarial/``), command-line
arguments, file-system faults (simulated in-process by making ``os``-level calls raise the
``OSError`` a full, read-only or forbidden file system raises), signals to a running
``hexloc run`` (subprocess), and library calls. Each case asserts

* the exit code (2: refused before anything ran; 1: failed while running; 130/143: signal),
* that stderr is exactly one line ``hexloc: error: ...`` naming the key, option or file,
* what is left on disk (nothing for a refused config; the stored chunks for a fault).
"""

from __future__ import annotations

import errno
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hexloc import channel as ch
from hexloc import cli, link
from hexloc.measurement import MeasurementParams

DATA = Path(__file__).parent / "data" / "adversarial"
BASE = DATA / "base.toml"


class Result:
    def __init__(self, code: int, out: str, err: str) -> None:
        self.code, self.out, self.err = code, out, err

    @property
    def lines(self) -> list[str]:
        return [ln for ln in self.err.splitlines() if ln.strip()]

    def one_error_line(self, *needles: str) -> str:
        """Assert stderr is one ``hexloc: error:`` line holding every needle."""
        assert len(self.lines) == 1, f"stderr has {len(self.lines)} lines:\n{self.err}"
        line = self.lines[0]
        assert line.startswith("hexloc: error: "), line
        assert "Traceback" not in self.err
        for n in needles:
            assert n in line, f"{n!r} not in {line!r}"
        return line


@pytest.fixture
def hexloc(capsys):
    """Run ``hexloc ARGS`` in-process through :func:`hexloc.cli.main`."""

    def call(*args: object) -> Result:
        capsys.readouterr()
        try:
            cli.main([str(a) for a in args])
            code = 0
        except SystemExit as e:
            code = int(e.code or 0)
        cap = capsys.readouterr()
        return Result(code, cap.out, cap.err)

    return call


def _tree(path: Path) -> list[str]:
    return sorted(str(p.relative_to(path)) for p in path.rglob("*")) if path.exists() else []


# -----------------------------------------------------------------------------------------
# Malformed configs and layouts: refused before anything is written, exit 2
# -----------------------------------------------------------------------------------------

# (file stem, text the error line must hold besides the file name)
_BAD_CONFIGS = [
    # inf / NaN / absurd values in float fields without a bound in the config schema
    ("link_tx_power_dbm_inf", "tx_power_dbm"),
    ("link_tx_power_dbm_nan", "tx_power_dbm"),
    ("link_tx_power_dbm_1e3", "tx_power_dbm"),
    ("link_noise_floor_dbm_inf", "noise_floor_dbm"),
    ("link_noise_floor_dbm_nan", "noise_floor_dbm"),
    ("link_bandwidth_inf", "bandwidth"),
    ("link_bandwidth_nan", "bandwidth"),
    ("link_bandwidth_1e300", "bandwidth"),
    ("link_bandwidth_1e-300", "bandwidth"),
    ("link_signal_duration_inf", "signal_duration"),
    ("link_signal_duration_nan", "signal_duration"),
    ("link_signal_duration_10", "signal_duration"),
    ("link_max_excess_delay_1", "max_excess_delay"),
    ("link_fc_1e12", "fc"),
    ("link_n_paths_0", "n_paths"),
    ("link_rician_k_max_inf", "rician_k"),
    ("link_rician_k_order", "rician_k"),
    ("measurement_interference_factor_inf", "interference_factor"),
    ("measurement_interference_factor_nan", "interference_factor"),
    ("measurement_interference_factor_1e9", "interference_factor"),
    ("measurement_sync_std_inf", "sync_std"),
    ("measurement_sync_std_nan", "sync_std"),
    ("measurement_sync_std_1", "sync_std"),
    ("measurement_model_unknown", "model"),
    ("measurement_oversampling_1", "oversampling"),
    ("scenario_altitude_std_inf", "altitude_std"),
    ("scenario_altitude_std_nan", "altitude_std"),
    ("scenario_gps_std_inf", "gps_std"),
    ("scenario_gps_std_nan", "gps_std"),
    ("scenario_node_height_max_inf", "node_height_max"),
    ("scenario_node_height_max_nan", "node_height_max"),
    ("scenario_rssi_error_std_db_inf", "rssi_error_std_db"),
    ("scenario_rssi_error_std_db_nan", "rssi_error_std_db"),
    ("scenario_spacing_negative", "spacing"),
    ("scenario_h_uav_1000", "h_uav"),
    ("scenario_delta_los_2", "delta_los"),
    ("scenario_h_uav_string", "h_uav"),
    ("scenario_unknown_key", "colour"),
    ("top_unknown_key", "trails"),
    ("trials_zero", "trials"),
    ("trials_float", "trials"),
    ("chunk_size_zero", "chunk_size"),
    ("seed_negative", "seed"),
    ("no_experiments", "experiments"),
    ("selector_unknown", "best"),
    ("solver_unknown", "magic"),
    ("solver_xtol_nan", "xtol"),
    ("solver_max_iter_negative", "max_iter"),
    # sweeps, selectors and experiments that are each valid alone
    ("sweep_of_tables", "sweep"),
    ("sweep_unknown_key", "colour"),
    ("sweep_empty_list", "spacing"),
    ("sweep_duplicate_values", "spacing"),
    ("fixed_n_duplicate", "n"),
    ("fixed_n_beyond_layout", "n"),
    ("fixed_n_beyond_csv_layout", "n"),
    ("empirical_cycle", "cycle"),
    ("empirical_self", "itself"),
    ("experiment_duplicate_name", "unique"),
    # layouts
    ("layout_coordinates_1e7", "layout_far.csv"),
    ("layout_nan", "layout_nan.csv"),
    ("layout_missing", "no_such_layout.csv"),
    ("layout_malformed", "layout_text.csv"),
    # not a config at all
    ("empty", "empty config"),
    ("garbage", "cannot read"),
    ("invalid_toml", "invalid TOML"),
]


@pytest.mark.parametrize(
    ("stem", "needle"),
    [pytest.param(stem, needle, id=stem) for stem, needle in _BAD_CONFIGS],
)
def test_bad_config_refused_before_writing(hexloc, tmp_path, stem, needle):
    out = tmp_path / "run"
    cfg = DATA / f"{stem}.toml"
    r = hexloc("run", cfg, "--out", out, "--workers", "1", "--no-figures")
    assert r.code == 2, r.err
    r.one_error_line(cfg.name, needle)
    assert not out.exists(), _tree(out)


def test_missing_config_file(hexloc, tmp_path):
    r = hexloc("run", tmp_path / "nope.toml", "--out", tmp_path / "run")
    assert r.code == 2
    r.one_error_line("nope.toml", "no such config file")
    assert not (tmp_path / "run").exists()


def test_config_is_a_directory(hexloc, tmp_path):
    r = hexloc("run", tmp_path, "--out", tmp_path / "run")
    assert r.code == 2
    r.one_error_line(str(tmp_path))
    assert not (tmp_path / "run").exists()


def test_markup_and_emoji_in_a_path_are_printed_verbatim(hexloc, tmp_path):
    cfg = tmp_path / ":x: [m] [bold]a.toml"
    r = hexloc("run", cfg, "--out", tmp_path / "run")
    assert r.code == 2
    r.one_error_line(":x: [m] [bold]a.toml")
    assert "\N{CROSS MARK}" not in r.err


# -----------------------------------------------------------------------------------------
# Valid configs that stress the run: they run
# -----------------------------------------------------------------------------------------


@pytest.mark.slow
def test_every_solve_failing_still_prints_the_summary(hexloc, tmp_path):
    out = tmp_path / "run"
    r = hexloc("run", DATA / "all_solves_fail.toml", "--out", out, "--workers", "1", "--no-figures")
    assert r.code == 0, r.err
    assert r.err == ""
    assert "no fix" in r.out
    assert json.loads((out / "manifest.json").read_text())["complete"] is True


def test_huge_gps_error_runs_or_is_refused(hexloc, tmp_path):
    out = tmp_path / "run"
    cfg = DATA / "scenario_gps_std_1e200.toml"
    r = hexloc("run", cfg, "--out", out, "--workers", "1", "--no-figures")
    assert r.code in (0, 2), r.err
    if r.code == 2:
        r.one_error_line(cfg.name, "gps_std")
        assert not out.exists()
    else:
        assert r.err == ""
        assert json.loads((out / "manifest.json").read_text())["complete"] is True


# -----------------------------------------------------------------------------------------
# Command-line arguments: exit 2, one line naming the option
# -----------------------------------------------------------------------------------------

# (id, argv with {base} {out} {file} {run} placeholders, needles)
_BAD_ARGS = [
    ("unknown-command", ["bogus"], ["bogus", "'hexloc --help'"]),
    ("unknown-option", ["run", "{base}", "--out", "{out}", "--bogus"], ["--bogus", "hexloc run"]),
    ("run-no-config", ["run"], ["config"]),
    ("run-no-out", ["run", "{base}"], ["--out"]),
    ("workers-zero", ["run", "{base}", "--out", "{out}", "--workers", "0"], ["--workers"]),
    ("workers-negative", ["run", "{base}", "--out", "{out}", "--workers", "-3"], ["--workers"]),
    ("workers-text", ["run", "{base}", "--out", "{out}", "--workers", "many"], ["--workers"]),
    ("workers-huge", ["run", "{base}", "--out", "{out}", "--workers", "100000"], ["--workers"]),
    ("trials-zero", ["run", "{base}", "--out", "{out}", "--trials", "0"], ["--trials"]),
    ("trials-float", ["run", "{base}", "--out", "{out}", "--trials", "1e12"], ["--trials"]),
    ("trials-huge", ["run", "{base}", "--out", "{out}", "--trials", "1000000000000"], ["--trials"]),
    (
        "executor-unknown",
        ["run", "{base}", "--out", "{out}", "--executor", "threads"],
        ["--executor"],
    ),
    ("out-is-a-file", ["run", "{base}", "--out", "{file}"], ["afile", "not a directory"]),
    ("out-under-a-file", ["run", "{base}", "--out", "{file}/sub"], ["afile", "not a directory"]),
    ("out-holds-a-run", ["run", "{base}", "--out", "{run}"], ["--resume"]),
    (
        "resume-other-config",
        ["run", DATA / "all_solves_fail.toml", "--out", "{run}", "--resume"],
        ["config"],
    ),
    ("reproduce-out-file", ["reproduce", "--quick", "--out", "{file}"], ["afile"]),
    ("reproduce-workers-zero", ["reproduce", "--quick", "--workers", "0"], ["--workers"]),
    ("plot-not-a-run", ["plot", "{tmp}"], ["not a hexloc run directory"]),
    ("plot-missing-dir", ["plot", "{tmp}/nowhere"], ["nowhere"]),
    ("figure-unknown", ["figure", "zeta"], ["zeta"]),
    ("figure-out-is-a-file", ["figure", "eta", "--out", "{file}"], ["afile", "not a directory"]),
    ("figure-draws-huge", ["figure", "d2d", "--draws", "100000000"], ["--draws"]),
    ("figure-draws-zero", ["figure", "d2d", "--draws", "0"], ["--draws"]),
    ("figure-spacing-negative", ["figure", "d2d", "--spacing", "-5"], ["--spacing"]),
    ("figure-spacing-nan", ["figure", "d2d", "--spacing", "nan"], ["--spacing"]),
    ("figure-spacing-inf", ["figure", "d2d", "--spacing", "inf"], ["--spacing"]),
    ("figure-mode-unknown", ["figure", "eta", "--mode", "tr"], ["--mode"]),
]


@pytest.fixture(scope="module")
def done_run(tmp_path_factory) -> Path:
    """A finished run of the base config (no figures)."""
    out = tmp_path_factory.mktemp("done") / "run"
    try:
        cli.main(["run", str(BASE), "--out", str(out), "--workers", "1", "--no-figures"])
    except SystemExit as e:
        assert not e.code
    return out


@pytest.mark.parametrize(("argv", "needles"), [pytest.param(a, n, id=i) for i, a, n in _BAD_ARGS])
@pytest.mark.slow
def test_bad_arguments(hexloc, tmp_path, done_run, argv, needles):
    afile = tmp_path / "afile"
    afile.write_text("keep me")
    subs = {
        "{base}": str(BASE),
        "{out}": str(tmp_path / "out"),
        "{file}": str(afile),
        "{run}": str(done_run),
        "{tmp}": str(tmp_path),
    }

    def fill(a: object) -> str:
        s = str(a)
        for k, v in subs.items():
            s = s.replace(k, v)
        return s

    before = _tree(done_run)
    cwd = os.getcwd()
    os.chdir(tmp_path)  # a default --out (results/...) would land here
    try:
        r = hexloc(*[fill(a) for a in argv])
    finally:
        os.chdir(cwd)
    assert r.code == 2, r.err
    r.one_error_line(*[fill(n) for n in needles])
    assert afile.read_text() == "keep me"
    assert not (tmp_path / "out").exists()
    assert not (tmp_path / "results").exists()
    assert _tree(done_run) == before


def test_no_arguments_prints_the_help_once(hexloc):
    r = hexloc()
    assert r.code == 0
    assert r.out.count("Usage: hexloc") == 1
    assert "hexloc hexloc" not in r.out + r.err
    assert r.err == ""


def test_version(hexloc):
    import hexloc as pkg

    r = hexloc("--version")
    assert r.code == 0
    assert r.out.startswith(f"hexloc {pkg.__version__}")
    assert r.err == ""


def test_help_keeps_units_in_brackets(hexloc):
    r = hexloc("figure", "--help")
    assert r.code == 0
    assert "[m]" in r.out


# -----------------------------------------------------------------------------------------
# Damaged run directories
# -----------------------------------------------------------------------------------------


def _copy_run(done_run: Path, tmp_path: Path) -> Path:
    run = tmp_path / "run"
    shutil.copytree(done_run, run)
    return run


def _manifest(run: Path) -> dict:
    return json.loads((run / "manifest.json").read_text())


def _stored(run: Path) -> int:
    """Chunks recorded so far (journal while a run goes on, manifest once it ended)."""
    from hexloc.experiment.store import RunStore

    return len(RunStore(run).records())


@pytest.mark.slow
def test_resume_with_emptied_chunk_list(hexloc, tmp_path, done_run):
    run = _copy_run(done_run, tmp_path)
    m = _manifest(run)
    m["chunks"], m["complete"] = [], False
    (run / "manifest.json").write_text(json.dumps(m))
    r = hexloc("run", BASE, "--out", run, "--resume", "--workers", "1", "--no-figures")
    if r.code == 0:  # recomputed
        assert _manifest(run)["complete"] is True
    else:  # refused as tampered
        assert r.code == 2
        r.one_error_line("manifest")


@pytest.mark.slow
def test_resume_recomputes_a_deleted_chunk(hexloc, tmp_path, done_run):
    run = _copy_run(done_run, tmp_path)
    m = _manifest(run)
    m["complete"] = False
    (run / "manifest.json").write_text(json.dumps(m))
    chunk = sorted((run / "rows").rglob("*.parquet"))[0]
    chunk.unlink()
    r = hexloc("run", BASE, "--out", run, "--resume", "--workers", "1", "--no-figures")
    assert r.code == 0, r.err
    assert chunk.exists()


@pytest.mark.slow
def test_manifest_pointing_outside_the_run_is_refused(hexloc, tmp_path, done_run):
    run = _copy_run(done_run, tmp_path)
    m = _manifest(run)
    key = next(iter(m["chunks"]))
    entry = m["chunks"][key]
    outside = tmp_path / "outside.parquet"
    outside.write_bytes(b"not yours")
    if isinstance(entry, dict):
        entry["file"] = str(outside)
    else:
        m["chunks"][key] = str(outside)
    (run / "manifest.json").write_text(json.dumps(m))
    r = hexloc("plot", run)
    assert r.code == 2
    r.one_error_line("manifest")
    assert outside.read_bytes() == b"not yours"


@pytest.mark.slow
def test_plot_without_rows(hexloc, tmp_path, done_run):
    run = _copy_run(done_run, tmp_path)
    shutil.rmtree(run / "rows")
    r = hexloc("plot", run)
    assert r.code in (1, 2)
    line = r.one_error_line("rows")
    assert len(line.split()) > 3  # more than just a path


# -----------------------------------------------------------------------------------------
# File-system faults, simulated in-process
# -----------------------------------------------------------------------------------------


def _raise_oserror(code: int, path: object = None):
    def boom(*args, **kwargs):
        if path is None:
            raise OSError(code, os.strerror(code))
        raise OSError(code, os.strerror(code), str(path))

    return boom


@pytest.mark.parametrize("code", [errno.EROFS, errno.EACCES, errno.ENOSPC])
def test_out_folder_cannot_be_created(hexloc, tmp_path, monkeypatch, code):
    out = tmp_path / "ro" / "run"
    real_mkdir = Path.mkdir

    def mkdir(self, *args, **kwargs):
        if self == out or (out.is_relative_to(self) and self != tmp_path):
            raise OSError(code, os.strerror(code), str(self))
        return real_mkdir(self, *args, **kwargs)

    monkeypatch.setattr(Path, "mkdir", mkdir)
    r = hexloc("run", BASE, "--out", out, "--workers", "1", "--no-figures")
    assert r.code == 1, r.err
    r.one_error_line(str(tmp_path / "ro"), errno.errorcode[code])
    assert not (tmp_path / "ro").exists()


@pytest.mark.slow
def test_disk_full_during_the_run_keeps_chunks_and_resumes(hexloc, tmp_path, monkeypatch):
    from hexloc.experiment.store import RunStore

    out = tmp_path / "run"
    real = RunStore.write_chunks
    calls = {"n": 0, "first": 0}

    def write_chunks(self, keys, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 2:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))  # no filename, like ENOSPC
        calls["first"] += len(keys)
        return real(self, keys, *args, **kwargs)

    monkeypatch.setattr(RunStore, "write_chunks", write_chunks)
    r = hexloc("run", BASE, "--out", out, "--workers", "1", "--no-figures")
    assert r.code == 1, r.err
    r.one_error_line(str(out), "ENOSPC", "--resume")
    assert calls["first"] >= 1 and _stored(out) == calls["first"]  # the first write's chunks
    monkeypatch.setattr(RunStore, "write_chunks", real)
    r = hexloc("run", BASE, "--out", out, "--resume", "--workers", "1", "--no-figures")
    assert r.code == 0, r.err
    assert _manifest(out)["complete"] is True


@pytest.mark.slow
def test_read_only_while_writing_the_summary(hexloc, tmp_path, monkeypatch):
    from hexloc.experiment.store import RunStore

    out = tmp_path / "run"
    monkeypatch.setattr(RunStore, "write_text", _raise_oserror(errno.EROFS, out / "summary.json"))
    r = hexloc("run", BASE, "--out", out, "--workers", "1", "--no-figures")
    assert r.code == 1, r.err
    r.one_error_line("summary.json", "EROFS", "--resume")
    assert _manifest(out)["complete"] is False
    assert _stored(out) > 0


def test_out_of_memory_during_the_run(hexloc, tmp_path, monkeypatch):
    from hexloc.experiment import runner

    def oom(*_, **__):
        raise MemoryError

    monkeypatch.setattr(runner, "_run_group", oom)
    out = tmp_path / "run"
    r = hexloc("run", BASE, "--out", out, "--workers", "1", "--no-figures")
    assert r.code == 1, r.err
    r.one_error_line(str(out), "out of memory")


def test_out_of_memory_before_any_chunk_leaves_no_folder(hexloc, tmp_path, monkeypatch):
    from hexloc.experiment import runner

    def oom(*_, **__):
        raise MemoryError

    monkeypatch.setattr(runner, "_run_group", oom)
    out = tmp_path / "run"
    r = hexloc("run", BASE, "--out", out, "--workers", "1", "--no-figures")
    assert r.code == 1
    assert not out.exists()


@pytest.mark.slow
def test_plot_into_read_only_figures(hexloc, tmp_path, done_run, monkeypatch):
    from hexloc import render

    run = _copy_run(done_run, tmp_path)
    target = run / "figures" / "rmse.png"
    monkeypatch.setattr(render, "render_run", _raise_oserror(errno.EROFS, target))
    r = hexloc("plot", run)
    assert r.code == 1, r.err
    r.one_error_line(str(target), "EROFS")


@pytest.mark.slow
def test_figure_into_read_only_folder(hexloc, tmp_path, monkeypatch):
    import matplotlib.figure

    out = tmp_path / "figs"
    monkeypatch.setattr(
        matplotlib.figure.Figure, "savefig", _raise_oserror(errno.EROFS, out / "eta.png")
    )
    try:
        r = hexloc("figure", "eta", "--out", out)
    finally:
        import matplotlib.pyplot as plt

        plt.close("all")  # the failed save leaves its figure open
    assert r.code == 1, r.err
    r.one_error_line("eta.png", "EROFS")


@pytest.mark.skipif(
    not hasattr(os, "geteuid") or os.geteuid() == 0, reason="root ignores directory modes"
)
def test_out_in_a_read_only_directory_chmod(hexloc, tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        r = hexloc("run", BASE, "--out", ro / "run", "--workers", "1", "--no-figures")
    finally:
        ro.chmod(0o755)
    assert r.code == 1, r.err
    r.one_error_line(str(ro), "EACCES")
    assert not (ro / "run").exists()


# -----------------------------------------------------------------------------------------
# Signals to a running `hexloc run` (subprocess): one line, resumable
# -----------------------------------------------------------------------------------------

# Long enough that the signal comes while chunks are still running (3,000 trials took
# about 2 s once chunks were computed together, start-up included).
_SIGNAL_CONFIG = (
    BASE.read_text()
    .replace("trials = 4\n", "trials = 10000\n")
    .replace("chunk_size = 4\n", "chunk_size = 50\n")
)
#: How long a signal test waits for the first stored chunk or for the process to exit. [s]
_SIGNAL_WAIT_S = 60.0


def _hexloc_cmd(cfg: Path, out: Path) -> list[str]:
    return [sys.executable, "-m", "hexloc", "run", str(cfg), "--out", str(out)]


def _sigint_default() -> None:
    """In the child: SIGINT to its default, which a shell that starts a job in the
    background sets to ignored (Python then never raises KeyboardInterrupt)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start_run(tmp_path: Path, workers: int, *extra: str) -> tuple[subprocess.Popen, Path, Path]:
    cfg = tmp_path / "long.toml"
    cfg.write_text(_SIGNAL_CONFIG)
    out = tmp_path / "run"
    cmd = [*_hexloc_cmd(cfg, out), "--workers", str(workers), "--no-figures", *extra]
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    proc = subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        start_new_session=True,
        preexec_fn=_sigint_default,
    )
    return proc, out, cfg


def _wait_for_chunk(proc: subprocess.Popen, out: Path) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < _SIGNAL_WAIT_S:
        if proc.poll() is not None:
            pytest.fail(f"run ended before the signal: {proc.communicate()}")
        try:
            if _stored(out):
                return
        except (OSError, ValueError, KeyError):
            pass
        time.sleep(0.02)
    pytest.fail("no chunk stored in time")


_SIGNAL_CASES = [
    pytest.param(signal.SIGTERM, 1, False, 143, id="sigterm-process"),
    pytest.param(signal.SIGINT, 1, False, 130, id="sigint-process"),
    pytest.param(
        signal.SIGTERM,
        2,
        True,
        143,
        id="sigterm-group-workers",
    ),
    pytest.param(
        signal.SIGINT,
        2,
        True,
        130,
        id="sigint-group-workers",
    ),
]


@pytest.mark.slow
@pytest.mark.parametrize(("sig", "workers", "group", "code"), _SIGNAL_CASES)
def test_signal_stops_with_one_line_and_resumes(tmp_path, sig, workers, group, code):
    proc, out, cfg = _start_run(tmp_path, workers)
    try:
        _wait_for_chunk(proc, out)
        if group:
            os.killpg(proc.pid, sig)
        else:
            proc.send_signal(sig)
        _, err = proc.communicate(timeout=_SIGNAL_WAIT_S)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == code, err
    Result(code, "", err).one_error_line(signal.Signals(sig).name, "--resume")
    stored = _stored(out)
    assert stored >= 1 and _manifest(out)["complete"] is False
    res = subprocess.run(
        [*_hexloc_cmd(cfg, out), "--resume", "--workers", "1", "--no-figures"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    assert _manifest(out)["complete"] is True


# -----------------------------------------------------------------------------------------
# Library calls that must refuse nonsense with a one-line ValueError
# -----------------------------------------------------------------------------------------

_NAN, _INF = math.nan, math.inf

_LIBRARY = [
    # LinkParams: every float rejects NaN/inf and values outside its physical range
    ("link-fc-low", lambda: link.LinkParams(fc=1e8), "LinkParams.fc"),
    ("link-tx-nan", lambda: link.LinkParams(tx_power_dbm=_NAN), "LinkParams.tx_power_dbm"),
    ("link-tx-inf", lambda: link.LinkParams(tx_power_dbm=_INF), "LinkParams.tx_power_dbm"),
    ("link-tx-high", lambda: link.LinkParams(tx_power_dbm=250.0), "LinkParams.tx_power_dbm"),
    ("link-noise-low", lambda: link.LinkParams(noise_floor_dbm=-300.0), "noise_floor_dbm"),
    ("link-bw-1e300", lambda: link.LinkParams(bandwidth=1e300), "LinkParams.bandwidth"),
    ("link-bw-1e-300", lambda: link.LinkParams(bandwidth=1e-300), "LinkParams.bandwidth"),
    ("link-bw-str", lambda: link.LinkParams(bandwidth="10e6"), "LinkParams.bandwidth"),
    ("link-ts-inf", lambda: link.LinkParams(signal_duration=_INF), "signal_duration"),
    ("link-ts-long", lambda: link.LinkParams(signal_duration=2.0), "signal_duration"),
    ("link-k-inf", lambda: link.LinkParams(rician_k_range=(0.1, _INF)), "rician_k_range"),
    ("link-k-nan", lambda: link.LinkParams(rician_k_range=(_NAN, 1.0)), "rician_k_range"),
    ("link-paths-65", lambda: link.LinkParams(n_paths=65), "LinkParams.n_paths"),
    ("link-paths-bool", lambda: link.LinkParams(n_paths=True), "LinkParams.n_paths"),
    ("link-tau-nan", lambda: link.LinkParams(max_excess_delay=_NAN), "max_excess_delay"),
    ("link-tau-1ms", lambda: link.LinkParams(max_excess_delay=1e-3), "max_excess_delay"),
    # MeasurementParams
    ("meas-rf-inf", lambda: MeasurementParams(interference_factor=_INF), "interference_factor"),
    ("meas-rf-1e7", lambda: MeasurementParams(interference_factor=1e7), "interference_factor"),
    ("meas-gamma-0", lambda: MeasurementParams(whitening_gain=0.0), "whitening_gain"),
    ("meas-gamma-nan", lambda: MeasurementParams(whitening_gain=_NAN), "whitening_gain"),
    ("meas-sync-1s", lambda: MeasurementParams(sync_std=1.0), "sync_std"),
    ("meas-sync-neg", lambda: MeasurementParams(sync_std=-1e-9), "sync_std"),
    ("meas-over-1", lambda: MeasurementParams(oversampling=1), "oversampling"),
    ("meas-over-float", lambda: MeasurementParams(oversampling=4.0), "oversampling"),
    ("meas-thr-0", lambda: MeasurementParams(first_path_threshold_db=0.0), "threshold_db"),
    ("meas-margin-inf", lambda: MeasurementParams(first_path_noise_margin_db=_INF), "margin"),
    ("meas-pulse", lambda: MeasurementParams(pulse="gauss"), "MeasurementParams.pulse"),
    ("meas-detector", lambda: MeasurementParams(detector=1), "MeasurementParams.detector"),
    ("meas-rolloff-2", lambda: MeasurementParams(rolloff=2.0), "MeasurementParams.rolloff"),
    ("meas-prior-1s", lambda: MeasurementParams(prior_halfwidth=1.0), "prior_halfwidth"),
    ("meas-model", lambda: MeasurementParams(model="nope"), "MeasurementParams.model"),
    # the channel
    ("pl-d3d-short", lambda: ch.path_loss_db(100.0, 50.0, 30.0, 3.5e9, los=True), "d3d = 50"),
    ("pl-los-2", lambda: ch.path_loss_db(10.0, 30.0, 30.0, 3.5e9, los=2), "los = 2"),
    ("pl-los-str", lambda: ch.path_loss_db(10.0, 30.0, 30.0, 3.5e9, los="yes"), "los"),
    ("pl-d2d-neg", lambda: ch.path_loss_db(-1.0, 30.0, 30.0, 3.5e9, los=True), "d2d = -1"),
    ("pl-d3d-neg", lambda: ch.path_loss_db(1.0, -30.0, 30.0, 3.5e9, los=True), "d3d = -30"),
    ("pl-fc", lambda: ch.path_loss_db(1.0, 30.0, 30.0, 1e12, los=True), "fc = 1e+12"),
    ("sf-los-2", lambda: ch.shadow_fading_std_db(30.0, los=[0, 2]), "los = 2"),
]


def _draw_uav_negative_height():
    from hexloc import deployment

    deployment.draw_uav(np.random.default_rng(0), 3, spacing=60.0, height=-10.0)


def _solve_with(method: str = "gd", **options):
    from hexloc import solvers

    anchors = np.array([[[0.0, 0, 1], [60, 0, 2], [30, 52, 3], [-30, 52, 1]]])
    uav = np.array([10.0, 5.0, 30.0])
    r = np.linalg.norm(anchors[0] - uav, axis=1)
    solvers.solve(
        method,
        anchors,
        (r[1:] - r[0])[None],
        range_std=np.ones((1, 4)),
        x0=uav[None] + 1.0,
        **options,
    )


_LIBRARY_XFAIL = [
    pytest.param(_draw_uav_negative_height, "height", id="draw-uav-height"),
    pytest.param(lambda: _solve_with(max_iter=-1), "max_iter", id="gd-max-iter"),
    pytest.param(lambda: _solve_with("gauss_newton", xtol=_NAN), "xtol", id="gn-xtol-nan"),
]


@pytest.mark.parametrize(
    ("call", "needle"),
    [pytest.param(c, n, id=i) for i, c, n in _LIBRARY] + _LIBRARY_XFAIL,
)
def test_library_call_refused_in_one_line(call, needle):
    with pytest.raises(ValueError, match=None) as info:
        call()
    msg = str(info.value)
    assert "\n" not in msg
    assert needle in msg


def test_measurement_limits_are_machine_readable():
    from hexloc._validate import field_limits

    lim = field_limits(MeasurementParams)
    assert lim["sync_std"] == {"ge": 0.0, "le": 1e-3, "unit": "s"}
    assert lim["interference_factor"] == {"gt": 0.0, "le": 1e6, "unit": "-"}
    assert lim["oversampling"]["integer"] is True
    assert lim["detector"]["choices"] == ("peak", "first_path")
    assert MeasurementParams(sync_std=1e-3).sync_std == 1e-3  # the edge itself is valid


def test_version_info_names_a_commit_or_none():
    import re

    import hexloc

    info = hexloc.version_info()
    assert info["version"] == hexloc.__version__
    assert info["commit"] is None or re.fullmatch(r"[0-9a-f]{7,40}", info["commit"])
    assert info["dirty"] in (None, True, False)


# -----------------------------------------------------------------------------------------
# Every value bounded and strictly typed, checked before anything runs (exit 2, one line
# naming the key, the value, the bound and the unit)
# -----------------------------------------------------------------------------------------

_HEAD = 'name = "adv"\nseed = 1\ntrials = 4\nchunk_size = 4\nrng_block = 2\n'
_EXPERIMENT = (
    '[[experiments]]\nname = "e"\nselectors = [{ name = "fixed", n = [4] }, { name = "alg1" }]\n'
    'solvers = [{ method = "gd", weights = "equal" }]\n'
)
_FLIGHT = (
    '[[experiments]]\nname = "f"\nselectors = [{ name = "alg1" }]\n'
    'solvers = [{ method = "gd", weights = "equal" }]\n'
    'flight = { trajectory = "line", start = [0.0, 0.0], heading = 0.0, rate = 2.0, '
    "duration = 3.0, warmup = 0.0%s }\n"
)


def _config(tmp_path: Path, scenario: str = "", experiment: str = _EXPERIMENT, top: str = ""):
    cfg = tmp_path / "case.toml"
    cfg.write_text(
        f"{_HEAD}{top}\n[scenario]\nh_uav = 25.0\nrings = 2\n{scenario}\n\n{experiment}",
        encoding="utf-8",
    )
    return cfg


_UNBOUNDED = [
    # (scenario lines, experiment, needles of the error line)
    (
        "node_height_max = 1e9",
        _EXPERIMENT,
        ["scenario.node_height_max", "[0, 300] m", "(got 1000000000.0)"],
    ),
    ("altitude_std = 1e300", _EXPERIMENT, ["scenario.altitude_std", "(0, 100] m", "(got 1e+300)"]),
    (
        "rssi_error_std_db = 1e6",
        _EXPERIMENT,
        ["rssi_error_std_db", "[0, 30] dB", "(got 1000000.0)"],
    ),
    ("spacing = true", _EXPERIMENT, ["scenario.spacing", "must be a number [m] (got True)"]),
    ("n_max = 12.0", _EXPERIMENT, ["scenario.n_max", "must be an integer (got 12.0)"]),
    ("uav_bearing = true", _EXPERIMENT, ["scenario.uav_bearing", "number [deg] (got True)"]),
    ("link = { shadowing = 1 }", _EXPERIMENT, ["scenario.link.shadowing", "true or false (got 1)"]),
    ("link = { bandwidth = true }", _EXPERIMENT, ["scenario.link.bandwidth", "number [Hz]"]),
    (
        "clock = { sync_interval = 1e9 }",
        _EXPERIMENT,
        ["clock.sync_interval", "3600] s", "(got 1000000000.0)"],
    ),
    ("spatial = { los = 1e12 }", _EXPERIMENT, ["spatial.los", "10000] m", "(got 1000000000000.0)"]),
    ("", _FLIGHT % ", speed = 1e6", ["flight.speed", "(0, 100] m/s", "(got 1000000.0)"]),
    ("", _FLIGHT % ", speed = true", ["flight.speed", "number [m/s] (got True)"]),
    ("", _FLIGHT % ", height = 1e9", ["flight.height", "300] m", "(got 1000000000.0)"]),
    ("", _FLIGHT.replace("duration = 3.0", "duration = 1e300") % "", ["flight.duration", "s"]),
    (
        "",
        _FLIGHT % "" + 'trackers = [{ name = "k", accel_psd = 1e300 }]\n',
        ["accel_psd", "m^2/s^3", "(got 1e+300)"],
    ),
    (
        "",
        _FLIGHT % "" + 'trackers = [{ name = "k", reset_after = true }]\n',
        ["reset_after", "integer (got True)"],
    ),
    (
        "",
        _EXPERIMENT.replace("n = [4]", "n = true"),
        ["selector 'fixed'", "n must be an integer (got True)"],
    ),
    (
        "",
        _EXPERIMENT.replace('"alg1" }', '"alg1", n_cap = 8.0 }'),
        ["n_cap must be an integer (got 8.0)"],
    ),
]


@pytest.mark.parametrize(
    ("scenario", "experiment", "needles"),
    [pytest.param(s, e, n, id=n[0]) for s, e, n in _UNBOUNDED],
)
def test_every_value_bounded_and_strict(hexloc, tmp_path, scenario, experiment, needles):
    cfg = _config(tmp_path, scenario, experiment)
    out = tmp_path / "run"
    r = hexloc("run", cfg, "--out", out, "--workers", "1", "--no-figures")
    assert r.code == 2, r.err
    r.one_error_line(cfg.name, *needles)
    assert not out.exists(), _tree(out)


@pytest.mark.parametrize(
    ("option", "needle"),
    [("max_iter = 1000000000000", "[1, 100000]"), ("xtol = 1e300", "[0, 1e+06]")],
)
def test_solver_options_have_upper_bounds(hexloc, tmp_path, option, needle):
    experiment = _EXPERIMENT.replace(
        'weights = "equal"', f'weights = "equal", options = {{ {option} }}'
    )
    experiment = experiment.replace('"gd"', '"gauss_newton"')
    cfg = _config(tmp_path, "", experiment)
    r = hexloc("run", cfg, "--out", tmp_path / "run", "--workers", "1", "--no-figures")
    assert r.code == 2, r.err
    r.one_error_line(cfg.name, option.split()[0], needle)


def test_run_wide_integers_are_strict(hexloc, tmp_path):
    cfg = tmp_path / "case.toml"
    cfg.write_text(_HEAD.replace("trials = 4", "trials = 4.0") + _EXPERIMENT)
    r = hexloc("run", cfg, "--out", tmp_path / "run", "--workers", "1", "--no-figures")
    assert r.code == 2
    r.one_error_line("trials: must be an integer (got 4.0)")


def test_lawnmower_lanes_bounded_before_allocation(hexloc, tmp_path):
    flight = _FLIGHT.replace('"line", start = [0.0, 0.0], heading = 0.0', '"lawnmower"')
    cfg = _config(tmp_path, "", flight % ", lane_spacing = 1e-9")
    t0 = time.monotonic()
    r = hexloc("run", cfg, "--out", tmp_path / "run", "--workers", "1", "--no-figures")
    assert time.monotonic() - t0 < 30
    assert r.code == 2, r.err
    r.one_error_line("flight.lane_spacing", "1e-09 m", "lanes", "10,000")


def test_trajectory_limits_hold_in_the_library():
    from hexloc.flight import make_trajectory

    with pytest.raises(ValueError, match=r"speed = 1e\+06 m/s is outside \(0, 100\] m/s"):
        make_trajectory("line", np.random.default_rng(0), 1, speed=1e6)
    with pytest.raises(ValueError, match="lanes"):
        make_trajectory("lawnmower", np.random.default_rng(0), 1, lane_spacing=1e-9)


def test_tracker_and_clock_limits_hold_in_the_library():
    from hexloc.flight import ClockParams, EkfParams, SpatialParams

    with pytest.raises(ValueError, match="accel_psd"):
        EkfParams(accel_psd=1e300)
    with pytest.raises(ValueError, match="sync_interval"):
        ClockParams(sync_interval=1e9)
    with pytest.raises(ValueError, match=r"SpatialParams\.los"):
        SpatialParams(los=1e12)


@pytest.mark.parametrize(
    ("experiment", "needles"),
    [
        pytest.param(
            _FLIGHT % ", height = 25.0" + "sweep = { h_uav = [20.0, 290.0] }\n",
            ["flight.height", "h_uav sweep"],
            id="sweep",
        ),
        pytest.param(
            _FLIGHT % ", height = 25.0" + "scenario = { h_uav = 40.0 }\n",
            ["flight.height", "scenario.h_uav = 40"],
            id="override",
        ),
    ],
)
def test_flight_height_conflicting_with_h_uav_is_refused(hexloc, tmp_path, experiment, needles):
    cfg = _config(tmp_path, "", experiment)
    out = tmp_path / "run"
    r = hexloc("run", cfg, "--out", out, "--workers", "1", "--no-figures")
    assert r.code == 2, r.err
    r.one_error_line(cfg.name, *needles)
    assert not out.exists()


def test_every_number_of_every_table_has_an_upper_bound():
    from hexloc.config import bounds_markdown, field_bounds

    bounds = dict(field_bounds())
    for key in ("scenario.node_height_max", "scenario.altitude_std", "flight.speed"):
        assert key in bounds
    numeric = {k: md for k, md in bounds.items() if not (md.get("boolean") or "choices" in md)}
    unbounded = [k for k, md in numeric.items() if "le" not in md and "lt" not in md]
    assert unbounded == []
    assert "| `scenario.rssi_error_std_db` | [0, 30] dB |" in bounds_markdown()


def test_every_number_of_every_builtin_selector_has_an_upper_bound():
    """A selector's numeric parameters carry their bounds in their hints (which the config
    checks before anything runs); hints that do not resolve would leave them unchecked."""
    import inspect
    import typing

    from hexloc._validate import Limits
    from hexloc.selection import SELECTORS

    seen = 0
    for name in SELECTORS:
        cls = SELECTORS[name]
        if not cls.__module__.startswith("hexloc."):
            continue
        hints = typing.get_type_hints(cls.__init__, include_extras=True)
        for pname in inspect.signature(cls.__init__).parameters:
            hint = hints.get(pname)
            plain = (
                typing.get_args(hint)[0] if typing.get_origin(hint) is typing.Annotated else hint
            )
            if plain not in (int, float, int | None, float | None):
                continue
            md = [m for m in getattr(hint, "__metadata__", ()) if isinstance(m, Limits)]
            assert md and ("le" in md[0] or "lt" in md[0]), (name, pname, hint)
            seen += 1
    assert seen >= 8


@pytest.mark.parametrize(
    ("selector", "needle"),
    [
        ('{ name = "alg1", n_cap = 1000000000 }', "n_cap is outside [3, 100]"),
        ('{ name = "fixed", n = [4, 500] }', "n is outside [3, 100]"),
        ('{ name = "crlb_greedy", min_gain = 2.0 }', "min_gain is outside [0, 1)"),
        ('{ name = "alg1_los", max_log_ratio = 1e300 }', "max_log_ratio is outside [-10, 10]"),
    ],
)
def test_selector_parameters_have_upper_bounds(hexloc, tmp_path, selector, needle):
    experiment = _EXPERIMENT.replace(
        'selectors = [{ name = "fixed", n = [4] }, { name = "alg1" }]', f"selectors = [{selector}]"
    )
    cfg = _config(tmp_path, "", experiment)
    out = tmp_path / "run"
    r = hexloc("run", cfg, "--out", out, "--workers", "1", "--no-figures")
    assert r.code == 2, r.err
    r.one_error_line(cfg.name, needle)
    assert not out.exists()


@pytest.mark.parametrize("std", [-1.0, 0.0, math.nan])
def test_solve_refuses_a_non_positive_altitude_std(std):
    from hexloc import solvers

    anchors = np.array([[[0.0, 0, 1], [60, 0, 2], [30, 52, 3], [-30, 52, 1]]] * 3)
    uav = np.array([10.0, 5.0, 30.0])
    r = np.linalg.norm(anchors[0] - uav, axis=1)
    with pytest.raises(ValueError, match="altitude_std") as info:
        solvers.solve(
            "gauss_newton",
            anchors,
            np.repeat((r[1:] - r[0])[None], 3, axis=0),
            range_std=np.ones((3, 4)),
            x0=np.repeat(uav[None] + 1.0, 3, axis=0),
            altitude=np.full(3, 30.0),
            altitude_std=std,
        )
    assert "\n" not in str(info.value)


def test_fixed_selector_beyond_the_candidates_is_refused():
    from hexloc import selection
    from hexloc.selection import SelectionInputs

    rng = np.random.default_rng(0)
    inputs = SelectionInputs(
        d_rssi=np.sort(rng.uniform(10, 100, (2, 7)), axis=1), h_meas=np.full(2, 20.0)
    )
    with pytest.raises(ValueError, match="n = 10 exceeds the 7 candidates"):
        selection.get("fixed", n=10)(inputs)
    assert selection.get("fixed", n=10, clip=True)(inputs).sum(axis=1).tolist() == [7, 7]


def test_workers_capped_to_the_cores_with_a_note(hexloc, tmp_path, monkeypatch):
    from hexloc.experiment.executors import LocalExecutor

    monkeypatch.setattr(os, "cpu_count", lambda: 1)
    assert LocalExecutor(1000).n_workers == 1
    assert LocalExecutor(1000).capped_from == 1000
    assert LocalExecutor(1).capped_from is None
    out = tmp_path / "run"
    r = hexloc("run", BASE, "--out", out, "--workers", "1000", "--no-figures")
    assert r.code == 0, r.err
    assert len(r.lines) == 1 and r.lines[0].startswith("hexloc: note: --workers 1000 capped to 1")
    assert _manifest(out)["complete"] is True


# -----------------------------------------------------------------------------------------
# Readers of a run check the journal's sizes and checksums, as --resume does
# -----------------------------------------------------------------------------------------


def _chunks(run: Path) -> list[Path]:
    return sorted((run / "rows").rglob("*.parquet"))


def _flip_a_byte(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))


def _swap(a: Path, b: Path) -> None:
    da, db = a.read_bytes(), b.read_bytes()
    a.write_bytes(db)
    b.write_bytes(da)


@pytest.mark.parametrize(
    "damage",
    [
        pytest.param(lambda c: _flip_a_byte(c[0]), id="byte-flip"),
        pytest.param(lambda c: _swap(c[0], c[-1]), id="swapped"),
        pytest.param(lambda c: c[0].write_bytes(b""), id="zero-bytes"),
        pytest.param(lambda c: shutil.copyfile(c[-1], c[0]), id="rewritten"),
    ],
)
def test_plot_refuses_damaged_rows_naming_the_chunk(hexloc, tmp_path, done_run, damage):
    run = _copy_run(done_run, tmp_path)
    chunks = _chunks(run)
    assert len(chunks) >= 2
    damage(chunks)
    before = _tree(run)
    r = hexloc("plot", run)
    assert r.code == 2, r.err
    r.one_error_line("chunk ", "rows/", ".parquet", "--resume")
    assert _tree(run) == before  # no new summary, figures or report


def test_library_readers_refuse_damaged_rows(tmp_path, done_run):
    from hexloc import results
    from hexloc.experiment.store import StoreError

    run = _copy_run(done_run, tmp_path)
    _flip_a_byte(_chunks(run)[0])
    with pytest.raises(StoreError, match="fails its checksum"):
        results.collect(run)


@pytest.mark.slow
def test_plot_writes_a_garbage_summary_again(hexloc, tmp_path, done_run):
    run = _copy_run(done_run, tmp_path)
    good = json.loads((run / "summary.json").read_text())
    (run / "summary.json").write_text("{not json")
    r = hexloc("plot", run)
    assert r.code == 0, r.err
    assert len(r.lines) == 1, r.err  # the warning, naming the file
    assert r.lines[0].startswith("hexloc: warning: ")
    assert "summary.json" in r.lines[0] and "written again" in r.lines[0]
    again = json.loads((run / "summary.json").read_text())
    for key, value in good.items():
        assert again[key] == value, key


def test_resume_after_the_manifest_was_deleted_keeps_the_rows(hexloc, tmp_path):
    run = tmp_path / "run"
    r = hexloc("run", BASE, "--out", run, "--workers", "1", "--no-figures")
    assert r.code == 0, r.err
    # A partial run's chunks live in the journal; drop the manifest and one chunk.
    from hexloc.experiment.store import RunStore

    recs = RunStore(run).records()
    journal = "\n".join(json.dumps({"key": k, **v}) for k, v in sorted(recs.items()))
    (run / "chunks.jsonl").write_text(journal + "\n")
    (run / "manifest.json").unlink()
    first = _chunks(run)[0]
    kept = {p: p.stat().st_mtime_ns for p in _chunks(run)[1:]}
    first.unlink()
    r = hexloc("run", BASE, "--out", run, "--resume", "--workers", "1", "--no-figures")
    assert r.code == 0, r.err
    assert first.exists() and _manifest(run)["complete"] is True
    assert all(p.stat().st_mtime_ns == t for p, t in kept.items())  # not computed again


def test_manifest_of_an_unknown_format_is_refused(hexloc, tmp_path, done_run):
    run = _copy_run(done_run, tmp_path)
    m = _manifest(run)
    m["format"], m["complete"] = 99, False
    (run / "manifest.json").write_text(json.dumps(m))
    r = hexloc("run", BASE, "--out", run, "--resume", "--workers", "1", "--no-figures")
    assert r.code == 2, r.err
    r.one_error_line("manifest.json", "'format' = 99")
    r = hexloc("plot", run)
    assert r.code == 2, r.err
    r.one_error_line("manifest.json", "'format' = 99")


# -----------------------------------------------------------------------------------------
# Odd files and environments
# -----------------------------------------------------------------------------------------


def test_a_fifo_or_a_device_as_the_config_is_refused(hexloc, tmp_path):
    fifo = tmp_path / "pipe.toml"
    os.mkfifo(fifo)
    for cfg in (fifo, Path("/dev/zero")):
        r = hexloc("run", cfg, "--out", tmp_path / "run", "--workers", "1")
        assert r.code == 2, r.err
        r.one_error_line(str(cfg), "not a regular file")
    assert not (tmp_path / "run").exists()


def test_a_byte_order_mark_is_accepted(tmp_path):
    from hexloc.experiment import load_config

    cfg = tmp_path / "bom.toml"
    cfg.write_bytes(b"\xef\xbb\xbf" + BASE.read_bytes())
    assert load_config(cfg).name == "adv"


def test_a_plugin_path_that_is_a_directory(hexloc, tmp_path):
    (tmp_path / "rules.py").mkdir()
    cfg = tmp_path / "case.toml"
    cfg.write_text('plugins = ["rules.py"]\n' + BASE.read_text())
    r = hexloc("run", cfg, "--out", tmp_path / "run", "--workers", "1", "--no-figures")
    assert r.code == 2, r.err
    r.one_error_line("rules.py", "is a directory")


def test_dask_executor_without_dask(hexloc, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import raises ImportError
    out = tmp_path / "run"
    r = hexloc("run", BASE, "--out", out, "--executor", "dask", "--no-figures")
    assert r.code != 0
    r.one_error_line("--executor dask", "pip install")
    assert not out.exists(), _tree(out)


# -----------------------------------------------------------------------------------------
# Plugins inside the error contract: one line naming plugin, file, call and what was wrong
# -----------------------------------------------------------------------------------------

_BAD_PLUGINS = [
    (
        "adv_shape",
        "from hexloc.selection import Selector, register\nimport numpy as np\n"
        "@register('adv_shape')\nclass S(Selector):\n"
        "    def _select(self, inputs):\n        return np.ones((2, 2))\n",
        '{ name = "adv_shape" }',
        '{ method = "gd", weights = "equal" }',
        ["selector 'adv_shape'", "_select(inputs)", "returned float64 (2, 2), expected bool"],
    ),
    (
        "adv_raises",
        "from hexloc.selection import Selector, register\n"
        "@register('adv_raises')\nclass S(Selector):\n"
        "    def _select(self, inputs):\n        raise KeyError('oops')\n",
        '{ name = "adv_raises" }',
        '{ method = "gd", weights = "equal" }',
        ["selector 'adv_raises'", "_select(inputs) raised KeyError"],
    ),
    (
        "adv_none",
        "from hexloc.solvers import register\n"
        "@register('adv_none')\ndef solve_none(problem):\n    return None\n",
        '{ name = "alg1" }',
        '{ method = "adv_none", weights = "equal" }',
        ["solver 'adv_none'", "solve_none(problem)", "returned None, expected a RawResult"],
    ),
]


@pytest.mark.parametrize(
    ("stem", "code", "selector", "solver", "needles"),
    [pytest.param(*case, id=case[0]) for case in _BAD_PLUGINS],
)
def test_a_failing_plugin_is_one_line(hexloc, tmp_path, stem, code, selector, solver, needles):
    (tmp_path / f"{stem}.py").write_text(code)
    cfg = tmp_path / "case.toml"
    cfg.write_text(
        f'plugins = ["{stem}.py"]\n{_HEAD}\n[scenario]\nh_uav = 25.0\nrings = 2\n\n'
        f'[[experiments]]\nname = "e"\nselectors = [{selector}]\nsolvers = [{solver}]\n'
    )
    out = tmp_path / "run"
    r = hexloc("run", cfg, "--out", out, "--workers", "1", "--no-figures")
    assert r.code == 1, r.err
    r.one_error_line(f"plugin {tmp_path / stem}.py", *needles)
    r = hexloc("run", cfg, "--out", tmp_path / "run2", "--workers", "1", "--no-figures", "-v")
    assert r.code == 1 and "Traceback" in r.err  # the traceback only with --verbose


def test_a_plugins_own_parameters_are_bounded(hexloc, tmp_path):
    (tmp_path / "adv_radius.py").write_text(
        "from typing import Annotated\n"
        "from hexloc.plugins import limits\n"
        "from hexloc.selection import FixedSelector, register\n"
        "@register('adv_radius')\nclass R(FixedSelector):\n"
        "    def __init__(self, radius: Annotated[float, limits(gt=0, le=500, unit='m')] = 1.0):\n"
        "        super().__init__(4)\n"
    )
    cfg = tmp_path / "case.toml"
    for value, needle in (("1e9", "(0, 500] m (got 1000000000.0)"), ("true", "(got True)")):
        cfg.write_text(
            f'plugins = ["adv_radius.py"]\n{_HEAD}\n[scenario]\nh_uav = 25.0\nrings = 2\n\n'
            f'[[experiments]]\nname = "e"\n'
            f'selectors = [{{ name = "adv_radius", radius = {value} }}]\n'
            'solvers = [{ method = "gd", weights = "equal" }]\n'
        )
        r = hexloc("run", cfg, "--out", tmp_path / "run", "--workers", "1", "--no-figures")
        assert r.code == 2, r.err
        r.one_error_line("selectors.0.radius", needle)


def test_a_plugin_solvers_options_are_bounded(hexloc, tmp_path):
    (tmp_path / "adv_opt.py").write_text(
        "from typing import Annotated\n"
        "from hexloc.plugins import limits\n"
        "from hexloc.solvers import register, SOLVERS\n"
        "@register('adv_opt')\n"
        "def adv_opt(problem, *, step: Annotated[float, limits(gt=0, le=5, unit='m')] = 1.0):\n"
        "    return SOLVERS['gd'](problem)\n"
    )
    cfg = tmp_path / "case.toml"
    cfg.write_text(
        f'plugins = ["adv_opt.py"]\n{_HEAD}\n[scenario]\nh_uav = 25.0\nrings = 2\n\n'
        '[[experiments]]\nname = "e"\nselectors = [{ name = "alg1" }]\n'
        'solvers = [{ method = "adv_opt", options = { step = 50.0 } }]\n'
    )
    r = hexloc("run", cfg, "--out", tmp_path / "run", "--workers", "1", "--no-figures")
    assert r.code == 2, r.err
    r.one_error_line("solver 'adv_opt' option step is outside (0, 5] m (got 50.0)")


def test_a_plugin_calling_sys_exit_on_import(hexloc, tmp_path):
    (tmp_path / "adv_exit.py").write_text("import sys\nsys.exit(0)\n")
    cfg = tmp_path / "case.toml"
    cfg.write_text('plugins = ["adv_exit.py"]\n' + BASE.read_text())
    out = tmp_path / "run"
    r = hexloc("run", cfg, "--out", out, "--workers", "1", "--no-figures")
    assert r.code == 2, r.err
    r.one_error_line("adv_exit.py", "sys.exit(0)")
    assert not out.exists()


def _hexloc_shell(redirect: str) -> subprocess.CompletedProcess:
    src = str(Path(__file__).resolve().parents[1] / "src")
    env = {**os.environ, "PYTHONPATH": src + os.pathsep + os.environ.get("PYTHONPATH", "")}
    return subprocess.run(
        f"'{sys.executable}' -m hexloc --version {redirect}",
        shell=True,
        stderr=subprocess.PIPE,
        env=env,
        text=True,
        timeout=120,
    )


def test_a_closed_stdout_is_no_traceback():
    p = _hexloc_shell(">&-")
    assert p.returncode == 0, p.stderr
    assert "Traceback" not in p.stderr


@pytest.mark.slow
@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_a_full_stdout_is_not_reported_as_a_full_disk():
    p = _hexloc_shell("> /dev/full")
    assert p.returncode != 0
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert lines == ["hexloc: error: cannot write the output: No space left on device [ENOSPC]"]


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_a_run_into_a_full_stdout_names_the_output_not_the_run(tmp_path):
    """The run's folder is fine; only the terminal table could not be written."""
    cfg = _config(tmp_path)
    out = tmp_path / "run"
    src = str(Path(__file__).resolve().parents[1] / "src")
    env = {**os.environ, "PYTHONPATH": src + os.pathsep + os.environ.get("PYTHONPATH", "")}
    cmd = [sys.executable, "-m", "hexloc", "run", str(cfg), "--out", str(out), "--no-figures"]
    with open("/dev/full", "w") as full:
        p = subprocess.run(
            [*cmd, "--workers", "1"], stdout=full, stderr=subprocess.PIPE, env=env, text=True
        )
    assert p.returncode == 1
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert lines == [
        "hexloc: error: cannot write the output: No space left on device [ENOSPC]; "
        f"the run is complete in {out}"
    ], p.stderr
    assert (out / "summary.json").is_file()


# -- the localizer's logs -------------------------------------------------------------------


def _uwb_log(folder, tdoa_rows, anchors=4):
    folder.mkdir()
    ids = "\n".join(f"{k},{k % 2 * 5.0},{k // 2 * 5.0},{k % 3 * 1.0}" for k in range(anchors))
    (folder / "anchors.csv").write_text("id,x,y,z\n" + ids + "\n")
    (folder / "tdoa.csv").write_text("t,i,j,tdoa\n" + tdoa_rows)
    return folder


@pytest.mark.slow
@pytest.mark.parametrize(
    ("rows", "match"),
    [
        ("0.0,0,7,0.5\n0.1,1,2,0.3\n", "anchor 7 is not in anchors"),
        ("0.0,0,1,x\n0.1,1,2,0.3\n", "line 2: tdoa: is not a finite number"),
        ("", "no rows after the header"),
        ("0.5,0,1,0.5\n0.1,1,2,0.3\n", "line 3: t: goes backwards"),
        ("0.0,0,1,0.5\n0.1,0,1,0.3\n0.2,1,0,0.1\n", "every row pairs the anchors 0, 1"),
        ("0.0,2,2,0.5\n", "pairs anchor 2 with itself"),
    ],
    ids=["unknown-anchor", "non-numeric", "empty", "backwards", "one-pair", "same-anchor"],
)
def test_bad_measurement_logs_are_one_line_and_leave_nothing(tmp_path, rows, match):
    folder = _uwb_log(tmp_path / "log", rows)
    out = tmp_path / "out"
    res = subprocess.run(
        [sys.executable, "-m", "hexloc", "locate", str(folder), "--out", str(out)],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 2
    assert res.stderr.startswith("hexloc: error: ") and res.stderr.count("\n") == 1
    assert match in res.stderr and str(folder) in res.stderr
    assert not out.exists()
