"""Run-to-run variation: measure it on normal recordings, apply it to simulations.

The seed (section 5) found up to 5% variation between repeated measurements
of one condition, took the standard deviation of the processed signals of
normal-condition recordings, and applied it to the deterministic simulated
envelopes to make several varied copies of each simulated case.
"""
from __future__ import annotations

import numpy as np

from ..config import ConfigError
from ._checks import SignalError, check_int

__all__ = ["feature_variation_std", "feature_variation_modes", "vary"]


def feature_variation_std(features, groups=None, *, relative: bool = True, ddof: int = 1) -> np.ndarray:
    """Per-feature run-to-run standard deviation.

    Parameters
    ----------
    features : array_like, shape (n_recordings, n_features)
        One row per normal-condition recording: harmonic amplitudes or a
        squared envelope on crank angle.
    groups : array_like, shape (n_recordings,), optional
        Operating point of each row; the scatter is taken about each group's
        own mean and pooled (root mean of the group variances, weighted by
        their degrees of freedom), so speed/load differences do not count as
        variation. Default: all rows one group.
    relative : bool
        Return the std divided by the magnitude of the (group) mean: the
        coefficient of variation, which transfers from measured to
        simulated levels (recommended; the seed's "up to 5%").
    ddof : int
        Delta degrees of freedom per group.

    Returns
    -------
    std : ndarray, shape (n_features,)
        Relative (dimensionless) or absolute (unit of the features).
    """
    F = np.asarray(features, dtype=float)
    if F.ndim != 2:
        raise SignalError(f"features: expected (n_recordings, n_features), got {F.shape}")
    if not np.all(np.isfinite(F)):
        raise SignalError("features contain NaN or infinite values")
    g = _group_labels(groups, F.shape[0])
    dev, mean, dof = _within_group(F, g, ddof)
    if relative:
        scale = np.abs(mean)
        dev = np.divide(dev, scale, out=np.zeros_like(dev), where=scale > 0)
    return np.sqrt(np.sum(dev ** 2, axis=0) / dof)


def _group_labels(groups, n: int) -> np.ndarray:
    """``groups`` as an array of ``n`` labels (all one group when None)."""
    g = np.zeros(n, dtype=int) if groups is None else np.asarray(groups)
    if g.shape != (n,):
        raise SignalError(f"groups: expected shape ({n},), got {g.shape}")
    return g


def _within_group(X, g, ddof: int = 1):
    """Deviations of each row from its group's mean (zero for groups of ``ddof`` rows or
    fewer), each row's group mean, and the pooled degrees of freedom."""
    dev, mean = np.zeros_like(X), np.zeros_like(X)
    dof = 0
    for lab in np.unique(g):
        m = g == lab
        if m.sum() <= ddof:
            continue
        mean[m] = X[m].mean(axis=0)
        dev[m] = X[m] - mean[m]
        dof += int(m.sum()) - ddof
    if dof <= 0:
        raise SignalError(f"need at least {ddof + 1} recordings of one operating point to measure variation")
    return dev, mean, dof


def feature_variation_modes(features, groups=None, *, floor: float = 1e-12) -> np.ndarray:
    """Modes of the measured run-to-run variation of log amplitudes, correlations kept.

    :func:`feature_variation_std` keeps one spread per feature; a change of the
    engine's thermal state (a colder day: every piston looser) moves all harmonics
    together, which independent draws cannot show. Here each recording's deviation
    of ``ln(features)`` from its group's mean is one row, scaled so that
    ``z @ modes`` with ``z ~ N(0, I)`` has the pooled within-group covariance.

    Parameters
    ----------
    features : array_like, shape (n_recordings, n_features)
        Positive amplitudes of normal-condition recordings.
    groups : array_like, shape (n_recordings,), optional
        Operating point of each row (as :func:`feature_variation_std`).
    floor : float
        Amplitudes are floored here before the logarithm.

    Returns
    -------
    modes : ndarray, shape (n_recordings, n_features)
        Rows of groups with a single recording are zero.
    """
    F = np.asarray(features, dtype=float)
    if F.ndim != 2:
        raise SignalError(f"features: expected (n_recordings, n_features), got {F.shape}")
    if not np.all(np.isfinite(F)) or np.any(F < 0):
        raise SignalError("features must be finite and >= 0 (amplitudes)")
    g = _group_labels(groups, F.shape[0])
    D, _, dof = _within_group(np.log(np.maximum(F, floor)), g, 1)
    return D / np.sqrt(dof)


def vary(x, std, n_copies: int, seed: int = 0, *, relative: bool = True,
         nonnegative: bool = True, common: bool = False) -> np.ndarray:
    """Make ``n_copies`` randomly varied copies of features or envelopes.

    Parameters
    ----------
    x : array_like, shape (..., n_features)
        One case (n_features,) or several (n_cases, n_features).
    std : float or array_like, shape (n_features,)
        From :func:`feature_variation_std`; relative if ``relative``.
    n_copies : int
        Copies per case (the seed: 4).
    seed : int
        Seed of the Gaussian draws.
    relative : bool
        ``x * (1 + std * N(0,1))`` if True, else ``x + std * N(0,1)``.
    nonnegative : bool
        Clip at 0 (squared envelopes and amplitudes cannot be negative).
    common : bool
        One Gaussian draw per copy and case shared by all features (a gain
        change of the whole envelope) instead of independent draws per
        feature.

    Returns
    -------
    copies : ndarray, shape (n_copies, ...) + x.shape
        ``copies[i]`` is copy i of every case.
    """
    x = np.asarray(x, dtype=float)
    s = np.asarray(std, dtype=float)
    n_copies = check_int("n_copies", n_copies, 1)
    if not np.all(np.isfinite(x)):
        raise SignalError("x contains NaN or infinite values")
    if not np.all(np.isfinite(s)) or np.any(s < 0):
        raise ConfigError("std", std, "finite values >= 0")
    try:
        np.broadcast_shapes(s.shape, x.shape)
    except ValueError:
        raise SignalError(f"std of shape {s.shape} does not match x of shape {x.shape}") from None
    rng = np.random.default_rng(seed)
    if common:
        z = rng.standard_normal((n_copies,) + x.shape[:-1] + (1,)) if x.ndim else rng.standard_normal(n_copies)
    else:
        z = rng.standard_normal((n_copies,) + x.shape)
    out = x * (1.0 + s * z) if relative else x + s * z
    return np.maximum(out, 0.0) if nonnegative else out
