"""The engine model drives a non-rigid block through the BlockHandles interface.

The block here is a small real Exudyn model (a 10 kg mass on a lateral
spring, Tan & Ripin's lumped block: 1.9 MN/m), not a stand-in for Exudyn:
it checks that the skirt forces reach the block at the patch markers via the
Cartesian connectors, that the moving wall enters the gaps, and that the
block's accelerations come back as the ``accel`` channel.
"""
import numpy as np

from pistonslap.engine_model import default_engine, simulate
from pistonslap.engine_model.model import ModelOptions, PATCH_POINTS
from pistonslap.fe_block.interface import patch_reference_position

MASS, STIFF, DAMP = 10.0, 1.9e6, 400.0


class SprungBlock:
    def __init__(self, engine, patch_heights_m):
        self.engine, self.heights = engine, patch_heights_m

    def add_to_mbs(self, mbs):
        import exudyn.itemInterface as eii
        ground = mbs.AddObject(eii.ObjectGround())
        node = mbs.AddNode(eii.NodePoint(referenceCoordinates=[0.0, 0.0, 0.0]))
        body = mbs.AddObject(eii.MassPoint(nodeNumber=node, mass=MASS))
        m0 = mbs.AddMarker(eii.MarkerBodyPosition(bodyNumber=ground, localPosition=[0, 0, 0]))
        m1 = mbs.AddMarker(eii.MarkerBodyPosition(bodyNumber=body, localPosition=[0, 0, 0]))
        mbs.AddObject(eii.ObjectConnectorCartesianSpringDamper(markerNumbers=[m0, m1],
                                                               stiffness=[STIFF] * 3, damping=[DAMP] * 3))
        return SprungHandles(self, mbs, body, node)


class SprungHandles:
    def __init__(self, block, mbs, body, node):
        import exudyn.itemInterface as eii
        self.node, self.markers, self.sensor, self.every = node, {}, None, 1
        e = block.engine
        for c in range(1, e.n_cylinders + 1):
            for pt in PATCH_POINTS:
                ref = patch_reference_position(c, pt, bore=e.bore, cylinder_spacing=e.cylinder_spacing,
                                               patch_heights_m=block.heights)
                self.markers[(c, pt)] = (mbs.AddMarker(eii.MarkerBodyPosition(bodyNumber=body,
                                                                              localPosition=ref.tolist())), ref)

    def patch_marker(self, cyl, point):
        m, ref = self.markers[(cyl, point)]
        return m, ref.copy()

    def add_sensors(self, mbs, write_period_s):
        import exudyn as exu
        import exudyn.itemInterface as eii
        self.sensor = mbs.AddSensor(eii.SensorNode(nodeNumber=self.node, storeInternal=True,
                                                   outputVariableType=exu.OutputVariableType.Acceleration))
        self.period = write_period_s

    def accelerations(self, mbs):
        d = np.asarray(mbs.GetSensorStoredData(self.sensor))
        every = int(round(self.period / np.median(np.diff(d[:, 0]))))
        return {"accel": d[::every, 1].copy()}


def test_forces_reach_a_moving_block_and_accelerations_come_back():
    from pistonslap.engine_model.kinematics import skirt_heights_at_tdc
    eng = default_engine().with_clearance_factors([3, 1, 1, 1])
    block = SprungBlock(eng, skirt_heights_at_tdc(eng))
    rec = simulate(eng, 2000.0, 80.0, cycles=1, warmup_cycles=1, block=block,
                   options=ModelOptions(cylinders=(1,)))
    assert rec.truth["solver"]["skirt_elements"] == "connectors"
    acc = rec["accel"]
    assert acc.fs == 25600.0 and acc.unit == "m/s^2" and acc.data.size == rec["tacho"].data.size
    # Newton on the block: m a = (force of the piston on the liner) - spring - damper; the
    # spring/damper part is slow, so the sharp part of m a must be the liner force
    lf = rec["liner_force_1"]
    lf_fs = lf.data.reshape(-1, int(lf.fs / acc.fs)).mean(axis=1)
    hp = lambda x: x - np.convolve(x, np.ones(25) / 25, mode="same")
    sel = slice(30, -30)
    corr = np.corrcoef(hp(MASS * acc.data)[sel], hp(lf_fs)[sel])[0, 1]
    print(f"corr(m a, liner force) = {corr:.3f}")
    assert corr > 0.7, corr
    # the strongest block response follows the firing slap (on the major side: +x)
    ang = np.arange(acc.data.size) / acc.fs * 12000.0
    i = int(np.argmax(np.abs(hp(acc.data))))
    print(f"largest block response at {ang[i]:.1f} deg: {hp(acc.data)[i]:.1f} m/s^2")
    assert ang[i] < 40 and hp(acc.data)[i] > 0
