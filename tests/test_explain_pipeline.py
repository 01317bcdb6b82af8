"""explain end to end on real simulations (one operating point, small library).

The truth recordings come from the real simulate (Exudyn + flexible block)
with nuisances (noise, gain error); explain is run blind on them. Kept to
one operating point and a few candidates for the default-suite budget.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

simulate_mod = pytest.importorskip("pistonslap.engine_model.simulate")

from pistonslap.engine_model import default_engine          # noqa: E402
from pistonslap.explain.library import library_by_name      # noqa: E402
from pistonslap.explain.pipeline import ExplainSettings, explain   # noqa: E402
from pistonslap.explain.selector import SelectorSettings    # noqa: E402
from pistonslap.explain.simulator import _BLOCKS, SimJob, SimSettings, Simulator, job_key   # noqa: E402
from pistonslap.recording import Channel, Recording         # noqa: E402

SPEED, LOAD, FS = 2000.0, 80.0, 25600.0
STEP_S = 1.0 / FS      # coarse solver step: these tests check explain's logic, not the model's accuracy


def _coarse_block_config():
    """A coarse block (first-order mesh, 6 kHz reduction): quick to build and to simulate."""
    from pistonslap.fe_block.config import BlockConfig, BlockMesh, Reduction
    return BlockConfig(name="explain_test", description="coarse block for explain tests",
                       mesh=BlockMesh(maxh=0.05, maxh_bore=0.025, maxh_sensor=0.02, order=1),
                       reduction=Reduction(cutoff_hz=6000.0, max_modes=60))


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    from pistonslap.engine_model.kinematics import skirt_heights_at_tdc
    from pistonslap.fe_block.block import FlexibleBlock
    eng = default_engine()
    blk = FlexibleBlock(_coarse_block_config(), eng, patch_heights_m=skirt_heights_at_tdc(eng))
    sim = Simulator(SimSettings(cycles=2, block=blk, step_s=STEP_S), workers=1,
                    cache_dir=tmp_path_factory.mktemp("simcache"))
    # one real simulation of the nominal model serves as the hidden "truth" of the
    # tests below (each adds its own effect and the nuisances: noise, gain error);
    # it is the very run explain's model evaluation of the nominal engine needs, so
    # the default suite pays for one simulation
    base = sim.run([SimJob(eng, SPEED, LOAD, 2, 0)])[0]
    yield {"engine": eng, "block": blk, "sim": sim, "base": base,
           "dir": tmp_path_factory.mktemp("explain")}
    sim.close()


def _truth(env, *, seed=11, rec=None, filt=None, impact=None, noise=0.03, gain=1.15):
    """A blinded 'measurement': accel + tacho + pressure_1 (no crank-angle channel)."""
    rec = rec if rec is not None else env["base"]
    # a test-bed recording does not start on the tacho edge: the steady, deterministic run
    # is extended periodically by 15 ms at both ends, so the first edge (crank 0) is seen
    pad = int(0.015 * FS)
    chans = {}
    for k in ("accel", "tacho", "pressure_1"):
        c = rec[k]
        chans[k] = Channel(np.concatenate([c.data[-pad:], c.data, c.data[:pad]]), c.fs, c.unit,
                           c.quantity, c.cylinder, c.location)
    rec = Recording(rec.speed_rpm, rec.load_Nm, rec.engine, "measurement", chans)
    if filt is not None:
        rec = filt[0].transform(rec, filt[1])
    a = rec["accel"]
    x = a.data.copy()
    if impact is not None:
        x = x + impact(rec)
    rng = np.random.default_rng(seed)
    x = gain * x
    x = x + noise * np.std(x) * rng.standard_normal(x.size)
    rec.channels["accel"] = Channel(x, a.fs, a.unit, a.quantity)
    return rec


def _run(env, recs, library, name, reference_models=None, **kw):
    st = ExplainSettings(sim=env["sim"].settings, library=tuple(library),
                         selector=SelectorSettings(max_terms=1, **kw), workers=1)
    return explain(env["engine"], recs, env["dir"] / name, st, simulator=env["sim"],
                   reference_models=reference_models)


def test_null_says_nothing_missing(env):
    rec = _truth(env)
    rep = _run(env, [rec], ["sensor_resonance", "block_mode"], "null")
    assert rep["verdict"] == "nothing missing", rep["mismatch"]
    assert rep["found"] == [] and rep["unexplained"] == []
    assert rep["notes"] == []       # a gain of 1.15 is a measuring chain's, not worth a note
    out = env["dir"] / "null"
    data = json.loads((out / "report.json").read_text())
    for key in ("found", "unexplained", "mismatch", "residual", "updated_engine"):
        assert key in data
    assert set(data["residual"]) >= {"before", "after", "held_out_before", "held_out_after"}
    assert (out / "report.html").exists() and (out / "updated_engine.yaml").exists()


def test_a_channel_in_g_labelled_m_s2_is_absorbed_by_the_gain_and_noted(env):
    rec = _truth(env, gain=1.15 / 9.81)
    rep = _run(env, [rec], ["sensor_resonance", "block_mode"], "in_g")
    assert rep["verdict"] == "nothing missing", rep["mismatch"]
    assert rep["gain"]["before"] == pytest.approx(1.15 / 9.81, rel=0.1)
    assert any("unit and sensitivity" in n for n in rep["notes"])
    assert json.loads((env["dir"] / "in_g" / "report.json").read_text())["notes"] == rep["notes"]


def test_repeats_at_one_operating_point_are_pooled_and_a_file_given_twice_is_used_once(env):
    a, b = _truth(env, seed=11), _truth(env, seed=12)
    rep = _run(env, [a, b, a], ["sensor_resonance", "block_mode"], "repeats")
    assert rep["verdict"] == "nothing missing", rep["mismatch"]
    assert rep["alignment"]["operating_points"] == ["2000 rpm 80 N m"]
    single = _run(env, [a], ["sensor_resonance", "block_mode"], "single")
    assert rep["alignment"]["cycles"] == [2 * single["alignment"]["cycles"][0]]
    assert any("pooled" in n for n in rep["notes"])
    assert any("recording 3 holds the same vibration samples as recording 1" in n for n in rep["notes"])


def test_without_pressure_the_model_as_given_tells_the_firing_tdc(env, monkeypatch):
    import dataclasses

    import pistonslap.explain.features as features
    rec = _truth(env, seed=13)
    del rec.channels["pressure_1"]
    rep = _run(env, [rec], ["sensor_resonance", "block_mode"], "no_pressure")
    assert rep["alignment"]["firing"] == ["model as given"]
    note = [n for n in rep["notes"] if "firing TDC told by matching the model as given" in n]
    assert len(note) == 1 and note[0].startswith("2000 rpm 80 N m, recording 1: no pressure_1 or cam channel")
    assert ": the vibration's guess, chi2" in note[0] and "UNCERTAIN" not in note[0]
    assert rep["verdict"] == "nothing missing", rep["mismatch"]
    # a wrong guess (cycles starting at the gas-exchange TDC) is put right
    real = features._firing

    def other_tdc(*a, **k):
        fp = real(*a, **k)
        return dataclasses.replace(fp, all_pulses_s=fp.all_pulses_s[1:], times_s=fp.all_pulses_s[1::2])
    monkeypatch.setattr(features, "_firing", other_tdc)
    wrong = _run(env, [rec], ["sensor_resonance", "block_mode"], "no_pressure_wrong_guess")
    note = [n for n in wrong["notes"] if "firing TDC told by matching the model as given" in n]
    assert len(note) == 1 and ": one revolution after the vibration's guess, chi2" in note[0]
    assert wrong["verdict"] == "nothing missing", wrong["mismatch"]
    monkeypatch.setattr(features, "_firing", real)
    # a once-per-cycle cam pulse at firing TDC tells the stroke without pressure
    from pistonslap.signal.tacho import firing_pulses, tacho_pulses
    full = _truth(env, seed=13)
    tch = full["tacho"]
    fp = firing_pulses(tacho_pulses(tch.data, tch.fs), tch.fs, pressure=full["pressure_1"].data)
    t = np.arange(tch.data.size) / tch.fs
    cam = np.zeros_like(t)
    for t0 in fp.times_s:
        cam[(t >= t0) & (t < t0 + 0.0005)] = 5.0
    rec.channels["cam"] = Channel(cam, tch.fs, "V", "cam")
    with_cam = _run(env, [rec], ["sensor_resonance", "block_mode"], "with_cam")
    assert with_cam["alignment"]["firing"] == ["cam"]
    assert not any("firing TDC" in n for n in with_cam["notes"])
    with_p = _run(env, [_truth(env, seed=13)], ["sensor_resonance", "block_mode"], "with_pressure")
    assert with_p["alignment"]["firing"] == ["pressure"]
    assert not any("firing TDC" in n for n in with_p["notes"])


def test_report_json_is_strict_json():
    from pistonslap.explain.report import jsonable
    data = {"a": float("nan"), "b": [np.float64(np.inf), np.int64(3), np.bool_(True)],
            "c": {1: np.array([1.0, -np.inf])}, "d": "text"}
    out = jsonable(data)
    assert out == {"a": None, "b": [None, 3, True], "c": {"1": [1.0, None]}, "d": "text"}
    json.dumps(out, allow_nan=False)


def test_the_decisions_table_shows_a_term_refitted_under_a_later_filter():
    from pistonslap.explain.report import _decisions_html
    hist = [{"step": "add", "candidate": "pin_offset", "lr_drop": 412.9, "lr_threshold": 9.2,
             "explained": 0.82},
            {"step": "refit-under", "candidate": "pin_offset", "under": "tacho_offset",
             "chi2_before": 552.88, "chi2": 202.35, "kept": True}]
    page = "\n".join(_decisions_html(hist))
    assert "<td>refit</td><td>pin_offset under tacho_offset</td>" in page
    assert "chi2 552.9 -&gt; 202.3, kept" in page


def test_gain_notes_name_a_far_gain_and_a_gain_at_its_bound():
    import math
    from pistonslap.explain.pipeline import gain_notes
    assert gain_notes(1.2, math.log(10.0)) == []
    assert "0.102" in gain_notes(0.102, math.log(10.0))[0]
    assert "ran to its bound" in gain_notes(10.0, math.log(10.0))[0]
    assert "ran to its bound" in gain_notes(0.1, math.log(10.0))[0]


def test_a_recording_sampled_slower_than_the_model_is_compared_on_common_bands(env):
    # a 12.8 kHz recording cannot carry the simulation's bands above 5.76 kHz: both sides
    # are compared on the bands the slower one has (this raised a shape error before)
    from scipy.signal import resample_poly
    rec = _truth(env)
    chans = {}
    for k, c in rec.channels.items():
        y = resample_poly(c.data, 1, 2)
        if k == "tacho":
            y = np.where(y > 0.5 * np.max(c.data), np.max(c.data), 0.0)
        chans[k] = Channel(y, c.fs / 2, c.unit, c.quantity, c.cylinder, c.location)
    slow = Recording(rec.speed_rpm, rec.load_Nm, rec.engine, "measurement", chans)
    rep = _run(env, [slow], ["sensor_resonance"], "slow_daq")
    assert rep["verdict"] == "nothing missing", rep["mismatch"]
    from pistonslap.explain.features import FeatureSpec
    from pistonslap.explain.problem import _common_spec
    bands = _common_spec(FeatureSpec(), [slow], 25600.0).bands_hz
    assert max(hi for _, hi in bands) == pytest.approx(0.45 * 12800.0)
    assert len(bands) == len(FeatureSpec().bands_hz) - 1

def test_sensor_resonance_is_found_and_fitted(env):
    cand = library_by_name(["sensor_resonance"])[0]
    true = {"frequency_hz": 5200.0, "damping_ratio": 0.05}
    rec = _truth(env, filt=(cand, true), seed=12)
    rep = _run(env, [rec], ["sensor_resonance", "block_mode"], "sensor",
               reference_models={"truth": {"sensor_resonance": true}, "as given": {}})
    assert rep["found"] and rep["found"][0]["physics"] == "sensor_resonance"
    f = rep["found"][0]["parameters"]["frequency_hz"]
    assert abs(f["value"] - true["frequency_hz"]) <= 0.1 * true["frequency_hz"]
    assert f["ci95"][0] <= f["value"] <= f["ci95"][1]
    res = rep["residual"]
    assert res["after"] < 0.5 * res["before"]
    # reference models are scored with the same yardstick: the model as given is "before",
    # the truth is at least as good as the fit can be (within its noise)
    refs = res["reference_models"]
    assert refs["as given"]["fit"] == pytest.approx(res["before"])
    assert refs["truth"]["fit"] < 0.5 * res["before"]
    assert refs["truth"]["model"] == {"sensor_resonance": true}
    # a one-term reference carries explain's own forward test of that term at the fit points
    t = refs["truth"]["test"]
    assert t["candidate"] == "sensor_resonance" and t["passes"]
    assert t["lr_drop"] > t["lr_threshold"] > 0 and t["explained"] > 0.6
    assert "explained_pressure" in t
    assert "test" not in refs["as given"]
    # one fit point: the term held on the next simulated cycles too, and the page says so
    ev = rep["found"][0]["evidence"]
    assert ev["replication_lr_drop"] >= ev["replication_threshold"] > 0
    assert "'accel'" in (env["dir"] / "sensor" / "post_filters.yaml").read_text().splitlines()[0]
    page = (env["dir"] / "sensor" / "report.html").read_text()
    assert "<h2>Decisions</h2>" in page and "<td>add</td><td>sensor_resonance</td>" in page


def test_a_tacho_edge_off_tdc_is_named_tacho_offset(env):
    rec = _truth(env, seed=14)
    k = 6                                       # the edge 6 samples early: -2.81 deg at 2000 rpm
    true = -k / FS * SPEED / 60.0 * 360.0
    tch = rec["tacho"]
    rec.channels["tacho"] = Channel(np.roll(tch.data, -k), tch.fs, tch.unit, tch.quantity)
    rep = _run(env, [rec], ["tacho_offset", "sensor_resonance"], "tacho_offset")
    assert rep["found"] and rep["found"][0]["physics"] == "tacho_offset", rep["verdict"]
    f = rep["found"][0]["parameters"]["tacho_offset_deg"]
    assert abs(f["value"] - true) <= 0.5 and f["unit"] == "deg"
    assert f["ci95"][0] <= f["value"] <= f["ci95"][1]
    assert rep["residual"]["after"] < rep["residual"]["before"]
    # the recording's pressure peak read late by as much; the updated model's is with it
    p = rep["pressure"][0]
    late = p["before"]["peak_deg"][0] - p["before"]["peak_deg"][1]
    assert late == pytest.approx(-true, abs=0.6)
    assert abs(p["after"]["peak_deg"][0] - p["after"]["peak_deg"][1]) < 0.3 * late
    # not engine physics: it goes to post_filters.yaml, which says what it acts on
    import yaml
    pf = (env["dir"] / "tacho_offset" / "post_filters.yaml").read_text()
    assert "'crank_angle'" in pf.splitlines()[0]
    assert yaml.safe_load(pf)["tacho_offset"]["tacho_offset_deg"] == pytest.approx(f["value"])


def test_reference_models_are_checked_against_the_library():
    from pistonslap.config import PistonslapError
    from pistonslap.explain.pipeline import _check_model
    lib = library_by_name(["sensor_resonance", "pin_offset"])
    # omitted parameters take the candidate's start value
    assert _check_model("r", {"pin_offset": {}}, lib) == {"pin_offset": lib[1].start_values()}
    with pytest.raises(PistonslapError, match="'valve_seat'.*pin_offset, sensor_resonance"):
        _check_model("reference_models.h", {"valve_seat": {}}, lib)
    with pytest.raises(PistonslapError, match="reference_models.h.pin_offset.*'offset'"):
        _check_model("reference_models.h", {"pin_offset": {"offset": 1e-3}}, lib)
    with pytest.raises(PistonslapError, match="sensor_resonance.frequency_hz"):
        _check_model("reference_models.h", {"sensor_resonance": {"frequency_hz": 1e6}}, lib)


def test_extra_impact_is_unexplained_at_its_window(env):
    from pistonslap.signal.tacho import firing_pulses, tacho_pulses

    def impact(rec):
        ch = rec["tacho"]
        fp = firing_pulses(tacho_pulses(ch.data, ch.fs), ch.fs, pressure=rec["pressure_1"].data)
        t = np.arange(rec["accel"].data.size) / FS
        amp = 3.0 * np.std(rec["accel"].data)
        add = np.zeros_like(t)
        for t0c in np.concatenate([[fp.times_s[0] - 120.0 / SPEED], fp.times_s]):
            t0 = t0c + (500.0 / 720.0) * (120.0 / SPEED)    # 500 deg after cylinder-1 firing TDC
            m = (t >= t0) & (t < t0 + 0.008)
            add[m] += amp * np.sin(2 * np.pi * 4500.0 * (t[m] - t0)) * np.exp(-(t[m] - t0) / 0.0008)
        return add

    rec = _truth(env, impact=impact, seed=13)
    rep = _run(env, [rec], ["sensor_resonance", "block_mode"], "impact")
    assert rep["found"] == []
    assert rep["unexplained"], rep["mismatch"]
    u = rep["unexplained"][0]
    assert u["crank_deg"][0] <= 505.0 and u["crank_deg"][1] >= 505.0
    assert u["crank_deg"][1] - u["crank_deg"][0] <= 60.0
    assert u["band_hz"][0] <= 4500.0 <= u["band_hz"][1]


@pytest.mark.slow
@pytest.mark.xfail(reason="known limitation: with the model's own cycle-to-cycle scatter in the "
                          "yardstick (per-cycle sd of ln E ~0.4 in loud cells), +7 deg at one "
                          "operating point with two recorded cycles is not significant "
                          "(mean z^2 0.88): explain says 'nothing missing'", strict=False)
def test_model_physics_recovered(env):
    """A large ignition-timing change is named and its value recovered (one candidate pair)."""
    eng = env["engine"]
    true = 7.0
    truth_eng = eng.with_overrides({"combustion.ignition_offset_deg": true})
    base = env["sim"].run([SimJob(truth_eng, SPEED, LOAD, 2, 0)])[0]
    rec = _truth(env, rec=base, seed=14)
    rep = _run(env, [rec], ["ignition_timing", "clearance"], "ignition", shortlist=1)
    assert rep["found"] and rep["found"][0]["physics"] == "ignition_timing"
    v = rep["found"][0]["parameters"]["ignition_offset_deg"]["value"]
    assert abs(v - true) <= 1.5


def test_a_shorter_run_is_the_start_of_a_longer_one(env, tmp_path):
    # explain takes the model as given (one kept cycle) from the start of its multi-cycle
    # reference run instead of simulating it again: checked against a real run
    eng, st = env["engine"], env["sim"].settings
    long, short = SimJob(eng, SPEED, LOAD, 2, 0), SimJob(eng, SPEED, LOAD, 1, 0)
    derived = Simulator(st, workers=1, cache_dir=tmp_path)
    derived._store(job_key(long, st), env["sim"]._load(job_key(long, st)))   # the fixture's run
    assert derived.derive_prefix(long, short)
    assert not derived.derive_prefix(long, short)          # already there
    got = derived.run([short])[0]
    assert derived.n_run == 0
    real = Simulator(st, workers=1).run([short])[0]
    for name in ("accel", "tacho", "pressure_1", "crank_angle"):
        assert got[name].data.shape == real[name].data.shape
        np.testing.assert_allclose(got[name].data, real[name].data, rtol=0, atol=1e-9 * np.abs(real[name].data).max())
    varied = eng.with_overrides({"combustion.cov_peak_pressure": 0.02})
    assert not derived.derive_prefix(SimJob(varied, SPEED, LOAD, 2, 0), SimJob(varied, SPEED, LOAD, 1, 0))


def test_worker_processes_give_the_in_process_runs(env, tmp_path):
    # the pool path (the CLI's: the block named by a file): the block is made ready before
    # the workers start, and two processes return what one process simulates, in job order
    import yaml

    from pistonslap.fe_block.config import block_config_mapping
    path = tmp_path / "block.yaml"
    path.write_text(yaml.safe_dump(block_config_mapping(_coarse_block_config()), sort_keys=False))
    st = SimSettings(cycles=1, block=str(path), step_s=STEP_S)
    eng = env["engine"]
    jobs = [SimJob(eng, SPEED, LOAD, 1, 0), SimJob(eng, 3000.0, LOAD, 1, 0)]
    with Simulator(st, workers=2) as pool:
        got = pool.run(jobs)
        assert pool.n_run == 2
    assert any(k[0] == str(path) for k in _BLOCKS)      # built here, not only in the workers
    one = Simulator(st, workers=1).run(jobs[1:])[0]
    assert got[1].speed_rpm == 3000.0 and got[0].speed_rpm == SPEED
    np.testing.assert_array_equal(got[1]["accel"].data, one["accel"].data)
