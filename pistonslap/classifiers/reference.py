"""Level referencing: the recorded engine's normal level against the model's.

A simulation trained detector says "slap" when the envelope is louder, in
the right pattern, than the *simulated* normal engine. A real engine's
normal level differs from the model's for reasons that have nothing to do
with slap: sensor sensitivity and mounting, the block's transfer path, and
the running clearance of a warm normal engine (a 15 um smaller running
clearance is 30 % of a 50 um normal clearance). Condition monitoring
therefore compares a machine with its own normal baseline. Here the
baseline comes from *calibration* recordings: the engine under test run at
normal clearance, separate from every recording that is diagnosed. Their
level over the simulated normal level at the same operating points gives
one gain that maps recordings onto the model's scale for detection
(:class:`~pistonslap.classifiers.DiagnosisPipeline` ``reference_gain``), or,
with calibration recordings at the operating points diagnosed, one gain per
harmonic and operating point (``reference_gains``,
:func:`reference_harmonic_gains`), which also corrects the normal envelope's
shape.
"""
from __future__ import annotations

import numpy as np

from .severity import envelope_rms


def reference_gain(sim_amplitudes, sim_points, calib_amplitudes, calib_points, *, ndigits=0):
    """Simulated over recorded normal level, pooled over operating points.

    For every calibration operating point that has simulated normal rows,
    the ratio of the mean :func:`envelope_rms` of the simulated rows to
    that of the calibration rows; the gain is the geometric mean of these
    ratios (a level ratio, so its logarithm is averaged).

    Parameters
    ----------
    sim_amplitudes : array-like, shape (n_sim, n_harmonics)
        Envelope harmonic amplitudes of *simulated normal-clearance* cases
        (healthy; misfiring ones are not a normal baseline).
    sim_points : sequence of (speed_rpm, load_Nm), length n_sim
    calib_amplitudes : array-like, shape (n_cal, n_harmonics)
        The same features of the normal calibration recordings.
    calib_points : sequence of (speed_rpm, load_Nm), length n_cal
    ndigits : int, default=0
        Operating points are matched after rounding to this many decimals.

    Returns
    -------
    gain : float
        1.0 when no operating point is shared (nothing to reference).
    per_point : list of dict
        ``{"speed_rpm", "load_Nm", "n_sim", "n_calibration", "ratio"}`` per shared point.
    """
    S = np.atleast_2d(np.asarray(sim_amplitudes, dtype=float))
    C = np.atleast_2d(np.asarray(calib_amplitudes, dtype=float))
    sp = [tuple(round(float(v), ndigits) for v in p) for p in sim_points]
    cp = [tuple(round(float(v), ndigits) for v in p) for p in calib_points]
    if len(sp) != S.shape[0] or len(cp) != C.shape[0]:
        raise ValueError("sim_points/calib_points: allowed: one (speed_rpm, load_Nm) per row")
    if S.size and C.size and S.shape[1] != C.shape[1]:
        raise ValueError(f"amplitudes: {S.shape[1]} and {C.shape[1]} harmonics; allowed: the same")
    rs, rc = envelope_rms(S) if S.size else np.array([]), envelope_rms(C) if C.size else np.array([])
    per = []
    for pt in sorted(set(cp) & set(sp)):
        ms = np.array([q == pt for q in sp])
        mc = np.array([q == pt for q in cp])
        num, den = float(rs[ms].mean()), float(rc[mc].mean())
        if not (num > 0 and den > 0):
            continue
        per.append({"speed_rpm": pt[0], "load_Nm": pt[1], "n_sim": int(ms.sum()),
                    "n_calibration": int(mc.sum()), "ratio": num / den})
    if not per:
        return 1.0, per
    return float(np.exp(np.mean([np.log(p["ratio"]) for p in per]))), per


def reference_harmonic_gains(sim_amplitudes, sim_points, calib_amplitudes, calib_points, *, ndigits=0):
    """Simulated over recorded normal amplitude, per harmonic and operating point.

    The scalar :func:`reference_gain` corrects the level only. A real engine's
    normal envelope also differs from the model's in *shape* over the
    harmonics (its transfer path, its running clearance and pin offset time
    and weight the normal impacts differently), and by operating point; a
    detector trained on the model reads a shape difference as slap. This
    table corrects both: at every operating point shared by the simulated
    normal rows and the normal calibration recordings, harmonic ``k``'s gain
    is the mean simulated amplitude over the mean calibration amplitude.

    Parameters
    ----------
    sim_amplitudes : array-like, shape (n_sim, n_harmonics)
        Envelope harmonic amplitudes of the simulated healthy engine.
    sim_points : sequence of (speed_rpm, load_Nm), length n_sim
    calib_amplitudes : array-like, shape (n_cal, n_harmonics)
        The same features of normal calibration recordings (never the ones diagnosed).
    calib_points : sequence of (speed_rpm, load_Nm), length n_cal
    ndigits : int, default=0
        Operating points are matched after rounding to this many decimals.

    Returns
    -------
    table : dict or None
        ``{"points": [[speed_rpm, load_Nm], ...], "gains": [[g_1, ..., g_n], ...]}``
        (plain lists, for ``DiagnosisPipeline(reference_gains=...)``); None
        when no operating point is shared. A harmonic whose mean amplitude is
        0 on either side takes that point's scalar (envelope RMS) ratio.
    per_point : list of dict
        As :func:`reference_gain`'s, plus ``"gain_range"`` (min, max over harmonics).
    """
    S = np.atleast_2d(np.asarray(sim_amplitudes, dtype=float))
    C = np.atleast_2d(np.asarray(calib_amplitudes, dtype=float))
    _, per = reference_gain(S, sim_points, C, calib_points, ndigits=ndigits)
    if not per:
        return None, per
    sp = [tuple(round(float(v), ndigits) for v in p) for p in sim_points]
    cp = [tuple(round(float(v), ndigits) for v in p) for p in calib_points]
    points, gains = [], []
    for p in per:
        pt = (p["speed_rpm"], p["load_Nm"])
        s = S[[q == pt for q in sp]].mean(axis=0)
        c = C[[q == pt for q in cp]].mean(axis=0)
        ok = (s > 0) & (c > 0) & np.isfinite(s) & np.isfinite(c)
        g = np.where(ok, s / np.where(ok, c, 1.0), p["ratio"])
        points.append([float(pt[0]), float(pt[1])])
        gains.append([float(v) for v in g])
        p["gain_range"] = [float(g.min()), float(g.max())]
    return {"points": points, "gains": gains}, per


def check_reference_gains(table, n_harmonics=None):
    """Validate a ``reference_gains`` table; returns ``(points (m, 2), gains (m, n))`` arrays.

    Raises
    ------
    ValueError
        Naming the field, the value and what is allowed.
    """
    if not isinstance(table, dict) or set(table) != {"points", "gains"}:
        raise ValueError(f"reference_gains: got {table!r:.80}; allowed: None or "
                         "{'points': [[speed_rpm, load_Nm], ...], 'gains': [[g_1, ..., g_n], ...]}")
    try:
        P = np.asarray(table["points"], dtype=float)
        G = np.asarray(table["gains"], dtype=float)
    except (TypeError, ValueError):
        raise ValueError("reference_gains: points and gains must be numeric lists") from None
    if P.ndim != 2 or P.shape[1] != 2 or P.shape[0] < 1 or G.ndim != 2 or G.shape[0] != P.shape[0]:
        raise ValueError(f"reference_gains: points {P.shape}, gains {G.shape}; allowed: (m, 2) and "
                         "(m, n_harmonics), m >= 1")
    if n_harmonics is not None and G.shape[1] != n_harmonics:
        raise ValueError(f"reference_gains: {G.shape[1]} harmonics; allowed: {n_harmonics} (as trained)")
    if not (np.all(np.isfinite(P)) and np.all(np.isfinite(G)) and np.all(G > 0)):
        raise ValueError("reference_gains: allowed: finite points and finite gains > 0")
    return P, G
