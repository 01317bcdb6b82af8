"""GA amplitude selection, phase clustering selection, variation."""
import json

import numpy as np
import pytest

from pistonslap.config import ConfigError
from pistonslap.signal import (SignalError, feature_variation_std, select_amplitude_features,
                               select_phase_features, vary)

INFORMATIVE = [2, 6, 11, 24]


def _problem(seed=1, n=160, m=40, informative=True):
    rng = np.random.default_rng(seed)
    X = rng.standard_normal((n, m))
    if informative:
        y = (X[:, INFORMATIVE] @ np.array([1.0, -1.0, 0.8, 0.9]) + 0.5 * rng.standard_normal(n) > 0).astype(int)
    else:
        y = rng.integers(0, 2, n)
    return X, y


def test_ga_picks_the_informative_features(tmp_path):
    X, y = _problem()
    r = select_amplitude_features(X, y, k=4, cv=3, seed=0, generations=25, population=30)
    assert sorted(r.selected.tolist()) == INFORMATIVE
    assert r.names[0].startswith("A") and len(r.names) == 4
    assert np.all(np.diff(r.importance) <= 0)  # ranked, most important first
    assert r.cv_score > 0.7 and r.cv_scores.size == 3
    assert r.fold_selected.shape == (3, 4)
    assert np.all(r.selection_frequency[INFORMATIVE] >= 2 / 3)
    text = r.format()
    assert "honest outer-CV score" in text
    d = json.loads(r.save_json(tmp_path / "rank.json").read_text())
    assert d["selected"] == r.selected.tolist()


def test_ga_score_is_honest_on_noise():
    """With labels unrelated to X, the GA's own fitness looks good, the outer-fold score does not."""
    X, y = _problem(seed=2, informative=False)
    r = select_amplitude_features(X, y, k=4, cv=3, seed=0, generations=20, population=24)
    assert r.fitness > 0.6  # selection bias: the best of many subsets on the same data
    assert r.cv_score < r.fitness - 0.05
    assert abs(r.cv_score - 0.5) < 0.15


def test_ga_regression_target_and_exact_k():
    rng = np.random.default_rng(4)
    X = rng.standard_normal((120, 20))
    y = 2 * X[:, 3] - X[:, 9] + 0.1 * rng.standard_normal(120)
    r = select_amplitude_features(X, y.astype(float) + 0.01, k=3, cv=3, seed=1, generations=15, population=20)
    assert r.scoring == "r2" and len(set(r.selected.tolist())) == 3
    assert {3, 9} <= set(r.selected.tolist())
    with pytest.raises(ConfigError, match="k"):
        select_amplitude_features(X, y, k=20)
    with pytest.raises(SignalError):
        select_amplitude_features(X[:10], y, k=3)


def _phases(n_per=9, noise=(5.0, 5.0, 5.0, 60.0, 5.0, 80.0, 5.0, 5.0, 5.0, 5.0), seed=0):
    """Faults in cylinders 1, 3, 4, 2 (firing order): harmonic k shifted by -90k*(position)."""
    rng = np.random.default_rng(seed)
    rows, labels = [], []
    base = rng.uniform(-180, 180, 10)
    for pos, cyl in enumerate((1, 3, 4, 2)):
        for _ in range(n_per):
            ph = base - 90.0 * np.arange(1, 11) * pos + np.array(noise) * rng.standard_normal(10)
            rows.append(ph)
            labels.append(cyl)
    return np.array(rows), np.array(labels)


def test_phase_ranking_excludes_multiples_of_cylinders_and_prefers_tight_clusters(tmp_path):
    P, lab = _phases()
    r = select_phase_features(P, lab, n_cylinders=4, max_harmonic=10)
    assert set(r.excluded.tolist()) == {4, 8}
    assert 4 not in r.ranking and 8 not in r.ranking
    assert sorted(r.ranking.tolist()) == [1, 2, 3, 5, 6, 7, 9, 10]
    # harmonic 6 scatters by 80 deg: last (harmonic 4, scattered too, is excluded anyway)
    assert r.ranking[-1] == 6
    assert np.all(np.diff(r.score) <= 0) and r.score[0] > 0.95
    # odd harmonics separate all four cylinders by 90 deg, harmonic 2 only in pairs
    i1 = list(r.ranking).index(1)
    i2 = list(r.ranking).index(2)
    assert r.separation_deg[i1] == pytest.approx(90, abs=15)
    assert r.separation_deg[i2] < 20
    assert "excluded multiples of 4" in r.format()
    d = json.loads(r.save_json(tmp_path / "ph.json").read_text())
    assert d["ranking"] == r.ranking.tolist()


def test_variation_std_and_copies():
    rng = np.random.default_rng(7)
    means = np.array([[10.0, 1.0, 5.0], [20.0, 2.0, 10.0]])  # two operating points
    groups = np.repeat([0, 1], 30)
    F = means[groups] * (1 + 0.05 * rng.standard_normal((60, 3)))
    s = feature_variation_std(F, groups)
    assert np.allclose(s, 0.05, rtol=0.25)
    # pooling by group matters: without groups the speed difference looks like variation
    assert np.all(feature_variation_std(F) > 0.2)
    x = np.array([100.0, 10.0, 1.0])
    c1, c2 = vary(x, s, 4, seed=3), vary(x, s, 4, seed=3)
    assert c1.shape == (4, 3) and np.array_equal(c1, c2)
    assert not np.array_equal(c1, vary(x, s, 4, seed=4))
    many = vary(x, 0.05, 4000, seed=1)
    assert np.allclose(many.std(axis=0) / x, 0.05, rtol=0.1)
    env = np.abs(np.sin(np.linspace(0, 6, 1440)))
    g = vary(env[None, :], 0.05, 3, seed=0, common=True)
    assert g.shape == (3, 1, 1440)
    ratio = g[:, 0, 100] / env[100]
    assert np.allclose(g[:, 0, :], ratio[:, None] * env, atol=1e-12)  # a gain per copy
    with pytest.raises(SignalError):
        feature_variation_std(np.ones((1, 3)))
    with pytest.raises(ConfigError):
        vary(x, -0.1, 2)
