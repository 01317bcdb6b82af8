"""Update the training engine from the calibration recordings with ``explain``.

The main job's optional step between the rig and the training study
(``RunConfig.model_update = "explain"``): run :func:`pistonslap.explain.explain`
on the normal-clearance calibration recordings (one per calibration point,
fitted on all of them) against the engine the study would simulate, and train
on the engine it returns. Only physics that change the engine model (pin
offset, clearance, film, timing, ...) carry over; post-simulation filters
(``block_mode``, ``sensor_resonance``) are reported but not applied to the
training simulations. The calibration recordings are separate rig runs, never
test recordings, so nothing of the test set reaches training.

The result is cached in ``WORK/model_update/<key>/`` (explain's report and
``updated_engine.yaml``), keyed by the recordings, the engine, the block and
the settings, and explain's simulations in ``WORK/model_update/sim_cache/``,
so a rerun costs nothing.
"""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from .cases.study import content_key as _key

#: bump when what explain returns for the same inputs changes (cached updates are then redone)
UPDATE_VERSION = 8   # 5: the library gained tacho_offset; 6: clearance moves every gap alike;
#                    7: a first term may pass on the pressure mismatch it explains;
#                    8: a model term is refitted under a tacho edge added after it
#: cycles kept per explain model run; the rest is explain's defaults
EXPLAIN_CYCLES = 1
EXPLAIN_MAX_TERMS = 2
#: share of the located excess a term must remove to enter. ``explain`` asks 60 % before it
#: *names* a cause; an update wants the model nearest the recordings, and with several
#: differences at once no single term reaches 60 % (on the rig's calibration set pin offset
#: removed 38 %), so here a term enters on the likelihood-ratio test and its CI alone.
EXPLAIN_MIN_EXPLAINED = 0.0


def one_per_point(calib_rows) -> list[dict]:
    """The first calibration row at each (speed, load), in order of appearance."""
    seen, out = set(), []
    for r in calib_rows:
        k = (float(r["speed_rpm"]), float(r["load_Nm"]))
        if k not in seen:
            seen.add(k)
            out.append(r)
    return out


def update_engine(engine_ref: str, calib_rows, block_path: str, work: Path, *, workers=None,
                  say=print) -> dict:
    """Run (or reuse) explain on the calibration recordings; returns a summary dict.

    Parameters
    ----------
    engine_ref : str
        Bundled engine name or YAML path the training study would simulate.
    calib_rows : list of dict
        Calibration feature rows (``file``, ``case_id``, ``speed_rpm``, ``load_Nm``).
    block_path : str
        Block YAML of the training study (explain simulates with it).
    work : Path
        The run's work folder.

    Returns
    -------
    dict
        ``engine`` (path of the updated engine YAML, or None when nothing
        model-side was found), ``found`` (explain's list), ``filters_not_applied``
        (names), ``residual``, ``verdict``, ``report`` (folder), ``seconds``.
    """
    from .engine_model import load_engine
    from .explain import ExplainSettings, explain
    from .explain.selector import SelectorSettings
    from .explain.simulator import SimSettings, block_identity
    from .recording import Recording

    from .config import to_mapping
    rows = one_per_point(calib_rows)
    engine = load_engine(engine_ref)
    selector = SelectorSettings(max_terms=EXPLAIN_MAX_TERMS, min_explained=EXPLAIN_MIN_EXPLAINED)
    # every selector setting, defaults included: a changed default is a changed update
    key = _key({"v": UPDATE_VERSION, "engine": to_mapping(engine), "block": block_identity(block_path),
                "recordings": [r["case_id"] for r in rows], "cycles": EXPLAIN_CYCLES,
                "selector": dataclasses.asdict(selector)})
    out = Path(work) / "model_update" / key
    rep_path = out / "report.json"
    if rep_path.is_file():
        try:
            rep = json.loads(rep_path.read_text())
            say(f"model update: reusing {out}")
            return _summary(rep, out, reused=True)
        except ValueError:
            pass  # torn report: run again (its simulations are cached)
    recs = [Recording.read(r["file"]) for r in rows]  # never reads /truth
    st = ExplainSettings(sim=SimSettings(cycles=EXPLAIN_CYCLES, block=block_path),   # the model's own rate
                         selector=selector,
                         n_fit=len(recs), workers=None if workers is None else max(1, int(workers)),
                         # content-keyed: shared by every update in this work folder
                         cache_dir=str(Path(work) / "model_update" / "sim_cache"))
    say(f"model update: explain on {len(recs)} calibration recording(s) "
        f"({', '.join(f'{r.speed_rpm:g} rpm/{r.load_Nm:g} N m' for r in recs)}), fitted on all")
    rep = explain(engine, recs, out, st, progress=lambda m: say("  explain " + m.strip()),
                  engine_path=str(engine_ref))
    return _summary(rep, out, reused=False)


def _summary(rep: dict, out: Path, *, reused: bool) -> dict:
    found = rep.get("found", [])
    model_side = [f for f in found if f.get("evidence", {}).get("kind") != "filter"]
    # the file beside this report (the path inside it is stale if the work folder moved)
    engine = str(out / "updated_engine.yaml") if model_side else None
    return {"engine": engine, "found": found,
            "filters_not_applied": [f["physics"] for f in found if f not in model_side],
            "residual": rep.get("residual"), "verdict": rep.get("verdict"),
            "unexplained": rep.get("unexplained", []), "report": str(out),
            "seconds": (rep.get("timing_s") or {}).get("total"), "reused": reused}
