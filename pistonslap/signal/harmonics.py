"""Harmonics of the 720-deg cycle by the seed's two-period convention.

The seed (section 3.4) Fourier-analyses *two* copies of the one-cycle
squared envelope and reads harmonic k of the cycle at line 2k of that
two-period spectrum (MATLAB ``ACC(2k:2k+1)``). For an exactly repeated
cycle line 2k of the doubled record is twice line k of the single record
and the odd lines are zero, so the phase is the same as the one-cycle
Fourier phase; what the convention fixes is the phase reference (sample 0
= crank 0 deg = cylinder-1 firing TDC) and that harmonic 1 is the
once-per-cycle (half-order) component, harmonic 4 the firing frequency of
a 4-cylinder engine.

Amplitudes here are one-sided physical amplitudes: a cycle equal to
``A*cos(k*2*pi*theta/720 + phi)`` gives amplitude ``A`` and phase ``phi``
at harmonic ``k``. Multiply by ``n_samples_per_cycle`` to get the seed's
raw MATLAB value ``abs(ACC(2k+1))`` of the two-period FFT.
"""
from __future__ import annotations

import numpy as np

from ._checks import SignalError, check_int

__all__ = ["two_cycle_coefficients", "two_cycle_harmonics", "impulse_train"]


def two_cycle_coefficients(envelope_one_cycle, n_harmonics: int = 40) -> np.ndarray:
    """Complex Fourier coefficients of harmonics 1..n of the 720-deg cycle.

    Parameters
    ----------
    envelope_one_cycle : array_like, shape (n,) or (n_cycles, n)
        One 720-deg cycle sampled at ``n`` equally spaced crank angles
        starting at 0 deg (one row per cycle for 2-D input).
    n_harmonics : int
        Number of harmonics; must be ``< n/2``.

    Returns
    -------
    c : ndarray (complex), shape (..., n_harmonics)
        ``c[..., k-1]`` is harmonic k (one-sided amplitude scaling).
    """
    x = np.asarray(envelope_one_cycle, dtype=float)
    if x.ndim not in (1, 2):
        raise SignalError(f"envelope: expected shape (n,) or (n_cycles, n), got {x.shape}")
    n = x.shape[-1]
    nh = check_int("n_harmonics", n_harmonics, 1)
    if nh >= n / 2:
        raise SignalError(f"n_harmonics={nh} needs more than {2 * nh} samples per cycle; got {n}")
    if not np.all(np.isfinite(x)):
        raise SignalError("envelope: contains NaN or infinite values")
    two = np.concatenate([x, x], axis=-1)
    spec = np.fft.rfft(two, axis=-1)
    lines = 2 * np.arange(1, nh + 1)  # harmonic k of the cycle is line 2k of two periods
    return spec[..., lines] * (2.0 / two.shape[-1])


def two_cycle_harmonics(envelope_one_cycle, n_harmonics: int = 40):
    """Amplitude and phase of harmonics 1..n of the 720-deg cycle.

    Parameters
    ----------
    envelope_one_cycle : array_like, shape (n,) or (n_cycles, n)
        One cycle from crank 0 deg (see :func:`two_cycle_coefficients`).
    n_harmonics : int
        Default 40, as in the seed.

    Returns
    -------
    amplitude : ndarray, shape (..., n_harmonics)
        One-sided amplitude, in the unit of the input; index 0 = harmonic 1.
    phase_deg : ndarray, shape (..., n_harmonics)
        Cosine phase in degrees, in (-180, 180]. Delaying the cycle by
        ``d`` deg of crank changes the phase of harmonic k by ``-k*d/2``
        deg (mod 360): a quarter-cycle delay (180 deg of crank) steps
        harmonics 1..4 by 90, 180, 270 and 360 deg (seed Figs. 11-12).
    """
    c = two_cycle_coefficients(envelope_one_cycle, n_harmonics)
    return np.abs(c), np.angle(c, deg=True)


def impulse_train(period: int = 800, shift: int = 0, n_periods: int = 2, width: int = 1) -> np.ndarray:
    """Ideal periodic impulse train of the seed's Figure 11.

    Parameters
    ----------
    period : int
        Samples per period (the seed: 800).
    shift : int
        Delay of the impulse within the period (samples).
    n_periods : int
        Periods returned (the seed shows two).
    width : int
        Impulse width in samples (1 = a single unit sample).

    Returns
    -------
    x : ndarray, shape (period * n_periods,)
    """
    period = check_int("period", period, 2)
    n_periods = check_int("n_periods", n_periods, 1)
    width = check_int("width", width, 1, period)
    one = np.zeros(period)
    one[(int(shift) + np.arange(width)) % period] = 1.0
    return np.tile(one, n_periods)
