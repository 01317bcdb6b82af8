"""Model updating of the block's thicknesses against measured FRFs.

Pipeline: identify test modes (:mod:`.modal_id`) -> FE modes of the bare,
clamped, morphable block (:mod:`.morph`) on the test wireframe -> pair by
MAC of residue patterns (responses x references) -> Levenberg-Marquardt on
the relative frequency errors of the paired modes in the band, with exact
eigenvalue derivatives through the morphed assembly. The mesh is never
rebuilt, so the objective is smooth in the parameters.

Also here: the seed's measurement wireframe and a "measured" FRF simulator
(a separately meshed block with hidden thicknesses, modal damping and noise)
for proofs and tests.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from ..config import ConfigError, check_positive, check_range
from .config import BlockConfig
from .frf import greedy_pairs, mac
from .frf_set import FRFSet
from .geometry import block_extent_z, outer_half_width
from .modal_id import ModalEstimate
from .morph import ModalResult, MorphableBlock


# ----------------------------------------------------------------------------- wireframe

def seed_wireframe(cfg: BlockConfig, bore: float, cylinder_spacing: float, n_cylinders: int,
                   heights_m=(0.2, 0.16)):
    """The seed's test layout (10 DOFs, all normal to the side walls, along x).

    Responses: 4 thrust points (major/minor side x top/bottom height) on each
    of cylinders 1 and 2 (cylinder 1 only if the block has one), plus the two
    shaker (driving) points. References: shakers on the major side at the
    last cylinder, mid-jacket, and on the minor side at the skirt between the
    first two cylinders. Returns ``(resp_pts, resp_dirs, names, ref_pts, ref_dirs, ref_names)``.
    """
    xo = outer_half_width(cfg, bore)
    g = cfg.geometry
    pts, dirs, names = [], [], []
    for cyl in range(1, min(2, n_cylinders) + 1):
        z = (cyl - 1) * cylinder_spacing
        for side, s in (("major", 1.0), ("minor", -1.0)):
            for lvl, y in zip(("top", "bottom"), heights_m):
                pts.append((s * xo, y, z))
                dirs.append((s, 0.0, 0.0))
                names.append(f"c{cyl}_{lvl}_{side}")
    z0, z1 = block_extent_z(cfg, cylinder_spacing, n_cylinders)
    y_mid = 0.5 * (g.jacket_bottom + g.deck_height - g.deck_thickness)
    y_skirt = 0.5 * (g.skirt_bottom + g.jacket_bottom - g.floor_thickness)
    ref_pts = [(xo, y_mid, (n_cylinders - 1) * cylinder_spacing),
               (-xo, y_skirt, min(0.5 * cylinder_spacing, 0.5 * (z0 + z1)))]
    ref_dirs = [(1.0, 0.0, 0.0), (-1.0, 0.0, 0.0)]
    ref_names = ["shaker_major", "shaker_minor"]
    pts += ref_pts
    dirs += ref_dirs
    names += [n + "_drive" for n in ref_names]
    return (np.array(pts), np.array(dirs), names, np.array(ref_pts), np.array(ref_dirs), ref_names)


def onto_walls(cfg: BlockConfig, bore: float, points) -> np.ndarray:
    """Test points (k, 3) m moved onto the model's outer side walls (|x| -> its x_outer):
    the measured block's walls sit elsewhere when its thicknesses differ."""
    xo = outer_half_width(cfg, bore)
    p = np.array(points, float)
    p[:, 0] = np.sign(p[:, 0]) * xo
    return p


# ----------------------------------------------------------------------------- FE on the wireframe

@dataclass
class FEModes:
    """FE modes seen on the test wireframe: ``freq_hz`` (m,), ``residues`` (n_out, n_in, m)
    of the mass-normalised modes (m/N), ``out`` (n_out, m) and ``inp`` (n_in, m) shape values."""
    freq_hz: np.ndarray
    residues: np.ndarray
    out: np.ndarray
    inp: np.ndarray
    modal: ModalResult

    @property
    def residue_vectors(self) -> np.ndarray:
        return self.residues.reshape(-1, self.residues.shape[-1])


def fe_modes_on(mb: MorphableBlock, p, rows_out, rows_in, n_modes: int) -> FEModes:
    r = mb.modes(p, n_modes)
    out = rows_out @ r.shapes
    inp = rows_in @ r.shapes
    return FEModes(r.freq_hz, out[:, None, :] * inp[None, :, :], out, inp, r)


def modal_accelerance(freq_hz, f_modes, zeta, out, inp) -> np.ndarray:
    """Accelerance (n_f, n_out, n_in) m/s^2/N by modal superposition of mass-normalised
    modes: ``-w^2 sum_r out_r inp_r / (w_r^2 - w^2 + 2 i zeta_r w_r w)``."""
    w = 2 * np.pi * np.asarray(freq_hz, float)[:, None]
    wr = 2 * np.pi * np.asarray(f_modes, float)[None, :]
    z = np.broadcast_to(np.asarray(zeta, float), wr.shape[1:])[None, :]
    den = wr ** 2 - w ** 2 + 2j * z * wr * w  # (n_f, m)
    return -(w[:, :, None] ** 2) * np.einsum("om,im,fm->foi", out, inp, 1.0 / den)


# ----------------------------------------------------------------------------- pairing

@dataclass
class Correlation:
    """Test-FE correlation in a band.

    pairs : list of dicts (test, f_test, fe, f_fe, df_pct, mac, zeta_test), test modes in the band
    unpaired_test, unpaired_fe : indices (test modes in band without a pair; FE modes in band not used)
    mac : (n_test, n_fe) MAC matrix of residue patterns
    """
    pairs: list
    unpaired_test: list
    unpaired_fe: list
    mac: np.ndarray
    band_hz: tuple

    @property
    def mean_abs_df_pct(self) -> float:
        return float(np.mean([abs(p["df_pct"]) for p in self.pairs])) if self.pairs else float("nan")

    @property
    def max_abs_df_pct(self) -> float:
        return float(np.max([abs(p["df_pct"]) for p in self.pairs])) if self.pairs else float("nan")

    @property
    def min_mac(self) -> float:
        return float(np.min([p["mac"] for p in self.pairs])) if self.pairs else float("nan")

    def summary(self) -> dict:
        return dict(n_pairs=len(self.pairs), n_unpaired_test=len(self.unpaired_test),
                    n_unpaired_fe=len(self.unpaired_fe), mean_abs_df_pct=self.mean_abs_df_pct,
                    max_abs_df_pct=self.max_abs_df_pct, min_mac=self.min_mac)


def correlate(test: ModalEstimate, fe: FEModes, band_hz=(400.0, 4000.0), *, min_mac: float = 0.5,
              max_df: float = 0.15) -> Correlation:
    """Pair each test mode in ``band_hz`` with an FE mode by MAC (strongest first, each FE
    mode once), allowing only FE modes within ``max_df`` relative frequency."""
    M = mac(test.residue_vectors, fe.residue_vectors)
    ft, ff = test.freq_hz, fe.freq_hz
    ok = np.abs(ff[None, :] / ft[:, None] - 1.0) <= max_df
    in_band = (ft >= band_hz[0]) & (ft <= band_hz[1])
    score = np.where(ok & in_band[:, None], M, -1.0)
    matched = greedy_pairs(score, min_mac)
    used_t = {i for i, _ in matched}
    used_f = {j for _, j in matched}
    pairs = sorted((dict(test=i, f_test=float(ft[i]), fe=j, f_fe=float(ff[j]),
                         df_pct=float(100 * (ff[j] / ft[i] - 1)), mac=float(M[i, j]),
                         zeta_test=float(test.damping[i])) for i, j in matched),
                   key=lambda p: p["test"])
    un_t = [int(i) for i in np.where(in_band)[0] if i not in used_t]
    fe_band = (ff >= band_hz[0]) & (ff <= band_hz[1])
    un_f = [int(j) for j in np.where(fe_band)[0] if j not in used_f]
    return Correlation(pairs, un_t, un_f, M, tuple(band_hz))


# ----------------------------------------------------------------------------- updating

@dataclass
class UpdateResult:
    parameters: tuple
    p_start: np.ndarray
    p_final: np.ndarray
    before: Correlation
    after: Correlation
    fe_before: FEModes
    fe_after: FEModes
    history: list = field(default_factory=list)
    seconds: float = 0.0

    def updated_config(self, cfg: BlockConfig) -> BlockConfig:
        geo = replace(cfg.geometry, **{n: float(v) for n, v in zip(self.parameters, self.p_final)})
        return replace(cfg, geometry=geo)


def update_block(mb: MorphableBlock, test: ModalEstimate, frf: FRFSet, *, band_hz=(400.0, 4000.0),
                 n_modes: int | None = None, max_iter: int = 12, min_mac: float = 0.6,
                 fit_mac: float = 0.8, robust_scale: float = 0.005, step_tol: float = 2e-4,
                 max_step: float = 0.15, verbose=None) -> UpdateResult:
    """Fit ``mb.parameters`` so the paired FE frequencies match the test frequencies.

    Pairs: test modes in ``band_hz`` with MAC >= ``min_mac`` (re-paired at every
    iterate). Residuals: ``f_FE / f_test - 1`` of the pairs with MAC >=
    ``fit_mac``, under a soft-L1 loss of scale ``robust_scale`` (IRLS weights).
    Levenberg-Marquardt in parameters relative to the start; steps limited to
    ``max_step`` (relative).
    """
    check_range("min_mac", min_mac, 0.0, 1.0)
    check_positive("max_iter", max_iter)
    t0 = time.perf_counter()
    rows_out = mb.dof_rows(onto_walls(mb.config, mb.bore, frf.response_points), frf.response_dirs)
    rows_in = mb.dof_rows(onto_walls(mb.config, mb.bore, frf.reference_points), frf.reference_dirs)
    if n_modes is None:
        n_modes = int(max(12, 1.6 * len(test) + 6))
    p0 = mb.p0.copy()

    def evaluate(p):
        fe = fe_modes_on(mb, p, rows_out, rows_in, n_modes)
        if fe.freq_hz[-1] < 1.1 * band_hz[1]:
            raise ConfigError("n_modes", n_modes, f"enough FE modes to pass {1.1 * band_hz[1]:.0f} Hz")
        cor = correlate(test, fe, band_hz, min_mac=min_mac)
        return fe, cor

    def fit_pairs(cor):
        return [pp for pp in cor.pairs if pp["mac"] >= fit_mac]

    def residuals(cor):
        return np.array([pp["f_fe"] / pp["f_test"] - 1 for pp in fit_pairs(cor)])

    def robust_cost(r):
        # soft-L1: quadratic below ``robust_scale``, linear above, so one mis-paired or
        # mesh-biased mode cannot drag the thicknesses
        c = robust_scale
        return float(np.sum(2 * c * c * (np.sqrt(1 + (r / c) ** 2) - 1)))

    p = p0.copy()
    fe, cor = evaluate(p)
    fe_before, cor_before = fe, cor
    r = residuals(cor)
    cost = robust_cost(r)
    lam = 1e-3
    history = [dict(iter=0, p=p.tolist(), cost=cost, **cor.summary())]
    for it in range(1, max_iter + 1):
        pairs = fit_pairs(cor)
        if not pairs:
            raise ConfigError("FRF", "no test mode pairs with an FE mode",
                              f"MAC >= {fit_mac} for some mode in {band_hz} Hz")
        S = mb.frequency_sensitivity(p, fe.modal)  # (m, k) Hz/m
        J = np.array([S[pp["fe"]] / pp["f_test"] for pp in pairs]) * p0[None, :]  # per relative change
        w = 1.0 / np.sqrt(np.sqrt(1 + (r / robust_scale) ** 2))  # IRLS weights of the soft-L1 loss
        Jw, rw = J * w[:, None], r * w
        g = Jw.T @ rw
        A = Jw.T @ Jw
        accepted = False
        for _ in range(6):
            step = -np.linalg.solve(A + lam * np.diag(np.diag(A) + 1e-12), g)
            if np.max(np.abs(step)) > max_step:
                step *= max_step / np.max(np.abs(step))
            p_new = p + step * p0
            fe_n, cor_n = evaluate(p_new)
            r_n = residuals(cor_n)
            # compare on the same number of pairs: a pair lost counts as a 1 % miss
            miss = len(pairs) - len(fit_pairs(cor_n))
            cost_n = robust_cost(r_n) + max(miss, 0) * robust_cost(np.array([0.01]))
            if cost_n < cost:
                accepted = True
                break
            lam *= 10.0
        if not accepted:
            break
        p, fe, cor, r, cost = p_new, fe_n, cor_n, r_n, cost_n
        lam = max(lam / 10.0, 1e-6)
        history.append(dict(iter=it, p=p.tolist(), cost=cost, **cor.summary()))
        if verbose:
            verbose(history[-1])
        if np.max(np.abs(step)) < step_tol:
            break
    return UpdateResult(mb.parameters, p0, p, cor_before, cor, fe_before, fe, history,
                        time.perf_counter() - t0)


# ----------------------------------------------------------------------------- synthetic test data

def simulate_measured_frf(cfg_true: BlockConfig, bore: float, cylinder_spacing: float, n_cylinders: int,
                          *, freq_hz=None, n_modes: int = 60, zeta_range=(0.008, 0.02),
                          noise: float = 0.02, seed: int = 0, heights_m=(0.2, 0.16)) -> FRFSet:
    """"Measured" accelerances on :func:`seed_wireframe` of a block meshed on its own.

    The block ``cfg_true`` is meshed at its own thicknesses (not morphed),
    its lowest ``n_modes`` modes get random modal damping in ``zeta_range``
    and the FRFs get complex Gaussian noise of relative level ``noise`` (on
    each line, plus a floor of ``noise`` times 1% of each FRF's RMS).
    """
    check_range("noise", noise, 0.0, 1.0)
    rng = np.random.default_rng(seed)
    freq_hz = np.arange(0.0, 6400.0 + 1e-9, 2.0) if freq_hz is None else np.asarray(freq_hz, float)
    rp, rd, rn, ip, idr, inn = seed_wireframe(cfg_true, bore, cylinder_spacing, n_cylinders, heights_m)
    mb = MorphableBlock(cfg_true, bore, cylinder_spacing, n_cylinders, parameters=("side_wall_thickness",),
                        sensor_points=np.vstack([rp, ip]))
    rows_out = mb.dof_rows(rp, rd)
    rows_in = mb.dof_rows(ip, idr)
    fe = fe_modes_on(mb, mb.p0, rows_out, rows_in, n_modes)
    zeta = rng.uniform(*zeta_range, size=len(fe.freq_hz))
    H = modal_accelerance(freq_hz, fe.freq_hz, zeta, fe.out, fe.inp)
    rms = np.sqrt(np.mean(np.abs(H) ** 2, axis=0, keepdims=True))
    sig = noise * (np.abs(H) + 0.01 * rms) / np.sqrt(2)
    H = H + sig * (rng.standard_normal(H.shape) + 1j * rng.standard_normal(H.shape))
    H[freq_hz == 0] = 0.0
    desc = f"synthetic: {cfg_true.name} meshed at its own geometry, noise {noise}, seed {seed}"
    return FRFSet(freq_hz, H, rp, rd, ip, idr, rn, inn, desc)
