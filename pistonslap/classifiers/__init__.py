"""pistonslap.classifiers: the seed's three-stage diagnosis, scikit-learn style.

Stages (seed section 5)
    :class:`DetectionMLP` -- stage 1, slap or normal from amplitude features;
    :class:`DetectionEnsemble` -- the mean of several, each on its own rows
    and features (bagging).
    :class:`PNN` -- stage 2, which cylinder, from phase features (Specht's
    class-averaged rule or MATLAB newpnn's summed rule).
    :class:`SeverityMLP` -- stage 3, one linear-output MLP per speed; severity
    0.5 = 3x, 1.0 = 6x clearance, :func:`clearance_ratio_from_severity`.
Criterion and model choice
    :func:`fitness` (seed Eq. (6)), :func:`select_hidden_size` ->
    :class:`SelectionTable`.
Pipeline
    :class:`DiagnosisPipeline` (fit / diagnose / save / load), :class:`ModelError`.
Level referencing
    :func:`reference_gain` -- simulated over recorded normal level from
    normal calibration recordings (``DiagnosisPipeline(reference_gain=...)``);
    :func:`reference_harmonic_gains` -- the same per harmonic and operating
    point (``DiagnosisPipeline(reference_gains=...)``);
    :mod:`.points` -- those tables (and the normal baseline) read between the
    trained operating points: :func:`.points.point_weights`, :func:`.points.at_points`.
Scores
    :func:`evaluate_stages` -- rates, confusion matrices, Eq. (6), the issue's
    targets (for reports; labels from evaluation bookkeeping only).
Training sets
    :class:`FeatureSet`, :func:`build_seed_design`, :func:`vary_features`,
    :func:`labels_from_clearance_factors`; plots in :mod:`.plots`;
    toy features for tests in :mod:`pistonslap.classifiers.synthetic`.
"""
from .design import FeatureSet, build_seed_design, labels_from_clearance_factors, vary_features
from .detection import DetectionMLP
from .ensemble import DetectionEnsemble
from .diagnosis import (SEED_AMPLITUDE_HARMONICS, SEED_PHASE_HARMONICS, DiagnosisPipeline,
                        ModelError)
from .fitness import fitness
from .metrics import evaluate_stages
from .pnn import PNN, embed_phases
from .reference import reference_gain, reference_harmonic_gains
from .selection import SelectionTable, select_hidden_size
from .severity import (SEVERITY_TO_CLEARANCE, SeverityMLP, clearance_ratio_from_severity,
                       envelope_rms, severity_from_clearance_ratio)

__all__ = [
    "DetectionMLP", "DetectionEnsemble", "PNN", "embed_phases", "SeverityMLP", "SEVERITY_TO_CLEARANCE",
    "clearance_ratio_from_severity", "severity_from_clearance_ratio", "envelope_rms",
    "reference_gain",
    "reference_harmonic_gains",
    "fitness", "evaluate_stages", "select_hidden_size", "SelectionTable",
    "DiagnosisPipeline", "ModelError", "SEED_AMPLITUDE_HARMONICS", "SEED_PHASE_HARMONICS",
    "FeatureSet", "build_seed_design", "labels_from_clearance_factors", "vary_features",
]
