"""Experimental modal analysis of measured FRFs (poles by LSCF, constants by LSFD).

Uses sdypy-EMA for the LSCF pole estimates over increasing model order and
for the final pole choice near given frequencies. Which poles are physical
(sdypy-EMA leaves that to a GUI) is decided automatically: poles that stay
put from one model order to the next (frequency within ``f_tol``, damping
within ``xi_tol``) are "stable"; stable poles are clustered in frequency and
a cluster seen at ``min_fraction`` of the orders is a mode. Modal constants
come from our own real-valued LSFD (:func:`lsfd_real`): sdypy-EMA's LSFD,
with no poles outside the band, gave residue patterns with MAC 0.4-0.85
against the known modes of a synthetic block where this gives >= 0.93.
"""
from __future__ import annotations

import contextlib
import io
import warnings
from dataclasses import dataclass

import numpy as np

from ..config import ConfigError, check_positive, check_range
from .frf_set import FRFSet


@dataclass
class ModalEstimate:
    """Identified modes.

    freq_hz, damping : (m,) natural frequency (Hz) and viscous damping ratio
    residues : (n_out, n_in, m) real modal constants ``phi_o * phi_i`` of
        mass-normalised modes, 1/kg (from :func:`lsfd_real`)
    shapes : (n_out, m) mode shapes (the residue column of the reference that
        excites each mode most), unit norm
    stable_count : (m,) how many model orders found the pole
    """
    freq_hz: np.ndarray
    damping: np.ndarray
    residues: np.ndarray
    shapes: np.ndarray
    stable_count: np.ndarray

    @property
    def residue_vectors(self) -> np.ndarray:
        """Real residue patterns (n_out * n_in, m) for MAC against FE residues."""
        return self.residues.reshape(-1, self.residues.shape[-1])

    def __len__(self):
        return len(self.freq_hz)


def _stable_poles(pole_freq, pole_xi, f_lo, f_hi, f_tol, xi_tol, max_xi):
    """(freq, xi, order) of poles matched at the previous order."""
    out = []
    prev_f, prev_x = None, None
    for k, (fr, xi) in enumerate(zip(pole_freq, pole_xi)):
        fr, xi = np.asarray(fr, float), np.asarray(xi, float)
        ok = (fr > f_lo) & (fr < f_hi) & (xi > 0) & (xi < max_xi) & np.isfinite(fr)
        fr, xi = fr[ok], xi[ok]
        if prev_f is not None and len(prev_f) and len(fr):
            j = np.argmin(np.abs(prev_f[None, :] - fr[:, None]), axis=1)
            df = np.abs(prev_f[j] - fr) / fr
            dx = np.abs(prev_x[j] - xi) / xi
            for f_, x_, s in zip(fr, xi, (df < f_tol) & (dx < xi_tol)):
                if s:
                    out.append((f_, x_, k))
        prev_f, prev_x = fr, xi
    return np.array(out).reshape(-1, 3)


def _cluster(stable, f_tol):
    if not len(stable):
        return []
    o = np.argsort(stable[:, 0])
    s = stable[o]
    groups, cur = [], [0]
    for i in range(1, len(s)):
        if (s[i, 0] - s[cur[-1], 0]) / s[i, 0] < f_tol:
            cur.append(i)
        else:
            groups.append(s[cur])
            cur = [i]
    groups.append(s[cur])
    return groups


def identify_modes(frf: FRFSet, f_lo: float, f_hi: float, *, max_order: int | None = None,
                   f_tol: float = 0.005, xi_tol: float = 0.1, max_xi: float = 0.1,
                   min_fraction: float = 0.3, min_residue: float = 0.02) -> ModalEstimate:
    """Modes between ``f_lo`` and ``f_hi`` (Hz) from the FRF matrix (all responses, all references).

    ``max_order`` is sdypy-EMA's ``pol_order_high`` (default 60); poles use the lines up to
    ``1.15 * f_hi`` so modes near ``f_hi`` are not at the edge. Modes whose
    residue norm is below ``min_residue`` times the strongest one's are dropped
    (the wireframe does not see them well enough for a shape).
    """
    from sdypy import EMA

    check_positive("f_lo", f_lo)
    check_range("f_hi", f_hi, f_lo, frf.freq_hz[-1], lo_open=True)
    check_range("min_fraction", min_fraction, 0.0, 1.0, lo_open=True)
    upper = min(1.15 * f_hi, frf.freq_hz[-1])
    lower = max(0.75 * f_lo, frf.freq_hz[0])
    sel = frf.freq_hz <= upper
    n_out, n_in = frf.n_out, frf.n_in
    H = frf.H[sel].reshape(sel.sum(), n_out * n_in).T  # (n_loc, n_f), loc = o * n_in + i
    f = frf.freq_hz[sel]
    if max_order is None:
        max_order = 60
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = EMA.Model(frf=H, freq=f, lower=lower, upper=upper, pol_order_high=int(max_order),
                          frf_form="accelerance")
        model.get_poles(method="lscf", show_progress=False)
    stable = _stable_poles(model.pole_freq, model.pole_xi, f_lo * 0.9, f_hi * 1.1, f_tol, xi_tol, max_xi)
    n_orders = len(model.pole_freq)
    groups = [g for g in _cluster(stable, f_tol) if len(np.unique(g[:, 2])) >= min_fraction * n_orders]
    if not groups:
        raise ConfigError("FRF", f"{frf.n_out}x{frf.n_in} FRFs", f"stable poles in {f_lo}-{f_hi} Hz "
                          "(none found: too noisy, too few lines, or no resonances there)")
    approx = [float(np.median(g[:, 0])) for g in groups]
    counts = np.array([len(np.unique(g[:, 2])) for g in groups])
    with warnings.catch_warnings(), contextlib.redirect_stderr(io.StringIO()):  # its progress bar
        warnings.simplefilter("ignore")
        model.select_closest_poles(approx, f_window=max(4.0, 0.004 * f_hi))
    fn = np.asarray(model.nat_freq, float)
    xi = np.asarray(model.nat_xi, float)
    # select_closest_poles can land two approximations on one pole: keep one
    keep, seen = [], []
    for k in np.argsort(fn):
        if all(abs(fn[k] - s) / fn[k] > 1e-6 for s in seen):
            keep.append(k)
            seen.append(fn[k])
    keep = np.array(keep, int)
    fn, xi, counts = fn[keep], xi[keep], counts[keep]
    res = lsfd_real(frf, fn, xi, (0.9 * f_lo, min(1.05 * f_hi, frf.freq_hz[-1])))
    # a mode the wireframe barely sees (residues at the noise level) has no usable shape
    strength = np.linalg.norm(res.reshape(-1, len(fn)), axis=0)
    keep = (fn >= f_lo) & (fn <= f_hi) & (strength >= min_residue * strength.max())
    fn, xi, counts, res = fn[keep], xi[keep], counts[keep], res[:, :, keep]
    best_ref = np.argmax(np.sum(np.abs(res) ** 2, axis=0), axis=0)  # (m,)
    shapes = np.stack([res[:, best_ref[j], j] for j in range(len(fn))], axis=1) \
        if len(fn) else np.zeros((n_out, 0))
    shapes = shapes / np.maximum(np.linalg.norm(shapes, axis=0), 1e-300)
    return ModalEstimate(fn, xi, res, shapes, counts)


def lsfd_real(frf: FRFSet, freq_hz, zeta, band_hz) -> np.ndarray:
    """Real modal constants (n_out, n_in, m) for given poles: linear least squares of
    ``H = sum_r -w^2 R_r / (w_r^2 - w^2 + 2 i zeta_r w_r w) + L + U (-w^2)``
    over ``band_hz`` (normal modes; ``L``, ``U`` complex residual terms for the
    modes below and above the band). ``R_r = phi_o phi_i`` for mass-normalised modes.
    """
    sel = (frf.freq_hz >= band_hz[0]) & (frf.freq_hz <= band_hz[1])
    w = 2 * np.pi * frf.freq_hz[sel][:, None]
    wr = 2 * np.pi * np.asarray(freq_hz, float)[None, :]
    B = -w ** 2 / (wr ** 2 - w ** 2 + 2j * np.asarray(zeta, float)[None, :] * wr * w)  # (n_f, m)
    m = B.shape[1]
    scale_u = 1.0 / np.max(w ** 2)
    # unknowns: R (m, real), L (re, im), U (re, im)
    one = np.ones_like(w)
    Ar = np.hstack([B.real, one, 0 * one, -w ** 2 * scale_u, 0 * one])
    Ai = np.hstack([B.imag, 0 * one, one, 0 * one, -w ** 2 * scale_u])
    A = np.vstack([Ar, Ai])
    Y = frf.H[sel].reshape(sel.sum(), -1)
    Y = np.vstack([Y.real, Y.imag])
    x, *_ = np.linalg.lstsq(A, Y, rcond=None)
    return x[:m].T.reshape(frf.n_out, frf.n_in, m)
