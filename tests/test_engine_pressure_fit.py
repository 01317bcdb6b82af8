"""Pressure-model update (seed section 4): fit at one operating point, predict the other eight."""
import numpy as np
import pytest

from pistonslap.config import ConfigError
from pistonslap.engine_model import default_engine
from pistonslap.engine_model.pressure import fit_pressure_model, pressures
from pistonslap.engine_model.pressure_fit import compare_trace, peak_estimate

POINTS = [(n, t) for n in (1500, 2000, 3000) for t in (50, 80, 110)]

# the "true" engine differs in every fitted parameter and also in one that is not
# fitted (wiebe_a), and has cycle-to-cycle variation that the averaging must remove
TRUE = {"combustion.ignition_deg_btdc": 23.0, "combustion.burn_duration_deg": 62.0,
        "combustion.wiebe_m": 2.4, "combustion.polytropic_compression": 1.34,
        "combustion.polytropic_expansion": 1.26, "combustion.heat_release_fraction": 0.72,
        "combustion.fmep_Pa": 1.05e5, "combustion.wiebe_a": 5.5, "combustion.cov_peak_pressure": 0.03}


def measured(true_engine, speed, load, cylinder=1, seed=0):
    """Cycle-averaged (50 cycles) pressure sampled at 25.6 kHz, plus 0.3 %-of-peak sensor noise."""
    tr = pressures(true_engine, speed, load, n_cycles=50, seed=seed)
    th = np.arange(0.0, 720.0, 6.0 * speed / 25600.0)
    p = np.interp(th, tr.crank_deg, tr.mean_cycle()[cylinder - 1], period=720.0)
    rng = np.random.default_rng(seed + 1000)
    return th, p + rng.normal(0.0, 0.003 * p.max(), p.size)


@pytest.fixture(scope="module")
def fitted():
    start = default_engine()
    true = start.with_overrides(TRUE)
    th, p = measured(true, 2000, 80, cylinder=3, seed=1)
    eng, report = fit_pressure_model(start, th, p, 2000, 80, cylinder=3)
    return start, true, eng, report


def test_fit_recovers_the_measured_trace(fitted):
    start, true, eng, rep = fitted
    assert rep["success"] and not rep["at_bound"]
    assert rep["before"]["rms_pct"] > 3.0           # the start engine is visibly off
    assert rep["after"]["rms_pct"] < 0.5            # down to the 0.3 % sensor noise
    assert abs(rep["after"]["peak_error_pct"]) < 1.0
    assert abs(rep["after"]["peak_angle_error_deg"]) < 0.5
    # parameters move towards the truth
    for k in ("ignition_deg_btdc", "polytropic_compression", "polytropic_expansion", "fmep_Pa"):
        t = true.combustion.__getattribute__(k)
        assert abs(rep["params_after"][k] - t) < abs(rep["params_before"][k] - t)
    # the returned engine carries the values and the cycle-to-cycle switch is untouched
    assert eng.combustion.ignition_deg_btdc == pytest.approx(rep["params_after"]["ignition_deg_btdc"])
    assert eng.combustion.cov_peak_pressure == start.combustion.cov_peak_pressure


def test_fit_at_one_point_predicts_the_other_eight(fitted):
    start, true, eng, rep = fitted
    rows = []
    for n, t in POINTS:
        if (n, t) == (2000, 80):
            continue
        th, p = measured(true, n, t, cylinder=1, seed=n + t)
        a, b = compare_trace(eng, th, p, n, t, 1), compare_trace(start, th, p, n, t, 1)
        rows.append((a["peak_error_pct"], a["peak_angle_error_deg"], b["peak_error_pct"], b["peak_angle_error_deg"]))
    r = np.abs(np.array(rows))
    # fitted: within 1.5 % peak and 0.5 deg; the unfitted start is ~20 % / ~6 deg off
    assert r[:, 0].max() < 1.5 and r[:, 1].max() < 0.5, r
    assert r[:, 2].min() > 10.0 and r[:, 3].min() > 3.0, r


def test_peak_estimate_is_robust_to_noise():
    x = np.arange(-30, 30, 0.47)
    y = 3e6 - 2e3 * (x - 12.3) ** 2
    noisy = y + np.random.default_rng(0).normal(0, 1e4, x.size)
    pk, ang = peak_estimate(x, noisy)
    assert pk == pytest.approx(3e6, rel=2e-3) and ang == pytest.approx(12.3, abs=0.3)


def test_fit_refuses_bad_traces():
    e = default_engine()
    th = np.arange(0.0, 720.0, 0.5)
    p = np.full(th.size, 1e5)
    bad = p.copy(); bad[10] = np.nan
    with pytest.raises(ConfigError) as ei:
        fit_pressure_model(e, th, bad, 2000, 80)
    assert ei.value.field == "p_measured_Pa"
    with pytest.raises(ConfigError) as ei:
        fit_pressure_model(e, th, p[:-1], 2000, 80)
    assert ei.value.field == "p_measured_Pa"
    with pytest.raises(ConfigError) as ei:
        fit_pressure_model(e, th, p, -2000, 80)
    assert ei.value.field == "speed_rpm"
    with pytest.raises(ConfigError) as ei:
        fit_pressure_model(e, th, p, 2000, 80, params=("bore",))
    assert ei.value.field == "params"
    with pytest.raises(ConfigError) as ei:
        fit_pressure_model(e, th, p, 2000, 80, cylinder=7)
    assert ei.value.field == "cylinder"
