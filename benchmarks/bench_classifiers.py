"""Timing and quality of the three diagnosis stages on the seed-sized design.

Run: ``python benchmarks/bench_classifiers.py [--repeats N]``

Uses toy features (:mod:`pistonslap.classifiers.synthetic`) shaped like the
problem, 288 slap + 112 normal varied training rows (the seed's design) and
test rows at unseen loads, 4.5x and 8x clearance. Prints medians over
repeats, and ratios against baselines measured in the same run:

- detection fit vs. a bare ``sklearn`` ``MLPClassifier`` on the same scaled
  inputs, with one BLAS thread (the wrapper's overhead) and with default
  threading;
- severity fit with one BLAS thread (what the estimator does) vs. the
  default BLAS threading (why it does it).
"""
from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from sklearn.neural_network import MLPClassifier
from threadpoolctl import threadpool_limits

from pistonslap.classifiers import (PNN, SEED_AMPLITUDE_HARMONICS, SEED_PHASE_HARMONICS,
                                    DetectionMLP, DiagnosisPipeline, SeverityMLP,
                                    build_seed_design, fitness)
from pistonslap.classifiers._layers import minmax_apply, minmax_fit
from pistonslap.classifiers.synthetic import make_cases, make_grid

AMP = np.array(SEED_AMPLITUDE_HARMONICS) - 1
PH = np.array(SEED_PHASE_HARMONICS) - 1


def median_time(fn, repeats):
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def seed_design():
    grid = [(s, L) for s in (1500.0, 2000.0, 3000.0) for L in (50.0, 80.0, 110.0)]
    rows = [(s, L, r, c) for s, L in grid for r in (3.0, 6.0) for c in (1, 2, 3, 4)]
    rows += [(s, L, 1.0, 1) for s, L in grid]
    s, L, r, c = (np.array(v) for v in zip(*rows))
    return build_seed_design(make_cases(s, L, r, c), seed=0)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    tr = seed_design()
    te = make_grid(loads_Nm=(65.0, 95.0), clearance_ratios=(3.0, 4.5, 6.0, 8.0), seed=11,
                   n_variations=1)
    s = tr.y_slap == 1
    print(f"training rows: {s.sum()} slap + {(~s).sum()} normal; test rows: {len(te)}")

    Xd = tr.amplitudes[:, AMP]
    t_det = median_time(lambda: DetectionMLP().fit(Xd, tr.y_slap), args.repeats)
    c, h = minmax_fit(Xd)
    Z = minmax_apply(Xd, c, h)
    bare = MLPClassifier(hidden_layer_sizes=(10,), activation="logistic", solver="lbfgs",
                         alpha=1e-4, max_iter=2000, tol=1e-6, random_state=0)
    t_bare = median_time(lambda: bare.fit(Z, tr.y_slap), args.repeats)

    def bare_one_thread():
        with threadpool_limits(limits=1, user_api="blas"):
            bare.fit(Z, tr.y_slap)

    t_bare1 = median_time(bare_one_thread, args.repeats)

    Xp, yp = tr.phases_deg[s][:, PH], tr.cylinder[s]
    t_pnn = median_time(lambda: PNN(spread=0.3).fit(Xp, yp).predict(Xp), args.repeats)

    sev_args = (tr.amplitudes[s][:, AMP], tr.y_severity[s])
    sev_kw = dict(speed_rpm=tr.speed_rpm[s], load_Nm=tr.load_Nm[s], cylinder=tr.cylinder[s])
    t_sev = median_time(lambda: SeverityMLP(by_cylinder=True).fit(*sev_args, **sev_kw),
                        args.repeats)

    def sev_default_threads():
        # undo the estimator's one-thread limit for comparison
        with threadpool_limits(limits=None, user_api="blas"):
            import pistonslap.classifiers.severity as sv
            saved = sv.one_blas_thread
            sv.one_blas_thread = lambda: threadpool_limits(limits=None, user_api="blas")
            try:
                SeverityMLP(by_cylinder=True).fit(*sev_args, **sev_kw)
            finally:
                sv.one_blas_thread = saved

    t_sev_threads = median_time(sev_default_threads, args.repeats)

    pipe = DiagnosisPipeline()
    t_pipe = median_time(lambda: pipe.fit(**tr.fit_kwargs()), args.repeats)
    t_diag = median_time(lambda: pipe.diagnose(te.amplitudes, te.phases_deg, te.speed_rpm,
                                               te.load_Nm), args.repeats)

    print(f"\nmedian of {args.repeats} (machine shared, timings noisy):")
    print(f"  detection fit            {t_det * 1e3:8.1f} ms")
    print(f"    bare sklearn MLP, 1 BLAS thread       {t_bare1 * 1e3:8.1f} ms   ours/bare "
          f"{t_det / t_bare1:5.2f}")
    print(f"    bare sklearn MLP, default BLAS threads {t_bare * 1e3:8.1f} ms   ours/bare "
          f"{t_det / t_bare:5.2f}")
    print(f"  PNN fit + predict (288)  {t_pnn * 1e3:8.1f} ms")
    print(f"  severity fit (12 nets)   {t_sev * 1e3:8.1f} ms   default BLAS threads "
          f"{t_sev_threads * 1e3:8.1f} ms   ratio {t_sev_threads / t_sev:5.2f}")
    print(f"  pipeline fit             {t_pipe * 1e3:8.1f} ms")
    print(f"  diagnose {len(te)} rows        {t_diag * 1e3:8.1f} ms")

    # the main job's configuration: referenced phases, one-input (envelope RMS) severity MLPs
    ref = DiagnosisPipeline(severity_inputs="envelope_rms", phase_reference="normal",
                            severity_floor=1 / 6)
    t_ref = median_time(lambda: ref.fit(**tr.fit_kwargs()), args.repeats)
    print(f"  pipeline fit, main-job options {t_ref * 1e3:8.1f} ms   ratio to seed options "
          f"{t_ref / t_pipe:5.2f}")
    slap = te.y_slap == 1
    lv = np.isin(te.clearance_ratio, (3.0, 6.0))
    for label, pp in (("seed options", pipe), ("main-job options", ref)):
        st = pp.stages(te.amplitudes, te.phases_deg, te.speed_rpm, te.load_Nm)
        print(f"\nquality on the toy test rows (unseen loads 65/95 N m), {label}:")
        print(f"  detection: Eq.(6) {fitness(st['p_slap'], te.y_slap):.3e}, "
              f"errors {(st['slap'] != slap).sum()} of {len(te)}")
        print(f"  location: {(st['cylinder'][slap] == te.cylinder[slap]).mean() * 100:.1f} % correct")
        print(f"  severity: Eq.(6) on 3x/6x {fitness(st['severity'][lv], te.y_severity[lv]):.3e}")
        for r in (4.5, 8.0):
            m = te.clearance_ratio == r
            cr = st["clearance_ratio"][m]
            print(f"  {r:g}x read as clearance ratio {cr.mean():.3f} (min {cr.min():.3f}, "
                  f"max {cr.max():.3f}; {np.mean(np.abs(cr / r - 1) <= 0.1) * 100:.0f} % within 10 %)")


if __name__ == "__main__":
    main()
