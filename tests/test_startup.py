"""Start-up: what ``hexloc --version`` and ``--help`` import, and the early-started workers.

The imports are read from ``sys.modules`` of a fresh interpreter, not timed: the speed
itself is measured by ``benchmarks/bench_startup.py``.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

#: Libraries a command loads only when it needs them.
HEAVY = ("numba", "pandas", "pyarrow", "matplotlib", "dask", "distributed", "scipy", "numpy")

SRC = Path(__file__).resolve().parents[1] / "src"

_PROBE = """
import json, sys
args, heavy = json.loads(sys.argv[1]), json.loads(sys.argv[2])
from hexloc import cli
try:
    cli.main(args)
except SystemExit:
    pass
print(json.dumps(sorted(m for m in sys.modules if m.split(".")[0] in heavy)))
"""


def _imported(*args: str) -> list[str]:
    proc = subprocess.run(
        [sys.executable, "-c", _PROBE, json.dumps(args), json.dumps(HEAVY)],
        capture_output=True,
        text=True,
        check=True,
        env={"PYTHONPATH": str(SRC), "PATH": "/usr/bin:/bin", "COLUMNS": "100"},
    )
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("args", [("--version",), ("--help",), ("run", "--help"), ()])
def test_version_and_help_import_nothing_heavy(args):
    assert _imported(*args) == []


def test_import_hexloc_is_light():
    code = (
        f"import sys, hexloc; print(sorted(m for m in sys.modules if m.split('.')[0] in {HEAVY!r}))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=True,
        env={"PYTHONPATH": str(SRC), "PATH": "/usr/bin:/bin"},
    )
    assert out.stdout.strip() == "[]"
    assert "importlib.metadata" not in out.stdout


def test_version_is_looked_up_lazily():
    import hexloc

    assert isinstance(hexloc.__version__, str) and hexloc.__version__
    assert "__version__" in dir(hexloc)
    assert hexloc.version_info()["version"] == hexloc.__version__


def test_report_without_figures_imports_no_matplotlib(tmp_path):
    """The report's text modules register every report section without a plotting
    library (the figure modules load only to draw)."""
    code = (
        "import sys\n"
        "from hexloc.render import _jobs, markdown\n"
        "_jobs.load_report()\n"
        "names = [getattr(f, '__module__', '') for f in markdown.REPORT_SECTIONS]\n"
        "print('matplotlib' in sys.modules, 'hexloc.render.markdown_nlos' in names)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=True,
        env={"PYTHONPATH": str(SRC), "PATH": "/usr/bin:/bin"},
    )
    assert out.stdout.split() == ["False", "True"]


def test_the_command_answers_version_without_its_command_line_machinery():
    """``hexloc --version`` (the console entry point) loads neither typer nor rich, and
    prints what the full command prints."""
    code = (
        "import sys; sys.argv = ['hexloc', '--version']\n"
        "from hexloc.__main__ import main\n"
        "main()\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('typer', 'rich', 'click')))\n"
    )
    env = {"PYTHONPATH": str(SRC), "PATH": "/usr/bin:/bin"}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env
    )
    first, loaded = out.stdout.strip().splitlines()
    assert loaded == "[]"
    full = subprocess.run(
        [sys.executable, "-c", "from hexloc import cli; cli.main(['--version'])"],
        capture_output=True,
        text=True,
        env=env,
    )
    assert full.stdout.strip() == first and first.startswith("hexloc ")
