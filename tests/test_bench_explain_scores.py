"""The blinded benchmark's scoring (benchmarks/bench_explain.py): what each figure counts."""
import importlib.util
from pathlib import Path

import pytest

_path = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_explain.py"
_spec = importlib.util.spec_from_file_location("bench_explain", _path)
B = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(B)


def _report(found=(), unexplained=()):
    return {"found": [{"physics": n, "parameters": {}} for n in found],
            "unexplained": [{"crank_deg": list(w), "band_hz": [3200.0, 6400.0]} for w in unexplained],
            "verdict": "x", "residual": {"held_out_before": 2.0, "held_out_after": 1.0}}


def _ool(trial, found=(), unexplained=()):
    truth = {"kind": "out_of_library", "effect": "extra_impact", "window_deg": [200.0, 230.0]}
    r = B.score(truth, _report(found, unexplained))
    r.update({"trial": trial, "seconds_explain": 1.0, "timing": {}})
    return r


def test_circular_iou_wraps_over_720_deg():
    assert B.circular_iou((700.0, 740.0), (700.0, 740.0)) == pytest.approx(1.0)
    assert B.circular_iou((710.0, 730.0), (0.0, 10.0)) == pytest.approx(0.5)
    assert B.circular_iou((100.0, 110.0), (300.0, 310.0)) == 0.0


def test_out_of_library_scores_window_and_forced_name():
    good = _ool(0, unexplained=[(200.0, 230.0)])
    shifted = _ool(1, unexplained=[(250.0, 280.0)])
    forced = _ool(2, found=["contact_stiffness"], unexplained=[(200.0, 220.0)])
    assert good["unexplained_ok"] and not shifted["unexplained_ok"]
    assert forced["unexplained_ok"]          # the IoU score alone does not see the name
    text = B.summarize([good, shifted, forced])
    assert "out-of-library unexplained with IoU >= 0.5: 67% (2/3)" in text
    line = next(ln for ln in text.splitlines() if "forced name" in ln)
    assert "33% (1/3)" in line and "trial 2 contact_stiffness" in line


def _ring_pair(relative_amplitude):
    import dataclasses
    import numpy as np
    from pistonslap.explain.features import FeatureSpec
    from pistonslap.signal.envelope import bandpass
    from pistonslap.signal.synthetic import synthetic_recording
    bare = synthetic_recording(2000.0, 0.5, bursts=((15.0, 10.0), (195.0, 8.0), (375.0, 9.0), (555.0, 7.0)),
                               amplitude_jitter=0.3, noise_std=0.5, pressure=True, seed=3)
    ring = dataclasses.replace(bare, channels=dict(bare.channels))
    eff = {"crank_deg": 450.0, "frequency_hz": 4000.0, "decay_ms": 1.0,
           "relative_amplitude": relative_amplitude}
    ref = float(np.std(bandpass(bare["accel"].data, 25600.0, (2667.0, 6000.0))))
    add = B._add_impact(ring, eff, ref)
    return ring, bare, B.truth_window(ring, add, eff, FeatureSpec())


def test_ring_oracle_sees_a_loud_ring_and_not_a_faint_one():
    ring, bare, window = _ring_pair(10.0)
    assert window[0] <= 450.0 < window[1]
    loud = B.ring_oracle([ring], [bare], window)
    assert loud["detectable"] and loud["iou"] >= 0.5
    ring, bare, window = _ring_pair(1.0)
    faint = B.ring_oracle([ring], [bare], window)
    assert not faint["detectable"]


def test_out_of_library_detectable_subset_is_summarised():
    rows = [_ool(0, unexplained=[(200.0, 230.0)]), _ool(1), _ool(2)]
    for r, d in zip(rows, (True, True, False)):
        r["detectable"] = d
    text = B.summarize(rows)
    assert ("locates the ring (IoU >= 0.5) (detectable) in 67% (2/3); of those: unexplained with IoU >= 0.5 "
            "50% (1/2)") in text
    assert "not detectable: trial 2" in text


def _mixed(trial, found):
    truth = {"kind": "mixed", "effect": "pin_offset", "values": {"pin_offset": 1.0e-3},
             "tacho_offset_deg": -2.5}
    rep = _report()
    rep["found"] = [{"physics": n, "parameters": {k: {"value": v}}} for n, k, v in found]
    r = B.score(truth, rep)
    r.update({"trial": trial, "seconds_explain": 1.0, "timing": {}})
    return r


def test_mixed_trials_score_both_effects():
    both = _mixed(0, [("pin_offset", "pin_offset", 1.05e-3), ("tacho_offset", "tacho_offset_deg", -2.1)])
    far = _mixed(1, [("pin_offset", "pin_offset", 1.3e-3), ("tacho_offset", "tacho_offset_deg", -0.5)])
    one = _mixed(2, [("pin_offset", "pin_offset", 0.98e-3)])
    assert both["right_first"] and both["param_ok"] and both["tacho_ok"] and both["both_ok"]
    assert far["tacho_named"] and not far["tacho_ok"] and not far["param_ok"] and not far["both_ok"]
    assert one["right_first"] and one["param_ok"] and not one["tacho_named"] and not one["both_ok"]
    text = B.summarize([both, far, one])
    assert "both named (tacho within 1 deg): 33% (1/3)" in text
    assert "tacho offset named: 67% (2/3); within 1 deg: 33% (1/3)" in text


def test_mixed_trials_draw_a_slap_effect_and_a_tacho_edge():
    for i in range(6):
        kind, name, values, _ = B.trial_plan(i, 31, mixed=True)
        assert kind == "mixed" and name in B.MIXED_EFFECTS
        assert 1.5 <= abs(values["tacho_offset_deg"]) <= 4.0
    assert B.trial_plan(0, 31, mixed=True)[2] == B.trial_plan(0, 31, mixed=True)[2]


def test_the_rebuilt_tacho_edge_reads_at_the_stated_crank_angle():
    """A benchmark recording's tacho edge is where its truth says: TDC plus the stated
    offset (it used to read about one sample early, an unstated nuisance)."""
    import numpy as np
    from pistonslap.engine_model.simulate import tacho_signal
    from pistonslap.recording import Channel, Recording
    from pistonslap.signal.tacho import tacho_pulses
    fs, rpm = 25600.0, 3000.0
    n = 4 * 512                               # four revolutions, TDCs on samples 0, 512, ...
    crank = np.arange(n) * rpm * 6.0 / fs
    tacho = Channel(tacho_signal(crank), fs, "V", "tacho")
    tdc = np.array([512, 1024, 1536]) / fs    # the first pulse is high at sample 0: no edge
    for offset in (-2.5, 0.0, 3.1):
        r = Recording(rpm, 80.0, "toyota_3sfe", "simulation", {"tacho": tacho})
        B._jitter_tacho(r, np.random.default_rng(0), 0.0, offset)
        read = tacho_pulses(r["tacho"].data, fs)
        assert read == pytest.approx(tdc + offset / (6.0 * rpm), abs=1e-9)
