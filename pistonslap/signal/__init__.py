"""pistonslap.signal: the seed's signal chain, in the style of ``scipy.signal``.

Arrays in, arrays (or plain dataclasses) out, ``fs`` explicit, no hidden state.

Tacho and crank angle
    :func:`tacho_pulses`, :func:`speed_from_pulses`, :func:`firing_pulses`,
    :func:`angular_resample`, :func:`synchronous_average`
Band selection and envelopes
    :func:`fast_kurtogram` (Antoni 2007), :func:`band_envelope`,
    :func:`bandpass` (zero-phase), :func:`squared_envelope`,
    :func:`envelope_spectrum`
Two-cycle harmonics (seed section 3.4)
    :func:`two_cycle_harmonics`, :func:`two_cycle_coefficients`,
    :func:`impulse_train`
Feature selection and variation (seed sections 3.4 and 5)
    :func:`select_amplitude_features` (GA inside CV folds),
    :func:`select_phase_features` (circular clustering),
    :func:`feature_variation_std`, :func:`vary`
Recording bridge
    :func:`envelope_features` -> :class:`EnvelopeFeatures`;
    :func:`pistonslap.signal.resample.resample_recording` (features at a model's rate)
Synthetic recordings with known answers (tests, demos)
    :func:`pistonslap.signal.synthetic.synthetic_recording`
Plots (matplotlib, in :mod:`pistonslap.signal.plots`)
    kurtogram, squared envelopes, polar phases, impulse-train demo
"""
from ._checks import SignalError
from .angular import AngularSignal, angular_resample, synchronous_average
from .envelope import DEFAULT_BAND_HZ, bandpass, envelope_spectrum, squared_envelope
from .features import EnvelopeFeatures, envelope_features
from .harmonics import impulse_train, two_cycle_coefficients, two_cycle_harmonics
from .kurtogram import KurtogramResult, band_envelope, fast_kurtogram, kurtogram_levels
from .selection import (AmplitudeSelection, PhaseSelection, circular_resultant, select_amplitude_features,
                        select_phase_features)
from .tacho import FiringPulses, check_pulses, firing_pulses, speed_from_pulses, tacho_pulses
from .variation import feature_variation_modes, feature_variation_std, vary

__all__ = [
    "SignalError", "AngularSignal", "angular_resample", "synchronous_average",
    "DEFAULT_BAND_HZ", "bandpass", "envelope_spectrum", "squared_envelope",
    "EnvelopeFeatures", "envelope_features",
    "impulse_train", "two_cycle_coefficients", "two_cycle_harmonics",
    "KurtogramResult", "band_envelope", "fast_kurtogram", "kurtogram_levels",
    "FiringPulses", "check_pulses", "firing_pulses", "speed_from_pulses", "tacho_pulses",
    "AmplitudeSelection", "PhaseSelection", "circular_resultant", "select_amplitude_features",
    "select_phase_features", "feature_variation_std", "feature_variation_modes", "vary",
]
