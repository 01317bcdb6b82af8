"""Every Exudyn formulation of the clamped flexible block we tried, measured in one run.

    python benchmarks/bench_fe_block_formulations.py [--block 3sfe_sweep] [--fraction 0.1]

Part 1, two-way cost: per-engine-cycle seconds (extrapolated from ``fraction``
of a cycle at 2000 rpm / 80 N m) with Exudyn's own CPU-time split, for
  * the rigid block (baseline of this run),
  * the project's formulation: Craig-Bampton matrices as dense
    ``ObjectGenericODE2`` matrices on EigenDense (the default), EXUdense,
    EigenSparse,
  * the same matrices stored sparse (``MatrixContainer``) on EigenSparse.
Part 2, the modal-diagonal form (M = I, K, D diagonal, patches tied to the
modes by linear constraints ``ObjectConnectorCoordinateVector``), block alone
under a force pulse: cost per step against the project's form, and the
scaling that rules it out.
Part 3, the one-way path (engine forces into the block's modal response
afterwards) against the two-way model at one operating point: the replay
of the two-way model's own forces (checks the modal response), rigid-bore
forces, and rigid bore on the patches' static compliance.

The machine is shared: wall times are noisy; Exudyn's CPU split is per run.
"""
from __future__ import annotations

import argparse
import time

import numpy as np


def _solve_with_timers(run):
    """Run ``run()`` with Exudyn's CPU-time statistics captured from stdout."""
    import contextlib
    import io
    import os
    import sys
    import tempfile

    import exudyn as exu

    orig = exu.SolveDynamic

    def patched(mbs, ss, **kw):
        ss.show.computationTime = True
        ss.timeIntegration.verboseMode = 1   # the statistics print only when verbose
        return orig(mbs, ss, **kw)

    exu.SolveDynamic = patched
    # Exudyn prints from C++: capture file descriptor 1, not just sys.stdout
    sys.stdout.flush()
    saved = os.dup(1)
    buf = io.StringIO()   # Exudyn prints through Python's stdout or the C stdout
    with tempfile.TemporaryFile(mode="w+") as tmp:
        os.dup2(tmp.fileno(), 1)
        try:
            with contextlib.redirect_stdout(buf):
                out = run()
        finally:
            sys.stdout.flush()
            os.dup2(saved, 1)
            os.close(saved)
            exu.SolveDynamic = orig
        tmp.seek(0)
        text = tmp.read() + buf.getvalue()
    split = {}
    for line in text.splitlines():
        line = line.strip()
        for key in ("factorization", "newtonIncrement", "ODE2RHS", "totalJacobian", "reactionForces"):
            if line.startswith(key) and "=" in line:
                split[key] = float(line.split("=")[1].strip().rstrip("%"))
    return out, split


def _mc(A):
    """Sparse Exudyn MatrixContainer of a dense array (entries above 1e-13 of the max)."""
    import exudyn as exu

    A = np.asarray(A, float)
    r, c = np.nonzero(np.abs(A) > 1e-13 * max(np.abs(A).max(), 1e-300))
    if len(r) == 0:
        r, c = np.array([0]), np.array([0])
    mc = exu.MatrixContainer()
    mc.SetWithSparseMatrixCSR(A.shape[0], A.shape[1], np.column_stack([r, c, A[r, c]]).astype(float),
                              useDenseMatrix=False)
    return mc


class SparseStorageBlock:
    """The project's block with its matrices stored sparse (for EigenSparse)."""

    def __init__(self, block):
        self.block = block

    def add_to_mbs(self, mbs):
        import exudyn.itemInterface as eii

        from pistonslap.fe_block.block import FlexibleBlockHandles

        rm = self.block.reduced()
        m = len(rm.mode_hz)
        nodes, markers = [], {}
        for key, ref in zip(rm.patch_keys, rm.patch_positions):
            nd = mbs.AddNode(eii.NodePoint(referenceCoordinates=list(map(float, ref))))
            nodes.append(nd)
            markers[tuple(key)] = (mbs.AddMarker(eii.MarkerNodePosition(nodeNumber=nd)), np.array(ref, float))
        modal = mbs.AddNode(eii.NodeGenericODE2(referenceCoordinates=[0.0] * m, initialCoordinates=[0.0] * m,
                                                initialCoordinates_t=[0.0] * m, numberOfODE2Coordinates=m))
        nodes.append(modal)
        n = rm.M.shape[0]
        zero = _mc(np.zeros((n, n)))
        self._jac = lambda *a: zero
        obj = mbs.AddObject(eii.ObjectGenericODE2(nodeNumbers=nodes, massMatrix=_mc(rm.M), stiffnessMatrix=_mc(rm.K),
                                                  dampingMatrix=_mc(self.block.damping_matrix()),
                                                  jacobianUserFunction=self._jac))
        return FlexibleBlockHandles(markers=markers, patch_nodes=nodes[:-1], modal_node=modal, object_number=obj,
                                    sensor_names=list(rm.sensor_names), sensor_rows=np.asarray(rm.sensor_rows),
                                    n_boundary=rm.n_boundary)


def two_way_costs(engine, block, fraction):
    from pistonslap.engine_model.model import CrankTrainModel, ModelOptions
    from pistonslap.engine_model.pressure import pressures
    from pistonslap.engine_model.simulate import default_step_s

    trace = pressures(engine, 2000.0, 80.0, n_cycles=1, seed=0)

    def run(blk, solver):
        def go():
            m = CrankTrainModel(engine, 2000.0, 80.0, trace, block=blk, step_s=default_step_s(25600.0),
                                options=ModelOptions(linear_solver=solver))
            c0 = time.process_time()
            raw = m.run(0.06 * fraction, accel_period_s=1 / 25600.0)
            cpu = time.process_time() - c0
            m.close()
            return raw, cpu
        (raw, cpu), split = _solve_with_timers(go)
        st = raw.solver_stats or {}
        parts = ", ".join(f"{k} {v:.0f}%" for k, v in split.items())
        return (f"wall {raw.wall_s / fraction:6.2f} s  cpu {cpu / fraction:6.2f} s per cycle; "
                f"Jacobians {st.get('jacobian_updates')}, Newton its {st.get('newton_iterations')}; {parts}")

    rm = block.reduced()
    print(f"[two-way] 2000 rpm, 80 N m, {fraction} cycle each; block {rm.M.shape[0]} coordinates "
          f"({rm.n_boundary} patch + {len(rm.mode_hz)} modes)")
    print(f"  rigid block, EXUdense (baseline)          {run(None, 'EXUdense')}")
    print(f"  dense CB matrices, EigenDense (default)   {run(block, 'EigenDense')}")
    print(f"  dense CB matrices, EXUdense               {run(block, 'EXUdense')}")
    print(f"  dense CB matrices, EigenSparse            {run(block, 'EigenSparse')}")
    print(f"  sparse CB matrices, EigenSparse           {run(SparseStorageBlock(block), 'EigenSparse')}")


def _pulse_system(n_modes, n_constraints, rows, seed=0):
    """Modal-diagonal block (n_modes, M = I) with patches tied by CoordinateVector constraints."""
    import exudyn as exu
    import exudyn.itemInterface as eii

    sc = exu.SystemContainer()
    mbs = sc.AddSystem()
    w = 2 * np.pi * np.linspace(1000.0, 50000.0, n_modes)
    diag = lambda d: _mc(np.diag(d))  # noqa: E731
    nd = mbs.AddNode(eii.NodeGenericODE2(referenceCoordinates=[0.0] * n_modes, initialCoordinates=[0.0] * n_modes,
                                         initialCoordinates_t=[0.0] * n_modes, numberOfODE2Coordinates=n_modes))
    zero = diag(np.zeros(n_modes))
    jac = lambda *a: zero  # noqa: E731
    mbs.AddObject(eii.ObjectGenericODE2(nodeNumbers=[nd], massMatrix=diag(np.ones(n_modes)),
                                        stiffnessMatrix=diag(w ** 2), dampingMatrix=diag(0.03 * w),
                                        jacobianUserFunction=jac))
    m_modal = mbs.AddMarker(eii.MarkerNodeCoordinates(nodeNumber=nd))
    rng = np.random.default_rng(seed)
    ground = mbs.AddNode(eii.NodePointGround())
    m_ground = mbs.AddMarker(eii.MarkerNodeCoordinate(nodeNumber=ground, coordinate=0))
    first = None
    for _ in range(n_constraints):
        p = mbs.AddNode(eii.NodePoint(referenceCoordinates=[0.0, 0.0, 0.0]))
        for j in range(rows, 3):  # directions without a tie are held by cheap coordinate constraints
            mk = mbs.AddMarker(eii.MarkerNodeCoordinate(nodeNumber=p, coordinate=j))
            mbs.AddObject(eii.ObjectConnectorCoordinate(markerNumbers=[m_ground, mk]))
        mbs.AddObject(eii.ObjectConnectorCoordinateVector(
            markerNumbers=[mbs.AddMarker(eii.MarkerNodeCoordinates(nodeNumber=p)), m_modal],
            scalingMarker0=np.eye(3)[:rows], scalingMarker1=-rng.normal(size=(rows, n_modes)),
            offset=[0.0] * rows))
        first = p if first is None else first
    mbs.AddLoad(eii.LoadForceVector(markerNumber=mbs.AddMarker(eii.MarkerNodePosition(nodeNumber=first)),
                                    loadVector=[1.0, 0.0, 0.0]))
    mbs.Assemble()
    return mbs, jac


def modal_constraint_costs(block, steps=500):
    import exudyn as exu

    def per_step(mbs, solver):
        ss = exu.SimulationSettings()
        ss.timeIntegration.numberOfSteps = steps
        ss.timeIntegration.endTime = steps / 204800.0
        ss.timeIntegration.verboseMode = 0
        ss.solution.file.write = False
        ss.linearSolver.solverType = getattr(exu.LinearSolverType, solver)
        t0 = time.perf_counter()
        exu.SolveDynamic(mbs, ss)
        return (time.perf_counter() - t0) / steps * 1e6

    rm = block.reduced()
    n, n_p = rm.M.shape[0], len(rm.patch_keys)
    sc = exu.SystemContainer()
    mbs = sc.AddSystem()
    h = block.add_to_mbs(mbs)
    mk, _ = h.patch_marker(*rm.patch_keys[0])
    import exudyn.itemInterface as eii
    mbs.AddLoad(eii.LoadForceVector(markerNumber=mk, loadVector=[1.0, 0.0, 0.0]))
    mbs.Assemble()
    print(f"[modal-diagonal] block alone, unit patch force, {steps} steps of 4.88 us, us per step:")
    print(f"  project's form ({n} coords, dense, EigenDense)                 {per_step(mbs, 'EigenDense'):7.0f}")
    for modes, cons, rows in ((n, n_p, 3), (n, n_p, 1), (n // 2, n_p, 3), (n, n_p // 4, 3)):
        mbs2, _keep = _pulse_system(modes, cons, rows)
        print(f"  modal-diagonal, {modes:3d} modes, {cons:2d} patch constraints x {rows} rows, EigenSparse "
              f"{per_step(mbs2, 'EigenSparse'):7.0f}")
    print("  (the constraints' reaction-force evaluation grows with rows x modes^2; in the engine the "
          "form also failed to converge at the first impacts)")


def _modal_response(rm, zeta, forces, fs_forces, fs_out=25600.0):
    """Sensor acceleration (m/s^2) of the reduced block under patch x forces (n_patch, n) in N."""
    from scipy import signal as sps

    f, phi = rm.eigen()
    w = 2 * np.pi * f
    srow = (np.asarray(rm.sensor_rows) @ phi)[0]
    g = phi[0:rm.n_boundary:3, :].T @ forces
    h = 1.0 / fs_forces
    acc = np.zeros(forces.shape[1])
    for j in range(len(w)):
        a = np.array([[0.0, 1.0], [-w[j] ** 2, -2 * zeta * w[j]]])
        c = np.array([[-w[j] ** 2, -2 * zeta * w[j]]])
        sysd = sps.cont2discrete((a, np.array([[0.0], [1.0]]), c, np.array([[1.0]])), h, method="foh")
        _, y, _ = sps.dlsim((*sysd[:4], h), g[j])
        acc += srow[j] * y[:, 0]
    return acc[::int(round(fs_forces / fs_out))]


class StaticCompliancePatches:
    """Rigid bore whose patches sit on the block's static x compliance (tiny mass)."""

    def __init__(self, block, mass_scale=0.01):
        self.block, self.mass_scale = block, mass_scale

    def add_to_mbs(self, mbs):
        import exudyn.itemInterface as eii

        from pistonslap.fe_block.block import FlexibleBlockHandles

        rm = self.block.reduced()
        nb = rm.n_boundary
        ix = np.arange(0, nb, 3)
        kx = np.linalg.inv(np.linalg.inv(rm.K[:nb, :nb])[np.ix_(ix, ix)])   # coupled static stiffness
        mx = np.diag(rm.M)[ix] * self.mass_scale
        K, M = np.zeros((nb, nb)), np.eye(nb) * mx.mean()
        K[np.ix_(ix, ix)] = kx
        M[ix, ix] = mx
        nodes, markers = [], {}
        for key, ref in zip(rm.patch_keys, rm.patch_positions):
            nd = mbs.AddNode(eii.NodePoint(referenceCoordinates=list(map(float, ref))))
            nodes.append(nd)
            markers[tuple(key)] = (mbs.AddMarker(eii.MarkerNodePosition(nodeNumber=nd)), np.array(ref, float))
        zero = np.zeros((nb, nb))
        self._jac = lambda *a: zero
        obj = mbs.AddObject(eii.ObjectGenericODE2(nodeNumbers=nodes, massMatrix=M, stiffnessMatrix=K,
                                                  dampingMatrix=zero, jacobianUserFunction=self._jac))
        h = FlexibleBlockHandles(markers=markers, patch_nodes=nodes, modal_node=nodes[0], object_number=obj,
                                 sensor_names=[], sensor_rows=np.zeros((0, nb)), n_boundary=nb)
        h.add_sensors = lambda mbs_, period: None
        h.accelerations = lambda mbs_: {}
        return h


def one_way_agreement(engine, block, speed_rpm=2000.0, load_Nm=80.0, factor=6.0):
    from pistonslap.engine_model.simulate import simulate
    from pistonslap.signal.envelope import bandpass, squared_envelope

    rm = block.reduced()
    zeta = block.config.damping.zeta
    eng = engine.with_clearance_factors([factor] + [1.0] * (engine.n_cylinders - 1))

    def forces(rec):
        rows = []
        for cyl, pt in (tuple(k) for k in rm.patch_keys):
            side = 1.0 if pt.endswith("major") else -1.0   # repulsive force pushes the wall outwards
            rows.append(side * (rec[f"film_force_{cyl}_{pt}"].data + rec[f"contact_force_{cyl}_{pt}"].data))
        return np.array(rows), rec[f"film_force_{rm.patch_keys[0][0]}_{rm.patch_keys[0][1]}"].fs

    def run(blk):
        c0 = time.process_time()
        rec = simulate(eng, speed_rpm, load_Nm, cycles=2, warmup_cycles=0, outputs="standard", block=blk)
        return rec, (time.process_time() - c0) / 2

    ref, cpu_ref = run(block)
    a_ref = ref["accel"].data
    env = lambda a: squared_envelope(bandpass(a, 25600.0, (400.0, 3200.0)))  # noqa: E731
    print(f"[one-way] {speed_rpm:.0f} rpm, {load_Nm:.0f} N m, cylinder 1 at {factor:g}x; second cycle compared "
          f"(two-way {cpu_ref:.1f} cpu s per cycle). Criterion: squared-envelope correlation >= 0.95, peak within 5%")
    variants = [("replay of the two-way model's own forces", ref, 0.0)]
    for label, blk in (("rigid-bore forces", None),
                       ("rigid bore on the patches' static compliance", StaticCompliancePatches(block))):
        rec, cpu = run(blk)
        variants.append((label, rec, cpu))
    for label, rec, cpu in variants:
        F, fs_f = forces(rec)
        acc = _modal_response(rm, zeta, F, fs_f)
        n = min(len(acc), len(a_ref))
        half = n // 2
        e0, e1 = env(a_ref)[half:n], env(acc)[half:n]
        corr = np.corrcoef(e0, e1)[0, 1]
        peak = e1.max() / e0.max()
        ok = "agrees" if corr >= 0.95 and abs(peak - 1) <= 0.05 else "FAILS"
        extra = f", engine {cpu:.2f} cpu s per cycle" if cpu else ""
        print(f"  {label:46s} corr {corr:5.3f}, peak ratio {peak:5.3f} -> {ok}{extra}")


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--block", default="3sfe_sweep")
    ap.add_argument("--fraction", type=float, default=0.1, help="fraction of an engine cycle per cost run")
    ap.add_argument("--skip-one-way", action="store_true")
    args = ap.parse_args(argv)

    from pistonslap.engine_model.engine import load_engine
    from pistonslap.fe_block.block import FlexibleBlock

    engine = load_engine()
    block = FlexibleBlock.for_engine(args.block, engine)
    two_way_costs(engine, block, args.fraction)
    modal_constraint_costs(block)
    if not args.skip_one_way:
        one_way_agreement(engine, block)


if __name__ == "__main__":
    main()
