"""FRF sets (UFF-58 / HDF5) and modal identification for block updating."""
import numpy as np
import pytest

from pistonslap.config import ConfigError, PistonslapError
from pistonslap.fe_block.frf_set import (FRFFileError, FRFSet, merge_references, read_frf_set,
                                         write_frf_set)


def _frf_set(n_out=3, n_in=2, seed=0):
    rng = np.random.default_rng(seed)
    f = np.linspace(0.0, 500.0, 64)
    H = rng.standard_normal((64, n_out, n_in)) + 1j * rng.standard_normal((64, n_out, n_in))
    dirs = [[1, 0, 0], [-1, 0, 0], [0, 0, 1]][:n_out]
    # long names (UFF entity fields hold 10 characters) and a reference at a response point
    pts = rng.random((n_out, 3))
    return FRFSet(f, H, pts, dirs, np.vstack([pts[-1:], rng.random((1, 3))])[:n_in],
                  [[-1, 0, 0], [0, -1, 0]][:n_in], [f"cylinder_{k}_response_point" for k in range(n_out)],
                  ["shaker_at_drive_point", "second_shaker"][:n_in], description="unit test")


@pytest.mark.parametrize("suffix", [".h5", ".uff"])
def test_round_trip(tmp_path, suffix):
    if suffix == ".uff":
        pytest.importorskip("pyuff")
    s = _frf_set()
    p = write_frf_set(tmp_path / f"a{suffix}", s)
    r = read_frf_set(p)
    assert r.H.shape == s.H.shape
    assert np.allclose(r.H, s.H, rtol=1e-9, atol=1e-9)
    assert np.allclose(r.freq_hz, s.freq_hz)
    assert np.allclose(r.response_points, s.response_points, atol=1e-6)  # UFF stores ~7 digits
    assert np.allclose(r.reference_dirs, s.reference_dirs)
    assert r.response_names == s.response_names and r.reference_names == s.reference_names
    assert not list(tmp_path.glob("*.tmp*"))


def test_validation_errors():
    s = _frf_set()
    with pytest.raises(ConfigError, match="H"):
        FRFSet(s.freq_hz, s.H[:10], s.response_points, s.response_dirs, s.reference_points, s.reference_dirs)
    with pytest.raises(ConfigError, match="freq_hz"):
        FRFSet(s.freq_hz[::-1], s.H, s.response_points, s.response_dirs, s.reference_points, s.reference_dirs)
    with pytest.raises(ConfigError, match="response_points"):
        FRFSet(s.freq_hz, s.H, s.response_points[:2], s.response_dirs, s.reference_points, s.reference_dirs)
    bad = s.H.copy()
    bad[3, 0, 0] = np.nan
    with pytest.raises(ConfigError, match="non-finite"):
        FRFSet(s.freq_hz, bad, s.response_points, s.response_dirs, s.reference_points, s.reference_dirs)


def test_file_errors(tmp_path):
    with pytest.raises(ConfigError, match="FRF_FILE"):
        read_frf_set(tmp_path / "a.csv")
    with pytest.raises(FRFFileError, match="no such file"):
        read_frf_set(tmp_path / "missing.h5")
    (tmp_path / "junk.h5").write_bytes(b"not hdf5")
    with pytest.raises(PistonslapError, match="HDF5"):
        read_frf_set(tmp_path / "junk.h5")
    import h5py

    with h5py.File(tmp_path / "other.h5", "w") as h:
        h["freq_hz"] = np.arange(10.0)
    with pytest.raises(FRFFileError, match="/frf"):
        read_frf_set(tmp_path / "other.h5")
    s = _frf_set()
    skew = FRFSet(s.freq_hz, s.H, s.response_points, [[1, 1, 0]] * 3, s.reference_points, s.reference_dirs)
    with pytest.raises(ConfigError, match="global axis"):
        write_frf_set(tmp_path / "skew.uff", skew)


def test_incomplete_uff_matrix(tmp_path):
    pyuff = pytest.importorskip("pyuff")
    s = _frf_set()
    p = write_frf_set(tmp_path / "a.uff", s)
    sets = pyuff.UFF(str(p)).read_sets()
    q = tmp_path / "b.uff"
    pyuff.UFF(str(q)).write_sets(sets[:-1], mode="add")  # drop one FRF
    with pytest.raises(FRFFileError, match="incomplete"):
        read_frf_set(q)


def test_merge_references():
    a, b = _frf_set(n_in=1, seed=1), _frf_set(n_in=1, seed=1)
    b.H = b.H * 2
    m = merge_references([a, b])
    assert m.n_in == 2 and np.allclose(m.H[:, :, 1], 2 * a.H[:, :, 0])
    c = _frf_set(n_in=1, seed=2)  # other response points
    with pytest.raises(ConfigError, match="response points"):
        merge_references([a, c])


def _chain(n=8, seed=3):
    """Clamped spring-mass chain with distinct masses: modes (Hz) and mass-normalised shapes."""
    import scipy.linalg as sla

    rng = np.random.default_rng(seed)
    m = rng.uniform(0.5, 1.5, n)
    k = rng.uniform(0.6, 1.4, n) * 4e7
    K = np.diag(k + np.r_[k[1:], 0]) - np.diag(k[1:], 1) - np.diag(k[1:], -1)
    w2, phi = sla.eigh(K, np.diag(m))
    return np.sqrt(w2) / (2 * np.pi), phi


@pytest.mark.parametrize("method", ["plscf", "lscf"])
def test_identify_modes_on_a_known_system(method):
    if method == "lscf":
        pytest.importorskip("sdypy.EMA")
    from pistonslap.fe_block.frf import mac
    from pistonslap.fe_block.modal_id import identify_modes
    from pistonslap.fe_block.updating import modal_accelerance

    f_n, phi = _chain()
    rng = np.random.default_rng(0)
    zeta = rng.uniform(0.008, 0.02, len(f_n))
    freq = np.arange(0.0, 2.0 * f_n.max(), 2.0)
    out, inp = phi, phi[[1, 6]]
    H = modal_accelerance(freq, f_n, zeta, out, inp)
    H = H + 0.02 * np.abs(H) / np.sqrt(2) * (rng.standard_normal(H.shape) + 1j * rng.standard_normal(H.shape))
    frf = FRFSet(freq, H, np.zeros((len(f_n), 3)), np.tile([1.0, 0, 0], (len(f_n), 1)), np.zeros((2, 3)),
                 [[1.0, 0, 0]] * 2)
    band = (0.8 * f_n.min(), 1.05 * f_n.max())
    est = identify_modes(frf, *band, method=method)
    assert len(est) == len(f_n)
    assert np.allclose(est.freq_hz, f_n, rtol=3e-3)
    assert np.allclose(est.damping, zeta, rtol=0.25)
    true_res = (out[:, None, :] * inp[None, :, :]).reshape(-1, len(f_n))
    assert np.diag(mac(est.residue_vectors, true_res)).min() > 0.98
    # residues come out mass-normalised (phi_o phi_i), not just in pattern
    assert np.allclose(est.residues[1, 0], (out[1] * inp[0]), rtol=0.1, atol=0.02 * np.abs(out).max() ** 2)


def test_plscf_separates_modes_closer_than_their_bandwidth():
    """Two modes 0.4 % apart at 1-1.5 % damping (half-power bands overlap), driven
    differently by two references: the poly-reference path finds both with their
    own shapes; one pole with free residues could not."""
    from pistonslap.fe_block.frf import mac
    from pistonslap.fe_block.modal_id import identify_modes
    from pistonslap.fe_block.updating import modal_accelerance

    rng = np.random.default_rng(5)
    f_n = np.array([620.0, 1000.0, 1004.0, 1530.0])
    zeta = np.array([0.012, 0.010, 0.014, 0.011])
    n_out = 12
    out = rng.standard_normal((n_out, 4))
    inp = np.array([[1.0, 0.9, 0.2, 0.7], [0.6, 0.15, 1.0, -0.8]])
    freq = np.arange(0.0, 2200.0, 2.0)
    H = modal_accelerance(freq, f_n, zeta, out, inp)
    H = H + 0.02 * np.abs(H) / np.sqrt(2) * (rng.standard_normal(H.shape) + 1j * rng.standard_normal(H.shape))
    frf = FRFSet(freq, H, np.zeros((n_out, 3)), np.tile([1.0, 0, 0], (n_out, 1)), np.zeros((2, 3)),
                 [[1.0, 0, 0]] * 2)
    est = identify_modes(frf, 500.0, 1700.0)
    assert len(est) == 4, est.freq_hz
    assert np.allclose(est.freq_hz, f_n, rtol=1e-3)
    true_res = (out[:, None, :] * inp[None, :, :]).reshape(-1, 4)
    assert np.diag(mac(est.residue_vectors, true_res)).min() > 0.95
