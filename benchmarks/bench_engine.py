"""Benchmark of the Exudyn engine model: wall (and CPU) seconds per engine cycle at 2000 rpm.

Run: ``python benchmarks/bench_engine.py [--repeats N]``.

Prints medians over repeats for one cylinder and the whole 4-cylinder
rigid-block engine at the default step (8 steps per 25.6 kHz sample,
4.88 us), the ratio to real time (one cycle = 0.06 s at 2000 rpm), and the
variants that show where the cost goes: force-law path (compiled symbolic vs
plain Python), skirt elements (coordinate spring-dampers vs Cartesian
connectors to the block markers), Newton settings (ours vs Exudyn's
defaults) and the step. The baseline measured in the same run is the
straightforward build: Cartesian connectors, Python force law, Exudyn's
default Newton settings.
"""
from __future__ import annotations

import argparse
import statistics

from pistonslap.engine_model import default_engine
from pistonslap.engine_model.model import CrankTrainModel, ModelOptions
from pistonslap.engine_model.pressure import pressures

RPM = 2000.0
LOAD = 80.0
FS = 25600.0
T_CYCLE = 120.0 / RPM


def one(engine, trace, step, **opts):
    model = CrankTrainModel(engine, RPM, LOAD, trace, step_s=step, options=ModelOptions(**opts))
    r = model.run(T_CYCLE)
    model.close()
    st = r.solver_stats
    return r.wall_s, st.get("cpu_s", float("nan")), st["newton_iterations"] / max(st["steps"], 1), \
        st["jacobian_updates"]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    eng = default_engine()
    trace = pressures(eng, RPM, LOAD, n_cycles=1)
    h = 1.0 / (8 * FS)
    exudyn_newton = dict(newton_relative_tolerance=1e-8, newton_contractivity=0.5)
    variants = [
        ("whole engine, default (coordinate, symbolic)", h, {}),
        ("whole engine, coordinate, python law", h, dict(force_law="python")),
        ("whole engine, connectors, symbolic", h, dict(skirt_elements="connectors")),
        ("whole engine, connectors, python law", h, dict(skirt_elements="connectors", force_law="python")),
        ("whole engine, default, Exudyn-default Newton", h, exudyn_newton),
        ("baseline: connectors, python, Exudyn Newton", h,
         dict(skirt_elements="connectors", force_law="python", **exudyn_newton)),
        ("whole engine, default, 2x step (not converged)", 2 * h, {}),
        ("one cylinder, default (coordinate, symbolic)", h, dict(cylinders=(1,))),
        ("one cylinder, coordinate, python law", h, dict(cylinders=(1,), force_law="python")),
        ("one cylinder, connectors, symbolic", h, dict(cylinders=(1,), skirt_elements="connectors")),
    ]
    results = {}
    for rep in range(args.repeats):
        for name, step, opts in variants:
            results.setdefault(name, []).append(one(eng, trace, step, **opts))
    base = statistics.median(x[0] for x in results[variants[5][0]])
    print(f"pistonslap engine model, {RPM:g} rpm {LOAD:g} N m, one engine cycle = {T_CYCLE:.3f} s, "
          f"default step {h * 1e6:.3f} us; medians of {args.repeats} (machine shared: noisy)")
    print(f"{'variant':50s} {'wall s/cycle':>12s} {'cpu s/cycle':>11s} {'wall/real':>9s} {'cpu/real':>8s} "
          f"{'vs baseline':>11s} {'Newton it/step':>14s} {'Jacobians':>9s}")
    for name, _, _ in variants:
        rs = results[name]
        wall = statistics.median(x[0] for x in rs)
        cpu = statistics.median(x[1] for x in rs)
        its = statistics.median(x[2] for x in rs)
        jac = statistics.median(x[3] for x in rs)
        print(f"{name:50s} {wall:12.3f} {cpu:11.3f} {wall / T_CYCLE:9.1f} {cpu / T_CYCLE:8.1f} "
              f"{base / wall:10.2f}x {its:14.2f} {jac:9.0f}")
    wall = statistics.median(x[0] for x in results[variants[0][0]])
    cpu = statistics.median(x[1] for x in results[variants[0][0]])
    print(f"target: whole rigid-block engine <= 0.5 s per cycle on one core: {wall:.3f} s wall, {cpu:.3f} s CPU "
          f"(CPU = one core's own time; wall includes waiting on a shared machine) -> "
          f"{'met' if cpu <= 0.5 else 'NOT met'} on CPU time, {'met' if wall <= 0.5 else 'NOT met'} on wall time")


if __name__ == "__main__":
    main()
