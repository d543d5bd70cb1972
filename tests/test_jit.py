"""Compiling the kernels once per environment, several at a time when the cache is cold."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from hexloc import _jit

CODE = """
import os, sys, time
from numba import njit

@njit(cache=True)
def add_one(x):
    return x + 1.0

@njit(cache=True)
def twice(x):
    return 2.0 * x

from hexloc import _jit
assert not _jit.is_cached(add_one) and not _jit.is_cached(twice)
_jit.warm_up_all([(lambda: add_one(1.0), [add_one]), (lambda: twice(1.0), [twice])])
assert _jit.is_cached(add_one) and _jit.is_cached(twice)
assert add_one(1.0) == 2.0 and twice(2.0) == 4.0
print(sum(add_one.stats.cache_hits.values()), sum(twice.stats.cache_hits.values()))
"""


@pytest.mark.parametrize("serial", [False, True])
@pytest.mark.slow
def test_cold_kernels_are_compiled_into_the_cache_once(tmp_path, serial):
    script = tmp_path / "kernels.py"
    script.write_text(CODE)
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    if serial:
        env["HEXLOC_SERIAL_COMPILE"] = "1"
    else:
        env.pop("HEXLOC_SERIAL_COMPILE", None)
    r = subprocess.run([sys.executable, str(script)], env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    add_hits, twice_hits = map(int, r.stdout.split())
    assert add_hits == 0  # compiled here
    # In parallel the second kernel was compiled by a child and loaded from its cache here;
    # in series this process compiled both.
    parallel = not serial and (os.cpu_count() or 1) > 1
    assert twice_hits == (1 if parallel else 0)
    assert (tmp_path / "cache").exists()


def test_a_failing_child_leaves_the_work_to_the_parent(monkeypatch):
    calls = []

    class Cold:
        pass

    def boom():
        calls.append("boom")
        if os.getpid() != parent:
            raise RuntimeError("compile failed in the child")

    parent = os.getpid()
    _jit.warm_up_all([(lambda: calls.append("first"), [Cold()]), (boom, [Cold()])])
    assert calls == ["first", "boom"]  # the child's attempt is not this process's


def test_a_kernel_cache_written_for_other_kernel_sources_is_dropped(tmp_path, monkeypatch):
    """numba checks a cache only against the kernel's own file; a helper changed in another
    kernel module must make the kernel compile again, not load its old machine code."""
    from types import SimpleNamespace

    index = tmp_path / "mod.kernel-10.py311.nbi"
    index.write_bytes(b"old index")
    kernel = SimpleNamespace(
        _cache=SimpleNamespace(_cache_file=SimpleNamespace(_index_path=str(index)))
    )
    monkeypatch.setattr(_jit, "sources_digest", lambda: "digest-1")
    _jit.drop_stale_caches({"kernel": kernel, "other": 3})
    assert not index.exists()  # no record of the sources it was built from: dropped
    assert (tmp_path / (index.name + ".sources")).read_text() == "digest-1"
    index.write_bytes(b"new index")  # compiled again with these sources
    _jit.drop_stale_caches({"kernel": kernel})
    assert index.exists()  # same sources: kept
    monkeypatch.setattr(_jit, "sources_digest", lambda: "digest-2")  # a helper changed
    _jit.drop_stale_caches({"kernel": kernel})
    assert not index.exists()


def test_sources_digest_covers_every_kernel_module():
    from pathlib import Path

    import hexloc

    root = Path(hexloc.__file__).parent
    modules = {
        p.relative_to(root).as_posix() for p in root.rglob("*.py") if "njit" in p.read_text()
    }
    modules.discard("_jit.py")
    assert modules == set(_jit.KERNEL_SOURCES)
    assert len(_jit.sources_digest()) == 64


UNCACHED = """
import numpy as np
import hexloc.flight._ekf_jit, hexloc.solvers._gn_jit, hexloc.solvers._robust_jit
from hexloc import _jit
from hexloc.bounds import tdoa_crlb_3d

a = np.array([[[0.0, 0, 0], [60, 0, 2], [30, 52, 1], [-30, 52, 3], [0, -60, 1]]])
args = (a, np.array([[10.0, 10, 20]]), np.ones((1, 5)), np.ones((1, 1, 5), bool))
got = tdoa_crlb_3d(*args, altitude_std=1.0)
ref = tdoa_crlb_3d(*args, altitude_std=1.0, backend="numpy")
assert np.allclose(got, ref, rtol=1e-12), (got, ref)
assert not _jit.caching()
print("ran")
"""


def test_an_unwritable_kernel_cache_still_runs_with_one_warning(tmp_path):
    """A read-only installation with NUMBA_CACHE_DIR and the home directory unwritable:
    the kernels compile without numba's cache, with one warning for the whole process."""
    import shutil
    from pathlib import Path

    import hexloc

    pkg = tmp_path / "src" / "hexloc"
    shutil.copytree(Path(hexloc.__file__).parent, pkg, ignore=shutil.ignore_patterns("__pycache__"))
    for d in [pkg, *(p for p in pkg.rglob("*") if p.is_dir())]:
        (d / "__pycache__").write_text("")  # a file: no cache directory can be made here
    blocked = tmp_path / "not-a-dir"
    blocked.write_text("")
    env = {
        **os.environ,
        "PYTHONPATH": str(tmp_path / "src"),
        "NUMBA_CACHE_DIR": str(blocked / "numba"),
        "HOME": str(blocked / "home"),
        "XDG_CACHE_HOME": str(blocked / "cache"),
    }
    res = subprocess.run(
        [sys.executable, "-W", "always", "-c", UNCACHED],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.strip() == "ran"
    assert res.stderr.count("KernelCacheWarning") == 1, res.stderr[-2000:]


def test_the_solvers_warm_up_without_the_prepare_compiles_what_a_solve_uses():
    """The engine's warm-up compiles the solver kernels (on the numpy prepare's arrays) and
    the compiled prepare in separate jobs: together they are exactly what a solve calls,
    so a solve afterwards compiles no other specialisation."""
    import numpy as np

    from hexloc import solvers
    from hexloc.solvers._kernels import prepare_kernel

    methods = ["gauss_newton", "gd", "huber"]
    assert solvers.warm_up(methods, with_prepare=False) == methods
    solvers.warm_up_prepare()
    kernels = [k for m in methods for k in solvers.kernels(m)]
    before = [len(k.signatures) for k in [*kernels, prepare_kernel]]
    rng = np.random.default_rng(0)
    anchors = rng.normal(scale=50.0, size=(20, 8, 3))
    truth = np.array([1.0, 2.0, 30.0])
    r = np.linalg.norm(anchors - truth, axis=2)
    for m in methods:
        solvers.solve(m, anchors, r[:, 1:] - r[:, :1], range_std=np.ones((20, 8)),
                      x0=np.tile(truth + 1.0, (20, 1)), altitude=np.full(20, 30.0),
                      altitude_std=1.0)  # fmt: skip
    assert [len(k.signatures) for k in [*kernels, prepare_kernel]] == before
