"""The main job's model update step (explain on the calibration set -> training engine).

Running explain itself costs minutes of Exudyn simulation; it is covered by
tests/test_explain_*.py. Here: the choice of recordings, the cache, and
what carries over to training.
"""
import json

import pytest

from pistonslap.config import ConfigError
from pistonslap.model_update import _summary, one_per_point, update_engine
from pistonslap.pipeline import RunConfig


def _found(name, kind):
    return {"physics": name, "parameters": {"x": {"value": 1.0, "unit": "m", "ci95": [0.9, 1.1]}},
            "evidence": {"kind": kind}}


def test_one_recording_per_calibration_point_first_repeat():
    rows = [{"case_id": c, "speed_rpm": s, "load_Nm": 80.0}
            for c, s in (("a", 1500.0), ("b", 1500.0), ("c", 2000.0), ("d", 1500.0), ("e", 2000.0))]
    assert [r["case_id"] for r in one_per_point(rows)] == ["a", "c"]


def test_only_model_side_physics_change_the_training_engine(tmp_path):
    rep = {"found": [_found("block_mode", "filter")], "updated_engine": "E.yaml",
           "residual": {"before": 3.0, "after": 1.5}, "verdict": "found"}
    s = _summary(rep, tmp_path, reused=False)
    assert s["engine"] is None and s["filters_not_applied"] == ["block_mode"]
    rep["found"].append(_found("pin_offset", "model"))
    s = _summary(rep, tmp_path, reused=False)
    assert s["engine"] == str(tmp_path / "updated_engine.yaml") and s["filters_not_applied"] == ["block_mode"]
    assert _summary({"found": [], "updated_engine": "E.yaml"}, tmp_path, reused=False)["engine"] is None


def test_a_finished_update_is_reused_without_simulating(tmp_path, monkeypatch):
    rows = [{"case_id": "c1", "speed_rpm": 2000.0, "load_Nm": 80.0, "file": str(tmp_path / "none.h5")}]
    import pistonslap.model_update as mu
    key_dirs = []
    monkeypatch.setattr(mu, "_key", lambda obj: key_dirs.append(obj) or "k")
    (tmp_path / "model_update" / "k").mkdir(parents=True)
    (tmp_path / "model_update" / "k" / "report.json").write_text(json.dumps(
        {"found": [_found("pin_offset", "model")], "updated_engine": "U.yaml", "residual": {}}))
    s = update_engine("toyota_3sfe", rows, "3sfe_sweep.yaml", tmp_path, say=lambda m: None)
    assert s["reused"] and s["engine"] == str(tmp_path / "model_update" / "k" / "updated_engine.yaml")
    # the key covers the recordings, the engine and the block
    assert key_dirs[0]["recordings"] == ["c1"] and key_dirs[0]["block"] == "3sfe_sweep.yaml"
    assert key_dirs[0]["engine"]["name"] == "toyota_3sfe"


def test_run_config_checks_model_update():
    with pytest.raises(ConfigError, match="model_update"):
        RunConfig(model_update="auto")
    assert RunConfig(model_update="explain").model_update == "explain"
