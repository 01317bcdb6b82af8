"""Zero-phase band-pass, squared envelope and its spectrum.

The seed's chain (section 3.3): band-pass the acceleration in a resonance
band (common band 400-3200 Hz), take the analytic signal, square its
magnitude (power units), then average over cycles on crank angle.
"""
from __future__ import annotations

import numpy as np
from scipy.fft import next_fast_len
from scipy.signal import butter, hilbert, sosfiltfilt

from ._checks import SignalError, as_signal, check_band, check_fs, check_int

__all__ = ["DEFAULT_BAND_HZ", "bandpass", "squared_envelope", "envelope_spectrum"]

#: The seed's common piston-slap band (Hz), chosen from kurtograms (Fig. 6).
DEFAULT_BAND_HZ = (400.0, 3200.0)


def bandpass(x, fs: float, band_hz=DEFAULT_BAND_HZ, order: int = 4) -> np.ndarray:
    """Zero-phase Butterworth band-pass.

    Parameters
    ----------
    x : array_like, shape (n,)
        Real signal.
    fs : float
        Sampling frequency (Hz).
    band_hz : (float, float)
        Pass band edges (Hz), ``0 < lo < hi < fs/2``.
    order : int
        Butterworth order of the design; applied forward and backward
        (``sosfiltfilt``), so the magnitude response is squared and the
        phase is zero.

    Returns
    -------
    y : ndarray, shape (n,)
    """
    x = as_signal(x, "x", min_len=2)
    fs = check_fs(fs)
    lo, hi = check_band(band_hz, fs)
    order = check_int("order", order, 1, 20)
    sos = butter(order, [lo, hi], btype="bandpass", fs=fs, output="sos")
    # sosfiltfilt pads by 3*(2*len(sos)+1) samples; short inputs cannot be filtered
    padlen = 3 * (2 * len(sos) + 1)
    if x.size <= padlen:
        raise SignalError(f"x: {x.size} samples is too short for a zero-phase band-pass of "
                          f"order {order}; need more than {padlen}")
    return sosfiltfilt(sos, x)


def squared_envelope(x) -> np.ndarray:
    """Squared magnitude of the analytic signal, ``|x + j H{x}|**2``.

    A real input is made analytic with the Hilbert transform; a complex input
    (e.g. a kurtogram subband, already analytic) is used as it is.

    Parameters
    ----------
    x : array_like, shape (n,)

    Returns
    -------
    env2 : ndarray, shape (n,)
        In the square of the signal's unit (power units).
    """
    x = as_signal(x, "x", min_len=2, complex_ok=True)
    # pad to a fast FFT length: an awkward (e.g. prime) length is slow
    z = x if np.iscomplexobj(x) else hilbert(x, next_fast_len(x.size))[: x.size]
    return np.abs(z) ** 2


def envelope_spectrum(env2, fs: float, *, window: str = "hann"):
    """One-sided amplitude spectrum of a squared envelope (mean removed).

    Parameters
    ----------
    env2 : array_like, shape (n,)
        Squared envelope sampled at ``fs``.
    fs : float
        Sampling frequency of ``env2`` (Hz).
    window : {"hann", "boxcar"}

    Returns
    -------
    freq_hz : ndarray, shape (n//2 + 1,)
    amplitude : ndarray, shape (n//2 + 1,)
        Amplitude of each line, corrected for the window's coherent gain.
    """
    e = as_signal(env2, "env2", min_len=4)
    fs = check_fs(fs)
    e = e - e.mean()
    if window == "hann":
        w = np.hanning(e.size)
    elif window == "boxcar":
        w = np.ones(e.size)
    else:
        from ..config import ConfigError
        raise ConfigError("window", window, "one of 'hann', 'boxcar'")
    spec = np.abs(np.fft.rfft(e * w)) * 2.0 / w.sum()
    return np.fft.rfftfreq(e.size, 1.0 / fs), spec
