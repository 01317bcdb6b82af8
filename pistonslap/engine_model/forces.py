"""Piston-skirt / liner force law: cubic-step oil film (seed Eq. 3, Fig. 16) plus Hertz contact (Eq. 4-5).

One law serves all 4 contact points of every piston. It is a function of the
lateral *gap* g (m) between a skirt point and the liner wall (g > 0: open,
g < 0: the surfaces overlap by d = -g) and the gap rate g' (m/s, > 0 opening):

* film (ring + oil, seed Eq. 3): ``F_o = s(g) (k_f u + c_f u')`` with
  ``u = g_engage - g`` the compression of a spring of free length
  ``g_engage`` fixed to the block, and ``s(g)`` the cubic step of Fig. 16:
  1 for ``g <= g_full``, 0 for ``g >= g_engage``. The spring keeps being
  compressed after dry contact, as in the seed.
* Hertz contact (Eq. 4-5): ``F_c = k (1 - a tanh(2.5 v / v_eps)) d^1.5`` with
  ``a = (1 - e^2)/(1 + e^2)`` and d = max(-g, 0). Eq. 5 calls v the
  "penetration velocity"; here it is the normal relative velocity g' with
  the sign that makes the law dissipative (stiffer while the surfaces close,
  softer while they separate). For fast impacts the loading/unloading
  stiffness ratio (1 + a)/(1 - a) = 1/e^2 gives exactly restitution e.

Both are stateless, so they can run as Exudyn symbolic (compiled) user
functions. :func:`skirt_force` is the plain-numpy reference;
:func:`symbolic_connector_function` / :func:`python_connector_function`
build the ``springForceUserFunction`` of an
``ObjectConnectorCartesianSpringDamper`` whose x displacement is the gap.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ForceLawParams:
    """Parameters of the skirt force law (SI)."""
    film_stiffness: float       #: N/m
    film_damping: float         #: N s/m
    engage_gap: float           #: m, film starts acting below this gap
    full_gap: float             #: m, film fully on at or below this gap
    contact_stiffness: float    #: N/m^1.5
    restitution: float          #: coefficient of restitution e
    v_eps: float                #: m/s

    @classmethod
    def from_engine(cls, engine) -> "ForceLawParams":
        f, c = engine.film, engine.contact
        return cls(f.stiffness, f.damping, f.engage_gap, f.full_gap,
                   c.stiffness, c.restitution, c.v_eps)

    @property
    def restitution_factor(self) -> float:
        """a = (1 - e^2) / (1 + e^2) of Eq. 5."""
        e2 = self.restitution ** 2
        return (1.0 - e2) / (1.0 + e2)


def cubic_step(x, x0, h0, x1, h1):
    """Cubic step (seed Fig. 16): h0 for x <= x0, h1 for x >= x1, C1-smooth between.

    Works on scalars and arrays (x1 > x0).
    """
    s = np.clip((np.asarray(x, dtype=float) - x0) / (x1 - x0), 0.0, 1.0)
    return h0 + (h1 - h0) * s * s * (3.0 - 2.0 * s)


def skirt_force(gap, gap_rate, p: ForceLawParams):
    """Reference force law.

    Parameters
    ----------
    gap : array_like, m
        Lateral gap skirt point to wall (negative = overlap).
    gap_rate : array_like, m/s
        d gap / dt (positive = opening).
    p : ForceLawParams

    Returns
    -------
    film, contact : ndarray (same shape as ``gap``), N
        Force pushing the piston away from the wall (positive = repulsive).
    """
    g = np.asarray(gap, dtype=float)
    gd = np.asarray(gap_rate, dtype=float)
    blend = 1.0 - cubic_step(g, p.full_gap, 0.0, p.engage_gap, 1.0)
    film = blend * (p.film_stiffness * (p.engage_gap - g) - p.film_damping * gd)
    d = np.maximum(-g, 0.0)
    kfac = 1.0 - p.restitution_factor * np.tanh(2.5 * gd / p.v_eps)
    contact = p.contact_stiffness * kfac * d * np.sqrt(d)
    return film, contact


# -- Exudyn user functions ---------------------------------------------------
# The connector is ordered so that displacement[0] (= p1 - p0 - offset, x) is
# the gap: for a major-side point marker0 = skirt and marker1 = wall, for a
# minor-side point marker0 = wall and marker1 = skirt. A positive (repulsive)
# force pushes marker1 to +x; Exudyn applies the returned vector f as -f on
# marker1 and +f on marker0, hence the minus sign.

def python_connector_function(p: ForceLawParams):
    """Plain-Python ``springForceUserFunction`` (the reference path)."""
    kf, cf, ge, gf = p.film_stiffness, p.film_damping, p.engage_gap, p.full_gap
    kc, a, ve = p.contact_stiffness, p.restitution_factor, p.v_eps
    inv = 1.0 / (ge - gf)

    def uf(mbs, t, itemNumber, displacement, velocity, stiffness, damping, offset):
        g = displacement[0]
        gd = velocity[0]
        f = 0.0
        if g < ge:
            s = (g - gf) * inv
            s = 0.0 if s < 0.0 else s
            f = (1.0 - s * s * (3.0 - 2.0 * s)) * (kf * (ge - g) - cf * gd)
        if g < 0.0:
            d = -g
            f += kc * (1.0 - a * math.tanh(2.5 * gd / ve)) * d * math.sqrt(d)
        return [-f, 0.0, 0.0]
    return uf


def _symbolic_source(p: ForceLawParams):
    """The law written with ``exudyn.symbolic`` operations (recorded into an expression tree)."""
    import exudyn as exu
    esym = exu.symbolic
    kf, cf, ge, gf = p.film_stiffness, p.film_damping, p.engage_gap, p.full_gap
    kc, a, ve = p.contact_stiffness, p.restitution_factor, p.v_eps
    inv = 1.0 / (ge - gf)

    def springForceUserFunction(mbs, t, itemNumber, displacement, velocity, stiffness, damping, offset):
        g = displacement[0]
        gd = velocity[0]
        s = esym.min(esym.max((g - gf) * inv, 0.0), 1.0)
        film = (1.0 - s * s * (3.0 - 2.0 * s)) * (kf * (ge - g) - cf * gd)
        d = esym.max(-g, 0.0)
        contact = kc * (1.0 - a * esym.tanh(2.5 * gd / ve)) * d * esym.sqrt(d)
        f = film + contact
        return [-f, 0.0 * f, 0.0 * f]
    return springForceUserFunction


def symbolic_connector_function(mbs, p: ForceLawParams):
    """Compiled (Exudyn symbolic) ``springForceUserFunction``; keep the returned object alive."""
    from exudyn.advancedUtilities import CreateSymbolicUserFunction
    return CreateSymbolicUserFunction(mbs, _symbolic_source(p), "springForceUserFunction",
                                      itemTypeName="ObjectConnectorCartesianSpringDamper")


# -- coordinate connectors (rigid block) --------------------------------------
# With a rigid block the walls do not move, and the lateral position of a skirt
# line at height l_y above the piston's centre of gravity is, for small tilt,
# a linear combination of the piston node's coordinates: u = x - l_y phi
# (error l_x phi^2 / 2: 0.02 um at the ~1 mrad of normal clearance, ~1 um at
# the 7-12 mrad a 3x-6x worn bore reaches, which moves peak forces by < 2%;
# tests/test_engine_forcelaw.py). Both points of a line (major and minor
# side) see the same u: gap_major = c - u, gap_minor = c + u. So one
# ObjectConnectorCoordinateSpringDamperExt per skirt line (factor1 = 1 on x,
# factor0 = l_y on phi, offset = clearance c) carries both points' laws and
# returns F_major - F_minor: 2 cheap scalar elements per piston instead of 4
# Cartesian connectors.

def python_pair_function(p: ForceLawParams):
    """Plain-Python ``springForceUserFunction`` of a skirt line (major + minor point).

    ``displacement`` = u (m), ``velocity`` = du/dt, ``offset`` = clearance c;
    returns F_major(c - u) - F_minor(c + u) (Exudyn applies -f on x, +f l_y on phi).
    """
    law = python_connector_function(p)

    def uf(mbs, t, itemNumber, displacement, velocity, stiffness, damping, offset, velocityOffset,
           dynamicFrictionForce, staticFrictionOffsetForce, exponentialDecayStatic,
           viscousFrictionFactor, frictionProportionalZone):
        f_major = -law(mbs, t, itemNumber, [offset - displacement, 0, 0], [-velocity, 0, 0], None, None, None)[0]
        f_minor = -law(mbs, t, itemNumber, [offset + displacement, 0, 0], [velocity, 0, 0], None, None, None)[0]
        return f_major - f_minor
    return uf


def symbolic_pair_function(mbs, p: ForceLawParams):
    """Compiled (symbolic) version of :func:`python_pair_function`; keep the result alive."""
    import exudyn as exu
    from exudyn.advancedUtilities import CreateSymbolicUserFunction
    esym = exu.symbolic
    kf, cf, ge, gf = p.film_stiffness, p.film_damping, p.engage_gap, p.full_gap
    kc, a, ve = p.contact_stiffness, p.restitution_factor, p.v_eps
    inv = 1.0 / (ge - gf)

    def law(g, gd):
        s = esym.min(esym.max((g - gf) * inv, 0.0), 1.0)
        film = (1.0 - s * s * (3.0 - 2.0 * s)) * (kf * (ge - g) - cf * gd)
        d = esym.max(-g, 0.0)
        return film + kc * (1.0 - a * esym.tanh(2.5 * gd / ve)) * d * esym.sqrt(d)

    def springForceUserFunction(mbs, t, itemNumber, displacement, velocity, stiffness, damping, offset,
                                velocityOffset, dynamicFrictionForce, staticFrictionOffsetForce,
                                exponentialDecayStatic, viscousFrictionFactor, frictionProportionalZone):
        return law(offset - displacement, -velocity) - law(offset + displacement, velocity)
    return CreateSymbolicUserFunction(mbs, springForceUserFunction, "springForceUserFunction",
                                      itemTypeName="ObjectConnectorCoordinateSpringDamperExt")
