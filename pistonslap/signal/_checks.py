"""Input checks shared by the signal functions.

Signal functions fail loudly on input that would give a wrong answer
(NaN, too short, wrong sampling rate) instead of returning garbage. All
failures raise :class:`SignalError`, a :class:`~pistonslap.config.PistonslapError`,
so the command line reports them as one line with exit code 2.
"""
from __future__ import annotations

import math

import numpy as np

from ..config import ConfigError, PistonslapError


class SignalError(PistonslapError, ValueError):
    """The signal itself cannot support the requested analysis.

    Examples: no tacho pulses, fewer than two engine cycles, NaN samples,
    channels sampled at different rates.
    """


def as_signal(x, name: str = "x", *, min_len: int = 2, complex_ok: bool = False) -> np.ndarray:
    """Return ``x`` as a finite 1-D float (or complex) array or raise SignalError."""
    a = np.asarray(x)
    if a.ndim != 1:
        a = np.squeeze(a)
        if a.ndim != 1:
            raise SignalError(f"{name}: expected a 1-D signal, got shape {np.shape(x)}")
    if np.iscomplexobj(a):
        if not complex_ok:
            raise SignalError(f"{name}: expected a real signal, got complex values")
        a = a.astype(complex)
    else:
        if not np.issubdtype(a.dtype, np.number) and a.dtype != bool:
            raise SignalError(f"{name}: expected numbers, got dtype {a.dtype}")
        a = a.astype(float)
    if a.size < min_len:
        raise SignalError(f"{name}: {a.size} samples; need at least {min_len}")
    if not np.all(np.isfinite(a)):
        bad = int(np.count_nonzero(~np.isfinite(a)))
        raise SignalError(f"{name}: {bad} of {a.size} samples are NaN or infinite")
    return a


def check_fs(fs, name: str = "fs") -> float:
    """Sampling frequency must be a finite number > 0 (Hz)."""
    if isinstance(fs, bool) or not isinstance(fs, (int, float, np.integer, np.floating)) \
            or not math.isfinite(float(fs)) or float(fs) <= 0:
        raise ConfigError(name, fs, "a finite sampling frequency > 0 Hz")
    return float(fs)


def check_int(name: str, value, lo: int, hi: int | None = None) -> int:
    """Integer in ``[lo, hi]``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ConfigError(name, value, f"an integer >= {lo}" + ("" if hi is None else f" and <= {hi}"))
    v = int(value)
    if v < lo or (hi is not None and v > hi):
        raise ConfigError(name, value, f"an integer >= {lo}" + ("" if hi is None else f" and <= {hi}"))
    return v


def check_band(band_hz, fs: float, name: str = "band_hz") -> tuple[float, float]:
    """A pass band ``(lo, hi)`` in Hz with ``0 < lo < hi < fs/2``."""
    try:
        lo, hi = (float(b) for b in band_hz)
    except (TypeError, ValueError):
        raise ConfigError(name, band_hz, "two numbers (lo, hi) in Hz") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi < fs / 2):
        raise ConfigError(name, band_hz, f"0 < lo < hi < fs/2 = {fs / 2:g} Hz")
    return lo, hi
