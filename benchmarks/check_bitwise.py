"""Bitwise check of the pipeline's rows against another source tree (a refactoring aid).

``check_bitwise.py dump OUT`` writes the rows of the first chunks of every experiment of
every configs/*.toml and tests/data/*tiny.toml and of the chunk benchmark's
scenario (50 and 137 trials; also in 3gpp mode and at 100 m) to the Arrow file
OUT; run it with ``PYTHONPATH=BASE/src`` and without, then ``check_bitwise.py compare A B``
reports every column that differs in any bit.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pyarrow as pa

ROOT = Path(__file__).resolve().parent.parent


def tables():
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_chunk_overhead import config as bench_config
    from hexloc.experiment import load_config, parse_config
    from hexloc.experiment.pipeline import simulate
    from hexloc.experiment.rng import scenario_key
    from hexloc.experiment.runner import _rng, plan

    runs = []
    for path in sorted([*ROOT.glob("configs/*.toml"), *ROOT.glob("tests/data/*tiny.toml")]):
        try:
            runs.append((path.stem, load_config(path)))
        except ValueError as err:
            print(path.name, "skipped:", err, file=sys.stderr)

    def config(t: int) -> dict:
        c = bench_config(t)
        c["chunk_size"] = -(-t // 50) * 50
        return c

    for t in (50, 137):
        c = config(t)
        runs.append((f"bench{t}", parse_config(c)))
        c3 = config(t)
        c3["scenario"] = {**c3["scenario"], "channel_mode": "3gpp", "h_uav": 60.0}
        runs.append((f"bench3gpp{t}", parse_config(c3)))
        c4 = config(t)
        c4["scenario"] = {**c4["scenario"], "h_uav": 100.0, "spacing": 60.0}
        runs.append((f"bench100m{t}", parse_config(c4)))
    for label, cfg in runs:
        for exp in cfg.experiments:
            try:
                tasks = plan(cfg, exp)
            except Exception as err:  # empirical experiments need their sources
                print(label, exp.name, "skipped:", err, file=sys.stderr)
                continue
            for task in tasks[:: max(1, len(tasks) // 3)][:3]:
                key = scenario_key(task.spec.scenario.stream_data())
                try:
                    tab = simulate(task.spec, _rng(task, key))
                except ValueError as err:  # empirical experiments need their sources
                    print(label, exp.name, "skipped:", err, file=sys.stderr)
                    break
                yield f"{label}/{exp.name}/{task.key}", tab


def main() -> None:
    if sys.argv[1] == "dump":
        with pa.OSFile(sys.argv[2], "wb") as f:
            out = {}
            for name, tab in tables():
                for col in tab.column_names:
                    out[f"{name}:{col}"] = tab.column(col).combine_chunks()
            t = pa.table({k: [v.to_pylist()] for k, v in out.items()})
            with pa.ipc.new_file(f, t.schema) as w:
                w.write_table(t)
        print(len(out), "columns")
        return
    a = pa.ipc.open_file(sys.argv[2]).read_all()
    b = pa.ipc.open_file(sys.argv[3]).read_all()
    assert a.column_names == b.column_names, "different columns"
    bad = 0
    for col in a.column_names:
        x, y = a.column(col)[0].as_py(), b.column(col)[0].as_py()
        xa, ya = np.asarray(x), np.asarray(y)
        if xa.dtype.kind == "f":
            same = xa.shape == ya.shape and xa.tobytes() == ya.tobytes()
        else:
            same = x == y
        if not same:
            bad += 1
            print("DIFFERS:", col)
    print(f"{len(a.column_names)} columns compared, {bad} differ")
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
