"""The Exudyn crank train: crankshaft + flywheel, con rods, pistons with secondary motion, skirt forces.

Planar (x-y) rigid bodies per cylinder; all cylinders share the crank, their
throws set by the firing order. The planar mechanisms overlap in the x-y
plane (they never touch each other); the block's patch markers carry each
cylinder's real z, and only x components of the skirt forces are used, so
the forces reach the block at their real points.

Bodies and joints (per cylinder i):

* crank: one ``ObjectRotationalMass1D`` about the fixed crank axis (1
  coordinate, the cylinder-1 crank angle), crank + flywheel inertia. Speed
  prescribed (``ObjectConnectorCoordinate`` at velocity level) or driven: gas
  torque against a dynamometer torque ``-(load + friction) - K (w - w0)``.
* con rod: 2D rigid body, ``ObjectJointRevolute2D`` at crank pin and piston pin.
* piston: 2D rigid body at its centre of gravity with lateral translation x,
  axial y and tilt phi about z; the pin sits ``pin_offset`` towards +x.
  Optional pin friction: a regularised Coulomb torque between rod and piston
  rotations, ``mu r_pin |F_pin|`` with the pin force of the previous step.
* four skirt points (top/bottom x major/minor) with the force law of
  :mod:`.forces`, compiled (Exudyn symbolic) or plain Python, as either
  - ``connectors``: an ``ObjectConnectorCartesianSpringDamper`` from the skirt
    point to the block's patch marker (exact tilt kinematics; needed for a
    flexible block, whose patch markers move), or
  - ``coordinate`` (default for the rigid block, faster): one
    ``ObjectConnectorCoordinateSpringDamperExt`` per skirt line (top, bottom)
    on the piston's x and tilt coordinates carrying both the major and the
    minor point (gaps c -/+ (x - l_y phi), small-tilt kinematics; differs
    from exact by l_x phi^2/2, i.e. < 2% in peak forces up to 6x clearance).
* gas force ``(p - p_crankcase) A`` along -y at the crown centre, updated
  every step from the pressure trace at the crank angle of the step's end.

Solver: implicit generalized-alpha (spectral radius 0.9), modified Newton
with relative tolerance 1e-5 and a Jacobian update whenever an iteration
contracts the residual by less than 0.02 (Exudyn's defaults 1e-8 / 0.5 take
~6.8 Newton iterations per step with stale Jacobians instead of ~2.9; the
lateral motion then differs by 0.02 um at normal clearance (2.4 um in the
bouncing of a 6x-worn bore), side thrust by < 10 N, peak forces by < 0.7%).
Near-massless bodies (the ``rod="lumped"`` check) need 1e-8 for accurate
constraint forces.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..config import ConfigError, check_choice, check_positive, check_range
from .forces import (ForceLawParams, python_connector_function, python_pair_function, skirt_force,
                     symbolic_connector_function, symbolic_pair_function)
from .kinematics import skirt_heights_at_tdc, slider_state

PATCH_POINTS = ("top_major", "bottom_major", "top_minor", "bottom_minor")
CRANKCASE_PRESSURE_PA = 1.0e5   #: Pa, pressure under the piston
#: rad/s, relative rotation rate over which the pin's Coulomb friction is regularised
PIN_FRICTION_OMEGA_EPS = 0.5


@dataclass(frozen=True)
class ModelOptions:
    """How the Exudyn model is built (the engine's physics lives in :class:`Engine`).

    force_law : "symbolic" (compiled Exudyn symbolic user function) or "python"
    secondary_motion : False locks piston lateral motion and tilt (Eq. 1 check)
    rod : "real" (rod mass and inertia as given) or "lumped" (seed's Eq. 1
        assumption: 1/3 of the rod mass on the piston, the rest on the crank pin,
        rod body itself nearly massless)
    cylinders : subset of cylinders to model (1-based); None = all
    speed_mode : None = ``engine.crank.speed_mode``; "prescribed" or "driven"
    skirt_elements : "connectors" (one CartesianSpringDamper per skirt point to the
        block's patch marker; exact tilt kinematics; needed for a flexible
        block), "coordinate" (one coordinate spring-damper per skirt line, top
        and bottom, each carrying its major and minor point, on the piston's
        x and tilt coordinates, small-tilt kinematics; rigid block only,
        cheaper), "auto" = coordinate for a rigid block
    newton_relative_tolerance, newton_contractivity : modified-Newton settings
        (a Jacobian update is forced when an iteration contracts the residual
        less than ``newton_contractivity``; see the benchmark for the costs)
    spectral_radius : generalized-alpha spectral radius
    linear_solver : "auto" (EXUdense for the small rigid-block system, EigenDense
        once a flexible block adds its dense reduced matrices: measured 3.7x
        faster there), "EXUdense", "EigenDense" or "EigenSparse"
    """
    force_law: str = "symbolic"
    secondary_motion: bool = True
    rod: str = "real"
    cylinders: tuple[int, ...] | None = None
    speed_mode: str | None = None
    skirt_elements: str = "auto"
    newton_relative_tolerance: float = 1e-5
    newton_contractivity: float = 0.02
    spectral_radius: float = 0.9
    linear_solver: str = "auto"

    def __post_init__(self):
        check_choice("linear_solver", self.linear_solver, ("auto", "EXUdense", "EigenDense", "EigenSparse"))
        check_choice("force_law", self.force_law, ("symbolic", "python"))
        check_choice("rod", self.rod, ("real", "lumped"))
        if self.speed_mode is not None:
            check_choice("speed_mode", self.speed_mode, ("prescribed", "driven"))
        check_choice("skirt_elements", self.skirt_elements, ("auto", "connectors", "coordinate"))
        check_positive("newton_relative_tolerance", self.newton_relative_tolerance)
        check_range("newton_contractivity", self.newton_contractivity, 0, 1, lo_open=True, hi_open=True)


@dataclass
class RawResult:
    """Solver-rate results (the initial state, then one sample at the end of every step).

    All arrays have shape (n,) unless noted; dict keys are cylinder numbers or
    (cylinder, point) with point in :data:`PATCH_POINTS`.
    """
    t: np.ndarray                       #: s
    crank_deg: np.ndarray               #: deg, cylinder-1 crank angle, unwrapped (0 = firing TDC)
    crank_speed: np.ndarray             #: rad/s
    cylinders: tuple[int, ...]
    piston_x: dict                      #: m, lateral displacement of the piston axis at pin height
    piston_y: dict                      #: m, pin height above the crank axis
    piston_tilt: dict                   #: rad, positive counter-clockwise about +z
    side_thrust: dict                   #: N, lateral force of the rod on the piston, +x = major
    gas_force: dict                     #: N
    gap: dict                           #: m, skirt point to wall (negative = overlap)
    gap_rate: dict                      #: m/s
    film: dict                          #: N, repulsive film force at each point
    contact: dict                       #: N, repulsive Hertz force at each point
    step_s: float
    wall_s: float                       #: wall seconds spent in the solver
    accelerations: dict = field(default_factory=dict)   #: name -> (m,) m/s^2 at accel_period_s
    accel_period_s: float | None = None
    solver_stats: dict = field(default_factory=dict)

    def liner_force(self, cyl: int) -> np.ndarray:
        """N, net lateral force of the piston on liner ``cyl`` (+x = towards the major side)."""
        tot = 0.0
        for pt in PATCH_POINTS:
            f = self.film[(cyl, pt)] + self.contact[(cyl, pt)]
            tot = tot + (f if pt.endswith("major") else -f)
        return tot

    def point_force(self, cyl: int, point: str) -> np.ndarray:
        return self.film[(cyl, point)] + self.contact[(cyl, point)]


class CrankTrainModel:
    """Build and run the Exudyn model of one operating point.

    Parameters
    ----------
    engine : Engine
    speed_rpm, load_Nm : float
        Mean speed and brake torque (the latter only loads a driven crank;
        the pressures already follow it).
    pressure : PressureTrace
        From :func:`pistonslap.engine_model.pressure.pressures` (absolute Pa
        per cylinder in cylinder-1 crank angle); cycle k of the run uses its
        cycle ``k % n_cycles``.
    block : object with ``add_to_mbs(mbs) -> BlockHandles``; None = rigid
    step_s : float, solver step (s)
    options : ModelOptions
    """

    def __init__(self, engine, speed_rpm: float, load_Nm: float, pressure, *, block=None,
                 step_s: float, options: ModelOptions = ModelOptions()):
        import exudyn as exu
        import exudyn.itemInterface as eii
        check_positive("speed_rpm", speed_rpm)
        check_positive("step_s", step_s)
        self.engine = engine
        self.speed_rpm = float(speed_rpm)
        self.load_Nm = float(load_Nm)
        self.pressure = pressure
        self.step_s = float(step_s)
        self.options = options
        self.omega = self.speed_rpm * math.pi / 30.0
        cyls = tuple(options.cylinders) if options.cylinders else tuple(range(1, engine.n_cylinders + 1))
        for c in cyls:
            if not 1 <= c <= engine.n_cylinders:
                raise ConfigError("cylinders", list(cyls), f"cylinder numbers 1..{engine.n_cylinders}")
        self.cylinders = cyls
        self.speed_mode = options.speed_mode or engine.crank.speed_mode
        self.law = ForceLawParams.from_engine(engine)
        self.patch_heights_m = skirt_heights_at_tdc(engine)
        if block is None:
            from ..fe_block.interface import RigidBlock
            block = RigidBlock.from_engine(engine, self.patch_heights_m)
        self.block = block

        from ..fe_block.interface import RigidBlock
        elements = options.skirt_elements
        if elements == "auto":
            elements = "coordinate" if isinstance(block, RigidBlock) else "connectors"
        if elements == "coordinate" and not isinstance(block, RigidBlock):
            raise ConfigError("skirt_elements", elements, "'connectors' for a non-rigid block")
        self.skirt_elements = elements
        self._exu, self._eii = exu, eii
        self.SC = exu.SystemContainer()
        self.mbs = self.SC.AddSystem()
        self._keep = []          # symbolic functions must outlive the solve
        self._build()

    # -- construction ---------------------------------------------------------
    def _build(self):
        eii, mbs, eng = self._eii, self.mbs, self.engine
        R, l = eng.crank_radius, eng.conrod.length
        e = eng.piston.pin_offset
        w = self.omega
        rod_mass, rod_inertia, a_cg = eng.conrod.mass, eng.conrod.inertia, eng.conrod.cg_from_big_end
        piston_mass = eng.piston.total_mass
        crank_inertia = eng.crank.inertia
        if self.options.rod == "lumped":
            # seed's Eq. 1: 1/3 rod on the piston; the rest rotates with the crank pin
            piston_mass += rod_mass / 3.0
            crank_inertia += 2.0 / 3.0 * rod_mass * R * R
            rod_mass, rod_inertia = 1e-6 * rod_mass, 1e-9 * rod_inertia

        self.handles = self.block.add_to_mbs(mbs)
        nGround = mbs.AddNode(eii.NodePointGround(referenceCoordinates=[0, 0, 0]))
        mGroundCoord = mbs.AddMarker(eii.MarkerNodeCoordinate(nodeNumber=nGround, coordinate=0))

        # crank: a 1-coordinate rotor about the fixed crank axis (nothing to constrain);
        # its coordinate is the cylinder-1 crank angle (rad)
        nCrank = mbs.AddNode(eii.Node1D(referenceCoordinates=[0.0], initialVelocities=[w]))
        oCrank = mbs.AddObject(eii.ObjectRotationalMass1D(nodeNumber=nCrank, inertia=crank_inertia,
                                                          referencePosition=[0, 0, 0]))
        mCrankAngle = mbs.AddMarker(eii.MarkerNodeCoordinate(nodeNumber=nCrank, coordinate=0))
        if self.speed_mode == "prescribed":
            mbs.AddObject(eii.ObjectConnectorCoordinate(markerNumbers=[mGroundCoord, mCrankAngle],
                                                        velocityLevel=True, offset=w))
        else:
            # dynamometer: proportional speed governor plus the brake and friction torque
            mbs.AddObject(eii.ObjectConnectorCoordinateSpringDamperExt(
                markerNumbers=[mGroundCoord, mCrankAngle],
                damping=eng.crank.governor_gain, velocityOffset=w))
            # the pressures were solved for brake torque = indicated - friction (fmep),
            # so this torque balances the mean gas torque; only the modelled cylinders' share
            fmep = getattr(self.pressure, "fmep_Pa", eng.combustion.fmep_Pa)
            friction_torque = fmep * eng.displacement / (4.0 * math.pi)
            share = len(self.cylinders) / eng.n_cylinders
            mbs.AddLoad(eii.LoadCoordinate(markerNumber=mCrankAngle,
                                           load=-(self.load_Nm + friction_torque) * share))
        self.nCrank = nCrank

        symbolic = self.options.force_law == "symbolic"
        if self.skirt_elements == "connectors":
            force_uf = (symbolic_connector_function(mbs, self.law) if symbolic
                        else python_connector_function(self.law))
        else:
            force_uf = (symbolic_pair_function(mbs, self.law) if symbolic
                        else python_pair_function(self.law))
        self._keep.append(force_uf)

        self.nPiston, self.oPinJoint, self.lGas, self.connectors = {}, {}, {}, {}
        self.pin_friction = {}
        ch = eng.piston.compression_height
        cg = eng.piston.cg_above_pin
        for cyl in self.cylinders:
            tdc = math.radians(eng.firing_tdc_deg(cyl))
            th0 = -tdc                               # cylinder-local crank angle at t = 0
            st = slider_state(th0, w, R, l, e)
            clearance = eng.radial_clearance(cyl)
            # crank pin on the crank body (local = global at crank angle 0)
            mCrankPin = mbs.AddMarker(eii.MarkerBodyPosition(
                bodyNumber=oCrank, localPosition=[R * math.sin(tdc), R * math.cos(tdc), 0.0]))
            # con rod: local x along big end -> small end, origin at its centre of gravity
            u = (st.piston_pin - st.crank_pin) / l
            rod_cg = st.crank_pin + a_cg * u
            rod_cg_v = st.crank_pin_vel + st.rod_omega * np.array([-(rod_cg - st.crank_pin)[1],
                                                                  (rod_cg - st.crank_pin)[0]])
            nRod = mbs.AddNode(eii.NodeRigidBody2D(
                referenceCoordinates=[rod_cg[0], rod_cg[1], st.rod_angle],
                initialVelocities=[rod_cg_v[0], rod_cg_v[1], st.rod_omega]))
            oRod = mbs.AddObject(eii.ObjectRigidBody2D(nodeNumber=nRod, mass=rod_mass,
                                                       inertia=rod_inertia))
            mRodBig = mbs.AddMarker(eii.MarkerBodyPosition(bodyNumber=oRod, localPosition=[-a_cg, 0, 0]))
            mRodSmall = mbs.AddMarker(eii.MarkerBodyPosition(bodyNumber=oRod, localPosition=[l - a_cg, 0, 0]))
            mbs.AddObject(eii.ObjectJointRevolute2D(markerNumbers=[mCrankPin, mRodBig]))
            # piston: node at its centre of gravity on the bore axis, cg above the pin
            y_cg = st.piston_pin[1] + cg
            nP = mbs.AddNode(eii.NodeRigidBody2D(referenceCoordinates=[0.0, y_cg, 0.0],
                                                 initialVelocities=[0.0, st.piston_pin_vel[1], 0.0]))
            oP = mbs.AddObject(eii.ObjectRigidBody2D(nodeNumber=nP, mass=piston_mass,
                                                     inertia=eng.piston.inertia))
            mPin = mbs.AddMarker(eii.MarkerBodyPosition(bodyNumber=oP, localPosition=[e, -cg, 0]))
            oJ = mbs.AddObject(eii.ObjectJointRevolute2D(markerNumbers=[mRodSmall, mPin]))
            mCrown = mbs.AddMarker(eii.MarkerBodyPosition(bodyNumber=oP, localPosition=[0, ch - cg, 0]))
            self.lGas[cyl] = mbs.AddLoad(eii.LoadForceVector(markerNumber=mCrown, loadVector=[0, 0, 0]))
            self.nPiston[cyl], self.oPinJoint[cyl] = nP, oJ

            if not self.options.secondary_motion:
                for k in (0, 2):
                    mk = mbs.AddMarker(eii.MarkerNodeCoordinate(nodeNumber=nP, coordinate=k))
                    mbs.AddObject(eii.ObjectConnectorCoordinate(markerNumbers=[mGroundCoord, mk]))
            else:
                r = eng.bore / 2.0 - clearance
                if self.skirt_elements == "coordinate":
                    mX = mbs.AddMarker(eii.MarkerNodeCoordinate(nodeNumber=nP, coordinate=0))
                    mPhi = mbs.AddMarker(eii.MarkerNodeCoordinate(nodeNumber=nP, coordinate=2))
                    for line, h in (("top", eng.piston.skirt_top_above_pin),
                                    ("bottom", eng.piston.skirt_bottom_above_pin)):
                        # displacement = x - l_y phi (small tilt), offset = clearance; see forces.py
                        self.connectors[(cyl, line)] = mbs.AddObject(eii.ObjectConnectorCoordinateSpringDamperExt(
                            markerNumbers=[mPhi, mX], factor0=h - cg, factor1=1.0, offset=clearance,
                            springForceUserFunction=force_uf))
                for pt in (PATCH_POINTS if self.skirt_elements == "connectors" else ()):
                    side = 1.0 if pt.endswith("major") else -1.0
                    h = eng.piston.skirt_top_above_pin if pt.startswith("top") else eng.piston.skirt_bottom_above_pin
                    mSkirt = mbs.AddMarker(eii.MarkerBodyPosition(bodyNumber=oP,
                                                                  localPosition=[side * r, h - cg, 0]))
                    mWall, _ = self.handles.patch_marker(cyl, pt)
                    # order so that displacement x = gap (see forces.py)
                    markers = [mSkirt, mWall] if side > 0 else [mWall, mSkirt]
                    self.connectors[(cyl, pt)] = mbs.AddObject(eii.ObjectConnectorCartesianSpringDamper(
                        markerNumbers=markers, stiffness=[0, 0, 0], damping=[0, 0, 0],
                        springForceUserFunction=force_uf))
                if eng.pin.friction_coefficient > 0:
                    mRodPhi = mbs.AddMarker(eii.MarkerNodeCoordinate(nodeNumber=nRod, coordinate=2))
                    mPPhi = mbs.AddMarker(eii.MarkerNodeCoordinate(nodeNumber=nP, coordinate=2))
                    self.pin_friction[cyl] = mbs.AddObject(eii.ObjectConnectorCoordinateSpringDamperExt(
                        markerNumbers=[mRodPhi, mPPhi],
                        frictionProportionalZone=PIN_FRICTION_OMEGA_EPS, dynamicFrictionForce=0.0))

        self._add_sensors()
        self._add_prestep()
        mbs.Assemble()

    def _add_sensors(self):
        exu, eii, mbs = self._exu, self._eii, self.mbs
        OVT = exu.OutputVariableType
        self.sCrank = self.sCrankPos = None
        if self.speed_mode == "driven":     # prescribed: the angle is omega t exactly
            self.sCrank = mbs.AddSensor(eii.SensorNode(nodeNumber=self.nCrank, storeInternal=True,
                                                       outputVariableType=OVT.Coordinates_t))
            self.sCrankPos = mbs.AddSensor(eii.SensorNode(nodeNumber=self.nCrank, storeInternal=True,
                                                          outputVariableType=OVT.Coordinates))
        self.sPos, self.sVel, self.sPin = {}, {}, {}
        for cyl in self.cylinders:
            self.sPos[cyl] = mbs.AddSensor(eii.SensorNode(nodeNumber=self.nPiston[cyl], storeInternal=True,
                                                          outputVariableType=OVT.Coordinates))
            self.sVel[cyl] = mbs.AddSensor(eii.SensorNode(nodeNumber=self.nPiston[cyl], storeInternal=True,
                                                          outputVariableType=OVT.Coordinates_t))
            self.sPin[cyl] = mbs.AddSensor(eii.SensorObject(objectNumber=self.oPinJoint[cyl], storeInternal=True,
                                                            outputVariableType=OVT.Force))
        # a flexible wall moves: record the patch markers so the gaps are exact
        self.sWall = {}
        from ..fe_block.interface import RigidBlockHandles
        if self.options.secondary_motion and not isinstance(self.handles, RigidBlockHandles):
            for (cyl, pt), _ in self.connectors.items():
                m, _ref = self.handles.patch_marker(cyl, pt)
                self.sWall[(cyl, pt)] = (
                    mbs.AddSensor(eii.SensorMarker(markerNumber=m, storeInternal=True,
                                                   outputVariableType=OVT.Position)),
                    mbs.AddSensor(eii.SensorMarker(markerNumber=m, storeInternal=True,
                                                   outputVariableType=OVT.Velocity)))

    def _gas_force(self, cyl: int, crank_deg):
        """N, net gas force on the crown at cylinder-1 crank angle(s) ``crank_deg`` (unwrapped)."""
        p = self.pressure.at(np.atleast_1d(np.asarray(crank_deg, dtype=float)))[..., cyl - 1]
        return (p - CRANKCASE_PRESSURE_PA) * self.engine.piston_area

    def _add_prestep(self):
        mbs, h = self.mbs, self.step_s
        exu = self._exu
        loads = [(cyl, self.lGas[cyl]) for cyl in self.cylinders]
        friction = [(cyl, self.pin_friction[cyl], self.oPinJoint[cyl]) for cyl in self.pin_friction]
        mu_r = self.engine.pin.friction_coefficient * self.engine.pin.pin_radius
        OVT = exu.OutputVariableType
        if self.speed_mode == "prescribed":
            # the crank angle is a function of time: tabulate the gas force at every step's
            # end (the pre-step function receives the end time of the step it precedes)
            self._table = None
            w = self.omega

            def table_for(n):
                t_end = np.arange(n) * h
                return np.stack([self._gas_force(c, np.degrees(w * t_end)) for c in self.cylinders], 1)
            self._table_for = table_for
        else:
            interp = {c: self.pressure.periodic_interpolator(c) for c in self.cylinders}
            area = self.engine.piston_area
        nCrank = self.nCrank
        self._progress = None

        def pre_step(mbs_, t):
            if self._progress is not None:
                cb, every, n_all = self._progress
                i = int(round(t / h))
                if i % every == 0:
                    cb(min(i / n_all, 1.0))
            if self.speed_mode == "prescribed":
                i = int(round(t / h))
                row = self._table[min(i, self._table.shape[0] - 1)]
                for j, (cyl, lg) in enumerate(loads):
                    mbs_.SetLoadParameter(lg, "loadVector", [0.0, -row[j], 0.0])
            else:
                q = float(mbs_.GetNodeOutput(nCrank, OVT.Coordinates))
                qd = float(mbs_.GetNodeOutput(nCrank, OVT.Coordinates_t))
                th = math.degrees(q + qd * h)          # state is at the step's start
                for cyl, lg in loads:
                    f = (interp[cyl](th) - CRANKCASE_PRESSURE_PA) * area
                    mbs_.SetLoadParameter(lg, "loadVector", [0.0, -f, 0.0])
            for cyl, ofr, oj in friction:
                fpin = mbs_.GetObjectOutput(oj, OVT.Force)
                mbs_.SetObjectParameter(ofr, "dynamicFrictionForce",
                                        mu_r * math.hypot(fpin[0], fpin[1]))
            return True
        mbs.SetPreStepUserFunction(pre_step)

    def _linear_solver(self) -> str:
        if self.options.linear_solver != "auto":
            return self.options.linear_solver
        flexible = getattr(self.handles, "n_boundary", 0) > 0
        return "EigenDense" if flexible else "EXUdense"

    # -- running --------------------------------------------------------------
    def close(self) -> None:
        """Free the Exudyn system (call when its results are collected).

        The system holds Python user functions bound to this model, and the
        model holds the system: a cycle through C++ that Python's garbage
        collector cannot see, so without this every simulation stayed in
        memory with its stored solver and sensor data (measured: +14 MB per
        3-cycle rigid-block run, +0.18 GB per 4-cycle flexible-block case).
        """
        if getattr(self, "SC", None) is not None:
            self.mbs.Reset()
            self.SC.Reset()
        self.mbs = self.SC = None
        self._keep = []

    def run(self, end_time_s: float, accel_period_s: float | None = None, progress=None) -> RawResult:
        """Integrate from t = 0 (cylinder-1 firing TDC) to ``end_time_s``."""
        exu, mbs, h = self._exu, self.mbs, self.step_s
        n = int(round(end_time_s / h))
        if self.speed_mode == "prescribed":
            self._table = self._table_for(n + 2)
        self._progress = (progress, max(n // 50, 1), n) if progress is not None else None
        accel_period = accel_period_s
        if accel_period is not None:
            self.handles.add_sensors(mbs, accel_period)
            mbs.Assemble()
        ss = exu.SimulationSettings()
        ti = ss.timeIntegration
        ti.numberOfSteps = n
        ti.endTime = n * h
        ti.verboseMode = 0
        ti.adaptiveStep = True
        ti.newton.relativeTolerance = self.options.newton_relative_tolerance
        ti.newton.absoluteTolerance = 1e-10
        ti.newton.modifiedNewtonContractivity = self.options.newton_contractivity
        ti.generalizedAlpha.spectralRadius = self.options.spectral_radius
        ti.generalizedAlpha.computeInitialAccelerations = True
        ss.solution.file.write = False
        ss.solution.sensors.writePeriod = h
        ss.show.computationTime = False
        ss.show.statistics = False
        ss.linearSolver.solverType = getattr(exu.LinearSolverType, self._linear_solver())
        t0, c0 = time.perf_counter(), time.process_time()
        ok = exu.SolveDynamic(mbs, ss, storeSolver=True)
        wall = time.perf_counter() - t0
        cpu = time.process_time() - c0
        if not ok:
            raise RuntimeError("Exudyn time integration failed")
        stats = {}
        try:
            it = mbs.sys["dynamicSolver"].it
            stats = {"newton_iterations": int(it.newtonStepsCount) if hasattr(it, "newtonStepsCount") else None,
                     "jacobian_updates": int(it.newtonJacobiCount) if hasattr(it, "newtonJacobiCount") else None,
                     "steps": int(it.currentStepIndex) if hasattr(it, "currentStepIndex") else n}
        except Exception:   # statistics are informative only
            stats = {"steps": n}
        stats["cpu_s"] = cpu
        return self._collect(wall, stats, accel_period)

    def _collect(self, wall, stats, accel_period) -> RawResult:
        mbs, eng = self.mbs, self.engine
        get = mbs.GetSensorStoredData
        first = get(self.sPos[self.cylinders[0]])
        t = first[:, 0]                        # includes the initial state at t = 0
        keep = np.ones(t.size, dtype=bool)
        if self.sCrankPos is None:
            crank_deg = np.degrees(self.omega * t)
            crank_speed = np.full(t.size, self.omega)
        else:
            crank_deg = np.degrees(get(self.sCrankPos)[:, 1])
            crank_speed = get(self.sCrank)[:, 1]
        cg = eng.piston.cg_above_pin
        e = eng.piston.pin_offset
        px, py, tilt, thrust, gas = {}, {}, {}, {}, {}
        gaps, rates, film, contact = {}, {}, {}, {}
        for cyl in self.cylinders:
            pos = get(self.sPos[cyl])[keep, 1:]
            vel = get(self.sVel[cyl])[keep, 1:]
            ref = np.asarray(mbs.GetNodeParameter(self.nPiston[cyl], "referenceCoordinates"))
            x, y, phi = pos[:, 0] + ref[0], pos[:, 1] + ref[1], pos[:, 2] + ref[2]
            vx, wphi = vel[:, 0], vel[:, 2]
            c, s = np.cos(phi), np.sin(phi)
            # pin position (local (e, -cg)); lateral displacement of the axis at pin height
            px[cyl] = x + (-s * (-cg))
            py[cyl] = y + c * (-cg) + s * e
            tilt[cyl] = phi
            fpin = get(self.sPin[cyl])[keep, 1:]
            thrust[cyl] = self._pin_force_sign * fpin[:, 0]
            gas[cyl] = self._gas_force(cyl, crank_deg)
            if self.options.secondary_motion:
                r = eng.bore / 2.0 - eng.radial_clearance(cyl)
                for pt in PATCH_POINTS:
                    side = 1.0 if pt.endswith("major") else -1.0
                    h = (eng.piston.skirt_top_above_pin if pt.startswith("top")
                         else eng.piston.skirt_bottom_above_pin) - cg
                    lx, ly = side * r, h
                    if self.skirt_elements == "coordinate":     # the small-tilt kinematics it uses
                        sx = x + lx - ly * phi
                        svx = vx - ly * wphi
                    else:
                        sx = x + c * lx - s * ly
                        svx = vx - wphi * (s * lx + c * ly)
                    if (cyl, pt) in self.sWall:
                        sp, sv = self.sWall[(cyl, pt)]
                        wx, wvx = get(sp)[keep, 1], get(sv)[keep, 1]
                    else:
                        wx, wvx = side * eng.bore / 2.0, 0.0
                    g = side * (wx - sx)
                    gd = side * (wvx - svx)
                    gaps[(cyl, pt)], rates[(cyl, pt)] = g, gd
                    film[(cyl, pt)], contact[(cyl, pt)] = skirt_force(g, gd, self.law)
        acc = self.handles.accelerations(mbs) if accel_period is not None else {}
        return RawResult(t=t, crank_deg=crank_deg, crank_speed=crank_speed, cylinders=self.cylinders,
                         piston_x=px, piston_y=py, piston_tilt=tilt, side_thrust=thrust, gas_force=gas,
                         gap=gaps, gap_rate=rates, film=film, contact=contact, step_s=self.step_s,
                         wall_s=wall, accelerations=acc, accel_period_s=accel_period, solver_stats=stats)

    #: sign turning the revolute joint's x force into "force of the rod on the piston"
    _pin_force_sign = -1.0
