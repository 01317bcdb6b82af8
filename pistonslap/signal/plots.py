"""Plots of the signal chain (matplotlib, Agg backend; each returns its Figure).

- :func:`plot_kurtogram` -- the fast kurtogram grid (seed Figure 6)
- :func:`plot_squared_envelopes` -- squared envelopes over two cycles of crank
  angle for several recordings (Figures 7-9)
- :func:`plot_phase_polar` -- polar diagrams of harmonic phases (Figure 10)
- :func:`plot_impulse_phase_demo` -- ideal impulse trains and the polar
  phases of their harmonics (Figures 11-12)
"""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg", force=False)
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ._checks import SignalError  # noqa: E402
from .harmonics import impulse_train, two_cycle_coefficients  # noqa: E402

__all__ = ["plot_kurtogram", "plot_squared_envelopes", "plot_phase_polar", "plot_impulse_phase_demo",
           "save_figure"]


def save_figure(fig, path, dpi: int = 120):
    """Save atomically (temporary file in the same folder, then rename)."""
    import os
    import tempfile
    from pathlib import Path
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=path.suffix or ".png", dir=path.parent)
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=dpi, format=(path.suffix[1:] or "png"))
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def _fig_ax(ax, **kw):
    if ax is None:
        fig, ax = plt.subplots(**kw)
        return fig, ax
    return ax.figure, ax


def plot_kurtogram(result, ax=None, *, cmap: str = "jet", title: str | None = None):
    """Kurtogram grid over frequency (Hz) and level, with the pick marked.

    Parameters
    ----------
    result : KurtogramResult
    ax : matplotlib Axes, optional
    """
    fig, ax = _fig_ax(ax, figsize=(7, 4))
    nrow, ncol = result.grid.shape
    im = ax.imshow(result.grid, aspect="auto", cmap=cmap, origin="upper", interpolation="nearest",
                   extent=(0, result.fs / 2, nrow - 0.5, -0.5))
    ax.set_yticks(np.arange(nrow))
    ax.set_yticklabels([f"{lv:.1f}" for lv in result.levels])
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("level k")
    fig.colorbar(im, ax=ax, label="spectral kurtosis")
    ax.plot([result.fc_hz], [result.row], "w+", ms=12, mew=2)
    ax.set_title(title or (f"fast kurtogram: Kmax={result.kmax:.3g} at level {result.level:.3g}, "
                           f"fc={result.fc_hz:.4g} Hz, bw={result.bandwidth_hz:.4g} Hz"), fontsize=9)
    return fig


def _curve(item):
    if hasattr(item, "crank_deg") and hasattr(item, "mean"):
        return np.asarray(item.crank_deg), np.asarray(item.mean)
    crank, env = item
    return np.asarray(crank, dtype=float), np.asarray(env, dtype=float)


def plot_squared_envelopes(items, labels=None, ax=None, *, two_cycles: bool = True, unit: str = "(m/s^2)^2",
                           title: str | None = None):
    """Synchronously averaged squared envelopes over crank angle.

    Parameters
    ----------
    items : sequence of EnvelopeFeatures or (crank_deg, envelope) pairs
    labels : sequence of str, optional
    two_cycles : bool
        Show two cycles (0..1440 deg), as every figure of the seed does.
    """
    items = list(items)
    if not items:
        raise SignalError("plot_squared_envelopes: nothing to plot")
    labels = list(labels) if labels is not None else [f"#{i + 1}" for i in range(len(items))]
    fig, ax = _fig_ax(ax, figsize=(8, 3.5))
    for item, lab in zip(items, labels):
        crank, env = _curve(item)
        if two_cycles:
            crank = np.concatenate([crank, crank + 720.0])
            env = np.concatenate([env, env])
        ax.plot(crank, env, lw=1, label=lab)
    ax.set_xlabel("crank angle (deg, 0 = cyl-1 firing TDC)")
    ax.set_ylabel(f"squared envelope {unit}")
    ax.set_xlim(0, 1440 if two_cycles else 720)
    ax.set_xticks(np.arange(0, (1440 if two_cycles else 720) + 1, 180))
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title)
    return fig


def plot_phase_polar(phases_deg, amplitudes=None, labels=None, *, harmonics=range(1, 11), ncols: int = 5,
                     title: str | None = None):
    """Polar diagrams of harmonic phases, one panel per harmonic (seed Figure 10).

    Parameters
    ----------
    phases_deg : array_like, shape (n_cases, n_harmonics)
        Column j = harmonic j+1.
    amplitudes : array_like, shape (n_cases, n_harmonics), optional
        Radius of each point (default 1: phases only).
    labels : array_like, shape (n_cases,), optional
        Group (e.g. faulty cylinder) for colours.
    harmonics : iterable of int
        Harmonics to draw (1-based).
    """
    P = np.atleast_2d(np.asarray(phases_deg, dtype=float))
    harmonics = list(harmonics)
    if max(harmonics) > P.shape[1] or min(harmonics) < 1:
        raise SignalError(f"harmonics {harmonics} outside 1..{P.shape[1]}")
    A = np.ones_like(P) if amplitudes is None else np.atleast_2d(np.asarray(amplitudes, dtype=float))
    lab = np.zeros(P.shape[0], dtype=int) if labels is None else np.asarray(labels)
    groups = list(dict.fromkeys(lab.tolist()))
    nrows = int(np.ceil(len(harmonics) / ncols))
    fig = plt.figure(figsize=(2.4 * min(ncols, len(harmonics)), 2.6 * nrows + 0.4), layout="constrained")
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, h in enumerate(harmonics):
        ax = fig.add_subplot(nrows, min(ncols, len(harmonics)), i + 1, projection="polar")
        for gi, g in enumerate(groups):
            m = lab == g
            th = np.deg2rad(P[m, h - 1])
            r = A[m, h - 1]
            c = colors[gi % len(colors)]
            for t_, r_ in zip(th, r):
                ax.plot([0, t_], [0, r_], color=c, lw=0.8)
            ax.plot(th, r, "o", color=c, ms=3, label=str(g) if i == 0 and labels is not None else None)
        ax.set_title(f"harmonic {h}", fontsize=9)
        ax.set_yticklabels([])
        ax.tick_params(labelsize=7)
    if labels is not None:
        fig.legend(loc="outside lower center", ncol=len(groups), fontsize=8)
    if title:
        fig.suptitle(title)
    return fig


def plot_impulse_phase_demo(period: int = 800, shift: int = 200, n_signals: int = 3, n_harmonics: int = 5):
    """The seed's Figures 11-12: impulse trains a quarter cycle apart and their phases.

    Top row: ``n_signals`` two-period impulse trains, each delayed by
    ``shift`` samples more. Bottom: polar diagrams of harmonics
    1..``n_harmonics`` (two-period convention) for the three signals.
    """
    sigs = [impulse_train(period, s * shift, 2) for s in range(n_signals)]
    coef = np.array([two_cycle_coefficients(x[:period], n_harmonics) for x in sigs])
    fig = plt.figure(figsize=(2.4 * n_harmonics, 5.5), layout="constrained")
    ncol = int(np.lcm(n_signals, n_harmonics))
    gs = fig.add_gridspec(2, ncol)
    ws, wh = ncol // n_signals, ncol // n_harmonics
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, x in enumerate(sigs):
        ax = fig.add_subplot(gs[0, i * ws:(i + 1) * ws])
        ax.stem(np.arange(x.size), x, markerfmt=" ", basefmt=" ", linefmt=colors[i % len(colors)])
        ax.set_title(f"signal {i + 1} (shift {i * shift})", fontsize=9)
        ax.set_xlabel("sample")
        ax.set_xlim(0, x.size)
    for h in range(n_harmonics):
        ax = fig.add_subplot(gs[1, h * wh:(h + 1) * wh], projection="polar")
        for i in range(n_signals):
            c = coef[i, h]
            ax.plot([0, np.angle(c)], [0, np.abs(c)], color=colors[i % len(colors)], lw=2,
                    label=f"signal {i + 1}" if h == 0 else None)
        ax.set_title(f"harmonic {h + 1}", fontsize=9)
        ax.set_yticklabels([])
        ax.tick_params(labelsize=7)
    fig.legend(loc="outside lower center", ncol=n_signals, fontsize=8)
    return fig
