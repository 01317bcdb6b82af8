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


def _fake_run(engine_map, speed, load, cycles, seed, st):
    """A stand-in for one simulation (no Exudyn: this checks the batch's bookkeeping only)."""
    import numpy as np
    return {"_elapsed_s": 0.0, "_speed_rpm": speed, "_load_Nm": load, "_engine": "x",
            "_phase_deg": 0.0, "accel": (np.full(8, speed), 25600.0, "m/s^2", "acceleration")}


def test_a_batch_runs_longest_first_and_returns_in_job_order(monkeypatch):
    from pistonslap.explain import simulator as S
    eng = default_engine()
    jobs = [SimJob(eng, v, 80.0, 1) for v in (3000.0, 1500.0, 2000.0, 3000.0)] + [SimJob(eng, 2000.0, 80.0, 3)]
    st = SimSettings()
    costs = [S._expected_cost(j, st) for j in jobs]
    assert costs[1] > costs[2] > costs[0] and costs[4] > costs[1]   # cycles and speed
    submitted = []

    class _Pool:      # records the submission order, runs in process
        def __init__(self, max_workers):
            pass

        def submit(self, fn, *a):
            submitted.append(a[1])
            from concurrent.futures import Future
            f = Future()
            f.set_result(fn(*a))
            return f

        def shutdown(self, **kw):
            pass
    monkeypatch.setattr(S, "ProcessPoolExecutor", _Pool)
    sim = S.Simulator(st, workers=2, runner=_fake_run)
    out = sim.run(jobs)
    assert [r.speed_rpm for r in out] == [3000.0, 1500.0, 2000.0, 3000.0, 2000.0]
    assert submitted[:2] == [2000.0, 1500.0] and submitted[-1] == 3000.0
