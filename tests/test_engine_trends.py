"""Peak impact force grows with clearance and with load (cylinder 1 alone, 2000 rpm).

"Peak impact force" = the largest skirt-point force (film + Hertz contact)
over the cycle after warm-up. One cylinder is enough: the cylinders do not
interact with a rigid block and a prescribed crank speed.
"""
import numpy as np

from pistonslap.engine_model import default_engine, simulate
from pistonslap.engine_model.model import ModelOptions, PATCH_POINTS


def peak_impact(engine, load, rpm=2000.0):
    rec = simulate(engine, rpm, load, cycles=1, warmup_cycles=1, options=ModelOptions(cylinders=(1,)))
    return max((rec[f"film_force_1_{p}"].data + rec[f"contact_force_1_{p}"].data).max() for p in PATCH_POINTS)


def test_peak_impact_grows_with_clearance():
    eng = default_engine()
    peaks = [peak_impact(eng.with_clearance_factors([f, 1, 1, 1]), 80.0) for f in (1.0, 3.0, 6.0)]
    print("peak impact at 1x/3x/6x clearance:", np.round(peaks))
    assert peaks[0] < peaks[1] < peaks[2]
    assert peaks[2] > 2.0 * peaks[0]          # a worn bore slaps much harder, not marginally


def test_peak_impact_grows_with_load():
    eng = default_engine()
    peaks = [peak_impact(eng, load) for load in (50.0, 80.0, 110.0)]
    print("peak impact at 50/80/110 N m:", np.round(peaks))
    assert peaks[0] < peaks[1] < peaks[2]
