"""Step 1, align: the same signal chain on a recording and on a simulation.

A filter bank of band-pass -> squared envelope -> crank-angle resampling
(the seed's chain, from :mod:`pistonslap.signal`, per band) turns the
``accel`` channel into per-cycle window energies: for each band ``b``,
cycle ``c`` and crank window ``w`` the mean squared envelope
``energy[b, c, w]`` ((m/s^2)^2). The cycle-to-cycle scatter of a
recording's energies is its noise floor (:mod:`.locate`).

Firing TDC of cylinder 1 is told from the once-per-revolution tacho with
``pressure_1`` when the file has it, else a ``cam`` channel, else guessed from
the vibration (:func:`pistonslap.signal.tacho.firing_pulses`; explain then
checks the guess against the model as given, :meth:`.problem.Problem.choose_strokes`);
simulation and recording go through the same code.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import math

import numpy as np

from ..config import ConfigError, PistonslapError
from ..signal.features import same_span
from ..signal.quality import vibration_notes

__all__ = ["FeatureSpec", "Aligned", "align", "pressure_peaks", "DEFAULT_BANDS_HZ"]

#: Octave filter bank from the seed's 400 Hz lower edge up to the accelerometer band.
DEFAULT_BANDS_HZ = ((400.0, 800.0), (800.0, 1600.0), (1600.0, 3200.0), (3200.0, 6400.0),
                    (6400.0, 11000.0))


@dataclass(frozen=True)
class FeatureSpec:
    """How recordings are turned into features (shared by recording and simulation).

    Attributes
    ----------
    bands_hz : tuple of (lo, hi)
        Filter-bank bands (Hz); bands above 0.45 fs are dropped.
    window_deg : float
        Crank-window width (deg); must divide 720 into whole windows.
    samples_per_cycle : int
        Angular samples per 720-deg cycle (a multiple of 720 / window_deg).
    common_band_hz : (lo, hi)
        The band whose envelope and harmonics are overlaid in the report (the seed's).
    n_harmonics : int
        Harmonics of the cycle (orders of 1/720 deg) kept for overlays.
    channel : str
        Vibration channel.
    """
    bands_hz: tuple = DEFAULT_BANDS_HZ
    window_deg: float = 10.0
    samples_per_cycle: int = 1440
    common_band_hz: tuple = (400.0, 3200.0)
    n_harmonics: int = 40
    channel: str = "accel"

    def __post_init__(self):
        nw = 720.0 / self.window_deg
        if abs(nw - round(nw)) > 1e-9 or nw < 2:
            raise ConfigError("window_deg", self.window_deg, "a divisor of 720 giving >= 2 windows")
        if self.samples_per_cycle % int(round(nw)):
            raise ConfigError("samples_per_cycle", self.samples_per_cycle,
                              f"a multiple of {int(round(nw))} (720 / window_deg)")
        for lo, hi in self.bands_hz:
            if not 0 < lo < hi:
                raise ConfigError("bands_hz", list(self.bands_hz), "bands with 0 < lo < hi (Hz)")

    @property
    def n_windows(self) -> int:
        return int(round(720.0 / self.window_deg))

    @property
    def window_edges_deg(self) -> np.ndarray:
        return np.arange(self.n_windows + 1) * self.window_deg

    def bands_for(self, fs: float) -> list[tuple[float, float]]:
        out = []
        for lo, hi in self.bands_hz:
            hi = min(hi, 0.45 * fs)
            if hi > lo * 1.2:
                out.append((float(lo), float(hi)))
        if not out:
            raise ConfigError("bands_hz", list(self.bands_hz), f"at least one band below 0.45 fs = {0.45*fs:g} Hz")
        return out


@dataclass
class Aligned:
    """Crank-angle features of one recording.

    Attributes
    ----------
    bands_hz : ndarray, shape (n_bands, 2)
    window_edges_deg : ndarray, shape (n_windows + 1,)
    energy : ndarray, shape (n_bands, n_cycles, n_windows)
        Mean squared envelope in each window ((m/s^2)^2).
    crank_deg : ndarray, shape (samples_per_cycle,)
    envelope_cycles : ndarray, shape (n_cycles, samples_per_cycle)
        Squared envelope in ``common_band_hz`` on crank angle, per cycle.
    speed_rpm, load_Nm : float
    firing_method : str
        How cylinder-1 firing TDC was told (pressure / vibration / ...).
    """
    bands_hz: np.ndarray
    window_edges_deg: np.ndarray
    energy: np.ndarray
    crank_deg: np.ndarray
    envelope_cycles: np.ndarray
    speed_rpm: float
    load_Nm: float
    firing_method: str = ""
    notes: list = field(default_factory=list)
    #: per cycle, cylinder 1's peak pressure (Pa) and its crank angle (deg after firing
    #: TDC), shape (n_cycles,); None without a ``pressure_1`` channel
    pressure_peak_Pa: np.ndarray | None = None
    pressure_peak_deg: np.ndarray | None = None

    @property
    def n_cycles(self) -> int:
        return self.energy.shape[1]

    def cycles(self, sl: slice) -> "Aligned":
        """The same features over the cycles ``sl`` only."""
        from dataclasses import replace

        def cut(a):
            return None if a is None else a[sl]
        return replace(self, energy=self.energy[:, sl, :], envelope_cycles=self.envelope_cycles[sl],
                       pressure_peak_Pa=cut(self.pressure_peak_Pa), pressure_peak_deg=cut(self.pressure_peak_deg))

    @property
    def mean_energy(self) -> np.ndarray:
        """(n_bands, n_windows) cycle-averaged window energy."""
        return self.energy.mean(axis=1)

    @property
    def envelope_mean(self) -> np.ndarray:
        return self.envelope_cycles.mean(axis=0)

    def harmonics(self, n_harmonics: int = 40):
        """Amplitude and phase (deg) of the cycle-averaged common-band envelope, orders 1..n."""
        e = self.envelope_mean
        c = np.fft.rfft(e) / e.size
        c = c[1:n_harmonics + 1]
        return 2 * np.abs(c), np.degrees(np.angle(c))


def _firing(rec, accel, spec: FeatureSpec, notes: list | None = None):
    from ..signal.tacho import check_stated_speed, firing_pulses, usable_pulses
    tacho = rec["tacho"]
    pulses = usable_pulses(tacho.data, tacho.fs, notes)
    if pulses.size >= 2:
        check_stated_speed(pulses, rec.speed_rpm)
    def same_fs(name):
        return rec[name].data if name in rec and rec[name].fs == tacho.fs else None
    # evidence in the order firing_pulses uses it: pressure, a once-per-cycle cam pulse, vibration
    vib = accel.data if accel.fs == tacho.fs else None
    return firing_pulses(pulses, tacho.fs, pressure=same_fs("pressure_1"), cam=same_fs("cam"),
                         vibration=vib)


@lru_cache(maxsize=256)
def _sos(lo: float, hi: float, fs: float, order: int = 4):
    from scipy.signal import butter
    return butter(order, [lo, hi], btype="bandpass", fs=fs, output="sos")


def _band_envelope(x: np.ndarray, fs: float, lo: float, hi: float) -> np.ndarray:
    """Squared envelope of the zero-phase 4th-order Butterworth band ``lo..hi`` Hz
    (the same chain as :func:`pistonslap.signal.envelope.bandpass` and
    :func:`~pistonslap.signal.envelope.squared_envelope`, with the filter
    design cached because explain runs it thousands of times)."""
    from scipy.signal import hilbert, sosfiltfilt
    sos = _sos(float(lo), float(hi), float(fs))
    if x.size <= 3 * (2 * len(sos) + 1):
        raise PistonslapError(f"accel: {x.size} samples is too short for the filter bank")
    return np.abs(hilbert(sosfiltfilt(sos, x))) ** 2


def align(rec, spec: FeatureSpec | None = None, *, other_stroke: bool = False) -> Aligned:
    """Filter-bank crank-angle energies of ``rec`` (a :class:`pistonslap.recording.Recording`).

    Needs channels ``spec.channel`` (acceleration) and ``tacho``; raises a
    :class:`PistonslapError` naming what is missing or too short.
    ``other_stroke``: start the cycles at the other of cylinder 1's two TDCs
    than the firing-stroke choice made (one revolution later) - for a
    recording whose firing stroke was guessed (no ``pressure_1``); ignored for
    a crank-angle channel, which knows it.
    """
    from scipy.ndimage import map_coordinates
    spec = spec or FeatureSpec()
    accel = rec[spec.channel]
    bands = spec.bands_for(accel.fs)
    nw = spec.n_windows
    spc = spec.samples_per_cycle
    x = accel.data
    quality = [] if "crank_angle" in rec else vibration_notes(x, spec.channel)
    lo, hi = spec.common_band_hz
    hi = min(hi, 0.45 * accel.fs)
    m = 0      # samples of periodic extension added at each end (simulations only)
    if "crank_angle" in rec and rec["crank_angle"].fs == accel.fs:
        # a simulation knows its crank angle exactly (an ideal encoder). explain's model
        # runs carry half a cycle of run before and after the cycles used (cycles start at
        # ``cycle_phase_deg``, see :mod:`.simulator`); a run of whole cycles without that
        # is extended periodically against filter edge effects
        phase = float((getattr(rec, "truth", None) or {}).get("cycle_phase_deg", 0.0))
        times, method, note = _encoder_times(rec["crank_angle"].data, accel.fs, spc, phase)
        n_per = int(round((times[-1, -1] - times[0, 0]) * accel.fs * spc / (spc - 1)))
        m = min(x.size, int(0.02 * accel.fs)) if abs(n_per - x.size) <= 2 else 0
        if m:
            x = np.concatenate([x[-m:], x, x[:m]])
            times = times + m / accel.fs
        env_c = _band_envelope(x, accel.fs, lo, hi)
    else:
        env_c = _band_envelope(x, accel.fs, lo, hi)
        times, method, note = _tacho_times(rec, accel, env_c, spc, quality, other_stroke)
        # cycles within 10 ms of either end carry filter edge effects: dropped while others remain
        edge = 0.01
        ok = (times[:, 0] >= edge) & (times[:, -1] <= (x.size - 1) / accel.fs - edge)
        if ok.any():
            times = times[ok]
    n_c = times.shape[0]
    coords = [times.ravel() * accel.fs]
    crank_deg = np.arange(spc) * (720.0 / spc)
    env_cycles = map_coordinates(env_c, coords, order=3, mode="nearest").reshape(n_c, spc)
    energies = []
    for blo, bhi in bands:
        env = _band_envelope(x, accel.fs, blo, bhi)
        vals = map_coordinates(env, coords, order=3, mode="nearest").reshape(n_c, spc)
        # window means of a cubic interpolant can dip below 0 next to a spike
        energies.append(np.maximum(vals.reshape(n_c, nw, spc // nw).mean(axis=2), 0.0))
    energy = np.stack(energies)
    p_peak = p_deg = None
    if "pressure_1" in rec and rec["pressure_1"].fs == accel.fs:
        p = np.asarray(rec["pressure_1"].data, float)
        if m and p.size + 2 * m == x.size:
            p = np.concatenate([p[-m:], p, p[:m]])
        # a sample or two apart (channels resampled from other rates): the same span
        if same_span(p.size, x.size):
            p_c = map_coordinates(p, coords, order=1, mode="nearest").reshape(n_c, spc)
            p_peak, p_deg = pressure_peaks(p_c, crank_deg)
    return Aligned(bands_hz=np.array(bands), window_edges_deg=spec.window_edges_deg,
                   energy=energy, crank_deg=crank_deg, envelope_cycles=env_cycles,
                   speed_rpm=float(rec.speed_rpm), load_Nm=float(rec.load_Nm),
                   firing_method=method, notes=[note] + quality, pressure_peak_Pa=p_peak,
                   pressure_peak_deg=p_deg)


def pressure_peaks(p_cycles: np.ndarray, crank_deg: np.ndarray, window_deg=(-60.0, 120.0)):
    """Peak pressure and its crank angle per cycle, around cylinder 1's firing TDC.

    Parameters
    ----------
    p_cycles : ndarray, shape (n_cycles, n)
        Cylinder pressure (Pa) on the crank-angle grid ``crank_deg`` (deg, 0 = firing TDC).
    window_deg : (before, after)
        Crank angles (deg, relative to firing TDC, wrapping over 720) searched for the peak.

    Returns
    -------
    peak_Pa, peak_deg : ndarray, shape (n_cycles,)
        The peak (Pa) and its angle (deg after firing TDC; parabolic refinement between
        grid points).
    """
    rel = (np.asarray(crank_deg, float) + 360.0) % 720.0 - 360.0     # (-360, 360]
    idx = np.flatnonzero((rel >= window_deg[0]) & (rel <= window_deg[1]))
    idx = idx[np.argsort(rel[idx])]
    seg = np.asarray(p_cycles, float)[:, idx]
    k = np.clip(np.argmax(seg, axis=1), 1, idx.size - 2)
    rows = np.arange(seg.shape[0])
    y0, y1, y2 = seg[rows, k - 1], seg[rows, k], seg[rows, k + 1]
    den = y0 - 2 * y1 + y2
    d = np.where(np.abs(den) > 0, 0.5 * (y0 - y2) / np.where(den == 0, 1.0, den), 0.0)
    d = np.clip(d, -0.5, 0.5)
    step = 720.0 / np.asarray(crank_deg).size
    peak = y1 - 0.25 * (y0 - y2) * d
    return peak, rel[idx][k] + d * step


def _encoder_times(crank_deg: np.ndarray, fs: float, spc: int, phase_deg: float = 0.0):
    """Sample times (n_cycles, spc) s of whole 720-deg cycles from a crank-angle channel (deg).

    Cycles start at crank angles ``phase_deg`` (mod 720); column ``j`` is always
    crank angle ``j * 720 / spc`` (a cycle starting at 360 deg holds its
    second half first, rolled into place).
    """
    th = np.unwrap(np.asarray(crank_deg, float), period=720.0)
    if np.any(np.diff(th) <= 0):
        raise PistonslapError("crank_angle: not increasing; cannot put the signal on crank angle")
    t = np.arange(th.size) / fs
    step = th[-1] - th[-2]
    th0 = math.ceil((th[0] - phase_deg - 1e-6) / 720.0) * 720.0 + phase_deg
    # the last cycle may end one sample short of the next TDC
    n_c = int(math.floor((th[-1] + step * 1.001 - th0) / 720.0))
    if n_c < 1:
        raise PistonslapError("crank_angle: no complete 720-deg cycle in the recording")
    grid = th0 + np.arange(n_c * spc) * (720.0 / spc)
    times = np.interp(grid, th, t).reshape(n_c, spc)
    shift = int(round((th0 % 720.0) / 720.0 * spc)) % spc
    if shift:
        times = np.roll(times, shift, axis=1)
    return times, "crank angle channel", "crank angle from the crank_angle channel (simulation)"


def _tacho_times(rec, accel, env_c, spc, notes: list | None = None, other_stroke: bool = False):
    from ..signal.angular import angular_resample
    fp = _firing(rec, accel, None, notes)
    pulses = np.asarray(fp.all_pulses_s, float)[1 if other_stroke else 0:]
    ang = angular_resample(env_c, accel.fs, pulses, spc, pulses_per_cycle=2, min_cycles=1)
    return ang.times_s, fp.method, fp.ambiguity
