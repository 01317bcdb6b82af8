"""Fast kurtogram: against Antoni's MATLAB output, and on synthetic bursts."""
from pathlib import Path

import numpy as np
import pytest

from pistonslap.config import ConfigError
from pistonslap.signal import SignalError, band_envelope, fast_kurtogram, kurtogram_levels

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
KURT = DATA / "kurtogram"


@pytest.fixture(scope="module")
def voie1():
    if not (KURT / "VOIE1.MAT").is_file() or not (KURT / "matlab_grid.np").is_file():
        pytest.skip(f"reference data not found in {KURT} (../shared/data beside the checkout)")
    import scipy.io as sio
    x = sio.loadmat(KURT / "VOIE1.MAT")["v1"].ravel()
    grid = np.fromfile(KURT / "matlab_grid.np").reshape(16, 768)
    return x, grid


def test_grid_matches_antoni_matlab(voie1):
    x, ref = voie1
    r = fast_kurtogram(x, 100.0, 8)
    assert r.grid.shape == ref.shape == (16, 768)
    err = np.abs(r.grid - ref)
    assert err.max() < 3e-3
    # the differences grow with level; up to level 6 they are far smaller
    assert err[:12].max() < 3e-4


def test_pick_matches_antoni_matlab(voie1):
    x, _ = voie1
    r = fast_kurtogram(x, 100.0, 8)
    assert r.kmax == pytest.approx(4.523, abs=5e-4)
    assert r.level == 6.0
    assert r.fc_hz == pytest.approx(1.953, abs=5e-4)
    assert r.bandwidth_hz == pytest.approx(0.781, abs=5e-4)
    lo, hi = r.band_hz
    assert lo == pytest.approx(r.fc_hz - r.bandwidth_hz / 2) and hi == pytest.approx(r.fc_hz + r.bandwidth_hz / 2)
    # the complex envelope of the picked band is the decimated subband
    assert r.decimation == 2 ** 6
    assert r.envelope.size == pytest.approx(x.size / 64, abs=2)


def test_levels_row_labels():
    np.testing.assert_allclose(kurtogram_levels(3), [0, 1, np.log2(3), 2, 1 + np.log2(3), 3])


@pytest.mark.parametrize("f_res", [1500.0, 4700.0, 9300.0])
def test_burst_band_is_found_at_its_frequency(f_res):
    """Bursts ringing at f_res under noise: the pick's band holds f_res, its envelope the bursts."""
    fs, n = 25600.0, 2 ** 15
    rng = np.random.default_rng(3)
    t = np.arange(n) / fs
    x = 0.5 * rng.standard_normal(n)
    starts = np.arange(0.01, t[-1] - 0.01, 0.05)
    for t0 in starts:
        m = t >= t0
        x[m] += 4 * np.exp(-(t[m] - t0) / 6e-4) * np.sin(2 * np.pi * f_res * (t[m] - t0))
    r = fast_kurtogram(x, fs, 6)
    lo, hi = r.band_hz
    assert lo - 0.25 * r.bandwidth_hz <= f_res <= hi + 0.25 * r.bandwidth_hz
    assert r.level > 0 and r.kmax > 3
    env = np.abs(r.envelope) ** 2
    te = r.envelope_time_s  # the tree's filter delay removed
    # the envelope peaks just after each burst starts (decay time 0.6 ms)
    peaks = [te[np.argmax(np.where((te > t0 - 0.01) & (te < t0 + 0.02), env, 0))] - t0 for t0 in starts[1:-1]]
    assert -0.5e-3 < np.median(peaks) < 1.5e-3 + r.decimation / fs


def test_band_envelope_of_a_tone_lands_in_its_band():
    fs, n = 1000.0, 2 ** 14
    t = np.arange(n) / fs
    x = np.cos(2 * np.pi * 300.0 * t)
    power = lambda e: np.mean(np.abs(e[60:-60]) ** 2)  # noqa: E731
    e_in, d = band_envelope(x, fs, 2.0, 312.5)     # level 2: 4 bands of 125 Hz; 250-375 Hz
    e_out, _ = band_envelope(x, fs, 2.0, 62.5)     # 0-125 Hz
    assert d == 4 and power(e_in) > 1e3 * power(e_out)
    lev3 = 2 + np.log2(3)                          # thirds of level 2: 41.7 Hz bands
    e_mid, d3 = band_envelope(x, fs, lev3, 312.5)  # 291.7-333.3 Hz holds the tone
    e_lo, _ = band_envelope(x, fs, lev3, 375.0)    # 333.3-375 Hz
    assert d3 == 12 and power(e_mid) > 10 * power(e_lo)
    # a tone's envelope is flat
    assert np.std(np.abs(e_mid[60:-60])) < 0.05 * np.mean(np.abs(e_mid[60:-60]))


def test_bad_input_is_refused():
    x = np.random.default_rng(0).standard_normal(4096)
    with pytest.raises(SignalError, match="too deep"):
        fast_kurtogram(x, 1000.0, 8)
    y = x.copy()
    y[10] = np.nan
    with pytest.raises(SignalError, match="NaN"):
        fast_kurtogram(y, 1000.0, 3)
    with pytest.raises(ConfigError, match="fs"):
        fast_kurtogram(x, -1.0, 3)
    with pytest.raises(ConfigError, match="nlevel"):
        fast_kurtogram(x, 1000.0, 0)


def test_band_envelope_reproduces_every_grid_cell():
    """The envelope path (walk down the tree) and the grid (breadth-first) agree cell by cell."""
    from pistonslap.signal.kurtogram import _kurt
    rng = np.random.default_rng(5)
    fs, n = 1000.0, 2 ** 12
    x = rng.standard_normal(n) * (1 + 4 * (rng.random(n) < 0.01))
    r = fast_kurtogram(x, fs, 4, envelope=False)
    for row, lev in enumerate(r.levels):
        nb = int(round(2.0 ** lev))  # 2^L binary bands, 3*2^L thirds
        width = r.grid.shape[1] // nb
        for b in range(nb):
            fc = (b + 0.5) * fs / 2 / nb
            env, _ = band_envelope(x, fs, lev, fc)
            if lev == 0:
                k = max(_kurt(env.real), 0)
            else:
                k = min((abs(max(_kurt(env[d:]), 0) - r.grid[row, b * width]) for d in (15, 16)))
                k = r.grid[row, b * width] + k
            assert k == pytest.approx(r.grid[row, b * width], abs=1e-12), (row, lev, b)
