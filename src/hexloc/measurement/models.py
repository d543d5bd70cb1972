r"""Measurement parameters, the model base class and registry, and the two bound models.

A measurement model turns a link's energy-to-noise ratio (and, for some models, its
multipath) into a ranging error. Every model shares one piece of machinery: the time-of-
arrival Cramer-Rao bound written as a distance variance,

.. math:: \sigma_d^2 = \frac{c^2}{8 \pi^2 \beta_{rms}^2 \gamma \, \mathrm{SINR}},

with :math:`c` the speed of light, :math:`\beta_{rms}` the RMS bandwidth of the reference
signal, :math:`\gamma` the whitening gain and SINR the model's effective signal-to-
interference-plus-noise ratio. A model only has to say what its SINR is
(:meth:`MeasurementModel.effective_sinr`, the one abstract method); it may also override
the RMS bandwidth, the prediction from an estimated SNR, and how errors are drawn.

The paper prints the Fisher information as :math:`J_T = 2 c^{-1} 4\pi^2\,\mathrm{SINR}\,
\gamma\beta^2\sin^2\phi` (Eq. ``eq:toacrb`` in [1]_). A *distance* variance needs
:math:`c^{-2}` there (the delay bound is :math:`1/(8\pi^2\beta^2\,\mathrm{SINR})` [s^2] and
a distance is :math:`c` times a delay); this module uses :math:`c^{-2}`. The nuisance term
:math:`\sin^2\phi` is taken as 1 (the paper calls its variation negligible).

References
----------
.. [1] Z. Fang, B. Han, W. Chen, H. D. Schotten, "Lightweight Node Selection in Hexagonal
       Grid Topology for TDoA-Based UAV Localization", Eq. (eq:toacrb) and the text after it.
.. [2] S. M. Kay, *Fundamentals of Statistical Signal Processing: Estimation Theory*,
       Prentice Hall, 1993, Sec. 3.11 (range estimation).
.. [3] K. Witrisal, E. Leitinger, S. Hinteregger, P. Meissner, "Bandwidth scaling and
       diversity gain for ranging and positioning in dense multipath channels", IEEE
       Wireless Commun. Lett., vol. 5, no. 4, pp. 396-399, 2016.
.. [4] E. Leitinger, P. Meissner, C. Rudisser, G. Dumphart, K. Witrisal, "Evaluation of
       position-related information in multipath components for indoor positioning",
       IEEE J. Sel. Areas Commun., vol. 33, no. 11, pp. 2313-2328, 2015.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hexloc._registry import Registry, keyword_options, subclass_hooks
from hexloc._validate import check_fields, limits
from hexloc.constants import SPEED_OF_LIGHT

DETECTORS = ("peak", "first_path")
PULSES = ("sinc", "rrc")

#: Mean of the paper's Rician K range U(0.1, 3.0): the K a UAV assumes when it predicts
#: a ``crb_dense`` std without knowing the link's own K. [-]
EXPECTED_RICIAN_K = 1.55


def register(name: str, **presentation: Any):
    """Class decorator that registers a :class:`MeasurementModel` under ``name``.

    A model provides three things, each with a default in :class:`MeasurementModel`:
    its own per-link ranging std (:meth:`~MeasurementModel.range_error_std`, by default the
    TOA bound at :meth:`~MeasurementModel.effective_sinr`), the std the UAV predicts from
    its estimated E/N0 (:meth:`~MeasurementModel.predicted_range_std`) and the draw of the
    ranging errors (:meth:`~MeasurementModel.range_errors`). A config names the model in
    ``measurement.model``.

    Parameters
    ----------
    name : str
        Registry name, the value of :attr:`MeasurementParams.model` that selects it.
    **presentation
        ``label``, ``marker``, ``colour``, ``size`` in figures
        (:class:`hexloc._registry.Presentation`).

    Returns
    -------
    callable
        The decorator; it sets ``cls.name`` and returns the class unchanged.

    Raises
    ------
    ValueError
        If another class holds the name.
    """
    return MODELS.register(name, **presentation)


def register_functions(
    name: str,
    *,
    range_error_std: Callable[..., ArrayLike],
    predicted_range_std: Callable[..., ArrayLike] | None = None,
    range_errors: Callable[..., ArrayLike] | None = None,
) -> type[MeasurementModel]:
    """Register a measurement model given as plain functions instead of a class.

    Parameters
    ----------
    name : str
        Registry name (the config's ``measurement.model``).
    range_error_std : callable
        ``f(params, ebno, *, bandwidth, rician_k, max_excess_delay) -> std [m]``: the
        model's own per-link ranging std (sync excluded).
    predicted_range_std : callable, optional
        ``f(params, ebno_est, *, bandwidth, max_excess_delay, expected_k) -> std [m]``:
        what the UAV predicts from its E/N0 estimate; default ``range_error_std`` with
        every link's K set to ``expected_k``.
    range_errors : callable, optional
        ``f(params, rng, true_range, ebno, *, bandwidth, signal_duration, rician_k,
        tap_delays, tap_gains, max_excess_delay) -> errors [m]``, drawing with the trial
        axis first; default zero-mean Gaussian with ``range_error_std``.

    Returns
    -------
    type
        The :class:`MeasurementModel` subclass registered.
    """

    def own_std(self, ebno, *, bandwidth, rician_k, max_excess_delay):
        return range_error_std(
            self.params,
            ebno,
            bandwidth=bandwidth,
            rician_k=rician_k,
            max_excess_delay=max_excess_delay,
        )

    body: dict[str, Any] = {"range_error_std": own_std, "__doc__": range_error_std.__doc__}
    if predicted_range_std is not None:

        def predicted(self, ebno_est, *, bandwidth, max_excess_delay, expected_k):
            return predicted_range_std(
                self.params,
                ebno_est,
                bandwidth=bandwidth,
                max_excess_delay=max_excess_delay,
                expected_k=expected_k,
            )

        body["predicted_range_std"] = predicted
    if range_errors is not None:

        def errors(self, rng, true_range, ebno, **kw):
            return range_errors(self.params, rng, true_range, ebno, **kw)

        body["range_errors"] = errors
    cls = type(f"FunctionModel[{name}]", (MeasurementModel,), body)
    cls.__module__ = getattr(range_error_std, "__module__", __name__)
    cls.__qualname__ = f"FunctionModel[{name}]"
    return register(name)(cls)


def _field_error(field: str, requirement: str, value: object) -> ValueError:
    return ValueError(f"MeasurementParams.{field} must be {requirement}, got {value!r}")


def _is_real(value: object) -> bool:
    return isinstance(value, int | float | np.integer | np.floating) and not isinstance(value, bool)


@lru_cache(maxsize=256)
def _init_signature(cls: type) -> inspect.Signature:
    """Signature of a class's ``__init__`` (built once per class: ``inspect.signature`` is
    slow)."""
    return inspect.signature(cls.__init__)


@dataclass(frozen=True)
class MeasurementParams:
    """Settings of the TDoA measurement stage.

    Every number must be finite and within the range given below; the limits are declared
    in the fields' metadata (:func:`hexloc._validate.field_limits` returns them) and
    enforced on construction.

    Parameters
    ----------
    model : str
        Registry name of the measurement model: ``"crb"`` (the paper's bound, default),
        ``"crb_dense"`` (the bound with dense-multipath interference) or ``"waveform"``
        (a simulated correlation receiver). See :data:`MODELS`.
    interference_factor : float
        :math:`R_f`, the paper's constant interference-to-noise factor,
        SINR = R_f E/N0 (named R in the paper, not the grid spacing), within (0, 1e6].
        Used by ``crb`` only: ``crb_dense`` and ``waveform`` model the multipath
        interference explicitly, so applying R_f there would count it twice. [-]
    whitening_gain : float
        :math:`\\gamma`, the whitening gain of the receiver, within (0, 1e6]; it scales the
        Fisher information of every model (for ``waveform`` the noise power is divided by
        it). [-]
    sync_std : float
        Per-node clock synchronisation error std :math:`\\sigma_t`, within [0, 1e-3]; each
        node's pseudo-range gets :math:`c\\,b_n`, :math:`b_n \\sim N(0, \\sigma_t^2)`. The
        paper's table prints 1 us, which is 300 m of range and would make every TDoA fix
        useless; the default here is 1 ns (0.3 m), a synchronisation a TDoA network can
        reach.
        Above 1 ms (300 km of range) no fix is possible, so larger values are refused. [s]
    oversampling : int
        ``waveform``: sampling rate of the correlator output in multiples of the
        bandwidth, an integer within [2, 64]. [-]
    detector : {"peak", "first_path"}
        ``waveform``: ``"peak"`` takes the maximum of the correlation magnitude;
        ``"first_path"`` the earliest sample within the multipath search span before the
        peak whose power is above ``first_path_threshold_db`` relative to the peak, then
        the local maximum it belongs to. Both are refined to sub-sample precision
        (parabolic interpolation followed by Newton steps on the band-limited
        correlation function).
    first_path_threshold_db : float
        ``waveform``, ``"first_path"``: threshold relative to the peak power, within
        [-100, 0). The default -10 dB sits above the -13.3 dB first sidelobe of the sinc
        pulse. [dB]
    first_path_noise_margin_db : float
        ``waveform``, ``"first_path"``: a sample must also exceed the correlator's noise
        power (known to the receiver) by this margin, within [-100, 100], so that deep
        fades do not turn noise into early detections; 10 dB gives a false-alarm
        probability of exp(-10) per sample. [dB]
    pulse : {"sinc", "rrc"}
        ``waveform``: energy spectral density of the reference signal. ``"sinc"`` is flat
        over the band (RMS bandwidth beta/sqrt(12), the ``crb`` assumption); ``"rrc"`` a
        root-raised-cosine pulse whose raised-cosine spectrum occupies exactly the band
        (symbol rate beta / (1 + rolloff)).
    rolloff : float
        ``waveform``, ``"rrc"``: roll-off factor in (0, 1]. [-]
    options : mapping of str to value
        Keyword parameters of the model's class beyond these fields (a user's model's
        own settings), checked against its ``__init__``; the built-in models take none.
    prior_halfwidth : float
        ``waveform``: half-width of the receiver's coarse timing prior, within [0, 1e-3].
        The receiver knows the arrival time only to within +- this value (the prior is
        the true delay plus a uniform offset) and places its search window around the
        prior, so the FFT length does not depend on the node distance. [s]
    nlos_bias_mean : float
        Mean :math:`\\mu_b` of the exponential excess range added to NLOS links by
        :func:`hexloc.measurement.measure_ranges`, within [0, 1e4]; 0 (default) is the
        paper's model. [m]

    Raises
    ------
    ValueError
        One line ``MeasurementParams.<field> = <value> ...`` naming the violated limit.
    """

    model: str = "crb"
    interference_factor: float = field(default=1.0, metadata=limits(gt=0.0, le=1e6))
    whitening_gain: float = field(default=1.0, metadata=limits(gt=0.0, le=1e6))
    sync_std: float = field(default=1e-9, metadata=limits(ge=0.0, le=1e-3, unit="s"))
    oversampling: int = field(default=4, metadata=limits(ge=2, le=64, integer=True))
    detector: str = field(default="peak", metadata=limits(choices=DETECTORS))
    first_path_threshold_db: float = field(
        default=-10.0, metadata=limits(ge=-100.0, lt=0.0, unit="dB")
    )
    first_path_noise_margin_db: float = field(
        default=10.0, metadata=limits(ge=-100.0, le=100.0, unit="dB")
    )
    pulse: str = field(default="sinc", metadata=limits(choices=PULSES))
    rolloff: float = field(default=0.25, metadata=limits(gt=0.0, le=1.0))
    prior_halfwidth: float = field(default=1e-6, metadata=limits(ge=0.0, le=1e-3, unit="s"))
    nlos_bias_mean: float = field(default=0.0, metadata=limits(ge=0.0, le=1e4, unit="m"))
    options: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.model, str) or self.model not in MODELS:
            raise _field_error("model", f"one of {sorted(MODELS)}", self.model)
        check_fields(self)
        if not isinstance(self.options, Mapping) or not all(
            isinstance(k, str) for k in self.options
        ):
            raise _field_error("options", "a table of keyword parameters", self.options)
        object.__setattr__(self, "options", dict(self.options))
        MODELS[self.model].check_options(self.options)


def _check_positive(name: str, value: float) -> float:
    if not _is_real(value) or not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


def _check_non_negative(name: str, value: float) -> float:
    if not _is_real(value) or not (math.isfinite(value) and value >= 0):
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    return float(value)


def _as_ebno(ebno: ArrayLike, name: str = "ebno") -> NDArray[np.float64]:
    arr = np.asarray(ebno, dtype=float)
    if np.any(np.isnan(arr)) or np.any(arr < 0):
        raise ValueError(f"{name} must be a linear ratio >= 0 (not dB), got negative or NaN")
    return arr


def crb_range_std(
    sinr: ArrayLike, *, rms_bandwidth: float, whitening_gain: float = 1.0
) -> NDArray[np.float64]:
    r"""Distance std of the TOA Cramer-Rao bound.

    .. math:: \sigma_d = \frac{c}{2\pi\beta_{rms}\sqrt{2\gamma\,\mathrm{SINR}}}

    This is Eq. (eq:toacrb) of [1]_ with the :math:`c^{-2}` a distance variance needs
    (the paper prints :math:`c^{-1}`) and :math:`\sin^2\phi = 1`; for complex baseband
    with a symmetric spectrum it is the bound of Kay [2]_ for an unknown delay.

    Parameters
    ----------
    sinr : array_like, [...]
        Effective linear SINR (energy over noise-plus-interference density). [-]
    rms_bandwidth : float
        RMS bandwidth of the reference signal, :math:`\beta_{rms}`. [Hz]
    whitening_gain : float
        :math:`\gamma`. [-]

    Returns
    -------
    ndarray, [...]
        Ranging std; ``inf`` where ``sinr`` is 0. [m]
    """
    sinr = np.asarray(sinr, dtype=float)
    with np.errstate(divide="ignore"):
        var = SPEED_OF_LIGHT**2 / (8.0 * np.pi**2 * rms_bandwidth**2 * whitening_gain * sinr)
    return np.sqrt(var)


class MeasurementModel:
    """Base of the measurement models: the shared TOA-bound machinery.

    A subclass implements :meth:`effective_sinr` (a TOA-bound model) or
    :meth:`range_error_std` (any other); everything else has a default that follows.
    Instances are cheap; :func:`get_model` builds one from :class:`MeasurementParams`.

    Parameters
    ----------
    params : MeasurementParams
        The measurement settings.
    """

    name: ClassVar[str] = ""

    def __init__(self, params: MeasurementParams) -> None:
        self.params = params

    @classmethod
    def check_options(cls, options: Mapping[str, Any]) -> None:
        """Refuse :attr:`MeasurementParams.options` this class's ``__init__`` does not take.

        A model with settings of its own takes them as keyword parameters after
        ``params`` (``def __init__(self, params, *, floor: float = 0.5)``).
        """
        sig = _init_signature(cls)
        try:
            sig.bind(None, None, **options)
        except TypeError as err:
            raise _field_error(
                "options", f"keyword parameters of {cls.__name__}{sig} ({err})", dict(options)
            ) from None

    def effective_sinr(
        self,
        ebno: NDArray[np.float64],
        *,
        bandwidth: float,
        rician_k: NDArray[np.float64] | None,
        max_excess_delay: float,
    ) -> NDArray[np.float64]:
        """Effective linear SINR entering the bound, broadcast over ``ebno``. [-]

        A model based on the TOA bound overrides this; one that is not overrides
        :meth:`range_error_std` (and, if its prediction differs, :meth:`predicted_range_std`)
        instead.
        """
        raise NotImplementedError(
            f"measurement model {self.name!r} defines neither effective_sinr nor range_error_std"
        )

    def rms_bandwidth(self, bandwidth: float) -> float:
        """RMS bandwidth of the reference signal; flat spectrum: ``bandwidth / sqrt(12)``. [Hz]"""
        return bandwidth / math.sqrt(12.0)

    def range_error_std(
        self,
        ebno: NDArray[np.float64],
        *,
        bandwidth: float,
        rician_k: NDArray[np.float64] | None,
        max_excess_delay: float,
    ) -> NDArray[np.float64]:
        """The model's own ranging std, sync error excluded. [m]"""
        sinr = self.effective_sinr(
            ebno, bandwidth=bandwidth, rician_k=rician_k, max_excess_delay=max_excess_delay
        )
        return crb_range_std(
            sinr,
            rms_bandwidth=self.rms_bandwidth(bandwidth),
            whitening_gain=self.params.whitening_gain,
        )

    def predicted_range_std(
        self,
        ebno_est: NDArray[np.float64],
        *,
        bandwidth: float,
        max_excess_delay: float,
        expected_k: float,
    ) -> NDArray[np.float64]:
        """The std the UAV predicts from its E/N0 estimate, with K set to ``expected_k``. [m]"""
        k = np.full(np.shape(ebno_est), expected_k)
        return self.range_error_std(
            ebno_est, bandwidth=bandwidth, rician_k=k, max_excess_delay=max_excess_delay
        )

    def range_errors(
        self,
        rng: np.random.Generator,
        true_range: NDArray[np.float64],
        ebno: NDArray[np.float64],
        *,
        bandwidth: float,
        signal_duration: float,
        rician_k: NDArray[np.float64] | None,
        tap_delays: NDArray[np.float64] | None,
        tap_gains: NDArray[np.complex128] | None,
        max_excess_delay: float,
    ) -> NDArray[np.float64]:
        """Ranging errors, sync excluded: zero-mean Gaussian with the model's std. [m]"""
        std = self.range_error_std(
            ebno, bandwidth=bandwidth, rician_k=rician_k, max_excess_delay=max_excess_delay
        )
        return std * rng.standard_normal(true_range.shape)


#: Registered measurement models, name -> class; options schema: the keyword parameters
#: of the class after ``params`` (:attr:`MeasurementParams.options`).
MODELS: Registry[type[MeasurementModel]] = Registry(
    "measurement model",
    options=keyword_options,
    **subclass_hooks(MeasurementModel),
    unknown="{kind} {name!r} is not one of {names}",
    taken="{kind} {name!r} is already registered",
)

#: Sorted names of the registered measurement models: ``available() -> list[str]``.
available = MODELS.available

#: The model class registered as ``name``: ``get(name)``; an unknown name raises
#: ``ValueError`` listing the registered ones.
get = MODELS.lookup


@register("crb")
class CrbModel(MeasurementModel):
    r"""The paper's model: the TOA bound with :math:`\mathrm{SINR} = R_f\,E/N_0`.

    .. math:: \sigma_d^2 = \frac{c^2}{8\pi^2\beta_{rms}^2\gamma R_f\,E/N_0},
              \qquad \beta_{rms} = \beta/\sqrt{12}

    So :math:`\sigma_d^2 \propto 1/\mathrm{SNR} \propto d^{\eta}`, the premise of the
    paper's objective. Multipath does not enter (``rician_k`` is ignored).
    """

    def effective_sinr(self, ebno, *, bandwidth, rician_k, max_excess_delay):
        return self.params.interference_factor * ebno


def dense_multipath_sinr(
    ebno: ArrayLike, rician_k: ArrayLike, *, bandwidth: float, max_excess_delay: float
) -> NDArray[np.float64]:
    r"""SINR of the first path under dense multipath.

    .. math:: \mathrm{SINR} = \frac{K/(K+1)}{(E/N_0)^{-1}
              + \frac{1}{K+1}\min\left(1, T_p/\tau_{max}\right)}, \qquad T_p = 1/\beta

    The line-of-sight path carries :math:`K/(K+1)` of the energy; the diffuse part,
    :math:`1/(K+1)` spread uniformly over :math:`\tau_{max}`, interferes with the share
    that falls into one pulse width (Eq. 5-7 of [3]_, Sec. III of [4]_). As
    :math:`E/N_0 \to \infty` the SINR saturates at :math:`K/\min(1, T_p/\tau_{max})`,
    a floor that does not depend on distance; as :math:`K \to \infty` it tends to
    :math:`E/N_0`.

    Parameters
    ----------
    ebno : array_like, [...]
        Linear E/N0. [-]
    rician_k : array_like, [...]
        Linear Rician K factor; broadcasts against ``ebno``. [-]
    bandwidth : float
        Signal bandwidth :math:`\beta`. [Hz]
    max_excess_delay : float
        :math:`\tau_{max}`; 0 puts all diffuse energy into the first pulse. [s]

    Returns
    -------
    ndarray, [...]
        Linear SINR. [-]
    """
    ebno = np.asarray(ebno, dtype=float)
    k = np.asarray(rician_k, dtype=float)
    pulse_width = 1.0 / bandwidth
    overlap = 1.0 if max_excess_delay <= pulse_width else pulse_width / max_excess_delay
    with np.errstate(divide="ignore"):
        inv_ebno = 1.0 / ebno
    return (k / (k + 1.0)) / (inv_ebno + overlap / (k + 1.0))


@register("crb_dense")
class CrbDenseModel(MeasurementModel):
    r"""The TOA bound with dense-multipath interference (Witrisal et al. 2016).

    .. math:: \sigma_d^2 = \frac{c^2}{8\pi^2\beta_{rms}^2\gamma\,\mathrm{SINR}_{dense}}

    with :math:`\mathrm{SINR}_{dense}` from :func:`dense_multipath_sinr`. The whitening
    gain :math:`\gamma` applies; the paper's constant :math:`R_f` does not, because the
    interference is modelled explicitly here. Needs the link's ``rician_k``; its
    prediction uses :data:`EXPECTED_RICIAN_K` unless told otherwise.
    """

    def effective_sinr(self, ebno, *, bandwidth, rician_k, max_excess_delay):
        if rician_k is None:
            raise ValueError("rician_k is required for measurement model 'crb_dense'")
        return dense_multipath_sinr(
            ebno, rician_k, bandwidth=bandwidth, max_excess_delay=max_excess_delay
        )


def get_model(params: MeasurementParams) -> MeasurementModel:
    """Instantiate the registered model that ``params.model`` names.

    Parameters
    ----------
    params : MeasurementParams
        Measurement settings.

    Returns
    -------
    MeasurementModel
        An instance of the registered class.
    """
    if not isinstance(params, MeasurementParams):
        raise TypeError(f"params must be MeasurementParams, got {type(params).__name__}")
    return get(params.model)(params, **params.options)
