"""The minimum of a chaotic one-parameter profile.

A one-cycle slap simulation is chaotic in its parameters: chi2 at points a
hair apart differs by far more than the profile's own 3.84 (pin offset
-1.16 mm, benchmark seed 11 trial 22: 437 at -0.933 mm, 584 at -0.945 mm), so
the lowest evaluated point is partly a lucky draw. :func:`smoothed_minimum`
takes the minimum of a locally weighted quadratic regression (LOESS) of the
evaluated chi2 instead: the draws around a point average out, a lone deep
draw does not pull the estimate.
"""
from __future__ import annotations

import numpy as np

__all__ = ["smoothed_minimum"]


def smoothed_minimum(u, chi2, bandwidth: float, n_grid: int = 401, min_points: int = 5):
    """Unit coordinate of the minimum of a LOESS fit to ``chi2(u)``, or None.

    Parameters
    ----------
    u, chi2 : array_like, shape (n,)
        Evaluated points (unit coordinates in [0, 1]) and their chi2.
    bandwidth : float
        Standard deviation of the Gaussian kernel, unit coordinates (> 0).
    n_grid : int
        Points of the grid the smoothed curve is evaluated on (over the span of ``u``).
    min_points : int
        Points of kernel weight >= 0.05 a grid point needs, on both sides of it
        (interpolation only: a quadratic through a tight cluster extrapolates wildly).
        5 leaves the local quadratic two degrees of freedom: through only three points
        it interpolates exactly and overshoots between sparse ones (benchmark seed 3
        trial 22: a dip to 301 between evaluated 382 and 434, the lowest point 247
        elsewhere; ignition moved from -7.5 to -1.5 deg against a true -5.6).

    Returns
    -------
    float or None
        None when no grid point has enough support (e.g. only a coarse grid).
    """
    u = np.asarray(u, float)
    c = np.asarray(chi2, float)
    if u.shape != c.shape or u.ndim != 1:
        raise ValueError(f"u and chi2 must be 1-D arrays of one length; got {u.shape} and {c.shape}")
    if not bandwidth > 0:
        raise ValueError(f"bandwidth must be > 0; got {bandwidth!r}")
    ok = np.isfinite(u) & np.isfinite(c)
    u, c = u[ok], c[ok]
    if u.size < min_points:
        return None
    # a scale-free fit: chi2 values of order 1e3 against unit offsets of 1e-2
    c0, cs = float(np.min(c)), float(np.ptp(c)) or 1.0
    y = (c - c0) / cs
    best, best_u = np.inf, None
    for g in np.linspace(u.min(), u.max(), n_grid):
        d = u - g
        w = np.exp(-0.5 * (d / bandwidth) ** 2)
        near = w >= 0.05
        dn = d[near]
        # a point at g, or points on both sides of it; and three distinct abscissae
        supported = np.any(np.abs(dn) < 1e-12) or (np.any(dn < 0) and np.any(dn > 0))
        if dn.size < min_points or not supported or np.unique(np.round(u[near], 9)).size < 3:
            continue
        sw = np.sqrt(w)
        A = np.column_stack([np.ones_like(d), d, d * d]) * sw[:, None]
        coef, *_ = np.linalg.lstsq(A, y * sw, rcond=None)
        if coef[0] < best:
            best, best_u = float(coef[0]), float(g)
    return best_u
