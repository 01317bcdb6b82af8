"""The recording format: round trip, validation, truth kept apart."""
import h5py
import numpy as np
import pytest

from pistonslap.recording import Channel, Recording, RecordingError, read_truth


def _rec(**kw):
    rng = np.random.default_rng(0)
    chans = {"accel": Channel(rng.normal(size=2560), 25600.0, "m/s^2", "acceleration", location="cyl 1 major"),
             "pressure_1": Channel(np.full(2560, 1e5), 25600.0, "Pa", "pressure", cylinder=1)}
    args = dict(speed_rpm=2000.0, load_Nm=80.0, engine="toyota_3sfe", source="simulation",
                channels=chans, truth={"clearance_m": [1.5e-4, 5e-5, 5e-5, 5e-5], "seed": 3,
                                       "physics": {"pin_offset": 0.0, "note": None, "label": "null"}})
    args.update(kw)
    return Recording(**args)


def test_round_trip_and_truth_is_never_read_by_read(tmp_path):
    r = _rec()
    p = r.write(tmp_path / "a.h5")
    q = Recording.read(p)
    assert q.truth is None
    np.testing.assert_array_equal(q["accel"].data, r["accel"].data)
    assert q["accel"].fs == 25600.0 and q["pressure_1"].cylinder == 1
    assert q["accel"].location == "cyl 1 major"
    assert (q.speed_rpm, q.load_Nm, q.engine, q.source) == (2000.0, 80.0, "toyota_3sfe", "simulation")
    t = read_truth(p)
    assert t["clearance_m"][0] == pytest.approx(1.5e-4) and t["seed"] == 3
    assert t["physics"] == {"pin_offset": 0.0, "note": None, "label": "null"}
    with h5py.File(p) as f:
        assert f.attrs["format"] == "pistonslap.recording" and f.attrs["format_version"] == 1
        assert f["channels/accel"].attrs["unit"] == "m/s^2"


def test_missing_channel_names_what_is_there(tmp_path):
    p = _rec().write(tmp_path / "a.h5")
    with pytest.raises(RecordingError, match="'tacho'.*accel, pressure_1"):
        Recording.read(p, channels=["tacho"])
    with pytest.raises(RecordingError, match="no channel 'tacho'"):
        Recording.read(p)["tacho"]


@pytest.mark.parametrize("chan, match", [
    (Channel(np.array([0.0, np.nan, 1.0]), 25600.0, "m/s^2", "acceleration"), "NaN/Inf"),
    (Channel(np.zeros(10), 0.0, "m/s^2", "acceleration"), "fs"),
    (Channel(np.zeros(1), 25600.0, "m/s^2", "acceleration"), ">= 2"),
    (Channel(np.zeros(10), 25600.0, "m/s^2", "smell"), "quantity"),
    (Channel(np.zeros(10), 25600.0, "V", "acceleration"), r"unit = 'V'; allowed: m/s\^2"),
])
def test_bad_channels_are_refused(chan, match):
    with pytest.raises(RecordingError, match=match):
        _rec(channels={"accel": chan})


def test_accel_in_g_and_pressure_in_bar_are_held_in_si(tmp_path):
    p = _rec().write(tmp_path / "si.h5")
    with h5py.File(p, "a") as f:      # a file from another measuring chain
        f["channels/accel"][...] = f["channels/accel"][...] / 9.80665
        f["channels/accel"].attrs["unit"] = "g"
        f["channels/pressure_1"][...] = f["channels/pressure_1"][...] / 1e5
        f["channels/pressure_1"].attrs["unit"] = "bar"
    q, r = Recording.read(p), _rec()
    assert q["accel"].unit == "m/s^2" and q["pressure_1"].unit == "Pa"
    np.testing.assert_allclose(q["accel"].data, r["accel"].data, rtol=1e-12)
    np.testing.assert_allclose(q["pressure_1"].data, 1e5, rtol=1e-12)
    # already SI: nothing changes on a second pass
    c = Channel(q["accel"].data, 25600.0, q["accel"].unit, "acceleration")
    np.testing.assert_array_equal(c.data, q["accel"].data)


def test_bad_files_are_refused(tmp_path):
    p = tmp_path / "x.h5"
    p.write_bytes(b"not hdf5")
    with pytest.raises(RecordingError, match="not an HDF5"):
        Recording.read(p)
    with h5py.File(p, "w") as f:
        f.attrs["format"] = "other"
    with pytest.raises(RecordingError, match="format"):
        Recording.read(p)
    good = _rec().write(tmp_path / "g.h5")
    with h5py.File(good, "a") as f:
        del f["channels/accel"].attrs["fs"]
    with pytest.raises(RecordingError, match="'accel' has no attribute 'fs'"):
        Recording.read(good)


def test_require_and_duration():
    r = _rec()
    r.require("accel", "pressure_1", min_duration_s=0.05, same_fs=True)
    with pytest.raises(RecordingError, match="lasts"):
        r.require("accel", min_duration_s=1.0)


def test_write_is_atomic_no_partial_file_on_failure(tmp_path, monkeypatch):
    r = _rec()
    target = tmp_path / "a.h5"
    r.write(target)
    before = target.read_bytes()
    r.channels["bad"] = Channel(np.zeros(4), 1.0, "V", "tacho")
    r.channels["bad"].data[1] = np.inf
    with pytest.raises(RecordingError):
        r.write(target)
    assert target.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["a.h5"]
