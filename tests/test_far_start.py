"""Every registered solver converges from a far start on an identifiable problem."""

from __future__ import annotations

import numpy as np
import pytest

from hexloc.solvers import solve

#: The multilateration example: 100 sensors uniform in [0, 10]^3 m (redrawn per trial),
#: emitter and start. [m]
EMITTER = np.array([3.0, 1.0, 5.0])
START = np.array([9.0, 8.0, 2.0])
N_TRIALS = 1000
#: Largest share of trials not converged, per solver. [-]
MAX_NOT_CONVERGED = 0.005
#: Largest median error over gauss_newton's (measured 1.000-1.002 for gd and fde, up to
#: 1.036 for huber and tukey, whose 95 % Gaussian efficiency costs a few per cent). [-]
MEDIAN_OVER_GN = {"gd": 1.03, "fde": 1.03, "huber": 1.06, "tukey": 1.06, "pseudorange": 1.03}
METHODS = ["gd", "gauss_newton", "chan", "pseudorange", "huber", "tukey", "fde"]


@pytest.fixture(scope="module")
def far_start():
    rng = np.random.default_rng(3)
    sensors = rng.uniform(0.0, 10.0, (N_TRIALS, 100, 3))
    r = np.linalg.norm(sensors - EMITTER, axis=2) + rng.standard_normal((N_TRIALS, 100))
    kw = dict(
        anchors=sensors,
        range_diff=r[:, 1:] - r[:, :1],
        range_std=np.ones((N_TRIALS, 100)),
        x0=np.broadcast_to(START, (N_TRIALS, 3)),
    )
    gn = solve("gauss_newton", **kw)
    return kw, np.median(np.linalg.norm(gn.position - EMITTER, axis=1))


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.slow
def test_converges_from_a_far_start(method, far_start):
    kw, median_gn = far_start
    sol = solve(method, **kw)
    finite = np.all(np.isfinite(sol.position), axis=1)
    assert not np.any(sol.converged & ~finite)  # a non-finite position is never converged
    assert np.mean(~sol.converged) <= MAX_NOT_CONVERGED, np.mean(~sol.converged)
    if method in MEDIAN_OVER_GN:
        ratio = np.nanmedian(np.linalg.norm(sol.position - EMITTER, axis=1)) / median_gn
        assert ratio <= MEDIAN_OVER_GN[method], ratio


@pytest.mark.slow  # the numpy backend takes about 10 s here
@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_gd_restart_is_the_same_on_both_backends(backend, far_start):
    """gd's restart from the closed form (for the trials that walked away) is applied after
    either backend; both give the same answers."""
    kw, _ = far_start
    sub = {k: (v[:200] if isinstance(v, np.ndarray) else v) for k, v in kw.items()}
    ref = solve("gd", **sub, backend="numba")
    sol = solve("gd", **sub, backend=backend)
    np.testing.assert_allclose(sol.position, ref.position, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(sol.converged, ref.converged)
