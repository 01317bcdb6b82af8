"""Run the cases of a study into a :class:`~pistonslap.cases.store.CaseStore`.

Three back ends, one contract (same cases in, same recordings out):

- ``"local"`` (default): a process pool on this machine, one worker per core;
- ``"dask"`` with ``scheduler="tcp://host:port"``: an existing Dask cluster
  (workers need pistonslap installed; they return recordings to this
  process, so they need no shared file system);
- ``"local-cluster"``: a Dask ``LocalCluster`` started for the run.

Workers only compute; this process writes every recording and index line,
so there is a single writer and the store's atomicity argument holds
(see :mod:`pistonslap.cases.store`). A case that raises (solver divergence,
bad parameter) is recorded as failed with its reason and the run goes on;
cases already done are skipped.
"""
from __future__ import annotations

import os
import signal
import sys
import time
import traceback
from dataclasses import dataclass, field
from typing import Callable, Iterable

from ..config import ConfigError, check_choice
from .progress import Progress
from .store import CaseStore
from .study import Case, canonical_json

BACKENDS = ("local", "dask", "local-cluster")
#: cases per local worker in one pool (a pool of N workers gets N x this many, then fresh
#: processes take over; see :func:`_run_pool`): a bound on whatever a
#: long-lived worker accumulates (its per-process block cache; before
#: ``CrankTrainModel.close`` every simulation stayed in memory, +0.18 GB per case, and two
#: workers of a 100-case sweep reached 12 GB each). A new worker costs a few seconds.
WORKER_MAX_CASES = 20

# per-process cache of built blocks (a flexible block costs seconds to build)
_BLOCKS: dict[str, object] = {}


# ------------------------------------------------------------ case function ---

def build_block(block: dict | None, engine):
    """The block object handed to ``simulate(block=...)`` for a case's block content.

    ``None`` -> a rigid bore (simulate's default; it has no accelerometer).
    Built blocks are kept per process (and the reduced matrices on disk by
    :mod:`pistonslap.fe_block.cache`), so a worker builds each block once.
    """
    if block is None:
        return None
    from ..config import from_mapping
    from ..engine_model.kinematics import skirt_heights_at_tdc
    from ..fe_block.block import FlexibleBlock
    from ..fe_block.config import BlockConfig
    layout = [engine.bore, engine.cylinder_spacing, engine.n_cylinders, list(skirt_heights_at_tdc(engine))]
    key = canonical_json({"config": block["config"], "layout": layout})
    if key not in _BLOCKS:
        cfg = from_mapping(BlockConfig, block["config"], "block")
        _BLOCKS[key] = FlexibleBlock(cfg, engine, patch_heights_m=skirt_heights_at_tdc(engine))
    return _BLOCKS[key]


def run_case(content: dict):
    """Simulate one case (its ``content`` from :func:`expand_study`) -> Recording.

    Pure function of ``content``: the same content gives the same recording
    bit for bit, in any process.
    """
    from ..engine_model import Engine
    from ..engine_model.simulate import simulate
    engine = Engine.from_dict(content["engine"])
    sim = content["simulation"]
    block = build_block(content.get("block"), engine)
    kw = {}
    if sim.get("step_s") is not None:
        kw["step_s"] = sim["step_s"]
    rec = simulate(engine, content["speed_rpm"], content["load_Nm"], cycles=sim["cycles"],
                   warmup_cycles=sim["warmup_cycles"], fs=sim["fs"],
                   misfire=tuple(content["misfire"]), seed=content["seed"], block=block,
                   outputs=sim.get("outputs", "standard"), **kw)
    if sim.get("channels"):
        missing = [c for c in sim["channels"] if c not in rec.channels]
        if missing:
            raise ConfigError("simulation.channels", missing,
                              "channels the simulation makes: " + ", ".join(sorted(rec.channels)))
        rec.channels = {n: rec.channels[n] for n in sim["channels"]}
    if content.get("chain"):
        from .rig import apply_measurement_chain
        rec = apply_measurement_chain(rec, content["chain"], seed=content["seed"])
    return rec


def _run_case_safe(cid: str, content: dict, labels: dict):
    """Worker entry point: never raises for a case's own failure.

    Returns ``(case_id, "done", recording, elapsed_s)`` or
    ``(case_id, "failed", reason, elapsed_s)``.
    """
    t0 = time.perf_counter()
    try:
        rec = run_case(content)
        truth = dict(rec.truth or {})
        truth["case"] = {"case_id": cid, "labels": labels, "content_json": canonical_json(content)}
        rec.truth = truth
        return cid, "done", rec, time.perf_counter() - t0
    except Exception as e:  # the case failed, not the runner: record why and go on
        tb = traceback.extract_tb(e.__traceback__)
        where = f" at {os.path.basename(tb[-1].filename)}:{tb[-1].lineno}" if tb else ""
        return cid, "failed", f"{type(e).__name__}: {e}{where}", time.perf_counter() - t0


def _worker_init():
    # die with the parent (a killed sweep must not leave simulations running)
    if sys.platform.startswith("linux"):
        try:
            import ctypes
            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except OSError:
            pass
    # the parent handles Ctrl-C / SIGTERM and shuts the pool down
    signal.signal(signal.SIGINT, signal.SIG_IGN)


# ------------------------------------------------------------------ runner ---

@dataclass
class RunSummary:
    """What a run did (counts of cases) and how long it took (s)."""
    total: int = 0
    skipped_done: int = 0
    skipped_failed: int = 0
    recovered: int = 0
    done: int = 0
    failed: int = 0
    elapsed_s: float = 0.0
    failures: dict[str, str] = field(default_factory=dict)
    #: times a worker process died under a case (its pool's unfinished cases ran again;
    #: local back end)
    worker_crashes: int = 0

    @property
    def cases_per_hour(self) -> float:
        return 3600.0 * (self.done + self.failed) / self.elapsed_s if self.elapsed_s > 0 else 0.0


def run_cases(cases: list[Case], store: CaseStore, *, backend: str = "local",
              workers: int | None = None, scheduler: str | None = None,
              retry_failed: bool = False, progress: bool | Progress = True,
              label: str = "sweep") -> RunSummary:
    """Run every case not already done in ``store``.

    Parameters
    ----------
    backend : {"local", "dask", "local-cluster"}
    workers : int, optional
        Processes for ``local`` / ``local-cluster`` (default: all cores).
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://host:port``) for ``dask``.
    retry_failed : bool
        Run again cases whose last outcome was a failure (default: skip them).
    progress : bool or Progress
        Show a progress bar with rate and ETA on stderr.
    """
    check_choice("backend", backend, BACKENDS)
    if backend == "dask" and not scheduler:
        raise ConfigError("scheduler", scheduler, "a Dask scheduler address such as tcp://host:8786")
    workers = workers or os.cpu_count() or 1
    if workers < 1:
        raise ConfigError("workers", workers, ">= 1")
    t0 = time.perf_counter()
    summary = RunSummary(total=len(cases))
    summary.recovered = store.reconcile(cases)
    entries = store.entries()
    todo = []
    for c in cases:
        ev = entries.get(c.case_id)
        if store.is_done(c.case_id, entries):
            summary.skipped_done += 1
        elif ev and ev["status"] == "failed" and not retry_failed:
            summary.skipped_failed += 1
        else:
            todo.append(c)
    bar = progress if isinstance(progress, Progress) else Progress(
        len(todo), label=label, enabled=bool(progress),
        note=f"{summary.skipped_done} done before" if summary.skipped_done else "")
    by_id = {c.case_id: c for c in todo}

    def on_result(cid, status, payload, elapsed):
        case = by_id[cid]
        if status == "done":
            store.record_done(case, payload, elapsed)
            summary.done += 1
        else:
            store.record_failed(case, payload, elapsed)
            summary.failed += 1
            summary.failures[cid] = payload
        bar.update(ok=status == "done")

    if todo:
        if backend == "local":
            summary.worker_crashes = _run_local(todo, workers, on_result)
        else:
            _run_dask(todo, workers, scheduler if backend == "dask" else None, on_result)
    bar.close()
    summary.elapsed_s = time.perf_counter() - t0
    return summary


def _run_local(todo: list[Case], workers: int, on_result: Callable) -> int:
    """Process pool; returns how many times a worker process died under a case.

    A dying worker (a crash, not an exception) breaks the whole pool. The
    unfinished cases then run again in a fresh pool of the same size, as long
    as each round finishes some case: a crash from outside the case (memory
    pressure, a killed process) costs one round, not the parallelism for the
    rest of the sweep (one crash in a 100-case sweep had left 22 cases to run
    one by one). A round that finishes nothing, or a one-worker pool that
    breaks, hands the rest to one-worker pools one case each, so a case that
    crashes its worker every time is charged with it (failed) and no other.
    """
    pending, crashes = list(todo), 0
    w = max(1, min(workers, len(pending)))
    while pending:
        crashed = _run_pool(pending, min(w, len(pending)), on_result)
        if not crashed:
            return crashes
        crashes += 1
        isolate = w == 1 or len(crashed) == len(pending)
        pending = crashed
        if isolate:
            break
    for c in pending:
        if _run_pool([c], 1, on_result):
            crashes += 1
            on_result(c.case_id, "failed", "the worker process died while running this case "
                      "(a crash in the solver?)", 0.0)
    return crashes


def _run_pool(cases: list[Case], workers: int, on_result: Callable) -> list[Case]:
    """Run ``cases`` in pools of fresh workers; returns the cases a dying worker left unfinished.

    Each pool gets at most ``workers * WORKER_MAX_CASES`` cases and is shut down before the
    next starts, so no worker runs much more than its share (simulations leave memory a
    process cannot free). Not ``ProcessPoolExecutor(max_tasks_per_child=...)``: on Python
    3.11-3.13 it stops replacing workers once they reach the limit with cases still queued
    (CPython gh-115634), and a 100-case sweep hung after 40 with no worker left.
    """
    crashed = []
    per_pool = max(1, workers * WORKER_MAX_CASES)
    for k in range(0, len(cases), per_pool):
        crashed += _run_one_pool(cases[k:k + per_pool], workers, on_result)
    return crashed


def _run_one_pool(cases: list[Case], workers: int, on_result: Callable) -> list[Case]:
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool
    # spawn: workers start clean (no forked solver state), as Dask's workers do
    pool = ProcessPoolExecutor(max_workers=min(workers, len(cases)), mp_context=mp.get_context("spawn"),
                               initializer=_worker_init)
    futs = {pool.submit(_run_case_safe, c.case_id, c.content, c.labels): c for c in cases}
    crashed = []
    try:
        for f in as_completed(futs):
            try:
                res = f.result()
            except BrokenProcessPool:
                crashed.append(futs[f])
                continue
            on_result(*res)
    except BaseException:
        _kill_pool(pool)
        raise
    pool.shutdown(wait=True)
    return crashed


def _kill_pool(pool) -> None:
    """Stop a process pool now (interrupt): cancel queued cases, kill the workers."""
    procs = list(getattr(pool, "_processes", {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        try:
            p.kill()
        except Exception:
            pass
    for p in procs:
        try:
            p.join(timeout=5)
        except Exception:
            pass


def _run_dask(todo: list[Case], workers: int, scheduler: str | None, on_result: Callable) -> None:
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError as e:  # pragma: no cover - dask[distributed] is a dependency
        raise ConfigError("backend", "dask", f"an installed dask.distributed ({e})") from None
    cluster = None
    try:
        if scheduler is None:
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   host="127.0.0.1", dashboard_address=None)
            client = Client(cluster)
        else:
            try:
                client = Client(scheduler, timeout="10s")
            except (OSError, TimeoutError) as e:
                raise ConfigError("scheduler", scheduler, f"a reachable Dask scheduler ({e})") from None
        with client:
            futs = {}
            for c in todo:
                f = client.submit(_run_case_safe, c.case_id, c.content, c.labels,
                                  key=f"pistonslap-case-{c.case_id}", pure=False)
                futs[f] = c
            try:
                for f in as_completed(list(futs)):
                    c = futs[f]
                    try:
                        res = f.result()
                    except Exception as e:  # worker died repeatedly (KilledWorker) etc.
                        on_result(c.case_id, "failed", f"{type(e).__name__}: {e}", 0.0)
                        continue
                    on_result(*res)
            except BaseException:
                client.cancel(list(futs))
                raise
    finally:
        if cluster is not None:
            cluster.close()


def run_study(study, store: CaseStore, **kw) -> RunSummary:
    """Expand ``study`` (:class:`~pistonslap.cases.study.Study`) and run it (see :func:`run_cases`)."""
    from .study import expand_study
    return run_cases(expand_study(study), store, label=study.name, **kw)
