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
import time
from pathlib import Path

from .config import ConfigError
# the stages (re-exported: ``pistonslap.pipeline.<name>`` is where callers find them)
from .job.common import KEEP_CHANNELS, RunError, _atomic_bytes, _key, _plain, _say, write_json  # noqa: F401
from .job.config import RunConfig
from .job.designs import (calibration_cases, prebuild_blocks, resolve_block, resolve_engine,  # noqa: F401
                          resolve_rig, resolve_study, rig_cases, simulate_cases, training_cases)
from .job.diagnosis import diagnose_rows
from .job.features import (base_feature_set, case_features, choose_phase_harmonics,  # noqa: F401
                           crank_map_reference, signal_settings, store_features)
from .job.training import severity_size_choice, train, uninformative_raters  # noqa: F401

#: bump when the meaning of a cached stage output changes
PIPELINE_SCHEMA = 4
#: what the report holds; a new value rebuilds reports (not the simulations or the model)
REPORT_VERSION = 6    # 2: per-case notes on the level; 3: on the operating point; 4: interpolation wording;
#                       5: the crank-window maps' second opinion (detection, cylinder); 6: names its rig
MARKER = "run.json"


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
