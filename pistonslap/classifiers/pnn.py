"""Stage 2: Probabilistic Neural Network (Specht 1990) that says which cylinder slaps.

Phase features are angles: 179 deg and -179 deg are 2 deg apart, not 358.
Each phase is therefore embedded as the point (cos, sin) on the unit circle
before distances are taken. The Euclidean distance between two embedded
phases is the chord ``2 sin(|dphi| / 2)``: it wraps correctly, equals the
angle difference in radians for small differences, and keeps the Gaussian
kernel a function of an honest distance. Raw degrees would put a cylinder
whose phase cluster straddles +-180 deg into two far-apart clusters.

Two class rules are offered:

``rule="average"`` (Specht)
    Class score = mean of the Gaussian kernels of that class's training
    patterns (equal priors, a Parzen density per class).
``rule="sum"`` (MATLAB ``newpnn``)
    Class score = sum of the kernels ``radbas(0.8326 * d / spread)``;
    classes with more training patterns get proportionally more weight, so
    on unbalanced training sets the two rules can disagree.

Both use the kernel ``exp(-(0.8326 d / spread)^2)`` (0.8326 = sqrt(ln 2):
the kernel is 0.5 at ``d = spread``; as a Gaussian its standard deviation is
``spread / sqrt(2 ln 2)``). Scores are combined in the log domain, so a
pattern far from every training point still gets the class of its nearest
patterns rather than a 0/0 (where MATLAB's ``compet`` of all-zero scores
would pick the first class).
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.distance import cdist
from scipy.special import logsumexp
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.utils.multiclass import check_classification_targets
from sklearn.utils.validation import check_is_fitted, validate_data

_SQRT_LN2 = float(np.sqrt(np.log(2.0)))  # 0.8326: MATLAB newpnn bias * spread


def embed_phases(phases_deg):
    """Embed phase angles as (cos, sin) pairs.

    Parameters
    ----------
    phases_deg : ndarray, shape (n_samples, n_phases)
        Phases in degrees (any range; wrapping does not matter).

    Returns
    -------
    ndarray, shape (n_samples, 2 * n_phases)
        ``[cos(p_1), sin(p_1), cos(p_2), sin(p_2), ...]``.
    """
    r = np.deg2rad(np.asarray(phases_deg, dtype=float))
    out = np.empty(r.shape[:-1] + (2 * r.shape[-1],))
    out[..., 0::2] = np.cos(r)
    out[..., 1::2] = np.sin(r)
    return out


class PNN(ClassifierMixin, BaseEstimator):
    """Probabilistic Neural Network with a Gaussian kernel.

    Parameters
    ----------
    spread : float, default=0.1
        Distance at which a training pattern's kernel falls to 0.5 (MATLAB
        ``newpnn`` spread; default as there). With ``angular=True`` distances
        are chord lengths on the unit circle summed in quadrature over the
        phase features, i.e. about radians for small phase differences.
    rule : {"average", "sum"}, default="average"
        Class-averaged kernels (Specht) or summed kernels (MATLAB newpnn).
    angular : bool, default=True
        Inputs are phases in degrees and are embedded with :func:`embed_phases`.
        With False, inputs are used as they are (Euclidean features).

    Attributes
    ----------
    classes_ : ndarray, shape (n_classes,)
        Training labels, sorted (cylinders 1..4 in the pipeline).
    patterns_ : ndarray, shape (n_train, n_dims)
        Training patterns (embedded when ``angular``).
    pattern_class_ : ndarray of int, shape (n_train,)
        Index into ``classes_`` of each pattern.
    n_features_in_ : int
    """

    def __init__(self, spread=0.1, rule="average", angular=True):
        self.spread = spread
        self.rule = rule
        self.angular = angular

    def _check_params(self):
        if self.rule not in ("average", "sum"):
            raise ValueError(f"rule: got {self.rule!r}; allowed: 'average', 'sum'")
        if not (np.isscalar(self.spread) and np.isfinite(self.spread) and self.spread > 0):
            raise ValueError(f"spread: got {self.spread!r}; allowed: a finite number > 0")

    def _embed(self, X):
        return embed_phases(X) if self.angular else X

    def fit(self, X, y):
        """Store the training patterns.

        Parameters
        ----------
        X : array-like, shape (n_samples, n_features)
            Selected phase features in degrees (``angular=True``).
        y : array-like, shape (n_samples,)
            Class labels (cylinder numbers).

        Returns
        -------
        self
        """
        self._check_params()
        X, y = validate_data(self, X, y, dtype=np.float64)
        check_classification_targets(y)
        self.classes_, self.pattern_class_ = np.unique(y, return_inverse=True)
        self.patterns_ = self._embed(X)
        return self

    def _class_log_scores(self, X):
        check_is_fitted(self, "patterns_")
        self._check_params()
        X = validate_data(self, X, dtype=np.float64, reset=False)
        d2 = cdist(self._embed(X), self.patterns_, "sqeuclidean")
        logk = -d2 * (_SQRT_LN2 / self.spread) ** 2
        scores = np.empty((X.shape[0], self.classes_.size))
        for j in range(self.classes_.size):
            members = self.pattern_class_ == j
            scores[:, j] = logsumexp(logk[:, members], axis=1)
            if self.rule == "average":
                scores[:, j] -= np.log(members.sum())
        return scores

    def predict_proba(self, X):
        """Class scores normalised to sum to one.

        Parameters
        ----------
        X : array-like, shape (n_samples, n_features)

        Returns
        -------
        ndarray, shape (n_samples, n_classes)
            Columns in the order of ``classes_``.
        """
        s = self._class_log_scores(X)
        return np.exp(s - logsumexp(s, axis=1, keepdims=True))

    def predict(self, X):
        """Class with the highest score (first one on ties, like ``compet``).

        Parameters
        ----------
        X : array-like, shape (n_samples, n_features)

        Returns
        -------
        ndarray, shape (n_samples,)
            Labels from ``classes_``.
        """
        scores = self._class_log_scores(X)
        return self.classes_[np.argmax(scores, axis=1)]

    def _export_state(self):
        check_is_fitted(self, "patterns_")
        meta = {"n_features_in": int(self.n_features_in_)}
        arrays = {"patterns": self.patterns_, "pattern_class": self.pattern_class_,
                  "classes": self.classes_}
        return meta, arrays

    def _import_state(self, meta, arrays):
        self.patterns_ = np.asarray(arrays["patterns"], dtype=float)
        self.pattern_class_ = np.asarray(arrays["pattern_class"], dtype=int)
        self.classes_ = np.asarray(arrays["classes"])
        self.n_features_in_ = int(meta["n_features_in"])
        return self
