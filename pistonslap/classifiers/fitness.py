"""The seed's fitness criterion, Eq. (6): mean absolute error of the network output.

``Error = sum_i |ANN(i) - VAL(i)| / N``. Lower is better. The seed reports
4.598e-3 for its detection MLP (continuous outputs against 0/1 targets) and
3.937e-2 for its new severity MLPs (targets 0.5 and 1.0).
"""
from __future__ import annotations

import numpy as np


def fitness(y_pred, y_true) -> float:
    """Seed Eq. (6): mean absolute difference between outputs and targets.

    Parameters
    ----------
    y_pred : array-like, shape (n_samples,)
        Network outputs (for detection use the continuous output, e.g.
        ``predict_proba(X)[:, 1]``, as the seed did, not the 0/1 decision).
    y_true : array-like, shape (n_samples,)
        Targets (0/1 for detection, 0.5/1.0 for severity).

    Returns
    -------
    float
    """
    y_pred = np.asarray(y_pred, dtype=float).ravel()
    y_true = np.asarray(y_true, dtype=float).ravel()
    if y_pred.shape != y_true.shape:
        raise ValueError(f"fitness: y_pred has {y_pred.size} values but y_true has {y_true.size}")
    if y_pred.size == 0:
        raise ValueError("fitness: no samples")
    return float(np.mean(np.abs(y_pred - y_true)))
