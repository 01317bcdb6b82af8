"""Two-cycle harmonics: the seed's Figures 11-12 and the amplitude/phase convention."""
import numpy as np
import pytest

from pistonslap.config import ConfigError
from pistonslap.signal import SignalError, impulse_train, two_cycle_coefficients, two_cycle_harmonics


def _wrap(d):
    return (np.asarray(d) + 180.0) % 360.0 - 180.0


def test_quarter_cycle_shifts_step_phases_by_90_180_270_360():
    """Signals 1-3 of Fig. 11 (period 800, shifts 0/200/400): Fig. 12's steps."""
    sig = [impulse_train(800, s, 2) for s in (0, 200, 400)]
    amp, ph = two_cycle_harmonics(np.array([x[:800] for x in sig]), 5)
    assert np.allclose(amp, amp[0, 0])  # a unit impulse: all harmonics equal
    for k in range(1, 5):
        step = ph[1, k - 1] - ph[0, k - 1]
        step2 = ph[2, k - 1] - ph[1, k - 1]
        # a delay lags the phase: harmonic k steps by 90*k deg (mod 360)
        assert _wrap(step + 90.0 * k) == pytest.approx(0, abs=1e-9)
        assert _wrap(step2 + 90.0 * k) == pytest.approx(0, abs=1e-9)
    # harmonic 2: signals 1 and 3 coincide; harmonic 4: all three coincide
    assert _wrap(ph[2, 1] - ph[0, 1]) == pytest.approx(0, abs=1e-9)
    assert np.ptp(ph[:, 3]) == pytest.approx(0, abs=1e-9)
    # harmonic 1: 90 deg apart, three distinct directions
    assert abs(_wrap(ph[1, 0] - ph[0, 0])) == pytest.approx(90)


def test_two_period_lines_equal_the_seed_matlab_convention():
    """Harmonic k is line 2k of the two-period FFT (MATLAB ACC(2k+1)), scaled to amplitude."""
    rng = np.random.default_rng(1)
    x = rng.random(720)
    c = two_cycle_coefficients(x, 10)
    acc = np.fft.fft(np.concatenate([x, x]))
    for k in range(1, 11):
        assert c[k - 1] == pytest.approx(acc[2 * k] * 2 / 1440)
        assert abs(acc[2 * k - 1]) < 1e-9  # odd lines of an exact repeat vanish


def test_cosine_gives_its_amplitude_and_phase():
    n = 1440
    theta = np.arange(n) * 720.0 / n
    x = 2.0 + 3.0 * np.cos(np.deg2rad(5 * theta / 2) + np.deg2rad(40)) + 0.5 * np.cos(np.deg2rad(theta / 2))
    amp, ph = two_cycle_harmonics(x, 8)
    assert amp[4] == pytest.approx(3.0) and ph[4] == pytest.approx(40.0)
    assert amp[0] == pytest.approx(0.5) and ph[0] == pytest.approx(0.0, abs=1e-9)
    assert np.all(np.delete(amp, [0, 4]) < 1e-12)


def test_bad_input():
    with pytest.raises(SignalError, match="samples per cycle"):
        two_cycle_harmonics(np.ones(60), 40)
    with pytest.raises(SignalError, match="NaN"):
        two_cycle_harmonics(np.array([1.0, np.nan] * 100), 4)
    with pytest.raises(ConfigError):
        two_cycle_harmonics(np.ones(100), 0)
