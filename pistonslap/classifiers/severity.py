"""Stage 3: severity MLPs, one per speed (the seed's new MLP2).

Severity scale (the seed's): 0.5 for 3x the normal clearance, 1.0 for 6x.
Because the output layer is linear, the scale extends past 1: 8x should read
about 1.33 -- as far as the log-sigmoid hidden layer stays out of saturation
beyond the trained range (see ``alpha`` and ``amplitude_power``). Both training points lie on ``severity = clearance_ratio / 6``, so
that line is the mapping used both ways here (:func:`clearance_ratio_from_severity`,
:func:`severity_from_clearance_ratio`). It is a modelling choice, not a fit:
it says the network is expected to grow linearly with clearance through the
origin; a normal engine (ratio 1) sits at 1/6 on this scale.
"""
from __future__ import annotations

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.metrics import r2_score
from sklearn.neural_network import MLPRegressor
from sklearn.utils.validation import check_is_fitted, validate_data

from ._layers import hidden_tuple, one_blas_thread, minmax_apply, minmax_fit, mlp_forward
from .points import SPEED_TOL_RPM, bracket

#: Clearance ratio (clearance / normal clearance) per unit of severity.
SEVERITY_TO_CLEARANCE = 6.0
#: A severity model whose output cannot move by this much (seed scale) learned nothing.
INFORMATIVE_SPAN = 0.01


def clearance_ratio_from_severity(severity):
    """Clearance over normal clearance from the seed's severity (``6 * severity``).

    Parameters
    ----------
    severity : float or array-like
        0.5 = 3x, 1.0 = 6x.

    Returns
    -------
    float or ndarray
    """
    r = SEVERITY_TO_CLEARANCE * np.asarray(severity, dtype=float)
    return float(r) if r.ndim == 0 else r


def severity_from_clearance_ratio(clearance_ratio):
    """The seed's severity from clearance over normal (``ratio / 6``): 3x -> 0.5, 6x -> 1.0."""
    s = np.asarray(clearance_ratio, dtype=float) / SEVERITY_TO_CLEARANCE
    return float(s) if s.ndim == 0 else s


def envelope_rms(amplitudes):
    """RMS of the envelope's cycle harmonics: ``sqrt(sum_k A_k**2 / 2)``.

    By Parseval this is the RMS about its mean of the synchronously averaged
    squared envelope, band-limited to the harmonics given (one-sided
    amplitudes, :func:`pistonslap.signal.two_cycle_harmonics`). One number
    per recording that sums the impact energy over every harmonic: unlike a
    single harmonic's amplitude it does not swing when the impacts move by a
    few crank degrees, and it grows monotonically with the impacts.

    Parameters
    ----------
    amplitudes : array-like, shape (n_harmonics,) or (n, n_harmonics)
        Envelope harmonic amplitudes, (m/s^2)^2 for an accelerometer.

    Returns
    -------
    float or ndarray, shape (n,)
        In the unit of ``amplitudes``.
    """
    A = np.asarray(amplitudes, dtype=float)
    if A.ndim not in (1, 2) or A.shape[-1] == 0:
        raise ValueError(f"amplitudes: got shape {A.shape}; allowed: (n_harmonics,) or "
                         "(n, n_harmonics) with n_harmonics >= 1")
    r = np.sqrt(np.sum(A ** 2, axis=-1) / 2.0)
    return float(r) if r.ndim == 0 else r


def _per_row(name, value, n, *, positive=False):
    a = np.asarray(value, dtype=float)
    if a.ndim == 0:
        a = np.full(n, float(a))
    a = a.ravel()
    if a.size != n:
        raise ValueError(f"{name}: got {a.size} values; allowed: a scalar or one per row ({n})")
    if not np.all(np.isfinite(a)) or (positive and np.any(a <= 0)):
        raise ValueError(f"{name}: got {a.tolist()[:5]}...; allowed: finite values"
                         + (" > 0" if positive else ""))
    return a


class SeverityMLP(RegressorMixin, BaseEstimator):
    """One log-sigmoid/linear MLP per speed (optionally per speed and cylinder).

    Inputs of each row are divided by its load in N m (the seed found the
    amplitude growth roughly linear in load), after optionally raising them
    to ``amplitude_power``, then scaled to [-1, 1] with the
    minimum and maximum of that speed group's training rows. The output layer
    is linear (MATLAB ``purelin``; scikit-learn ``MLPRegressor`` with
    ``activation="logistic"``), so outputs extrapolate beyond the trained
    severities.

    At prediction, a row at a trained speed uses that speed's model; a row
    between two trained speeds gets the blend of their two outputs, linear in
    speed (see :meth:`speed_weights`: at 2500 rpm half the 2000 rpm and half
    the 3000 rpm model); beyond the trained speeds, the edge model's. Callers
    that care whether a speed was trained should compare
    :meth:`model_speed_rpm` (the nearest trained speed) with it.

    Parameters
    ----------
    hidden_layer_sizes : int or tuple of int, default=10
    alpha : float, default=0.1
        L2 weight penalty. It keeps the log-sigmoid hidden units out of
        saturation, which is what lets a network trained on two severities
        extrapolate (per-cylinder models, 10 hidden units, toy features of
        :mod:`.synthetic`: 8x read 0.80 of its true ratio with
        ``alpha=1e-4``, 0.96 with 0.1; with 1 and more every output shrinks
        towards the mean).
    max_iter : int, default=3000
    tol : float, default=1e-7
    random_state : int, default=0
    speeds_rpm : sequence of float or None, default=None
        Nominal speeds to group training rows by (each row goes to the
        nearest). None: the distinct training speeds rounded to 1 rpm.
    amplitude_power : float, default=1.0
        Inputs are ``X ** amplitude_power / load_Nm``; 1 is the seed. The
        squared envelope is quadratic in the vibration: where the impacts
        grow linearly with clearance and load, its harmonic amplitudes grow
        quadratically, and 0.5 makes the inputs linear in both again, which
        is what dividing by load assumes and what the log-sigmoid layer
        extrapolates best.
    by_cylinder : bool, default=False
        Train one model per (speed, cylinder); the cylinder (from the
        localisation stage) then picks the model. The seed used per speed
        only; with an accelerometer near cylinder 1 the amplitudes of a slap
        in a far cylinder are smaller, so per-cylinder models avoid reading
        distance as severity.

    Attributes
    ----------
    groups_ : list of tuple (speed_rpm, cylinder)
        One per trained model; cylinder is 0 when ``by_cylinder`` is False.
    trained_speeds_rpm_ : ndarray
    models_ : list of dict
        Per group: ``center``, ``half_range``, ``coefs``, ``intercepts``.
    n_features_in_ : int
    """

    def __init__(self, hidden_layer_sizes=10, alpha=0.1, max_iter=3000, tol=1e-7,
                 random_state=0, speeds_rpm=None, amplitude_power=1.0, by_cylinder=False):
        self.hidden_layer_sizes = hidden_layer_sizes
        self.alpha = alpha
        self.max_iter = max_iter
        self.tol = tol
        self.random_state = random_state
        self.speeds_rpm = speeds_rpm
        self.amplitude_power = amplitude_power
        self.by_cylinder = by_cylinder

    def _load_scaled(self, X, load):
        p = self.amplitude_power
        if not (np.isscalar(p) and np.isfinite(p) and p > 0):
            raise ValueError(f"amplitude_power: got {p!r}; allowed: a finite number > 0")
        if p == 1:
            return X / load[:, None]
        if np.any(X < 0):
            raise ValueError("X: amplitude_power != 1 needs amplitudes >= 0")
        return X ** p / load[:, None]

    def _nearest(self, speeds, speed_rpm):
        return speeds[np.argmin(np.abs(speed_rpm[:, None] - speeds[None, :]), axis=1)]

    def fit(self, X, y, *, speed_rpm, load_Nm, cylinder=None):
        """Fit one network per speed group.

        Parameters
        ----------
        X : array-like, shape (n_samples, n_features)
            Selected amplitude features of slap cases (not yet divided by load).
        y : array-like, shape (n_samples,)
            Severity targets (0.5 for 3x, 1.0 for 6x).
        speed_rpm, load_Nm : float or array-like, shape (n_samples,)
        cylinder : array-like of int, shape (n_samples,), optional
            Required when ``by_cylinder``.

        Returns
        -------
        self
        """
        X, y = validate_data(self, X, y, dtype=np.float64, y_numeric=True)
        n = X.shape[0]
        speed = _per_row("speed_rpm", speed_rpm, n, positive=True)
        load = _per_row("load_Nm", load_Nm, n, positive=True)
        if self.speeds_rpm is None:
            nominal = np.unique(np.round(speed))
        else:
            nominal = np.unique(np.asarray(self.speeds_rpm, dtype=float))
        row_speed = self._nearest(nominal, speed)
        if self.by_cylinder:
            if cylinder is None:
                raise ValueError("cylinder: required when by_cylinder=True")
            cyl = _per_row("cylinder", cylinder, n).astype(int)
        else:
            cyl = np.zeros(n, dtype=int)
        Xl = self._load_scaled(X, load)
        sizes = hidden_tuple(self.hidden_layer_sizes)
        self.groups_, self.models_ = [], []
        for s in nominal:
            for c in np.unique(cyl[row_speed == s]):
                rows = (row_speed == s) & (cyl == c)
                if np.unique(y[rows]).size < 2:
                    raise ValueError(f"severity group speed {s:g} rpm, cylinder {c}: needs at "
                                     "least two different severities to train on")
                center, half = minmax_fit(Xl[rows])
                net = MLPRegressor(hidden_layer_sizes=sizes, activation="logistic",
                                   solver="lbfgs", alpha=self.alpha, max_iter=self.max_iter,
                                   tol=self.tol, random_state=self.random_state)
                with one_blas_thread():
                    net.fit(minmax_apply(Xl[rows], center, half), y[rows])
                self.groups_.append((float(s), int(c)))
                self.models_.append({"center": center, "half_range": half,
                                     "coefs": [np.array(W) for W in net.coefs_],
                                     "intercepts": [np.array(b) for b in net.intercepts_]})
        self.trained_speeds_rpm_ = np.unique([g[0] for g in self.groups_])
        return self

    def model_speed_rpm(self, speed_rpm, cylinder=None):
        """The trained speed whose model weighs most in rating a recording at ``speed_rpm``.

        The nearest trained speed (the lower one at a tie; among the models
        trained for that cylinder with ``by_cylinder``; None: among all), i.e.
        the heavier of :meth:`speed_weights`.

        Parameters
        ----------
        speed_rpm : float or array-like, shape (n,)
        cylinder : int or array-like, shape (n,), optional

        Returns
        -------
        ndarray, shape (n,)
        """
        return np.array([max(row, key=lambda kw: kw[1])[0][0]
                         for row in self.speed_weights(speed_rpm, cylinder)], dtype=float)

    def speed_weights(self, speed_rpm, cylinder=None):
        """Which trained models rate each row and with what weight.

        Linear in speed between the two trained speeds around the row (among
        the models of its cylinder with ``by_cylinder``), the edge speed's
        model alone outside them, that speed's alone within 0.5 rpm of one.

        Parameters
        ----------
        speed_rpm : float or array-like, shape (n,)
        cylinder : int or array-like, shape (n,), optional

        Returns
        -------
        list of list of ((speed_rpm, cylinder), weight)
            Per row; the weights sum to 1.
        """
        check_is_fitted(self, "models_")
        s = np.atleast_1d(np.asarray(speed_rpm, dtype=float)).ravel()
        by_cyl = self.by_cylinder and cylinder is not None
        cyl = _per_row("cylinder", cylinder, s.size).astype(int) if by_cyl else np.zeros(s.size, dtype=int)
        speeds_of = {}
        for c in np.unique(cyl).tolist():
            sp = np.unique([g[0] for g in self.groups_ if not by_cyl or g[1] == c])
            if sp.size == 0:
                raise ValueError(f"cylinder: got {c}; allowed: one of the trained cylinders "
                                 f"{sorted({g[1] for g in self.groups_})}")
            speeds_of[c] = sp
        return [[((float(speeds_of[c][j]), c), w) for j, w in bracket(speeds_of[c], si, SPEED_TOL_RPM)]
                for si, c in zip(s.tolist(), cyl.tolist())]

    def output_span(self):
        """Bound on how far each model's output can move over its scaled inputs, per group.

        The largest change of the output over the input range [-1, 1] (a
        log-sigmoid's slope is at most 1/4 per hidden layer). A model whose
        span is ~0 learned nothing: the L2 penalty won because its input does
        not separate the trained severities, and it outputs the mean target
        whatever it reads.

        Returns
        -------
        dict mapping (speed_rpm, cylinder) to float
            Seed-scale units.
        """
        check_is_fitted(self, "models_")
        out = {}
        for key, m in zip(self.groups_, self.models_):
            coefs = [np.abs(np.asarray(w, dtype=float)) for w in m["coefs"]]
            v = np.ones(coefs[0].shape[0])
            for w in coefs[:-1]:
                v = 0.25 * (w.T @ v)
            out[key] = 2.0 * float(np.sum(coefs[-1].T @ v))
        return out

    def informative(self, speed_rpm, cylinder=None, min_span: float = INFORMATIVE_SPAN):
        """Whether the model that rates each row can tell severities apart, shape (n,) bool.

        False where that model's :meth:`output_span` is below ``min_span``
        (seed scale; default 0.01, i.e. 0.06 of a clearance ratio); between
        trained speeds, where either model blended in is.
        """
        span = self.output_span()
        return np.array([all(span.get(key, np.inf) >= min_span for key, _ in row)
                         for row in self.speed_weights(speed_rpm, cylinder)], dtype=bool)

    def predict(self, X, *, speed_rpm, load_Nm, cylinder=None):
        """Severity on the seed's scale.

        Parameters
        ----------
        X : array-like, shape (n_samples, n_features)
        speed_rpm, load_Nm : float or array-like, shape (n_samples,)
        cylinder : array-like of int, shape (n_samples,), optional
            Required when ``by_cylinder``; must be a trained cylinder (its
            models are blended by speed, see :meth:`speed_weights`).

        Returns
        -------
        ndarray, shape (n_samples,)
        """
        check_is_fitted(self, "models_")
        X = validate_data(self, X, dtype=np.float64, reset=False)
        n = X.shape[0]
        speed = _per_row("speed_rpm", speed_rpm, n, positive=True)
        load = _per_row("load_Nm", load_Nm, n, positive=True)
        if self.by_cylinder:
            if cylinder is None:
                raise ValueError("cylinder: required when by_cylinder=True")
            cyl = _per_row("cylinder", cylinder, n).astype(int)
        else:
            cyl = np.zeros(n, dtype=int)
        Xl = self._load_scaled(X, load)
        out = np.zeros(n)
        index = {g: i for i, g in enumerate(self.groups_)}
        uses = {}  # model -> (rows, weights)
        for r, row in enumerate(self.speed_weights(speed, cyl if self.by_cylinder else None) if n else []):
            for key, w in row:
                rows, ws = uses.setdefault(key, ([], []))
                rows.append(r)
                ws.append(w)
        for key in sorted(uses):
            m = self.models_[index[key]]
            rows, w = np.array(uses[key][0]), np.array(uses[key][1])
            Z = minmax_apply(Xl[rows], m["center"], m["half_range"])
            out[rows] += w * mlp_forward(Z, m["coefs"], m["intercepts"], output="identity")[:, 0]
        return out

    def score(self, X, y, *, speed_rpm, load_Nm, cylinder=None, sample_weight=None):
        """R^2 of :meth:`predict` (for Eq. (6) use :func:`pistonslap.classifiers.fitness`)."""
        return r2_score(y, self.predict(X, speed_rpm=speed_rpm, load_Nm=load_Nm,
                                        cylinder=cylinder), sample_weight=sample_weight)

    def _export_state(self):
        check_is_fitted(self, "models_")
        meta = {"n_features_in": int(self.n_features_in_),
                "groups": [[s, c] for s, c in self.groups_],
                "n_layers": [len(m["coefs"]) for m in self.models_]}
        arrays = {}
        for g, m in enumerate(self.models_):
            arrays[f"g{g}.center"] = m["center"]
            arrays[f"g{g}.half_range"] = m["half_range"]
            for i, (W, b) in enumerate(zip(m["coefs"], m["intercepts"])):
                arrays[f"g{g}.coef{i}"] = W
                arrays[f"g{g}.intercept{i}"] = b
        return meta, arrays

    def _import_state(self, meta, arrays):
        self.n_features_in_ = int(meta["n_features_in"])
        self.groups_ = [(float(s), int(c)) for s, c in meta["groups"]]
        self.models_ = []
        for g, nl in enumerate(meta["n_layers"]):
            self.models_.append({
                "center": np.asarray(arrays[f"g{g}.center"], dtype=float),
                "half_range": np.asarray(arrays[f"g{g}.half_range"], dtype=float),
                "coefs": [np.asarray(arrays[f"g{g}.coef{i}"], dtype=float) for i in range(nl)],
                "intercepts": [np.asarray(arrays[f"g{g}.intercept{i}"], dtype=float)
                               for i in range(nl)]})
        self.trained_speeds_rpm_ = np.unique([g[0] for g in self.groups_])
        return self
