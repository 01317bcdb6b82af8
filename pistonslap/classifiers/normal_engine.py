"""The normal engine's envelope harmonics per operating point, and rows' excess over them.

The detector and the localizer read features relative to the normal engine
at the row's operating point (:class:`~.diagnosis.DiagnosisPipeline`
``detector_reference`` / ``phase_reference``): log amplitudes over its mean
amplitudes, phases of the complex harmonics minus its mean. Between the
tabulated operating points the references are interpolated
(:func:`.points.at_points`).
"""
from __future__ import annotations

import numpy as np

from .points import at_points

__all__ = ["normal_baseline", "normal_amplitudes", "excess_log_amplitudes", "excess_phases"]


def normal_baseline(amplitudes, phases_deg, speed_rpm, load_Nm):
    """Mean complex envelope harmonics per operating point (speed to 1 rpm, load to 0.1 N m).

    Parameters
    ----------
    amplitudes, phases_deg : ndarray, shape (n, n_harmonics)
        Normal-engine rows.
    speed_rpm, load_Nm : ndarray, shape (n,)

    Returns
    -------
    points : ndarray, shape (m, 2)
        (speed_rpm, load_Nm) of each baseline.
    baseline : ndarray of complex, shape (m, n_harmonics)
    """
    A = np.atleast_2d(np.asarray(amplitudes, dtype=float))
    C = A * np.exp(1j * np.deg2rad(np.atleast_2d(np.asarray(phases_deg, dtype=float))))
    return _mean_per_point(C, speed_rpm, load_Nm)


def _mean_per_point(rows, speed_rpm, load_Nm):
    """(points (m, 2), row means (m, ...)) per operating point, speed to 1 rpm, load to 0.1 N m."""
    pts = np.column_stack([np.round(np.asarray(speed_rpm, dtype=float)),
                           np.round(np.asarray(load_Nm, dtype=float), 1)])
    upts, inv = np.unique(pts, axis=0, return_inverse=True)
    inv = inv.ravel()
    return upts.astype(float), np.array([rows[inv == i].mean(axis=0) for i in range(len(upts))])


def normal_amplitudes(amplitudes, speed_rpm, load_Nm):
    """Mean envelope harmonic amplitudes per operating point (the points of :func:`normal_baseline`).

    Returns
    -------
    points : ndarray, shape (m, 2)
    mean_amplitude : ndarray, shape (m, n_harmonics)
    """
    return _mean_per_point(np.atleast_2d(np.asarray(amplitudes, dtype=float)), speed_rpm, load_Nm)


def excess_log_amplitudes(amplitudes, speed_rpm, load_Nm, points, mean_amplitude, gain=1.0):
    """log10 of ``gain * A`` over the normal engine's mean amplitudes at the row's operating point.

    0 = as loud as the normal engine in that harmonic; the same for every
    operating point, where raw amplitudes span decades with speed and load.
    Between the tabulated ``points`` the mean amplitudes are interpolated
    geometrically (:func:`.points.at_points`); outside them the edge is used.

    Returns
    -------
    ndarray, shape (n, n_harmonics)
    """
    A = np.atleast_2d(np.asarray(amplitudes, dtype=float))
    ref = at_points(np.asarray(mean_amplitude, dtype=float), points, speed_rpm, load_Nm,
                    geometric=True)
    tiny = np.finfo(float).tiny
    return np.log10(np.maximum(np.asarray(gain, dtype=float) * A, tiny) / np.maximum(ref, tiny))


def excess_phases(amplitudes, phases_deg, speed_rpm, load_Nm, points, baseline, gain=1.0):
    """Phases (deg) of ``gain * A exp(i phi)`` minus the normal baseline at the row's operating point.

    Between the tabulated ``points`` the complex baseline is interpolated
    linearly (:func:`.points.at_points`); outside them the edge is used.

    Parameters
    ----------
    amplitudes, phases_deg : ndarray, shape (n, n_harmonics)
    speed_rpm, load_Nm : ndarray, shape (n,)
    points, baseline : from :func:`normal_baseline`
    gain : float or ndarray, shape (n, n_harmonics)
        Level reference of the rows (1 for simulation; see ``reference_gain``
        and ``reference_gains``).

    Returns
    -------
    ndarray, shape (n, n_harmonics)
    """
    A = np.atleast_2d(np.asarray(amplitudes, dtype=float))
    C = gain * A * np.exp(1j * np.deg2rad(np.atleast_2d(np.asarray(phases_deg, dtype=float))))
    return np.angle(C - at_points(baseline, points, speed_rpm, load_Nm), deg=True)
