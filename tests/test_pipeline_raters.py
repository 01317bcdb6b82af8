"""The main job flags severity models that learned nothing."""
from types import SimpleNamespace

import numpy as np

from pistonslap.classifiers import SeverityMLP
from pistonslap.pipeline import uninformative_raters


def test_flat_models_are_flagged_and_live_ones_not():
    rater = SimpleNamespace(groups_=[(1500.0, 1), (3000.0, 1), (3000.0, 2)],
                            models_=[{"coefs": [[[1.1]], [[1.2]]]},
                                     {"coefs": [[[-5e-6]], [[-9e-6]]]},
                                     {"coefs": [[[1e-3, 2.0]], [[1e-3], [0.0]]]}])
    assert uninformative_raters(rater) == [(3000.0, 1), (3000.0, 2)]


def test_a_trained_severity_mlp_is_informative():
    rng = np.random.default_rng(0)
    x = np.r_[rng.uniform(1, 2, 20), rng.uniform(3, 4, 20)][:, None]
    y = np.r_[np.full(20, 0.5), np.full(20, 1.0)]
    m = SeverityMLP(hidden_layer_sizes=1, by_cylinder=True).fit(
        x, y, speed_rpm=np.full(40, 2000.0), load_Nm=np.full(40, 80.0), cylinder=np.ones(40, int))
    assert uninformative_raters(m) == []
