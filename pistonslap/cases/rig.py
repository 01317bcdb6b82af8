"""The virtual test rig: a synthetic stand-in for the seed's measured engine.

The seed tested its simulation-trained networks on 49 recordings of a real
Toyota 3S-FE. Those are not available, so pistonslap ships a *virtual rig*:
the same engine model with physics the training study leaves out, seen
through a measurement chain, run over the seed's test design. Its files are
``source="measurement"`` recordings, so diagnosis code treats them like
measured data; what each one contains (clearances, misfire, physics) is only
in the file's ``/truth`` group and nowhere else (the store's index of a rig
shows operating points only).

**These are synthetic stand-ins, not measurements.** Agreement on them shows
the method is robust to the listed model differences, nothing more. To use
real recordings instead, import them (``pistonslap import csv|wav ...``)
into one folder and point the diagnosis at that folder; put what is known
about each test (clearance, misfire) in a YAML file kept beside the data for
scoring, never in the recordings given to diagnosis.

What the rig adds to the training model (see ``pistonslap/data/rigs/default.yaml``):

- physics: piston pin offset, a block with other wall thicknesses
  (``block_overrides``), cycle-to-cycle combustion variation
  (``combustion.cov_peak_pressure``), running clearance changed by
  temperature (``thermal.*``) with a seeded day-to-day spread;
- measurement chain (:class:`MeasurementChain`): accelerometer gain error
  and noise, the DAQ's anti-alias filter and ADC quantisation, a proximity
  tacho probe with timing jitter and noise digitised by a Schmitt trigger,
  and pressure-sensor noise. All random draws are seeded per case.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..config import ConfigError, check_positive, check_range, from_mapping, load_yaml, to_mapping
from .study import (Case, FaultState, OperatingGrid, Simulation, Study, case_id, expand_study)

RIG_DIR = Path(__file__).resolve().parents[1] / "data" / "rigs"


@dataclass(frozen=True)
class MeasurementChain:
    """Sensors and DAQ between the simulated block and the recorded file.

    The anti-alias filter acts on the signal already sampled at the record's
    fs, so it models the filter's in-band roll-off and phase (what changes
    envelope features), not aliasing of content above fs/2, which the
    simulation does not produce at the sensor rate.
    """
    accel_gain_error: float = 0.04      #: relative calibration error of the accelerometer channel
    accel_noise_rms: float = 0.3        #: m/s^2, broadband sensor + amplifier noise (before the filter)
    anti_alias_cutoff_hz: float = 10000.0  #: Hz, -3 dB corner of the DAQ's low-pass
    anti_alias_order: int = 6           #: Butterworth order of that low-pass
    adc_bits: int = 24
    accel_range: float = 50000.0        #: m/s^2, full scale of the accelerometer input (clips beyond)
    tacho_jitter_s: float = 2.0e-5      #: s, rms timing jitter of the once-per-rev pulse
    tacho_pulse_deg: float = 6.0        #: deg of crank rotation the probe's tooth pulse lasts
    tacho_amplitude_V: float = 5.0      #: V, probe pulse height
    tacho_noise_V: float = 0.05         #: V rms, probe noise
    tacho_threshold_V: float = 2.0      #: V, Schmitt trigger level of the tacho conditioner
    tacho_hysteresis_V: float = 0.5     #: V, trigger releases below threshold - hysteresis
    tacho_high_V: float = 5.0           #: V, conditioned (TTL) output level
    pressure_noise_Pa: float = 2000.0   #: Pa rms, cylinder-pressure sensor noise
    pressure_gain_error: float = 0.01

    def __post_init__(self):
        check_range("accel_gain_error", self.accel_gain_error, -0.5, 0.5)
        check_positive("accel_noise_rms", self.accel_noise_rms, allow_zero=True)
        check_positive("anti_alias_cutoff_hz", self.anti_alias_cutoff_hz)
        check_range("anti_alias_order", self.anti_alias_order, 1, 12)
        check_range("adc_bits", self.adc_bits, 8, 32)
        check_positive("accel_range", self.accel_range)
        check_positive("tacho_jitter_s", self.tacho_jitter_s, allow_zero=True)
        check_range("tacho_pulse_deg", self.tacho_pulse_deg, 0.1, 90)
        check_positive("tacho_amplitude_V", self.tacho_amplitude_V)
        check_positive("tacho_noise_V", self.tacho_noise_V, allow_zero=True)
        check_range("tacho_threshold_V", self.tacho_threshold_V, 0, self.tacho_amplitude_V,
                    lo_open=True, hi_open=True)
        check_range("tacho_hysteresis_V", self.tacho_hysteresis_V, 0, self.tacho_threshold_V)
        check_positive("tacho_high_V", self.tacho_high_V)
        check_positive("pressure_noise_Pa", self.pressure_noise_Pa, allow_zero=True)
        check_range("pressure_gain_error", self.pressure_gain_error, -0.5, 0.5)


@dataclass(frozen=True)
class RigConfig:
    """A virtual rig: engine + physics the training leaves out + measurement chain + test design."""
    name: str
    design: tuple[FaultState, ...]      #: the test cases (FaultState entries; ``seeds`` = repeat numbers)
    operating_points: OperatingGrid
    engine: str = "toyota_3sfe"
    block: str | None = None            #: block YAML the rig's block is derived from (None = rigid bore)
    block_overrides: dict[str, Any] = field(default_factory=dict)  #: dotted BlockConfig fields
    physics: dict[str, Any] = field(default_factory=dict)  #: dotted engine overrides
    thermal_spread_K: float = 0.0       #: rms test-to-test offset of both temperature rises, K
    simulation: Simulation = field(default_factory=Simulation)
    chain: MeasurementChain = field(default_factory=MeasurementChain)
    base_seed: int = 1000
    description: str = ""
    base_dir: str = ""

    def __post_init__(self):
        check_positive("thermal_spread_K", self.thermal_spread_K, allow_zero=True)
        if not self.design:
            raise ConfigError("design", [], "a non-empty list of test cases")

    def study(self, block: str | None | bool = True) -> Study:
        """The rig's design as a :class:`Study` (without the chain and per-test draws)."""
        return Study(name=self.name, operating_points=self.operating_points,
                     fault_states=self.design, engine=self.engine,
                     block=self.block if block is True else (block or None),
                     simulation=self.simulation, seeds=(0,), physics=dict(self.physics),
                     description=self.description, base_dir=self.base_dir)


def rig_file(name: str = "default") -> Path:
    return RIG_DIR / (name if name.endswith((".yaml", ".yml")) else name + ".yaml")


def bundled_rigs() -> list[str]:
    """Names of the rigs shipped in ``pistonslap/data/rigs`` (``"default"``, ``"holdout"``)."""
    return sorted(f.stem for f in RIG_DIR.glob("*.yaml"))


def _rig_path(path_or_name: str | Path, near: Path | None = None) -> Path:
    p = Path(path_or_name)
    if near is not None and not p.is_absolute() and (near / p).exists():
        return near / p
    if not p.exists() and not p.parent.name and rig_file(p.name).exists():
        return rig_file(p.name)
    return p


def load_rig(path_or_name: str | Path = "default") -> RigConfig:
    """Load a rig YAML (a path, or a bundled name such as ``"default"``).

    ``design_from: OTHER`` (a rig path beside this one or a bundled name) takes
    ``design`` and ``operating_points`` from that rig, so a rig that differs in
    physics or chain only runs the same tests without a copy of them.
    """
    p = _rig_path(path_or_name)
    if not p.is_file():
        raise ConfigError("rig", str(path_or_name),
                          f"a rig YAML file or a bundled rig name ({', '.join(bundled_rigs())})")
    data = load_yaml(p)
    base = data.pop("design_from", None)
    if base is not None:
        if "design" in data:
            raise ConfigError("rig.design_from", base, f"either design_from or design in {p}, not both")
        q = _rig_path(str(base), p.resolve().parent)
        if not q.is_file():
            raise ConfigError("rig.design_from", base, "a rig YAML beside this one or a bundled rig "
                              f"name ({', '.join(bundled_rigs())})")
        src = load_yaml(q)   # a malformed one says so itself
        if "design_from" in src:
            raise ConfigError("rig.design_from", base, "a rig with a design of its own (no chains)")
        data["design"] = src.get("design")
        data.setdefault("operating_points", src.get("operating_points"))
    data.setdefault("base_dir", str(p.resolve().parent))
    return from_mapping(RigConfig, data, "rig")


def _test_seed(base: int, name: str, speed: float, load: float, repeat: int) -> int:
    h = hashlib.sha256(f"{base}:{name}:{speed:g}:{load:g}:{repeat}".encode()).hexdigest()
    return int(h[:8], 16)


def expand_rig(rig: RigConfig, *, block: str | None | bool = True) -> list[Case]:
    """The rig's test cases: each gets its own seed (combustion variation,
    sensor noise, temperature draw), the measurement chain, and *blind* labels.

    ``block=False`` forces a rigid bore (when no flexible block can be built).
    """
    from ..engine_model import Engine
    from .study import block_content
    study = rig.study(block=block)
    plain = expand_study(study)
    blk = block_content(study.block, rig.block_overrides, base=study) if study.block else None
    chain = to_mapping(rig.chain)
    out = []
    for c in plain:
        repeat = c.content["seed"]
        seed = _test_seed(rig.base_seed, c.labels["fault_state"], c.speed_rpm, c.load_Nm, repeat)
        engine = Engine.from_dict(c.content["engine"])
        dT = 0.0
        if rig.thermal_spread_K > 0:
            dT = float(np.random.default_rng([seed, 7]).normal(0.0, rig.thermal_spread_K))
            t = engine.thermal
            engine = engine.with_overrides({
                "thermal.piston_temp_rise_K": round(t.piston_temp_rise_K + dT, 6),
                "thermal.liner_temp_rise_K": round(t.liner_temp_rise_K + 0.8 * dT, 6)})
        content = {**c.content, "engine": engine.to_dict(), "seed": seed, "block": blk, "chain": chain}
        labels = {"study": rig.name, "blind": True, "fault_state": c.labels["fault_state"],
                  "condition": c.labels["condition"], "slap_cylinders": c.labels["slap_cylinders"],
                  "repeat": repeat, "temperature_offset_K": dT}
        out.append(Case(case_id(content), content, labels))
    return out


# ------------------------------------------------------- measurement chain ---

def apply_measurement_chain(rec, chain: dict | MeasurementChain, seed: int):
    """Turn a simulated :class:`~pistonslap.recording.Recording` into a rig "measurement".

    ``accel``: gain error, + noise, anti-alias low-pass (causal Butterworth,
    like the analogue filter), ADC quantisation. ``tacho``: the ideal
    once-per-rev pulse times (from the simulated tacho) + jitter drive a
    proximity-probe pulse with noise, digitised by a Schmitt trigger.
    ``pressure_*``: gain error + noise. The chain's settings and draws go
    into ``/truth/measurement_chain``; the root ``source`` becomes
    ``"measurement"``.
    """
    from scipy import signal as sps
    from ..recording import Channel, Recording
    ch = chain if isinstance(chain, MeasurementChain) else from_mapping(MeasurementChain, chain, "chain")
    rng = np.random.default_rng([int(seed), 0x5EED])
    out: dict[str, Channel] = {}
    drawn: dict[str, Any] = {}
    for name, c in rec.channels.items():
        x = np.asarray(c.data, dtype=float)
        if c.quantity == "acceleration":
            y = x * (1.0 + ch.accel_gain_error) + rng.normal(0.0, ch.accel_noise_rms, x.size)
            if ch.anti_alias_cutoff_hz < 0.5 * c.fs:
                sos = sps.butter(ch.anti_alias_order, ch.anti_alias_cutoff_hz, fs=c.fs, output="sos")
                y = sps.sosfilt(sos, y)
            q = 2.0 * ch.accel_range / 2 ** ch.adc_bits
            y = np.clip(np.round(y / q) * q, -ch.accel_range, ch.accel_range)
            drawn[f"{name}_clipped_samples"] = int(np.sum(np.abs(y) >= ch.accel_range))
            out[name] = Channel(y, c.fs, c.unit, c.quantity, c.cylinder, c.location)
        elif c.quantity == "tacho":
            y, times, jit = _tacho_probe(x, c.fs, rec.speed_rpm, ch, rng)
            drawn[f"{name}_jitter_rms_s"] = float(np.sqrt(np.mean(jit ** 2))) if jit.size else 0.0
            out[name] = Channel(y, c.fs, "V", "tacho", c.cylinder, c.location or "proximity probe, cyl-1 TDC")
        elif c.quantity == "pressure":
            y = x * (1.0 + ch.pressure_gain_error) + rng.normal(0.0, ch.pressure_noise_Pa, x.size)
            out[name] = Channel(y, c.fs, c.unit, c.quantity, c.cylinder, c.location)
        else:
            out[name] = c
    truth = dict(rec.truth or {})
    truth["measurement_chain"] = {**to_mapping(ch), **drawn, "seed": int(seed)}
    return Recording(rec.speed_rpm, rec.load_Nm, rec.engine, "measurement", out,
                     description=("virtual test rig (synthetic stand-in for a measurement); "
                                  + (rec.description or "")).strip(), truth=truth)


def _tacho_probe(x: np.ndarray, fs: float, speed_rpm: float, ch: MeasurementChain, rng):
    """Probe pulses at jittered TDC times -> Schmitt-triggered TTL tacho (V)."""
    from ..signal.tacho import tacho_pulses
    n = x.size
    t = np.arange(n) / fs
    try:
        times = tacho_pulses(x, fs)
    except Exception:  # a flat ideal tacho (too short a recording): no pulses to jitter
        times = np.empty(0)
    if x[0] > 0.5 * (x.max() + x.min()) and x.max() > x.min():
        times = np.concatenate([[0.0], times])   # the record starts on a pulse (at TDC)
    jit = rng.normal(0.0, ch.tacho_jitter_s, times.size) if ch.tacho_jitter_s > 0 else np.zeros(times.size)
    # centre the tooth's bump on the simulated edge as read: half a sample before TDC (an ideal
    # step, simulate.tacho_signal), so the rig's edge reads 2.03 deg + half a sample early;
    # kept so, as every rig recording and figure was made with it
    sigma = (ch.tacho_pulse_deg / 360.0) * 60.0 / speed_rpm / 4.0
    probe = np.zeros(n)
    for tk in times + jit:
        lo, hi = np.searchsorted(t, [tk - 6 * sigma, tk + 6 * sigma])
        probe[lo:hi] += ch.tacho_amplitude_V * np.exp(-0.5 * ((t[lo:hi] - tk) / sigma) ** 2)
    if ch.tacho_noise_V > 0:
        probe += rng.normal(0.0, ch.tacho_noise_V, n)
    out = np.zeros(n)
    on = False
    lo_level = ch.tacho_threshold_V - ch.tacho_hysteresis_V
    # Schmitt trigger (loop only over samples near pulses; elsewhere the output stays low)
    idx = np.flatnonzero(probe > lo_level)
    prev = -2
    for i in idx:
        if i != prev + 1:
            on = False
        if not on and probe[i] > ch.tacho_threshold_V:
            on = True
        if on:
            out[i] = ch.tacho_high_V
        prev = i
    return out, times, jit


def rig_summary(cases: list[Case]) -> dict[str, int]:
    """Counts of the rig's design (for the CLI and tests; reads labels, not files)."""
    out = {"total": len(cases), "slap": 0, "normal": 0, "misfire": 0, "slap_cyl1_seed_design": 0}
    for c in cases:
        lab = c.labels
        out[lab["condition"]] += 1
        if lab["condition"] == "normal" and c.content["misfire"]:
            out["misfire"] += 1
        f = c.content["engine"]["clearance"]["factors"]
        if lab["slap_cylinders"] == [1] and f[0] in (3.0, 6.0):
            out["slap_cyl1_seed_design"] += 1
    return out
