"""Tacho pulses, speed, and the choice of the firing-stroke pulse.

A once-per-revolution tacho at cylinder-1 TDC fires twice per 720-deg
cycle: at the firing TDC and at the gas-exchange TDC. Which of the two
alternating pulse sets starts the cycle (crank 0 deg = firing TDC of
cylinder 1) cannot be told from the tacho alone; :func:`firing_pulses`
decides it from cylinder-1 pressure, a once-per-cycle cam pulse, or, with
neither, from the vibration, and says how sure the choice is.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..config import ConfigError
from ._checks import SignalError, as_signal, check_fs

__all__ = ["tacho_pulses", "check_pulses", "bridge_pulses", "regular_pulses", "usable_pulses",
           "unsteady_speed_note", "STEADY_SPEED_SPREAD", "speed_from_pulses", "check_stated_speed", "FiringPulses",
           "firing_pulses", "GUESSED_FIRING", "firing_guessed", "pulse_rate_hint"]

#: :attr:`FiringPulses.method` values that guess the firing stroke (no pressure or cam told it)
GUESSED_FIRING = ("vibration", "assumed")


def firing_guessed(method: str) -> bool:
    """True when a firing-stroke ``method`` (possibly with a suffix, e.g. ``"vibration (other
    stroke)"``) is a guess rather than read from pressure, a cam or a crank-angle channel."""
    return str(method).split(" ")[0] in GUESSED_FIRING


def tacho_pulses(x, fs: float, threshold: float | None = None, *, hysteresis: float = 0.1) -> np.ndarray:
    """Rising-edge times of a pulse train, with sub-sample (linear) timing.

    Parameters
    ----------
    x : array_like, shape (n,)
        Tacho voltage (any unit).
    fs : float
        Sampling frequency (Hz).
    threshold : float, optional
        Trigger level. Default: midway between the 1st and 99th percentiles
        (between minimum and maximum when pulses are too short for those).
    hysteresis : float
        Schmitt-trigger half width as a fraction of the signal's range: a new
        pulse is armed only after the signal fell below
        ``threshold - hysteresis*range``, so noise on an edge gives one pulse.

    A pulse is the short state: a train that sits high more than 75 % of the
    time (an active-low sensor, normally high with a short low pulse) is timed
    at its falling edges, the start of each pulse.

    Returns
    -------
    times_s : ndarray, shape (n_pulses,)
        Time (s, from the first sample) where each pulse's leading edge crosses
        ``threshold``, linearly interpolated between samples. Sub-sample
        timing needs an edge spread over a sample or more; a one-sample step
        is timed half a sample before its first high sample. A pulse already
        high at the first sample is not counted (its edge is not recorded).

    Raises
    ------
    SignalError
        If the signal is flat, has NaN, or has no rising edge.
    """
    x = as_signal(x, "tacho", min_len=3)
    fs = check_fs(fs)
    lo, hi = np.percentile(x, [1, 99])
    full = float(x.max() - x.min())
    if full <= 0:
        raise SignalError("tacho: the signal is flat; no tacho pulses found")
    if hi - lo < 0.5 * full:
        # pulses shorter than 1% of the time (e.g. one-sample marks): use the extremes
        lo, hi = float(x.min()), float(x.max())
    span = hi - lo
    thr = 0.5 * (lo + hi) if threshold is None else float(threshold)
    if not np.isfinite(thr):
        raise ConfigError("threshold", threshold, "a finite trigger level")
    band = hysteresis * span
    # Schmitt trigger: state +1 above thr+band, -1 below thr-band, held between.
    state = np.zeros(x.size, dtype=np.int8)
    state[x >= thr + band] = 1
    state[x <= thr - band] = -1
    known = np.flatnonzero(state)
    if known.size == 0:
        raise SignalError("tacho: no tacho pulses found (signal never leaves the trigger band)")
    if np.mean(state[known] == 1) > 0.75 and threshold is None:
        # active low: time the pulses' starts (a normal high-going train is never this high;
        # a half-disc's 50 % duty keeps its rising edges)
        return tacho_pulses(-x, fs, None, hysteresis=hysteresis)
    held = state[known]
    rises = known[1:][(held[1:] == 1) & (held[:-1] == -1)]  # armed low, now high
    if rises.size == 0:
        raise SignalError(f"tacho: no tacho pulses found (no rising edge through {thr:g})")
    # exact crossing: last sample pair before each rise that straddles thr
    up = np.flatnonzero((x[:-1] < thr) & (x[1:] >= thr)) + 1
    j = up[np.searchsorted(up, rises, side="right") - 1]
    frac = (thr - x[j - 1]) / (x[j] - x[j - 1])
    return (j - 1 + frac) / fs


def _interval_breaks(dt: np.ndarray, max_jump: float) -> np.ndarray:
    """Indices k of intervals ``dt[k]`` that differ from ``dt[k - 1]`` by more than
    ``1 + max_jump`` either way (a missing or spurious pulse)."""
    ratio = dt[1:] / dt[:-1]
    return np.flatnonzero((ratio > 1 + max_jump) | (ratio < 1 / (1 + max_jump))) + 1


def check_pulses(times_s, *, max_jump: float = 0.5, name: str = "tacho") -> np.ndarray:
    """Validate pulse times: increasing, and no interval jumping by more than ``max_jump``.

    A missing or spurious pulse doubles or halves one interval; an engine
    cannot change speed that much in one revolution, so such a jump is an
    error, not a speed change.

    Returns the times as a float array.
    """
    t = np.asarray(times_s, dtype=float).ravel()
    if t.size == 0:
        raise SignalError(f"{name}: no tacho pulses")
    if not np.all(np.isfinite(t)):
        raise SignalError(f"{name}: pulse times contain NaN")
    if t.size >= 2:
        dt = np.diff(t)
        if np.any(dt <= 0):
            raise SignalError(f"{name}: pulse times are not strictly increasing")
        if dt.size >= 2:
            bad = _interval_breaks(dt, max_jump)
            if bad.size:
                i = int(bad[0])
                raise SignalError(
                    f"{name}: pulse interval jumps from {dt[i - 1] * 1e3:.3f} ms to {dt[i] * 1e3:.3f} ms "
                    f"at t={t[i]:.4f} s (missing or spurious pulse)")
    return t


def _flanking_mean(dt: np.ndarray, before: int, after: int, tol: float) -> float | None:
    """Mean of intervals ``dt[before]`` and ``dt[after]`` when both exist and agree within
    ``tol``; None otherwise (no basis for repairing what lies between them)."""
    if before < 0 or after >= dt.size:
        return None
    a, b = dt[before], dt[after]
    return float(0.5 * (a + b)) if abs(a - b) <= tol * min(a, b) else None


def _split_deviation(dt: np.ndarray, k: int, tol: float) -> float | None:
    """How far ``dt[k] + dt[k + 1]`` is from the intervals either side (relative), when
    it is within ``tol`` of them (one interval split by a spurious pulse); else None."""
    if k + 1 >= dt.size:
        return None
    m = _flanking_mean(dt, k - 1, k + 2, tol)
    if m is None:
        return None
    dev = abs((dt[k] + dt[k + 1]) / m - 1.0)
    return dev if dev <= tol else None


def bridge_pulses(times_s, *, tol: float = 0.15) -> tuple[np.ndarray, str | None]:
    """Fill in isolated missing pulses and drop isolated spurious ones.

    A proximity probe that misses a pulse leaves one interval about two (or
    three) times its neighbours'; a glitch on the line splits one interval in
    two. Only where the intervals either side agree (within ``tol``) is a
    repair made: an interval ``n`` = 2 or 3 times their mean (within
    ``n * tol``) gets ``n - 1`` pulses, spaced graded from the interval before
    to the one after (a steady speed trend carries through); two intervals
    summing to their mean (within ``tol``) lose the pulse between them.
    Anything else (a gap at either end, a speed step, a noisy line) is left
    for :func:`regular_pulses`.

    Parameters
    ----------
    times_s : array_like, shape (n,)
        Pulse times (s), strictly increasing.
    tol : float
        Relative tolerance of the interval tests.

    Returns
    -------
    times : ndarray, shape (m,)
        The pulses with the repairs made (the input when none was needed).
    note : str or None
        Which pulses were filled in or dropped, and where; None when none.
    """
    t = np.asarray(times_s, dtype=float).ravel()
    if t.size < 4 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        return t, None
    filled, dropped = [], []
    k = 0
    while k < t.size - 1:                   # after a repair, look again from the interval before
        dt = np.diff(t)
        dev = _split_deviation(dt, k, tol)
        if dev is not None:
            nxt = _split_deviation(dt, k + 1, tol)
            if nxt is not None and nxt < dev:
                k += 1                      # a glitch just after a pulse: drop the glitch
            dropped.append(float(t[k + 1]))
            t = np.delete(t, k + 1)
            k = max(k - 1, 0)
            continue
        m = _flanking_mean(dt, k - 1, k + 1, tol)
        n = int(round(dt[k] / m)) if m is not None else 0
        if n in (2, 3) and abs(dt[k] / m - n) <= n * tol:
            d = dt[k - 1] + (dt[k + 1] - dt[k - 1]) * np.arange(1, n + 1) / (n + 1)
            new = t[k] + np.cumsum(d * dt[k] / d.sum())[:-1]
            t = np.insert(t, k + 1, new)
            filled.extend(float(x) for x in new)
            k = max(k - 1, 0)
            continue
        k += 1

    def listed(xs):
        return ", ".join(f"{x:.4f}" for x in xs[:5]) + (", ..." if len(xs) > 5 else "")

    parts = []
    if filled:
        parts.append(f"{len(filled)} missing tacho pulse(s) filled in at t={listed(filled)} s "
                     "(an interval 2-3 times the ones either side)")
    if dropped:
        parts.append(f"{len(dropped)} spurious tacho pulse(s) dropped at t={listed(dropped)} s "
                     "(two intervals summing to the ones either side)")
    return t, "; ".join(parts) or None


def regular_pulses(times_s, *, max_jump: float = 0.5, min_pulses: int = 5,
                   name: str = "tacho") -> tuple[np.ndarray, str | None]:
    """Regularly spaced pulses, and a note when pulses were filled in or left out.

    A recording with a missing or spurious pulse (a dropout, a glitch on the
    line) need not be lost: an isolated one is repaired first
    (:func:`bridge_pulses`); past what that repairs, the cycles on either side
    of a break are still sound. Intervals whose ratio to the previous one
    exceeds ``1 + max_jump`` either way break the pulse train (as in
    :func:`check_pulses`); the longest unbroken run is kept.

    Parameters
    ----------
    times_s : array_like, shape (n,)
        Pulse times (s), strictly increasing.
    max_jump : float
        Largest relative change of one interval against the previous.
    min_pulses : int
        Fewest pulses the kept run may have (5 = two 720-deg cycles at one
        pulse per revolution).
    name : str
        Channel name used in messages.

    Returns
    -------
    times : ndarray, shape (m,)
        The kept pulses (all of them when the train is regular).
    note : str or None
        What was left out and why; None when nothing was.

    Raises
    ------
    SignalError
        No run of ``min_pulses`` regular pulses (the message of
        :func:`check_pulses` for the first break).
    """
    t = np.asarray(times_s, dtype=float).ravel()
    try:
        return check_pulses(t, max_jump=max_jump, name=name), None
    except SignalError as err:
        first_error = err
    if t.size < 3 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise first_error
    t, bridged = bridge_pulses(t)
    if bridged:
        try:
            return check_pulses(t, max_jump=max_jump, name=name), bridged
        except SignalError:
            pass
    dt = np.diff(t)
    breaks = _interval_breaks(dt, max_jump)
    starts = np.concatenate(([0], breaks))          # runs of intervals [start, stop)
    stops = np.concatenate((breaks, [dt.size]))
    k = int(np.argmax(stops - starts))
    a, b = int(starts[k]), int(stops[k])            # pulses a..b (b - a intervals)
    if b - a + 1 < min_pulses:
        raise first_error
    kept = t[a:b + 1]
    return kept, ((bridged + "; " if bridged else "") +
                  f"{first_error} - {t.size - kept.size} of {t.size} pulses left out: using the "
                  f"{kept.size} regular pulses from t={kept[0]:.4f} s to t={kept[-1]:.4f} s")


def usable_pulses(x, fs: float, notes: list | None = None) -> np.ndarray:
    """Pulse times (s) of tacho signal ``x``: :func:`tacho_pulses`, then, once there
    are enough for two cycles, :func:`regular_pulses` (a dropout or glitch costs the
    cycles around it, not the recording); its note, if any, is appended to ``notes``."""
    pulses = tacho_pulses(x, fs)
    if pulses.size >= 5:
        pulses, note = regular_pulses(pulses)
        for n in (note, unsteady_speed_note(pulses)):
            if n and notes is not None:
                notes.append(n)
    return pulses


#: Largest spread of the per-cycle mean speed (max - min over the mean) read as a steady point
STEADY_SPEED_SPREAD = 0.05


def unsteady_speed_note(times_s, max_spread: float = STEADY_SPEED_SPREAD) -> str | None:
    """A note when the speed is not steady over the recording, else None.

    The signal chain averages cycles and compares them with a model (or
    networks) at one operating point; a run-up or run-down, or a governor
    hunting, mixes operating points. The per-cycle mean speed (two pulses of a
    once-per-revolution tacho) is compared across the recording: a spread
    (max - min over the mean) above ``max_spread`` is noted.
    """
    t = np.asarray(times_s, dtype=float).ravel()
    if t.size < 5:
        return None
    rpm = 120.0 / (t[2::2] - t[:-2:2])
    spread = float((rpm.max() - rpm.min()) / rpm.mean())
    if spread <= max_spread:
        return None
    trend = "rising" if rpm[-1] > rpm[0] else "falling"
    return (f"speed not steady: the cycle mean speed ranges {rpm.min():.0f}-{rpm.max():.0f} rpm "
            f"({spread:.0%} of its mean, {trend} overall; a steady point is within "
            f"{max_spread:.0%}): cycles at different operating points are averaged together")


def speed_from_pulses(times_s, pulses_per_rev: int = 1):
    """Instantaneous and mean speed from pulse times.

    Returns
    -------
    t_mid_s : ndarray, shape (n_pulses-1,)
        Mid-times of the intervals (s).
    rpm : ndarray, shape (n_pulses-1,)
        Speed over each interval (rev/min).
    mean_rpm : float
        Revolutions counted over the whole pulse span divided by its duration.
    """
    t = check_pulses(times_s)
    if t.size < 2:
        raise SignalError("tacho: need at least two pulses for a speed")
    dt = np.diff(t)
    rpm = 60.0 / (dt * pulses_per_rev)
    mean = 60.0 * (t.size - 1) / pulses_per_rev / (t[-1] - t[0])
    return 0.5 * (t[1:] + t[:-1]), rpm, float(mean)


def check_stated_speed(times_s, speed_rpm: float, *, rel_tol: float = 0.05, pulses_per_rev: int = 1) -> float:
    """The tacho's mean speed (rev/min); raises :class:`SignalError` when it is more than
    ``rel_tol`` away from the recording's stated ``speed_rpm``.

    Models are simulated (and networks chosen) at the stated speed, so a file whose
    metadata names another operating point than the engine ran at would be compared
    with the wrong one; a few per cent of speed drift is normal.
    """
    _, _, mean = speed_from_pulses(times_s, pulses_per_rev)
    if not abs(mean / float(speed_rpm) - 1.0) <= rel_tol:
        raise SignalError(f"speed_rpm = {float(speed_rpm):g} but the tacho reads {mean:.1f} rpm "
                          f"(mean over {np.asarray(times_s).size - 1} revolutions); allowed: within "
                          f"{rel_tol:.0%} of the tacho (fix the file's speed_rpm or its tacho channel)"
                          + pulse_rate_hint(mean / float(speed_rpm)))
    return mean


def pulse_rate_hint(ratio: float) -> str:
    """A hint when the tacho's speed is half, twice (within 10 %) or a whole multiple of
    three or more (within 5 %) times the stated one, else "".

    The format's tacho gives one pulse per revolution; a camshaft sensor gives
    one per engine cycle (half the speed), a two-tooth wheel two per revolution,
    a trigger wheel or encoder many.
    """
    if abs(ratio - 0.5) <= 0.05:
        return ("; it reads half the stated speed: one pulse per engine cycle (a camshaft sensor)? "
                "The tacho must give one per revolution at cylinder-1 TDC; a once-per-cycle pulse "
                "at firing TDC belongs in a 'cam' channel beside it")
    if abs(ratio - 2.0) <= 0.2:
        return ("; it reads twice the stated speed: two pulses per revolution? The tacho must give "
                "one per revolution at cylinder-1 TDC")
    if ratio >= 2.5 and abs(ratio - round(ratio)) <= 0.05 * ratio:
        # a 60-2 trigger wheel reads 60 (its two missing teeth are filled in as dropouts)
        return (f"; it reads {round(ratio)} times the stated speed: a toothed wheel or an encoder "
                f"({round(ratio)} pulses per revolution; a 60-2 crank wheel reads 60)? The tacho must "
                "give one pulse per revolution at cylinder-1 TDC (e.g. the wheel's gap, moved to TDC)")
    return ""


@dataclass(frozen=True)
class FiringPulses:
    """Which tacho pulses are cylinder-1 firing TDC.

    Attributes
    ----------
    times_s : ndarray
        Firing-stroke pulse times (s): one per 720-deg cycle, each at crank 0.
    all_pulses_s : ndarray
        All once-per-revolution pulses from ``times_s[0]`` on (cycle starts
        and the exchange-TDC pulses in between, alternating).
    parity : int
        0 or 1: index of the first firing pulse in the original pulse list.
    method : str
        ``"pressure"``, ``"cam"``, ``"vibration"`` or ``"assumed"``.
    ratio : float
        Evidence strength: chosen parity's statistic over the other's
        (inf when a cam pulse decided unanimously; 1 means no evidence).
    ambiguity : str
        Plain statement of what the choice rests on and what happens if wrong.
    """

    times_s: np.ndarray
    all_pulses_s: np.ndarray
    parity: int
    method: str
    ratio: float
    ambiguity: str
    details: dict = field(default_factory=dict)


def _window_mean(y: np.ndarray, fs: float, pulses: np.ndarray, dt_rev: np.ndarray,
                 window_rev: tuple[float, float]) -> np.ndarray:
    """Mean of ``y`` over a window of each pulse, in fractions of a revolution."""
    out = np.full(pulses.size, np.nan)
    for i, (t0, d) in enumerate(zip(pulses, dt_rev)):
        a = int(np.floor((t0 + window_rev[0] * d) * fs))
        b = int(np.ceil((t0 + window_rev[1] * d) * fs))
        a, b = max(a, 0), min(b, y.size)
        if b > a:
            out[i] = y[a:b].mean()
    return out


def _parity_stats(y, fs, pulses, window_rev):
    dt = np.diff(pulses)
    dt = np.append(dt, dt[-1]) if dt.size else np.array([0.0])
    m = _window_mean(y, fs, pulses, dt, window_rev)
    s0 = np.nanmean(m[0::2]) if np.any(np.isfinite(m[0::2])) else np.nan
    s1 = np.nanmean(m[1::2]) if np.any(np.isfinite(m[1::2])) else np.nan
    return s0, s1


def firing_pulses(pulse_times_s, fs: float, *, pressure=None, cam=None, vibration=None,
                  cam_threshold: float | None = None, cam_offset_deg: float = 0.0,
                  band_hz=(400.0, 3200.0), vibration_window_deg=(0.0, 60.0),
                  min_ratio: float = 1.2) -> FiringPulses:
    """Choose the firing-stroke pulses out of a once-per-revolution tacho.

    The first evidence given is used, in this order: ``pressure`` (cylinder-1
    pressure; the firing TDC is where it is high, as in the seed), ``cam``
    (a once-per-cycle pulse channel), ``vibration`` (block acceleration; the
    revolution whose first 60 deg carry more band-pass envelope energy is
    taken as cylinder-1 firing, which assumes the sensor is nearer cylinder 1
    than its 360-deg twin, as in the seed's set-up). With none, the first
    pulse is assumed to be firing and the result says so.

    Parameters
    ----------
    pulse_times_s : array_like, shape (n_pulses,)
        Once-per-revolution pulse times at cylinder-1 TDC (s).
    fs : float
        Sampling frequency (Hz) of ``pressure``, ``cam`` and ``vibration``.
    pressure, cam, vibration : array_like, shape (n,), optional
        Sampled from t = 0 at ``fs``.
    cam_threshold : float, optional
        Trigger level of the cam channel (default: midway).
    cam_offset_deg : float
        Crank angle (deg) at which the cam pulse occurs relative to
        cylinder-1 firing TDC (0 = at firing TDC).
    band_hz : (float, float)
        Band for the vibration evidence (Hz).
    vibration_window_deg : (float, float)
        Crank window after each pulse compared between the two parities.
    min_ratio : float
        Below this evidence ratio the choice is reported as ambiguous.

    Returns
    -------
    FiringPulses
    """
    fs = check_fs(fs)
    t = check_pulses(pulse_times_s)
    if t.size < 3:
        raise SignalError(f"tacho: {t.size} pulses; need at least 3 (one full 720-deg cycle)")
    details: dict = {}
    if pressure is not None:
        p = as_signal(pressure, "pressure_1", min_len=3)
        # pressure around TDC: +-30 deg of crank = +-1/12 revolution
        s0, s1 = _parity_stats(p, fs, t, (-1 / 12, 1 / 12))
        base = np.percentile(p, 5)
        a0, a1 = s0 - base, s1 - base
        parity = 0 if a0 >= a1 else 1
        hi, lo = max(a0, a1), min(a0, a1)
        ratio = float(hi / lo) if lo > 0 else float("inf")
        details = {"pressure_near_even_Pa": float(s0), "pressure_near_odd_Pa": float(s1)}
        method = "pressure"
        if ratio >= min_ratio:
            how = "with none at the other TDC" if not np.isfinite(ratio) else f"{ratio:.3g}x the other TDC's"
            amb = (f"firing TDC chosen from cylinder-1 pressure (near-TDC pressure above its floor "
                   f"{how}); unambiguous")
        else:
            amb = (f"AMBIGUOUS: cylinder-1 pressure is nearly equal at both TDCs (ratio {ratio:.3g}); "
                   "a motored or misfiring cylinder 1 cannot mark the firing stroke")
    elif cam is not None:
        c = as_signal(cam, "cam", min_len=3)
        ct = tacho_pulses(c, fs, cam_threshold) - cam_offset_deg / 720.0 * 2 * np.median(np.diff(t))
        idx = np.clip(np.searchsorted(t, ct), 1, t.size - 1)
        nearest = np.where(np.abs(t[idx] - ct) < np.abs(t[idx - 1] - ct), idx, idx - 1)
        votes = np.bincount(nearest % 2, minlength=2)
        parity = int(np.argmax(votes))
        ratio = float(votes[parity] / votes[1 - parity]) if votes[1 - parity] else float("inf")
        details = {"cam_pulses": int(ct.size), "votes_even_odd": votes.tolist()}
        method = "cam"
        if votes[1 - parity] == 0:
            amb = f"firing TDC chosen from {ct.size} cam pulses, all agreeing; unambiguous"
        else:
            amb = (f"AMBIGUOUS: cam pulses disagree ({votes.tolist()} even/odd votes); "
                   "check the cam channel and cam_offset_deg")
    elif vibration is not None:
        from .envelope import bandpass, squared_envelope
        v = as_signal(vibration, "vibration", min_len=3)
        e = squared_envelope(bandpass(v, fs, band_hz))
        w = (vibration_window_deg[0] / 360.0, vibration_window_deg[1] / 360.0)
        s0, s1 = _parity_stats(e, fs, t, w)
        parity = 0 if s0 >= s1 else 1
        hi, lo = max(s0, s1), min(s0, s1)
        ratio = float(hi / lo) if lo > 0 else float("inf")
        details = {"envelope_after_even": float(s0), "envelope_after_odd": float(s1)}
        method = "vibration"
        tail = ("if the sensor is nearer cylinder 4, or cylinder 4 slaps harder, or a slap rings "
                "louder after the gas-exchange TDC (high speed), the cycle is off by 360 deg: "
                "cylinders 1<->4 and 3<->2 swap and odd-harmonic phases flip by 180 deg")
        if ratio >= min_ratio:
            how = "far above" if not np.isfinite(ratio) else f"{ratio:.3g}x"
            amb = (f"firing TDC inferred from vibration only (envelope after the chosen TDC {how} "
                   f"the other); assumes the sensor is nearest cylinder 1; {tail}")
        else:
            amb = (f"AMBIGUOUS: vibration after both TDCs is similar (ratio {ratio:.3g}); "
                   f"the firing TDC is a guess; {tail}")
    else:
        parity, ratio, method = 0, 1.0, "assumed"
        amb = ("AMBIGUOUS: no pressure, cam or vibration evidence; the first tacho pulse is assumed to be "
               "firing TDC (50% chance of a 360-deg error)")
    allp = t[parity:]
    return FiringPulses(times_s=allp[0::2].copy(), all_pulses_s=allp.copy(), parity=parity,
                        method=method, ratio=ratio, ambiguity=amb, details=details)
