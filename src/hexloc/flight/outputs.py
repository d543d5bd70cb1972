"""What a flight batch outputs: per-epoch fixes and tracks, and their flat rows.

:class:`FlightBlock` holds a block of consecutive epochs of every (selector, solver)
pair (:class:`TrackBlock`), :class:`FlightResult` a whole flight
(:meth:`FlightResult.from_blocks`), :func:`block_rows` the flat per-epoch rows of a block.
Shapes: ``T`` trials, ``B`` epochs of a block, ``E`` epochs of the flight.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["FlightBlock", "FlightResult", "TrackBlock", "block_rows", "position_errors"]


def position_errors(
    estimate: ArrayLike, truth: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """3-D, horizontal and vertical errors ``[...]`` of estimates ``[..., 3]``. [m]"""
    d = np.asarray(estimate, dtype=float) - np.asarray(truth, dtype=float)
    return np.linalg.norm(d, axis=-1), np.hypot(d[..., 0], d[..., 1]), np.abs(d[..., 2])


@dataclass
class TrackBlock:
    r"""Per-epoch outputs of one (selector, solver) pair over a block of ``B`` epochs.

    Attributes
    ----------
    snapshot : ndarray, [T, B, 3]
        Snapshot fix (NaN where the solver found none). [m]
    snapshot_converged : ndarray of bool, [T, B]
    tracked : dict of str -> ndarray, [T, B, 3]
        Each tracker's position after the epoch's update. [m]
    tdoa_accepted : dict of str -> ndarray of bool, [T, B]
        The tracker's TDoA update was applied (False: gated, unusable, or epoch 0).
    nis : dict of str -> ndarray, [T, B]
        The tracker's normalised innovation squared (NaN at epoch 0). [-]
    resets : dict of str -> ndarray of bool, [T, B]
        The tracker restarted from the snapshot fix (see ``EkfParams.reset_after``).
    n_used, n_los : ndarray of int, [T, B]
        Selected nodes, and how many of them are in LOS.
    azimuth_gap : ndarray, [T, B]
        Of the selected nodes from the true position. [deg]
    crlb_3d : ndarray, [T, B]
        :math:`\sqrt{\mathrm{tr}\,\mathrm{CRLB}}` of the epoch's selected nodes at the true
        position, the bound of the snapshot fix (:func:`hexloc.bounds.tdoa_crlb_3d`); each
        node's std is its ranging std and its clock offset's std at that epoch
        (:func:`hexloc.flight.clock.offset_std`) in quadrature, whatever the solvers are
        told. [m]
    """

    snapshot: NDArray[np.float64]
    snapshot_converged: NDArray[np.bool_]
    tracked: dict[str, NDArray[np.float64]]
    tdoa_accepted: dict[str, NDArray[np.bool_]]
    nis: dict[str, NDArray[np.float64]]
    resets: dict[str, NDArray[np.bool_]]
    n_used: NDArray[np.int_]
    n_los: NDArray[np.int_]
    azimuth_gap: NDArray[np.float64]
    crlb_3d: NDArray[np.float64]


@dataclass
class FlightBlock:
    """Outputs of a block of consecutive epochs.

    Attributes
    ----------
    epochs : ndarray of int, [B]
    times : ndarray, [B]
        [s]
    truth : ndarray, [T, B, 3]
        [m]
    ref_changed : ndarray of bool, [T, B]
        The reference node differs from the previous epoch's (False at epoch 0).
    reference : ndarray of int, [T, B]
        Index of the reference node in the deployment.
    tracks : dict of (selector key, solver method, weights) -> TrackBlock
    """

    epochs: NDArray[np.int_]
    times: NDArray[np.float64]
    truth: NDArray[np.float64]
    ref_changed: NDArray[np.bool_]
    reference: NDArray[np.int_]
    tracks: dict[tuple[str, str, str], TrackBlock]


@dataclass
class FlightResult:
    """A whole flight batch: :class:`FlightBlock` fields concatenated over all epochs."""

    times: NDArray[np.float64]
    truth: NDArray[np.float64]
    ref_changed: NDArray[np.bool_]
    reference: NDArray[np.int_]
    tracks: dict[tuple[str, str, str], TrackBlock]

    def errors(
        self, key: tuple[str, str, str], tracker: str = "snapshot"
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """(error_3d, error_h, error_v), each ``[T, E]``, of ``"snapshot"`` or a tracker. [m]"""
        tb = self.tracks[key]
        est = tb.snapshot if tracker == "snapshot" else tb.tracked[tracker]
        return position_errors(est, self.truth)

    @classmethod
    def from_blocks(
        cls, times: NDArray[np.float64], truth: NDArray[np.float64], blocks: list[FlightBlock]
    ) -> FlightResult:
        """The blocks of a flight (:meth:`hexloc.flight.FlightSimulation.blocks`) joined
        along the epoch axis; ``times`` ``[E]`` and ``truth`` ``[T, E, 3]`` of the flight."""

        def cat(arrs: list[np.ndarray]) -> np.ndarray:
            return np.concatenate(arrs, axis=1)

        fields = ("snapshot", "snapshot_converged", "n_used", "n_los", "azimuth_gap", "crlb_3d")
        per_tracker = ("tracked", "tdoa_accepted", "nis", "resets")
        tracks = {}
        for key in blocks[0].tracks:
            tbs = [b.tracks[key] for b in blocks]
            names = tbs[0].tracked.keys()
            tracks[key] = TrackBlock(
                **{f: cat([getattr(t, f) for t in tbs]) for f in fields},
                **{
                    f: {n: cat([getattr(t, f)[n] for t in tbs]) for n in names} for f in per_tracker
                },
            )
        return cls(
            times=times,
            truth=truth,
            ref_changed=cat([b.ref_changed for b in blocks]),
            reference=cat([b.reference for b in blocks]),
            tracks=tracks,
        )


def _append(store: dict[str, list[np.ndarray]], **arrays: np.ndarray) -> None:
    for name, v in arrays.items():
        store.setdefault(name, []).append(v)


def _tb(a: np.ndarray, nb: int, n_t: int) -> np.ndarray:
    """``[B*T, ...]`` (epoch-major) to ``[T, B, ...]``."""
    a = np.asarray(a)
    return np.swapaxes(a.reshape(nb, n_t, *a.shape[1:]), 0, 1)


def block_rows(block: FlightBlock, trial_start: int = 0) -> dict[str, np.ndarray]:
    """Flat per-epoch rows of a block: one per trial, epoch, (selector, solver) and tracker.

    The tracker column is ``"snapshot"`` for the per-epoch fix, else the tracker's name.
    Rows are ordered by (selector, solver), tracker, trial, epoch.

    Parameters
    ----------
    block : FlightBlock
    trial_start : int
        Global index of the block's first trial.

    Returns
    -------
    dict of str -> ndarray, each [R]
        ``selector``, ``solver``, ``weights``, ``tracker`` (str); ``trial``, ``epoch``,
        ``n_used``, ``n_los`` (int); ``t`` [s], ``error_3d``, ``error_h``, ``error_v`` [m],
        ``azimuth_gap`` [deg], ``crlb_3d`` [m] (float; the bound of the snapshot fix,
        :attr:`TrackBlock.crlb_3d`, NaN on a tracker's rows: a filter fuses epochs, the
        bound of one epoch is not its bound); ``ref_changed``, ``converged`` (bool: the
        snapshot solver converged, or the tracker's TDoA update was applied at that epoch).
    """
    n_t, n_b = block.ref_changed.shape
    trial = np.repeat(np.arange(trial_start, trial_start + n_t), n_b)
    epoch = np.tile(block.epochs, n_t)
    t = np.tile(block.times, n_t)
    cols: dict[str, list[np.ndarray]] = {}
    for (sel, method, weights), tb in block.tracks.items():
        estimates = [("snapshot", tb.snapshot, tb.snapshot_converged)]
        estimates += [(n, tb.tracked[n], tb.tdoa_accepted[n]) for n in tb.tracked]
        for name, est, flag in estimates:
            e3, eh, ev = position_errors(est, block.truth)
            n_r = n_t * n_b
            _append(
                cols,
                selector=np.full(n_r, sel, dtype=object),
                solver=np.full(n_r, method, dtype=object),
                weights=np.full(n_r, weights, dtype=object),
                tracker=np.full(n_r, name, dtype=object),
                trial=trial,
                epoch=epoch,
                t=t,
                error_3d=e3.ravel(),
                error_h=eh.ravel(),
                error_v=ev.ravel(),
                n_used=tb.n_used.ravel(),
                n_los=tb.n_los.ravel(),
                azimuth_gap=tb.azimuth_gap.ravel(),
                crlb_3d=tb.crlb_3d.ravel() if name == "snapshot" else np.full(n_r, np.nan),
                ref_changed=block.ref_changed.ravel(),
                converged=np.asarray(flag).ravel(),
            )
    return {k: np.concatenate(v) for k, v in cols.items()}
