"""Fast kurtogram (Antoni 2007) on a 1/3-binary tree filter bank.

The signal is split recursively into half bands by a pair of quasi-analytic
FIR filters (decimating by 2 at each split), and each binary node is also
split into thirds (decimating by 3). The kurtosis of every complex subband
fills a grid over (level, frequency); its maximum picks the band where the
signal is most impulsive. The filter bank and the pick follow Antoni's
published MATLAB ``Fast_kurtogram`` so the grid can be compared with it
number for number (see ``tests/test_signal_kurtogram.py``).

Reference: J. Antoni, "Fast computation of the kurtogram for the detection
of transient faults", Mechanical Systems and Signal Processing 21 (2007).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.signal import firwin, upfirdn

from ._checks import SignalError, as_signal, check_fs, check_int

__all__ = ["KurtogramResult", "fast_kurtogram", "kurtogram_levels", "band_envelope", "band_envelope_t0"]


@lru_cache(maxsize=None)
def _filters():
    """The analysis filters (h, g) for the binary split and (h1, h2, h3) for thirds.

    ``h`` is a 17-tap Hamming low-pass with cutoff 0.2 fs (MATLAB ``fir1(16, .4)``)
    shifted to +fs/8, so it passes the lower half of the positive band; ``g``
    is its quadrature mirror (upper half). ``h1..h3`` are a 25-tap low-pass
    (``fir1(24, .8/3)``) shifted to the centres of the three thirds.
    """
    n16 = np.arange(17)
    # firwin(numtaps, cutoff relative to Nyquist) with the default Hamming
    # window and DC scaling is MATLAB's fir1.
    h = firwin(17, 0.4) * np.exp(2j * np.pi * n16 * 0.125)
    n = np.arange(2, 18)
    g = h[np.mod(1 - n, 16)] * (-1.0) ** (1 - n)
    n24 = np.arange(25)
    h1 = firwin(25, 0.8 / 3) * np.exp(2j * np.pi * n24 * 0.25 / 3)
    h2 = h1 * np.exp(2j * np.pi * n24 / 6)
    h3 = h1 * np.exp(2j * np.pi * n24 / 3)
    return h, g, (h1, h2, h3)


def _kurt_rows(X: np.ndarray) -> np.ndarray:
    """Kurtosis of each row: normalised fourth moment minus 3 (real) or 2 (complex).

    A null row (all zero, or energy below machine epsilon) gives 0, as in
    Antoni's code.
    """
    X = X - X.mean(axis=-1, keepdims=True)
    p2 = np.abs(X) ** 2
    e = p2.mean(axis=-1)
    k4 = (p2 ** 2).mean(axis=-1)
    ok = e >= np.finfo(float).eps
    k = np.zeros(e.shape)
    k[ok] = k4[ok] / e[ok] ** 2 - (2.0 if np.iscomplexobj(X) else 3.0)
    return k


def _kurt(x: np.ndarray) -> float:
    """Kurtosis of one subband (see :func:`_kurt_rows`); 0 for an empty band."""
    if x.size == 0:
        return 0.0
    return float(_kurt_rows(x[None, :])[0])


def _fir_decimate(h: np.ndarray, x: np.ndarray, q: int, phase: int) -> np.ndarray:
    """``lfilter(h, 1, x, axis=-1)[..., phase::q]`` computed polyphase (kept outputs only)."""
    n = x.shape[-1]
    n_out = len(range(phase, n, q))
    pad = np.zeros(x.shape[:-1] + (q - phase,), dtype=x.dtype)
    return upfirdn(h, np.concatenate([pad, x], axis=-1), 1, q, axis=-1)[..., 1:1 + n_out]


def _split2(x: np.ndarray):
    """Binary split of each row: (low, high) halves, each decimated by 2, natural order."""
    h, g, _ = _filters()
    n = x.shape[-1]
    a = _fir_decimate(h, x, 2, 1)  # MATLAB a(2:2:N)
    d = _fir_decimate(g, x, 2, 1)
    # (-1)^k with k from 1 (MATLAB indexing): shifts the mirrored upper half
    # back to positive frequencies so deeper splits stay in natural order.
    d = d * np.where(np.arange(1, d.shape[-1] + 1) % 2 == 1, -1.0, 1.0)
    return a[..., : n // 2], d[..., : n // 2]


def _split3(x: np.ndarray):
    """Split each row into thirds, each decimated by 3 (leaves of the tree)."""
    _, _, hs = _filters()
    return [_fir_decimate(hk, x, 3, 2) for hk in hs]  # MATLAB a(3:3:N)


def kurtogram_levels(nlevel: int) -> np.ndarray:
    """Row levels of the grid: 0, 1, log2(3), 2, 1+log2(3), ..., nlevel (2*nlevel values)."""
    lev = [0.0]
    for k in range(1, nlevel + 1):
        lev.append(float(k))
        lev.append(k + np.log2(3) - 1)
    return np.array(lev[: 2 * nlevel])


@dataclass(frozen=True)
class KurtogramResult:
    """Output of :func:`fast_kurtogram`.

    Attributes
    ----------
    grid : ndarray, shape (2*nlevel, 3*2**nlevel)
        Kurtosis of each subband (negative values clipped to 0); each node's
        value repeated over the columns it covers, columns in increasing
        frequency.
    levels : ndarray, shape (2*nlevel,)
        Decomposition level of each row (0, 1, 1.585, 2, ...).
    freq_hz : ndarray, shape (3*2**nlevel,)
        Centre frequency of each column (Hz).
    kmax : float
        Largest kurtosis in the grid.
    level : float
        Level of the picked band (row ``row``).
    row, col : int
        Grid cell of the pick (first maximum in column-major order, like MATLAB).
    fc_hz, bandwidth_hz : float
        Centre frequency and bandwidth of the picked band (Hz).
    band_hz : tuple(float, float)
        ``(fc - bw/2, fc + bw/2)`` in Hz.
    fs : float
        Sampling frequency (Hz).
    nlevel : int
        Number of decomposition levels.
    envelope : ndarray (complex) or None
        Complex envelope of the picked band, at the band's own (decimated)
        rate ``fs / decimation``.
    decimation : int
        Decimation factor of ``envelope`` relative to ``fs``.
    envelope_t0_s : float
        Time (s) that ``envelope[0]`` stands for: the causal filters of the
        tree delay a band by several of its samples, so ``envelope[j]`` is
        at ``envelope_t0_s + j*decimation/fs`` (see ``envelope_time_s``).
    """

    grid: np.ndarray
    levels: np.ndarray
    freq_hz: np.ndarray
    kmax: float
    level: float
    row: int
    col: int
    fc_hz: float
    bandwidth_hz: float
    band_hz: tuple
    fs: float
    nlevel: int
    envelope: np.ndarray | None
    decimation: int
    envelope_t0_s: float = 0.0

    @property
    def envelope_time_s(self) -> np.ndarray:
        """Time (s) of each ``envelope`` sample, the filter bank's delay removed."""
        n = 0 if self.envelope is None else self.envelope.size
        return self.envelope_t0_s + np.arange(n) * self.decimation / self.fs


def _grid(x: np.ndarray, nlevel: int) -> np.ndarray:
    """Fill the (2*nlevel, 3*2**nlevel) kurtosis grid, level by level.

    Row of binary level L (L >= 1) is 2L - 1; the thirds of binary level L
    (level L + log2 3) are row 2L + 2, for L = 0 .. nlevel - 2. All nodes of
    one level have the same length, so a level is one 2-D array (one row per
    node, in frequency order) and is filtered in one call.
    """
    h, g, _ = _filters()
    ncol = 3 * 2 ** nlevel
    grid = np.zeros((2 * nlevel, ncol))
    grid[0, :] = _kurt(x)
    # MATLAB drops length(h)-1 samples of the low branch and the thirds and
    # length(g)-1 of the high branch (filter start-up transients).
    drop_h, drop_g = h.size - 1, g.size - 1
    nodes = x[None, :]
    for lev in range(nlevel):
        if lev <= nlevel - 2:
            thirds = _split3(nodes)  # 3 arrays (n_nodes, m)
            k3 = np.stack([_kurt_rows(t[:, drop_h:]) for t in thirds], axis=1).ravel()  # node-major
            grid[2 * lev + 2, :] = np.repeat(k3, ncol // k3.size)
        a, d = _split2(nodes)
        k2 = np.stack([_kurt_rows(a[:, drop_h:]), _kurt_rows(d[:, drop_g:])], axis=1).ravel()
        grid[2 * lev + 1, :] = np.repeat(k2, ncol // k2.size)
        nodes = np.stack([a, d], axis=1).reshape(-1, a.shape[-1])  # children in frequency order
    return np.maximum(grid, 0.0)


def band_envelope(x, fs: float, level: float, fc_hz: float):
    """Complex envelope of one band of the 1/3-binary tree.

    Parameters
    ----------
    x : array_like, shape (n,)
        Real signal.
    fs : float
        Sampling frequency (Hz).
    level : float
        Tree level: an integer (binary node) or ``k + log2(3) - 1`` (thirds).
    fc_hz : float
        Centre frequency of the band (Hz), e.g. ``KurtogramResult.fc_hz``.

    Returns
    -------
    env : ndarray (complex), shape (~n / decimation,)
        Subband signal; ``abs(env)**2`` is its squared envelope.
    decimation : int
        Sampling rate of ``env`` is ``fs / decimation``.
    """
    x = as_signal(x, "x", min_len=8)
    fs = check_fs(fs)
    x = x - x.mean()
    third = abs(level - round(level)) > 1e-6
    lev2 = int(round(level - np.log2(3))) if third else int(round(level))
    if lev2 < 0 or abs(lev2 + (np.log2(3) if third else 0.0) - level) > 1e-6:
        raise SignalError(f"level {level!r} is not a level of the 1/3-binary tree "
                          "(0, 1, log2(3), 2, 1+log2(3), ...)")
    bw_norm = 2.0 ** (-(level + 1))
    f_norm = fc_hz / fs
    if not (0 <= f_norm <= 0.5):
        raise SignalError(f"fc_hz={fc_hz!r} is outside 0..fs/2={fs / 2:g} Hz")
    nbands = int(round(0.5 / bw_norm))
    idx = min(int(np.floor(f_norm / bw_norm)), nbands - 1)
    if third:
        ibin, k = divmod(idx, 3)
    else:
        ibin, k = idx, None
    node = x
    dec = 1
    for bit in range(lev2 - 1, -1, -1):
        a, d = _split2(node)
        node = d if (ibin >> bit) & 1 else a
        dec *= 2
    if level == 0:
        return node.astype(complex), 1
    if third:
        node = _split3(node)[k]
        dec *= 3
    return node, dec


def band_envelope_t0(fs: float, level: float, fc_hz: float) -> float:
    """Time (s) of sample 0 of :func:`band_envelope` (negative: the tree's delay).

    Found by passing a unit impulse through the same band and locating the
    peak of its envelope (parabolic interpolation), so it is exactly the
    delay of the filters used.
    """
    fs = check_fs(fs)
    third = abs(level - round(level)) > 1e-6
    lev2 = int(round(level - np.log2(3))) if third else int(round(level))
    if level == 0:
        return 0.0
    n = 2 ** (lev2 + 1) * 3 * 64
    p = n // 2
    x = np.zeros(n)
    x[p] = 1.0
    env, dec = band_envelope(x, fs, level, fc_hz)
    m = np.abs(env) ** 2
    j = int(np.argmax(m))
    frac = 0.0
    if 0 < j < m.size - 1:
        a, b, c = m[j - 1], m[j], m[j + 1]
        den = a - 2 * b + c
        frac = 0.5 * (a - c) / den if den != 0 else 0.0
    return float((p - (j + frac) * dec) / fs)


def fast_kurtogram(x, fs: float, nlevel: int = 7, *, envelope: bool = True) -> KurtogramResult:
    """Fast kurtogram of a real signal (Antoni 2007).

    Parameters
    ----------
    x : array_like, shape (n,)
        Real signal, finite. Its mean is removed.
    fs : float
        Sampling frequency (Hz).
    nlevel : int
        Number of decomposition levels; needs ``n >= 2**(nlevel + 7)``
        (the check of Antoni's code: level <= log2(n) - 7).
    envelope : bool
        Also compute the complex envelope of the picked band.

    Returns
    -------
    KurtogramResult
        Grid, levels, pick (kmax, level, fc_hz, bandwidth_hz) and envelope.

    Notes
    -----
    Cost is linear in ``n`` (each level filters ``n`` samples in total).
    """
    x = as_signal(x, "x", min_len=16)
    fs = check_fs(fs)
    nlevel = check_int("nlevel", nlevel, 1, 30)
    nmax = int(np.floor(np.log2(x.size))) - 7
    if nlevel > nmax:
        raise SignalError(f"nlevel={nlevel} is too deep for {x.size} samples; "
                          f"at most {max(nmax, 0)} (needs n >= 2**(nlevel+7))")
    x = x - x.mean()
    grid = _grid(x, nlevel)
    levels = kurtogram_levels(nlevel)
    ncol = grid.shape[1]
    freq = fs * (np.arange(ncol) / (3 * 2 ** (nlevel + 1)) + 1.0 / (3 * 2 ** (2 + nlevel)))
    # first maximum in column-major order, as MATLAB's max(K(:)) + ind2sub
    flat = int(np.argmax(grid.T.ravel()))
    col, row = divmod(flat, grid.shape[0])
    lev = float(levels[row])
    fc = fs * (col / (3 * 2 ** (nlevel + 1)) + 2.0 ** (-2 - lev))
    bw = fs * 2.0 ** (-(lev + 1))
    env, dec = (band_envelope(x, fs, lev, fc) if envelope else (None, 1))
    t0 = band_envelope_t0(fs, lev, fc) if envelope else 0.0
    return KurtogramResult(grid=grid, levels=levels, freq_hz=freq, kmax=float(grid[row, col]),
                           level=lev, row=row, col=col, fc_hz=float(fc), bandwidth_hz=float(bw),
                           band_hz=(float(fc - bw / 2), float(fc + bw / 2)), fs=fs, nlevel=nlevel,
                           envelope=env, decimation=dec, envelope_t0_s=t0)
