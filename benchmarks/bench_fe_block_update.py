"""Benchmark of block model updating (run: ``python benchmarks/bench_fe_block_update.py [--quick] [--own-mesh] [--proof-only] [--maxh M] [--grading G]``).

1. Cost of one trial geometry: morphed re-assembly of the fixed mesh vs
   re-meshing + Exudyn FEM import at the same thicknesses (medians, ratio).
2. The issue's proof: a 4-cylinder block with hidden side-wall and deck
   thicknesses, a triaxial grid of 90 accelerometer DOFs on both side walls
   plus 4 shakers, 2 % FRF noise, random modal damping 0.8-2 %, UFF-58 in,
   report out; prints the recovered thicknesses, their identifiability and
   the correlation against the issue's criteria. The measured block shares
   the updating model's mesh (morphed to the hidden thicknesses);
   ``--own-mesh`` meshes it at its own thicknesses instead, which shows the
   mesh's re-mesh scatter as model error. ``--quick``: 2-cylinder block.
   ``--maxh M`` / ``--grading G``: mesh size (m) and grading of both meshes
   (default 0.05 / 0.8; the converged-within-~4 % block uses 0.025 / 0.4).
"""
from __future__ import annotations

import sys
import tempfile
import time
from dataclasses import replace

import numpy as np


def _median_time(fn, n):
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def bench_trial_geometry(n_cyl=2):
    import exudyn.FEM as efem

    from pistonslap.fe_block.config import BlockConfig, BlockMesh
    from pistonslap.fe_block.geometry import mesh_block
    from pistonslap.fe_block.morph import MorphableBlock

    cfg = BlockConfig(mesh=BlockMesh(maxh=0.05, maxh_bore=0.05, maxh_sensor=0.012, grading=0.8),
                      accelerometers=())
    mb = MorphableBlock(cfg, 0.086, 0.096, n_cyl)
    rng = np.random.default_rng(0)

    def morph():
        mb._cache.clear()
        mb.matrices(mb.p0 * (1 + 0.1 * rng.uniform(-1, 1, 2)))

    def remesh():
        p = mb.p0 * (1 + 0.1 * rng.uniform(-1, 1, 2))
        c = replace(cfg, geometry=replace(cfg.geometry, side_wall_thickness=p[0], deck_thickness=p[1]))
        fem = efem.FEMinterface()
        fem.ImportMeshFromNGsolve(mesh_block(c, 0.086, 0.096, n_cyl), density=7200.0,
                                  youngsModulus=1.15e11, poissonsRatio=0.26, meshOrder=2)

    t_m = _median_time(morph, 3)
    t_r = _median_time(remesh, 3)
    t_e = _median_time(lambda: mb.modes(mb.p0, 30), 2)
    print(f"[trial geometry, {n_cyl}-cyl block, {len(mb.free_dofs)} DOFs] median of repeats:")
    print(f"  morphed re-assembly   {t_m:6.2f} s")
    print(f"  re-mesh + FEM import  {t_r:6.2f} s   (ratio re-mesh/morph {t_r / t_m:.1f}x)")
    print(f"  30 modes (eigsh)      {t_e:6.2f} s   (eigen-solve dominates an evaluation)")


def bench_proof(n_cyl, truth_mesh="shared", maxh=0.05, grading=0.8):
    from pistonslap.fe_block.update_proof import run_proof

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        d = run_proof(tmp, n_cylinders=n_cyl, n_modes_truth=70 if n_cyl == 4 else 45,
                      truth_mesh=truth_mesh, maxh=maxh, grading=grading, log=lambda s: print("  " + s))
        wall = time.perf_counter() - t0
    print(f"[proof, {n_cyl}-cyl block, maxh {maxh:g} m, grading {grading:g}, truth mesh {truth_mesh}, "
          f"{d['layout']} wireframe "
          f"{d['frf']['n_out']}x{d['frf']['n_in']}] wall {wall:.0f} s (simulate {d['simulate_s']:.0f} s, "
          f"identify {d['identify_s']:.1f} s, fit {d['seconds']:.0f} s, {len(d['history']) - 1} iterations)")
    for n, h, s, f, e in zip(d["parameters"], d["hidden"].values(), d["p_start"], d["p_final"],
                             d["errors_pct"].values()):
        print(f"  {n:22s} start {1e3 * s:.3f} mm  hidden {1e3 * h:.3f} mm  fitted {1e3 * f:.3f} mm  "
              f"error {e:+.2f} %")
    for tag in ("before", "after"):
        a = d[tag]
        print(f"  {tag:6s}: {a['n_pairs']} pairs, {a['n_unpaired_test']} unpaired test / "
              f"{a['n_unpaired_fe']} unpaired FE modes in band, mean |df| {a['mean_abs_df_pct']:.2f} %, "
              f"max |df| {a['max_abs_df_pct']:.2f} %, min MAC {a['min_mac']:.3f}")
    print("  pairs after: " + "; ".join(f"{p['f_test']:.0f}/{p['f_fe']:.0f} Hz MAC {p['mac']:.2f}"
                                      for p in d["after"]["pairs"]))
    idf, scr = d["identifiability"], d["screening"]
    lev0 = dict(zip(scr["parameters"], scr["leverage_pct_per_pct"]))
    print("  identifiability (leverage = RMS % frequency change per 1 % parameter over the paired modes):")
    for k, n in enumerate(idf["parameters"]):
        sd = idf["std_pct"][k]
        print(f"    {n:22s} {'updated' if idf['fitted'][k] else 'not updated':11s} leverage start "
              f"{lev0.get(n, float('nan')):.3f} solution {idf['leverage_pct_per_pct'][k]:.3f}"
              + (f", 1 sigma {sd:.2f} % ({idf['rating'][k]})" if sd is not None else ""))
    print(f"    singular values {', '.join(f'{v:.3f}' for v in idf['singular_values'])}, condition "
          f"{idf['condition']:.2f}, residual RMS {idf['residual_rms_pct']:.3f} %")
    for k, v in d["criteria"].items():
        print(f"  criterion {k:32s} {'PASS' if v else 'FAIL'}")


def _opt(name, default):
    if name in sys.argv:
        try:
            return float(sys.argv[sys.argv.index(name) + 1])
        except (IndexError, ValueError):
            sys.exit(f"{name}: needs a number after it")
    return default


if __name__ == "__main__":
    quick = "--quick" in sys.argv
    print("machine: 2 shared cores, loaded by other sessions; times are noisy")
    if "--proof-only" not in sys.argv:
        bench_trial_geometry()
    bench_proof(2 if quick else 4, "own" if "--own-mesh" in sys.argv else "shared",
                maxh=_opt("--maxh", 0.05), grading=_opt("--grading", 0.8))
