"""The package's shape: modules of one concern each (at most 600 lines), and entry points
that work whichever hexloc module was imported first."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import hexloc.config

#: A module past this many lines is usually two.
MAX_MODULE_LINES = 600


def test_every_config_module_is_at_most_600_lines() -> None:
    folder = Path(hexloc.config.__file__).parent
    sizes = {p.name: len(p.read_text(encoding="utf-8").splitlines()) for p in folder.glob("*.py")}
    assert len(sizes) > 1
    too_long = {name: n for name, n in sizes.items() if n > MAX_MODULE_LINES}
    assert not too_long, too_long


def test_every_module_of_the_package_is_at_most_600_lines() -> None:
    """Modules of one idea each: none of the package's modules is past the limit."""
    root = Path(hexloc.config.__file__).parents[1]
    sizes = {
        str(p.relative_to(root)): len(p.read_text(encoding="utf-8").splitlines())
        for p in root.rglob("*.py")
    }
    assert len(sizes) > 100
    too_long = {name: n for name, n in sizes.items() if n > MAX_MODULE_LINES}
    assert not too_long, too_long


def test_the_package_exports_what_its_all_names() -> None:
    for name in hexloc.config.__all__:
        assert hasattr(hexloc.config, name), name


def test_parse_config_knows_the_oracle_in_a_fresh_process() -> None:
    """The oracle selector is registered by the experiment layer: the config loads it when
    a selector is validated, so ``hexloc.config`` imported alone accepts it."""
    code = (
        "from hexloc.config import parse_config\n"
        "d = {'trials': 10, 'chunk_size': 10, 'rng_block': 10, 'experiments': [{'name': 'a',"
        " 'selectors': [{'name': 'fixed', 'n': [4, 6]}, {'name': 'oracle'}],"
        " 'solvers': [{'method': 'gauss_newton'}]}]}\n"
        "print(parse_config(d).experiments[0].selectors[1].name)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "oracle"


def test_derived_tables_take_each_bound_from_the_core_field() -> None:
    """A key made from a core dataclass has no range of its own: its limits are the core
    field's ``limits()`` metadata, and every limited core field reaches a key."""
    import dataclasses

    from hexloc.config import (
        ClockConfig,
        EkfConfig,
        LinkConfig,
        MeasurementConfig,
        SpatialConfig,
        StreamConfig,
    )

    for model in (
        LinkConfig,
        MeasurementConfig,
        ClockConfig,
        SpatialConfig,
        StreamConfig,
        EkfConfig,
    ):
        declared = [dict(f.metadata) for f in dataclasses.fields(model.__core__) if f.metadata]
        taken = list(model.__core_limits__.values())
        assert all(any(md == d for d in declared) for md in taken), model.__name__
        assert all(any(md == d for md in taken) for d in declared), model.__name__
        for key, md in model.__core_limits__.items():
            # a pair's two keys each carry the pair's bounds for one number
            one = {k: v for k, v in md.items() if k != "pair"}
            assert dict(model.model_fields[key].metadata[0]) == one, (model.__name__, key)


def test_rows_carry_the_row_constants_of_their_scenario() -> None:
    """Every row of a chunk holds :func:`row_constants` of its sweep point's scenario, and
    a sweep over one of those keys adds no axis column."""
    from hexloc.config import ROW_SCENARIO_COLUMNS, axis_columns, load_config, row_constants
    from hexloc.experiment.pipeline import simulate
    from hexloc.experiment.rng import scenario_key
    from hexloc.experiment.runner import _rng, plan

    run = load_config(Path(__file__).parent / "data" / "tiny.toml", trials=20)
    task = plan(run, run.experiments[0])[0]
    sc = task.spec.scenario
    table = simulate(task.spec, _rng(task, scenario_key(sc.stream_data())))
    for column, value in row_constants(sc).items():
        assert set(table.column(column).to_pylist()) == {value}, column
    axes = {key: None for key in ROW_SCENARIO_COLUMNS.values()}
    assert axis_columns(sc, axes) == {}


def test_field_meanings_are_read_from_the_source_when_asked() -> None:
    """The string under a field is its meaning, read on demand (not when the model is
    defined): an inherited field keeps its base's, a field declared again without one has
    none, and an explicit description stands."""
    from pydantic import Field

    from hexloc.config.base import _describe, _Model
    from hexloc.config.scenario import ScenarioConfig

    class Base(_Model):
        x: float = 1.0
        """Meaning of x [m]."""
        y: int = 2
        """Meaning of y."""

    class Child(Base):
        z: float = Field(0.0, description="Given.")
        """Not this."""
        y: int = 3

    assert Child.model_fields["x"].description is None  # nothing read at definition
    fields = _describe(Child).model_fields
    assert fields["x"].description == "Meaning of x [m]."
    assert fields["y"].description is None
    assert fields["z"].description == "Given."
    assert _describe(Base).model_fields["y"].description == "Meaning of y."
    assert _describe(ScenarioConfig).model_fields["h_uav"].description
