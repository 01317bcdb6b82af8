"""The main job's code path from recordings to report, fast (default suite).

Simulating with the flexible block costs tens of seconds per case on this
machine, so the default suite feeds the job *synthetic* recordings
(:mod:`pistonslap.signal.synthetic`: slap bursts at each cylinder's firing
slot, combustion bursts, noise) through its ``simulator`` hook into the same
case stores; everything after the simulation - features, calibration,
training, diagnosis, scoring, report, resume, truth-blindness - is the real
code. The same checks on real Exudyn simulations are in
``tests/test_pipeline_sim.py`` (marked slow).
"""
import json
import re

import numpy as np
import pytest

from pistonslap.cases.runner import RunSummary
from pistonslap.cases.store import CaseStore
from pistonslap.classifiers.synthetic import firing_slot
from pipeline_checks import check_diagnosis_never_reads_truth
from pistonslap.cli import main
from pistonslap.pipeline import (RunConfig, RunError, choose_phase_harmonics, run_pipeline,
                                 severity_size_choice)
from pistonslap.report.scoring import score
from pistonslap.signal.synthetic import synthetic_recording

FIGS = ("fig07_raw_envelope.png", "fig08_envelopes_vs_load.png", "fig10_phase_polar.png",
        "fig12_impulse_phase_demo.png", "fig20_sim_vs_rig.png", "fig23_mlp1_outputs.png",
        "fig24_mlp2_outputs.png", "confusion_detection.png", "confusion_localization.png",
        "reference_gains.png")


class SyntheticSimulator:
    """Stand-in for the Exudyn sweep: one synthetic recording per case (counts calls)."""

    def __init__(self):
        self.made = 0

    def __call__(self, cases, store_dir, label, **kw):
        store = CaseStore(store_dir)
        s = RunSummary(total=len(cases))
        entries = store.entries()
        for c in cases:
            if store.is_done(c.case_id, entries):
                s.skipped_done += 1
                continue
            ct = c.content
            f = ct["engine"]["clearance"]["factors"]
            bursts = [(40.0 + 180.0 * k, 3.0) for k in range(4)
                      if k not in [firing_slot(m) for m in ct["misfire"]]]
            for cyl, x in enumerate(f, 1):
                if x > 1:  # slap grows with clearance and load, weaker from far cylinders
                    bursts.append((15.0 + 180.0 * firing_slot(cyl),
                                   4.0 * (x - 1) * ct["load_Nm"] / 80.0 / (1.0 + 0.3 * (cyl - 1))))
            rec = synthetic_recording(ct["speed_rpm"], duration_s=0.35, bursts=bursts, noise_std=0.5,
                                      pressure=True, amplitude_jitter=0.05, seed=ct["seed"] % 100003,
                                      load_Nm=ct["load_Nm"], start_deg=400.0)
            rec.source = "measurement" if ct.get("chain") else "simulation"
            rec.truth = {"engine": ct["engine"], "misfire": list(ct["misfire"]),
                         "case": {"labels": c.labels}}
            store.record_done(c, rec, 0.0)
            s.done += 1
            self.made += 1
        return store, s


def tiny():
    return RunConfig(speeds_rpm=(2000.0,), loads_Nm=(80.0, 110.0),
                     fault_states=("healthy", "slap_c1_x3", "slap_c1_x6", "slap_c3_x3", "slap_c3_x6",
                                   "misfire_c2"),
                     rig_states=("healthy", "slap_c1_x3", "slap_c3_x6", "slap_c1_x8", "misfire_c2"),
                     calibration_points=((2000.0, 80.0),), calibration_repeats=3,
                     ga_generations=4, ga_population=6, cv=2, hidden_sizes=(5, 10),
                     severity_hidden_sizes=(5,), spreads=(0.1, 0.3), label="test")


@pytest.fixture(scope="module")
def job(tmp_path_factory):
    work = tmp_path_factory.mktemp("pipe") / "work"
    sim = SyntheticSimulator()
    res = run_pipeline(tiny(), work, progress=False, simulator=sim)
    return work, res, sim


def test_results_and_report(job):
    work, res, sim = job
    def no_nan(c):
        raise AssertionError(f"results.json is not strict JSON ({c})")
    rj = json.loads((work / "report" / "results.json").read_text(), parse_constant=no_nan)
    for k in ("detection", "localization", "severity", "targets", "cases", "seed", "timings_s",
              "figures", "training", "variation", "notes", "simulation"):
        assert k in rj, k
    assert set(rj["targets"]) == {"detection", "localization", "severity_trained", "severity_untrained"}
    for t in rj["targets"].values():
        assert isinstance(t["met"], bool) and t["detail"]
    # 5 fault states x 2 loads + 1 misfire; calibration is not a test recording
    assert rj["n_cases"] == {"training": 11, "rig": 7, "calibration": 3}
    assert sim.made == 21
    det = rj["detection"]
    assert (det["n_slap"], det["n_normal"], det["n_misfire"]) == (4, 3, 1)     # only the scoring read /truth
    assert det["true_positive"] + det["false_negative"] == 4
    assert det["confusion"][0][0] + det["confusion"][0][1] == 3
    assert all(0.0 <= c["p_slap"] <= 1.0 for c in rj["cases"])
    assert rj["training"]["n_rows"] == {"slap": 32, "normal": 12}
    # MLP1 = 10 members, each with its own 10 GA-selected harmonics (seeds 0..9); the
    # detector reads their union, member 0's first
    ms = rj["training"]["detector_members"]
    assert [m["seed"] for m in ms] == list(range(10))
    assert all(len(m["amplitude_harmonics"]) == 10 for m in ms)
    union = list(dict.fromkeys(h for m in ms for h in m["amplitude_harmonics"]))
    assert rj["training"]["amplitude_harmonics"] == union and len(union) > 10
    assert union[:10] == ms[0]["amplitude_harmonics"]
    assert len(rj["training"]["phase_harmonics"]) == 4
    assert rj["variation"]["n_calibration"] == 3
    # level reference from the calibration recordings (same synthetic engine: gain near 1),
    # phase reference and the one-input severity rater are recorded with the training
    lr = rj["training"]["level_reference"]
    assert lr["on"] and [(p["speed_rpm"], p["load_Nm"]) for p in lr["points"]] == [(2000.0, 80.0)]
    assert 0.5 < lr["gain"] < 2.0 and lr["gain"] == pytest.approx(lr["points"][0]["ratio"])
    assert rj["training"]["severity_inputs"] == "envelope_rms"
    assert rj["training"]["phase_reference"] == "normal"
    model = json.loads((work / "model" / "model.json").read_text())
    assert model["reference_gain"] == pytest.approx(lr["gain"])
    # per-harmonic referencing (the default): one gain per harmonic at the calibration point
    assert lr["mode"] == "harmonics" and lr["per_harmonic"]
    assert model["reference_gains"]["points"] == [[2000.0, 80.0]]
    assert len(model["reference_gains"]["gains"][0]) == 40
    assert model["phase_reference"] == "normal" and model["severity_floor"] == pytest.approx(1 / 6)
    # recordings diagnosed later are brought to the training features' rate
    assert model["signal_settings"]["fs_hz"] == 25600.0
    assert all(c["stage_severity"] >= 1 / 6 - 1e-12 for c in rj["cases"])
    # a clear synthetic signal: the three stages should get these right
    assert det["false_negative"] == 0 and det["false_positive"] == 0
    assert rj["localization"]["correct"] == rj["localization"]["n"] == 4
    # the page opens with relative links to PNGs that exist
    html = (work / "report" / "index.html").read_text()
    srcs = re.findall(r'<img src="([^"]+)"', html)
    assert set(FIGS) <= set(srcs)
    for s in srcs:
        assert not s.startswith("/") and (work / "report" / s).is_file()
        assert (work / "report" / s).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "0.004598" in html and "0.03937" in html and "0.04761" in html
    assert html.count("<b>MET</b>") + html.count("<b>MISSED</b>") == 4
    # the training variation (default: the calibration's measured covariance) is said
    assert rj["variation"]["mode"] == "correlated" and rj["variation"]["log_amplitude_modes"] >= 2
    assert "measured covariance of their logarithms" in html


def test_resume_does_no_new_work(job):
    work, res, sim = job
    made = sim.made
    idx = {n: (work / n / "index.jsonl").read_bytes() for n in ("train_cases", "rig_cases", "calibration_cases")}
    feats = sorted(p.stat().st_mtime_ns for p in (work / "features").glob("*.npz"))
    res2 = run_pipeline(tiny(), work, progress=False, simulator=sim)
    assert sim.made == made and res2["simulation"]["new_cases"] == 0
    for n, b in idx.items():
        assert (work / n / "index.jsonl").read_bytes() == b
    assert sorted(p.stat().st_mtime_ns for p in (work / "features").glob("*.npz")) == feats
    assert res2["targets"] == res["targets"]
    assert [c["p_slap"] for c in res2["cases"]] == [c["p_slap"] for c in res["cases"]]


def test_diagnosis_never_reads_truth(job, tmp_path, capsys):
    work, res, _ = job
    check_diagnosis_never_reads_truth(work, res, tmp_path, capsys, n_files=7)


def test_a_recording_at_another_rate_is_diagnosed_as_at_the_model_rate(job, tmp_path, capsys):
    from pistonslap.recording import Recording
    from pistonslap.signal.resample import resample_recording
    work, _, _ = job
    files = sorted((work / "rig_cases" / "cases").glob("*.h5"))[:4]
    slow = [str(resample_recording(Recording.read(f), 12800.0).write(tmp_path / f.name)) for f in files]
    assert main(["diagnose", "--model", str(work / "model"), *map(str, files)]) == 0
    a = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert main(["diagnose", "--model", str(work / "model"), *slow]) == 0
    b = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    for x, y in zip(a, b):
        assert x["slap"] == y["slap"] and x["cylinder"] == y["cylinder"]
        assert y["p_slap"] == pytest.approx(x["p_slap"], abs=0.02)


def test_the_model_carries_the_training_recordings_crank_maps(job):
    from pistonslap.classifiers import DiagnosisPipeline
    work, _, _ = job
    n_train = len((work / "train_cases" / "index.jsonl").read_text().splitlines())
    ref = DiagnosisPipeline.load(work / "model").crank_maps_
    assert ref.maps.shape == (n_train, 5, 72)
    assert ref.points.tolist() == [[2000.0, 80.0], [2000.0, 110.0]]
    assert sorted(set(ref.cylinder.tolist())) == [0, 1, 3]       # normal, cylinder 1 and 3 slap
    res = json.loads((work / "report" / "results.json").read_text())
    so = res["second_opinion"]
    assert so["n_slap"] == res["detection"]["n_slap"] and 0 <= so["found"] <= so["n_slap"]
    assert all(c["map_cylinder"] in (0, 1, 3) for c in res["cases"])
    assert "A second opinion: the training recordings' crank-window maps" in (
        work / "report" / "index.html").read_text()


def test_fresh_refuses_a_foreign_folder(tmp_path):
    (tmp_path / "keep.txt").write_text("not a run folder")
    with pytest.raises(RunError, match="not a pistonslap run folder"):
        run_pipeline(RunConfig(), tmp_path, fresh=True)
    assert (tmp_path / "keep.txt").is_file()


def test_run_config_checks_the_referencing_options():
    from pistonslap.config import ConfigError
    with pytest.raises(ConfigError, match="severity_inputs"):
        RunConfig(severity_inputs="rms")
    with pytest.raises(ConfigError, match="phase_reference"):
        RunConfig(phase_reference="healthy")
    with pytest.raises(ConfigError, match="level_reference"):
        RunConfig(level_reference="yes")
    q = RunConfig.quick()
    assert (q.severity_inputs, q.phase_reference, q.level_reference) == ("envelope_rms", "normal",
                                                                          "harmonics")
    with pytest.raises(ConfigError, match="level_reference"):
        RunConfig(level_reference=True)   # the pre-0.2 boolean: name the choices instead
    # the default calibration set covers every point of the test design
    assert len(RunConfig().calibration_points) == 9
    with pytest.raises(ConfigError, match="variation.*'independent', 'correlated'"):
        RunConfig(variation="gaussian")


def test_run_cli_reports_bad_options(capsys):
    assert main(["run", "--workers", "0"]) == 2
    assert "--workers" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(["run", "--variation", "gaussian"])
    assert e.value.code == 2 and "--variation" in capsys.readouterr().err


def _diag(p, slap, cyl, sev):
    return {"p_slap": p, "slap": p >= 0.5, "cylinder": cyl if p >= 0.5 else None,
            "severity": sev if p >= 0.5 else None, "clearance_ratio": 6 * sev if p >= 0.5 else None,
            "stage_cylinder": cyl, "stage_severity": sev, "stage_clearance_ratio": 6 * sev,
            "case_id": "x", "speed_rpm": 2000.0, "load_Nm": 80.0}


def _truth(ratio, cyl, misfire=()):
    f = [1.0] * 4
    if cyl:
        f[cyl - 1] = ratio
    return {"clearance_factors": f, "misfire": list(misfire), "fault_state": "t", "slap": bool(cyl),
            "cylinder": cyl, "clearance_ratio": ratio if cyl else 1.0}


def test_scoring_targets_can_fail():
    truths = [_truth(3, 1), _truth(6, 2), _truth(3, 3), _truth(6, 4), _truth(8, 1), _truth(1, None, [2])]
    good = [_diag(0.99, 1, 1, 0.5), _diag(0.98, 1, 2, 1.0), _diag(0.97, 1, 3, 0.5),
            _diag(0.99, 1, 4, 1.0), _diag(0.99, 1, 1, 8 / 6), _diag(0.01, 0, 2, 0.2)]
    s = score(good, truths)
    assert all(t["met"] for t in s["targets"].values())
    bad = list(good)
    bad[5] = _diag(0.7, 1, 2, 0.2)        # false alarm on the misfire case
    bad[1] = _diag(0.98, 1, 3, 1.0)       # wrong cylinder
    bad[4] = _diag(0.99, 1, 1, 1.0)       # 8x rated as 6x
    s = score(bad, truths)
    assert not s["targets"]["detection"]["met"] and s["detection"]["false_alarm_misfire"] == 1
    assert not s["targets"]["localization"]["met"] and s["localization"]["correct"] == 4
    assert not s["targets"]["severity_untrained"]["met"]
    assert s["targets"]["severity_trained"]["met"]
    assert s["localization"]["confusion"][1][2] == 1


def test_choose_phase_harmonics_keeps_an_odd_one():
    class Sel:
        ranking = np.array([2, 6, 10, 3, 5])
    assert choose_phase_harmonics(Sel, 3) == (2, 6, 3)
    assert choose_phase_harmonics(Sel, 4) == (2, 6, 10, 3)


def test_severity_size_choice_prefers_the_smallest_net_without_held_out_cases():
    assert severity_size_choice(5, (1, 2, 5), cases_held_out=True) == (5, "")
    size, note = severity_size_choice(5, (2, 1, 5), cases_held_out=False)
    assert size == 1 and "smallest candidate (1)" in note and "CV best (5)" in note
    assert severity_size_choice(5, (5,), cases_held_out=False) == (5, "")


def test_engine_option_changes_the_training_cases_not_the_rig(tmp_path):
    from pistonslap.engine_model import load_engine
    from pistonslap.pipeline import calibration_cases, resolve_block, rig_cases, training_cases
    eng = load_engine("toyota_3sfe").with_overrides({"piston.pin_offset": 0.0008})
    path = eng.save(tmp_path / "updated.yaml")
    block = resolve_block("3sfe_sweep", tmp_path)
    base, moved = tiny(), RunConfig(**{**tiny().__dict__, "engine": str(path)})
    _, t0 = training_cases(base, block)
    _, t1 = training_cases(moved, block)
    assert [c.content["engine"]["piston"]["pin_offset"] for c in t1] == [0.0008] * len(t1)
    assert not {c.case_id for c in t0} & {c.case_id for c in t1}
    assert [c.case_id for c in rig_cases(base, block)] == [c.case_id for c in rig_cases(moved, block)]
    assert ([c.case_id for c in calibration_cases(base, block)]
            == [c.case_id for c in calibration_cases(moved, block)])


def test_training_cycles_change_the_training_cases_not_the_rig(tmp_path):
    from pistonslap.config import ConfigError
    from pistonslap.pipeline import calibration_cases, resolve_block, rig_cases, training_cases
    block = resolve_block("3sfe_sweep", tmp_path)
    base = tiny()
    longer = RunConfig(**{**base.__dict__, "training_cycles": 8})
    _, t0 = training_cases(base, block)
    _, t1 = training_cases(longer, block)
    assert {c.content["simulation"]["cycles"] for c in t0} == {base.cycles}
    assert {c.content["simulation"]["cycles"] for c in t1} == {8}
    # the same cases as recording 8 cycles everywhere: a cache made either way is reused
    _, t8 = training_cases(RunConfig(**{**base.__dict__, "cycles": 8}), block)
    assert [c.case_id for c in t1] == [c.case_id for c in t8]
    assert [c.case_id for c in rig_cases(base, block)] == [c.case_id for c in rig_cases(longer, block)]
    assert ([c.case_id for c in calibration_cases(base, block)]
            == [c.case_id for c in calibration_cases(longer, block)])
    with pytest.raises(ConfigError, match="training_cycles"):
        RunConfig(training_cycles=2)


def test_run_cli_rejects_too_few_training_cycles(tmp_path, capsys):
    assert main(["run", "--work", str(tmp_path / "w"), "--training-cycles", "3"]) == 2
    err = capsys.readouterr().err
    assert "training_cycles" in err and "3" in err
    assert not (tmp_path / "w").exists()


def test_run_cli_rejects_an_unknown_rig(tmp_path, capsys):
    assert main(["run", "--work", str(tmp_path / "w"), "--rig", "nosuch"]) == 2
    err = capsys.readouterr().err
    assert "--rig" in err and "nosuch" in err and "holdout" in err
    assert not (tmp_path / "w").exists()


def test_rig_option_changes_the_test_and_calibration_cases_not_the_training(tmp_path):
    from pistonslap.pipeline import calibration_cases, resolve_block, resolve_rig, rig_cases, training_cases
    block = resolve_block("3sfe_sweep", tmp_path)
    base, other = tiny(), RunConfig(**{**tiny().__dict__, "rig": resolve_rig("holdout")})
    assert [c.case_id for c in training_cases(base, block)[1]] == \
        [c.case_id for c in training_cases(other, block)[1]]
    for make in (rig_cases, calibration_cases):
        a, b = make(base, block), make(other, block)
        assert len(a) == len(b) and not {c.case_id for c in a} & {c.case_id for c in b}


def test_run_cli_rejects_a_missing_engine(tmp_path, capsys):
    assert main(["run", "--work", str(tmp_path / "w"), "--engine", str(tmp_path / "none.yaml")]) == 2
    err = capsys.readouterr().err
    assert "engine" in err and "none.yaml" in err
    assert not (tmp_path / "w" / "train_cases").exists()


def test_study_option_trains_on_its_operating_points_not_the_rigs(tmp_path, capsys):
    import yaml

    from pistonslap.cases.study import study_file
    from pistonslap.pipeline import calibration_cases, resolve_block, resolve_study, rig_cases, training_cases
    d = yaml.safe_load(study_file("paper").read_text())
    d["name"] = "paper_2500"
    d["operating_points"]["speeds_rpm"] = [1500, 2000, 2500, 3000]
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(d))
    block = resolve_block("3sfe_sweep", tmp_path)
    base = RunConfig.quick()
    more = RunConfig.quick(study=resolve_study(str(tmp_path / "s.yaml")))
    _, t0 = training_cases(base, block)
    _, t1 = training_cases(more, block)
    assert {c.content["speed_rpm"] for c in t1} == {1500.0, 2000.0, 2500.0, 3000.0}
    # the paper study's cases are among them (same content, same id: a cache is reused)
    assert {c.case_id for c in t0} <= {c.case_id for c in t1}
    assert [c.case_id for c in rig_cases(base, block)] == [c.case_id for c in rig_cases(more, block)]
    assert ([c.case_id for c in calibration_cases(base, block)]
            == [c.case_id for c in calibration_cases(more, block)])
    assert main(["run", "--work", str(tmp_path / "w"), "--study", str(tmp_path / "none.yaml")]) == 2
    err = capsys.readouterr().err
    assert "--study" in err and "none.yaml" in err and "Traceback" not in err
    assert not (tmp_path / "w").exists()


def test_model_update_trains_on_the_engine_it_returns(tmp_path, monkeypatch):
    # the explain step itself runs Exudyn (tests/test_explain_*.py); here: its wiring into the job
    import dataclasses

    import pistonslap.model_update as mu
    from pistonslap.engine_model import load_engine
    path = load_engine("toyota_3sfe").with_overrides({"piston.pin_offset": 0.0009}).save(tmp_path / "u.yaml")
    seen = {}

    def fake_update(engine_ref, calib_rows, block_path, work, **kw):
        seen["calib"] = [r["case_id"] for r in calib_rows]
        return {"engine": str(path), "found": [{"physics": "pin_offset", "parameters": {
            "pin_offset": {"value": 0.0009, "unit": "m", "ci95": [0.0008, 0.001]}}, "evidence": {}}],
            "filters_not_applied": [], "residual": {"before": 4.0, "after": 2.0}, "verdict": "found",
            "unexplained": [], "report": str(work / "model_update" / "k"), "seconds": 1.0, "reused": False}

    monkeypatch.setattr(mu, "update_engine", fake_update)
    sim = SyntheticSimulator()
    cfg = dataclasses.replace(tiny(), model_update="explain")
    res = run_pipeline(cfg, tmp_path / "work", progress=False, simulator=sim)
    assert len(seen["calib"]) == 3      # the calibration set, never a test recording
    from pistonslap.recording import read_truth
    files = sorted((tmp_path / "work" / "train_cases" / "cases").glob("*.h5"))
    assert files and all(read_truth(f)["engine"]["piston"]["pin_offset"] == pytest.approx(0.0009)
                         for f in files)
    rig = sorted((tmp_path / "work" / "rig_cases" / "cases").glob("*.h5"))
    assert rig and all(read_truth(f)["engine"]["piston"]["pin_offset"] != pytest.approx(0.0009)
                       for f in rig)    # the rig keeps its own engine
    assert res["model_update"]["engine"] == str(path)
    assert any("Model update" in n and "pin_offset" in n for n in res["notes"])


def test_severity_repeatability_is_the_spread_of_repeated_tests():
    from pistonslap.report.scoring import severity_repeatability
    truths = [_truth(3, 1), _truth(3, 1), _truth(6, 1), _truth(6, 1), _truth(6, 2), _truth(1, None)]
    sev = [0.45, 0.55, 1.0, 1.2, 0.9, 0.1]
    sp = [2000.0] * 6
    q = [80.0] * 6
    rep = severity_repeatability(sev, truths, sp, q)
    # two repeated tests (3x c1, 6x c1); c2 6x and the normal case have no repeat
    assert (rep["groups"], rep["recordings"]) == (2, 4)
    sd = np.sqrt(((0.05 ** 2) * 2 + (0.1 ** 2) * 2) / 2)
    assert rep["std_per_recording"] == pytest.approx(sd)
    assert rep["fitness_floor"] == pytest.approx(np.sqrt(2 / np.pi) * sd)
    # another operating point is another test, not a repeat
    assert severity_repeatability(sev, truths, sp, [80.0, 50.0, 80.0, 50.0, 80.0, 80.0]) is None
    s = score([_diag(0.9, 1, t["cylinder"] or 1, v) for t, v in zip(truths, sev)], truths)
    assert "repeat recordings alone" in s["targets"]["severity_trained"]["detail"]
