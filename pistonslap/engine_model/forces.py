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


# -- one generalized force per piston (rigid block) ---------------------------
# With a rigid block the walls do not move, so the 4 skirt forces of a piston
# can be one ObjectGenericODE2 on the piston node (x, y, phi at its centre of
# gravity): 1 force element per piston instead of 4 connectors, which cuts
# the Newton residual and Jacobian cost. The law and geometry are the same.

@dataclass(frozen=True)
class SkirtPoint:
    """A skirt contact point: position relative to the piston's centre of gravity (m), wall side and x."""
    lx: float
    ly: float
    side: float     #: +1 major (+x wall), -1 minor
    wall_x: float   #: m, x of the wall


def _point_kinematics(q, qt, ref, pt, cos, sin):
    x, phi = ref[0] + q[0], ref[2] + q[2]
    c, s = cos(phi), sin(phi)
    sx = x + c * pt.lx - s * pt.ly
    svx = qt[0] - qt[2] * (s * pt.lx + c * pt.ly)
    gap = pt.side * (pt.wall_x - sx)
    rate = -pt.side * svx
    arm = -(s * pt.lx + c * pt.ly)      # d sx / d phi
    return gap, rate, arm


def python_piston_force_function(p: ForceLawParams, points, ref):
    """Plain-Python ``forceUserFunction`` of an ObjectGenericODE2 on one piston node: [Fx, Fy, Mz]."""
    law = python_connector_function(p)
    pts = tuple(points)
    ref = tuple(float(v) for v in ref)

    def uf(mbs, t, itemNumber, q, q_t):
        fx = 0.0
        mz = 0.0
        for pt in pts:
            gap, rate, arm = _point_kinematics(q, q_t, ref, pt, math.cos, math.sin)
            f = -law(None, t, itemNumber, [gap, 0, 0], [rate, 0, 0], None, None, None)[0]
            fpx = -pt.side * f                  # repulsive: pushes the piston away from its wall
            fx += fpx
            mz += fpx * arm
        return [fx, 0.0, mz]
    return uf


def _symbolic_piston_source(p: ForceLawParams, points, ref):
    import exudyn as exu
    esym = exu.symbolic
    kf, cf, ge, gf = p.film_stiffness, p.film_damping, p.engage_gap, p.full_gap
    kc, a, ve = p.contact_stiffness, p.restitution_factor, p.v_eps
    inv = 1.0 / (ge - gf)
    pts = tuple(points)
    ref = tuple(float(v) for v in ref)

    def forceUserFunction(mbs, t, itemNumber, q, q_t):
        fx = 0.0 * q[0]
        mz = 0.0 * q[0]
        for pt in pts:
            gap, rate, arm = _point_kinematics(q, q_t, ref, pt, esym.cos, esym.sin)
            s = esym.min(esym.max((gap - gf) * inv, 0.0), 1.0)
            film = (1.0 - s * s * (3.0 - 2.0 * s)) * (kf * (ge - gap) - cf * rate)
            d = esym.max(-gap, 0.0)
            contact = kc * (1.0 - a * esym.tanh(2.5 * rate / ve)) * d * esym.sqrt(d)
            fpx = -pt.side * (film + contact)
            fx = fx + fpx
            mz = mz + fpx * arm
        return [fx, 0.0 * fx, mz]
    return forceUserFunction


def symbolic_piston_force_function(mbs, p: ForceLawParams, points, ref):
    """Compiled (symbolic) version of :func:`python_piston_force_function`; keep the result alive."""
    from exudyn.advancedUtilities import CreateSymbolicUserFunction
    return CreateSymbolicUserFunction(mbs, _symbolic_piston_source(p, points, ref), "forceUserFunction",
                                      itemTypeName="ObjectGenericODE2")
