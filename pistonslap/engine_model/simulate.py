"""One simulated operating point -> a :class:`pistonslap.recording.Recording`."""
from __future__ import annotations


import numpy as np

from ..config import ConfigError, check_choice, check_positive
from ..recording import Channel, Recording
from .model import PATCH_POINTS, CrankTrainModel, ModelOptions, RawResult

#: V, tacho pulse height (a proximity probe over a once-per-rev target)
TACHO_HIGH_V = 5.0
#: deg of crank angle the tacho pulse stays high, rising edge at cylinder-1 TDC
TACHO_WIDTH_DEG = 10.0
OUTPUTS = ("standard", "compact", "minimal")


#: solver steps per output sample of the default step
STEPS_PER_SAMPLE = 8


def default_step_s(fs: float) -> float:
    """Default solver step: 8 steps per output sample (1/204800 s = 4.88 us at 25.6 kHz).

    Why (``tests/test_engine_step.py``, measured on the bundled 3S-FE at
    2000 rpm): the skirt impacts last ~60-150 us and rise in ~20-40 us.
    Halving this step changes the peak point force by 0.9-1.2% and the peak
    liner force by 0.3-0.9% (1x..6x clearance); the next coarser choice,
    4 steps per sample, is off by 2-10% (point) and 15-20% (liner).
    """
    return 1.0 / (STEPS_PER_SAMPLE * fs)


def tacho_signal(crank_deg) -> np.ndarray:
    """V, once-per-revolution pulse train: high for TACHO_WIDTH_DEG after each cylinder-1 TDC (0, 360 deg).

    The first high sample of each pulse is the TDC (the simulated TDCs fall on samples), an
    ideal one-sample step, which :func:`pistonslap.signal.tacho.tacho_pulses` times half a
    sample earlier (0.23 deg at 2000 rpm and 25.6 kHz) - the unbiased reading of a step
    whose edge could lie anywhere in the sample before it. explain's own model runs are put on
    crank angle from their exact ``crank_angle`` channel instead.
    """
    return np.where(np.mod(np.asarray(crank_deg, dtype=float), 360.0) < TACHO_WIDTH_DEG, TACHO_HIGH_V, 0.0)


def simulate(engine, speed_rpm: float, load_Nm: float, *, cycles: int = 4, warmup_cycles: int = 1,
             fs: float = 25600.0, misfire=(), seed: int = 0, block=None, step_s: float | None = None,
             outputs: str = "standard", progress=None, options: ModelOptions | None = None) -> Recording:
    """Simulate ``cycles`` engine cycles (after ``warmup_cycles``) at one operating point.

    Parameters
    ----------
    engine : Engine
    speed_rpm : float
        Mean crank speed, rpm.
    load_Nm : float
        Brake torque, N m (sets the pressures; loads a driven crank).
    cycles, warmup_cycles : int
        Kept cycles (720 deg each) and discarded start-up cycles.
    fs : float
        Output sample rate, Hz; ``1/fs`` must be a whole number of solver steps.
    misfire : sequence of int
        Cylinders (1-based) that do not fire.
    seed : int
        Seed of the cycle-to-cycle combustion variation.
    block : object with ``add_to_mbs``; None = rigid block
    step_s : float, optional
        Solver step, s; default :func:`default_step_s`.
    outputs : "standard" | "compact" | "minimal"
        standard: all channels, forces at the solver rate (peaks intact);
        compact: forces low-passed (zero-phase FIR) and decimated to ``fs``;
        minimal: tacho, crank angle, pressures and block accelerations only.
    progress : callable(fraction), optional
        Called about every 2% of the solve.
    options : ModelOptions, optional
        Model-building options (force-law path, locks, cylinder subset).

    Returns
    -------
    Recording
        Channels (all start at cylinder-1 firing TDC): ``tacho`` (V),
        ``crank_angle`` (deg, 0..720), ``crank_speed`` (rad/s),
        ``pressure_<c>`` (Pa), ``piston_x_<c>`` (m, lateral, +x = major
        thrust side), ``piston_tilt_<c>`` (rad, counter-clockwise about +z),
        ``film_force_<c>_<point>`` / ``contact_force_<c>_<point>`` (N,
        repulsive, point in top/bottom x major/minor), ``side_thrust_<c>``
        (N, lateral force of the rod on the piston, +x = major),
        ``liner_force_<c>`` (N, net lateral force on the liner, +x), block
        accelerations (m/s^2, e.g. ``accel``). ``truth`` holds the engine,
        clearances, misfire, seed and solver settings.
    """
    from .pressure import pressures

    check_positive("speed_rpm", speed_rpm)
    check_positive("load_Nm", load_Nm, allow_zero=True)
    check_positive("fs", fs)
    check_choice("outputs", outputs, OUTPUTS)
    if int(cycles) != cycles or cycles < 1:
        raise ConfigError("cycles", cycles, "a whole number >= 1")
    if int(warmup_cycles) != warmup_cycles or warmup_cycles < 0:
        raise ConfigError("warmup_cycles", warmup_cycles, "a whole number >= 0")
    misfire = tuple(int(c) for c in misfire)
    for c in misfire:
        if not 1 <= c <= engine.n_cylinders:
            raise ConfigError("misfire", list(misfire), f"cylinder numbers 1..{engine.n_cylinders}")
    h = default_step_s(fs) if step_s is None else float(step_s)
    check_positive("step_s", h)
    ratio = 1.0 / (fs * h)
    q = int(round(ratio))
    if q < 1 or abs(ratio - q) > 1e-6 * q:
        raise ConfigError("step_s", h, f"1/fs divided by a whole number (1/fs = {1.0 / fs:g} s)")
    opts = options or ModelOptions()

    n_total = int(warmup_cycles + cycles)
    trace = pressures(engine, speed_rpm, load_Nm, n_cycles=n_total, seed=seed, misfire=misfire)
    model = CrankTrainModel(engine, speed_rpm, load_Nm, trace, block=block, step_s=h, options=opts)
    t_cycle = 120.0 / speed_rpm
    driven = model.speed_mode == "driven"
    # a driven crank's speed fluctuates: run a little longer and cut by crank angle
    t_end = n_total * t_cycle * (1.03 if driven else 1.0)
    try:
        raw = model.run(t_end, accel_period_s=1.0 / fs, progress=progress)
        return _to_recording(engine, raw, trace, model, speed_rpm, load_Nm, fs, q, warmup_cycles, cycles,
                             misfire, seed, outputs, opts)
    finally:
        model.close()


def _to_recording(engine, raw: RawResult, trace, model, speed_rpm, load_Nm, fs, q, warmup, cycles,
                  misfire, seed, outputs, opts) -> Recording:
    h = raw.step_s
    t_cycle = 120.0 / speed_rpm
    # window start: crank angle 720 * warmup (exact time in prescribed mode)
    t, ang = raw.t, raw.crank_deg
    a0 = 720.0 * warmup
    a1 = 720.0 * (warmup + cycles)
    if model.speed_mode == "prescribed":
        t0 = warmup * t_cycle
        n_out = int(round(cycles * t_cycle * fs))
    else:
        t0 = float(np.interp(a0, ang, t))
        t1 = float(np.interp(a1, ang, t))
        if ang[-1] < a1:
            raise RuntimeError("driven run ended before the last cycle completed")
        t0 = round(t0 / h) * h
        n_out = int((t1 - t0) * fs)
    t_out = t0 + np.arange(n_out) / fs
    if t_out[-1] > t[-1] + 1e-12:
        raise RuntimeError("solver output shorter than the requested window")
    solver_sel = (t >= t0 - 0.5 * h) & (t < t0 + n_out / fs - 0.5 * h)
    fs_solver = 1.0 / h

    def at_fs(x):
        return np.interp(t_out, t, x)

    crank = np.round(at_fs(ang) - a0, 9)     # no -1e-11 at the first sample
    ch: dict[str, Channel] = {}
    ch["tacho"] = Channel(tacho_signal(crank), fs, "V", "tacho", location="crankshaft, cyl-1 TDC mark")
    ch["crank_angle"] = Channel(np.mod(crank, 720.0), fs, "deg", "angle")
    ch["crank_speed"] = Channel(at_fs(raw.crank_speed), fs, "rad/s", "velocity")
    p_out = trace.at(crank + a0)            # (n_out, n_cyl), at the real crank angle
    for c in range(1, engine.n_cylinders + 1):
        ch[f"pressure_{c}"] = Channel(p_out[:, c - 1], fs, "Pa", "pressure", cylinder=c)

    if outputs != "minimal":
        def force_channel(x):
            xs = np.asarray(x, dtype=float)[solver_sel]
            if outputs == "standard" or q == 1:
                return xs, fs_solver
            from scipy.signal import decimate
            return decimate(xs, q, ftype="fir", zero_phase=True), fs

        for c in raw.cylinders:
            ch[f"piston_x_{c}"] = Channel(at_fs(raw.piston_x[c]), fs, "m", "displacement", cylinder=c,
                                          location="piston axis at pin height, +x = major thrust")
            ch[f"piston_tilt_{c}"] = Channel(at_fs(raw.piston_tilt[c]), fs, "rad", "angle", cylinder=c,
                                             location="piston tilt, counter-clockwise about +z")
            d, f = force_channel(raw.side_thrust[c])
            ch[f"side_thrust_{c}"] = Channel(d, f, "N", "force", cylinder=c,
                                             location="rod on piston, lateral, +x = major thrust")
            if raw.film:
                d, f = force_channel(raw.liner_force(c))
                ch[f"liner_force_{c}"] = Channel(d, f, "N", "force", cylinder=c,
                                                 location="piston on liner, lateral, +x")
                for pt in PATCH_POINTS:
                    d, f = force_channel(raw.film[(c, pt)])
                    ch[f"film_force_{c}_{pt}"] = Channel(d, f, "N", "force", cylinder=c, location=pt)
                    d, f = force_channel(raw.contact[(c, pt)])
                    ch[f"contact_force_{c}_{pt}"] = Channel(d, f, "N", "force", cylinder=c, location=pt)

    for name, a in raw.accelerations.items():
        a = np.asarray(a, dtype=float)
        # sensor instants are k / fs; the last one is the end of the run
        t_acc = t[-1] - (a.size - 1 - np.arange(a.size)) / fs
        ch[name] = Channel(np.interp(t_out, t_acc, a), fs, "m/s^2", "acceleration", location=name)

    truth = {
        "engine": engine.to_dict(),
        "clearance_m": {str(c): engine.radial_clearance(c) for c in range(1, engine.n_cylinders + 1)},
        "misfire": list(misfire),
        "seed": int(seed),
        "speed_rpm": float(speed_rpm),
        "load_Nm": float(load_Nm),
        "pressure": {"ignition_deg_btdc": float(trace.ignition_deg_btdc),
                     "intake_pressure_Pa": float(trace.intake_pressure_Pa),
                     "burn_duration_deg": float(trace.burn_duration_deg)},
        "solver": {"step_s": h, "fs": float(fs), "cycles": int(cycles), "warmup_cycles": int(warmup),
                   "force_law": opts.force_law, "skirt_elements": model.skirt_elements,
                   "speed_mode": model.speed_mode, "secondary_motion": bool(opts.secondary_motion),
                   "rod": opts.rod, "newton_relative_tolerance": opts.newton_relative_tolerance,
                   "newton_contractivity": opts.newton_contractivity,
                   "spectral_radius": opts.spectral_radius,
                   # deterministic counts only (timings would make equal cases differ)
                   **{k: v for k, v in raw.solver_stats.items() if v is not None and not k.endswith("_s")}},
    }
    desc = (f"simulated {engine.name} at {speed_rpm:g} rpm, {load_Nm:g} N m; clearance factors "
            f"{list(engine.clearance.factors)}" + (f"; misfire {list(misfire)}" if misfire else ""))
    return Recording(speed_rpm=float(speed_rpm), load_Nm=float(load_Nm), engine=engine.name,
                     source="simulation", channels=ch, description=desc, truth=truth)
