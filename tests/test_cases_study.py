"""Studies: expansion counts of the seed's design, stable ids, validation errors."""
import json
import subprocess
import sys
import textwrap

import pytest

from pistonslap.cases.study import (case_id, count_cases, expand_study, load_study,
                                    study_from_mapping)
from pistonslap.config import ConfigError


def test_paper_study_gives_the_seed_counts():
    study = load_study("paper")
    cases = expand_study(study)
    n = count_cases(cases)
    assert (n["total"], n["slap"], n["normal"]) == (100, 72, 28)
    # four varied copies each: the seed's 288 slap + 112 normal training cases
    assert (n["slap"] * study.n_variations, n["normal"] * study.n_variations) == (288, 112)
    # 72 slap = 9 operating points x 2 severities x 4 cylinders, all distinct
    slap = [c for c in cases if c.labels["condition"] == "slap"]
    keys = {(c.speed_rpm, c.load_Nm, tuple(c.content["engine"]["clearance"]["factors"])) for c in slap}
    assert len(keys) == 72
    assert {max(k[2]) for k in keys} == {3.0, 6.0}
    assert {c.labels["slap_cylinders"][0] for c in slap} == {1, 2, 3, 4}
    assert {(c.speed_rpm, c.load_Nm) for c in cases} == {(s, q) for s in (1500.0, 2000.0, 3000.0)
                                                         for q in (50.0, 80.0, 110.0)}
    assert len({c.case_id for c in cases}) == 100


def test_ids_are_stable_across_processes_and_content_derived():
    ids = [c.case_id for c in expand_study(load_study("paper"))]
    code = ("from pistonslap.cases.study import expand_study, load_study;"
            "print(','.join(c.case_id for c in expand_study(load_study('paper'))))")
    other = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                           env={"PYTHONHASHSEED": "123", "PATH": "/usr/bin:/bin"})
    assert other.stdout.strip().split(",") == ids
    # labels do not enter the id; content does
    c = expand_study(load_study("paper"))[0]
    assert case_id(c.content) == c.case_id
    changed = json.loads(json.dumps(c.content))
    changed["seed"] = 1
    assert case_id(changed) != c.case_id
    # 1 and 1.0 hash alike
    changed["seed"] = 0
    changed["speed_rpm"] = int(changed["speed_rpm"])
    assert case_id(changed) == c.case_id


def _tiny(**kw):
    m = {"name": "tiny", "operating_points": {"speeds_rpm": [2000], "loads_Nm": [80]},
         "simulation": {"cycles": 1, "warmup_cycles": 1},
         "fault_states": [{"name": "healthy"}, {"name": "slap", "clearance_factors": [3, 1, 1, 1]}]}
    m.update(kw)
    return study_from_mapping(m)


def test_same_case_in_two_studies_has_one_id_and_duplicates_collapse():
    a = expand_study(_tiny())
    b = expand_study(_tiny(name="other", fault_states=[{"name": "h2"}, {"name": "h3"}]))
    assert a[0].case_id == b[0].case_id        # same content, other labels
    assert len(b) == 1                           # h2 and h3 are the same case


def test_physics_overrides_and_seeds_expand():
    s = _tiny(seeds=[0, 1, 2], physics={"contact.restitution": 0.4})
    cases = expand_study(s)
    assert len(cases) == 6
    assert all(c.content["engine"]["contact"]["restitution"] == 0.4 for c in cases)


@pytest.mark.parametrize("text, field", [
    ("name: x\noperating_points: {speeds_rpm: [2000], loads_Nm: [80]}\n"
     "fault_states: [{name: a, clearance_factors: [-3, 1, 1, 1]}]\n", "clearance_factors[0]"),
    ("name: x\noperating_points: {speeds_rpm: [2000], loads_Nm: [80]}\n"
     "fault_states: [{name: a}]\nbogus: 1\n", "study.bogus"),
    ("name: x\noperating_points: {speeds_rpm: [2000], loads_Nm: [80]}\n"
     "fault_states: [{name: a, operating_points: [[1500, 80]]}]\n", "operating_points[0]"),
    ("name: x\noperating_points: {speeds_rpm: [2000], loads_Nm: [80]\n", "file"),
    ("name: x\noperating_points: {speeds_rpm: [2000], loads_Nm: [80]}\n"
     "fault_states: [{name: a, clearance_factors: [3, 1]}]\n", "clearance.factors"),
    ("name: x\noperating_points: {speeds_rpm: [2000], loads_Nm: [80]}\n"
     "physics: {contact.stifness: 1}\nfault_states: [{name: a}]\n", "stifness"),
])
def test_malformed_studies_name_the_field(tmp_path, text, field):
    p = tmp_path / "s.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError) as e:
        expand_study(load_study(p))
    assert field in str(e.value)


def test_cli_expand_and_bad_study_exit_2(tmp_path):
    r = subprocess.run([sys.executable, "-m", "pistonslap.cli", "cases", "expand", "paper"],
                       capture_output=True, text=True)
    assert r.returncode == 0 and "288 slap + 112 normal" in r.stdout
    bad = tmp_path / "bad.yaml"
    bad.write_text(textwrap.dedent("""\
        name: bad
        operating_points: {speeds_rpm: [2000], loads_Nm: [80]}
        fault_states: [{name: a, clearance_factors: [-1, 1, 1, 1]}]
        """))
    r = subprocess.run([sys.executable, "-m", "pistonslap.cli", "sweep", str(bad),
                        "--store", str(tmp_path / "st")], capture_output=True, text=True)
    assert r.returncode == 2
    assert "clearance_factors[0]" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "st").exists()
