r"""An asynchronous tracker: one scalar update per measurement, at its own time.

A deployed receiver sees a stream: range differences between whatever anchor pairs arrive,
each at its own timestamp, and an altimeter at another rate. The filter predicts its
constant-velocity state :math:`[\mathbf{p}, \mathbf{v}]` (white acceleration of PSD
:math:`q`) to each measurement's time and updates with that measurement alone:

.. math::
    h(\mathbf{x}) = \lVert\mathbf{p} - \mathbf{a}_j\rVert - \lVert\mathbf{p} - \mathbf{a}_i\rVert,
    \qquad H = [(\mathbf{u}_j - \mathbf{u}_i)^T, \mathbf{0}^T]

for a range difference and :math:`h = z`, :math:`H = [\mathbf{e}_z^T, \mathbf{0}^T]` for a
height reading. A scalar update needs no matrix inverse, so a stream of a million rows
takes about a second.

Rows that share an anchor share that anchor's antenna-delay error while the direction
between tag and anchor stays about the same. With ``bias_std > 0`` (:func:`track`) the state
also carries one bias per anchor, a Gauss-Markov process of that std and correlation time
``bias_time``, and a range difference is :math:`h + b_j - b_i`: its rows then no longer
count as independent draws, and the track's std includes what the biases leave unknown.
By default the biases are considered, not estimated (a Schmidt filter, see
``StreamParams.estimate_biases``).

Outliers (multipath, NLOS: metres off in a few percent of rows) are refused by a
normalised-innovation gate, :math:`\nu^2 / S > \chi^2_{1}(P_g)`. A gate alone can lock a
filter out: once the state has drifted (a burst of outliers that got through, a manoeuvre
the model did not foresee), every good row looks like an outlier and the prediction coasts
on. So the gate has a way back: when more than three quarters of the range differences
over the last ``recover_time`` were refused (and at least ``recover_rows`` rows and
``recover_time`` have passed since the last re-initialisation), the state is
re-initialised from the nearest good snapshot fix within ``recover_time``, or, without
one, ``inflate_std`` squared is added to the position variances; and a track that
disagrees with several good snapshot fixes in a row is re-initialised from the last of them.

Offline, a Rauch-Tung-Striebel pass smooths the track; a re-initialisation starts a new
segment (nothing is smoothed across it).

The same filter serves recorded logs (:func:`hexloc.locate.locate`) and any stream built
from simulated measurements.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hexloc._validate import check_fields, limits
from hexloc.flight.cv_model import Epoch, EpochFilter, StepResult
from hexloc.flight.trackers import TRACKERS

__all__ = [
    "EVENT_ALTITUDE",
    "EVENT_OUTPUT",
    "EVENT_TDOA",
    "StreamFilter",
    "StreamParams",
    "StreamTrack",
    "track",
    "warm_up",
]

#: Event kinds of a stream.
EVENT_TDOA, EVENT_ALTITUDE, EVENT_OUTPUT = 0, 1, 2


def _start(params: StreamParams, position: ArrayLike, position_std: float, context: object):
    """The engine's start of this kind (:func:`hexloc.flight.trackers.start_filter`)."""
    return StreamFilter.from_position(position, position_std, params)


@TRACKERS.register("stream", label="stream filter", start=_start)
@dataclass(frozen=True)
class StreamParams:
    """Settings of the asynchronous tracker.

    Attributes
    ----------
    accel_psd : float
        White-acceleration PSD :math:`q` of the cruise model; the velocity wanders by
        :math:`\\sqrt{q}` m/s in one second. Default 1 m²/s³: a vehicle holding its
        velocity against gusts and gentle corrections, about 1 m/s of velocity change
        within a second (:math:`q \\approx \\sigma_a^2 \\tau`); turns and other
        manoeuvres are the manoeuvre model's. [m^2/s^3]
    gate_probability : float
        Probability of the chi-square (one degree of freedom) gate: 0.999 refuses a good
        row once in a thousand and anything beyond 3.3 predicted standard deviations. [-]
    manoeuvre_psd : float
        White-acceleration PSD :math:`q_m` of the manoeuvre model, ``>= 0`` (0: none). The
        innovations choose the model: the cruise PSD while they fit it, this one when they
        do not (in the flight engine, when an epoch's rows together fail the chi-square
        gate, the epoch is predicted again with this PSD; in a stream, while more than
        half of the rows of about ``recover_time``, an exponential average, were refused),
        so a turn widens the covariance instead of locking the filter out. Default 100
        m²/s³: velocity changes of about 10 m/s within a second, a 1 g manoeuvre, the bound
        of what the vehicle can do rather than what it usually does. [m^2/s^3]
    recover_time : float
        When more than three quarters of the range differences over about this time (an
        exponential average) were refused, the filter re-initialises. Default 0.25 s: at
        1-2 m/s the track has drifted by tens of centimetres, several times the rows'
        error, while a burst of outliers from one blocked anchor refuses only that
        anchor's share of the rows. [s]
    recover_rows : int
        ... and at least this many range differences have come since the last
        (re-)initialisation.
    recover_fixes : int
        A track that disagrees with this many good snapshot fixes in a row (beyond the
        chi-square 99.9 % point with three degrees of freedom, the track's and the fix's
        variances summed) is re-initialised from the last one: without an altimeter a
        filter can follow the mirror image of the path, which its rows cannot tell apart.
    velocity_std : float
        Velocity std after an initialisation from a fix (a vehicle in slow flight). [m/s]
    inflate_std : float
        Position std added when no fix is near to re-initialise from. [m]
    reset_after : int
        In the flight engine (epochs of star range differences): this many epochs in a row
        without an accepted row restart a trial from its snapshot fix; 0: never. One
        refused epoch (an outlier) does not. A stream uses the two rules above instead.
    bias_time : float
        A stream with anchor biases (:func:`track`'s ``bias_std``): their correlation
        time. A bias is the antenna delays' dependence on the direction between the tag
        and the anchor, which changes as the vehicle moves and turns: by tens of degrees,
        the scale of the antenna pattern, in about 2 s at 1 m/s a few metres from the
        anchor. [s]
    estimate_biases : bool
        A stream with anchor biases: estimate them as states (``True``), or, by default,
        *consider* them (a Schmidt filter): the filter and the smoother carry their
        covariance with the position's, so that rows sharing a bias count for what they
        are worth and the track's std includes the biases, but never move the bias
        estimates from zero. Estimated, they can follow a position error (a bias ``b_a =
        u_a . dp`` mimics a shift ``dp`` while the geometry stands still) and soak up the
        excess delay of an anchor out of sight; on the recorded flights and their variants
        (anchors dropped, anchor positions perturbed, one anchor's rows delayed by 0.3-2 m,
        the flight replayed faster) considering them gave p90 errors as small or smaller.
    huber_k : float
        A stream's range difference whose innovation lies beyond this many predicted
        stds (but inside the gate) is down-weighted: its measurement variance is scaled
        by ``|z| / k`` (Huber's weight on the row's own part of the innovation variance,
        not on the state's), so it pulls less than at full weight: multipath puts some
        rows a few tenths of a metre off, which a gate at 3.3 stds lets through. Huber's
        constant, 1.345 (95 % efficiency for Gaussian errors, as in the fixes' Huber
        stage), is the usual choice. Default 0, the plain Kalman update: the weight also
        slows the filter's answer to a manoeuvre (a turn's rows are down-weighted before
        they are refused and switch on the manoeuvre model). [-]
    """

    accel_psd: float = field(default=1.0, metadata=limits(gt=0.0, le=1e6, unit="m^2/s^3"))
    gate_probability: float = field(default=0.999, metadata=limits(ge=0.5, lt=1.0))
    manoeuvre_psd: float = field(default=100.0, metadata=limits(ge=0.0, le=1e6, unit="m^2/s^3"))
    recover_time: float = field(default=0.25, metadata=limits(ge=1e-3, le=1e3, unit="s"))
    recover_rows: int = field(default=10, metadata=limits(ge=1, le=1e6, integer=True))
    recover_fixes: int = field(default=3, metadata=limits(ge=1, le=1e6, integer=True))
    velocity_std: float = field(default=1.0, metadata=limits(gt=0.0, le=1e3, unit="m/s"))
    inflate_std: float = field(default=1.0, metadata=limits(gt=0.0, le=1e4, unit="m"))
    reset_after: int = field(default=2, metadata=limits(ge=0, le=1e6, integer=True))
    bias_time: float = field(default=2.0, metadata=limits(gt=0.0, le=1e6, unit="s"))
    estimate_biases: bool = field(default=False, metadata=limits(boolean=True))
    huber_k: float = field(default=0.0, metadata=limits(ge=0.0, le=1e3))

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True)
class StreamTrack:
    """The tracker's output at the output events.

    Attributes
    ----------
    t : ndarray, [N]
        Output times. [s]
    state, std : ndarray, [N, 6]
        Filtered (causal) state and per-component std. [m, m/s]
    smoothed, smoothed_std : ndarray, [N, 6] or None
        The same after the backward pass (offline).
    accepted : ndarray of bool, [E]
        Per input event (time-sorted), whether its update passed the gate.
    nis : ndarray, [E]
        Normalised innovation squared of each measurement.
    resets : int
        Re-initialisations (lock-outs recovered from).
    """

    t: NDArray[np.float64]
    state: NDArray[np.float64]
    std: NDArray[np.float64]
    smoothed: NDArray[np.float64] | None
    smoothed_std: NDArray[np.float64] | None
    accepted: NDArray[np.bool_]
    nis: NDArray[np.float64]
    resets: int


def track(
    anchors: ArrayLike,
    kind: ArrayLike,
    t: ArrayLike,
    i: ArrayLike,
    j: ArrayLike,
    value: ArrayLike,
    std: ArrayLike,
    *,
    x_init: ArrayLike,
    position_std: ArrayLike,
    params: StreamParams = StreamParams(),
    fixes: tuple[ArrayLike, ArrayLike, ArrayLike] | None = None,
    smooth: bool = True,
    bias_std: float = 0.0,
    lost_std: float = np.inf,
) -> StreamTrack:
    """Track through a time-sorted stream of events.

    Parameters
    ----------
    anchors : array_like, [M, 3]
        Anchor positions. [m]
    kind : array_like of int, [E]
        :data:`EVENT_TDOA`, :data:`EVENT_ALTITUDE` or :data:`EVENT_OUTPUT` per event.
    t : array_like, [E]
        Event times, non-decreasing. [s]
    i, j : array_like of int, [E]
        Anchor indices of a range difference (ignored for other kinds).
    value, std : array_like, [E]
        The measurement (range difference or height) and its std; with ``bias_std``, the
        std of a range difference is its white part. [m]
    x_init : array_like, [3] or [6]
        Initial position (and velocity). [m, m/s]
    position_std : array_like, [3]
        Its std. [m]
    params : StreamParams
    fixes : (t [F], position [F, 3], variance [F, 3]), optional
        Good snapshot fixes to re-initialise from; at an output event whose time equals a
        fix's, the track is also checked against that fix.
    smooth : bool
        Also run the backward (Rauch-Tung-Striebel) pass.
    bias_std : float
        Std of each anchor's bias, which its range differences share: ``(i, j)`` carries
        ``b_j - b_i`` on top of its white error. With ``bias_std > 0`` the filter
        carries the biases as states, one per anchor, each a Gauss-Markov process of
        that std and correlation time ``params.bias_time``, considered or estimated
        (``params.estimate_biases``): rows that share a bias then no longer count as
        independent ones, and the track's std includes what the biases leave unknown.
        0: independent rows. [m]
    lost_std : float
        At a good fix, a track whose 1-sigma 3-D position uncertainty exceeds this (and
        the fix's) has lost its lock: it re-initialises from the fix. [m]

    Returns
    -------
    StreamTrack
    """
    from scipy.special import gammainccinv

    from hexloc.flight._stream_jit import smooth_kernel, stream_kernel

    kind = np.ascontiguousarray(kind, dtype=np.int64)
    t = np.ascontiguousarray(t, dtype=float)
    if t.size and np.any(np.diff(t) < 0):
        raise ValueError("stream times must be non-decreasing")
    anchors = np.ascontiguousarray(anchors, dtype=float)
    ii, jj = np.asarray(i, dtype=np.int64), np.asarray(j, dtype=np.int64)
    rows = kind == EVENT_TDOA
    if np.any((ii[rows] < 0) | (ii[rows] >= anchors.shape[0])) or np.any(
        (jj[rows] < 0) | (jj[rows] >= anchors.shape[0])
    ):
        raise ValueError(f"anchor indices i, j must lie in [0, {anchors.shape[0]})")
    if not (np.isfinite(bias_std) and bias_std >= 0):
        raise ValueError(f"bias_std = {bias_std!r} must be finite and >= 0 [m]")
    if not lost_std > 0:
        raise ValueError(f"lost_std = {lost_std!r} must be > 0 (inf: never) [m]")
    n = 6 + (anchors.shape[0] if bias_std > 0 else 0)
    x0 = np.zeros(n)
    xi = np.asarray(x_init, dtype=float)
    x0[: xi.size] = xi
    p0 = np.zeros((n, n))
    p0[:3, :3] = np.diag(np.asarray(position_std, dtype=float) ** 2)
    p0[3:6, 3:6] = np.eye(3) * params.velocity_std**2
    p0[6:, 6:] = np.eye(n - 6) * bias_std**2
    if fixes is None:
        fixes = (np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)))
    f_t, f_p, f_v = (np.ascontiguousarray(a, dtype=float) for a in fixes)
    c = np.ascontiguousarray
    out_fix = np.full(t.size, -1, dtype=np.int64)
    if f_t.size:
        is_out = np.flatnonzero(kind == EVENT_OUTPUT)
        q = np.clip(np.searchsorted(f_t, t[is_out]), 0, f_t.size - 1)
        hit = np.abs(f_t[q] - t[is_out]) <= 1e-9 * np.maximum(1.0, np.abs(t[is_out]))
        out_fix[is_out[hit]] = q[hit]
    bias = (float(params.bias_time), float(bias_std) ** 2)
    consider = 6 if n > 6 and not params.estimate_biases else -1  # the first bias state
    out = stream_kernel(
        kind,
        t,
        c(ii),
        c(jj),
        c(value, dtype=float),
        c(std, dtype=float),
        anchors,
        x0,
        p0,
        float(params.accel_psd),
        float(params.manoeuvre_psd),
        float(2.0 * gammainccinv(0.5, 1.0 - params.gate_probability)),
        float(params.recover_time),
        int(params.recover_rows),
        f_t,
        c(f_p.reshape(-1, 3)),
        c(f_v.reshape(-1, 3)),
        float(params.velocity_std**2),
        float(params.inflate_std**2),
        bool(smooth),
        out_fix,
        float(2.0 * gammainccinv(1.5, 1.0 - 0.999)),
        int(params.recover_fixes),
        *bias,
        float(lost_std) ** 2,
        float(params.huber_k),
        consider,
    )
    xf, pdiag, pf, pdb, psd, accepted, nis, seg, resets = out
    sel = kind == EVENT_OUTPUT
    xs = ps = None
    if smooth:
        xs_all, ps_all = smooth_kernel(t, xf, pf, pdb, psd, seg, *bias, consider)
        xs, ps = xs_all[sel, :6], np.sqrt(np.maximum(ps_all[sel, :6], 0.0))
    return StreamTrack(
        t=t[sel],
        state=xf[sel, :6],
        std=np.sqrt(np.maximum(pdiag[sel], 0.0)),
        smoothed=xs,
        smoothed_std=ps,
        accepted=accepted,
        nis=nis,
        resets=int(resets),
    )


class StreamFilter(EpochFilter):
    """This filter over a batch of simulated flights, one epoch at a time.

    The flight engine (:class:`hexloc.flight.FlightSimulation`) gives each epoch's star
    range differences with per-node errors; :meth:`step` predicts every trial to the epoch
    and processes the rows one at a time, the reference node's error carried as a seventh
    state for the epoch, so the scalar updates are the exact update of the correlated
    vector (see :func:`hexloc.flight._stream_jit.epoch_kernel`), each row gated alone,
    with the manoeuvre model tried when the epoch's rows together do not fit the cruise
    model; then the altimeter. ``params.reset_after`` epochs without an accepted row
    restart a trial from its snapshot fix. It has the interface of
    :class:`hexloc.flight.tracking.TdoaEkf` that the engine uses (``from_position``,
    ``step``, ``position``, ``manoeuvre``). It is the flight engine's default tracker.

    Parameters
    ----------
    x : array_like, [T, 6]
    P : array_like, [T, 6, 6]
    params : StreamParams
    """

    def __init__(self, x: ArrayLike, P: ArrayLike, params: StreamParams) -> None:
        self.x = np.array(x, dtype=float)
        self.P = np.array(P, dtype=float)
        self.params = params
        self.reset_after = int(params.reset_after)
        self.misses = np.zeros(self.x.shape[0], dtype=np.int64)
        #: [T] bool: the last epoch used the manoeuvre model.
        self.manoeuvre = np.zeros(self.x.shape[0], dtype=bool)

    @classmethod
    def from_position(
        cls, position: ArrayLike, position_std: float, params: StreamParams
    ) -> StreamFilter:
        """Start at ``position`` [T, 3] with std ``position_std`` [m], at rest with the
        parameters' velocity std."""
        pos = np.asarray(position, dtype=float)
        t_n = pos.shape[0]
        x = np.zeros((t_n, 6))
        x[:, :3] = pos
        p = np.zeros((t_n, 6, 6))
        p[:, :3, :3] = np.eye(3) * position_std**2
        p[:, 3:, 3:] = np.eye(3) * params.velocity_std**2
        return cls(x, p, params)

    @property
    def position(self) -> NDArray[np.float64]:
        """[T, 3] [m]"""
        return self.x[:, :3].copy()

    def step_epoch(self, epoch: Epoch) -> StepResult:
        """One epoch (:meth:`EpochFilter.step <hexloc.flight.cv_model.EpochFilter.step>`);
        the NIS returned is the mean over the epoch's rows."""
        from scipy.special import gammainccinv

        from hexloc.flight._stream_jit import epoch_kernel
        from hexloc.flight.cv_model import gate_threshold

        dt, range_diff, range_std, mask, altitude, altitude_std, fix, fix_std = (
            epoch.dt, epoch.range_diff, epoch.range_std, epoch.mask, epoch.altitude,
            epoch.altitude_std, epoch.fix, epoch.fix_std,
        )  # fmt: skip
        a = np.ascontiguousarray(epoch.anchors, dtype=float)
        t_n, n_n = a.shape[:2]
        c = np.ascontiguousarray
        m = np.ones((t_n, n_n), dtype=bool) if mask is None else c(mask, dtype=bool)
        accepted, nis, reset, self.manoeuvre = epoch_kernel(
            self.x,
            self.P,
            c(np.broadcast_to(np.asarray(dt, dtype=float), (t_n,))),
            a,
            c(range_diff, dtype=float),
            c(np.broadcast_to(np.asarray(range_std, dtype=float), (t_n, n_n))),
            m,
            c(np.broadcast_to(np.asarray(altitude, dtype=float), (t_n,))),
            c(np.broadcast_to(np.asarray(altitude_std, dtype=float), (t_n,))),
            c(np.asarray(fix, dtype=float).reshape(t_n, 3)),
            float(fix_std),
            float(self.params.velocity_std),
            float(self.params.accel_psd),
            float(self.params.manoeuvre_psd),
            float(2.0 * gammainccinv(0.5, 1.0 - self.params.gate_probability)),
            gate_threshold(self.params.gate_probability, max(n_n - 1, 0)),
            self.reset_after,
            self.misses,
        )
        return accepted, nis, reset


def warm_up() -> None:
    """Compile (or load from numba's cache) the epoch kernel of :class:`StreamFilter` in
    this process, before a run forks its workers."""
    f = StreamFilter.from_position(np.array([[10.0, 10.0, 20.0]]), 5.0, StreamParams())
    a = np.array([[[0.0, 0, 0], [60, 0, 2], [30, 52, 1], [-30, 52, 3], [0, -60, 1]]])
    f.step(0.1, a, np.array([[1.0, 2.0, 3.0, 4.0]]), np.ones((1, 5)), None,
           np.array([20.0]), 1.0, np.array([[10.0, 10.0, 20.0]]), 5.0)  # fmt: skip
