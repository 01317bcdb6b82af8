"""The main job: ``pistonslap run``.

Simulate the training study, make the virtual rig's test recordings and a
separate calibration set, extract envelope features, train the three-stage
diagnosis on simulation only, diagnose the rig recordings and write a report
folder. Every stage's output lives in the work folder, keyed by its inputs,
so a killed run resumes where it stopped and a second run simulates nothing::

    DIR/run.json            marker + the settings of the last run
    DIR/blocks/             block YAML written when no bundled block exists
    DIR/train_cases/        CaseStore of the training study (pistonslap.cases)
    DIR/rig_cases/          CaseStore of the rig's test recordings
    DIR/calibration_cases/  CaseStore of the calibration recordings
    DIR/features/<case>-<settings>.npz   envelope features per recording
    DIR/train/<key>/        selection + hidden-size tables + the model
    DIR/model/              the trained model (``pistonslap diagnose --model DIR/model``)
    DIR/report/             index.html, PNG figures, results.json

What reaches training: the simulated study's features and labels, and two
things measured on the calibration recordings (rig runs at normal clearance
with their own seeds, never the test recordings): the *amplitude variation*
applied to the simulated features, and the *normal level*, harmonic by
harmonic and operating point by operating point, the detector's inputs (and
the PNN's normal-referenced phases) are referenced to
(``RunConfig.level_reference``). Nothing
from the test recordings reaches training, feature selection or scaling;
their ``/truth`` is read only by :mod:`pistonslap.report.scoring`.
"""
from __future__ import annotations

import dataclasses
import json
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .config import ConfigError, PistonslapError, check_choice, check_range

#: channels kept from every simulation (the rest is not needed downstream)
KEEP_CHANNELS = ("accel", "tacho", "pressure_1")
#: bump when the meaning of a cached stage output changes
PIPELINE_SCHEMA = 4
#: what the report holds; a new value rebuilds reports (not the simulations or the model)
REPORT_VERSION = 6    # 2: per-case notes on the level; 3: on the operating point; 4: interpolation wording;
#                       5: the crank-window maps' second opinion (detection, cylinder); 6: names its rig
MARKER = "run.json"


class RunError(PistonslapError):
    """The main job cannot go on (the message says why and what to do)."""


@dataclass(frozen=True)
class RunConfig:
    """Settings of one ``pistonslap run``.

    The defaults are the full job (the bundled ``paper`` study and ``default``
    rig). ``RunConfig.quick()`` is the reduced design of ``--quick``.
    ``speeds_rpm``/``loads_Nm`` restrict the study, rig and calibration
    grids to a subset (None = all); ``fault_states``/``rig_states`` restrict
    them to named fault states (None = all).
    """
    study: str = "paper"
    rig: str = "default"
    #: engine YAML path (or bundled name) the training study simulates instead of its own,
    #: e.g. the ``updated_engine.yaml`` of ``pistonslap explain``; None = the study's engine.
    #: The rig keeps its own engine.
    engine: str | None = None
    #: block YAML name/path for training and rig (the rig applies its own
    #: ``block_overrides``); default the bundled sweep block ``3sfe_sweep``
    #: (coarse mesh, modes to 8 kHz, 119 coordinates: ~6 CPU s per engine cycle
    #: against ~13 for ``3sfe_coarse``); "default" = the built-in BlockConfig defaults
    block: str = "3sfe_sweep"
    #: engine cycles recorded per case (after warm-up). 4 is the least that works on
    #: simulations: a simulated record starts on the cylinder-1 firing pulse, whose
    #: edge the tacho detector cannot see, so the first complete firing-anchored
    #: cycle starts at 720 deg and 4 recorded cycles give the 2 the features need
    cycles: int = 4
    #: engine cycles recorded per *training* case; None = ``cycles``. The simulated slap is
    #: not periodic (the envelope RMS of two two-cycle blocks of one 4-cycle 6x simulation
    #: differ by 10-38 %): more cycles average the training targets steadier (measured at 8:
    #: steadier in simulation, not nearer the rig's ratings; README)
    training_cycles: int | None = None
    warmup_cycles: int = 1
    speeds_rpm: tuple | None = None
    loads_Nm: tuple | None = None
    fault_states: tuple | None = None
    rig_states: tuple | None = None
    #: calibration set: rig runs at normal clearance at these points (every point of the
    #: test design: the normal baseline a condition monitor keeps per operating point) ...
    calibration_points: tuple = tuple((s, q) for s in (1500.0, 2000.0, 3000.0)
                                      for q in (50.0, 80.0, 110.0))
    calibration_repeats: int = 3    #: ... this many times each (own seeds)
    band_hz: tuple = (400.0, 3200.0)
    n_harmonics: int = 40
    k_amplitude: int = 10           #: amplitude features chosen by the GA (seed: 10)
    n_phase: int = 4                #: phase features for the PNN (seed: 4)
    ga_generations: int = 30
    ga_population: int = 24
    #: MLP1 as a bagged ensemble of this many members, member i trained on its own variation
    #: draw (seed + i) with its own GA selection and hidden size; 1 = the seed's single MLP1.
    #: Ten seeds of one MLP1 gave 2-5 false alarms of 21 on the rig (mean 3.1, same
    #: simulations); their ten-member average 2 (README)
    detectors: int = 10
    cv: int = 5
    hidden_sizes: tuple = (5, 10, 20, 30)
    #: MLP2 candidates; small sizes too, since with ``severity_inputs="envelope_rms"`` it has one input
    severity_hidden_sizes: tuple = (1, 2, 5, 10)
    #: what MLP2 reads: "envelope_rms" (one robust level, the envelope's harmonic RMS) or
    #: "harmonics" (the seed: the GA-selected amplitudes); see DiagnosisPipeline
    severity_inputs: str = "envelope_rms"
    #: reference MLP1's (and the PNN's) inputs to the engine's own normal envelope measured
    #: on the calibration recordings: "harmonics" = one gain per harmonic and calibration
    #: point (classifiers.reference_harmonic_gains), "level" = one pooled gain
    #: (classifiers.reference_gain), "none" = gain 1 (the seed)
    level_reference: str = "harmonics"
    #: calibration points whose recordings the model update (``model_update="explain"``)
    #: explains (one recording each); the others are not needed to find model physics
    update_points: tuple = ((1500.0, 80.0), (2000.0, 80.0), (3000.0, 80.0))
    #: what MLP1 reads: log amplitudes relative to the simulated normal engine at the row's
    #: operating point (interpolated between trained ones) ("normal"; chosen by the simulation-only CV of the paper study:
    #: Eq. (6) 0.10 against 0.23) or the amplitudes as they are ("none", the seed)
    amplitude_reference: str = "normal"
    #: what the PNN reads: phases of the harmonics' excess over the simulated normal
    #: engine ("normal") or of the harmonics as they are ("none", the seed)
    phase_reference: str = "normal"
    spreads: tuple = (0.05, 0.1, 0.2, 0.4)
    #: how the simulated features are varied: "correlated" (amplitudes by the measured
    #: within-point covariance of the calibration log amplitudes,
    #: :func:`pistonslap.signal.feature_variation_modes`: a colder day moves every harmonic
    #: together; phases as "independent") or "independent" (the seed: each harmonic on its
    #: own, by the spread measured on the calibration recordings). On the default rig,
    #: three ensemble seeds each: false alarms 2-3 against 3-4, Eq. (6) 0.11-0.13 against
    #: 0.16-0.17, 8x rated lower (README)
    variation: str = "correlated"
    #: "explain": before the training study, run ``pistonslap explain`` on the calibration
    #: recordings and simulate the training study with the engine it returns
    #: (:mod:`pistonslap.model_update`); "none": the study's (or ``engine``'s) engine as given
    model_update: str = "none"
    seed: int = 0
    label: str = "full"

    def __post_init__(self):
        check_range("cycles", self.cycles, 4, 100)
        if self.training_cycles is not None:
            check_range("training_cycles", self.training_cycles, 4, 100)
        check_range("warmup_cycles", self.warmup_cycles, 0, 10)
        check_range("calibration_repeats", self.calibration_repeats, 2, 100)
        check_range("cv", self.cv, 2, 20)
        check_range("k_amplitude", self.k_amplitude, 1, self.n_harmonics - 1)
        check_range("detectors", self.detectors, 1, 100)
        check_range("n_phase", self.n_phase, 1, 10)
        check_choice("severity_inputs", self.severity_inputs, ("envelope_rms", "harmonics"))
        check_choice("phase_reference", self.phase_reference, ("normal", "none"))
        check_choice("amplitude_reference", self.amplitude_reference, ("normal", "none"))
        check_choice("model_update", self.model_update, ("none", "explain"))
        check_choice("level_reference", self.level_reference, ("harmonics", "level", "none"))
        check_choice("variation", self.variation, ("independent", "correlated"))

    @classmethod
    def quick(cls, **kw) -> "RunConfig":
        """``--quick``: one load (80 N m), all speeds, cylinders and fault levels."""
        base = dict(loads_Nm=(80.0,), calibration_points=((2000.0, 80.0),), calibration_repeats=3,
                    ga_generations=15, ga_population=16, cv=3, hidden_sizes=(5, 10, 20),
                    severity_hidden_sizes=(1, 2, 5), label="quick")
        base.update(kw)
        return cls(**base)


# ------------------------------------------------------------------ helpers --

def _key(obj) -> str:
    from .cases.study import content_key
    return content_key(obj)


def _say(msg: str) -> None:
    print(f"pistonslap run: {msg}", file=sys.stderr, flush=True)


from .atomic import atomic_write_bytes as _atomic_bytes

def write_json(path, obj) -> Path:
    """JSON (numpy-safe), written atomically."""
    path = Path(path)
    _atomic_bytes(path, json.dumps(_plain(obj), indent=1, allow_nan=False).encode())
    return path


def _plain(v):
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, np.ndarray):
        return [_plain(x) for x in v.tolist()]
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not np.isfinite(v):
        return None  # strict JSON (browsers' JSON.parse refuses NaN)
    if isinstance(v, Path):
        return str(v)
    return v


def _filter_states(states, grid_points, names):
    """Fault states restricted to the grid points (and names); empty ones dropped."""
    pts = set(grid_points)
    out = []
    for fs in states:
        if names is not None and fs.name not in names:
            continue
        if fs.operating_points is None:
            out.append(fs)
            continue
        ops = tuple(op for op in fs.operating_points if (float(op[0]), float(op[1])) in pts)
        if ops:
            out.append(dataclasses.replace(fs, operating_points=ops))
    return tuple(out)


def _grid(grid, speeds, loads):
    from .cases.study import OperatingGrid
    s = tuple(x for x in grid.speeds_rpm if speeds is None or float(x) in {float(v) for v in speeds})
    q = tuple(x for x in grid.loads_Nm if loads is None or float(x) in {float(v) for v in loads})
    if not s or not q:
        raise ConfigError("speeds_rpm/loads_Nm", [speeds, loads],
                          f"a subset of {list(grid.speeds_rpm)} rpm x {list(grid.loads_Nm)} N m")
    return OperatingGrid(s, q)


def _simulation(sim, cfg: RunConfig, cycles: int | None = None):
    return dataclasses.replace(sim, cycles=cycles or cfg.cycles, warmup_cycles=cfg.warmup_cycles,
                               outputs="minimal", channels=KEEP_CHANNELS)


def resolve_block(ref: str, work: Path) -> str:
    """A block YAML path for ``ref``: a path, a bundled name, or (for "default"
    when nothing is bundled) the built-in :class:`BlockConfig` defaults written
    to ``work/blocks/default.yaml``."""
    from .fe_block.config import DATA_DIR, BlockConfig, block_config_mapping
    p = Path(ref)
    if p.suffix and p.is_file():
        return str(p.resolve())
    if (DATA_DIR / f"{ref}.yaml").is_file():
        return str(DATA_DIR / f"{ref}.yaml")
    if ref == "default":
        import yaml
        out = work / "blocks" / "default.yaml"
        text = ("# written by pistonslap run: the built-in BlockConfig defaults (no bundled block)\n"
                + yaml.safe_dump(block_config_mapping(BlockConfig(name="default")), sort_keys=False))
        if not out.is_file() or out.read_text() != text:
            _atomic_bytes(out, text.encode())
        return str(out)
    raise ConfigError("block", ref, "a block YAML path, a bundled block name, or 'default'")


# ------------------------------------------------------------------ designs --

def training_cases(cfg: RunConfig, block_path: str):
    """The training study's cases (restricted as ``cfg`` says)."""
    from .cases.study import expand_study, load_study
    st = load_study(cfg.study)
    grid = _grid(st.operating_points, cfg.speeds_rpm, cfg.loads_Nm)
    states = _filter_states(st.fault_states, grid.points(), cfg.fault_states)
    if not states:
        raise ConfigError("fault_states", cfg.fault_states, "names of the study's fault states")
    st = dataclasses.replace(st, operating_points=grid, fault_states=states, block=block_path,
                             simulation=_simulation(st.simulation, cfg, cfg.training_cycles))
    if cfg.engine is not None:
        st = dataclasses.replace(st, engine=resolve_engine(cfg.engine))
    return st, expand_study(st)


def _resolve(ref: str, load, field: str, allowed: str, missing: str | None = None) -> str:
    """A YAML path for ``ref`` (a path or a bundled name), checked to load with ``load``.

    ``missing``: the field of the error ``load`` raises for a file that is not there, whose
    own "allowed" (e.g. the bundled names) is then said alone instead of nested."""
    p = Path(ref)
    ref = str(p.resolve()) if p.suffix else ref
    try:
        load(ref)
    except (OSError, ValueError) as e:
        if missing is not None and isinstance(e, ConfigError) and e.field == missing:
            raise ConfigError(field, ref, e.allowed) from None
        raise ConfigError(field, ref, f"{allowed} ({e})") from None
    return ref


def resolve_study(ref: str) -> str:
    """A study YAML path for ``ref`` (a path or a bundled study name), checked to load."""
    from .cases.study import load_study
    return _resolve(ref, load_study, "--study", "a study YAML file or a bundled study name")


def resolve_engine(ref: str) -> str:
    """An engine YAML path for ``ref`` (a path or a bundled engine name), checked to load."""
    from .engine_model import load_engine
    return _resolve(ref, load_engine, "engine", "an engine YAML file or a bundled engine name")


def resolve_rig(ref: str) -> str:
    """A rig YAML path for ``ref`` (a path or a bundled rig name), checked to load."""
    from .cases.rig import load_rig
    return _resolve(ref, load_rig, "--rig", "a rig YAML file that loads", missing="rig")


def _rig(cfg: RunConfig, block_path: str):
    from .cases.rig import load_rig
    rig = load_rig(cfg.rig)
    return dataclasses.replace(rig, block=block_path, simulation=_simulation(rig.simulation, cfg))


def rig_cases(cfg: RunConfig, block_path: str):
    """The rig's test cases (blind labels; truth only inside the files)."""
    from .cases.rig import expand_rig
    rig = _rig(cfg, block_path)
    grid = _grid(rig.operating_points, cfg.speeds_rpm, cfg.loads_Nm)
    design = _filter_states(rig.design, grid.points(), cfg.rig_states)
    design = tuple(d if d.operating_points is not None
                   else dataclasses.replace(d, operating_points=tuple(grid.points())) for d in design)
    if not design:
        raise ConfigError("rig_states", cfg.rig_states, "names of the rig design's test cases")
    return expand_rig(dataclasses.replace(rig, design=design, operating_points=grid))


def calibration_cases(cfg: RunConfig, block_path: str):
    """Normal-clearance rig runs for measuring run-to-run variation.

    Same rig (physics, block, measurement chain) as the test recordings, but a
    fault state of its own name, so every run draws its own seed: none of
    these is a test recording.
    """
    from .cases.rig import expand_rig
    from .cases.study import FaultState, OperatingGrid
    rig = _rig(cfg, block_path)
    pts = tuple((float(s), float(q)) for s, q in cfg.calibration_points)
    grid = OperatingGrid(tuple(sorted({s for s, _ in pts})), tuple(sorted({q for _, q in pts})))
    state = FaultState(name="calibration_normal", operating_points=pts,
                       seeds=tuple(range(cfg.calibration_repeats)))
    return expand_rig(dataclasses.replace(rig, name=rig.name + "_calibration", design=(state,),
                                          operating_points=grid))


# ------------------------------------------------------------ simulation ----

def prebuild_blocks(cases, label: str) -> None:
    """Build (or load) each distinct flexible block once, here, before the workers start.

    The reduced matrices land in the block cache on disk, so the workers
    load them instead of all building the same block at once.
    """
    from .cases.runner import build_block
    from .cases.study import canonical_json
    from .engine_model import Engine
    seen = set()
    for c in cases:
        blk = c.content.get("block")
        if not blk:
            continue
        eng = Engine.from_dict(c.content["engine"])
        key = canonical_json([blk["config"], eng.bore, eng.cylinder_spacing, eng.n_cylinders])
        if key in seen:
            continue
        seen.add(key)
        t = time.perf_counter()
        b = build_block(blk, eng)
        b.reduced()
        src = getattr(b, "last_load", {}).get("source", "memory")
        _say(f"{label}: block '{blk['name']}' ready ({len(b.reduced().mode_hz)} modes, {src}, "
             f"{time.perf_counter() - t:.0f} s)")


def simulate_cases(cases, store_dir: Path, label: str, *, workers=None, scheduler=None,
                   backend="local", progress=True):
    """Run (or resume) ``cases`` into a CaseStore; refuse to go on if any failed."""
    from .cases.runner import run_cases
    from .cases.store import CaseStore
    store = CaseStore(store_dir)
    entries = store.entries()
    prebuild_blocks([c for c in cases if not store.is_done(c.case_id, entries)], label)
    s = run_cases(cases, store, backend=backend, workers=workers, scheduler=scheduler,
                  retry_failed=True, progress=progress, label=label)
    if s.failed:
        first = next(iter(s.failures.items()))
        raise RunError(f"{label}: {s.failed} of {s.total} cases failed (first {first[0]}: {first[1]}); "
                       f"see {store_dir}/index.jsonl; run again to retry them")
    return store, s


# --------------------------------------------------------------- features ---

def signal_settings(cfg: RunConfig) -> dict:
    from .cases.study import load_study
    # fs_hz: recordings diagnosed later are resampled to the rate the training features had
    return {"band_hz": [float(cfg.band_hz[0]), float(cfg.band_hz[1])], "n_harmonics": int(cfg.n_harmonics),
            "fs_hz": float(load_study(cfg.study).simulation.fs)}


def case_features(path: Path, case_id: str, settings: dict, cache: Path) -> dict:
    """Envelope features of one recording, cached as ``cache/<case>-<settings>.npz``.

    Reads the recording with :meth:`Recording.read` (never ``/truth``).
    Returns a dict of arrays: amplitude, phase_deg, mean, crank_deg, and
    speed_rpm / load_Nm (nominal, from the file) / tacho_rpm.
    """
    out = cache / f"{case_id}-{_key(settings)}.npz"
    if out.is_file():
        try:
            with np.load(out, allow_pickle=False) as z:
                return {k: z[k] for k in z.files}
        except (OSError, ValueError):
            pass  # torn or foreign file: recompute
    from .recording import Recording
    from .signal import envelope_features
    rec = Recording.read(path)
    f = envelope_features(rec, **settings)
    d = {"amplitude": f.amplitude, "phase_deg": f.phase_deg, "mean": f.mean, "crank_deg": f.crank_deg,
         "speed_rpm": np.float64(rec.speed_rpm), "load_Nm": np.float64(rec.load_Nm),
         "tacho_rpm": np.float64(f.speed_rpm)}
    import io
    buf = io.BytesIO()
    np.savez(buf, **d)
    _atomic_bytes(out, buf.getvalue())
    return d


def store_features(store, cases, settings, cache: Path, label: str) -> list[dict]:
    """Features of every case (in ``cases`` order) with the case id and its index params."""
    entries = store.entries()
    rows = []
    t0 = time.perf_counter()
    for i, c in enumerate(cases):
        f = case_features(store.path_of(c.case_id), c.case_id, settings, cache)
        rows.append({"case_id": c.case_id, "file": str(store.path_of(c.case_id)),
                     "params": entries[c.case_id]["params"], **f})
    _say(f"{label}: features of {len(rows)} recordings ({time.perf_counter() - t0:.1f} s)")
    return rows


# ----------------------------------------------------------------- training --

def crank_map_reference(rows):
    """Crank-window maps of the training recordings (``rows`` from :func:`store_features`), with
    which ``pistonslap diagnose`` tells the firing TDC of a recording without pressure or cam and
    gives a second opinion on the cylinder (:mod:`pistonslap.classifiers.crank_maps`)."""
    from .classifiers.crank_maps import CrankMapReference
    from .recording import Recording
    t0 = time.perf_counter()
    cyl = [int((r["params"].get("slap_cylinders") or [0])[0]) for r in rows]
    ref = CrankMapReference.from_recordings((Recording.read(r["file"]) for r in rows), cyl)
    _say(f"crank-window maps of {len(rows)} training recordings ({time.perf_counter() - t0:.1f} s)")
    return ref


def base_feature_set(rows):
    """One FeatureSet row per simulated training case; labels from the study index."""
    from .classifiers import FeatureSet
    ratio, cyl = [], []
    for r in rows:
        p = r["params"]
        f = np.asarray(p["clearance_factors"], dtype=float)
        slap = list(p.get("slap_cylinders") or [])
        ratio.append(float(f.max()) if slap else 1.0)
        cyl.append(int(slap[0]) if slap else 0)
    return FeatureSet(np.vstack([r["amplitude"] for r in rows]), np.vstack([r["phase_deg"] for r in rows]),
                      [float(r["speed_rpm"]) for r in rows], [float(r["load_Nm"]) for r in rows],
                      ratio, cyl, np.arange(len(rows)))


def choose_phase_harmonics(phase_selection, n: int, n_cylinders: int = 4) -> tuple[int, ...]:
    """The ``n`` best-clustered harmonics, making sure at least one is odd.

    An even harmonic (k cycles per 720 deg) cannot tell apart cylinders that
    fire 360 deg apart (1/4 and 3/2: their phases differ by k x 180 deg; seed
    section 3.4: harmonic 2 separates 1/4 from 3/2 only); an odd one can.
    A second odd harmonic was tried (a choice by simulation-only CV): PNN CV
    error 0.145 -> 0.162 on the paper study, so one is kept.
    """
    rank = [int(h) for h in phase_selection.ranking]
    chosen = rank[:n]
    if not any(h % 2 for h in chosen):
        odd = [h for h in rank if h % 2]
        if odd:
            chosen = chosen[:-1] + [odd[0]]
    return tuple(chosen)


class _Fixed:
    """Stand-in for a SelectionTable when only one candidate is given (no CV run)."""

    def __init__(self, param, value):
        self.param, self.best = param, value

    def rows(self):
        return []


def _select(est, X, y, values, *, param="hidden_layer_sizes", **kw):
    from .classifiers import select_hidden_size
    values = list(values)
    if len(values) == 1:
        return _Fixed(param, values[0])
    return select_hidden_size(est, X, y, values, param=param, **kw)


def severity_size_choice(cv_best, candidates, *, cases_held_out: bool):
    """MLP2's hidden size: the CV best, or the smallest candidate when the CV folds
    could not hold out whole cases.

    Folds that split the variations of one simulated case measure how well a net
    fits that case's scatter, not how it carries over to another case, so they
    give no evidence for a larger net (and larger ones extrapolate worse).

    Returns
    -------
    size, note : the chosen size and a note for the report ("" if the CV best).
    """
    candidates = list(candidates)
    if cases_held_out or len(candidates) < 2:
        return cv_best, ""
    small = min(candidates, key=lambda h: int(np.sum(h)))
    return small, f"; so the smallest candidate ({small}) is used, not the CV best ({cv_best})"


def train(cfg: RunConfig, train_rows, calib_rows, out_dir: Path, n_variations: int):
    """Feature selection, hidden sizes, fit; returns (pipeline, info dict).

    The L-BFGS fits that stop at ``max_iter`` (inside the GA's and the hidden-size
    cross-validation, mostly) are counted into ``info["fits_at_max_iter"]`` and said once,
    instead of one scikit-learn warning each; other warnings pass through.
    """
    import warnings

    from sklearn.exceptions import ConvergenceWarning
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ConvergenceWarning)
        pipe, info = _train(cfg, train_rows, calib_rows, out_dir, n_variations)
    n = 0
    for w in caught:
        if issubclass(w.category, ConvergenceWarning):
            n += 1
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    if n:
        _say(f"{n} network fits (GA and CV candidates included) stopped at their iteration limit")
    info["fits_at_max_iter"] = n
    write_json(out_dir / "train.json", info)
    return pipe, info


def _detector_member(cfg: RunConfig, base, seed: int, variation, apts_aB, who: str) -> dict:
    """One MLP1 member: its variation draw (``seed``), GA selection and hidden-size table."""
    from .classifiers import DetectionMLP, build_seed_design
    from .classifiers.normal_engine import excess_log_amplitudes
    from .signal import select_amplitude_features
    t = time.perf_counter()
    n_slap, n_norm, rel_std, modes = variation
    design = build_seed_design(base, n_slap=n_slap, n_normal=n_norm, rel_std=rel_std, seed=seed,
                               log_amplitude_modes=modes)
    det_X = design.amplitudes
    if apts_aB is not None:  # MLP1's inputs, as DiagnosisPipeline makes them
        det_X = excess_log_amplitudes(design.amplitudes, design.speed_rpm, design.load_Nm, *apts_aB)
    _say(f"{who}GA amplitude selection (k={cfg.k_amplitude}, inside {cfg.cv} CV folds) ...")
    sel = select_amplitude_features(det_X, design.y_slap, k=cfg.k_amplitude, cv=cfg.cv, seed=seed,
                                    generations=cfg.ga_generations, population=cfg.ga_population)
    t_sel = time.perf_counter() - t
    tab = _select(DetectionMLP(), det_X[:, sel.selected], design.y_slap, cfg.hidden_sizes,
                  cv=cfg.cv, seed=seed, groups=design.case_id)
    return {"seed": seed, "design": design, "selection": sel, "table": tab,
            "harmonics": tuple(int(i) + 1 for i in sel.selected),
            "selection_s": t_sel, "hidden_size_s": time.perf_counter() - t - t_sel}


def _train(cfg: RunConfig, train_rows, calib_rows, out_dir: Path, n_variations: int):
    from .classifiers import (PNN, DetectionEnsemble, DetectionMLP, DiagnosisPipeline, SeverityMLP,
                              envelope_rms, fitness, severity_from_clearance_ratio)
    from .classifiers.normal_engine import excess_phases, normal_amplitudes, normal_baseline
    from .signal import feature_variation_modes, feature_variation_std, select_phase_features
    timings = {}
    t = time.perf_counter()
    base = base_feature_set(train_rows)
    # run-to-run variation measured on the calibration recordings (normal clearance)
    ca = np.vstack([r["amplitude"] for r in calib_rows])
    groups = np.array([f"{float(r['speed_rpm']):g}/{float(r['load_Nm']):g}" for r in calib_rows])
    amp_cv = feature_variation_std(ca, groups)
    # vary_features perturbs the complex harmonic by rel_std (rms): amplitude
    # relative std ~ rel_std / sqrt(2), so sqrt(2) x the measured one
    rel_std = np.sqrt(2.0) * amp_cv
    modes = feature_variation_modes(ca, groups) if cfg.variation == "correlated" else None
    n_slap = int(np.sum(base.y_slap == 1)) * n_variations
    n_norm = int(np.sum(base.y_slap == 0)) * n_variations
    # the simulated healthy engine (no slap, no misfire): the model's normal baseline, the
    # reference of the PNN's phases and of the level (against the calibration recordings)
    hidx = np.array([i for i, r in enumerate(train_rows) if not r["params"].get("slap_cylinders")
                     and not r["params"].get("misfire")], dtype=int)
    if hidx.size == 0:  # baseline: healthy cases, else every normal-clearance case
        hidx = np.flatnonzero(base.y_slap == 0)
    amp_ref = cfg.amplitude_reference if hidx.size else "none"
    # the baseline is the model's own healthy engine: the clean simulations, not the mean of
    # their perturbed copies (the copies train robustness; their mean is not the model)
    baseline_data = (base.amplitudes[hidx], base.phases_deg[hidx], base.speed_rpm[hidx], base.load_Nm[hidx])
    apts_aB = (normal_amplitudes(base.amplitudes[hidx], base.speed_rpm[hidx], base.load_Nm[hidx])
               if amp_ref == "normal" else None)
    timings["design_s"] = time.perf_counter() - t

    _say(f"training set: {n_slap} slap + {n_norm} normal varied rows ({len(base)} simulated cases "
         f"x {n_variations}); variation from {len(calib_rows)} calibration recordings, median "
         f"amplitude CV {np.median(amp_cv):.3f}")
    members = [_detector_member(cfg, base, cfg.seed + m, (n_slap, n_norm, rel_std, modes), apts_aB,
                                f"MLP1 {m + 1}/{cfg.detectors}: " if cfg.detectors > 1 else "")
               for m in range(cfg.detectors)]
    design, amp_sel, det_tab = members[0]["design"], members[0]["selection"], members[0]["table"]
    slap = design.y_slap == 1
    # the detector reads the union of the members' harmonics (member 0's first)
    amp_h = tuple(dict.fromkeys(h for mb in members for h in mb["harmonics"]))
    timings["selection_s"] = sum(mb["selection_s"] for mb in members)
    timings["detector_hidden_size_s"] = sum(mb["hidden_size_s"] for mb in members)
    t = time.perf_counter()
    bslap = base.y_slap == 1
    phase_ref = cfg.phase_reference if hidx.size else "none"
    base_ph = base.phases_deg
    if phase_ref == "normal":
        bpts, bB = normal_baseline(base.amplitudes[hidx], base.phases_deg[hidx], base.speed_rpm[hidx],
                                   base.load_Nm[hidx])
        base_ph = excess_phases(base.amplitudes, base.phases_deg, base.speed_rpm, base.load_Nm, bpts, bB)
    ph_sel = select_phase_features(base_ph[bslap], labels=base.cylinder[bslap], max_harmonic=10)
    ph_h = choose_phase_harmonics(ph_sel, cfg.n_phase)
    _say(f"amplitude harmonics {list(amp_h)}; phase harmonics {list(ph_h)}")
    timings["selection_s"] += time.perf_counter() - t

    t = time.perf_counter()
    ai, pi = np.array(members[0]["harmonics"]) - 1, np.array(ph_h) - 1
    _say("hidden-layer sizes / PNN spread by cross-validated Eq. (6) ...")
    ncyl = np.unique(design.cylinder[slap]).size
    pnn_tab = None
    if ncyl > 1:
        loc_ph = design.phases_deg[slap]
        if phase_ref == "normal":
            dpts, dB = normal_baseline(*baseline_data)
            loc_ph = excess_phases(design.amplitudes[slap], loc_ph, design.speed_rpm[slap],
                                   design.load_Nm[slap], dpts, dB)
        pnn_tab = _select(PNN(), loc_ph[:, pi], design.cylinder[slap], cfg.spreads,
                          cv=cfg.cv, seed=cfg.seed, groups=design.case_id[slap], param="spread")
    sev_template = SeverityMLP(by_cylinder=True)
    # every fold must train every (speed, cylinder) model on both levels: with
    # variations kept together that needs >= 2 base cases per (speed, cylinder,
    # level); with fewer (one-load designs) the folds split variations instead
    keys = np.column_stack([np.round(design.speed_rpm[slap]), design.cylinder[slap],
                            np.round(design.y_severity[slap], 6)])
    per = [np.unique(design.case_id[slap][(keys == k).all(axis=1)]).size for k in np.unique(keys, axis=0)]
    sev_groups, sev_cv = design.case_id[slap], min(cfg.cv, min(per))
    sev_note = "variations of a case kept in one fold"
    if sev_cv < 2:
        sev_groups, sev_cv = None, cfg.cv
        sev_note = ("only one base case per speed, cylinder and level: folds split the variations of a "
                    "case (the CV score is optimistic)")
    sev_X = (envelope_rms(design.amplitudes[slap])[:, None] if cfg.severity_inputs == "envelope_rms"
             else design.amplitudes[slap][:, ai])
    sev_tab = _select(sev_template, sev_X, design.y_severity[slap],
                      cfg.severity_hidden_sizes, cv=sev_cv, seed=cfg.seed, groups=sev_groups,
                      speed_rpm=design.speed_rpm[slap], load_Nm=design.load_Nm[slap],
                      cylinder=design.cylinder[slap])
    sev_best, why = severity_size_choice(sev_tab.best, cfg.severity_hidden_sizes,
                                         cases_held_out=sev_groups is not None)
    sev_note += why
    timings["hidden_size_s"] = time.perf_counter() - t
    det_best = [mb["table"].best for mb in members]
    _say(f"chosen: MLP1 {det_best[0] if len(det_best) == 1 else det_best} hidden, PNN spread "
         f"{pnn_tab.best if pnn_tab else PNN().spread}, MLP2 {sev_best} hidden")

    t = time.perf_counter()
    detector, det_rows = DetectionMLP(hidden_layer_sizes=det_tab.best), None
    if len(members) > 1:
        col = {h: j for j, h in enumerate(amp_h)}
        detector = DetectionEnsemble(feature_sets=[[col[h] for h in mb["harmonics"]] for mb in members],
                                     hidden_layer_sizes=det_best)
        ds = [mb["design"] for mb in members]
        det_rows = (np.vstack([d.amplitudes for d in ds]), np.concatenate([d.y_slap for d in ds]),
                    np.concatenate([d.speed_rpm for d in ds]), np.concatenate([d.load_Nm for d in ds]),
                    np.concatenate([np.full(len(d), i) for i, d in enumerate(ds)]))
    pipe = DiagnosisPipeline(
        detector=detector,
        locator=PNN(spread=pnn_tab.best) if pnn_tab else PNN(),
        rater=sev_template.set_params(hidden_layer_sizes=sev_best),
        amplitude_harmonics=amp_h, phase_harmonics=ph_h, signal_settings=signal_settings(cfg),
        # MLP2 on harmonics reads member 0's (its CV above); the union is the ensemble's
        severity_harmonics=(members[0]["harmonics"] if len(members) > 1
                            and cfg.severity_inputs == "harmonics" else None),
        severity_inputs=cfg.severity_inputs, phase_reference=phase_ref, amplitude_reference=amp_ref,
        severity_floor=severity_from_clearance_ratio(1.0),
    ).fit(**design.fit_kwargs(), baseline_data=baseline_data, detector_rows=det_rows)
    timings["fit_s"] = time.perf_counter() - t
    flat = uninformative_raters(pipe.rater_)
    for speed, cyl in flat:
        _say(f"warning: MLP2 for {speed:g} rpm, cylinder {cyl} learned nothing (its weights are 0: its "
             "input does not separate 3x from 6x there); it rates every recording the mean target")
    st = pipe.stages(design.amplitudes, design.phases_deg, design.speed_rpm, design.load_Nm)
    # set after fitting and the training-fit scores: training rows are on the model's scale
    gain, gain_points, table = 1.0, [], None
    cs, cq = [float(r["speed_rpm"]) for r in calib_rows], [float(r["load_Nm"]) for r in calib_rows]
    if cfg.level_reference != "none" and hasattr(pipe, "baseline_"):
        gain, gain_points = pipe.reference_gain_from(ca, cs, cq)
    if cfg.level_reference == "harmonics" and hasattr(pipe, "baseline_"):
        table, gain_points = pipe.reference_gains_from(ca, cs, cq)
    if table is not None:
        _say(f"level reference: recordings x per-harmonic gains for MLP1 and the PNN (simulated / "
             f"calibration normal amplitude at {len(gain_points)} operating point(s); between them "
             "interpolated)")
    else:
        _say(f"level reference: recordings x {gain:.3g} for MLP1 and the PNN (simulated / calibration "
             f"normal level at {len(gain_points)} operating point(s))" if cfg.level_reference != "none"
             else "level reference: off (gain 1)")
    pipe.set_params(reference_gain=gain, reference_gains=table)
    train_fit = {
        "detection_fitness": fitness(st["p_slap"], design.y_slap),
        "localization_accuracy": float(np.mean(st["cylinder"][slap] == design.cylinder[slap])),
        "severity_fitness": fitness(st["severity"][slap], design.y_severity[slap]),
    }
    info = {
        "n_base_cases": len(base), "n_variations": n_variations,
        "n_rows": {"slap": int(slap.sum()), "normal": int((~slap).sum())},
        "variation": {"n_calibration": len(calib_rows), "amplitude_cv": amp_cv,
                      "rel_std_complex": rel_std, "mode": cfg.variation,
                      "log_amplitude_modes": None if modes is None else int(modes.shape[0])},
        "amplitude_selection": amp_sel.to_dict(), "phase_selection": ph_sel.to_dict(),
        "amplitude_harmonics": list(amp_h), "phase_harmonics": list(ph_h),
        "detector_members": [{"seed": mb["seed"], "amplitude_harmonics": list(mb["harmonics"]),
                              "hidden": mb["table"].best, "cv_fitness": float(mb["table"].mean.min())}
                             for mb in members],
        "severity_inputs": cfg.severity_inputs, "phase_reference": phase_ref,
        "amplitude_reference": amp_ref,
        "severity_uninformative": [{"speed_rpm": sp, "cylinder": c} for sp, c in flat],
        "level_reference": {"on": cfg.level_reference != "none", "mode": cfg.level_reference,
                            "gain": gain, "per_harmonic": table is not None, "points": gain_points},
        "hidden_size": {"detector": det_tab.rows(),
                        "detector_best": det_best[0] if len(det_best) == 1 else det_best,
                        "pnn_spread": pnn_tab.rows() if pnn_tab else [],
                        "pnn_spread_best": pnn_tab.best if pnn_tab else PNN().spread,
                        "severity": sev_tab.rows(), "severity_best": sev_best,
                        "severity_cv_note": sev_note},
        "training_fit": train_fit, "timings_s": timings,
    }
    pipe.save(out_dir / "model")
    return pipe, info


# ---------------------------------------------------------------- diagnosis --

def uninformative_raters(rater, max_span: float = 0.01) -> list[tuple[float, int]]:
    """(speed_rpm, cylinder) of the severity models whose output cannot move by ``max_span``
    (see :meth:`pistonslap.classifiers.SeverityMLP.output_span`)."""
    return [(float(k[0]), int(k[1])) for k, v in rater.output_span().items() if v < max_span]


def diagnose_rows(pipe, rows) -> list[dict]:
    """Diagnose test recordings from their features (no ``/truth`` involved).

    Each result: the ``pistonslap diagnose`` fields plus the ungated stage
    outputs (``stage_cylinder``, ``stage_severity``, ``stage_clearance_ratio``)
    for the report's case-by-case figures, and ``notes``: what ``diagnose``
    would say on stderr about the model against the recording (its operating
    point and level: :func:`pistonslap.classifiers.cli.model_notes`; where the
    crank-window maps disagree: :func:`~pistonslap.classifiers.cli.map_opinion`), and
    the maps' own answer (``map_cylinder``: 0 normal, else the slapping cylinder;
    ``map_slap_cylinder``: the nearest slap map's cylinder), None without maps.
    """
    from .classifiers.cli import map_opinion, model_notes
    from .recording import Recording
    maps = getattr(pipe, "crank_maps_", None) is not None
    out = []
    for r in rows:
        a, p = r["amplitude"][None, :], r["phase_deg"][None, :]
        s, q = float(r["speed_rpm"]), float(r["load_Nm"])
        d = pipe.diagnose(a, p, s, q)[0]
        st = pipe.stages(a, p, s, q)
        m, map_notes = map_opinion(pipe, Recording.read(r["file"]), d) if maps else (None, [])
        out.append({"recording": r["file"], "case_id": r["case_id"], "speed_rpm": s, "load_Nm": q, **d,
                    "stage_cylinder": int(st["cylinder"][0]), "stage_severity": float(st["severity"][0]),
                    "stage_clearance_ratio": float(st["clearance_ratio"][0]),
                    # the crank-window maps' second opinion: 0 = normal, else the slapping cylinder
                    "map_cylinder": None if m is None else m.cylinder,
                    "map_slap_cylinder": None if m is None else m.slap_cylinder,
                    "notes": model_notes(pipe, a, s, q, d) + map_notes})
    return out


# ----------------------------------------------------------------- the job --

def _clear(work: Path) -> None:
    """``--fresh``: remove this job's own outputs (only in a folder it made)."""
    if not work.exists():
        return
    if not (work / MARKER).is_file():
        raise RunError(f"--fresh: {work} has no {MARKER}, so it is not a pistonslap run folder; "
                       "allowed: a folder an earlier `pistonslap run` wrote (or a new one)")
    for name in ("train_cases", "rig_cases", "calibration_cases", "features", "train", "model",
                 "report", "blocks"):
        p = work / name
        if p.is_dir():
            shutil.rmtree(p)


def run_pipeline(cfg: RunConfig, work, *, workers=None, scheduler=None, backend=None,
                 progress=True, fresh=False, simulator=None) -> dict:
    """Run the whole job in ``work``; returns the results dict (also in report/results.json).

    ``simulator(cases, store_dir, label, **kw) -> (CaseStore, RunSummary)``
    replaces :func:`simulate_cases` (default) - e.g. to feed recordings made
    some other way into the same stores; the rest of the job is unchanged.
    """
    simulator = simulator or simulate_cases
    work = Path(work)
    if work.exists() and not work.is_dir():
        raise RunError(f"--work {work}: exists and is not a folder")
    if fresh:
        _clear(work)
    work.mkdir(parents=True, exist_ok=True)
    write_json(work / MARKER, {"schema": PIPELINE_SCHEMA, "config": dataclasses.asdict(cfg),
                               "started": time.time()})
    backend = backend or ("dask" if scheduler else "local")
    T0 = time.perf_counter()
    timings = {}
    n_stages = 6

    def stage(i, msg):
        _say(f"[{i}/{n_stages}] {msg}")

    block = resolve_block(cfg.block, work)
    rcases = rig_cases(cfg, block)
    ccases = calibration_cases(cfg, block)
    kw = dict(workers=workers, scheduler=scheduler, backend=backend, progress=progress)
    settings = signal_settings(cfg)
    fdir = work / "features"
    update = cstore = crows = None
    if cfg.model_update == "explain":
        # the calibration set first: the engine the training study simulates comes from it
        stage(0, f"model update: {len(ccases)} calibration recordings (normal clearance, own seeds), "
                 "then explain on them")
        t = time.perf_counter()
        cstore, csum = simulator(ccases, work / "calibration_cases", "rig calibration", **kw)
        crows = store_features(cstore, ccases, settings, fdir, "calibration")
        from .cases.study import load_study
        from .model_update import update_engine
        st0 = load_study(cfg.study)
        upts = {(round(float(s_)), round(float(q_))) for s_, q_ in cfg.update_points}
        urows = [r for r in crows if (round(float(r["speed_rpm"])), round(float(r["load_Nm"]))) in upts]
        update = update_engine(cfg.engine or st0.resolve(st0.engine), urows or crows, block, work,
                               workers=workers, say=_say)
        timings["model_update_s"] = time.perf_counter() - t
        found = ", ".join(f["physics"] for f in update["found"]) or "nothing"
        _say(f"model update: found {found}; training on "
             f"{update['engine'] or 'the engine as given (nothing model-side found)'}")
        if update["engine"]:
            cfg = dataclasses.replace(cfg, engine=update["engine"])
    study, tcases = training_cases(cfg, block)

    stage(1, f"training study '{study.name}' ({cfg.label} design): {len(tcases)} simulated cases, "
             f"{cfg.training_cycles or cfg.cycles} cycles each, block {Path(block).name}")
    t = time.perf_counter()
    tstore, tsum = simulator(tcases, work / "train_cases", f"train {study.name}", **kw)
    timings["simulate_training_s"] = time.perf_counter() - t
    stage(2, f"virtual rig: {len(rcases)} test recordings + {len(ccases)} calibration recordings "
             "(normal clearance, own seeds)")
    t = time.perf_counter()
    rstore, rsum = simulator(rcases, work / "rig_cases", "rig test", **kw)
    if cstore is None:  # already made for the model update otherwise
        cstore, csum = simulator(ccases, work / "calibration_cases", "rig calibration", **kw)
    timings["simulate_rig_s"] = time.perf_counter() - t
    n_new = tsum.done + rsum.done + csum.done

    stage(3, "envelope features (band-pass, squared envelope, two-cycle harmonics)")
    t = time.perf_counter()
    trows = store_features(tstore, tcases, settings, fdir, "training")
    if crows is None:
        crows = store_features(cstore, ccases, settings, fdir, "calibration")
    rrows = store_features(rstore, rcases, settings, fdir, "rig")
    timings["features_s"] = time.perf_counter() - t

    stage(4, "training MLP1 (detection), PNN (localization), MLP2 (severity) on simulation only")
    t = time.perf_counter()
    tkey = _key({"schema": PIPELINE_SCHEMA, "train": [r["case_id"] for r in trows],
                 "calib": [r["case_id"] for r in crows], "settings": settings,
                 "cfg": {k: v for k, v in dataclasses.asdict(cfg).items()
                         if k not in ("label", "rig_states")},
                 "n_variations": study.n_variations})
    tdir = work / "train" / tkey
    from .classifiers import DiagnosisPipeline, ModelError
    pipe = info = None
    if (tdir / "train.json").is_file():
        try:
            pipe = DiagnosisPipeline.load(tdir / "model")
            info = json.loads((tdir / "train.json").read_text())
            _say(f"training: reusing {tdir}")
        except (ModelError, ValueError, OSError):
            pipe = None
    if pipe is None:
        pipe, info = train(cfg, trows, crows, tdir, study.n_variations)
    if getattr(pipe, "crank_maps_", None) is None or pipe.crank_maps_.cylinder is None:
        pipe.crank_maps_ = crank_map_reference(trows)
        pipe.save(tdir / "model")
    # the model a user points `pistonslap diagnose` at
    pipe.save(work / "model")
    timings["train_s"] = time.perf_counter() - t

    stage(5, f"diagnosing {len(rrows)} rig recordings (no /truth read)")
    t = time.perf_counter()
    diag = diagnose_rows(pipe, rrows)
    timings["diagnose_s"] = time.perf_counter() - t

    stage(6, "scoring against the rig's /truth and writing the report")
    t = time.perf_counter()
    from .report import write_report
    rkey = _key({"schema": PIPELINE_SCHEMA, "report": REPORT_VERSION, "train": tkey,
                 "rig": [r["case_id"] for r in rrows],
                 # the folder and what it found (a re-run update in the same folder is another input)
                 "update": update and [update["report"], [[f["physics"], {k: v["value"] for k, v in
                                                           f["parameters"].items()}] for f in update["found"]]],
                 "diagnosis": [[d["p_slap"], d["stage_cylinder"], d["stage_severity"]] for d in diag]})
    results = _reusable_report(work / "report", rkey)
    if results is not None:
        # same inputs: the report on disk (with the timings of the run that made it) stands
        _say(f"report: inputs unchanged, keeping {work / 'report'}")
        timings["report_s"] = time.perf_counter() - t
        timings["total_s"] = time.perf_counter() - T0
        results["simulation"]["new_cases"] = n_new
        results["timings_s_this_run"] = timings
        _summary(work, results, timings, n_new)
        return results
    ctx = {"config": dataclasses.asdict(cfg), "work": str(work), "block": block, "study": study.name,
           "train_rows": trows, "rig_rows": rrows, "calib_rows": crows, "diagnosis": diag,
           "training": info, "pipeline": pipe, "model_update": update,
           "simulation": {"training": dataclasses.asdict(tsum), "rig": dataclasses.asdict(rsum),
                          "calibration": dataclasses.asdict(csum), "new_cases": n_new},
           "timings_s": timings}
    results = write_report(ctx, work / "report")
    timings["report_s"] = time.perf_counter() - t
    timings["total_s"] = time.perf_counter() - T0
    results["timings_s"] = timings
    results["report_key"] = rkey
    write_json(work / "report" / "results.json", results)
    _summary(work, results, timings, n_new)
    return results


def _summary(work, results, timings, n_new):
    _say(f"done in {timings['total_s']:.0f} s ({n_new} new simulations): "
         f"{work / 'report' / 'index.html'}")
    for name, tg in results["targets"].items():
        _say(f"  target {name}: {'MET' if tg['met'] else 'MISSED'} - {tg['detail']}")


def _reusable_report(folder: Path, rkey: str):
    """The results of a report made from the same inputs, if complete; else None."""
    try:
        res = json.loads((folder / "results.json").read_text())
    except (OSError, ValueError):
        return None
    if res.get("report_key") != rkey or not (folder / "index.html").is_file():
        return None
    if not all((folder / f).is_file() for f in res.get("figures", [])):
        return None
    return res


# --------------------------------------------------------------------- CLI --

def _run(args) -> int:
    from .cases.cli import _terminate_as_interrupt
    _terminate_as_interrupt()
    over = {}
    if args.cycles is not None:
        over["cycles"] = args.cycles
    if args.training_cycles is not None:
        over["training_cycles"] = args.training_cycles
    if args.detectors is not None:
        over["detectors"] = args.detectors
    if args.block is not None:
        over["block"] = args.block
    if args.engine is not None:
        over["engine"] = args.engine
    if args.study is not None:
        over["study"] = resolve_study(args.study)
    if args.rig is not None:
        over["rig"] = resolve_rig(args.rig)
    if args.update_model:
        over["model_update"] = "explain"
    if args.variation is not None:
        over["variation"] = args.variation
    cfg = RunConfig.quick(**over) if args.quick else RunConfig(**over)
    if args.workers is not None and args.workers < 1:
        raise ConfigError("--workers", args.workers, ">= 1")
    backend = "dask" if args.scheduler else ("local-cluster" if args.local_cluster else "local")
    run_pipeline(cfg, args.work, workers=args.workers, scheduler=args.scheduler, backend=backend,
                 progress=not args.no_progress, fresh=args.fresh)
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "run", help="the main job: simulate, train on simulation, diagnose the rig, write a report",
        description="Run the bundled paper study (cached in --work), make the virtual rig's test "
                    "and calibration recordings, extract features, train the three stages on "
                    "simulation only, diagnose the rig recordings and write DIR/report/ "
                    "(index.html, PNG figures, results.json). Killed runs resume.")
    p.add_argument("--work", default="pistonslap-out", metavar="DIR",
                   help="work folder (default: ./pistonslap-out)")
    p.add_argument("--quick", action="store_true",
                   help="smaller design (one load, 80 N m) for a fast look")
    p.add_argument("--fresh", action="store_true", help="discard this work folder's cached stages first")
    p.add_argument("--workers", type=int, help="simulation processes (default: all cores)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run simulations on a Dask cluster")
    p.add_argument("--local-cluster", action="store_true", help="run simulations on a Dask LocalCluster")
    p.add_argument("--cycles", type=int, help="engine cycles recorded per case (default 4, at least 4)")
    p.add_argument("--training-cycles", type=int, metavar="N",
                   help="engine cycles recorded per training case (default: as --cycles)")
    p.add_argument("--detectors", type=int, metavar="N",
                   help="MLP1 members, each on its own variation draw and GA selection, outputs "
                        "averaged (default 10; 1 = the seed's single MLP1)")
    p.add_argument("--block", help="block YAML path or bundled name (default: 3sfe_sweep)")
    p.add_argument("--study", metavar="STUDY",
                   help="training study YAML path or bundled name (default: paper, the seed's nine "
                        "operating points); e.g. one with the speeds and loads the engine to be "
                        "diagnosed runs at")
    p.add_argument("--rig", metavar="RIG",
                   help="virtual rig YAML path or bundled name whose test and calibration recordings "
                        "are diagnosed (default: default; 'holdout' = a second rig with other "
                        "unmodelled physics, for a generalisation check)")
    p.add_argument("--engine", help="engine YAML the training study simulates (e.g. the "
                                    "updated_engine.yaml of `pistonslap explain`; default: the study's)")
    p.add_argument("--update-model", action="store_true",
                   help="first run `explain` on the calibration recordings and train on the engine it "
                        "returns (adds an explain run and a new training study; the whole run took 74 min "
                        "cold on 2 cores)")
    p.add_argument("--variation", choices=("correlated", "independent"),
                   help="how the simulated training features are varied: with the covariance "
                        "measured on the calibration recordings (default 'correlated') or each "
                        "harmonic on its own ('independent', the seed's design)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_run)
