"""The ``[scenario]`` table and its sub-tables: link, measurement, clock, spatial."""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import field_validator, model_validator

from hexloc._validate import limits
from hexloc.config.base import _FieldError, _Model, _validate_params
from hexloc.config.derive import core_field_limits, derive_config
from hexloc.config.layouts import file_digest, map_layouts
from hexloc.flight.channel import SpatialParams
from hexloc.flight.clock import ClockParams
from hexloc.flight.simulate import FlightScenario
from hexloc.link import LinkParams
from hexloc.measurement import MeasurementParams

#: The scenario keys the simulation core owns (a snapshot takes them from the config, a
#: flight's FlightScenario holds them): ranges and units declared once, on its fields.
_CORE = core_field_limits(FlightScenario)

LinkConfig = derive_config(
    LinkParams,
    "LinkConfig",
    """Link budget and multipath: the fields of :class:`hexloc.link.LinkParams` (paper,
    Table I), with ``rician_k_range`` written as ``rician_k_min`` and ``rician_k_max``.
    ``to_core()`` gives the :class:`~hexloc.link.LinkParams`.""",
    module=__name__,
    split={"rician_k_range": ("rician_k_min", "rician_k_max")},
)


def _check_model_options(cfg: Any) -> None:
    """A measurement model's ``options``, typed by its class's ``__init__``."""
    from hexloc import measurement

    cls = measurement.get(cfg.model)
    try:
        _validate_params(cls.__init__, f"measurement model {cfg.model!r}", cfg.options, skip=2)
    except _FieldError as err:
        raise _FieldError(f"options.{err.field}", str(err), err.value, show=err.show) from None
    try:
        cls(cfg.to_core(), **cfg.options)  # the model's own checks of its settings
    except (ValueError, TypeError) as err:
        raise _FieldError("options", " ".join(str(err).split()), dict(cfg.options)) from None


MeasurementConfig = derive_config(
    MeasurementParams,
    "MeasurementConfig",
    """TDoA measurement model: the fields of :class:`hexloc.measurement.MeasurementParams`;
    ``model`` is any registered measurement model (a plugin's included), ``options`` the
    keyword parameters of its class. ``to_core()`` gives the
    :class:`~hexloc.measurement.MeasurementParams`.""",
    module=__name__,
    check=_check_model_options,
)


ClockConfig = derive_config(
    ClockParams,
    "ClockConfig",
    """Node clocks of a flight (``scenario.clock``): the fields of
    :class:`hexloc.flight.ClockParams` (``sync_interval`` [s], ``frequency_error_std``
    [-], ``frequency_noise_psd`` [s^2/s]); ``sync_interval = 0`` synchronises every epoch
    (the snapshot model). Sweepable as ``"clock.sync_interval"``.""",
    module=__name__,
)

SpatialConfig = derive_config(
    SpatialParams,
    "SpatialConfig",
    """Correlation distances of a flight's links along the path (``scenario.spatial``):
    the fields of :class:`hexloc.flight.SpatialParams` [m]; 0 draws every epoch
    independently.""",
    module=__name__,
)

#: Largest node coordinate a layout may hold (100 km): beyond it the links leave every
#: model's validity and the geometry loses precision. [m]
MAX_COORDINATE = 1.0e5

#: Largest ``scenario.uav_offset`` and ``scenario.uav_area_scale``: ten deployment radii
#: out, every node is in one narrow cone and the links leave the models' range. [-]
MAX_UAV_OFFSET = 10.0

#: Highest node (antenna) height: the tallest rooftop mast the channel models cover. [m]
MAX_NODE_HEIGHT = 300.0

#: The base scenario fields: they always enter a scenario's random-stream key. Any other
#: field enters only when it differs from its default, so adding a field never moves the
#: numbers of a config that does not use it.
_STREAM_BASE_FIELDS = {
    "": {
        "h_uav", "spacing", "rings", "layout", "node_height_min", "node_height_max",
        "delta_los", "channel_mode", "n_max", "altitude_std", "gps_std",
        "rssi_error_std_db", "link", "measurement",
    },
    "link": {
        "fc", "tx_power_dbm", "noise_floor_dbm", "bandwidth", "signal_duration",
        "rician_k_min", "rician_k_max", "n_paths", "max_excess_delay", "shadowing",
    },
    "measurement": {
        "model", "interference_factor", "whitening_gain", "sync_std", "oversampling",
        "detector", "first_path_threshold_db", "first_path_noise_margin_db", "pulse",
        "rolloff", "prior_halfwidth",
    },
}  # fmt: skip


class ScenarioConfig(_Model):
    """One scenario: deployment, channel, link, measurement and UAV side information.

    ``layout`` names a CSV of node coordinates (x, y[, z]) to use instead of the hex grid
    (a relative path is taken relative to the config file); the UAV is then drawn in the
    disc of radius ``spacing / 2`` around the node nearest to the layout's centroid.
    ``rings`` (default: enough for ``n_max`` plus a margin) sizes the hex grid.

    The UAV placement (:func:`hexloc.deployment.draw_uav`, ``docs/models/geometry.md``):
    ``uav_placement = "disc"`` (default) draws in that disc, its centre moved by
    ``uav_offset`` x r_K [-] along ``uav_bearing`` [deg, counter-clockwise from +x], r_K
    the largest node distance from the layout's centroid (K R for the hex grid):
    ``uav_offset = 1`` centres it on an outer corner node, above 1 outside the deployment.
    ``"area"`` draws uniformly over the layout's convex hull scaled by ``uav_area_scale``
    [-] about the centre node (and moved by the offset likewise; the disc ignores the
    scale). At their defaults these fields draw exactly what the paper's disc draws.
    """

    h_uav: Annotated[float, limits(gt=0, le=300, unit="m")] = 20.0
    """UAV height above the ground. [m]"""
    spacing: Annotated[float, limits(gt=0, le=2000, unit="m")] = 90.0
    """Hex-grid spacing R between neighbouring nodes. [m]"""
    rings: Annotated[int | None, limits(ge=1, le=30, integer=True, optional=True)] = None
    """Rings K of the hex grid around the centre node; unset: enough for ``n_max`` plus a margin.
    [-]"""
    layout: str | None = None
    """CSV of node coordinates (x, y[, z]) used instead of the hex grid, relative to the config
    file; unset: the hex grid."""
    node_height_min: Annotated[float, limits(ge=0, le=MAX_NODE_HEIGHT, unit="m")] = 0.0
    """Lowest node antenna height (heights are drawn uniformly between min and max). [m]"""
    node_height_max: Annotated[float, limits(ge=0, le=MAX_NODE_HEIGHT, unit="m")] = 5.0
    """Highest node antenna height. [m]"""
    delta_los: Annotated[float, _CORE["delta_los"]] = 0.0
    """Shift added to every link's LOS probability (clipped to [0, 1]). [-]"""
    channel_mode: Literal["paper", "3gpp"] = "paper"
    """Channel model: the paper's or the 3GPP one."""
    n_max: Annotated[int, _CORE["n_max"]] = 20
    """Candidate nodes per trial: the ``n_max`` strongest by RSSI. [-]"""
    altitude_std: Annotated[float, _CORE["altitude_std"]] = 1.0
    """Standard deviation of the UAV's altimeter reading. [m]"""
    gps_std: Annotated[float, _CORE["gps_std"]] = math.sqrt(5.0)
    """Standard deviation per axis of the GPS guess the solver starts from. [m]"""
    rssi_error_std_db: Annotated[float, _CORE["rssi_error_std_db"]] = 0.0
    """Standard deviation of the RSSI measurement error the selectors see. [dB]"""
    link: LinkConfig = LinkConfig()
    """Link budget and multipath (the table below)."""
    measurement: MeasurementConfig = MeasurementConfig()
    """TDoA measurement model (the table below)."""
    clock: ClockConfig = ClockConfig()  # type: ignore[valid-type]
    """Node clocks of a flight (the table below)."""
    spatial: SpatialConfig = SpatialConfig()  # type: ignore[valid-type]
    """Correlation distances of a flight's links (the table below)."""
    # Where the UAV is (docs/models/geometry.md): the paper's disc, moved by uav_offset x r_K
    # along uav_bearing, or uniform over the deployment (uav_placement = "area").
    uav_placement: Literal["disc", "area"] = "disc"
    """Where the UAV is drawn: the disc of radius R/2 around the central node, or uniformly over the
    deployment."""
    uav_offset: Annotated[float, limits(ge=0, le=MAX_UAV_OFFSET)] = 0.0
    """Shift of the UAV's draw area from the centre, in units of the largest
    node distance r_K. [-]"""
    uav_bearing: Annotated[float, limits(ge=-360, le=360, unit="deg")] = 0.0
    """Direction of that shift, counter-clockwise from +x. [deg]"""
    uav_area_scale: Annotated[float, limits(gt=0, le=MAX_UAV_OFFSET)] = 1.0
    """Scale of the deployment's convex hull for ``uav_placement = "area"``. [-]"""

    @field_validator("layout")
    @classmethod
    def _layout_readable(cls, value: str | None) -> str | None:
        if value is not None:
            from hexloc.deployment import as_layout

            try:
                xy = as_layout(value)
            except (ValueError, OSError) as err:
                raise ValueError(str(err)) from None
            far = float(abs(xy).max())
            if far > MAX_COORDINATE:
                raise ValueError(
                    f"layout {value}: a coordinate of {far:g} m lies beyond {MAX_COORDINATE:g} m"
                )
        return value

    @model_validator(mode="after")
    def _check(self) -> ScenarioConfig:
        from hexloc.channel import height_range

        lo, hi = height_range(self.channel_mode)
        if not lo <= self.h_uav <= hi:
            raise ValueError(
                f"h_uav = {self.h_uav:g} m is outside [{lo:g}, {hi:g}] m of channel_mode "
                f"{self.channel_mode!r}"
            )
        if self.node_height_min > self.node_height_max:
            raise ValueError("node_height_min must not exceed node_height_max")
        return self

    def n_nodes(self) -> int:
        """Number of nodes of the deployment (the layout's rows or the hex grid's)."""
        if self.layout is not None:
            from hexloc.deployment import as_layout

            return int(as_layout(self.layout).shape[0])
        from hexloc.deployment import default_rings

        k = self.rings if self.rings is not None else default_rings(self.n_max)
        return 1 + 3 * k * (k + 1)

    def stream_data(self) -> dict[str, Any]:
        """What a scenario's random streams are keyed by: its JSON dump, without the fields
        outside the base set (:data:`_STREAM_BASE_FIELDS`) that are at their default. A
        layout file stands for its content, so a copy of it at another path draws the same
        numbers."""
        data = map_layouts(self.model_dump(mode="json"), lambda f: f"sha256:{file_digest(f)}")
        default = type(self)().model_dump(mode="json")
        keep = _STREAM_BASE_FIELDS

        def prune(d: dict[str, Any], ref: dict[str, Any], part: str) -> dict[str, Any]:
            out = {}
            for k, v in d.items():
                if isinstance(v, dict) and k in keep:
                    out[k] = prune(v, ref.get(k, {}), k)
                elif k in keep.get(part, set()) or v != ref.get(k):
                    out[k] = v
            return out

        return prune(data, default, "")

    def link_params(self) -> LinkParams:
        """The core :class:`~hexloc.link.LinkParams` of this scenario."""
        return self.link.to_core()

    def measurement_params(self) -> MeasurementParams:
        """The core :class:`~hexloc.measurement.MeasurementParams` of this scenario."""
        return self.measurement.to_core()
