"""Real bearing recordings (CWRU): kurtogram band -> band-pass -> squared-envelope spectrum."""
from pathlib import Path

import numpy as np
import pytest

from pistonslap.signal import bandpass, envelope_spectrum, fast_kurtogram, squared_envelope

CWRU = Path(__file__).resolve().parents[2] / "shared" / "data" / "cwru"
FS = 12000.0

CASES = [("12k_Drive_End_IR007_0_105.mat", "X105", 5.4152, "BPFI"),
         ("12k_Drive_End_OR007@6_0_130.mat", "X130", 3.5848, "BPFO")]


def _load(name, key):
    path = CWRU / name
    if not path.is_file():
        pytest.skip(f"CWRU data not found at {path} (../shared/data beside the checkout)")
    import scipy.io as sio
    m = sio.loadmat(path)
    return m[f"{key}_DE_time"].ravel(), float(np.ravel(m[f"{key}RPM"])[0])


def _strongest_line(env2, fs, shaft_hz):
    f, a = envelope_spectrum(env2, fs)
    sel = (f > 0.6 * shaft_hz) & (f < 10 * shaft_hz)
    return f[sel][np.argmax(a[sel])]


@pytest.mark.parametrize("name,key,ratio,label", CASES)
def test_envelope_spectrum_peaks_at_fault_frequency(name, key, ratio, label):
    x, rpm = _load(name, key)
    shaft = rpm / 60.0
    expected = ratio * shaft
    r = fast_kurtogram(x, FS, 6)
    lo, hi = r.band_hz
    # the kurtogram may choose the full band (it does here: level 0); keep the
    # band-pass edges inside (0, fs/2)
    lo, hi = max(lo, 0.01 * FS), min(hi, 0.49 * FS)
    env2 = squared_envelope(bandpass(x, FS, (lo, hi)))
    f_peak = _strongest_line(env2, FS, shaft)
    assert abs(f_peak / expected - 1) < 0.005, f"{label}: strongest line {f_peak:.2f} Hz, expected {expected:.2f} Hz"
    # the kurtogram's own complex envelope gives the same line
    env_k = np.abs(r.envelope) ** 2
    f_k = _strongest_line(env_k, FS / r.decimation, shaft)
    assert abs(f_k / expected - 1) < 0.005
