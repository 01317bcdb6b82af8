"""Crank-slider kinematics and the seed's analytic side thrust (Eq. 1).

Frame (shared with :mod:`pistonslap.fe_block.interface`): x lateral with
+x = major thrust side, y up the cylinder axis with y = 0 on the crank axis.
The crank turns counter-clockwise about +z, so with cylinder-local crank
angle theta (0 = TDC) the crank pin is at ``R (-sin theta, cos theta)``;
during the expansion stroke (0 < theta < 180 deg) the rod then pushes the
piston to +x, the major thrust side.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SliderState:
    """Positions (m) and velocities (m/s, rad/s) of one crank-slider with a centred piston."""
    crank_pin: np.ndarray       #: (2,)
    crank_pin_vel: np.ndarray   #: (2,)
    piston_pin: np.ndarray      #: (2,)
    piston_pin_vel: np.ndarray  #: (2,)
    rod_angle: float            #: rad, direction big end -> small end, from +x
    rod_omega: float            #: rad/s


def slider_state(theta_rad: float, omega: float, crank_radius: float, rod_length: float,
                 pin_offset: float = 0.0) -> SliderState:
    """Exact kinematics for a piston held on the bore axis (pin at x = ``pin_offset``)."""
    R, l, e = crank_radius, rod_length, pin_offset
    c = np.array([-R * np.sin(theta_rad), R * np.cos(theta_rad)])
    vc = omega * np.array([-c[1], c[0]])
    dx = e - c[0]
    dy = np.sqrt(l * l - dx * dx)
    p = np.array([e, c[1] + dy])
    vpy = vc[1] + dx * vc[0] / dy           # from (p - c).(v_p - v_c) = 0 with v_px = 0
    vp = np.array([0.0, vpy])
    rel_v = vp - vc
    w_rod = (dx * rel_v[1] - dy * rel_v[0]) / (l * l)
    return SliderState(c, vc, p, vp, float(np.arctan2(dy, dx)), float(w_rod))


def piston_pin_height(theta_rad, crank_radius: float, rod_length: float, pin_offset: float = 0.0):
    """y (m) of the piston pin for cylinder-local crank angle(s) ``theta_rad``."""
    th = np.asarray(theta_rad, dtype=float)
    dx = pin_offset + crank_radius * np.sin(th)
    return crank_radius * np.cos(th) + np.sqrt(rod_length ** 2 - dx ** 2)


def reciprocating_mass_eq1(engine) -> float:
    """kg, the seed's m_p: piston + pin + 1/3 of the rod (Eq. 1)."""
    return engine.piston.total_mass + engine.conrod.mass / 3.0


def side_thrust_eq1(engine, crank_deg, gas_force, speed_rpm, mass=None):
    """Seed Eq. (1): lateral force of the rod on the piston (N, +x = major thrust side).

    Parameters
    ----------
    engine : Engine
    crank_deg : array_like, deg
        Cylinder-local crank angle theta (0 = this cylinder's firing TDC).
    gas_force : array_like, N
        Net gas force on the piston crown (positive pushes the piston down),
        same shape as ``crank_deg``.
    speed_rpm : float
    mass : float, optional
        Reciprocating mass m_p (kg); default piston + pin + rod/3 as the seed.

    Returns
    -------
    ndarray, N
        ``F_y11 = (F_g - m_p R w^2 (cos th + lam cos 2th)) lam sin th / sqrt(1 - (lam sin th)^2)``.
    """
    th = np.deg2rad(np.asarray(crank_deg, dtype=float))
    R = engine.crank_radius
    lam = engine.rod_ratio
    w = speed_rpm * np.pi / 30.0
    m = reciprocating_mass_eq1(engine) if mass is None else mass
    f_inertia = m * R * w * w * (np.cos(th) + lam * np.cos(2 * th))
    s = lam * np.sin(th)
    return (np.asarray(gas_force, dtype=float) - f_inertia) * s / np.sqrt(1.0 - s * s)


def skirt_heights_at_tdc(engine) -> tuple[float, float]:
    """(y_top, y_bottom) in m of the skirt top/bottom contact lines with the piston at TDC."""
    y_pin = float(piston_pin_height(0.0, engine.crank_radius, engine.conrod.length,
                                    engine.piston.pin_offset))
    return (y_pin + engine.piston.skirt_top_above_pin, y_pin + engine.piston.skirt_bottom_above_pin)
