"""The smoothed minimum of a chaotic one-parameter profile (explain.profile)."""
import numpy as np
import pytest

from pistonslap.explain.profile import smoothed_minimum


def _chaotic_profile(seed, u_true=0.4, n=40):
    """A quadratic valley sampled densely near its floor, with chaotic scatter and one
    lucky deep draw 0.06 from the true minimum (what one-cycle slap runs give)."""
    rng = np.random.default_rng(seed)
    u = np.concatenate([np.linspace(0.0, 1.0, 13), u_true + rng.uniform(-0.12, 0.12, n)])
    chi2 = 400.0 + 30000.0 * (u - u_true) ** 2 + rng.normal(0.0, 40.0, u.size)
    k = int(np.argmin(np.abs(u - (u_true + 0.06))))
    chi2[k] = chi2.min() - 120.0
    return u, chi2, k


@pytest.mark.parametrize("seed", range(5))
def test_a_lone_deep_draw_does_not_pull_the_estimate(seed):
    u, chi2, k = _chaotic_profile(seed)
    assert int(np.argmin(chi2)) == k                      # the lowest point is the lucky one
    est = smoothed_minimum(u, chi2, 0.03)
    assert abs(est - 0.4) < abs(u[k] - 0.4)
    assert abs(est - 0.4) < 0.035


def test_a_smooth_valley_keeps_its_minimum():
    u = np.linspace(0.1, 0.7, 61)
    est = smoothed_minimum(u, 50.0 + 800.0 * (u - 0.33) ** 2, 0.03)
    assert est == pytest.approx(0.33, abs=0.003)


def test_too_sparse_a_profile_gives_none():
    # a coarse screening grid only (spacing 0.25 >> the kernel): nothing to smooth over
    u = np.linspace(0.0, 1.0, 5)
    assert smoothed_minimum(u, (u - 0.5) ** 2, 0.03) is None
    assert smoothed_minimum([0.1, 0.2], [1.0, 2.0], 0.1) is None


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="bandwidth must be > 0"):
        smoothed_minimum([0.1, 0.2, 0.3], [1.0, 0.5, 1.0], 0.0)
    with pytest.raises(ValueError, match="one length"):
        smoothed_minimum([0.1, 0.2, 0.3], [1.0, 0.5], 0.1)


def test_three_sparse_points_do_not_make_a_minimum():
    # benchmark seed 3 trial 22 (ignition timing): a dense, rough valley near u 0.1-0.2 and
    # three sparse points further on; a quadratic through those three alone dips to ~300
    # near u 0.41, below the valley's smoothed ~335, where the simulation then gave 434
    u = np.array([0.041667, 0.122, 0.125, 0.128, 0.135259, 0.148629, 0.16875, 0.208333, 0.291667,
                  0.375, 0.458333, 0.5, 0.541667, 0.625, 0.708333, 0.791667, 0.875, 0.958333])
    c = np.array([362.7, 364.1, 247.3, 398.2, 353.1, 370.8, 302.1, 376.8, 351.7, 382.5, 434.4,
                  774.8, 866.0, 1087.1, 1199.2, 1144.0, 1080.6, 1555.8])
    got = smoothed_minimum(u, c, 0.03)
    assert got is not None and 0.1 <= got <= 0.21
    # the old support rule (three points) takes the overshoot
    assert smoothed_minimum(u, c, 0.03, min_points=3) > 0.35
