"""Experimental modal analysis of measured FRFs: poles, then modal constants.

Default (``method="plscf"``): our poly-reference LSCF (PolyMAX-type,
:func:`plscf_poles`; sdypy-EMA has only a common-denominator LSCF, which
merged modes closer than their bandwidth); the highest order's poles that
lower orders confirm; :func:`prune_poles` drops poles the FRFs do not need,
:func:`refine_poles` polishes them, :func:`complete_poles` adds modes the
estimator missed; constants are rank-one (shape x participation,
:func:`lsfd_rank_one`), started from the free real LSFD (:func:`lsfd_real`).
On the 4-cylinder synthetic block (94 responses x 4 references, 2 % noise,
damping 0.8-2 %) this identified 22 modes in 400-4000 Hz, all paired with
the true modes at MAC >= 0.90 and |df| <= 0.03 %; sdypy-EMA's LSCF path
(``method="lscf"``: stable poles clustered over orders, refined, free real
LSFD) gave 20 with MAC down to 0.79 on the same data.
"""
from __future__ import annotations

import contextlib
import io
import warnings
from dataclasses import dataclass

import numpy as np

from ..config import ConfigError, check_choice, check_positive, check_range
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
                   f_tol: float = 0.005, xi_tol: float | None = None, max_xi: float = 0.1,
                   min_fraction: float | None = None, min_residue: float = 0.02, refine: bool = True,
                   method: str = "plscf") -> ModalEstimate:
    """Modes between ``f_lo`` and ``f_hi`` (Hz) from the FRF matrix (all responses, all references).

    ``method``: ``"plscf"`` (default) poly-reference LSCF (:func:`plscf_poles`), a
    per-pole stability check over the orders, :func:`prune_poles`,
    :func:`complete_poles`, and rank-one modal constants (:func:`lsfd_rank_one`);
    ``"lscf"`` sdypy-EMA's LSCF, then :func:`refine_poles` (if ``refine``) and
    :func:`lsfd_real`. ``max_order``: the highest matrix order (plscf, default
    50) or sdypy-EMA's ``pol_order_high`` (default 60); poles use the lines up to
    ``1.15 * f_hi`` so modes near ``f_hi`` are not at the edge. Modes whose
    residue norm is below ``min_residue`` times the strongest one's are dropped
    (the wireframe does not see them well enough for a shape). ``refine``: polish
    each pole against all FRFs with :func:`refine_poles` before the final LSFD.
    """
    check_choice("method", method, ("plscf", "lscf"))
    # pLSCF: damping estimates of close modes wander between orders; a pole is kept on
    # fewer orders because prune_poles then tests it against the data
    xi_tol = (0.25 if method == "plscf" else 0.1) if xi_tol is None else xi_tol
    min_fraction = (0.15 if method == "plscf" else 0.3) if min_fraction is None else min_fraction
    check_positive("f_lo", f_lo)
    check_range("f_hi", f_hi, f_lo, frf.freq_hz[-1], lo_open=True)
    check_range("min_fraction", min_fraction, 0.0, 1.0, lo_open=True)
    upper = min(1.15 * f_hi, frf.freq_hz[-1])
    lower = max(0.75 * f_lo, frf.freq_hz[0])
    if method == "plscf":
        return _identify_plscf(frf, f_lo, f_hi, lower, upper, max_order or 50, f_tol, xi_tol, max_xi,
                               min_fraction, min_residue, refine=refine)
    from sdypy import EMA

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
    if refine:
        fit_band = (0.9 * f_lo, min(1.05 * f_hi, frf.freq_hz[-1]))
        fn, xi = refine_poles(frf, fn, xi, fit_band)
        n_lscf = len(fn)
        fn, xi = complete_poles(frf, fn, xi, (fit_band[0], min(1.15 * f_hi, frf.freq_hz[-1])))
        if len(fn) > n_lscf:  # the new poles shift their neighbours' best fit
            fn, xi = refine_poles(frf, fn, xi, fit_band, sweeps=1)
        o = np.argsort(fn)
        fn, xi = fn[o], xi[o]
        counts = np.concatenate([counts, np.zeros(len(fn) - len(counts), int)])[o]
    # the poles just above the band stay in the fit (their tails would bias the top modes)
    res = lsfd_real(frf, fn, xi, (0.9 * f_lo, min((1.15 if refine else 1.05) * f_hi, frf.freq_hz[-1])))
    # a mode the wireframe barely sees (residues at the noise level) has no usable shape
    strength = np.linalg.norm(res.reshape(-1, len(fn)), axis=0)
    in_band = (fn >= f_lo) & (fn <= f_hi)
    keep = in_band & (strength >= min_residue * (strength[in_band].max() if in_band.any() else 0.0))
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


def _design(freq_hz, fn, xi):
    """LSFD design matrix (2 n_f, m + 4) of :func:`lsfd_real` (real and imaginary rows stacked)."""
    w = 2 * np.pi * np.asarray(freq_hz, float)[:, None]
    wr = 2 * np.pi * np.asarray(fn, float)[None, :]
    B = -w ** 2 / (wr ** 2 - w ** 2 + 2j * np.asarray(xi, float)[None, :] * wr * w)
    one = np.ones_like(w)
    u = -w ** 2 / np.max(w ** 2)
    return np.vstack([np.hstack([B.real, one, 0 * one, u, 0 * one]),
                      np.hstack([B.imag, 0 * one, one, 0 * one, u])])


def refine_poles(frf: FRFSet, freq_hz, zeta, band_hz, *, sweeps: int = 3, half_widths: float = 4.0):
    """Polish poles (Hz, ratio) by least squares on all FRFs at once (variable projection).

    LSCF poles of close or weak modes are off by a fraction of the half-power
    bandwidth, and LSFD then mixes the neighbours' residues (MAC 0.75-0.85 on
    a synthetic block's close pairs). Here each pole in turn is moved to
    minimise the FRF misfit over a window of ``half_widths`` bandwidths
    around it, with every residue and the residual terms re-solved linearly
    (poles outside the window held), for ``sweeps`` passes. Returns
    ``(freq_hz, zeta)`` of the same modes.
    """
    from scipy.optimize import minimize

    from threadpoolctl import threadpool_limits

    with threadpool_limits(1):  # tiny dense problems: threads only thrash on a busy machine
        return _refine(frf, freq_hz, zeta, band_hz, sweeps, half_widths, minimize)


def _refine(frf, freq_hz, zeta, band_hz, sweeps, half_widths, minimize, only=None):
    fn = np.array(freq_hz, float)
    xi = np.array(zeta, float)
    f_all = frf.freq_hz
    sel_band = (f_all >= band_hz[0]) & (f_all <= band_hz[1])
    Yc = frf.H.reshape(len(f_all), -1)
    for _ in range(sweeps):
        for r in (np.argsort(fn) if only is None else only):
            hw = half_widths * max(2 * xi[r] * fn[r], 4 * np.median(np.diff(f_all)))
            sel = sel_band & (np.abs(f_all - fn[r]) <= hw)
            if sel.sum() < 6:
                continue
            f = f_all[sel]
            Y = np.vstack([Yc[sel].real, Yc[sel].imag])
            near = np.where(np.abs(fn - fn[r]) <= 2 * hw)[0]  # the poles that shape this window
            k = int(np.where(near == r)[0][0])
            # the window's FRFs span few directions (its modes + residual terms): keep the
            # dominant ones so each trial solves a few right-hand sides, not one per FRF
            # (the dropped part changes the misfit by its projection only, i.e. noise)
            U, sv, _ = np.linalg.svd(Y, full_matrices=False)
            n_keep = min(len(sv), 2 * (len(near) + 4) + 4)
            Y = U[:, :n_keep] * sv[:n_keep]
            f0, x0 = fn[r], xi[r]

            y2 = float(np.sum(Y ** 2))

            def cost(v):
                fr, xr = f0 * (1 + 1e-3 * v[0]), x0 * np.exp(v[1])
                ff, xx = fn[near].copy(), xi[near].copy()
                ff[k], xx[k] = fr, xr
                Q, _ = np.linalg.qr(_design(f, ff, xx))  # misfit = |Y|^2 - |Q^T Y|^2
                return y2 - float(np.sum((Q.T @ Y) ** 2))

            c0 = cost(np.zeros(2))
            opt = minimize(cost, np.zeros(2), method="Nelder-Mead",
                           options=dict(xatol=1e-3, fatol=1e-7 * c0, maxiter=60))
            f_new, x_new = f0 * (1 + 1e-3 * opt.x[0]), x0 * np.exp(opt.x[1])
            others = np.delete(fn, r)
            # stay within a bandwidth of the start and apart from the other poles (two
            # poles on one resonance make the residues blow up in opposite signs)
            apart = not len(others) or np.min(np.abs(others - f_new)) > 0.5 * x_new * f_new
            if opt.fun < c0 and abs(f_new - f0) <= 2 * x0 * f0 and abs(opt.x[1]) < 1.5 and apart:
                fn[r], xi[r] = f_new, x_new
    return fn, xi


def complete_poles(frf: FRFSet, freq_hz, zeta, band_hz, *, max_add: int = 12, max_tries: int = 30,
                   min_drop: float = 0.5):
    """Add the poles LSCF's stabilisation missed (weak modes, modes near strong ones).

    With a mode left out, LSFD pushes its response into the neighbours'
    residues (on a synthetic block: MAC 0.81-0.86 instead of >= 0.98 with all
    poles). Here the line with the largest misfit of the modal model (summed
    over all FRFs) gets a trial pole, polished by :func:`refine_poles`; it is
    kept if it removes at least ``min_drop`` of the misfit in its window, else
    that line is not tried again. Returns the enlarged ``(freq_hz, zeta)``.
    """
    from scipy.optimize import minimize
    from threadpoolctl import threadpool_limits

    fn = list(np.asarray(freq_hz, float))
    xi = list(np.asarray(zeta, float))
    f_all = frf.freq_hz
    sel = (f_all >= band_hz[0]) & (f_all <= band_hz[1])
    f = f_all[sel]
    Y = frf.H[sel].reshape(sel.sum(), -1)
    Y = np.vstack([Y.real, Y.imag])
    n = len(f)
    tried = np.zeros(n, bool)
    xi0 = float(np.median(xi)) if xi else 0.01

    def line_misfit(ff, xx):
        A = _design(f, ff, xx)
        X, *_ = np.linalg.lstsq(A, Y, rcond=None)
        e = (Y - A @ X) ** 2
        return np.sum(e[:n] + e[n:], axis=1)

    with threadpool_limits(1):
        e = line_misfit(fn, xi)
        added = 0
        for _ in range(max_tries):
            if added >= max_add:
                break
            cand = np.where(~tried)[0]
            if not len(cand):
                break
            i = cand[np.argmax(e[cand])]
            fc = float(f[i])
            bw = 2 * xi0 * fc
            win = np.abs(f - fc) <= 2 * bw
            tried |= np.abs(f - fc) <= 0.5 * bw
            if fn and np.min(np.abs(np.array(fn) - fc)) <= 0.5 * xi0 * fc:
                continue  # misfit at an existing pole: a shape error, not a missing mode
            ff, xx = _refine(frf, fn + [fc], xi + [xi0], band_hz, 1, 4.0, minimize, only=[len(fn)])
            e_new = line_misfit(ff, xx)
            far = np.min(np.abs(ff[:-1] - ff[-1])) > 0.5 * xx[-1] * ff[-1] if fn else True
            if far and np.sum(e_new[win]) <= (1 - min_drop) * np.sum(e[win]) and band_hz[0] < ff[-1] < band_hz[1]:
                fn, xi, e = list(ff), list(xx), e_new
                added += 1
    return np.array(fn), np.array(xi)


# ----------------------------------------------------------------------------- poly-reference LSCF

def plscf_poles(frf: FRFSet, f_lo: float, f_hi: float, orders) -> list:
    """Poly-reference least-squares complex-frequency poles (the PolyMAX estimator).

    Right matrix-fraction model of every response row ``H_o(w)`` (1 x n_in):
    ``B_o(z) A(z)^-1`` with ``z = exp(i w dt)``, ``dt = 1 / (2 f_hi')`` and
    real n_in x n_in denominator coefficients; the numerators are eliminated
    in the reduced normal equations, the highest denominator coefficient is
    the identity. Each pole comes with a participation vector over the
    references, so modes closer than their bandwidth (which a common-
    denominator LSCF merges) separate when the references drive them
    differently. sdypy-EMA has no poly-reference estimator, hence this one.

    Returns, per matrix order p in ``orders``, ``(freq_hz (k,), zeta (k,), L (n_in, k))``
    of the poles with positive frequency, inside ``(f_lo, f_hi)``, and stable (Re < 0).
    """
    sel = (frf.freq_hz >= f_lo) & (frf.freq_hz <= f_hi)
    f = frf.freq_hz[sel]
    H = frf.H[sel]  # (n_f, n_out, n_in)
    n_f, n_out, n_in = H.shape
    p_max = int(max(orders))
    dt = 1.0 / (2.0 * f[-1] * 1.02)  # the band's top just below Nyquist of the z-basis
    Om = np.exp(1j * 2 * np.pi * f[:, None] * dt * np.arange(p_max + 1)[None, :])  # (n_f, p+1)
    R = np.real(Om.conj().T @ Om)
    # per response: S_o = Re(X^H Y_o), T_o = Re(Y_o^H Y_o); Y_o = -(Om kron H_o), columns (order, input)
    S = np.zeros((n_out, p_max + 1, (p_max + 1) * n_in))
    T = np.zeros(((p_max + 1) * n_in,) * 2)
    for o in range(n_out):
        Y = -(Om[:, :, None] * H[:, o, None, :]).reshape(n_f, -1)
        S[o] = np.real(Om.conj().T @ Y)
        T += np.real(Y.conj().T @ Y)
    out = []
    for p in orders:
        p = int(p)
        cols = (p + 1) * n_in
        Rp = R[:p + 1, :p + 1]
        Sp = S[:, :p + 1, :cols]
        Rinv_S = np.linalg.solve(Rp, Sp.transpose(1, 0, 2).reshape(p + 1, -1)).reshape(p + 1, n_out, cols)
        M = T[:cols, :cols] - np.einsum("kor,koc->rc", Sp.transpose(1, 0, 2), Rinv_S)
        a = -np.linalg.solve(M[:p * n_in, :p * n_in], M[:p * n_in, p * n_in:])  # (p n_in, n_in): alpha_0..p-1
        C = np.zeros((p * n_in, p * n_in))
        C[:-n_in, n_in:] = np.eye((p - 1) * n_in)
        C[-n_in:, :] = -a.T  # last block row [-alpha_0^T ... -alpha_{p-1}^T]
        z, V = np.linalg.eig(C)
        lam = np.log(z) / dt
        fr = np.abs(lam) / (2 * np.pi)
        xi = -np.real(lam) / np.abs(lam)
        ok = (np.imag(lam) > 0) & (xi > 0) & (fr > f_lo) & (fr < f_hi)
        L = V[:n_in, ok]
        out.append((fr[ok], xi[ok], L / np.linalg.norm(L, axis=0)))
    return out


def lsfd_rank_one(frf: FRFSet, freq_hz, zeta, L, band_hz, iters: int = 6) -> np.ndarray:
    """Rank-one modal constants by alternating least squares, from participation ``L``.

    Each mode's constants are ``psi_r L_r^T`` (responses x references), the
    structure of a normal mode. Alternates: shapes ``psi`` given ``L``
    (:func:`lsfd_polyref`'s solve) and ``L`` given ``psi`` (normal equations
    summed over the responses, each FRF's residual terms projected out), so
    the participation vectors pLSCF gives (noisy) are re-estimated from all
    FRFs. Returns real ``(n_out, n_in, m)`` as :func:`lsfd_real`.
    """
    sel = (frf.freq_hz >= band_hz[0]) & (frf.freq_hz <= band_hz[1])
    w = 2 * np.pi * frf.freq_hz[sel]
    fn, xi = np.asarray(freq_hz, float), np.asarray(zeta, float)
    wn = 2 * np.pi * fn
    lam = -xi * wn + 1j * wn * np.sqrt(1 - xi ** 2)
    n_f, n_in, m, n_out = len(w), frf.n_in, len(fn), frf.n_out
    acc = -(w ** 2)[:, None]
    P1 = acc / (1j * w[:, None] - lam[None, :])
    P2 = acc / (1j * w[:, None] - lam.conj()[None, :])
    u = -(w ** 2) / np.max(w ** 2)
    G = np.stack([np.ones(n_f), 1j * np.ones(n_f), u, 1j * u], axis=1)  # residual terms of one FRF
    Gr = np.vstack([G.real, G.imag])
    Qg, _ = np.linalg.qr(Gr)

    def proj(X):  # remove the residual-term directions (real-stacked rows)
        return X - Qg @ (Qg.T @ X)

    Hs = frf.H[sel]  # (n_f, n_out, n_in)
    L = np.asarray(L, complex).reshape(n_in, m).copy()
    psi = None
    for _ in range(iters):
        # shapes given L: per reference i, rows (line) for all responses at once
        A = np.zeros((2 * m, 2 * m))
        b = np.zeros((2 * m, n_out))
        for i in range(n_in):
            c_re = P1 * L[i][None, :] + P2 * L[i].conj()[None, :]
            c_im = 1j * (P1 * L[i][None, :] - P2 * L[i].conj()[None, :])
            D = proj(np.vstack([np.hstack([c_re, c_im]).real, np.hstack([c_re, c_im]).imag]))
            Y = proj(np.vstack([Hs[:, :, i].real, Hs[:, :, i].imag]))
            A += D.T @ D
            b += D.T @ Y
        x = np.linalg.solve(A + 1e-12 * np.trace(A) / (2 * m) * np.eye(2 * m), b)
        psi = (x[:m] + 1j * x[m:]).T  # (n_out, m)
        # L given shapes: per reference, normal equations over the responses
        for i in range(n_in):
            A = np.zeros((2 * m, 2 * m))
            b = np.zeros(2 * m)
            for o in range(n_out):
                c_re = P1 * psi[o][None, :] + P2 * psi[o].conj()[None, :]
                c_im = 1j * (P1 * psi[o][None, :] - P2 * psi[o].conj()[None, :])
                D = proj(np.vstack([np.hstack([c_re, c_im]).real, np.hstack([c_re, c_im]).imag]))
                y = proj(np.concatenate([Hs[:, o, i].real, Hs[:, o, i].imag])[:, None])[:, 0]
                A += D.T @ D
                b += D.T @ y
            x = np.linalg.solve(A + 1e-12 * np.trace(A) / (2 * m) * np.eye(2 * m), b)
            L[i] = x[:m] + 1j * x[m:]
    res = 2j * np.imag(lam)[None, None, :] * psi[:, None, :] * L[None, :, :]
    return np.real(res)


def _identify_plscf(frf, f_lo, f_hi, lower, upper, max_order, f_tol, xi_tol, max_xi, min_fraction,
                    min_residue, constants="rank1", refine=True) -> ModalEstimate:
    orders = list(range(max(2, max_order // 5), max_order + 1))
    poles = plscf_poles(frf, lower, upper, orders)
    # the highest order's poles, kept where the lower orders found them too (a
    # stabilisation check per pole: clustering across orders chains close modes)
    fr, zr, L = poles[-1]
    counts = np.zeros(len(fr), int)
    for f_k, z_k, _ in poles[:-1]:
        if len(f_k):
            d = np.abs(f_k[None, :] - fr[:, None]) / fr[:, None]
            dz = np.abs(z_k[None, :] - zr[:, None]) / zr[:, None]
            counts += np.any((d < f_tol) & (dz < xi_tol), axis=1)
    ok = (counts >= min_fraction * (len(poles) - 1)) & (zr < max_xi) & (fr >= 0.9 * f_lo)
    if not ok.any():
        raise ConfigError("FRF", f"{frf.n_out}x{frf.n_in} FRFs", f"stable poles in {f_lo}-{f_hi} Hz "
                          "(none found: too noisy, too few lines, or no resonances there)")
    o = np.argsort(fr[ok])
    fn, xi, counts, L = fr[ok][o], zr[ok][o], counts[ok][o], L[:, ok][:, o]
    fn, xi, kept = prune_poles(frf, fn, xi, (lower, upper))
    counts = counts[kept]
    if refine:
        fn, xi = refine_poles(frf, fn, xi, (lower, upper))
    # poles the estimator missed (a mode beside a stronger one), then prune what they made redundant
    n0 = len(fn)
    fn, xi = complete_poles(frf, fn, xi, (lower, upper))
    if len(fn) > n0:
        counts = np.concatenate([counts, np.zeros(len(fn) - n0, int)])
        fn, xi, kept = prune_poles(frf, fn, xi, (lower, upper))
        counts = counts[kept]
        if refine:
            fn, xi = refine_poles(frf, fn, xi, (lower, upper), sweeps=1)
    o = np.argsort(fn)
    fn, xi, counts = fn[o], xi[o], counts[o]
    # rank-one constants, started from the leading reference pattern of the free ones
    free = lsfd_real(frf, fn, xi, (lower, upper))
    L = np.stack([np.linalg.svd(free[:, :, k])[2][0] for k in range(len(fn))], axis=1)
    res = lsfd_rank_one(frf, fn, xi, L, (lower, upper)) if (constants == "rank1" and frf.n_in > 1) else free
    strength = np.linalg.norm(res.reshape(-1, len(fn)), axis=0)
    in_band = (fn >= f_lo) & (fn <= f_hi)
    keep = in_band & (strength >= min_residue * (strength[in_band].max() if in_band.any() else 0.0))
    fn, xi, counts, res = fn[keep], xi[keep], counts[keep], res[:, :, keep]
    best_ref = np.argmax(np.sum(np.abs(res) ** 2, axis=0), axis=0)
    shapes = np.stack([res[:, best_ref[j], j] for j in range(len(fn))], axis=1) \
        if len(fn) else np.zeros((frf.n_out, 0))
    shapes = shapes / np.maximum(np.linalg.norm(shapes, axis=0), 1e-300)
    return ModalEstimate(fn, xi, res, shapes, counts)


def prune_poles(frf: FRFSet, freq_hz, zeta, band_hz, *, min_gain: float = 0.3, half_widths: float = 3.0):
    """Drop poles the FRFs do not need: spurious (noise) or duplicated ones.

    For each pole, the misfit of the modal model (all FRFs, a window of
    ``half_widths`` bandwidths around it, residues re-solved) is computed with
    and without it; the pole with the smallest relative gain is dropped while
    that gain is below ``min_gain``. A noise pole gains about its share of the
    unknowns (~1 %), a mode's pole many times its window's noise. Returns the
    kept ``(freq_hz, zeta, index)``.
    """
    from threadpoolctl import threadpool_limits

    fn = np.asarray(freq_hz, float)
    xi = np.asarray(zeta, float)
    idx = np.arange(len(fn))
    f_all = frf.freq_hz
    band = (f_all >= band_hz[0]) & (f_all <= band_hz[1])
    Yc = frf.H.reshape(len(f_all), -1)
    df = np.median(np.diff(f_all))

    windows = {}  # per pole: its window's lines and dominant FRF directions (poles do not move here)

    def window(r):
        if r not in windows:
            hw = half_widths * max(2 * xi[r] * fn[r], 4 * df)
            sel = band & (np.abs(f_all - fn[r]) <= hw)
            if sel.sum() < 6:
                windows[r] = None
            else:
                Y = np.vstack([Yc[sel].real, Yc[sel].imag])
                U, sv, _ = np.linalg.svd(Y, full_matrices=False)
                n_keep = min(len(sv), 60)
                windows[r] = (hw, f_all[sel], U[:, :n_keep] * sv[:n_keep], float(np.sum(Y ** 2)))
        return windows[r]

    def gain(r, keep):
        w = window(r)
        if w is None:
            return np.inf
        hw, f, Yr, y2 = w  # misfit = |Y|^2 - |Q^T Y|^2 (dropped directions: noise)
        near = [k for k in keep if abs(fn[k] - fn[r]) <= 2 * hw]

        def misfit(ks):
            Q, _ = np.linalg.qr(_design(f, fn[ks], xi[ks]))
            return y2 - float(np.sum((Q.T @ Yr) ** 2))

        with_r = misfit(near)
        without = misfit([k for k in near if k != r])
        return without / max(with_r, 1e-300) - 1.0

    keep = list(idx)
    with threadpool_limits(1):
        while len(keep) > 1:
            g = np.array([gain(r, keep) for r in keep])
            j = int(np.argmin(g))
            if g[j] >= min_gain:
                break
            keep.pop(j)
    keep = np.array(keep, int)
    return fn[keep], xi[keep], keep
