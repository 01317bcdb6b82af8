"""Tacho pulses, speed, angular resampling and synchronous averaging."""
import numpy as np
import pytest

from pistonslap.signal import (SignalError, angular_resample, speed_from_pulses, synchronous_average,
                               tacho_pulses)
from pistonslap.signal.synthetic import _edge_pulse, crank_angle_deg

FS = 25600.0


def _runup(T=4.0, rpm0=1000.0, slope=500.0, start=-90.0):
    t = np.arange(int(T * FS)) / FS
    th = crank_angle_deg(t, rpm0, slope_rpm_per_s=slope, start_deg=start)
    return t, th


def test_tacho_pulses_have_subsample_timing():
    t, th = _runup(T=1.0, rpm0=1777.0, slope=0.0, start=-37.0)
    v = 5 * _edge_pulse(th, 360.0, 30.0, 3.0) + 0.01 * np.random.default_rng(0).standard_normal(t.size)
    p = tacho_pulses(v, FS)
    exact = (360.0 * np.arange(0, p.size) + 37.0) / (6 * 1777.0)  # crank 0, 360, ...
    assert p.size == exact.size
    assert np.max(np.abs(p - exact)) < 0.05 / FS  # a twentieth of a sample
    _, rpm, mean = speed_from_pulses(p)
    assert mean == pytest.approx(1777.0, rel=1e-5)
    assert np.allclose(rpm, 1777.0, rtol=1e-3)


def test_active_low_tacho_is_timed_at_its_pulse_starts():
    # normally high with a 30-deg low pulse: the same leading edges as the high-going train
    t, th = _runup(T=1.0, rpm0=1777.0, slope=0.0, start=-37.0)
    hi = 5 * _edge_pulse(th, 360.0, 30.0, 3.0)
    p_hi, p_lo = tacho_pulses(hi, FS), tacho_pulses(5.0 - hi, FS)
    assert p_lo.size == p_hi.size
    assert np.max(np.abs(p_lo - p_hi)) < 0.05 / FS
    # a half-disc (50 % duty) keeps its rising edges
    half = 5 * _edge_pulse(th, 360.0, 180.0, 3.0)
    rise = (360.0 * np.arange(p_hi.size) + 37.0) / (6 * 1777.0)
    p = tacho_pulses(half, FS)
    assert np.max(np.abs(p[:rise.size] - rise[:p.size])) < 0.05 / FS


def test_runup_orders_are_recovered_to_one_percent():
    """Speed 1000 -> 3000 rpm in 4 s; orders 3, 7.5 and 24 per revolution."""
    t, th = _runup()
    orders = {3.0: 1.0, 7.5: 0.5, 24.0: 0.25}
    x = sum(a * np.cos(np.deg2rad(th) * o) for o, a in orders.items())
    pulses = tacho_pulses(5 * _edge_pulse(th, 360.0, 30.0, 3.0), FS)
    ang = angular_resample(x, FS, pulses, 1024, pulses_per_cycle=2)
    assert ang.cycles.shape[1] == 1024
    assert ang.cycle_speed_rpm[0] < 1100 and ang.cycle_speed_rpm[-1] > 2900
    y = ang.cycles.ravel()
    n_rev = 2 * ang.n_cycles
    spec = np.abs(np.fft.rfft(y)) * 2 / y.size
    order_axis = np.arange(spec.size) / n_rev
    for o, a in orders.items():
        sel = (order_axis > 0.8 * o) & (order_axis < 1.2 * o)
        i = np.flatnonzero(sel)[np.argmax(spec[sel])]
        assert order_axis[i] == pytest.approx(o, rel=0.01)
        assert spec[i] == pytest.approx(a, rel=0.01)
    # the time-domain spectrum of the same signal smears them (why we resample)
    ft = np.abs(np.fft.rfft(x)) * 2 / x.size
    assert ft.max() < 0.3


def test_resampled_angles_follow_the_pulses():
    t, th = _runup(T=2.0, rpm0=1500.0, slope=300.0, start=-10.0)
    pulses = tacho_pulses(5 * _edge_pulse(th, 360.0, 30.0, 3.0), FS)
    ang = angular_resample(np.deg2rad(th), FS, pulses, 720, pulses_per_cycle=2, antialias=False)
    # the resampled crank angle is the grid angle (offset by the first pulse at 0 deg)
    want = ang.crank_deg[None, :] + 720.0 * np.arange(ang.n_cycles)[:, None]
    assert np.max(np.abs(np.rad2deg(ang.cycles) - want)) < 0.01


def test_synchronous_average_mean_and_scatter():
    rng = np.random.default_rng(2)
    base = np.sin(np.linspace(0, 2 * np.pi, 100, endpoint=False))
    cyc = base + 0.2 * rng.standard_normal((400, 100))
    m, s = synchronous_average(cyc)
    assert np.max(np.abs(m - base)) < 0.05
    assert np.mean(s) == pytest.approx(0.2, rel=0.05)


def test_no_pulses_is_an_error():
    with pytest.raises(SignalError, match="no tacho pulses"):
        tacho_pulses(np.zeros(1000), FS)
    with pytest.raises(SignalError, match="no tacho pulses"):
        tacho_pulses(np.r_[np.zeros(500), np.ones(500)] * 0 + 1.0, FS)


def test_fewer_than_two_cycles_is_an_error():
    t, th = _runup(T=0.1, rpm0=1500.0, slope=0.0, start=-10.0)  # 1.25 rev
    pulses = tacho_pulses(5 * _edge_pulse(th, 360.0, 30.0, 3.0), FS)
    with pytest.raises(SignalError, match="need at least 2"):
        angular_resample(np.ones(t.size), FS, pulses, 720)
    with pytest.raises(SignalError, match="need at least 2"):
        synchronous_average(np.ones((1, 10)))


def test_missing_pulse_and_nan_are_errors():
    t, th = _runup(T=1.0, rpm0=1500.0, slope=0.0, start=-10.0)
    pulses = tacho_pulses(5 * _edge_pulse(th, 360.0, 30.0, 3.0), FS)
    with pytest.raises(SignalError, match="missing or spurious"):
        angular_resample(np.ones(t.size), FS, np.delete(pulses, 5), 720)
    x = np.ones(t.size)
    x[100] = np.nan
    with pytest.raises(SignalError, match="NaN"):
        angular_resample(x, FS, pulses, 720)
    v = 5 * _edge_pulse(th, 360.0, 30.0, 3.0)
    v[7] = np.inf
    with pytest.raises(SignalError, match="NaN"):
        tacho_pulses(v, FS)


def test_first_pulse_angle_shifts_the_cycle_start():
    t, th = _runup(T=1.0, rpm0=1500.0, slope=0.0, start=-10.0)
    pulses = tacho_pulses(5 * _edge_pulse(th, 360.0, 30.0, 3.0), FS)  # at crank 0, 360, ...
    x = np.deg2rad(th)
    # tell it the pulses are at 100 deg: cycles start 100 deg before a pulse
    ang = angular_resample(x, FS, pulses, 720, first_pulse_deg=100.0, antialias=False)
    first = np.rad2deg(ang.cycles[0, 0])
    assert first == pytest.approx(720 - 100.0, abs=0.01)


def test_one_sample_tacho_marks_are_found():
    v = np.zeros(20000)
    marks = np.arange(100, 20000, 1000)
    v[marks] = 1.0
    p = tacho_pulses(v, FS)
    assert p.size == marks.size
    np.testing.assert_allclose(p * FS, marks - 0.5)
