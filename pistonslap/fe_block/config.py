"""Block configuration: geometry, mesh, material, reduction, damping, sensors.

Loaded from YAML (``pistonslap/data/blocks/*.yaml``) with
:func:`load_block_config`; every field is validated. Lengths in m, moduli
in Pa, density in kg/m^3, frequencies in Hz.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ..config import (ConfigError, check_choice, check_positive, check_range, from_mapping,
                      load_yaml, to_mapping)

DATA_DIR = Path(__file__).resolve().parents[1] / "data" / "blocks"


@dataclass(frozen=True)
class BlockGeometry:
    """Parametric in-line block (global engine frame, see :mod:`.interface`).

    Heights are y values (0 on the crank axis). The block spans the
    cylinders plus ``end_wall`` beyond the outer bulkheads.
    """
    liner_thickness: float = 0.007      # wall between bore and water jacket
    jacket_width: float = 0.008         # water-jacket gap around the liners
    side_wall_thickness: float = 0.006  # outer wall of the jacket and skirt
    deck_thickness: float = 0.012
    floor_thickness: float = 0.010      # jacket floor above the crankcase
    bulkhead_thickness: float = 0.018   # main-bearing bulkheads (z direction)
    end_wall: float = 0.004             # extra length beyond the end bulkheads
    deck_height: float = 0.218          # top of block
    jacket_bottom: float = 0.120        # y of jacket floor (top of floor slab)
    skirt_bottom: float = -0.035        # y of the skirt's lower edge (pan rail)
    liner_extension: float = 0.025      # liner below the floor into the crankcase
    bearing_radius: float = 0.032       # main-bearing bore in the bulkheads
    foot_size: float = 0.04             # square mounting pads (x and z)
    foot_height: float = 0.015

    def __post_init__(self):
        for name in ("liner_thickness", "jacket_width", "side_wall_thickness", "deck_thickness",
                     "floor_thickness", "bulkhead_thickness", "end_wall", "deck_height",
                     "liner_extension", "bearing_radius", "foot_size", "foot_height"):
            check_positive(name, getattr(self, name))
        check_range("jacket_bottom", self.jacket_bottom, 0.0, self.deck_height - self.deck_thickness,
                    lo_open=True, hi_open=True)
        check_range("skirt_bottom", self.skirt_bottom, None, self.jacket_bottom - self.floor_thickness
                    - self.liner_extension, hi_open=True)


@dataclass(frozen=True)
class BlockMesh:
    """Tetrahedral mesh sizes (m) and element order."""
    maxh: float = 0.04           # global size (the seed: 40 mm)
    maxh_bore: float = 0.012     # on the bore faces
    maxh_sensor: float = 0.010   # around each accelerometer
    order: int = 2
    grading: float = 0.3         # netgen size grading (0..1; larger = coarser away from small features)

    def __post_init__(self):
        check_range("grading", self.grading, 0.0, 1.0, lo_open=True)
        check_positive("maxh", self.maxh)
        check_positive("maxh_bore", self.maxh_bore)
        check_positive("maxh_sensor", self.maxh_sensor)
        check_choice("order", self.order, (1, 2))


@dataclass(frozen=True)
class Material:
    """Grey cast iron by default."""
    youngs_modulus: float = 1.15e11
    poissons_ratio: float = 0.26
    density: float = 7200.0

    def __post_init__(self):
        check_positive("youngs_modulus", self.youngs_modulus)
        check_range("poissons_ratio", self.poissons_ratio, 0.0, 0.5, hi_open=True)
        check_positive("density", self.density)


@dataclass(frozen=True)
class Reduction:
    """Craig-Bampton settings."""
    # keep fixed-interface modes up to this frequency; measured: 8 kHz leaves up to 1.7% error
    # on modes below 6.4 kHz, 12 kHz brings it under 0.25% (Craig-Bampton wants ~2x the band)
    cutoff_hz: float = 12000.0
    patch_radius: float = 0.008  # rigid interface patch radius on the bore (m)
    max_modes: int = 400
    #: "xyz": patch nodes move rigidly with the patch; "x": they share only the x
    #: (contact-normal) displacement, y/z follow the centre node (stiffens thin walls less)
    patch_ties: str = "xyz"
    #: one residual (correction) vector per patch DOF on top of the modes; they fix
    #: FRF valleys near the cutoff but add 3 coordinates per patch (cost per cycle)
    correction_vectors: bool = True

    def __post_init__(self):
        check_choice("patch_ties", self.patch_ties, ("xyz", "x"))
        check_positive("cutoff_hz", self.cutoff_hz)
        check_positive("patch_radius", self.patch_radius)
        check_range("max_modes", self.max_modes, 1)


@dataclass(frozen=True)
class Damping:
    """``model='modal'``: ratio ``zeta`` on every mode of the reduced block;
    ``'rayleigh'``: alpha*M + beta*K fitted to ``zeta`` at ``band_hz``."""
    model: str = "modal"
    zeta: float = 0.015
    band_hz: tuple[float, float] = (400.0, 6400.0)

    def __post_init__(self):
        check_choice("model", self.model, ("modal", "rayleigh"))
        check_range("zeta", self.zeta, 0.0, 1.0, hi_open=True)
        if not 0 < self.band_hz[0] < self.band_hz[1]:
            raise ConfigError("band_hz", list(self.band_hz), "0 < f1 < f2")


@dataclass(frozen=True)
class Accelerometer:
    """An accelerometer at the outer-surface node nearest ``position`` (m),
    measuring along ``axis`` (unit vector, normally the outward normal)."""
    name: str
    position: tuple[float, float, float]
    axis: tuple[float, float, float] = (1.0, 0.0, 0.0)

    def __post_init__(self):
        if not self.name:
            raise ConfigError("name", self.name, "a non-empty channel name")
        n = sum(a * a for a in self.axis) ** 0.5
        if n == 0:
            raise ConfigError("axis", list(self.axis), "a non-zero vector")


def _default_sensors():
    # seed Fig. 2: outer side wall, cylinder 1, major thrust side, about mid-skirt height
    return (Accelerometer("accel", (0.08, 0.17, 0.0), (1.0, 0.0, 0.0)),)


@dataclass(frozen=True)
class BlockConfig:
    """Everything that defines a reduced block (besides the engine's bore layout)."""
    name: str = "block"
    description: str = ""
    geometry: BlockGeometry = field(default_factory=BlockGeometry)
    mesh: BlockMesh = field(default_factory=BlockMesh)
    material: Material = field(default_factory=Material)
    reduction: Reduction = field(default_factory=Reduction)
    damping: Damping = field(default_factory=Damping)
    accelerometers: tuple[Accelerometer, ...] = field(default_factory=_default_sensors)

    def __post_init__(self):
        names = [a.name for a in self.accelerometers]
        if len(set(names)) != len(names):
            raise ConfigError("accelerometers", names, "unique channel names")


def block_yaml_path(path_or_name: str | Path) -> Path:
    """The YAML file of a block path or bundled name (a bare name looks in ``pistonslap/data/blocks``)."""
    p = Path(path_or_name)
    if not p.suffix and not p.exists():
        p = DATA_DIR / f"{path_or_name}.yaml"
    return p


def load_block_config(path_or_name: str | Path) -> BlockConfig:
    """Load a block YAML file; a bare name looks in ``pistonslap/data/blocks``."""
    return from_mapping(BlockConfig, load_yaml(block_yaml_path(path_or_name)), "block")


def block_config_mapping(cfg: BlockConfig) -> dict:
    return to_mapping(cfg)
