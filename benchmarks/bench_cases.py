"""Case throughput: cases/hour on 1 and 2 local workers and a 2-worker Dask
LocalCluster (same small study, measured in one run, each into a fresh store),
and the cost of one case against its number of recorded cycles.

    python benchmarks/bench_cases.py [--cases 4] [--cycles 1] [--repeats 3] [--block NAME]

Wall times include starting the workers (that is what a user waits for);
the baseline for the ratios is 1 local worker.
"""
from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from pistonslap.cases.runner import run_case, run_cases
from pistonslap.cases.store import CaseStore
from pistonslap.cases.study import expand_study, study_from_mapping


def small_study(n_cases: int, cycles: int, block: str | None):
    factors = [[1, 1, 1, 1], [3, 1, 1, 1], [6, 1, 1, 1], [1, 3, 1, 1], [1, 6, 1, 1], [1, 1, 3, 1],
               [1, 1, 6, 1], [1, 1, 1, 3], [1, 1, 1, 6]]
    states = [{"name": f"s{i}", "clearance_factors": f} for i, f in enumerate(factors[:n_cases])]
    return study_from_mapping({"name": "bench", "block": block,
                               "operating_points": {"speeds_rpm": [2000], "loads_Nm": [80]},
                               "simulation": {"cycles": cycles, "warmup_cycles": 1},
                               "fault_states": states})


def throughput(cases, backend: str, workers: int) -> float:
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        s = run_cases(cases, CaseStore(Path(d) / "s"), backend=backend, workers=workers, progress=False)
        el = time.perf_counter() - t0
        if s.failed:
            raise RuntimeError(f"{s.failed} cases failed: {s.failures}")
    return 3600.0 * len(cases) / el


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=4)
    ap.add_argument("--cycles", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--block", default=None)
    a = ap.parse_args(argv)
    cases = expand_study(small_study(a.cases, a.cycles, a.block))
    import os
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print(f"study: {len(cases)} cases at 2000 rpm / 80 N m, {a.cycles} cycle(s) + 1 warm-up, "
          f"block {a.block or 'rigid'}; {a.repeats} repeats, medians (machine shared, timings noisy)")
    rows = {}
    for label, backend, w in (("local, 1 worker", "local", 1), ("local, 2 workers", "local", 2),
                              ("dask LocalCluster, 2 workers", "local-cluster", 2)):
        vals = [throughput(cases, backend, w) for _ in range(a.repeats)]
        rows[label] = statistics.median(vals)
        print(f"  {label:<30} {rows[label]:8.1f} cases/h   (runs: {', '.join(f'{v:.0f}' for v in vals)})")
    base = rows["local, 1 worker"]
    for k, v in rows.items():
        print(f"  ratio {k:<24} {v / base:5.2f} x  (vs local, 1 worker)")

    print("cost of one case (in-process, no pool start-up) against recorded cycles (+1 warm-up):")
    costs = {}
    for n in (1, 2, 4):
        content = expand_study(small_study(1, n, a.block))[0].content
        ts = []
        for _ in range(a.repeats):
            t0 = time.perf_counter()
            run_case(content)
            ts.append(time.perf_counter() - t0)
        costs[n] = statistics.median(ts)
        print(f"  {n} cycle(s): {costs[n]:6.2f} s")
    import numpy as np
    n_sim = np.array([n + 1 for n in costs], dtype=float)        # recorded + 1 warm-up cycle
    b, a = np.polyfit(n_sim, np.array(list(costs.values())), 1)
    print(f"  fit: cost = {a:.2f} s + {b:.2f} s x (simulated cycles incl. warm-up); "
          f"4 vs 1 recorded cycles: {costs[4] / costs[1]:.2f} x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
