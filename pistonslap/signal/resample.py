"""Bring a recording to another sampling rate (polyphase, every channel).

The band-pass filters of the signal chain are digital Butterworth designs:
the same edges at another ``fs`` give another skirt. A 12.8 kHz copy of a rig
recording read its 3rd envelope harmonic 2.2x higher than the 25.6 kHz
original through the 400-3200 Hz band (energy at 3.2-6 kHz passes the two
skirts differently), and the same recording was located in another cylinder.
Down to 12.8 kHz and back up to 25.6 kHz, the same recording read within
1 %. So features meant to be compared with a model's are made at the rate the
model was made at, from recordings resampled to it.
"""
from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
from scipy.signal import resample_poly

from ..config import ConfigError

__all__ = ["resample_channel", "resample_recording"]


def _ratio(fs_from: float, fs_to: float) -> tuple[int, int]:
    fr = Fraction(float(fs_to) / float(fs_from)).limit_denominator(1000)
    if fr.numerator <= 0 or not math.isclose(fr.numerator / fr.denominator * fs_from, fs_to, rel_tol=1e-6):
        raise ConfigError("fs_hz", fs_to, f"a rate in a ratio p/q (q <= 1000) to the recording's {fs_from:g} Hz")
    return fr.numerator, fr.denominator


def resample_channel(x, fs: float, fs_to: float) -> np.ndarray:
    """``x`` sampled at ``fs`` (Hz) resampled to ``fs_to`` (Hz): polyphase FIR
    (:func:`scipy.signal.resample_poly`, Kaiser window), its anti-alias filter at
    the lower of the two Nyquist rates. Returns shape ``(ceil(n fs_to / fs),)``."""
    x = np.asarray(x, dtype=float)
    if float(fs) == float(fs_to):
        return x.copy()
    up, down = _ratio(fs, fs_to)
    return resample_poly(x, up, down)


def resample_recording(rec, fs_to: float):
    """A copy of ``rec`` (a :class:`pistonslap.recording.Recording`) with every
    channel at ``fs_to`` (Hz); channels already at that rate are copied as they are.

    A square tacho pulse train rings after resampling, but its mid-level
    crossings (what :func:`~pistonslap.signal.tacho.tacho_pulses` times) move by
    well under a sample (17 us at 12.8 -> 25.6 kHz on a rig recording).
    """
    from ..recording import Channel, Recording
    if not (isinstance(fs_to, (int, float)) and math.isfinite(fs_to) and fs_to > 0):
        raise ConfigError("fs_hz", fs_to, "a finite sampling rate > 0 (Hz)")
    chans = {k: Channel(resample_channel(c.data, c.fs, fs_to), float(fs_to), c.unit, c.quantity,
                        c.cylinder, c.location)
             for k, c in rec.channels.items()}
    return Recording(rec.speed_rpm, rec.load_Nm, rec.engine, rec.source, chans, rec.description)
