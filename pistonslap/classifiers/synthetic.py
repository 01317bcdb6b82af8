"""Synthetic envelope-harmonic features for tests and benchmarks (not physics).

A toy generator with the structure the classifiers rely on, so they can be
checked without simulating an engine:

- every row has a "normal" harmonic pattern (combustion; strongest at the
  firing harmonics 4, 8, ...) that grows mildly with speed and load;
- piston slap adds a complex pattern whose size grows linearly with
  ``clearance_ratio - 1`` and with load, is smaller for cylinders farther
  from the accelerometer (near cylinder 1), and whose phase at harmonic
  ``n`` shifts by ``-90 * n`` degrees per firing slot (order 1-3-4-2: a slap
  in cylinder 3 comes 180 crank deg after one in cylinder 1, a quarter of
  the 720 deg cycle), plus a small speed-dependent timing drift that
  scatters the higher harmonics as in the seed's Figure 10;
- each row is perturbed by :func:`pistonslap.classifiers.design.vary_features`.
"""
from __future__ import annotations

import numpy as np

from .design import FeatureSet, vary_features

FIRING_ORDER = (1, 3, 4, 2)
#: Relative slap amplitude seen at the accelerometer, per cylinder (toy values).
CYLINDER_GAIN = {1: 1.0, 2: 0.8, 3: 0.7, 4: 0.55}


def firing_slot(cylinder):
    """Position of a cylinder in the firing order 1-3-4-2 (cylinder 1 -> 0)."""
    return FIRING_ORDER.index(int(cylinder))


def _pattern(n_harmonics, seed):
    rng = np.random.default_rng(seed)
    n = np.arange(1, n_harmonics + 1)
    normal_amp = 0.25 * np.exp(-n / 15.0) * (1.0 + 3.0 * (n % 4 == 0))
    normal_phase = rng.uniform(-180, 180, n_harmonics)
    slap_amp = rng.uniform(0.5, 1.5, n_harmonics) * np.exp(-n / 25.0)
    slap_phase = rng.uniform(-180, 180, n_harmonics)
    return n, normal_amp, normal_phase, slap_amp, slap_phase


def make_cases(speed_rpm, load_Nm, clearance_ratio, cylinder, *, n_harmonics=40,
               pattern_seed=0):
    """Noise-free synthetic feature rows, one per case.

    Parameters
    ----------
    speed_rpm, load_Nm, clearance_ratio : array-like, shape (n,)
    cylinder : array-like of int, shape (n,)
        Slapping cylinder 1..4 (ignored where ``clearance_ratio <= 1``).
    n_harmonics : int
    pattern_seed : int
        Seed of the fixed harmonic patterns (the "engine").

    Returns
    -------
    FeatureSet
        ``case_id`` = row index.
    """
    speed = np.asarray(speed_rpm, dtype=float).ravel()
    load = np.asarray(load_Nm, dtype=float).ravel()
    ratio = np.asarray(clearance_ratio, dtype=float).ravel()
    cyl = np.asarray(cylinder, dtype=int).ravel()
    n, na, nphi, sa, sphi = _pattern(n_harmonics, pattern_seed)
    rows = []
    for s, L, r, c in zip(speed, load, ratio, cyl):
        normal = na * (s / 2000.0) * np.sqrt(L / 80.0) * np.exp(1j * np.deg2rad(nphi))
        coef = normal
        if r > 1:
            drift = 8.0 * (s - 2000.0) / 1000.0  # deg at harmonic 1, scales with n
            phase = sphi - 90.0 * n * firing_slot(c) + n * drift
            size = (r - 1.0) * (L / 80.0) * (s / 2000.0) ** 1.5 * CYLINDER_GAIN[int(c)]
            coef = coef + size * sa * np.exp(1j * np.deg2rad(phase))
        rows.append(coef)
    coef = np.array(rows).reshape(len(speed), n_harmonics)
    return FeatureSet(np.abs(coef), np.rad2deg(np.angle(coef)), speed, load, ratio,
                      np.where(ratio > 1, cyl, 0), np.arange(len(speed)))


def make_grid(speeds_rpm=(1500.0, 2000.0, 3000.0), loads_Nm=(50.0, 80.0, 110.0),
              clearance_ratios=(3.0, 6.0), cylinders=(1, 2, 3, 4), *, normal=True,
              n_variations=4, rel_std=0.05, n_harmonics=40, pattern_seed=0, seed=0):
    """A full factorial synthetic set: every speed x load x (ratio x cylinder), varied.

    Parameters
    ----------
    speeds_rpm, loads_Nm, clearance_ratios : sequences of float
    cylinders : sequence of int
    normal : bool
        Also add one normal case (ratio 1) per speed x load.
    n_variations : int
        Varied rows per case (:func:`vary_features`).
    rel_std : float
    n_harmonics, pattern_seed, seed : int

    Returns
    -------
    FeatureSet
        Rows of one base case are consecutive and share ``case_id``.
    """
    combos = [(s, L, r, c) for s in speeds_rpm for L in loads_Nm
              for r in clearance_ratios for c in cylinders]
    if normal:
        combos += [(s, L, 1.0, 0) for s in speeds_rpm for L in loads_Nm]
    s, L, r, c = (np.array(v) for v in zip(*combos))
    base = make_cases(s, L, r, np.where(r > 1, c, 1), n_harmonics=n_harmonics,
                      pattern_seed=pattern_seed)
    a, p = vary_features(base.amplitudes, base.phases_deg, n_variations, rel_std, seed)
    rep = lambda v: np.repeat(v, n_variations)  # noqa: E731
    return FeatureSet(a, p, rep(base.speed_rpm), rep(base.load_Nm), rep(base.clearance_ratio),
                      rep(base.cylinder), rep(base.case_id))
