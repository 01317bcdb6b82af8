"""From a :class:`~pistonslap.recording.Recording` to envelope features.

This is the one bridge between recordings (simulated or measured) and
everything downstream (classifiers, cases, explain): the seed's chain of
section 3, in order

1. tacho pulses (sub-sample), firing-stroke choice (pressure / cam / vibration),
2. zero-phase band-pass of the acceleration (default 400-3200 Hz),
3. squared envelope (Hilbert), in (m/s^2)^2,
4. angular resampling to ``samples_per_cycle`` points per 720-deg cycle
   anchored on every tacho pulse (crank 0 = cylinder-1 firing TDC),
5. synchronous average and cycle-to-cycle scatter,
6. two-cycle harmonics 1..40 of the average and of every cycle.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from ..config import ConfigError, check_choice
from ._checks import SignalError, check_band, check_int
from .angular import angular_resample, synchronous_average
from .envelope import DEFAULT_BAND_HZ, bandpass, squared_envelope
from .harmonics import two_cycle_harmonics
from .tacho import check_stated_speed, firing_pulses, pulse_rate_hint, speed_from_pulses, usable_pulses
from .quality import vibration_notes

__all__ = ["EnvelopeFeatures", "envelope_features", "FIRING_METHODS"]

FIRING_METHODS = ("auto", "pressure", "cam", "vibration", "assumed")


@dataclass(frozen=True)
class EnvelopeFeatures:
    """Squared-envelope features of one recording on crank angle.

    Attributes
    ----------
    crank_deg : ndarray, shape (n,)
        Crank angle of each sample, [0, 720) deg; 0 = cylinder-1 firing TDC.
    cycles : ndarray, shape (n_cycles, n)
        Squared envelope of each cycle, (unit of the channel)^2, e.g. (m/s^2)^2.
    mean, std : ndarray, shape (n,)
        Synchronous average and cycle-to-cycle standard deviation (ddof=1).
    amplitude, phase_deg : ndarray, shape (n_harmonics,)
        Two-cycle harmonics of ``mean`` (index 0 = harmonic 1 of 720 deg);
        amplitude in the unit of ``mean``, phase in degrees (-180, 180].
    amplitude_cycles, phase_cycles : ndarray, shape (n_cycles, n_harmonics)
        The same for every single cycle: their scatter is the noise floor.
    speed_rpm : float
        Mean speed measured from the tacho (rev/min).
    firing_method : str
        How the firing TDC was chosen: pressure, cam, vibration or assumed.
    ambiguity : str
        What that choice rests on and what a wrong choice would do.
    band_hz : (float, float)
        Band-pass edges used (Hz).
    fs : float
        Sampling frequency of the source channel (Hz).
    channel : str
        Name of the vibration channel used.
    notes : list of str
        Other warnings (e.g. tacho speed far from the recording's nominal).
    """

    crank_deg: np.ndarray
    cycles: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    amplitude: np.ndarray
    phase_deg: np.ndarray
    amplitude_cycles: np.ndarray
    phase_cycles: np.ndarray
    speed_rpm: float
    firing_method: str
    ambiguity: str
    band_hz: tuple
    fs: float
    channel: str
    notes: list = field(default_factory=list)

    @property
    def n_cycles(self) -> int:
        return int(self.cycles.shape[0])

    @property
    def n_harmonics(self) -> int:
        return int(self.amplitude.size)

    @property
    def harmonics(self) -> np.ndarray:
        """Harmonic numbers 1..n_harmonics of the 720-deg cycle."""
        return np.arange(1, self.n_harmonics + 1)

    @property
    def amplitude_std(self) -> np.ndarray:
        """Cycle-to-cycle std of each harmonic amplitude, shape (n_harmonics,)."""
        return self.amplitude_cycles.std(axis=0, ddof=1)

    def to_dict(self, *, with_cycles: bool = False) -> dict:
        """Plain JSON-able dict (lists); per-cycle arrays only if ``with_cycles``."""
        d = asdict(self)
        skip = () if with_cycles else ("cycles", "amplitude_cycles", "phase_cycles")
        out = {}
        for k, v in d.items():
            if k in skip:
                continue
            out[k] = v.tolist() if isinstance(v, np.ndarray) else (list(v) if isinstance(v, tuple) else v)
        out["n_cycles"] = self.n_cycles
        return out


#: samples (relative) by which vibration and tacho may differ in length and be cut to the
#: shorter: rounding when channels at other rates are resampled to one
LENGTH_TOLERANCE = 1e-3


def same_span(n_a: int, n_b: int) -> bool:
    """True when two channels of ``n_a`` and ``n_b`` samples (one fs, from t = 0) cover the same
    span up to resampling's rounding (:data:`LENGTH_TOLERANCE`, at least two samples)."""
    return abs(int(n_a) - int(n_b)) <= max(2, LENGTH_TOLERANCE * min(n_a, n_b))


def _same_fs(rec, names):
    fs = {n: float(rec[n].fs) for n in names}
    if len(set(fs.values())) > 1:
        raise SignalError("fs mismatch between channels " + ", ".join(f"{n}={v:g} Hz" for n, v in fs.items())
                          + "; resample them to one rate first")
    return fs[names[0]]


def _common_span(rec, channel: str):
    """The vibration and tacho samples over the span both cover (both start at t = 0).

    They are used sample by sample together, so they must cover the same span; a
    difference of a sample or two (resampling channels recorded at other rates
    rounds their lengths) is cut off the longer one's end.
    """
    x, t = rec[channel].data, rec["tacho"].data
    n = min(x.size, t.size)
    if not same_span(x.size, t.size):
        raise SignalError(f"channels differ in length {channel}={x.size}, tacho={t.size}; they must "
                          "cover the same samples")
    return x[:n], t[:n]


#: relative difference between the tacho's mean speed and the stated ``speed_rpm`` above
#: which :func:`envelope_features` refuses a recording (above 5 % it notes it)
SPEED_REFUSED = 0.30


def envelope_features(rec, *, band_hz=DEFAULT_BAND_HZ, samples_per_cycle: int = 1440,
                      n_harmonics: int = 40, firing: str = "auto", channel: str = "accel",
                      order: int = 4, tacho_offset_deg: float = 0.0,
                      fs_hz: float | None = None, other_stroke: bool = False) -> EnvelopeFeatures:
    """Squared-envelope features of a recording (seed section 3).

    Parameters
    ----------
    rec : pistonslap.recording.Recording
        Needs ``channel`` (default ``accel``) and ``tacho`` (once per
        revolution at cylinder-1 TDC, so every other pulse starts a cycle);
        optionally ``pressure_1`` and/or ``cam`` (once-per-cycle pulse at
        firing TDC) to pick the firing stroke. All used channels must share
        one ``fs`` and length.
    band_hz : (float, float)
        Band-pass edges (Hz), default the seed's common 400-3200 Hz.
    samples_per_cycle : int
        Crank-angle samples per 720-deg cycle (default 1440, 0.5 deg).
    n_harmonics : int
        Harmonics of the 720-deg cycle kept (default 40).
    firing : {"auto", "pressure", "cam", "vibration", "assumed"}
        Evidence for the firing TDC. ``"auto"``: ``pressure_1`` if present,
        else ``cam``, else the vibration itself (ambiguity stated).
        ``"assumed"``: the first pulse is firing TDC (for simulations that
        start at it).
    channel : str
        Vibration channel name.
    order : int
        Butterworth order of the band-pass (applied forward-backward).
    tacho_offset_deg : float
        Crank angle (deg) at which the tacho pulse occurs relative to
        cylinder-1 TDC (0 for the seed's set-up). Must be within
        (-360, 360); the firing choice still looks at the pulses themselves.
    fs_hz : float, optional
        Make the features at this sampling rate (Hz): a recording at another
        rate is resampled to it first (:func:`pistonslap.signal.resample.resample_recording`),
        so its band-pass is the same digital filter as that of the features it
        is compared with (a trained model stores the rate it was trained at).
        Default: the recording's own rate.
    other_stroke : bool
        Start the cycles one revolution after the firing-stroke choice, at the
        other of cylinder 1's two TDCs: for a recording whose choice was a
        guess that other evidence overrules (see
        :mod:`pistonslap.classifiers.crank_maps`). ``firing_method`` then ends in
        ``" (other stroke)"``.

    Returns
    -------
    EnvelopeFeatures

    Raises
    ------
    SignalError, ConfigError, RecordingError
        No tacho pulses, fewer than two cycles, fs mismatch, bad band, ...
    """
    check_choice("firing", firing, FIRING_METHODS)
    spc = check_int("samples_per_cycle", samples_per_cycle, 8)
    nh = check_int("n_harmonics", n_harmonics, 1)
    if nh >= spc / 2:
        raise ConfigError("n_harmonics", n_harmonics, f"< samples_per_cycle/2 = {spc // 2}")
    acc = rec[channel]
    rec["tacho"]  # clear error naming the channels present if it is missing
    if fs_hz is not None and any(c.fs != fs_hz for c in rec.channels.values()):
        from .resample import resample_recording
        rec = resample_recording(rec, fs_hz)
        acc = rec[channel]
    quality = vibration_notes(acc.data, channel)   # refuses a dead sensor's constant channel
    method = firing
    if firing == "auto":
        method = "pressure" if "pressure_1" in rec else ("cam" if "cam" in rec else "vibration")
    evidence = {"pressure": "pressure_1", "cam": "cam"}.get(method)
    names = [channel, "tacho"] + ([evidence] if evidence else [])
    fs = _same_fs(rec, names)
    band = check_band(band_hz, fs)
    x, tacho = _common_span(rec, channel)

    pulses = usable_pulses(tacho, fs, quality)
    if pulses.size < 5:
        raise SignalError(f"tacho: {pulses.size} pulse(s); need at least 5 (two 720-deg cycles)")
    nominal = float(getattr(rec, "speed_rpm", 0.0) or 0.0)
    if nominal > 0:
        # no drift is that large: the tacho is not a once-per-revolution one, or the stated
        # speed is another run's; features made on it would be read at the wrong point
        check_stated_speed(pulses, nominal, rel_tol=SPEED_REFUSED)
    kw = {}
    if evidence:
        # the evidence may cover less (or more) of the run than the vibration (e.g. a combustion
        # analyser's pressure): it tells the stroke from the pulses it covers
        e = rec[evidence].data
        covered = int(np.sum(pulses < (e.size - 1) / fs))
        if covered < 3:
            raise SignalError(f"{evidence}: {e.size} samples cover {covered} tacho pulse(s); need at "
                              f"least 3 (one 720-deg cycle) to tell the firing TDC")
        kw[method] = e
    elif method == "vibration":
        kw["vibration"] = x
        kw["band_hz"] = band
    fp = firing_pulses(pulses, fs, **kw)
    if other_stroke:
        from dataclasses import replace
        fp = replace(fp, times_s=fp.all_pulses_s[1::2].copy(), all_pulses_s=fp.all_pulses_s[1:].copy(),
                     parity=1 - fp.parity, method=fp.method + " (other stroke)")

    env2 = squared_envelope(bandpass(x, fs, band, order))
    if not (np.isfinite(tacho_offset_deg) and -360 < tacho_offset_deg < 360):
        raise ConfigError("tacho_offset_deg", tacho_offset_deg, "a crank angle in (-360, 360) deg")
    ang = angular_resample(env2, fs, fp.all_pulses_s, spc, pulses_per_cycle=2, min_cycles=2,
                           first_pulse_deg=float(tacho_offset_deg) % 720.0)
    mean, std = synchronous_average(ang.cycles)
    amp, ph = two_cycle_harmonics(mean, nh)
    amp_c, ph_c = two_cycle_harmonics(ang.cycles, nh)
    _, _, rpm = speed_from_pulses(fp.all_pulses_s)
    notes = list(quality)
    nominal = float(getattr(rec, "speed_rpm", rpm))
    if nominal > 0 and abs(rpm / nominal - 1) > 0.05:
        notes.append(f"tacho speed {rpm:.1f} rpm differs from the recording's nominal "
                     f"{nominal:.1f} rpm by more than 5%" + pulse_rate_hint(rpm / nominal))
    return EnvelopeFeatures(crank_deg=ang.crank_deg, cycles=ang.cycles, mean=mean, std=std,
                            amplitude=amp, phase_deg=ph, amplitude_cycles=amp_c, phase_cycles=ph_c,
                            speed_rpm=rpm, firing_method=fp.method, ambiguity=fp.ambiguity,
                            band_hz=band, fs=fs, channel=channel, notes=notes)
