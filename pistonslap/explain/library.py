"""The candidate library: named, parametrised physics the model may be missing.

Each candidate is a small, swappable object (like a PySINDy library term,
kept apart from the optimiser in :mod:`.selector`). It owns its parameters
(name, unit, bounds, nominal value, log or linear scale) and says how the
physics enters:

- a :class:`ModelCandidate` edits the engine before simulation
  (``apply(engine, values) -> engine``, through ``engine.with_overrides``);
- a :class:`FilterCandidate` edits the simulated recording afterwards
  (``transform(recording, values) -> recording``). ``sensor_resonance`` is a
  mounting resonance of the accelerometer; ``block_mode`` is a structural
  mode the reduced block lacks or misplaces; ``tacho_offset`` moves the simulated
  crank angle (the recording's tacho edge off TDC). The reduced Craig-Bampton block
  cannot cheaply gain or move a mode, so ``block_mode`` is implemented as a
  post-simulation modal filter on the ``accel`` channel: an added
  single-degree-of-freedom resonance (frequency, damping) with a coupling
  gain (how strongly the excitation reaches it; negative = a mode the model
  has but the structure lacks, a notch).

The optimiser works in unit coordinates ``u`` in [0, 1] per parameter
(``Parameter.to_unit`` / ``from_unit``); log-scaled parameters are uniform
in log there.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..config import ConfigError

__all__ = ["Parameter", "Candidate", "ModelCandidate", "FilterCandidate", "PinOffset",
           "PinFriction", "ClearanceChange", "IgnitionTiming", "CombustionVariability",
           "FilmStiffness", "FilmDamping", "ContactStiffness", "BlockMode", "SensorResonance",
           "TachoOffset",
           "default_library", "library_by_name"]


@dataclass(frozen=True)
class Parameter:
    """One fitted parameter.

    ``nominal`` is the value meaning "this physics is absent / as the user's
    model has it"; ``None`` means absent with no numeric equivalent (e.g. a
    resonance that is not there). ``start`` is where fits start when
    ``nominal`` is ``None`` or sits on a bound.
    """
    name: str
    unit: str
    lo: float
    hi: float
    nominal: float | None
    scale: str = "linear"   # "linear" | "log"
    start: float | None = None
    #: absolute tolerance used to score recovery (same unit); None = 10 % relative
    tolerance: float | None = None

    def __post_init__(self):
        if self.scale not in ("linear", "log"):
            raise ConfigError(f"parameter {self.name}.scale", self.scale, "'linear' or 'log'")
        if not self.lo < self.hi:
            raise ConfigError(f"parameter {self.name}.bounds", (self.lo, self.hi), "lo < hi")
        if self.scale == "log" and self.lo <= 0:
            raise ConfigError(f"parameter {self.name}.lo", self.lo, "> 0 for a log-scaled parameter")

    def to_unit(self, value: float) -> float:
        v = min(max(float(value), self.lo), self.hi)
        if self.scale == "log":
            return math.log(v / self.lo) / math.log(self.hi / self.lo)
        return (v - self.lo) / (self.hi - self.lo)

    def from_unit(self, u: float) -> float:
        u = min(max(float(u), 0.0), 1.0)
        if self.scale == "log":
            return self.lo * (self.hi / self.lo) ** u
        return self.lo + u * (self.hi - self.lo)

    @property
    def start_value(self) -> float:
        if self.start is not None:
            return self.start
        if self.nominal is not None:
            return self.nominal
        return self.from_unit(0.5)


class Candidate:
    """Base class: a named piece of physics with parameters.

    Subclasses set ``name``, ``parameters`` and ``kind`` ("model" or
    "filter"), and implement :meth:`apply` (model) or :meth:`transform`
    (filter). ``signature`` is a one-line description of what the effect
    does to the vibration (shown in the report).
    """
    name: str = ""
    kind: str = "model"
    parameters: tuple[Parameter, ...] = ()
    signature: str = ""
    #: engine cycles a simulation needs for this physics to show (scatter needs several)
    min_cycles: int = 1
    #: residual features that carry the signature: "all", or "scatter" (cycle-to-cycle
    #: spread only, for stochastic physics whose effect on the means is a random draw)
    signature_features: str = "all"

    @property
    def n_params(self) -> int:
        return len(self.parameters)

    def nominal_values(self) -> dict[str, float | None]:
        return {p.name: p.nominal for p in self.parameters}

    def start_values(self) -> dict[str, float]:
        return {p.name: p.start_value for p in self.parameters}

    def to_unit(self, values: dict) -> np.ndarray:
        return np.array([p.to_unit(values[p.name]) for p in self.parameters])

    def from_unit(self, u: Sequence[float]) -> dict[str, float]:
        return {p.name: p.from_unit(x) for p, x in zip(self.parameters, u)}

    def check(self, values: dict) -> dict[str, float]:
        out = {}
        for p in self.parameters:
            if p.name not in values:
                raise ConfigError(f"{self.name}.{p.name}", None, f"a value in {p.unit}")
            v = float(values[p.name])
            if not (p.lo <= v <= p.hi):
                raise ConfigError(f"{self.name}.{p.name}", v, f"[{p.lo:g}, {p.hi:g}] {p.unit}")
            out[p.name] = v
        return out

    # model physics
    def apply(self, engine, values: dict):
        raise NotImplementedError(f"{self.name} is a {self.kind} candidate")

    def overrides(self, engine, values: dict) -> dict:
        """The engine fields this candidate sets (dotted path -> value)."""
        return {}

    # post-simulation physics
    def transform(self, recording, values: dict):
        raise NotImplementedError(f"{self.name} is a {self.kind} candidate")

    def __repr__(self):
        return f"{type(self).__name__}()"


class ModelCandidate(Candidate):
    """Physics that lives in the engine model: edits engine fields."""
    kind = "model"

    def apply(self, engine, values: dict):
        return engine.with_overrides(self.overrides(engine, self.check(values)))


class FilterCandidate(Candidate):
    """Physics applied to the simulated ``accel`` channel after simulation."""
    kind = "filter"
    channel = "accel"

    def transform(self, recording, values: dict):
        from ..recording import Channel, Recording
        values = self.check(values)
        ch = recording[self.channel]
        y = self.filter(ch.data, ch.fs, values)
        chans = dict(recording.channels)
        chans[self.channel] = Channel(y, ch.fs, ch.unit, ch.quantity, ch.cylinder, ch.location)
        rec = Recording.__new__(Recording)
        rec.__dict__.update(recording.__dict__)
        rec.channels = chans
        return rec

    def filter(self, x: np.ndarray, fs: float, values: dict) -> np.ndarray:
        raise NotImplementedError


# ------------------------------------------------------------- model physics

class PinOffset(ModelCandidate):
    name = "pin_offset"
    parameters = (Parameter("pin_offset", "m", -2.0e-3, 2.0e-3, 0.0, tolerance=1.0e-4),)
    signature = ("moves the TDC side change earlier, before the pressure rise: "
                 "main slap weaker and earlier")

    def overrides(self, engine, v):
        return {"piston.pin_offset": v["pin_offset"]}


class PinFriction(ModelCandidate):
    name = "pin_friction"
    parameters = (Parameter("friction_coefficient", "1", 0.0, 0.3, 0.0, tolerance=0.01),)
    signature = "shifts the moment balance near firing TDC: tilt and timing of the slap"

    def overrides(self, engine, v):
        return {"pin.friction_coefficient": v["friction_coefficient"]}


class ClearanceChange(ModelCandidate):
    """Running clearance differs from the nominal (thermal state, wear).

    ``clearance_scale`` is a normal cylinder's running clearance over the nominal normal
    clearance; every cylinder's gap changes by the same amount, ``(scale - 1) x normal``
    (``clearance.running_change``): a warm engine is tighter by the same few um in a worn
    cylinder as in a normal one, so an updated model's 3x cylinder is not scaled with it.
    On normal-clearance recordings the two readings are the same.
    """
    name = "clearance"
    parameters = (Parameter("clearance_scale", "1", 0.4, 4.0, 1.0, scale="log"),)
    signature = "cold/worn: larger gap, louder and later impacts; hot: quieter"

    def overrides(self, engine, v):
        c = engine.clearance
        return {"clearance.running_change": c.running_change + (v["clearance_scale"] - 1.0) * c.normal}


class IgnitionTiming(ModelCandidate):
    name = "ignition_timing"
    parameters = (Parameter("ignition_offset_deg", "deg", -10.0, 10.0, 0.0, tolerance=1.0),)
    signature = ("advance raises dp/dtheta and moves the firing-TDC slap; with cylinder pressure: "
                 "the peak earlier and higher")

    def overrides(self, engine, v):
        return {"combustion.ignition_offset_deg":
                engine.combustion.ignition_offset_deg + v["ignition_offset_deg"]}


class CombustionVariability(ModelCandidate):
    name = "combustion_variability"
    parameters = (Parameter("cov_peak_pressure", "1", 0.0, 0.25, 0.0, start=0.05, tolerance=0.01),)
    signature = ("cycle-to-cycle jitter of slap amplitude and timing, and of peak pressure where it "
                 "is recorded (scatter, not the mean)")
    min_cycles = 3
    signature_features = "scatter"

    def overrides(self, engine, v):
        return {"combustion.cov_peak_pressure": v["cov_peak_pressure"]}


class _ScaledField(ModelCandidate):
    """A positive engine field multiplied by a log-scaled factor."""
    field_path = ""
    param = ""
    unit = ""
    lo_factor = 0.1
    hi_factor = 10.0

    def __init__(self, nominal: float | None = None):
        # bounds follow the user's nominal value; set per engine by :func:`default_library`
        self._nominal = nominal

    @property
    def parameters(self):  # type: ignore[override]
        nom = self._nominal if self._nominal is not None else 1.0
        return (Parameter(self.param, self.unit, nom * self.lo_factor, nom * self.hi_factor, nom,
                          scale="log"),)

    def bind(self, engine) -> "_ScaledField":
        obj = engine
        for part in self.field_path.split("."):
            obj = getattr(obj, part)
        return type(self)(float(obj))

    def overrides(self, engine, v):
        return {self.field_path: v[self.param]}

    def __repr__(self):
        return f"{type(self).__name__}(nominal={self._nominal!r})"


class FilmStiffness(_ScaledField):
    name = "film_stiffness"
    field_path, param, unit = "film.stiffness", "film_stiffness", "N/m"
    signature = "stiffer ring/oil film: earlier, sharper side change"


class FilmDamping(_ScaledField):
    name = "film_damping"
    field_path, param, unit = "film.damping", "film_damping", "N s/m"
    signature = "squeeze film cushions impacts: lower peaks, softer high-frequency content"


class ContactStiffness(_ScaledField):
    name = "contact_stiffness"
    field_path, param, unit = "contact.stiffness", "contact_stiffness", "N/m^1.5"
    lo_factor, hi_factor = 0.01, 10.0
    signature = "impact duration and spectral content: stiffer = shorter, more high frequency"


# ------------------------------------------------------------ post filters

def _bilinear_resonator(fs: float, f0: float, zeta: float, num_s: tuple[float, float, float]):
    """Discrete (b, a) of (n2 s^2 + n1 s + n0) / (s^2 + 2 zeta w s + w^2), prewarped at f0."""
    from scipy.signal import bilinear
    w = 2 * math.pi * f0
    # prewarp so the resonance lands on f0 after the bilinear map
    wd = 2 * fs * math.tan(min(w / (2 * fs), 0.49 * math.pi))
    scale = wd / w
    n2, n1, n0 = num_s
    b = [n2, n1 * scale, n0 * scale ** 2]
    a = [1.0, 2 * zeta * wd, wd ** 2]
    return bilinear(b, a, fs)


class SensorResonance(FilterCandidate):
    """Accelerometer mounting resonance: base-excited SDOF transmissibility.

    ``T(s) = (2 zeta w s + w^2) / (s^2 + 2 zeta w s + w^2)``: unity well
    below ``frequency_hz``, a peak of about ``1/(2 zeta)`` there, roll-off above.
    """
    name = "sensor_resonance"
    parameters = (Parameter("frequency_hz", "Hz", 1000.0, 12000.0, None, scale="log", start=4000.0),
                  Parameter("damping_ratio", "1", 0.01, 0.3, None, scale="log", start=0.05))
    signature = "a band of raised energy at all crank angles (mount resonance, a few kHz)"

    def filter(self, x, fs, v):
        from scipy.signal import lfilter
        f0 = min(v["frequency_hz"], 0.45 * fs)
        z = v["damping_ratio"]
        w = 2 * math.pi * f0
        b, a = _bilinear_resonator(fs, f0, z, (0.0, 2 * z * w, w * w))
        return lfilter(b, a, x)


class BlockMode(FilterCandidate):
    """A block mode the model lacks (coupling > 0) or has but the structure lacks (< 0).

    ``y = x + g * B(s) x`` with ``B(s) = 2 zeta w s / (s^2 + 2 zeta w s + w^2)``
    (unit peak at ``frequency_hz``): the response at the mode is scaled by
    ``1 + g``, unchanged far from it. A post-simulation modal filter on
    ``accel`` (see the module docstring).
    """
    name = "block_mode"
    parameters = (Parameter("frequency_hz", "Hz", 300.0, 11000.0, None, scale="log", start=2000.0),
                  Parameter("damping_ratio", "1", 0.005, 0.1, None, scale="log", start=0.02),
                  Parameter("coupling", "1", -0.9, 8.0, 0.0, start=1.0))
    signature = "raised (or lowered) energy in one narrow band wherever the block is excited"

    def filter(self, x, fs, v):
        from scipy.signal import lfilter
        f0 = min(v["frequency_hz"], 0.45 * fs)
        z = v["damping_ratio"]
        w = 2 * math.pi * f0
        b, a = _bilinear_resonator(fs, f0, z, (0.0, 2 * z * w, 0.0))
        return x + v["coupling"] * lfilter(b, a, x)


class TachoOffset(FilterCandidate):
    """The recording's tacho edge is not at cylinder 1's TDC (a measurement-chain offset).

    A proximity probe's pulse is timed at its leading edge, which a tooth of
    finite width, a threshold and a mounting angle put a few degrees from TDC.
    ``tacho_offset_deg`` is the crank angle at which the edge comes (negative:
    before TDC), as in :func:`pistonslap.signal.envelope_features`; an event at
    crank angle ``a`` then reads ``a - tacho_offset_deg`` in the recording. The
    simulation's crank angle is shifted by as much, which moves the pressure
    peak and every slap burst by the same angle - where ``ignition_timing``
    moves the pressure peak by part of it and changes its height.
    """
    name = "tacho_offset"
    channel = "crank_angle"
    parameters = (Parameter("tacho_offset_deg", "deg", -10.0, 10.0, 0.0, start=-2.0, tolerance=1.0),)
    signature = ("the whole cycle shifted on crank angle: pressure peak and slap bursts by the "
                 "same angle (the tacho's edge is not at cylinder-1 TDC)")

    def filter(self, x, fs, v):
        return np.mod(np.asarray(x, float) - v["tacho_offset_deg"], 720.0)


def default_library(engine=None) -> list[Candidate]:
    """The eleven standard candidates; scaled fields take their bounds from ``engine``."""
    scaled = [FilmStiffness(), FilmDamping(), ContactStiffness()]
    if engine is not None:
        scaled = [c.bind(engine) for c in scaled]
    else:
        scaled = [FilmStiffness(2.0e5), FilmDamping(1.0e3), ContactStiffness(1.0e11)]
    return [PinOffset(), PinFriction(), ClearanceChange(), IgnitionTiming(),
            CombustionVariability(), *scaled, BlockMode(), SensorResonance(), TachoOffset()]


def library_by_name(names: Sequence[str] | None = None, engine=None) -> list[Candidate]:
    """A subset of :func:`default_library` by candidate name (all when ``names`` is None)."""
    lib = default_library(engine)
    if names is None:
        return lib
    by = {c.name: c for c in lib}
    out = []
    for n in names:
        if n not in by:
            raise ConfigError("library", n, "one of " + ", ".join(by))
        out.append(by[n])
    return out
