"""The three-stage diagnosis: detect (MLP1), locate (PNN), rate (MLP2s).

A :class:`DiagnosisPipeline` holds the three fitted stages, which harmonics
feed each stage, the detection threshold and the signal-chain settings the
features were made with (so a saved model diagnoses recordings with the
same band and resolution it was trained on).

Saved models are a folder with two files:

``model.json``
    format name and version, harmonics, threshold, signal settings, each
    stage's class, parameters and array shapes, and the SHA-256 of
``weights.npz``
    every fitted array (plain numpy, no pickle).

Both are written to temporary files and renamed into place, weights first;
the checksum ties the pair together, so a folder caught half-written or
mixed from two saves is refused on loading rather than silently used.

Typical use (training rows from simulation only)::

    base = FeatureSet.from_features(features, speed_rpm, load_Nm, ratio, cylinder)
    design = build_seed_design(base)            # 288 slap + 112 normal rows
    settings = {"band_hz": [400.0, 3200.0], "n_harmonics": 40}
    pipe = DiagnosisPipeline(signal_settings=settings).fit(**design.fit_kwargs())
    pipe.save("model")                          # then: pistonslap diagnose --model model x.h5
"""
from __future__ import annotations

import hashlib
import io
import json
from pathlib import Path

import numpy as np
from sklearn.base import BaseEstimator, clone
from sklearn.utils.validation import check_is_fitted

from ..atomic import atomic_write_bytes as _atomic_write
from ..config import PistonslapError
from .detection import DetectionMLP
from .ensemble import DetectionEnsemble
from .normal_engine import excess_log_amplitudes, excess_phases, normal_amplitudes, normal_baseline
from .pnn import PNN
from .points import at_points
from .reference import check_reference_gains, reference_gain, reference_harmonic_gains
from .severity import SeverityMLP, clearance_ratio_from_severity, envelope_rms

#: Amplitude harmonics the seed's GA chose, in the seed's rank order.
SEED_AMPLITUDE_HARMONICS = (14, 21, 23, 19, 1, 13, 25, 27, 6, 16)
#: Phase harmonics the seed chose for the PNN (2nd, plus the odd 3rd, 5th, 7th).
SEED_PHASE_HARMONICS = (2, 3, 5, 7)

MODEL_FORMAT = "pistonslap.diagnosis"
MODEL_VERSION = 1
_STAGE_CLASSES = {"DetectionMLP": DetectionMLP, "DetectionEnsemble": DetectionEnsemble, "PNN": PNN,
                  "SeverityMLP": SeverityMLP}
_STAGES = ("detector", "locator", "rater")
#: What the severity MLPs read: the selected harmonic amplitudes (the seed) or
#: one robust level, the envelope's harmonic RMS (:func:`envelope_rms`).
SEVERITY_INPUTS = ("harmonics", "envelope_rms")
#: What the PNN reads the phases of: the harmonics as they are (the seed), or
#: their excess over the normal engine's (:class:`DiagnosisPipeline` ``phase_reference``).
PHASE_REFERENCES = ("none", "normal")


class ModelError(PistonslapError):
    """A saved model folder is missing, incomplete, corrupt or of another format."""


def _harmonic_index(name, harmonics, n_harmonics):
    h = np.asarray(harmonics)
    if h.ndim != 1 or h.size == 0 or not np.issubdtype(h.dtype, np.integer):
        raise ValueError(f"{name}: got {harmonics!r}; allowed: a non-empty list of harmonic "
                         "numbers (ints, 1-based)")
    if h.min() < 1 or h.max() > n_harmonics:
        raise ValueError(f"{name}: got {h.tolist()}; allowed: harmonic numbers 1..{n_harmonics}")
    if np.unique(h).size != h.size:
        raise ValueError(f"{name}: got {h.tolist()}; allowed: no repeated harmonic")
    return h - 1


def _jsonable(v):
    if isinstance(v, (tuple, list)):
        return [_jsonable(x) for x in v]
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return v


class DiagnosisPipeline(BaseEstimator):
    """Detect, then locate, then rate piston slap from envelope harmonics.

    Parameters
    ----------
    detector : DetectionMLP or DetectionEnsemble, optional
        Template of stage 1 (default ``DetectionMLP()``); cloned by ``fit``.
        A :class:`DetectionEnsemble`'s ``feature_sets`` index the columns of
        ``amplitude_harmonics``.
    locator : PNN, optional
        Template of stage 2 (default ``PNN()``).
    rater : SeverityMLP, optional
        Template of stage 3 (default ``SeverityMLP(by_cylinder=True)``: one
        model per speed and cylinder, the located cylinder picking it).
    amplitude_harmonics : sequence of int, default=SEED_AMPLITUDE_HARMONICS
        1-based harmonic numbers whose amplitudes feed the detector.
    severity_harmonics : sequence of int or None, default=None
        Amplitude harmonics for the severity MLPs; None = ``amplitude_harmonics``
        (as the seed).
    phase_harmonics : sequence of int, default=SEED_PHASE_HARMONICS
        Harmonics whose phases (degrees) feed the PNN.
    severity_inputs : {"harmonics", "envelope_rms"}, default="harmonics"
        Inputs of the severity MLPs. ``"harmonics"`` (the seed): the
        amplitudes of ``severity_harmonics``. ``"envelope_rms"``: one input,
        the RMS of all envelope harmonics (:func:`envelope_rms`), which sums
        the impact energy over the whole spectrum instead of reading a few
        harmonics whose amplitudes swing with small shifts of impact timing;
        it grows monotonically with clearance, so the linear output
        extrapolates to untrained clearances more steadily.
        ``severity_harmonics`` must be None with ``"envelope_rms"``.
    amplitude_reference : {"none", "normal"}, default="none"
        What the detector reads. ``"none"`` (the seed): the amplitudes of
        ``amplitude_harmonics`` (times ``reference_gain``). ``"normal"``:
        their log10 ratio to the normal engine's mean amplitudes at the
        row's operating point, interpolated between the trained ones
        (:func:`excess_log_amplitudes`; the
        training's normal rows, ``baseline_rows`` of :meth:`fit`), so "louder
        than normal here" reads the same at every speed and load. On the
        paper study it halved the detector's simulation-only cross-validated
        Eq. (6) (0.23 -> 0.10).
    phase_reference : {"none", "normal"}, default="none"
        What the PNN reads the phases of. ``"none"`` (the seed): the
        recording's harmonics. ``"normal"``: their excess over the normal
        engine, ``reference_gain * A exp(i phi) - B``, where ``B`` is the mean
        complex harmonics of the training's normal rows (``baseline_rows`` of
        :meth:`fit`) at the row's operating point (interpolated). The normal
        engine's own events (combustion, normal-clearance slap, strongest in
        the cylinder nearest the sensor) otherwise set the phases of a weak
        slap in a far cylinder; the excess is what the slap adds.
    severity_floor : float or None, default=None
        Rated severities below it are raised to it. The main job uses 1/6,
        the normal clearance (ratio 1): a rating of a detected slap that says
        "less clearance than a normal engine" has no physical meaning, and
        the linear output can go there (even negative) when a recording is
        quieter than the lowest trained severity. None = the raw MLP2 output.
    reference_gain : float, default=1.0
        Level referencing: the detector sees ``reference_gain * amplitudes``,
        and with ``phase_reference="normal"`` the PNN the phases of the
        referenced harmonics minus the normal baseline. Set it to the simulated
        normal engine's level over the recorded normal engine's level at the
        same operating points (:func:`pistonslap.classifiers.reference_gain`,
        from normal *calibration* recordings, never from the recordings
        diagnosed), so "louder than normal" is judged against the engine's own
        normal level. Severity (stage 3) is rated on the model's own scale,
        unreferenced: a gain measured at normal clearance says how the normal
        engine differs from the model, not how its slap does. Training rows
        (simulation) are on the model's scale: ``fit`` uses gain 1.
    reference_gains : dict or None, default=None
        Level *and shape* referencing, per harmonic and operating point:
        ``{"points": [[speed_rpm, load_Nm], ...], "gains": [[g_1, ..., g_n], ...]}``
        (:func:`pistonslap.classifiers.reference_harmonic_gains`, from normal
        calibration recordings at those points). Each row is multiplied
        harmonic by harmonic by the gains at its operating point (interpolated
        geometrically between the points, the edge outside them,
        :func:`.points.at_points`) wherever ``reference_gain`` would multiply it; when set, it
        replaces ``reference_gain``. MLP2 stays unreferenced, as above.
    threshold : float, default=0.5
        Slap when the detector output ``p_slap >= threshold``.
    signal_settings : dict or None
        Keyword arguments of :func:`pistonslap.signal.envelope_features` the
        training features were made with (e.g. ``{"band_hz": [400, 3200],
        "n_harmonics": 40}``); stored with the model and used by
        ``pistonslap diagnose``. Must be JSON-serialisable.

    Attributes
    ----------
    detector_, locator_, rater_ : fitted stages
    n_harmonics_ : int
        Number of harmonic columns the inputs must have.
    crank_maps_ : CrankMapReference, optional
        Crank-window maps of the training recordings (:mod:`.crank_maps`), set by
        the main job after ``fit`` (``fit`` sees features, not recordings) and
        saved with the model: ``pistonslap diagnose`` tells the firing TDC of
        a recording without pressure or cam by them, and the main job's report
        gives their second opinion on detection and cylinder.
    """

    def __init__(self, detector=None, locator=None, rater=None,
                 amplitude_harmonics=SEED_AMPLITUDE_HARMONICS, severity_harmonics=None,
                 phase_harmonics=SEED_PHASE_HARMONICS, severity_inputs="harmonics",
                 phase_reference="none", severity_floor=None, reference_gain=1.0,
                 reference_gains=None,
                 threshold=0.5, signal_settings=None, amplitude_reference="none"):
        self.detector = detector
        self.locator = locator
        self.rater = rater
        self.amplitude_harmonics = amplitude_harmonics
        self.severity_harmonics = severity_harmonics
        self.phase_harmonics = phase_harmonics
        self.severity_inputs = severity_inputs
        self.phase_reference = phase_reference
        self.amplitude_reference = amplitude_reference
        self.severity_floor = severity_floor
        self.reference_gain = reference_gain
        self.reference_gains = reference_gains
        self.threshold = threshold
        self.signal_settings = signal_settings

    # ------------------------------------------------------------- helpers
    def _indices(self, n_harmonics):
        amp = _harmonic_index("amplitude_harmonics", self.amplitude_harmonics, n_harmonics)
        sev = amp if self.severity_harmonics is None else _harmonic_index(
            "severity_harmonics", self.severity_harmonics, n_harmonics)
        ph = _harmonic_index("phase_harmonics", self.phase_harmonics, n_harmonics)
        return amp, sev, ph

    def _rater_inputs(self, A, sev):
        """Severity-MLP inputs from full amplitude rows ``A`` (n, n_harmonics)."""
        if self.severity_inputs == "envelope_rms":
            return envelope_rms(A)[:, None]
        return A[:, sev]

    def _fit_baseline(self, A, P, speed, load, rows):
        if not rows.any():
            raise ValueError("baseline_rows: phase_reference='normal' needs normal rows to "
                             "make the baseline from")
        self.baseline_points_, self.baseline_ = normal_baseline(A[rows], P[rows], speed[rows],
                                                                load[rows])
        _, self.baseline_amplitude_ = normal_amplitudes(A[rows], speed[rows], load[rows])

    def _gain(self, A, speed, load):
        """The referencing gain of rows ``A``: a float, or (n, n_harmonics) from ``reference_gains``."""
        if self.reference_gains is None:
            return float(self.reference_gain)
        P, G = check_reference_gains(self.reference_gains, A.shape[1])
        if speed is None or load is None:
            raise ValueError("reference_gains: needs speed_rpm and load_Nm of the rows")
        n = A.shape[0]
        s = np.broadcast_to(np.asarray(speed, dtype=float), (n,))
        q = np.broadcast_to(np.asarray(load, dtype=float), (n,))
        return at_points(G, P, s, q, geometric=True)

    def _detector_inputs(self, A, speed, load, gain):
        """MLP1 inputs of full amplitude rows ``A`` (n, n_harmonics)."""
        amp, _, _ = self._indices(A.shape[1])
        if self.amplitude_reference != "normal":
            return (np.asarray(gain, dtype=float) * A)[:, amp]
        if speed is None or load is None:
            raise ValueError("detect: amplitude_reference='normal' needs speed_rpm and load_Nm")
        X = excess_log_amplitudes(A, speed, load, self.baseline_points_, self.baseline_amplitude_, gain)
        return X[:, amp]

    def _locator_phases(self, A, P, speed, load, gain):
        """PNN input phases (deg) of rows ``A``/``P``: referenced to the normal baseline or not."""
        if self.phase_reference != "normal":
            return P
        return excess_phases(A, P, speed, load, self.baseline_points_, self.baseline_, gain)

    def _check_options(self):
        if self.severity_inputs not in SEVERITY_INPUTS:
            raise ValueError(f"severity_inputs: got {self.severity_inputs!r}; allowed: "
                             f"{', '.join(SEVERITY_INPUTS)}")
        if self.severity_inputs == "envelope_rms" and self.severity_harmonics is not None:
            raise ValueError("severity_harmonics: allowed: None with severity_inputs='envelope_rms' "
                             "(that input uses every harmonic)")
        if self.phase_reference not in PHASE_REFERENCES:
            raise ValueError(f"phase_reference: got {self.phase_reference!r}; allowed: "
                             f"{', '.join(PHASE_REFERENCES)}")
        if self.amplitude_reference not in PHASE_REFERENCES:
            raise ValueError(f"amplitude_reference: got {self.amplitude_reference!r}; allowed: "
                             f"{', '.join(PHASE_REFERENCES)}")
        f = self.severity_floor
        if f is not None and not (isinstance(f, (int, float, np.floating)) and np.isfinite(f)):
            raise ValueError(f"severity_floor: got {f!r}; allowed: None or a finite number")
        g = self.reference_gain
        if not (isinstance(g, (int, float, np.floating)) and np.isfinite(g) and g > 0):
            raise ValueError(f"reference_gain: got {g!r}; allowed: a finite number > 0")
        if self.reference_gains is not None:
            check_reference_gains(self.reference_gains)

    def _inputs(self, amplitudes, phases_deg, speed_rpm, load_Nm, *, fitted=True):
        A = np.atleast_2d(np.asarray(amplitudes, dtype=float))
        P = np.atleast_2d(np.asarray(phases_deg, dtype=float))
        if A.ndim != 2 or P.shape != A.shape:
            raise ValueError(f"amplitudes/phases_deg: got shapes {A.shape} and {P.shape}; "
                             "allowed: two equal (n, n_harmonics) arrays")
        if fitted and A.shape[1] != self.n_harmonics_:
            raise ValueError(f"amplitudes: got {A.shape[1]} harmonics; allowed: "
                             f"{self.n_harmonics_} (as trained)")
        if not (np.all(np.isfinite(A)) and np.all(np.isfinite(P))):
            raise ValueError("amplitudes/phases_deg: allowed: finite values only")
        n = A.shape[0]
        speed = np.broadcast_to(np.asarray(speed_rpm, dtype=float).ravel()
                                if np.ndim(speed_rpm) else float(speed_rpm), (n,))
        load = np.broadcast_to(np.asarray(load_Nm, dtype=float).ravel()
                               if np.ndim(load_Nm) else float(load_Nm), (n,))
        return A, P, np.array(speed), np.array(load)

    # ----------------------------------------------------------------- fit
    def fit(self, amplitudes, phases_deg, y_slap, y_cylinder, y_severity, speed_rpm, load_Nm,
            baseline_rows=None, baseline_data=None, detector_rows=None):
        """Train the three stages.

        Stage 1 trains on every row; stages 2 and 3 on the slap rows only
        (``y_cylinder`` and ``y_severity`` of normal rows are ignored).

        Parameters
        ----------
        amplitudes, phases_deg : array-like, shape (n, n_harmonics)
            Envelope harmonic amplitudes and phases (degrees), harmonic k in
            column k-1 (``EnvelopeFeatures.amplitude`` / ``.phase_deg`` rows).
        y_slap : array-like of int, shape (n,)
            1 = slap, 0 = normal.
        y_cylinder : array-like of int, shape (n,)
            Slapping cylinder 1..4 of slap rows.
        y_severity : array-like of float, shape (n,)
            Severity of slap rows (0.5 for 3x, 1.0 for 6x).
        speed_rpm, load_Nm : float or array-like, shape (n,)
        baseline_rows : array-like of bool, shape (n,), optional
            Rows whose mean harmonics per operating point make the normal
            baseline of ``phase_reference="normal"`` (e.g. the healthy rows,
            without misfire); default every normal row (``y_slap == 0``).
        baseline_data : tuple, optional
            ``(amplitudes, phases_deg, speed_rpm, load_Nm)`` of other rows to
            make the baseline from instead (e.g. the clean simulations of the
            healthy engine, when the training rows are perturbed copies);
            overrides ``baseline_rows``.
        detector_rows : tuple, optional
            ``(amplitudes, y_slap, speed_rpm, load_Nm, member)`` of the rows
            stage 1 trains on instead of the rows above (stages 2 and 3 keep
            them): e.g. several variation draws of the same simulations, draw
            ``member[j]`` (int, shape (m,)) for the :class:`DetectionEnsemble`
            member that trains on row ``j``. Needs a DetectionEnsemble.

        Returns
        -------
        self
        """
        A, P, speed, load = self._inputs(amplitudes, phases_deg, speed_rpm, load_Nm, fitted=False)
        self._check_options()
        amp, sev, ph = self._indices(A.shape[1])
        y_slap = np.asarray(y_slap).astype(int).ravel()
        y_cyl = np.asarray(y_cylinder).ravel()
        y_sev = np.asarray(y_severity, dtype=float).ravel()
        for name, v in (("y_slap", y_slap), ("y_cylinder", y_cyl), ("y_severity", y_sev)):
            if v.size != A.shape[0]:
                raise ValueError(f"{name}: got {v.size} values; allowed: one per row "
                                 f"({A.shape[0]})")
        if not np.isin(y_slap, (0, 1)).all():
            raise ValueError("y_slap: allowed: 0 (normal) and 1 (slap) only")
        if not (0 < float(self.threshold) < 1):
            raise ValueError(f"threshold: got {self.threshold!r}; allowed: > 0 and < 1")
        if self.signal_settings is not None:
            json.dumps(_jsonable(self.signal_settings))  # fail now, not at save
        s = y_slap == 1
        self.detector_ = clone(self.detector) if self.detector is not None else DetectionMLP()
        self.locator_ = clone(self.locator) if self.locator is not None else PNN()
        self.rater_ = clone(self.rater) if self.rater is not None else SeverityMLP(by_cylinder=True)
        for stage, classes in zip(_STAGES, ((DetectionMLP, DetectionEnsemble), (PNN,), (SeverityMLP,))):
            if type(getattr(self, stage + "_")) not in classes:
                raise TypeError(f"{stage}: must be a {' or a '.join(c.__name__ for c in classes)} "
                                "(saving stores its arrays)")
        # the normal engine's mean harmonics: the reference of MLP1 (amplitude_reference) and
        # the PNN (phase_reference), and the level reference_gain_from compares recordings with
        b = (y_slap == 0) if baseline_rows is None else np.asarray(baseline_rows, dtype=bool).ravel()
        if b.size != A.shape[0]:
            raise ValueError(f"baseline_rows: got {b.size} values; allowed: one per row "
                             f"({A.shape[0]})")
        for attr in ("baseline_points_", "baseline_", "baseline_amplitude_"):
            self.__dict__.pop(attr, None)
        if baseline_data is not None:
            bA, bP, bs, bq = self._inputs(*baseline_data, fitted=False)
            if bA.shape[1] != A.shape[1]:
                raise ValueError(f"baseline_data: {bA.shape[1]} harmonics; allowed: {A.shape[1]}")
            self._fit_baseline(bA, bP, bs, bq, np.ones(bA.shape[0], dtype=bool))
        elif b.any() or "normal" in (self.phase_reference, self.amplitude_reference):
            self._fit_baseline(A, P, speed, load, b)
        # training rows are simulation, on the model's scale: no reference gain in fit
        if detector_rows is None:
            self.detector_.fit(self._detector_inputs(A, speed, load, 1.0), y_slap)
        else:
            self._fit_detector_rows(detector_rows, A.shape[1])
        Ploc = self._locator_phases(A[s], P[s], speed[s], load[s], 1.0)
        self.locator_.fit(Ploc[:, ph], y_cyl[s].astype(int))
        self.rater_.fit(self._rater_inputs(A[s], sev), y_sev[s], speed_rpm=speed[s], load_Nm=load[s],
                        cylinder=y_cyl[s].astype(int))
        self.n_harmonics_ = int(A.shape[1])
        self.__dict__.pop("level_range_", None)
        if hasattr(self, "baseline_amplitude_"):
            lv = self.level_excess(A, speed, load, gain=1.0)
            self.level_range_ = (float(lv.min()), float(lv.max()))
        return self

    def level_excess(self, amplitudes, speed_rpm, load_Nm, gain=None):
        """Overall level of rows against the normal engine: median over harmonics of log10 excess.

        0 = as loud as the model's normal engine at that operating point;
        -1 = ten times quieter in most harmonics. Compared with ``level_range_``
        (the training rows' span) it tells a recording the model has never seen
        the like of: a channel in g labelled m/s^2 reads about -2 (the squared
        envelope scales with the square of the unit, 9.81**2).

        Parameters
        ----------
        amplitudes : array-like, shape (n, n_harmonics)
        speed_rpm, load_Nm : float or array-like, shape (n,)
        gain : float or ndarray, optional
            Level reference; default the model's (``reference_gain(s)``).

        Returns
        -------
        ndarray, shape (n,)
        """
        if not hasattr(self, "baseline_amplitude_"):
            raise ValueError("level_excess: the model has no normal baseline amplitudes")
        A = np.atleast_2d(np.asarray(amplitudes, dtype=float))
        n = A.shape[0]
        s = np.broadcast_to(np.asarray(speed_rpm, dtype=float), (n,))
        q = np.broadcast_to(np.asarray(load_Nm, dtype=float), (n,))
        g = self._gain(A, s, q) if gain is None else gain
        return np.median(excess_log_amplitudes(A, s, q, self.baseline_points_,
                                               self.baseline_amplitude_, g), axis=1)

    def _fit_detector_rows(self, detector_rows, n_harmonics):
        if not isinstance(self.detector_, DetectionEnsemble):
            raise ValueError("detector_rows: allowed only with a DetectionEnsemble detector "
                             f"(got a {type(self.detector_).__name__})")
        if len(detector_rows) != 5:
            raise ValueError(f"detector_rows: got {len(detector_rows)} items; allowed: (amplitudes, "
                             "y_slap, speed_rpm, load_Nm, member)")
        dA, dy, ds, dq, dm = detector_rows
        dA, _, ds, dq = self._inputs(dA, dA, ds, dq, fitted=False)  # stage 1 reads no phases
        if dA.shape[1] != n_harmonics:
            raise ValueError(f"detector_rows: {dA.shape[1]} harmonics; allowed: {n_harmonics}")
        dy = np.asarray(dy).astype(int).ravel()
        if dy.size != dA.shape[0] or not np.isin(dy, (0, 1)).all():
            raise ValueError("detector_rows: y_slap must be 0 or 1, one per row")
        self.detector_.fit(self._detector_inputs(dA, ds, dq, 1.0), dy, member=dm)

    def reference_gain_from(self, amplitudes, speed_rpm, load_Nm):
        """The ``reference_gain`` for an engine, from normal recordings of it.

        Compares the envelope RMS of the given normal-clearance recordings with
        that of the model's normal baseline (the training's normal rows) at
        their operating points (:func:`pistonslap.classifiers.reference_gain`;
        at a point the model was not trained at, its baseline interpolated there).
        Does not set it: ``pipe.set_params(reference_gain=gain)``.

        Parameters
        ----------
        amplitudes : array-like, shape (n, n_harmonics)
            Envelope harmonic amplitudes of normal recordings of the engine.
        speed_rpm, load_Nm : float or array-like, shape (n,)

        Returns
        -------
        gain : float
            1.0 when no recording has a level to compare.
        per_point : list of dict
        """
        A, pts = self._normal_recordings("reference_gain_from", "baseline_", amplitudes, speed_rpm,
                                         load_Nm)
        return reference_gain(*self._baseline_at(np.abs(self.baseline_), pts), A, pts)

    def _baseline_at(self, baseline, points):
        """The baseline rows and points, plus a row interpolated at each other point of ``points``.

        A calibration recording at an operating point the model was not trained
        at gets the model's normal engine there (:func:`.points.at_points`).
        The gains made from it then hold the recordings at that point to the
        calibration itself: ``gain * A / baseline = A / calibration``, whatever
        the interpolation's error.
        """
        bp = np.asarray(self.baseline_points_, dtype=float)
        # matched as reference_gain matches them: to whole rpm and N m
        have = {(round(float(s)), round(float(q))) for s, q in bp}
        extra = sorted({(round(float(s)), round(float(q))) for s, q in points} - have)
        if not extra:
            return baseline, bp
        e = np.asarray(extra, dtype=float)
        rows = at_points(baseline, bp, e[:, 0], e[:, 1], geometric=True)
        return np.vstack([baseline, rows]), np.vstack([bp, e])

    def _normal_recordings(self, caller, needs, amplitudes, speed_rpm, load_Nm):
        """Checked rows of normal recordings and their (speed_rpm, load_Nm) points."""
        check_is_fitted(self, "detector_")
        if not hasattr(self, needs):
            raise ValueError(f"{caller}: this model has no normal baseline (it was "
                             "trained without normal rows)")
        A, _, speed, load = self._inputs(amplitudes, np.zeros_like(np.atleast_2d(amplitudes)),
                                         speed_rpm, load_Nm)
        return A, list(zip(speed.tolist(), load.tolist()))

    def reference_gains_from(self, amplitudes, speed_rpm, load_Nm):
        """The ``reference_gains`` table for an engine, from normal recordings of it.

        Per harmonic and operating point of the recordings, the model's normal
        amplitude (the training's healthy baseline; interpolated at a point it
        was not trained at) over the recordings' mean
        (:func:`pistonslap.classifiers.reference_harmonic_gains`). Does not set
        it: ``pipe.set_params(reference_gains=table)``.

        Parameters
        ----------
        amplitudes : array-like, shape (n, n_harmonics)
            Envelope harmonic amplitudes of normal recordings of the engine.
        speed_rpm, load_Nm : float or array-like, shape (n,)

        Returns
        -------
        table : dict or None
            None when no recording has a level to compare.
        per_point : list of dict
        """
        A, pts = self._normal_recordings("reference_gains_from", "baseline_amplitude_", amplitudes,
                                         speed_rpm, load_Nm)
        return reference_harmonic_gains(*self._baseline_at(self.baseline_amplitude_, pts), A, pts)

    # ------------------------------------------------------------- stages
    def detect(self, amplitudes, speed_rpm=None, load_Nm=None):
        """Stage 1 output ``p_slap`` per row, shape (n,) (inputs times ``reference_gain``).

        ``speed_rpm``/``load_Nm`` (float or shape (n,)) are needed with
        ``amplitude_reference="normal"``.
        """
        check_is_fitted(self, "detector_")
        A = np.atleast_2d(np.asarray(amplitudes, dtype=float))
        if speed_rpm is not None:
            speed_rpm = np.broadcast_to(np.asarray(speed_rpm, dtype=float), (A.shape[0],))
            load_Nm = np.broadcast_to(np.asarray(load_Nm, dtype=float), (A.shape[0],))
        X = self._detector_inputs(A, speed_rpm, load_Nm, self._gain(A, speed_rpm, load_Nm))
        return self.detector_.predict_proba(X)[:, 1]

    def locate(self, phases_deg, amplitudes=None, speed_rpm=None, load_Nm=None):
        """Stage 2 cylinder per row (whether or not it was detected), shape (n,).

        ``amplitudes``, ``speed_rpm`` and ``load_Nm`` are needed with
        ``phase_reference="normal"`` (to subtract the normal baseline).
        """
        check_is_fitted(self, "locator_")
        P = np.atleast_2d(np.asarray(phases_deg, dtype=float))
        _, _, ph = self._indices(self.n_harmonics_)
        if self.phase_reference == "normal":
            if amplitudes is None or speed_rpm is None or load_Nm is None:
                raise ValueError("locate: phase_reference='normal' needs amplitudes, speed_rpm "
                                 "and load_Nm too")
            A, P, speed, load = self._inputs(amplitudes, P, speed_rpm, load_Nm)
            P = self._locator_phases(A, P, speed, load, self._gain(A, speed, load))
        return self.locator_.predict(P[:, ph]).astype(int)

    def rate(self, amplitudes, speed_rpm, load_Nm, cylinder=None):
        """Stage 3 severity per row (seed scale), shape (n,).

        ``cylinder`` picks the model when the rater is per cylinder; None
        uses the located cylinder (needs phases: use :meth:`stages`). NaN
        where ``load_Nm <= 0``: MLP2 reads amplitudes per N m of load, so it
        rates loaded running only (idle or motoring rows are not rated).
        """
        check_is_fitted(self, "rater_")
        A = np.atleast_2d(np.asarray(amplitudes, dtype=float))
        n = A.shape[0]
        speed = np.broadcast_to(np.asarray(speed_rpm, dtype=float).ravel()
                                if np.ndim(speed_rpm) else float(speed_rpm), (n,))
        load = np.broadcast_to(np.asarray(load_Nm, dtype=float).ravel()
                               if np.ndim(load_Nm) else float(load_Nm), (n,))
        cyl = None if cylinder is None else np.broadcast_to(np.asarray(cylinder).ravel()
                                                            if np.ndim(cylinder) else cylinder, (n,))
        _, sev, _ = self._indices(self.n_harmonics_)
        out = np.full(n, np.nan)
        r = load > 0
        if r.any():
            out[r] = self.rater_.predict(self._rater_inputs(A[r], sev), speed_rpm=speed[r],
                                         load_Nm=load[r], cylinder=None if cyl is None else cyl[r])
        return out if self.severity_floor is None else np.maximum(out, float(self.severity_floor))

    def stages(self, amplitudes, phases_deg, speed_rpm, load_Nm):
        """All three stage outputs for every row, ignoring the detection gate.

        For reports (e.g. locating every slap case even if stage 1 missed it).

        Returns
        -------
        dict of ndarray, each shape (n,)
            ``p_slap``, ``slap`` (bool), ``cylinder`` (int), ``severity`` (NaN where
            ``load_Nm <= 0``), ``clearance_ratio``, ``severity_model_rpm`` (the nearest trained speed; between
            two trained speeds both models are blended, see :meth:`SeverityMLP.speed_weights`).
        """
        check_is_fitted(self, "detector_")
        A, P, speed, load = self._inputs(amplitudes, phases_deg, speed_rpm, load_Nm)
        p = self.detect(A, speed, load)
        cyl = self.locate(P, A, speed, load)
        sev = self.rate(A, speed, load, cyl)
        return {"p_slap": p, "slap": p >= self.threshold, "cylinder": cyl, "severity": sev,
                "clearance_ratio": clearance_ratio_from_severity(sev),
                "severity_model_rpm": self.rater_.model_speed_rpm(speed, cyl)}

    def diagnose(self, amplitudes, phases_deg, speed_rpm, load_Nm):
        """Diagnose each row: cylinder and severity only where slap is detected.

        Parameters
        ----------
        amplitudes, phases_deg : array-like, shape (n, n_harmonics) or (n_harmonics,)
        speed_rpm, load_Nm : float or array-like, shape (n,)

        Returns
        -------
        list of dict
            ``{"slap": bool, "p_slap": float, "cylinder": int | None,
            "severity": float | None, "clearance_ratio": float | None}``.
            Severity and clearance ratio are None where no slap is found, where
            ``load_Nm <= 0`` (MLP2 reads amplitudes per N m of load), and where
            the severity model for that speed and cylinder learned nothing
            (:meth:`SeverityMLP.informative`): its constant output is not a
            rating.
        """
        check_is_fitted(self, "detector_")
        A, P, speed, load = self._inputs(amplitudes, phases_deg, speed_rpm, load_Nm)
        p = self.detect(A, speed, load)
        slap = p >= self.threshold
        # later stages only where slap was found (a normal run at 0 N m is fine)
        cyl = np.zeros(p.size, dtype=int)
        sev = np.full(p.size, np.nan)
        if slap.any():
            cyl[slap] = self.locate(P[slap], A[slap], speed[slap], load[slap])
            sev[slap] = self.rate(A[slap], speed[slap], load[slap], cyl[slap])   # NaN at no load
            rated = self.rater_.informative(speed[slap], cyl[slap])
            sev[np.flatnonzero(slap)[~rated]] = np.nan
        ratio = clearance_ratio_from_severity(sev)
        return [{"slap": bool(slap[i]), "p_slap": float(p[i]),
                 "cylinder": int(cyl[i]) if slap[i] else None,
                 "severity": float(sev[i]) if np.isfinite(sev[i]) else None,
                 "clearance_ratio": float(ratio[i]) if np.isfinite(ratio[i]) else None}
                for i in range(p.size)]

    # --------------------------------------------------------- save / load
    def save(self, directory):
        """Write ``model.json`` and ``weights.npz`` into ``directory`` (created if needed).

        Returns
        -------
        pathlib.Path
            The directory.
        """
        check_is_fitted(self, "detector_")
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        arrays, stages = {}, {}
        for stage in _STAGES:
            est = getattr(self, stage + "_")
            meta, arr = est._export_state()
            stages[stage] = {"class": type(est).__name__,
                             "params": _jsonable(est.get_params(deep=False)), "state": meta}
            for k, v in arr.items():
                arrays[f"{stage}:{k}"] = np.asarray(v)
        if hasattr(self, "baseline_"):
            arrays["baseline:points"] = self.baseline_points_
            arrays["baseline:re"] = self.baseline_.real
            arrays["baseline:im"] = self.baseline_.imag
            if hasattr(self, "baseline_amplitude_"):
                arrays["baseline:amp"] = self.baseline_amplitude_
        if getattr(self, "crank_maps_", None) is not None:
            arrays.update({f"maps:{k}": v for k, v in self.crank_maps_.arrays().items()})
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        blob = buf.getvalue()
        meta = {"format": MODEL_FORMAT, "version": MODEL_VERSION,
                "n_harmonics": self.n_harmonics_,
                "amplitude_harmonics": _jsonable(self.amplitude_harmonics),
                "severity_harmonics": _jsonable(self.severity_harmonics),
                "phase_harmonics": _jsonable(self.phase_harmonics),
                "severity_inputs": str(self.severity_inputs),
                "phase_reference": str(self.phase_reference),
                "amplitude_reference": str(self.amplitude_reference),
                "severity_floor": None if self.severity_floor is None else float(self.severity_floor),
                "reference_gain": float(self.reference_gain),
                "reference_gains": self.reference_gains,
                "threshold": float(self.threshold),
                "signal_settings": _jsonable(self.signal_settings),
                "level_range": (list(self.level_range_) if hasattr(self, "level_range_") else None),
                "stages": stages,
                "weights_sha256": hashlib.sha256(blob).hexdigest()}
        text = json.dumps(meta, indent=1).encode()
        _atomic_write(d / "weights.npz", blob)
        _atomic_write(d / "model.json", text)
        return d

    @classmethod
    def load(cls, directory):
        """Load a folder written by :meth:`save`.

        Raises
        ------
        ModelError
            Folder or files missing, unreadable, of another format/version,
            or weights not matching their checksum.
        """
        d = Path(directory)
        where = str(d)
        if not d.is_dir():
            raise ModelError(f"{where}: no such model folder")
        mj, wz = d / "model.json", d / "weights.npz"
        for f in (mj, wz):
            if not f.is_file():
                raise ModelError(f"{where}: {f.name} is missing (not a saved pistonslap model?)")
        try:
            meta = json.loads(mj.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
            raise ModelError(f"{where}: model.json is not valid JSON ({e})") from None
        if not isinstance(meta, dict) or meta.get("format") != MODEL_FORMAT:
            raise ModelError(f"{where}: model.json format = "
                             f"{meta.get('format') if isinstance(meta, dict) else meta!r}; "
                             f"allowed: {MODEL_FORMAT!r}")
        if meta.get("version") != MODEL_VERSION:
            raise ModelError(f"{where}: model version {meta.get('version')!r}; "
                             f"allowed: {MODEL_VERSION}")
        blob = wz.read_bytes()
        if hashlib.sha256(blob).hexdigest() != meta.get("weights_sha256"):
            raise ModelError(f"{where}: weights.npz does not match model.json (corrupt, or "
                             "from another save); save the model again")
        try:
            with np.load(io.BytesIO(blob), allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
            sev = meta["severity_harmonics"]
            pipe = cls(amplitude_harmonics=tuple(meta["amplitude_harmonics"]),
                       severity_harmonics=None if sev is None else tuple(sev),
                       phase_harmonics=tuple(meta["phase_harmonics"]),
                       # models saved before these options existed: the seed's behaviour
                       severity_inputs=meta.get("severity_inputs", "harmonics"),
                       phase_reference=meta.get("phase_reference", "none"),
                       amplitude_reference=meta.get("amplitude_reference", "none"),
                       severity_floor=meta.get("severity_floor"),
                       reference_gain=float(meta.get("reference_gain", 1.0)),
                       reference_gains=meta.get("reference_gains"),
                       threshold=float(meta["threshold"]),
                       signal_settings=meta["signal_settings"])
            pipe._check_options()
            for stage in _STAGES:
                info = meta["stages"][stage]
                Est = _STAGE_CLASSES[info["class"]]
                params = {k: tuple(v) if isinstance(v, list) else v
                          for k, v in info["params"].items()}
                est = Est(**params)
                prefix = stage + ":"
                est._import_state(info["state"], {k[len(prefix):]: v for k, v in arrays.items()
                                                  if k.startswith(prefix)})
                setattr(pipe, stage, clone(est))
                setattr(pipe, stage + "_", est)
            pipe.n_harmonics_ = int(meta["n_harmonics"])
            if pipe.phase_reference == "normal" or "baseline:points" in arrays:
                pipe.baseline_points_ = np.asarray(arrays["baseline:points"], dtype=float)
                pipe.baseline_ = (np.asarray(arrays["baseline:re"], dtype=float)
                                  + 1j * np.asarray(arrays["baseline:im"], dtype=float))
                if pipe.baseline_.shape != (pipe.baseline_points_.shape[0], pipe.n_harmonics_):
                    raise ValueError("baseline arrays do not match the harmonics")
                if "baseline:amp" in arrays:
                    pipe.baseline_amplitude_ = np.asarray(arrays["baseline:amp"], dtype=float)
                    if pipe.baseline_amplitude_.shape != pipe.baseline_.shape:
                        raise ValueError("baseline arrays do not match the harmonics")
            if pipe.amplitude_reference == "normal" and not hasattr(pipe, "baseline_amplitude_"):
                raise ValueError("amplitude_reference='normal' but no baseline:amp array")
            if "maps:maps" in arrays:        # models saved before it: the vibration's guess
                from .crank_maps import CrankMapReference
                pipe.crank_maps_ = CrankMapReference.from_arrays(
                    {k[len("maps:"):]: v for k, v in arrays.items() if k.startswith("maps:")})
            lr = meta.get("level_range")       # models saved before it: no level check
            if lr is not None and hasattr(pipe, "baseline_amplitude_"):
                pipe.level_range_ = (float(lr[0]), float(lr[1]))
        except (KeyError, TypeError, ValueError, OSError) as e:
            raise ModelError(f"{where}: model files are incomplete or corrupt ({type(e).__name__}: "
                             f"{e})") from None
        return pipe
