"""Cylinder pressure: polytropic compression/expansion plus Wiebe heat release.

One closed cycle per cylinder, written in the cylinder's *local* crank angle
``phi`` (deg, 0 = its firing TDC, -180 = intake BDC, +180 = expansion BDC):

    dp/dphi = (n - 1)/V * Q dx_b/dphi - n p/V dV/dphi,
    x_b = 1 - exp(-a s^(m+1)),  s = (phi - phi_0)/dphi_burn  (Wiebe),
    n = n_c + (n_e - n_c) x_b  (polytropic index, compression -> expansion).

The closed part runs from intake BDC (p = manifold pressure) to exhaust valve
opening; the cylinder then blows down smoothly to exhaust pressure, and around
gas-exchange TDC (valve overlap) the pressure passes smoothly from exhaust to
manifold pressure (quintic smooth steps, so the force the mechanics sees has a
continuous slope everywhere).

How the load enters: the trapped charge is proportional to the manifold
pressure ``p_man`` and the heat release ``Q`` to the charge (fuel energy times
``heat_release_fraction``), and the equation is linear in ``p_man`` and ``Q``.
So the pressure is ``p = p_man (A + q B) + p_exh E`` with shapes ``A, B, E``
that depend only on geometry, speed and timing, and ``p_man`` follows in one
step from ``IMEP_net - FMEP = BMEP = 4 pi T / V_d`` (no iteration).

Speed/load/ignition: see :class:`pistonslap.engine_model.engine.Combustion`.
Crank angle convention of the whole package: 0 = firing TDC of cylinder 1,
720 deg per cycle; cylinder ``c`` is phased by ``engine.firing_tdc_deg(c)``.
"""
from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from ..config import ConfigError, PistonslapError, check_range
from .engine import Combustion, Engine

#: J/kg, lower heating value of gasoline
FUEL_LHV = 44.0e6
#: stoichiometric air/fuel mass ratio of gasoline (the 3S-FE runs closed-loop lambda = 1)
STOICH_AFR = 14.7
#: J/(kg K), gas constant of air
R_AIR = 287.0
#: reference operating point of the speed/load terms in Combustion
REF_SPEED_RPM = 2000.0
REF_LOAD_NM = 80.0
#: Pa, pressure under the piston (crankcase), for the net gas force on the crown
CRANKCASE_PRESSURE_Pa = 1.0e5
#: crank-angle step (deg) of the internal solution; outputs are interpolated from it
_MODEL_STEP_DEG = 0.1


# ------------------------------------------------------------ geometry ---

def cylinder_volume(engine: Engine, local_deg) -> np.ndarray:
    """Cylinder volume (m^3) at local crank angle ``local_deg`` (deg, 0 = that cylinder's TDC).

    Slider-crank kinematics without pin offset: piston travel from TDC
    ``x = R (1 - cos phi) + l (1 - sqrt(1 - (R/l)^2 sin^2 phi))``.
    """
    phi = np.radians(np.asarray(local_deg, dtype=float))
    R, lam = engine.crank_radius, engine.rod_ratio
    l = engine.conrod.length
    x = R * (1 - np.cos(phi)) + l * (1 - np.sqrt(1 - (lam * np.sin(phi)) ** 2))
    return engine.clearance_volume + engine.piston_area * x


def _smoothstep(u):
    """Quintic smooth step 0 -> 1 on u in [0, 1] (C2 at both ends)."""
    u = np.clip(u, 0.0, 1.0)
    return u * u * u * (u * (6 * u - 15) + 10)


# ------------------------------------------------------- operating point ---

def _check_operating_point(speed_rpm, load_Nm):
    check_range("speed_rpm", speed_rpm, 0, 12000, lo_open=True)
    check_range("load_Nm", load_Nm, 0, 2000)


def ignition_deg_btdc(comb: Combustion, speed_rpm: float, load_Nm: float) -> float:
    """Spark advance (deg BTDC) at an operating point, including ``ignition_offset_deg``."""
    return (comb.ignition_deg_btdc + comb.ignition_per_krpm * (speed_rpm - REF_SPEED_RPM) / 1000
            + comb.ignition_per_100Nm * (load_Nm - REF_LOAD_NM) / 100 + comb.ignition_offset_deg)


def burn_duration_deg(comb: Combustion, speed_rpm: float, load_Nm: float) -> float:
    """Wiebe burn duration (deg) at an operating point."""
    d = (comb.burn_duration_deg + comb.burn_per_krpm * (speed_rpm - REF_SPEED_RPM) / 1000
         + comb.burn_per_100Nm * (load_Nm - REF_LOAD_NM) / 100)
    if d < 5.0:
        raise ConfigError("combustion.burn_duration_deg", round(d, 3),
                          f">= 5 deg at {speed_rpm:g} rpm, {load_Nm:g} N m (check burn_per_krpm/burn_per_100Nm)")
    return d


def fmep_Pa(comb: Combustion, speed_rpm: float) -> float:
    """Mechanical friction mean effective pressure (Pa) at ``speed_rpm``; never below 0."""
    return max(0.0, comb.fmep_Pa + comb.fmep_per_krpm * (speed_rpm - REF_SPEED_RPM) / 1000)


def bmep_Pa(engine: Engine, load_Nm: float) -> float:
    """Brake mean effective pressure (Pa) of brake torque ``load_Nm``: 4 pi T / V_d."""
    return 4 * math.pi * load_Nm / engine.displacement


# ------------------------------------------------------ the local model ---

@dataclass(frozen=True)
class _Shapes:
    """One cylinder's cycle on the local grid: p = p_man (A + q (1 + eps) B) + p_exh E."""
    phi: np.ndarray          # (m,) local crank deg, uniform on [-360, 360)
    A: np.ndarray            # per unit manifold pressure, motored
    B: np.ndarray            # per J of heat release
    E: np.ndarray            # per unit exhaust pressure
    A_motored: np.ndarray    # per unit manifold pressure, no combustion (index n_c throughout)
    q: float                 # J of heat release per Pa of manifold pressure
    p_man: float             # Pa, solved manifold pressure
    p_exh: float
    ignition_deg_btdc: float
    burn_duration_deg: float
    burn_start_deg: float    # local deg of the start of the Wiebe burn
    fmep: float
    dV: np.ndarray           # (m,) volume increments for the work integral, per step i -> i+1


def _shapes(engine: Engine, comb: Combustion, speed_rpm: float, load_Nm: float,
            step_deg: float = _MODEL_STEP_DEG) -> _Shapes:
    m = int(round(720.0 / step_deg))
    phi = -360.0 + step_deg * np.arange(m + 1)        # closed grid incl. +360 for integrals
    V = cylinder_volume(engine, phi)
    ign = ignition_deg_btdc(comb, speed_rpm, load_Nm)
    dur = burn_duration_deg(comb, speed_rpm, load_Nm)
    th0 = -ign + comb.ignition_delay_deg
    s = np.clip((phi - th0) / dur, 0.0, None)
    xb = 1.0 - np.exp(-comb.wiebe_a * s ** (comb.wiebe_m + 1.0))
    n = comb.polytropic_compression + (comb.polytropic_expansion - comb.polytropic_compression) * xb

    # closed part: from intake BDC (-180) to expansion BDC (+180), integrating factor
    i0 = int(round(180.0 / step_deg))                  # index of phi = -180
    i1 = int(round(540.0 / step_deg))                  # index of phi = +180
    Vc, nc, xc = V[i0:i1 + 1], n[i0:i1 + 1], xb[i0:i1 + 1]
    nmid = 0.5 * (nc[1:] + nc[:-1])
    lnph = np.concatenate(([0.0], -np.cumsum(nmid * np.diff(np.log(Vc)))))
    ph = np.exp(lnph)                                  # homogeneous solution, p(-180) = 1
    ph_mot = (Vc[0] / Vc) ** comb.polytropic_compression   # motored: p V^n_c = const
    g = (nc - 1.0) / (Vc * ph)
    Bc = ph * np.concatenate(([0.0], np.cumsum(0.5 * (g[1:] + g[:-1]) * np.diff(xc))))

    # extend past expansion BDC at the BDC value (only used under the blowdown blend)
    A = np.empty_like(phi); B = np.zeros_like(phi); E = np.zeros_like(phi); Am = np.empty_like(phi)
    A[i0:i1 + 1] = ph; B[i0:i1 + 1] = Bc; Am[i0:i1 + 1] = ph_mot
    A[i1 + 1:] = ph[-1]; B[i1 + 1:] = Bc[-1]; Am[i1 + 1:] = ph_mot[-1]
    A[:i0] = 1.0                                      # intake stroke at manifold pressure
    Am[:i0] = 1.0
    # blowdown: closed-cycle pressure -> exhaust pressure after EVO
    w = _smoothstep((phi - comb.evo_deg_atdc) / comb.blowdown_deg)
    post = phi >= comb.evo_deg_atdc
    A[post] *= 1 - w[post]; B[post] *= 1 - w[post]; E[post] = w[post]; Am[post] *= 1 - w[post]
    # valve overlap around gas-exchange TDC (+-360): exhaust -> manifold pressure
    ov = comb.valve_overlap_deg
    if ov > 0:
        u = np.where(phi < 0, (phi + 360.0 + ov / 2) / ov, (phi - 360.0 + ov / 2) / ov)
        sw = _smoothstep(u)
        lo = phi < -360.0 + ov / 2
        hi = phi >= 360.0 - ov / 2
        A[lo] = sw[lo]; E[lo] = 1 - sw[lo]
        A[hi] = sw[hi]; E[hi] = 1 - sw[hi]; B[hi] = 0.0
        Am[lo] = sw[lo]; Am[hi] = sw[hi]
    else:
        hi = phi >= 360.0
        A[hi] = 1.0; E[hi] = 0.0; B[hi] = 0.0; Am[hi] = 1.0

    # heat release per Pa of manifold pressure: stoichiometric charge at BDC
    v_bdc = float(cylinder_volume(engine, 180.0))
    q = comb.heat_release_fraction * FUEL_LHV / STOICH_AFR * v_bdc / (R_AIR * comb.charge_temperature_K)

    dV = np.diff(V)
    def work(f):                                       # closed integral of f dV over 720 deg
        return float(np.sum(0.5 * (f[1:] + f[:-1]) * dV))
    Vs = engine.swept_volume
    imep_A, imep_B, imep_E = work(A) / Vs, work(B) / Vs, work(E) / Vs
    fm = fmep_Pa(comb, speed_rpm)
    target = bmep_Pa(engine, load_Nm) + fm             # net IMEP the load needs
    p_exh = comb.exhaust_pressure_Pa
    denom = imep_A + q * imep_B
    p_man = (target - p_exh * imep_E) / denom
    p_min = 0.1e5
    if not (p_min <= p_man <= comb.max_intake_pressure_Pa):
        tmax = ((comb.max_intake_pressure_Pa * denom + p_exh * imep_E - fm) * engine.displacement / (4 * math.pi))
        tmin = max(0.0, (p_min * denom + p_exh * imep_E - fm) * engine.displacement / (4 * math.pi))
        raise PistonslapError(
            f"load_Nm: got {load_Nm!r}; allowed: {tmin:.1f} .. {tmax:.1f} N m at {speed_rpm:g} rpm "
            f"(needs manifold pressure {p_man / 1e5:.3f} bar; the model allows "
            f"{p_min / 1e5:g} .. {comb.max_intake_pressure_Pa / 1e5:g} bar, combustion.max_intake_pressure_Pa)")
    return _Shapes(phi=phi[:-1], A=A[:-1], B=B[:-1], E=E[:-1], A_motored=Am[:-1], q=q, p_man=float(p_man), p_exh=p_exh,
                   ignition_deg_btdc=ign, burn_duration_deg=dur, burn_start_deg=th0, fmep=fm,
                   dV=dV)


def _peak_sensitivity(sh: _Shapes) -> float:
    """d ln(peak pressure) / d ln(heat release) at the operating point."""
    base = sh.p_man * sh.A + sh.p_exh * sh.E
    Q = sh.q * sh.p_man
    d = 0.01
    hi = np.max(base + Q * (1 + d) * sh.B)
    lo = np.max(base + Q * (1 - d) * sh.B)
    return float(np.log(hi / lo) / np.log((1 + d) / (1 - d)))


# ---------------------------------------------------------------- trace ---

@dataclass(frozen=True)
class PressureTrace:
    """Cylinder pressures over ``n_cycles`` consecutive engine cycles.

    Attributes
    ----------
    crank_deg : ndarray (n,)
        Uniform grid on [0, 720) deg, 0 = firing TDC of cylinder 1.
    p : ndarray (n_cycles, n_cylinders, n)
        Absolute pressure, Pa. Row ``k`` covers absolute crank angles
        ``720 k + crank_deg``; ``p[:, c].reshape(-1)`` is one continuous
        series and the whole set repeats periodically after ``n_cycles``.
    heat_release_J : ndarray (n_cycles, n_cylinders)
        Heat release of combustion event ``e`` of each cylinder (the one whose
        firing TDC is at ``720 e + firing_tdc_deg[c]``; events straddling the
        end wrap periodically). 0 for a misfiring cylinder.
    firing_tdc_deg : ndarray (n_cylinders,)
    intake_pressure_Pa, ignition_deg_btdc, burn_duration_deg, fmep_Pa : float
        The operating point as the model solved it.

    The gas force on a piston crown is ``(p - CRANKCASE_PRESSURE_Pa) * engine.piston_area``
    (N, along the cylinder axis towards the crank).
    """
    crank_deg: np.ndarray
    p: np.ndarray
    heat_release_J: np.ndarray
    firing_tdc_deg: np.ndarray
    speed_rpm: float
    load_Nm: float
    intake_pressure_Pa: float
    ignition_deg_btdc: float
    burn_duration_deg: float
    fmep_Pa: float
    misfire: tuple[int, ...]
    seed: int
    cov_peak_pressure: float
    engine: Engine = dataclasses.field(repr=False)

    @property
    def n_cycles(self) -> int:
        return self.p.shape[0]

    @property
    def n_cylinders(self) -> int:
        return self.p.shape[1]

    @property
    def resolution_deg(self) -> float:
        return float(self.crank_deg[1] - self.crank_deg[0])

    def cylinder(self, cyl: int, cycle: int | None = None) -> np.ndarray:
        """Pressure (Pa) of cylinder ``cyl`` (1-based): shape (n,) for one cycle or (n_cycles*n,) for all."""
        if cycle is None:
            return self.p[:, cyl - 1, :].reshape(-1)
        return self.p[cycle, cyl - 1, :]

    def mean_cycle(self) -> np.ndarray:
        """Cycle-averaged (synchronously averaged) pressure, shape (n_cylinders, n)."""
        return self.p.mean(axis=0)

    def at(self, crank_deg, cycle: int | None = None) -> np.ndarray:
        """Pressures (Pa) of all cylinders at absolute crank angle(s) ``crank_deg`` (deg).

        ``cycle=None``: ``crank_deg`` may run past 720 (cycle ``k`` covers
        [720 k, 720 k + 720), periodic after ``n_cycles``). ``cycle=k``: that
        cycle only, ``crank_deg`` taken modulo 720. Linear interpolation.
        Returns shape ``np.shape(crank_deg) + (n_cylinders,)``. Cost: a few
        numpy calls, ~15 us per scalar call; for scalar calls inside a
        simulation user function use :meth:`periodic_interpolator`.
        """
        th = np.asarray(crank_deg, dtype=float)
        res = self.resolution_deg
        if cycle is None:
            flat = self._flat
        else:
            if not (isinstance(cycle, (int, np.integer)) and 0 <= cycle < self.n_cycles):
                raise ConfigError("cycle", cycle, f"None or a whole number 0..{self.n_cycles - 1}")
            flat = self.p[cycle]
        N = flat.shape[1]
        x = th / res
        i = np.floor(x)
        f = x - i
        i = i.astype(np.int64) % N
        j = (i + 1) % N
        out = flat[:, i] * (1 - f) + flat[:, j] * f
        return np.moveaxis(out, 0, -1)

    @functools.cached_property
    def _flat(self) -> np.ndarray:
        """(n_cylinders, n_cycles * n): each cylinder's continuous series."""
        return np.ascontiguousarray(self.p.transpose(1, 0, 2).reshape(self.n_cylinders, -1))

    def periodic_interpolator(self, cylinder: int | None = None):
        """A fast scalar function ``f(crank_deg) -> pressure`` for a simulation load function.

        ``cylinder=None`` returns a list of all cylinders' pressures (Pa);
        ``cylinder=c`` returns that cylinder's pressure as a float. The angle is
        absolute (may exceed 720; periodic after ``n_cycles`` cycles). Plain
        Python on flat lists (no numpy per call): about 1 us per cylinder
        (see ``benchmarks/bench_engine_pressure.py``).
        """
        res = self.resolution_deg
        inv = 1.0 / res
        cols = self._flat
        N = cols.shape[1]
        floor = math.floor
        if cylinder is not None:
            data = cols[cylinder - 1].tolist()
            data.append(data[0])

            def one(crank_deg: float) -> float:
                x = crank_deg * inv
                k = floor(x)
                f = x - k
                i = k % N
                return data[i] + (data[i + 1] - data[i]) * f
            return one
        rows = [c.tolist() + [c[0]] for c in cols]

        def every(crank_deg: float) -> list[float]:
            x = crank_deg * inv
            k = floor(x)
            f = x - k
            i = k % N
            return [r[i] + (r[i + 1] - r[i]) * f for r in rows]
        return every

    def peak(self, cycle_average: bool = True):
        """Peak pressure (Pa) and its angle (deg after each cylinder's firing TDC).

        Returns ``(peak_Pa, peak_deg_atdc)``, shape (n_cylinders,) for the
        cycle-averaged trace, or (n_cycles, n_cylinders) per cycle.
        """
        p = self.mean_cycle()[None] if cycle_average else self.p
        idx = np.argmax(p, axis=-1)
        pk = np.take_along_axis(p, idx[..., None], -1)[..., 0]
        ang = (self.crank_deg[idx] - self.firing_tdc_deg[None, :] + 360.0) % 720.0 - 360.0
        return (pk[0], ang[0]) if cycle_average else (pk, ang)


def pressures(engine: Engine, speed_rpm: float, load_Nm: float, n_cycles: int = 1, seed: int = 0,
              misfire: Sequence[int] = (), resolution_deg: float = 0.1) -> PressureTrace:
    """Cylinder pressures of ``engine`` at ``speed_rpm`` and brake torque ``load_Nm``.

    Parameters
    ----------
    engine : Engine
        Uses ``engine.combustion`` (timing, Wiebe, polytropic indices,
        friction, ``cov_peak_pressure``, ``ignition_offset_deg``) and geometry.
    speed_rpm : float
        Crankshaft speed, rpm (> 0).
    load_Nm : float
        Brake torque, N m (>= 0). Sets the manifold pressure so that
        ``IMEP_net - FMEP = 4 pi load / V_d`` for the healthy engine.
    n_cycles : int
        Consecutive engine cycles (720 deg each).
    seed : int
        Seed of ``numpy.random.default_rng`` for cycle-to-cycle variation: each
        combustion event's heat release is scaled by ``1 + eps``, eps normal with
        the standard deviation that gives ``combustion.cov_peak_pressure`` as
        the coefficient of variation of peak pressure. Reproducible.
    misfire : sequence of int
        Cylinders (1-based) that do not fire: motored trace (no heat release,
        polytropic index ``polytropic_compression`` both ways);
        the manifold pressure stays that of the healthy engine (same throttle),
        so the brake torque drops.
    resolution_deg : float
        Output grid step (deg); must divide 720 evenly.

    Returns
    -------
    PressureTrace
    """
    _check_operating_point(speed_rpm, load_Nm)
    if isinstance(n_cycles, bool) or not isinstance(n_cycles, (int, np.integer)) or n_cycles < 1:
        raise ConfigError("n_cycles", n_cycles, "a whole number >= 1")
    check_range("resolution_deg", resolution_deg, 0.001, 10)
    n = int(round(720.0 / resolution_deg))
    if abs(n * resolution_deg - 720.0) > 1e-9 * 720:
        raise ConfigError("resolution_deg", resolution_deg, "a step that divides 720 deg evenly")
    misfire = tuple(int(c) for c in misfire)
    for c in misfire:
        if not 1 <= c <= engine.n_cylinders:
            raise ConfigError("misfire", list(misfire), f"cylinder numbers 1..{engine.n_cylinders}")
    comb = engine.combustion
    sh = _shapes(engine, comb, float(speed_rpm), float(load_Nm), step_deg=min(_MODEL_STEP_DEG, resolution_deg))

    ncyl = engine.n_cylinders
    rng = np.random.default_rng(seed)
    if comb.cov_peak_pressure > 0:
        sigma = comb.cov_peak_pressure / max(_peak_sensitivity(sh), 1e-3)
        scale = np.clip(1.0 + sigma * rng.standard_normal((n_cycles, ncyl)), 0.0, None)
    else:
        scale = np.ones((n_cycles, ncyl))
    for c in misfire:
        scale[:, c - 1] = 0.0
    Q = sh.q * sh.p_man * scale                         # (n_cycles, ncyl), per event

    crank = resolution_deg * np.arange(n)
    tdc = np.array([engine.firing_tdc_deg(c) for c in range(1, ncyl + 1)])
    p = np.empty((n_cycles, ncyl, n))
    base_local = sh.p_man * sh.A + sh.p_exh * sh.E
    period = np.append(sh.phi, 360.0)
    mot_local = sh.p_man * sh.A_motored + sh.p_exh * sh.E
    for ci in range(ncyl):
        rel = crank - tdc[ci] + 360.0
        off = np.floor(rel / 720.0).astype(int)        # which event each grid point belongs to
        phi = rel - 720.0 * off - 360.0
        b = mot_local if (ci + 1) in misfire else base_local
        base = np.interp(phi, period, np.append(b, b[0]))
        Bi = np.interp(phi, period, np.append(sh.B, sh.B[0]))
        ev = (np.arange(n_cycles)[:, None] + off[None, :]) % n_cycles
        p[:, ci, :] = base[None, :] + Q[ev, ci] * Bi[None, :]
    return PressureTrace(crank_deg=crank, p=p, heat_release_J=Q, firing_tdc_deg=tdc,
                         speed_rpm=float(speed_rpm), load_Nm=float(load_Nm),
                         intake_pressure_Pa=sh.p_man, ignition_deg_btdc=sh.ignition_deg_btdc,
                         burn_duration_deg=sh.burn_duration_deg, fmep_Pa=sh.fmep, misfire=misfire,
                         seed=int(seed), cov_peak_pressure=comb.cov_peak_pressure, engine=engine)


# -------------------------------------------------------------- checks ---

def _event_series(trace: PressureTrace, ci: int) -> tuple[np.ndarray, np.ndarray]:
    """Cylinder ``ci`` (0-based) cut into its combustion events: (n_cycles, n) pressures and local deg.

    Row ``e`` runs from local -360 to +360 deg around the firing TDC at
    ``720 e + firing_tdc_deg``.
    """
    n = trace.crank_deg.size
    flat = trace.p[:, ci, :].reshape(-1)
    start = (trace.firing_tdc_deg[ci] - 360.0) % 720.0
    i0 = int(round(start / trace.resolution_deg)) % n
    rolled = np.roll(flat, -i0).reshape(trace.n_cycles, n)
    # rolled row r starts at absolute 720 r + start; its TDC is at 720 r + start + 360
    first_event = int(math.floor((start + 360.0 - trace.firing_tdc_deg[ci]) / 720.0 + 1e-9))
    rows = np.roll(rolled, first_event, axis=0)
    local = -360.0 + trace.resolution_deg * np.arange(n)
    return rows, local


def imep(trace: PressureTrace, kind: str = "net") -> np.ndarray:
    """Indicated mean effective pressure (Pa) per combustion event, shape (n_cycles, n_cylinders).

    ``kind="net"``: the closed integral of p dV over 720 deg (includes the
    pumping loop); ``"gross"``: compression and expansion strokes only
    (-180 .. +180 deg local). Computed from the pressure numbers by the
    trapezoidal rule (an independent check of the model's torque balance).
    """
    if kind not in ("net", "gross"):
        raise ConfigError("kind", kind, "one of 'net', 'gross'")
    eng = trace.engine
    out = np.empty((trace.n_cycles, trace.n_cylinders))
    for ci in range(trace.n_cylinders):
        rows, local = _event_series(trace, ci)
        ph = np.append(local, 360.0)
        V = cylinder_volume(eng, ph)
        P = np.concatenate([rows, np.roll(rows, -1, axis=0)[:, :1]], axis=1)
        if kind == "gross":
            keep = (ph >= -180.0 - 1e-9) & (ph <= 180.0 + 1e-9)
            P, V = P[:, keep], V[keep]
        out[:, ci] = np.sum(0.5 * (P[:, 1:] + P[:, :-1]) * np.diff(V)[None, :], axis=1) / eng.swept_volume
    return out


def brake_torque(trace: PressureTrace) -> np.ndarray:
    """Brake torque (N m) per engine cycle from the traces: (sum_c IMEP_net,c V_s - FMEP V_d) / (4 pi)."""
    eng = trace.engine
    w = imep(trace, "net").sum(axis=1) * eng.swept_volume - trace.fmep_Pa * eng.displacement
    return w / (4 * math.pi)


def cycle_average(x, fs: float, speed_rpm: float, *, field: str = "x") -> np.ndarray:
    """Synchronous average of a pressure time series over whole engine cycles.

    Folds ``x`` (sampled at ``fs`` Hz, engine at constant ``speed_rpm``) at the
    cycle period 120/speed s and averages the complete cycles; the phase of
    the result is that of the first sample. A non-integer period in samples is
    handled by linear resampling. Returns shape (samples per cycle,).
    """
    check_range("fs", fs, 0, None, lo_open=True)
    check_range("speed_rpm", speed_rpm, 0, 12000, lo_open=True)
    a = np.asarray(x, dtype=float)
    period = fs * 120.0 / speed_rpm                     # samples per 720 deg
    if a.ndim != 1 or a.size < period:
        raise ConfigError(field, f"{a.size} samples", f"a 1-D series of at least one cycle ({period:.0f} samples)")
    if not np.all(np.isfinite(a)):
        raise ConfigError(field, "NaN/Inf values", "finite pressures in Pa")
    L = int(round(period))
    n_cyc = int(a.size // period)
    if abs(period - L) < 1e-9:
        return a[:n_cyc * L].reshape(n_cyc, L).mean(axis=0)
    t = (np.arange(n_cyc)[:, None] * period + np.arange(L)[None, :] * (period / L)).ravel()
    return np.interp(t, np.arange(a.size), a).reshape(n_cyc, L).mean(axis=0)


def balance_check(traces, reference: int = 1, tolerance_pct: float = 5.0, *,
                  fs: float | None = None, speed_rpm: float | None = None) -> dict:
    """Cylinder-pressure balance (seed section 3.2): peak-pressure difference to a reference cylinder.

    Parameters
    ----------
    traces : PressureTrace, a Recording, or a mapping {cylinder: pressure} / {"pressure_<c>": Channel}
        A PressureTrace is cycle-averaged first. Arrays (Pa) are taken as
        cycle-averaged traces unless ``fs`` and ``speed_rpm`` are given, in
        which case they are time series and are synchronously averaged
        (:func:`cycle_average`) first. A Recording (anything with
        ``channels`` and ``speed_rpm``) and Channels (with ``.data`` and
        ``.fs``) are always treated as time series.
    reference : int
        Cylinder the others are compared with (must be present).
    tolerance_pct : float
        |difference| at or below which the engine counts as balanced (seed: 5%).

    Returns
    -------
    dict with ``peak_Pa`` {cyl: float}, ``difference_pct`` {cyl: 100 (pk - pk_ref)/pk_ref},
    ``max_abs_difference_pct``, ``reference``, ``tolerance_pct``, ``balanced``,
    and for a PressureTrace ``peak_deg_atdc`` {cyl: float}.
    """
    check_range("tolerance_pct", tolerance_pct, 0, 100)
    if (fs is None) != (speed_rpm is None):
        raise ConfigError("fs" if fs is None else "speed_rpm", None, "both fs and speed_rpm, or neither")
    peak_deg = None
    if isinstance(traces, PressureTrace):
        pk, ang = traces.peak(cycle_average=True)
        peaks = {c + 1: float(pk[c]) for c in range(traces.n_cylinders)}
        peak_deg = {c + 1: float(ang[c]) for c in range(traces.n_cylinders)}
    else:
        chans = getattr(traces, "channels", traces)
        if speed_rpm is None and hasattr(traces, "channels"):
            speed_rpm = getattr(traces, "speed_rpm", None)
        if not isinstance(chans, Mapping):
            raise ConfigError("traces", type(traces).__name__,
                              "a PressureTrace, a Recording, or a mapping {cylinder: pressure array}")
        peaks = {}
        for key, val in chans.items():
            if isinstance(key, str):
                if not key.startswith("pressure_"):
                    continue
                try:
                    cyl = int(key.split("_", 1)[1])
                except ValueError:
                    continue
            else:
                cyl = int(key)
            arr = np.asarray(getattr(val, "data", val), dtype=float)
            name = f"traces[{key!r}]"
            if arr.ndim != 1 or arr.size < 3:
                raise ConfigError(name, f"shape {arr.shape}", "a 1-D pressure trace of >= 3 samples")
            if not np.all(np.isfinite(arr)):
                raise ConfigError(name, "NaN/Inf values", "finite pressures in Pa")
            f_s = getattr(val, "fs", None) or fs
            if f_s is not None and speed_rpm is None:
                raise ConfigError("speed_rpm", None, f"the engine speed, to cycle-average the time series {name}")
            if f_s is not None:
                arr = cycle_average(arr, float(f_s), float(speed_rpm), field=name)
            peaks[cyl] = float(arr.max())
        if not peaks:
            raise ConfigError("traces", "no pressure traces", "at least one cylinder's pressure")
    if reference not in peaks:
        raise ConfigError("reference", reference, "one of the cylinders given: " + ", ".join(map(str, sorted(peaks))))
    ref = peaks[reference]
    if not ref > 0:
        raise ConfigError(f"traces[{reference}]", ref, "a positive peak pressure (absolute Pa)")
    diff = {c: 100.0 * (v - ref) / ref for c, v in sorted(peaks.items())}
    mx = max(abs(d) for d in diff.values())
    out = {"peak_Pa": dict(sorted(peaks.items())), "difference_pct": diff, "max_abs_difference_pct": mx,
           "reference": reference, "tolerance_pct": tolerance_pct, "balanced": mx <= tolerance_pct}
    if peak_deg is not None:
        out["peak_deg_atdc"] = peak_deg
    return out

def fit_pressure_model(engine: Engine, crank_deg, p_measured_Pa, speed_rpm: float, load_Nm: float,
                       cylinder: int = 1, params=None, **kwargs):
    """Fit the pressure model to one measured trace; see :func:`pistonslap.engine_model.pressure_fit.fit_pressure_model`."""
    from . import pressure_fit
    if params is None:
        params = pressure_fit.DEFAULT_FIT_PARAMS
    return pressure_fit.fit_pressure_model(engine, crank_deg, p_measured_Pa, speed_rpm, load_Nm,
                                           cylinder=cylinder, params=params, **kwargs)
