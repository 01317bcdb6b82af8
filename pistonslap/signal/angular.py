"""Angular (order-domain) resampling and synchronous averaging.

Pulse times fix the crank angle at a few instants (pulse k at
``k * 720/pulses_per_cycle`` deg); a cubic spline of time against angle
fills in between, so a speed that varies within and across revolutions is
followed. The signal is then interpolated (cubic B-spline) at the times of
an integer number of equally spaced angles per 720-deg cycle. Averaging the
cycles gives the synchronous average; their scatter is the cycle-to-cycle
noise floor.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.ndimage import map_coordinates
from scipy.signal import butter, sosfiltfilt

from ..config import ConfigError
from ._checks import SignalError, as_signal, check_fs, check_int
from .tacho import check_pulses

__all__ = ["AngularSignal", "angular_resample", "synchronous_average"]

CYCLE_DEG = 720.0


@dataclass(frozen=True)
class AngularSignal:
    """A signal on crank angle, cut into whole 720-deg cycles.

    Attributes
    ----------
    cycles : ndarray, shape (n_cycles, samples_per_cycle)
        Signal at equally spaced crank angles; row i is cycle i.
    crank_deg : ndarray, shape (samples_per_cycle,)
        Crank angle of each column, ``[0, 720)`` deg.
    times_s : ndarray, shape (n_cycles, samples_per_cycle)
        Time (s) at which each sample was taken.
    cycle_speed_rpm : ndarray, shape (n_cycles,)
        Mean speed over each cycle (rev/min).
    """

    cycles: np.ndarray
    crank_deg: np.ndarray
    times_s: np.ndarray
    cycle_speed_rpm: np.ndarray

    @property
    def n_cycles(self) -> int:
        return self.cycles.shape[0]


def angular_resample(x, fs: float, pulse_times_s, samples_per_cycle: int = 1440, *,
                     pulses_per_cycle: int = 2, first_pulse_deg: float = 0.0, min_cycles: int = 2,
                     antialias: bool = True) -> AngularSignal:
    """Resample a time signal to ``samples_per_cycle`` points per 720-deg cycle.

    Parameters
    ----------
    x : array_like, shape (n,)
        Signal sampled at ``fs`` from t = 0.
    fs : float
        Sampling frequency (Hz).
    pulse_times_s : array_like, shape (n_pulses,)
        Pulse times (s); pulse k is at crank angle
        ``first_pulse_deg + k * 720 / pulses_per_cycle`` deg.
    samples_per_cycle : int
        Samples per 720-deg cycle (integer, never rounded from a rate).
    pulses_per_cycle : int
        Pulses per 720-deg cycle: 2 for a once-per-revolution tacho, 1 for
        firing-TDC pulses only.
    first_pulse_deg : float
        Crank angle of the first pulse (deg, 0 = cylinder-1 firing TDC).
        With 0 the first cycle starts at the first pulse; otherwise cycles
        start at the first crank 0 inside the pulse span.
    min_cycles : int
        Fewer complete cycles than this raise SignalError.
    antialias : bool
        If the angular sampling is slower than ``fs`` at the highest speed,
        low-pass ``x`` first (zero-phase, at 0.4 x the slowest angular rate).

    Returns
    -------
    AngularSignal
    """
    x = as_signal(x, "x", min_len=4)
    fs = check_fs(fs)
    spc = check_int("samples_per_cycle", samples_per_cycle, 8)
    ppc = check_int("pulses_per_cycle", pulses_per_cycle, 1)
    min_cycles = check_int("min_cycles", min_cycles, 1)
    t = check_pulses(pulse_times_s)
    duration = (x.size - 1) / fs
    if not np.isfinite(first_pulse_deg):
        raise ConfigError("first_pulse_deg", first_pulse_deg, "a finite crank angle in deg")
    keep = (t >= 0) & (t <= duration)
    k0 = int(np.argmax(keep)) if keep.any() else 0
    t = t[keep]
    theta = first_pulse_deg + (k0 + np.arange(t.size)) * (CYCLE_DEG / ppc)
    if t.size < 2:
        raise SignalError(f"{t.size} tacho pulse(s) inside the signal; need at least {min_cycles} cycles")
    m0 = int(np.ceil(theta[0] / CYCLE_DEG - 1e-9))
    m1 = int(np.floor(theta[-1] / CYCLE_DEG + 1e-9))
    n_cycles = m1 - m0
    if n_cycles < min_cycles:
        raise SignalError(f"{max(n_cycles, 0)} complete 720-deg cycle(s) between the pulses in the signal; "
                          f"need at least {min_cycles}")
    # time as a smooth function of angle; not-a-knot end conditions
    spline = CubicSpline(theta, t) if t.size >= 4 else None
    grid = m0 * CYCLE_DEG + np.arange(n_cycles * spc) * (CYCLE_DEG / spc)
    ts = spline(grid) if spline is not None else np.interp(grid, theta, t)
    if np.any(np.diff(ts) <= 0):
        raise SignalError("tacho: pulse times give a non-monotonic angle; check the pulses")
    edges = spline(m0 * CYCLE_DEG + CYCLE_DEG * np.arange(n_cycles + 1)) if spline is not None else \
        np.interp(m0 * CYCLE_DEG + CYCLE_DEG * np.arange(n_cycles + 1), theta, t)
    cycle_dur = np.diff(edges)
    angular_rate = spc / cycle_dur.min()  # samples per second at the fastest cycle
    if antialias and angular_rate < fs:
        sos = butter(8, 0.4 * angular_rate, fs=fs, output="sos")
        if x.size > 3 * (2 * len(sos) + 1):
            x = sosfiltfilt(sos, x)
    vals = map_coordinates(x, [ts * fs], order=3, mode="nearest")
    return AngularSignal(cycles=vals.reshape(n_cycles, spc),
                         crank_deg=np.arange(spc) * (CYCLE_DEG / spc),
                         times_s=ts.reshape(n_cycles, spc),
                         cycle_speed_rpm=2 * 60.0 / cycle_dur)


def synchronous_average(cycles, *, min_cycles: int = 2):
    """Mean and cycle-to-cycle standard deviation over cycles.

    Parameters
    ----------
    cycles : array_like, shape (n_cycles, n)
        One row per cycle on a common angle grid.

    Returns
    -------
    mean : ndarray, shape (n,)
    std : ndarray, shape (n,)
        Sample standard deviation across cycles (ddof=1): the scatter of one
        cycle about the average, not the error of the average (divide by
        sqrt(n_cycles) for that).
    """
    c = np.asarray(cycles, dtype=float)
    if c.ndim != 2:
        raise SignalError(f"cycles: expected shape (n_cycles, n), got {c.shape}")
    if c.shape[0] < min_cycles:
        raise SignalError(f"cycles: {c.shape[0]} cycle(s); need at least {min_cycles} to average")
    if not np.all(np.isfinite(c)):
        raise SignalError("cycles: contain NaN or infinite values")
    return c.mean(axis=0), c.std(axis=0, ddof=1)
