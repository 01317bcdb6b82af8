"""DetectionEnsemble (bagged MLP1) alone and as the pipeline's stage 1."""
import warnings

import numpy as np
import pytest
from sklearn.exceptions import ConvergenceWarning
from sklearn.utils.estimator_checks import check_estimator

from pistonslap.classifiers import DetectionEnsemble, DetectionMLP, DiagnosisPipeline
from pistonslap.classifiers.synthetic import make_grid

COLS = np.arange(10)


@pytest.fixture(scope="module")
def draws():
    # two variation draws of the same grid: the rows two members would train on
    return make_grid(seed=1), make_grid(seed=3)


def _X(fs):
    return np.log10(fs.amplitudes[:, COLS])


def test_sklearn_check_estimator_ensemble():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        # members read two columns: a one-feature X is refused by name, not by the
        # wording that check expects
        check_estimator(DetectionEnsemble(feature_sets=((0, 1), (1, 0)), hidden_layer_sizes=3,
                                          max_iter=50),
                        expected_failed_checks={"check_fit2d_1feature": "members read 2 columns"})


def test_members_train_on_their_own_rows_and_columns(draws):
    a, b = draws
    X = np.vstack([_X(a), _X(b)])
    y = np.concatenate([a.y_slap, b.y_slap])
    member = np.repeat([0, 1], [len(a), len(b)])
    sets = ([0, 2, 4, 6], [1, 3, 5, 7, 9])
    ens = DetectionEnsemble(feature_sets=sets, hidden_layer_sizes=[5, 7]).fit(X, y, member=member)
    m0 = DetectionMLP(hidden_layer_sizes=5).fit(_X(a)[:, sets[0]], a.y_slap)
    m1 = DetectionMLP(hidden_layer_sizes=7).fit(_X(b)[:, sets[1]], b.y_slap)
    p = np.column_stack([m0.predict_proba(X[:, sets[0]])[:, 1], m1.predict_proba(X[:, sets[1]])[:, 1]])
    np.testing.assert_allclose(ens.member_proba(X), p, rtol=1e-12)
    np.testing.assert_allclose(ens.predict_proba(X)[:, 1], p.mean(axis=1), rtol=1e-12)
    assert np.array_equal(ens.predict(X), (p.mean(axis=1) >= 0.5).astype(int))
    # without member, every member sees every row
    every = DetectionEnsemble(feature_sets=sets, hidden_layer_sizes=5).fit(X, y)
    np.testing.assert_allclose(
        every.member_proba(X)[:, 0],
        DetectionMLP(hidden_layer_sizes=5).fit(X[:, sets[0]], y).predict_proba(X[:, sets[0]])[:, 1])


def test_ensemble_errors_name_the_field(draws):
    a, _ = draws
    X, y = _X(a), a.y_slap
    with pytest.raises(ValueError, match=r"feature_sets\[1\].*0\.\.9"):
        DetectionEnsemble(feature_sets=([0, 1], [3, 10])).fit(X, y)
    with pytest.raises(ValueError, match=r"feature_sets\[0\].*distinct"):
        DetectionEnsemble(feature_sets=([2, 2],)).fit(X, y)
    with pytest.raises(ValueError, match="hidden_layer_sizes: got 3 values for 2 members"):
        DetectionEnsemble(feature_sets=([0], [1]), hidden_layer_sizes=[5, 5, 5]).fit(X, y)
    member = np.where(y == 1, 1, 0)  # member 0 gets normal rows only
    with pytest.raises(ValueError, match="member 0 has .* rows of 1 class"):
        DetectionEnsemble(feature_sets=([0], [1])).fit(X, y, member=member)
    with pytest.raises(ValueError, match="member: got 3 values"):
        DetectionEnsemble(feature_sets=([0], [1])).fit(X, y, member=[0, 1, 0])


def _rows(fs, member):
    return (fs.amplitudes, fs.y_slap, fs.speed_rpm, fs.load_Nm, np.full(len(fs), member))


def test_pipeline_with_an_ensemble_saves_and_loads(draws, tmp_path):
    a, b = draws
    amp = (4, 13, 2, 5, 7, 11, 20)
    ens = DetectionEnsemble(feature_sets=([0, 1, 2, 3], [2, 4, 5, 6]), hidden_layer_sizes=[5, 10])
    rows = tuple(np.concatenate([x, y]) for x, y in zip(_rows(a, 0), _rows(b, 1)))
    pipe = DiagnosisPipeline(detector=ens, amplitude_harmonics=amp).fit(**a.fit_kwargs(),
                                                                         detector_rows=rows)
    args = (b.amplitudes, b.phases_deg, b.speed_rpm, b.load_Nm)
    # stage 1 is the mean of members that saw their own draw
    m1 = DetectionMLP(hidden_layer_sizes=10).fit(b.amplitudes[:, [1, 6, 10, 19]], b.y_slap)
    np.testing.assert_allclose(pipe.detector_.member_proba(b.amplitudes[:, np.array(amp) - 1])[:, 1],
                               m1.predict_proba(b.amplitudes[:, [1, 6, 10, 19]])[:, 1], rtol=1e-12)
    assert np.mean(np.array([o["slap"] for o in pipe.diagnose(*args)]) == (b.y_slap == 1)) > 0.95
    pipe.save(tmp_path / "m")
    loaded = DiagnosisPipeline.load(tmp_path / "m")
    assert type(loaded.detector_) is DetectionEnsemble
    assert loaded.diagnose(*args) == pipe.diagnose(*args)
    np.testing.assert_array_equal(loaded.detect(b.amplitudes), pipe.detect(b.amplitudes))


def test_detector_rows_need_an_ensemble(draws):
    a, _ = draws
    with pytest.raises(ValueError, match="detector_rows: allowed only with a DetectionEnsemble"):
        DiagnosisPipeline().fit(**a.fit_kwargs(), detector_rows=_rows(a, 0))
    ens = DetectionEnsemble(feature_sets=([0, 1],))
    bad = (a.amplitudes[:, :5],) + _rows(a, 0)[1:]
    with pytest.raises(ValueError, match="detector_rows: 5 harmonics; allowed: 40"):
        DiagnosisPipeline(detector=ens).fit(**a.fit_kwargs(), detector_rows=bad)
