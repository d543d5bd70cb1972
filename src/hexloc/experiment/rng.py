"""Random streams per block of trials, batched like one generator.

Results must not depend on how trials are grouped into chunks, on the executor or on the
order in which chunks run. The unit of randomness is therefore a *block* of consecutive
trials (``rng_block`` in the config) with its own stream,
``SeedSequence(seed, spawn_key=(*scenario_key, block))``. A chunk is a run of whole
blocks; :class:`BlockGenerator` draws each variate block by block from the blocks' own
generators and concatenates along the trial axis, so the pipeline still runs batched over
the whole chunk while every trial sees exactly the numbers it would see in any other
chunking.

The scenario key (:func:`scenario_key`) is a hash of the scenario without the fields that
only change how the same draws are used: the measurement model and its settings, and the
LOS-probability modification. Sweep points that differ only in those therefore share their
deployments, UAV positions, link uniforms and normals, Rician factors and side information
(common random numbers): measurement models and delta_los levels are compared on the same
trials, in any experiment.

The stages of the pipeline take it wherever they take a ``numpy.random.Generator``; they
only call the methods below with ``size`` whose leading axis is the trial axis, or a
trial-major flattening of it (``T * C`` for trials times links).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["PAIRED_FIELDS", "BlockGenerator", "block_seed", "scenario_key"]

#: Scenario fields left out of the stream key: points differing only in them are paired.
PAIRED_FIELDS = ("measurement", "delta_los")


def scenario_key(scenario: dict) -> tuple[int, ...]:
    """Four 32-bit words hashing a scenario (a ``model_dump``) without :data:`PAIRED_FIELDS`."""
    import hashlib
    import json

    kept = {k: v for k, v in scenario.items() if k not in PAIRED_FIELDS}
    digest = hashlib.sha256(json.dumps(kept, sort_keys=True).encode()).digest()
    return tuple(int.from_bytes(digest[i : i + 4], "little") for i in range(0, 16, 4))


def block_seed(seed: int, key: tuple[int, ...], block: int) -> np.random.SeedSequence:
    """The seed sequence of one block of trials of the scenario with ``key``."""
    return np.random.SeedSequence(seed, spawn_key=(*key, block))


class BlockGenerator(np.random.Generator):
    """A generator over consecutive trial blocks, each with its own stream.

    It is a :class:`numpy.random.Generator` (so the stages' type checks accept it) whose
    drawing methods are replaced by block-wise ones; the methods it does not support
    raise instead of silently drawing from a shared stream.

    Parameters
    ----------
    seeds : sequence of SeedSequence
        One per block, in trial order.
    sizes : sequence of int
        Trials per block.
    """

    def __init__(self, seeds: Sequence[np.random.SeedSequence], sizes: Sequence[int]) -> None:
        if len(seeds) != len(sizes) or not sizes:
            raise ValueError("BlockGenerator needs one seed per block and at least one block")
        super().__init__(np.random.PCG64(seeds[0]))
        self._gens = [np.random.default_rng(s) for s in seeds]
        self._sizes = [int(n) for n in sizes]
        self.n_trials = sum(self._sizes)

    def _size(self, size) -> tuple[tuple[int, ...], int]:
        if size is None:
            raise ValueError("BlockGenerator draws need an explicit, trial-first size")
        size = (int(size),) if np.isscalar(size) else tuple(int(s) for s in size)
        if not size or size[0] % self.n_trials:
            raise ValueError(
                "draws must have the trial axis (or a trial-major flattening of it) first: "
                f"size {size} vs {self.n_trials} trials"
            )
        return size, size[0] // self.n_trials

    def _draw(self, method: str, size, **kw) -> np.ndarray:
        size, per_trial = self._size(size)
        parts = [
            getattr(g, method)(size=(n * per_trial, *size[1:]), **kw)
            for g, n in zip(self._gens, self._sizes, strict=True)
        ]
        return np.concatenate(parts, axis=0)

    def random(self, size=None, dtype=np.float64, out=None) -> np.ndarray:
        if out is not None or dtype != np.float64:
            raise NotImplementedError("BlockGenerator.random supports float64 without out")
        return self._draw("random", size)

    def standard_normal(self, size=None, dtype=np.float64, out=None) -> np.ndarray:
        if out is not None or dtype != np.float64:
            raise NotImplementedError("BlockGenerator.standard_normal supports float64 only")
        return self._draw("standard_normal", size)

    def standard_exponential(self, size=None, dtype=np.float64, method="zig", out=None):
        return self._draw("standard_exponential", size)

    def uniform(self, low=0.0, high=1.0, size=None) -> np.ndarray:
        return low + (np.asarray(high) - low) * self.random(size)

    def normal(self, loc=0.0, scale=1.0, size=None) -> np.ndarray:
        return loc + np.asarray(scale) * self.standard_normal(size)

    def exponential(self, scale=1.0, size=None) -> np.ndarray:
        return np.asarray(scale) * self._draw("standard_exponential", size)

    def integers(self, low, high=None, size=None, dtype=np.int64, endpoint=False) -> np.ndarray:
        return self._draw("integers", size, low=low, high=high, dtype=dtype, endpoint=endpoint)


def _unsupported(name: str):
    def method(self, *args, **kwargs):
        raise NotImplementedError(
            f"BlockGenerator.{name} is not block-aware; draw with random/standard_normal/"
            "uniform/normal/exponential/integers and a trial-first size"
        )

    method.__name__ = name
    return method


for _name in (
    "beta",
    "binomial",
    "bytes",
    "chisquare",
    "choice",
    "dirichlet",
    "f",
    "gamma",
    "geometric",
    "gumbel",
    "hypergeometric",
    "laplace",
    "logistic",
    "lognormal",
    "logseries",
    "multinomial",
    "multivariate_hypergeometric",
    "multivariate_normal",
    "negative_binomial",
    "noncentral_chisquare",
    "noncentral_f",
    "pareto",
    "permutation",
    "permuted",
    "poisson",
    "power",
    "rayleigh",
    "shuffle",
    "spawn",
    "standard_cauchy",
    "standard_gamma",
    "standard_t",
    "triangular",
    "vonmises",
    "wald",
    "weibull",
    "zipf",
):
    setattr(BlockGenerator, _name, _unsupported(_name))
