"""Craig-Bampton (Hurty) reduction of the clamped, patched FE model.

Reduced coordinates ``q = [u_b (3 * n_patches); eta (n_modes)]``: the patch
translations (physical, so contact forces and gaps act on them directly) and
fixed-interface modal amplitudes. The constraint modes are the exact static
response to patch displacements, so the static compliance at the patches is
that of the full model (nothing is lost to modal truncation there).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from threadpoolctl import threadpool_limits

from .fe import FullModel


@dataclass
class ReducedModel:
    """Constant reduced matrices of the clamped block.

    M, K : (r, r) with r = 3 * n_patches + n_modes; K block-diagonal
        (condensed patch stiffness, diag(omega_i^2)).
    mode_hz : (n_modes,) fixed-interface frequencies.
    sensor_rows : (n_sensors, r) acceleration along each sensor axis = rows @ q_tt.
    """
    M: np.ndarray
    K: np.ndarray
    mode_hz: np.ndarray
    patch_keys: list
    patch_positions: np.ndarray
    sensor_names: list
    sensor_rows: np.ndarray
    sensor_positions: np.ndarray
    info: dict = field(default_factory=dict)
    #: {'psi': (ni, nb), 'phi': (ni, m)} when built with ``keep_basis=True`` (never cached)
    basis: dict | None = None

    @property
    def n_boundary(self) -> int:
        return 3 * len(self.patch_keys)

    def eigen(self) -> tuple[np.ndarray, np.ndarray]:
        """Eigenfrequencies (Hz) and mass-normalised mode shapes (r, r) of the reduced block."""
        w2, phi = sla.eigh(self.K, self.M)
        return np.sqrt(np.clip(w2, 0, None)) / (2 * np.pi), phi

    def damping_matrix(self, model: str, zeta: float, band_hz=(400.0, 6400.0)) -> np.ndarray:
        """Damping matrix: ``'modal'`` gives ratio ``zeta`` on every reduced mode;
        ``'rayleigh'`` alpha*M + beta*K with ratio ``zeta`` at both ends of ``band_hz``."""
        if model == "rayleigh":
            a, b = rayleigh_coefficients(zeta, band_hz)
            return a * self.M + b * self.K
        f, phi = self.eigen()
        w = 2 * np.pi * f
        Mphi = self.M @ phi
        return (Mphi * (2 * zeta * w)) @ Mphi.T


def rayleigh_coefficients(zeta: float, band_hz) -> tuple[float, float]:
    """(alpha, beta) with damping ratio ``zeta`` at both frequencies of ``band_hz``."""
    w1, w2 = 2 * np.pi * np.asarray(band_hz, float)
    beta = 2 * zeta / (w1 + w2)
    return beta * w1 * w2, beta


class _Factor:
    """Sparse Cholesky of a symmetric positive definite matrix (NGsolve's, threaded).

    SuperLU (scipy) took 47 s to factor a 99k-DOF block that this does in 1.5 s.
    """

    def __init__(self, A):
        import ngsolve as ngs

        A = sp.coo_matrix(A)
        self.n = A.shape[0]
        self._A = ngs.la.SparseMatrixd.CreateFromCOO(A.row, A.col, A.data, self.n, self.n)
        # Not bit-reproducible: two factors of one matrix solve to ~1e-13 apart, threaded or
        # not (measured on the 3sfe_sweep block). UMFPACK repeats exactly but made that
        # block's build 51 s instead of 24 s, so a build differs from the last in the last
        # digits, which the chaotic slap model can amplify (README).
        with ngs.TaskManager():
            self._inv = self._A.Inverse(inverse="sparsecholesky")
        self._x = self._A.CreateVector()
        self._b = self._A.CreateVector()
        self._ngs = ngs

    def solve(self, b):
        b = np.asarray(b, float)
        if b.ndim == 2:
            return np.column_stack([self.solve(c) for c in b.T]) if b.shape[1] else b.copy()
        self._b.FV().NumPy()[:] = b
        # no TaskManager here: entering it costs ~70 ms per call, far more than a solve
        self._x.data = self._inv * self._b
        return self._x.FV().NumPy().copy()


def craig_bampton(full: FullModel, cutoff_hz: float, max_modes: int = 400, *,
                  correction: bool = True, keep_basis: bool = False) -> ReducedModel:
    """Reduce ``full`` keeping every fixed-interface mode below ``cutoff_hz``.

    ``correction`` appends one correction (residual) vector per interface
    DOF (see :func:`_add_correction_modes`). ``keep_basis`` keeps the constraint and fixed-interface modes (for
    expanding reduced results to the full mesh in checks).
    """
    t0 = time.perf_counter()
    nb = full.n_boundary
    N = full.K.shape[0]
    ni = N - nb
    K, M = full.K.tocsc(), full.M.tocsc()
    Kii, Kib = K[:ni, :ni], K[:ni, ni:]
    Mii, Mib = M[:ni, :ni], M[:ni, ni:]
    fac = _Factor(Kii)
    t1 = time.perf_counter()
    with threadpool_limits(1):  # ARPACK's small BLAS calls thrash with >1 thread on a busy machine
        psi, phi, f = _cb_modes(fac, Kii, Kib, Mii, Mib, nb, ni, cutoff_hz, max_modes, correction)
    t2 = time.perf_counter()
    rm = _assemble_reduced(full, K, M, Kib, Mib, Mii, psi, phi, f, nb, ni,
                           dict(factor_s=t1 - t0, modes_s=t2 - t1, n_dof_full=N))
    if keep_basis:
        mm = np.einsum("ij,ij->j", phi, Mii @ phi)
        rm.basis = dict(psi=psi, phi=phi / np.sqrt(mm))
    return rm


def _cb_modes(fac, Kii, Kib, Mii, Mib, nb, ni, cutoff_hz, max_modes, correction):
    psi = -fac.solve(Kib.toarray()) if nb else np.zeros((ni, 0))  # constraint modes (ni, nb)
    # fixed-interface modes by shift-invert Lanczos on the same factor
    op = spla.LinearOperator((ni, ni), matvec=fac.solve, dtype=float)
    k = 40
    while True:
        k = min(k, max_modes, ni - 2)
        # a seeded start vector: ARPACK's default is an unseeded random one, which flipped
        # mode signs from one build of a block to the next
        v0 = np.random.default_rng(0).standard_normal(ni)
        w2, phi = spla.eigsh(Kii, k=k, M=Mii, sigma=0.0, OPinv=op, which="LM", tol=1e-10, v0=v0)
        order = np.argsort(w2)
        w2, phi = w2[order], phi[:, order]
        # each mode's sign fixed (eigenvectors are defined up to sign) by its projection on
        # the start vector: never near 0 for a generic vector, where the largest component
        # can tie between mirror-image nodes of a symmetric block
        phi = phi * np.where(v0 @ phi < 0, -1.0, 1.0)
        f = np.sqrt(np.clip(w2, 0, None)) / (2 * np.pi)
        if f[-1] > cutoff_hz or k >= max_modes or k >= ni - 2:
            break
        k = int(min(max_modes, max(k + 20, k * cutoff_hz / f[-1] * 1.3)))
    keep = f <= cutoff_hz
    keep[: max(1, int(keep.sum()))] = True
    phi, f = phi[:, keep], f[keep]
    if nb and correction:
        phi, f = _add_correction_modes(fac, Kii, Mii, Mib, psi, phi, f)
    return psi, phi, f


def _add_correction_modes(fac, Kii, Mii, Mib, psi, phi, f):
    """Append modal-truncation-augmentation vectors: the static interior response to the
    inertia loads of the constraint modes, made M- and K-orthogonal to the kept modes.

    They carry what the truncated fixed-interface modes would contribute
    quasi-statically to the inertia-driven response (measured on the test
    slice at 6.4 kHz: 3 dB error in FRF valleys without them at a 12 kHz cutoff).
    """
    R = fac.solve(Mii @ psi + Mib.toarray())
    mphi = phi / np.sqrt(np.einsum("ij,ij->j", phi, Mii @ phi))
    R = R - mphi @ (mphi.T @ (Mii @ R))
    mR = R.T @ (Mii @ R)
    mR = 0.5 * (mR + mR.T)
    ev, V = np.linalg.eigh(mR)
    ok = ev > ev.max() * 1e-10
    B = R @ (V[:, ok] / np.sqrt(ev[ok]))  # M-orthonormal
    kB = B.T @ (Kii @ B)
    w2, Q = np.linalg.eigh(0.5 * (kB + kB.T))
    extra = B @ Q
    fx = np.sqrt(np.clip(w2, 0, None)) / (2 * np.pi)
    return np.hstack([phi, extra]), np.concatenate([f, fx])


def _assemble_reduced(full, K, M, Kib, Mib, Mii, psi, phi, f, nb, ni, info):
    t2 = time.perf_counter()
    # reduced matrices, basis T = [[psi, phi], [I, 0]]
    Kbb = K[ni:, ni:].toarray() + Kib.T @ psi
    Kbb = 0.5 * (Kbb + Kbb.T)
    Mpsi = Mii @ psi
    Mbb = (M[ni:, ni:].toarray() + Mib.T @ psi + psi.T @ (Mib.toarray()) + psi.T @ Mpsi)
    Mbb = 0.5 * (Mbb + Mbb.T)
    Mbm = (Mib.T @ phi) + psi.T @ (Mii @ phi)  # (nb, m)
    mm = np.einsum("ij,ij->j", phi, Mii @ phi)  # generalised masses (1 for eigsh output)
    phi = phi / np.sqrt(mm)
    Mbm = Mbm / np.sqrt(mm)
    m = len(f)
    r = nb + m
    Mr = np.zeros((r, r))
    Kr = np.zeros((r, r))
    Mr[:nb, :nb], Mr[:nb, nb:], Mr[nb:, :nb], Mr[nb:, nb:] = Mbb, Mbm, Mbm.T, np.eye(m)
    Kr[:nb, :nb] = Kbb
    Kr[nb:, nb:] = np.diag((2 * np.pi * f) ** 2)
    S = full.sensor_rows
    S_i, S_b = S[:, :ni], S[:, ni:]
    Sr = np.hstack([S_b.toarray() + S_i @ psi, S_i @ phi]) if S.shape[0] else np.zeros((0, r))
    t3 = time.perf_counter()
    return ReducedModel(M=Mr, K=Kr, mode_hz=f, patch_keys=list(full.patch_keys),
                        patch_positions=np.asarray(full.patch_positions),
                        sensor_names=list(full.sensor_names), sensor_rows=np.asarray(Sr),
                        sensor_positions=np.asarray(full.sensor_positions),
                        info=dict(info, project_s=t3 - t2, n_modes=m))
