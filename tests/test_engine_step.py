"""Time-step convergence of the peak impact force, and why the default step is what it is.

Default: 8 solver steps per 25.6 kHz output sample (4.88 us). Halving it
changes the peak impact force by <= 2% (measured 0.3-1.2%); doubling it (the
4-steps-per-sample choice) changes the peak liner force by 15-20%, so the
default is the coarsest step of the form 1/(k fs) that resolves the impacts.
"""
import numpy as np
import pytest

from pistonslap.engine_model import default_engine, simulate
from pistonslap.engine_model.model import ModelOptions, PATCH_POINTS
from pistonslap.engine_model.simulate import default_step_s

FS = 25600.0


def peaks(factor, load, step_s):
    eng = default_engine().with_clearance_factors([factor, 1, 1, 1])
    rec = simulate(eng, 2000.0, load, cycles=1, warmup_cycles=1, step_s=step_s,
                   options=ModelOptions(cylinders=(1,)))
    point = max((rec[f"film_force_1_{p}"].data + rec[f"contact_force_1_{p}"].data).max() for p in PATCH_POINTS)
    return point, np.abs(rec["liner_force_1"].data).max()


@pytest.mark.parametrize("factor,load", [(1.0, 80.0), (6.0, 110.0)])
def test_halving_the_default_step_changes_peak_impact_by_at_most_2pct(factor, load):
    h = default_step_s(FS)
    assert h == pytest.approx(1 / 204800)
    p1, l1 = peaks(factor, load, h)
    p2, l2 = peaks(factor, load, h / 2)
    print(f"{factor}x {load} N m: point peak {p1:.0f} -> {p2:.0f} N ({100 * (p2 / p1 - 1):+.2f}%), "
          f"liner peak {l1:.0f} -> {l2:.0f} N ({100 * (l2 / l1 - 1):+.2f}%)")
    assert abs(p2 / p1 - 1) <= 0.02
    assert abs(l2 / l1 - 1) <= 0.02


def test_doubling_the_default_step_is_not_converged():
    h = default_step_s(FS)
    p1, l1 = peaks(1.0, 80.0, h)
    p0, l0 = peaks(1.0, 80.0, 2 * h)
    print(f"1x 80 N m: liner peak {l0:.0f} (2h) vs {l1:.0f} N (h)")
    assert abs(l0 / l1 - 1) > 0.05
