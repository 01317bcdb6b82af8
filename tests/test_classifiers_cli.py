"""``pistonslap diagnose`` on synthetic HDF5 recordings through the real signal chain."""
import json

import h5py
import pytest

from pistonslap.classifiers import DiagnosisPipeline, FeatureSet
from pistonslap.classifiers.synthetic import firing_slot
from pistonslap.cli import main

signal = pytest.importorskip("pistonslap.signal", reason="pistonslap.signal not available")
synthetic = pytest.importorskip("pistonslap.signal.synthetic",
                                reason="pistonslap.signal.synthetic not available")

SETTINGS = {"band_hz": [400.0, 3200.0], "n_harmonics": 40, "firing": "auto"}
COMBUSTION = [(40.0 + 180.0 * k, 3.0) for k in range(4)]


def _rec(speed, load, ratio, cyl, seed, truth_note=None):
    bursts = list(COMBUSTION)
    if ratio > 1:
        bursts.append((15.0 + 180.0 * firing_slot(cyl), 4.0 * (ratio - 1) * load / 80.0))
    rec = synthetic.synthetic_recording(speed, duration_s=0.5, bursts=bursts, noise_std=0.5,
                                        cam=True, amplitude_jitter=0.05, seed=seed, load_Nm=load)
    if truth_note is not None:
        rec.truth = {**rec.truth, "note": truth_note, "clearance_ratio": float(ratio)}
    return rec


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory):
    rows = []
    seed = 0
    for speed in (1500.0, 3000.0):
        for load in (50.0, 110.0):
            cases = [(r, c) for r in (3.0, 6.0) for c in (1, 2, 3, 4) for _ in range(2)]
            cases += [(1.0, 0)] * 4
            for ratio, cyl in cases:
                seed += 1
                f = signal.envelope_features(_rec(speed, load, ratio, cyl or 1, seed), **SETTINGS)
                rows.append((f, speed, load, ratio, cyl))
    f, s, L, r, c = (list(v) for v in zip(*rows))
    fs = FeatureSet.from_features(f, s, L, r, c)
    assert fs.amplitudes.shape == (len(r), 40)
    pipe = DiagnosisPipeline(signal_settings=SETTINGS).fit(**fs.fit_kwargs())
    return pipe.save(tmp_path_factory.mktemp("cls_cli") / "model")


def test_diagnose_prints_one_json_object_per_recording(model_dir, tmp_path, capsys, monkeypatch):
    slap = _rec(2000.0, 80.0, 6.0, 3, seed=1001, truth_note="a")
    slap.write(tmp_path / "slap_a.h5")
    # same signals, different truth: the output must not change
    _rec(2000.0, 80.0, 6.0, 3, seed=1001, truth_note="b").write(tmp_path / "slap_b.h5")
    _rec(1500.0, 80.0, 1.0, 1, seed=1002).write(tmp_path / "normal.h5")

    opened = []
    original = h5py.Group.__getitem__

    def spy(self, name):
        opened.append(str(name))
        return original(self, name)

    monkeypatch.setattr(h5py.Group, "__getitem__", spy)
    import pistonslap.recording as recording
    monkeypatch.setattr(recording, "read_truth", lambda *a, **k: pytest.fail("read_truth called"))

    files = [str(tmp_path / n) for n in ("slap_a.h5", "slap_b.h5", "normal.h5")]
    assert main(["diagnose", "--model", str(model_dir), *files]) == 0
    captured = capsys.readouterr()
    lines = captured.out.strip().splitlines()
    assert len(lines) == 3
    out = [json.loads(line) for line in lines]
    keys = ["recording", "slap", "p_slap", "cylinder", "severity", "clearance_ratio"]
    assert all(list(o) == keys for o in out)
    assert [o["recording"] for o in out] == files
    a, b, normal = out
    assert a["slap"] is True and isinstance(a["p_slap"], float) and a["p_slap"] >= 0.5
    assert a["cylinder"] == 3
    assert isinstance(a["severity"], float)
    assert a["clearance_ratio"] == pytest.approx(6 * a["severity"])
    assert {k: v for k, v in a.items() if k != "recording"} == \
        {k: v for k, v in b.items() if k != "recording"}
    assert normal["slap"] is False and normal["p_slap"] < 0.5
    assert normal["cylinder"] is None and normal["severity"] is None
    assert normal["clearance_ratio"] is None
    assert not any("truth" in name for name in opened)
    # 2000 rpm lies between the trained 1500 and 3000: both rate it, and the command says so
    assert "0.67 x the 1500 rpm model + 0.33 x the 3000 rpm model" in captured.err


def test_diagnose_errors_are_one_line_exit_2(model_dir, tmp_path, capsys):
    assert main(["diagnose", "--model", str(tmp_path / "none"), "x.h5"]) == 2
    err = capsys.readouterr().err
    assert "no such model folder" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    assert main(["diagnose", "--model", str(model_dir), str(tmp_path / "missing.h5")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_diagnose_calibration_sets_the_reference_gain(model_dir, tmp_path, capsys):
    # a quieter measuring chain: accel at half the sensitivity -> squared envelope / 4
    quiet = _rec(1500.0, 50.0, 1.0, 1, seed=2001)
    quiet["accel"].data[:] *= 0.5
    quiet.write(tmp_path / "normal_quiet.h5")
    _rec(1500.0, 50.0, 1.0, 1, seed=2002).write(tmp_path / "normal.h5")
    slap = _rec(3000.0, 110.0, 6.0, 2, seed=2003)
    slap.write(tmp_path / "slap.h5")
    off = _rec(2000.0, 80.0, 1.0, 1, seed=2004)
    off.write(tmp_path / "normal_2000.h5")
    f = str(tmp_path / "slap.h5")
    assert main(["diagnose", "--model", str(model_dir), "--calibration",
                 str(tmp_path / "normal.h5"), f]) == 0
    out = capsys.readouterr()
    same = json.loads(out.out)
    gain_same = float(out.err.split("reference gain ")[1].split()[0])
    assert 0.6 < gain_same < 1.6
    assert set(same) == {"recording", "slap", "p_slap", "cylinder", "severity", "clearance_ratio"}
    assert main(["diagnose", "--model", str(model_dir), "--calibration",
                 str(tmp_path / "normal_quiet.h5"), f]) == 0
    out = capsys.readouterr()
    gain_quiet = float(out.err.split("reference gain ")[1].split()[0])
    assert gain_quiet / gain_same == pytest.approx(4.0, rel=0.25)
    # at a point the model was not trained at (it was at 1500 and 3000 rpm): compared with its
    # normal engine interpolated there, and the recordings diagnosed there read against it
    _rec(2000.0, 80.0, 1.0, 1, seed=2005).write(tmp_path / "normal_2000_b.h5")
    assert main(["diagnose", "--model", str(model_dir), "--calibration",
                 str(tmp_path / "normal_2000.h5"), str(tmp_path / "normal_2000_b.h5")]) == 0
    out = capsys.readouterr()
    assert "at 1 operating point(s)" in out.err
    assert 0.6 < float(out.err.split("reference gain ")[1].split()[0]) < 1.6
    assert json.loads(out.out)["slap"] is False


def test_diagnose_calibration_rebuilds_a_per_harmonic_table(model_dir, tmp_path, capsys):
    # a model saved with a per-harmonic table (as `pistonslap run` saves it) ...
    pipe = DiagnosisPipeline.load(model_dir)
    npts = len(pipe.baseline_points_)
    pipe.set_params(reference_gains={"points": pipe.baseline_points_.tolist(),
                                     "gains": [[1.0] * pipe.n_harmonics_] * npts})
    tabled = pipe.save(tmp_path / "tabled")
    # ... re-referenced to a measuring chain at half the sensitivity: the table is rebuilt
    quiet = _rec(1500.0, 50.0, 1.0, 1, seed=2101)
    quiet["accel"].data[:] *= 0.5
    quiet.write(tmp_path / "normal_quiet.h5")
    _rec(1500.0, 50.0, 6.0, 1, seed=2102).write(tmp_path / "slap.h5")
    assert main(["diagnose", "--model", str(tabled), "--calibration", str(tmp_path / "normal_quiet.h5"),
                 str(tmp_path / "slap.h5")]) == 0
    out = capsys.readouterr()
    assert "per-harmonic gains and reference gain" in out.err
    from pistonslap.classifiers.cli import rereference
    back = DiagnosisPipeline.load(tabled)
    rereference(back, [str(tmp_path / "normal_quiet.h5")])
    assert back.reference_gains["points"] == [[1500.0, 50.0]]
    g = back.reference_gains["gains"][0]
    # squared envelope of a chain at half sensitivity: about 4x the gain in most harmonics
    assert 2.5 < float(sorted(g)[len(g) // 2]) < 6.5


def test_diagnose_refuses_a_dead_sensor_and_notes_an_unlike_level(model_dir, tmp_path, capsys):
    dead = _rec(1500.0, 50.0, 1.0, 1, seed=2201)
    dead["accel"].data[:] = 0.0
    dead.write(tmp_path / "dead.h5")
    assert main(["diagnose", "--model", str(model_dir), str(tmp_path / "dead.h5")]) == 2
    err = capsys.readouterr().err
    assert "accel: every sample equals 0" in err and "Traceback" not in err
    # a normal engine recorded in g but labelled m/s^2: diagnosed, with a note saying so
    g = _rec(1500.0, 50.0, 1.0, 1, seed=2202)
    g["accel"].data[:] /= 9.81
    g.write(tmp_path / "in_g.h5")
    assert main(["diagnose", "--model", str(model_dir), str(tmp_path / "in_g.h5")]) == 0
    out = capsys.readouterr()
    assert json.loads(out.out)["recording"].endswith("in_g.h5")
    assert "quieter than anything it was trained on" in out.err


def test_diagnose_notes_a_cylinder_located_without_pressure_or_cam(model_dir, tmp_path, capsys):
    with_cam = _rec(2000.0, 80.0, 6.0, 3, seed=2301)
    with_cam.write(tmp_path / "cam.h5")
    no_cam = _rec(2000.0, 80.0, 6.0, 3, seed=2301)
    del no_cam.channels["cam"]
    no_cam.write(tmp_path / "no_cam.h5")
    assert main(["diagnose", "--model", str(model_dir), str(tmp_path / "cam.h5")]) == 0
    out = capsys.readouterr()
    assert json.loads(out.out)["slap"] is True and "located without" not in out.err
    assert main(["diagnose", "--model", str(model_dir), str(tmp_path / "no_cam.h5")]) == 0
    out = capsys.readouterr()
    res = json.loads(out.out)
    assert res["slap"] is True
    twin = {1: 4, 4: 1, 2: 3, 3: 2}[res["cylinder"]]
    assert (f"cylinder {res['cylinder']} located without a pressure_1 or cam channel, possibly "
            f"cylinder {twin} instead: ") in out.err
    assert "the cycle is off by 360 deg" in out.err


def test_diagnose_tells_the_firing_tdc_by_the_training_maps(model_dir, tmp_path, capsys):
    from pistonslap.classifiers.crank_maps import CrankMapReference

    def rec_near_1(speed, load, ratio, cyl, seed):
        # the sensor is nearest cylinder 1: its combustion reads loudest, cylinder 4's (360 deg
        # later) quietest - what tells the two revolutions apart (the maps' whole-cycle pattern)
        bursts = [(40.0, 5.0), (220.0, 3.0), (400.0, 1.5), (580.0, 3.0)]
        if ratio > 1:
            bursts.append((15.0 + 180.0 * firing_slot(cyl), 4.0 * (ratio - 1) * load / 80.0))
        return synthetic.synthetic_recording(speed, duration_s=0.5, bursts=bursts, noise_std=0.5,
                                             cam=True, amplitude_jitter=0.05, seed=seed, load_Nm=load)
    # training recordings that know their stroke (cam), as the main job's simulations do
    train = [rec_near_1(s, q, r, c, seed=2400 + 10 * c + int(r) + int(s / 100))
             for s in (1500.0, 3000.0) for q in (50.0, 110.0) for r, c in ((1.0, 1), (6.0, 1), (6.0, 4))]
    pipe = DiagnosisPipeline.load(model_dir)
    pipe.crank_maps_ = CrankMapReference.from_recordings(train)
    with_maps = pipe.save(tmp_path / "with_maps")
    assert DiagnosisPipeline.load(with_maps).crank_maps_.maps.shape == (12, 5, 72)
    # cylinder 4 slaps 15 deg after its firing TDC, 360 deg after cylinder 1's: the vibration's
    # guess takes that revolution for cylinder 1's firing one
    rec = rec_near_1(1500.0, 50.0, 6.0, 4, seed=2501)
    rec.write(tmp_path / "cam.h5")
    del rec.channels["cam"]
    rec.write(tmp_path / "no_cam.h5")
    out = {}
    for name, model in (("cam", model_dir), ("guess", model_dir), ("maps", with_maps)):
        f = tmp_path / ("cam.h5" if name == "cam" else "no_cam.h5")
        assert main(["diagnose", "--model", str(model), str(f)]) == 0
        cap = capsys.readouterr()
        out[name] = (json.loads(cap.out)["cylinder"], cap.err)
    assert out["cam"][0] == 4 and "located without" not in out["cam"][1]
    assert out["guess"][0] == 1 and "possibly cylinder 4 instead" in out["guess"][1]
    assert out["maps"][0] == 4
    assert ("cylinder 4 located without a pressure_1 or cam channel, the firing TDC told by the "
            "training recordings' crank-window maps at 1500 rpm / 50 N m (one revolution after "
            "the vibration's guess") in out["maps"][1]
    with pytest.raises(ValueError, match="does not know its firing TDC"):
        CrankMapReference.from_recordings([rec])
    # a stated speed 8 % off the tacho's: diagnosed (with notes), the vibration's guess kept
    rec.speed_rpm = 1620.0
    rec.write(tmp_path / "speed_off.h5")
    assert main(["diagnose", "--model", str(with_maps), str(tmp_path / "speed_off.h5")]) == 0
    err = capsys.readouterr().err
    assert "the firing TDC stays the vibration's guess: the recording's crank-window maps could not" in err

    # the maps' second opinion: labelled maps, saved and loaded with the model
    labels = [c if r > 1 else 0 for s_ in (1500.0, 3000.0) for q in (50.0, 110.0)
              for r, c in ((1.0, 1), (6.0, 1), (6.0, 4))]
    pipe.crank_maps_ = CrankMapReference.from_recordings(train, labels)
    agree = pipe.save(tmp_path / "labelled")
    assert DiagnosisPipeline.load(agree).crank_maps_.cylinder.tolist() == labels
    # labels swapped (cylinder 4's slap maps called cylinder 2's): the note names the disagreement
    pipe.crank_maps_ = CrankMapReference.from_recordings(train, [2 if c == 4 else c for c in labels])
    swapped = pipe.save(tmp_path / "swapped")
    assert main(["diagnose", "--model", str(swapped), str(tmp_path / "cam.h5")]) == 0
    assert "crank-window maps" not in capsys.readouterr().err      # only when asked for
    for model, expect in ((agree, None), (swapped, 2)):
        assert main(["diagnose", "--second-opinion", "--model", str(model), str(tmp_path / "cam.h5")]) == 0
        cap = capsys.readouterr()
        assert json.loads(cap.out)["cylinder"] == 4
        if expect is None:
            assert "crank-window maps" not in cap.err
        else:
            assert ("cylinder 4 located by the PNN, but the training recordings' crank-window maps at "
                    "1500 rpm / 50 N m point to cylinder 2") in cap.err
    normal = rec_near_1(1500.0, 50.0, 1.0, 1, seed=2502)
    normal.write(tmp_path / "normal.h5")
    assert main(["diagnose", "--second-opinion", "--model", str(agree), str(tmp_path / "normal.h5")]) == 0
    cap = capsys.readouterr()
    # the symmetric synthetic engine MLP1 learned reads this louder cylinder 1 as slap; the maps
    # of the engine itself do not, and the note says so
    assert json.loads(cap.out)["slap"] is True
    assert ("but the nearest of the training recordings' crank-window maps at 1500 rpm / 50 N m is a "
            "normal one") in cap.err
    assert "located by the PNN, but" not in cap.err      # no cylinder opinion on a normal map


def test_diagnose_takes_a_tacho_edge_off_tdc(model_dir, tmp_path, capsys):
    # the same engine recorded with its tacho edge 40 deg after TDC: the harmonics' phases
    # move (n x 20 deg), the amplitudes do not; --tacho-offset-deg puts them back
    def rec(offset):
        bursts = list(COMBUSTION) + [(15.0 + 180.0 * firing_slot(2), 4.0 * 5.0)]
        return synthetic.synthetic_recording(2000.0, duration_s=0.5, bursts=bursts, noise_std=0.5,
                                             cam=True, amplitude_jitter=0.05, seed=77, load_Nm=80.0,
                                             tacho_offset_deg=offset)
    rec(0.0).write(tmp_path / "at_tdc.h5")
    rec(40.0).write(tmp_path / "off.h5")

    def run(f, *opt):
        assert main(["diagnose", "--model", str(model_dir), *opt, str(tmp_path / f)]) == 0
        return json.loads(capsys.readouterr().out)
    ref, off, fixed = run("at_tdc.h5"), run("off.h5"), run("off.h5", "--tacho-offset-deg", "40")
    assert ref["cylinder"] == 2 and fixed["cylinder"] == 2
    assert off["cylinder"] != 2                  # left as recorded, the phases point elsewhere
    assert off["p_slap"] == pytest.approx(ref["p_slap"], abs=0.05)
    assert fixed["p_slap"] == pytest.approx(ref["p_slap"], abs=0.05)
    assert fixed["severity"] == pytest.approx(ref["severity"], abs=0.05)
    assert main(["diagnose", "--model", str(model_dir), "--tacho-offset-deg", "400",
                 str(tmp_path / "off.h5")]) == 2
    err = capsys.readouterr().err
    assert "tacho_offset_deg" in err and "400" in err and "Traceback" not in err
