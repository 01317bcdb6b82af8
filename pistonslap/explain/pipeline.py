"""``explain``: align -> locate -> name -> model it -> show the fit improve.

:func:`explain` runs the five steps on recordings at one or more operating
points and returns the report as a plain dict (written by :mod:`.report`).
It never reads ``/truth``: recordings are read with
:meth:`pistonslap.recording.Recording.read`.

Operating points are split into a fit subset and held-out points used only
to show the improvement. Once the model as given is compared, the point with
the largest located mismatch (excess chi2 on the significant cells) is the
first fit point and the screening point; the others are added by
farthest-point sampling over speed and load. With nothing located the most
central point comes first.

Cost (simulations are nearly all of it): one reference run of the model as
given per operating point (``reference_cycles`` cycles: the model's own
cycle-to-cycle scatter; the one-cycle run of the model as given is its
start, not simulated again), a 4-point grid per one-parameter candidate at
the screening point (the shortlist's refined), then for each fitted
candidate its bracket and a few surrogate-guided confirmations per fit
point, later forward steps screened by superposition (no simulation), and
the final model at every held-out point. Every run is cached by content
(``cache_dir``), so a rerun costs nothing for what it has seen.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..config import PistonslapError
from .features import FeatureSpec
from .library import default_library, library_by_name
from .locate import (CompareSettings, find_regions, pressure_significant, scatter_significant,
                     significance_mask)
from .problem import Problem
from .report import jsonable as _jsonable
from .selector import Selector, SelectorSettings
from .simulator import SimSettings, Simulator

__all__ = ["ExplainSettings", "explain", "choose_fit_ops", "mismatch_weight", "residual_summary"]


@dataclass(frozen=True)
class ExplainSettings:
    sim: SimSettings = field(default_factory=SimSettings)
    compare: CompareSettings = field(default_factory=CompareSettings)
    selector: SelectorSettings = field(default_factory=SelectorSettings)
    spec: FeatureSpec = field(default_factory=FeatureSpec)
    library: tuple | None = None      #: candidate names (None = all)
    n_fit: int | None = None          #: fit operating points (None: ceil(n/3), at least 1)
    #: simulation processes; None: one more than the cores (:func:`.simulator.default_workers`)
    workers: int | None = None
    cache_dir: str | None = None
    #: cycles of the reference run of the model as given (its own scatter)
    reference_cycles: int = 3


#: a fitted sensor gain beyond this factor either way is called far from the model's level
GAIN_NOTE_FACTOR = 3.0


def gain_notes(gain: float, max_gain_ln: float) -> list[str]:
    """Notes on a fitted sensor gain far from 1 (a unit or sensitivity error is likelier
    than a measuring chain that far off) or at its bound (the level mismatch is larger than
    the fit may absorb, and what is left will look like missing physics)."""
    out = []
    at_bound = abs(abs(math.log(gain)) - max_gain_ln) < 1e-3 * max_gain_ln
    if at_bound:
        out.append(f"the sensor gain ran to its bound ({gain:.3g}; allowed "
                   f"{math.exp(-max_gain_ln):.3g}-{math.exp(max_gain_ln):.3g}): the recordings' "
                   "level is further from the model's than a measuring chain explains; check "
                   "the accelerometer channel's unit and sensitivity before reading what follows")
    elif not (1 / GAIN_NOTE_FACTOR <= gain <= GAIN_NOTE_FACTOR):
        out.append(f"the fitted sensor gain is {gain:.3g} (recording over model, in amplitude): "
                   "check the accelerometer channel's unit and sensitivity (a channel in g "
                   "labelled m/s^2 reads 0.102)")
    return out


def choose_fit_ops(ops: list[tuple[float, float]], n_fit: int, weight=None) -> list[int]:
    """Indices of ``n_fit`` operating points spread over (speed, load).

    Start from the point with the largest ``weight`` (explain passes the located
    mismatch's excess chi2 per point: fit where the disagreement is) or, without
    weights or when none is positive, the point nearest the centroid; then add
    the point farthest from those chosen (normalised speed and load). The first
    index returned is the screening point; the rest follow in order.
    """
    a = np.asarray(ops, float)
    if len(a) == 0:
        return []
    span = np.ptp(a, axis=0)
    span[span == 0] = 1.0
    x = (a - a.mean(axis=0)) / span
    w = None if weight is None else np.asarray(weight, float)
    if w is not None and w.shape == (len(a),) and np.nanmax(w) > 0:
        chosen = [int(np.nanargmax(w))]
    else:
        chosen = [int(np.argmin(np.sum(x ** 2, axis=1)))]
    while len(chosen) < min(n_fit, len(a)):
        d = np.min(np.stack([np.sum((x - x[c]) ** 2, axis=1) for c in chosen]), axis=0)
        d[chosen] = -1
        chosen.append(int(np.argmax(d)))
    return chosen[:1] + sorted(chosen[1:])


def mismatch_weight(comps, mask) -> np.ndarray:
    """Per operating point, the located mismatch's excess chi2: ``sum z^2 - n`` over the
    significant cells ``mask`` (n_bands, n_windows), plus the excess of the scatter and
    cylinder-pressure features."""
    out = []
    for c in comps:
        cells = float(np.sum(c.z[mask] ** 2) - mask.sum()) if mask.any() else 0.0
        sz = np.concatenate([c.scatter_vector(), c.pressure_z])
        out.append(cells + float(np.sum(sz ** 2) - sz.size))
    return np.array(out)


def residual_summary(comps) -> float:
    """Mean squared z over all cells (and scatter and pressure features): 1 = at the noise floor."""
    r = np.concatenate([c.residual_vector() for c in comps]) if comps else np.zeros(0)
    return float(np.mean(r ** 2)) if r.size else float("nan")


def _leftover(regions):
    """The regions that count as unexplained once a model is fitted: significant on
    their own at some operating point, or spanning more than one cell (a lone Stouffer
    cell is what a slightly imperfect refit leaves behind)."""
    return [r for r in regions if r.operating_points or r.n_cells >= 2]


def _regions_for(comps, problem: Problem, op_idx, alpha):
    labels = [problem.op_labels[i] for i in op_idx]
    f0 = problem.rec_features[0]
    return find_regions(comps, f0.bands_hz, f0.window_edges_deg, alpha=alpha, op_labels=labels)


def explain(engine, recordings, out_dir=None, settings: ExplainSettings | None = None,
            progress: Callable[[str], None] | None = None, simulator: Simulator | None = None,
            engine_path: str | None = None, reference_models: dict | None = None) -> dict:
    """Run the explain steps; returns the report dict (and writes it when ``out_dir`` is given).

    Parameters
    ----------
    engine : Engine
        The model as the user believes it.
    recordings : list of Recording
        One per operating point (``accel`` and ``tacho``; ``pressure_1`` optional).
    out_dir : path, optional
        Where ``report.json``, ``report.html``, figures and ``updated_engine.yaml`` go.
    reference_models : dict, optional
        ``{label: {physics: {parameter: value}}}``: models of your own (a hypothesis,
        or in a benchmark the truth) scored beside the fitted one at every operating
        point with the same yardstick; reported in ``residual["reference_models"]``.
        They take no part in the selection.
    """
    st = settings or ExplainSettings()
    say = progress or (lambda m: None)
    if not recordings:
        raise PistonslapError("explain: no recordings given; need at least one operating point")
    t_start = time.perf_counter()
    refs_in = {str(k): v for k, v in (reference_models or {}).items()}
    own_sim = simulator is None
    sim = simulator or Simulator(st.sim, workers=st.workers, cache_dir=st.cache_dir, progress=say)
    try:
        lib = library_by_name(st.library, engine) if st.library else default_library(engine)
        refs_in = {k: _check_model(f"reference_models.{k}", m, lib) for k, m in refs_in.items()}
        problem = Problem(engine, recordings, lib, sim, st.spec, st.compare,
                          base_cycles=st.sim.cycles, progress=say)
        say(f"[1/5] align: {len(recordings)} recording(s) on crank angle at "
            f"{len(problem.recordings)} operating point(s), "
            f"{len(problem.spec.bands_hz)} bands x {problem.spec.n_windows} windows")
        for note in problem.pooling:
            say(f"    note: {note}")
        for k, f in enumerate(problem.rec_features):
            for note in f.notes[1:]:      # the first says how firing TDC was told; the rest warn
                say(f"    note: {problem.op_labels[k]}: {note}")
        n = len(problem.recordings)
        ops = [(r.speed_rpm, r.load_Nm) for r in problem.recordings]
        n_fit = st.n_fit or max(1, math.ceil(n / 3))
        all_ops = list(range(n))

        say("[2/5] locate: simulating the model as given")
        t0 = time.perf_counter()
        problem.set_reference(all_ops, st.reference_cycles)
        firing = problem.choose_strokes()       # recordings without pressure_1: which TDC fires
        for note in firing:
            say(f"      note: {note}")
        base_all = problem.compare([{}], all_ops, "the model as given")[0]
        t_base = time.perf_counter() - t0
        # empirical null: the yardstick's spread on this data, set once from the model as given
        calib = problem.calibrate(base_all, all_ops)
        base_all = problem.compare([{}], all_ops, "the model as given")[0]
        say("      z scale (empirical null) per operating point: "
            + ", ".join(f"{c['scale']:.2f}" for c in calib))
        notes = gain_notes(base_all[0].gain, st.compare.max_gain_ln)
        for note in notes:
            say(f"      note: {note}")
        alpha = st.compare.alpha
        mismatch = _regions_for(base_all, problem, all_ops, alpha)
        scat = scatter_significant(base_all, alpha)
        pres = pressure_significant(base_all, alpha)
        say(f"      {len(mismatch)} significant region(s); scatter differs in "
            f"{len(scat)} band(s)" + (f"; cylinder pressure differs: {', '.join(pres)}" if pres else ""))

        mask, *_ = significance_mask(np.stack([c.z for c in base_all]), alpha)
        # fit where the located mismatch is largest, spread over (speed, load); hold out the rest
        fit_ops = choose_fit_ops(ops, n_fit, mismatch_weight(base_all, mask)
                                 if (mismatch or scat or pres) else None)
        held = [i for i in range(n) if i not in fit_ops]
        say(f"      fit on {', '.join(problem.op_labels[i] for i in fit_ops)}; "
            f"{len(held)} held out")
        selector = Selector(problem, fit_ops, st.selector, progress=say)
        selector.set_phi(base_all)
        base_fit = selector.evaluate({}, "the model as given")   # gain fitted on the fit ops
        selector.sig_mask = np.broadcast_to(mask, (len(fit_ops),) + mask.shape)
        selector.residual_left = lambda comps: bool(
            _leftover(_regions_for(comps, problem, fit_ops, alpha)) or scatter_significant(comps, alpha)
            or pressure_significant(comps, alpha))
        if mismatch or scat or pres:
            say("[3/5] name: screening and fitting candidates")
            final = selector.select(base_fit)
        else:
            say("[3/5] name: nothing significant to explain")
            final = base_fit
        model = final.model

        say("[4/5] model it: the updated model at every operating point")
        after_all = problem.compare([model], all_ops, "the updated model")[0] if model else base_all
        remaining = _regions_for(after_all, problem, all_ops, alpha) if model else mismatch
        scat_after = scatter_significant(after_all, alpha)
        pres_after = pressure_significant(after_all, alpha)
        updated_engine = problem.engine_for(model)

        found = []
        for name, vals in model.items():
            cand = problem.library[name]
            ci = final.ci95.get(name, {})
            params = {p.name: {"value": float(vals[p.name]), "unit": p.unit,
                               "ci95": [float(x) for x in ci.get(p.name, [vals[p.name]] * 2)]}
                      for p in cand.parameters}
            ev = dict(selector.evidence.get(name, {}))
            ev = {k: (dict(v) if isinstance(v, dict) else float(v)) for k, v in ev.items()}
            prof = final.profile
            # the profile is the last one-parameter fit's: the last term's, or a term
            # refitted under a filter added after it (``Selector.refit_under``)
            state = final.profile_state
            if prof and name == (state.name if state is not None else list(model)[-1]):
                ev["profile"] = _jsonable(prof)
            ev["kind"] = cand.kind
            ev["signature"] = cand.signature
            found.append({"physics": name, "parameters": params, "evidence": ev})
        unexplained = [r.to_dict() for r in _leftover(remaining)]
        if scat_after:
            bands = problem.rec_features[0].bands_hz
            for b in scat_after:
                unexplained.append({"crank_deg": [0.0, 720.0], "band_hz": [float(bands[b][0]), float(bands[b][1])],
                                    "significance": {"kind": "cycle-to-cycle scatter"}})
        for name in pres_after:
            # cylinder 1's pressure peak: where it lives on crank angle; not a vibration band
            unexplained.append({"crank_deg": [0.0, 60.0], "band_hz": [0.0, 0.0],
                                "significance": {"kind": f"cylinder pressure: {name}"}})
        res = {"before": residual_summary([base_all[i] for i in fit_ops]),
               "after": residual_summary([after_all[i] for i in fit_ops]),
               "held_out_before": residual_summary([base_all[i] for i in held]) if held else None,
               "held_out_after": residual_summary([after_all[i] for i in held]) if held else None,
               "per_operating_point": [
                   {"operating_point": problem.op_labels[i], "speed_rpm": ops[i][0],
                    "load_Nm": ops[i][1], "role": "fit" if i in fit_ops else "held_out",
                    "before": residual_summary([base_all[i]]), "after": residual_summary([after_all[i]])}
                   for i in all_ops],
               "reference_models": _score_references(problem, refs_in, all_ops, fit_ops, held, selector),
               "measure": "mean squared z over crank-window x band cells, scatter features and "
                          "cylinder-pressure features (1 = at the recording's noise floor plus "
                          "the model floor)"}
        if not found and not unexplained:
            verdict = "nothing missing"
        elif found and not unexplained:
            verdict = "found: " + ", ".join(f["physics"] for f in found)
        elif found:
            verdict = "found: " + ", ".join(f["physics"] for f in found) + "; part unexplained"
        else:
            verdict = "unexplained"
        report = {"verdict": verdict, "found": found, "unexplained": unexplained,
                  "mismatch": [r.to_dict() for r in mismatch],
                  "scatter_mismatch_bands_hz": [list(map(float, problem.rec_features[0].bands_hz[b]))
                                                for b in scat],
                  "pressure_mismatch": pres,
                  "pressure": [{"operating_point": problem.op_labels[i], "before": base_all[i].pressure,
                                "after": after_all[i].pressure,
                                "z_before": [float(v) for v in base_all[i].pressure_z],
                                "z_after": [float(v) for v in after_all[i].pressure_z]}
                               for i in all_ops if base_all[i].pressure],
                  "residual": res, "updated_engine": None,
                  "fit_operating_points": [problem.op_labels[i] for i in fit_ops],
                  "held_out_operating_points": [problem.op_labels[i] for i in held],
                  "gain": {"before": base_all[0].gain, "after": after_all[0].gain},
                  "selection": {"history": _jsonable(selector.history),
                                "screens": _jsonable(selector.screens),
                                "bic_before": base_fit.bic, "bic_after": final.bic,
                                "chi2_inflation_phi": selector.cell_phi,
                                "calibration": _jsonable(problem.calibration),
                                "n_features": final.n},
                  "library": [{"physics": c.name, "kind": c.kind, "signature": c.signature,
                               "parameters": [{"name": p.name, "unit": p.unit, "bounds": [p.lo, p.hi],
                                               "nominal": p.nominal, "scale": p.scale}
                                              for p in c.parameters]} for c in lib],
                  "alignment": {"operating_points": list(problem.op_labels),
                                "firing": [f.firing_method for f in problem.rec_features],
                                "cycles": [f.n_cycles for f in problem.rec_features],
                                # warnings per recording (the first note says how firing TDC was told)
                                "notes": [list(f.notes[1:]) for f in problem.rec_features]},
                  "notes": problem.pooling + firing + notes,
                  "engine": engine_path or getattr(engine, "name", ""),
                  "timing_s": {"total": time.perf_counter() - t_start,
                               "base_simulations": t_base,
                               "simulation_wait": sim.seconds,
                               "simulation_cpu": sim.sim_seconds,
                               "sensitivities": selector.screen_seconds,
                               "fits": selector.fit_seconds,
                               "simulations_run": sim.n_run, "cache_hits": sim.n_hit}}
        say(f"[5/5] residual (fit ops) {res['before']:.3g} -> {res['after']:.3g}; held out "
            f"{_fmt(res['held_out_before'])} -> {_fmt(res['held_out_after'])}; verdict: {verdict}")
        if out_dir is not None:
            from .report import write_report
            extras = {"found": found, "problem": problem, "base": base_all, "after": after_all, "model": model,
                      "updated_engine": updated_engine, "fit_ops": fit_ops}
            write_report(report, out_dir, extras)
        report["timing_s"]["total"] = time.perf_counter() - t_start
        return report
    finally:
        if own_sim:
            sim.close()


def _check_model(field_name: str, model, lib) -> dict:
    """``{physics: {parameter: value}}`` checked against the library; omitted parameters
    take the candidate's start value."""
    by = {c.name: c for c in lib}
    if not isinstance(model, dict):
        raise PistonslapError(f"{field_name}: {model!r} is not allowed; expected "
                              "{physics: {parameter: value}}")
    out = {}
    for name, vals in model.items():
        if name not in by:
            raise PistonslapError(f"{field_name}: physics {name!r} is not allowed; the library has "
                                  + ", ".join(sorted(by)))
        c = by[name]
        vals = dict(vals or {})
        extra = set(vals) - {p.name for p in c.parameters}
        if extra:
            raise PistonslapError(f"{field_name}.{name}: parameter(s) {sorted(extra)} not allowed; "
                                  f"{name} has " + ", ".join(p.name for p in c.parameters))
        out[name] = c.check({**c.start_values(), **vals})
    return out


def _score_references(problem, refs: dict, all_ops, fit_ops, held, selector=None) -> dict:
    """Residual of each reference model at every operating point (same measure as the report's).

    A one-term reference also gets ``test``: the forward step's likelihood-ratio test
    of that term at the fit points, as :meth:`.selector.Selector.select` would judge it
    (drop on the term's own features against its "absent" reference, the Bonferroni
    threshold of a first step over the whole library, and the share of the located
    excess - or of a significant pressure mismatch - it explains). A reference that
    fails it could not be told from noise by these recordings, whatever the search found.
    """
    out = {}
    for label, m in refs.items():
        comps = problem.compare([m], all_ops, f"reference model {label}")[0]
        out[label] = {"model": _jsonable(m),
                      "fit": residual_summary([comps[i] for i in fit_ops]),
                      "held_out": residual_summary([comps[i] for i in held]) if held else None,
                      "per_operating_point": {problem.op_labels[i]: residual_summary([comps[i]])
                                              for i in all_ops}}
        if selector is not None and len(m) == 1:
            out[label]["test"] = _reference_test(selector, m)
    return out


def _reference_test(selector, model: dict) -> dict:
    name = next(iter(model))
    cand = selector.p.library[name]
    base = selector.evaluate({}, "the model as given")
    ref = selector.absent(base, name)
    f = selector.evaluate(model, f"reference {name}")
    drop = selector.lr_drop(ref, f, name)
    thr = selector.lr_threshold(cand.n_params, len(selector.p.library))
    explained = selector.explained_share(ref, f, selector.excess_on_mask(base.comparisons))
    pressure = selector.pressure_explained(ref, f, base)
    return {"candidate": name, "lr_drop": float(drop), "lr_threshold": float(thr),
            "explained": float(explained),
            "explained_pressure": None if pressure is None else float(pressure),
            "passes": bool(drop >= thr and selector.share_passes(explained, pressure))}


def _fmt(x):
    return "n/a" if x is None else f"{x:.3g}"


