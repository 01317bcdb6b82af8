"""Level and phase referencing, the envelope-RMS severity input and the severity floor."""
import copy
import json

import numpy as np
import pytest
from sklearn.base import clone

from pistonslap.classifiers import (DiagnosisPipeline, ModelError, envelope_rms, reference_gain,
                                    severity_from_clearance_ratio)
from pistonslap.classifiers.normal_engine import excess_phases, normal_baseline
from pistonslap.classifiers.points import at_points, point_weights
from pistonslap.classifiers.synthetic import make_cases, make_grid
from pistonslap.signal import two_cycle_harmonics


@pytest.fixture(scope="module")
def train():
    return make_grid(seed=1)


@pytest.fixture(scope="module")
def referenced(train):
    return DiagnosisPipeline(severity_inputs="envelope_rms", phase_reference="normal",
                             severity_floor=1 / 6).fit(**train.fit_kwargs())


def test_envelope_rms_is_the_rms_about_the_mean_of_the_cycle():
    th = np.arange(1440) / 1440 * 2 * np.pi
    x = 5.0 + 3.0 * np.cos(4 * th + 0.3) + 1.5 * np.sin(11 * th) + 0.5 * np.cos(37 * th - 1.0)
    amp, _ = two_cycle_harmonics(x, 40)
    assert envelope_rms(amp) == pytest.approx(np.std(x), rel=1e-9)
    both = envelope_rms(np.vstack([amp, 2 * amp]))
    np.testing.assert_allclose(both, [np.std(x), 2 * np.std(x)], rtol=1e-9)
    with pytest.raises(ValueError, match="n_harmonics"):
        envelope_rms(np.zeros((2, 3, 4)))


def test_reference_gain_is_the_simulated_over_recorded_normal_level():
    rng = np.random.default_rng(0)
    sim = rng.uniform(1, 2, (3, 40))
    pts = [(1500, 80), (2000, 80), (3000, 80)]
    cal = np.vstack([sim[1] / 2.5, sim[1] / 2.5, sim[2] / 1.6])
    g, per = reference_gain(sim, pts, cal, [(2000, 80), (2000, 80.0), (3000, 80)])
    assert [p["ratio"] for p in per] == pytest.approx([2.5, 1.6])
    assert g == pytest.approx(np.sqrt(2.5 * 1.6))          # geometric mean over points
    assert per[0]["n_calibration"] == 2 and per[0]["n_sim"] == 1
    g, per = reference_gain(sim, pts, cal[:1], [(2500, 80)])   # nothing shared: no referencing
    assert (g, per) == (1.0, [])
    with pytest.raises(ValueError, match="one"):
        reference_gain(sim, pts[:2], cal, [(2000, 80)] * 3)


def test_reference_gain_scales_the_detector_inputs_only(train):
    base = DiagnosisPipeline(severity_inputs="envelope_rms").fit(**train.fit_kwargs())
    quiet = make_cases([2000.0] * 4, [80.0] * 4, [3.0, 3.0, 6.0, 1.0], [1, 3, 2, 0])
    A, P = quiet.amplitudes / 3.0, quiet.phases_deg   # an engine 3x quieter than the model
    ref = copy.deepcopy(base).set_params(reference_gain=3.0)
    np.testing.assert_allclose(ref.detect(A), base.detect(3.0 * A))
    np.testing.assert_array_equal(ref.locate(P), base.locate(P))   # raw phases: gain-free
    assert not np.allclose(ref.detect(A), base.detect(A))
    # severity: the model's own scale, not referenced
    np.testing.assert_array_equal(ref.rate(A, 2000.0, 80.0, [1, 3, 2, 1]),
                                  base.rate(A, 2000.0, 80.0, [1, 3, 2, 1]))
    with pytest.raises(ValueError, match="reference_gain"):
        clone(base).set_params(reference_gain=0.0).fit(**train.fit_kwargs())


def test_normal_baseline_and_excess_phases():
    A = np.array([[2.0, 1.0], [4.0, 1.0], [1.0, 1.0]])
    P = np.array([[0.0, 90.0], [0.0, 90.0], [180.0, 0.0]])
    pts, B = normal_baseline(A, P, [2000.0, 2000.4, 3000.0], [80.0, 80.0, 80.0])
    np.testing.assert_allclose(pts, [[2000, 80], [3000, 80]])
    np.testing.assert_allclose(B[0], [3.0, 1j], atol=1e-12)
    # at or beyond the edge speeds: that point alone; between them: linear in speed
    np.testing.assert_allclose(point_weights(pts, [1500, 2600, 9000], [0, 80, 80]),
                               [[1, 0], [0.4, 0.6], [0, 1]])
    # a row equal to 2 x the baseline at 3000 rpm: excess = baseline, same phase;
    # a row with only the baseline plus a small opposite part: phase flips
    ex = excess_phases([[2.0, 2.0], [0.5, 1.0]], [[180.0, 0.0], [180.0, 0.0]], [3000.0] * 2,
                       [80.0] * 2, pts, B)
    np.testing.assert_allclose(ex[0], [180.0, 0.0], atol=1e-9)
    assert abs(ex[1, 0]) == pytest.approx(0.0, abs=1e-9)


def test_phase_reference_locates_slap_of_an_engine_louder_than_the_model():
    # toy engine with its normal pattern 3x the generator's; the test engine's normal is
    # twice the model's (its calibration says: reference_gain 0.5) and its slaps are
    # weak (1.5x). Raw phases of normal + slap then sit between the trained clusters;
    # the excess over the referenced normal is the slap's own pattern, as in training
    tr = make_grid(clearance_ratios=(3.0, 6.0), n_variations=2, seed=3)
    cplx = lambda fs: fs.amplitudes * np.exp(1j * np.deg2rad(fs.phases_deg))
    normal_of = lambda fs: cplx(make_cases(fs.speed_rpm, fs.load_Nm, np.ones(len(fs)),
                                           np.zeros(len(fs), int)))
    C = cplx(tr) + 2 * normal_of(tr)
    kw = {**tr.fit_kwargs(), "amplitudes": np.abs(C), "phases_deg": np.angle(C, deg=True)}
    te = make_cases([1500.0, 2000.0, 3000.0] * 4, [80.0] * 12, [1.5] * 12, np.repeat([1, 2, 3, 4], 3))
    Ct = cplx(te) + 5 * normal_of(te)
    args = (np.abs(Ct), np.angle(Ct, deg=True), te.speed_rpm, 80.0)
    right = {}
    for ref in ("none", "normal"):
        p = DiagnosisPipeline(phase_reference=ref, phase_harmonics=(2, 3, 5, 7)).fit(**kw)
        right[ref] = int(np.sum(p.set_params(reference_gain=0.5).stages(*args)["cylinder"]
                                == te.cylinder))
    assert right["normal"] == 12
    assert right["none"] <= 6


def test_envelope_rms_rater_and_floor(referenced, train):
    te = make_cases([2000.0] * 4, [80.0] * 4, [3.0, 6.0, 8.0, 1.05], [1, 1, 1, 1])
    st = referenced.stages(te.amplitudes, te.phases_deg, 2000.0, 80.0)
    assert referenced.rater_.n_features_in_ == 1
    sev = st["severity"]
    assert sev[0] < sev[1] < sev[2]                      # monotone in clearance
    assert sev[2] > 1.0                                  # 8x reads past the trained 6x
    assert sev.min() >= 1 / 6
    raw = clone(referenced).set_params(severity_floor=None).fit(**train.fit_kwargs())
    r = raw.rate(te.amplitudes, 2000.0, 80.0, [1, 1, 1, 1])
    np.testing.assert_allclose(np.maximum(r, 1 / 6), sev)
    assert severity_from_clearance_ratio(1.0) == pytest.approx(1 / 6)
    with pytest.raises(ValueError, match="severity_harmonics"):
        clone(referenced).set_params(severity_harmonics=(1, 2)).fit(**train.fit_kwargs())
    with pytest.raises(ValueError, match="severity_inputs"):
        clone(referenced).set_params(severity_inputs="rms").fit(**train.fit_kwargs())
    with pytest.raises(ValueError, match="phase_reference"):
        clone(referenced).set_params(phase_reference="healthy").fit(**train.fit_kwargs())


def test_locate_needs_amplitudes_with_phase_reference(referenced, train):
    with pytest.raises(ValueError, match="needs amplitudes"):
        referenced.locate(train.phases_deg[:3])
    c = referenced.locate(train.phases_deg[:3], train.amplitudes[:3], train.speed_rpm[:3],
                          train.load_Nm[:3])
    assert c.shape == (3,)


def test_referenced_model_round_trip_and_old_models_load(referenced, train, tmp_path):
    pipe = clone(referenced).set_params(reference_gain=1.7).fit(**train.fit_kwargs())
    d = pipe.save(tmp_path / "m")
    loaded = DiagnosisPipeline.load(d)
    args = (train.amplitudes[::7], train.phases_deg[::7], train.speed_rpm[::7], train.load_Nm[::7])
    assert loaded.diagnose(*args) == pipe.diagnose(*args)
    for k in ("severity_inputs", "phase_reference", "severity_floor", "reference_gain"):
        assert loaded.get_params()[k] == pipe.get_params()[k]
    np.testing.assert_array_equal(loaded.baseline_, pipe.baseline_)
    # a model saved before these options existed loads with the seed's behaviour
    seed = DiagnosisPipeline().fit(**train.fit_kwargs())
    d2 = seed.save(tmp_path / "old")
    meta = json.loads((d2 / "model.json").read_text())
    for k in ("severity_inputs", "phase_reference", "severity_floor", "reference_gain"):
        del meta[k]
    (d2 / "model.json").write_text(json.dumps(meta))
    old = DiagnosisPipeline.load(d2)
    assert (old.severity_inputs, old.phase_reference, old.severity_floor, old.reference_gain) == (
        "harmonics", "none", None, 1.0)
    assert old.diagnose(*args) == seed.diagnose(*args)
    # a referenced model whose baseline arrays are gone is refused
    nobase = copy.deepcopy(seed)
    del nobase.baseline_, nobase.baseline_points_
    d3 = nobase.save(tmp_path / "broken")
    m3 = json.loads((d3 / "model.json").read_text())
    m3["phase_reference"] = "normal"
    (d3 / "model.json").write_text(json.dumps(m3))
    with pytest.raises(ModelError, match="incomplete or corrupt"):
        DiagnosisPipeline.load(d3)


def test_reference_gain_from_normal_recordings_of_another_engine(train):
    pipe = DiagnosisPipeline().fit(**train.fit_kwargs())
    normal = make_cases([1500.0, 2000.0, 2000.0], [80.0] * 3, [1.0] * 3, [0] * 3)
    # an engine whose normal envelope is 2.5x weaker than the model's (sensor, path, clearance)
    g, per = pipe.reference_gain_from(normal.amplitudes / 2.5, normal.speed_rpm, normal.load_Nm)
    assert [(p["speed_rpm"], p["load_Nm"], p["n_calibration"]) for p in per] == [
        (1500.0, 80.0, 1), (2000.0, 80.0, 2)]
    assert g == pytest.approx(2.5, rel=0.05)    # the model's baseline is of varied rows
    # at a point the model was not trained at: against its baseline interpolated there
    assert 2500.0 not in pipe.baseline_points_[:, 0]
    there = at_points(np.abs(pipe.baseline_), pipe.baseline_points_, 2500.0, 80.0, geometric=True)
    g2, per2 = pipe.reference_gain_from(there / 2.5, 2500.0, 80.0)
    assert [(p["speed_rpm"], p["load_Nm"]) for p in per2] == [(2500.0, 80.0)]
    assert g2 == pytest.approx(2.5, rel=1e-9)
    nobase = copy.deepcopy(pipe)
    del nobase.baseline_
    with pytest.raises(ValueError, match="no normal baseline"):
        nobase.reference_gain_from(normal.amplitudes, normal.speed_rpm, normal.load_Nm)


def test_amplitude_reference_reads_log_ratio_to_the_normal_engine(train, tmp_path):
    from pistonslap.classifiers.normal_engine import excess_log_amplitudes, normal_amplitudes

    A = np.array([[2.0, 1.0], [4.0, 3.0], [1.0, 5.0]])
    pts, M = normal_amplitudes(A, [2000.0, 2000.4, 3000.0], [80.0, 80.0, 80.0])
    np.testing.assert_allclose(M, [[3.0, 2.0], [1.0, 5.0]])
    X = excess_log_amplitudes([[30.0, 2.0], [1.0, 50.0]], [2000.0, 3000.0], [80.0, 80.0], pts, M, gain=1.0)
    np.testing.assert_allclose(X, [[1.0, 0.0], [0.0, 1.0]], atol=1e-12)
    # between the points the baseline is their geometric blend (at 2500 rpm: sqrt(3 x 1), sqrt(2 x 5))
    X = excess_log_amplitudes([[np.sqrt(3.0), np.sqrt(10.0)]], [2500.0], [80.0], pts, M)
    np.testing.assert_allclose(X, [[0.0, 0.0]], atol=1e-12)
    # beyond them the edge point
    X = excess_log_amplitudes([[3.0, 2.0], [1.0, 5.0]], [1000.0, 4000.0], [200.0, 10.0], pts, M)
    np.testing.assert_allclose(X, 0.0, atol=1e-12)

    normal = train.y_slap == 0
    data = (train.amplitudes[normal], train.phases_deg[normal], train.speed_rpm[normal], train.load_Nm[normal])
    ref = DiagnosisPipeline(severity_inputs="envelope_rms", amplitude_reference="normal").fit(
        **train.fit_kwargs(), baseline_data=data)
    test = make_cases([2000.0] * 4, [80.0] * 4, [3.0, 6.0, 1.0, 1.0], [1, 3, 0, 0])
    p = ref.detect(test.amplitudes, test.speed_rpm, test.load_Nm)
    assert (p[:2] >= 0.5).all() and (p[2:] < 0.5).all()
    # a louder chain, referenced back by the gain, reads the same
    loud = copy.deepcopy(ref).set_params(reference_gain=0.25)
    np.testing.assert_allclose(loud.detect(4.0 * test.amplitudes, test.speed_rpm, test.load_Nm), p, rtol=1e-9)
    with pytest.raises(ValueError, match="speed_rpm and load_Nm"):
        ref.detect(test.amplitudes)
    ref.save(tmp_path / "m")
    back = DiagnosisPipeline.load(tmp_path / "m")
    assert back.amplitude_reference == "normal"
    np.testing.assert_allclose(back.detect(test.amplitudes, test.speed_rpm, test.load_Nm), p)
    got = back.diagnose(test.amplitudes, test.phases_deg, test.speed_rpm, test.load_Nm)
    assert [d["slap"] for d in got] == [True, True, False, False]
    with pytest.raises(ValueError, match="amplitude_reference"):
        clone(ref).set_params(amplitude_reference="x").fit(**train.fit_kwargs())


def test_reference_harmonic_gains_are_per_harmonic_and_point():
    from pistonslap.classifiers import reference_harmonic_gains
    rng = np.random.default_rng(3)
    sim = rng.uniform(1, 2, (3, 6))
    pts = [(1500, 80), (2000, 80), (3000, 80)]
    shape = np.array([1.0, 2.0, 0.5, 4.0, 1.0, 3.0])       # the real engine's other envelope shape
    cal = np.vstack([sim[1] / shape, sim[1] / shape * 1.1, sim[2] / 2.0])
    cal[2, 4] = 0.0                                        # a harmonic with no energy recorded
    table, per = reference_harmonic_gains(sim, pts, cal, [(2000, 80), (2000, 80), (3000, 80)])
    assert table["points"] == [[2000.0, 80.0], [3000.0, 80.0]]
    np.testing.assert_allclose(table["gains"][0], shape * 2 / 2.1)        # mean of the two runs
    g1 = np.array(table["gains"][1])
    np.testing.assert_allclose(np.delete(g1, 4), 2.0)
    assert g1[4] == pytest.approx(per[1]["ratio"])                       # falls back to the level
    assert per[0]["gain_range"] == pytest.approx([min(shape) / 1.05, max(shape) / 1.05])
    assert reference_harmonic_gains(sim, pts, cal[:1], [(2500, 80)]) == (None, [])


def test_reference_gains_make_a_differently_shaped_normal_engine_read_normal(train):
    base = DiagnosisPipeline(severity_inputs="envelope_rms", amplitude_reference="normal",
                             phase_reference="normal").fit(**train.fit_kwargs())
    rng = np.random.default_rng(4)
    n = base.n_harmonics_
    shape = np.exp(rng.normal(0.0, 0.7, n))                 # per-harmonic transfer difference
    i = int(np.argmax(point_weights(base.baseline_points_, 2000.0, 80.0)[0]))
    normal_model = base.baseline_amplitude_[i]
    calib = np.vstack([normal_model / shape] * 2)            # the real engine's normal runs
    table, per = base.reference_gains_from(calib, [2000.0] * 2, [80.0] * 2)
    assert [p["speed_rpm"] for p in per] == [2000.0]
    ref = copy.deepcopy(base).set_params(reference_gains=table)
    # the engine's own normal run reads exactly as the model's normal engine ...
    np.testing.assert_allclose(ref._detector_inputs(calib[:1], [2000.0], [80.0], ref._gain(calib[:1], 2000.0, 80.0)),
                               base._detector_inputs(normal_model[None], [2000.0], [80.0], 1.0), atol=1e-12)
    # at a point the model was not trained at, normal runs there make their own row of the
    # table (against the baseline interpolated there): such a run then reads its own level,
    # log10(A / calibration), whatever the interpolation's error
    other = calib[0] * np.exp(rng.normal(0.0, 0.3, n))
    t2, per2 = base.reference_gains_from(np.vstack([calib, other[None]]), [2000.0, 2000.0, 2500.0],
                                         [80.0, 80.0, 65.0])
    assert [(p["speed_rpm"], p["load_Nm"]) for p in per2] == [(2000.0, 80.0), (2500.0, 65.0)]
    at = copy.deepcopy(base).set_params(reference_gains=t2)
    x = at._detector_inputs(2.0 * other[None], [2500.0], [65.0], at._gain(other[None], 2500.0, 65.0))
    np.testing.assert_allclose(x, np.log10(2.0), atol=1e-12)
    # ... and the same table applies at the nearest point for other loads; a scalar gain cannot do it
    level = copy.deepcopy(base).set_params(reference_gain=float(per[0]["ratio"]))
    x_level = level._detector_inputs(calib[:1], [2000.0], [80.0], level._gain(calib[:1], 2000.0, 80.0))
    assert np.max(np.abs(x_level)) > 0.3
    # severity stays on the model's scale
    np.testing.assert_array_equal(ref.rate(calib, 2000.0, 80.0, [1, 1]), base.rate(calib, 2000.0, 80.0, [1, 1]))
    # saved and loaded with the model
    import tempfile
    with tempfile.TemporaryDirectory() as t:
        ref.save(t)
        back = DiagnosisPipeline.load(t)
    assert back.reference_gains == table
    np.testing.assert_allclose(back.detect(calib, 2000.0, 80.0), ref.detect(calib, 2000.0, 80.0))
    with pytest.raises(ValueError, match="reference_gains"):
        clone(base).set_params(reference_gains={"points": [[2000, 80]], "gains": [[0.0] * n]}).fit(
            **train.fit_kwargs())
    with pytest.raises(ValueError, match="reference_gains"):
        ref.set_params(reference_gains={"points": [[2000, 80]], "gains": [[1.0] * (n - 1)]}).detect(
            calib, 2000.0, 80.0)
