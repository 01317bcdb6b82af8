"""The flexible block coupled two-way to the engine model (slow: builds/loads the 4-cyl block)."""
import numpy as np
import pytest

pytest.importorskip("ngsolve")
pytest.importorskip("exudyn")


@pytest.mark.slow
def test_coupled_engine_slap_bursts_at_sensor():
    """Slap bursts at the block sensor: strongest after the faulty cylinder's firing TDC,
    growing with its clearance (cylinder 3 at 1x and 6x the normal clearance)."""
    from scipy.signal import butter, hilbert, sosfiltfilt

    from pistonslap.config import replace_path
    from pistonslap.engine_model.engine import load_engine
    from pistonslap.engine_model.simulate import simulate
    from pistonslap.fe_block.block import FlexibleBlock

    engine = load_engine()
    block = FlexibleBlock.for_engine("3sfe_coarse", engine)
    faulty = 3
    tdc = engine.firing_tdc_deg(faulty)
    energy = {}
    for factor in (1.0, 6.0):
        factors = [1.0] * engine.n_cylinders
        factors[faulty - 1] = factor
        eng = replace_path(engine, "clearance.factors", factors)
        rec = simulate(eng, 2000.0, 80.0, cycles=1, warmup_cycles=0, outputs="minimal", block=block)
        a, fs = rec["accel"].data, rec["accel"].fs
        crank = rec["crank_angle"].data
        sos = butter(4, [1000.0, 8000.0], btype="bandpass", fs=fs, output="sos")
        env = np.abs(hilbert(sosfiltfilt(sos, a))) ** 2
        per_cyl = {}
        for c in range(1, engine.n_cylinders + 1):
            t0 = engine.firing_tdc_deg(c)
            sel = ((crank - t0) % 720.0) < 90.0
            per_cyl[c] = env[sel].mean()
        energy[factor] = per_cyl
    worn = energy[6.0]
    assert max(worn, key=worn.get) == faulty
    assert energy[1.0][faulty] < energy[6.0][faulty]
    print({f: {c: f'{v:.3g}' for c, v in e.items()} for f, e in energy.items()})
    assert tdc == pytest.approx(engine.firing_tdc_deg(faulty))
