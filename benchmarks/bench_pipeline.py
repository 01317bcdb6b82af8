"""Cost of the main job (``pistonslap run``): where the time goes and how long a run takes.

Simulation dominates. This measures, in one process:

- baseline: one rigid-bore simulation (engine only, no accelerometer) at
  2000 rpm, the job's cycles;
- the same case with the flexible block the job uses (block built or loaded
  from the cache first, timed separately);
- features of that recording (the signal chain, per recording);

then prints medians, the flexible/rigid ratio and the projected simulation
time of the full and ``--quick`` designs (cost scaled by simulated time,
i.e. cycles x 120/speed_rpm s, over ``--workers`` processes).

Usage::

    python benchmarks/bench_pipeline.py [--block default] [--repeats 3] [--workers 2]
"""
from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path


def _t(fn, repeats):
    out, val = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        val = fn()
        out.append(time.perf_counter() - t)
    return statistics.median(out), out, val


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--block", default="default")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--cycles", type=int, default=None)
    a = ap.parse_args(argv)

    from pistonslap.cases.runner import build_block
    from pistonslap.cases.study import block_content
    from pistonslap.engine_model import load_engine
    from pistonslap.engine_model.simulate import simulate
    from pistonslap.pipeline import RunConfig, calibration_cases, resolve_block, rig_cases, training_cases
    from pistonslap.signal import envelope_features

    cfg = RunConfig() if a.cycles is None else RunConfig(cycles=a.cycles)
    work = Path(tempfile.mkdtemp(prefix="bench-pipeline-"))
    bpath = resolve_block(a.block, work)
    eng = load_engine("toyota_3sfe")
    kw = dict(cycles=cfg.cycles, warmup_cycles=cfg.warmup_cycles, outputs="minimal")
    sim_s = (cfg.cycles + cfg.warmup_cycles) * 120.0 / 2000.0
    rigid, rr, _ = _t(lambda: simulate(eng, 2000.0, 80.0, **kw), a.repeats)
    print(f"rigid bore, 2000 rpm, {cfg.warmup_cycles}+{cfg.cycles} cycles: median {rigid:.2f} s "
          f"(runs {', '.join(f'{x:.2f}' for x in rr)})", flush=True)
    t = time.perf_counter()
    blk = build_block(block_content(bpath), eng)
    blk.reduced()
    t_block = time.perf_counter() - t
    print(f"block {Path(bpath).name}: {len(blk.reduced().mode_hz)} modes, ready in {t_block:.1f} s "
          f"({blk.last_load.get('source', '?')})", flush=True)
    flex, fr, rec = _t(lambda: simulate(eng, 2000.0, 80.0, block=blk, **kw), a.repeats)
    print(f"flexible block, same case:            median {flex:.2f} s "
          f"(runs {', '.join(f'{x:.2f}' for x in fr)}), ratio {flex / rigid:.1f}x rigid, "
          f"{flex / sim_s:.0f} s per simulated s", flush=True)
    try:
        feat, _, _ = _t(lambda: envelope_features(rec, band_hz=cfg.band_hz, n_harmonics=cfg.n_harmonics),
                        a.repeats)
        print(f"features per recording:               median {feat:.3f} s")
    except Exception as e:  # e.g. too few cycles for the features: say so, keep the timings
        print(f"features per recording: failed ({type(e).__name__}: {e})")
    for label, c in (("full", RunConfig(cycles=cfg.cycles)), ("quick", RunConfig.quick(cycles=cfg.cycles))):
        cases = (training_cases(c, bpath)[1] + rig_cases(c, bpath) + calibration_cases(c, bpath))
        simulated = sum((c.cycles + c.warmup_cycles) * 120.0 / cs.speed_rpm for cs in cases)
        est = simulated * flex / sim_s / a.workers
        print(f"projected simulation of the {label} design: {len(cases)} cases, {simulated:.1f} s "
              f"simulated -> {est / 60:.1f} min on {a.workers} workers (+ block builds)")
    print("(machine shared with other jobs: timings are noisy)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
