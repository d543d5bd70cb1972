"""The command line as a newcomer meets it: verdicts, help, widths, hints."""

from __future__ import annotations

import io

from rich.console import Console

from hexloc import cli
from hexloc.results.claims import VERDICTS, deciding_margin, verdict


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
    sources += ["claim verdict margin [m] noise +- [m] evidence", "- +0.050 0.010 +0.012 0.034"]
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
