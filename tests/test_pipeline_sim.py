"""The main job on real Exudyn simulations with the flexible block (slow: minutes to hours).

Marked slow: on the shared, loaded 2-core machine one 4-cycle case at 2000 rpm
with the coarse test block took 330-630 s per worker (benchmarks/bench_pipeline.py
measures it), far over the default suite's budget; the 12 cases below take
about 40 min there. The fast path is tests/test_pipeline_run.py.

The tiny design: 2000 rpm / 80 N m only; training = healthy, slap in cylinders
1 and 3 at 3x and 6x, a cylinder-2 misfire (6 simulations); rig = 4 test
recordings (healthy, slap c1 6x, c3 6x, c1 8x); calibration = 2 rig runs at
normal clearance; a coarse block (modes to 6 kHz).
"""
import json
import re
from pathlib import Path

import pytest
import yaml

from pipeline_checks import check_diagnosis_never_reads_truth
from pistonslap.cli import main
from pistonslap.pipeline import RunConfig, run_pipeline

pytestmark = pytest.mark.slow

TRAIN_STATES = ("healthy", "slap_c1_x3", "slap_c1_x6", "slap_c3_x3", "slap_c3_x6", "misfire_c2")
RIG_STATES = ("healthy", "slap_c1_x6", "slap_c3_x6", "slap_c1_x8")
FIGS = ("fig07_raw_envelope.png", "fig08_envelopes_vs_load.png", "fig10_phase_polar.png",
        "fig12_impulse_phase_demo.png", "fig20_sim_vs_rig.png", "fig23_mlp1_outputs.png",
        "fig24_mlp2_outputs.png", "confusion_detection.png", "confusion_localization.png")


def _block_yaml(path: Path) -> str:
    from pistonslap.fe_block.config import BlockConfig, BlockMesh, Reduction, block_config_mapping
    cfg = BlockConfig(name="pipeline-test",
                      mesh=BlockMesh(maxh=0.06, maxh_bore=0.03, maxh_sensor=0.03, grading=0.8),
                      reduction=Reduction(cutoff_hz=6000.0))
    path.write_text(yaml.safe_dump(block_config_mapping(cfg), sort_keys=False))
    return str(path)


def tiny_config(block: str) -> RunConfig:
    # warm-up 0, 4 cycles: the cheapest run that still gives the two firing-anchored cycles
    # the features need (RunConfig.cycles explains why 4)
    return RunConfig(block=block, cycles=4, warmup_cycles=0, speeds_rpm=(2000.0,), loads_Nm=(80.0,),
                     fault_states=TRAIN_STATES, rig_states=RIG_STATES,
                     calibration_points=((2000.0, 80.0),), calibration_repeats=2,
                     ga_generations=3, ga_population=6, cv=2, hidden_sizes=(5,),
                     severity_hidden_sizes=(5,), spreads=(0.1, 0.3), label="test")


@pytest.fixture(scope="module")
def job(tmp_path_factory):
    d = tmp_path_factory.mktemp("pipe")
    cfg = tiny_config(_block_yaml(d / "block.yaml"))
    work = d / "work"
    res = run_pipeline(cfg, work, workers=2, progress=False)
    return cfg, work, res


def test_results_and_report(job):
    cfg, work, res = job
    rj = json.loads((work / "report" / "results.json").read_text())
    for k in ("detection", "localization", "severity", "targets", "cases", "seed", "timings_s",
              "figures", "training", "variation", "notes"):
        assert k in rj, k
    assert set(rj["targets"]) == {"detection", "localization", "severity_trained", "severity_untrained"}
    for t in rj["targets"].values():
        assert isinstance(t["met"], bool) and t["detail"]
    assert rj["n_cases"] == {"training": 6, "rig": 4, "calibration": 2}
    det = rj["detection"]
    assert det["n_slap"] == 3 and det["n_normal"] == 1      # truth read by the scoring
    assert det["true_positive"] + det["false_negative"] == 3
    assert all(0.0 <= c["p_slap"] <= 1.0 for c in rj["cases"])
    assert rj["seed"]["detection"]["fitness"] == pytest.approx(4.598e-3)
    assert rj["training"]["n_rows"] == {"slap": 16, "normal": 8}
    # the report page opens with relative links to PNGs that exist
    html = (work / "report" / "index.html").read_text()
    srcs = re.findall(r'<img src="([^"]+)"', html)
    assert set(FIGS) <= set(srcs)
    for s in srcs:
        assert not s.startswith("/") and (work / "report" / s).is_file()
        assert (work / "report" / s).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the seed's own numbers beside ours, and each target judged plainly
    assert "0.004598" in html and "0.03937" in html and "0.04761" in html
    assert html.count("<b>MET</b>") + html.count("<b>MISSED</b>") == 4


def test_resume_does_no_new_simulation(job):
    cfg, work, _ = job
    idx = {n: (work / n / "index.jsonl").read_bytes() for n in ("train_cases", "rig_cases", "calibration_cases")}
    res2 = run_pipeline(cfg, work, workers=2, progress=False)
    assert res2["simulation"]["new_cases"] == 0
    for n, b in idx.items():
        assert (work / n / "index.jsonl").read_bytes() == b   # no case run again
    assert res2["targets"] == json.loads((work / "report" / "results.json").read_text())["targets"]


def test_diagnosis_never_reads_truth(job, tmp_path, capsys):
    cfg, work, res = job
    check_diagnosis_never_reads_truth(work, res, tmp_path, capsys, n_files=4)


def test_full_default_run(tmp_path, capsys):
    """``pistonslap run`` with no options but --work: the paper study and the default rig."""
    work = tmp_path / "out"
    assert main(["run", "--work", str(work), "--no-progress"]) == 0
    rj = json.loads((work / "report" / "results.json").read_text())
    assert rj["n_cases"]["training"] == 100 and rj["n_cases"]["rig"] == 61
    assert rj["training"]["n_rows"] == {"slap": 288, "normal": 112}
    html = (work / "report" / "index.html").read_text()
    for s in re.findall(r'<img src="([^"]+)"', html):
        assert (work / "report" / s).is_file()
    err = capsys.readouterr().err
    assert "target detection:" in err and "target localization:" in err
