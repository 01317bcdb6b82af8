"""Side thrust of the Exudyn crank train vs the seed's Eq. (1).

With the piston's lateral motion and tilt locked, the lateral force of the rod
on the piston is what Eq. (1) describes. With the rod mass lumped as the seed
assumes (1/3 at the piston pin, the rest rotating with the crank pin) the
model must match Eq. (1) to 1% of its peak at the seed operating points.
The residual is Eq. (1)'s own two-harmonic approximation of the piston
acceleration: against exact slider-crank kinematics the model matches to
< 0.01%. At 3000 rpm / 50 N m (inertia-dominated) Eq. (1)'s truncation
alone is 1.3% of peak (lambda = 0.30), and the model departs from Eq. (1)
by exactly that; at the other eight points it is within 1%. With the real rod (mass and inertia) the side thrust departs from
Eq. (1) by 4-37% of peak (measured: 1500 rpm 4.0-7.5%, 2000 rpm 7.3-14%,
3000 rpm 18-37%, largest at low load where inertia dominates): the rod is
not the two-point mass Eq. (1) assumes. Its real rotational inertia about
its centre of gravity (1.1e-3 kg m^2) is less than the 2-mass model's
m a b (2.7e-3), so the torque needed to swing the rod (~omega^2 lambda sin
theta) differs and loads the piston pin laterally; the departure grows with
speed squared.
"""
import numpy as np
import pytest

from pistonslap.engine_model import default_engine, side_thrust_eq1
from pistonslap.engine_model.kinematics import piston_pin_height, reciprocating_mass_eq1
from pistonslap.engine_model.model import CrankTrainModel, ModelOptions
from pistonslap.engine_model.pressure import pressures

SEED_POINTS = [(s, l) for s in (1500, 2000, 3000) for l in (50, 80, 110)]


def _locked_run(engine, rpm, load, rod, cylinders=(1,)):
    trace = pressures(engine, rpm, load, n_cycles=1)
    opts = ModelOptions(secondary_motion=False, rod=rod, cylinders=cylinders,
                        newton_relative_tolerance=1e-8)   # constraint forces are the output here
    model = CrankTrainModel(engine, rpm, load, trace, step_s=1 / 102400, options=opts)
    return model.run(120.0 / rpm)


def _errors(engine, rpm, r, cyl):
    theta = r.crank_deg - engine.firing_tdc_deg(cyl)
    eq1 = side_thrust_eq1(engine, theta, r.gas_force[cyl], rpm)
    # exact kinematics: F_y = (F_g + m_p y'') tan(beta), y'' from the exact pin height
    w = rpm * np.pi / 30
    th = np.deg2rad(theta)
    dth = 1e-4
    y = lambda a: piston_pin_height(a, engine.crank_radius, engine.conrod.length)
    ydd = (y(th + dth) - 2 * y(th) + y(th - dth)) / dth ** 2 * w * w
    lam_s = engine.rod_ratio * np.sin(th)
    exact = (r.gas_force[cyl] + reciprocating_mass_eq1(engine) * ydd) * lam_s / np.sqrt(1 - lam_s ** 2)
    peak = np.abs(eq1).max()
    return (np.abs(r.side_thrust[cyl] - eq1).max() / peak,
            np.abs(r.side_thrust[cyl] - exact).max() / peak,
            np.abs(exact - eq1).max() / peak)


@pytest.mark.parametrize("rpm,load", SEED_POINTS)
def test_lumped_rod_matches_eq1_within_1pct(rpm, load):
    eng = default_engine()
    r = _locked_run(eng, rpm, load, "lumped")
    err_eq1, err_exact, eq1_own = _errors(eng, rpm, r, 1)
    print(f"{rpm} rpm {load} N m: |model - Eq.1| = {100 * err_eq1:.3f}% of peak, "
          f"vs exact kinematics {100 * err_exact:.4f}%, Eq.1 vs exact kinematics {100 * eq1_own:.3f}%")
    assert err_exact < 1e-4           # the model reproduces exact slider-crank dynamics
    if eq1_own < 0.009:
        assert err_eq1 < 0.01
    else:
        # Eq. 1 truncates the piston acceleration after 2 harmonics (error ~ lambda^3);
        # where inertia dominates (3000 rpm, 50 N m) that alone exceeds 1% of peak,
        # and the model's difference from Eq. 1 is exactly that.
        assert abs(err_eq1 - eq1_own) < 1e-3
    # the side thrust really is the cycle's big lateral force (not a trivially small one)
    assert np.abs(r.side_thrust[1]).max() > 500


def test_real_rod_departs_from_eq1_because_of_rod_inertia():
    eng = default_engine()
    rpm, load = 3000, 80
    r_real = _locked_run(eng, rpm, load, "real")
    dep, _, _ = _errors(eng, rpm, r_real, 1)
    print(f"real rod at {rpm} rpm {load} N m departs from Eq. 1 by {100 * dep:.1f}% of peak")
    assert 0.03 < dep < 0.30
    # the departure is the rod's inertia: it scales with speed^2 while the gas part does not
    r_slow = _locked_run(eng, 1500, load, "real")
    dep_slow, _, _ = _errors(eng, 1500, r_slow, 1)
    assert dep_slow < dep
    # and with the rod mass/inertia taken away it vanishes (-> lumped case)
    light = eng.with_overrides({"conrod.mass": 1e-4, "conrod.inertia": 1e-9,
                                "piston.mass": eng.piston.mass + eng.conrod.mass / 3})
    r_light = _locked_run(light, rpm, load, "real")
    dep_light, _, _ = _errors(light, rpm, r_light, 1)
    assert dep_light < 0.01


@pytest.mark.parametrize("rpm,load", SEED_POINTS)
def test_lumped_rod_eq1_all_cylinders(rpm, load):
    """All four cylinders (throws and firing order) of the whole engine, exact to < 0.01%."""
    eng = default_engine()
    r = _locked_run(eng, rpm, load, "lumped", cylinders=None)
    for c in range(1, 5):
        _, err_exact, _ = _errors(eng, rpm, r, c)
        assert err_exact < 1e-4, c
