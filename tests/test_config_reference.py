"""The config reference: every key of every config model, with its default, unit,
allowed values and meaning, from the models themselves."""

from __future__ import annotations

from hexloc import config


def _rows() -> dict[tuple[str, str], dict[str, str]]:
    return {(r["table"], r["key"]): r for r in config.config_reference()}


def test_every_key_of_every_model_is_listed_with_a_meaning() -> None:
    rows = _rows()
    models = {
        "": config.RunConfig,
        "scenario": config.ScenarioConfig,
        "scenario.link": config.LinkConfig,
        "scenario.measurement": config.MeasurementConfig,
        "scenario.clock": config.ClockConfig,
        "scenario.spatial": config.SpatialConfig,
        "experiments[]": config.ExperimentConfig,
        "experiments[].selectors[]": config.SelectorConfig,
        "experiments[].solvers[]": config.SolverConfig,
        "experiments[].flight": config.FlightConfig,
        "experiments[].trackers[]": config.TrackerConfig,
    }
    for table, model in models.items():
        for key in model.model_fields:
            assert (table, key) in rows, (table, key)
            assert rows[(table, key)]["meaning"], (table, key)
    for kind, model in config.TRACKER_KINDS.items():  # a tracker's options, per kind
        for key in model.model_fields:
            row = rows[(f"experiments[].trackers[] (kind = {kind})", key)]
            assert row["meaning"], (kind, key)
    stream = rows[("experiments[].trackers[] (kind = stream)", "accel_psd")]
    assert (stream["default"], stream["unit"]) == ("1", "m^2/s^3")


def test_scenario_defaults_units_and_bounds_are_the_models() -> None:
    rows = _rows()
    h = rows[("scenario", "h_uav")]
    assert (h["default"], h["unit"], h["allowed"]) == ("20", "m", "(0, 300]")
    assert rows[("scenario", "spacing")]["default"] == "90"
    assert rows[("scenario", "channel_mode")]["allowed"] == "`paper` or `3gpp`"
    bw = rows[("scenario.link", "bandwidth")]
    assert (bw["default"], bw["unit"], bw["allowed"]) == ("1e+07", "Hz", "[1000, 1e+10]")
    n = rows[("scenario.link", "n_paths")]
    assert n["allowed"] == "an integer in [1, 64]" and n["meaning"].endswith("[1, 64].")
    assert rows[("scenario.measurement", "sync_std")]["unit"] == "s"
    assert rows[("", "trials")]["default"] == str(config.RunConfig.model_fields["trials"].default)
    assert rows[("experiments[]", "selectors")]["default"] == "required"
