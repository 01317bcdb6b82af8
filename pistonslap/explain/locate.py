"""Step 2, locate: residual maps over crank window x band, and their significance.

Features are log window energies ``f = ln(E)`` (so a sensor gain is an
additive constant). The recording is modelled as
``E_rec = g^2 E_sim + N_b``: ``g`` is one sensor gain shared by all operating
points (a nuisance, fitted) and ``N_b`` the recording's additive noise per
band and operating point (estimated from the quietest windows). The
uncertainty of each cell combines

- the standard error of the recording's cycle mean (from its cycle-to-cycle
  scatter, shrunk towards the band's median so that few cycles still give a
  usable estimate),
- the standard error of the simulation's own cycle mean: a slap model is not
  periodic cycle by cycle even without combustion variation (measured on the
  nominal 3S-FE at 3000 rpm / 110 N m: ln E of the firing-TDC window 10.8,
  13.2, 10.8 in three consecutive cycles), so its per-cycle variance comes
  from a multi-cycle reference run of the model as given
  (:func:`model_spread`), fixed for every candidate,
- a model floor ``model_floor`` (ln units) for what no candidate is meant
  to explain (a block that differs slightly, discretisation).

An empirical null (Efron's central matching: the robust spread of the
model-as-given z's over active cells, per operating point) is computed and
reported; it may rescale z (between 1 and ``empirical_null_max``, default 1:
report only) once before anything is fitted
(:meth:`pistonslap.explain.problem.Problem.calibrate`).

``z = (f_rec - f_model) / sigma``. A cell is significant when ``|z|`` exceeds
a Bonferroni threshold over all cells and operating points, when the
Stouffer combination over operating points exceeds the threshold over the
cells of one map (consistent but weaker mismatches), or when it lies in a
run of 2-3 windows of one band whose summed z over windows and operating
points is significantly positive (:func:`scan_stat`: a ring at one crank
angle). Significant cells are grouped into connected regions (adjacent
windows, circular over 720 deg, and adjacent bands).

A per-band scatter feature compares the cycle-to-cycle spread of log energy
in the recording's loudest windows with the simulation's (the signature of
cycle-to-cycle combustion variation).

When recording and model both carry cylinder 1's pressure, three more
features compare it directly: the cycle-mean ln peak pressure and the mean
crank angle of the peak (each against the recording's cycle scatter, the
model's own and a floor: sensor calibration 3 %, TDC from the tacho 1 deg),
and the cycle-to-cycle std of ln peak pressure (a scatter feature, like the
bands'). Combustion shows there plainly where the slap vibration it drives is
chaotic: +5 deg of ignition advance moved the peak 2.5 deg earlier and 12 %
higher (z 3.5-3.7 at each point) in the benchmark.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize_scalar
from scipy.stats import norm

from .features import Aligned

__all__ = ["CompareSettings", "Comparison", "compare_all", "bonferroni_z", "find_regions",
           "Region", "model_spread", "scan_stat", "pressure_significant"]


@dataclass(frozen=True)
class CompareSettings:
    """Statistics settings (see the module docstring)."""
    model_floor: float = 0.45         #: ln-energy units (0.45 = +-2 dB of energy)
    noise_percentile: float = 15.0    #: which quiet windows set the additive noise N_b
    shrink_dof: float = 6.0           #: pseudo degrees of freedom of the pooled scatter
    #: cycle-to-cycle std of ln E a model without variation may miss unnoticed: slap
    #: energy is very sensitive to combustion (1 % COV of peak pressure gave 0.2-0.5)
    scatter_floor: float = 0.5
    scatter_top_fraction: float = 0.25  #: loudest windows used for the scatter feature
    alpha: float = 0.01               #: family-wise error rate of the locate step
    fit_gain: bool = True             #: fit the shared sensor gain (else g = 1)
    max_gain_ln: float = math.log(10.0)
    #: most the empirical null (robust spread of the model-as-given z's) may widen sigma;
    #: 1 = report it only. On the benchmark's null trials its spread was 0.67-0.87 (the
    #: yardstick is already wide enough), while broad real effects (pin offset 1.1 mm)
    #: pushed it past 1.5 and hid themselves: so it is a diagnostic by default
    empirical_null_max: float = 1.0
    #: compare cylinder 1's pressure (peak, its crank angle, its cycle-to-cycle scatter)
    #: when recording and model both have ``pressure_1``
    pressure: bool = True
    #: model floor of ln peak pressure: sensor calibration and combustion-model error
    pressure_floor: float = 0.03
    #: model floor of the peak's crank angle (deg): TDC told from the tacho, sensor phase
    pressure_angle_floor_deg: float = 1.0
    #: cycle-to-cycle std of ln peak pressure a model without variation may miss unnoticed
    pressure_cov_floor: float = 0.02


def bonferroni_z(alpha: float, m: int) -> float:
    """Two-sided z threshold keeping the family-wise error at ``alpha`` over ``m`` tests."""
    return float(norm.isf(alpha / (2.0 * max(int(m), 1))))


@dataclass
class Comparison:
    """Recording vs model at one operating point (arrays (n_bands, n_windows) unless noted)."""
    f_rec: np.ndarray
    f_model: np.ndarray
    sigma: np.ndarray
    z: np.ndarray
    excess: np.ndarray               #: E_rec - (g^2 E_sim + N), (m/s^2)^2
    noise: np.ndarray                #: (n_bands,) N_b
    scatter_z: np.ndarray            #: (n_bands,)
    scatter_rec: np.ndarray
    scatter_model: np.ndarray
    gain: float
    #: cylinder pressure (both sides having ``pressure_1``): z of ln mean peak pressure and
    #: of the peak's crank angle, shape (2,); empty without pressure
    pressure_z: np.ndarray = field(default_factory=lambda: np.zeros(0))
    #: z of the cycle-to-cycle scatter of ln peak pressure, shape (1,); empty without
    pressure_scatter_z: np.ndarray = field(default_factory=lambda: np.zeros(0))
    #: what the pressure z's compare: {"peak_Pa": (rec, model), "peak_deg": ..., "cov": ...}
    pressure: dict = field(default_factory=dict)

    @property
    def chi2(self) -> float:
        return float(np.sum(self.residual_vector() ** 2))

    def residual_vector(self) -> np.ndarray:
        return _residual_vector(self.z, self.scatter_z, self.pressure_z, self.pressure_scatter_z)

    def scatter_vector(self) -> np.ndarray:
        """The features of cycle-to-cycle scatter only (vibration bands, then pressure)."""
        return np.concatenate([np.asarray(self.scatter_z, float), self.pressure_scatter_z])


def _residual_vector(z, scatter_z, pressure_z, pressure_scatter_z) -> np.ndarray:
    """The residual's order: cells, band scatter, pressure, pressure scatter."""
    return np.concatenate([np.ravel(z), scatter_z, pressure_z, pressure_scatter_z])


def _log_mean_se(energy: np.ndarray, shrink_dof: float):
    """ln of the cycle mean and its standard error, shape (n_bands, n_windows)."""
    n = energy.shape[1]
    m = energy.mean(axis=1)
    tiny = 1e-12 * max(float(np.max(m)), 1e-300)
    m = np.maximum(m, tiny)
    if n >= 2:
        s2 = energy.var(axis=1, ddof=1) / n / m ** 2       # delta method on ln(mean)
        # pooled over the band's windows by the mean (loud windows dominate): shrinking a
        # cell towards it never makes a noisy slap window look more certain than its band
        pooled = np.mean(s2, axis=1, keepdims=True)
        dof = n - 1
        s2 = (dof * s2 + shrink_dof * pooled) / (dof + shrink_dof)
    else:
        s2 = np.zeros_like(m)
    return m, s2


def _scatter(energy: np.ndarray, loud: np.ndarray, noise=None):
    """Std over cycles of ln E in the windows ``loud`` (bool (n_bands, n_windows)) and its dof.

    ``noise`` (n_bands,): additive noise energy; the log-energy variance it
    causes by itself (about ``4 N / E`` per window: the signal x noise cross term) is removed.
    """
    n = energy.shape[1]
    if n < 2:
        return np.zeros(energy.shape[0]), np.zeros(energy.shape[0])
    tiny = 1e-12 * max(float(energy.max()), 1e-300)
    le = np.log(np.maximum(energy, tiny))
    var = le.var(axis=1, ddof=1)                    # (n_bands, n_windows)
    if noise is not None:
        m = np.maximum(energy.mean(axis=1), tiny)
        var = np.maximum(var - 4.0 * noise[:, None] / m, 0.0)
    s = np.sqrt(np.array([var[b][loud[b]].mean() if loud[b].any() else 0.0
                          for b in range(energy.shape[0])]))
    dof = (n - 1) * np.maximum(loud.sum(axis=1) / 4.0, 1.0)  # neighbouring windows correlate
    return s, dof


def model_spread(ref: Aligned, shrink_dof: float = 6.0) -> np.ndarray:
    """Per-cycle variance of ln E of a multi-cycle model run, (n_bands, n_windows).

    A slap model is not periodic cycle by cycle even without combustion
    variation (impacts bounce; the block rings on), so a simulation of a few
    cycles is a draw from the model's own scatter: its mean carries
    ``var / n_cycles`` of uncertainty. Shrunk towards the band mean like the
    recording's.
    """
    n = ref.energy.shape[1]
    if n < 2:
        return np.zeros(ref.energy.shape[::2])
    m, s2 = _log_mean_se(ref.energy, shrink_dof)
    return s2 * n


@dataclass
class _GainFree:
    """What a comparison needs that does not depend on the sensor gain (computed once per
    recording and simulation; the gain fit then evaluates only :func:`_cells`)."""
    m_rec: np.ndarray
    sim_mean: np.ndarray
    sigma: np.ndarray
    f_rec: np.ndarray
    tiny: np.ndarray
    quiet: np.ndarray
    scatter: tuple          #: (sz, sr, sm)
    pressure: tuple         #: (pz, psz, pinfo)


def _gain_free(rec: Aligned, sim: Aligned, st: CompareSettings, rec_stats=None, model_var=None,
               sim_ref: Aligned | None = None) -> _GainFree:
    if rec.energy.shape[0] != sim.energy.shape[0] or rec.energy.shape[2] != sim.energy.shape[2]:
        raise ValueError("recording and simulation features have different shapes")
    m_rec, s2_rec = rec_stats if rec_stats is not None else _log_mean_se(rec.energy, st.shrink_dof)
    if model_var is not None:
        # the simulation's own cycle-to-cycle scatter (from a reference run of the model
        # as given, fixed for all candidates) over the cycles this simulation averages
        s2_rec = s2_rec + np.asarray(model_var) / max(sim.n_cycles, 1)
    tiny = 1e-6 * np.median(m_rec, axis=1, keepdims=True)
    # only the recording's scatter and the model floor set sigma: letting a simulation's
    # own cycle-to-cycle spread widen it would let any candidate that adds variation
    # "improve" the fit by loosening the yardstick (its spread is compared through the
    # scatter features instead)
    sigma = np.sqrt(s2_rec + st.model_floor ** 2)
    # loud windows: in the top fraction and well above the band's quiet level (noise
    # windows have a large log-energy scatter of their own)
    quiet = np.percentile(m_rec, st.noise_percentile, axis=1)
    loud = (m_rec >= np.quantile(m_rec, 1.0 - st.scatter_top_fraction, axis=1, keepdims=True)) & \
        (m_rec >= 0.1 * m_rec.max(axis=1, keepdims=True)) & (m_rec >= 30.0 * quiet[:, None])
    sr, dof_r = _scatter(rec.energy, loud, quiet)
    # a one-cycle simulation cannot show its scatter: the reference run of the model as
    # given stands in (candidates that change the scatter run several cycles themselves)
    scat_src = sim if sim.n_cycles >= 2 or sim_ref is None else sim_ref
    sm, dof_m = _scatter(scat_src.energy, loud)
    # a one-cycle simulation has no scatter estimate: taken as none (a deterministic
    # model), which is what it is unless it has cycle-to-cycle variation
    if rec.n_cycles >= 3:
        sz = np.where(loud.any(axis=1), _spread_z(sr, sm, dof_r, dof_m, st.scatter_floor), 0.0)
    else:
        sz = np.zeros(rec.energy.shape[0])
    return _GainFree(m_rec=m_rec, sim_mean=sim.energy.mean(axis=1), sigma=sigma,
                     f_rec=np.log(m_rec + tiny), tiny=tiny, quiet=quiet, scatter=(sz, sr, sm),
                     pressure=_pressure_z(rec, sim, sim_ref, st))


def _cells(g: _GainFree, ln_gain: float, st: CompareSettings):
    """(model energy, noise, f_model, z) of the crank-window x band cells at ``ln_gain``."""
    model = math.exp(2 * ln_gain) * g.sim_mean
    diff = g.m_rec - model
    noise = np.maximum(np.percentile(diff, st.noise_percentile, axis=1), 0.0)
    noise = np.minimum(noise, g.quiet)
    model_e = model + noise[:, None]
    f_mod = np.log(model_e + g.tiny)
    return model_e, noise, f_mod, (g.f_rec - f_mod) / g.sigma


def _chi2_at(g: _GainFree, ln_gain: float, st: CompareSettings) -> float:
    """``Comparison.chi2`` at ``ln_gain`` without building the comparison (the same sum)."""
    z = _cells(g, ln_gain, st)[3]
    return float(np.sum(_residual_vector(z, g.scatter[0], g.pressure[0], g.pressure[1]) ** 2))


def _comparison(g: _GainFree, ln_gain: float, st: CompareSettings) -> Comparison:
    model_e, noise, f_mod, z = _cells(g, ln_gain, st)
    sz, sr, sm = g.scatter
    pz, psz, pinfo = g.pressure
    return Comparison(f_rec=g.f_rec, f_model=f_mod, sigma=g.sigma, z=z, excess=g.m_rec - model_e,
                      noise=noise, scatter_z=sz, scatter_rec=sr, scatter_model=sm, gain=math.exp(ln_gain),
                      pressure_z=pz, pressure_scatter_z=psz, pressure=pinfo)


def _spread_z(sr, sm, dof_r, dof_m, floor):
    """z of ln(recording spread) - ln(model spread), each floored by ``floor`` in quadrature.

    The SE of ln(std) is ~ 1/sqrt(2 dof), counted only on the part of the spread above
    the floor, plus 0.05 for what the dof count misses.
    """
    sr, sm, f2 = np.asarray(sr, float), np.asarray(sm, float), floor ** 2
    wr, wm = sr ** 2 / (sr ** 2 + f2), sm ** 2 / (sm ** 2 + f2)
    se = np.sqrt(wr ** 2 / (2 * np.asarray(dof_r, float)) + wm ** 2 / (2 * np.maximum(dof_m, 1))
                 + 0.05 ** 2)
    return (0.5 * np.log(sr ** 2 + f2) - 0.5 * np.log(sm ** 2 + f2)) / se


def _pressure_z(rec: Aligned, sim: Aligned, sim_ref: Aligned | None, st: CompareSettings):
    """z's of cylinder 1's mean ln peak pressure, mean peak angle and scatter of ln peak.

    sigma of a mean: the recording's cycle scatter over its cycles, the model's own
    (from ``sim_ref`` when ``sim`` has one cycle) over the simulated cycles, and a floor.
    """
    none = np.zeros(0)
    if not st.pressure or rec.pressure_peak_Pa is None or sim.pressure_peak_Pa is None:
        return none, none, {}
    lr = np.log(np.maximum(rec.pressure_peak_Pa, 1.0))
    lm = np.log(np.maximum(sim.pressure_peak_Pa, 1.0))
    ar, am = rec.pressure_peak_deg, sim.pressure_peak_deg
    src = sim if sim.n_cycles >= 2 or sim_ref is None or sim_ref.pressure_peak_Pa is None else sim_ref
    ls, as_ = np.log(np.maximum(src.pressure_peak_Pa, 1.0)), src.pressure_peak_deg

    def var(x):
        return float(np.var(x, ddof=1)) if x.size >= 2 else 0.0
    nr, nm = lr.size, lm.size
    z_p = (lr.mean() - lm.mean()) / math.sqrt(var(lr) / nr + var(ls) / nm + st.pressure_floor ** 2)
    z_a = (ar.mean() - am.mean()) / math.sqrt(var(ar) / nr + var(as_) / nm
                                             + st.pressure_angle_floor_deg ** 2)
    out_s = none
    sr, sm = math.sqrt(var(lr)), math.sqrt(var(ls))
    if nr >= 3:
        out_s = np.atleast_1d(_spread_z(sr, sm, nr - 1, ls.size - 1, st.pressure_cov_floor))
    info = {"peak_Pa": [float(np.exp(lr.mean())), float(np.exp(lm.mean()))],
            "peak_deg": [float(ar.mean()), float(am.mean())], "cov": [sr, sm]}
    return np.array([z_p, z_a]), out_s, info


def pressure_significant(comparisons: list[Comparison], alpha: float = 0.01) -> list[str]:
    """Pressure features that differ significantly (Stouffer over operating points)."""
    names = ("peak_pressure", "peak_angle")
    zs = [c.pressure_z for c in comparisons if c.pressure_z.size]
    ss = [c.pressure_scatter_z for c in comparisons if c.pressure_scatter_z.size]
    out = []
    if zs:
        comb = np.sum(zs, axis=0) / math.sqrt(len(zs))
        thr = bonferroni_z(alpha, comb.size + (1 if ss else 0))
        out += [names[i] for i in np.flatnonzero(np.abs(comb) >= thr)]
        if ss and abs(float(np.sum(ss)) / math.sqrt(len(ss))) >= thr:
            out.append("peak_pressure_scatter")
    return out


def compare_all(recs: list[Aligned], sims: list[Aligned], settings: CompareSettings | None = None,
                ln_gain: float | None = None, model_vars=None, sim_refs=None) -> list[Comparison]:
    """Compare each recording with its simulation, with one shared sensor gain.

    The gain (a nuisance) is fitted by minimising the total chi-square unless
    ``ln_gain`` is given or ``settings.fit_gain`` is False. ``model_vars``
    (per recording, (n_bands, n_windows) or None): the model's own per-cycle
    variance of ln E (:func:`model_spread`); ``sim_refs``: multi-cycle
    reference runs standing in for the scatter of one-cycle simulations.
    """
    st = settings or CompareSettings()
    n = len(recs)
    model_vars = list(model_vars) if model_vars is not None else [None] * n
    sim_refs = list(sim_refs) if sim_refs is not None else [None] * n
    stats = [_log_mean_se(r.energy, st.shrink_dof) for r in recs]
    # everything but the cells is independent of the gain: computed once, not per trial gain
    parts = [_gain_free(r, s, st, rs, mv, sr)
             for r, s, rs, mv, sr in zip(recs, sims, stats, model_vars, sim_refs)]
    if ln_gain is None:
        if st.fit_gain:
            def cost(lg):
                return sum(_chi2_at(g, lg, st) for g in parts)
            # coarse scan first: the noise model makes the cost non-convex in g
            grid = np.linspace(-st.max_gain_ln, st.max_gain_ln, 25)
            costs = [cost(g) for g in grid]
            i = int(np.argmin(costs))
            lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
            res = minimize_scalar(cost, bounds=(lo, hi), method="bounded",
                                  options={"xatol": 1e-3})
            ln_gain = float(res.x) if res.fun <= costs[i] else float(grid[i])
        else:
            ln_gain = 0.0
    return [_comparison(g, ln_gain, st) for g in parts]


@dataclass
class Region:
    """A connected set of significant cells."""
    crank_deg: tuple[float, float]     #: core window: where the excess energy is concentrated
    extent_deg: tuple[float, float]    #: all significant windows of the region
    band_hz: tuple[float, float]
    z_max: float
    sign: int                          #: +1: recording louder than the model
    n_cells: int
    chi2: float
    operating_points: list = field(default_factory=list)
    #: strongest run statistic (:func:`scan_stat`) of 2-3 windows of one band inside the region
    run_z: float = 0.0

    def to_dict(self) -> dict:
        return {"crank_deg": [round(self.crank_deg[0], 3), round(self.crank_deg[1], 3)],
                "extent_deg": [round(self.extent_deg[0], 3), round(self.extent_deg[1], 3)],
                "band_hz": [float(self.band_hz[0]), float(self.band_hz[1])],
                "significance": {"z_max": round(float(self.z_max), 3), "n_cells": int(self.n_cells),
                                 "chi2": round(float(self.chi2), 3), "sign": int(self.sign),
                                 "run_z": round(float(self.run_z), 3),
                                 "operating_points": list(self.operating_points)}}


#: run lengths (windows) of the matched "ring at one crank angle" test
SCAN_LENGTHS = (2, 3)


def scan_stat(z_maps: np.ndarray, lengths=SCAN_LENGTHS):
    """Matched statistic for an effect at one crank angle across operating points.

    An impact the model lacks (valve seating, a loose part) rings for a few
    windows at the same crank angle at every operating point, mostly in one
    band: the per-cell tests see each cell at z 2-4 only. Summing z over ``L``
    consecutive windows of one band and over operating points
    (``S = sum z / sqrt(n_ops L)``, N(0, 1) under the null) collects it.
    Returns ``S``, shape (n_lengths, n_bands, n_windows): the run of
    ``lengths[i]`` windows starting at each window (circular over the cycle).
    """
    n_ops = z_maps.shape[0]
    zb = z_maps.sum(axis=0)                    # (n_bands, n_windows)
    out = np.stack([sum(np.roll(zb, -k, axis=1) for k in range(L)) / math.sqrt(n_ops * L)
                    for L in lengths])
    return out


def significance_mask(z_maps: np.ndarray, alpha: float, runs: np.ndarray | None = None):
    """Boolean (n_bands, n_windows) map of significant cells and the two cell thresholds.

    ``z_maps``: (n_ops, n_bands, n_windows). ``alpha`` is split in three: the
    per-cell test over all cells of all maps; the Stouffer test over the cells
    of one map (consistent but weaker mismatches); and the run test of
    :func:`scan_stat` over every band, start window and run length (one-sided:
    the recording louder), whose significant runs mark the cells that carry them.
    """
    n_ops, nb, nw = z_maps.shape
    z_each = bonferroni_z(alpha / 3, n_ops * nb * nw)
    z_comb = bonferroni_z(alpha / 3, nb * nw)
    stouffer = z_maps.sum(axis=0) / math.sqrt(n_ops)
    each = np.abs(z_maps) >= z_each
    mask = each.any(axis=0) | (np.abs(stouffer) >= z_comb)
    runs = scan_stat(z_maps) if runs is None else runs
    # one-sided: an event the model lacks adds energy. Two-sided, the model's own chaotic
    # slap at firing TDC (quieter in the recording by chance over 2-3 windows) flagged a
    # null trial of the benchmark
    z_scan = float(norm.isf(alpha / 3 / max(runs.size, 1)))
    for li, b, w in zip(*np.nonzero(runs >= z_scan)):
        L = SCAN_LENGTHS[li]
        mean = runs[li, b, w] / math.sqrt(L)        # the run's mean Stouffer z
        for k in range(L):
            ww = (w + k) % nw
            if stouffer[b, ww] >= 0.5 * mean:      # the cells that carry it, not a noise cell at its end
                mask[b, ww] = True
    return mask, stouffer, each, z_each, z_comb


def _components(mask: np.ndarray) -> list[list[tuple[int, int]]]:
    nb, nw = mask.shape
    seen = np.zeros_like(mask, dtype=bool)
    comps = []
    for b in range(nb):
        for w in range(nw):
            if mask[b, w] and not seen[b, w]:
                stack, comp = [(b, w)], []
                seen[b, w] = True
                while stack:
                    cb, cw = stack.pop()
                    comp.append((cb, cw))
                    for db, dw in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                        nb2, nw2 = cb + db, (cw + dw) % nw
                        if 0 <= nb2 < nb and mask[nb2, nw2] and not seen[nb2, nw2]:
                            seen[nb2, nw2] = True
                            stack.append((nb2, nw2))
                comps.append(comp)
    return comps


def _circular_span(ws: list[int], nw: int) -> tuple[int, int]:
    """(start, length) of the shortest circular run covering window indices ``ws``."""
    s = sorted(set(ws))
    if len(s) == nw:
        return 0, nw
    # gap after s[i] up to the next member (1 = adjacent); the largest gap is left out
    gaps = [((s[(i + 1) % len(s)] - s[i] - 1) % nw + 1, i) for i in range(len(s))]
    g, i = max(gaps)
    start = s[(i + 1) % len(s)]
    return start, nw - g + 1


def find_regions(comparisons: list[Comparison], bands_hz: np.ndarray, edges_deg: np.ndarray,
                 alpha: float = 0.01, op_labels: list[str] | None = None,
                 core_fraction: float = 0.25) -> list[Region]:
    """Significant mismatch regions, strongest first."""
    z_maps = np.stack([c.z for c in comparisons])
    runs = scan_stat(z_maps)
    mask, stouffer, each, _, _ = significance_mask(z_maps, alpha, runs)
    nw = mask.shape[1]
    wdeg = float(edges_deg[1] - edges_deg[0])
    labels = op_labels or [str(i) for i in range(len(comparisons))]
    # excess energy normalised per operating point and band, for the core window
    ex = np.stack([c.excess for c in comparisons])
    scale = np.maximum(np.abs(ex).max(axis=2, keepdims=True), 1e-300)
    ex_n = (ex / scale).mean(axis=0)
    regions = []
    for comp in _components(mask):
        bs = sorted({b for b, _ in comp})
        ws = [w for _, w in comp]
        zs = np.array([stouffer[b, w] for b, w in comp])
        sign = 1 if zs.sum() >= 0 else -1
        start, length = _circular_span(ws, nw)
        idx = [(start + k) % nw for k in range(length)]
        prof = np.array([sign * ex_n[bs][:, w].sum() for w in idx])
        k0 = int(np.argmax(prof))
        thr = core_fraction * prof[k0]
        a = b = k0
        while a - 1 >= 0 and prof[a - 1] >= thr:
            a -= 1
        while b + 1 < length and prof[b + 1] >= thr:
            b += 1
        # windows start in [0, 720); the end may pass 720 when a region wraps
        c0 = ((start + a) % nw) * wdeg
        core = (c0, c0 + (b - a + 1) * wdeg)
        ext = (start * wdeg, (start + length) * wdeg)
        ops = [labels[i] for i in range(len(comparisons)) if any(each[i, bb, ww] for bb, ww in comp)]
        chi2 = float(sum((z_maps[:, bb, ww] ** 2).sum() for bb, ww in comp))
        cells = set(comp)
        run_z = max([float(runs[li, bb, ww]) for li, L in enumerate(SCAN_LENGTHS) for bb, ww in comp
                     if all((bb, (ww + k) % nw) in cells for k in range(L))], default=0.0)
        regions.append(Region(crank_deg=core, extent_deg=ext,
                              band_hz=(float(bands_hz[bs[0]][0]), float(bands_hz[bs[-1]][1])),
                              z_max=float(np.max(np.abs(zs))), sign=sign, n_cells=len(comp),
                              chi2=chi2, operating_points=ops, run_z=run_z))
    regions.sort(key=lambda r: -r.chi2)
    return regions


def scatter_significant(comparisons: list[Comparison], alpha: float = 0.01) -> list[int]:
    """Bands whose cycle-to-cycle scatter differs significantly (Stouffer over operating points)."""
    sz = np.stack([c.scatter_z for c in comparisons])
    comb = sz.sum(axis=0) / math.sqrt(sz.shape[0])
    thr = bonferroni_z(alpha, sz.shape[1])
    return [int(b) for b in np.flatnonzero(np.abs(comb) >= thr)]
