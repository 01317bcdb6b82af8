"""Benchmark of the signal chain (issue 4).

Times, on synthetic 25.6 kHz recordings (2000 rpm, bursts + noise):
- the whole chain on 10 s: tacho pulses + firing choice, band-pass + squared
  envelope, angular resampling, synchronous average + 40 harmonics
  (= ``envelope_features``), and the fast kurtogram to level 7 with its
  envelope, step by step;
- how chain and kurtogram grow with length (1, 10, 100 s). The kurtogram
  must stay linear: its time per sample should not grow with length.

Baseline measured in the same run: a 4th-order zero-phase Butterworth
band-pass (``scipy.signal.sosfiltfilt``) of the same signal, a linear-cost
operation everyone knows.

Run: ``python benchmarks/bench_signal.py`` (``--quick`` skips 100 s).
Prints medians over repeats; the machine may be shared, so absolute times
are noisy -- compare the ratios.
"""
from __future__ import annotations

import argparse
import statistics
import time

from scipy.signal import butter, sosfiltfilt

from pistonslap.signal import (angular_resample, bandpass, envelope_features, fast_kurtogram, firing_pulses,
                               squared_envelope, synchronous_average, tacho_pulses, two_cycle_harmonics)
from pistonslap.signal.synthetic import synthetic_recording

FS = 25600.0


def timed(fn, repeats):
    out, ts = None, []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), out


def steps(rec, repeats):
    acc, tach, p1 = rec["accel"].data, rec["tacho"].data, rec["pressure_1"].data
    res = {}
    res["tacho + firing choice"], fp = timed(lambda: firing_pulses(tacho_pulses(tach, FS), FS, pressure=p1), repeats)
    res["band-pass + squared envelope"], env = timed(lambda: squared_envelope(bandpass(acc, FS)), repeats)
    res["angular resampling (1440/cycle)"], ang = timed(
        lambda: angular_resample(env, FS, fp.all_pulses_s, 1440), repeats)
    res["sync average + 40 harmonics"], _ = timed(
        lambda: (two_cycle_harmonics(synchronous_average(ang.cycles)[0]), two_cycle_harmonics(ang.cycles)), repeats)
    res["kurtogram nlevel 7 + envelope"], _ = timed(lambda: fast_kurtogram(acc, FS, 7), repeats)
    return res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="skip the 100 s case")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    sos = butter(4, [400, 3200], btype="bandpass", fs=FS, output="sos")

    print("== chain on 10 s of 25.6 kHz (256000 samples), medians of", args.repeats, "repeats ==")
    rec = synthetic_recording(2000.0, 10.0, FS, pressure=True, noise_std=0.5, seed=0)
    base, _ = timed(lambda: sosfiltfilt(sos, rec["accel"].data), args.repeats)
    res = steps(rec, args.repeats)
    for k, v in res.items():
        print(f"  {k:34s} {v * 1e3:9.1f} ms   {v / base:6.2f} x baseline")
    total = sum(res.values())
    print(f"  {'sum of steps':34s} {total * 1e3:9.1f} ms   {total / base:6.2f} x baseline")
    print(f"  baseline sosfiltfilt (order 4)     {base * 1e3:9.1f} ms")

    print("\n== growth with length: envelope_features (whole chain) and kurtogram level 7 ==")
    lengths = [1.0, 10.0] + ([] if args.quick else [100.0])
    rows = []
    for L in lengths:
        r = synthetic_recording(2000.0, L, FS, pressure=True, noise_std=0.5, seed=1)
        reps = args.repeats if L < 50 else max(1, args.repeats // 2)
        tb, _ = timed(lambda: sosfiltfilt(sos, r["accel"].data), reps)
        tc, _ = timed(lambda: envelope_features(r), reps)
        tk, _ = timed(lambda: fast_kurtogram(r["accel"].data, FS, 7), reps)
        rows.append((L, r["accel"].data.size, tb, tc, tk))
    L0, n0, b0, c0, k0 = rows[0]
    print(f"  {'length':>7s} {'samples':>9s} {'baseline':>10s} {'chain':>10s} {'kurtogram':>10s} "
          f"{'chain x1s':>9s} {'kurt x1s':>9s} {'kurt ns/sample':>14s}")
    for L, n, tb, tc, tk in rows:
        print(f"  {L:6.0f}s {n:9d} {tb * 1e3:8.1f}ms {tc * 1e3:8.1f}ms {tk * 1e3:8.1f}ms "
              f"{tc / c0:9.1f} {tk / k0:9.1f} {tk / n * 1e9:14.1f}")
    print()
    for (La, na, _, ca, ka), (Lb, nb, _, cb, kb) in zip(rows[:-1], rows[1:]):
        print(f"  {La:.0f} s -> {Lb:.0f} s ({nb / na:.0f}x samples): kurtogram time x{kb / ka:.2f}, "
              f"chain x{cb / ca:.2f}; kurtogram time per sample x{(kb / nb) / (ka / na):.2f} (1.00 = linear)")


if __name__ == "__main__":
    main()
