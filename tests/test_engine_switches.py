"""The physics switches of the engine YAML act on the model (cylinder 1 alone, 2000 rpm, 80 N m).

Defaults reproduce the seed's model (no pin offset, no pin friction, no
thermal change, nominal ignition, no cycle-to-cycle variation, prescribed
speed); each switch must change the result in the expected direction.
"""
import numpy as np
import pytest

from pistonslap.engine_model import default_engine, simulate
from pistonslap.engine_model.model import ModelOptions

RPM = 2000.0


def run(overrides=None, cycles=1, warmup=1):
    eng = default_engine()
    if overrides:
        eng = eng.with_overrides(overrides)
    return simulate(eng, RPM, 80.0, cycles=cycles, warmup_cycles=warmup, options=ModelOptions(cylinders=(1,)))


def firing_slap(rec):
    """(arrival angle on the major wall nearest firing TDC in deg, -60..60; peak major force, N)."""
    ch = rec["contact_force_1_top_major"]
    f = ch.data + rec["contact_force_1_bottom_major"].data
    ang = (np.arange(f.size) / ch.fs * RPM * 6.0 + 360.0) % 720.0 - 360.0
    arrive = np.where((f > 0) & (np.roll(f, 1) == 0) & (np.abs(ang) < 60))[0]
    near = (np.abs(ang) < 60)
    return float(ang[arrive[0]]), float(f[near].max())


@pytest.fixture(scope="module")
def base():
    return run()


def test_defaults_are_the_seed_model(base):
    eng = default_engine()
    assert eng.piston.pin_offset == 0 and eng.pin.friction_coefficient == 0
    assert eng.combustion.cov_peak_pressure == 0 and eng.combustion.ignition_offset_deg == 0
    assert eng.radial_clearance(1) == eng.clearance.normal
    assert np.ptp(base["crank_speed"].data) == pytest.approx(0, abs=1e-9)    # prescribed speed


def test_driven_crank_speed_fluctuates_about_the_set_speed(base):
    rec = run({"crank.speed_mode": "driven"})
    w = rec["crank_speed"].data
    w0 = RPM * np.pi / 30
    assert abs(w.mean() / w0 - 1) < 0.005
    assert 0.05 < w.std() < 0.05 * w0                 # real inertia: the gas torque shakes it
    assert firing_slap(rec)[0] == pytest.approx(firing_slap(base)[0], abs=2.0)


def test_ignition_advance_moves_the_firing_slap_earlier_and_harder(base):
    a0, f0 = firing_slap(base)
    a1, f1 = firing_slap(run({"combustion.ignition_offset_deg": 10.0}))
    assert a1 < a0 and f1 > f0


def test_pin_offset_moves_the_side_change_before_tdc(base):
    a0, _ = firing_slap(base)
    a1, _ = firing_slap(run({"piston.pin_offset": 0.001}))
    assert a1 < a0 - 5.0


def test_pin_friction_changes_tilt_and_impact(base):
    rec = run({"pin.friction_coefficient": 0.1})
    dtilt = np.abs(rec["piston_tilt_1"].data - base["piston_tilt_1"].data).max()
    assert dtilt > 0.3 * np.abs(base["piston_tilt_1"].data).max()
    assert firing_slap(rec)[1] != pytest.approx(firing_slap(base)[1], rel=0.02)


def test_thermal_expansion_closes_the_clearance(base):
    rec = run({"thermal.piston_temp_rise_K": 30.0})
    eng = default_engine().with_overrides({"thermal.piston_temp_rise_K": 30.0})
    c = eng.radial_clearance(1)
    assert c < default_engine().radial_clearance(1)
    assert rec.truth["clearance_m"]["1"] == pytest.approx(c)
    assert np.abs(rec["piston_x_1"].data).max() < 1.3 * c
    assert firing_slap(rec)[1] < firing_slap(base)[1]


def test_cycle_to_cycle_variation_is_seeded():
    a = run({"combustion.cov_peak_pressure": 0.05}, cycles=2, warmup=0)
    p = a["pressure_1"].data.reshape(2, -1).max(axis=1)
    assert abs(p[0] / p[1] - 1) > 1e-3
    assert a.truth["seed"] == 0


def test_misfire_removes_the_firing_slap():
    eng = default_engine()
    kw = dict(cycles=1, warmup_cycles=1, options=ModelOptions(cylinders=(2,)))
    fired = simulate(eng, RPM, 80.0, **kw)
    missed = simulate(eng, RPM, 80.0, misfire=(2,), **kw)
    tdc = eng.firing_tdc_deg(2)
    p_f, p_m = fired["pressure_2"].data.max(), missed["pressure_2"].data.max()
    assert p_m < 0.5 * p_f
    ch = fired["contact_force_2_top_major"]
    ang = np.mod(np.arange(ch.data.size) / ch.fs * RPM * 6.0 - tdc, 720.0)
    near = ang < 40.0
    f = lambda r: (r["contact_force_2_top_major"].data + r["contact_force_2_bottom_major"].data)[near].max()
    assert f(missed) < 0.7 * f(fired)
    assert missed.truth["misfire"] == [2]
