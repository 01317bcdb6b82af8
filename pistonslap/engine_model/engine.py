"""Engine definition: typed, validated dataclasses loaded from YAML.

The bundled default (``pistonslap/data/engines/toyota_3sfe.yaml``) is the
seed study's Toyota 3S-FE; each estimated value carries its basis there.

Geometry conventions used by the whole model: crank angle in degrees with
0 = firing TDC of cylinder 1 and 720 deg per cycle; lateral positions are
measured along +x = the MAJOR thrust side (the side the piston is pushed
against in the expansion stroke).

The "physics switches" used by mismatch work default to the seed's model:
``piston.pin_offset = 0``, ``pin.friction_coefficient = 0``,
``thermal.* rises = 0``, ``combustion.ignition_offset_deg = 0``,
``combustion.cov_peak_pressure = 0``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Literal

from ..config import (OMIT_DEFAULT, ConfigError, check_permutation, check_positive, check_range,
                      from_mapping, load_yaml, replace_path, to_mapping)


@dataclass(frozen=True)
class Piston:
    """Piston and pin. Axial distances are along the cylinder axis from the pin axis."""
    mass: float                 #: kg, piston without pin
    pin_mass: float             #: kg
    inertia: float              #: kg m^2, piston + pin about the pin axis (tilt)
    skirt_length: float         #: m, axial length of the skirt's contact region
    skirt_top_above_pin: float  #: m, skirt top contact line above the pin axis
    cg_above_pin: float = 0.0   #: m, centre of gravity above the pin axis (negative = below)
    compression_height: float = 0.031  #: m, pin axis to crown
    pin_offset: float = 0.0     #: m, pin axis offset towards the major thrust side (+x)

    def __post_init__(self):
        for n in ("mass", "pin_mass", "inertia", "skirt_length", "compression_height"):
            check_positive(n, getattr(self, n))
        check_range("skirt_top_above_pin", self.skirt_top_above_pin, -self.skirt_length, self.skirt_length)
        if self.skirt_top_above_pin - self.skirt_length >= self.skirt_top_above_pin:
            raise ConfigError("skirt_length", self.skirt_length, "> 0")
        check_range("cg_above_pin", self.cg_above_pin, -0.05, 0.05)
        check_range("pin_offset", self.pin_offset, -0.005, 0.005)

    @property
    def skirt_bottom_above_pin(self) -> float:
        """m, skirt bottom contact line above the pin axis (usually negative)."""
        return self.skirt_top_above_pin - self.skirt_length

    @property
    def total_mass(self) -> float:
        return self.mass + self.pin_mass


@dataclass(frozen=True)
class ConRod:
    """Connecting rod."""
    length: float               #: m, centre to centre
    mass: float                 #: kg
    inertia: float              #: kg m^2 about its centre of gravity
    cg_from_big_end: float      #: m, centre of gravity measured from the big end

    def __post_init__(self):
        for n in ("length", "mass", "inertia", "cg_from_big_end"):
            check_positive(n, getattr(self, n))
        check_range("cg_from_big_end", self.cg_from_big_end, 0, self.length, lo_open=True, hi_open=True)


@dataclass(frozen=True)
class Crank:
    """Crankshaft with flywheel and how its speed is set."""
    inertia: float              #: kg m^2, crankshaft + flywheel (+ driven load side) about the crank axis
    speed_mode: Literal["prescribed", "driven"] = "prescribed"
    #: driven mode: proportional gain of the dynamometer speed controller, N m s/rad
    governor_gain: float = 50.0

    def __post_init__(self):
        check_positive("inertia", self.inertia)
        check_positive("governor_gain", self.governor_gain, allow_zero=True)


@dataclass(frozen=True)
class Clearance:
    """Piston-to-liner radial clearance."""
    normal: float = 5.0e-5      #: m, normal radial clearance (seed: 0.05 mm)
    #: per-cylinder clearance as a multiple of ``normal`` (a worn cylinder: 3 or 6)
    factors: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0)
    #: m, added to every cylinder's running clearance whatever its factor (negative: tighter):
    #: what ``explain``'s ``clearance`` finds on a running engine. A warm engine's gap is
    #: smaller by the same few um in a worn cylinder as in a normal one, so a 3x cylinder of
    #: an updated model runs at ``3 normal + running_change``, not at 3x the changed gap
    running_change: float = field(default=0.0, metadata=OMIT_DEFAULT)

    def __post_init__(self):
        check_positive("normal", self.normal)
        check_range("normal", self.normal, 0, 2e-3, lo_open=True)
        for i, f in enumerate(self.factors):
            check_range(f"factors[{i}]", f, 0, 50, lo_open=True)
        check_range("running_change", self.running_change, -self.normal, 2e-3, lo_open=True)


@dataclass(frozen=True)
class Thermal:
    """Clearance change with temperature (rise over the assembly temperature)."""
    piston_temp_rise_K: float = 0.0
    liner_temp_rise_K: float = 0.0
    alpha_piston: float = 21e-6  #: 1/K, Al-Si piston
    alpha_liner: float = 11e-6   #: 1/K, cast iron

    def __post_init__(self):
        check_range("piston_temp_rise_K", self.piston_temp_rise_K, -100, 400)
        check_range("liner_temp_rise_K", self.liner_temp_rise_K, -100, 300)
        check_positive("alpha_piston", self.alpha_piston, allow_zero=True)
        check_positive("alpha_liner", self.alpha_liner, allow_zero=True)


@dataclass(frozen=True)
class Film:
    """Ring / oil-film spring-damper (seed Eq. 3), blended in by a cubic step of the gap.

    Full stiffness/damping when the gap is <= ``full_gap``; none when the gap
    is >= ``engage_gap``; a cubic step between (seed Fig. 16).
    """
    stiffness: float = 2.0e5    #: N/m
    damping: float = 1.0e3      #: N s/m
    engage_gap: float = 2.0e-5  #: m
    full_gap: float = 0.0       #: m

    def __post_init__(self):
        check_positive("stiffness", self.stiffness, allow_zero=True)
        check_positive("damping", self.damping, allow_zero=True)
        check_positive("engage_gap", self.engage_gap)
        check_range("full_gap", self.full_gap, 0, self.engage_gap, hi_open=True)


@dataclass(frozen=True)
class Contact:
    """Hertz contact F = k d^1.5 with the restitution / penetration-velocity factor (seed Eq. 4-5)."""
    stiffness: float = 1.0e11   #: N/m^1.5
    restitution: float = 0.5    #: coefficient of restitution e
    v_eps: float = 0.01         #: m/s, minimum penetration velocity

    def __post_init__(self):
        check_positive("stiffness", self.stiffness)
        check_range("restitution", self.restitution, 0, 1, lo_open=True)
        check_positive("v_eps", self.v_eps)


@dataclass(frozen=True)
class PinJoint:
    """Piston pin joint."""
    friction_coefficient: float = 0.0
    pin_radius: float = 0.0105  #: m

    def __post_init__(self):
        check_range("friction_coefficient", self.friction_coefficient, 0, 0.5)
        check_positive("pin_radius", self.pin_radius)


@dataclass(frozen=True)
class Combustion:
    """Polytropic compression/expansion plus Wiebe heat release (model in ``pressure.py``).

    Speed/load dependence is linear about the reference point 2000 rpm, 80 N m:
    ``value(N, T) = value + per_krpm (N - 2000)/1000 + per_100Nm (T - 80)/100``.
    The load (brake torque) fixes the trapped charge (manifold pressure), and
    the heat release follows from the charge via ``heat_release_fraction``.
    """
    polytropic_compression: float = 1.32
    polytropic_expansion: float = 1.28
    wiebe_a: float = 5.0
    wiebe_m: float = 2.0        #: exponent convention: x_b = 1 - exp(-a ((th-th0)/dth)^(m+1))
    burn_duration_deg: float = 55.0     #: deg, Wiebe duration at 2000 rpm, 80 N m
    burn_per_krpm: float = 3.0          #: deg longer burn per 1000 rpm above 2000
    burn_per_100Nm: float = -10.0       #: deg longer burn per 100 N m above 80 (light load burns slower)
    #: spark advance, deg BTDC, at 2000 rpm and 80 N m; varies with speed and load below
    ignition_deg_btdc: float = 28.0
    ignition_per_krpm: float = 3.0      #: deg more advance per 1000 rpm above 2000
    ignition_per_100Nm: float = -8.0    #: deg more advance per 100 N m above 80 N m
    ignition_offset_deg: float = 0.0    #: deg extra advance (physics switch "ignition_timing")
    ignition_delay_deg: float = 4.0     #: deg from spark to the start of the Wiebe burn
    #: fraction of the fuel energy that appears as apparent (net) heat release
    #: (the rest: wall heat loss, incomplete combustion)
    heat_release_fraction: float = 0.80
    charge_temperature_K: float = 330.0  #: K, trapped charge at intake BDC
    max_intake_pressure_Pa: float = 1.0e5  #: wide-open-throttle manifold pressure; a load needing more is refused
    fmep_Pa: float = 0.9e5              #: mechanical friction mean effective pressure at 2000 rpm
    fmep_per_krpm: float = 0.15e5       #: Pa more friction MEP per 1000 rpm above 2000
    cov_peak_pressure: float = 0.0      #: cycle-to-cycle coefficient of variation of peak pressure
    exhaust_pressure_Pa: float = 1.05e5
    evo_deg_atdc: float = 130.0         #: exhaust valve opening, deg after firing TDC
    blowdown_deg: float = 80.0          #: deg over which the cylinder blows down to exhaust pressure
    valve_overlap_deg: float = 40.0     #: deg around gas-exchange TDC where exhaust -> intake pressure

    def __post_init__(self):
        check_range("polytropic_compression", self.polytropic_compression, 1.0, 1.67, lo_open=True)
        check_range("polytropic_expansion", self.polytropic_expansion, 1.0, 1.67, lo_open=True)
        check_positive("wiebe_a", self.wiebe_a)
        check_range("wiebe_m", self.wiebe_m, 0, 10)
        check_range("burn_duration_deg", self.burn_duration_deg, 5, 180)
        check_range("burn_per_krpm", self.burn_per_krpm, -30, 30)
        check_range("burn_per_100Nm", self.burn_per_100Nm, -60, 60)
        check_range("ignition_deg_btdc", self.ignition_deg_btdc, -30, 80)
        check_range("ignition_per_krpm", self.ignition_per_krpm, -30, 30)
        check_range("ignition_per_100Nm", self.ignition_per_100Nm, -60, 60)
        check_range("ignition_offset_deg", self.ignition_offset_deg, -30, 30)
        check_range("ignition_delay_deg", self.ignition_delay_deg, 0, 40)
        check_range("heat_release_fraction", self.heat_release_fraction, 0, 1, lo_open=True)
        check_range("charge_temperature_K", self.charge_temperature_K, 200, 600)
        check_positive("max_intake_pressure_Pa", self.max_intake_pressure_Pa)
        check_positive("fmep_Pa", self.fmep_Pa, allow_zero=True)
        check_range("fmep_per_krpm", self.fmep_per_krpm, -1e5, 1e5)
        check_range("cov_peak_pressure", self.cov_peak_pressure, 0, 0.5)
        check_positive("exhaust_pressure_Pa", self.exhaust_pressure_Pa)
        check_range("evo_deg_atdc", self.evo_deg_atdc, 60, 180)
        check_range("blowdown_deg", self.blowdown_deg, 10, 180)
        check_range("valve_overlap_deg", self.valve_overlap_deg, 0, 120)


@dataclass(frozen=True)
class Engine:
    """A reciprocating engine as pistonslap models it (SI units)."""
    name: str
    n_cylinders: int
    firing_order: tuple[int, ...]
    bore: float                 #: m
    stroke: float               #: m
    cylinder_spacing: float     #: m, bore pitch along the crankshaft
    compression_ratio: float
    piston: Piston
    conrod: ConRod
    crank: Crank
    clearance: Clearance = field(default_factory=Clearance)
    thermal: Thermal = field(default_factory=Thermal)
    film: Film = field(default_factory=Film)
    contact: Contact = field(default_factory=Contact)
    pin: PinJoint = field(default_factory=PinJoint)
    combustion: Combustion = field(default_factory=Combustion)
    description: str = ""

    def __post_init__(self):
        check_range("n_cylinders", self.n_cylinders, 1, 16)
        check_permutation("firing_order", self.firing_order, self.n_cylinders)
        for n in ("bore", "stroke", "cylinder_spacing"):
            check_positive(n, getattr(self, n))
        if self.cylinder_spacing <= self.bore:
            raise ConfigError("cylinder_spacing", self.cylinder_spacing, f"> bore ({self.bore:g} m)")
        check_range("compression_ratio", self.compression_ratio, 1, 30, lo_open=True)
        if self.conrod.length <= self.crank_radius:
            raise ConfigError("conrod.length", self.conrod.length,
                              f"> crank radius stroke/2 = {self.crank_radius:g} m")
        if len(self.clearance.factors) != self.n_cylinders:
            raise ConfigError("clearance.factors", list(self.clearance.factors),
                              f"a list of {self.n_cylinders} factors, one per cylinder")
        if self.piston.skirt_length >= self.stroke * 2:
            raise ConfigError("piston.skirt_length", self.piston.skirt_length, f"< 2 x stroke")
        if self.pin.pin_radius * 2 >= self.bore:
            raise ConfigError("pin.pin_radius", self.pin.pin_radius, f"< bore/2")

    # -- derived geometry -------------------------------------------------
    @property
    def crank_radius(self) -> float:
        return self.stroke / 2

    @property
    def rod_ratio(self) -> float:
        """lambda = R / l."""
        return self.crank_radius / self.conrod.length

    @property
    def piston_area(self) -> float:
        return math.pi * self.bore ** 2 / 4

    @property
    def swept_volume(self) -> float:
        """m^3 per cylinder."""
        return self.piston_area * self.stroke

    @property
    def displacement(self) -> float:
        """m^3, all cylinders."""
        return self.swept_volume * self.n_cylinders

    @property
    def clearance_volume(self) -> float:
        return self.swept_volume / (self.compression_ratio - 1)

    def firing_tdc_deg(self, cylinder: int) -> float:
        """Crank angle (deg, 0..720) of the firing TDC of ``cylinder`` (1-based)."""
        slot = self.firing_order.index(cylinder)
        return (720.0 / self.n_cylinders * slot) % 720.0

    def crank_throw_deg(self, cylinder: int) -> float:
        """Angle of the cylinder's crank throw relative to cylinder 1's (deg, mod 360)."""
        return self.firing_tdc_deg(cylinder) % 360.0

    def radial_clearance(self, cylinder: int) -> float:
        """m, running clearance of ``cylinder``: normal x factor + ``running_change``, less
        thermal growth.

        Thermal growth: the piston grows by alpha_p dT_p D/2 and the liner by
        alpha_l dT_l D/2 (radial); the clearance changes by their difference.
        Never below 1 um (a seized piston is out of scope).
        """
        c = self.clearance.normal * self.clearance.factors[cylinder - 1] + self.clearance.running_change
        t = self.thermal
        c += (t.alpha_liner * t.liner_temp_rise_K - t.alpha_piston * t.piston_temp_rise_K) * self.bore / 2
        return max(c, 1e-6)

    # -- construction -----------------------------------------------------
    @classmethod
    def from_dict(cls, data, field: str = "engine") -> "Engine":
        return from_mapping(cls, data, field)

    @classmethod
    def load(cls, path: str | Path) -> "Engine":
        """Load and validate an engine YAML file."""
        return cls.from_dict(load_yaml(path), "engine")

    def to_dict(self) -> dict:
        return to_mapping(self)

    def with_overrides(self, overrides: dict[str, object]) -> "Engine":
        """Copy with dotted-path overrides, e.g. ``{"contact.stiffness": 2e10}`` (validated)."""
        eng = self
        for k, v in overrides.items():
            eng = replace_path(eng, k, v)
        # re-run cross-field checks
        return from_mapping(Engine, to_mapping(eng), "engine")

    def with_clearance_factors(self, factors) -> "Engine":
        return self.with_overrides({"clearance.factors": list(map(float, factors))})

    def save(self, path: str | Path, header: str = "") -> Path:
        """Write YAML atomically."""
        import os, tempfile, yaml
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        text = (("# " + header.replace("\n", "\n# ") + "\n") if header else "") + \
            yaml.safe_dump(self.to_dict(), sort_keys=False)
        fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, path)
        return path


DEFAULT_ENGINE_FILE = "toyota_3sfe.yaml"


def engine_file(name: str = DEFAULT_ENGINE_FILE) -> Path:
    """Path of a bundled engine YAML."""
    return Path(str(resources.files("pistonslap") / "data" / "engines" / name))


def default_engine() -> Engine:
    """The seed's Toyota 3S-FE."""
    return Engine.load(engine_file())


def load_engine(path_or_name: str | Path | None = None) -> Engine:
    """Load an engine from a path, a bundled name ("toyota_3sfe"), or the default."""
    if path_or_name is None:
        return default_engine()
    p = Path(path_or_name)
    if not p.exists():
        bundled = engine_file(p.name if p.suffix else p.name + ".yaml")
        if bundled.exists():
            return Engine.load(bundled)
    return Engine.load(p)
