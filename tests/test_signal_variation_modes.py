"""Correlated run-to-run variation: measured modes and the varied copies they make."""
import numpy as np
import pytest

from pistonslap.classifiers.design import vary_features
from pistonslap.signal import SignalError, feature_variation_modes


def _calibration(n_groups=9, n_rep=3, n_h=40, common=0.2, own=0.05, seed=0):
    """Amplitudes with a common log shift per recording (a thermal state) and own noise."""
    rng = np.random.default_rng(seed)
    level = np.exp(rng.normal(0, 1, (n_groups, 1, n_h)))
    shift = rng.normal(0, common, (n_groups, n_rep, 1))
    noise = rng.normal(0, own, (n_groups, n_rep, n_h))
    A = (level * np.exp(shift + noise)).reshape(-1, n_h)
    return A, np.repeat(np.arange(n_groups), n_rep)


def test_modes_carry_the_pooled_within_group_covariance():
    A, g = _calibration()
    M = feature_variation_modes(A, g)
    C = M.T @ M
    # the common shift shows as a covariance of ~0.2^2 between any two harmonics
    off = C[~np.eye(C.shape[0], dtype=bool)]
    assert np.median(off) == pytest.approx(0.04, rel=0.6)
    assert np.median(np.diag(C)) == pytest.approx(0.04 + 0.0025, rel=0.6)
    # the group means are not variation
    assert np.allclose([M[g == k].sum(axis=0) for k in range(9)], 0.0)


def test_varied_copies_move_together_with_modes_and_independently_without():
    A, g = _calibration()
    M = feature_variation_modes(A, g)
    a0, p0 = np.ones((1, 40)), np.zeros((1, 40))
    ac, pc = vary_features(a0, p0, 4000, rel_std=0.07, seed=1, log_amplitude_modes=M)
    ai, _ = vary_features(a0, p0, 4000, rel_std=0.07, seed=1)
    r_corr = np.corrcoef(np.log(ac[:, 0]), np.log(ac[:, 1]))[0, 1]
    r_ind = np.corrcoef(np.log(ai[:, 0]), np.log(ai[:, 1]))[0, 1]
    assert r_corr > 0.7 and abs(r_ind) < 0.1
    assert np.std(pc) > 0                         # phases still varied (independent part)


def test_bad_modes_and_features_are_named():
    with pytest.raises(ValueError, match="log_amplitude_modes"):
        vary_features(np.ones((1, 5)), np.zeros((1, 5)), 2, log_amplitude_modes=np.ones((3, 4)))
    with pytest.raises(SignalError, match="at least 2 recordings"):
        feature_variation_modes(np.ones((3, 5)), [0, 1, 2])
    with pytest.raises(SignalError, match=">= 0"):
        feature_variation_modes(-np.ones((3, 5)))
