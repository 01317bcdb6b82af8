"""Simulations for explain: content-hash cache and a small process pool.

Every simulation is keyed by the SHA-256 of everything that determines it
(engine mapping, operating point, cycles, sampling, block, seed); results
are kept in memory and, when ``cache_dir`` is given, as ``.npz`` files, so
re-running ``explain`` (or a benchmark trial) costs nothing for what it has
seen. Only the channels explain uses are kept (``accel``, ``tacho``,
``pressure_1``).
"""
from __future__ import annotations

import functools
import hashlib
import json
import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

__all__ = ["SimSettings", "Simulator", "SimJob", "default_workers"]

KEEP_CHANNELS = ("accel", "tacho", "pressure_1", "crank_angle")
_CACHE_VERSION = 3
#: model runs: the cycles used start half a cycle into the run (see :func:`_run_job`)
CYCLE_PHASE_DEG = 360.0
#: explain's default solver step: 4 steps per output sample (9.77 us at 25.6 kHz), half
#: simulate's default. Measured (session 8, 3sfe_sweep block, 2000 rpm / 80 N m, 3 cycles):
#: 12.3 CPU s per run against 16.1 at 8 steps (2 steps: 11.1, 1 step: 10.4); on the rig's
#: nine calibration points explain names the same pin offset at 4 steps as at 8 (0.833 mm;
#: the rig's is 0.8 mm). The per-cell z of the model as given moves by a mean square of
#: 0.6-1.1 between 4 and 8 steps - slap is chaotic in its inputs - and its chi2 against the
#: rig recordings is lower at 4 (2841 / 1642 / 2815 against 3281 / 1772 / 3594 for the
#: model as given, a pin offset, a clearance change at two points)
STEPS_PER_SAMPLE = 4


@dataclass(frozen=True)
class SimSettings:
    """Simulation settings used for every model evaluation.

    ``block`` is a block YAML path or bundled name (the flexible block is
    needed for an ``accel`` channel); ``None`` uses the simulate default.
    ``step_s`` is the solver step, s; ``None``: :data:`STEPS_PER_SAMPLE` steps
    per output sample (:attr:`solver_step_s`).
    """
    cycles: int = 1
    warmup_cycles: int = 1
    fs: float = 25600.0
    block: str | None = None
    step_s: float | None = None
    seed: int = 0

    @property
    def solver_step_s(self) -> float:
        return float(self.step_s) if self.step_s is not None else 1.0 / (STEPS_PER_SAMPLE * self.fs)


@dataclass(frozen=True)
class SimJob:
    engine: object          # pistonslap.engine_model.Engine
    speed_rpm: float
    load_Nm: float
    cycles: int
    seed: int = 0


def _engine_mapping(engine) -> dict:
    from ..config import to_mapping
    return to_mapping(engine)


def job_key(job: SimJob, st: SimSettings) -> str:
    payload = {"v": _CACHE_VERSION, "engine": _engine_mapping(job.engine),
               "speed_rpm": float(job.speed_rpm), "load_Nm": float(job.load_Nm),
               "cycles": int(job.cycles), "warmup": int(st.warmup_cycles), "fs": float(st.fs),
               "block": block_identity(st.block), "step_s": st.solver_step_s, "seed": int(job.seed)}
    text = json.dumps(payload, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:24]


_BLOCKS: dict = {}


@functools.lru_cache(maxsize=64)
def _file_digest(path: str, mtime_ns: int, size: int) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


def block_identity(spec) -> str | None:
    """A stable identity for the cache key (a block YAML's content, or a built block's
    cache file).

    A YAML path or bundled name is keyed by its file's *content*: the same block reached
    by another path shares the cache, and a YAML edited in place is a new block (keying
    by the path alone returned the old block's simulations for it).
    """
    if spec is None:
        return None
    if isinstance(spec, str):
        from ..fe_block.config import block_yaml_path
        p = block_yaml_path(spec)
        if not p.is_file():
            return spec   # "default" and the like: not a file (the simulate default block)
        s = p.stat()
        return f"block-yaml#{_file_digest(str(p.resolve()), s.st_mtime_ns, s.st_size)}"
    damping = getattr(getattr(spec, "config", None), "damping", None)   # not in the FE cache key
    for attr in ("cache_path", "name"):
        v = getattr(spec, attr, None)
        if v is not None:
            return f"{type(spec).__name__}:{Path(str(v)).name}:{damping}"
    return type(spec).__name__


def _block(spec, engine):
    """The flexible block for ``spec`` and ``engine``'s layout (built once per process).

    ``spec`` may be a block YAML path / bundled name or an object that is
    already a block (has ``add_to_mbs``).
    """
    if spec is None:
        return None
    if hasattr(spec, "add_to_mbs"):
        return spec
    from ..engine_model.kinematics import skirt_heights_at_tdc
    # the block's patches sit where the skirt runs; a pin offset of a millimetre
    # moves them by microns, which must not trigger a new FE reduction
    heights = tuple(round(float(h), 4) for h in
                    skirt_heights_at_tdc(engine.with_overrides({"piston.pin_offset": 0.0})))
    key = (str(spec), engine.bore, engine.cylinder_spacing, engine.n_cylinders, heights)
    if key not in _BLOCKS:
        from ..fe_block.block import FlexibleBlock
        from ..fe_block.config import DATA_DIR, BlockConfig
        if str(spec) == "default" and not (DATA_DIR / "default.yaml").exists():
            # the block of BlockConfig's defaults (the seed-like parametric block)
            _BLOCKS[key] = FlexibleBlock(BlockConfig(), engine, patch_heights_m=heights)
        else:
            _BLOCKS[key] = FlexibleBlock.from_yaml(spec, engine, patch_heights_m=heights)
    return _BLOCKS[key]


def _run_job(engine_map: dict, speed: float, load: float, cycles: int, seed: int,
             st: SimSettings) -> dict:
    """Worker: simulate and return the kept channels as plain arrays."""
    from ..engine_model import Engine
    from ..engine_model.simulate import simulate
    eng = Engine.from_dict(engine_map)
    # The slap model is not periodic cycle by cycle, so gluing a run's end to its start
    # (against filter edge effects) makes an artefact at the glue, firing TDC of cylinder
    # 1, where the loudest slap is (measured: z 5.5 in 400-800 Hz at 710-730 deg on a null
    # trial). Instead one more cycle is run and the cycles used start 360 deg after the
    # warm-up: half a cycle of real run before and after them. (Starting them 360 deg
    # into the warm-up instead, at no extra cost, left too little settling: the first
    # half cycle is a start-up transient.)
    roll = True
    kw = dict(cycles=int(cycles) + 1, warmup_cycles=int(st.warmup_cycles), fs=float(st.fs),
              seed=int(seed), outputs="minimal")
    blk = _block(st.block, eng)
    if blk is not None:
        kw["block"] = blk
    kw["step_s"] = st.solver_step_s
    t0 = time.perf_counter()
    rec = simulate(eng, float(speed), float(load), **kw)
    out = {"_elapsed_s": time.perf_counter() - t0, "_speed_rpm": rec.speed_rpm,
           "_load_Nm": rec.load_Nm, "_engine": rec.engine,
           "_phase_deg": CYCLE_PHASE_DEG if roll else 0.0}
    if "accel" not in rec.channels:
        from ..config import PistonslapError
        raise PistonslapError("the simulation has no 'accel' channel: explain needs a flexible "
                              "block (give a block YAML or name)")
    for n in KEEP_CHANNELS:
        if n in rec.channels:
            ch = rec.channels[n]
            out[n] = (np.asarray(ch.data, dtype=np.float64), float(ch.fs), ch.unit, ch.quantity)
    return out


def _to_recording(d: dict):
    from ..recording import Channel, Recording
    chans = {n: Channel(v[0], v[1], v[2], v[3]) for n, v in d.items() if not n.startswith("_")}
    return Recording(float(d["_speed_rpm"]), float(d["_load_Nm"]), str(d["_engine"]), "simulation",
                     chans, description="explain model evaluation",
                     truth={"cycle_phase_deg": float(d.get("_phase_deg", 0.0))})


def default_workers() -> int:
    """Simulation processes explain uses by default: one more than the cores it may run on.

    explain simulates in batches whose jobs rarely divide evenly among the workers (a
    fit's evaluation is one run per fit point: 1500 / 1500 / 3000 rpm on two workers
    is 1.5 rounds where the work is 1.25), so with one process per core a core idles
    at the end of most batches (12 % of the workers' time on the nine-point speed
    case). A third process on two cores fills those gaps; the operating system shares
    the cores while all three run. Measured on that case (same 129 simulations, same
    answer): 1008 s with 2 workers, 853 s with 3. The results do not depend on the
    number of workers.
    """
    try:
        n = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        n = os.cpu_count() or 1
    return max(1, n) + 1


def _expected_cost(job: SimJob, st: SimSettings) -> float:
    """Simulated time of a job (s): what its run costs, up to a constant."""
    return (int(job.cycles) + int(st.warmup_cycles) + 1) * 120.0 / float(job.speed_rpm)


def longest_first(jobs: list[SimJob], st: SimSettings) -> list[int]:
    """Indices of ``jobs`` by decreasing expected cost (stable for ties): the order a
    batch is submitted to the workers in, so that the last one to start is a short one."""
    return sorted(range(len(jobs)), key=lambda i: -_expected_cost(jobs[i], st))


class Simulator:
    """Run batches of simulations with caching and ``workers`` processes.

    Attributes
    ----------
    n_run : int
        Simulations actually run (cache misses).
    seconds : float
        Wall time spent waiting for simulations.
    """

    def __init__(self, settings: SimSettings | None = None, *, workers: int | None = None,
                 cache_dir: str | os.PathLike | None = None,
                 progress: Callable[[str], None] | None = None, runner=None):
        self.settings = settings or SimSettings()
        self.workers = default_workers() if workers is None else max(1, int(workers))
        self.cache_dir = Path(cache_dir) if cache_dir else None
        if self.cache_dir:
            self.cache_dir.mkdir(parents=True, exist_ok=True)
        self.progress = progress or (lambda msg: None)
        self._mem: dict[str, dict] = {}
        self._pool = None
        self._runner = runner or _run_job
        self.n_run = 0
        self.n_hit = 0
        self.seconds = 0.0
        self.sim_seconds = 0.0
        #: wall seconds per unit of expected cost (:func:`_expected_cost`) per process busy,
        #: averaged over the batches so far: the progress line's estimate of the next batch
        self._rate: float | None = None

    def close(self):
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _load(self, key: str):
        if key in self._mem:
            return self._mem[key]
        if self.cache_dir:
            p = self.cache_dir / f"{key}.npz"
            if p.exists():
                try:
                    z = np.load(p, allow_pickle=False)
                    meta = json.loads(str(z["_meta"]))
                    d = {"_speed_rpm": meta["speed_rpm"], "_load_Nm": meta["load_Nm"],
                         "_engine": meta["engine"], "_elapsed_s": 0.0,
                         "_phase_deg": float(meta.get("phase_deg", 0.0))}
                    for n, info in meta["channels"].items():
                        d[n] = (z[n], info["fs"], info["unit"], info["quantity"])
                    self._mem[key] = d
                    return d
                except Exception:  # a damaged cache file is simply recomputed
                    pass
        return None

    def _store(self, key: str, d: dict):
        self._mem[key] = d
        if not self.cache_dir:
            return
        meta = {"speed_rpm": d["_speed_rpm"], "load_Nm": d["_load_Nm"], "engine": d["_engine"],
                "phase_deg": float(d.get("_phase_deg", 0.0)),
                "channels": {n: {"fs": v[1], "unit": v[2], "quantity": v[3]}
                             for n, v in d.items() if not n.startswith("_")}}
        arrays = {n: v[0] for n, v in d.items() if not n.startswith("_")}
        fd, tmp = tempfile.mkstemp(suffix=".npz", dir=self.cache_dir)
        os.close(fd)
        try:
            np.savez(tmp, _meta=json.dumps(meta), **arrays)
            os.replace(tmp, self.cache_dir / f"{key}.npz")
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise

    def derive_prefix(self, long: SimJob, short: SimJob) -> bool:
        """Store ``short``'s result as the start of ``long``'s run, without simulating.

        A run is the same up to where it stops: ``short`` (fewer cycles, all else equal)
        is the first part of ``long``. Only for a cycle-to-cycle deterministic engine
        (no combustion variation: the pressure trace of a run repeats after its last
        cycle, so with variation the last cycle's draws differ). Returns True when
        ``short`` was stored (False: ``long`` not at hand, ``short`` already is, or the
        engine varies).
        """
        st = self.settings
        if short.cycles >= long.cycles or (short.engine, short.speed_rpm, short.load_Nm, short.seed) != \
                (long.engine, long.speed_rpm, long.load_Nm, long.seed):
            raise ValueError("derive_prefix: short must be long with fewer cycles")
        if float(getattr(short.engine.combustion, "cov_peak_pressure", 0.0)) != 0.0:
            return False
        ks = job_key(short, st)
        if self._load(ks) is not None:
            return False
        d = self._load(job_key(long, st))
        if d is None:
            return False
        t_run = (int(short.cycles) + 1) * 120.0 / float(d["_speed_rpm"])   # see _run_job: one more cycle
        out = {k: v for k, v in d.items() if k.startswith("_")}
        out["_elapsed_s"] = 0.0
        for n, v in d.items():
            if not n.startswith("_"):
                out[n] = (np.asarray(v[0])[:int(round(t_run * float(v[1])))].copy(), v[1], v[2], v[3])
        self._store(ks, out)
        return True

    def run(self, jobs: list[SimJob], label: str = "") -> list:
        """Recordings for ``jobs`` (same order); cached ones are not rerun."""
        st = self.settings
        keys = [job_key(j, st) for j in jobs]
        todo = {}
        for k, j in zip(keys, jobs):
            if self._load(k) is None and k not in todo:
                todo[k] = j
        self.n_hit += len(jobs) - len(todo)
        if todo:
            t0 = time.perf_counter()
            items = list(todo.items())
            cost = sum(_expected_cost(j, st) for _, j in items)
            busy = min(self.workers, len(items))
            eta = "" if self._rate is None else f" (~{cost * self._rate / busy:.0f} s)"
            self.progress(f"  simulating {len(todo)} case(s){' for ' + label if label else ''}{eta} ...")
            args = [(_engine_mapping(j.engine), j.speed_rpm, j.load_Nm, j.cycles, j.seed, st)
                    for _, j in items]
            if self.workers > 1 and len(items) > 1:
                if self._pool is None:
                    # build (or load) the block here once: forked workers inherit it, where
                    # each would otherwise build it on a cold cache at the same time
                    blk = _block(st.block, items[0][1].engine)
                    if blk is not None:
                        blk.reduced()
                    self._pool = ProcessPoolExecutor(max_workers=self.workers)
                # longest first (a run costs ~ its simulated time, cycles / speed): the pool's
                # last job is then a short one, and the batch ends sooner; results keep job order
                futs = {i: self._pool.submit(self._runner, *args[i])
                        for i in longest_first([j for _, j in items], st)}
                results = [futs[i].result() for i in range(len(items))]
            else:
                results = [self._runner(*a) for a in args]
            for (k, _), d in zip(items, results):
                self.sim_seconds += float(d.get("_elapsed_s", 0.0))
                self._store(k, d)
            self.n_run += len(items)
            dt = time.perf_counter() - t0
            self.seconds += dt
            r = dt * busy / max(cost, 1e-12)
            self._rate = r if self._rate is None else 0.5 * (self._rate + r)
            self.progress(f"    {len(items)} simulation(s) in {dt:.1f} s "
                          f"({self.n_run} run, {self.n_hit} cached so far)")
        return [_to_recording(self._mem[k]) for k in keys]
