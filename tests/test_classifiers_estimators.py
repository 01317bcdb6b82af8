"""Stage estimators of pistonslap.classifiers on toy features shaped like the problem."""
import json
import warnings

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.exceptions import ConvergenceWarning
from sklearn.neural_network import MLPClassifier
from sklearn.utils.estimator_checks import check_estimator

from pistonslap.classifiers import (PNN, SEED_AMPLITUDE_HARMONICS, SEED_PHASE_HARMONICS,
                                    DetectionMLP, SeverityMLP, clearance_ratio_from_severity,
                                    embed_phases, fitness, select_hidden_size,
                                    severity_from_clearance_ratio)
from pistonslap.classifiers._layers import minmax_apply
from pistonslap.classifiers.synthetic import make_grid

AMP = np.array(SEED_AMPLITUDE_HARMONICS) - 1
PH = np.array(SEED_PHASE_HARMONICS) - 1


@pytest.fixture(scope="module")
def train():
    return make_grid(seed=1)  # 288 slap + 36 normal rows


@pytest.fixture(scope="module")
def test_set():
    # other noise, and loads the training never saw
    return make_grid(loads_Nm=(65.0, 95.0), seed=2, n_variations=2)


# ------------------------------------------------------------------ fitness
def test_fitness_is_eq6_mean_absolute_error():
    assert fitness([0.5, 1.0, 1.2], [0.5, 1.0, 1.0]) == pytest.approx(0.2 / 3)
    assert fitness(np.ones(4), np.zeros(4)) == 1.0
    with pytest.raises(ValueError, match="y_true has 2"):
        fitness([1, 2, 3], [1, 2])


# ---------------------------------------------------------------- detection
def test_detection_separates_slap_from_normal(train, test_set):
    det = DetectionMLP().fit(train.amplitudes[:, AMP], train.y_slap)
    p = det.predict_proba(test_set.amplitudes[:, AMP])
    assert p.shape == (len(test_set), 2)
    np.testing.assert_allclose(p.sum(axis=1), 1.0)
    assert np.array_equal(det.predict(test_set.amplitudes[:, AMP]), test_set.y_slap)
    assert fitness(p[:, 1], test_set.y_slap) < 0.02


def test_detection_forward_pass_matches_sklearn(train):
    """Our array-only forward pass gives sklearn's own probabilities."""
    X = train.amplitudes[:, AMP]
    det = DetectionMLP(hidden_layer_sizes=4, random_state=3).fit(X, train.y_slap)
    Z = minmax_apply(X, det.center_, det.half_range_)
    assert Z.min() == pytest.approx(-1) and Z.max() == pytest.approx(1)
    ref = MLPClassifier(hidden_layer_sizes=(4,), activation="logistic", solver="lbfgs",
                        alpha=det.alpha, max_iter=det.max_iter, tol=det.tol,
                        random_state=3).fit(Z, train.y_slap)
    np.testing.assert_allclose(det.predict_proba(X), ref.predict_proba(Z), rtol=0, atol=1e-12)


def test_detection_scaling_comes_from_training_only(train, test_set):
    det = DetectionMLP(hidden_layer_sizes=3).fit(train.amplitudes[:, AMP], train.y_slap)
    X = test_set.amplitudes[:, AMP]
    batch = det.predict_proba(X)[:, 1]
    one_by_one = np.array([det.predict_proba(X[i:i + 1])[0, 1] for i in range(0, len(X), 7)])
    np.testing.assert_allclose(batch[::7], one_by_one, rtol=1e-12, atol=0)


def test_detection_is_seeded(train):
    X = train.amplitudes[:, AMP]
    a = DetectionMLP(hidden_layer_sizes=3, random_state=5).fit(X, train.y_slap)
    b = DetectionMLP(hidden_layer_sizes=3, random_state=5).fit(X, train.y_slap)
    np.testing.assert_array_equal(a.coefs_[0], b.coefs_[0])


def test_detection_rejects_bad_labels(train):
    X = train.amplitudes[:30, AMP]
    with pytest.raises(ValueError, match="1 class"):
        DetectionMLP().fit(X, np.ones(30, dtype=int))
    with pytest.raises(ValueError, match="Only binary"):
        DetectionMLP().fit(X, np.arange(30) % 3)


# --------------------------------------------------------------------- PNN
@pytest.mark.parametrize("rule", ["average", "sum"])
def test_pnn_locates_every_cylinder(train, test_set, rule):
    s, st = train.y_slap == 1, test_set.y_slap == 1
    pnn = PNN(spread=0.3, rule=rule).fit(train.phases_deg[s][:, PH], train.cylinder[s])
    assert pnn.classes_.tolist() == [1, 2, 3, 4]
    pred = pnn.predict(test_set.phases_deg[st][:, PH])
    assert np.array_equal(pred, test_set.cylinder[st])
    proba = pnn.predict_proba(test_set.phases_deg[st][:, PH])
    assert proba.shape == (st.sum(), 4)
    np.testing.assert_allclose(proba.sum(axis=1), 1.0)


def test_pnn_phases_wrap_around_180():
    """A cluster straddling +-180 deg is one cluster on the circle, two in raw degrees."""
    rng = np.random.default_rng(0)
    a = rng.uniform(168, 180, 12)   # cylinder 1's cluster, just below +180 deg
    b = rng.uniform(80, 100, 12)
    X = np.concatenate([a, b])[:, None]
    y = np.array([1] * 12 + [2] * 12)
    x_test = np.array([[-172.0]])  # 14 deg from cluster 1's centre, 98 deg from cluster 2
    assert PNN(spread=0.2).fit(X, y).predict(x_test)[0] == 1
    assert PNN(spread=20.0, angular=False).fit(X, y).predict(x_test)[0] == 2
    # chord distance on the circle: 2 sin(dphi / 2)
    e = embed_phases(np.array([[10.0], [70.0]]))
    assert np.linalg.norm(e[0] - e[1]) == pytest.approx(2 * np.sin(np.deg2rad(30)))


def test_pnn_sum_rule_is_matlab_newpnn_and_rules_disagree_when_unbalanced():
    rng = np.random.default_rng(1)
    X = np.concatenate([rng.normal(0.0, 1.0, (60, 1)), rng.normal(2.0, 0.4, (6, 1))])
    y = np.array([1] * 60 + [2] * 6)
    grid = np.linspace(-2, 4, 121)[:, None]
    spread = 0.8
    avg = PNN(spread=spread, rule="average", angular=False).fit(X, y).predict(grid)
    summed = PNN(spread=spread, rule="sum", angular=False).fit(X, y).predict(grid)
    # newpnn by hand: radbas(dist * 0.8326 / spread), summed per class, compet
    k = np.exp(-(np.abs(grid - X.T) * 0.8326 / spread) ** 2)
    by_hand = np.where(k[:, y == 2].sum(1) > k[:, y == 1].sum(1), 2, 1)
    assert np.array_equal(summed, by_hand)
    disagree = avg != summed
    assert disagree.mean() > 0.05
    # the summed rule favours the class with more training patterns
    assert np.all(summed[disagree] == 1) and np.all(avg[disagree] == 2)


def test_pnn_far_from_all_patterns_still_gets_nearest_class():
    X = np.array([[0.0], [1.0]])
    pnn = PNN(spread=0.01, angular=False).fit(X, [1, 2])
    p = pnn.predict_proba([[50.0], [-50.0]])
    assert np.all(np.isfinite(p))
    assert pnn.predict([[50.0], [-50.0]]).tolist() == [2, 1]


def test_pnn_rejects_bad_parameters():
    with pytest.raises(ValueError, match="rule"):
        PNN(rule="max").fit([[0.0], [1.0]], [1, 2])
    with pytest.raises(ValueError, match="spread"):
        PNN(spread=0).fit([[0.0], [1.0]], [1, 2])


# ---------------------------------------------------------------- severity
@pytest.fixture(scope="module")
def rater(train):
    s = train.y_slap == 1
    return SeverityMLP(by_cylinder=True).fit(
        train.amplitudes[s][:, AMP], train.y_severity[s], speed_rpm=train.speed_rpm[s],
        load_Nm=train.load_Nm[s], cylinder=train.cylinder[s])


def test_severity_mapping():
    assert clearance_ratio_from_severity(0.5) == 3.0
    assert clearance_ratio_from_severity(1.0) == 6.0
    np.testing.assert_allclose(severity_from_clearance_ratio([3, 6, 8]), [0.5, 1.0, 8 / 6])


def test_severity_rates_trained_levels_and_extrapolates(rater):
    te = make_grid(clearance_ratios=(3.0, 4.5, 6.0, 8.0), normal=False, seed=4, n_variations=2)
    sev = rater.predict(te.amplitudes[:, AMP], speed_rpm=te.speed_rpm, load_Nm=te.load_Nm,
                        cylinder=te.cylinder)
    seed_levels = np.isin(te.clearance_ratio, (3.0, 6.0))
    assert fitness(sev[seed_levels], te.y_severity[seed_levels]) < 0.02
    mean8 = sev[te.clearance_ratio == 8.0].mean()
    assert mean8 == pytest.approx(8 / 6, abs=0.1)   # the linear output extrapolates past 1
    assert mean8 > 1.2                                # ... and does not saturate at 1
    assert sev[te.clearance_ratio == 4.5].mean() == pytest.approx(0.75, abs=0.03)


def test_severity_amplitude_power_linearises_squared_envelope_features(train):
    """Squared-envelope amplitudes grow with the square of the impacts: power 0.5 undoes it."""
    s = (train.y_slap == 1) & (train.cylinder == 1)
    te = make_grid(clearance_ratios=(4.5, 8.0), cylinders=(1,), normal=False, seed=5,
                   n_variations=2)
    ratio = {}
    for power in (1.0, 0.5):
        m = SeverityMLP(amplitude_power=power).fit(
            train.amplitudes[s][:, AMP] ** 2, train.y_severity[s], speed_rpm=train.speed_rpm[s],
            load_Nm=train.load_Nm[s])
        sev = m.predict(te.amplitudes[:, AMP] ** 2, speed_rpm=te.speed_rpm, load_Nm=te.load_Nm)
        ratio[power] = [np.mean(clearance_ratio_from_severity(sev[te.clearance_ratio == r])) / r
                        for r in (4.5, 8.0)]
    assert np.allclose(ratio[0.5], 1.0, atol=0.1)
    assert abs(ratio[1.0][1] - 1) > abs(ratio[0.5][1] - 1)
    with pytest.raises(ValueError, match="amplitude_power"):
        SeverityMLP(amplitude_power=-1).fit(train.amplitudes[s][:, AMP], train.y_severity[s],
                                            speed_rpm=2000, load_Nm=80)


def test_severity_divides_by_load_and_blends_the_speeds_around(rater, train):
    x = train.amplitudes[:4, AMP]
    cyl = np.full(4, 2)
    base = rater.predict(x, speed_rpm=2000, load_Nm=80, cylinder=cyl)
    np.testing.assert_array_equal(rater.predict(2 * x, speed_rpm=2000, load_Nm=160, cylinder=cyl),
                                  base)
    at3000 = rater.predict(x, speed_rpm=3000, load_Nm=80, cylinder=cyl)
    assert np.all(np.abs(at3000 - base) > 1e-6)  # else the blend below proves nothing
    # between two trained speeds: linear in speed between their models' outputs
    np.testing.assert_allclose(rater.predict(x, speed_rpm=2240, load_Nm=80, cylinder=cyl),
                               0.76 * base + 0.24 * at3000, rtol=1e-12)
    # beyond the trained speeds: the edge model, no extrapolation
    np.testing.assert_array_equal(rater.predict(x, speed_rpm=5000, load_Nm=80, cylinder=cyl), at3000)
    w = rater.speed_weights([2240, 2000.3], [2, 2])
    assert [(k, round(v, 12)) for k, v in w[0]] == [((2000.0, 2), 0.76), ((3000.0, 2), 0.24)]
    assert w[1] == [((2000.0, 2), 1.0)]  # within 0.5 rpm of a trained speed: that one
    assert rater.model_speed_rpm([1600, 2240, 2600, 5000]).tolist() == [1500, 2000, 3000, 3000]
    assert len(rater.groups_) == 12  # 3 speeds x 4 cylinders


def test_severity_missing_speed_for_a_cylinder_uses_its_nearest_trained_speed(train):
    s = (train.y_slap == 1) & ~((train.cylinder == 4) & (train.speed_rpm == 3000))
    m = SeverityMLP(by_cylinder=True, hidden_layer_sizes=3).fit(
        train.amplitudes[s][:, AMP], train.y_severity[s], speed_rpm=train.speed_rpm[s],
        load_Nm=train.load_Nm[s], cylinder=train.cylinder[s])
    assert len(m.groups_) == 11
    assert m.model_speed_rpm([3000, 3000], [4, 1]).tolist() == [2000, 3000]
    x = train.amplitudes[:1, AMP]
    np.testing.assert_array_equal(m.predict(x, speed_rpm=3000, load_Nm=80, cylinder=[4]),
                                  m.predict(x, speed_rpm=2000, load_Nm=80, cylinder=[4]))


def test_severity_input_errors(rater, train):
    x = train.amplitudes[:2, AMP]
    with pytest.raises(ValueError, match="load_Nm"):
        rater.predict(x, speed_rpm=2000, load_Nm=0, cylinder=[1, 1])
    with pytest.raises(ValueError, match="cylinder"):
        rater.predict(x, speed_rpm=2000, load_Nm=80)
    with pytest.raises(ValueError, match="cylinder"):
        rater.predict(x, speed_rpm=2000, load_Nm=80, cylinder=[5, 5])
    with pytest.raises(ValueError, match="two different severities"):
        SeverityMLP().fit(x, [0.5, 0.5], speed_rpm=2000, load_Nm=80)


# -------------------------------------------------------- hidden-size choice
def test_select_hidden_size_detection_table(train):
    template = DetectionMLP(max_iter=300)
    table = select_hidden_size(template, train.amplitudes[:, AMP], train.y_slap,
                               sizes=[1, 6], cv=3, seed=0, groups=train.case_id)
    assert table.fold_fitness.shape == (2, 3)
    assert table.best in (1, 6)
    assert table.mean[table.values.index(table.best)] == table.mean.min()
    assert np.all(table.fold_fitness >= 0) and np.all(table.fold_fitness < 0.1)
    rows = json.loads(json.dumps(table.rows()))
    assert [r["hidden_layer_sizes"] for r in rows] == [1, 6]
    again = select_hidden_size(template, train.amplitudes[:, AMP], train.y_slap,
                               sizes=[1, 6], cv=3, seed=0, groups=train.case_id)
    np.testing.assert_array_equal(table.fold_fitness, again.fold_fitness)


def test_select_hidden_size_severity_with_context(train):
    s = (train.y_slap == 1) & (train.cylinder == 1)
    table = select_hidden_size(SeverityMLP(max_iter=500), train.amplitudes[s][:, AMP],
                               train.y_severity[s],
                               sizes=[2, 8], cv=3, seed=1, speed_rpm=train.speed_rpm[s],
                               load_Nm=train.load_Nm[s], groups=train.case_id[s])
    assert table.fold_fitness.shape == (2, 3)
    assert table.mean.max() < 0.05  # Eq. (6) on 0.5 / 1.0 targets
    spread = select_hidden_size(PNN(), train.phases_deg[train.y_slap == 1][:, PH],
                                train.cylinder[train.y_slap == 1], sizes=[0.1, 1.0], cv=3,
                                param="spread")
    assert spread.param == "spread" and spread.fold_fitness.shape == (2, 3)


# ------------------------------------------------------ scikit-learn basics
@pytest.mark.parametrize("est", [DetectionMLP(hidden_layer_sizes=7, alpha=0.01),
                                 PNN(spread=0.4, rule="sum"),
                                 SeverityMLP(hidden_layer_sizes=(3, 2), by_cylinder=True)])
def test_get_params_and_clone(est):
    params = est.get_params()
    c = clone(est)
    assert c.get_params() == params and c is not est
    c.set_params(random_state=9) if "random_state" in params else c.set_params(spread=2.0)
    assert c.get_params() != params and est.get_params() == params


def test_sklearn_check_estimator_pnn():
    check_estimator(PNN(angular=False))
    check_estimator(PNN())


def test_sklearn_check_estimator_detection():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        check_estimator(DetectionMLP(hidden_layer_sizes=3, max_iter=50))
