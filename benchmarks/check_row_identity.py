"""How reproducible are the quick config's rows under changes that must not matter?

The rows of ``configs/quick.toml`` (50 trials per point, one chunk per point) are run
several ways that must not change a number, and every way is compared row by row with the
default one (rows matched on experiment, point, trial, selector, n_fixed, solver, weights):

``w2``
    two local worker processes instead of one;
``t100`` / ``t200`` (``t1000``)
    100 (200, 1000) trials per point in one chunk: the first 50 trials are the same trials
    (same random blocks), now solved in a batch two (four, twenty) times as large;
``rb1-c10`` / ``rb1-c1`` (``rb1-c25``, ``rb1-c5``) against ``rb1-c50``
    ``rng_block = 1`` (so other trials than the quick config's) in chunks of 10 and 1
    (25, 5) trials against one chunk of 50: the same trials in batches down to one trial
    (times the selector masks);
``numpy`` / ``numpy-t200`` / ``numpy-rb1-c1``
    the numpy reference solvers instead of the compiled ones (trees that have both).

The chunk size must be a multiple of ``rng_block``, hence the larger batches by more
trials per point and the smaller ones with ``rng_block = 1``. Rows of the ``empirical``
selector whose N changes with the trial count (it is the best fixed N of the source
experiment over all its trials) are another problem and are counted as unmatched.

For each comparison: rows that differ in any bit (any column), rows beyond the regression
test's tolerance (a float column other than iterations, cost and converged differing by
more than 1e-7 m + 1e-9 relative), rows whose ``error_3d`` moved beyond that tolerance and
by how much, split into gauss_newton rows, gd rows that converged and gd rows that stopped
at the pass cap.

``--baseline DIR`` runs the same on another checkout (e.g. a worktree of the first release,
``git worktree add /tmp/rel1 <commit>`` with its own ``.venv``), with that checkout's own
``configs/quick.toml`` and interpreter (``DIR/.venv/bin/python``, or ``DIR=PYTHON`` for
another environment, e.g. one with another numpy; the default rows of two environments of
one checkout are compared too). ``--reference FILE`` adds a comparison of each tree's
default rows with a stored rows file (e.g. the committed
``tests/data/reference/quick_rows.parquet`` of some revision). ``--only V ...`` runs only
those variants (and the default).

Run: ``.venv/bin/python benchmarks/check_row_identity.py --quick [--baseline DIR[=PYTHON]]
[--reference FILE ...]``. ``--quick`` leaves out the variants in brackets above. A run of
the quick config takes seconds (the 1-trial chunks: a minute or two); rows are kept in
``--work`` (default /tmp/row_identity) and reused with ``--reuse``. Output: the table on
stdout and ``benchmarks/out/row_identity.json``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
KEYS = ["experiment", "point", "selector", "n_fixed", "solver", "weights", "trial"]
#: The regression test's tolerance on float columns. [m] and relative.
ATOL = 1e-7
RTOL = 1e-9
LOOSE = {"iterations", "cost", "converged"}
#: The quick config's cap on gd passes.
GD_CAP = 300


# --------------------------------------------------------------------------- one run


def rows_main(argv: list[str]) -> None:
    """``_rows``: run the quick config of the tree this interpreter imports; write rows."""
    import tempfile
    import tomllib

    from hexloc.experiment import parse_config, run
    from hexloc.experiment.executors import LocalExecutor

    ap = argparse.ArgumentParser(prog="check_row_identity.py _rows")
    ap.add_argument("--config", type=Path, required=True)
    ap.add_argument("--trials", type=int, required=True)
    ap.add_argument("--chunk", type=int, default=None)
    ap.add_argument("--rng-block", type=int, default=None)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--backend", default=None)
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args(argv)
    data = tomllib.loads(a.config.read_text())
    data["trials"] = a.trials
    data["chunk_size"] = a.chunk or a.trials  # default: one chunk per point
    if a.rng_block is not None:
        data["rng_block"] = a.rng_block
    for e in data["experiments"]:
        e.pop("trials", None)
        if a.backend is not None:
            for s in e["solvers"]:
                if s["method"] in ("gd", "gauss_newton"):
                    s["options"] = {**s.get("options", {}), "backend": a.backend}
    cfg = parse_config(data, source=str(a.config))
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        store = run(cfg, Path(tmp) / "run", executor=LocalExecutor(a.workers))
        df = store.read_rows()
    seconds = time.perf_counter() - t0
    df = df.sort_values(KEYS, na_position="first").reset_index(drop=True)
    df.to_parquet(a.out, index=False)
    print(json.dumps({"rows": len(df), "seconds": seconds}))


# --------------------------------------------------------------------------- compare


def _bits_equal(a, b):
    """Element-wise: equal in every bit (floats: same bytes, so NaN == NaN, 0.0 != -0.0)."""
    import numpy as np

    if a.dtype.kind == "f" and b.dtype.kind == "f":
        return a.astype(np.float64).view(np.int64) == b.astype(np.float64).view(np.int64)
    return np.asarray(a == b)


def compare(ref, new) -> dict:
    """Row-by-row comparison of two rows frames (``ref`` is the default run)."""
    import numpy as np
    import pandas as pd

    lim = min(int(ref["trial"].max()), int(new["trial"].max())) + 1
    ref = ref[ref["trial"] < lim]
    new = new[new["trial"] < lim]
    cols = [c for c in ref.columns if c in new.columns and c not in KEYS]
    m = pd.merge(
        ref[KEYS + cols],
        new[KEYS + cols],
        on=KEYS,
        how="outer",
        suffixes=("_a", "_b"),
        indicator=True,
    )
    both = m[m["_merge"] == "both"]
    # A row whose node count differs is another problem (the empirical selector's N is the
    # best fixed N over all trials of its source, so it may change with the trial count).
    other = both["n_used_a"].to_numpy() != both["n_used_b"].to_numpy()
    both = both[~other].reset_index(drop=True)
    n = len(both)
    bitdiff = np.zeros(n, dtype=bool)
    beyond = np.zeros(n, dtype=bool)
    for c in cols:
        a, b = both[f"{c}_a"].to_numpy(), both[f"{c}_b"].to_numpy()
        if a.dtype.kind in "fc" or b.dtype.kind in "fc":
            a, b = a.astype(float), b.astype(float)
            bitdiff |= ~_bits_equal(a, b)
            if c not in LOOSE:
                with np.errstate(invalid="ignore"):
                    close = np.abs(a - b) <= ATOL + RTOL * np.abs(a)
                close |= np.isnan(a) & np.isnan(b)
                beyond |= ~close
        else:
            sa, sb = pd.Series(a), pd.Series(b)
            same = (sa.eq(sb) | (sa.isna() & sb.isna())).to_numpy(dtype=bool, na_value=False)
            bitdiff |= ~same
            if c not in LOOSE:
                beyond |= ~same
    e_a, e_b = both["error_3d_a"].to_numpy(float), both["error_3d_b"].to_numpy(float)
    with np.errstate(invalid="ignore"):
        de = np.abs(e_a - e_b)
    de = np.where(np.isnan(e_a) & np.isnan(e_b), 0.0, de)
    de = np.where(np.isnan(e_a) ^ np.isnan(e_b), np.inf, de)
    moved = de > ATOL + RTOL * np.nan_to_num(np.abs(e_a))
    solver = both["solver"].to_numpy()
    capped = (both["iterations_a"].to_numpy() >= GD_CAP) | (
        both["iterations_b"].to_numpy() >= GD_CAP
    )
    groups = {
        "gauss_newton": solver == "gauss_newton",
        "gd converged": (solver == "gd") & ~capped,
        "gd capped": (solver == "gd") & capped,
    }
    out = {
        "rows": int(n),
        "unmatched": int((m["_merge"] != "both").sum() + other.sum()),
        "bit_different": int(bitdiff.sum()),
        "beyond_tol": int(beyond.sum()),
        "moved": int(moved.sum()),
        "max_d_error_3d": float(de.max()) if n else 0.0,
        "groups": {},
    }
    for g, sel in groups.items():
        b = moved & sel
        d = de[b]
        out["groups"][g] = {
            "rows": int(sel.sum()),
            "bit_different": int((bitdiff & sel).sum()),
            "beyond_tol": int((beyond & sel).sum()),
            "moved": int(b.sum()),
            "min_d": float(d.min()) if d.size else 0.0,
            "max_d": float(d.max()) if d.size else 0.0,
        }
    return out


# --------------------------------------------------------------------------- driver

LEGEND = """
rows: matched rows (the trials both runs have); unm: unmatched, or n_used differs;
bits: rows differing in any bit of any column;
>tol: rows beyond 1e-7 m + 1e-9 rel in a float column other than iterations/cost
      (the regression test's rule);
moved: rows whose error_3d moved beyond 1e-7 m + 1e-9 rel;
per group: moved / rows of the group (min..max |d error_3d| of the moved rows) [m];
gd capped: gd rows at the pass cap (300) in either run."""


def _run(
    python: str, tree: Path, tag: str, label: str, args: dict, work: Path, reuse: bool
) -> Path:
    out = work / f"{tag}-{label}.parquet"
    if reuse and out.exists():
        return out
    cmd = [python, str(Path(__file__).resolve()), "_rows"]
    cmd += ["--config", str(tree / "configs" / "quick.toml"), "--out", str(out)]
    for k, v in args.items():
        cmd += [f"--{k}", str(v)]
    t0 = time.perf_counter()
    res = subprocess.run(cmd, cwd=tree, capture_output=True, text=True)
    if res.returncode:
        sys.stderr.write(res.stderr)
        raise SystemExit(f"{tree} {label}: failed")
    info = json.loads(res.stdout.strip().splitlines()[-1])
    print(
        f"  ran {tag} {label}: {info['rows']} rows in {info['seconds']:.0f} s "
        f"(wall {time.perf_counter() - t0:.0f} s)",
        file=sys.stderr,
        flush=True,
    )
    return out


def _has_backend(tree: Path) -> bool:
    text = (tree / "src" / "hexloc" / "solvers" / "gd.py").read_text()
    return "backend" in text


def variants(tree: Path, quick: bool) -> tuple[dict[str, dict], list[tuple[str, str]]]:
    """The runs of a tree and the pairs of runs compared (base first)."""
    v = {
        "default": {"trials": 50},
        "w2": {"trials": 50, "workers": 2},
        "t100": {"trials": 100},
        "t200": {"trials": 200},
        "rb1-c50": {"trials": 50, "rng-block": 1},
        "rb1-c10": {"trials": 50, "rng-block": 1, "chunk": 10},
        "rb1-c1": {"trials": 50, "rng-block": 1, "chunk": 1},
    }
    if not quick:
        v["t1000"] = {"trials": 1000}
        v["rb1-c25"] = {"trials": 50, "rng-block": 1, "chunk": 25}
        v["rb1-c5"] = {"trials": 50, "rng-block": 1, "chunk": 5}
    if _has_backend(tree):
        v["numpy"] = {"trials": 50, "backend": "numpy"}
        v["numpy-t200"] = {"trials": 200, "backend": "numpy"}
        v["numpy-rb1-c1"] = {"trials": 50, "rng-block": 1, "chunk": 1, "backend": "numpy"}
    pairs = [("default", k) for k in v if not k.startswith(("default", "rb1", "numpy-rb1"))]
    pairs += [("rb1-c50", k) for k in v if "rb1" in k and k != "rb1-c50"]
    return v, pairs


def _fmt(x: float) -> str:
    return "-" if x == 0 else f"{x:.2g}"


def table(results: list[dict]) -> str:
    head = (
        f"{'tree':<18} {'variant':<34} {'rows':>6} {'unm':>4} {'bits':>5} {'>tol':>5} {'moved':>5} "
        f"{'gauss_newton moved':>26} {'gd converged moved':>26} {'gd capped moved':>22}"
    )
    lines = [head, "-" * len(head)]
    for r in results:
        c = r["cmp"]
        cells = []
        for g in ("gauss_newton", "gd converged", "gd capped"):
            s = c["groups"][g]
            cells.append(
                f"{s['moved']}/{s['rows']}"
                + (f" ({_fmt(s['min_d'])}..{_fmt(s['max_d'])})" if s["moved"] else "")
            )
        lines.append(
            f"{r['tree']:<18} {r['variant']:<34} {c['rows']:>6} {c['unmatched']:>4} "
            f"{c['bit_different']:>5} {c['beyond_tol']:>5} {c['moved']:>5} {cells[0]:>26} "
            f"{cells[1]:>26} {cells[2]:>22}"
        )
    return "\n".join(lines)


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "_rows":
        rows_main(sys.argv[2:])
        return
    import pandas as pd

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument(
        "--baseline",
        action="append",
        default=[],
        metavar="DIR[=PYTHON]",
        help="another checkout, run with DIR/.venv/bin/python or PYTHON (repeatable)",
    )
    ap.add_argument("--only", nargs="*", default=None, help="run only these variants")
    ap.add_argument("--reference", type=Path, action="append", default=[])
    ap.add_argument("--work", type=Path, default=Path("/tmp/row_identity"))
    ap.add_argument("--reuse", action="store_true")
    ap.add_argument("--no-current", action="store_true", help="only the baselines")
    a = ap.parse_args()
    a.work.mkdir(parents=True, exist_ok=True)
    trees = []
    for b in a.baseline:
        d, _, py = str(b).partition("=")
        tree = Path(d).resolve()
        trees.append((tree, py or str(tree / ".venv" / "bin" / "python")))
    if not a.no_current:
        trees.append((ROOT, sys.executable))
    results = []
    defaults = {}
    for tree, python in trees:
        runs, pairs = variants(tree, a.quick)
        if a.only:
            runs = {k: v for k, v in runs.items() if k in a.only or k == "default"}
            pairs = [(x, y) for x, y in pairs if x in runs and y in runs]
        np_version = subprocess.run(
            [python, "-c", "import numpy; print(numpy.__version__)"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        name = ("current" if tree == ROOT else tree.name) + f"/np{np_version}"
        tag = name.replace("/", "-")
        files = {
            label: _run(python, tree, tag, label, args, a.work, a.reuse)
            for label, args in runs.items()
        }
        if tree in defaults:
            cmp = compare(pd.read_parquet(defaults[tree][1]), pd.read_parquet(files["default"]))
            variant = f"default, numpy {defaults[tree][0]} vs {np_version}"
            results.append({"tree": name.split("/")[0], "variant": variant, "cmp": cmp})
        else:
            defaults[tree] = (np_version, files["default"])
        for base, other in pairs:
            cmp = compare(pd.read_parquet(files[base]), pd.read_parquet(files[other]))
            results.append({"tree": name, "variant": f"{base} vs {other}", "cmp": cmp})
        for ref in a.reference:
            cmp = compare(pd.read_parquet(ref), pd.read_parquet(files["default"]))
            results.append({"tree": name, "variant": f"{ref.stem} vs default", "cmp": cmp})
    print(table(results))
    print(LEGEND)
    out = ROOT / "benchmarks" / "out"
    out.mkdir(exist_ok=True)
    (out / "row_identity.json").write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
