"""Unit tests of explain's pure signal/statistics parts on cheap synthetic signals."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from pistonslap.explain.features import FeatureSpec, align
from pistonslap.explain.library import BlockMode, Parameter, SensorResonance, default_library
from pistonslap.explain.locate import (CompareSettings, bonferroni_z, compare_all, find_regions,
                                       scan_stat, significance_mask, _circular_span)
from pistonslap.explain.pipeline import choose_fit_ops
from pistonslap.recording import Channel, Recording

FS = 25600.0


def synth(speed_rpm=2000.0, n_cycles=6, impacts=((10.0, 1.0, 2000.0),), noise=0.02, seed=0,
          cycle_jitter=0.0, gain=1.0):
    """Accel: decaying 'impact' rings at fixed crank angles (deg, amplitude, Hz) + white noise.

    Tacho: a 1 ms pulse at every revolution (crank 0 and 360 deg).
    """
    rng = np.random.default_rng(seed)
    t_cyc = 120.0 / speed_rpm
    n = int((n_cycles + 0.5) * t_cyc * FS)
    t = np.arange(n) / FS
    x = noise * rng.standard_normal(n)
    for c in range(n_cycles + 1):
        for deg, amp, f in impacts:
            t0 = (c + deg / 720.0) * t_cyc + 0.002
            a = amp * (1 + cycle_jitter * rng.standard_normal())
            m = (t >= t0) & (t < t0 + 0.01)
            tt = t[m] - t0
            x[m] += a * np.sin(2 * np.pi * f * tt) * np.exp(-tt / 0.0015)
    tacho = np.zeros(n)
    for k in range(2 * n_cycles + 2):
        t0 = 0.002 + k * t_cyc / 2
        tacho[(t >= t0) & (t < t0 + 0.001)] = 5.0
    return Recording(speed_rpm, 80.0, "synthetic", "measurement",
                     {"accel": Channel(gain * x, FS, "m/s^2", "acceleration"),
                      "tacho": Channel(tacho, FS, "V", "tacho")})


def test_bonferroni_threshold_grows_with_tests():
    z1 = bonferroni_z(0.05, 1)
    assert z1 == pytest.approx(1.959964, abs=1e-5)
    assert bonferroni_z(0.05, 1000) > bonferroni_z(0.05, 10) > z1


def test_null_maps_rarely_significant():
    rng = np.random.default_rng(1)
    hits = 0
    for _ in range(200):
        z = rng.standard_normal((3, 5, 72))
        mask, *_ = significance_mask(z, 0.05)
        hits += bool(mask.any())
    assert hits / 200 <= 0.1   # family-wise rate ~0.05


def test_run_test_finds_a_ring_the_cell_tests_miss():
    # a ring at one crank angle: z 3 in two adjacent windows of one band at both
    # operating points; no cell reaches the per-cell or Stouffer thresholds (4.6, 4.4)
    rng = np.random.default_rng(3)
    z = 0.3 * rng.standard_normal((2, 5, 72))
    z[:, 2, 40:42] = 3.0
    mask, stouffer, each, z_each, z_comb = significance_mask(z, 0.01)
    assert not each.any() and np.abs(stouffer).max() < z_comb
    assert mask[2, 40] and mask[2, 41]
    assert mask.sum() == 2
    s = scan_stat(z)
    assert s.shape == (2, 5, 72)
    assert s[0, 2, 40] == pytest.approx(12.0 / 2.0)     # sum of 4 z's / sqrt(2 ops x 2 windows)
    # one-sided: the same run quieter than the model is left to the cell tests
    mask_neg, *_ = significance_mask(-z, 0.01)
    assert not mask_neg.any()
    comps = [SimpleNamespace(z=z[i], excess=np.where(z[i] > 1, 1.0, 0.0)) for i in range(2)]
    regs = find_regions(comps, np.array([[400.0 * 2 ** b, 800.0 * 2 ** b] for b in range(5)]),
                        np.arange(73) * 10.0)
    assert len(regs) == 1
    r = regs[0]
    assert r.crank_deg == (400.0, 420.0) and r.band_hz == (1600.0, 3200.0)
    assert r.run_z == pytest.approx(6.0) and r.operating_points == []


def test_run_test_wraps_the_cycle():
    z = np.zeros((2, 5, 72))
    z[:, 1, [71, 0]] = 3.0
    mask, *_ = significance_mask(z, 0.01)
    assert mask[1, 71] and mask[1, 0]


def test_circular_span_wraps():
    assert _circular_span([70, 71, 0, 1], 72) == (70, 4)
    assert _circular_span([5, 6, 7], 72) == (5, 3)


def test_align_shapes_and_energy_at_impact_angle():
    rec = synth(impacts=((100.0, 1.0, 2000.0),))
    spec = FeatureSpec()
    a = align(rec, spec)
    assert a.energy.shape[0] == len(spec.bands_for(FS))
    assert a.energy.shape[2] == 72
    assert a.n_cycles >= 5
    band = 2  # 1600-3200 Hz holds the 2 kHz ring
    w = int(np.argmax(a.mean_energy[band]))
    # the ring starts at 100 deg and decays over a few ms (12 deg/ms at 2000 rpm)
    assert 100.0 <= a.window_edges_deg[w] <= 130.0


def test_gain_is_a_nuisance_and_extra_impact_is_located():
    spec = FeatureSpec()
    model = align(synth(seed=1), spec)
    same = align(synth(seed=2, gain=1.7), spec)
    comps = compare_all([same], [model], CompareSettings())
    assert comps[0].gain == pytest.approx(1.7, rel=0.1)
    regs = find_regions(comps, same.bands_hz, same.window_edges_deg)
    assert regs == []
    extra = align(synth(seed=3, impacts=((10.0, 1.0, 2000.0), (400.0, 0.5, 5000.0))), spec)
    comps = compare_all([extra], [model], CompareSettings())
    regs = find_regions(comps, extra.bands_hz, extra.window_edges_deg)
    assert regs, "an extra impact must be located"
    r = regs[0]
    assert r.sign == 1
    assert r.band_hz[0] <= 5000.0 <= r.band_hz[1]
    assert r.crank_deg[0] <= 410.0 and r.crank_deg[1] >= 410.0
    assert r.crank_deg[1] - r.crank_deg[0] <= 60.0


def test_scatter_feature_sees_cycle_to_cycle_variation():
    spec = FeatureSpec()
    model = align(synth(seed=1, n_cycles=3), spec)
    st = CompareSettings(scatter_floor=0.15)
    steady = compare_all([align(synth(seed=4, n_cycles=10), spec)], [model], st)
    jitter = compare_all([align(synth(seed=5, n_cycles=10, cycle_jitter=0.5), spec)], [model], st)
    assert np.max(np.abs(steady[0].scatter_z)) < 3
    assert np.max(jitter[0].scatter_z) > 4


def test_parameter_unit_mapping_roundtrip():
    p = Parameter("k", "N/m", 1e3, 1e7, 1e5, scale="log")
    assert p.to_unit(1e5) == pytest.approx(0.5)
    assert p.from_unit(0.25) == pytest.approx(1e4)
    q = Parameter("x", "m", -2.0, 2.0, 0.0)
    assert q.from_unit(q.to_unit(1.3)) == pytest.approx(1.3)
    with pytest.raises(Exception):
        Parameter("bad", "1", 0.0, 1.0, 0.5, scale="log")


def _gain_at(filter_fn, f):
    t = np.arange(int(FS)) / FS
    x = np.sin(2 * np.pi * f * t)
    y = filter_fn(x)
    return np.std(y[5000:]) / np.std(x[5000:])


def test_sensor_resonance_response():
    c = SensorResonance()
    v = {"frequency_hz": 4000.0, "damping_ratio": 0.05}
    fn = lambda x: c.filter(x, FS, v)
    assert _gain_at(fn, 300.0) == pytest.approx(1.0, abs=0.02)
    assert _gain_at(fn, 4000.0) == pytest.approx(1 / (2 * 0.05), rel=0.1)
    assert _gain_at(fn, 10000.0) < 0.5


def test_block_mode_response():
    c = BlockMode()
    v = {"frequency_hz": 2500.0, "damping_ratio": 0.02, "coupling": 3.0}
    fn = lambda x: c.filter(x, FS, v)
    assert _gain_at(fn, 2500.0) == pytest.approx(4.0, rel=0.05)
    assert _gain_at(fn, 500.0) == pytest.approx(1.0, abs=0.1)
    v["coupling"] = -0.5
    assert _gain_at(fn, 2500.0) == pytest.approx(0.5, rel=0.05)


def test_tacho_offset_shifts_the_simulated_crank_angle():
    from pistonslap.explain.library import TachoOffset
    c = TachoOffset()
    th = np.mod(np.arange(0.0, 1440.0, 0.5), 720.0)
    out = c.filter(th, FS, {"tacho_offset_deg": -2.5})   # the edge 2.5 deg before TDC
    assert np.allclose(np.mod(out - th, 720.0), 2.5) and out.min() >= 0 and out.max() < 720
    assert c.channel == "crank_angle" and c.kind == "filter"


def test_library_has_the_named_candidates():
    names = [c.name for c in default_library()]
    for n in ("pin_offset", "pin_friction", "clearance", "ignition_timing", "combustion_variability",
              "film_stiffness", "film_damping", "contact_stiffness", "block_mode", "sensor_resonance",
              "tacho_offset"):
        assert n in names
    for c in default_library():
        for p in c.parameters:
            assert p.lo < p.hi and p.unit


def test_choose_fit_ops_spreads():
    ops = [(s, l) for s in (1500, 2000, 3000) for l in (50, 80, 110)]
    idx = choose_fit_ops(ops, 3)
    assert len(idx) == 3 and len(set(idx)) == 3
    chosen = [ops[i] for i in idx]
    assert (2000, 80) in chosen
    assert len({s for s, _ in chosen}) >= 2 and len({l for _, l in chosen}) >= 2


def test_fit_ops_start_where_the_located_mismatch_is_largest():
    from pistonslap.explain.pipeline import mismatch_weight
    ops = [(s, l) for s in (1500, 2000, 3000) for l in (50, 80, 110)]
    mask = np.zeros((2, 4), bool)
    mask[1, 2] = True
    # the mismatch is at 3000 rpm 110 N m (index 8): z 5 there, noise elsewhere
    from pistonslap.explain.locate import Comparison
    zero = np.zeros((2, 4))
    comps = [Comparison(f_rec=zero, f_model=zero, sigma=zero + 1,
                        z=np.where(mask, 5.0 if i == 8 else 1.2, 0.3), excess=zero,
                        noise=np.zeros(2), scatter_z=np.ones(3), scatter_rec=np.zeros(3),
                        scatter_model=np.zeros(3), gain=1.0) for i in range(len(ops))]
    w = mismatch_weight(comps, mask)
    assert np.argmax(w) == 8 and w[8] == pytest.approx(24.0)
    idx = choose_fit_ops(ops, 3, w)
    assert idx[0] == 8 and len(set(idx)) == 3
    assert choose_fit_ops(ops, 3, np.zeros(9)) == choose_fit_ops(ops, 3)   # nothing located: geometry


def test_model_spread_is_the_per_cycle_variance_and_widens_sigma():
    from pistonslap.explain.features import Aligned
    from pistonslap.explain.locate import model_spread
    rng = np.random.default_rng(4)
    nb, nc, nw = 2, 40, 72
    # ln E scattered by 0.3 per cycle around 5 in every cell
    e = np.exp(5.0 + 0.3 * rng.standard_normal((nb, nc, nw)))
    a = Aligned(bands_hz=np.array([[400.0, 800.0], [800.0, 1600.0]]), window_edges_deg=np.arange(73) * 10.0,
                energy=e, crank_deg=np.arange(1440) * 0.5, envelope_cycles=np.zeros((nc, 1440)),
                speed_rpm=2000.0, load_Nm=80.0)
    v = model_spread(a)
    assert v.shape == (nb, nw)
    # delta method on ln(mean): var(E)/mean^2 ~ exp(s^2) - 1 for a log-normal
    assert np.median(v) == pytest.approx(np.exp(0.09) - 1.0, rel=0.25)
    one = Aligned(bands_hz=a.bands_hz, window_edges_deg=a.window_edges_deg, energy=e[:, :1] * 1.5,
                  crank_deg=a.crank_deg, envelope_cycles=a.envelope_cycles[:1], speed_rpm=2000.0,
                  load_Nm=80.0)
    st = CompareSettings(fit_gain=False)
    plain = compare_all([a], [one], st)[0]
    wide = compare_all([a], [one], st, model_vars=[v])[0]
    assert np.all(wide.sigma >= plain.sigma) and np.mean(np.abs(wide.z)) < np.mean(np.abs(plain.z))


def _with_pressure(rec, peak_deg=13.0, peak_Pa=3.0e6, cov=0.0, seed=0):
    """``rec`` plus a cylinder-1 pressure: a bell of ``peak_Pa`` at ``peak_deg`` after each
    firing TDC (crank 0 = the tacho's even pulses), its height scattered by ``cov``."""
    rng = np.random.default_rng(seed)
    acc = rec["accel"]
    n = acc.data.size
    t_cyc = 120.0 / rec.speed_rpm
    t = np.arange(n) / FS
    p = np.full(n, 1.0e5)
    for c in range(-1, int(n / FS / t_cyc) + 2):
        h = peak_Pa * (1.0 + cov * rng.standard_normal())
        theta = (t - 0.002 - c * t_cyc) / t_cyc * 720.0       # crank deg after this firing TDC
        p += h * np.exp(-0.5 * ((theta - peak_deg) / 15.0) ** 2)
    ch = dict(rec.channels)
    ch["pressure_1"] = Channel(p, FS, "Pa", "pressure", cylinder=1)
    return Recording(rec.speed_rpm, rec.load_Nm, rec.engine, rec.source, ch)


def test_pressure_peak_and_its_crank_angle_are_read_per_cycle():
    a = align(_with_pressure(synth(), peak_deg=13.0, peak_Pa=3.0e6))
    assert a.pressure_peak_Pa.shape == (a.n_cycles,)
    assert np.allclose(a.pressure_peak_deg, 13.0, atol=0.3)
    assert np.allclose(a.pressure_peak_Pa, 3.1e6, rtol=0.01)
    assert align(synth()).pressure_peak_Pa is None


def test_a_later_pressure_peak_and_a_scattered_one_are_significant():
    from pistonslap.explain.locate import pressure_significant
    model = align(_with_pressure(synth(seed=1), peak_deg=13.0))
    same = align(_with_pressure(synth(seed=2), peak_deg=13.0, seed=2))
    early = align(_with_pressure(synth(seed=3), peak_deg=8.0, peak_Pa=3.4e6, seed=3))
    scattered = align(_with_pressure(synth(seed=4), peak_deg=13.0, cov=0.15, seed=4))
    st = CompareSettings()
    c_same = compare_all([same], [model], st)[0]
    assert np.all(np.abs(c_same.pressure_z) < 1.0) and pressure_significant([c_same]) == []
    c_early = compare_all([early], [model], st)[0]
    assert c_early.pressure_z[1] < -4.0 and c_early.pressure_z[0] > 2.5     # earlier, higher
    assert set(pressure_significant([c_early])) >= {"peak_angle"}
    c_scat = compare_all([scattered], [model], st)[0]
    assert c_scat.pressure_scatter_z[0] > 3.0
    assert "peak_pressure_scatter" in pressure_significant([c_scat])
    # the pressure features count in the residual and in chi2 (the selector sees them)
    assert c_early.residual_vector().size == c_early.z.size + c_early.scatter_z.size + 3
    assert c_early.chi2 == pytest.approx(float(np.sum(c_early.residual_vector() ** 2)))
    # off: no pressure features
    off = compare_all([early], [model], CompareSettings(pressure=False))[0]
    assert off.pressure_z.size == 0 and off.residual_vector().size == off.z.size + off.scatter_z.size


def test_the_gain_fit_minimises_the_full_chi2_computed_once_per_recording():
    # the gain fit evaluates only the gain-dependent cells (locate._chi2_at); it must give
    # the chi2 the full comparison at that gain gives, and its gain must be the minimum
    from pistonslap.explain.locate import _chi2_at, _comparison, _gain_free
    spec, st = FeatureSpec(), CompareSettings()
    sims = [align(synth(seed=1, n_cycles=2), spec), align(synth(seed=4, speed_rpm=3000.0, n_cycles=2), spec)]
    recs = [align(synth(seed=2, gain=1.4, cycle_jitter=0.2), spec),
            align(synth(seed=5, speed_rpm=3000.0, gain=1.4, cycle_jitter=0.2), spec)]
    parts = [_gain_free(r, s, st) for r, s in zip(recs, sims)]
    for lg in (-0.7, 0.0, 0.31, 1.2):
        for g in parts:
            assert _chi2_at(g, lg, st) == _comparison(g, lg, st).chi2
    comps = compare_all(recs, sims, st)
    lg = np.log(comps[0].gain)
    assert comps[0].gain == comps[1].gain            # one gain shared by the recordings
    best = sum(c.chi2 for c in comps)
    for d in (-0.01, 0.01):
        assert best <= sum(_comparison(g, lg + d, st).chi2 for g in parts) + 1e-9


def test_align_fills_in_a_dropped_tacho_pulse_and_keeps_the_cycles_around_a_gap():
    rec = synth(n_cycles=10)
    full = align(rec, FeatureSpec())
    data = rec["tacho"].data.copy()
    x = rec["tacho"].data
    on = np.flatnonzero(x > 2.5)
    first = on[np.r_[True, np.diff(on) > 1]]        # the pulses' first samples
    k = first[-5]
    x[k:k + int(0.002 * FS)] = 0.0                  # one pulse lost near the end: filled in
    one = align(rec, FeatureSpec())
    assert any("1 missing tacho pulse(s) filled in" in n for n in one.notes)
    assert one.n_cycles == full.n_cycles
    np.testing.assert_allclose(np.log(one.mean_energy), np.log(full.mean_energy), atol=0.05)
    x[:] = data
    for k in first[-7:-3]:                          # four in a row: a gap, its cycles go
        x[k:k + int(0.002 * FS)] = 0.0
    dropped = align(rec, FeatureSpec())
    assert any("pulses left out" in n for n in dropped.notes)
    assert 2 <= dropped.n_cycles < full.n_cycles
    assert not any("left out" in n or "filled in" in n for n in full.notes)


def test_a_clearance_change_moves_every_gap_by_the_same_amount():
    # a warm engine is tighter by the same um in a worn cylinder as in a normal one: an updated
    # model's 3x cylinder runs at 3 normal + change, not 3x the changed gap
    from pistonslap.engine_model import default_engine
    from pistonslap.explain.library import library_by_name
    eng = default_engine().with_overrides({"clearance.factors": [3.0, 1.0, 1.0, 1.0]})
    c = library_by_name(["clearance"], eng)[0]
    upd = c.apply(eng, {"clearance_scale": 0.7})
    n = eng.clearance.normal
    assert upd.radial_clearance(2) == pytest.approx(0.7 * n)      # a normal cylinder: scaled
    assert upd.radial_clearance(1) == pytest.approx(3 * n - 0.3 * n)
    assert upd.clearance.normal == n and upd.clearance.running_change == pytest.approx(-0.3 * n)
    # written to the engine mapping only when set: engines without it keep their case ids
    assert "running_change" not in eng.to_dict()["clearance"]
    assert upd.to_dict()["clearance"]["running_change"] == pytest.approx(-0.3 * n)
    from pistonslap.engine_model.engine import Engine
    assert Engine.from_dict(upd.to_dict()).radial_clearance(1) == pytest.approx(2.7 * n)


def test_a_running_change_that_closes_the_gap_is_refused():
    from pistonslap.config import ConfigError
    from pistonslap.engine_model import default_engine
    with pytest.raises(ConfigError, match="running_change"):
        default_engine().with_overrides({"clearance.running_change": -6e-5})
