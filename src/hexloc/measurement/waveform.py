r"""The ``waveform`` measurement model: a simulated correlation receiver.

Signal model
------------
The reference signal has bandwidth :math:`\beta` and an energy spectral density (ESD)
:math:`|S(f)|^2` chosen by :attr:`MeasurementParams.pulse`: flat over
:math:`|f| \le \beta/2` (``"sinc"``, a sinc pulse) or a raised-cosine spectrum that
occupies exactly the band (``"rrc"``, a root-raised-cosine pulse at symbol rate
:math:`\beta/(1+\alpha)`). The link's P-tap channel acts on it in the frequency domain,

.. math:: Y(f) = \sqrt{\gamma\,E/N_0}\;S(f) \sum_{p} g_p e^{-j 2\pi f (\tau + \tau_p - t_0)}
          + W(f), \qquad \sum_f |S(f)|^2 = 1,\; W(f) \sim \mathcal{CN}(0, 1),

with :math:`\tau` the geometric delay ``true_range / c``, :math:`\tau_p` the taps' excess
delays (fractional delays are exact phase ramps), :math:`g_p` their complex gains and
:math:`t_0` the start of the receiver's window. The received energy over the noise
density is therefore :math:`\gamma\,(E/N_0)\sum_p |g_p|^2`: E/N0 is the link's mean,
the taps add the fading. The receiver correlates with the known reference,
:math:`r(t) = \int Y(f) S^*(f) e^{j2\pi f t} df`, by an inverse FFT on a grid oversampled
by :attr:`~MeasurementParams.oversampling`, picks a sample (``"peak"`` or
``"first_path"``) and refines it to sub-sample precision with parabolic interpolation and
Newton steps on :math:`|r(t)|^2`, evaluated exactly from the band-limited spectrum.

Why the signal duration does not appear: the matched-filter output in white noise depends
on the reference only through its ESD (signal part :math:`\propto |S|^2 H`, noise
covariance :math:`\propto |S|^2`). A single sinc pulse of energy E (the default
:math:`T_s = 1/\beta`) and a long pseudo-random band-limited sequence of duration
:math:`T_s` with the same flat ESD and energy give statistically identical estimates; the
duration enters only through :math:`E/N_0 = \mathrm{SNR}\,\beta\,T_s`, which the link stage
has already applied. The simulation uses a cyclic (periodic) observation model on the
window, as a cyclic-prefix OFDM positioning reference signal would; the sinc pulse's
periodic sidelobes are symmetric, so the single-path estimate stays unbiased.

Search window
-------------
The receiver knows the arrival time only coarsely: its prior is the true delay plus an
offset uniform in :math:`\pm u` (``prior_halfwidth``, default 1 us = 300 m). The window
starts ``u + 8/beta`` before the prior and is long enough to hold the prior's whole
uncertainty, the largest excess delay and 8 pulse widths of guard on both sides, so its
length, and the FFT, do not depend on the node distance. The true delay is used for
nothing else. At low E/N0 the correlation peak can be a noise peak anywhere in the window:
the threshold effect (errors up to about ``2 u``) appears by itself.

References
----------
.. [1] S. M. Kay, *Fundamentals of Statistical Signal Processing: Estimation Theory*,
       Prentice Hall, 1993, Sec. 3.11 and 7.10.
.. [2] A. Venus, E. Leitinger, S. Tertinek, K. Witrisal, "Reliability and threshold-
       region performance of ToA estimators in dense multipath channels", IEEE ICC
       Workshops, 2020.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from hexloc.constants import SPEED_OF_LIGHT
from hexloc.measurement.models import MeasurementModel, MeasurementParams, register

__all__ = ["WaveformModel", "pulse_esd", "pulse_rms_bandwidth"]

_GUARD_PULSES = 8  # guard on each side of the search window [pulse widths 1/beta]
_NEWTON_STEPS = 3  # Newton refinements after the parabolic interpolation
_BLOCK_ELEMENTS = 1 << 20  # complex samples per processing block (16 MiB)


def pulse_esd(
    f: NDArray[np.float64], bandwidth: float, pulse: str = "sinc", rolloff: float = 0.25
) -> NDArray[np.float64]:
    r"""Energy spectral density of the reference pulse, peak-normalised.

    ``"sinc"``: 1 inside :math:`|f| < \beta/2`, 1/2 on the edge, 0 outside.
    ``"rrc"``: the raised-cosine spectrum with symbol rate :math:`R = \beta/(1+\alpha)`,

    .. math:: |S(f)|^2 = \tfrac12\left[1 + \cos\left(\frac{\pi}{\alpha R}
              \left(|f| - \frac{(1-\alpha)R}{2}\right)\right)\right]
              \quad\text{for } \frac{(1-\alpha)R}{2} < |f| \le \frac{\beta}{2}.

    Parameters
    ----------
    f : ndarray, [F]
        Frequencies relative to the carrier. [Hz]
    bandwidth : float
        Occupied bandwidth :math:`\beta`. [Hz]
    pulse : {"sinc", "rrc"}
        Pulse shape.
    rolloff : float
        Roll-off :math:`\alpha` of ``"rrc"``. [-]

    Returns
    -------
    ndarray, [F]
        ESD in [0, 1]. [-]
    """
    a = np.abs(np.asarray(f, dtype=float))
    half = bandwidth / 2.0
    if pulse == "sinc":
        edge = np.isclose(a, half, rtol=1e-9, atol=0.0)
        return np.where(edge, 0.5, np.where(a < half, 1.0, 0.0))
    if pulse == "rrc":
        rate = bandwidth / (1.0 + rolloff)
        f1 = (1.0 - rolloff) * rate / 2.0
        taper = 0.5 * (1.0 + np.cos(np.pi / (rolloff * rate) * (a - f1)))
        return np.where(a <= f1, 1.0, np.where(a <= half, taper, 0.0))
    raise ValueError(f"pulse must be 'sinc' or 'rrc', got {pulse!r}")


def pulse_rms_bandwidth(bandwidth: float, pulse: str = "sinc", rolloff: float = 0.25) -> float:
    r"""RMS bandwidth of the pulse's ESD.

    .. math:: \beta_{rms}^2 = \frac{\int f^2 |S(f)|^2 df}{\int |S(f)|^2 df}

    ``"sinc"``: exactly :math:`\beta/\sqrt{12}`; ``"rrc"``: by quadrature (trapezoid on
    20001 points; relative error below 1e-6).

    Parameters
    ----------
    bandwidth : float
        Occupied bandwidth. [Hz]
    pulse : {"sinc", "rrc"}
        Pulse shape.
    rolloff : float
        Roll-off of ``"rrc"``. [-]

    Returns
    -------
    float
        RMS bandwidth. [Hz]
    """
    if pulse == "sinc":
        return bandwidth / math.sqrt(12.0)
    f = np.linspace(-bandwidth / 2.0, bandwidth / 2.0, 20001)
    esd = pulse_esd(f, bandwidth, pulse, rolloff)
    return float(np.sqrt(np.trapezoid(f**2 * esd, f) / np.trapezoid(esd, f)))


@register("waveform")
class WaveformModel(MeasurementModel):
    r"""Correlation receiver on a simulated band-limited reference signal.

    Its nominal std (:meth:`range_error_std`, the ``true`` weights) is the CRB of the
    waveform actually used, :math:`c^2/(8\pi^2\beta_{rms}^2\gamma E/N_0)` with
    :math:`\beta_{rms}` from :func:`pulse_rms_bandwidth`; multipath is not in it (the
    receiver's multipath bias is what the simulation shows). The constant interference
    factor :math:`R_f` is not applied (the multipath is simulated); the whitening gain
    :math:`\gamma` divides the noise power. See the module docstring for the signal model.
    """

    def effective_sinr(self, ebno, *, bandwidth, rician_k, max_excess_delay):
        return np.asarray(ebno, dtype=float)

    def rms_bandwidth(self, bandwidth: float) -> float:
        return pulse_rms_bandwidth(bandwidth, self.params.pulse, self.params.rolloff)

    def range_errors(
        self,
        rng,
        true_range,
        ebno,
        *,
        bandwidth,
        signal_duration,
        rician_k,
        tap_delays,
        tap_gains,
        max_excess_delay,
    ):
        shape = true_range.shape
        n_links = true_range.size
        if tap_delays is None:
            delays = np.zeros((n_links, 1))
            gains = np.ones((n_links, 1), dtype=complex)
        else:
            delays = tap_delays.reshape(n_links, -1)
            gains = tap_gains.reshape(n_links, -1)
        ebno_flat = np.broadcast_to(ebno, shape).reshape(n_links)
        if n_links == 0:
            return np.zeros(shape)

        p = self.params
        u = p.prior_halfwidth
        guard = _GUARD_PULSES / bandwidth
        spread = max(max_excess_delay, float(delays.max(initial=0.0)))
        # Grid: bins k = -K..K at spacing beta / (2K), so the band edges fall on bins;
        # window length W = 2K / beta, sampling rate oversampling * beta, L = 2 K os.
        half_bins = max(math.ceil(bandwidth * (2 * u + 2 * guard + spread) / 2.0), 4)
        n_fft = 2 * half_bins * p.oversampling
        fs = p.oversampling * bandwidth
        k = np.arange(-half_bins, half_bins + 1)
        esd = pulse_esd(k * bandwidth / (2 * half_bins), bandwidth, p.pulse, p.rolloff)
        in_band = esd > 0
        k = k[in_band]  # contiguous, -k_max..k_max
        k_max = int(k[-1])
        s = np.sqrt(esd[in_band] / esd[in_band].sum())
        omega_1 = 2.0 * np.pi / n_fft  # phase of bin 1 per sample of delay [rad / sample]

        # Coarse prior and window: d = tau - t0 in [guard, guard + 2u].
        offset = rng.uniform(-u, u, size=n_links) if u > 0 else np.zeros(n_links)
        d_samples = (u + guard - offset) * fs
        tap_samples = delays * fs
        amp = np.sqrt(p.whitening_gain * ebno_flat)

        back = math.ceil((spread + 2.0 / bandwidth) * fs)
        block = max(1, _BLOCK_ELEMENTS // n_fft)
        # All noise is drawn at once, links (trial-major) first, so that a block-wise
        # generator (hexloc.experiment.rng) gives every trial the same numbers whatever
        # the batch it is simulated in.
        noise_all = rng.standard_normal((n_links, k.size, 2))
        t_hat = np.empty(n_links)
        for start in range(0, n_links, block):
            sl = slice(start, min(start + block, n_links))
            # H_k = sum_p g_p exp(-j omega_k (d + tau_p)), taps on the second-to-last axis
            phase = -omega_1 * (d_samples[sl, None] + tap_samples[sl])
            chan = np.einsum("np,npk->nk", gains[sl], _phasors(phase, k_max))
            noise = noise_all[sl] @ np.array([1.0, 1.0j])
            y = amp[sl, None] * s * chan + noise * math.sqrt(0.5)
            z = y * s  # matched filter: Y S*, S real and >= 0
            t_hat[sl] = _detect(z, k, n_fft, back, p)
        err_samples = t_hat - d_samples
        return (SPEED_OF_LIGHT / fs * err_samples).reshape(shape)


def _phasors(phase: NDArray[np.float64], k_max: int) -> NDArray[np.complex128]:
    """``exp(1j * k * phase)`` for k = -k_max..k_max on a new last axis, by recurrence.

    One complex exponential per element of ``phase`` and a cumulative product instead of
    2 k_max + 1 exponentials; the rounding error grows like k_max * eps (about 1e-14).
    """
    base = np.exp(1j * phase)
    pos = np.cumprod(np.broadcast_to(base[..., None], (*base.shape, k_max)), axis=-1)
    ones = np.ones((*base.shape, 1), dtype=complex)
    return np.concatenate([np.conj(pos[..., ::-1]), ones, pos], axis=-1)


def _detect(
    z: NDArray[np.complex128],
    k: NDArray[np.int64],
    n_fft: int,
    back: int,
    params: MeasurementParams,
) -> NDArray[np.float64]:
    """Arrival time in samples, in [0, n_fft), from matched-filter spectra ``z`` [nb, F].

    ``z`` is normalised so that the noise in ``r(t)`` has unit power.
    """
    nb = z.shape[0]
    spec = np.zeros((nb, n_fft), dtype=complex)
    spec[:, k % n_fft] = z
    mag = np.abs(np.fft.ifft(spec, axis=-1)) * n_fft  # |r(n)|, unit noise power
    rows = np.arange(nb)[:, None]
    n_peak = np.argmax(mag, axis=-1)
    if params.detector == "first_path":
        centre = n_fft // 2
        back = min(back, centre - 1)
        idx = (np.arange(n_fft)[None, :] + (n_peak - centre)[:, None]) % n_fft
        m = mag[rows, idx]  # peak moved to ``centre``
        thr = np.maximum(
            m[:, centre] * 10.0 ** (params.first_path_threshold_db / 20.0),
            10.0 ** (params.first_path_noise_margin_db / 20.0),
        )
        j = np.arange(n_fft)[None, :]
        above = ((m >= thr[:, None]) & (j >= centre - back) & (j <= centre)) | (j == centre)
        j_first = np.argmax(above, axis=-1)
        # Climb from the first sample above threshold to its local maximum.
        falling = np.zeros_like(above)
        falling[:, :-1] = m[:, 1:] <= m[:, :-1]
        j_local = np.argmax(falling & (j >= j_first[:, None]), axis=-1)
        n_peak = (j_local + n_peak - centre) % n_fft
    # Parabolic interpolation of |r| around the chosen sample.
    a = mag[rows[:, 0], (n_peak - 1) % n_fft]
    b = mag[rows[:, 0], n_peak]
    c = mag[rows[:, 0], (n_peak + 1) % n_fft]
    denom = a - 2.0 * b + c
    ok = denom < 0
    delta = np.divide(0.5 * (a - c), denom, out=np.zeros(nb), where=ok)
    t = n_peak + np.clip(delta, -0.5, 0.5)
    # Newton steps on g(t) = |r(t)|^2 with r(t) = sum_k z_k exp(j omega_k t).
    k_max = int(k[-1])
    omega_1 = 2.0 * np.pi / n_fft
    jw = 1j * omega_1 * k
    for _ in range(_NEWTON_STEPS):
        # In place, so the operand order (and with it the rounding of the fused complex
        # multiply) is the same for every batch size: numpy would otherwise reuse the
        # temporary, and swap the operands, only for arrays of 256 KiB and more.
        e = _phasors(omega_1 * t, k_max)
        e *= z
        r0 = e.sum(axis=-1)
        r1 = (e * jw).sum(axis=-1)
        r2 = (e * jw**2).sum(axis=-1)
        g1 = 2.0 * np.real(np.conj(r0) * r1)
        g2 = 2.0 * (np.abs(r1) ** 2 + np.real(np.conj(r0) * r2))
        concave = g2 < 0
        step = np.divide(-g1, g2, out=np.zeros(nb), where=concave)
        t = t + np.clip(step, -0.5, 0.5)
    return np.mod(t, n_fft)
