"""envelope_features on synthetic recordings with known burst angles."""
import numpy as np
import pytest

from pistonslap.config import ConfigError
from pistonslap.recording import Channel, Recording, RecordingError
from pistonslap.signal import SignalError, envelope_features
from pistonslap.signal.synthetic import synthetic_recording


def _wrap(d):
    return (np.asarray(d) + 180.0) % 360.0 - 180.0


@pytest.mark.parametrize("evidence,start", [("pressure", 100.0), ("pressure", 400.0), ("cam", 100.0),
                                            ("cam", 400.0), ("vibration", 100.0), ("vibration", 400.0)])
def test_burst_crank_angle_is_recovered_whatever_the_first_pulse(evidence, start):
    """The first tacho pulse is the exchange TDC (start 100) or the firing TDC (start 400)."""
    rec = synthetic_recording(2000.0, 1.0, bursts=((15.0, 10.0), (375.0, 3.0)), start_deg=start,
                              pressure=evidence == "pressure", cam=evidence == "cam", seed=1)
    f = envelope_features(rec)
    assert f.firing_method == evidence
    assert f.crank_deg.shape == f.mean.shape == f.std.shape == (1440,)
    assert f.crank_deg[0] == 0 and f.crank_deg[-1] == pytest.approx(720 - 0.5)
    assert f.n_cycles >= 14 and f.cycles.shape == (f.n_cycles, 1440)
    assert abs(f.crank_deg[np.argmax(f.mean)] - 15.0) <= 0.5
    assert f.speed_rpm == pytest.approx(2000.0, rel=1e-4)
    assert f.amplitude.shape == f.phase_deg.shape == (40,)
    assert f.amplitude_cycles.shape == f.phase_cycles.shape == (f.n_cycles, 40)
    assert "AMBIGUOUS" not in f.ambiguity
    if evidence == "vibration":
        assert "sensor is nearest cylinder 1" in f.ambiguity


def test_quarter_cycle_move_steps_harmonic_phases_by_90k():
    """A burst moved by 180 deg of crank (a quarter cycle) steps harmonic k by -90k deg."""
    kw = dict(speed_rpm=1500.0, duration_s=1.2, pressure=True, noise_std=0.05, seed=2)
    a = envelope_features(synthetic_recording(bursts=((20.0, 8.0),), **kw))
    b = envelope_features(synthetic_recording(bursts=((200.0, 8.0),), **kw))
    for k in range(1, 9):
        assert _wrap(b.phase_deg[k - 1] - a.phase_deg[k - 1] + 90.0 * k) == pytest.approx(0, abs=1.0)
    # and the absolute phase: a burst symmetric about 20 deg has phase -k*20/2 deg
    assert np.allclose(_wrap(a.phase_deg[:8] + 10.0 * np.arange(1, 9)), 0, atol=1.0)
    # the harmonic-4 phase (firing frequency) is the same after the move
    assert abs(_wrap(b.phase_deg[3] - a.phase_deg[3])) < 1.0


def test_cycle_scatter_is_the_noise_floor():
    quiet = envelope_features(synthetic_recording(2000.0, 1.0, noise_std=0.02, seed=3, pressure=True))
    noisy = envelope_features(synthetic_recording(2000.0, 1.0, noise_std=0.02, seed=3, pressure=True,
                                                  amplitude_jitter=0.2))
    # jittered bursts: per-cycle harmonic amplitudes scatter ~ 2 x 20% (squared envelope)
    rel_q = quiet.amplitude_std[:10] / quiet.amplitude[:10]
    rel_n = noisy.amplitude_std[:10] / noisy.amplitude[:10]
    assert np.all(rel_q < 0.05) and np.all(rel_n > 0.2)
    assert noisy.std.max() > 5 * quiet.std.max()
    d = noisy.to_dict()
    assert d["n_cycles"] == noisy.n_cycles and len(d["amplitude"]) == 40 and "cycles" not in d


def test_without_evidence_the_ambiguity_is_stated():
    rec = synthetic_recording(2000.0, 1.0, bursts=((200.0, 5.0), (560.0, 5.0)), seed=4)
    f = envelope_features(rec)  # nothing in the first 60 deg after either TDC
    assert f.firing_method == "vibration" and f.ambiguity.startswith("AMBIGUOUS")
    g = envelope_features(rec, firing="assumed")
    assert g.firing_method == "assumed" and "AMBIGUOUS" in g.ambiguity


def test_speed_off_nominal_is_noted_and_far_off_refused():
    rec = synthetic_recording(2000.0, 1.0, pressure=True)
    rec.speed_rpm = 2300.0                       # 13 % off: noted (drift, a loose label)
    f = envelope_features(rec)
    assert f.notes and "differs" in f.notes[0]
    rec.speed_rpm = 3000.0                       # 33 % off: no drift; the wrong operating point
    with pytest.raises(SignalError, match=r"speed_rpm = 3000 but the tacho reads 200\d\.\d rpm .*"
                                          r"allowed: within 30% of the tacho"):
        envelope_features(rec)


def test_bad_recordings_get_clear_errors():
    good = synthetic_recording(2000.0, 1.0, pressure=True)
    # no tacho channel
    rec = Recording(2000.0, 80.0, "x", "simulation", {"accel": good["accel"]})
    with pytest.raises(RecordingError, match="no channel 'tacho'"):
        envelope_features(rec)
    # flat tacho: no pulses
    flat = Channel(np.zeros(good["accel"].data.size), good["accel"].fs, "V", "tacho")
    rec = Recording(2000.0, 80.0, "x", "simulation", {"accel": good["accel"], "tacho": flat})
    with pytest.raises(SignalError, match="no tacho pulses"):
        envelope_features(rec)
    # fs mismatch between channels
    t2 = Channel(good["tacho"].data, 2 * good["tacho"].fs, "V", "tacho")
    rec = Recording(2000.0, 80.0, "x", "simulation", {"accel": good["accel"], "tacho": t2})
    with pytest.raises(SignalError, match="fs mismatch"):
        envelope_features(rec)
    # fewer than two cycles (0.1 s at 2000 rpm = 1.67 rev)
    short = synthetic_recording(2000.0, 0.1)
    with pytest.raises(SignalError, match="need at least"):
        envelope_features(short, firing="assumed")
    # NaN samples never reach the chain: the recording refuses them
    with pytest.raises(RecordingError, match="NaN"):
        Recording(2000.0, 80.0, "x", "simulation",
                  {"accel": Channel(np.r_[good["accel"].data[:-1], np.nan], 25600.0, "m/s^2", "acceleration")})
    # options
    with pytest.raises(ConfigError, match="band_hz"):
        envelope_features(good, band_hz=(400, 13000))
    with pytest.raises(ConfigError, match="firing"):
        envelope_features(good, firing="guess")
    with pytest.raises(ConfigError, match="n_harmonics"):
        envelope_features(good, samples_per_cycle=64, n_harmonics=40)


def test_round_trip_through_hdf5(tmp_path):
    rec = synthetic_recording(1500.0, 1.0, cam=True, seed=6)
    path = rec.write(tmp_path / "r.h5")
    f1 = envelope_features(rec)
    f2 = envelope_features(Recording.read(path))
    np.testing.assert_allclose(f1.mean, f2.mean)
    assert f2.firing_method == "cam"


@pytest.mark.parametrize("offset", [-25.0, 40.0])
def test_tacho_offset_is_taken_out(offset):
    rec = synthetic_recording(2000.0, 1.2, bursts=((15.0, 10.0),), pressure=True, tacho_offset_deg=offset, seed=8)
    naive = envelope_features(rec)
    f = envelope_features(rec, tacho_offset_deg=offset)
    assert abs(f.crank_deg[np.argmax(f.mean)] - 15.0) <= 0.5
    assert abs(naive.crank_deg[np.argmax(naive.mean)] - (15.0 - offset) % 720) <= 0.5
    with pytest.raises(ConfigError, match="tacho_offset_deg"):
        envelope_features(rec, tacho_offset_deg=400.0)


def test_isolated_missing_and_spurious_tacho_pulses_are_repaired():
    from pistonslap.signal.tacho import bridge_pulses, regular_pulses
    t = np.arange(20) * 0.03 * (1 + 0.002 * np.arange(20))    # speeding up slightly
    kept, note = regular_pulses(t)
    assert note is None and np.array_equal(kept, t)
    for gone in ([6], [6, 7], [3, 9, 15]):                     # dropouts, one and two in a row
        kept, note = regular_pulses(np.delete(t, gone))
        np.testing.assert_allclose(kept, t, atol=1e-5)          # placed by the graded intervals
        assert f"{len(gone)} missing tacho pulse(s) filled in" in note
    for glitch in (0.435, t[5] + 0.0005, t[5] - 0.0005):       # mid-interval; a double trigger either side
        kept, note = regular_pulses(np.sort(np.r_[t, glitch]))
        np.testing.assert_allclose(kept, t, atol=1e-12)
        assert "1 spurious tacho pulse(s) dropped" in note
    # no repair without regular intervals either side: a gap at the very start stays a break
    assert bridge_pulses(np.delete(t, 1)) == (pytest.approx(np.delete(t, 1)), None)


def test_regular_pulses_keeps_the_longest_clean_run():
    from pistonslap.signal.tacho import regular_pulses
    t = np.arange(20) * 0.03
    missing = np.delete(t, 1)                 # a dropout at the start: nothing to place it by
    kept, note = regular_pulses(missing)
    assert np.array_equal(kept, t[2:]) and "1 of 19 pulses left out" in note
    step = np.r_[t[:13], t[12] + 0.017 * np.arange(1, 8)]     # a speed step no engine makes
    kept, note = regular_pulses(step)
    assert np.array_equal(kept, t[:13]) and "missing or spurious" in note
    with pytest.raises(SignalError, match="missing or spurious"):
        regular_pulses(np.cumsum([0.03, 0.012] * 10))   # a chattering line: no run of 5 regular pulses


def test_a_dropped_tacho_pulse_is_filled_in_and_a_gap_costs_its_cycles_not_the_recording():
    from pistonslap.signal.tacho import tacho_pulses
    rec = synthetic_recording(2000.0, 1.0, bursts=[(15.0, 4.0)], noise_std=0.5, cam=True, seed=5)
    clean = envelope_features(rec)
    ch = rec["tacho"]
    data = ch.data.copy()
    p = tacho_pulses(ch.data, ch.fs)
    k = int(round(p[-4] * ch.fs))             # blank one pulse near the end: filled in
    ch.data[k - int(0.002 * ch.fs):k + int(0.010 * ch.fs)] = ch.data.min()   # the whole pulse
    f = envelope_features(rec)
    assert any("1 missing tacho pulse(s) filled in" in n for n in f.notes)
    assert f.cycles.shape[0] == clean.cycles.shape[0]
    np.testing.assert_allclose(f.amplitude[:4], clean.amplitude[:4], rtol=0.02)
    # a rig-length recording (three cycles): one pulse missing mid-run used to stop it
    short = synthetic_recording(2000.0, 0.25, bursts=[(15.0, 4.0)], noise_std=0.5, cam=True, seed=5)
    ref = envelope_features(short)
    sc = short["tacho"]
    k = int(round(tacho_pulses(sc.data, sc.fs)[3] * sc.fs))
    sc.data[k - int(0.002 * sc.fs):k + int(0.010 * sc.fs)] = sc.data.min()
    g = envelope_features(short)
    assert g.cycles.shape[0] == ref.cycles.shape[0] >= 3
    np.testing.assert_allclose(g.amplitude[:4], ref.amplitude[:4], rtol=0.02)
    ch.data[:] = data                         # four pulses in a row: a gap, its cycles go
    for q in p[-6:-2]:
        k = int(round(q * ch.fs))
        ch.data[k - int(0.002 * ch.fs):k + int(0.010 * ch.fs)] = ch.data.min()
    f = envelope_features(rec)
    assert any("pulses left out" in n for n in f.notes)
    assert f.cycles.shape[0] < clean.cycles.shape[0]
    # the cycles kept are the clean recording's own: the first harmonics agree closely
    np.testing.assert_allclose(f.amplitude[:4], clean.amplitude[:4], rtol=0.15)


def test_a_tacho_at_half_twice_or_many_times_the_stated_speed_is_named():
    from pistonslap.signal.tacho import check_stated_speed
    per_rev = np.arange(20) * 0.03          # 2000 rpm
    assert check_stated_speed(per_rev, 2000.0) == pytest.approx(2000.0)
    with pytest.raises(SignalError, match="half the stated speed: one pulse per engine cycle"):
        check_stated_speed(per_rev[::2], 2000.0)
    with pytest.raises(SignalError, match="twice the stated speed: two pulses per revolution"):
        check_stated_speed(np.arange(40) * 0.015, 2000.0)
    # a 60-2 crank trigger wheel: 58 teeth a revolution, the gap of two filled in as dropouts
    from pistonslap.signal.tacho import regular_pulses
    teeth = np.array([r * 0.03 + k * 0.0005 for r in range(6) for k in range(60) if k < 58])
    wheel, note = regular_pulses(teeth)
    assert wheel.size == 6 * 60 - 2 and "filled in" in note
    with pytest.raises(SignalError, match="60 times the stated speed: a toothed wheel or an encoder"):
        check_stated_speed(wheel, 2000.0)
    with pytest.raises(SignalError) as e:
        check_stated_speed(per_rev, 2300.0)          # just off: no hint
    assert "half" not in str(e.value) and "twice" not in str(e.value)


def test_a_pressure_channel_at_another_rate_or_shorter_still_tells_the_stroke():
    import dataclasses

    from scipy.signal import resample_poly
    rec = synthetic_recording(2000.0, duration_s=0.5, bursts=[(40.0, 3.0), (400.0, 1.0)],
                              noise_std=0.3, pressure=True, seed=3, load_Nm=80.0)
    ref = envelope_features(rec)
    assert ref.firing_method == "pressure"
    a, t, p = rec["accel"], rec["tacho"], rec["pressure_1"]
    # pressure at half the rate, vibration and tacho one sample shorter than it once resampled
    slow = dataclasses.replace(rec, channels={
        "accel": dataclasses.replace(a, data=a.data[:-1]), "tacho": dataclasses.replace(t, data=t.data[:-1]),
        "pressure_1": dataclasses.replace(p, data=resample_poly(p.data, 1, 2), fs=p.fs / 2)})
    f = envelope_features(slow, fs_hz=a.fs)
    assert f.firing_method == "pressure"
    np.testing.assert_allclose(f.phase_deg[:6], ref.phase_deg[:6], atol=1.0)
    # pressure over the first 40 % of the run only
    short = dataclasses.replace(rec, channels={**rec.channels, "pressure_1": dataclasses.replace(
        p, data=p.data[:int(0.4 * p.data.size)])})
    f = envelope_features(short)
    np.testing.assert_allclose(f.amplitude, ref.amplitude)
    np.testing.assert_allclose(f.phase_deg, ref.phase_deg)
    # too short to tell, and a tacho that does not cover the vibration: named
    tiny = dataclasses.replace(rec, channels={**rec.channels, "pressure_1": dataclasses.replace(
        p, data=p.data[:int(0.02 * p.fs)])})
    with pytest.raises(SignalError, match=r"pressure_1: 512 samples cover 0 tacho pulse\(s\); need at least 3"):
        envelope_features(tiny)
    cut = dataclasses.replace(rec, channels={**rec.channels, "tacho": dataclasses.replace(
        t, data=t.data[:-100])})
    with pytest.raises(SignalError, match="channels differ in length accel=12800, tacho=12700"):
        envelope_features(cut)


def test_a_run_up_is_noted_as_not_a_steady_operating_point():
    from pistonslap.signal.tacho import unsteady_speed_note
    steady = envelope_features(synthetic_recording(2000.0, 2.0, slope_rpm_per_s=20.0, seed=1))
    assert not any("not steady" in n for n in steady.notes)
    runup = envelope_features(synthetic_recording(2000.0, 2.0, slope_rpm_per_s=300.0, seed=1))
    note = next(n for n in runup.notes if "not steady" in n)
    assert "rising" in note and "2015-2580 rpm" in note
    t = np.cumsum(np.full(12, 0.03))
    assert unsteady_speed_note(t) is None and "falling" in unsteady_speed_note(t * (1 + 0.01 * np.arange(12)))
