"""Small numerical pieces shared by the MLP estimators.

The MLPs are trained with scikit-learn, but predictions are computed here from
the extracted weights, so that a model saved as plain arrays (``.npz``) and
loaded again gives bit-identical outputs without pickling sklearn objects.
"""
from __future__ import annotations

import numpy as np
from scipy.special import expit
from threadpoolctl import threadpool_limits


def one_blas_thread():
    """Context: BLAS on one thread while training the small networks.

    Their matrices are tiny, so BLAS threads only add synchronisation; on a
    loaded 2-core machine fitting the 12 severity networks of the toy set
    took 3-8 s with default threading and 0.2 s with one thread.
    """
    return threadpool_limits(limits=1, user_api="blas")


def minmax_fit(X):
    """Centre and half-range of each column, like MATLAB ``mapminmax`` to [-1, 1].

    Parameters
    ----------
    X : ndarray, shape (n_samples, n_features)

    Returns
    -------
    center, half_range : ndarray, shape (n_features,)
        ``(X - center) / half_range`` maps the training range onto [-1, 1].
        Constant columns get ``half_range = 1`` (they map to 0 and carry no
        information, rather than dividing by zero).
    """
    lo = X.min(axis=0)
    hi = X.max(axis=0)
    center = 0.5 * (hi + lo)
    half = 0.5 * (hi - lo)
    half = np.where(half > 0, half, 1.0)
    return center, half


def minmax_apply(X, center, half_range):
    """Apply :func:`minmax_fit` scaling; values outside the training range go beyond +-1."""
    return (X - center) / half_range


def mlp_forward(Z, coefs, intercepts, output="logistic"):
    """Forward pass of a logistic-hidden-layer perceptron.

    Parameters
    ----------
    Z : ndarray, shape (n_samples, n_inputs)
        Scaled inputs.
    coefs, intercepts : lists of ndarray
        Layer weights ``(n_in, n_out)`` and biases ``(n_out,)`` as in
        ``sklearn.neural_network.MLPClassifier.coefs_`` / ``intercepts_``.
    output : {"logistic", "identity"}
        Output transfer function (MATLAB ``logsig`` or ``purelin``).

    Returns
    -------
    ndarray, shape (n_samples, n_outputs)
    """
    a = Z
    last = len(coefs) - 1
    for i, (W, b) in enumerate(zip(coefs, intercepts)):
        a = a @ W + b
        if i < last or output == "logistic":
            a = expit(a)
    return a


def hidden_tuple(hidden_layer_sizes):
    """Normalise an int or sequence of hidden-layer sizes to a tuple of ints."""
    if np.ndim(hidden_layer_sizes) == 0:
        sizes = (int(hidden_layer_sizes),)
    else:
        sizes = tuple(int(h) for h in hidden_layer_sizes)
    if not sizes or any(h < 1 for h in sizes):
        raise ValueError(f"hidden_layer_sizes: got {hidden_layer_sizes!r}; allowed: "
                         "a positive int or a non-empty sequence of positive ints")
    return sizes
