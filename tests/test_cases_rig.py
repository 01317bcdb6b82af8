"""Virtual rig: design counts, blind labels, and the measurement chain on a known signal."""
import numpy as np
import pytest

from pistonslap.cases.rig import (MeasurementChain, apply_measurement_chain, expand_rig, load_rig,
                                  rig_summary)
from pistonslap.config import ConfigError, from_mapping, to_mapping
from pistonslap.recording import Channel, Recording, read_truth
from pistonslap.signal.tacho import tacho_pulses

FS = 25600.0


def test_rig_design_is_the_seed_test_set_plus_extras():
    rig = load_rig("default")
    cases = expand_rig(rig)
    n = rig_summary(cases)
    seed_design = [c for c in cases if c.labels["slap_cylinders"] == [1]
                   and c.content["engine"]["clearance"]["factors"][0] in (3.0, 6.0)]
    normal = [c for c in cases if c.labels["condition"] == "normal"]
    assert len(seed_design) == 28 and len(normal) == 21 and len(seed_design) + len(normal) == 49
    assert 0 < n["misfire"] < 21
    # 28 across the nine operating points at both severities, 9/9/10 per speed as in the seed
    assert {(c.speed_rpm, c.load_Nm, c.content["engine"]["clearance"]["factors"][0])
            for c in seed_design} == {(s, q, f) for s in (1500.0, 2000.0, 3000.0)
                                       for q in (50.0, 80.0, 110.0) for f in (3.0, 6.0)}
    per_speed = [sum(c.speed_rpm == s for c in seed_design) for s in (1500.0, 2000.0, 3000.0)]
    assert per_speed == [9, 9, 10]
    # beyond the seed: other cylinders, and 4.5x / 8x
    assert {c.labels["slap_cylinders"][0] for c in cases if c.labels["slap_cylinders"]} == {1, 2, 3, 4}
    factors = {max(c.content["engine"]["clearance"]["factors"]) for c in cases}
    assert {4.5, 8.0} <= factors
    # every test has its own seed (own noise / combustion draws) and the rig's physics
    assert len({c.content["seed"] for c in cases}) == len(cases)
    e = cases[0].content["engine"]
    assert e["piston"]["pin_offset"] > 0 and e["combustion"]["cov_peak_pressure"] > 0
    assert e["thermal"]["piston_temp_rise_K"] != 0
    # the index sees only what an experimenter knows
    s = cases[0].summary()
    assert set(s) == {"study", "speed_rpm", "load_Nm", "blind"}
    assert [c.case_id for c in expand_rig(rig)] == [c.case_id for c in cases]


def _sim_rec(speed=2000.0, n=int(0.3 * FS)):
    t = np.arange(n) / FS
    rev = t * speed / 60.0
    tacho = np.where(rev % 1.0 < 0.01, 5.0, 0.0)          # ideal once-per-rev edge at TDC
    accel = 20 * np.sin(2 * np.pi * 1200 * t) + 5 * np.sin(2 * np.pi * 12000 * t)
    p = 1e5 + 2e6 * np.clip(np.cos(2 * np.pi * rev / 2), 0, None) ** 20
    return Recording(speed, 80.0, "toyota_3sfe", "simulation",
                     {"accel": Channel(accel, FS, "m/s^2", "acceleration"),
                      "tacho": Channel(tacho, FS, "V", "tacho"),
                      "pressure_1": Channel(p, FS, "Pa", "pressure", cylinder=1)},
                     truth={"seed": 0})


def test_measurement_chain_effects_and_seeding(tmp_path):
    rec = _sim_rec()
    chain = MeasurementChain()
    m1 = apply_measurement_chain(rec, to_mapping(chain), seed=5)
    m2 = apply_measurement_chain(rec, chain, seed=5)
    m3 = apply_measurement_chain(rec, chain, seed=6)
    assert m1.source == "measurement"
    np.testing.assert_array_equal(m1["accel"].data, m2["accel"].data)
    assert not np.array_equal(m1["accel"].data, m3["accel"].data)
    # gain error at 1.2 kHz (in band), anti-alias filter removes most of 12 kHz
    f = np.fft.rfftfreq(rec["accel"].data.size, 1 / FS)
    A = np.abs(np.fft.rfft(m1["accel"].data)) / np.abs(np.fft.rfft(rec["accel"].data)).max()
    A0 = np.abs(np.fft.rfft(rec["accel"].data)) / np.abs(np.fft.rfft(rec["accel"].data)).max()
    i1, i2 = np.argmin(abs(f - 1200)), np.argmin(abs(f - 12000))
    assert A[i1] == pytest.approx(A0[i1] * (1 + chain.accel_gain_error), rel=0.02)
    assert A[i2] < 0.2 * A0[i2]
    # the conditioned tacho still gives one pulse per rev, near TDC, with jitter
    ideal = tacho_pulses(rec["tacho"].data, FS)
    meas = tacho_pulses(m1["tacho"].data, FS)
    assert len(meas) == len(ideal)
    d = meas - ideal
    assert np.all(np.abs(d) < 5e-4)          # within a few degrees at 2000 rpm
    assert np.std(d) > 0                      # not a copy of the ideal edges
    assert set(np.unique(m1["tacho"].data)) <= {0.0, chain.tacho_high_V}
    # truth records the chain; Recording.read never shows it
    path = m1.write(tmp_path / "m.h5")
    assert read_truth(path)["measurement_chain"]["seed"] == 5
    assert Recording.read(path).truth is None


def test_chain_validation():
    with pytest.raises(ConfigError) as e:
        from_mapping(MeasurementChain, {"tacho_threshold_V": 9.0}, "chain")
    assert "chain.tacho_threshold_V" in str(e.value)
    with pytest.raises(ConfigError):
        from_mapping(MeasurementChain, {"accel_noise_rms": -1}, "chain")


def test_rig_block_differs_from_the_training_block_in_wall_thickness(tmp_path):
    from dataclasses import replace
    from pistonslap.cases.study import expand_study
    blk = tmp_path / "train_block.yaml"
    blk.write_text("name: train_block\n")
    rig = replace(load_rig("default"), block=str(blk))
    rc = expand_rig(rig)[0].content["block"]
    tc = expand_study(replace(rig.study(), block=str(blk)))[0].content["block"]
    g_rig, g_train = rc["config"]["geometry"], tc["config"]["geometry"]
    assert g_rig["liner_thickness"] == 0.0062 != g_train["liner_thickness"]
    assert g_rig["side_wall_thickness"] != g_train["side_wall_thickness"]
    assert expand_rig(rig, block=False)[0].content["block"] is None


def test_holdout_rig_runs_the_default_tests_with_other_physics_and_seeds():
    d, h = load_rig("default"), load_rig("holdout")
    assert h.design == d.design and h.operating_points == d.operating_points
    cd, ch = expand_rig(d), expand_rig(h)
    keys = ("fault_state", "slap_cylinders", "repeat")
    assert [[c.labels[k] for k in keys] for c in ch] == [[c.labels[k] for k in keys] for c in cd]
    assert not {c.case_id for c in cd} & {c.case_id for c in ch}
    assert not {c.content["seed"] for c in cd} & {c.content["seed"] for c in ch}
    ed, eh = cd[0].content["engine"], ch[0].content["engine"]
    assert eh["piston"]["pin_offset"] != ed["piston"]["pin_offset"]
    assert eh["film"]["stiffness"] != ed["film"]["stiffness"]
    assert h.block_overrides != d.block_overrides and h.chain != d.chain


def test_design_from_is_resolved_beside_the_rig_and_refuses_two_designs(tmp_path):
    import yaml
    from pistonslap.cases.rig import rig_file
    base = yaml.safe_load(rig_file("default").read_text())
    (tmp_path / "mine.yaml").write_text(yaml.safe_dump({**base, "name": "mine", "base_seed": 5}))
    (tmp_path / "child.yaml").write_text(yaml.safe_dump({"name": "child", "design_from": "mine.yaml"}))
    child = load_rig(tmp_path / "child.yaml")
    assert child.design == load_rig("default").design
    (tmp_path / "both.yaml").write_text(yaml.safe_dump({"name": "both", "design_from": "default",
                                                        "design": base["design"]}))
    with pytest.raises(ConfigError, match="design_from"):
        load_rig(tmp_path / "both.yaml")
    (tmp_path / "lost.yaml").write_text(yaml.safe_dump({"name": "lost", "design_from": "nowhere.yaml"}))
    with pytest.raises(ConfigError, match="design_from.*nowhere"):
        load_rig(tmp_path / "lost.yaml")
    (tmp_path / "chain.yaml").write_text(yaml.safe_dump({"name": "c2", "design_from": "child.yaml"}))
    with pytest.raises(ConfigError, match="design_from"):
        load_rig(tmp_path / "chain.yaml")


def test_an_unknown_rig_is_refused_naming_the_bundled_ones(capsys):
    from pistonslap.cli import main
    assert main(["rig", "--config", "nosuch", "--list"]) == 2
    err = capsys.readouterr().err
    assert "nosuch" in err and "default, holdout" in err
