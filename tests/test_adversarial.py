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
