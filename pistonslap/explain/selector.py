"""Step 3, name: screen, fit and choose candidates (the optimiser, apart from the library).

The loop (after the toy checks in the project notes):

1. **Screen** every candidate not yet in the model by its sensitivity
   signature at the *current* fit (recomputed after each refit): a
   one-parameter model candidate by its chi-square over an even grid of its
   bounds (``screen_grid`` points, one simulation each at the screening
   operating point), the ``shortlist`` best of them again on a grid
   ``refine_grid`` times finer (responses can have basins narrower than the
   coarse spacing); other model physics by one finite-difference probe
   ``u + h`` per parameter, scored by the chi-square drop the best step along
   that signature would give (``(r.s)^2 / s.s``); post-simulation filters
   on a coarse grid evaluated exactly (no simulation). In a later forward
   step a one-parameter model candidate is screened by superposition
   (``rescreen``): the residual changes its simulated grid made are added to
   the current residual, so only the fits simulate; a forward step is not
   screened at all once nothing significant is left (``residual_left``).
   After the first fit of a step, a candidate whose screen score is under
   ``fit_score_ratio`` of the drop that fit reached is not fitted.
2. **Fit** the shortlisted ones. A one-parameter model candidate (every
   simulated candidate of the library) is fitted on a *surrogate*: the
   starts (probe, an even grid over the bounds, and "absent") are
   evaluated, the residual vector is interpolated quadratically around the
   best of them, the surrogate's minimum is confirmed with one real
   simulation, a few times (:meth:`Selector._fit_1d`). Post-simulation
   filters (cheap) get bounded least squares (``trf``) in unit coordinates
   from the best of several starts. One-parameter filters already in the model
   (a tacho edge) are refitted, warm, at every point a later model candidate
   is screened and fitted at (``profile_filters``; no simulation), so the
   term's test compares two models each at its optimum; in a model of such
   filters only, the later screen runs the candidate's grid again with them
   refitted instead of superposing. The mirror: once such a filter is added
   after one-parameter model terms, each of those is refitted as a
   one-parameter fit with the filter refitted at its every point, and kept
   where chi2 falls (``refit_under_filters``; :meth:`Selector.refit_under`).
3. **Choose**: a term is added when its chi-square drop, in effective
   units (divided by ``phi``, the variance inflation of correlated
   neighbouring cells, :meth:`Selector.set_phi`), passes the likelihood-ratio
   test at family-wise level ``alpha`` with a Bonferroni correction over the
   candidates screened, its CI95 excludes "absent", it removes at least
   ``min_explained`` of the located excess the model so far leaves (or of a
   significant mean cylinder-pressure mismatch, ``pressure_share``), and the
   effective BIC drops, and - when the fit rests on one operating point
   (``replicate``) - it passes the test again, unadjusted, on the next block of
   simulated cycles (:meth:`Selector.replication_drop`);
   then backward pruning: each term's rest is refitted without it and the term
   goes when, against that refit (with the term at "absent", simulated alike),
   it fails the same likelihood-ratio test (:meth:`Selector.lr_drop`).
4. **Confidence**: for one-parameter fits the profile interval
   ``chi2 <= chi2_min + 3.84 s^2 phi + 1.96 sqrt(2) s_r`` (``s^2 = max(1,
   reduced chi2)``; ``s_r`` the objective's roughness, from two runs a hair
   either side of the added term's best point, :meth:`Selector.widen_ci`);
   for filters ``cov = s^2 phi (J^T J)^-1`` from the Jacobian.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy.optimize import least_squares

from .problem import Problem

__all__ = ["SelectorSettings", "FitResult", "Selector"]


def _resonance(cand) -> bool:
    """A post-simulation resonance (frequency x damping [x coupling]), screened on its own
    grid; other filters (e.g. ``tacho_offset``) are screened like one-parameter physics."""
    return any(p.name == "frequency_hz" for p in cand.parameters)


@dataclass(frozen=True)
class SelectorSettings:
    max_terms: int = 2
    shortlist: int = 3           #: model candidates fitted per forward step (filters: all passing)
    probe: float = 0.15          #: probe step in unit coordinates
    two_sided_probes: bool = False  #: probe both directions (twice the simulations)
    grid_starts: int = 5         #: extra starts spread over a one-parameter model candidate's range
    fd_step: float = 0.03        #: Jacobian step in unit coordinates (model physics)
    fd_step_filter: float = 0.005  #: the same for post-simulation filters (cheap, sharp)
    max_nfev_model: int = 4      #: least-squares evaluations when simulations are involved
    max_nfev_filter: int = 25
    #: a filter's fit runs least squares from this many of its best screen points (distinct
    #: frequency or damping) and keeps the best end: filters cost no simulation, and from one
    #: start a mount resonance's damping ran to its bound (0.10 against a true 0.054; the
    #: truth's residual at the fit point 0.82, the fit's 1.22; benchmark seed 7 trial 11)
    filter_starts: int = 3
    bic_margin: float = 0.0      #: extra (effective) BIC drop needed to add a term
    #: share of the located excess chi2 still unexplained (before the step) a new term must remove
    min_explained: float = 0.6
    #: a term may instead remove that share of the *mean cylinder-pressure* mismatch (peak,
    #: angle) at the fit points, when the model so far leaves that significant: pressure is
    #: another sensor, so a term that accounts for it (a tacho edge off TDC, spark timing) is
    #: evidence of its own even when vibration differences no candidate models outweigh it;
    #: it must not make the located excess worse. First terms too (until session 20 only
    #: later ones: two comparable effects could then each fall short of the first term's
    #: 60 %). False: every term judged on the located excess only
    pressure_share: bool = True
    alpha: float = 0.01          #: family-wise level of the likelihood-ratio test over candidates
    refine_1d: int = 4           #: surrogate-guided confirmations in a one-parameter fit
    screen_grid: int = 4         #: grid points screening a one-parameter model candidate (0: probe)
    #: grid points screening a one-parameter post-simulation filter (``tacho_offset``): no
    #: simulation, so a grid fine enough for a sharp response (1 deg steps over +-10 deg)
    filter_grid_1d: int = 20
    #: the ``shortlist`` best of them are screened again on a grid this many times finer
    #: (odd, so it holds the first): a response can have a basin narrower than the coarse
    #: spacing (pin offset, benchmark trial 8: chi2 308 at the true 1.1 mm, 638-1000 within
    #: 0.3 mm of it)
    refine_grid: int = 3
    #: unit-coordinate offset of the two extra runs either side of a one-parameter fit's best
    #: point that measure the objective's roughness for its CI95 (0: none)
    roughness_step: float = 0.003
    #: kernel width (unit coordinates) of the LOESS whose minimum is a one-parameter fit's
    #: estimate once its roughness is measured (:func:`.profile.smoothed_minimum`; 0: the
    #: lowest evaluated point). 0.03 of 0.02-0.05 tried on the 24 profiles of two benchmark
    #: seeds: parameters within 10 % 19 -> 22 of 24, none lost
    smooth_bandwidth: float = 0.03
    screen_ops: int = 1          #: fit operating points the screen runs at (the first fit point first)
    #: frequencies in a filter candidate's screening grid (log-spaced over the bands; the fit
    #: refines the best point locally). Filters cost no simulation. At 12 (25 % steps) a
    #: mount resonance at 6487 Hz, zeta 0.045, started from 6005 Hz and its fit stopped at
    #: 7112 Hz, so a block mode pinned at its coupling bound won the benchmark trial; at 36
    #: (10 % steps) it is named, 6482 Hz
    filter_grid: int = 36
    #: refine each of a filter's ``filter_starts`` best distinct coarse points on a local
    #: grid (:meth:`Selector._filter_local`, 44 points each; no simulation): each start
    #: moves to the best point of its own local grid
    filter_refine: bool = True
    #: a shortlisted model candidate after the first is fitted only when its screen score
    #: is at least this share of the chi-square drop the best fit so far reaches at the
    #: screening points (a fit costs simulations at every fit point; 0: fit them all)
    fit_score_ratio: float = 0.5
    #: how a forward step after the first screens a one-parameter model candidate:
    #: "superpose" adds the residual changes its grid made in the first screen to the
    #: current residual (no simulation; the fit then simulates); "simulate" runs the grid
    #: again on the current model
    rescreen: str = "superpose"
    #: effective BIC within which fits of a forward step count as tied; of tied ones the one
    #: with the fewest parameters is added (a BIC difference under 2 is no evidence either
    #: way; Kass and Raftery 1995). A mount resonance at 8335 Hz was named a block mode, its
    #: extra coupling parameter at its bound, by 0.2 (benchmark seed 11, trial 12)
    bic_tie: float = 2.0
    #: a term that passes must also lower chi2 on the next block of simulated cycles at the
    #: fit points (:meth:`Problem.compare_next`; one LR test at level ``alpha``, no
    #: Bonferroni: one hypothesis, chosen before). The slap model is chaotic: a parameter
    #: value can match a recording's local feature in one block of cycles by chance. At one
    #: fit point that block is all the evidence (benchmark seed 5 trial 6: contact stiffness
    #: matched an out-of-library ring, LR drop 33 against 10.8; on the next cycle -14.5; the
    #: held-out point got worse, 0.64 -> 0.99), so "one_fit_point" (default) replicates
    #: there only, at one simulation per added term; "always"; "never"
    replicate: str = "one_fit_point"
    #: one-parameter post-simulation filters already in the model (``tacho_offset``) are
    #: refitted, warm and without simulating, at every point where a model candidate after
    #: them is screened and fitted: both sides of that term's likelihood-ratio test are then
    #: at their optimum. Held at the value fitted without the new term, a tacho edge named
    #: first keeps the share of the cells it took from the term (mixed benchmark seed 37
    #: trial 1: contact stiffness's screen score after the edge -3.7, never fitted).
    #: Resonance filters (two or three parameters) are held, as before.
    profile_filters: bool = True
    #: the mirror of ``profile_filters``: when a one-parameter filter (``tacho_offset``) is
    #: added on top of one-parameter model terms, each of them is refitted (warm, from a
    #: bracket around its value; simulations) with the filter refitted at every point, and
    #: kept where that lowers chi2. Held at the value fitted without the filter, the model term
    #: keeps the share of the cells it took from it (a pin offset 0.8 mm with an edge -3.75 deg
    #: read 0.88 mm and -4.05 deg)
    refit_under_filters: bool = True

    def __post_init__(self):
        from ..config import ConfigError
        if self.rescreen not in ("superpose", "simulate"):
            raise ConfigError("rescreen", self.rescreen, "'superpose' or 'simulate'")
        if self.replicate not in ("one_fit_point", "always", "never"):
            raise ConfigError("replicate", self.replicate, "'one_fit_point', 'always' or 'never'")
        if not (isinstance(self.bic_tie, (int, float)) and self.bic_tie >= 0):
            raise ConfigError("bic_tie", self.bic_tie, "a number >= 0")


@dataclass
class FitResult:
    model: dict                  #: {candidate: {param: value}}
    chi2: float
    n: int
    k: int                       #: fitted parameters including the gain
    comparisons: list
    jac: np.ndarray | None = None
    ci95: dict = field(default_factory=dict)
    nfev: int = 0

    #: variance inflation of chi2 from correlated neighbouring cells (1 = independent)
    phi: float = 1.0
    #: a one-parameter fit's profile for the report: ``u`` (unit coordinates), ``chi2``,
    #: ``values`` and ``roughness_chi2``; None for other fits
    profile: dict | None = None
    #: what :meth:`Selector.widen_ci` needs to extend a one-parameter fit's profile
    profile_state: "_ProfileState | None" = field(default=None, repr=False, compare=False)
    #: filters of the model refitted on top of the fitted term (``profile_filters``)
    refitted_filters: list = field(default_factory=list)

    @property
    def bic(self) -> float:
        """BIC on the effective scale: ``chi2/phi + k ln(n/phi)``."""
        return self.chi2 / self.phi + self.k * math.log(max(self.n / self.phi, 2.0))


@dataclass
class _ProfileState:
    """A one-parameter fit's evaluated points and how to evaluate more (for widen_ci)."""
    name: str                    #: the candidate whose parameter was fitted
    par: object                  #: its Parameter
    pts: dict                    #: {unit coordinate: (residual, chi2, comparisons)}
    run: Callable                #: run(list of unit coordinates, tag): evaluates into ``pts``
    ub: float                    #: the best unit coordinate
    masked: FitResult            #: the fit on the candidate's own significance mask
    #: {unit coordinate: (model, filter fit)} where ``profile_filters`` refitted filters
    refitted: dict = field(default_factory=dict)
    #: model_at(u): the model evaluated at unit coordinate ``u`` (refitted filters included)
    model_at: Callable | None = None


def _distinct_best(grid: list, chis, n: int) -> list:
    """The ``n`` lowest-chi2 points of a filter's screen grid, each differing from those
    taken in damping (or coupling) or by more than one grid step in frequency."""
    freqs = sorted({g["frequency_hz"] for g in grid})
    fi = {f: i for i, f in enumerate(freqs)}
    out = []
    for i in np.argsort(chis):
        g = grid[int(i)]
        same = [o for o in out if abs(fi[o["frequency_hz"]] - fi[g["frequency_hz"]]) <= 1
                and all(o[k] == g[k] for k in g if k != "frequency_hz")]
        if not same:
            out.append(g)
        if len(out) >= max(n, 1):
            break
    return out


def prefer_simpler(scores, tie: float) -> int:
    """Index of the choice among ``scores`` = [(effective delta BIC, n_params), ...]: of
    those within ``tie`` of the lowest delta BIC, the fewest parameters, then the lowest."""
    best = min(d for d, _ in scores)
    tied = [i for i, (d, _) in enumerate(scores) if d <= best + tie]
    return min(tied, key=lambda i: (scores[i][1], scores[i][0]))


class Selector:
    """Forward selection by BIC with backward pruning over a :class:`Problem`."""

    def __init__(self, problem: Problem, fit_ops: list[int], settings: SelectorSettings | None = None,
                 progress: Callable[[str], None] | None = None, sig_mask=None):
        self.p = problem
        self.ops = list(fit_ops)
        #: operating points of the screening step (default: the first fit point, the one
        #: nearest the centre of the operating range; see :func:`~.pipeline.choose_fit_ops`)
        self.st = settings or SelectorSettings()
        self.screen_ops = list(fit_ops)[:max(1, int(self.st.screen_ops))] if fit_ops else []
        self.progress = progress or (lambda m: None)
        self.history: list[dict] = []
        self.screens: list[list[dict]] = []
        #: (n_ops, n_bands, n_windows) cells of the located mismatch (for min_explained)
        self.sig_mask = sig_mask
        self.fit_seconds = 0.0
        self.screen_seconds = 0.0
        #: chi2 inflation from correlated cells, set from the model as given (:meth:`set_phi`)
        self.phi = 1.0
        #: ``residual_left(comparisons) -> bool``: is a significant mismatch left at the fit
        #: points? When given, no further forward step is screened once it says no
        self.residual_left: Callable | None = None
        #: per one-parameter model candidate, its simulated screen grid:
        #: (residual of the model it was screened on, [(u, residual), ...])
        self._signatures: dict = {}

    def set_phi(self, comps) -> float:
        """Effective-sample-size factor of the residual from its lag-1 autocorrelation.

        Neighbouring crank windows (and overlapping filter bands) share
        envelope tails, so residual cells are not independent; for an AR(1)
        sequence the variance of a sum is ``(1 + rho) / (1 - rho)`` times the
        independent one. ``rho`` is the residual's correlation between
        adjacent windows (circular), pooled over bands and operating points.
        """
        num = den = 0.0
        for c in comps:
            z = np.asarray(c.z, float)
            num += float(np.sum(z * np.roll(z, 1, axis=1)))
            den += float(np.sum(z * z))
        rho = min(max(num / den if den > 0 else 0.0, 0.0), 0.8)
        self.phi = (1.0 + rho) / (1.0 - rho)
        return self.phi

    def features_of(self, name: str) -> str:
        """Which residual features carry candidate ``name``'s signature ("all" or "scatter")."""
        return getattr(self.p.library[name], "signature_features", "all")

    def res(self, comps, name: str | None = None) -> np.ndarray:
        """Residual vector of ``comps`` on the features of candidate ``name`` (all if None).

        A stochastic candidate (cycle-to-cycle combustion variation) is judged on the
        scatter features only: its effect on the cycle means is one random draw, and
        picking the best of several draws would reward luck.
        """
        if name is not None and self.features_of(name) == "scatter":
            return np.concatenate([c.scatter_vector() for c in comps])
        return self.p.residual(comps)

    def phi_of(self, name: str | None) -> float:
        # the few scatter features (one per band) are treated as independent
        return 1.0 if name is not None and self.features_of(name) == "scatter" else self.phi

    def lr_drop(self, without: FitResult, with_: FitResult, name: str) -> float:
        """Chi-square drop (effective units) that candidate ``name`` gives.

        ``without`` is the model with ``name`` at its "absent" values, simulated
        as its fits are (:meth:`absent`), ``with_`` the model with it; both are
        judged on the candidate's own features and ``phi``. Forward steps and
        backward pruning both decide with it, so a term is pruned exactly when
        it would not have been added to the rest.
        """
        ph = self.phi_of(name)
        r0, r1 = self.res(without.comparisons, name), self.res(with_.comparisons, name)
        return float(r0 @ r0 - r1 @ r1) / ph

    def replication_drop(self, without: FitResult, with_: FitResult, name: str) -> float | None:
        """:meth:`lr_drop` of the same two models on the next block of simulated cycles at
        the fit points; None when ``settings.replicate`` does not ask for it here."""
        mode = self.st.replicate
        if mode == "never" or (mode == "one_fit_point" and len(self.ops) > 1):
            return None
        c0, c1 = self.p.compare_next([without.model, with_.model], self.ops, label=f"replicate {name}")
        r0, r1 = self.res(c0, name), self.res(c1, name)
        return float(r0 @ r0 - r1 @ r1) / self.phi_of(name)

    def lr_threshold(self, k: int, n_tests: int) -> float:
        """Chi-square drop (effective units) a ``k``-parameter addition needs (Bonferroni)."""
        from scipy.stats import chi2 as chi2_dist
        return float(chi2_dist.isf(self.st.alpha / max(int(n_tests), 1), max(int(k), 1)))

    # -- helpers ------------------------------------------------------------
    def _params(self, names):
        return [(n, p) for n in names for p in self.p.library[n].parameters]

    def _model_from_u(self, names, base_model, u):
        """``base_model`` (every term it holds) with the parameters of ``names`` set from ``u``."""
        model = {n: dict(v) for n, v in base_model.items()}
        for n in names:
            model.setdefault(n, {})
        for (n, p), x in zip(self._params(names), u):
            model[n][p.name] = p.from_unit(x)
        return model

    def _u_from_model(self, names, model):
        return np.array([p.to_unit(model[n][p.name]) for n, p in self._params(names)])

    def _result(self, model, comps, jac=None, nfev=0) -> FitResult:
        r = self.p.residual(comps)
        k = sum(self.p.library[n].n_params for n in model) + 1
        return FitResult(model=model, chi2=float(r @ r), n=r.size, k=k, comparisons=comps,
                         jac=jac, nfev=nfev, phi=self.phi)

    def evaluate(self, model: dict, label="") -> FitResult:
        comps = self.p.compare([model], self.ops, label)[0]
        return self._result(model, comps)

    def profiled(self, model: dict, candidate: str) -> list[str]:
        """The filters of ``model`` refitted where ``candidate`` is screened or fitted in it
        (``SelectorSettings.profile_filters``): its one-parameter filters other than the
        candidate, when the candidate is a model term (a filter candidate is itself the fit)."""
        if not self.st.profile_filters or self.p.library[candidate].kind != "model":
            return []
        return [n for n in model if n != candidate and self.p.library[n].kind == "filter"
                and self.p.library[n].n_params == 1]

    def compare_profiled(self, models: list[dict], candidates: list[str],
                         label: str = "") -> list[tuple[dict, list, FitResult | None]]:
        """``(model, comparisons, filter fit)`` of each of ``models`` (``candidates[i]`` the term
        evaluated in ``models[i]``) at the fit points, with the :meth:`profiled` filters refitted
        warm on top of it (no simulation beyond the models' own); the filter fit is None where
        nothing was refitted."""
        comps = self.p.compare(models, self.ops, label)
        out = []
        for m, cand, c in zip(models, candidates, comps):
            names = self.profiled(m, cand)
            if not names:
                out.append((m, c, None))
                continue
            r = self.p.residual(c)
            f = self._fit_ls(names, self._u_from_model(names, m), m, False, f"{label} (filters refitted)")
            out.append((f.model, f.comparisons, f) if f.chi2 < float(r @ r) else (m, c, None))
        return out

    def explained_share(self, without: FitResult, with_: FitResult, remaining: float) -> float:
        """Share of ``remaining`` (located excess chi2) that adding a term removes, from its
        "absent" reference ``without`` to ``with_`` (0 when nothing remains)."""
        if remaining <= 1e-9:
            return 0.0
        return (self.excess_on_mask(without.comparisons) - self.excess_on_mask(with_.comparisons)) / remaining

    def pressure_explained(self, without: FitResult, with_: FitResult, current: FitResult) -> float | None:
        """Share of the mean cylinder-pressure mismatch (peak and its angle, chi2 over its
        expectation) at the fit points that adding a term removes, from its "absent"
        reference ``without`` to ``with_``; None when ``current`` (the model before the
        step) leaves no significant pressure mismatch or there is no pressure."""
        from .locate import pressure_significant
        comps = current.comparisons
        if not {"peak_pressure", "peak_angle"} & set(pressure_significant(comps, self.st.alpha)):
            return None

        def e(cs):
            return sum(float(np.sum(c.pressure_z ** 2)) for c in cs)
        remaining = e(comps) - sum(c.pressure_z.size for c in comps)
        if remaining <= 1e-9:
            return None
        return (e(without.comparisons) - e(with_.comparisons)) / remaining

    def share_passes(self, explained: float, pressure: float | None) -> bool:
        """The ``min_explained`` rule: of the located excess, or of a significant pressure
        mismatch (``pressure``, from :meth:`pressure_explained`) without losing on the
        located excess (``pressure_share``)."""
        m = self.st.min_explained
        return explained >= m or (self.st.pressure_share and pressure is not None
                                  and pressure >= m and explained >= 0.0)

    def excess_on_mask(self, comps) -> float:
        if self.sig_mask is None:
            return float(sum(c.chi2 for c in comps))
        z = np.stack([c.z for c in comps])
        sc = sum(float(np.sum(c.scatter_vector() ** 2) + np.sum(c.pressure_z ** 2)) for c in comps)
        m = self.sig_mask
        return float(np.sum(z[m] ** 2) - m.sum()) + sc

    # -- fitting ------------------------------------------------------------
    def fit(self, names: list[str], start_models: list[dict], label: str = "") -> FitResult:
        """Bounded least squares of the parameters of ``names`` from the best of ``start_models``
        (post-simulation filters only: from each of them, the best end kept)."""
        import time
        t0 = time.perf_counter()
        names = list(names)
        if not names:
            return self.evaluate({}, label)
        new = self.p.library[names[-1]]
        if new.kind == "model" and new.n_params == 1:
            out = self._fit_1d(names, start_models, label)
            self.fit_seconds += time.perf_counter() - t0
            return out
        if new.kind == "filter" and any(self.p.library[n].kind == "model" for n in names[:-1]):
            # a filter on top of model terms: those stay at their warm values (as a
            # one-parameter refit holds the others), so no fit evaluation simulates;
            # backward pruning refits the rest
            names = [n for n in names if self.p.library[n].kind == "filter"]
        starts = [self._u_from_model(names, m) for m in start_models]
        # multiple starts: evaluate them together, refine the best
        res0 = self.p.compare([self._model_from_u(names, m, u) for m, u in zip(start_models, starts)],
                              self.ops, label + " starts")
        chis = [float(np.sum(self.p.residual(c) ** 2)) for c in res0]
        i0 = int(np.argmin(chis))
        has_model = any(self.p.library[n].kind == "model" for n in names)
        # filters only (no simulation): least squares from every start; else from the best
        order = (list(np.argsort(chis)) if not has_model else [i0])
        best_fit = None
        for i in order:
            f = self._fit_ls(names, starts[i], start_models[i], has_model, label)
            if best_fit is None or f.chi2 < best_fit.chi2 - 1e-9:
                best_fit = f
        self.fit_seconds += time.perf_counter() - t0
        return best_fit

    def _fit_ls(self, names, u0, template, has_model: bool, label: str) -> FitResult:
        """Bounded least squares in unit coordinates from ``u0`` (the rest of ``template`` held)."""
        x0 = np.clip(u0, 0.0, 1.0)
        cache: dict = {}

        def batch(xs):
            todo = [x for x in xs if x.tobytes() not in cache]
            if todo:
                comps = self.p.compare([self._model_from_u(names, template, x) for x in todo],
                                       self.ops, label)
                for x, c in zip(todo, comps):
                    cache[x.tobytes()] = self.p.residual(c)
            return [cache[x.tobytes()] for x in xs]

        def fun(x):
            return batch([np.asarray(x, float)])[0]

        kinds = [self.p.library[n].kind for n, _ in self._params(names)]

        def jac(x):
            x = np.asarray(x, float)
            pts = []
            for i in range(x.size):
                h = self.st.fd_step if kinds[i] == "model" else self.st.fd_step_filter
                xi = x.copy()
                xi[i] = x[i] + h if x[i] + h <= 1.0 else x[i] - h
                pts.append(xi)
            rs = batch([x] + pts)
            return np.column_stack([(rs[i + 1] - rs[0]) / (pts[i][i] - x[i]) for i in range(x.size)])

        nfev = self.st.max_nfev_model if has_model else self.st.max_nfev_filter
        ls = least_squares(fun, x0, jac=jac, bounds=(0.0, 1.0), method="trf", max_nfev=nfev,
                           x_scale=1.0, diff_step=None)
        xb = ls.x
        # the optimiser may end on a worse point than one it saw; keep the best seen
        best = min(cache.items(), key=lambda kv: float(kv[1] @ kv[1]))
        if float(best[1] @ best[1]) < float(ls.fun @ ls.fun) - 1e-9:
            xb = np.frombuffer(best[0], dtype=float).copy()
        model = self._model_from_u(names, template, xb)
        comps = self.p.compare([model], self.ops, label)[0]
        J = jac(xb) if xb.size else None
        out = self._result(model, comps, jac=J, nfev=len(cache))
        out.ci95 = self._ci95(names, xb, out)
        return out

    def refit_starts(self, model: dict, step: float = 0.1) -> list[dict]:
        """Starts for refitting ``model`` warm: itself, and when its last term is a
        one-parameter model candidate, a bracket of ``step`` (unit coordinates) either
        side and its "absent" value, so the refit has a profile to take a CI95 from
        (one start alone gives a flat profile: a CI over the whole range)."""
        starts = [model]
        name = list(model)[-1] if model else None
        cand = self.p.library[name] if name else None
        if cand is None or cand.kind != "model" or cand.n_params != 1:
            return starts
        par = cand.parameters[0]
        u0 = par.to_unit(model[name][par.name])
        for u in (u0 - step, u0 + step):
            starts.append({**model, name: {par.name: par.from_unit(min(max(u, 0.0), 1.0))}})
        if par.nominal is not None:
            starts.append({**model, name: {par.name: par.nominal}})
        return starts

    def _fit_1d(self, names, start_models, label) -> FitResult:
        """One model parameter (the last term's), the others held at their warm values.

        Simulations are the cost, so the search runs on a surrogate: the
        residual *vector* is interpolated quadratically through the best
        evaluated point and its neighbours (every start is an evaluation),
        its chi2 minimised on a fine grid, and only that minimum confirmed
        with a real simulation; repeated ``refine_1d`` times or until the
        step is below 0.005 in unit coordinates. The CI95 is the profile
        interval ``chi2 <= chi2_min + 3.84 s^2 phi`` on the same surrogate
        (with ``s^2 = max(1, chi2_min / (n - k))``: misfit widens it), widened
        by :meth:`widen_ci` for the term the forward step adds.
        """
        name = names[-1]
        par = self.p.library[name].parameters[0]
        template = {n: dict(v) for n, v in start_models[0].items()}
        pts: dict = {}

        # the starts' own values (a screen grid point, "absent"), not their rounded unit
        # coordinates mapped back: a value a hair off is another simulation (and, slap
        # being chaotic, another answer) where the screen has already run the exact one
        exact: dict = {}

        refitted: dict = {}      # u -> (the model with its profiled filters refitted, their fit)

        def model_at(u, raw=False):
            if not raw and u in refitted:
                return {n: dict(v) for n, v in refitted[u][0].items()}
            m = {n: dict(v) for n, v in template.items()}
            m.setdefault(name, {})[par.name] = exact.get(u, par.from_unit(u))
            return m

        def run(us, tag):
            us = [round(float(min(max(u, 0.0), 1.0)), 6) for u in us]
            todo = sorted({u for u in us if u not in pts})
            if todo:
                got = self.compare_profiled([model_at(u, raw=True) for u in todo], [name] * len(todo),
                                            f"{label} {tag}")
                for u, (m, c, ff) in zip(todo, got):
                    if ff is not None:
                        refitted[u] = (m, ff)
                    r = self.res(c, name)
                    pts[u] = (r, float(r @ r), c)

        start_us = []
        for m in start_models:
            v = float(m[name][par.name])
            u = round(float(min(max(par.to_unit(v), 0.0), 1.0)), 6)
            exact.setdefault(u, min(max(v, par.lo), par.hi))
            start_us.append(u)
        run(start_us, "starts")
        for _ in range(max(self.st.refine_1d, 0)):
            us = np.array(sorted(pts))
            ub = min(pts, key=lambda u: pts[u][1])
            u_new = self._surrogate_min(us, pts, ub)
            if u_new is None or min(abs(u_new - u) for u in us) < 0.005:
                break
            run([u_new], "confirm")
        ub = min(pts, key=lambda u: pts[u][1])
        r, chi2, comps = pts[ub]
        model = model_at(ub)
        # Jacobian from the surrogate (for the report); the CI comes from the profile
        us = np.array(sorted(pts))
        J = self._surrogate_slope(us, pts, ub)
        out = self._result(model, comps, jac=J[:, None] if J is not None else None, nfev=len(pts))
        phi_keep = self.phi
        self.phi = self.phi_of(name)
        try:
            masked = FitResult(model=model, chi2=chi2, n=r.size, k=out.k, comparisons=comps,
                               phi=self.phi)
            lo, hi = self._profile_ci(us, pts, ub, masked)
        finally:
            self.phi = phi_keep
        ci = {n: {} for n in model}
        for n, vals in model.items():
            for p_ in self.p.library[n].parameters:
                ci[n][p_.name] = [vals[p_.name], vals[p_.name]]
        ci[name][par.name] = [par.from_unit(lo), par.from_unit(hi)]
        if ub in refitted:       # the refitted filters' own intervals (the new term held)
            ci.update({n: v for n, v in refitted[ub][1].ci95.items() if n != name})
            out.refitted_filters = self.profiled(model, name)
        out.ci95 = ci
        out.profile = {"u": [float(u) for u in us], "chi2": [pts[u][1] for u in us],
                       "roughness_chi2": 0.0,
                       "values": [par.from_unit(u) for u in us]}
        out.profile_state = _ProfileState(name, par, pts, run, ub, masked, refitted, model_at)
        return out

    @staticmethod
    def _held_ci(cur: FitResult, f: FitResult, name: str) -> dict:
        """CI95 of ``f``, a one-parameter fit of ``name`` on top of ``cur``: the intervals of
        ``cur`` for the terms it held, the fit's own for ``name`` and the filters refitted."""
        return {**{n: v for n, v in cur.ci95.items() if n in f.model},
                **{n: f.ci95[n] for n in f.refitted_filters if f.ci95.get(n)},
                name: f.ci95.get(name, {})}

    def refit_under(self, cur: FitResult, added: str) -> FitResult:
        """``cur`` with each of its one-parameter model terms refitted now that the
        one-parameter filter ``added`` is in it (``SelectorSettings.refit_under_filters``).

        A filter fitted on top of a model term holds that term where it was fitted without
        the filter; where both move the same cells the term keeps the filter's share. Each
        term is refitted as a one-parameter fit from a bracket around its value (its CI95
        widened by the roughness, as the forward step's), the filters refitted warm at every
        point (:meth:`profiled`), and the refit kept when its chi2 is lower. The term order
        of the model is kept. Returns ``cur`` itself when nothing applies or improves.
        """
        cand = self.p.library[added]
        if not (self.st.refit_under_filters and self.st.profile_filters
                and cand.kind == "filter" and cand.n_params == 1):
            return cur
        for name in [n for n in cur.model if self.p.library[n].kind == "model"
                     and self.p.library[n].n_params == 1]:
            order = [n for n in cur.model if n != name] + [name]
            model = {n: dict(cur.model[n]) for n in order}
            self.progress(f"  refitting {name} under {added}")
            f = self.fit(order, self.refit_starts(model), label=f"refit {name} under {added}")
            self.widen_ci(f, name)
            better = f.chi2 < cur.chi2 - 1e-9
            self.history.append({"step": "refit-under", "candidate": name, "under": added,
                                 "model": list(cur.model), "chi2": f.chi2, "bic": f.bic,
                                 "chi2_before": cur.chi2, "kept": bool(better), "values": f.model})
            if not better:
                continue
            self.progress(f"  {name} refitted under {added}: "
                          + ", ".join(f"{n} {v:.4g}" for n, v in f.model[name].items())
                          + f" (was {', '.join(f'{v:.4g}' for v in cur.model[name].values())}); "
                          f"chi2 {cur.chi2:.1f} -> {f.chi2:.1f}")
            f.ci95 = self._held_ci(cur, f, name)
            f.model = {n: f.model[n] for n in cur.model}
            ev = getattr(self, "evidence", {}).get(name)
            if ev is not None:        # report.json: what the refit moved, and from where
                ev["refitted_under"] = {"filter": added, "chi2_before": float(cur.chi2),
                                        "chi2_after": float(f.chi2),
                                        **{f"{p}_before": float(v) for p, v in cur.model[name].items()}}
            cur = f
        return cur

    def widen_ci(self, f: FitResult, name: str) -> float:
        """Widen the profile CI95 of ``name`` in ``f`` (a one-parameter fit) by the
        objective's roughness; returns that roughness (chi2 units; 0 when not measured).

        One-cycle slap runs are chaotic in their parameters: chi2 a hair either side
        of the best point can differ by far more than the 3.84 the profile interval
        allows (pin offset, benchmark trial 1: 264 at 0.742 mm, 452 at 0.764 mm), so
        that interval missed the true value half the time. Two runs ``roughness_step``
        either side of the best point measure the spread ``s_r``; a difference of two
        such values is uncertain by ``sqrt(2) s_r``, so ``1.96 sqrt(2) s_r`` joins the
        threshold. Run for the term being added only (two simulations per fit point).
        """
        state = f.profile_state
        d = float(self.st.roughness_step)
        if state is None or d <= 0 or state.name != name:
            return 0.0
        par, pts, run, ub, masked = state.par, state.pts, state.run, state.ub, state.masked
        run([ub - d, ub + d], "roughness")
        near = [pts[u][1] for u in pts if abs(u - ub) <= d * 1.001]
        rough = float(np.std(near, ddof=1)) if len(near) >= 2 else 0.0
        us = np.array(sorted(pts))
        phi_keep = self.phi
        self.phi = self.phi_of(name)
        try:
            lo, hi = self._profile_ci(us, pts, ub, masked, rough)
        finally:
            self.phi = phi_keep
        us_s = self._smoothed(f, state, us, d)
        if us_s is not None:
            us = np.array(sorted(pts))
            lo, hi = min(lo, us_s), max(hi, us_s)
        f.ci95.setdefault(name, {})[par.name] = [par.from_unit(lo), par.from_unit(hi)]
        f.profile = {"u": [float(u) for u in us], "chi2": [pts[u][1] for u in us],
                     "roughness_chi2": rough, "values": [par.from_unit(u) for u in us],
                     "estimate": "lowest point" if us_s is None else "smoothed minimum",
                     "best_u": float(state.ub if us_s is None else us_s)}
        return rough

    def _smoothed(self, f: FitResult, state: "_ProfileState", us, d: float):
        """Move a one-parameter fit to its profile's smoothed minimum (simulated there);
        returns that unit coordinate, or None when it stays at the lowest point."""
        bw = float(self.st.smooth_bandwidth)
        if bw <= 0:
            return None
        from .profile import smoothed_minimum
        u_s = smoothed_minimum(us, [state.pts[u][1] for u in us], bw)
        if u_s is None or abs(u_s - state.ub) <= d * 1.001:
            return None
        u_s = round(float(u_s), 6)
        state.run([u_s], "smoothed minimum")
        comps = state.pts[u_s][2]
        if state.refitted and state.model_at is not None:   # as evaluated there (filters refitted)
            f.model = state.model_at(u_s)
        else:
            f.model = {n: dict(v) for n, v in f.model.items()}
            f.model[state.name][state.par.name] = state.par.from_unit(u_s)
        if u_s in state.refitted:          # the refitted filters' intervals there
            f.ci95.update({n: v for n, v in state.refitted[u_s][1].ci95.items() if n != state.name})
        new = self._result(f.model, comps, jac=f.jac, nfev=f.nfev + 1)
        f.chi2, f.n, f.comparisons, f.nfev = new.chi2, new.n, new.comparisons, new.nfev
        return u_s

    @staticmethod
    def _neighbours(us, ub):
        i = int(np.searchsorted(us, ub))
        if us.size < 3:
            return None
        i = min(max(i, 1), us.size - 2)
        return us[i - 1:i + 2]

    def _quad(self, us, pts, ub):
        """(u0, u1, u2) and the quadratic surrogate r(u) through them."""
        tri = self._neighbours(us, ub)
        if tri is None:
            return None, None
        R = [pts[u][0] for u in tri]

        def r_at(u):
            u = np.atleast_1d(u)[:, None]
            l0 = (u - tri[1]) * (u - tri[2]) / ((tri[0] - tri[1]) * (tri[0] - tri[2]))
            l1 = (u - tri[0]) * (u - tri[2]) / ((tri[1] - tri[0]) * (tri[1] - tri[2]))
            l2 = (u - tri[0]) * (u - tri[1]) / ((tri[2] - tri[0]) * (tri[2] - tri[1]))
            return l0 * R[0] + l1 * R[1] + l2 * R[2]
        return tri, r_at

    def _surrogate_min(self, us, pts, ub):
        tri, r_at = self._quad(us, pts, ub)
        if tri is None:
            return None
        # search between the outer neighbours of the best point, never past them
        grid = np.linspace(tri[0], tri[2], 241)
        chi = np.sum(r_at(grid) ** 2, axis=1)
        return float(grid[int(np.argmin(chi))])

    def _surrogate_slope(self, us, pts, ub):
        tri, r_at = self._quad(us, pts, ub)
        if tri is None:
            return None
        h = 1e-4
        return (r_at(ub + h)[0] - r_at(ub - h)[0]) / (2 * h)

    def _profile_ci(self, us, pts, ub, res: FitResult, roughness: float = 0.0):
        """Unit-coordinate profile CI95 around ``ub`` (surrogate near the minimum,
        linear interpolation of the evaluated chi2 farther out).

        ``roughness``: standard deviation of chi2 between runs a hair apart (the
        objective's own noise); a difference of two such values is uncertain by
        ``sqrt(2)`` times it, so ``1.96 sqrt(2) roughness`` is added to the threshold.
        """
        s2 = max(1.0, res.chi2 / self.phi / max(res.n / self.phi - res.k, 1.0))
        limit = res.chi2 + 3.84 * s2 * self.phi + 1.96 * math.sqrt(2.0) * roughness
        tri, r_at = self._quad(us, pts, ub)
        grid = np.linspace(0.0, 1.0, 2001)
        chi = np.interp(grid, us, [pts[u][1] for u in us])
        if tri is not None:
            m = (grid >= tri[0]) & (grid <= tri[2])
            chi[m] = np.minimum(np.sum(r_at(grid[m]) ** 2, axis=1), np.maximum(chi[m], res.chi2))
        k = int(np.argmin(np.abs(grid - ub)))
        a = b = k
        while a > 0 and chi[a - 1] <= limit:
            a -= 1
        while b < grid.size - 1 and chi[b + 1] <= limit:
            b += 1
        lo, hi = float(grid[a]), float(grid[b])
        # a chaotic objective can have another valley, apart from the best point's, that
        # the data do not rule out: every evaluated point under the limit stays inside
        inside = [float(u) for u in us if pts[u][1] <= limit]
        return min([lo] + inside), max([hi] + inside)

    def _ci95(self, names, u, res: FitResult) -> dict:
        if res.jac is None or res.jac.size == 0:
            return {}
        J = res.jac
        p = J.shape[1]
        s2 = max(1.0, res.chi2 / self.phi / max(res.n / self.phi - p - 1, 1))
        cov = np.linalg.pinv(J.T @ J) * s2 * self.phi
        out: dict = {}
        for i, (n, par) in enumerate(self._params(names)):
            d = 1.96 * math.sqrt(max(cov[i, i], 0.0))
            lo, hi = par.from_unit(u[i] - d), par.from_unit(u[i] + d)
            out.setdefault(n, {})[par.name] = [lo, hi]
        return out

    # -- screening ----------------------------------------------------------
    def _filter_grid(self, cand, current: dict):
        """Grid of trial values for a filter candidate (frequency x damping x coupling)."""
        pars = {p.name: p for p in cand.parameters}
        freqs = self._filter_freqs(cand)
        damps = [pars["damping_ratio"].from_unit(0.3), pars["damping_ratio"].from_unit(0.75)]
        grid = []
        for f in freqs:
            for d in damps:
                if "coupling" in pars:
                    for g in (-0.6, 1.5, 5.0):
                        grid.append({"frequency_hz": float(f), "damping_ratio": float(d), "coupling": g})
                else:
                    grid.append({"frequency_hz": float(f), "damping_ratio": float(d)})
        return grid

    def _filter_local(self, cand, g: dict) -> list[dict]:
        """A finer grid around filter screen point ``g``: frequency within half a coarse
        step either side (5 points), damping a sixth of its unit range either side, the
        coupling scaled by 0.6 and 1.6 (kept within bounds). The coarse grid's 10 %
        frequency steps are wider than a light mode's half-power band (2 zeta: 2.7 % at
        zeta 0.0135), so its best point can sit on the flank of a narrow resonance
        (benchmark seed 3 trial 4: screen score 7.7 against the true mode's 13.7)."""
        pars = {p.name: p for p in cand.parameters}
        fs = self._filter_freqs(cand)
        step = (fs[-1] / fs[0]) ** (0.5 / max(fs.size - 1, 1))     # half a coarse step
        freqs = [g["frequency_hz"] * step ** t for t in (-1.0, -0.5, 0.0, 0.5, 1.0)]
        dz = pars["damping_ratio"]
        ud = dz.to_unit(g["damping_ratio"])
        damps = sorted({dz.from_unit(min(max(ud + d, 0.0), 1.0)) for d in (-1 / 6, 1 / 6)}
                       | {g["damping_ratio"]})
        if "coupling" in pars:
            cp = pars["coupling"]
            coups = sorted({min(max(g["coupling"] * m, cp.lo), cp.hi) for m in (0.6, 1.0, 1.6)})
        else:
            coups = [None]
        fr = pars["frequency_hz"]
        out = []
        for f in freqs:
            f = min(max(f, fr.lo), fr.hi)
            for d in damps:
                for c in coups:
                    v = {"frequency_hz": float(f), "damping_ratio": float(d)}
                    if c is not None:
                        v["coupling"] = float(c)
                    if v != g:
                        out.append(v)
        return out

    def _filter_freqs(self, cand) -> np.ndarray:
        """The coarse grid's frequencies (Hz): log-spaced over the bands, within bounds."""
        fr = {p.name: p for p in cand.parameters}["frequency_hz"]
        bands = self.p.rec_features[0].bands_hz
        fmax = min(fr.hi, float(bands[-1][1]))
        fmin = max(fr.lo, float(bands[0][0]))
        return np.geomspace(fmin, fmax, self.st.filter_grid)

    def _grid_row(self, current: FitResult, name: str, pts: list, store: bool = True) -> dict:
        """Screen row of a one-parameter model candidate from ``pts`` = [(u, residual), ...]
        (``store``: keep them as the candidate's signature for later superposed screens)."""
        r_ref = self.res(self.absent(current, name).comparisons, name)
        if store:
            self._signatures[name] = (r_ref, list(pts))
        chi_ref = float(r_ref @ r_ref)
        pts = sorted(pts, key=lambda t: t[0])
        chis = [float(r @ r) for _, r in pts]
        i = int(np.argmin(chis))
        sgn = pts[i][1] - r_ref
        corr = -float(r_ref @ sgn) / math.sqrt(max(float(sgn @ sgn) * chi_ref, 1e-300))
        par = self.p.library[name].parameters[0]
        starts = [{par.name: par.from_unit(u)} for u, _ in pts]
        return {"candidate": name, "score": (chi_ref - chis[i]) * self.phi / self.phi_of(name),
                "start": starts[i], "starts": starts, "method": "grid", "correlation": corr,
                "features": self.features_of(name), "grid": pts}

    def _refine(self, current: FitResult, rows: list[dict]) -> list[dict]:
        """The grid of the ``shortlist`` best one-parameter model candidates, ``refine_grid``
        times finer (odd: it holds the coarse points), then the rows re-sorted.

        A response can have a basin narrower than the coarse spacing (pin offset: chi2 308
        at the true 1.1 mm, 638-1000 within 0.3 mm of it); refining only the candidates
        the fit will consider costs (m - 1) n simulations each instead of for all.
        """
        m = int(self.st.refine_grid)
        if m <= 1:
            return rows
        n = self.st.screen_grid * m
        fine = (np.arange(n) + 0.5) / n
        top = [r for r in rows if r.get("grid") is not None and r["method"] == "grid"
               and self.p.library[r["candidate"]].kind == "model"][:self.st.shortlist]
        models, meta = [], []
        for r in top:
            name = r["candidate"]
            par = self.p.library[name].parameters[0]
            have = [u for u, _ in r["grid"]]
            for u in fine:
                if min(abs(u - h) for h in have) > 1e-9:
                    models.append({**current.model, name: {par.name: par.from_unit(float(u))}})
                    meta.append((r, float(u)))
        if not models:
            return rows
        got = self.compare_profiled(models, [r["candidate"] for r, _ in meta],
                                    "sensitivities (refined grid)")
        extra: dict = {}
        for (r, u), (_, c, _) in zip(meta, got):
            extra.setdefault(r["candidate"], []).append((u, self.res(c, r["candidate"])))
        out = [self._grid_row(current, r["candidate"], r["grid"] + extra[r["candidate"]],
                              store=not self.profiled(current.model, r["candidate"]))
               if r["candidate"] in extra else r for r in rows]
        out.sort(key=lambda r: -r["score"])
        return out

    def screen(self, current: FitResult, exclude: set) -> list[dict]:
        """Score each candidate not in the model; best first."""
        import time
        t0 = time.perf_counter()
        ops_keep = self.ops
        try:
            if self.screen_ops and list(self.screen_ops) != list(self.ops):
                # screening (a grid per candidate) runs at fewer operating points than the
                # fit: at nine points it would otherwise be most of the cost
                self.ops = list(self.screen_ops)
                current = self.evaluate(current.model, "screen reference")
            rows = self._screen(current, exclude)
            rows = self._refine(current, rows)
            for r in rows:
                r.pop("grid", None)
            self.screens.append([{k: v for k, v in r.items() if k in ("candidate", "score", "method",
                                                                       "correlation")} for r in rows])
            return rows
        finally:
            self.ops = ops_keep
            self.screen_seconds += time.perf_counter() - t0

    def _screen(self, current: FitResult, exclude: set) -> list[dict]:
        r0 = r0_all = self.p.residual(current.comparisons)
        chi0 = chi0_all = float(r0 @ r0)
        rows = []
        probes_models, probe_meta = [], []
        grid_models = []
        for name, cand in self.p.library.items():
            if name in exclude or name in current.model:
                continue
            if cand.kind == "filter" and _resonance(cand):
                grid = self._filter_grid(cand, current.model)
                models = [{**current.model, name: g} for g in grid]
                comps = self.p.compare(models, self.ops, f"screen {name}")
                chis = [float(np.sum(self.p.residual(c) ** 2)) for c in comps]
                # the starts are distinct on the coarse grid; refining moves each to the best
                # point of its own local grid (so they stay apart)
                seeds = _distinct_best(grid, chis, self.st.filter_starts)
                starts = [(chis[grid.index(b)], b) for b in seeds]
                if self.st.filter_refine:
                    local = [(k, g) for k, b in enumerate(seeds) for g in self._filter_local(cand, b)]
                    lcomps = self.p.compare([{**current.model, name: g} for _, g in local], self.ops,
                                            f"screen {name} (refined)")
                    for (k, g), c in zip(local, lcomps):
                        c2 = float(np.sum(self.p.residual(c) ** 2))
                        if c2 < starts[k][0]:
                            starts[k] = (c2, g)
                best_chi, best = min(starts, key=lambda t: t[0])
                rows.append({"candidate": name, "score": chi0_all - best_chi, "start": best,
                             "starts": [g for _, g in sorted(starts, key=lambda t: t[0])],
                             "method": "grid"})
            elif cand.n_params == 1 and self.st.screen_grid > 0:
                # a model of filters only gives the first screen's simulations exactly, so the
                # grid is run again (no simulation) where those filters are refitted at it
                exact = bool(self.profiled(current.model, name)) and all(
                    self.p.library[n].kind == "filter" for n in current.model)
                if current.model and self.st.rescreen == "superpose" and name in self._signatures \
                        and cand.kind == "model" and not exact:   # a filter's grid simulates nothing
                    rows.append(self._superposed_row(current, name))
                else:
                    grid_models.append((name, cand))
            else:
                for par in cand.parameters:
                    base = {p.name: (p.nominal if p.nominal is not None else p.start_value)
                            for p in cand.parameters}
                    u0 = par.to_unit(base[par.name])
                    if self.st.two_sided_probes:
                        signs = (+1, -1)
                    else:   # one probe; the linear signature also predicts the other side
                        signs = (+1,) if u0 + self.st.probe <= 1.0 else (-1,)
                    for sgn in signs:
                        u1 = u0 + sgn * self.st.probe
                        if not 0.0 <= u1 <= 1.0:
                            continue
                        vals = dict(base)
                        vals[par.name] = par.from_unit(u1)
                        probes_models.append({**current.model, name: vals})
                        probe_meta.append((name, par, base, u0, u1))
        if grid_models:
            # one-parameter model physics: its response over an even grid of the bounds
            # (slap is not linear in clearance or friction; a single small probe can miss
            # a candidate whose effect only grows past it). One simulation per point and
            # operating point, all reused as the starts of the fit.
            models, meta = [], []
            for name, cand in grid_models:
                par = cand.parameters[0]
                n = self.st.screen_grid if cand.kind == "model" else max(self.st.filter_grid_1d, 1)
                for u in (np.arange(n) + 0.5) / n:
                    models.append({**current.model, name: {par.name: par.from_unit(float(u))}})
                    meta.append((name, par, float(u)))
            got = self.compare_profiled(models, [m[0] for m in meta], "sensitivities")
            by: dict = {}
            for (name, par, u), (_, c, _) in zip(meta, got):
                by.setdefault(name, []).append((u, self.res(c, name)))
            for name, cand in grid_models:
                # a grid with refitted filters is not the candidate's own signature (kept
                # for the superposed screens of later steps)
                rows.append(self._grid_row(current, name, by[name],
                                           store=not self.profiled(current.model, name)))
        if probes_models:
            comps = self.p.compare(probes_models, self.ops, "sensitivities")
            best: dict = {}
            for (name, par, base, u0, u1), c in zip(probe_meta, comps):
                r1 = self.p.residual(c)
                r0 = r0_all
                if self.p.cycles_for({name: base}) != self.p.cycles_for({}):
                    # a candidate simulated over more cycles is compared with the current
                    # model over as many (else averaging alone would look like a signature)
                    r0 = self.p.residual(self.absent(current, name).comparisons)
                chi0 = float(r0 @ r0)
                s = r1 - r0                       # secant signature of this probe
                ss = float(s @ s)
                chi1 = float(r1 @ r1)
                alpha = -float(r0 @ s) / ss if ss > 0 else 0.0
                # the signature predicts the best step alpha*(u1-u0), kept within bounds
                d = u1 - u0
                lo_a, hi_a = sorted(((0.0 - u0) / d, (1.0 - u0) / d))
                if self.st.two_sided_probes:
                    lo_a = 0.0
                a = min(max(alpha, lo_a), hi_a)
                pred = chi0 - float(np.sum((r0 + a * s) ** 2))
                corr = -float(r0 @ s) / math.sqrt(max(ss * chi0, 1e-300))
                score = max(pred, chi0 - chi1)
                starts = [dict(base, **{par.name: par.from_unit(u1 if a >= 0 else u0 - d)})]
                if abs(a - 1.0) > 0.2 and abs(a + 1.0) > 0.2:
                    starts.append(dict(base, **{par.name: par.from_unit(u0 + a * d)}))
                row = {"candidate": name, "score": score, "start": starts[0], "starts": starts,
                       "method": "probe", "correlation": corr, "probe_chi2_drop": chi0 - chi1}
                if name not in best or score > best[name]["score"]:
                    if name in best:   # keep the other direction's starts as extra starts
                        row["starts"] = row["starts"] + best[name]["starts"]
                    best[name] = row
                else:
                    best[name]["starts"] = best[name]["starts"] + starts
            rows.extend(best.values())
        rows.sort(key=lambda r: -r["score"])
        return rows

    def _superposed_row(self, current: FitResult, name: str) -> dict:
        """Screen row of ``name`` on ``current`` from its first screen's grid: each grid
        point's residual change (against the model it was screened on) added to the current
        residual. Exact for effects that add; a ranking otherwise, which the fit (simulated)
        then checks."""
        r0, pts0 = self._signatures[name]
        r_cur = self.res(self.absent(current, name).comparisons, name)
        if r_cur.size != r0.size:
            raise ValueError(f"superposed screen of {name}: residual sizes differ")
        row = self._grid_row(current, name, [(u, r_cur + (r - r0)) for u, r in pts0], store=False)
        row["method"] = "superposed"
        return row

    def absent(self, current: FitResult, name: str) -> FitResult:
        """``current`` with candidate ``name`` at its "absent" values, simulated as the
        candidate's fits are (same cycles): the reference of its likelihood-ratio test."""
        cand = self.p.library[name]
        if any(p.nominal is None for p in cand.parameters) or \
                self.p.cycles_for({name: cand.nominal_values()}) == self.p.cycles_for({}):
            return current
        # the filters refitted there too, as at the candidate's own points (same footing)
        m, comps, _ = self.compare_profiled([{**current.model, name: cand.nominal_values()}], [name],
                                            f"{name} absent")[0]
        return self._result(m, comps)

    def _screen_drop(self, cur: FitResult, f: FitResult, name: str) -> float:
        """Effective chi2 drop fit ``f`` (adding ``name``) reaches at the screening points,
        on the scale of the screen's scores divided by ``phi``."""
        k = len(self.screen_ops) or len(self.ops)
        r0 = self.res(self.absent(cur, name).comparisons[:k], name)
        r1 = self.res(f.comparisons[:k], name)
        return float(r0 @ r0 - r1 @ r1) / self.phi_of(name)

    def _ci_excludes_nominal(self, f: FitResult, name: str) -> bool:
        """True unless some parameter's CI95 holds the value meaning "absent" for all
        of the candidate's parameters (then the data cannot tell it from absent)."""
        cand = self.p.library[name]
        ci = f.ci95.get(name, {})
        inside = []
        for par in cand.parameters:
            if par.nominal is None or par.name not in ci:
                return True
            lo, hi = ci[par.name]
            inside.append(lo <= par.nominal <= hi)
        return not all(inside)

    # -- selection ----------------------------------------------------------
    def select(self, base: FitResult | None = None) -> FitResult:
        st = self.st
        cur = base or self.evaluate({}, "base model")
        self.history.append({"step": "start", "model": [], "chi2": cur.chi2, "bic": cur.bic})
        rejected: set = set()
        while len(cur.model) < st.max_terms:
            if cur.model and self.residual_left is not None and not self.residual_left(cur.comparisons):
                # what the terms so far leave is at the noise floor: a further screen (a grid per
                # candidate) could only fit noise, and would cost most of a run's simulations
                self.progress("  nothing significant left at the fit points: no further term")
                self.history.append({"step": "stop", "model": list(cur.model), "chi2": cur.chi2,
                                     "bic": cur.bic, "reason": "no significant mismatch left"})
                break
            rows = self.screen(cur, rejected)
            n_tests = max(len(rows), 1)
            # the screen sees a coarse grid of a response that can be sharp (pin offset,
            # clearance): any candidate that improves on it at all may be shortlisted; the
            # fit must then pass the full likelihood-ratio test. ``shortlist`` bounds the
            # fits that need simulations; post-simulation filters cost none, so every one
            # whose screen passes half the test's threshold is fitted.
            models_ok = [r for r in rows if self.p.library[r["candidate"]].kind == "model"
                         and r["score"] > 0]
            short = models_ok[:st.shortlist]
            short += [r for r in rows if self.p.library[r["candidate"]].kind == "filter" and
                      r["score"] / self.phi >
                      0.5 * self.lr_threshold(self.p.library[r["candidate"]].n_params, n_tests)]
            if not short:
                self.progress("  no candidate's signature matches the remaining residual")
                break
            fits = []
            best_drop = 0.0        # effective chi2 drop of the best model fit at the screening points
            for r in short:
                name = r["candidate"]
                cand = self.p.library[name]
                if cand.kind == "model" and best_drop > 0 and \
                        r["score"] / self.phi < st.fit_score_ratio * best_drop:
                    self.progress(f"  not fitting {name}: screen score {r['score']:.1f} is under "
                                  f"{st.fit_score_ratio:g} x the drop a fit already reached")
                    self.history.append({"step": "skip", "candidate": name, "score": r["score"],
                                         "best_drop": best_drop * self.phi})
                    continue
                self.progress(f"  fitting {' + '.join(list(cur.model) + [name])} "
                              f"(screen score {r['score']:.1f})")
                rs = r["starts"]
                # start from the bracket around the best screen point only: for a model
                # candidate when the other fit points have not seen its grid (or no point has
                # seen it on the current model); for a one-parameter filter always (its
                # screen grid is fine)
                unseen = r.get("method") == "superposed" or (
                    r.get("method") == "grid" and list(self.screen_ops) != list(self.ops))
                if len(rs) > 3 and ((cand.kind == "model" and unseen) or
                                    (cand.kind == "filter" and cand.n_params == 1)):
                    i = min(max(rs.index(r["start"]), 1), len(rs) - 2)
                    rs = rs[i - 1:i + 2]
                starts = [{**cur.model, name: s} for s in rs]
                if cand.kind == "model" and cand.n_params == 1 and st.grid_starts > 1 \
                        and r.get("method") not in ("grid", "superposed"):
                    # multiple starts over the whole range: slap responses are not smooth
                    # in every parameter, and a local refit can stop at a side minimum
                    par = cand.parameters[0]
                    for u in np.linspace(0.0, 1.0, st.grid_starts + 2)[1:-1]:
                        starts.append({**cur.model, name: {par.name: par.from_unit(u)}})
                if cand.kind == "model" and cand.n_params == 1 and cand.parameters[0].nominal is not None:
                    # "absent" is a point of the profile (the current model: no new simulation)
                    starts.append({**cur.model, name: {cand.parameters[0].name: cand.parameters[0].nominal}})
                f = self.fit(list(cur.model) + [name], starts, label=f"fit {name}")
                fits.append((f, name))
                if cand.kind == "model":
                    best_drop = max(best_drop, self._screen_drop(cur, f, name))
                self.history.append({"step": "try", "model": list(f.model), "chi2": f.chi2,
                                     "bic": f.bic, "values": f.model})
            # each fit against its own "absent" reference (same cycles); the largest
            # effective BIC gain wins
            scored = []
            for f_, name_ in fits:
                ref_ = self.absent(cur, name_)
                drop_ = self.lr_drop(ref_, f_, name_)
                k_ = self.p.library[name_].n_params
                n_ = self.res(f_.comparisons, name_).size / self.phi_of(name_)
                scored.append((-drop_ + k_ * math.log(max(n_, 2.0)), f_, name_, ref_, drop_))
            pick = prefer_simpler([(t[0], self.p.library[t[2]].n_params) for t in scored], st.bic_tie)
            tied = [(t[2], t[0] - scored[pick][0]) for i, t in enumerate(scored)
                    if i != pick and t[0] <= min(u[0] for u in scored) + st.bic_tie]
            if tied:
                self.history.append({"step": "tie", "candidate": scored[pick][2],
                                     "tied": [n for n, _ in tied], "delta_bic": [float(d) for _, d in tied]})
            # the preferred fit first, then the others by effective BIC: the first that passes
            # every test is added. Candidates are judged on their own features (a stochastic
            # one on the scatter only), so the best BIC can belong to one that explains none
            # of the located excess while another explains it (combustion COV 0.18, seed 11
            # trial 9: contact stiffness by 1.9, explaining 0 %). The LR threshold is already
            # Bonferroni over every candidate, so testing them in turn does not loosen it
            order = [pick] + sorted((i for i in range(len(scored)) if i != pick), key=lambda i: scored[i][0])
            # of what is still unexplained: the first term is judged against the whole
            # located excess, a second one against what the first left (nothing left: 0)
            remaining = self.excess_on_mask(cur.comparisons)
            ok = False
            for i in order:
                d_bic, f, name, ref, drop = scored[i]
                thr = self.lr_threshold(self.p.library[name].n_params, n_tests)
                explained_p = None
                if drop < thr or d_bic >= -st.bic_margin:
                    verdicts = (False, None, 0.0)
                else:
                    self.widen_ci(f, name)
                    excludes = self._ci_excludes_nominal(f, name)
                    explained = self.explained_share(ref, f, remaining)
                    explained_p = self.pressure_explained(ref, f, cur)
                    verdicts = (self.share_passes(explained, explained_p)
                                and excludes, excludes, explained)
                ok, excludes, explained = verdicts
                rep = rep_thr = None
                if ok:
                    rep = self.replication_drop(ref, f, name)
                    rep_thr = self.lr_threshold(self.p.library[name].n_params, 1)
                    ok = rep is None or rep >= rep_thr
                self.history.append({"step": "add" if ok else "reject", "model": list(f.model),
                                     "chi2": f.chi2, "bic": f.bic, "explained": explained,
                                     **({} if explained_p is None else
                                        {"explained_pressure": explained_p}),
                                     "lr_drop": drop, "lr_threshold": thr, "candidate": name,
                                     **({} if rep is None else {"replication_drop": rep,
                                                                "replication_threshold": rep_thr})})
                if ok:
                    break
                self.progress(f"  addition {name} does not pass (LR drop {drop:.1f} vs "
                              f"{thr:.1f}, dBIC {d_bic:.1f}, explains {explained:.0%} "
                              f"of the located excess"
                              + ("" if explained_p is None else
                                 f" and {explained_p:.0%} of the pressure mismatch")
                              + f", CI95 excludes 'absent': {excludes}"
                              + (f", on the next simulated cycles {rep:.1f} vs {rep_thr:.1f}"
                                 if rep is not None else "") + ")")
            if not ok:
                break
            if name != scored[pick][2]:
                tied = []        # added as the first that passes, not by the tie
            self.progress(f"  added {name}: LR drop {drop:.1f} (threshold {thr:.1f}), "
                          + (f"{rep:.1f} on the next simulated cycles ({rep_thr:.1f}), " if rep is not None else "")
                          + f"BIC {cur.bic:.1f} -> {f.bic:.1f}")
            f.evidence_step = {"delta_bic": d_bic, "explained": explained,
                               **({} if explained_p is None else
                                  {"explained_pressure": explained_p}),
                               "tied_with": {n: float(d) for n, d in tied},
                               "lr_chi2_drop": drop, "lr_threshold": thr,
                               **({} if rep is None else {"replication_lr_drop": rep,
                                                          "replication_threshold": rep_thr}),
                               "tests": n_tests, "chi2_inflation_phi": self.phi,
                               "screen_score": next(r["score"] for r in short if r["candidate"] == name)}
            # a one-parameter refit holds the earlier terms fixed: keep their intervals
            # (filters refitted on top of it keep the intervals of that refit)
            f.ci95 = self._held_ci(cur, f, name)
            cur = f
            cur_evidence = getattr(self, "evidence", {})
            cur_evidence[name] = f.evidence_step
            self.evidence = cur_evidence
            cur = self.refit_under(cur, name)
        # backward pruning with warm starts: the rest refitted without the term, then the
        # forward step's test (same reference, features, phi and Bonferroni count) on it.
        # The rest is refitted even when it is the model the last term was added to: on a
        # chaotic profile the warm refit can find a lower point, and then the term may go
        # (a block mode added after a pin offset was pruned so, main job --update-model,
        # session 11); reusing the forward fit saves ~15 simulations at nine points
        changed = True
        while changed and len(cur.model) > 1:
            changed = False
            for name in list(cur.model):
                rest = {n: v for n, v in cur.model.items() if n != name}
                f = self.fit(list(rest), self.refit_starts(rest), label=f"prune {name}")
                drop = self.lr_drop(self.absent(f, name), cur, name)
                n_tests = getattr(self, "evidence", {}).get(name, {}).get("tests", len(self.p.library))
                thr = self.lr_threshold(self.p.library[name].n_params, n_tests)
                self.history.append({"step": "prune-try", "model": list(rest), "chi2": f.chi2,
                                     "bic": f.bic, "candidate": name, "lr_drop": drop,
                                     "lr_threshold": thr})
                if drop < thr and self.p.library[name].kind == "filter" and f.chi2 < cur.chi2:
                    # the rest refitted beats the model it was added to: a filter is then
                    # refitted on top of the better rest (no simulation) before it is judged
                    g = self.fit(list(rest) + [name], [{**f.model, name: cur.model[name]}],
                                 label=f"refit {name} on the refitted rest")
                    g_drop = self.lr_drop(self.absent(f, name), g, name)
                    self.history.append({"step": "prune-refit", "model": list(g.model), "chi2": g.chi2,
                                         "bic": g.bic, "candidate": name, "lr_drop": g_drop,
                                         "lr_threshold": thr, "values": g.model})
                    if g_drop >= thr and g.chi2 < cur.chi2:
                        self.progress(f"  kept {name} on the refitted rest: LR drop {g_drop:.1f} "
                                      f">= {thr:.1f}; BIC {cur.bic:.1f} -> {g.bic:.1f}")
                        g.ci95 = {**f.ci95, **{k: v for k, v in g.ci95.items() if k == name}}
                        cur = g
                        changed = True
                        break
                if drop < thr:
                    self.progress(f"  pruned {name}: LR drop {drop:.1f} < {thr:.1f} once the rest "
                                  f"is refitted; BIC {cur.bic:.1f} -> {f.bic:.1f}")
                    self.history.append({"step": "prune", "candidate": name, "bic": f.bic})
                    getattr(self, "evidence", {}).pop(name, None)
                    cur = f
                    changed = True
                    break
        return cur
