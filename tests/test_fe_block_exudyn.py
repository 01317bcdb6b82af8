"""The reduced block inside Exudyn: patch markers, two-way coupling, sensors, cache, rigid twin."""
import time

import numpy as np
import pytest

exu = pytest.importorskip("exudyn")
pytest.importorskip("ngsolve")
import exudyn.itemInterface as eii  # noqa: E402

from pistonslap.config import ConfigError  # noqa: E402
from pistonslap.fe_block.block import FlexibleBlock  # noqa: E402
from pistonslap.fe_block.config import BlockConfig, BlockGeometry, BlockMesh, Damping  # noqa: E402
from pistonslap.fe_block.frf import accelerance, patch_force_vector  # noqa: E402
from pistonslap.fe_block.interface import PATCH_POINTS, BlockHandles, RigidBlock  # noqa: E402

CFG = BlockConfig(name="test1", mesh=BlockMesh(maxh=0.06, maxh_bore=0.03, maxh_sensor=0.03, grading=0.8),
                  damping=Damping(model="modal", zeta=0.03))
KW = dict(bore=0.086, cylinder_spacing=0.096, n_cylinders=1, patch_heights_m=(0.2, 0.16))


@pytest.fixture(scope="module")
def block():
    # the user's block cache ($PISTONSLAP_CACHE or ~/.cache/pistonslap): later sessions hit it
    b = FlexibleBlock(CFG, **KW)
    b.reduced()
    return b


def _settings(T, h):
    s = exu.SimulationSettings()
    s.timeIntegration.endTime = T
    s.timeIntegration.numberOfSteps = int(round(T / h))
    s.timeIntegration.verboseMode = 0
    s.solution.file.write = False
    s.solution.sensors.writePeriod = h
    return s


def test_cache_second_load_is_fast_and_equal(block):
    assert block.last_load["source"] in ("built", "cache") and block.cache_path.is_file()
    t0 = time.perf_counter()
    again = FlexibleBlock(CFG, **KW)
    rm = again.reduced()
    assert time.perf_counter() - t0 < 1.0 and again.last_load["source"] == "cache"
    assert np.array_equal(rm.K, block.reduced().K) and np.array_equal(rm.M, block.reduced().M)
    thicker = BlockConfig(name="test1", mesh=CFG.mesh, geometry=BlockGeometry(side_wall_thickness=0.007))
    assert FlexibleBlock(thicker, **KW).cache_path != again.cache_path


def test_static_patch_load_gives_reduced_compliance(block):
    SC = exu.SystemContainer()
    mbs = SC.AddSystem()
    h = block.add_to_mbs(mbs)
    assert isinstance(h, BlockHandles)
    mk, ref = h.patch_marker(1, "top_major")
    assert np.allclose(ref, [0.043, 0.2, 0.0])
    mbs.AddLoad(eii.LoadForceVector(markerNumber=mk, loadVector=[1000.0, 0, 0]))
    mbs.Assemble()
    s = exu.SimulationSettings()
    s.solution.file.write = False
    mbs.SolveStatic(s)
    rm = block.reduced()
    u_ref = np.linalg.solve(rm.K, 1000.0 * patch_force_vector(rm, 1, "top_major"))
    u = mbs.GetNodeOutput(h.patch_nodes[0], exu.OutputVariableType.Displacement)
    assert np.allclose(u, u_ref[:3], rtol=1e-8, atol=1e-14)
    assert u[0] > 0  # pushed outward, the wall gives way


def test_harmonic_patch_force_matches_frf_at_sensor(block):
    """Steady-state sensor acceleration in Exudyn = |accelerance| * force amplitude."""
    f0, F0, h = 1500.0, 100.0, 1 / (16 * 1500.0)
    SC = exu.SystemContainer()
    mbs = SC.AddSystem()
    hd = block.add_to_mbs(mbs)
    mk, _ = hd.patch_marker(1, "bottom_major")
    mbs.AddLoad(eii.LoadForceVector(markerNumber=mk, loadVector=[0, 0, 0],
                                    loadVectorUserFunction=lambda mbs, t, load: [F0 * np.sin(2 * np.pi * f0 * t), 0, 0]))
    hd.add_sensors(mbs, h)
    mbs.Assemble()
    s = _settings(0.06, h / 4)
    s.timeIntegration.generalizedAlpha.spectralRadius = 1.0  # no numerical damping for this check
    mbs.SolveDynamic(s)
    a = hd.accelerations(mbs)["accel"]
    assert len(a) == pytest.approx(0.06 / h + 1, abs=2)
    tail = a[-int(0.005 / h):]
    rm = block.reduced()
    A = accelerance(rm.M, rm.K, block.damping_matrix(), patch_force_vector(rm, 1, "bottom_major")[:, None],
                    rm.sensor_rows, [f0])[0, 0, 0]
    assert np.max(np.abs(tail)) == pytest.approx(abs(A) * F0, rel=0.03)


def test_two_way_contact_mass_bounces_on_flexible_patch(block):
    """A mass pressed onto a patch by a Hertz spring: the block moves and the wall gives way."""
    SC = exu.SystemContainer()
    mbs = SC.AddSystem()
    hd = block.add_to_mbs(mbs)
    mk, ref = hd.patch_marker(1, "top_minor")
    n = mbs.AddNode(eii.NodePoint(referenceCoordinates=list(ref + [2e-5, 0, 0])))
    mbs.AddObject(eii.MassPoint(mass=0.4, nodeNumber=n))
    mp_ = mbs.AddMarker(eii.MarkerNodePosition(nodeNumber=n))
    gnd = mbs.AddObject(eii.ObjectGround())
    mg = mbs.AddMarker(eii.MarkerBodyPosition(bodyNumber=gnd, localPosition=list(ref + [2e-5, 0, 0])))
    mbs.AddObject(eii.ObjectConnectorCartesianSpringDamper(markerNumbers=[mg, mp_], stiffness=[0, 1e5, 1e5],
                                                           damping=[0, 10, 10]))

    def hertz(mbs, t, i, u, v, k, d, offset):
        pen = -u[0]  # minor wall: the piston is at larger x than the wall
        return [-(k[0] * pen ** 1.5 if pen > 0 else 0.0), 0.0, 0.0]

    mbs.AddObject(eii.ObjectConnectorCartesianSpringDamper(markerNumbers=[mk, mp_], stiffness=[1e11, 0, 0],
                                                           damping=[0, 0, 0], springForceUserFunction=hertz))
    mbs.AddLoad(eii.LoadForceVector(markerNumber=mp_, loadVector=[-500.0, 0, 0]))
    hd.add_sensors(mbs, 1 / 25600)
    mbs.Assemble()
    mbs.SolveDynamic(_settings(0.01, 1 / 102400))
    acc = hd.accelerations(mbs)["accel"]
    assert np.all(np.isfinite(acc)) and np.max(np.abs(acc)) > 1.0
    u_wall = mbs.GetNodeOutput(hd.patch_nodes[2], exu.OutputVariableType.Displacement)
    assert u_wall[0] < 0  # the minor wall is pushed outward (-x) by the piston


def test_rigid_block_same_contract():
    SC = exu.SystemContainer()
    mbs = SC.AddSystem()
    h = RigidBlock(0.086, 0.096, 4, (0.2, 0.16)).add_to_mbs(mbs)
    assert isinstance(h, BlockHandles)
    for cyl in (1, 4):
        for p in PATCH_POINTS:
            m, ref = h.patch_marker(cyl, p)
            assert ref[0] == pytest.approx(0.043 if p.endswith("major") else -0.043)
            assert ref[2] == pytest.approx(0.096 * (cyl - 1))
            assert ref[1] == pytest.approx(0.2 if p.startswith("top") else 0.16)
    h.add_sensors(mbs, 1 / 25600)
    assert h.accelerations(mbs) == {}
    with pytest.raises(ConfigError):
        h.patch_marker(5, "top_major")
    with pytest.raises(ConfigError):
        h.patch_marker(1, "middle")
    with pytest.raises(ConfigError):
        RigidBlock(0.086, 0.096, 4, (0.1, 0.2))
