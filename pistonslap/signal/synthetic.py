"""Synthetic recordings with known answers, for tests, benchmarks and demos.

An engine-like vibration: at chosen crank angles of every 720-deg cycle a
burst rings at a block resonance (a Gaussian-windowed sine, symmetric, so
its squared envelope peaks exactly at the burst angle), plus white noise;
an exact once-per-revolution tacho at cylinder-1 TDC (linear edges centred
on TDC, so threshold crossings are exact in time), and optionally a
cylinder-1 pressure and a once-per-cycle cam pulse. Speed may vary
linearly in time (a run-up).
"""
from __future__ import annotations

import numpy as np

from ..recording import Channel, Recording
from ._checks import check_fs

__all__ = ["crank_angle_deg", "synthetic_recording"]


def crank_angle_deg(t_s, speed_rpm: float, *, slope_rpm_per_s: float = 0.0, start_deg: float = 0.0):
    """Crank angle (deg, unwrapped) at times ``t_s`` for ``rpm(t) = speed_rpm + slope*t``."""
    t = np.asarray(t_s, dtype=float)
    return start_deg + 6.0 * (speed_rpm * t + 0.5 * slope_rpm_per_s * t ** 2)


def _edge_pulse(phase_deg: np.ndarray, period_deg: float, width_deg: float, ramp_deg: float) -> np.ndarray:
    """0..1 pulse starting at phase 0 of each period, linear edges centred on 0 and width."""
    p = np.mod(phase_deg + period_deg / 2, period_deg) - period_deg / 2  # (-period/2, period/2]
    rise = (p + ramp_deg / 2) / ramp_deg
    fall = (width_deg + ramp_deg / 2 - p) / ramp_deg
    return np.clip(np.minimum(rise, fall), 0.0, 1.0)


def synthetic_recording(speed_rpm: float = 2000.0, duration_s: float = 2.0, fs: float = 25600.0, *,
                        bursts=((15.0, 10.0),), resonance_hz: float = 2000.0, burst_sigma_s: float = 3e-4,
                        noise_std: float = 0.1, slope_rpm_per_s: float = 0.0, start_deg: float = 100.0,
                        pressure: bool = False, cam: bool = False, tacho_V: float = 5.0,
                        amplitude_jitter: float = 0.0, seed: int = 0, load_Nm: float = 80.0,
                        tacho_offset_deg: float = 0.0) -> Recording:
    """A recording with bursts at known crank angles.

    Parameters
    ----------
    speed_rpm : float
        Speed at t = 0 (rev/min).
    duration_s, fs : float
        Length (s) and sampling frequency (Hz).
    bursts : sequence of (crank_deg, amplitude_m_s2)
        Burst centres in the 720-deg cycle (0 = cylinder-1 firing TDC) and
        peak accelerations (m/s^2).
    resonance_hz : float
        Ringing frequency of every burst (Hz).
    burst_sigma_s : float
        Gaussian time width of a burst (s).
    noise_std : float
        White-noise standard deviation on ``accel`` (m/s^2).
    slope_rpm_per_s : float
        Linear speed change (rpm/s); 0 = constant speed.
    start_deg : float
        Crank angle at t = 0; 100 means the first tacho pulse (at 360) is the
        exchange TDC, 400 means it is the firing TDC (at 720).
    pressure, cam : bool
        Add ``pressure_1`` (Pa, peak 4 MPa at 12 deg after firing TDC) and a
        once-per-cycle ``cam`` pulse (V) at firing TDC.
    amplitude_jitter : float
        Relative cycle-to-cycle std of burst amplitudes.
    seed : int
        Seed of the noise and jitter.
    tacho_offset_deg : float
        Crank angle (deg) of the tacho pulse after cylinder-1 TDC.

    Returns
    -------
    Recording
        Channels ``accel``, ``tacho`` (+ ``pressure_1``, ``cam``);
        ``truth`` holds the burst angles and times.
    """
    fs = check_fs(fs)
    rng = np.random.default_rng(seed)
    n = int(round(duration_s * fs))
    t = np.arange(n) / fs
    theta = crank_angle_deg(t, speed_rpm, slope_rpm_per_s=slope_rpm_per_s, start_deg=start_deg)
    acc = noise_std * rng.standard_normal(n)
    half = int(np.ceil(5 * burst_sigma_s * fs))
    burst_times = []
    for ang, a in bursts:
        targets = np.arange(np.ceil((theta[0] - ang) / 720.0), np.floor((theta[-1] - ang) / 720.0) + 1)
        tb = np.interp(ang + 720.0 * targets, theta, t)
        for tk in tb:
            i0 = int(round(tk * fs))
            sl = slice(max(i0 - half, 0), min(i0 + half + 1, n))
            tau = t[sl] - tk
            amp = a * (1 + amplitude_jitter * rng.standard_normal()) if amplitude_jitter else a
            acc[sl] += amp * np.exp(-0.5 * (tau / burst_sigma_s) ** 2) * np.sin(2 * np.pi * resonance_hz * tau)
        burst_times.append(tb)
    ramp = 3.0  # deg of crank; linear edge so the 50% crossing is exactly at TDC
    channels = {
        "accel": Channel(acc, fs, "m/s^2", "acceleration", cylinder=1, location="synthetic block"),
        "tacho": Channel(tacho_V * _edge_pulse(theta - tacho_offset_deg, 360.0, 30.0, ramp), fs, "V", "tacho"),
    }
    if pressure:
        c = np.mod(theta + 360.0, 720.0) - 360.0  # (-360, 360] around firing TDC
        p = 1e5 + 4e6 * np.exp(-0.5 * ((c - 12.0) / 25.0) ** 2)
        channels["pressure_1"] = Channel(p, fs, "Pa", "pressure", cylinder=1)
    if cam:
        channels["cam"] = Channel(tacho_V * _edge_pulse(theta, 720.0, 20.0, ramp), fs, "V", "cam")
    truth = {"burst_deg": [float(b[0]) for b in bursts], "burst_amplitude": [float(b[1]) for b in bursts],
             "start_deg": float(start_deg), "tacho_offset_deg": float(tacho_offset_deg), "slope_rpm_per_s": float(slope_rpm_per_s),
             "resonance_hz": float(resonance_hz), "seed": int(seed)}
    return Recording(speed_rpm=float(speed_rpm), load_Nm=float(load_Nm), engine="synthetic",
                     source="simulation", channels=channels,
                     description="pistonslap.signal.synthetic_recording", truth=truth)
