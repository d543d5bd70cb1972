"""Throughput and accuracy of the TDoA measurement models.

Measures links per second of :func:`hexloc.measurement.measure_ranges` for every model on a
(5000, 20) batch (trials x candidate links) with link-like inputs (E/N0 log-uniform in
[0, 40] dB, K ~ U(0.1, 3), 4 Rician taps within 200 ns), best of ``--repeat`` runs, and the
waveform receiver's accuracy: RMSE / CRB and mean error on a single path at 30 dB, and the
mean (late) bias under the Rician multipath. Prints a table and writes
``benchmarks/out/measurement.json``.

    python benchmarks/bench_measurement.py [--trials 5000] [--links 20] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import time
from pathlib import Path

import numpy as np

from hexloc import measurement as ms

BANDWIDTH = 10e6  # [Hz]
TAU_MAX = 200e-9  # [s]
OUT = Path(__file__).resolve().parent / "out" / "measurement.json"


def link_batch(rng: np.random.Generator, shape: tuple[int, int], n_paths: int = 4) -> dict:
    """Link-stage-like inputs: ranges, E/N0, K and Rician taps."""
    r = rng.uniform(20.0, 500.0, shape)
    ebno = 10 ** rng.uniform(0.0, 4.0, shape)
    k = rng.uniform(0.1, 3.0, shape)
    delays = np.concatenate(
        [np.zeros((*shape, 1)), TAU_MAX - rng.uniform(0.0, TAU_MAX, (*shape, n_paths - 1))],
        axis=-1,
    )
    power = np.concatenate(
        [
            (k / (k + 1))[..., None],
            np.repeat((1 / (k + 1) / (n_paths - 1))[..., None], n_paths - 1, -1),
        ],
        axis=-1,
    )
    scatter = rng.standard_normal((*shape, n_paths)) + 1j * rng.standard_normal((*shape, n_paths))
    fading = np.where(np.arange(n_paths) == 0, 1.0, np.abs(scatter) / math.sqrt(2))
    gains = np.sqrt(power) * fading * np.exp(2j * np.pi * rng.uniform(size=(*shape, n_paths)))
    return dict(true_range=r, ebno=ebno, rician_k=k, tap_delays=delays, tap_gains=gains)


def throughput(params: ms.MeasurementParams, batch: dict, repeat: int) -> float:
    """Links per second, best of ``repeat`` runs."""
    best = math.inf
    for i in range(repeat):
        rng = np.random.default_rng(i)
        t0 = time.perf_counter()
        ms.measure_ranges(
            rng,
            params,
            batch["true_range"],
            batch["ebno"],
            bandwidth=BANDWIDTH,
            rician_k=batch["rician_k"],
            tap_delays=batch["tap_delays"],
            tap_gains=batch["tap_gains"],
            max_excess_delay=TAU_MAX,
        )
        best = min(best, time.perf_counter() - t0)
    return batch["true_range"].size / best


def waveform_accuracy(detector: str, n: int = 20_000) -> dict:
    """Single-path RMSE/CRB and mean error at 30 dB; mean multipath bias at 30 dB."""
    rng = np.random.default_rng(2024)
    p = ms.MeasurementParams(model="waveform", sync_std=0.0, detector=detector)
    batch = link_batch(rng, (n,))
    r = batch["true_range"]
    ebno = np.full(n, 1e3)
    err = ms.measure_ranges(rng, p, r, ebno, bandwidth=BANDWIDTH) - r
    crb = float(ms.range_error_std(p, 1e3, bandwidth=BANDWIDTH))
    mp = (
        ms.measure_ranges(
            rng,
            p,
            r,
            ebno,
            bandwidth=BANDWIDTH,
            tap_delays=batch["tap_delays"],
            tap_gains=batch["tap_gains"],
            max_excess_delay=TAU_MAX,
        )
        - r
    )
    return {
        "crb_m": crb,
        "single_path_rmse_over_crb": float(np.sqrt(np.mean(err**2)) / crb),
        "single_path_mean_error_m": float(err.mean()),
        "single_path_mean_error_se_m": float(err.std(ddof=1) / math.sqrt(n)),
        "multipath_mean_error_m": float(mp.mean()),
        "multipath_mean_error_se_m": float(mp.std(ddof=1) / math.sqrt(n)),
        "multipath_median_error_m": float(np.median(mp)),
        "multipath_rmse_m": float(np.sqrt(np.mean(mp**2))),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=5000)
    parser.add_argument("--links", type=int, default=20)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()

    shape = (args.trials, args.links)
    batch = link_batch(np.random.default_rng(0), shape)
    configs = {
        "crb": ms.MeasurementParams(model="crb"),
        "crb_dense": ms.MeasurementParams(model="crb_dense"),
        "waveform/peak": ms.MeasurementParams(model="waveform"),
        "waveform/first_path": ms.MeasurementParams(model="waveform", detector="first_path"),
    }
    rates = {name: throughput(p, batch, args.repeat) for name, p in configs.items()}
    accuracy = {d: waveform_accuracy(d) for d in ("peak", "first_path")}

    print(f"measure_ranges on a {shape} batch, best of {args.repeat}")
    for name, rate in rates.items():
        print(f"  {name:<20s} {rate:14,.0f} links/s")
    print("waveform accuracy at E/N0 = 30 dB (20000 links)")
    for d, acc in accuracy.items():
        print(
            f"  {d:<10s} RMSE/CRB {acc['single_path_rmse_over_crb']:.3f}  "
            f"single-path mean {acc['single_path_mean_error_m']:+.4f} "
            f"+- {acc['single_path_mean_error_se_m']:.4f} m  "
            f"multipath mean {acc['multipath_mean_error_m']:+.3f} "
            f"+- {acc['multipath_mean_error_se_m']:.3f} m "
            f"(median {acc['multipath_median_error_m']:+.3f}, RMSE {acc['multipath_rmse_m']:.2f})"
        )

    OUT.parent.mkdir(parents=True, exist_ok=True)
    result = {
        "batch_shape": list(shape),
        "repeat": args.repeat,
        "links_per_second": rates,
        "waveform_accuracy_30db": accuracy,
        "numpy": np.__version__,
        "python": platform.python_version(),
        "machine": platform.machine(),
    }
    OUT.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
