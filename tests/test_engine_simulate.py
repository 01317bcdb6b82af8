"""Whole-engine simulation at one seed operating point (2000 rpm, 80 N m, 1 cycle after warm-up).

Checks the slap mechanism the seed describes (section 2 and Fig. 17-18):
the piston leaves a wall where the side thrust changes sign near TDC and BDC
and slaps the opposite wall shortly after; the strongest impact follows
firing TDC by at most 20 deg. Also checks the recording the run produces.
"""
import numpy as np
import pytest

from pistonslap.engine_model import default_engine, simulate
from pistonslap.engine_model.model import PATCH_POINTS
from pistonslap.recording import Recording, read_truth

RPM, LOAD = 2000.0, 80.0


@pytest.fixture(scope="module")
def rec():
    return simulate(default_engine(), RPM, LOAD, cycles=1, warmup_cycles=1)


def _local_deg(rec, name, cyl):
    """Cylinder-local crank angle (deg, 0 = that cylinder's firing TDC) of each sample of channel ``name``."""
    ch = rec[name]
    ang = np.arange(ch.data.size) / ch.fs * RPM * 6.0
    return np.mod(ang - default_engine().firing_tdc_deg(cyl), 720.0)


def _side_contact(rec, cyl, side):
    return sum(rec[f"contact_force_{cyl}_{pt}"].data for pt in PATCH_POINTS if pt.endswith(side))


@pytest.mark.parametrize("cyl", [1, 2, 3, 4])
def test_side_thrust_changes_sign_at_tdc_and_bdc_and_slap_follows(rec, cyl):
    thrust = rec[f"side_thrust_{cyl}"].data
    loc = _local_deg(rec, f"side_thrust_{cyl}", cyl)
    flips = np.where(np.diff(np.sign(thrust)) != 0)[0]
    flip_deg = loc[flips]
    # every TDC and BDC (0, 180, 360, 540 deg) has a sign change of the side thrust
    for dead_centre in (0.0, 180.0, 360.0, 540.0):
        d = np.abs((flip_deg - dead_centre + 360.0) % 720.0 - 360.0)
        assert d.min() < 3.0, (cyl, dead_centre, flip_deg)
    # after each sign change the piston crosses and hits the wall the thrust now points to
    major, minor = _side_contact(rec, cyl, "major"), _side_contact(rec, cyl, "minor")
    n = thrust.size
    for i in flips:
        to_major = thrust[i + 1] > 0
        f = major if to_major else minor
        window = (np.arange(n) - i) % n < int(60.0 / (RPM * 6.0) * rec[f"side_thrust_{cyl}"].fs)
        onset = window & (f > 0) & (np.roll(f, 1) == 0)
        already = f[i] > 0     # (the thrust may flip back while still on that wall)
        assert onset.any() or already, (cyl, loc[i], "no impact on the", "major" if to_major else "minor")
    # impacts near TDC/BDC: contact arrives on the new wall within 45 deg after each dead centre
    for dead_centre, side in ((0.0, "major"), (180.0, "minor"), (360.0, "minor"), (540.0, "minor")):
        f = major if side == "major" else minor
        arrive = loc[(f > 0) & (np.roll(f, 1) == 0)]
        lag = (arrive - dead_centre) % 720.0
        assert (lag < 45.0).any(), (cyl, dead_centre, side, np.sort(arrive))


@pytest.mark.parametrize("cyl", [1, 2, 3, 4])
def test_strongest_impact_just_after_firing_tdc(rec, cyl):
    total = np.maximum(_side_contact(rec, cyl, "major"), _side_contact(rec, cyl, "minor"))
    loc = _local_deg(rec, f"contact_force_{cyl}_top_major", cyl)
    i = int(np.argmax(total))
    print(f"cylinder {cyl}: strongest impact {total[i]:.0f} N at {loc[i]:.1f} deg after firing TDC")
    assert 0.0 < loc[i] <= 20.0
    assert _side_contact(rec, cyl, "major")[i] > 0        # on the major thrust side (Fig. 17)
    # the piston is then at the major-side wall: lateral displacement ~ + clearance
    x = rec[f"piston_x_{cyl}"].data
    c = default_engine().radial_clearance(cyl)
    assert 0.7 * c < x.max() < 1.5 * c and -1.5 * c < x.min() < -0.7 * c


def test_recording_channels_and_truth(rec, tmp_path):
    eng = default_engine()
    n = int(round(120.0 / RPM * 25600))
    for name in ["tacho", "crank_angle", "pressure_1", "pressure_4", "piston_x_3", "piston_tilt_2"]:
        assert rec[name].data.size == n and rec[name].fs == 25600.0
    assert rec["side_thrust_1"].fs == 8 * 25600.0          # forces at the solver rate
    assert rec["contact_force_2_bottom_minor"].cylinder == 2
    assert rec["contact_force_2_bottom_minor"].location == "bottom_minor"
    assert rec["pressure_3"].unit == "Pa" and rec["tacho"].unit == "V"
    # tacho: one rising edge per revolution, at cylinder-1 TDC (crank 0 and 360 deg)
    t = rec["tacho"].data
    rises = np.where((t[1:] > 2.5) & (t[:-1] <= 2.5))[0] + 1
    ang = rec["crank_angle"].data
    assert t[0] > 2.5 and ang[0] == 0.0
    assert len(rises) == 1 and abs(ang[rises[0]] - 360.0) < 0.5
    # cylinder 1 pressure peaks just after its firing TDC; cylinder 3 fires 180 deg later
    p1, p3 = rec["pressure_1"].data, rec["pressure_3"].data
    assert 0 < ang[np.argmax(p1)] < 30 and 180 < ang[np.argmax(p3)] < 210
    # liner force = sum of the point forces with their wall's sign
    lf = rec["liner_force_1"].data
    s = sum((rec[f"film_force_1_{p}"].data + rec[f"contact_force_1_{p}"].data) * (1 if p.endswith("major") else -1)
            for p in PATCH_POINTS)
    np.testing.assert_allclose(lf, s, atol=1e-6)
    path = rec.write(tmp_path / "case.h5")
    back = Recording.read(path)
    assert set(back.channels) == set(rec.channels)
    truth = read_truth(path)
    assert truth["clearance_m"]["1"] == pytest.approx(eng.radial_clearance(1))
    assert truth["engine"]["bore"] == eng.bore and truth["speed_rpm"] == RPM
    assert truth["solver"]["step_s"] == pytest.approx(1 / 204800)


def test_plot_case_writes_the_case_plots(rec, tmp_path):
    from pistonslap.engine_model.plots import plot_case
    paths = plot_case(rec, tmp_path / "plots")
    assert [p.name for p in paths] == ["forces.png", "lateral.png", "pressures.png", "side_thrust.png"]
    for p in paths:
        assert p.stat().st_size > 10_000 and p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
