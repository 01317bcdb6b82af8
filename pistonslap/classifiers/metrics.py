"""Scores of the three stages against known labels, as plain JSON-able dicts.

For evaluation and reports only: the labels come from the test set's
bookkeeping (e.g. ``read_truth``), never from what diagnosis reads.
"""
from __future__ import annotations

import numpy as np

from .fitness import fitness
from .severity import severity_from_clearance_ratio

#: The issue's targets on the test recordings.
TARGETS = {"severity_fitness_max": 0.02, "unseen_ratio_tolerance": 0.1,
           "unseen_ratios": (4.5, 8.0), "seed_ratios": (3.0, 6.0)}


def _confusion(true, pred, labels):
    index = {lab: i for i, lab in enumerate(labels)}
    m = np.zeros((len(labels), len(labels)), dtype=int)
    for t, p in zip(true, pred):
        if t in index and p in index:
            m[index[t], index[p]] += 1
    return m


def evaluate_stages(stages, y_slap, y_cylinder, clearance_ratio, *, cylinders=(1, 2, 3, 4),
                    seed_ratios=TARGETS["seed_ratios"],
                    unseen_ratios=TARGETS["unseen_ratios"],
                    tolerance=TARGETS["unseen_ratio_tolerance"],
                    severity_fitness_max=TARGETS["severity_fitness_max"]):
    """Rates, confusion matrices, Eq. (6) and the issue's targets.

    Parameters
    ----------
    stages : dict of ndarray, shape (n,)
        From :meth:`DiagnosisPipeline.stages` (every row located and rated,
        as the seed scored its PNN and MLP2 on all slap cases).
    y_slap : array-like of int, shape (n,)
        1 = slap (any clearance over normal), 0 = normal (healthy or misfire).
    y_cylinder : array-like of int, shape (n,)
        True slapping cylinder of slap rows (ignored elsewhere).
    clearance_ratio : array-like of float, shape (n,)
        True clearance over normal of slap rows.
    cylinders : sequence of int
        Labels of the localisation confusion matrix.
    seed_ratios : sequence of float
        Ratios on which severity Eq. (6) is computed (the seed's 3x and 6x).
    unseen_ratios : sequence of float
        Ratios checked against ``tolerance`` (relative error of the ratio).
    tolerance, severity_fitness_max : float

    Returns
    -------
    dict
        ``detection``, ``localization``, ``severity`` sections and ``targets``
        (each target with its number, its limit and ``met``).
    """
    y_slap = np.asarray(y_slap).astype(int).ravel()
    y_cyl = np.asarray(y_cylinder).ravel()
    ratio = np.asarray(clearance_ratio, dtype=float).ravel()
    p = np.asarray(stages["p_slap"], dtype=float)
    slap_pred = np.asarray(stages["slap"]).astype(bool)
    n = y_slap.size
    if not (p.size == slap_pred.size == y_cyl.size == ratio.size == n):
        raise ValueError("evaluate_stages: stages and labels must have one value per row")
    s = y_slap == 1

    conf = _confusion(y_slap, slap_pred.astype(int), (0, 1))
    n_slap, n_normal = int(s.sum()), int((~s).sum())
    detection = {
        "labels": ["normal", "slap"], "confusion": conf.tolist(),
        "detection_rate": float(conf[1, 1] / n_slap) if n_slap else None,
        "false_alarm_rate": float(conf[0, 1] / n_normal) if n_normal else None,
        "missed": int(conf[1, 0]), "false_alarms": int(conf[0, 1]),
        "fitness": fitness(p, y_slap) if n else None, "n_slap": n_slap, "n_normal": n_normal}

    cyl_pred = np.asarray(stages["cylinder"]).astype(int)
    lconf = _confusion(y_cyl[s].astype(int), cyl_pred[s], tuple(cylinders))
    localization = {"labels": list(cylinders), "confusion": lconf.tolist(),
                    "accuracy": float(np.mean(cyl_pred[s] == y_cyl[s])) if n_slap else None,
                    "per_cylinder": {int(c): float(np.mean(cyl_pred[s & (y_cyl == c)] == c))
                                     for c in cylinders if np.any(s & (y_cyl == c))}}

    sev = np.asarray(stages["severity"], dtype=float)
    read = np.asarray(stages["clearance_ratio"], dtype=float)
    seed_rows = s & np.isin(ratio, seed_ratios)
    levels = {}
    for r in sorted(set(ratio[s].tolist())):
        m = s & (ratio == r)
        rel = np.abs(read[m] / r - 1)
        levels[f"{r:g}"] = {"n": int(m.sum()), "ratio_mean": float(read[m].mean()),
                            "ratio_min": float(read[m].min()), "ratio_max": float(read[m].max()),
                            "max_rel_error": float(rel.max()),
                            "within_tolerance": float(np.mean(rel <= tolerance))}
    sev_fit = (fitness(sev[seed_rows], severity_from_clearance_ratio(ratio[seed_rows]))
               if seed_rows.any() else None)
    severity = {"fitness_seed_ratios": sev_fit, "seed_ratios": list(seed_ratios),
                "levels": levels, "tolerance": tolerance}

    targets = {
        "detection_all_slap_found": {"value": detection["missed"], "limit": 0,
                                     "met": n_slap > 0 and detection["missed"] == 0},
        "detection_no_false_alarm": {"value": detection["false_alarms"], "limit": 0,
                                     "met": n_normal > 0 and detection["false_alarms"] == 0},
        "localization_all_correct": {"value": localization["accuracy"], "limit": 1.0,
                                     "met": localization["accuracy"] == 1.0},
        "severity_fitness": {"value": sev_fit, "limit": severity_fitness_max,
                             "met": sev_fit is not None and sev_fit <= severity_fitness_max},
    }
    for r in unseen_ratios:
        lv = levels.get(f"{r:g}")
        targets[f"severity_{r:g}x_within_{tolerance:g}"] = {
            "value": None if lv is None else lv["max_rel_error"], "limit": tolerance,
            "met": lv is not None and lv["max_rel_error"] <= tolerance}
    return {"detection": detection, "localization": localization, "severity": severity,
            "targets": targets}
