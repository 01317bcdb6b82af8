"""Stage 1: piston-slap detection MLP (the seed's MLP1)."""
from __future__ import annotations

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.neural_network import MLPClassifier
from sklearn.utils.multiclass import check_classification_targets, unique_labels
from sklearn.utils.validation import check_is_fitted, validate_data

from ._layers import hidden_tuple, one_blas_thread, minmax_apply, minmax_fit, mlp_forward


def binary_fit_data(est, X, y):
    """Validated ``(X, y)`` of a slap/normal classifier's ``fit``; sets ``est.classes_``."""
    X, y = validate_data(est, X, y, dtype=np.float64)
    check_classification_targets(y)
    est.classes_ = unique_labels(y)
    if est.classes_.size > 2:
        raise ValueError(f"y: got {est.classes_.size} classes; Only binary classification "
                         "is supported (0 = normal, 1 = slap).")
    if est.classes_.size < 2:
        raise ValueError(f"y: got 1 class {est.classes_.tolist()}; allowed: both normal (0) "
                         "and slap (1) cases")
    return X, y


class DetectionMLP(ClassifierMixin, BaseEstimator):
    """Two-layer perceptron that says whether a recording shows piston slap.

    Log-sigmoid hidden layer and one log-sigmoid output, as the seed's MLP1;
    0 = normal, 1 = slap. Inputs are scaled to [-1, 1] per feature with the
    training minimum and maximum (like MATLAB ``mapminmax``), so nothing about
    the test data reaches the scaling. Trained with L-BFGS on the log-loss
    (scikit-learn ``MLPClassifier(activation="logistic")``; MATLAB's
    Levenberg-Marquardt on MSE is not available, L-BFGS on scaled inputs with
    a small ``alpha`` behaves alike on this problem).

    Parameters
    ----------
    hidden_layer_sizes : int or tuple of int, default=10
        Hidden neurons (the seed chose the number by trial and error; see
        :func:`pistonslap.classifiers.select_hidden_size`).
    alpha : float, default=1e-4
        L2 weight penalty.
    max_iter : int, default=2000
        L-BFGS iterations.
    tol : float, default=1e-6
        Optimiser tolerance.
    random_state : int, default=0
        Seed of the initial weights.

    Attributes
    ----------
    classes_ : ndarray, shape (2,)
        The two training labels, sorted (``[0, 1]`` in the pipeline); the
        network output is the probability of ``classes_[1]``.
    n_features_in_ : int
    center_, half_range_ : ndarray, shape (n_features,)
        Input scaling fitted on the training data.
    coefs_, intercepts_ : list of ndarray
        Layer weights and biases.
    n_iter_ : int
        Optimiser iterations used.
    """

    def __init__(self, hidden_layer_sizes=10, alpha=1e-4, max_iter=2000, tol=1e-6,
                 random_state=0):
        self.hidden_layer_sizes = hidden_layer_sizes
        self.alpha = alpha
        self.max_iter = max_iter
        self.tol = tol
        self.random_state = random_state

    def fit(self, X, y):
        """Fit on amplitude features.

        Parameters
        ----------
        X : array-like, shape (n_samples, n_features)
            Selected envelope-harmonic amplitudes.
        y : array-like, shape (n_samples,)
            0 (normal) or 1 (slap), both present (any two labels work; the
            larger is the positive class).

        Returns
        -------
        self
        """
        X, y = binary_fit_data(self, X, y)
        self.center_, self.half_range_ = minmax_fit(X)
        Z = minmax_apply(X, self.center_, self.half_range_)
        net = MLPClassifier(hidden_layer_sizes=hidden_tuple(self.hidden_layer_sizes),
                            activation="logistic", solver="lbfgs", alpha=self.alpha,
                            max_iter=self.max_iter, tol=self.tol,
                            random_state=self.random_state)
        with one_blas_thread():
            net.fit(Z, (y == self.classes_[1]).astype(int))
        self.coefs_ = [np.array(W) for W in net.coefs_]
        self.intercepts_ = [np.array(b) for b in net.intercepts_]
        self.n_iter_ = int(net.n_iter_)
        return self

    def predict_proba(self, X):
        """Probability of each class.

        Parameters
        ----------
        X : array-like, shape (n_samples, n_features)

        Returns
        -------
        ndarray, shape (n_samples, 2)
            Columns: P(normal), P(slap). The second column is the network's
            log-sigmoid output.
        """
        check_is_fitted(self, "coefs_")
        X = validate_data(self, X, dtype=np.float64, reset=False)
        Z = minmax_apply(X, self.center_, self.half_range_)
        p = mlp_forward(Z, self.coefs_, self.intercepts_, output="logistic")[:, 0]
        return np.column_stack([1.0 - p, p])

    def predict(self, X):
        """0 (normal) or 1 (slap) per row (``classes_``), threshold 0.5 on the output.

        Parameters
        ----------
        X : array-like, shape (n_samples, n_features)

        Returns
        -------
        ndarray, shape (n_samples,)
        """
        p = self.predict_proba(X)[:, 1]
        return self.classes_[(p >= 0.5).astype(int)]

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.classifier_tags.multi_class = False  # one log-sigmoid output: binary only
        return tags

    # ---- plain-array state for saving (see diagnosis.DiagnosisPipeline.save)
    def _export_state(self):
        check_is_fitted(self, "coefs_")
        meta = {"n_features_in": int(self.n_features_in_), "n_layers": len(self.coefs_),
                "n_iter": self.n_iter_, "classes": self.classes_.tolist()}
        arrays = {"center": self.center_, "half_range": self.half_range_}
        for i, (W, b) in enumerate(zip(self.coefs_, self.intercepts_)):
            arrays[f"coef{i}"] = W
            arrays[f"intercept{i}"] = b
        return meta, arrays

    def _import_state(self, meta, arrays):
        n = int(meta["n_layers"])
        self.coefs_ = [np.asarray(arrays[f"coef{i}"], dtype=float) for i in range(n)]
        self.intercepts_ = [np.asarray(arrays[f"intercept{i}"], dtype=float) for i in range(n)]
        self.center_ = np.asarray(arrays["center"], dtype=float)
        self.half_range_ = np.asarray(arrays["half_range"], dtype=float)
        self.n_features_in_ = int(meta["n_features_in"])
        self.n_iter_ = int(meta["n_iter"])
        self.classes_ = np.asarray(meta["classes"])
        return self
