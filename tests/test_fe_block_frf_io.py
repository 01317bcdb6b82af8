"""FRF readers (UFF-58, HDF5) and modal identification + MAC pairing on synthetic FRFs."""
import numpy as np
import pytest

from pistonslap.config import ConfigError
from pistonslap.fe_block.frf_io import read_frf, write_frf_hdf5, write_frf_uff
from pistonslap.fe_block.update import ModeSet, identify_modes, pairing_table, synth_accelerance

F_TRUE = np.array([620.0, 1130.0, 1710.0, 2480.0, 3350.0])


def _synthetic(noise, seed=0):
    rng = np.random.default_rng(seed)
    shapes = rng.normal(size=(10, len(F_TRUE)))
    modes = ModeSet(F_TRUE, np.zeros(5), shapes)
    freq = np.arange(300.0, 4000.0, 2.0)
    H = synth_accelerance(modes, rng.normal(size=5) + 2.0, freq, 0.015)
    H = H * (1 + noise * (rng.normal(size=H.shape) + 1j * rng.normal(size=H.shape)))
    return freq, H, modes


def test_uff58_round_trip(tmp_path):
    pytest.importorskip("pyuff")
    freq, H, _ = _synthetic(0.0)
    axes = np.tile([0.0, 0.0, -1.0], (H.shape[1], 1))
    write_frf_uff(tmp_path / "m.uff", freq, H, axes=axes)
    f2, H2, meta = read_frf(tmp_path / "m.uff")
    assert np.allclose(f2, freq) and np.allclose(H2, H, rtol=1e-6)
    assert np.allclose(meta["axes"], axes)


def test_hdf5_round_trip_and_errors(tmp_path):
    freq, H, _ = _synthetic(0.0)
    write_frf_hdf5(tmp_path / "m.h5", freq, H, points=np.zeros((H.shape[1], 3)))
    f2, H2, meta = read_frf(tmp_path / "m.h5")
    assert np.array_equal(H2, H) and meta["unit"] == "m/s^2/N"
    with pytest.raises(ConfigError):
        read_frf(tmp_path / "missing.h5")
    with pytest.raises(ConfigError):
        read_frf(tmp_path / "m.txt")


def test_identify_and_pair_noisy_modes():
    pytest.importorskip("sdypy.EMA")
    freq, H, true = _synthetic(0.01)
    found = identify_modes(H, freq, 350.0, 3900.0)
    rows = pairing_table(found, true, min_mac=0.9)
    assert len(rows) == len(F_TRUE)
    assert max(abs(r["df_pct"]) for r in rows) < 0.5
    assert all(abs(r["zeta_test"] - 0.015) < 0.005 for r in rows)
