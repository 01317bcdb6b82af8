"""Recordings brought to another rate: features made at the model's rate."""
import numpy as np
import pytest

from pistonslap.config import ConfigError
from pistonslap.signal import envelope_features
from pistonslap.signal.resample import resample_channel, resample_recording
from pistonslap.signal.synthetic import synthetic_recording


def _rec():
    # a 2 kHz ring plus one at 4.5 kHz, just above the 400-3200 Hz band, where the
    # band-pass skirts of a 12.8 kHz and a 25.6 kHz design differ most
    a = synthetic_recording(2000.0, 0.6, bursts=((15.0, 10.0), (200.0, 4.0)), resonance_hz=2000.0,
                            pressure=True, seed=1)
    b = synthetic_recording(2000.0, 0.6, bursts=((15.0, 30.0), (380.0, 20.0)), resonance_hz=4500.0,
                            noise_std=0.0, pressure=True, seed=2)
    a.channels["accel"].data[:] = a["accel"].data + b["accel"].data
    return a


def test_resample_keeps_a_tone_and_the_length():
    fs = 25600.0
    t = np.arange(2560) / fs
    x = np.sin(2 * np.pi * 1000.0 * t)
    y = resample_channel(x, fs, 12800.0)
    assert y.size == 1280
    np.testing.assert_allclose(y[100:-100], np.sin(2 * np.pi * 1000.0 * t[::2])[100:-100], atol=2e-3)
    np.testing.assert_array_equal(resample_channel(x, fs, fs), x)
    with pytest.raises(ConfigError, match="fs_hz"):
        resample_channel(x, fs, fs * 1.0001237)   # no ratio p/q with q <= 1000


def test_a_slower_copy_gives_the_features_of_the_original_at_its_rate():
    rec = _rec()
    slow = resample_recording(rec, 12800.0)
    assert all(c.fs == 12800.0 for c in slow.channels.values()) and slow.truth is None
    ref = envelope_features(rec)
    same = envelope_features(slow, fs_hz=25600.0)
    own = envelope_features(slow)
    err_same = np.max(np.abs(np.log(same.amplitude[:20] / ref.amplitude[:20])))
    err_own = np.max(np.abs(np.log(own.amplitude[:20] / ref.amplitude[:20])))
    assert err_same < 0.005
    assert err_own > 2 * err_same     # its own 12.8 kHz filter reads them otherwise
    # already at the rate: nothing resampled, the same numbers
    np.testing.assert_array_equal(envelope_features(rec, fs_hz=25600.0).amplitude, ref.amplitude)
