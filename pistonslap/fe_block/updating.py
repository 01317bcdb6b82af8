"""Model updating of the block's thicknesses against measured FRFs.

Pipeline: identify test modes (:mod:`.modal_id`) -> FE modes of the bare,
clamped, morphable block (:mod:`.morph`) on the test wireframe -> pair by
MAC of residue patterns (responses x references) -> Levenberg-Marquardt on
the relative frequency errors of the paired modes in the band, with exact
eigenvalue derivatives through the morphed assembly. The mesh is never
rebuilt, so the objective is smooth in the parameters.

Identifiability: :func:`identifiability` rates every parameter from the
sensitivity matrix of the paired modes (leverage, singular values, 1-sigma
from the residual scatter); :func:`select_parameters` chooses the updated
set by leverage (``update-block --parameters auto``).

Also here: test wireframes (the seed's 10 DOFs; a triaxial grid on both
side walls with 4 shakers) and a "measured" FRF simulator (a block with
hidden thicknesses, meshed on its own or sharing the model's mesh, modal
damping and noise) for proofs and tests.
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


def surface_grid_wireframe(cfg: BlockConfig, bore: float, cylinder_spacing: float, n_cylinders: int,
                           heights_m=(0.19, 0.10, 0.0), n_stations: int | None = None,
                           axes: str = "xyz", n_references: int = 4):
    """A modal-test layout: triaxial accelerometers on a grid over both outer side walls.

    ``n_stations`` (default ``n_cylinders + 1``) positions along z from one end
    to the other, at each of ``heights_m`` (m), on the major (+x) and minor (-x)
    wall, one response per axis in ``axes``; plus ``n_references`` (2 or 4)
    shaker (driving) points normal to the walls, as references and as
    responses along x: the two of :func:`seed_wireframe` and, with 4, their
    mirror images (minor side mid-jacket at the last cylinder, major side skirt
    between the first two), so every mode is driven from some reference.
    Ten DOFs all along x (the seed's) leave close modes mixed; a grid with
    in-plane directions tells bending, torsion and panel modes apart.
    Same return tuple as :func:`seed_wireframe`.
    """
    if not axes or any(a not in "xyz" for a in axes) or len(set(axes)) != len(axes):
        raise ConfigError("axes", axes, "distinct letters from 'xyz'")
    n_st = n_cylinders + 1 if n_stations is None else int(n_stations)
    check_range("n_stations", n_st, 2)
    xo = outer_half_width(cfg, bore)
    g = cfg.geometry
    for y in heights_m:
        check_range("heights_m", y, g.skirt_bottom, g.deck_height, lo_open=True, hi_open=True)
    z0, z1 = block_extent_z(cfg, cylinder_spacing, n_cylinders)
    margin = min(0.03, 0.25 * (z1 - z0))
    pts, dirs, names = [], [], []
    for side, s in (("major", 1.0), ("minor", -1.0)):
        for iz, z in enumerate(np.linspace(z0 + margin, z1 - margin, n_st)):
            for y in heights_m:
                for a in axes:
                    d = np.zeros(3)
                    d["xyz".index(a)] = s if a == "x" else 1.0
                    pts.append((s * xo, y, z))
                    dirs.append(d)
                    names.append(f"{side}{iz + 1}_y{1e3 * y:.0f}_{a}")
    check_range("n_references", n_references, 2, 4)
    if n_references not in (2, 4):
        raise ConfigError("n_references", n_references, "2 or 4")
    *_, ref_pts, ref_dirs, ref_names = seed_wireframe(cfg, bore, cylinder_spacing, n_cylinders)
    if n_references == 4:
        mirror = np.array([-1.0, 1.0, 1.0])
        ref_pts = np.vstack([ref_pts, ref_pts * mirror])
        ref_dirs = np.vstack([ref_dirs, ref_dirs * mirror])
        ref_names = ref_names + ["shaker_minor_jacket", "shaker_major_skirt"]
    pts += list(map(tuple, ref_pts))
    dirs += list(ref_dirs)
    names += [n + "_drive" for n in ref_names]
    return (np.array(pts), np.array(dirs), names, ref_pts, ref_dirs, ref_names)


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

def relative_jacobian(S, pairs, p_ref) -> np.ndarray:
    """d(f_FE/f_test)/d(p/p_ref) (n_pairs, k): frequency change per relative parameter
    change, from ``S`` (m_FE, k) Hz/m and the pairs' FE mode indices."""
    return np.array([S[pp["fe"]] / pp["f_test"] for pp in pairs]).reshape(len(pairs), -1) \
        * np.asarray(p_ref, float)[None, :]


def identifiability(J, names, residuals=None, *, fitted=None, determined_pct: float = 1.0,
                    weak_pct: float = 5.0) -> dict:
    """How well the paired frequencies determine each parameter (plain data for the report).

    J : (n, k) relative Jacobian (:func:`relative_jacobian`); names : k names;
    residuals : (n,) relative frequency misfits at the solution (their RMS is the
    frequency scatter the model cannot explain; ``None`` = not known yet);
    fitted : (k,) bools, the parameters the fit updates (default all).

    Returns ``leverage`` (RMS over the pairs of the % frequency change per 1 %
    parameter change; max too), the singular values of the fitted columns
    (``J``, not normalised; a singular value near zero = a parameter combination
    the modes do not see), the condition number, and per fitted parameter the
    1-sigma relative uncertainty ``sigma_r * sqrt(diag((J^T J)^-1))`` with
    ``sigma_r`` the residual RMS, rated "determined" (<= ``determined_pct``),
    "weak" (<= ``weak_pct``) or "not determined".
    """
    J = np.asarray(J, float).reshape(-1, len(names))
    fitted = np.ones(len(names), bool) if fitted is None else np.asarray(fitted, bool)
    n = J.shape[0]
    lev = np.sqrt(np.mean(J ** 2, axis=0)) if n else np.zeros(len(names))
    mx = np.max(np.abs(J), axis=0) if n else np.zeros(len(names))
    Jf = J[:, fitted]
    sv = np.linalg.svd(Jf, compute_uv=False) if n and Jf.size else np.zeros(0)
    cond = float(sv[0] / sv[-1]) if len(sv) and sv[-1] > 0 else float("inf")
    out = dict(parameters=list(names), fitted=fitted.tolist(), n_pairs=int(n),
               leverage_pct_per_pct=lev.tolist(), max_sensitivity_pct_per_pct=mx.tolist(),
               singular_values=sv.tolist(), condition=cond)
    if residuals is not None and n > Jf.shape[1]:
        r = np.asarray(residuals, float)
        sig = float(np.sqrt(np.sum(r ** 2) / (n - Jf.shape[1])))
        if len(sv) and sv[-1] > 1e-6 * sv[0]:
            std_f = 100 * sig * np.sqrt(np.clip(np.diag(np.linalg.inv(Jf.T @ Jf)), 0, None))
        else:  # rank deficient: some combination is invisible
            std_f = np.full(Jf.shape[1], np.inf)
        std = [None] * len(names)
        rating = [None] * len(names)
        for k, sd in zip(np.where(fitted)[0], std_f):
            std[k] = float(sd)
            rating[k] = "determined" if sd <= determined_pct else "weak" if sd <= weak_pct else "not determined"
        out.update(residual_rms_pct=100 * sig, std_pct=std, rating=rating)
    return out


def select_parameters(J, names, *, min_leverage: float = 0.02) -> list:
    """Names to update, chosen for identifiability from the relative Jacobian ``J`` (n, k).

    Greedy: candidates by decreasing leverage (RMS column); one is added when
    the set's weakest direction, ``s_min / sqrt(n)`` (RMS % frequency change per
    1 % along the least visible parameter combination), stays >= ``min_leverage``.
    """
    J = np.asarray(J, float)
    n = max(J.shape[0], 1)
    order = np.argsort(-np.sqrt(np.mean(J ** 2, axis=0)))
    chosen = []
    for k in order:
        trial = chosen + [int(k)]
        if J.shape[0] >= len(trial):
            smin = np.linalg.svd(J[:, trial], compute_uv=False)[-1] / np.sqrt(n)
            if smin >= min_leverage:
                chosen = trial
    return [names[k] for k in sorted(chosen)]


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
    screening: dict = field(default_factory=dict)       # candidates' identifiability at the start
    identifiability: dict = field(default_factory=dict)  # fitted (and candidates) at the solution

    def updated_config(self, cfg: BlockConfig) -> BlockConfig:
        geo = replace(cfg.geometry, **{n: float(v) for n, v in zip(self.parameters, self.p_final)})
        return replace(cfg, geometry=geo)


def update_block(mb: MorphableBlock, test: ModalEstimate, frf: FRFSet, *, band_hz=(400.0, 4000.0),
                 n_modes: int | None = None, max_iter: int = 12, min_mac: float = 0.6,
                 fit_mac: float = 0.8, robust_scale: float = 0.005, step_tol: float = 2e-4,
                 max_step: float = 0.15, select: str | list | tuple = "all", min_leverage: float = 0.02,
                 screen: bool = True, verbose=None) -> UpdateResult:
    """Fit parameters of ``mb`` so the paired FE frequencies match the test frequencies.

    Pairs: test modes in ``band_hz`` with MAC >= ``min_mac`` (re-paired at every
    iterate). Residuals: ``f_FE / f_test - 1`` of the pairs with MAC >=
    ``fit_mac``, under a soft-L1 loss of scale ``robust_scale`` (IRLS weights).
    Levenberg-Marquardt in parameters relative to the start; steps limited to
    ``max_step`` (relative).

    ``select``: ``"all"`` updates every parameter of ``mb``; ``"auto"`` picks
    them by :func:`select_parameters` (``min_leverage``) from the start pairs;
    a list names them (the others stay at the start). ``screen``: also report
    the leverage of every morphable geometry field at the start and the end.
    """
    from .morph import MORPH_PARAMETERS

    check_range("min_mac", min_mac, 0.0, 1.0)
    check_positive("max_iter", max_iter)
    t0 = time.perf_counter()
    rows_out = mb.dof_rows(onto_walls(mb.config, mb.bore, frf.response_points), frf.response_dirs)
    rows_in = mb.dof_rows(onto_walls(mb.config, mb.bore, frf.reference_points), frf.reference_dirs)
    if n_modes is None:
        n_modes = int(max(12, 1.6 * len(test) + 6))
    p0 = mb.p0.copy()
    names_all = tuple(mb.parameters) + tuple(n for n in MORPH_PARAMETERS if n not in mb.parameters)
    ref_all = np.array([getattr(mb.config.geometry, n) for n in names_all])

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
    if not fit_pairs(cor):
        raise ConfigError("FRF", "no test mode pairs with an FE mode",
                          f"MAC >= {fit_mac} for some mode in {band_hz} Hz")
    S_all = mb.frequency_sensitivity(p, fe.modal, names=names_all if screen else None)
    J_all = relative_jacobian(S_all, fit_pairs(cor), ref_all[:S_all.shape[1]])
    if isinstance(select, str) and select == "auto":
        active_names = select_parameters(J_all[:, :len(p0)], list(mb.parameters), min_leverage=min_leverage)
        if not active_names:
            raise ConfigError("parameters", list(mb.parameters),
                              f"one whose leverage on the paired modes is >= {min_leverage} % per %")
    elif isinstance(select, str) and select == "all":
        active_names = list(mb.parameters)
    else:
        active_names = list(select)
        for n in active_names:
            if n not in mb.parameters:
                raise ConfigError("select", n, "one of " + ", ".join(mb.parameters))
    act = np.array([mb.parameters.index(n) for n in active_names])
    screening = {}
    if screen:
        screening = identifiability(J_all, names_all, fitted=[n in active_names for n in names_all])
    r = residuals(cor)
    cost = robust_cost(r)
    lam = 1e-3
    history = [dict(iter=0, p=p[act].tolist(), cost=cost, **cor.summary())]
    S = S_all[:, :len(p0)]
    for it in range(1, max_iter + 1):
        pairs = fit_pairs(cor)
        if not pairs:
            raise ConfigError("FRF", "no test mode pairs with an FE mode",
                              f"MAC >= {fit_mac} for some mode in {band_hz} Hz")
        if it > 1:
            S = mb.frequency_sensitivity(p, fe.modal)  # (m, k) Hz/m
        J = relative_jacobian(S[:, act], pairs, p0[act])
        w = 1.0 / np.sqrt(np.sqrt(1 + (r / robust_scale) ** 2))  # IRLS weights of the soft-L1 loss
        Jw, rw = J * w[:, None], r * w
        g = Jw.T @ rw
        A = Jw.T @ Jw
        accepted = False
        for _ in range(6):
            step = -np.linalg.solve(A + lam * np.diag(np.diag(A) + 1e-12), g)
            if np.max(np.abs(step)) > max_step:
                step *= max_step / np.max(np.abs(step))
            p_new = p.copy()
            p_new[act] += step * p0[act]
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
        history.append(dict(iter=it, p=p[act].tolist(), cost=cost, **cor.summary()))
        if verbose:
            verbose(history[-1])
        if np.max(np.abs(step)) < step_tol:
            break
    # identifiability at the solution: fitted parameters with their uncertainty, and
    # how much the other morphable fields would move the same modes
    pairs = fit_pairs(cor)
    S_end = mb.frequency_sensitivity(p, fe.modal, names=names_all if screen else None)
    names_end = names_all[:S_end.shape[1]]
    J_end = relative_jacobian(S_end, pairs, ref_all[:S_end.shape[1]])
    ident = identifiability(J_end, names_end, residuals(cor), fitted=[n in active_names for n in names_end])
    return UpdateResult(tuple(active_names), p0[act], p[act], cor_before, cor, fe_before, fe, history,
                        time.perf_counter() - t0, screening, ident)


# ----------------------------------------------------------------------------- synthetic test data

def simulate_measured_frf(cfg_true: BlockConfig, bore: float, cylinder_spacing: float, n_cylinders: int,
                          *, freq_hz=None, n_modes: int = 60, zeta_range=(0.008, 0.02),
                          noise: float = 0.02, seed: int = 0, heights_m=(0.2, 0.16), layout: str = "seed",
                          mesh_from: BlockConfig | None = None) -> FRFSet:
    """"Measured" accelerances of the block ``cfg_true`` on a test wireframe.

    ``layout``: ``"seed"`` (:func:`seed_wireframe`, 10 DOFs along x) or
    ``"grid"`` (:func:`surface_grid_wireframe`, triaxial on both side walls).
    ``mesh_from``: ``None`` meshes ``cfg_true`` at its own thicknesses; a
    config instead takes *that* config's mesh (generated at its geometry,
    refined at the wireframe points) and morphs it to ``cfg_true``'s
    thicknesses -- the truth then shares the updating model's discretisation,
    so the test measures the updating, not the mesh's own re-mesh scatter.
    The lowest ``n_modes`` modes get random modal damping in ``zeta_range``
    and the FRFs complex Gaussian noise of relative level ``noise`` (on each
    line, plus a floor of ``noise`` times 1% of each FRF's RMS).
    """
    from .morph import MORPH_PARAMETERS

    check_range("noise", noise, 0.0, 1.0)
    if layout not in ("seed", "grid"):
        raise ConfigError("layout", layout, "'seed' or 'grid'")
    rng = np.random.default_rng(seed)
    freq_hz = np.arange(0.0, 6400.0 + 1e-9, 2.0) if freq_hz is None else np.asarray(freq_hz, float)
    if layout == "seed":
        rp, rd, rn, ip, idr, inn = seed_wireframe(cfg_true, bore, cylinder_spacing, n_cylinders, heights_m)
    else:
        rp, rd, rn, ip, idr, inn = surface_grid_wireframe(cfg_true, bore, cylinder_spacing, n_cylinders)
    if mesh_from is None:
        base, names, how = cfg_true, ("side_wall_thickness",), "meshed at its own geometry"
        r_out, r_in = rp, ip
    else:
        gt, gb = cfg_true.geometry, mesh_from.geometry
        changed = [n for n in gt.__dataclass_fields__ if getattr(gt, n) != getattr(gb, n)]
        for n in changed:
            if n not in MORPH_PARAMETERS:
                raise ConfigError(f"geometry.{n}", getattr(gt, n), "equal to mesh_from's unless morphable ("
                                  + ", ".join(MORPH_PARAMETERS) + ")")
        base = replace(mesh_from, material=cfg_true.material)
        names = tuple(changed) or ("side_wall_thickness",)
        how = "the model's mesh morphed to its thicknesses"
        r_out, r_in = onto_walls(base, bore, rp), onto_walls(base, bore, ip)
    mb = MorphableBlock(base, bore, cylinder_spacing, n_cylinders, parameters=names,
                        sensor_points=np.vstack([r_out, r_in]))
    p_true = np.array([getattr(cfg_true.geometry, n) for n in names])
    fe = fe_modes_on(mb, p_true, mb.dof_rows(r_out, rd), mb.dof_rows(r_in, idr), n_modes)
    zeta = rng.uniform(*zeta_range, size=len(fe.freq_hz))
    H = modal_accelerance(freq_hz, fe.freq_hz, zeta, fe.out, fe.inp)
    rms = np.sqrt(np.mean(np.abs(H) ** 2, axis=0, keepdims=True))
    sig = noise * (np.abs(H) + 0.01 * rms) / np.sqrt(2)
    H = H + sig * (rng.standard_normal(H.shape) + 1j * rng.standard_normal(H.shape))
    H[freq_hz == 0] = 0.0
    desc = f"synthetic: {cfg_true.name}, {how}, {layout} wireframe, noise {noise}, seed {seed}"
    return FRFSet(freq_hz, H, rp, rd, ip, idr, rn, inn, desc)
