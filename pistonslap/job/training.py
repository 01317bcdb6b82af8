"""The main job's training: feature selection, hidden sizes and the three-stage fit.

Simulation only: the simulated study's rows and, from the calibration
recordings, the amplitude variation and the normal level.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .common import _say, write_json
from .features import base_feature_set, choose_phase_harmonics, signal_settings

if TYPE_CHECKING:
    from .config import RunConfig


class _Fixed:
    """Stand-in for a SelectionTable when only one candidate is given (no CV run)."""

    def __init__(self, param, value):
        self.param, self.best = param, value

    def rows(self):
        return []


def _select(est, X, y, values, *, param="hidden_layer_sizes", **kw):
    from ..classifiers import select_hidden_size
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
    from ..classifiers import DetectionMLP, build_seed_design
    from ..classifiers.normal_engine import excess_log_amplitudes
    from ..signal import select_amplitude_features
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
    from ..classifiers import (PNN, DetectionEnsemble, DetectionMLP, DiagnosisPipeline, SeverityMLP,
                              envelope_rms, fitness, severity_from_clearance_ratio)
    from ..classifiers.normal_engine import excess_phases, normal_amplitudes, normal_baseline
    from ..signal import feature_variation_modes, feature_variation_std, select_phase_features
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


def uninformative_raters(rater, max_span: float = 0.01) -> list[tuple[float, int]]:
    """(speed_rpm, cylinder) of the severity models whose output cannot move by ``max_span``
    (see :meth:`pistonslap.classifiers.SeverityMLP.output_span`)."""
    return [(float(k[0]), int(k[1])) for k, v in rater.output_span().items() if v < max_span]
