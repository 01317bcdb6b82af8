"""Step 3, name: screen, fit and choose candidates (the optimiser, apart from the library).

This module holds the tests and the forward / backward loop (:class:`Selector`);
the screen is in :mod:`.screening`, the fits and intervals in :mod:`.fits`
(both mixed into :class:`Selector`).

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
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .fits import FitResult, FitSteps
from .problem import Problem
from .screening import ScreenSteps

__all__ = ["SelectorSettings", "FitResult", "Selector", "prefer_simpler"]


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
    #: when no fit of a forward step passes its tests, the candidates ``fit_score_ratio``
    #: skipped are fitted and tested after all: they were skipped as unable to beat a fit
    #: that has then failed (benchmark seed 7 trial 17: a combustion COV of 0.134, screen
    #: score 73.5, skipped beside a film stiffness of 149 that failed its replication;
    #: the truth model passes the test, LR drop 15.0 against 11.0). False: not fitted
    fit_skipped: bool = True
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
    #: which features the cells' correlation inflation ``phi`` (:meth:`Selector.set_phi`)
    #: applies to: "all" (every chi2 divided by it, the pressure and scatter features too)
    #: or "cells" (the crank-window x band cells weighted by ``1/sqrt(phi)``, the few
    #: pressure and scatter features at 1: they are not neighbouring cells). Under "all" a
    #: 3 deg tacho edge whose pressure-peak angle reads z -3.1 at each of two points adds
    #: ~19 to chi2 but counts ~5.6 at phi 3.4, under the test's ~11 (mixed benchmark seed 59,
    #: trial 6). Not yet measured over the benchmark; "all" stays the default
    inflation: str = "all"

    def __post_init__(self):
        from ..config import ConfigError
        if self.rescreen not in ("superpose", "simulate"):
            raise ConfigError("rescreen", self.rescreen, "'superpose' or 'simulate'")
        if self.replicate not in ("one_fit_point", "always", "never"):
            raise ConfigError("replicate", self.replicate, "'one_fit_point', 'always' or 'never'")
        if self.inflation not in ("all", "cells"):
            raise ConfigError("inflation", self.inflation, "'all' or 'cells'")
        if not (isinstance(self.bic_tie, (int, float)) and self.bic_tie >= 0):
            raise ConfigError("bic_tie", self.bic_tie, "a number >= 0")


def prefer_simpler(scores, tie: float) -> int:
    """Index of the choice among ``scores`` = [(effective delta BIC, n_params), ...]: of
    those within ``tie`` of the lowest delta BIC, the fewest parameters, then the lowest."""
    best = min(d for d, _ in scores)
    tied = [i for i, (d, _) in enumerate(scores) if d <= best + tie]
    return min(tied, key=lambda i: (scores[i][1], scores[i][0]))


class Selector(ScreenSteps, FitSteps):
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
        self.cell_phi = 1.0
        #: what every chi2 is divided by: ``cell_phi`` (``inflation="all"``) or 1 (``"cells"``)
        self.phi = 1.0
        #: ``residual_left(comparisons) -> bool``: is a significant mismatch left at the fit
        #: points? When given, no further forward step is screened once it says no
        self.residual_left: Callable | None = None
        #: per one-parameter model candidate, its simulated screen grid:
        #: (residual of the model it was screened on, [(u, residual), ...])
        self._signatures: dict = {}
        #: per added term, what its test saw (``report.json`` ``found[].evidence``)
        self.evidence: dict = {}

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
        self.cell_phi = (1.0 + rho) / (1.0 - rho)
        # under "cells" the cells' own weight carries their inflation (:attr:`cell_weight`)
        self.phi = 1.0 if self.st.inflation == "cells" else self.cell_phi
        return self.cell_phi

    @property
    def cell_weight(self) -> float:
        """Weight of the cells in the residual: ``1/sqrt(cell_phi)`` under
        ``inflation="cells"`` (every other feature counts 1), else 1."""
        return 1.0 / math.sqrt(self.cell_phi) if self.st.inflation == "cells" else 1.0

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
            ev = self.evidence.get(name)
            if ev is not None:        # report.json: what the refit moved, and from where
                ev["refitted_under"] = {"filter": added, "chi2_before": float(cur.chi2),
                                        "chi2_after": float(f.chi2),
                                        **{f"{p}_before": float(v) for p, v in cur.model[name].items()}}
            cur = f
        return cur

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

    def select(self, base: FitResult | None = None) -> FitResult:
        """Forward selection from ``base`` (default: the model as given), then backward
        pruning; returns the chosen model's fit (``history`` and ``evidence`` say why)."""
        cur = base or self.evaluate({}, "base model")
        self.history.append({"step": "start", "model": [], "chi2": cur.chi2, "bic": cur.bic})
        while len(cur.model) < self.st.max_terms:
            if cur.model and self.residual_left is not None and not self.residual_left(cur.comparisons):
                # what the terms so far leave is at the noise floor: a further screen (a grid per
                # candidate) could only fit noise, and would cost most of a run's simulations
                self.progress("  nothing significant left at the fit points: no further term")
                self.history.append({"step": "stop", "model": list(cur.model), "chi2": cur.chi2,
                                     "bic": cur.bic, "reason": "no significant mismatch left"})
                break
            step = self._forward_step(cur)
            if step is None:
                break
            cur = self.refit_under(*step)
        return self._prune(cur)

    def _forward_step(self, cur: FitResult) -> tuple[FitResult, str] | None:
        """One forward step on ``cur``: screen, fit the shortlist, test the fits in order of
        effective BIC; ``(fit, name)`` of the first that passes every test, else None."""
        st = self.st
        rows = self.screen(cur, set())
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
            return None
        fits, skipped = [], []
        best_drop = 0.0        # effective chi2 drop of the best model fit at the screening points
        for r in short:
            name = r["candidate"]
            if self.p.library[name].kind == "model" and best_drop > 0 and \
                    r["score"] / self.phi < st.fit_score_ratio * best_drop:
                self.progress(f"  not fitting {name}: screen score {r['score']:.1f} is under "
                              f"{st.fit_score_ratio:g} x the drop a fit already reached")
                self.history.append({"step": "skip", "candidate": name, "score": r["score"],
                                     "best_drop": best_drop * self.phi})
                skipped.append(r)
                continue
            f = self._fit_candidate(cur, r)
            fits.append((f, name))
            if self.p.library[name].kind == "model":
                best_drop = max(best_drop, self._screen_drop(cur, f, name))
        passed = self._test_fits(cur, fits, short, n_tests)
        if passed is None and skipped and st.fit_skipped:
            # they were skipped as unable to beat a fit that has now failed its tests
            self.progress("  no fit passes: fitting the candidates skipped for their screen score")
            self.history.append({"step": "fit-skipped", "candidates": [r["candidate"] for r in skipped]})
            passed = self._test_fits(cur, [(self._fit_candidate(cur, r), r["candidate"]) for r in skipped],
                                     short, n_tests)
        return passed

    def _fit_candidate(self, cur: FitResult, r: dict) -> FitResult:
        """The fit of ``cur`` + screen row ``r``'s candidate from the screen's starts."""
        st, name = self.st, r["candidate"]
        cand = self.p.library[name]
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
        self.history.append({"step": "try", "model": list(f.model), "chi2": f.chi2,
                             "bic": f.bic, "values": f.model})
        return f

    def _test_fits(self, cur: FitResult, fits: list, short: list,
                   n_tests: int) -> tuple[FitResult, str] | None:
        """Test ``fits`` = [(fit, name), ...] of one forward step in order of effective BIC;
        ``(fit, name)`` of the first that passes every test (its evidence kept), else None."""
        st = self.st
        if not fits:
            return None
        # each fit against its own "absent" reference (same cycles); the largest
        # effective BIC gain wins
        scored = []
        for f_, name_ in fits:
            ref_ = self.absent(cur, name_)
            drop_ = self.lr_drop(ref_, f_, name_)
            k_ = self.p.library[name_].n_params
            n_ = self.n_eff(f_.comparisons, name_) / self.phi_of(name_)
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
            return None
        if name != scored[pick][2]:
            tied = []        # added as the first that passes, not by the tie
        self.progress(f"  added {name}: LR drop {drop:.1f} (threshold {thr:.1f}), "
                      + (f"{rep:.1f} on the next simulated cycles ({rep_thr:.1f}), " if rep is not None else "")
                      + f"BIC {cur.bic:.1f} -> {f.bic:.1f}")
        self.evidence[name] = {"delta_bic": d_bic, "explained": explained,
                               **({} if explained_p is None else
                                  {"explained_pressure": explained_p}),
                               "tied_with": {n: float(d) for n, d in tied},
                               "lr_chi2_drop": drop, "lr_threshold": thr,
                               **({} if rep is None else {"replication_lr_drop": rep,
                                                          "replication_threshold": rep_thr}),
                               "tests": n_tests, "chi2_inflation_phi": self.cell_phi,
                               "screen_score": next(r["score"] for r in short if r["candidate"] == name)}
        # a one-parameter refit holds the earlier terms fixed: keep their intervals
        # (filters refitted on top of it keep the intervals of that refit)
        f.ci95 = self._held_ci(cur, f, name)
        return f, name

    def _prune(self, cur: FitResult) -> FitResult:
        """Backward pruning of ``cur``'s terms; returns what stays."""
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
                n_tests = self.evidence.get(name, {}).get("tests", len(self.p.library))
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
                    self.evidence.pop(name, None)
                    cur = f
                    changed = True
                    break
        return cur
