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



def _rewrite(path, fn):
    with h5py.File(path, "a") as f:
        fn(f)
    return path


def _set_attr(obj, key, value):
    del obj.attrs[key]
    obj.attrs[key] = value


@pytest.mark.parametrize("edit", [
    # how other writers store the same things: one-element arrays, numeric strings, 2-D vectors
    lambda f: _set_attr(f["channels/accel"], "fs", np.array([25600.0])),
    lambda f: _set_attr(f["channels/accel"], "fs", "25600"),
    lambda f: _set_attr(f, "speed_rpm", np.array([2000.0])),
    lambda f: _set_attr(f, "format_version", "1.0"),
    lambda f: _set_attr(f, "format", np.array([b"pistonslap.recording"])),
    lambda f: _set_attr(f["channels/pressure_1"], "cylinder", np.array([1], dtype=np.int32)),
])
def test_other_writers_scalar_forms_are_read(tmp_path, edit):
    q = Recording.read(_rewrite(_rec().write(tmp_path / "a.h5"), edit))
    assert q["accel"].fs == 25600.0 and q.speed_rpm == 2000.0 and q["pressure_1"].cylinder == 1


def test_column_vector_channel_is_read_as_1d(tmp_path):
    r = _rec()

    def to_column(f):
        x = f["channels/accel"]
        attrs = dict(x.attrs)
        del f["channels/accel"]
        d = f["channels"].create_dataset("accel", data=r["accel"].data[:, None].astype(np.float32))
        d.attrs.update(attrs)
    q = Recording.read(_rewrite(r.write(tmp_path / "a.h5"), to_column))
    assert q["accel"].data.shape == (2560,)
    np.testing.assert_allclose(q["accel"].data, r["accel"].data, rtol=1e-6)


@pytest.mark.parametrize("edit, match", [
    (lambda f: _set_attr(f["channels/accel"], "fs", "25.6 kHz"), r"'accel' fs = '25.6 kHz'; allowed: a finite"),
    (lambda f: _set_attr(f["channels/accel"], "fs", True), r"'accel' fs = True"),
    (lambda f: _set_attr(f, "speed_rpm", "2000 rpm"), r"speed_rpm = '2000 rpm'; allowed: a finite number \(rpm\)"),
    (lambda f: _set_attr(f, "format_version", "one"), r"format_version = 'one'"),
    (lambda f: _set_attr(f, "format_version", 2), r"format_version = 2; allowed: 1"),
    (lambda f: _set_attr(f["channels/pressure_1"], "cylinder", "cyl1"), r"'pressure_1' cylinder = 'cyl1'"),
    (lambda f: f["channels"].create_group("extra"), r"'extra' is an HDF5 group"),
    (lambda f: f["channels"].create_dataset("note", data=np.array([b"abc", b"de"])).attrs.update(
        {"fs": 1.0, "unit": "-", "quantity": "other"}), r"'note' has dtype"),
])
def test_malformed_attributes_name_the_field(tmp_path, edit, match):
    p = _rewrite(_rec().write(tmp_path / "a.h5"), edit)
    with pytest.raises(RecordingError, match=match):
        Recording.read(p)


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
