"""Claims C1-C4 on hand-built results tables with known RMSEs, and the RMSE statistics.

Every group of the hand-built tables has trials whose squared errors are v^2 (1 - a) and
v^2 (1 + a), so the RMSE of the group is exactly v; verdicts and margins are then known.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from hexloc.results import claims
from hexloc.results.stats import Z95, rmse_summary

TOL = 1e-9  # exact arithmetic up to rounding [m]
EV_TOL = 1e-4  # evidence numbers are rounded to 4 decimals [m]
NS = [3, 4, 5, 6]  # fixed N of the hand-built tables; "N = 20" of C3 is N = 6 here


def compute_claims(rows: pd.DataFrame, **kw) -> list[dict]:
    """The claims of per-trial rows in their JSON form (as summary.json carries them)."""
    return [c.to_dict() for c in claims.compute_claims(claims.moments_of_rows(rows), **kw)]


def _trials(v: float, a: float = 0.2) -> list[float]:
    return [v * math.sqrt(1 - a), v * math.sqrt(1 + a)]


def _rows(
    experiment: str,
    h: float,
    r: float,
    selector: str,
    v: float,
    *,
    n_fixed: int | None = None,
    n_used: int | list[int] | None = None,
    delta_los: float = 0.0,
    solver: str = "gd",
    weights: str = "equal",
    measurement: str = "crb",
) -> list[dict]:
    errs = _trials(v)
    if n_used is None:
        n_used = n_fixed
    used = n_used if isinstance(n_used, list) else [n_used] * len(errs)
    return [
        {
            "experiment": experiment,
            "point": 0,
            "h_uav": h,
            "spacing": r,
            "delta_los": delta_los,
            "measurement": measurement,
            "selector": selector,
            "n_fixed": float(n_fixed) if n_fixed is not None else np.nan,
            "solver": solver,
            "weights": weights,
            "trial": t,
            "n_used": u,
            "error_3d": e,
            "converged": True,
            "crlb_3d": 0.5 * v,
        }
        for t, (e, u) in enumerate(zip(errs, used, strict=True))
    ]


def _table(
    fixed: dict[tuple[float, float], list[float]],
    alg1: dict[tuple[float, float], tuple[float, list[int]]],
    setup2: dict[tuple[float, float, float], tuple[float, float]] | None = None,
    **kw,
) -> pd.DataFrame:
    rows = []
    for (h, r), vs in fixed.items():
        for n, v in zip(NS, vs, strict=True):
            rows += _rows("setup1", h, r, "fixed", v, n_fixed=n, **kw)
    for (h, r), (v, used) in alg1.items():
        rows += _rows("setup1", h, r, "alg1", v, n_used=used, **kw)
    for (h, r, d), (va, ve) in (setup2 or {}).items():
        rows += _rows("setup2", h, r, "alg1", va, n_used=4, delta_los=d, **kw)
        rows += _rows("setup2", h, r, "empirical", ve, n_used=5, delta_los=d, **kw)
    return pd.DataFrame(rows)


HR = [(20.0, 60.0), (20.0, 90.0), (30.0, 60.0), (30.0, 90.0)]

# Interior optima that differ; h = 30 better than h = 20 at both R.
GOOD_FIXED = {
    (20.0, 60.0): [3.0, 2.0, 2.5, 2.8],  # best N = 4
    (20.0, 90.0): [3.5, 3.0, 2.6, 2.9],  # best N = 5
    (30.0, 60.0): [2.5, 1.8, 2.0, 2.2],  # best N = 4
    (30.0, 90.0): [3.0, 2.5, 2.4, 2.45],  # best N = 5
}
GOOD_ALG1 = {
    (20.0, 60.0): (2.1, [4, 5]),  # below N = 6's 2.8, mean N 4.5
    (20.0, 90.0): (2.7, [5, 5]),
    (30.0, 60.0): (2.5, [6, 6]),  # excluded case: worse and mean N 6, must not matter
    (30.0, 90.0): (2.45, [4, 6]),  # equal to N = 6: "at most" holds
}
GOOD_S2 = {
    (h, r, d): (2.0 + 0.1 * i, 2.5 + 0.1 * i) for i, (h, r) in enumerate(HR) for d in (-0.4, 0.0)
}


def _by_id(claims: list[dict]) -> dict[str, dict]:
    return {c["id"]: c for c in claims}


def test_claims_all_supported_with_evidence() -> None:
    c = _by_id(compute_claims(_table(GOOD_FIXED, GOOD_ALG1, GOOD_S2)))
    assert [k for k in c] == ["C1", "C2", "C3", "C4"]
    for claim in c.values():
        assert set(claim) == {"id", "statement", "supported", "evidence"}
        assert claim["supported"] is True, claim["evidence"]["summary"]
    per = {(p["h_uav"], p["spacing"]): p for p in c["C1"]["evidence"]["per_config"]}
    assert per[(20.0, 60.0)]["best_n"] == 4
    assert per[(20.0, 90.0)]["best_n"] == 5
    assert per[(20.0, 60.0)]["rmse_best"] == pytest.approx(2.0, abs=EV_TOL)
    assert per[(20.0, 60.0)]["gain_vs_n6"] == pytest.approx(0.8, abs=EV_TOL)
    assert c["C1"]["evidence"]["distinct_best_n"] == [4, 5]
    # C2: smallest advantage of h = 30 is at R = 90: 2.4 - 2.6 = -0.2
    assert c["C2"]["evidence"]["worst_margin"] == pytest.approx(-0.2, abs=EV_TOL)
    # C3: the excluded (30, 60) is reported separately and does not count
    ev3 = c["C3"]["evidence"]
    assert [(p["h_uav"], p["spacing"]) for p in ev3["excluded"]] == [(30.0, 60.0)]
    assert ev3["worst_rmse_margin"] == pytest.approx(0.0, abs=EV_TOL)
    assert {p["mean_n_alg1"] for p in ev3["per_config"]} == {4.5, 5.0}
    # C4 at delta_los = -0.4: alg1 0.5 m better everywhere
    ev4 = c["C4"]["evidence"]
    assert ev4["delta_los"] == pytest.approx(-0.4)
    assert ev4["worst_margin"] == pytest.approx(-0.5, abs=EV_TOL)
    assert all(p["empirical_n"] == 5 for p in ev4["per_config"])
    assert ev4["trials"] == 2 * 2 * len(HR) and ev4["nonfinite"] == 0


def test_claims_each_false() -> None:
    fixed = {k: list(v) for k, v in GOOD_FIXED.items()}
    # C1 false: every best N at the top of the range (N = 6), the same everywhere.
    for k in fixed:
        fixed[k] = [4.0, 3.0, 2.5, 2.0]
    # C2 false at R = 90: h = 30 worse by 0.1 m.
    fixed[(30.0, 90.0)] = [4.0, 3.0, 2.5, 2.1]
    alg1 = dict(GOOD_ALG1)
    alg1[(20.0, 60.0)] = (2.05, [4, 5])  # C3 false: 0.05 m above N = 6's 2.0
    alg1[(20.0, 90.0)] = (1.9, [6, 6])  # C3 false as well: mean N = 6 is not below 6
    alg1[(30.0, 90.0)] = (2.0, [4, 4])
    s2 = dict(GOOD_S2)
    s2[(30.0, 90.0, -0.4)] = (2.7, 2.4)  # C4 false: alg1 0.3 m worse at the lowest delta
    s2[(20.0, 60.0, 0.0)] = (3.0, 2.0)  # delta_los = 0 does not enter C4
    c = _by_id(compute_claims(_table(fixed, alg1, s2)))
    assert not any(claim["supported"] for claim in c.values())
    assert c["C1"]["evidence"]["distinct_best_n"] == [6]
    assert c["C1"]["evidence"]["n_interior"] == 0
    assert "same N = 6" in c["C1"]["evidence"]["summary"]
    assert c["C2"]["evidence"]["worst_margin"] == pytest.approx(0.1, abs=EV_TOL)
    assert "0.100 m worse" in c["C2"]["evidence"]["summary"]
    ev3 = c["C3"]["evidence"]
    assert ev3["worst_rmse_margin"] == pytest.approx(0.05, abs=EV_TOL)
    held = {(p["h_uav"], p["spacing"]): p["holds"] for p in ev3["per_config"]}
    assert held == {(20.0, 60.0): False, (20.0, 90.0): False, (30.0, 90.0): True}
    assert "2 of 3" in ev3["summary"]
    ev4 = c["C4"]["evidence"]
    assert ev4["worst_margin"] == pytest.approx(0.3, abs=EV_TOL)
    assert "1 of 4" in ev4["summary"]
    sweep = {s["delta_los"]: s["alg1_wins"] for s in ev4["by_delta_los"]}
    assert sweep == {-0.4: 3, 0.0: 3}


@pytest.mark.slow
def test_claims_filter_variant_and_not_evaluated() -> None:
    good = _table(GOOD_FIXED, GOOD_ALG1, GOOD_S2)
    other = _table(
        {k: [1.0, 1.0, 1.0, 1.0] for k in GOOD_FIXED},
        GOOD_ALG1,
        solver="gauss_newton",
        weights="rssi",
    )
    rows = pd.concat([good, other], ignore_index=True)
    # the paper's variant is unaffected by the other solver's rows
    assert all(c["supported"] for c in compute_claims(rows))
    c = _by_id(compute_claims(rows, solver="gauss_newton", weights="rssi"))
    assert c["C4"]["evidence"]["evaluated"] is False
    assert c["C4"]["supported"] is False
    assert c["C4"]["evidence"]["summary"].startswith("not evaluated")
    # no setup 2 at all; no rows of a model at all
    c = _by_id(compute_claims(good, setup2=None))
    assert c["C4"]["evidence"]["evaluated"] is False
    c = _by_id(compute_claims(good, measurement="waveform"))
    assert all(not x["evidence"]["evaluated"] for x in c.values())


def test_nonfinite_errors_left_out_and_counted() -> None:
    rows = _table(GOOD_FIXED, GOOD_ALG1, GOOD_S2)
    bad = rows.iloc[[0]].copy()
    bad["error_3d"] = np.nan
    bad["trial"] = 99
    rows = pd.concat([rows, bad], ignore_index=True)
    c = _by_id(compute_claims(rows))
    assert c["C1"]["evidence"]["nonfinite"] == 1
    per = {(p["h_uav"], p["spacing"]): p for p in c["C1"]["evidence"]["per_config"]}
    assert per[(20.0, 60.0)]["rmse_best"] == pytest.approx(2.0, abs=EV_TOL)


def test_rmse_summary_values_and_interval() -> None:
    e = np.array([1.0, 2.0, 3.0, np.nan, 4.0])
    c = np.array([1.0, 1.0, 2.0, 2.0, 2.0])
    rows = pd.DataFrame(
        {
            "g": ["a"] * 5,
            "error_3d": e,
            "crlb_3d": c,
            "n_used": [3, 3, 4, 4, 4],
            "converged": [True, False, True, True, True],
        }
    )
    st = rmse_summary(rows, ["g"]).iloc[0]
    ok = e[np.isfinite(e)]
    se = ok**2
    mse = se.mean()
    half = Z95 * se.std(ddof=1) / math.sqrt(se.size)
    assert st["trials"] == 5 and st["nonfinite"] == 1 and st["not_converged"] == 1
    assert st["rmse"] == pytest.approx(math.sqrt(mse), abs=TOL)
    assert st["rmse_lo"] == pytest.approx(math.sqrt(max(mse - half, 0.0)), abs=TOL)
    assert st["rmse_hi"] == pytest.approx(math.sqrt(mse + half), abs=TOL)
    assert st["mean_n"] == pytest.approx(3.6, abs=TOL)
    assert st["crlb_rms"] == pytest.approx(math.sqrt(np.mean(c**2)), abs=TOL)
    both = np.isfinite(e)
    ratio = math.sqrt(np.mean(e[both] ** 2) / np.mean(c[both] ** 2))
    assert st["ratio"] == pytest.approx(ratio, abs=TOL)
    assert st["ratio_lo"] < st["ratio"] < st["ratio_hi"]


def test_rmse_summary_keeps_null_group_keys() -> None:
    rows = pd.DataFrame(
        {
            "n_fixed": [3.0, 3.0, np.nan, np.nan],
            "error_3d": [1.0, 1.0, 2.0, 2.0],
        }
    )
    st = rmse_summary(rows, ["n_fixed"])
    assert len(st) == 2
    assert st["n_fixed"].isna().sum() == 1
    assert sorted(st["rmse"]) == pytest.approx([1.0, 2.0], abs=TOL)


def test_experiments_table_lists_the_configs_fixed_n() -> None:
    """The report's "Experiments run" table says what the config ran, not a range."""
    from hexloc.experiment import parse_config
    from hexloc.render.markdown import _experiments_table

    solvers = [{"method": "gd", "weights": "equal"}]
    cfg = parse_config(
        {
            "name": "n-values",
            "experiments": [
                {
                    "name": "sparse",
                    "selectors": [{"name": "fixed", "n": [6, 12, 20]}],
                    "solvers": solvers,
                },
                {
                    "name": "dense",
                    "selectors": [{"name": "fixed", "n": list(range(3, 21))}],
                    "solvers": solvers,
                },
                {"name": "pair", "selectors": [{"name": "fixed", "n": [4, 8]}], "solvers": solvers},
            ],
        }
    )
    rows = {line.split("|")[1].strip(): line for line in _experiments_table(cfg)[2:]}
    assert "fixed N = 6, 12, 20 " in rows["sparse"] and ".." not in rows["sparse"]
    assert "fixed N = 3..20 " in rows["dense"]
    assert "fixed N = 4, 8 " in rows["pair"] and "[" not in rows["pair"]
