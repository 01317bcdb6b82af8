"""The report's figures (matplotlib, Agg), counterparts of the seed's.

Each function takes plain data, draws one figure and returns it; the caller
saves it with :func:`pistonslap.signal.plots.save_figure` (atomic).
"""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg", force=False)
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

NORMAL_C, SLAP_C = "tab:blue", "tab:red"


def _two(crank, env):
    return np.concatenate([crank, crank + 720.0]), np.concatenate([env, env])


def fig_raw_and_envelope(normal, slap, title=""):
    """Seed Fig. 7: raw acceleration (one cycle) and squared envelope, normal vs slap.

    ``normal``/``slap``: dicts with ``t`` (s), ``accel`` (m/s^2), ``crank_deg``,
    ``mean`` (squared envelope, (m/s^2)^2) and ``label``.
    """
    fig, ax = plt.subplots(2, 2, figsize=(10, 5.5), layout="constrained", sharey="row")
    for j, (d, c) in enumerate(((normal, NORMAL_C), (slap, SLAP_C))):
        if d is None:
            ax[0, j].text(0.5, 0.5, "no such recording in this design", ha="center",
                          transform=ax[0, j].transAxes)
            continue
        ax[0, j].plot(1e3 * d["t"], d["accel"], lw=0.5, color=c)
        ax[0, j].set_title(d["label"], fontsize=9)
        ax[0, j].set_xlabel("time (ms)")
        ax[0, j].set_ylabel("acceleration (m/s$^2$)")
        x, y = _two(d["crank_deg"], d["mean"])
        ax[1, j].plot(x, y, lw=1, color=c)
        ax[1, j].set_xlim(0, 1440)
        ax[1, j].set_xticks(np.arange(0, 1441, 180))
        ax[1, j].set_xlabel("crank angle (deg, two cycles)")
        ax[1, j].set_ylabel("squared envelope ((m/s$^2$)$^2$)")
    fig.suptitle(title or "raw acceleration and squared envelope: normal vs piston slap", fontsize=10)
    return fig


def fig_envelopes_vs_load(curves, title=""):
    """Seed Fig. 8: squared envelopes at one speed, different loads.

    ``curves``: list of ``(label, crank_deg, mean)``.
    """
    fig, ax = plt.subplots(figsize=(9, 3.6), layout="constrained")
    for lab, crank, env in curves:
        x, y = _two(crank, env)
        ax.plot(x, y, lw=1, label=lab)
    ax.set_xlim(0, 1440)
    ax.set_xticks(np.arange(0, 1441, 180))
    ax.set_xlabel("crank angle (deg, two cycles; 0 = cyl-1 firing TDC)")
    ax.set_ylabel("squared envelope ((m/s$^2$)$^2$)")
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=10)
    return fig


def fig_sim_vs_rig(pairs, title=""):
    """Seed Fig. 20: simulated vs rig envelopes for matching conditions.

    ``pairs``: list of ``(label, (crank, sim_mean), (crank, rig_mean))``.
    """
    n = max(1, len(pairs))
    fig, axs = plt.subplots(n, 1, figsize=(9, 2.6 * n), layout="constrained", squeeze=False)
    for ax, (lab, sim, rig) in zip(axs[:, 0], pairs):
        for (crank, env), name, c in ((sim, "simulated (training)", "tab:green"),
                                      (rig, "virtual rig (test)", "k")):
            if crank is None:
                continue
            x, y = _two(crank, env)
            ax.plot(x, y, lw=1, color=c, label=name)
        ax.set_xlim(0, 1440)
        ax.set_xticks(np.arange(0, 1441, 180))
        ax.set_title(lab, fontsize=9)
        ax.set_ylabel("sq. envelope")
        ax.legend(fontsize=7)
    axs[-1, 0].set_xlabel("crank angle (deg, two cycles)")
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def fig_reference_gains(table, title=""):
    """Per-harmonic reference gains: simulated healthy over calibration amplitude, per point.

    ``table``: ``{"points": [[speed_rpm, load_Nm], ...], "gains": [[g_1, ...], ...]}``
    (:func:`pistonslap.classifiers.reference_harmonic_gains`). 1 = the model's normal
    envelope matches the engine's in that harmonic; a flat line = a level difference only.
    """
    fig, ax = plt.subplots(figsize=(9, 3.4), layout="constrained")
    for (s, q), g in zip(table["points"], table["gains"]):
        ax.semilogy(np.arange(1, len(g) + 1), g, marker=".", lw=1, label=f"{s:g} rpm / {q:g} N m")
    ax.axhline(1.0, color="k", lw=0.6)
    ax.set_xlabel("harmonic of the two-cycle squared envelope")
    ax.set_ylabel("gain (simulated / recorded)")
    ax.legend(fontsize=7, ncol=3)
    if title:
        ax.set_title(title, fontsize=10)
    return fig


def fig_confusion(matrix, labels, title, xlabel="predicted", ylabel="true"):
    m = np.asarray(matrix)
    fig, ax = plt.subplots(figsize=(1.2 + 0.9 * len(labels), 1.0 + 0.8 * len(labels)), layout="constrained")
    ax.imshow(m, cmap="Blues", vmin=0, vmax=max(1, m.max()))
    for i in range(m.shape[0]):
        for j in range(m.shape[1]):
            ax.text(j, i, str(m[i, j]), ha="center", va="center",
                    color="white" if m[i, j] > 0.6 * max(1, m.max()) else "black")
    ax.set_xticks(range(len(labels)))
    ax.set_yticks(range(len(labels)))
    ax.set_xticklabels([str(v) for v in labels])
    ax.set_yticklabels([str(v) for v in labels])
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    return fig


def fig_detection_outputs(cases, threshold=0.5):
    """Seed Fig. 23: MLP1 output case by case (true slap red, normal blue)."""
    fig, ax = plt.subplots(figsize=(max(7, 0.18 * len(cases) + 2), 3.4), layout="constrained")
    x = np.arange(1, len(cases) + 1)
    p = np.array([c["p_slap"] for c in cases])
    col = [SLAP_C if c["true_slap"] else NORMAL_C for c in cases]
    ax.bar(x, p, color=col, width=0.7)
    ax.scatter(x, p, c=col, s=14, zorder=4, edgecolors="k", linewidths=0.4)  # visible near 0 too
    ax.scatter(x, [1.0 if c["true_slap"] else 0.0 for c in cases], marker="_", color="k", s=60,
               label="target", zorder=3)
    ax.axhline(threshold, color="gray", ls="--", lw=0.8, label=f"threshold {threshold:g}")
    ax.set_xlim(0.3, len(cases) + 0.7)
    ax.set_ylim(-0.05, 1.1)
    ax.set_xlabel("rig test case")
    ax.set_ylabel("MLP1 output (p_slap)")
    ax.set_title("MLP1 output per rig recording (red: true slap, blue: normal clearance)", fontsize=9)
    ax.legend(fontsize=7, loc="center right")
    return fig


def fig_severity_outputs(cases):
    """Seed Fig. 24(a): MLP2 output case by case for the true slap cases, with targets."""
    slap = [c for c in cases if c["true_slap"]]
    fig, ax = plt.subplots(figsize=(max(7, 0.2 * len(slap) + 2), 3.6), layout="constrained")
    x = np.arange(1, len(slap) + 1)
    y = np.array([c["stage_severity"] for c in slap])
    tgt = np.array([c["true_clearance_ratio"] / 6.0 for c in slap])
    trained = np.isin([c["true_clearance_ratio"] for c in slap], (3.0, 6.0))
    ax.plot(x[trained], y[trained], "o", color="tab:red", label="MLP2 output (3x/6x, trained levels)")
    ax.plot(x[~trained], y[~trained], "s", color="tab:purple", label="MLP2 output (4.5x/8x, untrained)")
    ax.plot(x, tgt, "_", color="k", ms=14, mew=2, label="target (clearance ratio / 6)")
    for xi, t in zip(x[~trained], tgt[~trained]):
        ax.plot([xi, xi], [0.9 * t, 1.1 * t], color="gray", lw=3, alpha=0.4)
    ax.set_xlabel("rig slap case")
    ax.set_ylabel("severity (0.5 = 3x, 1.0 = 6x)")
    ax.set_xlim(0.3, len(slap) + 0.7)
    ax.set_title("MLP2 output per rig slap recording (grey bars: +-10% of the untrained targets)",
                 fontsize=9)
    ax.legend(fontsize=7)
    return fig


def fig_localization_outputs(cases):
    """PNN output case by case for the true slap cases."""
    slap = [c for c in cases if c["true_slap"]]
    fig, ax = plt.subplots(figsize=(max(7, 0.2 * len(slap) + 2), 3.0), layout="constrained")
    x = np.arange(1, len(slap) + 1)
    ax.plot(x, [c["true_cylinder"] for c in slap], "_", color="k", ms=14, mew=2, label="true cylinder")
    ax.plot(x, [c["stage_cylinder"] for c in slap], "o", color="tab:orange", label="PNN output")
    ax.set_yticks([1, 2, 3, 4])
    ax.set_ylim(0.5, 4.5)
    ax.set_xlim(0.3, len(slap) + 0.7)
    ax.set_xlabel("rig slap case")
    ax.set_ylabel("cylinder")
    ax.set_title("PNN output per rig slap recording", fontsize=9)
    ax.legend(fontsize=7)
    return fig


def fig_selection(rows, param, title):
    """Cross-validated Eq. (6) per candidate (hidden size / spread)."""
    fig, ax = plt.subplots(figsize=(4.5, 3), layout="constrained")
    v = [str(r[param]) for r in rows]
    m = [r["fitness_mean"] for r in rows]
    s = [r["fitness_std"] for r in rows]
    ax.errorbar(range(len(v)), m, yerr=s, fmt="o-", capsize=3)
    ax.set_xticks(range(len(v)))
    ax.set_xticklabels(v)
    ax.set_xlabel(param)
    ax.set_ylabel("CV Eq. (6) / error rate")
    ax.set_title(title, fontsize=9)
    return fig
