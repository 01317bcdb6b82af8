"""Scoring the diagnosis of the rig recordings against their ``/truth``.

This module is the only part of the main job that reads ``/truth``
(:func:`pistonslap.recording.read_truth`); it runs after the diagnosis is
done and only compares. The seed's published numbers are kept here for the
side-by-side tables.
"""
from __future__ import annotations

import math

import numpy as np

#: The seed's results (section 5), quoted for comparison.
SEED_RESULTS = {
    "detection": {"detected": 28, "of": 28, "fitness": 4.598e-3, "n_test": 49,
                  "note": "MLP1 detected all 28 slap cases; Eq. (6) over the 49 test cases"},
    "localization": {"located": 28, "of": 28,
                     "note": "PNN located all 28 (all in cylinder 1 in the experiments)"},
    "severity": {"fitness_new": 3.937e-2, "fitness_old": 4.761e-2, "n_test": 28,
                 "note": "new MLP2 (per speed, linear output) vs old MLP2 (one net, log-sigmoid output)"},
}

#: Targets of issue 6 (measured on the rig recordings).
SEVERITY_FITNESS_TARGET = 0.02
RATIO_TOLERANCE = 0.10


def truth_of(path) -> dict:
    """What a rig recording contains: clearance factors, misfire, fault-state name.

    Returns ``{"clearance_factors", "misfire", "fault_state", "slap", "cylinder",
    "clearance_ratio"}``; ``cylinder`` is the slapping cylinder (None for
    normal clearance), ``clearance_ratio`` its clearance over normal (1.0 for
    normal).
    """
    from ..recording import read_truth
    t = read_truth(path)
    f = [float(x) for x in t["engine"]["clearance"]["factors"]]
    mis = t.get("misfire", [])
    mis = [int(x) for x in (mis.tolist() if hasattr(mis, "tolist") else (mis or []))]
    labels = t.get("case", {}).get("labels", {})
    slap = [i + 1 for i, x in enumerate(f) if x > 1.0]
    return {"clearance_factors": f, "misfire": mis, "fault_state": str(labels.get("fault_state", "")),
            "slap": bool(slap), "cylinder": slap[0] if slap else None,
            "clearance_ratio": max(f) if slap else 1.0}


def severity_repeatability(severity, truths, speed_rpm, load_Nm) -> dict | None:
    """How far apart MLP2 rates recordings of the same slap state at the same point.

    Recordings whose ``/truth`` has the same clearance factors and misfire, at
    the same speed and load, are repeats of one test; the pooled within-group
    standard deviation of their severity ``s`` is the rating's run-to-run
    spread, and ``sqrt(2/pi) s`` the Eq. (6) (a mean absolute error) that
    spread alone gives, however good the model: a floor for the severity
    target on these recordings. None without repeats.
    """
    groups: dict = {}
    for v, t, sp, q in zip(severity, truths, speed_rpm, load_Nm):
        if t["slap"] and np.isfinite(v):
            key = (tuple(t["clearance_factors"]), tuple(t["misfire"]), round(float(sp)), round(float(q)))
            groups.setdefault(key, []).append(float(v))
    reps = [np.asarray(g) for g in groups.values() if len(g) > 1]
    if not reps:
        return None
    ss = sum(float(np.sum((g - g.mean()) ** 2)) for g in reps)
    dof = sum(g.size - 1 for g in reps)
    sd = math.sqrt(ss / dof)
    return {"groups": len(reps), "recordings": int(sum(g.size for g in reps)),
            "std_per_recording": sd, "fitness_floor": math.sqrt(2.0 / math.pi) * sd}


def _confusion(true, pred, labels):
    m = np.zeros((len(labels), len(labels)), dtype=int)
    idx = {v: i for i, v in enumerate(labels)}
    for a, b in zip(true, pred):
        if a in idx and b in idx:
            m[idx[a], idx[b]] += 1
    return m


def score(diagnosis: list[dict], truths: list[dict]) -> dict:
    """Rates, confusion matrices, Eq. (6) and the issue's targets.

    Parameters
    ----------
    diagnosis : list of dict
        From :func:`pistonslap.pipeline.diagnose_rows` (one per rig recording).
    truths : list of dict
        From :func:`truth_of`, same order.
    """
    from ..classifiers import fitness, severity_from_clearance_ratio
    n = len(diagnosis)
    y = np.array([t["slap"] for t in truths], dtype=bool)
    p = np.array([d["p_slap"] for d in diagnosis], dtype=float)
    yhat = np.array([d["slap"] for d in diagnosis], dtype=bool)
    ratio = np.array([t["clearance_ratio"] for t in truths], dtype=float)
    cyl = np.array([t["cylinder"] or 0 for t in truths], dtype=int)
    misfire = np.array([bool(t["misfire"]) for t in truths])
    seed_design = y & (cyl == 1) & np.isin(ratio, (3.0, 6.0))
    seed_tests = seed_design | ~y  # the seed's 49: c1 3x/6x slap + normal clearance
    det = {
        "n": n, "n_slap": int(y.sum()), "n_normal": int((~y).sum()),
        "n_misfire": int((~y & misfire).sum()),
        "true_positive": int((y & yhat).sum()), "false_negative": int((y & ~yhat).sum()),
        "false_positive": int((~y & yhat).sum()), "true_negative": int((~y & ~yhat).sum()),
        "false_alarm_misfire": int((~y & misfire & yhat).sum()),
        "confusion": _confusion(y.astype(int), yhat.astype(int), [0, 1]).tolist(),
        "confusion_labels": ["normal", "slap"],
        "fitness": fitness(p, y) if n else float("nan"),
        "seed_design": {"n": int(seed_tests.sum()), "slap_found": int((seed_design & yhat).sum()),
                        "of": int(seed_design.sum()),
                        "false_alarms": int((~y & yhat).sum()),
                        "fitness": fitness(p[seed_tests], y[seed_tests]) if seed_tests.any() else None},
    }
    det["detection_rate"] = det["true_positive"] / det["n_slap"] if det["n_slap"] else None
    det["false_alarm_rate"] = det["false_positive"] / det["n_normal"] if det["n_normal"] else None

    # localization: every true slap case, the PNN output whether or not stage 1 fired
    loc_c = np.array([d["stage_cylinder"] for d in diagnosis], dtype=int)
    s = y
    loc = {"n": int(s.sum()), "correct": int((loc_c[s] == cyl[s]).sum()),
           "confusion": _confusion(cyl[s], loc_c[s], [1, 2, 3, 4]).tolist(),
           "confusion_labels": [1, 2, 3, 4],
           "per_cylinder": {str(c): {"n": int((cyl[s] == c).sum()),
                                     "correct": int(((loc_c[s] == c) & (cyl[s] == c)).sum())}
                            for c in (1, 2, 3, 4)},
           "seed_design": {"n": int(seed_design.sum()),
                           "correct": int((loc_c[seed_design] == 1).sum())}}
    loc["accuracy"] = loc["correct"] / loc["n"] if loc["n"] else None

    # severity: MLP2 output (on the located cylinder's model), ungated
    sev = np.array([d["stage_severity"] for d in diagnosis], dtype=float)
    cr = np.array([d["stage_clearance_ratio"] for d in diagnosis], dtype=float)
    target = severity_from_clearance_ratio(ratio)
    trained = s & np.isin(ratio, (3.0, 6.0))
    extra = s & ~np.isin(ratio, (3.0, 6.0))
    rel = np.where(s, cr / np.where(ratio > 0, ratio, 1.0) - 1.0, np.nan)
    sevd = {"n_trained_levels": int(trained.sum()),
            "fitness_trained_levels": fitness(sev[trained], target[trained]) if trained.any() else None,
            "fitness_seed_design": fitness(sev[seed_design], target[seed_design]) if seed_design.any() else None,
            "by_ratio": {},
            "repeatability": severity_repeatability(sev, truths, [d["speed_rpm"] for d in diagnosis],
                                                    [d["load_Nm"] for d in diagnosis])}
    for r in sorted(set(ratio[s].tolist())):
        m = s & (ratio == r)
        sevd["by_ratio"][f"{r:g}"] = {"n": int(m.sum()), "target": float(severity_from_clearance_ratio(r)),
                                     "mean": float(sev[m].mean()), "min": float(sev[m].min()),
                                     "max": float(sev[m].max()),
                                     "ratio_mean": float(cr[m].mean()),
                                     "max_abs_rel_ratio_error": float(np.max(np.abs(rel[m])))}

    targets = {}
    targets["detection"] = {
        "met": bool(det["false_negative"] == 0 and det["false_positive"] == 0 and det["n_slap"] > 0),
        "detail": (f"{det['true_positive']}/{det['n_slap']} slap cases found, "
                   f"{det['false_positive']} false alarms on {det['n_normal']} normal-clearance cases "
                   f"({det['false_alarm_misfire']} of them misfire cases)")}
    percyl = ", ".join(f"c{c}: {v['correct']}/{v['n']}" for c, v in loc["per_cylinder"].items() if v["n"])
    ncyl = sum(1 for v in loc["per_cylinder"].values() if v["n"])
    targets["localization"] = {
        "met": bool(loc["n"] > 0 and loc["correct"] == loc["n"] and ncyl == 4),
        "detail": (f"{loc['correct']}/{loc['n']} located ({percyl})"
                   + ("" if ncyl == 4 else f"; only {ncyl} of 4 cylinders have slap cases in this design"))}
    ft = sevd["fitness_trained_levels"]
    targets["severity_trained"] = {
        "met": bool(ft is not None and ft <= SEVERITY_FITNESS_TARGET),
        "detail": (f"Eq. (6) = {ft:.4g} on {int(trained.sum())} 3x/6x cases (target <= "
                   f"{SEVERITY_FITNESS_TARGET})" if ft is not None else "no 3x/6x slap cases")}
    rep = sevd["repeatability"]
    if rep is not None and ft is not None:
        targets["severity_trained"]["detail"] += (
            f"; repeat recordings alone put it at ~{rep['fitness_floor']:.3g} (MLP2's spread over "
            f"{rep['groups']} repeated tests, {rep['std_per_recording']:.3g} per recording)")
    if extra.any():
        worst = float(np.nanmax(np.abs(rel[extra])))
        parts = ", ".join(f"{r}x: mean ratio {v['ratio_mean']:.2f}, worst error "
                          f"{100 * v['max_abs_rel_ratio_error']:.0f}%"
                          for r, v in sevd["by_ratio"].items() if float(r) not in (3.0, 6.0))
        targets["severity_untrained"] = {
            "met": bool(worst <= RATIO_TOLERANCE),
            "detail": f"{int(extra.sum())} cases at untrained clearances ({parts}; target within "
                      f"{100 * RATIO_TOLERANCE:.0f}%)"}
    else:
        targets["severity_untrained"] = {"met": False, "detail": "no 4.5x/8x cases in this design"}

    # the crank-window maps' own answers (a second opinion, not the method's: see classifiers.crank_maps)
    mc = [d.get("map_cylinder") for d in diagnosis]
    second = None
    if n and all(c is not None for c in mc):
        mc = np.array(mc, dtype=int)
        msc = np.array([d["map_slap_cylinder"] for d in diagnosis], dtype=int)
        second = {"found": int((y & (mc > 0)).sum()), "n_slap": int(y.sum()),
                  "false_alarms": int((~y & (mc > 0)).sum()), "n_normal": int((~y).sum()),
                  "located": int((msc[y] == cyl[y]).sum()),
                  "disagree_detection": int(((mc > 0) != yhat).sum()),
                  "disagree_cylinder": int((y & (msc != loc_c)).sum())}

    cases = []
    for d, t, e in zip(diagnosis, truths, rel):
        cases.append({"case_id": d["case_id"], "fault_state": t["fault_state"], "speed_rpm": d["speed_rpm"],
                      "load_Nm": d["load_Nm"], "true_slap": t["slap"], "true_cylinder": t["cylinder"],
                      "true_clearance_ratio": t["clearance_ratio"], "misfire": t["misfire"],
                      "p_slap": d["p_slap"], "slap": d["slap"], "cylinder": d["cylinder"],
                      "severity": d["severity"], "clearance_ratio": d["clearance_ratio"],
                      "stage_cylinder": d["stage_cylinder"], "stage_severity": d["stage_severity"],
                      "stage_clearance_ratio": d["stage_clearance_ratio"],
                      "ratio_rel_error": None if not np.isfinite(e) else float(e),
                      "map_cylinder": d.get("map_cylinder"),
                      "notes": list(d.get("notes", []))})
    return {"detection": det, "localization": loc, "severity": sevd, "targets": targets,
            "cases": cases, "seed": SEED_RESULTS, "second_opinion": second}
