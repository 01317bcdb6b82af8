"""Update the pressure-model parameters against a measured, cycle-averaged trace.

The seed (section 4) adjusted its pressure model at one speed/load point
against the synchronously averaged measured pressure and then used it for the
other points. :func:`fit_pressure_model` does that with bounded least squares
(``scipy.optimize.least_squares``, trust-region reflective) on a few
``engine.combustion`` parameters; the speed/load slopes (``*_per_krpm``,
``*_per_100Nm``) cannot be seen at one point and are kept.

Redundant pairs (do not fit both): ``heat_release_fraction`` and
``charge_temperature_K`` (only their ratio matters); ``ignition_deg_btdc``
and ``ignition_delay_deg`` (only their difference matters).
"""
from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np

from ..config import ConfigError, PistonslapError
from .engine import Engine
from .pressure import _check_operating_point, _shapes

DEFAULT_FIT_PARAMS = ("ignition_deg_btdc", "burn_duration_deg", "wiebe_m", "polytropic_compression",
                      "polytropic_expansion", "heat_release_fraction", "fmep_Pa")

#: default search bounds of the parameters that may be fitted
FIT_BOUNDS = {
    "ignition_deg_btdc": (0.0, 60.0),
    "ignition_delay_deg": (0.0, 20.0),
    "burn_duration_deg": (20.0, 120.0),
    "wiebe_a": (2.0, 10.0),
    "wiebe_m": (0.5, 5.0),
    "polytropic_compression": (1.20, 1.42),
    "polytropic_expansion": (1.15, 1.42),
    "heat_release_fraction": (0.3, 1.0),
    "charge_temperature_K": (250.0, 500.0),
    "fmep_Pa": (0.0, 3.0e5),
    "exhaust_pressure_Pa": (0.9e5, 1.5e5),
}


def _measured(crank_deg, p_measured_Pa):
    th = np.asarray(crank_deg, dtype=float)
    p = np.asarray(p_measured_Pa, dtype=float)
    if th.ndim != 1 or th.size < 20:
        raise ConfigError("crank_deg", f"shape {th.shape}", "a 1-D array of >= 20 crank angles (deg)")
    if p.shape != th.shape:
        raise ConfigError("p_measured_Pa", f"shape {p.shape}", f"the shape of crank_deg {th.shape}")
    if not np.all(np.isfinite(th)):
        raise ConfigError("crank_deg", "NaN/Inf values", "finite crank angles (deg)")
    if not np.all(np.isfinite(p)):
        raise ConfigError("p_measured_Pa", f"{int(np.sum(~np.isfinite(p)))} NaN/Inf values", "finite pressures (Pa)")
    if np.any(p <= 0):
        raise ConfigError("p_measured_Pa", float(p.min()), "absolute pressures > 0 Pa")
    return th, p


def model_trace(engine: Engine, crank_deg, speed_rpm: float, load_Nm: float, cylinder: int = 1) -> np.ndarray:
    """Model pressure (Pa) of ``cylinder`` at absolute crank angles ``crank_deg`` (no cycle-to-cycle variation)."""
    _check_operating_point(speed_rpm, load_Nm)
    if not 1 <= cylinder <= engine.n_cylinders:
        raise ConfigError("cylinder", cylinder, f"1..{engine.n_cylinders}")
    return _model_at(engine, engine.combustion, np.asarray(crank_deg, float), speed_rpm, load_Nm, cylinder)


def _model_at(engine, comb, th, speed_rpm, load_Nm, cylinder):
    sh = _shapes(engine, comb, float(speed_rpm), float(load_Nm))
    local = sh.p_man * (sh.A + sh.q * sh.B) + sh.p_exh * sh.E
    phi = (th - engine.firing_tdc_deg(cylinder) + 360.0) % 720.0 - 360.0
    return np.interp(phi, np.append(sh.phi, 360.0), np.append(local, local[0]))


def compare_trace(engine: Engine, crank_deg, p_measured_Pa, speed_rpm: float, load_Nm: float,
                  cylinder: int = 1) -> dict:
    """How well the model matches a measured trace.

    Returns a dict: ``peak_error_pct`` (model - measured, % of measured peak),
    ``peak_angle_error_deg`` (model - measured, deg), ``rms_pct`` (rms
    difference, % of measured peak), ``peak_measured_Pa``, ``peak_model_Pa``,
    ``peak_angle_measured_deg``, ``peak_angle_model_deg`` (deg after the
    cylinder's firing TDC).
    """
    th, p = _measured(crank_deg, p_measured_Pa)
    pm = model_trace(engine, th, speed_rpm, load_Nm, cylinder)
    loc = (th - engine.firing_tdc_deg(cylinder) + 360.0) % 720.0 - 360.0
    pk_m, ang_m = peak_estimate(loc, p)
    pk_s, ang_s = peak_estimate(loc, pm)
    return {"peak_measured_Pa": pk_m, "peak_model_Pa": pk_s,
            "peak_error_pct": float(100 * (pk_s - pk_m) / pk_m),
            "peak_angle_measured_deg": ang_m, "peak_angle_model_deg": ang_s,
            "peak_angle_error_deg": float(ang_s - ang_m),
            "rms_pct": float(100 * np.sqrt(np.mean((pm - p) ** 2)) / pk_m)}


def peak_estimate(local_deg, p, half_width_deg: float = 6.0) -> tuple[float, float]:
    """Peak pressure (Pa) and its angle (deg) of a possibly noisy trace.

    A least-squares parabola over +-``half_width_deg`` around the sample
    maximum (so sample noise neither inflates the peak nor jitters its angle
    by whole samples). ``local_deg`` in deg after the cylinder's firing TDC.
    """
    x = np.asarray(local_deg, float)
    y = np.asarray(p, float)
    i = int(np.argmax(y))
    sel = np.abs(x - x[i]) <= half_width_deg
    if sel.sum() < 5:
        return float(y[i]), float(x[i])
    c2, c1, c0 = np.polyfit(x[sel] - x[i], y[sel], 2)
    if c2 >= 0:
        return float(y[i]), float(x[i])
    dx = float(np.clip(-c1 / (2 * c2), -half_width_deg, half_width_deg))
    return float(c0 + c1 * dx + c2 * dx * dx), float(x[i] + dx)


def fit_pressure_model(engine: Engine, crank_deg, p_measured_Pa, speed_rpm: float, load_Nm: float,
                       cylinder: int = 1, params: Sequence[str] = DEFAULT_FIT_PARAMS,
                       bounds: dict | None = None, max_nfev: int = 400):
    """Fit ``engine.combustion`` parameters to one measured, cycle-averaged pressure trace.

    Parameters
    ----------
    engine : Engine
        Start values (and everything not fitted).
    crank_deg : array (n,)
        Absolute crank angles of the samples (deg, 0 = firing TDC of cylinder 1);
        any spacing and range (taken modulo 720).
    p_measured_Pa : array (n,)
        Measured absolute pressure of ``cylinder``, Pa, cycle-averaged.
    speed_rpm, load_Nm : float
        The operating point of the measurement (brake torque, N m).
    cylinder : int
        Which cylinder the trace belongs to (sets the phase).
    params : names of ``Combustion`` fields to fit (see ``FIT_BOUNDS``).
    bounds : optional {name: (lo, hi)} overriding ``FIT_BOUNDS``.

    Returns
    -------
    (Engine, dict)
        The engine with the fitted combustion parameters (validated), and a
        report: ``params_before``, ``params_after``, ``before``/``after``
        (:func:`compare_trace` dicts), ``nfev``, ``success``, ``message``.

    Cost: ~1.5 ms per model evaluation; a 7-parameter fit takes 0.2-1 s.
    """
    from scipy.optimize import least_squares

    _check_operating_point(speed_rpm, load_Nm)
    if not 1 <= cylinder <= engine.n_cylinders:
        raise ConfigError("cylinder", cylinder, f"1..{engine.n_cylinders}")
    th, p = _measured(crank_deg, p_measured_Pa)
    params = tuple(params)
    if not params:
        raise ConfigError("params", list(params), "at least one of " + ", ".join(FIT_BOUNDS))
    bnds = dict(FIT_BOUNDS)
    for k, v in (bounds or {}).items():
        if k not in FIT_BOUNDS:
            raise ConfigError(f"bounds.{k}", v, "one of " + ", ".join(FIT_BOUNDS))
        if len(v) != 2 or not v[0] < v[1]:
            raise ConfigError(f"bounds.{k}", v, "(lo, hi) with lo < hi")
        bnds[k] = (float(v[0]), float(v[1]))
    for k in params:
        if k not in FIT_BOUNDS:
            raise ConfigError("params", k, "one of " + ", ".join(FIT_BOUNDS))
    lo = np.array([bnds[k][0] for k in params])
    hi = np.array([bnds[k][1] for k in params])
    comb0 = engine.combustion
    before = {k: getattr(comb0, k) for k in params}
    # work in unit-scaled variables so one step size suits every parameter
    x0 = (np.clip([before[k] for k in params], lo, hi) - lo) / (hi - lo)
    scale = float(p.max())

    def comb_of(x):
        return dataclasses.replace(comb0, **{k: float(v) for k, v in zip(params, lo + x * (hi - lo))})

    def residual(x):
        try:
            pm = _model_at(engine, comb_of(x), th, speed_rpm, load_Nm, cylinder)
        except PistonslapError:      # trial outside what the load allows: push back smoothly
            return np.full(th.size, 10.0)
        return (pm - p) / scale

    res = least_squares(residual, np.clip(x0, 1e-6, 1 - 1e-6), bounds=(0.0, 1.0), diff_step=1e-4,
                        max_nfev=max_nfev, method="trf")
    comb = comb_of(res.x)
    fitted = engine.with_overrides({f"combustion.{k}": getattr(comb, k) for k in params})
    report = {"speed_rpm": float(speed_rpm), "load_Nm": float(load_Nm), "cylinder": cylinder,
              "params_before": before, "params_after": {k: getattr(comb, k) for k in params},
              "at_bound": [k for k, v in zip(params, res.x) if v < 1e-4 or v > 1 - 1e-4],
              "before": compare_trace(engine, th, p, speed_rpm, load_Nm, cylinder),
              "after": compare_trace(fitted, th, p, speed_rpm, load_Nm, cylinder),
              "nfev": int(res.nfev), "success": bool(res.success), "message": str(res.message)}
    return fitted, report
