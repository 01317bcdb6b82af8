"""Plots of the diagnosis stages (matplotlib, Agg backend; each returns its Figure).

- :func:`plot_detection_outputs` -- MLP1 output case by case (seed Figure 23)
- :func:`plot_severity_outputs` -- MLP2 output case by case, on the severity
  scale with the clearance ratio beside it (seed Figure 24)
- :func:`plot_confusion` -- a confusion matrix with counts
- :func:`plot_selection_table` -- Eq. (6) against hidden-layer size

Save with :func:`pistonslap.signal.plots.save_figure` (atomic).
"""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg", force=False)
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .severity import SEVERITY_TO_CLEARANCE  # noqa: E402


def _fig_ax(ax, figsize):
    if ax is None:
        fig, ax = plt.subplots(figsize=figsize, layout="constrained")
        return fig, ax
    return ax.figure, ax


def plot_detection_outputs(p_slap, y_slap, *, threshold=0.5, ax=None, title="Detection (MLP1)"):
    """Detector output per test case, true slap cases marked.

    Parameters
    ----------
    p_slap : array-like, shape (n,)
        Detector outputs in [0, 1].
    y_slap : array-like of int, shape (n,)
        Truth (1 = slap), from evaluation bookkeeping.
    threshold : float
    ax : matplotlib Axes, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    p = np.asarray(p_slap, dtype=float)
    y = np.asarray(y_slap).astype(int)
    fig, ax = _fig_ax(ax, (8, 3.2))
    k = np.arange(1, p.size + 1)
    ax.plot(k, y, "s", mfc="none", color="0.5", label="target")
    ax.plot(k, p, "o", color="C0", ms=4, label="network output")
    wrong = (p >= threshold) != (y == 1)
    if wrong.any():
        ax.plot(k[wrong], p[wrong], "x", color="C3", ms=9, label="wrong")
    ax.axhline(threshold, color="C1", lw=0.8, ls="--", label=f"threshold {threshold:g}")
    ax.set(xlabel="test case", ylabel="output (0 normal, 1 slap)", ylim=(-0.1, 1.1), title=title)
    ax.legend(loc="center right", fontsize=8)
    return fig


def plot_severity_outputs(severity, clearance_ratio, *, ax=None, title="Severity (MLP2)"):
    """Severity per slap test case against its target ``clearance_ratio / 6``.

    Parameters
    ----------
    severity : array-like, shape (n,)
        Network outputs on the seed scale (0.5 = 3x, 1.0 = 6x).
    clearance_ratio : array-like, shape (n,)
        True clearance over normal (targets are ``ratio / 6``).
    ax : matplotlib Axes, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    s = np.asarray(severity, dtype=float)
    r = np.asarray(clearance_ratio, dtype=float)
    fig, ax = _fig_ax(ax, (8, 3.2))
    order = np.argsort(r, kind="stable")
    k = np.arange(1, s.size + 1)
    ax.plot(k, r[order] / SEVERITY_TO_CLEARANCE, "s", mfc="none", color="0.5", label="target")
    ax.plot(k, s[order], "o", color="C0", ms=4, label="network output")
    ax.set(xlabel="slap test case (sorted by clearance)", ylabel="severity", title=title)
    sec = ax.secondary_yaxis("right", functions=(lambda v: v * SEVERITY_TO_CLEARANCE,
                                                 lambda v: v / SEVERITY_TO_CLEARANCE))
    sec.set_ylabel("clearance / normal")
    ax.legend(loc="upper left", fontsize=8)
    return fig


def plot_confusion(confusion, labels, *, ax=None, title="", xlabel="predicted",
                   ylabel="true"):
    """A confusion matrix with its counts written in the cells.

    Parameters
    ----------
    confusion : array-like of int, shape (k, k)
        Rows true, columns predicted (as :func:`evaluate_stages` gives).
    labels : sequence of str or int, length k

    Returns
    -------
    matplotlib.figure.Figure
    """
    m = np.asarray(confusion)
    fig, ax = _fig_ax(ax, (3.6, 3.2))
    ax.imshow(m, cmap="Blues", vmin=0)
    for (i, j), v in np.ndenumerate(m):
        ax.text(j, i, str(v), ha="center", va="center",
                color="white" if v > 0.6 * max(m.max(), 1) else "black")
    ax.set_xticks(range(len(labels)), [str(x) for x in labels])
    ax.set_yticks(range(len(labels)), [str(x) for x in labels])
    ax.set(xlabel=xlabel, ylabel=ylabel, title=title)
    return fig


def plot_selection_table(table, *, ax=None, title="Hidden-layer size by Eq. (6)"):
    """Cross-validated Eq. (6) (mean and fold spread) for each value tried.

    Parameters
    ----------
    table : SelectionTable
        From :func:`select_hidden_size`.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, ax = _fig_ax(ax, (4.5, 3.2))
    x = np.arange(len(table.values))
    ax.errorbar(x, table.mean, yerr=table.std, fmt="o-", capsize=3)
    ax.set_xticks(x, [str(v) for v in table.values])
    ax.set(xlabel=table.param, ylabel="Eq. (6), cross-validated", title=title)
    return fig
