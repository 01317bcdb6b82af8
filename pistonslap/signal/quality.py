"""Checks that a recorded vibration channel can carry a diagnosis at all.

A dead or disconnected accelerometer gives a constant channel, whose
squared envelope is zero: every stage downstream would read it as a quiet,
healthy engine. A channel driven past its measuring range is clipped: the
impacts the method lives on are cut flat, and what is left reads as a weaker
slap, possibly in another cylinder. The first is refused, the second noted.
"""
from __future__ import annotations

import numpy as np

from ._checks import SignalError, as_signal

__all__ = ["clipped_fraction", "vibration_notes"]

#: a channel is called clipped when one of its extremes holds at least this many samples ...
CLIP_MIN_SAMPLES = 3
#: ... some of them consecutive (a flat top; an unclipped peak has one highest sample)
CLIP_MIN_RUN = 2


def _at_extremes(a: np.ndarray, rel_tol: float):
    """Per extreme (max, min): samples within ``rel_tol * (max - min)`` of it, and the
    longest run of consecutive such samples."""
    lo, hi = float(a.min()), float(a.max())
    tol = rel_tol * (hi - lo)
    counts, runs = [], []
    for at in (a >= hi - tol, a <= lo + tol):
        counts.append(int(np.count_nonzero(at)))
        edges = np.flatnonzero(np.diff(np.concatenate(([0], at.view(np.int8), [0]))))
        runs.append(int((edges[1::2] - edges[::2]).max()) if edges.size else 0)
    return counts, runs


def clipped_fraction(x, rel_tol: float = 1e-6) -> float:
    """Share of samples at the signal's extreme values.

    Parameters
    ----------
    x : array_like, shape (n,)
        A vibration signal (any unit).
    rel_tol : float
        A sample counts as at an extreme when within ``rel_tol * (max - min)``
        of the maximum or of the minimum.

    Returns
    -------
    float
        In [0, 1]: about ``2 / n`` for an unclipped signal; a clipped channel
        holds many samples at its rails.
    """
    a = as_signal(x, "x")
    if not a.max() > a.min():
        return 1.0
    return float(sum(_at_extremes(a, rel_tol)[0])) / a.size


def vibration_notes(x, name: str = "accel") -> list[str]:
    """Refuse a constant vibration channel; return notes on a clipped one.

    Parameters
    ----------
    x : array_like, shape (n,)
    name : str
        Channel name used in messages.

    Returns
    -------
    list of str
        Empty, or one note saying how many samples sit at the extremes.

    Raises
    ------
    SignalError
        Every sample has the same value (a dead or disconnected sensor).
    """
    a = as_signal(x, name)
    lo, hi = float(a.min()), float(a.max())
    if not hi > lo:
        raise SignalError(f"{name}: every sample equals {lo:g}; allowed: a vibration signal "
                          "that varies (a constant channel is a dead or disconnected sensor)")
    counts, runs = _at_extremes(a, 1e-6)
    if max(counts) >= CLIP_MIN_SAMPLES and max(runs) >= CLIP_MIN_RUN:
        n = sum(counts)
        return [f"{name}: {n} samples ({100 * n / a.size:.2g} %) sit at the channel's extremes "
                f"({lo:.4g} / {hi:.4g}), up to {max(runs)} in a row: it looks clipped (measuring "
                "range exceeded); impacts are cut flat, so slap reads weaker than it is"]
    return []
