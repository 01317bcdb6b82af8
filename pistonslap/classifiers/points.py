"""Values known at operating points (speed, load), read at any operating point.

The normal engine's baseline and the reference gains are tabulated at the
operating points the model was trained on (the seed's 3 x 3 grid). A
recording between them reads a blend of its neighbours rather than the
nearest one: the default model's normal envelope harmonics at 80 N m differ
between 2000 and 3000 rpm by a median factor 1.5, up to 4.4 in single
harmonics, so at 2500 rpm either neighbour alone reads a normal engine as
louder or quieter than normal. Outside the tabulated range the edge is used
(no extrapolation).
"""
from __future__ import annotations

import numpy as np

#: queries this close to a tabulated speed (rpm) / load (N m) read that point
#: exactly: the resolution the tables are made at (speed to 1 rpm, load to 0.1 N m)
SPEED_TOL_RPM = 0.5
LOAD_TOL_NM = 0.05


def bracket(grid, x, tol):
    """[(index into grid, weight)] of the one or two grid values around x (grid sorted)."""
    k = int(np.searchsorted(grid, x))
    for j in (k - 1, k):
        if 0 <= j < grid.size and abs(grid[j] - x) <= tol:
            return [(j, 1.0)]
    if k == 0:
        return [(0, 1.0)]
    if k == grid.size:
        return [(grid.size - 1, 1.0)]
    w = (x - grid[k - 1]) / (grid[k] - grid[k - 1])
    return [(k - 1, 1.0 - w), (k, w)]


def point_weights(points, speed_rpm, load_Nm):
    """Interpolation weights of tabulated operating points for each query.

    Linear in speed between the two tabulated speeds around the query, and
    at each of them linear in load between the two loads tabulated there
    (bilinear on a full grid; the points need not form one). Clamped to the
    edge outside the tabulated speeds or loads.

    Parameters
    ----------
    points : array-like, shape (m, 2)
        Distinct (speed_rpm, load_Nm) rows.
    speed_rpm, load_Nm : float or array-like, shape (n,)

    Returns
    -------
    ndarray, shape (n, m)
        Non-negative, each row sums to 1; a query at a tabulated point is
        exactly that point's one-hot row.
    """
    bp = np.asarray(points, dtype=float).reshape(-1, 2)
    s = np.atleast_1d(np.asarray(speed_rpm, dtype=float)).ravel()
    q = np.broadcast_to(np.atleast_1d(np.asarray(load_Nm, dtype=float)).ravel(), s.shape)
    speeds = np.unique(bp[:, 0])
    at_speed = [np.flatnonzero(bp[:, 0] == v) for v in speeds]
    loads = [np.argsort(bp[i, 1]) for i in at_speed]
    W = np.zeros((s.size, bp.shape[0]))
    for r, (si, qi) in enumerate(zip(s, q)):
        for j, ws in bracket(speeds, si, SPEED_TOL_RPM):
            rows, order = at_speed[j], loads[j]
            for k, wl in bracket(bp[rows[order], 1], qi, LOAD_TOL_NM):
                W[r, rows[order[k]]] += ws * wl
    return W


def at_points(values, points, speed_rpm, load_Nm, *, geometric=False):
    """``values`` tabulated at ``points``, interpolated to each query.

    Parameters
    ----------
    values : array-like, shape (m, ...)
        One row per point (real or complex).
    points : array-like, shape (m, 2)
    speed_rpm, load_Nm : float or array-like, shape (n,)
    geometric : bool, default=False
        Interpolate ``log(values)`` (positive values spanning decades, such
        as amplitudes and gains) instead of the values.

    Returns
    -------
    ndarray, shape (n, ...)
        A query at a tabulated point gets that row unchanged (bit for bit).
    """
    V = np.asarray(values)
    W = point_weights(points, speed_rpm, load_Nm)
    hit = np.isclose(W.max(axis=1), 1.0, rtol=0.0, atol=1e-12)
    out = np.empty((W.shape[0],) + V.shape[1:], dtype=V.dtype)
    out[hit] = V[np.argmax(W[hit], axis=1)]
    if not hit.all():
        Wm = W[~hit]
        if geometric:
            tiny = np.finfo(float).tiny
            out[~hit] = np.exp(np.tensordot(Wm, np.log(np.maximum(V, tiny)), axes=1))
        else:
            out[~hit] = np.tensordot(Wm, V, axes=1)
    return out


def is_point(points, speed_rpm, load_Nm) -> bool:
    """Whether (speed_rpm, load_Nm) is one of ``points`` (to 0.5 rpm and 0.05 N m)."""
    bp = np.asarray(points, dtype=float).reshape(-1, 2)
    return bool(np.any((np.abs(bp[:, 0] - float(speed_rpm)) <= SPEED_TOL_RPM)
                       & (np.abs(bp[:, 1] - float(load_Nm)) <= LOAD_TOL_NM)))


def outside_range(points, speed_rpm, load_Nm):
    """Which of speed and load lie outside the tabulated range; a list of field names.

    Parameters
    ----------
    points : array-like, shape (m, 2)
    speed_rpm, load_Nm : float

    Returns
    -------
    list of str
        ``"speed_rpm"`` and/or ``"load_Nm"``; empty when both are inside.
    """
    bp = np.asarray(points, dtype=float).reshape(-1, 2)
    out = []
    for name, v, col, tol in (("speed_rpm", speed_rpm, 0, SPEED_TOL_RPM),
                              ("load_Nm", load_Nm, 1, LOAD_TOL_NM)):
        if not (bp[:, col].min() - tol <= float(v) <= bp[:, col].max() + tol):
            out.append(name)
    return out
