"""What ``explain`` costs on nine operating points (issue 7: <= 15 minutes on 2 cores).

Makes recordings at the seed's nine operating points (1500/2000/3000 rpm x
50/80/110 N m) from a truth model with one library effect (default: a pin
offset of 0.9 mm) and the blinded benchmark's nuisances
(:func:`bench_explain.make_recordings`), then runs explain on them *cold*:
a fresh simulation cache each time, the explain defaults otherwise.

Baseline measured in the same run: one simulation of the model as given at
2000 rpm / 80 N m as explain runs it (same block, step and cycles). The
report is explain's wall time, its ratio to that simulation (how many
simulations' worth explain costs), the simulations it ran and where the time
went (model as given, sensitivities, fits), and the 15-minute target.

    python benchmarks/bench_explain_speed.py --out /tmp/bench_speed
    python benchmarks/bench_explain_speed.py --out /tmp/bench_speed --repeat 3   # median of 3

The truth recordings are kept in ``OUT/recordings`` and reused; every explain
run gets its own cache under ``OUT/run_<k>`` (kept for inspection).
"""
from __future__ import annotations

import argparse
import json
import shutil
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_explain  # noqa: E402  (the blinded benchmark's recording maker)

TARGET_S = 900.0


def _recordings(out: Path, args) -> list[Path]:
    rdir = out / "recordings"
    done = rdir / "truth.json"
    if done.exists():
        return [Path(p) for p in json.loads(done.read_text())["_paths"]]
    rdir.mkdir(parents=True, exist_ok=True)
    values = {bench_explain.KEY_PARAM[args.effect]: args.value}
    plan = ("library", args.effect, values, np.random.default_rng([args.seed, 0]))
    paths, truth = bench_explain.make_recordings(0, args.seed, bench_explain.OPS[9], rdir, args, plan=plan)
    done.write_text(json.dumps({**truth, "_paths": [str(p) for p in paths]}, default=str))
    return paths


def _baseline_s(args) -> float:
    """Wall time of one explain-style simulation of the model as given (2000 rpm / 80 N m)."""
    from pistonslap.engine_model import default_engine
    from pistonslap.explain.simulator import SimJob, SimSettings, Simulator, _block
    st = SimSettings(cycles=args.cycles, block=args.block, step_s=args.step_s)
    _block(args.block, default_engine())        # built (or loaded) once, outside the timing
    with Simulator(st, workers=1) as sim:       # one worker: runs in this process
        t0 = time.perf_counter()
        sim.run([SimJob(default_engine(), 2000.0, 80.0, st.cycles, st.seed)])
        return time.perf_counter() - t0


def _explain_once(paths, run_dir: Path, args) -> dict:
    from pistonslap.engine_model import default_engine
    from pistonslap.explain import pipeline
    from pistonslap.explain.simulator import SimSettings
    from pistonslap.recording import Recording
    if run_dir.exists():
        shutil.rmtree(run_dir)
    recs = [Recording.read(p) for p in paths]          # blinded: /truth is not read
    st = pipeline.ExplainSettings(sim=SimSettings(cycles=args.cycles, block=args.block, step_s=args.step_s),
                                  workers=args.workers, cache_dir=str(run_dir / "sim_cache"))
    t0 = time.perf_counter()
    rep = pipeline.explain(default_engine(), recs, run_dir / "explain", st,
                           progress=(lambda m: print(f"    {m}", flush=True)) if args.verbose else None)
    return {"wall_s": time.perf_counter() - t0, "verdict": rep["verdict"],
            "found": {f["physics"]: {k: v["value"] for k, v in f["parameters"].items()} for f in rep["found"]},
            "timing": rep["timing_s"]}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="benchmarks/out/explain_speed")
    ap.add_argument("--effect", default="pin_offset", choices=sorted(bench_explain.KEY_PARAM))
    ap.add_argument("--value", type=float, default=0.9e-3,
                    help="the effect's key parameter in the truth (default: pin offset 0.9 mm, in m)")
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--block", default="3sfe_sweep", help="block YAML/name (default: the main job's)")
    ap.add_argument("--step-s", type=float, default=None, help="solver step (s), truth and model")
    ap.add_argument("--cycles", type=int, default=1, help="engine cycles per explain simulation")
    ap.add_argument("--rec-cycles", type=int, default=4, help="engine cycles per truth recording")
    ap.add_argument("--workers", type=int, default=None,
                    help="simulation processes (default: explain's, one more than the cores)")
    ap.add_argument("--repeat", type=int, default=1, help="cold explain runs (median reported)")
    ap.add_argument("--verbose", action="store_true")
    args = ap.parse_args(argv)
    out = Path(args.out)
    print(f"recordings: {args.effect} = {args.value:g} at 9 operating points ...", flush=True)
    paths = _recordings(out, args)
    base = _baseline_s(args)
    print(f"baseline: one model simulation (2000 rpm / 80 N m, {args.cycles} kept cycle(s)) {base:.1f} s",
          flush=True)
    runs = []
    for k in range(args.repeat):
        r = _explain_once(paths, out / f"run_{k}", args)
        t = r["timing"]
        print(f"run {k}: {r['wall_s']:.0f} s ({r['wall_s'] / base:.1f} x the baseline), "
              f"{t['simulations_run']} simulations; model as given {t['base_simulations']:.0f} s, "
              f"sensitivities {t['sensitivities']:.0f} s, fits {t['fits']:.0f} s; verdict {r['verdict']}; "
              f"found {r['found']}", flush=True)
        runs.append(r)
    med = statistics.median(r["wall_s"] for r in runs)
    print(f"explain on nine operating points: median {med:.0f} s over {len(runs)} run(s), "
          f"{med / base:.1f} x one simulation; target <= {TARGET_S:.0f} s: "
          f"{'met' if med <= TARGET_S else 'missed'}")
    (out / "summary.json").write_text(json.dumps({"baseline_s": base, "runs": runs, "median_s": med,
                                                  "target_s": TARGET_S}, indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
