"""The claims pooled once for every variant equal the claims of each variant's own rows."""

from __future__ import annotations

import itertools

import numpy as np
import pandas as pd

from hexloc.results import claims, stats

VARIANTS = [("crb", "gd", "equal"), ("crb", "gauss_newton", "rssi"), ("waveform", "gd", "equal")]
SELECTORS = [("fixed", 3), ("fixed", 5), ("fixed", 6), ("alg1", -1), ("empirical", -1)]


def _run() -> tuple[pd.DataFrame, pd.DataFrame]:
    """Per-trial rows of two setups (setup 2 with a delta_los sweep) for three variants,
    as moments, and the paired sums of every two selectors of a sweep point."""
    rng = np.random.default_rng(7)
    rows, pairs = [], []
    points = [
        (exp, h, r, d)
        for exp, ds in (("setup1", [0.0]), ("setup2", [-0.2, 0.0]))
        for h, r, d in itertools.product([20.0, 30.0], [60.0, 90.0], ds)
    ]
    for (meas, solver, weights), (k, (exp, h, r, d)) in itertools.product(
        VARIANTS, enumerate(points)
    ):
        base = rng.uniform(1.0, 4.0, 30)
        where = {"experiment": exp, "point": k, "h_uav": h, "spacing": r, "delta_los": d,
                 "measurement": meas}  # fmt: skip
        err = {}
        for sel, n in SELECTORS:
            if sel == ("fixed" if exp == "setup2" else "empirical"):
                continue
            e = base * rng.uniform(0.8, 1.2) + rng.normal(0.0, 0.1, base.size)
            e[rng.random(base.size) < 0.05] = np.nan  # a few solves fail
            err[sel, n] = e
            rows += [
                {
                    **where,
                    "selector": sel,
                    "n_fixed": float(n) if n > 0 else np.nan,
                    "solver": solver,
                    "weights": weights,
                    "n_used": n if n > 0 else 4,
                    "error_3d": v,
                    "converged": True,
                    "crlb_3d": 0.5,
                }
                for v in e
            ]
        for (a, ea), (b, eb) in itertools.combinations(err.items(), 2):
            pairs.append(
                {
                    **where,
                    "selector_a": a[0],
                    "n_fixed_a": a[1],
                    "solver_a": solver,
                    "weights_a": weights,
                    "selector_b": b[0],
                    "n_fixed_b": b[1],
                    "solver_b": solver,
                    "weights_b": weights,
                    **dict(zip(stats.PAIRED_COLUMNS, stats.paired_sums(ea, eb), strict=True)),
                }
            )
    return claims.moments_of_rows(pd.DataFrame(rows)), pd.DataFrame(pairs)


def _plain(cs: list[claims.Claim]) -> list[dict]:
    return [c.to_dict() for c in cs]


def test_pooling_once_gives_each_variants_claims() -> None:
    m, paired = _run()
    for p in (None, paired):
        rob = claims.robustness(m, p)
        assert [v.label for v in rob.variants] == [
            "crb, gd/equal",
            "crb, gauss_newton/rssi",
            "waveform, gd/equal",
        ]
        for v in rob.variants:
            alone = claims.compute_claims(
                m,
                solver=v.solver,
                weights=v.weights,
                measurement=v.measurement,
                setup1=v.setup1,
                setup2=v.setup2,
                paired=p,
            )
            assert _plain(list(v.claims)) == _plain(alone)
        paper, again = claims.paper_claims(m, p)
        assert _plain(paper) == _plain(claims.compute_claims(m, paired=p))
        assert again.to_dict() == rob.to_dict()
    # every claim was evaluated, C4 included, and the paired noise was used
    c = claims.compute_claims(m, paired=paired)
    assert all(x.evaluated for x in c)
    assert c[2].evidence.per_config[0].paired_mse_diff is not None
