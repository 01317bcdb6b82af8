"""Severity models that learned nothing are flagged, and give no rating."""
import numpy as np

from pistonslap.classifiers import SeverityMLP
from pistonslap.pipeline import uninformative_raters


def _rater(separable_at_3000: bool):
    rng = np.random.default_rng(0)
    X, y, sp = [], [], []
    for speed in (1500.0, 3000.0):
        lo = rng.uniform(1, 2, 20)
        hi = rng.uniform(3, 4, 20) if (speed == 1500.0 or separable_at_3000) else rng.permutation(lo)
        X += [lo, hi]
        y += [np.full(20, 0.5), np.full(20, 1.0)]
        sp += [np.full(40, speed)]
    X, y, sp = np.concatenate(X)[:, None], np.concatenate(y), np.concatenate(sp)
    return SeverityMLP(hidden_layer_sizes=2, alpha=1.0, by_cylinder=True).fit(
        X, y, speed_rpm=sp, load_Nm=np.full(y.size, 80.0), cylinder=np.ones(y.size, int)), X, sp


def test_a_model_whose_input_cannot_separate_is_flagged():
    m, X, sp = _rater(separable_at_3000=False)
    span = m.output_span()
    assert span[(1500.0, 1)] > 0.1 and span[(3000.0, 1)] < 0.01
    assert uninformative_raters(m) == [(3000.0, 1)]
    assert m.informative([1400.0, 2900.0], [1, 1]).tolist() == [True, False]
    # the flat model outputs the mean target whatever it reads
    out = m.predict(X[sp == 3000.0], speed_rpm=3000.0, load_Nm=80.0, cylinder=1)
    assert np.ptp(out) < 0.01 and abs(out.mean() - 0.75) < 0.05


def test_a_trained_severity_mlp_is_informative():
    m, _, _ = _rater(separable_at_3000=True)
    assert uninformative_raters(m) == []
    assert m.informative([1500.0, 3000.0], [1, 1]).all()
