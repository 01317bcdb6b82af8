"""Three-stage DiagnosisPipeline, its saved form, and the seed's training design."""
import copy
import json

import numpy as np
import pytest
from sklearn.base import clone

from pistonslap.classifiers import (PNN, DetectionMLP, DiagnosisPipeline, FeatureSet, ModelError,
                                    SeverityMLP, build_seed_design, evaluate_stages,
                                    labels_from_clearance_factors, vary_features)
from pistonslap.classifiers.synthetic import make_cases, make_grid
from pistonslap.config import PistonslapError

KEYS = {"slap", "p_slap", "cylinder", "severity", "clearance_ratio"}


@pytest.fixture(scope="module")
def train():
    return make_grid(seed=1)


@pytest.fixture(scope="module")
def test_set():
    return make_grid(clearance_ratios=(3.0, 4.5, 6.0, 8.0), loads_Nm=(60.0, 100.0), seed=7,
                     n_variations=1)


@pytest.fixture(scope="module")
def pipe(train):
    return DiagnosisPipeline(signal_settings={"band_hz": [400.0, 3200.0], "n_harmonics": 40}
                             ).fit(**train.fit_kwargs())


def test_pipeline_detects_locates_and_rates(pipe, test_set):
    out = pipe.diagnose(test_set.amplitudes, test_set.phases_deg, test_set.speed_rpm,
                        test_set.load_Nm)
    assert len(out) == len(test_set) and all(set(o) == KEYS for o in out)
    slap = np.array([o["slap"] for o in out])
    assert np.array_equal(slap, test_set.y_slap == 1)
    st = pipe.stages(test_set.amplitudes, test_set.phases_deg, test_set.speed_rpm,
                     test_set.load_Nm)
    assert np.array_equal(st["slap"], slap)
    np.testing.assert_allclose([o["severity"] for o in out if o["slap"]], st["severity"][slap],
                               rtol=1e-12)
    for o, cyl, ratio in zip(out, test_set.cylinder, test_set.clearance_ratio):
        assert isinstance(o["slap"], bool) and isinstance(o["p_slap"], float)
        if o["slap"]:
            assert o["cylinder"] == cyl
            assert o["clearance_ratio"] == pytest.approx(6 * o["severity"])
            assert o["clearance_ratio"] == pytest.approx(ratio, rel=0.1)
        else:
            assert o["cylinder"] is None and o["severity"] is None and o["clearance_ratio"] is None


def test_evaluate_stages_scores_and_targets(pipe, test_set):
    st = pipe.stages(test_set.amplitudes, test_set.phases_deg, test_set.speed_rpm,
                     test_set.load_Nm)
    ev = evaluate_stages(st, test_set.y_slap, test_set.cylinder, test_set.clearance_ratio)
    json.dumps(ev)
    n_slap, n_normal = (test_set.y_slap == 1).sum(), (test_set.y_slap == 0).sum()
    assert ev["detection"]["confusion"] == [[n_normal, 0], [0, n_slap]]
    assert np.trace(ev["localization"]["confusion"]) == n_slap
    assert set(ev["severity"]["levels"]) == {"3", "4.5", "6", "8"}
    assert all(t["met"] for t in ev["targets"].values()), ev["targets"]
    # a wrong cylinder and a false alarm are counted and fail their targets
    bad = {k: v.copy() for k, v in st.items()}
    first_slap, first_normal = np.flatnonzero(test_set.y_slap == 1)[0], np.flatnonzero(
        test_set.y_slap == 0)[0]
    bad["cylinder"][first_slap] = bad["cylinder"][first_slap] % 4 + 1
    bad["slap"][first_normal] = True
    ev = evaluate_stages(bad, test_set.y_slap, test_set.cylinder, test_set.clearance_ratio)
    assert ev["detection"]["false_alarms"] == 1
    assert not ev["targets"]["detection_no_false_alarm"]["met"]
    assert not ev["targets"]["localization_all_correct"]["met"]
    assert ev["targets"]["detection_all_slap_found"]["met"]


def test_stages_report_every_row_and_the_speed_model(pipe, test_set):
    st = pipe.stages(test_set.amplitudes, test_set.phases_deg, 2600.0, test_set.load_Nm)
    assert all(v.shape == (len(test_set),) for v in st.values())
    assert np.all(st["severity_model_rpm"] == 3000.0)


def test_no_slap_means_no_rating_even_at_zero_load(pipe, test_set):
    normal = test_set.y_slap == 0
    out = pipe.diagnose(test_set.amplitudes[normal], test_set.phases_deg[normal], 2000.0, 0.0)
    assert not any(o["slap"] for o in out)
    # the ungated stages do not rate at no load either (MLP2 reads amplitudes per N m)
    st = pipe.stages(test_set.amplitudes[normal], test_set.phases_deg[normal], 2000.0, 0.0)
    assert np.isnan(st["severity"]).all() and np.isnan(st["clearance_ratio"]).all()


def test_single_row_input(pipe, test_set):
    one = pipe.diagnose(test_set.amplitudes[0], test_set.phases_deg[0], 2000.0, 80.0)
    assert len(one) == 1 and one[0]["slap"] is True


def test_save_load_round_trip_gives_identical_outputs(pipe, test_set, tmp_path):
    pipe.save(tmp_path / "model")
    assert sorted(p.name for p in (tmp_path / "model").iterdir()) == ["model.json", "weights.npz"]
    loaded = DiagnosisPipeline.load(tmp_path / "model")
    args = (test_set.amplitudes, test_set.phases_deg, test_set.speed_rpm, test_set.load_Nm)
    assert loaded.diagnose(*args) == pipe.diagnose(*args)
    a, b = loaded.stages(*args), pipe.stages(*args)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    assert loaded.signal_settings == {"band_hz": [400.0, 3200.0], "n_harmonics": 40}
    assert loaded.get_params()["amplitude_harmonics"] == pipe.amplitude_harmonics
    # saving again over the same folder works and still loads
    loaded.save(tmp_path / "model")
    assert DiagnosisPipeline.load(tmp_path / "model").diagnose(*args) == pipe.diagnose(*args)


def test_load_refuses_missing_or_corrupt_models(pipe, tmp_path):
    with pytest.raises(ModelError, match="no such model folder"):
        DiagnosisPipeline.load(tmp_path / "nothing")
    d = pipe.save(tmp_path / "m")
    (d / "weights.npz").write_bytes((d / "weights.npz").read_bytes()[:-10])
    with pytest.raises(ModelError, match="does not match"):
        DiagnosisPipeline.load(d)
    d = pipe.save(tmp_path / "m2")
    (d / "model.json").write_text("{not json")
    with pytest.raises(ModelError, match="not valid JSON"):
        DiagnosisPipeline.load(d)
    d = pipe.save(tmp_path / "m3")
    meta = json.loads((d / "model.json").read_text())
    del meta["stages"]["rater"]
    (d / "model.json").write_text(json.dumps(meta))
    with pytest.raises(ModelError, match="incomplete or corrupt"):
        DiagnosisPipeline.load(d)
    d = pipe.save(tmp_path / "m4")
    (d / "weights.npz").unlink()
    with pytest.raises(ModelError, match="weights.npz is missing"):
        DiagnosisPipeline.load(d)
    assert issubclass(ModelError, PistonslapError)


def test_pipeline_params_and_validation(train):
    p = DiagnosisPipeline(detector=DetectionMLP(hidden_layer_sizes=3), locator=PNN(rule="sum"),
                          rater=SeverityMLP(by_cylinder=False), phase_harmonics=(1, 2, 3))
    c = clone(p)
    assert c.get_params()["locator__rule"] == "sum"
    with pytest.raises(ValueError, match="harmonic numbers 1..40"):
        clone(p).set_params(phase_harmonics=(0, 2)).fit(**train.fit_kwargs())
    with pytest.raises(ValueError, match="one per row"):
        kw = train.fit_kwargs()
        kw["y_slap"] = kw["y_slap"][:-1]
        clone(p).fit(**kw)
    fitted = clone(p).fit(**train.fit_kwargs())
    assert fitted.rater_.groups_ == [(1500.0, 0), (2000.0, 0), (3000.0, 0)]
    with pytest.raises(ValueError, match="as trained"):
        fitted.diagnose(train.amplitudes[:, :20], train.phases_deg[:, :20], 2000, 80)


# ---------------------------------------------------------- training design
def test_seed_design_is_288_slap_and_112_normal():
    grid = [(s, L) for s in (1500.0, 2000.0, 3000.0) for L in (50.0, 80.0, 110.0)]
    rows = [(s, L, r, c) for s, L in grid for r in (3.0, 6.0) for c in (1, 2, 3, 4)]
    rows += [(s, L, 1.0, 0) for s, L in grid]
    s, L, r, c = (np.array(v) for v in zip(*rows))
    base = make_cases(s, L, r, np.where(c == 0, 1, c))
    assert len(base) == 81
    design = build_seed_design(base, seed=3)
    assert (design.y_slap == 1).sum() == 288 and (design.y_slap == 0).sum() == 112
    counts = np.bincount(design.case_id, minlength=81)
    assert np.all(counts[:72] == 4)
    assert sorted(counts[72:].tolist()) == [12] * 5 + [13] * 4
    # variations differ from each other and from the base case, by about 5 %
    first = design.amplitudes[design.case_id == 0]
    assert np.unique(first, axis=0).shape[0] == 4
    rel = np.abs(first / base.amplitudes[0] - 1)
    assert 0.005 < rel.mean() < 0.08
    assert set(design.cylinder[design.y_slap == 1]) == {1, 2, 3, 4}
    assert set(design.cylinder[design.y_slap == 0]) == {0}
    np.testing.assert_allclose(np.unique(design.y_severity[design.y_slap == 1]), [0.5, 1.0])
    again = build_seed_design(base, seed=3)
    np.testing.assert_array_equal(again.amplitudes, design.amplitudes)


def test_vary_features_perturbs_the_complex_harmonic():
    a, p = vary_features(np.ones((1, 40)), np.zeros((1, 40)), 2000, rel_std=0.05, seed=0)
    assert a.shape == (2000, 40)
    c = a * np.exp(1j * np.deg2rad(p)) - 1.0
    assert np.sqrt(np.mean(np.abs(c) ** 2)) == pytest.approx(0.05, rel=0.05)
    assert np.std(np.deg2rad(p)) == pytest.approx(0.05 / np.sqrt(2), rel=0.1)
    a0, p0 = vary_features(np.ones((3, 4)), np.zeros((3, 4)), 2, rel_std=0.0)
    np.testing.assert_array_equal(a0, 1.0)
    a1, _ = vary_features(np.ones((1, 2)), np.zeros((1, 2)), 500, rel_std=[0.0, 0.1], seed=1)
    assert np.all(a1[:, 0] == 1.0) and 0.03 < np.std(a1[:, 1]) < 0.1
    with pytest.raises(ValueError, match="rel_std"):
        vary_features(np.ones((1, 2)), np.zeros((1, 2)), 2, rel_std=-0.1)


def test_labels_from_clearance_factors():
    assert labels_from_clearance_factors(None) == (1.0, 0)
    assert labels_from_clearance_factors([1, 1, 1, 1]) == (1.0, 0)
    assert labels_from_clearance_factors([1, 6, 1, 1]) == (6.0, 2)
    with pytest.raises(ValueError, match="at most one"):
        labels_from_clearance_factors([3, 1, 1, 3])


def test_plots_return_figures(pipe, test_set, tmp_path):
    from pistonslap.classifiers import plots
    from pistonslap.classifiers.selection import SelectionTable
    st = pipe.stages(test_set.amplitudes, test_set.phases_deg, test_set.speed_rpm,
                     test_set.load_Nm)
    ev = evaluate_stages(st, test_set.y_slap, test_set.cylinder, test_set.clearance_ratio)
    s = test_set.y_slap == 1
    figs = [plots.plot_detection_outputs(st["p_slap"], test_set.y_slap),
            plots.plot_severity_outputs(st["severity"][s], test_set.clearance_ratio[s]),
            plots.plot_confusion(ev["localization"]["confusion"], [1, 2, 3, 4]),
            plots.plot_selection_table(SelectionTable("hidden_layer_sizes", [2, 5],
                                                      np.array([[0.1, 0.2], [0.05, 0.07]])))]
    for i, fig in enumerate(figs):
        fig.savefig(tmp_path / f"f{i}.png")
        assert (tmp_path / f"f{i}.png").stat().st_size > 1000
    import matplotlib.pyplot as plt
    plt.close("all")


def test_feature_set_checks_rows():
    with pytest.raises(ValueError, match="one per row"):
        FeatureSet(np.ones((3, 40)), np.zeros((3, 40)), [1500, 1500], 80, 1, 0, 0)
    with pytest.raises(ValueError, match="cylinder 1..4"):
        FeatureSet(np.ones((1, 40)), np.zeros((1, 40)), 1500, 80, 3.0, 0, 0)


def test_a_rater_that_learned_nothing_gives_no_severity(train, test_set):
    # at 3000 rpm the 6x rows are copies of the 3x rows: MLP2 there cannot separate them
    amp, y = train.amplitudes.copy(), train.y_severity
    at = (train.speed_rpm == 3000.0) & (train.y_slap == 1)
    for c in np.unique(train.cylinder[at]):
        lo = np.flatnonzero(at & (train.cylinder == c) & (y == 0.5))
        hi = np.flatnonzero(at & (train.cylinder == c) & (y == 1.0))
        amp[hi] = amp[lo[np.arange(hi.size) % lo.size]]
    kw = {**train.fit_kwargs(), "amplitudes": amp}
    p = DiagnosisPipeline(signal_settings={"band_hz": [400.0, 3200.0], "n_harmonics": 40},
                          severity_inputs="envelope_rms",
                          rater=SeverityMLP(hidden_layer_sizes=2, alpha=1.0, by_cylinder=True)).fit(**kw)
    out = p.diagnose(test_set.amplitudes, test_set.phases_deg, test_set.speed_rpm, test_set.load_Nm)
    for o, s in zip(out, test_set.speed_rpm):
        if o["slap"]:
            assert (o["severity"] is None) == (s == 3000.0)
            assert (o["clearance_ratio"] is None) == (s == 3000.0)
    assert any(o["slap"] and o["severity"] is not None for o in out)


def test_level_range_tells_recordings_unlike_the_training_rows(pipe, train, test_set, tmp_path):
    from pistonslap.classifiers.cli import LEVEL_MARGIN_DECADES, level_note
    lo, hi = pipe.level_range_
    lv = pipe.level_excess(train.amplitudes, train.speed_rpm, train.load_Nm, gain=1.0)
    assert lo == pytest.approx(lv.min()) and hi == pytest.approx(lv.max()) and lo < 0 < hi
    row = (test_set.amplitudes[:1], test_set.speed_rpm[:1], test_set.load_Nm[:1])
    assert level_note(pipe, *row) is None
    # a channel in g stored as m/s^2: the squared envelope ~96x too small
    quiet = level_note(pipe, row[0] / 9.81 ** 2, *row[1:])
    assert quiet is not None and "quieter than anything it was trained on" in quiet
    own = float(pipe.level_excess(*row)[0])
    scale = 10 ** (hi + LEVEL_MARGIN_DECADES + 0.1 - own)
    assert "louder" in level_note(pipe, row[0] * scale, *row[1:])
    loaded = DiagnosisPipeline.load(pipe.save(tmp_path / "m"))
    assert loaded.level_range_ == pytest.approx(pipe.level_range_)
    # a model saved before the level range existed loads without it (no check, no note)
    meta = json.loads((tmp_path / "m" / "model.json").read_text())
    meta.pop("level_range")
    (tmp_path / "m" / "model.json").write_text(json.dumps(meta))
    old = DiagnosisPipeline.load(tmp_path / "m")
    assert not hasattr(old, "level_range_") and level_note(old, row[0] / 1e3, *row[1:]) is None


def test_range_note_tells_untrained_or_uncalibrated_operating_points(pipe):
    from pistonslap.classifiers.cli import range_note
    pts = pipe.baseline_points_
    s, q = float(pts[0, 0]), float(pts[0, 1])
    assert range_note(pipe, s, q) is None
    between = range_note(pipe, 0.5 * (pts[:, 0].min() + pts[:, 0].max()) + 7.0, q)
    assert between is not None and "was not trained there" in between and "no calibration" not in between
    far = range_note(pipe, 2.0 * pts[:, 0].max(), 3.0 * pts[:, 1].max())
    assert "outside the trained range" in far and "speed_rpm and load_Nm" in far
    # trained at every point, reference gains measured at the first only
    ref = copy.deepcopy(pipe).set_params(reference_gains={"points": [[s, q]],
                                                          "gains": [[1.0] * pipe.n_harmonics_]})
    assert range_note(ref, s, q) is None
    other = range_note(ref, float(pts[-1, 0]), float(pts[-1, 1]))
    assert "no calibration recording was made there" in other and "not trained" not in other
    assert "--calibration" in other
    # calibrated at a point the model was not trained at: read against that calibration
    mid = [0.5 * (pts[:, 0].min() + pts[:, 0].max()) + 7.0, q]
    cal = copy.deepcopy(pipe).set_params(reference_gains={"points": [[s, q], mid],
                                                          "gains": [[1.0] * pipe.n_harmonics_] * 2})
    assert range_note(cal, *mid) is None


def test_no_load_is_diagnosed_but_not_rated(pipe, test_set):
    from pistonslap.classifiers.cli import model_notes
    slap = np.flatnonzero(test_set.y_slap == 1)[:3]
    A, P, s = test_set.amplitudes[slap], test_set.phases_deg[slap], test_set.speed_rpm[slap]
    loaded = pipe.diagnose(A, P, s, test_set.load_Nm[slap])
    idle = pipe.diagnose(A, P, s, np.array([0.0, test_set.load_Nm[slap][1], 0.0]))
    assert [d["severity"] for d in idle[::2]] == [None, None]
    assert idle[1] == loaded[1]                                   # the loaded row as before
    st = pipe.stages(A, P, s, np.array([0.0, test_set.load_Nm[slap][1], 0.0]))
    assert np.isnan(st["severity"][[0, 2]]).all() and np.isfinite(st["severity"][1])
    assert idle[0]["slap"] and idle[0]["cylinder"] is not None       # still detected and located
    notes = model_notes(pipe, A[:1], float(s[0]), 0.0, idle[0])
    assert any("severity not rated at load_Nm = 0" in n for n in notes)
