"""The command line as a newcomer meets it: verdicts, help, widths, hints."""

from __future__ import annotations

import io
from pathlib import Path

import pytest
from rich.console import Console

from hexloc import cli
from hexloc.results.claims import VERDICTS, deciding_margin, verdict

TINY = Path(__file__).parent / "data" / "tiny.toml"


def _claim(cid: str, supported: bool, *, resolved: bool = True, evaluated: bool = True, **ev):
    evidence = {"evaluated": evaluated, "summary": f"{cid} evidence text", "resolved": resolved}
    evidence.update(ev)
    return {"id": cid, "statement": "...", "supported": supported, "evidence": evidence}


#: One claim of each kind of evidence, as ``summary.json`` holds them.
CLAIMS = [
    _claim(
        "C1",
        True,
        resolved=True,
        per_config=[
            {"interior": True, "gain_vs_n20": 0.05, "noise": 0.01},
            {"interior": True, "gain_vs_n20": 0.08, "noise": 0.10},
            {"interior": False, "gain_vs_n20": 0.0, "noise": 0.02},
        ],
    ),
    _claim("C2", False, resolved=False, worst_margin=0.012, worst_noise=0.034),
    _claim("C3", True, resolved=True, worst_rmse_margin=-0.2, worst_noise=0.05),
    _claim("C4", False, evaluated=False, resolved=False),
]


def _render(renderable, width: int = 80) -> str:
    buf = io.StringIO()
    Console(file=buf, width=width, emoji=False, highlight=False).print(renderable)
    return buf.getvalue()


_BOX = str.maketrans({c: " " for c in "│┃┏┓┗┛┡┩┣┫┳┻╇╋━─┌┐└┘├┤┬┴┼"})


def _broken_words(rendered: str, sources: list[str]) -> set[str]:
    """Tokens of a rendered table that are no word of its cells' texts (a word broken
    across lines shows up as two such pieces)."""
    words = {w for text in sources for w in text.split()}
    return {w for w in rendered.translate(_BOX).split() if w not in words}


def test_verdicts_say_when_the_noise_decides() -> None:
    assert [verdict(c) for c in CLAIMS] == [
        "supported",
        "not resolved at this trial count",
        "supported",
        "not evaluated",
    ]
    assert set(map(verdict, CLAIMS)) <= set(VERDICTS)
    # A summary of an older version, without "resolved": a plain verdict.
    old = {"id": "C2", "supported": False, "evidence": {"evaluated": True}}
    assert verdict(old) == "not supported"


def test_deciding_margin_per_claim() -> None:
    ev = [c["evidence"] for c in CLAIMS]
    # C1: the interior gain that stands out most from its noise (0.05 - 0.01 > 0.08 - 0.10).
    assert deciding_margin(ev[0]) == (0.05, 0.01)
    assert deciding_margin(ev[1]) == (0.012, 0.034)
    assert deciding_margin(ev[2]) == (-0.2, 0.05)
    assert deciding_margin(ev[3]) == (None, None)


def test_claims_table_shows_verdict_margin_and_noise() -> None:
    table = cli._claims_table({"claims": CLAIMS})
    text = _render(table, width=80)
    assert max(len(line) for line in text.splitlines()) <= 80
    flat = " ".join(text.split())
    for needle in ("supported", "not evaluated", "+0.012", "0.034", "-0.200", "+0.050"):
        assert needle in flat, needle
    # Every word whole: the long verdict wraps between words.
    sources = [*VERDICTS, "The paper's claims (gd, equal weights, crb)"]
    sources += ["claim verdict margin [m] noise [m] evidence", "- +0.050 0.010 +0.012 0.034"]
    sources += ["-0.200 0.050", str(table.caption)]
    sources += [f"{c['id']} evidence text" for c in CLAIMS]
    assert not _broken_words(text, sources)
    assert "not resolved" in flat


def test_claims_note_points_a_quick_run_to_the_full_one() -> None:
    note = cli._claims_note({"claims": CLAIMS}, trials=50, quick=True)
    assert "50 trials per point" in note
    assert "Not resolved here: C2." in note
    assert "hexloc reproduce without --quick (1,000 trials per point)" in note
    full = cli._claims_note({"claims": CLAIMS}, trials=1000, quick=False)
    assert "--quick" not in full and "--trials" in full
    settled = cli._claims_note({"claims": [CLAIMS[0]]}, trials=1000, quick=False)
    assert "Not resolved here" not in settled and "--trials" not in settled


# -- the command line ----------------------------------------------------------------------


@pytest.fixture
def hexloc(capsys):
    """Run ``hexloc ARGS`` in-process; return (exit code, stdout, stderr)."""

    def call(*args: object) -> tuple[int, str, str]:
        capsys.readouterr()
        try:
            cli.main([str(a) for a in args])
            code = 0
        except SystemExit as e:
            code = int(e.code or 0)
        cap = capsys.readouterr()
        return code, cap.out, cap.err

    return call


@pytest.mark.parametrize("command", [[], ["run"], ["reproduce"], ["plot"], ["figure"]])
def test_h_is_help_and_fits_80_columns(hexloc, command) -> None:
    code, out, err = hexloc(*command, "-h")
    assert code == 0 and err == ""
    assert out == hexloc(*command, "--help")[1]
    assert out.startswith("Usage: hexloc")
    assert "{" not in out.splitlines()[0]  # "hexloc run [OPTIONS] CONFIG", no "{CONFIG}"
    assert max(len(line) for line in out.splitlines()) <= 80
    if command:
        assert "-q, --quiet" in out and "-v, --verbose" in out


def test_usage_lines_name_the_arguments(hexloc) -> None:
    assert hexloc("run", "-h")[1].startswith("Usage: hexloc run [OPTIONS] CONFIG\n")
    assert hexloc("plot", "-h")[1].startswith("Usage: hexloc plot [OPTIONS] RUN_DIR\n")
    assert hexloc("figure", "-h")[1].startswith("Usage: hexloc figure [OPTIONS] NAME\n")


def test_reproduce_help_shows_the_default_out(hexloc) -> None:
    flat = " ".join(hexloc("reproduce", "-h")[1].split())
    assert "results/paper" in flat and "results/paper-quick" in flat


@pytest.mark.slow
def test_quiet_and_verbose_together_is_one_line_error(hexloc, tmp_path) -> None:
    code, out, err = hexloc("figure", "eta", "--out", tmp_path, "-q", "-v")
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("hexloc: error: -q/--quiet and -v/--verbose")
    assert not any(tmp_path.iterdir())


def _tiny_config(tmp_path: Path, name: str, seed: int = 7) -> Path:
    text = TINY.read_text().replace("trials = 60", "trials = 20").replace("trials = 40", "")
    path = tmp_path / f"{name}.toml"
    path.write_text(
        text.replace('name = "tiny"', f'name = "{name}"').replace("seed = 7", f"seed = {seed}")
    )
    return path


@pytest.mark.slow
def test_quiet_verbose_and_a_true_hint_for_a_run_directory(hexloc, tmp_path) -> None:
    cfg = _tiny_config(tmp_path, "tiny")
    out = tmp_path / "run"
    common = ("--no-figures", "--workers", "1")
    code, stdout, err = hexloc("run", cfg, "--out", out, *common, "-q")
    assert (code, stdout) == (0, ""), err
    # The same config again: complete, so --resume would compute nothing; say so.
    code, _, err = hexloc("run", cfg, "--out", out, *common)
    assert code == 2 and "of this config, complete" in err and f"hexloc plot {out}" in err
    assert "--resume computes nothing more" in err
    # Another config: --resume is refused for it, so the hint must not suggest it.
    other = _tiny_config(tmp_path, "other", seed=8)
    code, _, err = hexloc("run", other, "--out", out, *common)
    assert code == 2 and "different config" in err and "--resume" not in err
    code, _, err = hexloc("run", other, "--out", out, *common, "--resume")
    assert code == 2 and "different config" in err and "choose another --out" in err
    # -v: every file written, one per line, after the count.
    code, stdout, err = hexloc("plot", out, "-v")
    assert code == 0, err
    lines = stdout.splitlines()
    assert lines[0].endswith(f"figure files in {out / 'figures'}")
    assert f"{out / 'figures' / 'eta_surface.png'}" in {line.strip() for line in lines[1:]}


def test_progress_line_fits_80_columns() -> None:
    from rich.progress import Progress

    buf = io.StringIO()
    con = Console(file=buf, width=80, force_terminal=True, color_system=None)
    bar = Progress(*cli._progress_columns(), console=con, expand=True)
    task = bar.add_task("a-study-with-a-rather-long-descriptive-name", total=12_345_678)
    bar.update(task, completed=2_345_678)
    con.print(bar.make_tasks_table(bar.tasks))
    lines = buf.getvalue().splitlines()
    assert len(lines) == 1 and len(lines[0]) <= 80, lines
    assert "2345678/12345678" in lines[0] and "ETA" in lines[0]


def test_summary_tables_keep_words_whole_at_80_columns(tmp_path) -> None:
    groups = []
    for exp, sels in (
        ("setup1", ["fixed", "alg1", "objective", "crlb_greedy", "oracle"]),
        ("setup2", ["empirical", "alg1"]),
    ):
        for point, (h, r, d) in enumerate([(20.0, 60.0, 0.0), (30.0, 120.0, -0.4)]):
            for solver, weights in (("gauss_newton", "rssi"), ("gd", "equal")):
                for sel in sels:
                    for n in [3, 20] if sel == "fixed" else [None]:
                        groups.append(
                            {
                                "experiment": exp,
                                "point": point,
                                "h_uav": h,
                                "spacing": r,
                                "delta_los": d,
                                "selector": sel,
                                "n_fixed": n,
                                "solver": solver,
                                "weights": weights,
                                "measurement": "crb",
                                "rmse": 1.234 + (n or 0),
                                "mean_n_used": 11.6,
                                "p90_h": 0.64,
                                "p90_v": 1.18,
                            }
                        )
    summary = {"groups": groups}
    for pct in (False, True):
        text = _render(cli._summary_table(summary, percentiles=pct, max_rows=None), width=80)
        assert max(len(line) for line in text.splitlines()) <= 80
        flat = text.translate(_BOX)
        for word in ("gauss_newton/rssi", "setup1:", "h=30", "R=120", "dLOS=-0.4", "(N=3)"):
            assert word in flat.split(), word
        assert "…" not in text


def test_an_interrupt_inside_a_compiled_kernel_is_an_interrupt():
    """Ctrl-C or SIGTERM while numba code runs surfaces as a SystemError caused by the
    handler's KeyboardInterrupt: the command ends as interrupted (130), not with a
    traceback."""
    import typer

    from hexloc._cli_errors import _dispatch
    from hexloc._cli_output import _state

    app = typer.Typer()

    @app.command()
    def boom() -> None:
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as err:
            raise SystemError("CPUDispatcher returned a result with an exception set") from err

    _state["signal"] = None
    assert _dispatch(app, []) == 130
