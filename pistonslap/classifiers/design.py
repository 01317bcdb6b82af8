"""Training sets: per-case feature rows with their labels, and the seed's design.

The seed trained on 400 simulated, varied cases: 288 with piston slap
(3 speeds x 3 loads x 2 clearances x 4 cylinders x 4 variations) and 112 with
normal clearance. The seed does not say how its 112 normal cases split over
conditions (the ``paper`` study chooses 28 normal-clearance cases, healthy
and misfiring, x 4); :func:`build_seed_design` spreads them as evenly as it
can over the normal base cases it is given (9 base cases -> 13, 13, 13, 13,
12, ...).

"For each simulated case, four variations were created" (seed section 5),
applied to the simulated envelope signals with a spread measured on normal
engine runs (up to 5 %). When the variations were not already made on the
signals, :func:`vary_features` makes them on the harmonic coefficients: each
complex coefficient ``A exp(i phi)`` is multiplied by ``1 + delta`` with
``delta`` complex Gaussian of RMS ``rel_std``, which perturbs amplitudes by
about ``rel_std / sqrt(2)`` relative and phases by about ``rel_std / sqrt(2)``
radians, as additive noise on the envelope would.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from .severity import severity_from_clearance_ratio

#: The seed's operating grid and fault levels.
SEED_SPEEDS_RPM = (1500.0, 2000.0, 3000.0)
SEED_LOADS_NM = (50.0, 80.0, 110.0)
SEED_FAULT_CLEARANCE_RATIOS = (3.0, 6.0)
SEED_N_VARIATIONS = 4
SEED_N_SLAP = 288
SEED_N_NORMAL = 112


@dataclasses.dataclass(frozen=True)
class FeatureSet:
    """Feature rows with the labels the three stages train on.

    Attributes
    ----------
    amplitudes : ndarray, shape (n, n_harmonics)
        Envelope harmonic amplitudes (harmonic ``k`` in column ``k - 1``).
    phases_deg : ndarray, shape (n, n_harmonics)
        Envelope harmonic phases, degrees.
    speed_rpm, load_Nm : ndarray, shape (n,)
    clearance_ratio : ndarray, shape (n,)
        Clearance over normal clearance; 1 for normal cases.
    cylinder : ndarray of int, shape (n,)
        Slapping cylinder 1..4; 0 for normal cases.
    case_id : ndarray of int, shape (n,)
        Base case each row came from (its variations share it); use as CV
        groups so variations of one case never sit on both sides of a split.
    """

    amplitudes: np.ndarray
    phases_deg: np.ndarray
    speed_rpm: np.ndarray
    load_Nm: np.ndarray
    clearance_ratio: np.ndarray
    cylinder: np.ndarray
    case_id: np.ndarray

    def __post_init__(self):
        a = np.asarray(self.amplitudes, dtype=float)
        p = np.asarray(self.phases_deg, dtype=float)
        if a.ndim != 2 or p.shape != a.shape:
            raise ValueError(f"amplitudes/phases_deg: got shapes {a.shape} and {p.shape}; "
                             "allowed: two equal (n, n_harmonics) arrays")
        n = a.shape[0]
        object.__setattr__(self, "amplitudes", a)
        object.__setattr__(self, "phases_deg", p)
        for name, dtype in (("speed_rpm", float), ("load_Nm", float),
                            ("clearance_ratio", float), ("cylinder", int), ("case_id", int)):
            v = np.asarray(getattr(self, name))
            v = np.full(n, v.item()) if v.ndim == 0 else v.ravel()
            if v.size != n:
                raise ValueError(f"{name}: got {v.size} values; allowed: one per row ({n})")
            object.__setattr__(self, name, v.astype(dtype))
        slap = self.clearance_ratio > 1.0
        if np.any(slap & ((self.cylinder < 1) | (self.cylinder > 4))):
            raise ValueError("cylinder: slap rows (clearance_ratio > 1) need a cylinder 1..4")

    def __len__(self):
        return self.amplitudes.shape[0]

    @property
    def y_slap(self):
        """0/1 per row: 1 where the clearance is over normal."""
        return (self.clearance_ratio > 1.0).astype(int)

    @property
    def y_severity(self):
        """Seed severity per row (``clearance_ratio / 6``; normal rows 1/6, unused)."""
        return severity_from_clearance_ratio(self.clearance_ratio)

    def subset(self, rows):
        """Rows selected by a boolean mask or index array."""
        return FeatureSet(**{f.name: getattr(self, f.name)[rows]
                             for f in dataclasses.fields(self)})

    def fit_kwargs(self):
        """Keyword arguments for :meth:`DiagnosisPipeline.fit`."""
        return {"amplitudes": self.amplitudes, "phases_deg": self.phases_deg,
                "y_slap": self.y_slap, "y_cylinder": self.cylinder,
                "y_severity": self.y_severity, "speed_rpm": self.speed_rpm,
                "load_Nm": self.load_Nm}

    @classmethod
    def from_features(cls, features, speed_rpm, load_Nm, clearance_ratio, cylinder,
                      case_id=None):
        """Rows from :class:`pistonslap.signal.EnvelopeFeatures`, one per recording.

        Parameters
        ----------
        features : sequence of EnvelopeFeatures
            Their ``amplitude`` and ``phase_deg`` become the rows.
        speed_rpm, load_Nm, clearance_ratio, cylinder : scalar or sequence
            Labels (nominal operating point; clearance ratio 1 and cylinder
            0 for normal cases).
        case_id : sequence of int, optional
            Base case of each row (default: each row its own case).
        """
        features = list(features)
        if not features:
            raise ValueError("features: got none; allowed: at least one EnvelopeFeatures")
        a = np.vstack([f.amplitude for f in features])
        p = np.vstack([f.phase_deg for f in features])
        return cls(a, p, speed_rpm, load_Nm, clearance_ratio, cylinder,
                   np.arange(len(features)) if case_id is None else case_id)

    @staticmethod
    def concatenate(sets):
        """Stack several feature sets row-wise."""
        sets = list(sets)
        return FeatureSet(**{f.name: np.concatenate([getattr(s, f.name) for s in sets])
                             for f in dataclasses.fields(FeatureSet)})


def labels_from_clearance_factors(clearance_factors):
    """Clearance ratio and slapping cylinder from per-cylinder clearance factors.

    Parameters
    ----------
    clearance_factors : sequence of float or None
        Clearance over normal, one per cylinder (as a study's fault state);
        None = all normal.

    Returns
    -------
    clearance_ratio : float
        The largest factor if above 1, else 1.0.
    cylinder : int
        1-based cylinder with that factor; 0 when no cylinder is over normal.

    Raises
    ------
    ValueError
        More than one cylinder over normal (the three stages assume one).
    """
    if clearance_factors is None:
        return 1.0, 0
    f = np.asarray(clearance_factors, dtype=float).ravel()
    over = np.flatnonzero(f > 1.0)
    if over.size == 0:
        return 1.0, 0
    if over.size > 1:
        raise ValueError(f"clearance_factors: got {f.tolist()}; allowed: at most one cylinder "
                         "over normal clearance")
    return float(f[over[0]]), int(over[0] + 1)


def vary_features(amplitudes, phases_deg, n_variations, rel_std=0.05, seed=0, log_amplitude_modes=None):
    """Make varied copies of feature rows by perturbing the complex harmonics.

    Parameters
    ----------
    amplitudes, phases_deg : ndarray, shape (n, n_harmonics)
    n_variations : int
        Copies per row.
    rel_std : float or ndarray, shape (n_harmonics,), default=0.05
        RMS of the complex multiplicative perturbation (0.05 = the seed's
        "up to 5 %"); per harmonic e.g. from
        :func:`pistonslap.signal.feature_variation_std` of measured normal
        amplitudes. (:func:`pistonslap.signal.vary` varies amplitudes only;
        this also moves the phases, by the same relative amount.)
    seed : int
    log_amplitude_modes : ndarray, shape (n_modes, n_harmonics), optional
        Correlated variation (:func:`pistonslap.signal.feature_variation_modes`):
        each copy's amplitudes are multiplied by ``exp(z @ modes)``, ``z ~ N(0, I)``,
        in place of the amplitude part of the independent draw (whose phase part
        stays).

    Returns
    -------
    amplitudes, phases_deg : ndarray, shape (n * n_variations, n_harmonics)
        Row ``i * n_variations + v`` is variation ``v`` of input row ``i``.
    """
    if int(n_variations) < 1:
        raise ValueError(f"n_variations: got {n_variations!r}; allowed: >= 1")
    rel = np.asarray(rel_std, dtype=float)
    if not np.all(np.isfinite(rel)) or np.any(rel < 0) or rel.ndim > 1:
        raise ValueError(f"rel_std: got {rel_std!r}; allowed: a number >= 0 or one per harmonic")
    rng = np.random.default_rng(seed)
    a = np.repeat(np.asarray(amplitudes, dtype=float), n_variations, axis=0)
    p = np.repeat(np.asarray(phases_deg, dtype=float), n_variations, axis=0)
    c = a * np.exp(1j * np.deg2rad(p))
    delta = rng.standard_normal(c.shape) + 1j * rng.standard_normal(c.shape)
    delta *= rel / np.sqrt(2)
    c = c * (1.0 + delta)
    if log_amplitude_modes is None:
        return np.abs(c), np.rad2deg(np.angle(c))
    M = np.asarray(log_amplitude_modes, dtype=float)
    if M.ndim != 2 or M.shape[1] != a.shape[1] or not np.all(np.isfinite(M)):
        raise ValueError(f"log_amplitude_modes: got shape {M.shape}; allowed: finite values of shape "
                         f"(n_modes, {a.shape[1]})")
    z = rng.standard_normal((a.shape[0], M.shape[0]))
    return a * np.exp(z @ M), np.rad2deg(np.angle(c))


def _spread(n_total, n_cases):
    """How many copies each of ``n_cases`` cases gets so they add to ``n_total``."""
    base, extra = divmod(int(n_total), int(n_cases))
    return np.array([base + (1 if i < extra else 0) for i in range(n_cases)])


def build_seed_design(base, n_slap=SEED_N_SLAP, n_normal=SEED_N_NORMAL, rel_std=0.05, seed=0,
                      log_amplitude_modes=None):
    """The seed's training design from one feature row per simulated base case.

    Slap base cases (``clearance_ratio > 1``) and normal base cases are each
    replicated with :func:`vary_features` so that there are ``n_slap`` and
    ``n_normal`` varied rows, spread as evenly as possible (the ``paper``
    study's 72 slap and 28 normal-clearance cases: 4 copies each; with only
    the 9 healthy cases, 112 = 4 x 13 + 5 x 12). Pass ``None`` to keep rows
    that were already varied (e.g. by :func:`pistonslap.signal.vary`).

    Parameters
    ----------
    base : FeatureSet
        One row per base case (``case_id`` may be anything; it is reset to
        the base row index).
    n_slap, n_normal : int
        Varied rows wanted; ``None`` keeps that class's rows as they are.
    rel_std : float or ndarray, shape (n_harmonics,)
        See :func:`vary_features`.
    seed : int
    log_amplitude_modes : ndarray, shape (n_modes, n_harmonics), optional
        See :func:`vary_features`.

    Returns
    -------
    FeatureSet
        Slap rows first, then normal; ``case_id`` = index of the base row.
    """
    if not isinstance(base, FeatureSet):
        raise TypeError("base: a FeatureSet is needed")
    rng = np.random.default_rng(seed)
    base = dataclasses.replace(base, case_id=np.arange(len(base)))
    parts = []
    for mask, n_want, what in ((base.y_slap == 1, n_slap, "slap"),
                               (base.y_slap == 0, n_normal, "normal")):
        rows = np.flatnonzero(mask)
        if n_want is None:
            parts.append(base.subset(rows))
            continue
        if rows.size == 0:
            raise ValueError(f"build_seed_design: no {what} base cases to make {n_want} rows from")
        counts = _spread(n_want, rows.size)
        rows, counts = rows[counts > 0], counts[counts > 0]
        idx = np.repeat(rows, counts)
        amps, phs = [], []
        for r, k in zip(rows, counts):
            a, p = vary_features(base.amplitudes[r:r + 1], base.phases_deg[r:r + 1], k,
                                 rel_std=rel_std, seed=int(rng.integers(2**31)),
                                 log_amplitude_modes=log_amplitude_modes)
            amps.append(a)
            phs.append(p)
        sub = base.subset(idx)
        parts.append(dataclasses.replace(sub, amplitudes=np.vstack(amps),
                                         phases_deg=np.vstack(phs)))
    return FeatureSet.concatenate(parts)
