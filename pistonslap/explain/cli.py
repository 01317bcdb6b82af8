"""``pistonslap explain --engine ENGINE.yaml FILE.h5 ... --out DIR``."""
from __future__ import annotations

import sys
import time

from ..pipeline import RunConfig

#: the model's flexible block unless --block says otherwise: the main job's (its
#: training study and virtual rig are simulated on it, and explain's speed is measured on it)
DEFAULT_BLOCK = RunConfig.block


def register(subparsers):
    p = subparsers.add_parser(
        "explain", help="locate sim-vs-recording mismatch, name the missing physics, refit",
        description="Align recordings and simulation on crank angle, locate significant "
                    "mismatch (crank window x band), screen and fit named physics candidates, "
                    "write DIR/report.json, DIR/report.html and DIR/updated_engine.yaml.")
    p.add_argument("files", nargs="+", metavar="FILE.h5", help="recordings, one per operating point")
    p.add_argument("--engine", required=True, help="engine YAML (or a bundled name)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--block", default=DEFAULT_BLOCK,
                   help="block YAML or bundled name of the flexible block the model uses "
                        f"(default: {DEFAULT_BLOCK!r}, the main job's; 'default' = the block of "
                        "the block defaults, a finer and much slower model)")
    p.add_argument("--library", default=None,
                   help="comma-separated candidate names (default: the whole library)")
    p.add_argument("--fit-ops", type=int, default=None,
                   help="operating points used for fitting (default: a third, at least one)")
    p.add_argument("--cycles", type=int, default=1,
                   help="engine cycles kept per model simulation, after one warm-up cycle (default 1)")
    p.add_argument("--step-s", type=float, default=None,
                   help="solver step of the model simulations, s (default: 4 steps per output "
                        "sample, 9.77 us at 25.6 kHz)")
    p.add_argument("--workers", type=int, default=None,
                   help="simulation processes (default: one more than the cores, which fills the "
                        "gaps uneven batches leave)")
    p.add_argument("--cache", default=None, metavar="DIR",
                   help="simulation cache folder (default: DIR/sim_cache)")
    p.add_argument("--max-terms", type=int, default=2, help="most physics terms to add (default 2)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=_run)


def _run(args) -> int:
    from pathlib import Path

    from ..config import ConfigError
    from ..engine_model import load_engine
    from ..recording import Recording
    from .pipeline import ExplainSettings, explain
    from .selector import SelectorSettings
    from .simulator import SimSettings

    if args.cycles < 1:
        raise ConfigError("--cycles", args.cycles, ">= 1")
    if args.workers is not None and args.workers < 1:
        raise ConfigError("--workers", args.workers, ">= 1")
    if args.max_terms < 1:
        raise ConfigError("--max-terms", args.max_terms, ">= 1")
    engine = load_engine(args.engine)
    recs = [Recording.read(f) for f in args.files]   # never reads /truth
    t0 = time.perf_counter()

    def say(msg):
        if not args.quiet:
            print(f"[{time.perf_counter() - t0:7.1f} s] {msg}", file=sys.stderr, flush=True)

    out = Path(args.out)
    if args.step_s is not None and not args.step_s > 0:
        raise ConfigError("--step-s", args.step_s, "> 0 (s)")
    # the model is simulated at its own rate whatever the recordings' (their solver step is a
    # model setting; recordings at another rate are resampled to it, see explain.problem)
    st = ExplainSettings(sim=SimSettings(cycles=args.cycles, block=args.block, step_s=args.step_s),
                         selector=SelectorSettings(max_terms=args.max_terms),
                         library=tuple(s.strip() for s in args.library.split(",")) if args.library else None,
                         n_fit=args.fit_ops, workers=args.workers,
                         cache_dir=args.cache or str(out / "sim_cache"))
    rep = explain(engine, recs, out, st, progress=say, engine_path=str(args.engine))
    print(f"verdict: {rep['verdict']}")
    for f in rep["found"]:
        vals = ", ".join(f"{k} = {v['value']:.4g} {v['unit']} (CI95 {v['ci95'][0]:.4g}..{v['ci95'][1]:.4g})"
                         for k, v in f["parameters"].items())
        print(f"  found {f['physics']}: {vals}")
        tied = f["evidence"].get("tied_with") or {}
        if tied:
            print("    fits about as well (effective BIC within the tie, more parameters): "
                  + ", ".join(f"{n} ({d:+.1f})" for n, d in tied.items()))
    for u in rep["unexplained"]:
        print(f"  unexplained: crank {u['crank_deg'][0]:g}-{u['crank_deg'][1]:g} deg, "
              f"band {u['band_hz'][0]:g}-{u['band_hz'][1]:g} Hz")
    r = rep["residual"]
    print(f"  residual: fit {r['before']:.3g} -> {r['after']:.3g}; held out "
          f"{r['held_out_before']} -> {r['held_out_after']}")
    t = rep["timing_s"]
    print(f"  time {t['total']:.0f} s: {t['simulations_run']} simulations "
          f"({t['simulation_wait']:.0f} s waiting), fits {t['fits']:.0f} s")
    print(f"  report: {out / 'report.json'}, {out / 'report.html'}")
    return 0
