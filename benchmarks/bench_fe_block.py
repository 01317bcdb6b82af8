"""Benchmark of the flexible block: build/cache times, per-cycle cost coupled to the
engine (two-way) beside the rigid-block engine, mesh convergence, interface effect.

    python benchmarks/bench_fe_block.py [--block 3sfe_coarse] [--repeats 2] [--skip-convergence]
                                        [--full-convergence]

Prints medians; the machine is shared, so timings are noisy.
"""
from __future__ import annotations

import argparse
import statistics
import time

import numpy as np


def _median_time(fn, repeats):
    ts = []
    out = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), out


def build_and_cache(block_name, engine):
    from pistonslap.fe_block.block import FlexibleBlock

    b = FlexibleBlock.for_engine(block_name, engine)
    rm = b.reduced()
    info = dict(rm.info)
    print(f"[build] {b.last_load['source']} in {b.last_load['seconds']:.2f} s; cache {b.cache_path}")
    print(f"[build] mesh {info.get('mesh_s', float('nan')):.1f} s, FE assembly {info.get('assemble_s', float('nan')):.1f} s, "
          f"factor {info['factor_s']:.1f} s, modes {info['modes_s']:.1f} s, projection {info['project_s']:.1f} s; "
          f"{info.get('n_nodes', '?')} nodes, {info['n_dof_full']} free DOFs, "
          f"{len(rm.mode_hz) - rm.n_boundary} fixed-interface modes (to {rm.mode_hz[:len(rm.mode_hz) - rm.n_boundary].max():.0f} Hz) "
          f"+ {rm.n_boundary} correction + {rm.n_boundary} patch coordinates")
    t_load, _ = _median_time(lambda: FlexibleBlock.for_engine(block_name, engine).reduced(), 3)
    print(f"[cache] second use loads in {t_load * 1e3:.1f} ms (median of 3)")
    return b


def per_cycle(engine, block, repeats, cycles=1):
    from pistonslap.engine_model.simulate import simulate

    def run():
        return simulate(engine, 2000.0, 80.0, cycles=cycles, warmup_cycles=0, outputs="minimal", block=block)

    walls, cpus, rec = [], [], None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        rec = run()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return statistics.median(walls) / cycles, statistics.median(cpus) / cycles, rec


def formulation_variants(engine, block_name, fraction=0.05):
    """Per-cycle cost (from ``fraction`` of a cycle) of the two-way block under variants.

    The linear-solver variant swaps Exudyn's enum in this process only (the
    engine model hard-codes EXUdense); truncations slice the cached reduced
    model (a smaller Ritz basis, no correction vectors).
    """
    import exudyn as exu

    from pistonslap.engine_model.model import CrankTrainModel, ModelOptions
    from pistonslap.engine_model.pressure import pressures
    from pistonslap.engine_model.simulate import default_step_s
    from pistonslap.fe_block.block import FlexibleBlock

    trace = pressures(engine, 2000.0, 80.0, n_cycles=1, seed=0)
    original = exu.LinearSolverType.EXUdense

    def run(block, solver, skirt="auto"):
        exu.LinearSolverType.EXUdense = solver
        try:
            m = CrankTrainModel(engine, 2000.0, 80.0, trace, block=block, step_s=default_step_s(25600.0),
                                options=ModelOptions(skirt_elements=skirt))
            raw = m.run(0.06 * fraction, accel_period_s=1 / 25600.0)
            m.close()
            st = raw.solver_stats or {}
            # wall is inflated on a shared machine; process CPU time is the one-core cost
            return (f"wall {raw.wall_s / fraction:6.2f}  cpu {st.get('cpu_s', float('nan')) / fraction:6.2f}  "
                    f"(Jacobian updates {st.get('jacobian_updates')}, steps {st.get('steps')})")
        finally:
            exu.LinearSolverType.EXUdense = original

    print(f"[variants] s per engine cycle, from {fraction} cycle each (2000 rpm, 80 N m):")
    dense, eig = original, exu.LinearSolverType.EigenDense
    print(f"  rigid, coordinate elements, EXUdense     {run(None, dense)}")
    print(f"  rigid, connectors,          EXUdense     {run(None, dense, 'connectors')}")
    print(f"  rigid, connectors,          EigenDense   {run(None, eig, 'connectors')}")
    full = FlexibleBlock.for_engine(block_name, engine)
    rm = full.reduced()
    n_all = len(rm.mode_hz)
    print(f"  flexible {rm.M.shape[0]} coords,         EXUdense     {run(full, dense)}")
    print(f"  flexible {rm.M.shape[0]} coords,         EigenDense   {run(full, eig)}")
    for nk in (70, 20):
        if nk >= n_all:
            continue
        b = FlexibleBlock.for_engine(block_name, engine)
        r = b.reduced()
        k = r.n_boundary + nk
        r.M, r.K = r.M[:k, :k].copy(), r.K[:k, :k].copy()
        r.mode_hz, r.sensor_rows = r.mode_hz[:nk].copy(), r.sensor_rows[:, :k].copy()
        print(f"  flexible {k} coords (modes to {r.mode_hz[-1]:.0f} Hz, no correction), EigenDense "
              f"{run(b, eig)}")


def convergence_table(orders=(1, 2), sizes=((0.08, 0.04), (0.06, 0.03), (0.04, 0.02))):
    """First clamped modes of a one-cylinder slice vs mesh size and element order."""
    from pistonslap.fe_block.config import BlockConfig, BlockMesh
    from pistonslap.fe_block.fe import build_full_model
    from pistonslap.fe_block.frf import full_modes

    rows = []
    for order in orders:
        for maxh, hb in sizes:
            cfg = BlockConfig(mesh=BlockMesh(maxh=maxh, maxh_bore=hb, maxh_sensor=hb, order=order, grading=0.5))
            t0 = time.perf_counter()
            full = build_full_model(cfg, 0.086, 0.096, 1, (0.198, 0.158), with_patches=False)
            f, _ = full_modes(full, 8)
            rows.append((order, maxh, hb, full.K.shape[0], time.perf_counter() - t0, f))
    ref = rows[-1][-1]
    print("[convergence] one-cylinder slice, clamped feet, no patches; deviation vs the finest order-2 mesh")
    print("  order  maxh   maxh_bore   DOFs    time_s   f1..f6 (Hz)                                   max|df| %")
    for order, maxh, hb, n, t, f in rows:
        dev = np.max(np.abs(f[:6] / ref[:6] - 1)) * 100
        print(f"  {order:5d}  {maxh:.3f}  {hb:.3f}  {n:8d}  {t:7.1f}   {np.array2string(f[:6], precision=0)}  {dev:6.2f}")


def interface_effect(radii=(0.005, 0.008, 0.012)):
    """How far rigid patches move the modes of the bare (clamped) block."""
    from pistonslap.fe_block.config import BlockConfig, BlockMesh, Reduction
    from pistonslap.fe_block.fe import assemble_fe, build_full_model
    from pistonslap.fe_block.frf import full_modes

    base = BlockConfig(mesh=BlockMesh(maxh=0.06, maxh_bore=0.015, maxh_sensor=0.03, grading=0.5))
    fem, *_ = assemble_fe(base, 0.086, 0.096, 1)
    bare = build_full_model(base, 0.086, 0.096, 1, (0.198, 0.158), with_patches=False, fem=fem)
    fb, pb = full_modes(bare, 12)
    print("[interface] rigid translation patches (4 per bore) vs bare block, one-cylinder slice")
    for ties in ("xyz", "x"):
        for r in radii:
            cfg = BlockConfig(mesh=base.mesh, reduction=Reduction(patch_radius=r, patch_ties=ties))
            pat = build_full_model(cfg, 0.086, 0.096, 1, (0.198, 0.158), fem=fem)
            fp, pp = full_modes(pat, 12)
            # frequencies compared in order (the first 12 modes are well separated here)
            shift = (fp[:12] / fb[:12] - 1) * 100
            print(f"  ties {ties:3s} radius {r * 1e3:4.1f} mm ({int(np.mean(pat.patch_node_counts))} nodes/patch): "
                  f"mode shift mean {np.mean(shift):+.2f} %, max {np.max(np.abs(shift)):.2f} % (first 12 modes)")


def full_block_convergence(block_name="3sfe_sweep", n_modes=40,
                           meshes=((0.05, 0.02, 0.6), (0.035, 0.014, 0.5), (0.025, 0.01, 0.4),
                                   (0.018, 0.007, 0.35))):
    """Clamped modes of the whole 4-cylinder block (no patches) vs mesh size, the block's own
    geometry; modes compared in order against the finest mesh (several minutes)."""
    import dataclasses

    from pistonslap.engine_model.engine import load_engine
    from pistonslap.engine_model.model import skirt_heights_at_tdc
    from pistonslap.fe_block.config import load_block_config
    from pistonslap.fe_block.fe import build_full_model
    from pistonslap.fe_block.frf import full_modes

    eng = load_engine()
    base = load_block_config(block_name)
    rows = []
    for maxh, hb, grading in meshes:
        mesh = dataclasses.replace(base.mesh, maxh=maxh, maxh_bore=hb, maxh_sensor=hb, grading=grading)
        cfg = dataclasses.replace(base, mesh=mesh)
        t0 = time.perf_counter()
        full = build_full_model(cfg, eng.bore, eng.cylinder_spacing, eng.n_cylinders,
                                skirt_heights_at_tdc(eng), with_patches=False)
        f, _ = full_modes(full, n_modes)
        rows.append((maxh, hb, grading, full.K.shape[0], time.perf_counter() - t0, f))
        print(f"  built maxh {maxh} in {rows[-1][4]:.0f} s", flush=True)
    ref = rows[-1][-1]
    band = (ref >= 400.0) & (ref <= 4000.0)
    print(f"[full-convergence] block {block_name!r}, order {base.mesh.order}, clamped feet, no patches; "
          f"modes in order vs the finest mesh, 400-4000 Hz ({int(band.sum())} modes there)")
    print("  maxh   maxh_bore grading   DOFs    time_s  f1..f8 (Hz)                                  "
          "mean|df| %  max|df| %")
    for maxh, hb, grading, n, t, f in rows:
        dev = np.abs(f[band] / ref[band] - 1) * 100
        print(f"  {maxh:.3f}  {hb:.3f}     {grading:.2f}  {n:8d} {t:7.0f}   {np.array2string(f[:8], precision=0)}"
              f"  {dev.mean():6.2f}     {dev.max():6.2f}")


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--block", default="3sfe_coarse",
                    help="block YAML (3sfe, the seed-like fine mesh, takes ~15+ min to build once)")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--skip-convergence", action="store_true")
    ap.add_argument("--full-convergence", action="store_true",
                    help="also the whole block's modes vs mesh size (4 meshes, ~15 min)")
    args = ap.parse_args(argv)

    from pistonslap.engine_model.engine import load_engine

    engine = load_engine()
    blk = build_and_cache(args.block, engine)
    t_rigid, c_rigid, _ = per_cycle(engine, None, args.repeats)
    t_flex, c_flex, rec = per_cycle(engine, blk, args.repeats)
    a = rec["accel"].data
    print(f"[cycle] 2000 rpm, 80 N m, 4 cylinders, one core-ish (shared machine), median of {args.repeats}:")
    print(f"  rigid block      wall {t_rigid:6.2f} s, cpu {c_rigid:6.2f} s per engine cycle")
    print(f"  flexible, 2-way  wall {t_flex:6.2f} s, cpu {c_flex:6.2f} s per engine cycle "
          f"(cpu ratio {c_flex / c_rigid:.1f}x; target <= 1.5 s)")
    print(f"  accel rms {np.sqrt(np.mean(a ** 2)):.1f} m/s^2, peak {np.max(np.abs(a)):.1f} m/s^2")
    print("  earlier measurement (notes): ObjectFFRFreducedOrder, 4 cyl + 58 coords: 59 s per cycle")
    formulation_variants(engine, args.block)
    if not args.skip_convergence:
        convergence_table()
        interface_effect()
    if args.full_convergence:
        full_block_convergence()


if __name__ == "__main__":
    main()
