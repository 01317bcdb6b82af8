"""Combustion-pressure timings: trace generation, per-call interpolation, one fit.

Run: python benchmarks/bench_engine_pressure.py
Prints medians of repeats (the machine may be shared; treat as rough) and the
fit-at-one-point / predict-the-others errors of the pressure-model update.
"""
from __future__ import annotations

import statistics
import time

import numpy as np

from pistonslap.engine_model import default_engine
from pistonslap.engine_model.pressure import fit_pressure_model, pressures
from pistonslap.engine_model.pressure_fit import compare_trace


def median_time(fn, repeats=7):
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)


def main():
    e = default_engine()
    t1 = median_time(lambda: pressures(e, 2000, 80))
    t10 = median_time(lambda: pressures(e.with_overrides({"combustion.cov_peak_pressure": 0.03}), 2000, 80,
                                        n_cycles=10))
    print(f"pressures(), 1 cycle, 0.1 deg:          {t1 * 1e3:8.2f} ms")
    print(f"pressures(), 10 cycles with COV:       {t10 * 1e3:8.2f} ms  (ratio to 1 cycle {t10 / t1:.1f})")

    tr = pressures(e, 2000, 80, n_cycles=4)
    th = np.random.default_rng(0).uniform(0, 4 * 720, 20000).tolist()
    f_all, f_one = tr.periodic_interpolator(), tr.periodic_interpolator(1)
    ta = median_time(lambda: [f_all(x) for x in th], 5) / len(th)
    to = median_time(lambda: [f_one(x) for x in th], 5) / len(th)
    tn = median_time(lambda: [tr.at(x) for x in th[:2000]], 5) / 2000
    base = median_time(lambda: [float(x) for x in th], 5) / len(th)   # empty-loop baseline
    print(f"periodic_interpolator(), 4 cylinders:   {ta * 1e6:8.2f} us/call")
    print(f"periodic_interpolator(1), 1 cylinder:   {to * 1e6:8.2f} us/call")
    print(f"PressureTrace.at(scalar):               {tn * 1e6:8.2f} us/call  (ratio to 4-cyl interpolator {tn / ta:.0f})")
    print(f"baseline python loop body:              {base * 1e6:8.2f} us/call")

    true = e.with_overrides({"combustion.ignition_deg_btdc": 23.0, "combustion.burn_duration_deg": 62.0,
                             "combustion.wiebe_m": 2.4, "combustion.polytropic_compression": 1.34,
                             "combustion.polytropic_expansion": 1.26,
                             "combustion.heat_release_fraction": 0.72, "combustion.fmep_Pa": 1.05e5,
                             "combustion.wiebe_a": 5.5, "combustion.cov_peak_pressure": 0.03})

    def measured(n, t, seed, truth=true):
        tr = pressures(truth, n, t, n_cycles=50, seed=seed)
        th = np.arange(0.0, 720.0, 6.0 * n / 25600.0)
        p = np.interp(th, tr.crank_deg, tr.mean_cycle()[0], period=720.0)
        return th, p + np.random.default_rng(seed + 1000).normal(0, 0.003 * p.max(), p.size)

    th0, p0 = measured(2000, 80, 1)
    tf = median_time(lambda: fit_pressure_model(e, th0, p0, 2000, 80), 3)
    fe, rep = fit_pressure_model(e, th0, p0, 2000, 80)
    print(f"fit_pressure_model (7 params):          {tf:8.3f} s   (nfev {rep['nfev']})")
    print("fitted parameters (start -> fitted, true):")
    for k, v in rep["params_after"].items():
        print(f"  {k:24s} {rep['params_before'][k]:10.4g} -> {v:10.4g}   ({getattr(true.combustion, k):.4g})")
    print("fit at 2000 rpm / 80 N m; errors model - 'measured' (true engine, 50-cycle average, 0.3% noise):")
    print("  rpm  N m |  fitted: peak %  angle deg  rms % | unfitted: peak %  angle deg")
    for n in (1500, 2000, 3000):
        for t in (50, 80, 110):
            th, p = measured(n, t, n + t)
            a, b = compare_trace(fe, th, p, n, t), compare_trace(e, th, p, n, t)
            tag = " (fit point)" if (n, t) == (2000, 80) else ""
            print(f"  {n:4d} {t:4d} |  {a['peak_error_pct']:+14.2f} {a['peak_angle_error_deg']:+10.2f} "
                  f"{a['rms_pct']:6.2f} | {b['peak_error_pct']:+15.2f} {b['peak_angle_error_deg']:+10.2f}{tag}")

    # what one point cannot see: the truth's speed slope of the spark advance differs
    true2 = true.with_overrides({"combustion.ignition_per_krpm": 6.0})
    th0, p0 = measured(2000, 80, 1, true2)
    fe2, _ = fit_pressure_model(e, th0, p0, 2000, 80)
    print("same, but the truth's ignition_per_krpm is 6 (model keeps 3; not observable at one point):")
    for n in (1500, 3000):
        for t in (50, 80, 110):
            th, p = measured(n, t, n + t, true2)
            a = compare_trace(fe2, th, p, n, t)
            print(f"  {n:4d} {t:4d} |  {a['peak_error_pct']:+14.2f} {a['peak_angle_error_deg']:+10.2f} {a['rms_pct']:6.2f}")


if __name__ == "__main__":
    main()
