"""Blinded benchmark of ``pistonslap explain`` (issue 7).

Each trial (seeded) makes "recordings" from a truth model the explainer is
not told about, writes them as HDF5 files (the truth goes to ``/truth``,
which ``explain`` never reads) and runs :func:`pistonslap.explain.explain`
on them with the nominal engine:

- library trials: one library effect, chosen at random, at a random magnitude;
- null trials: nothing changed;
- out-of-library trials: an extra impact (a damped ring) at a fixed crank
  angle in every cycle, like valve seating;
- with ``--mixed``, every trial instead carries two effects at once: one
  library effect of the piston and its film (``MIXED_EFFECTS``), and a tacho
  edge 1.5-4 deg off cylinder 1's TDC (``tacho_offset``); scored on both
  being named (run with ``--max-terms 2``).

Nuisances in every trial: white noise, a sensor gain error, tacho jitter,
cycle-to-cycle combustion variation (COV 1 %) and a block whose modal
damping differs by 5-15 % from the model's.

Scores: right physics named first, parameter within 10 % (timing within
1 deg), held-out residual reduction (>= 50 %), null trials with something
found (<= 5 %), out-of-library effects reported unexplained with a crank
window of IoU >= 0.5 with the true one (the crank extent where the added
impact's own cycle-averaged energy is above 25 % of its peak, in the band
explain reports). The truth model (the library effect at its true value; the
model as given for the others) is scored beside the fit with explain's own
yardstick (``reference_models``): its held-out residual is what a perfect
answer would leave, printed beside the held-out figures. Its forward
likelihood-ratio test at the fit points (``reference_models.truth.test``)
says whether the recordings could tell the true effect from noise at all
(a draw can be too weak to show): the right-first and parameter figures are
printed over every library trial (the targets) and again over the detectable
ones (what the search itself achieved).

Resumable: each finished trial is a JSON file in ``OUT/trials``; rerunning
skips them. ``--trials N`` sets how many; ``--summary`` only prints.

    python benchmarks/bench_explain.py --trials 20 --out /tmp/bench_explain

Quick variant used for the measured numbers (coarse block, coarse solver
step, two operating points, one term, one process):

    python benchmarks/bench_explain.py --trials 25 --ops 2 --coarse-block \
        --step-s 3.90625e-05 --rec-cycles 3 --max-terms 1 --shortlist 3 --workers 1 \
        --out /tmp/bench7
    python benchmarks/bench_explain.py --summary --trials 25 --out /tmp/bench7

Two effects per trial (the README's "Two effects at once"):

    python benchmarks/bench_explain.py --mixed --trials 10 --ops 2 --coarse-block \
        --step-s 3.90625e-05 --rec-cycles 3 --max-terms 2 --shortlist 3 --workers 1 \
        --seed 31 --out /tmp/bench_mixed
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

LIB_EFFECTS = {
    # name: (engine field or filter, sampler(rng) -> values)
    "pin_offset": lambda r: {"pin_offset": float(r.choice([-1, 1]) * r.uniform(0.6e-3, 1.5e-3))},
    "pin_friction": lambda r: {"friction_coefficient": float(r.uniform(0.08, 0.25))},
    "clearance": lambda r: {"clearance_scale": float(r.choice([r.uniform(0.5, 0.7), r.uniform(1.6, 3.0)]))},
    "ignition_timing": lambda r: {"ignition_offset_deg": float(r.choice([-1, 1]) * r.uniform(3.0, 8.0))},
    "combustion_variability": lambda r: {"cov_peak_pressure": float(r.uniform(0.08, 0.2))},
    "film_stiffness": lambda r: {"film_stiffness": float(2e5 * r.choice([1 / r.uniform(3, 8), r.uniform(3, 8)]))},
    "film_damping": lambda r: {"film_damping": float(1e3 * r.choice([1 / r.uniform(3, 8), r.uniform(3, 8)]))},
    "contact_stiffness": lambda r: {"contact_stiffness": float(1e11 * r.choice([1 / r.uniform(5, 30), r.uniform(2, 8)]))},
    "block_mode": lambda r: {"frequency_hz": float(r.uniform(800, 8000)), "damping_ratio": float(r.uniform(0.01, 0.04)),
                             "coupling": float(r.uniform(1.5, 4.0))},
    "sensor_resonance": lambda r: {"frequency_hz": float(r.uniform(2500, 9000)),
                                   "damping_ratio": float(r.uniform(0.03, 0.1))},
}
#: the model effects of ``--mixed`` trials: they act on the slap, not on cylinder pressure,
#: so the second effect (a tacho edge off TDC) is what the pressure channel shows
MIXED_EFFECTS = ("clearance", "contact_stiffness", "film_damping", "film_stiffness", "pin_friction",
                 "pin_offset")
#: the parameter scored for each effect
KEY_PARAM = {"pin_offset": "pin_offset", "pin_friction": "friction_coefficient",
             "clearance": "clearance_scale", "ignition_timing": "ignition_offset_deg",
             "combustion_variability": "cov_peak_pressure", "film_stiffness": "film_stiffness",
             "film_damping": "film_damping", "contact_stiffness": "contact_stiffness",
             "block_mode": "frequency_hz", "sensor_resonance": "frequency_hz"}

OPS = {1: ((3000.0, 110.0),),
       2: ((2000.0, 80.0), (3000.0, 110.0)),
       3: ((1500.0, 50.0), (2000.0, 80.0), (3000.0, 110.0)),
       9: tuple((s, l) for s in (1500.0, 2000.0, 3000.0) for l in (50.0, 80.0, 110.0))}


def coarse_block_yaml(path: Path) -> str:
    """Write a coarse block (first-order mesh, 4 kHz reduction) for quick trials; returns its path."""
    import yaml
    from pistonslap.config import to_mapping
    from pistonslap.fe_block.config import BlockConfig, BlockMesh, Reduction
    cfg = BlockConfig(name="coarse", description="coarse block for explain benchmark/tests",
                      mesh=BlockMesh(maxh=0.05, maxh_bore=0.025, maxh_sensor=0.02, order=1),
                      reduction=Reduction(cutoff_hz=6000.0, max_modes=60))
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(to_mapping(cfg), sort_keys=False))
    return str(path)


def trial_plan(i: int, seed: int, mixed: bool = False):
    """(kind, effect name or None, values, rng) of trial ``i``: 60 % library, 20 % null, 20 % out.

    ``mixed``: kind "mixed", a :data:`MIXED_EFFECTS` effect's values plus
    ``tacho_offset_deg`` (the crank angle of the tacho edge, +-1.5-4 deg).
    """
    if mixed:
        rng = np.random.default_rng([seed, i, 2])
        name = MIXED_EFFECTS[int(rng.integers(len(MIXED_EFFECTS)))]
        values = LIB_EFFECTS[name](rng)
        values["tacho_offset_deg"] = float(rng.choice([-1, 1]) * rng.uniform(1.5, 4.0))
        return "mixed", name, values, rng
    rng = np.random.default_rng([seed, i])
    u = (i * 0.618034 + (seed % 7) * 0.1) % 1.0   # low-discrepancy: kinds well mixed for few trials
    if u < 0.2:
        return "null", None, {}, rng
    if u < 0.4:
        return "out_of_library", "extra_impact", {
            "crank_deg": float(rng.uniform(0, 720)), "frequency_hz": float(rng.uniform(1500, 6000)),
            "decay_ms": float(rng.uniform(0.5, 1.5)), "relative_amplitude": float(rng.uniform(2.0, 4.0))}, rng
    names = sorted(LIB_EFFECTS)
    name = names[int(rng.integers(len(names)))]
    return "library", name, LIB_EFFECTS[name](rng), rng


def _jitter_tacho(rec, rng, jitter_s: float, offset_deg: float = 0.0):
    """Rebuild the tacho as 5 V pulses at the original edges plus Gaussian timing jitter,
    the edges moved to crank angle ``offset_deg`` (negative: before TDC).

    The simulated tacho's first high sample is cylinder 1's TDC
    (:func:`pistonslap.engine_model.simulate.tacho_signal`), which
    :func:`~pistonslap.signal.tacho.tacho_pulses` times half a sample before it: the
    TDCs are those times plus half a sample. Each edge is rebuilt as a two-sample
    linear ramp through the trigger level at its time, so it is read back exactly.
    (Until session 23 the edges were rebuilt as one-sample steps from the times read:
    every benchmark recording's tacho then read about one sample before TDC, 0.35 /
    0.47 / 0.70 deg at 1500 / 2000 / 3000 rpm, a nuisance the truth did not state.)
    """
    from pistonslap.recording import Channel
    from pistonslap.signal.tacho import tacho_pulses
    ch = rec["tacho"]
    t = tacho_pulses(ch.data, ch.fs) + 0.5 / ch.fs
    t = t + rng.normal(0.0, jitter_s, t.size) + offset_deg / (6.0 * rec.speed_rpm)
    rec.channels["tacho"] = Channel(tacho_ramps(t, ch.fs, ch.data.size), ch.fs, ch.unit, ch.quantity,
                                    ch.cylinder, ch.location)


def tacho_ramps(edges_s, fs: float, n: int, high_v: float = 5.0, width_s: float = 0.0005) -> np.ndarray:
    """A pulse train of ``n`` samples at ``fs`` whose leading edges cross ``high_v / 2`` at
    ``edges_s`` (s): each edge a linear ramp over two samples, so linear interpolation
    between samples (:func:`~pistonslap.signal.tacho.tacho_pulses`) reads it exactly."""
    x = np.zeros(n)
    w = width_s * fs
    for e in np.asarray(edges_s, float) * fs:
        lo, hi = max(int(np.floor(e)) - 1, 0), min(int(np.ceil(e + w)) + 2, n)
        j = np.arange(lo, hi, dtype=float)        # the pulse's own samples only
        up = np.clip(0.5 + (j - e) / 2.0, 0.0, 1.0)
        down = np.clip(0.5 - (j - e - w) / 2.0, 0.0, 1.0)
        x[lo:hi] = np.maximum(x[lo:hi], high_v * np.minimum(up, down))
    return x


def _crank_to_time(rec):
    """Function crank angle (deg, cumulative from the first firing pulse) -> time (s)."""
    from pistonslap.signal.tacho import firing_pulses, tacho_pulses
    ch = rec["tacho"]
    pulses = tacho_pulses(ch.data, ch.fs)
    p1 = rec["pressure_1"].data if "pressure_1" in rec else None
    fp = firing_pulses(pulses, ch.fs, pressure=p1, vibration=rec["accel"].data)
    allp = np.asarray(fp.all_pulses_s)
    theta = np.arange(allp.size) * 360.0
    return lambda deg: np.interp(deg, theta, allp, left=np.nan, right=np.nan), allp.size // 2


def _add_impact(rec, eff, band_energy_ref):
    """Add a damped ring at a fixed crank angle in every cycle; returns the added signal."""
    from pistonslap.recording import Channel
    ch = rec["accel"]
    to_t, n_cyc = _crank_to_time(rec)
    n = ch.data.size
    t = np.arange(n) / ch.fs
    add = np.zeros(n)
    amp = eff["relative_amplitude"] * band_energy_ref
    tau = eff["decay_ms"] * 1e-3
    for c in range(-1, n_cyc + 1):
        t0 = to_t(c * 720.0 + eff["crank_deg"])
        if not np.isfinite(t0):
            continue
        m = (t >= t0) & (t < t0 + 8 * tau)
        tt = t[m] - t0
        add[m] += amp * np.sin(2 * np.pi * eff["frequency_hz"] * tt) * np.exp(-tt / tau)
    rec.channels["accel"] = Channel(ch.data + add, ch.fs, ch.unit, ch.quantity, ch.cylinder, ch.location)
    return add


def truth_window(rec_with, add, eff, spec) -> tuple[float, float]:
    """Crank extent (deg) where the added impact's cycle-averaged band energy is >= 25 % of its peak."""
    from pistonslap.recording import Channel, Recording
    from pistonslap.explain.features import align
    r = Recording(rec_with.speed_rpm, rec_with.load_Nm, "impact", "simulation",
                  {"accel": Channel(add, rec_with["accel"].fs, "m/s^2", "acceleration"),
                   "tacho": rec_with["tacho"], **({"pressure_1": rec_with["pressure_1"]}
                                                  if "pressure_1" in rec_with else {})})
    a = align(r, spec)
    b = int(np.argmin([abs(math.log(eff["frequency_hz"] / math.sqrt(lo * hi))) for lo, hi in a.bands_hz]))
    prof = a.mean_energy[b]
    k = int(np.argmax(prof))
    w = a.window_edges_deg[1] - a.window_edges_deg[0]
    lo = hi = k
    nw = prof.size
    while prof[(lo - 1) % nw] >= 0.25 * prof[k] and hi - lo < nw - 1:
        lo -= 1
    while prof[(hi + 1) % nw] >= 0.25 * prof[k] and hi - lo < nw - 1:
        hi += 1
    return lo * w, (hi + 1) * w


def ring_oracle(recs_with, recs_without, window, spec=None) -> dict:
    """Could explain's locate step see the added ring at all? Its regions when the model
    is perfect: each recording compared with itself without the ring (same cycles,
    gain, noise and tacho), on explain's own yardstick (the recording's cycle scatter
    and the model floor; the model's own per-cycle spread left out, so an upper bound).

    Returns ``{"iou", "detectable", "n_regions"}``: the best IoU of a region's crank
    window with ``window`` (deg), and whether it reaches 0.5 - the out-of-library
    counterpart of the library trials' "truth passes explain's own test".
    """
    from pistonslap.explain.features import FeatureSpec, align
    from pistonslap.explain.locate import compare_all, find_regions
    spec = spec or FeatureSpec()
    a = [align(r, spec) for r in recs_with]
    b = [align(r, spec) for r in recs_without]
    regions = find_regions(compare_all(a, b), a[0].bands_hz, a[0].window_edges_deg)
    ious = [circular_iou(tuple(r.crank_deg), tuple(window)) for r in regions]
    best = max(ious, default=0.0)
    return {"iou": best, "detectable": best >= 0.5, "n_regions": len(regions)}


def circular_iou(a, b, period=720.0) -> float:
    grid = np.arange(0, period, 0.5) + 0.25

    def inside(iv):
        lo, hi = iv
        return ((grid - lo) % period) < (hi - lo) if hi - lo < period else np.ones_like(grid, bool)
    A, B = inside(a), inside(b)
    u = np.sum(A | B)
    return float(np.sum(A & B) / u) if u else 0.0


def make_recordings(i, seed, ops, workdir: Path, args, plan=None):
    """Simulate the truth model at ``ops``; returns (paths, truth dict).

    ``plan``: (kind, effect, values, rng) instead of :func:`trial_plan`'s for trial ``i``.
    """
    from pistonslap.engine_model import default_engine
    from pistonslap.engine_model.simulate import simulate
    from pistonslap.explain.features import FeatureSpec
    from pistonslap.explain.library import library_by_name
    from pistonslap.recording import Channel
    kind, name, values, rng = plan or trial_plan(i, seed, getattr(args, "mixed", False))
    eng = default_engine()
    tacho_deg = 0.0
    if kind == "mixed":
        values = dict(values)
        tacho_deg = values.pop("tacho_offset_deg")
    truth = {"kind": kind, "effect": name or "none", "values": values}
    if kind == "mixed":
        truth["tacho_offset_deg"] = tacho_deg
    nuis = {"noise_rel": float(rng.uniform(0.02, 0.06)), "gain": float(rng.uniform(0.8, 1.25)),
            "tacho_jitter_s": float(rng.uniform(2e-6, 1e-5)), "cov": 0.01,
            "block_damping_factor": float(1.0 + rng.choice([-1, 1]) * rng.uniform(0.05, 0.15))}
    truth["nuisances"] = nuis
    truth_eng = eng.with_overrides({"combustion.cov_peak_pressure": nuis["cov"]})
    filt = None
    if kind in ("library", "mixed"):
        cand = library_by_name([name], eng)[0]
        if cand.kind == "model":
            truth_eng = cand.apply(truth_eng, values)
        else:
            filt = (cand, values)
    block = _truth_block(args.block, nuis["block_damping_factor"], eng)
    paths = []
    spec = FeatureSpec()
    windows = []
    with_ring, without_ring = [], []
    for j, (spd, load) in enumerate(ops):
        kw = dict(cycles=args.rec_cycles, warmup_cycles=1, fs=25600.0, seed=int(rng.integers(1 << 30)),
                  block=block, outputs="minimal")
        if args.step_s:
            kw["step_s"] = args.step_s
        rec = simulate(truth_eng, spd, load, **kw)
        # a test-bed recording has no crank-angle channel and does not start on the tacho
        # edge: keep accel/tacho/pressure_1, extended by 15 ms of the run's own other end
        pad = int(0.015 * 25600.0)
        keep = {}
        for k in ("accel", "tacho", "pressure_1"):
            c = rec[k]
            keep[k] = Channel(np.concatenate([c.data[-pad:], c.data, c.data[:pad]]), c.fs, c.unit,
                              c.quantity, c.cylinder, c.location)
        rec.channels = keep
        if filt is not None:
            rec = filt[0].transform(rec, filt[1])
        if kind == "out_of_library":
            from pistonslap.signal.envelope import bandpass
            f = values["frequency_hz"]
            ref = float(np.std(bandpass(rec["accel"].data, 25600.0, (f / 1.5, min(f * 1.5, 11000.0)))))
            add = _add_impact(rec, values, ref)
            windows.append(truth_window(rec, add, values, spec))
        a = rec["accel"]
        x = a.data * nuis["gain"]
        noise = rng.normal(0.0, nuis["noise_rel"] * np.std(x), x.size)
        x = x + noise
        rec.channels["accel"] = Channel(x, a.fs, a.unit, a.quantity, a.cylinder, a.location)
        _jitter_tacho(rec, rng, nuis["tacho_jitter_s"], tacho_deg)
        if kind == "out_of_library":
            # the same recording without the ring, for the detectability oracle only
            x0 = (a.data - add) * nuis["gain"] + noise
            bare = dataclasses.replace(rec, channels={**rec.channels, "accel": Channel(
                x0, a.fs, a.unit, a.quantity, a.cylinder, a.location)}, truth=None)
            with_ring.append(dataclasses.replace(rec, channels=dict(rec.channels), truth=None))
            without_ring.append(bare)
        rec.source = "measurement"
        rec.truth = {"benchmark": json.loads(json.dumps(truth))}
        p = workdir / f"op{j}_{int(spd)}rpm_{int(load)}Nm.h5"
        rec.write(p)
        paths.append(p)
    if windows:
        truth["window_deg"] = windows[len(windows) // 2]
        truth["windows_deg"] = windows
        truth["oracle"] = ring_oracle(with_ring, without_ring, truth["window_deg"], spec)
    return paths, truth


_TRUTH_BLOCKS: dict = {}


def _truth_block(spec, factor, engine):
    """The model's block with its modal damping ratio scaled by ``factor``.

    Damping is applied after the Craig-Bampton reduction, so this "block that
    differs slightly from the model" costs no new FE build.
    """
    key = (spec, round(factor, 4))
    if key not in _TRUTH_BLOCKS:
        from pistonslap.config import replace_path
        from pistonslap.explain.simulator import _block
        base = _block(spec, engine)
        cfg = replace_path(base.config, "damping.zeta", base.config.damping.zeta * factor)
        _TRUTH_BLOCKS[key] = type(base)(cfg, engine, patch_heights_m=base.patch_heights_m)
    return _TRUTH_BLOCKS[key]


def score(truth: dict, rep: dict) -> dict:
    kind = truth["kind"] or "null"   # /truth stores None as "null" (resumed trials)
    found = rep["found"]
    first = found[0]["physics"] if found else None
    res = rep["residual"]
    hb, ha = res.get("held_out_before"), res.get("held_out_after")
    red = (1 - ha / hb) if hb else None
    exb = max(hb - 1.0, 1e-9) if hb else None
    red_excess = (1 - max(ha - 1.0, 0.0) / exb) if hb else None
    tr = (res.get("reference_models") or {}).get("truth") or {}
    ht = tr.get("held_out")
    out = {"kind": kind, "effect": truth["effect"], "first": first or ("unexplained" if rep["unexplained"]
                                                                        else "nothing"),
           "found": [f["physics"] for f in found], "held_out_reduction": red,
           "held_out_excess_reduction": red_excess, "verdict": rep["verdict"],
           "held_out_before": hb, "held_out_after": ha, "held_out_truth": ht,
           "truth_reduction": (1 - ht / hb) if (hb and ht is not None) else None}
    if kind == "mixed":
        out.update(_score_mixed(truth, found))
    elif kind == "library":
        out["right_first"] = first == truth["effect"]
        # could these recordings tell the truth from noise at all? explain's own forward
        # test of the true term at the fit points (None: a report without it)
        out["detectable"] = (tr.get("test") or {}).get("passes")
        kp = KEY_PARAM[truth["effect"]]
        tv = truth["values"][kp]
        if first == truth["effect"]:
            fv = found[0]["parameters"][kp]["value"]
            out["true_value"], out["fitted_value"] = tv, fv
            ci = found[0]["parameters"][kp].get("ci95")
            if ci:
                out["ci95"] = ci
                out["ci_covers"] = bool(ci[0] <= tv <= ci[1])
            out["param_ok"] = _param_ok(truth["effect"], fv, tv)
        else:
            out["param_ok"] = False
    elif kind == "null":
        out["false_positive"] = bool(found)
    else:
        tw = truth["window_deg"]
        ious = [circular_iou(tuple(u["crank_deg"]), tw) for u in rep["unexplained"]]
        out["true_window"] = tw
        out["iou"] = max(ious) if ious else 0.0
        out["unexplained_ok"] = bool(ious) and max(ious) >= 0.5
        # could a perfect model's comparison have located it? (None: trials made before)
        out["detectable"] = (truth.get("oracle") or {}).get("detectable")
    return out


def _param_ok(name: str, fitted: float, true: float) -> bool:
    """The issue's parameter score: within 10 % (timing within 1 deg of crank angle)."""
    return abs(fitted - true) <= (1.0 if name == "ignition_timing" else 0.1 * abs(true))


def _frac(xs) -> str:
    xs = [bool(x) for x in xs]
    return f"{np.mean(xs):.0%} ({sum(xs)}/{len(xs)})" if xs else "n/a (0 trials)"


def _score_mixed(truth: dict, found: list) -> dict:
    """Both effects of a mixed trial: the model effect (named first, parameter within 10 %)
    and the tacho edge (named, within 1 deg)."""
    by = {f["physics"]: f for f in found}
    name, kp = truth["effect"], KEY_PARAM[truth["effect"]]
    out = {"right_first": bool(found) and found[0]["physics"] == name, "effect_named": name in by,
           "tacho_named": "tacho_offset" in by, "true_tacho_deg": truth["tacho_offset_deg"]}
    out["param_ok"] = name in by and _param_ok(name, by[name]["parameters"][kp]["value"],
                                               truth["values"][kp])
    if out["tacho_named"]:
        v = by["tacho_offset"]["parameters"]["tacho_offset_deg"]["value"]
        out["fitted_tacho_deg"] = v
        out["tacho_ok"] = abs(v - truth["tacho_offset_deg"]) <= 1.0
    else:
        out["tacho_ok"] = False
    out["both_ok"] = bool(out["effect_named"] and out["tacho_ok"])
    return out


def run_trial(i, args, out: Path):
    from pistonslap.engine_model import default_engine
    from pistonslap.explain import pipeline
    from pistonslap.explain.selector import SelectorSettings
    from pistonslap.explain.simulator import SimSettings
    from pistonslap.recording import Recording
    tdir = out / "trials"
    tdir.mkdir(parents=True, exist_ok=True)
    fn = tdir / f"trial_{i:03d}.json"
    if fn.exists():
        return json.loads(fn.read_text())
    t0 = time.perf_counter()
    work = out / "work" / f"trial_{i:03d}"
    work.mkdir(parents=True, exist_ok=True)
    ops = OPS[args.ops]
    tfile = work / "truth.json"
    if tfile.exists():      # resume: the truth recordings of this trial are already made
        truth = json.loads(tfile.read_text())
        paths = [Path(p) for p in truth.pop("_paths")]
    else:
        paths, truth = make_recordings(i, args.seed, ops, work, args)
        tfile.write_text(json.dumps({**truth, "_paths": [str(p) for p in paths]}, default=str))
    t_rec = time.perf_counter() - t0
    recs = [Recording.read(p) for p in paths]          # blinded: /truth is not read
    st = pipeline.ExplainSettings(sim=SimSettings(cycles=args.cycles, block=args.block, step_s=args.step_s),
                                  selector=SelectorSettings(max_terms=args.max_terms,
                                                            shortlist=args.shortlist,
                                                            pressure_share=not getattr(
                                                                args, "no_pressure_share", False),
                                                            inflation=getattr(args, "inflation", "all"),
                                                            **({} if args.screen_grid is None else
                                                               {"screen_grid": args.screen_grid})),
                                  workers=args.workers,
                                  cache_dir=str(getattr(args, "cache", None) or out / "sim_cache"))
    t1 = time.perf_counter()
    # the truth model as explain's library writes it (null: the model as given), scored
    # beside the fit: the held-out residual a perfect answer would leave
    ref = {"truth": ({truth["effect"]: truth["values"]} if truth["kind"] == "library" else {})}
    if truth["kind"] == "mixed":
        ref["truth"] = {truth["effect"]: truth["values"],
                        "tacho_offset": {"tacho_offset_deg": truth["tacho_offset_deg"]}}
    rep = pipeline.explain(default_engine(), recs, work / "explain", st, reference_models=ref,
                           progress=(lambda m: print(f"    {m}", flush=True)) if args.verbose else None)
    t_exp = time.perf_counter() - t1
    s = score(truth, rep)
    s.update({"trial": i, "truth": truth, "seconds_recordings": t_rec, "seconds_explain": t_exp,
              "timing": rep["timing_s"]})
    fd, tmp = tempfile.mkstemp(dir=tdir, suffix=".tmp")
    with os.fdopen(fd, "w") as fh:
        json.dump(s, fh, indent=1, default=str)
    os.replace(tmp, fn)
    return s


def _detectable_lines(rows, test: str, figures) -> list[str]:
    """The figures over the trials whose effect the recordings show (``detectable``: the
    library truth passes explain's own test, an out-of-library ring is located by a perfect
    model), and the trials that are not; none when no trial says."""
    det = [r for r in rows if r.get("detectable") is not None]
    if not det:
        return []
    yes = [r for r in det if r["detectable"]]
    out = [f"  {test} (detectable) in {_frac([r['detectable'] for r in det])}; of those: "
           + ", ".join(f"{name} {_frac([r[key] for r in yes])}" for name, key in figures)]
    no = [r for r in det if not r["detectable"]]
    if no:
        out.append("  not detectable: " + "; ".join(
            f"trial {r.get('trial', '?')} {r['effect']} -> {r['first']}" for r in no))
    return out


def summarize(rows: list[dict]) -> str:
    lines = []
    lib = [r for r in rows if r["kind"] == "library"]
    nul = [r for r in rows if r["kind"] == "null"]
    oot = [r for r in rows if r["kind"] == "out_of_library"]
    mix = [r for r in rows if r["kind"] == "mixed"]
    if mix and len(mix) == len(rows):
        return summarize_mixed(mix)
    lines.append(f"trials: {len(rows)} (library {len(lib)}, null {len(nul)}, out-of-library {len(oot)})")
    # confusion table: truth -> first named
    truths = sorted({r["effect"] for r in rows})
    preds = sorted({r["first"] for r in rows})
    w = max([len(t) for t in truths + preds] + [8])
    lines.append("confusion (rows: truth, columns: first named)")
    lines.append(" " * (w + 1) + " ".join(p[:w].rjust(w) for p in preds))
    for t in truths:
        cnt = [sum(1 for r in rows if r["effect"] == t and r["first"] == p) for p in preds]
        lines.append(t.ljust(w + 1) + " ".join(str(c).rjust(w) for c in cnt))

    red = [r["held_out_reduction"] for r in lib if r.get("held_out_reduction") is not None]
    rex = [r["held_out_excess_reduction"] for r in lib if r.get("held_out_excess_reduction") is not None]
    lines.append(f"right physics named first: {_frac([r['right_first'] for r in lib])}   target >= 90%")
    lines.append(f"parameter within 10% (timing 1 deg): {_frac([r['param_ok'] for r in lib])}   target (of library trials)")
    lines.append(f"held-out residual down >= 50%: {_frac([x >= 0.5 for x in red])}; median reduction "
                 f"{np.median(red) if red else float('nan'):.0%} (of mean z^2), "
                 f"{np.median(rex) if rex else float('nan'):.0%} (of the excess over 1)   target >= 50%")
    tru = [r for r in lib if r.get("held_out_truth") is not None]
    if tru:
        lines.append("  the truth model's own held-out residual (the best any answer can do): median "
                     f"{np.median([r['held_out_truth'] for r in tru]):.2f}; it is down >= 50% in "
                     f"{_frac([r['truth_reduction'] >= 0.5 for r in tru])}")
        lines.append("  held-out residual down >= 50% or no more than 10% above the truth model's: "
                     f"{_frac([r['held_out_reduction'] >= 0.5 or r['held_out_after'] <= 1.1 * r['held_out_truth'] for r in tru])}")
    lines += _detectable_lines(lib, "the truth passes explain's own test at the fit points",
                               (("right physics first", "right_first"), ("parameter within 10%", "param_ok")))
    lines.append(f"null trials with something found: {_frac([r['false_positive'] for r in nul])}   target <= 5%")
    lines.append(f"null trials saying exactly 'nothing missing': {_frac([r['verdict'] == 'nothing missing' for r in nul])}")
    lines.append(f"out-of-library unexplained with IoU >= 0.5: {_frac([r['unexplained_ok'] for r in oot])}   target >= 90%")
    lines += _detectable_lines(oot, "a perfect model's comparison locates the ring (IoU >= 0.5)",
                               (("unexplained with IoU >= 0.5", "unexplained_ok"),))
    # the IoU score does not see a library name given beside the unexplained ring
    forced = [r for r in oot if r.get("found")]
    lines.append(f"out-of-library trials that also named library physics (a forced name): "
                 f"{_frac([bool(r.get('found')) for r in oot])}   target none"
                 + (" - " + "; ".join(f"trial {r.get('trial', '?')} {', '.join(r['found'])}" for r in forced)
                    if forced else ""))
    cov = [r["ci_covers"] for r in lib if "ci_covers" in r]
    lines.append(f"CI95 covers the true value (right-first trials): {_frac(cov)}")
    te = [r["seconds_explain"] for r in rows]
    lines.append(f"explain time per trial: median {np.median(te):.0f} s, max {np.max(te):.0f} s "
                 f"(machine shared, loaded; simulation cache shared between trials)")
    tm = [r.get("timing", {}) for r in rows]
    keys = ("simulation_wait", "sensitivities", "fits", "simulations_run")
    parts = []
    for k in keys:
        v = [t[k] for t in tm if isinstance(t.get(k), (int, float))]
        if v:
            parts.append(f"{k} median {np.median(v):.0f} (total {np.sum(v):.0f})")
    if parts:
        lines.append("  where it went: " + "; ".join(parts))
    new_sims = [t["simulations_run"] for t in tm if t.get("simulations_run")]
    wait = [t["simulation_wait"] for t in tm if t.get("simulations_run")]
    if new_sims:
        lines.append(f"  seconds per simulation run: {np.sum(wait) / np.sum(new_sims):.1f} "
                     f"({int(np.sum(new_sims))} simulations)")
    return "\n".join(lines)


def summarize_mixed(rows: list[dict]) -> str:
    """Figures of ``--mixed`` trials (a model effect plus a tacho edge off TDC)."""
    lines = [f"mixed trials: {len(rows)} (a piston/film effect and a tacho edge off TDC in each)",
             f"model effect named first: {_frac([r['right_first'] for r in rows])}",
             f"model effect named: {_frac([r['effect_named'] for r in rows])}; its parameter within "
             f"10%: {_frac([r['param_ok'] for r in rows])}",
             f"tacho offset named: {_frac([r['tacho_named'] for r in rows])}; within 1 deg: "
             f"{_frac([r['tacho_ok'] for r in rows])}",
             f"both named (tacho within 1 deg): {_frac([r['both_ok'] for r in rows])}"]
    red = [r["held_out_reduction"] for r in rows if r.get("held_out_reduction") is not None]
    if red:
        lines.append(f"held-out residual down >= 50%: {_frac([x >= 0.5 for x in red])}; median "
                     f"reduction {np.median(red):.0%}")
    for r in rows:
        lines.append(f"  trial {r.get('trial', '?')}: {r['effect']} + tacho "
                     f"{r['true_tacho_deg']:+.1f} deg -> {', '.join(r['found']) or r['first']}"
                     + (f" (tacho {r['fitted_tacho_deg']:+.1f} deg)" if r.get("tacho_named") else ""))
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--first", type=int, default=0, help="index of the first trial")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--out", default="benchmarks/out/explain")
    ap.add_argument("--ops", type=int, choices=(1, 2, 3, 9), default=3, help="operating points per trial")
    ap.add_argument("--cycles", type=int, default=1, help="engine cycles per explain simulation")
    ap.add_argument("--rec-cycles", type=int, default=4, help="engine cycles per truth recording")
    ap.add_argument("--max-terms", type=int, default=2, help="most physics terms explain may add")
    ap.add_argument("--shortlist", type=int, default=2, help="candidates fitted per forward step")
    ap.add_argument("--screen-grid", type=int, default=None,
                    help="grid points screening a one-parameter model candidate "
                         "(default: SelectorSettings's)")
    ap.add_argument("--block", default="default", help="block YAML/name (flexible block)")
    ap.add_argument("--step-s", type=float, default=None, help="solver step (s) for truth and model")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--summary", action="store_true", help="only summarise finished trials")
    ap.add_argument("--verbose", action="store_true")
    ap.add_argument("--mixed", action="store_true",
                    help="two effects per trial: a piston/film effect and a tacho edge off TDC")
    ap.add_argument("--no-pressure-share", action="store_true",
                    help="judge every term on the located excess only (SelectorSettings.pressure_share)")
    ap.add_argument("--inflation", choices=("all", "cells"), default="all",
                    help="which features the cells' correlation inflation divides "
                         "(SelectorSettings.inflation)")
    ap.add_argument("--cache", default=None, help="simulation cache folder (default OUT/sim_cache)")
    ap.add_argument("--coarse-block", action="store_true",
                    help="use a coarse block (first-order mesh, 6 kHz reduction) written to OUT")
    args = ap.parse_args(argv)
    out = Path(args.out)
    if args.coarse_block:
        args.block = coarse_block_yaml(out / "coarse_block.yaml")
    rows = []
    for i in range(args.first, args.first + args.trials):
        fn = out / "trials" / f"trial_{i:03d}.json"
        if args.summary:
            if fn.exists():
                row = json.loads(fn.read_text())
                rp = out / "work" / f"trial_{i:03d}" / "explain" / "report.json"
                if rp.exists():      # re-score from the stored report (scoring may have grown)
                    row.update(score(row["truth"], json.loads(rp.read_text())))
                rows.append(row)
            continue
        kind, name, values, _ = trial_plan(i, args.seed, args.mixed)
        print(f"trial {i}: running ({'cached' if fn.exists() else 'new'})", flush=True)
        r = run_trial(i, args, out)
        print(f"trial {i}: truth {r['effect']} -> first {r['first']} ({r['verdict']}); "
              f"explain {r['seconds_explain']:.0f} s", flush=True)
        rows.append(r)
    if rows:
        print(summarize(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
