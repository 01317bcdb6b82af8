"""Runner on the real engine model: kill and resume a real sweep process, failures
recorded, Dask LocalCluster == local pool bit for bit, the rig makes measurements.

Cases are tiny (1 recorded cycle, 1 warm-up, rigid bore) to keep this file fast.
"""
import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pistonslap.cases.runner import run_cases
from pistonslap.cases.store import CaseStore
from pistonslap.cases.study import expand_study, load_study
from pistonslap.recording import Recording, read_truth

TINY = """\
name: tiny
engine: toyota_3sfe
block: null
operating_points: {{speeds_rpm: [3000], loads_Nm: [80, 1500]}}
simulation: {{cycles: 1, warmup_cycles: 1, fs: 25600.0}}
seeds: [0]
fault_states:
{states}
"""
OK_STATES = ["  - {name: healthy, operating_points: [[3000, 80]]}",
             "  - {name: slap_c1_x3, clearance_factors: [3, 1, 1, 1], operating_points: [[3000, 80]]}",
             "  - {name: slap_c2_x6, clearance_factors: [1, 6, 1, 1], operating_points: [[3000, 80]]}",
             "  - {name: misfire_c3, misfire: [3], operating_points: [[3000, 80]]}"]
# a brake torque a 2 L engine cannot make: the case fails inside simulate, the study goes on
BAD_STATE = "  - {name: impossible_load, operating_points: [[3000, 1500]]}"


def _study(tmp_path, states, name="tiny.yaml"):
    p = tmp_path / name
    p.write_text(TINY.format(states="\n".join(states)))
    return p


def _done_lines(store):
    return [json.loads(l) for l in Path(store, "index.jsonl").read_bytes().splitlines()
            if l.strip().startswith(b"{") and l.endswith(b"}") and b'"done"' in l]


def _sha(p):
    return hashlib.sha256(Path(p).read_bytes()).hexdigest()


def _sweep(study, store, *extra):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", "pistonslap.cli", "sweep", str(study), "--store",
                             str(store), "--workers", "1", "--no-progress", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, env=env)


def _wait_done(store, n, proc, timeout=150):
    t0 = time.time()
    while time.time() - t0 < timeout:
        if (Path(store) / "index.jsonl").exists() and len(_done_lines(store)) >= n:
            return
        if proc.poll() is not None:
            raise AssertionError(f"sweep ended early: {proc.returncode}\n{proc.stderr.read()}")
        time.sleep(0.05)
    raise AssertionError("timed out waiting for cases")


def _reap(proc):
    try:
        os.killpg(proc.pid, signal.SIGKILL)   # the group this test started (orphaned workers, if any)
    except ProcessLookupError:
        pass
    proc.wait(timeout=30)


def test_kill_and_resume_real_sweep(tmp_path):
    study = _study(tmp_path, OK_STATES)
    store = tmp_path / "store"
    ids = [c.case_id for c in expand_study(load_study(study))]
    assert len(ids) == 4
    # 1) SIGTERM after the first finished case: clean stop, exit 130
    p = _sweep(study, store)
    _wait_done(store, 1, p)
    p.send_signal(signal.SIGTERM)
    assert p.wait(timeout=60) == 130, p.stderr.read()
    _reap(p)
    first = {e["case_id"]: _sha(store / e["file"]) for e in _done_lines(store)}
    assert 1 <= len(first) < 4
    # 2) SIGKILL (no chance to clean up) after one more case
    p = _sweep(study, store)
    _wait_done(store, len(first) + 1, p)
    os.kill(p.pid, signal.SIGKILL)
    _reap(p)
    # 3) re-run to completion
    p = _sweep(study, store)
    out, err = p.communicate(timeout=150)
    assert p.returncode == 0, err
    assert "already done" in err
    done = _done_lines(store)
    assert sorted(e["case_id"] for e in done) == sorted(ids)        # none repeated, none missing
    for cid, h in first.items():                                     # finished cases untouched
        assert _sha(store / "cases" / f"{cid}.h5") == h
    for cid in ids:
        rec = Recording.read(store / "cases" / f"{cid}.h5")
        assert rec.source == "simulation" and rec.speed_rpm == 3000
        assert read_truth(store / "cases" / f"{cid}.h5")["case"]["case_id"] == cid
    assert not list((store / "cases").glob("*.tmp"))
    # cases list / show through the CLI
    r = subprocess.run([sys.executable, "-m", "pistonslap.cli", "cases", "list", "--store", str(store),
                        "--where", "slap_cylinders=2", "--json"], capture_output=True, text=True)
    rows = [json.loads(l) for l in r.stdout.splitlines()]
    assert r.returncode == 0 and len(rows) == 1 and rows[0]["params"]["fault_state"] == "slap_c2_x6"
    r = subprocess.run([sys.executable, "-m", "pistonslap.cli", "cases", "show", ids[0][:8], "--store",
                        str(store)], capture_output=True, text=True)
    assert r.returncode == 0 and "tacho" in r.stdout and "pressure_1" in r.stdout


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("local")
    study = load_study(_study(tmp, OK_STATES[:2] + [BAD_STATE]))
    store = CaseStore(tmp / "store")
    s = run_cases(expand_study(study), store, workers=2, progress=False)
    return study, store, s


def test_failed_case_is_recorded_and_study_goes_on(local_run):
    study, store, s = local_run
    assert (s.done, s.failed) == (2, 1)
    (bad,) = store.query(status="failed")
    assert bad["params"]["load_Nm"] == 1500 and bad["reason"]
    # a re-run skips both the finished and the failed case
    s2 = run_cases(expand_study(study), store, progress=False)
    assert (s2.done, s2.failed, s2.skipped_done, s2.skipped_failed) == (0, 0, 2, 1)


def _same_recordings(cases, store_a, store_b):
    for c in cases:
        a = Recording.read(store_a.path_of(c.case_id))
        b = Recording.read(store_b.path_of(c.case_id))
        assert sorted(a.channels) == sorted(b.channels) and a.channels
        for n in a.channels:
            np.testing.assert_array_equal(a[n].data, b[n].data)
            assert a[n].fs == b[n].fs


def test_dask_cluster_matches_local_pool_bit_for_bit(local_run, tmp_path):
    from distributed import LocalCluster
    study, store, _ = local_run
    cases = [c for c in expand_study(study) if c.load_Nm == 80]
    # an "existing" cluster reached by its address (what --scheduler tcp://... does)
    with LocalCluster(n_workers=2, processes=True, host="127.0.0.1", threads_per_worker=1,
                      dashboard_address=None) as cluster:
        dstore = CaseStore(tmp_path / "dask")
        s = run_cases(cases, dstore, backend="dask", scheduler=cluster.scheduler_address, progress=False)
    assert (s.done, s.failed) == (2, 0)
    _same_recordings(cases, store, dstore)
    # the runner's own LocalCluster back end (--local-cluster)
    lstore = CaseStore(tmp_path / "lc")
    s = run_cases(cases[:1], lstore, backend="local-cluster", workers=1, progress=False)
    assert (s.done, s.failed) == (1, 0)
    _same_recordings(cases[:1], store, lstore)


def test_rig_case_is_a_blind_measurement(tmp_path):
    from dataclasses import replace
    from pistonslap.cases.rig import expand_rig, load_rig
    rig = load_rig("default")
    rig = replace(rig, simulation=replace(rig.simulation, cycles=1))
    case = [c for c in expand_rig(rig, block=False) if c.labels["fault_state"] == "slap_c1_x6"
            and c.speed_rpm == 3000][:1]
    store = CaseStore(tmp_path / "rig")
    s = run_cases(case, store, workers=1, progress=False)
    assert s.done == 1, s.failures
    path = store.path_of(case[0].case_id)
    rec = Recording.read(path)
    assert rec.source == "measurement" and "tacho" in rec.channels and "pressure_1" in rec.channels
    truth = read_truth(path)
    assert truth["measurement_chain"]["accel_gain_error"] == rig.chain.accel_gain_error
    index = (store.root / "index.jsonl").read_text()
    assert "clearance" not in index and "slap" not in index         # fault only in /truth


def _spawn_workers_of(pid):
    out = []
    for p in Path("/proc").iterdir():
        if not p.name.isdigit():
            continue
        try:
            stat = (p / "stat").read_text()
            cmd = (p / "cmdline").read_bytes()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        if ppid == pid and b"spawn_main" in cmd:
            out.append(int(p.name))
    return out


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc to find the worker process")
def test_a_worker_that_dies_is_replaced_and_its_case_rerun(tmp_path):
    import threading
    # 8 cycles: long enough that the kill lands mid-case even on an idle machine
    long_study = tmp_path / "long.yaml"
    long_study.write_text(TINY.replace("cycles: 1,", "cycles: 8,").format(states=OK_STATES[0]))
    study = load_study(long_study)
    killed = []
    earlier = set(_spawn_workers_of(os.getpid()))   # workers of earlier tests' pools, still exiting

    def killer():
        t0 = time.time()
        while time.time() - t0 < 60 and not killed:
            for w in set(_spawn_workers_of(os.getpid())) - earlier:
                time.sleep(1.0)               # let it start the case
                try:
                    os.kill(w, signal.SIGKILL)    # a real crash of the worker process
                except ProcessLookupError:
                    earlier.add(w)            # gone already: look for the next one
                    continue
                killed.append(w)
                break
            time.sleep(0.1)
    th = threading.Thread(target=killer)
    th.start()
    s = run_cases(expand_study(study), CaseStore(tmp_path / "st"), workers=1, progress=False)
    th.join()
    assert killed, "no worker process seen"
    assert (s.done, s.failed) == (1, 0), s.failures
    assert s.worker_crashes == 1              # it was the crash path that ran it again


def test_after_one_crash_the_rest_run_in_a_full_pool_again(monkeypatch):
    # the pool-level policy, with the pool replaced by a script of what each round does
    from pistonslap.cases import runner
    calls, results = [], []

    def fake_pool(cases, workers, on_result):
        calls.append(([c.case_id for c in cases], workers))
        if len(calls) == 1:           # the first pool breaks with 3 cases unfinished
            for c in cases[:2]:
                on_result(c.case_id, "done", "", 1.0)
            return cases[2:]
        if any(c.case_id == "bad" for c in cases) and len(cases) == 1:
            return list(cases)        # this one kills its worker even alone
        out = []
        for c in cases:
            if c.case_id == "bad":
                out.append(c)
            else:
                on_result(c.case_id, "done", "", 1.0)
        return out

    class C:
        def __init__(self, i):
            self.case_id = i
    monkeypatch.setattr(runner, "_run_pool", fake_pool)
    todo = [C(i) for i in ("a", "b", "c", "bad", "d")]
    n = runner._run_local(todo, 2, lambda *r: results.append(r))
    # round 2 reruns the unfinished cases with both workers (not one by one); it finishes
    # all but "bad", round 3 finishes nothing, so "bad" runs alone and is charged
    assert calls[1] == (["c", "bad", "d"], 2)
    assert calls[2] == (["bad"], 1) and calls[3] == (["bad"], 1)
    assert sorted(r[0] for r in results if r[1] == "done") == ["a", "b", "c", "d"]
    assert [r[0] for r in results if r[1] == "failed"] == ["bad"]
    assert n == 4


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc to see the worker processes")
def test_workers_are_replaced_after_their_share_of_cases(tmp_path, monkeypatch):
    # simulations leave memory a worker cannot free: each worker runs WORKER_MAX_CASES cases,
    # then a fresh process takes over (and the sweep still finishes every case)
    import threading
    from pistonslap.cases import runner
    monkeypatch.setattr(runner, "WORKER_MAX_CASES", 1)
    study = load_study(_study(tmp_path, OK_STATES[:3]))
    earlier = set(_spawn_workers_of(os.getpid()))
    seen, stop = set(), threading.Event()

    def watch():
        while not stop.is_set():
            seen.update(set(_spawn_workers_of(os.getpid())) - earlier)
            time.sleep(0.02)
    th = threading.Thread(target=watch)
    th.start()
    try:
        s = run_cases(expand_study(study), CaseStore(tmp_path / "st"), workers=1, progress=False)
    finally:
        stop.set()
        th.join()
    assert (s.done, s.failed, s.worker_crashes) == (3, 0, 0), s.failures
    assert len(seen) >= 3          # one worker process per case with one case each


def test_a_sweep_longer_than_the_workers_share_finishes(tmp_path, monkeypatch):
    # more cases than workers x WORKER_MAX_CASES, with a limit above 1: the condition under
    # which ProcessPoolExecutor(max_tasks_per_child=...) stopped replacing its workers on
    # Python 3.11 (CPython gh-115634) and a 100-case sweep hung after 40 cases
    import threading
    from pistonslap.cases import runner
    monkeypatch.setattr(runner, "WORKER_MAX_CASES", 2)
    five = OK_STATES + ["  - {name: slap_c4_x3, clearance_factors: [1, 1, 1, 3], "
                        "operating_points: [[3000, 80]]}"]
    study = load_study(_study(tmp_path, five))
    out = {}

    def go():
        out["s"] = run_cases(expand_study(study), CaseStore(tmp_path / "st"), workers=1, progress=False)
    th = threading.Thread(target=go, daemon=True)
    th.start()
    th.join(timeout=180)
    assert not th.is_alive(), "the sweep hung with cases still queued"
    s = out["s"]
    assert (s.done, s.failed, s.worker_crashes) == (5, 0, 0), s.failures
