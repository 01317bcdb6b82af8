"""MATLAB .mat import: v5 (scipy) and v7.3 (HDF5) files, struct fields, matrix columns."""
from pathlib import Path

import h5py
import numpy as np
import pytest
from scipy.io import loadmat, savemat

from pistonslap.cases.importers import ImportError_, build_spec, import_mat
from pistonslap.cli import main
from pistonslap.recording import Recording

FS = 25600.0
CWRU = Path(__file__).resolve().parents[2] / "shared" / "data" / "cwru"


def _signals(n=2048):
    rng = np.random.default_rng(3)
    accel = rng.normal(size=n)
    tacho = np.zeros(n)
    tacho[::768] = 5.0
    return accel, tacho


def _spec(path, *channels, **over):
    over = {"speed_rpm": 2000, "load_Nm": 80, "fs": FS, **over}
    return build_spec(path, overrides=over, channel_args=list(channels))


def test_v5_vectors_struct_fields_and_matrix_columns(tmp_path):
    accel, tacho = _signals()
    p = tmp_path / "run.mat"
    savemat(p, {"acc_g": (accel / 9.80665)[:, None],                # a MATLAB column vector
                "daq": {"data": np.stack([tacho, accel], axis=1)}})  # struct with an n x 2 matrix
    rec = import_mat(p, _spec(p, "accel=acc_g,scale=9.80665", "tacho=daq.data:0",
                              "pressure_1=daq.data:1,quantity=other,unit=-"))
    np.testing.assert_allclose(rec["accel"].data, accel, rtol=1e-12)
    np.testing.assert_array_equal(rec["tacho"].data, tacho)
    np.testing.assert_array_equal(rec["pressure_1"].data, accel)
    assert rec["accel"].fs == FS and rec.source == "measurement"


def test_v73_hdf5_file_is_read_in_matlabs_orientation(tmp_path):
    accel, tacho = _signals()
    p = tmp_path / "run73.mat"
    # how MATLAB -v7.3 lays it out: a 512-byte user block, arrays stored transposed
    with h5py.File(p, "w", userblock_size=512) as f:
        f["sig"] = np.stack([accel, tacho], axis=1).T     # MATLAB n x 2 -> HDF5 (2, n)
        f.create_group("meta")["tach"] = tacho[None, :]   # MATLAB n x 1 -> HDF5 (1, n)
    with open(p, "r+b") as fh:
        fh.write(b"MATLAB 7.3 MAT-file, written by a test".ljust(116))
    rec = import_mat(p, _spec(p, "accel=sig:0", "tacho=meta.tach"))
    np.testing.assert_array_equal(rec["accel"].data, accel)
    np.testing.assert_array_equal(rec["tacho"].data, tacho)


@pytest.mark.parametrize("channel, expect", [
    ("tacho=nothere", "'nothere' is missing"),
    ("tacho=daq.missing", "'missing' not in daq"),
    ("tacho=daq.data", "is a 2048 x 2 matrix; allowed: daq.data:K with K in 0..1"),
    ("tacho=daq.data:7", "K in 0..1"),
    ("tacho=acc:1", "is a vector"),
    ("tacho=label", "holds <U"),
])
def test_bad_variables_give_one_line_errors_and_no_file(tmp_path, capsys, channel, expect):
    accel, tacho = _signals()
    p = tmp_path / "run.mat"
    savemat(p, {"acc": accel, "label": "engine 1", "daq": {"data": np.stack([tacho, accel], axis=1)}})
    out = tmp_path / "out.h5"
    code = main(["import", "mat", str(p), "--fs", str(FS), "--speed-rpm", "2000", "--load-Nm", "80",
                 "--channel", "accel=acc", "--channel", channel, "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert expect in err, err
    assert err.count("\n") == 1 and not out.exists()


def test_fs_is_required_and_a_non_mat_file_is_refused(tmp_path):
    p = tmp_path / "x.mat"
    p.write_bytes(b"this is not a MAT file at all" * 10)
    with pytest.raises(ImportError_, match="not a readable MATLAB"):
        import_mat(p, _spec(p, "accel=a", "tacho=t"))
    savemat(p, {"a": np.zeros(10), "t": np.zeros(10)})
    with pytest.raises(Exception, match="fs"):
        import_mat(p, _spec(p, "accel=a", "tacho=t", fs=None))


def test_cwru_bearing_recording_imports_as_measured(tmp_path):
    path = CWRU / "12k_Drive_End_IR007_0_105.mat"
    if not path.is_file():
        pytest.skip(f"CWRU data not found at {path} (../shared/data beside the checkout)")
    side = tmp_path / "cwru.yaml"
    side.write_text("speed_rpm: 1797\nload_Nm: 0\nfs: 12000\nengine: cwru_motor\nrequire: [accel]\n"
                    "channels:\n  accel: {column: X105_DE_time, unit: g, quantity: acceleration}\n")
    out = tmp_path / "cwru.h5"
    assert main(["import", "mat", str(path), "--sidecar", str(side), "--out", str(out)]) == 0
    rec = Recording.read(out)
    raw = loadmat(path)["X105_DE_time"].ravel()
    assert rec["accel"].fs == 12000.0 and rec["accel"].unit == "m/s^2"
    np.testing.assert_allclose(rec["accel"].data, raw * 9.80665, rtol=1e-12)
