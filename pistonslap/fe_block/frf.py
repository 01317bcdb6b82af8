"""Frequency response functions of the full and reduced block, and MAC tools.

Receptance H(w) = (K + i w D - w^2 M)^-1; accelerance A(w) = -w^2 H(w).
Input forces are given as vectors over the model's DOFs, outputs as rows.
"""
from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .fe import FullModel
from .reduction import ReducedModel, rayleigh_coefficients


def patch_force_vector(model, cyl: int, point: str, direction=(1.0, 0.0, 0.0)) -> np.ndarray:
    """Unit force (N) on patch ``(cyl, point)`` along ``direction`` as a DOF vector.

    Works for :class:`FullModel` (sparse DOFs, patches last) and
    :class:`ReducedModel` (patches first).
    """
    k = list(map(tuple, model.patch_keys)).index((cyl, point))
    d = np.asarray(direction, float)
    d = d / np.linalg.norm(d)
    if isinstance(model, ReducedModel):
        f = np.zeros(model.M.shape[0])
        f[3 * k:3 * k + 3] = d
    else:
        N = model.K.shape[0]
        f = np.zeros(N)
        start = N - model.n_boundary + 3 * k
        f[start:start + 3] = d
    return f


def accelerance(M, K, D, f_in: np.ndarray, rows_out: np.ndarray, freqs_hz) -> np.ndarray:
    """Acceleration/force FRFs (m/s^2/N), shape (n_freq, n_out, n_in).

    ``M, K, D`` dense or sparse (N, N); ``f_in`` (N, n_in) input force
    vectors; ``rows_out`` (n_out, N) output rows.
    """
    f_in = np.atleast_2d(np.asarray(f_in, float).T).T if np.ndim(f_in) == 1 else np.asarray(f_in)
    rows_out = np.atleast_2d(rows_out.toarray() if sp.issparse(rows_out) else rows_out)
    out = np.empty((len(freqs_hz), rows_out.shape[0], f_in.shape[1]), complex)
    dense = not sp.issparse(K)
    for i, fr in enumerate(np.asarray(freqs_hz, float)):
        w = 2 * np.pi * fr
        Z = K + 1j * w * D - w * w * M
        if dense:
            x = sla.solve(Z, f_in.astype(complex), assume_a="sym")
        else:
            x = spla.splu(sp.csc_matrix(Z), permc_spec="MMD_AT_PLUS_A").solve(f_in.astype(complex))
        out[i] = -w * w * (rows_out @ x)
    return out


def full_accelerance(full: FullModel, zeta: float, band_hz, f_in, rows_out, freqs_hz):
    """Full-model accelerance with Rayleigh damping (ratio ``zeta`` at both ends of ``band_hz``)."""
    a, b = rayleigh_coefficients(zeta, band_hz)
    return accelerance(full.M, full.K, a * full.M + b * full.K, f_in, rows_out, freqs_hz)


def mac(phi_a: np.ndarray, phi_b: np.ndarray) -> np.ndarray:
    """Modal assurance criterion matrix (n_a, n_b) between columns of phi_a and phi_b."""
    a = np.asarray(phi_a)
    b = np.asarray(phi_b)
    num = np.abs(a.conj().T @ b) ** 2
    den = np.outer(np.sum(np.abs(a) ** 2, axis=0), np.sum(np.abs(b) ** 2, axis=0))
    return num / np.where(den > 0, den, 1.0)


def pair_modes(f_a, phi_a, f_b, phi_b, min_mac: float = 0.0):
    """Pair modes a -> b by maximum MAC (each b used once, strongest pairs first).

    Returns a list of ``(i_a, i_b, mac)`` sorted by ``i_a``; modes whose best
    MAC is below ``min_mac`` stay unpaired.
    """
    m = mac(phi_a, phi_b)
    return sorted((i, j, float(m[i, j])) for i, j in greedy_pairs(m, min_mac))


def greedy_pairs(score: np.ndarray, min_score: float) -> list[tuple[int, int]]:
    """One-to-one pairs (i, j) of ``score`` (n_a, n_b), best score first, each row and
    column used once; stops at the first score below ``min_score``."""
    pairs, used_a, used_b = [], set(), set()
    for flat in np.argsort(-score, axis=None):
        i, j = (int(k) for k in np.unravel_index(flat, score.shape))
        if score[i, j] < min_score:
            break
        if i in used_a or j in used_b:
            continue
        pairs.append((i, j))
        used_a.add(i)
        used_b.add(j)
    return pairs


def full_modes(full: FullModel, n_modes: int):
    """Lowest ``n_modes`` eigenpairs of the full (patched, clamped) model: (Hz (n,), shapes (N, n))."""
    from threadpoolctl import threadpool_limits

    from .reduction import _Factor

    fac = _Factor(full.K)
    op = spla.LinearOperator(full.K.shape, matvec=fac.solve, dtype=float)
    with threadpool_limits(1):
        w2, phi = spla.eigsh(full.K, k=n_modes, M=full.M, sigma=0.0, OPinv=op, which="LM", tol=1e-10)
    o = np.argsort(w2)
    return np.sqrt(np.clip(w2[o], 0, None)) / (2 * np.pi), phi[:, o]


def expand_reduced(full: FullModel, rm_basis: dict, q: np.ndarray) -> np.ndarray:
    """Full patched-DOF displacements for reduced coordinates ``q`` (r, k)."""
    psi, phi = rm_basis["psi"], rm_basis["phi"]
    nb = full.n_boundary
    ub, eta = q[:nb], q[nb:]
    return np.vstack([psi @ ub + phi @ eta, ub])
