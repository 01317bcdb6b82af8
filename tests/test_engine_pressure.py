"""Combustion pressure model: plausibility at the seed's operating points, torque balance,
phasing, misfire, cycle-to-cycle variation, balance check, bad input."""
import math

import numpy as np
import pytest

from pistonslap.config import ConfigError, PistonslapError
from pistonslap.engine_model import default_engine
from pistonslap.engine_model.pressure import (PressureTrace, balance_check, bmep_Pa, brake_torque,
                                              cylinder_volume, imep, pressures)

SPEEDS = (1500, 2000, 3000)
LOADS = (50, 80, 110)
SEED_POINTS = [(n, t) for n in SPEEDS for t in LOADS]


@pytest.fixture(scope="module")
def engine():
    return default_engine()


@pytest.fixture(scope="module")
def traces(engine):
    return {(n, t): pressures(engine, n, t) for n, t in SEED_POINTS}


def test_trace_layout_and_phasing(engine):
    tr = pressures(engine, 2000, 80, n_cycles=2)
    assert isinstance(tr, PressureTrace)
    assert tr.crank_deg.shape == (7200,) and tr.crank_deg[0] == 0.0
    assert tr.crank_deg[-1] == pytest.approx(719.9)
    assert tr.p.shape == (2, 4, 7200)
    # firing order 1-3-4-2: cylinder peaks follow the firing TDCs 0, 540, 180, 360
    peak_abs = tr.crank_deg[np.argmax(tr.p[0], axis=1)]
    _, ang = tr.peak()
    assert np.allclose(peak_abs, (np.array([0, 540, 180, 360]) + ang) % 720)
    # one continuous series per cylinder, also across the cycle wrap: the largest
    # step is the steepest combustion rise, < 2 bar per 0.1 deg
    for c in range(1, 5):
        s = tr.cylinder(c)
        assert np.abs(np.diff(np.append(s, s[0]))).max() < 2e5


@pytest.mark.parametrize("speed, load", SEED_POINTS)
def test_peak_pressure_and_angle_plausible(traces, speed, load):
    tr = traces[(speed, load)]
    pk, ang = tr.peak()
    pk_bar = pk[0] / 1e5
    lo, hi = {50: (15, 25), 80: (22, 36), 110: (30, 45)}[load]
    assert lo <= pk_bar <= hi, pk_bar
    assert 5.0 <= ang[0] <= 15.0
    assert 20.0 <= tr.ignition_deg_btdc <= 35.0
    assert np.allclose(pk, pk[0]) and np.allclose(ang, ang[0])   # identical healthy cylinders
    # part load: manifold below atmospheric, rising with load
    assert 0.2e5 < tr.intake_pressure_Pa < 1.0e5


@pytest.mark.parametrize("speed, load", SEED_POINTS)
def test_torque_balance(traces, engine, speed, load):
    tr = traces[(speed, load)]
    # independent: trapezoidal p dV of the output trace
    assert brake_torque(tr)[0] == pytest.approx(load, rel=0.01)
    bmep = imep(tr, "net").mean() - tr.fmep_Pa
    assert bmep == pytest.approx(bmep_Pa(engine, load), rel=0.01)
    assert bmep_Pa(engine, load) == pytest.approx(4 * math.pi * load / engine.displacement)
    # gross IMEP exceeds net by the pumping loss of a throttled engine
    assert np.all(imep(tr, "gross") > imep(tr, "net"))


def test_manifold_pressure_and_peak_grow_with_load(traces):
    for n in SPEEDS:
        pm = [traces[(n, t)].intake_pressure_Pa for t in LOADS]
        pk = [traces[(n, t)].peak()[0][0] for t in LOADS]
        assert pm[0] < pm[1] < pm[2] and pk[0] < pk[1] < pk[2]


def test_closed_cycle_matches_direct_ode_integration(engine):
    """The integrating-factor solution equals scipy's ODE solution of dp/dphi."""
    from scipy.integrate import solve_ivp
    tr = pressures(engine, 2000, 80)
    c = engine.combustion
    th0 = -tr.ignition_deg_btdc + c.ignition_delay_deg
    Q = tr.heat_release_J[0, 0]

    def xb_dxb(phi):
        s = max((phi - th0) / tr.burn_duration_deg, 0.0)
        k = c.wiebe_m + 1
        xb = 1 - math.exp(-c.wiebe_a * s ** k)
        dxb = c.wiebe_a * k * s ** (k - 1) * math.exp(-c.wiebe_a * s ** k) / tr.burn_duration_deg
        return xb, dxb

    def rhs(phi, y):
        xb, dxb = xb_dxb(phi)
        n = c.polytropic_compression + (c.polytropic_expansion - c.polytropic_compression) * xb
        V = float(cylinder_volume(engine, phi))
        dV = (float(cylinder_volume(engine, phi + 1e-4)) - float(cylinder_volume(engine, phi - 1e-4))) / 2e-4
        return [(n - 1) / V * Q * dxb - n * y[0] / V * dV]

    at = np.array([-60.0, -10.0, 0.0, 10.0, 20.0, 40.0, 90.0, 120.0])
    sol = solve_ivp(rhs, (-180.0, 125.0), [tr.intake_pressure_Pa], t_eval=at, rtol=1e-9, atol=1.0,
                    max_step=0.5)
    model = tr.at(at)[:, 0]
    assert np.allclose(model, sol.y[0], rtol=2e-3)


def test_misfire_gives_a_motored_trace(engine):
    good = pressures(engine, 2000, 80)
    tr = pressures(engine, 2000, 80, misfire=(3,))
    pk, ang = tr.peak()
    assert tr.heat_release_J[0, 2] == 0.0 and tr.heat_release_J[0, 0] > 0
    assert abs(ang[2]) <= 0.5                                # motored peak at TDC
    n = engine.combustion.polytropic_compression
    cr = cylinder_volume(engine, 180.0) / cylinder_volume(engine, 0.0)
    assert pk[2] == pytest.approx(tr.intake_pressure_Pa * cr ** n, rel=0.01)
    # symmetric about TDC in the closed part
    tdc3 = engine.firing_tdc_deg(3)
    p = tr.at(tdc3 + np.array([-40.0, 40.0]))[:, 2]
    assert p[0] == pytest.approx(p[1], rel=1e-3)
    # the other cylinders are untouched; same throttle, so brake torque drops
    assert np.allclose(tr.p[:, [0, 1, 3]], good.p[:, [0, 1, 3]])
    assert brake_torque(tr)[0] < 0.8 * 80
    assert imep(tr, "net")[0, 2] < 0


def test_cycle_to_cycle_variation_seeded_and_sized(engine):
    e = engine.with_overrides({"combustion.cov_peak_pressure": 0.05})
    a = pressures(e, 2000, 80, n_cycles=250, seed=7, resolution_deg=0.25)
    b = pressures(e, 2000, 80, n_cycles=250, seed=7, resolution_deg=0.25)
    c = pressures(e, 2000, 80, n_cycles=2, seed=8, resolution_deg=0.25)
    assert np.array_equal(a.p, b.p) and not np.array_equal(a.p[:2], c.p)
    pk, _ = a.peak(cycle_average=False)
    cov = pk.std(axis=0) / pk.mean(axis=0)
    assert np.all(np.abs(cov - 0.05) < 0.01), cov
    # mean torque still the load; the series stays continuous across cycles
    assert brake_torque(a).mean() == pytest.approx(80, rel=0.01)
    s = a.cylinder(1)
    assert np.abs(np.diff(np.append(s, s[0]))).max() < 6e5   # per 0.25 deg
    # default engine (cov 0): all cycles identical
    d = pressures(engine, 2000, 80, n_cycles=3, seed=7)
    assert np.allclose(d.p[0], d.p[1]) and np.allclose(d.p[0], d.p[2])


def test_ignition_advance_switch(engine):
    base = pressures(engine, 2000, 80)
    adv = pressures(engine.with_overrides({"combustion.ignition_offset_deg": 5.0}), 2000, 80)
    assert adv.ignition_deg_btdc == pytest.approx(base.ignition_deg_btdc + 5)
    (pk0, a0), (pk1, a1) = base.peak(), adv.peak()
    assert pk1[0] > pk0[0] and a1[0] < a0[0]
    assert brake_torque(adv)[0] == pytest.approx(80, rel=0.01)    # load still held


def test_interpolators_agree_and_wrap(engine):
    tr = pressures(engine, 2000, 80, n_cycles=2)
    f, f1 = tr.periodic_interpolator(), tr.periodic_interpolator(1)
    th = np.random.default_rng(0).uniform(0, 5 * 720, 500)
    ref = tr.at(th)
    assert np.allclose([f(x) for x in th], ref, rtol=1e-12)
    assert np.allclose([f1(x) for x in th], ref[:, 0], rtol=1e-12)
    assert np.allclose(tr.at(tr.crank_deg[123]), tr.p[0, :, 123])
    assert np.allclose(tr.at(tr.crank_deg[123] + 720 * 2), tr.p[0, :, 123])     # periodic after n_cycles
    assert np.allclose(tr.at(13.0, cycle=1), tr.p[1, :, 130])
    with pytest.raises(ConfigError, match="cycle"):
        tr.at(13.0, cycle=2)
    coarse = pressures(engine, 2000, 80, resolution_deg=0.5)
    assert coarse.p.shape == (1, 4, 1440)
    assert coarse.peak()[0][0] == pytest.approx(tr.peak()[0][0], rel=2e-3)


def test_balance_check_numbers(engine):
    from pistonslap.recording import Channel
    base = pressures(engine, 2000, 80).mean_cycle()[0]
    r = balance_check({1: base, 2: 0.97 * base, 4: 1.04 * base})
    assert r["difference_pct"][1] == 0.0
    assert r["difference_pct"][2] == pytest.approx(-3.0)
    assert r["difference_pct"][4] == pytest.approx(4.0)
    assert r["max_abs_difference_pct"] == pytest.approx(4.0) and r["balanced"]
    r = balance_check({1: base, 2: 1.06 * base}, reference=2)
    assert r["difference_pct"][1] == pytest.approx(100 * (1 / 1.06 - 1)) and not r["balanced"]
    mis = balance_check(pressures(engine, 2000, 80, misfire=(2,)))
    pk = mis["peak_Pa"]
    assert mis["difference_pct"][2] == pytest.approx(100 * (pk[2] / pk[1] - 1))
    assert mis["difference_pct"][2] < -60 and not mis["balanced"]
    assert mis["peak_deg_atdc"][1] == pytest.approx(pressures(engine, 2000, 80).peak()[1][0])
    with pytest.raises(ConfigError, match="reference"):
        balance_check({1: base, 2: base}, reference=3)
    with pytest.raises(ConfigError, match=r"traces\[2\].*NaN"):
        balance_check({1: base, 2: np.full(10, np.nan)})


def test_balance_check_of_a_recording_time_series(engine):
    """Seed section 3.2 on recorded data: 25.6 kHz time series, synchronously averaged first."""
    from pistonslap.recording import Channel, Recording
    e = engine.with_overrides({"combustion.cov_peak_pressure": 0.04})
    tr = pressures(e, 2000, 80, n_cycles=40, seed=3, misfire=(4,))
    fs = 25600.0
    t = np.arange(int(40 * 120 / 2000 * fs)) / fs
    th = 37.0 + 6 * 2000 * t                       # recording starts at an arbitrary crank angle
    p = tr.at(th)
    rec = Recording(2000.0, 80.0, "toyota_3sfe", "simulation",
                    {f"pressure_{c}": Channel(p[:, c - 1], fs, "Pa", "pressure", cylinder=c) for c in (1, 2, 4)})
    r = balance_check(rec)
    ref = balance_check(tr)
    for c in (1, 2, 4):   # 0.47 deg sampling and folding change the peaks by < 0.3 %
        assert r["peak_Pa"][c] == pytest.approx(ref["peak_Pa"][c], rel=3e-3)
    assert r["difference_pct"][4] < -60 and abs(r["difference_pct"][2]) < 2.0 and not r["balanced"]
    # the same arrays with fs and speed given explicitly; without speed it is refused
    arrays = {c: p[:, c - 1] for c in (1, 2)}
    assert balance_check(arrays, fs=fs, speed_rpm=2000)["peak_Pa"][2] == pytest.approx(r["peak_Pa"][2])
    with pytest.raises(ConfigError, match="speed_rpm"):
        balance_check({"pressure_1": Channel(p[:, 0], fs, "Pa", "pressure")})


@pytest.mark.parametrize("kwargs, field", [
    ({"speed_rpm": -100.0}, "speed_rpm"),
    ({"speed_rpm": float("nan")}, "speed_rpm"),
    ({"load_Nm": -5.0}, "load_Nm"),
    ({"n_cycles": 0}, "n_cycles"),
    ({"misfire": (5,)}, "misfire"),
    ({"resolution_deg": 0.7}, "resolution_deg"),
])
def test_bad_inputs_name_the_field(engine, kwargs, field):
    args = {"speed_rpm": 2000.0, "load_Nm": 80.0, **kwargs}
    with pytest.raises(ConfigError) as ei:
        pressures(engine, args.pop("speed_rpm"), args.pop("load_Nm"), **args)
    assert ei.value.field == field


def test_load_beyond_wide_open_throttle_is_refused(engine):
    with pytest.raises(PistonslapError, match=r"load_Nm: got 400.*max_intake_pressure_Pa"):
        pressures(engine, 2000, 400)


@pytest.mark.parametrize("override, field", [
    ({"combustion.heat_release_fraction": 1.5}, "combustion.heat_release_fraction"),
    ({"combustion.polytropic_expansion": 0.9}, "combustion.polytropic_expansion"),
    ({"combustion.evo_deg_atdc": 200.0}, "combustion.evo_deg_atdc"),
])
def test_combustion_yaml_validation(engine, override, field):
    with pytest.raises(ConfigError) as ei:
        engine.with_overrides(override)
    assert ei.value.field == field


def test_operating_point_burn_duration_checked(engine):
    e = engine.with_overrides({"combustion.burn_per_krpm": -25.0})
    with pytest.raises(ConfigError, match="combustion.burn_duration_deg"):
        pressures(e, 6000, 80)
