"""The declared Arrow schema of the per-trial rows a run stores.

:data:`ROW_COLUMNS` lists every column in storage order with its Arrow type, unit and
meaning; sweep axes that are not columns of their own (e.g. ``link.bandwidth`` ->
``link_bandwidth``) are appended after them. :func:`to_table` builds a chunk's table from
the pipeline's named arrays in this order and with these types, so adding a column is one
:class:`Column` here and one entry in the score step of :mod:`hexloc.experiment.pipeline`.

The layout of a run directory is described in the README ("Results layout").
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import pyarrow as pa

__all__ = ["ROW_COLUMNS", "Column", "column", "names", "schema", "to_table"]


@dataclass(frozen=True)
class Column:
    """One row column.

    Attributes
    ----------
    name : str
    type : pyarrow.DataType
    doc : str
        What it holds, with its unit in brackets.
    null : int, optional
        An integer column's sentinel the pipeline uses for "no value"; stored as null.
    optional : bool
        A column some pipelines do not produce (stored as nulls then); the others must
        be produced by every chunk.
    """

    name: str
    type: pa.DataType
    doc: str
    null: int | None = None
    optional: bool = False


#: Every row column, in storage order.
ROW_COLUMNS: tuple[Column, ...] = (
    # The sweep point (constant within a chunk).
    Column("experiment", pa.string(), "Experiment name."),
    Column("point", pa.int64(), "Index of the sweep point within the experiment."),
    Column("h_uav", pa.float64(), "Configured UAV height. [m]"),
    Column("spacing", pa.float64(), "Grid spacing R. [m]"),
    Column("delta_los", pa.float64(), "LOS probability offset. [-]"),
    Column("channel_mode", pa.string(), "Channel mode ('paper' or '3gpp')."),
    Column("measurement", pa.string(), "Measurement model name."),
    # What was evaluated.
    Column("selector", pa.string(), "Selector name."),
    Column("n_fixed", pa.int16(), "N of a fixed selector; null for the others.", null=-1),
    Column("solver", pa.string(), "Solver method."),
    Column("weights", pa.string(), "Per-node std the solver weighted with."),
    Column("trial", pa.int64(), "Trial index within the sweep point."),
    # Results.
    Column("n_used", pa.int32(), "Nodes given to the solver."),
    Column("error_3d", pa.float64(), "3-D position error; NaN if the solve failed. [m]"),
    Column("error_h", pa.float64(), "Horizontal position error. [m]"),
    Column("error_v", pa.float64(), "Vertical position error. [m]"),
    Column("converged", pa.bool_(), "Solver's stopping rule met and identifiable."),
    Column("iterations", pa.int32(), "Solver iterations."),
    Column("cost", pa.float64(), "Weighted least-squares cost at the solution. [-]"),
    Column("crlb_3d", pa.float64(), "sqrt(trace CRLB) of the selected nodes at the truth. [m]"),
    Column("n_los", pa.int32(), "Selected links in line of sight."),
    Column("mean_snr_db", pa.float64(), "Mean SNR of the selected links. [dB]"),
    Column("ref_snr_db", pa.float64(), "SNR of the reference link. [dB]"),
    Column("uav_delta", pa.float64(), "Horizontal distance to the nearest node. [m]"),
    Column("gps_error_3d", pa.float64(), "Error of the GPS initial guess. [m]"),
    # Where the UAV is (docs/models/geometry.md).
    Column(
        "azimuth_gap",
        pa.float64(),
        "Largest azimuth gap between the selected nodes seen from the true UAV; above 180 "
        "every node lies in one half-plane. [deg]",
    ),
    Column(
        "uav_offset",
        pa.float64(),
        "Offset of the UAV placement from the layout centre, in units of the deployment "
        "radius r_K. [-]",
        optional=True,
    ),
    # Flight rows (one per trial, epoch and tracker); null in per-trial rows.
    Column("epoch", pa.int32(), "Epoch index of a flight.", optional=True),
    Column("t", pa.float64(), "Epoch time of a flight. [s]", optional=True),
    Column("tracker", pa.string(), "'snapshot' (the epoch's fix) or a tracker.", optional=True),
    Column("ref_changed", pa.bool_(), "The reference node changed at this epoch.", optional=True),
    Column(
        "ref_node", pa.int32(), "Reference node (trial 0 of a flight only).", null=-1, optional=True
    ),
    Column("true_x", pa.float64(), "True x (trial 0 of a flight only). [m]", optional=True),
    Column("true_y", pa.float64(), "True y (trial 0 of a flight only). [m]", optional=True),
    Column("est_x", pa.float64(), "Estimated x (trial 0 of a flight only). [m]", optional=True),
    Column("est_y", pa.float64(), "Estimated y (trial 0 of a flight only). [m]", optional=True),
    # NLOS bias and robust solvers.
    Column("n_nlos", pa.int32(), "Selected links not in line of sight (n_used - n_los)."),
    Column(
        "n_excluded",
        pa.int32(),
        "Nodes the robust solver down-weighted or excluded; null for a solver that does "
        "neither (e.g. gauss_newton).",
        null=-1,
    ),
)

_BY_NAME = {c.name: c for c in ROW_COLUMNS}


def names() -> list[str]:
    """The declared column names, in storage order."""
    return [c.name for c in ROW_COLUMNS]


def column(name: str) -> Column:
    """The declared column ``name`` (KeyError if there is none)."""
    return _BY_NAME[name]


def _arrow_type(value: Any) -> pa.DataType:
    return pa.array(np.asarray([value])).type


def schema(axes: Mapping[str, Any] | None = None) -> pa.Schema:
    """The row schema, with the sweep-axis columns ``axes`` (name -> a value) appended."""
    fields = [pa.field(c.name, c.type) for c in ROW_COLUMNS]
    for name, value in (axes or {}).items():
        if name not in _BY_NAME:
            fields.append(pa.field(name, _arrow_type(value)))
    return pa.schema(fields)


def _all_str(v: np.ndarray) -> bool:
    """Whether an object array holds only Python strings (the pipeline's label columns)."""
    return all(type(x) is str for x in set(v.tolist()))


def to_table(
    constants: Mapping[str, Any],
    columns: Mapping[str, np.ndarray],
    axes: Mapping[str, Any] | None = None,
) -> pa.Table:
    """A chunk's rows as an Arrow table in the declared order and types.

    Parameters
    ----------
    constants : mapping
        Columns with one value for every row (the sweep point's).
    columns : mapping of str to ndarray, [rows]
        The per-row columns.
    axes : mapping, optional
        Sweep-axis columns (one value each), appended after the declared ones.

    Raises
    ------
    ValueError
        A column neither declared nor a sweep axis, a required column missing, or columns
        of different lengths (a pipeline bug, not a user's mistake).
    """
    lengths = {len(v) for v in columns.values()}
    if len(lengths) != 1:
        raise ValueError(f"row columns have different lengths {sorted(lengths)}")
    (n_rows,) = lengths
    unknown = sorted(set(columns) - set(_BY_NAME))
    if unknown:
        raise ValueError(f"row column {unknown[0]!r} is not declared in hexloc.experiment.schema")
    arrays: dict[str, pa.Array] = {}
    for c in ROW_COLUMNS:
        if c.name in columns:
            v = np.asarray(columns[c.name])
        elif c.name in constants and pa.types.is_string(c.type):
            # One value for every row: repeated by Arrow, not through a numpy text array.
            arrays[c.name] = pa.repeat(pa.scalar(str(constants[c.name]), c.type), n_rows)
            continue
        elif c.name in constants:
            v = np.full(n_rows, constants[c.name])
        elif c.optional:
            arrays[c.name] = pa.nulls(n_rows, type=c.type)
            continue
        else:
            raise ValueError(f"row column {c.name!r} was not produced")
        if pa.types.is_string(c.type) and v.dtype == object and _all_str(v):
            arrays[c.name] = pa.array(v, type=c.type)  # Python strings straight to Arrow
        elif pa.types.is_string(c.type):
            arrays[c.name] = pa.array(v.astype(str), type=c.type)
        elif c.null is not None:
            arrays[c.name] = pa.array(v, mask=v == c.null, type=c.type)
        else:
            arrays[c.name] = pa.array(v).cast(c.type)
    for name, value in (axes or {}).items():
        if name not in arrays:
            arrays[name] = pa.array(np.full(n_rows, value))
    return pa.table(arrays)
