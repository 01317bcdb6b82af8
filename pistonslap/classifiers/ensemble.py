"""Stage 1 as a bagged ensemble of detection MLPs, each on its own feature set and rows."""
from __future__ import annotations

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.utils.validation import check_is_fitted, validate_data

from .detection import DetectionMLP, binary_fit_data


def _sets(feature_sets, n_features):
    """``feature_sets`` as a list of int arrays, checked against ``n_features`` columns."""
    if feature_sets is None or len(feature_sets) == 0:
        raise ValueError("feature_sets: got none; allowed: one or more sequences of column "
                         "indices, one per member")
    out = []
    for i, s in enumerate(feature_sets):
        a = np.asarray(s)
        if a.ndim != 1 or a.size == 0 or not np.issubdtype(a.dtype, np.integer):
            raise ValueError(f"feature_sets[{i}]: got {s!r}; allowed: a non-empty sequence of "
                             "column indices")
        if a.min() < 0 or a.max() >= n_features or np.unique(a).size != a.size:
            raise ValueError(f"feature_sets[{i}]: got {a.tolist()}; allowed: distinct columns "
                             f"0..{n_features - 1}")
        out.append(a.astype(int))
    return out


class DetectionEnsemble(ClassifierMixin, BaseEstimator):
    """Average of several :class:`DetectionMLP` members (bagging).

    One MLP1 trained on one draw of the training variations, with the GA's
    feature subset for that draw, is a high-variance detector: on the main
    job's rig its false alarms went 2-5 of 21 over ten seeds (same
    simulations). Averaging the outputs of members that each saw their own
    draw (and their own selection) keeps what they agree on; each member is
    exactly the seed's MLP1.

    Parameters
    ----------
    feature_sets : sequence of sequence of int
        Member ``i`` reads columns ``feature_sets[i]`` of ``X`` (0-based).
    hidden_layer_sizes : int or sequence, default=10
        Hidden neurons, one value for every member or one per member.
    alpha, max_iter, tol, random_state
        As :class:`DetectionMLP`, for every member (the members differ by
        their rows and columns; ``random_state`` seeds every member's initial
        weights).

    Attributes
    ----------
    members_ : list of DetectionMLP
    n_iter_ : ndarray of int, shape (n_members,)
        Optimiser iterations of each member.
    classes_ : ndarray, shape (2,)
    n_features_in_ : int
    """

    def __init__(self, feature_sets=((0,),), hidden_layer_sizes=10, alpha=1e-4, max_iter=2000,
                 tol=1e-6, random_state=0):
        self.feature_sets = feature_sets
        self.hidden_layer_sizes = hidden_layer_sizes
        self.alpha = alpha
        self.max_iter = max_iter
        self.tol = tol
        self.random_state = random_state

    def _hidden(self, n):
        h = self.hidden_layer_sizes
        if isinstance(h, (int, np.integer)):
            return [int(h)] * n
        h = list(h)
        if len(h) != n:
            raise ValueError(f"hidden_layer_sizes: got {len(h)} values for {n} members; allowed: "
                             "one int, or one value per member")
        return h

    def fit(self, X, y, member=None):
        """Fit every member.

        Parameters
        ----------
        X : array-like, shape (n_samples, n_features)
            Detector inputs (the columns every member may read).
        y : array-like, shape (n_samples,)
            0 (normal) or 1 (slap).
        member : array-like of int, shape (n_samples,), optional
            Which member each row trains (0..n_members-1): e.g. the rows of
            member ``i``'s own variation draw. None = every member trains on
            every row.

        Returns
        -------
        self
        """
        X, y = binary_fit_data(self, X, y)
        sets = _sets(self.feature_sets, X.shape[1])
        hidden = self._hidden(len(sets))
        rows = [np.ones(X.shape[0], dtype=bool)] * len(sets)
        if member is not None:
            m = np.asarray(member).ravel()
            if m.size != X.shape[0]:
                raise ValueError(f"member: got {m.size} values; allowed: one per row ({X.shape[0]})")
            rows = [m == i for i in range(len(sets))]
            for i, r in enumerate(rows):
                if np.unique(y[r]).size < 2:
                    raise ValueError(f"member: member {i} has {int(r.sum())} rows of "
                                     f"{np.unique(y[r]).size} class(es); allowed: rows of both "
                                     f"classes for every member 0..{len(sets) - 1}")
        self.members_ = [
            DetectionMLP(hidden_layer_sizes=h, alpha=self.alpha, max_iter=self.max_iter,
                         tol=self.tol, random_state=self.random_state).fit(X[r][:, s], y[r])
            for s, h, r in zip(sets, hidden, rows)]
        self.n_iter_ = np.array([m.n_iter_ for m in self.members_])
        return self

    def member_proba(self, X):
        """P(slap) of every member, shape (n_samples, n_members)."""
        check_is_fitted(self, "members_")
        X = validate_data(self, X, dtype=np.float64, reset=False)
        sets = _sets(self.feature_sets, self.n_features_in_)
        return np.column_stack([m.predict_proba(X[:, s])[:, 1] for m, s in zip(self.members_, sets)])

    def predict_proba(self, X):
        """Columns P(normal), P(slap); P(slap) = the members' mean. Shape (n_samples, 2)."""
        p = self.member_proba(X).mean(axis=1)
        return np.column_stack([1.0 - p, p])

    def predict(self, X):
        """0 or 1 per row (``classes_``), threshold 0.5 on the mean output."""
        p = self.predict_proba(X)[:, 1]
        return self.classes_[(p >= 0.5).astype(int)]

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.classifier_tags.multi_class = False
        return tags

    # ---- plain-array state for saving (see diagnosis.DiagnosisPipeline.save)
    def _export_state(self):
        check_is_fitted(self, "members_")
        meta = {"n_features_in": int(self.n_features_in_), "classes": self.classes_.tolist(),
                "members": []}
        arrays = {}
        for i, m in enumerate(self.members_):
            mm, ma = m._export_state()
            meta["members"].append({"params": {"hidden_layer_sizes": m.hidden_layer_sizes}, "state": mm})
            arrays.update({f"m{i}.{k}": v for k, v in ma.items()})
        return meta, arrays

    def _import_state(self, meta, arrays):
        self.members_ = []
        for i, info in enumerate(meta["members"]):
            h = info["params"]["hidden_layer_sizes"]
            m = DetectionMLP(hidden_layer_sizes=tuple(h) if isinstance(h, list) else h,
                             alpha=self.alpha, max_iter=self.max_iter, tol=self.tol,
                             random_state=self.random_state)
            p = f"m{i}."
            self.members_.append(m._import_state(info["state"], {k[len(p):]: v for k, v in arrays.items()
                                                                 if k.startswith(p)}))
        if len(self.members_) != len(self.feature_sets):
            raise ValueError(f"{len(self.members_)} members saved for {len(self.feature_sets)} "
                             "feature sets")
        self.n_features_in_ = int(meta["n_features_in"])
        self.classes_ = np.asarray(meta["classes"])
        self.n_iter_ = np.array([m.n_iter_ for m in self.members_])
        return self
