"""Settings of the main job (``pistonslap run``), validated at the boundary."""
from __future__ import annotations

from dataclasses import dataclass

from ..config import check_choice, check_range


@dataclass(frozen=True)
class RunConfig:
    """Settings of one ``pistonslap run``.

    The defaults are the full job (the bundled ``paper`` study and ``default``
    rig). ``RunConfig.quick()`` is the reduced design of ``--quick``.
    ``speeds_rpm``/``loads_Nm`` restrict the study, rig and calibration
    grids to a subset (None = all); ``fault_states``/``rig_states`` restrict
    them to named fault states (None = all).
    """
    study: str = "paper"
    rig: str = "default"
    #: engine YAML path (or bundled name) the training study simulates instead of its own,
    #: e.g. the ``updated_engine.yaml`` of ``pistonslap explain``; None = the study's engine.
    #: The rig keeps its own engine.
    engine: str | None = None
    #: block YAML name/path for training and rig (the rig applies its own
    #: ``block_overrides``); default the bundled sweep block ``3sfe_sweep``
    #: (coarse mesh, modes to 8 kHz, 119 coordinates: ~6 CPU s per engine cycle
    #: against ~13 for ``3sfe_coarse``); "default" = the built-in BlockConfig defaults
    block: str = "3sfe_sweep"
    #: engine cycles recorded per case (after warm-up). 4 is the least that works on
    #: simulations: a simulated record starts on the cylinder-1 firing pulse, whose
    #: edge the tacho detector cannot see, so the first complete firing-anchored
    #: cycle starts at 720 deg and 4 recorded cycles give the 2 the features need
    cycles: int = 4
    #: engine cycles recorded per *training* case; None = ``cycles``. The simulated slap is
    #: not periodic (the envelope RMS of two two-cycle blocks of one 4-cycle 6x simulation
    #: differ by 10-38 %): more cycles average the training targets steadier (measured at 8:
    #: steadier in simulation, not nearer the rig's ratings; README)
    training_cycles: int | None = None
    warmup_cycles: int = 1
    speeds_rpm: tuple | None = None
    loads_Nm: tuple | None = None
    fault_states: tuple | None = None
    rig_states: tuple | None = None
    #: calibration set: rig runs at normal clearance at these points (every point of the
    #: test design: the normal baseline a condition monitor keeps per operating point) ...
    calibration_points: tuple = tuple((s, q) for s in (1500.0, 2000.0, 3000.0)
                                      for q in (50.0, 80.0, 110.0))
    calibration_repeats: int = 3    #: ... this many times each (own seeds)
    band_hz: tuple = (400.0, 3200.0)
    n_harmonics: int = 40
    k_amplitude: int = 10           #: amplitude features chosen by the GA (seed: 10)
    n_phase: int = 4                #: phase features for the PNN (seed: 4)
    ga_generations: int = 30
    ga_population: int = 24
    #: MLP1 as a bagged ensemble of this many members, member i trained on its own variation
    #: draw (seed + i) with its own GA selection and hidden size; 1 = the seed's single MLP1.
    #: Ten seeds of one MLP1 gave 2-5 false alarms of 21 on the rig (mean 3.1, same
    #: simulations); their ten-member average 2 (README)
    detectors: int = 10
    cv: int = 5
    hidden_sizes: tuple = (5, 10, 20, 30)
    #: MLP2 candidates; small sizes too, since with ``severity_inputs="envelope_rms"`` it has one input
    severity_hidden_sizes: tuple = (1, 2, 5, 10)
    #: what MLP2 reads: "envelope_rms" (one robust level, the envelope's harmonic RMS) or
    #: "harmonics" (the seed: the GA-selected amplitudes); see DiagnosisPipeline
    severity_inputs: str = "envelope_rms"
    #: reference MLP1's (and the PNN's) inputs to the engine's own normal envelope measured
    #: on the calibration recordings: "harmonics" = one gain per harmonic and calibration
    #: point (classifiers.reference_harmonic_gains), "level" = one pooled gain
    #: (classifiers.reference_gain), "none" = gain 1 (the seed)
    level_reference: str = "harmonics"
    #: calibration points whose recordings the model update (``model_update="explain"``)
    #: explains (one recording each); the others are not needed to find model physics
    update_points: tuple = ((1500.0, 80.0), (2000.0, 80.0), (3000.0, 80.0))
    #: what MLP1 reads: log amplitudes relative to the simulated normal engine at the row's
    #: operating point (interpolated between trained ones) ("normal"; chosen by the simulation-only CV of the paper study:
    #: Eq. (6) 0.10 against 0.23) or the amplitudes as they are ("none", the seed)
    amplitude_reference: str = "normal"
    #: what the PNN reads: phases of the harmonics' excess over the simulated normal
    #: engine ("normal") or of the harmonics as they are ("none", the seed)
    phase_reference: str = "normal"
    spreads: tuple = (0.05, 0.1, 0.2, 0.4)
    #: how the simulated features are varied: "correlated" (amplitudes by the measured
    #: within-point covariance of the calibration log amplitudes,
    #: :func:`pistonslap.signal.feature_variation_modes`: a colder day moves every harmonic
    #: together; phases as "independent") or "independent" (the seed: each harmonic on its
    #: own, by the spread measured on the calibration recordings). On the default rig,
    #: three ensemble seeds each: false alarms 2-3 against 3-4, Eq. (6) 0.11-0.13 against
    #: 0.16-0.17, 8x rated lower (README)
    variation: str = "correlated"
    #: "explain": before the training study, run ``pistonslap explain`` on the calibration
    #: recordings and simulate the training study with the engine it returns
    #: (:mod:`pistonslap.model_update`); "none": the study's (or ``engine``'s) engine as given
    model_update: str = "none"
    seed: int = 0
    label: str = "full"

    def __post_init__(self):
        check_range("cycles", self.cycles, 4, 100)
        if self.training_cycles is not None:
            check_range("training_cycles", self.training_cycles, 4, 100)
        check_range("warmup_cycles", self.warmup_cycles, 0, 10)
        check_range("calibration_repeats", self.calibration_repeats, 2, 100)
        check_range("cv", self.cv, 2, 20)
        check_range("k_amplitude", self.k_amplitude, 1, self.n_harmonics - 1)
        check_range("detectors", self.detectors, 1, 100)
        check_range("n_phase", self.n_phase, 1, 10)
        check_choice("severity_inputs", self.severity_inputs, ("envelope_rms", "harmonics"))
        check_choice("phase_reference", self.phase_reference, ("normal", "none"))
        check_choice("amplitude_reference", self.amplitude_reference, ("normal", "none"))
        check_choice("model_update", self.model_update, ("none", "explain"))
        check_choice("level_reference", self.level_reference, ("harmonics", "level", "none"))
        check_choice("variation", self.variation, ("independent", "correlated"))

    @classmethod
    def quick(cls, **kw) -> "RunConfig":
        """``--quick``: one load (80 N m), all speeds, cylinders and fault levels."""
        base = dict(loads_Nm=(80.0,), calibration_points=((2000.0, 80.0),), calibration_repeats=3,
                    ga_generations=15, ga_population=16, cv=3, hidden_sizes=(5, 10, 20),
                    severity_hidden_sizes=(1, 2, 5), label="quick")
        base.update(kw)
        return cls(**base)
