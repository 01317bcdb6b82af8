"""The contract between the engine model and a block (rigid or flexible).

Global Exudyn frame (shared with :mod:`pistonslap.engine_model`):
x lateral (thrust) direction, +x = MAJOR thrust side; y cylinder axis, up,
y = 0 on the crankshaft axis; z along the crankshaft, cylinder ``i`` (1-based)
at ``z = (i - 1) * cylinder_spacing`` (cylinder 1 at the front).

A block is added to an Exudyn ``MainSystem`` with ``block.add_to_mbs(mbs)``,
which returns :class:`BlockHandles`. The engine model connects each piston
skirt point to ``handles.patch_marker(cyl, point)`` with a Cartesian
spring-damper and uses only the x components (lateral gap and force).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from ..config import ConfigError, check_positive

#: The four contact patches of each piston on its liner.
PATCH_POINTS = ("top_major", "bottom_major", "top_minor", "bottom_minor")


def patch_reference_position(cyl: int, point: str, *, bore: float, cylinder_spacing: float,
                             patch_heights_m: tuple[float, float]) -> np.ndarray:
    """Reference position (3,) in m of contact patch ``point`` of cylinder ``cyl`` (1-based).

    Major patches sit on the +x wall (x = +bore/2), minor on the -x wall
    (x = -bore/2); top/bottom at ``patch_heights_m = (y_top, y_bottom)``
    (the skirt top/bottom heights with the piston at TDC).
    """
    if point not in PATCH_POINTS:
        raise ConfigError("point", point, "one of " + ", ".join(PATCH_POINTS))
    side = 1.0 if point.endswith("major") else -1.0
    y = patch_heights_m[0] if point.startswith("top") else patch_heights_m[1]
    return np.array([side * bore / 2.0, float(y), (cyl - 1) * cylinder_spacing])


@runtime_checkable
class BlockHandles(Protocol):
    """What a block added to an Exudyn system offers to the engine model."""

    def patch_marker(self, cyl: int, point: str) -> tuple[int, np.ndarray]:
        """``(marker_number, reference_position (3,) m)`` of a liner contact patch.

        ``cyl`` is 1-based; ``point`` is one of :data:`PATCH_POINTS`. The
        marker is a position marker usable as a marker of an
        ``ObjectConnectorCartesianSpringDamper``; forces on it load the block.
        """

    def add_sensors(self, mbs, write_period_s: float) -> None:
        """Add the accelerometer sensors (stored internally, every ``write_period_s`` s).

        Call after all items are added and before ``mbs.Assemble()``.
        """

    def accelerations(self, mbs) -> dict[str, np.ndarray]:
        """Acceleration (m/s^2) along each accelerometer's measuring axis, shape (n,) each.

        Sampled at the sensor instants (``write_period_s`` apart); empty for a
        rigid block.
        """


@dataclass
class RigidBlockHandles:
    """Handles of a :class:`RigidBlock`: ground markers, no accelerometers."""

    markers: dict[tuple[int, str], tuple[int, np.ndarray]] = field(default_factory=dict)

    def patch_marker(self, cyl: int, point: str) -> tuple[int, np.ndarray]:
        key = (int(cyl), point)
        if key not in self.markers:
            if point not in PATCH_POINTS:
                raise ConfigError("point", point, "one of " + ", ".join(PATCH_POINTS))
            cyls = sorted({c for c, _ in self.markers})
            raise ConfigError("cyl", cyl, f"one of {cyls}")
        m, ref = self.markers[key]
        return m, ref.copy()

    def add_sensors(self, mbs, write_period_s: float) -> None:
        check_positive("write_period_s", write_period_s)

    def accelerations(self, mbs) -> dict[str, np.ndarray]:
        return {}


class RigidBlock:
    """A rigid block: every contact patch is a ground marker at its reference position.

    Parameters
    ----------
    bore, cylinder_spacing : float
        m.
    n_cylinders : int
    patch_heights_m : (y_top, y_bottom)
        Heights (m, y axis, 0 at the crank axis) of the skirt top and bottom
        with the piston at TDC.
    """

    def __init__(self, bore: float, cylinder_spacing: float, n_cylinders: int = 4,
                 patch_heights_m: tuple[float, float] = (0.2, 0.16)):
        check_positive("bore", bore)
        check_positive("cylinder_spacing", cylinder_spacing)
        if int(n_cylinders) < 1:
            raise ConfigError("n_cylinders", n_cylinders, ">= 1")
        _check_heights(patch_heights_m)
        self.bore = float(bore)
        self.cylinder_spacing = float(cylinder_spacing)
        self.n_cylinders = int(n_cylinders)
        self.patch_heights_m = (float(patch_heights_m[0]), float(patch_heights_m[1]))

    @classmethod
    def from_engine(cls, engine, patch_heights_m: tuple[float, float]) -> "RigidBlock":
        """From an engine dataclass with ``bore``, ``cylinder_spacing``, ``n_cylinders``."""
        return cls(engine.bore, engine.cylinder_spacing, engine.n_cylinders, patch_heights_m)

    def add_to_mbs(self, mbs) -> RigidBlockHandles:
        import exudyn as exu  # noqa: F401  (only to fail early when exudyn is absent)
        import exudyn.itemInterface as eii

        ground = mbs.AddObject(eii.ObjectGround(referencePosition=[0.0, 0.0, 0.0]))
        handles = RigidBlockHandles()
        for cyl in range(1, self.n_cylinders + 1):
            for point in PATCH_POINTS:
                ref = patch_reference_position(cyl, point, bore=self.bore,
                                               cylinder_spacing=self.cylinder_spacing,
                                               patch_heights_m=self.patch_heights_m)
                m = mbs.AddMarker(eii.MarkerBodyPosition(bodyNumber=ground,
                                                         localPosition=ref.tolist()))
                handles.markers[(cyl, point)] = (m, ref)
        return handles


def _check_heights(patch_heights_m) -> None:
    if len(patch_heights_m) != 2:
        raise ConfigError("patch_heights_m", patch_heights_m, "(y_top, y_bottom) in m")
    y_top, y_bottom = patch_heights_m
    if not (y_top > y_bottom):
        raise ConfigError("patch_heights_m", patch_heights_m, "y_top > y_bottom")
