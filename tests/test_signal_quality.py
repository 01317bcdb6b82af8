"""Vibration-channel checks: a dead sensor is refused, a clipped one is noted."""
import numpy as np
import pytest

from pistonslap.signal import SignalError, envelope_features
from pistonslap.signal.quality import clipped_fraction, vibration_notes
from pistonslap.signal.synthetic import synthetic_recording


def _sine(n=25600, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 25600.0
    return np.sin(2 * np.pi * 1234.5 * t) + 0.1 * rng.standard_normal(n)


def test_clipped_fraction_tells_a_clipped_signal():
    x = _sine()
    assert clipped_fraction(x) == pytest.approx(2 / x.size)
    c = np.clip(x, -0.8, 0.8)
    frac = clipped_fraction(c)
    # a unit sine (plus noise) exceeds 0.8 in ~40 % of its samples
    assert 0.3 < frac < 0.5
    assert vibration_notes(x) == []
    note = vibration_notes(c, "accel")
    assert len(note) == 1 and "accel" in note[0] and "clipped" in note[0]
    # a short recording's two extremes are no evidence
    assert vibration_notes(x[:100]) == []


def test_a_constant_channel_is_refused_with_its_value():
    with pytest.raises(SignalError, match=r"accel: every sample equals 0.*allowed"):
        vibration_notes(np.zeros(1000), "accel")
    with pytest.raises(SignalError, match="every sample equals 3"):
        vibration_notes(np.full(1000, 3.0), "accel")


def test_envelope_features_refuses_a_dead_sensor_and_notes_clipping():
    rec = synthetic_recording(2000.0, duration_s=0.4, bursts=[(15.0, 4.0)], noise_std=0.5,
                              cam=True, seed=3)
    f = envelope_features(rec)
    assert not any("clipped" in n for n in f.notes)
    x = rec["accel"].data
    m = np.percentile(np.abs(x), 99)
    rec["accel"].data[:] = np.clip(x, -m, m)
    f = envelope_features(rec)
    assert any("clipped" in n for n in f.notes)
    rec["accel"].data[:] = 0.0
    with pytest.raises(SignalError, match="accel: every sample equals 0"):
        envelope_features(rec)
