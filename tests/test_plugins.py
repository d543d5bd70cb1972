"""Plugins: a user's selector, solver and measurement model in files outside the package,
named in a config, validated from their signatures, run through the engine (in-process,
forked workers, a Dask cluster), recorded with their content hash."""

from __future__ import annotations

import hashlib
import shutil
import textwrap
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from hexloc import measurement, plugins, selection, solvers
from hexloc.config import config_hash
from hexloc.experiment import ConfigError, RunStore, load_config, run
from hexloc.experiment.executors import DaskExecutor, LocalExecutor
from hexloc.experiment.runner import plan, run_task
from hexloc.results import summary_step

PLUGINS = Path(__file__).parent / "data" / "plugins"
KEYS = ["experiment", "point", "selector", "n_fixed", "solver", "weights", "trial"]

CONFIG = """
name = "plug"
seed = 3
trials = 20
chunk_size = 10
rng_block = 10
plugins = ["farthest_first.py", "more_models.py"]

[scenario]
h_uav = 25.0
spacing = 90.0
rings = 3

[[experiments]]
name = "p"
sweep = { "measurement.model" = ["crb", "crb_floor"] }
selectors = [{ name = "fixed", n = 6 }, { name = "farthest_first", n = 5 }]
solvers = [
    { method = "gauss_newton", weights = "rssi" },
    { method = "gn_plugin", weights = "rssi" },
]
"""


@pytest.fixture
def config_dir(tmp_path: Path) -> Path:
    """A config next to copies of the plugin files (paths relative to the config)."""
    for f in ("farthest_first.py", "more_models.py"):
        shutil.copy(PLUGINS / f, tmp_path / f)
    (tmp_path / "plug.toml").write_text(CONFIG)
    return tmp_path


def _rows(store: RunStore) -> pd.DataFrame:
    df = store.read_rows()
    df["n_fixed"] = df["n_fixed"].fillna(-1).astype(int)
    return df.sort_values(KEYS).reset_index(drop=True)


def test_plugins_register_through_the_config(config_dir):
    cfg = load_config(config_dir / "plug.toml")
    assert {"farthest_first"} <= set(selection.available())
    assert "gn_plugin" in solvers.available() and solvers.get("gn_plugin") is not None
    assert "crb_floor" in measurement.available()
    rec = [p.model_dump() for p in cfg.plugins]
    digest = hashlib.sha256((config_dir / "farthest_first.py").read_bytes()).hexdigest()
    assert rec[0] == {
        "file": str((config_dir / "farthest_first.py").resolve()),
        "module": None,
        "sha256": digest,
    }
    assert "content" not in rec[0]  # the text travels with tasks, not in the record
    # The text does travel with every task, for workers without the file.
    task = plan(cfg, cfg.experiments[0])[0]
    assert task.plugins[0].content == (config_dir / "farthest_first.py").read_text()


@pytest.mark.parametrize(
    ("selector", "match"),
    [
        ("{ name = 'farthest_first', m = 5 }", r"selectors.1.m: selector 'farthest_first' takes"),
        ("{ name = 'farthest_first', n = 'five' }", r"selectors.1.n: .*must be an integer.*'five'"),
        ("{ name = 'farthest_first', n = 2 }", r"farthest_first: n = 2 must be >= 3"),
    ],
)
def test_plugin_parameters_are_validated_from_the_signature(config_dir, selector, match):
    text = CONFIG.replace('{ name = "farthest_first", n = 5 }', selector)
    (config_dir / "plug.toml").write_text(text)
    with pytest.raises(ConfigError, match=match) as info:
        load_config(config_dir / "plug.toml")
    assert "\n" not in str(info.value)


def test_plugin_solver_options_are_validated_from_the_signature(config_dir):
    text = CONFIG.replace(
        '{ method = "gn_plugin", weights = "rssi" }',
        '{ method = "gn_plugin", weights = "rssi", options = { lambda_max = 5.0 } }',
    )
    (config_dir / "plug.toml").write_text(text)
    with pytest.raises(ConfigError, match=r"solver 'gn_plugin' has no option 'lambda_max'"):
        load_config(config_dir / "plug.toml")


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ("{ floor = 'high' }", r"scenario.measurement.options.floor: .*must be a number.*'high'"),
        ("{ floor = -1.0 }", r"scenario.measurement.options: crb_floor: floor = -1.0 must be"),
        ("{ flor = 1.0 }", r"measurement.options: must be keyword parameters of CrbFloor.*'flor'"),
    ],
)
def test_plugin_measurement_options_are_validated(config_dir, options, match):
    text = CONFIG.replace(
        "rings = 3", f"rings = 3\nmeasurement = {{ model = 'crb_floor', options = {options} }}"
    )
    text = text.replace('sweep = { "measurement.model" = ["crb", "crb_floor"] }\n', "")
    (config_dir / "plug.toml").write_text(text)
    with pytest.raises(ConfigError, match=match) as info:
        load_config(config_dir / "plug.toml")
    assert "\n" not in str(info.value)


def test_plugin_measurement_model_and_its_option(config_dir):
    load_config(config_dir / "plug.toml")  # registers crb_floor
    p = measurement.MeasurementParams(model="crb_floor", options={"floor": 2.0})
    # Far above the bound's own std, the floor is what is left (the limit case).
    std = measurement.range_error_std(p, 1e12, bandwidth=10e6)
    assert std == pytest.approx(2.0, rel=1e-9)
    crb = measurement.range_error_std(measurement.MeasurementParams(), 10.0, bandwidth=10e6)
    floor = measurement.range_error_std(p, 10.0, bandwidth=10e6)
    assert floor == pytest.approx(np.hypot(crb, 2.0), rel=1e-12)
    with pytest.raises(ValueError, match="keyword parameters of CrbModel"):
        measurement.MeasurementParams(model="crb", options={"floor": 2.0})


def test_a_measurement_model_of_plain_functions():
    def own(params, ebno, *, bandwidth, rician_k, max_excess_delay):
        return np.full(np.shape(ebno), 0.7)

    def draw(params, rng, true_range, ebno, **kw):
        return np.full(true_range.shape, 0.25)  # a pure bias

    cls = measurement.register_functions("_test_fn_model", range_error_std=own, range_errors=draw)
    try:
        assert measurement.get("_test_fn_model") is cls
        p = measurement.MeasurementParams(model="_test_fn_model", sync_std=0.0)
        np.testing.assert_array_equal(
            measurement.range_error_std(p, [1.0, 9.0], bandwidth=1e7), 0.7
        )
        # The prediction defaults to the own std; the draw is the user's.
        assert measurement.predicted_range_std(p, 3.0, bandwidth=1e7) == 0.7
        r = measurement.measure_ranges(
            np.random.default_rng(0), p, np.array([[10.0, 20.0]]), 5.0, bandwidth=1e7
        )
        np.testing.assert_allclose(r, [[10.25, 20.25]], rtol=0, atol=1e-12)
    finally:
        measurement.MODELS.remove("_test_fn_model")


def _check_rows(df: pd.DataFrame) -> None:
    ff = df[df.selector == "farthest_first"]
    assert len(ff) == 2 * 2 * 20 and set(ff.n_used) == {5}
    assert set(df.measurement) == {"crb", "crb_floor"}
    # The plugin solver is gauss_newton under another name: identical rows.
    a = df[df.solver == "gauss_newton"].drop(columns=["solver"]).reset_index(drop=True)
    b = df[df.solver == "gn_plugin"].drop(columns=["solver"]).reset_index(drop=True)
    pd.testing.assert_frame_equal(a, b)
    # The floor of the plugin measurement model shows in the bound of the same nodes.
    crb = df[(df.measurement == "crb") & (df.selector == "fixed")]["crlb_3d"].to_numpy()
    floor = df[(df.measurement == "crb_floor") & (df.selector == "fixed")]["crlb_3d"].to_numpy()
    assert np.all(floor > crb)


@pytest.mark.parametrize("workers", [1, 2])
@pytest.mark.slow
def test_engine_runs_plugins_locally(config_dir, tmp_path, workers):
    cfg = load_config(config_dir / "plug.toml")
    store = run(
        cfg, tmp_path / f"run{workers}", executor=LocalExecutor(workers), summarize=summary_step
    )
    df = _rows(store)
    _check_rows(df)
    if workers == 2:
        ref = _rows(run(cfg, tmp_path / "ref", executor=LocalExecutor(1), summarize=summary_step))
        pd.testing.assert_frame_equal(df, ref)


@pytest.mark.slow
def test_engine_runs_plugins_on_a_dask_cluster(config_dir, tmp_path):
    import logging

    from distributed import LocalCluster

    cfg = load_config(config_dir / "plug.toml")
    # Spawned worker processes: they know the plugins only by loading them from the tasks.
    with LocalCluster(
        n_workers=1,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        scheduler_kwargs={"dashboard": False},
        dashboard_address=None,
        silence_logs=logging.ERROR,
    ) as cluster:
        with DaskExecutor(scheduler=cluster.scheduler_address) as ex:
            df = _rows(run(cfg, tmp_path / "dask", executor=ex, summarize=summary_step))
    _check_rows(df)
    ref = _rows(run(cfg, tmp_path / "local", executor=LocalExecutor(1), summarize=summary_step))
    pd.testing.assert_frame_equal(df, ref)


@pytest.mark.slow
def test_resolved_config_records_plugins_and_resume_refuses_a_changed_one(config_dir, tmp_path):
    cfg = load_config(config_dir / "plug.toml")
    out = tmp_path / "run"
    run(
        cfg.model_copy(update={"trials": 10}),
        out,
        executor=LocalExecutor(1),
        summarize=summary_step,
    )
    written = tomllib.loads((out / "config.toml").read_text())
    assert [p["file"] for p in written["plugins"]] == [
        str((config_dir / f).resolve()) for f in ("farthest_first.py", "more_models.py")
    ]
    assert all(len(p["sha256"]) == 64 for p in written["plugins"])
    assert RunStore(out).read_config().plugins == cfg.plugins  # re-read from the record
    # A changed plugin changes the config hash: resume refuses it.
    before = config_hash(cfg)
    with (config_dir / "farthest_first.py").open("a") as f:
        f.write("\n# an edit\n")
    changed = load_config(config_dir / "plug.toml")
    assert config_hash(changed) != before
    with pytest.raises(ConfigError, match="different config"):
        run(changed.model_copy(update={"trials": 10}), out, resume=True, summarize=summary_step)
    # And the recorded config no longer matches its file.
    with pytest.raises(ConfigError, match="content changed since it was recorded"):
        RunStore(out).read_config()


@pytest.mark.parametrize(
    ("entry", "body", "match"),
    [
        ("missing.py", None, r"plugins: plugin missing.py: no such file"),
        ("broken.py", "def f(:\n", r"plugins: plugin \S*broken.py: SyntaxError: .* \(line 1\)"),
        ("fails.py", "import no_such_module_hexloc\n", r"ModuleNotFoundError: No module named"),
        ("raises.py", "raise RuntimeError('boom')\n", r"plugin \S*raises.py: RuntimeError: boom"),
        ("no_such_pkg.mod", None, r"plugin no_such_pkg.mod: cannot find module|no module"),
        ("not a module!", None, r"not a file \(.py\) or a dotted module name"),
    ],
)
def test_plugin_errors_are_one_line(tmp_path, entry, body, match):
    if body is not None:
        (tmp_path / entry).write_text(body)
    cfg = tmp_path / "c.toml"
    cfg.write_text(
        f"plugins = [{entry!r}]\n[[experiments]]\nname='a'\nselectors=[{{name='alg1'}}]\n"
        "solvers=[{}]\n"
    )
    with pytest.raises(ConfigError, match=match) as info:
        load_config(cfg)
    assert "\n" not in str(info.value) and str(cfg) in str(info.value)


def test_module_plugins_and_idempotent_loading(tmp_path, monkeypatch):
    pkg = tmp_path / "userpkg_hexloc_test"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "rules.py").write_text(
        textwrap.dedent(
            """
            from hexloc.selection import FixedSelector, register

            @register("first_four_mod")
            class FirstFour(FixedSelector):
                def __init__(self):
                    super().__init__(4)
            """
        )
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    specs = plugins.resolve(["userpkg_hexloc_test.rules"])
    assert specs[0].module == "userpkg_hexloc_test.rules" and len(specs[0].sha256) == 64
    plugins.ensure_loaded(specs)
    plugins.ensure_loaded(specs)  # a second time is a no-op (no "already registered")
    assert "first_four_mod" in selection.available()
    assert "userpkg_hexloc_test.rules" in plugins.loaded()
    with pytest.raises(plugins.PluginError, match="listed twice"):
        plugins.resolve(["userpkg_hexloc_test.rules", "userpkg_hexloc_test.rules"])


def test_plugin_loads_from_its_recorded_text_where_the_file_is_missing(tmp_path):
    text = textwrap.dedent(
        """
        from hexloc.selection import FixedSelector, register

        @register("first_five_shipped")
        class FirstFive(FixedSelector):
            def __init__(self):
                super().__init__(5)
        """
    )
    path = tmp_path / "shipped.py"
    path.write_text(text)
    (spec,) = plugins.resolve([str(path)])
    path.unlink()  # a worker without the shared file system
    mod = plugins.load(spec)
    assert mod.__name__ == plugins.module_name(spec) == f"hexloc_plugin_shipped_{spec.sha256[:12]}"
    assert selection.get("first_five_shipped").n == 5


def test_run_task_loads_the_plugins_of_its_task(config_dir, monkeypatch):
    cfg = load_config(config_dir / "plug.toml")
    task = plan(cfg, cfg.experiments[0])[0]
    calls = []
    monkeypatch.setattr(plugins, "ensure_loaded", lambda specs: calls.append(specs))
    res = run_task(task)
    assert calls == [task.plugins] and res.table.num_rows > 0


def test_farthest_first_recovers_the_spread_set():
    """On a hand-built geometry the farthest-point traversal's answer is known: from the
    reference at the origin, the corner farthest away, then the one farthest from both."""
    cls = plugins.load(plugins.resolve([str(PLUGINS / "farthest_first.py")])[0]).FarthestFirst
    pos = np.array([[[0, 0, 0], [1, 0, 0], [10, 0, 0], [0, 8, 0], [2, 2, 0], [-3, 0, 0]]], float)
    inputs = selection.SelectionInputs(d_rssi=np.arange(1.0, 7.0)[None], h_meas=25.0, positions=pos)
    mask = cls(n=3)(inputs)
    np.testing.assert_array_equal(mask[0], [True, False, True, True, False, False])
    mask = cls(n=4)(inputs)  # then (-3, 0): 3 from the origin beats (2, 2)'s 2.8
    np.testing.assert_array_equal(mask[0], [True, False, True, True, False, True])
