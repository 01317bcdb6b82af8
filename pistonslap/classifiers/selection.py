"""Hidden-layer size by cross-validated trial and error on the seed's Eq. (6)."""
from __future__ import annotations

import dataclasses

import numpy as np
from sklearn.base import clone, is_classifier
from sklearn.model_selection import GroupKFold, KFold, StratifiedGroupKFold, StratifiedKFold

from .fitness import fitness


@dataclasses.dataclass(frozen=True)
class SelectionTable:
    """Cross-validated Eq. (6) fitness for each candidate value.

    Attributes
    ----------
    param : str
        Name of the parameter tried (``"hidden_layer_sizes"`` by default).
    values : list
        Candidate values, in the order tried.
    fold_fitness : ndarray, shape (n_values, n_folds)
        Eq. (6) on each held-out fold.
    best : object
        Value with the lowest mean fitness (the smallest such on ties).
    """

    param: str
    values: list
    fold_fitness: np.ndarray

    @property
    def mean(self):
        """Mean fitness per value, shape (n_values,)."""
        return self.fold_fitness.mean(axis=1)

    @property
    def std(self):
        """Standard deviation over folds per value, shape (n_values,)."""
        return self.fold_fitness.std(axis=1)

    @property
    def best(self):
        return self.values[int(np.argmin(self.mean))]

    def rows(self):
        """One dict per value: ``{param, fitness_mean, fitness_std, folds}`` (for reports/JSON)."""
        return [{self.param: v, "fitness_mean": float(m), "fitness_std": float(s),
                 "folds": [float(f) for f in ff]}
                for v, m, s, ff in zip(self.values, self.mean, self.std, self.fold_fitness)]


def _score(est, X, y, context):
    """Eq. (6) on the continuous output (binary classifiers: P(classes_[1]));
    for classifiers of more than two classes, the error rate."""
    if is_classifier(est):
        if hasattr(est, "predict_proba") and len(est.classes_) == 2:
            return fitness(est.predict_proba(X)[:, 1], y == est.classes_[1])
        return float(np.mean(est.predict(X) != y))
    return fitness(est.predict(X, **context) if context else est.predict(X), y)


def select_hidden_size(estimator, X, y, sizes, cv=5, seed=0, *, groups=None,
                       param="hidden_layer_sizes", **context):
    """Trial and error over hidden-layer sizes, scored by cross-validated Eq. (6).

    Parameters
    ----------
    estimator : estimator
        Unfitted template (cloned for every fold), e.g. :class:`DetectionMLP`
        or :class:`SeverityMLP`.
    X : array-like, shape (n_samples, n_features)
    y : array-like, shape (n_samples,)
    sizes : sequence
        Candidate values of ``param``.
    cv : int, default=5
        Number of folds. Classifiers are stratified by class; estimators that
        take per-row context (``speed_rpm``...) are stratified by speed and
        target so every fold trains every speed model.
    seed : int, default=0
        Seed of the fold shuffling.
    groups : array-like, shape (n_samples,), optional
        Base-case id of each row: variations of one case stay in one fold
        (otherwise the score is optimistic).
    param : str, default="hidden_layer_sizes"
        Parameter to vary (e.g. ``"spread"`` for :class:`PNN`).
    **context : array-like, shape (n_samples,)
        Per-row arrays passed to ``fit`` and ``predict`` after splitting,
        e.g. ``speed_rpm=..., load_Nm=..., cylinder=...`` for SeverityMLP.

    Returns
    -------
    SelectionTable
        ``.best`` is the chosen value; ``.rows()`` the table. Scores are
        Eq. (6) on the held-out rows, on the continuous output for the
        detector (as the seed) and the severity MLPs; for classifiers of more
        than two classes (the PNN) they are the error rate instead, since
        Eq. (6) on cylinder numbers would count a 1-for-4 mix-up three times
        a 1-for-2 one.
    """
    X = np.asarray(X, dtype=float)
    y = np.asarray(y)
    context = {k: np.broadcast_to(np.asarray(v), (X.shape[0],)) if np.ndim(v) == 0
               else np.asarray(v) for k, v in context.items() if v is not None}
    if is_classifier(estimator):
        strata = y
    elif "speed_rpm" in context:
        keys = np.column_stack([np.round(context["speed_rpm"]), y.astype(float)]
                               + ([context["cylinder"]] if "cylinder" in context else []))
        strata = np.unique(keys, axis=0, return_inverse=True)[1].ravel()
    else:
        strata = None
    if strata is None:
        splitter = (KFold(cv, shuffle=True, random_state=seed) if groups is None
                    else GroupKFold(cv, shuffle=True, random_state=seed))
        splits = list(splitter.split(X, y, groups))
    elif groups is not None:
        splits = list(StratifiedGroupKFold(cv, shuffle=True, random_state=seed)
                      .split(X, strata, groups))
    else:
        splits = list(StratifiedKFold(cv, shuffle=True, random_state=seed).split(X, strata))
    values = list(sizes)
    table = np.empty((len(values), len(splits)))
    for i, v in enumerate(values):
        for j, (tr, te) in enumerate(splits):
            est = clone(estimator).set_params(**{param: v})
            est.fit(X[tr], y[tr], **{k: c[tr] for k, c in context.items()})
            table[i, j] = _score(est, X[te], y[te], {k: c[te] for k, c in context.items()})
    return SelectionTable(param, values, table)
