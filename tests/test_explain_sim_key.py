"""The explain simulator: cache keys (a block YAML by its content, not its path), batch order."""
import shutil

from pistonslap.engine_model import default_engine
from pistonslap.explain.simulator import SimJob, SimSettings, job_key
from pistonslap.fe_block.config import DATA_DIR


def _key(block):
    return job_key(SimJob(default_engine(), 2000.0, 80.0, 1), SimSettings(block=block))


def test_block_yaml_is_keyed_by_content(tmp_path):
    a, b = tmp_path / "a" / "blk.yaml", tmp_path / "b" / "blk.yaml"
    for p in (a, b):
        p.parent.mkdir()
        shutil.copy(DATA_DIR / "3sfe_sweep.yaml", p)
    assert _key(str(a)) == _key(str(b))            # same block by another path: shared
    assert _key(str(a)) == _key("3sfe_sweep")      # and by its bundled name
    b.write_text(b.read_text() + "\n# edited in place\n")
    assert _key(str(b)) != _key(str(a))            # edited: a new block, not a stale hit
    assert _key(None) != _key(str(a)) and _key("default") == _key("default")


def test_a_batch_is_submitted_longest_run_first():
    from pistonslap.explain.simulator import longest_first
    eng = default_engine()
    jobs = [SimJob(eng, v, 80.0, 1) for v in (3000.0, 1500.0, 2000.0, 3000.0)] + [SimJob(eng, 2000.0, 80.0, 3)]
    # 2000 rpm for 3 cycles (+ warm-up and the extra one) is the longest run, 3000 rpm the shortest
    assert longest_first(jobs, SimSettings()) == [4, 1, 2, 0, 3]


def test_default_workers_is_one_more_than_the_cores(monkeypatch):
    import os
    from pistonslap.explain import simulator as S
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    assert S.default_workers() == 3
    sim = S.Simulator(S.SimSettings())
    assert sim.workers == 3
    assert S.Simulator(S.SimSettings(), workers=1).workers == 1
    from pistonslap.explain.pipeline import ExplainSettings
    assert ExplainSettings().workers is None


def test_progress_estimates_a_batch_from_the_ones_before():
    import time
    import numpy as np
    from pistonslap.explain.simulator import Simulator

    def fake(engine_map, speed, load, cycles, seed, st):
        time.sleep(0.002 * cycles * 2000.0 / speed)      # cost ~ simulated time
        x = np.zeros(64)
        return {"_elapsed_s": 0.0, "_speed_rpm": speed, "_load_Nm": load, "_engine": "e",
                "_phase_deg": 0.0, "accel": (x, 25600.0, "m/s^2", "acceleration")}
    said = []
    sim = Simulator(SimSettings(), workers=1, progress=said.append, runner=fake)
    eng = default_engine()
    sim.run([SimJob(eng, 2000.0, 80.0, c) for c in (1, 2)])
    sim.run([SimJob(eng, 2000.0, 80.0, c) for c in (3, 4, 5)], label="next")
    first, second = [m for m in said if "simulating" in m]
    assert "~" not in first                 # nothing measured yet
    assert "for next (~" in second and second.endswith(" s) ...")
