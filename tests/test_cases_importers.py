"""Importers: CSV and WAV round trips; malformed input -> clear error and no output file."""
import subprocess
import sys

import numpy as np
import pytest

from pistonslap.cases.importers import (ImportError_, build_spec, import_csv, import_file,
                                        import_wav, write_wav)
from pistonslap.cli import main
from pistonslap.config import ConfigError, PistonslapError
from pistonslap.recording import Channel, Recording

FS = 25600.0


def _rec(n=2048, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / FS
    accel = 40 * np.sin(2 * np.pi * 900 * t) + rng.normal(0, 3, n)
    tacho = np.where((t * 2000 / 60) % 1.0 < 0.02, 5.0, 0.0)
    p1 = 1e5 + 3e6 * np.clip(np.sin(2 * np.pi * 2000 / 120 * t), 0, None) ** 8
    return Recording(2000.0, 80.0, "toyota_3sfe", "measurement",
                     {"accel": Channel(accel, FS, "m/s^2", "acceleration"),
                      "tacho": Channel(tacho, FS, "V", "tacho"),
                      "pressure_1": Channel(p1, FS, "Pa", "pressure", cylinder=1)})


SIDECAR = """\
speed_rpm: 2000
load_Nm: 80
fs: 25600
channels:
  accel: {column: acc_g, unit: m/s^2, quantity: acceleration, scale: 9.80665}
  tacho: {column: tach, unit: V, quantity: tacho}
  pressure_1: {column: p_bar, unit: Pa, quantity: pressure, scale: 1.0e5, cylinder: 1}
"""


def _write_csv(path, rec, nan_at=None, drop=None):
    cols = {"acc_g": rec["accel"].data / 9.80665, "tach": rec["tacho"].data,
            "p_bar": rec["pressure_1"].data / 1e5}
    if drop:
        cols.pop(drop)
    names = list(cols)
    rows = np.stack([cols[n] for n in names], axis=1)
    with open(path, "w") as fh:
        fh.write(",".join(names) + "\n")
        for i, r in enumerate(rows):
            vals = [repr(float(v)) for v in r]
            if nan_at is not None and i == nan_at:
                vals[0] = "nan"
            fh.write(",".join(vals) + "\n")


def test_csv_round_trip_with_sidecar(tmp_path):
    rec = _rec()
    _write_csv(tmp_path / "run.csv", rec)
    (tmp_path / "run.yaml").write_text(SIDECAR)       # found beside the data
    spec = build_spec(tmp_path / "run.csv")
    out = import_file("csv", tmp_path / "run.csv", spec, tmp_path / "run.h5")
    back = Recording.read(out)
    assert back.source == "measurement" and back.speed_rpm == 2000 and back.load_Nm == 80
    for n in ("accel", "tacho", "pressure_1"):
        assert back[n].fs == FS and back[n].unit == rec[n].unit
        np.testing.assert_allclose(back[n].data, rec[n].data, rtol=1e-12, atol=1e-9)
    assert back["pressure_1"].cylinder == 1


def test_csv_command_line_mapping_and_time_column(tmp_path):
    rec = _rec(n=512)
    t = np.arange(512) / FS
    with open(tmp_path / "d.csv", "w") as fh:
        fh.write("t;a;k\n")
        for ti, a, k in zip(t, rec["accel"].data, rec["tacho"].data):
            fh.write(f"{float(ti)!r};{float(a)!r};{float(k)!r}\n")
    r = subprocess.run([sys.executable, "-m", "pistonslap.cli", "import", "csv", str(tmp_path / "d.csv"),
                        "--out", str(tmp_path / "d.h5"), "--speed-rpm", "1500", "--load-Nm", "50",
                        "--time-column", "t", "--channel", "accel=a", "--channel", "tacho=k"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    back = Recording.read(tmp_path / "d.h5")
    assert abs(back["accel"].fs - FS) < 1e-6 * FS
    np.testing.assert_allclose(back["accel"].data, rec["accel"].data)


def test_wav_round_trip(tmp_path):
    rec = _rec()
    full = {"accel": 200.0, "tacho": 10.0}
    write_wav(tmp_path / "r.wav", rec, ["accel", "tacho"], full)
    spec = build_spec(tmp_path / "r.wav", overrides={"speed_rpm": 2000, "load_Nm": 80},
                      channel_args=["accel=0,scale=200", "tacho=1,scale=10"])
    back = import_wav(tmp_path / "r.wav", spec)
    assert back["accel"].fs == FS
    np.testing.assert_allclose(back["accel"].data, rec["accel"].data, rtol=1e-6, atol=200 * 2e-7)
    np.testing.assert_allclose(back["tacho"].data, rec["tacho"].data, atol=10 * 2e-7)


def test_wav_int16_scaling(tmp_path):
    from scipy.io import wavfile
    x = np.array([[0, 16384], [-32768, 0], [16384, -16384]] * 10, dtype=np.int16)
    wavfile.write(tmp_path / "i.wav", 25600, x)
    spec = build_spec(tmp_path / "i.wav", overrides={"speed_rpm": 2000, "load_Nm": 80},
                      channel_args=["accel=0,scale=100", "tacho=1,scale=5"])
    back = import_wav(tmp_path / "i.wav", spec)
    assert back["accel"].data[:3].tolist() == [0.0, -100.0, 50.0]
    assert back["tacho"].data[:3].tolist() == [2.5, 0.0, -2.5]


@pytest.mark.parametrize("case", ["nan", "missing_tacho", "bad_yaml", "unknown_field", "negative_fs",
                                  "wav_channel", "fs_mismatch", "text_cell"])
def test_malformed_input_clear_error_no_output(tmp_path, case, capsys):
    rec = _rec(n=256)
    data = tmp_path / "run.csv"
    side = tmp_path / "side.yaml"
    out = tmp_path / "out.h5"
    _write_csv(data, rec, nan_at=37 if case == "nan" else None)
    side.write_text(SIDECAR)
    kind, expect = "csv", None
    if case == "nan":
        expect = "NaN"
    elif case == "missing_tacho":
        _write_csv(data, rec, drop="tach")
        expect = "'tach' is missing"
    elif case == "bad_yaml":
        side.write_text("speed_rpm: 2000\nchannels: {accel: [\n")
        expect = "malformed YAML"
    elif case == "unknown_field":
        side.write_text(SIDECAR + "gain: 3\n")
        expect = "gain"
    elif case == "negative_fs":
        side.write_text(SIDECAR.replace("fs: 25600", "fs: -25600"))
        expect = "fs"
    elif case == "text_cell":
        txt = data.read_text().splitlines()
        txt[5] = "abc," + txt[5].split(",", 1)[1]
        data.write_text("\n".join(txt) + "\n")
        expect = "line 6"
    elif case in ("wav_channel", "fs_mismatch"):
        kind = "wav"
        data = tmp_path / "r.wav"
        write_wav(data, rec, ["accel", "tacho"], {"accel": 200.0, "tacho": 10.0})
        if case == "wav_channel":
            side.write_text("speed_rpm: 2000\nload_Nm: 80\nchannels:\n"
                            "  accel: {column: 0, unit: m/s^2, quantity: acceleration}\n"
                            "  tacho: {column: 5, unit: V, quantity: tacho}\n")
            expect = "WAV channel 5"
        else:
            side.write_text("speed_rpm: 2000\nload_Nm: 80\nfs: 48000\nchannels:\n"
                            "  accel: {column: 0, unit: m/s^2, quantity: acceleration}\n"
                            "  tacho: {column: 1, unit: V, quantity: tacho}\n")
            expect = "48000"
    # the real command line in-process (a subprocess per case costs ~2 s of imports)
    code = main(["import", kind, str(data), "--sidecar", str(side), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert expect in err, err
    assert err.count("\n") == 1           # one line, no traceback
    assert not out.exists()
    assert not list(tmp_path.glob("*.tmp"))


def test_required_channels_checked_in_python(tmp_path):
    with pytest.raises(ConfigError) as e:
        build_spec(tmp_path / "x.csv", overrides={"speed_rpm": 2000, "load_Nm": 80, "fs": FS},
                   channel_args=["accel=0"])
    assert "tacho" in str(e.value)
    spec = build_spec(tmp_path / "x.csv", overrides={"speed_rpm": 2000, "load_Nm": 80, "fs": FS},
                      channel_args=["accel=0", "tacho=1"])
    with pytest.raises(PistonslapError):
        import_csv(tmp_path / "x.csv", spec)   # no such file
    assert isinstance(ImportError_("x"), PistonslapError)
