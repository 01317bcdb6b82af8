"""The selector's optimiser and tests on an analytic residual (no simulation involved).

The explain selector only sees residual vectors; here they come from a
closed-form "model" so the fit, its profile CI95 and the likelihood-ratio
decision can be checked against values computed by hand.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import chi2 as chi2_dist

from pistonslap.explain.library import ModelCandidate, Parameter
from pistonslap.explain.locate import Comparison
from pistonslap.explain.selector import Selector, SelectorSettings, prefer_simpler


class _Knob(ModelCandidate):
    name = "knob"
    parameters = (Parameter("k", "1", 0.0, 10.0, 0.0),)


class _AnalyticProblem:
    """z(u) = A (x(u) - x_true) * shape: a residual linear in the parameter value x."""

    def __init__(self, x_true, amp, n=200, noise=0.0, seed=0):
        self.library = {"knob": _Knob()}
        rng = np.random.default_rng(seed)
        self.shape = np.sin(np.linspace(0, 3 * np.pi, n))
        self.noise = noise * rng.standard_normal(n)
        self.x_true, self.amp = x_true, amp
        self.calls = 0

    def _comp(self, model):
        x = model.get("knob", {}).get("k", 0.0)
        z = self.amp * (x - self.x_true) * self.shape + self.noise
        zero = np.zeros((1, z.size))
        return Comparison(f_rec=zero, f_model=zero, sigma=zero + 1, z=z[None, :], excess=zero,
                          noise=np.zeros(1), scatter_z=np.zeros(0), scatter_rec=np.zeros(0),
                          scatter_model=np.zeros(0), gain=1.0)

    def compare(self, models, ops, label=""):
        self.calls += len(models)
        return [[self._comp(m) for _ in ops] for m in models]

    def compare_next(self, models, ops, label=""):
        # a deterministic residual: the next simulated cycles say what the first did
        self.next_calls = getattr(self, "next_calls", 0) + len(models)
        return self.compare(models, ops, label)

    @staticmethod
    def cycles_for(model):
        return 1

    @staticmethod
    def residual(comps):
        return np.concatenate([c.residual_vector() for c in comps])


def test_one_parameter_fit_finds_value_with_few_evaluations():
    prob = _AnalyticProblem(x_true=6.3, amp=0.8)
    sel = Selector(prob, [0], SelectorSettings())
    starts = [{"knob": {"k": v}} for v in (0.0, 2.0, 4.0, 6.0, 8.0, 10.0)]
    f = sel.fit(["knob"], starts)
    assert f.model["knob"]["k"] == pytest.approx(6.3, abs=0.02)
    assert f.nfev <= len(starts) + 3          # surrogate steps, each confirmed once


def test_profile_ci_matches_the_analytic_interval():
    # chi2(x) = chi2_min + A^2 |shape|^2 (x - x*)^2 -> half width 1.96 / (A |shape|)
    # (s^2 = 1: the noise gives chi2_min / dof ~ 0.01^2 * ... < 1)
    prob = _AnalyticProblem(x_true=4.0, amp=0.05, noise=0.01)
    sel = Selector(prob, [0], SelectorSettings(refine_1d=4))
    starts = [{"knob": {"k": v}} for v in np.linspace(0, 10, 9)]
    f = sel.fit(["knob"], starts)
    lo, hi = f.ci95["knob"]["k"]
    half = 1.96 / (prob.amp * np.linalg.norm(prob.shape))
    assert lo < 4.0 < hi
    assert (hi - lo) / 2 == pytest.approx(half, rel=0.15)


def test_correlated_cells_inflate_chi2_and_widen_the_ci():
    prob = _AnalyticProblem(x_true=4.0, amp=0.2, noise=0.01)
    sel = Selector(prob, [0], SelectorSettings(refine_1d=4))
    smooth = prob._comp({"knob": {"k": 0.0}})       # a smooth residual: strongly correlated
    phi = sel.set_phi([smooth])
    assert phi > 3.0
    starts = [{"knob": {"k": v}} for v in np.linspace(0, 10, 9)]
    f = sel.fit(["knob"], starts)
    lo, hi = f.ci95["knob"]["k"]
    half = 1.96 / (prob.amp * np.linalg.norm(prob.shape))
    assert (hi - lo) / 2 == pytest.approx(half * math.sqrt(phi), rel=0.15)
    white = np.random.default_rng(3).standard_normal((1, 400))
    c = prob._comp({})
    c.z = white
    assert sel.set_phi([c]) == pytest.approx(1.0, abs=0.2)


def test_likelihood_ratio_threshold_is_bonferroni():
    sel = Selector(_AnalyticProblem(1.0, 1.0), [0], SelectorSettings(alpha=0.01))
    assert sel.lr_threshold(1, 10) == pytest.approx(chi2_dist.isf(0.001, 1))
    assert sel.lr_threshold(2, 10) > sel.lr_threshold(1, 10)


def test_absent_effect_is_not_added():
    # the residual does not depend on the knob at all: nothing may be found
    prob = _AnalyticProblem(x_true=0.0, amp=0.0, noise=1.0, seed=5)
    sel = Selector(prob, [0], SelectorSettings(max_terms=1, shortlist=1))
    res = sel.select()
    assert res.model == {}


def test_a_warm_refit_has_a_profile_ci():
    # backward pruning refits the remaining term from its current value: with that one
    # start alone the profile is flat and the CI95 spans the whole range
    prob = _AnalyticProblem(x_true=4.0, amp=0.2, noise=0.01)
    sel = Selector(prob, [0], SelectorSettings(refine_1d=4))
    starts = sel.refit_starts({"knob": {"k": 4.2}})
    assert len(starts) == 4 and {"knob": {"k": 0.0}} in starts
    f = sel.fit(["knob"], starts)
    lo, hi = f.ci95["knob"]["k"]
    half = 1.96 / (prob.amp * np.linalg.norm(prob.shape))
    assert lo < 4.0 < hi and (hi - lo) / 2 == pytest.approx(half, rel=0.25)
    assert f.model["knob"]["k"] == pytest.approx(4.0, abs=0.1)


class _Dial(ModelCandidate):
    name = "dial"
    parameters = (Parameter("d", "1", 0.0, 10.0, 0.0),)


class _TwoKnobProblem(_AnalyticProblem):
    """Two independent effects: z = a (k - k*) sin + b (d - d*) cos (+ noise)."""

    def __init__(self, k_true, d_true, a, b, n=200, noise=0.01, seed=0):
        super().__init__(k_true, a, n=n, noise=noise, seed=seed)
        self.library = {"knob": _Knob(), "dial": _Dial()}
        self.cos = np.cos(np.linspace(0, 3 * np.pi, n))
        self.d_true, self.b = d_true, b

    def _comp(self, model):
        c = super()._comp(model)
        d = model.get("dial", {}).get("d", 0.0)
        c.z = c.z + self.b * (d - self.d_true) * self.cos[None, :]
        return c


def test_pruning_keeps_two_needed_terms_by_the_forward_test():
    # both effects present and independent: both are added, and the backward step's test
    # (the rest refitted, the term at "absent" against the full model) keeps each of them
    prob = _TwoKnobProblem(k_true=4.0, d_true=6.0, a=0.3, b=0.2)
    sel = Selector(prob, [0], SelectorSettings(max_terms=2, min_explained=0.0, refine_1d=4))
    res = sel.select()
    assert set(res.model) == {"knob", "dial"}
    assert res.model["knob"]["k"] == pytest.approx(4.0, abs=0.2)
    assert res.model["dial"]["d"] == pytest.approx(6.0, abs=0.2)
    tries = [h for h in sel.history if h["step"] == "prune-try"]
    assert {h["candidate"] for h in tries} == {"knob", "dial"}
    for h in tries:   # the drop is the one the forward step would see: far above the threshold
        assert h["lr_drop"] > 10 * h["lr_threshold"]
    assert not [h for h in sel.history if h["step"] == "prune"]


def test_pruning_removes_a_term_that_adds_nothing_to_the_refitted_rest():
    # a two-term model where the dial does nothing (as a poorly converged forward step
    # can leave one): against the knob refitted alone it fails the forward test and goes
    prob = _TwoKnobProblem(k_true=4.0, d_true=0.0, a=0.3, b=0.0)
    sel = Selector(prob, [0], SelectorSettings(max_terms=0, min_explained=0.0, refine_1d=4))
    knob = sel.fit(["knob"], [{"knob": {"k": v}} for v in (2.0, 5.0, 8.0)])
    two = sel.fit(["knob", "dial"], [{"knob": knob.model["knob"], "dial": {"d": 3.0}}])
    sel.evidence = {"knob": {"tests": 2}, "dial": {"tests": 2}}
    res = sel.select(base=two)
    assert set(res.model) == {"knob"}
    assert res.model["knob"]["k"] == pytest.approx(4.0, abs=0.2)
    pruned = [h for h in sel.history if h["step"] == "prune"]
    assert [h["candidate"] for h in pruned] == ["dial"]
    kept = [h for h in sel.history if h["step"] == "prune-try" and h["candidate"] == "knob"]
    assert kept and kept[0]["lr_drop"] > kept[0]["lr_threshold"]


def test_a_second_term_is_judged_against_what_the_first_left():
    # knob carries ~69 % of the excess, dial the other ~31 %: with min_explained 0.6 the
    # dial passes only when measured against the excess the knob leaves (the old rule, a
    # share of the original excess, could never add it)
    prob = _TwoKnobProblem(k_true=4.0, d_true=4.0, a=0.3, b=0.2)
    sel = Selector(prob, [0], SelectorSettings(max_terms=2, min_explained=0.6, refine_1d=4))
    res = sel.select()
    assert list(res.model) == ["knob", "dial"]
    added = [h for h in sel.history if h["step"] == "add"]
    assert [h["candidate"] for h in added] == ["knob", "dial"]
    assert 0.6 < added[0]["explained"] < 0.8
    assert added[1]["explained"] > 0.95
    # and with only the dial's share left but demanded of the original: 0.31 < 0.6
    e0 = sel.history[0]["chi2"]
    assert (added[0]["chi2"] - added[1]["chi2"]) / e0 < 0.6


class _NarrowProblem(_AnalyticProblem):
    """A basin of half-width ~0.3 at x = 5.3: between the coarse screen's points on [0, 10]
    (1.25, 3.75, 6.25, 8.75), every one of which sees the residual as without the knob."""

    def _comp(self, model):
        c = super()._comp({})
        x = model.get("knob", {}).get("k", 0.0)
        c.z = c.z * (1.0 - math.exp(-((x - 5.3) / 0.3) ** 2)) + self.noise[None, :]
        return c


def test_the_shortlisted_grid_is_refined_to_find_a_narrow_basin():
    def run(refine):
        prob = _NarrowProblem(x_true=10.0, amp=0.3, noise=0.01)   # z = 3 * shape away from 5.3
        sel = Selector(prob, [0], SelectorSettings(max_terms=1, shortlist=1, screen_grid=4,
                                                   refine_grid=refine, min_explained=0.0))
        return sel, sel.select(), prob.calls
    sel, coarse, _ = run(1)
    assert coarse.model == {}                   # 4 points: no signature anywhere
    sel, fine, calls = run(3)
    assert fine.model["knob"]["k"] == pytest.approx(5.3, abs=0.25)
    assert sel.screens[0][0]["score"] > 100     # the refined screen saw the basin


class _RoughProblem(_AnalyticProblem):
    """A smooth minimum at 4.0 plus a wiggle in x far finer than any fit step: the
    one-cycle slap objective's chaos in miniature."""

    def _comp(self, model):
        c = super()._comp(model)
        x = model.get("knob", {}).get("k", 0.0)
        c.z = c.z + 0.6 * math.sin(997.0 * x) * np.cos(np.linspace(0, 7 * np.pi, c.z.size))[None, :]
        return c


def test_a_rough_objective_widens_the_profile_ci():
    def ci(step):
        prob = _RoughProblem(x_true=4.0, amp=0.2, noise=0.01)
        sel = Selector(prob, [0], SelectorSettings(refine_1d=4, roughness_step=step, smooth_bandwidth=0.0))
        f = sel.fit(["knob"], [{"knob": {"k": v}} for v in np.linspace(0, 10, 9)])
        sel.widen_ci(f, "knob")
        return f.ci95["knob"]["k"], f.profile["roughness_chi2"], prob.calls
    (lo0, hi0), r0, n0 = ci(0.0)
    (lo, hi), r, n = ci(0.003)
    assert r0 == 0.0 and r > 5.0 and n == n0 + 2      # two extra runs measure it
    assert hi - lo > 1.5 * (hi0 - lo0)
    assert lo < 4.0 < hi


def test_the_smoothed_minimum_is_simulated_and_reported():
    prob = _RoughProblem(x_true=4.0, amp=0.2, noise=0.01)
    sel = Selector(prob, [0], SelectorSettings(refine_1d=4))
    f = sel.fit(["knob"], [{"knob": {"k": v}} for v in np.linspace(0, 10, 9)])
    lowest = f.model["knob"]["k"]
    n0 = prob.calls
    sel.widen_ci(f, "knob")
    k = f.model["knob"]["k"]
    assert f.profile["estimate"] == "smoothed minimum" and k != lowest
    assert prob.calls == n0 + 3                      # two roughness runs, one at the estimate
    assert f.profile["best_u"] == pytest.approx(k / 10.0, abs=1e-6)
    # what the fit reports is the model at the estimate, not the lowest point's numbers
    again = sel.evaluate(f.model)
    assert f.chi2 == pytest.approx(again.chi2) and f.n == again.n
    lo, hi = f.ci95["knob"]["k"]
    assert lo <= k <= hi


class _TwoValleyProblem(_AnalyticProblem):
    """A chaotic objective's picture: a second valley at x = 7.5, a hair shallower."""

    def _comp(self, model):
        c = super()._comp(model)
        x = model.get("knob", {}).get("k", 0.0)
        d = min(abs(x - self.x_true), abs(x - 7.5) + 0.02)
        c.z = (self.amp * d * self.shape + self.noise)[None, :]
        return c


def test_the_profile_ci_keeps_another_valley_the_data_do_not_rule_out():
    prob = _TwoValleyProblem(x_true=3.75, amp=0.5)
    sel = Selector(prob, [0], SelectorSettings(refine_1d=4))
    f = sel.fit(["knob"], [{"knob": {"k": v}} for v in np.linspace(0, 10, 9)])
    assert f.model["knob"]["k"] == pytest.approx(3.75, abs=0.05)
    lo, hi = f.ci95["knob"]["k"]
    assert lo < 3.75 and hi >= 7.5      # x = 7.5 fits within chi2_min + 3.84
    # a single valley keeps its local interval
    f1 = Selector(_AnalyticProblem(x_true=4.0, amp=0.5), [0], SelectorSettings(refine_1d=4)).fit(
        ["knob"], [{"knob": {"k": v}} for v in np.linspace(0, 10, 9)])
    assert f1.ci95["knob"]["k"][1] < 5.0


def test_no_further_term_is_screened_once_nothing_significant_is_left():
    # both effects are there, but the caller's locate step says the first term leaves
    # nothing significant: the second screen (and its cost) is skipped
    prob = _TwoKnobProblem(k_true=4.0, d_true=4.0, a=0.3, b=0.2)
    sel = Selector(prob, [0], SelectorSettings(max_terms=2, min_explained=0.0, refine_1d=4))
    sel.residual_left = lambda comps: False
    res = sel.select()
    assert list(res.model) == ["knob"]
    assert [h["step"] for h in sel.history][-1] == "stop"
    assert len(sel.screens) == 1
    calls_one = prob.calls
    prob2 = _TwoKnobProblem(k_true=4.0, d_true=4.0, a=0.3, b=0.2)
    sel2 = Selector(prob2, [0], SelectorSettings(max_terms=2, min_explained=0.0, refine_1d=4))
    sel2.residual_left = lambda comps: True
    assert list(sel2.select().model) == ["knob", "dial"]
    assert prob2.calls > calls_one


def test_a_candidate_far_behind_the_first_fit_is_not_fitted():
    # the dial explains ~1 % of what the knob does: with the default ratio its fit is skipped;
    # with 0 both are fitted and the knob still wins
    def run(ratio):
        prob = _TwoKnobProblem(k_true=4.0, d_true=4.0, a=0.3, b=0.03)
        sel = Selector(prob, [0], SelectorSettings(max_terms=1, shortlist=2, min_explained=0.0,
                                                   refine_1d=4, fit_score_ratio=ratio))
        return sel, sel.select(), prob.calls
    sel, res, calls = run(0.5)
    assert list(res.model) == ["knob"]
    assert [h["candidate"] for h in sel.history if h["step"] == "skip"] == ["dial"]
    assert [h["model"][-1] for h in sel.history if h["step"] == "try"] == ["knob"]
    sel0, res0, calls0 = run(0.0)
    assert list(res0.model) == ["knob"]
    assert [h["model"][-1] for h in sel0.history if h["step"] == "try"] == ["knob", "dial"]
    assert calls0 > calls


def test_a_later_step_screens_by_superposition_without_simulating():
    # two additive effects: the second step's screen predicts the dial's grid from the
    # first screen's signatures (exact here) and costs no evaluation; the fits still find both
    def run(mode):
        prob = _TwoKnobProblem(k_true=4.0, d_true=6.0, a=0.3, b=0.2)
        sel = Selector(prob, [0], SelectorSettings(max_terms=2, min_explained=0.0, refine_1d=4,
                                                   rescreen=mode))
        return sel, sel.select(), prob.calls
    sel, res, calls = run("superpose")
    assert set(res.model) == {"knob", "dial"}
    assert res.model["dial"]["d"] == pytest.approx(6.0, abs=0.2)
    second = sel.screens[1]
    assert [r["method"] for r in second] == ["superposed"]
    sel_s, res_s, calls_s = run("simulate")
    assert set(res_s.model) == {"knob", "dial"}
    assert sel_s.screens[1][0]["method"] == "grid"
    # the superposed score is the simulated one (the effects add exactly)
    assert second[0]["score"] == pytest.approx(sel_s.screens[1][0]["score"], rel=1e-6)
    assert calls < calls_s
    with pytest.raises(Exception, match="rescreen"):
        SelectorSettings(rescreen="guess")


def test_a_fit_evaluates_its_starts_at_their_exact_values():
    # a start at 1/3 of the range must be evaluated at that value, not at the value its
    # rounded unit coordinate maps back to (another simulation where the screen ran one)
    prob = _AnalyticProblem(x_true=6.3, amp=0.8)
    seen = []
    orig = prob.compare

    def spy(models, ops, label=""):
        seen.extend(m["knob"]["k"] for m in models)
        return orig(models, ops, label)
    prob.compare = spy
    sel = Selector(prob, [0], SelectorSettings(refine_1d=0))
    starts = [{"knob": {"k": 10.0 / 3.0}}, {"knob": {"k": 20.0 / 3.0}}, {"knob": {"k": 0.0}}]
    sel.fit(["knob"], starts)
    assert sorted(seen) == sorted([10.0 / 3.0, 20.0 / 3.0, 0.0])


class _Tone(ModelCandidate):
    name = "tone"
    kind = "filter"
    parameters = (Parameter("t", "1", 0.0, 10.0, 0.0),)


class _KnobToneProblem(_TwoKnobProblem):
    """The dial's effect, but as a post-simulation filter ("tone")."""

    def __init__(self, **kw):
        super().__init__(**kw)
        self.library = {"knob": _Knob(), "tone": _Tone()}
        self.knob_values = []

    def _comp(self, model):
        self.knob_values.append(model.get("knob", {}).get("k"))
        m = {k: v for k, v in model.items() if k != "tone"}
        if "tone" in model:
            m["dial"] = {"d": model["tone"]["t"]}
        return super()._comp(m)


def test_a_filter_on_top_of_a_model_term_holds_that_term():
    # fitting the filter must not move the (simulated) model term: every evaluation of the
    # filter's fit sees the knob where the first step left it
    prob = _KnobToneProblem(k_true=4.0, d_true=6.0, a=0.3, b=0.2)
    sel = Selector(prob, [0], SelectorSettings(refine_1d=4))
    first = sel.fit(["knob"], [{"knob": {"k": v}} for v in (2.0, 5.0, 8.0)])
    k0 = first.model["knob"]["k"]
    prob.knob_values.clear()
    f = sel.fit(["knob", "tone"], [{**first.model, "tone": {"t": v}} for v in (2.0, 5.0, 8.0)])
    assert set(prob.knob_values) == {k0}
    assert list(f.model) == ["knob", "tone"]
    assert f.model["tone"]["t"] == pytest.approx(6.0, abs=0.2)
    assert "tone" in f.ci95 and "knob" not in f.ci95


def test_a_filter_about_to_be_pruned_is_refitted_on_the_refitted_rest_first():
    # the tone was fitted on top of a poorly converged knob (held there, k = 1): the knob
    # refitted alone beats that pair, but the tone on top of the refitted knob beats both
    prob = _KnobToneProblem(k_true=4.0, d_true=6.0, a=0.3, b=0.1)
    sel = Selector(prob, [0], SelectorSettings(max_terms=0, min_explained=0.0, refine_1d=4))
    poor = sel.evaluate({"knob": {"k": 1.0}})
    two = sel.fit(["knob", "tone"], [{**poor.model, "tone": {"t": 5.0}}])
    sel.evidence = {"knob": {"tests": 2}, "tone": {"tests": 2}}
    res = sel.select(base=two)
    assert set(res.model) == {"knob", "tone"}
    assert res.model["knob"]["k"] >= 2.0 - 1e-9       # the refitted rest's (a warm, local refit)
    assert res.model["tone"]["t"] == pytest.approx(6.0, abs=0.2)
    tried = [h for h in sel.history if h["step"] == "prune-try" and h["candidate"] == "tone"]
    assert tried[0]["lr_drop"] < tried[0]["lr_threshold"]        # the old rule pruned it here
    refit = [h for h in sel.history if h["step"] == "prune-refit"]
    assert len(refit) == 1 and refit[0]["lr_drop"] > refit[0]["lr_threshold"]
    assert not [h for h in sel.history if h["step"] == "prune"]


class _TwoValleyToneProblem(_AnalyticProblem):
    """A filter whose residual has a side valley at t = 2 (z 0.3 x shape) next to the best
    start and the true one at t = 7 (z 0)."""

    def __init__(self):
        super().__init__(x_true=7.0, amp=1.0)
        self.library = {"tone": _Tone()}

    def _comp(self, model):
        c = super()._comp({})
        t = model.get("tone", {}).get("t", 0.0)
        h = math.sqrt(((t - 2.0) * (t - 7.0) / 5.0) ** 2 + 0.09 * (1.0 - math.exp(-(t - 7.0) ** 2)))
        c.z = (h * self.shape)[None, :]
        return c


def test_a_filter_fit_runs_from_every_start_and_keeps_the_best_end():
    prob = _TwoValleyToneProblem()
    starts = [{"tone": {"t": 1.5}}, {"tone": {"t": 9.0}}]     # the first is the better start
    f = Selector(prob, [0], SelectorSettings()).fit(["tone"], starts)
    assert f.model["tone"]["t"] == pytest.approx(7.0, abs=0.05)


def test_a_filter_screen_hands_over_distinct_starts():
    from pistonslap.explain.screening import _distinct_best
    grid = [{"frequency_hz": f, "damping_ratio": d} for f in (1.0, 2.0, 3.0, 4.0) for d in (0.01, 0.05)]
    chis = [5, 9, 1, 2, 3, 8, 7, 6]     # best: f 2 / d 0.01, then its neighbour f 2 / d 0.05 ...
    got = _distinct_best(grid, chis, 3)
    assert got[0] == {"frequency_hz": 2.0, "damping_ratio": 0.01}
    # f 2 / d 0.05 differs in damping: taken; f 3 / d 0.01 is the first one's neighbour: not
    assert got[1] == {"frequency_hz": 2.0, "damping_ratio": 0.05}
    assert got[2] == {"frequency_hz": 4.0, "damping_ratio": 0.05}


def test_a_tie_in_bic_goes_to_the_candidate_with_fewer_parameters():
    # (effective delta BIC, n_params): a 3-parameter fit 0.2 better than a 2-parameter one
    assert prefer_simpler([(-33.6, 3), (-33.4, 2), (-5.0, 1)], 2.0) == 1
    assert prefer_simpler([(-33.6, 3), (-33.4, 2)], 0.0) == 0      # no tie allowed
    assert prefer_simpler([(-40.0, 3), (-33.4, 2)], 2.0) == 0      # clearly better: kept
    assert prefer_simpler([(-10.0, 1), (-11.0, 1)], 2.0) == 1      # same size: the lower


def test_bic_tie_is_checked():
    from pistonslap.config import ConfigError
    with pytest.raises(ConfigError, match="bic_tie"):
        SelectorSettings(bic_tie=-1)


def test_the_best_fit_that_explains_none_of_the_located_excess_gives_way_to_one_that_does():
    # the knob's effect is the larger (best BIC), but the located mismatch is where only the
    # dial acts (cos large, sin ~ 0): the knob explains ~0 % of it and is rejected; the dial,
    # next by BIC, passes every test and is added (the old rule stopped at the knob)
    prob = _TwoKnobProblem(k_true=4.0, d_true=4.0, a=0.8, b=0.5)
    sel = Selector(prob, [0], SelectorSettings(max_terms=1, min_explained=0.6, refine_1d=4,
                                               fit_score_ratio=0.0))
    mask = (np.abs(prob.shape) < 0.15) & (np.abs(prob.cos) > 0.9)
    sel.sig_mask = mask[None, None, :]
    res = sel.select()
    steps = [(h["step"], h.get("candidate")) for h in sel.history if h["step"] in ("add", "reject")]
    assert steps == [("reject", "knob"), ("add", "dial")]
    assert list(res.model) == ["dial"]
    assert res.model["dial"]["d"] == pytest.approx(4.0, abs=0.3)


class _ModeProblem(_AnalyticProblem):
    """Stands in for a problem whose filter bank spans 400-11000 Hz."""

    class _F:
        bands_hz = np.array([[400.0, 800.0], [6400.0, 11000.0]])

    rec_features = [_F()]


def test_a_filter_screen_point_is_refined_on_a_local_grid():
    from pistonslap.explain.library import BlockMode, SensorResonance
    sel = Selector(_ModeProblem(x_true=1.0, amp=1.0), [0], SelectorSettings(filter_grid=36))
    g = {"frequency_hz": 4000.0, "damping_ratio": 0.0123, "coupling": 1.5}
    local = sel._filter_local(BlockMode(), g)
    assert g not in local and len(local) == 5 * 3 * 3 - 1
    step = (11000.0 / 400.0) ** (1 / 35)          # the coarse grid's frequency ratio
    fs = sorted({v["frequency_hz"] for v in local})
    assert fs[0] == pytest.approx(4000.0 / step ** 0.5) and fs[-1] == pytest.approx(4000.0 * step ** 0.5)
    assert sorted({v["coupling"] for v in local}) == pytest.approx([0.9, 1.5, 2.4])
    zs = sorted({v["damping_ratio"] for v in local})
    assert zs[0] < 0.0123 < zs[-1] and all(0.005 <= z <= 0.1 for z in zs)
    # within bounds at the edges: a negative coupling near -0.9 and a sensor resonance
    edge = sel._filter_local(BlockMode(), {"frequency_hz": 10900.0, "damping_ratio": 0.1, "coupling": -0.8})
    assert all(-0.9 <= v["coupling"] <= 8.0 and v["frequency_hz"] <= 11000.0 for v in edge)
    sr = sel._filter_local(SensorResonance(), {"frequency_hz": 5000.0, "damping_ratio": 0.05})
    assert all("coupling" not in v for v in sr) and len(sr) == 5 * 3 - 1


class _Peak(ModelCandidate):
    name = "peak"
    kind = "filter"
    parameters = (Parameter("frequency_hz", "Hz", 300.0, 11000.0, None, scale="log", start=2000.0),
                  Parameter("damping_ratio", "1", 0.005, 0.1, None, scale="log", start=0.02))


class _TwoPeakProblem(_ModeProblem):
    """A filter whose residual has a deep narrow valley at 4130 Hz and a shallower one at
    1000 Hz (each a few % wide in frequency, between coarse grid points)."""

    def __init__(self):
        super().__init__(x_true=0.0, amp=1.0)
        self.library = {"peak": _Peak()}

    def _comp(self, model):
        c = super()._comp({})
        v = model.get("peak")
        h = 1.0
        if v is not None:
            lf = math.log(v["frequency_hz"])
            h = 1.0 - 0.9 * math.exp(-((lf - math.log(4130.0)) / 0.02) ** 2) \
                - 0.5 * math.exp(-((lf - math.log(1000.0)) / 0.02) ** 2)
        c.z = (h * self.shape)[None, :]
        return c


def test_refined_filter_starts_stay_distinct_and_move_to_their_valleys():
    sel = Selector(_TwoPeakProblem(), [0], SelectorSettings(filter_grid=36, filter_starts=3))
    cur = sel.evaluate({})
    row = next(r for r in sel._screen(cur, set()) if r["candidate"] == "peak")
    fs = [s["frequency_hz"] for s in row["starts"]]
    assert len(fs) == 3
    # the best start sits in the deep valley, closer than the coarse grid's nearest point
    coarse = np.geomspace(400.0, 11000.0, 36)
    nearest = coarse[np.argmin(np.abs(np.log(coarse / 4130.0)))]
    assert abs(math.log(fs[0] / 4130.0)) < abs(math.log(nearest / 4130.0))
    assert row["start"] == row["starts"][0]
    # another start found the second valley: refinement did not pull them together
    assert any(abs(math.log(f / 1000.0)) < 0.05 for f in fs[1:])
    off = SelectorSettings(filter_grid=36, filter_starts=3, filter_refine=False)
    plain = next(r for r in Selector(_TwoPeakProblem(), [0], off)._screen(cur, set())
                 if r["candidate"] == "peak")
    assert row["score"] > plain["score"]


class _ChanceProblem(_AnalyticProblem):
    """The knob matches the recording in the simulated cycles the fit sees, not in the next."""

    def compare_next(self, models, ops, label=""):
        self.next_calls = getattr(self, "next_calls", 0) + len(models)
        return [[self._comp({"knob": {"k": 0.0}}) for _ in ops] for _ in models]


def test_a_term_must_hold_on_the_next_simulated_cycles_at_one_fit_point():
    st = dict(max_terms=1, shortlist=1, min_explained=0.0)
    sel = Selector(_ChanceProblem(x_true=5.0, amp=0.5), [0], SelectorSettings(**st))
    assert sel.select().model == {}
    rej = [h for h in sel.history if h["step"] == "reject"]
    assert rej and rej[0]["lr_drop"] > rej[0]["lr_threshold"]          # passed the first test
    assert rej[0]["replication_drop"] == pytest.approx(0.0, abs=1e-9)
    assert rej[0]["replication_threshold"] == pytest.approx(chi2_dist.isf(0.01, 1))
    # the same data, replication off, or two fit points (evidence from both): added
    assert "knob" in Selector(_ChanceProblem(5.0, 0.5), [0], SelectorSettings(**st, replicate="never")).select().model
    prob = _ChanceProblem(5.0, 0.5)
    assert "knob" in Selector(prob, [0, 1], SelectorSettings(**st)).select().model
    assert getattr(prob, "next_calls", 0) == 0
    # a deterministic effect replicates and is added with the evidence
    good = Selector(_AnalyticProblem(5.0, 0.5), [0], SelectorSettings(**st))
    assert "knob" in good.select().model
    assert good.evidence["knob"]["replication_lr_drop"] == pytest.approx(good.evidence["knob"]["lr_chi2_drop"])


def test_replicate_setting_is_checked():
    from pistonslap.config import ConfigError
    with pytest.raises(ConfigError, match="replicate"):
        SelectorSettings(replicate="sometimes")


class _Tick(ModelCandidate):
    name = "tick"
    parameters = (Parameter("t", "deg", 0.0, 10.0, 0.0),)


class _PressureProblem(_AnalyticProblem):
    """The knob's vibration effect, a large vibration pattern no candidate models, and a
    "tick" that moves only the cylinder-pressure peak angle (as a tacho edge off TDC)."""

    def __init__(self, tick_true=5.0, knob_true=4.0, leftover=2.0):
        super().__init__(knob_true, 0.8, n=200, noise=0.0)
        self.library = {"knob": _Knob(), "tick": _Tick()}
        self.leftover = leftover * np.cos(np.linspace(0, 3 * np.pi, 200) * 7.3)
        self.tick_true = tick_true

    def _comp(self, model):
        c = super()._comp(model)
        c.z = c.z + self.leftover[None, :]
        t = model.get("tick", {}).get("t", 0.0)
        c.pressure_z = np.array([0.0, 1.2 * (self.tick_true - t)])
        return c


def _pressure_run(**settings):
    prob = _PressureProblem()
    sel = Selector(prob, [0], SelectorSettings(max_terms=2, min_explained=0.6, refine_1d=4,
                                               fit_score_ratio=0.0, **settings))
    return sel, sel.select()


def test_a_later_term_may_be_judged_on_the_pressure_mismatch_it_explains():
    # after the knob, what is left is mostly vibration no candidate models: the tick removes
    # ~8 % of it, but all of the (significant) pressure-angle mismatch, and is added
    sel, res = _pressure_run()
    assert list(res.model) == ["knob", "tick"]
    assert res.model["tick"]["t"] == pytest.approx(5.0, abs=0.3)
    add = [h for h in sel.history if h["step"] == "add"]
    assert add[1]["explained"] < 0.1 and add[1]["explained_pressure"] > 0.9
    assert sel.evidence["tick"]["explained_pressure"] > 0.9
    # the same decision with the rule off: vibration and pressure judged as one
    sel2, res2 = _pressure_run(pressure_share=False)
    assert list(res2.model) == ["knob"]
    rej = [h for h in sel2.history if h["step"] == "reject" and h["candidate"] == "tick"]
    assert rej and rej[0]["explained"] < 0.1


def test_a_first_term_may_be_judged_on_the_pressure_mismatch_it_explains():
    # no knob effect: the tick is the only candidate that helps; it explains ~8 % of the
    # located excess (vibration no candidate models) but all of the significant pressure-angle
    # mismatch, so it is named first, and with the rule off it is not
    prob = _PressureProblem(knob_true=0.0)
    st = dict(max_terms=2, min_explained=0.6, refine_1d=4, fit_score_ratio=0.0)
    sel = Selector(prob, [0], SelectorSettings(**st))
    res = sel.select()
    assert list(res.model) == ["tick"]
    add = [h for h in sel.history if h["step"] == "add"]
    assert add[0]["explained"] < 0.1 and add[0]["explained_pressure"] > 0.9
    off = Selector(_PressureProblem(knob_true=0.0), [0], SelectorSettings(**st, pressure_share=False))
    assert off.select().model == {}
    rej = [h for h in off.history if h["step"] == "reject" and h["candidate"] == "tick"]
    assert rej and rej[0]["explained_pressure"] > 0.9


def test_a_pressure_share_does_not_excuse_a_worse_located_excess():
    # the rule itself: the located share, or a pressure share with nothing lost on the
    # located excess; no pressure share where the pressure mismatch was within noise
    sel = Selector(_PressureProblem(), [0], SelectorSettings(min_explained=0.6))
    assert sel.share_passes(-0.05, 1.0) is False
    assert sel.share_passes(0.0, 1.0) is True
    assert sel.share_passes(0.1, None) is False
    assert sel.share_passes(0.7, None) is True
    off = Selector(_PressureProblem(), [0], SelectorSettings(min_explained=0.6, pressure_share=False))
    assert off.share_passes(0.0, 1.0) is False and off.share_passes(0.7, None) is True


def test_a_pressure_mismatch_within_noise_does_not_count():
    # the angle's z at 1.2 (under the Bonferroni z of the two pressure means): no pressure
    # share is computed and the tick is judged on the located excess alone
    prob = _PressureProblem(tick_true=1.0)
    sel = Selector(prob, [0], SelectorSettings(max_terms=2, min_explained=0.6, refine_1d=4,
                                               fit_score_ratio=0.0))
    knob = sel.fit(["knob"], [{"knob": {"k": v}} for v in (2.0, 5.0, 8.0)])
    f = sel.fit(["knob", "tick"], [{**knob.model, "tick": {"t": 1.0}}])
    assert sel.pressure_explained(sel.absent(knob, "tick"), f, knob) is None


class _ConfoundedProblem(_AnalyticProblem):
    """A model term (knob) and a filter (tone) whose signatures overlap: z = a (k - k*) s_k
    + b (t - t*) s_t with s_t = 0.8 s_k + 0.6 c (as a tacho edge and a piston effect move
    the same crank-angle cells)."""

    def __init__(self, k_true=4.0, t_true=6.0, a=0.3, b=0.5, n=200, noise=0.01, seed=0):
        super().__init__(k_true, a, n=n, noise=noise, seed=seed)
        self.library = {"knob": _Knob(), "tone": _Tone()}
        x = np.linspace(0, 3 * np.pi, n)
        self.s_k, self.s_t = np.sin(x), 0.8 * np.sin(x) + 0.6 * np.cos(2 * x)
        self.k_true, self.t_true, self.a, self.b = k_true, t_true, a, b

    def _comp(self, model):
        c = super()._comp({})
        k = model.get("knob", {}).get("k", 0.0)
        t = model.get("tone", {}).get("t", 0.0)
        c.z = (self.a * (k - self.k_true) * self.s_k + self.b * (t - self.t_true) * self.s_t
               + self.noise)[None, :]
        return c


def test_a_filter_named_first_is_refitted_under_the_model_term_after_it():
    # the tone explains more and is named first, taking the knob's share of the cells
    # (fitted alone it reads ~8); the knob after it is screened and fitted with the tone
    # refitted at every point (no simulation): both end at their truth. Held at its first
    # value (profile_filters off), the tone keeps the knob from its own value.
    def run(profile):
        prob = _ConfoundedProblem()
        sel = Selector(prob, [0], SelectorSettings(max_terms=2, min_explained=0.0, refine_1d=4,
                                                   fit_score_ratio=0.0, profile_filters=profile))
        return sel, sel.select()
    sel, res = run(True)
    tries = [h for h in sel.history if h["step"] == "try"]
    assert tries[1]["values"] == {"tone": pytest.approx({"t": 7.98}, abs=0.05)}   # alone: biased
    assert [h["candidate"] for h in sel.history if h["step"] == "add"] == ["tone", "knob"]
    assert res.model["knob"]["k"] == pytest.approx(4.0, abs=0.15)
    assert res.model["tone"]["t"] == pytest.approx(6.0, abs=0.15)
    lo, hi = res.ci95["tone"]["t"]
    assert lo < 6.0 < hi and hi < 7.5                # the refit's interval, not the first one's
    held, res_h = run(False)
    assert [h["candidate"] for h in held.history if h["step"] == "add"][0] == "tone"
    assert res_h.model["tone"]["t"] == pytest.approx(7.98, abs=0.05)
    assert abs(res_h.model["knob"]["k"] - 4.0) > 1.0
    assert res_h.chi2 > 100 * res.chi2


def test_only_the_model_candidates_screen_refits_the_filters_in_the_model():
    # a filter candidate screened on a model is itself the fit (its grid points must stay
    # where they are); a model candidate refits the model's one-parameter filters, not itself
    sel = Selector(_ConfoundedProblem(), [0], SelectorSettings())
    model = {"knob": {"k": 4.0}, "tone": {"t": 6.0}}
    assert sel.profiled(model, "tone") == []
    assert sel.profiled({"knob": {"k": 4.0}}, "tone") == []
    assert sel.profiled(model, "knob") == ["tone"]
    assert Selector(_ConfoundedProblem(), [0], SelectorSettings(profile_filters=False)).profiled(model, "knob") == []


def test_a_model_term_is_refitted_under_a_filter_added_after_it():
    # the mirror case: the knob explains more and is named first, taking the tone's share
    # (alone it reads ~6.6 for 4); the tone added on top holds it there and reads ~2.5 for 6.
    # Refitted under the tone (the tone refitted at each of its points), both end at truth
    def run(flag):
        prob = _ConfoundedProblem(a=0.5, b=0.3)
        sel = Selector(prob, [0], SelectorSettings(max_terms=2, min_explained=0.0, refine_1d=4,
                                                   fit_score_ratio=0.0, refit_under_filters=flag))
        return sel, sel.select()
    sel, res = run(True)
    assert [h["candidate"] for h in sel.history if h["step"] == "add"] == ["knob", "tone"]
    tries = [h for h in sel.history if h["step"] == "try"]
    assert tries[0]["values"]["knob"]["k"] == pytest.approx(6.58, abs=0.05)
    refit = [h for h in sel.history if h["step"] == "refit-under"]
    assert len(refit) == 1 and refit[0]["candidate"] == "knob" and refit[0]["kept"]
    assert list(res.model) == ["knob", "tone"]                 # the order they were named in
    assert res.model["knob"]["k"] == pytest.approx(4.0, abs=0.15)
    assert res.model["tone"]["t"] == pytest.approx(6.0, abs=0.15)
    lo, hi = res.ci95["knob"]["k"]
    assert lo < 4.0 < hi and hi < 5.0                          # the refit's profile, not the first
    moved = sel.evidence["knob"]["refitted_under"]
    assert moved["filter"] == "tone" and moved["k_before"] == pytest.approx(6.58, abs=0.05)
    assert moved["chi2_after"] < moved["chi2_before"]
    held, res_h = run(False)
    assert not [h for h in held.history if h["step"] == "refit-under"]
    assert res_h.model["knob"]["k"] == pytest.approx(6.58, abs=0.05)
    assert res_h.model["tone"]["t"] == pytest.approx(2.46, abs=0.1)
    assert res_h.chi2 > 100 * res.chi2


def test_a_model_term_is_not_refitted_under_another_model_term_or_when_it_would_not_improve():
    sel = Selector(_ConfoundedProblem(noise=0.0), [0], SelectorSettings())
    cur = sel.evaluate({"knob": {"k": 4.0}, "tone": {"t": 6.0}})
    calls = sel.p.calls
    assert sel.refit_under(cur, "knob") is cur                 # a model term added: nothing
    assert sel.p.calls == calls
    # at the joint optimum (the truth, no noise) already: the refit runs but is not kept
    out = sel.refit_under(cur, "tone")
    assert out is cur
    assert [h["kept"] for h in sel.history if h["step"] == "refit-under"] == [False]


class _KnobPressureProblem(_AnalyticProblem):
    """The analytic cells plus a pressure feature that moves with the knob too."""

    def __init__(self, *a, p_amp=1.5, **kw):
        super().__init__(*a, **kw)
        self.p_amp = p_amp

    def _comp(self, model):
        c = super()._comp(model)
        x = model.get("knob", {}).get("k", 0.0)
        c.pressure_z = np.array([self.p_amp * (x - self.x_true)])
        return c


@pytest.mark.parametrize("mode", ["all", "cells"])
def test_the_cells_inflation_divides_the_cells_and_under_cells_only_them(mode):
    prob = _KnobPressureProblem(x_true=4.0, amp=0.2)
    sel = Selector(prob, [0], SelectorSettings(inflation=mode))
    phi = sel.set_phi([_AnalyticProblem(4.0, 0.2)._comp({})])    # smooth cells: phi > 3
    assert phi > 3.0 and sel.cell_phi == phi
    f0, f1 = sel.evaluate({"knob": {"k": 0.0}}), sel.evaluate({"knob": {"k": 4.0}})
    cells = float(np.sum((0.2 * 4.0 * prob.shape) ** 2))
    pressure = (1.5 * 4.0) ** 2
    want = (cells + pressure) / phi if mode == "all" else cells / phi + pressure
    assert sel.lr_drop(f0, f1, "knob") == pytest.approx(want, rel=1e-9)
    n_cells = prob.shape.size
    assert f0.n / f0.phi == pytest.approx((n_cells + 1) / phi if mode == "all" else n_cells / phi + 1)


def test_on_cells_alone_both_inflation_modes_give_the_same_fit_bic_and_ci():
    out = {}
    for mode in ("all", "cells"):
        prob = _AnalyticProblem(x_true=4.0, amp=0.2, noise=0.01)
        sel = Selector(prob, [0], SelectorSettings(refine_1d=4, inflation=mode))
        sel.set_phi([prob._comp({"knob": {"k": 0.0}})])
        f = sel.fit(["knob"], [{"knob": {"k": v}} for v in np.linspace(0, 10, 9)])
        out[mode] = (f.model["knob"]["k"], f.bic, f.ci95["knob"]["k"])
    assert out["cells"][0] == pytest.approx(out["all"][0], rel=1e-9)
    assert out["cells"][1] == pytest.approx(out["all"][1], rel=1e-9)
    assert out["cells"][2] == pytest.approx(out["all"][2], rel=1e-6)


def test_an_unknown_inflation_mode_is_refused_by_name():
    from pistonslap.config import ConfigError
    with pytest.raises(ConfigError, match="inflation"):
        SelectorSettings(inflation="pressure")


class _ChanceKnobProblem(_TwoKnobProblem):
    """The knob's match is a chance feature of the first block of cycles: on the next block
    the recording shows none of it (so the knob fails its replication); the dial's is real."""

    def compare_next(self, models, ops, label=""):
        out = []
        for m in models:
            c = self._comp({**m, "knob": {"k": self.x_true}})
            out.append([c for _ in ops])
        return out


@pytest.mark.parametrize("fit_skipped", [True, False])
def test_a_candidate_skipped_beside_a_fit_that_then_fails_is_fitted_after_all(fit_skipped):
    prob = _ChanceKnobProblem(k_true=4.0, d_true=4.0, a=0.3, b=0.1)
    sel = Selector(prob, [0], SelectorSettings(max_terms=1, min_explained=0.0, refine_1d=4,
                                               fit_skipped=fit_skipped))
    res = sel.select()
    steps = [(h["step"], h.get("candidate")) for h in sel.history]
    assert ("skip", "dial") in steps and ("reject", "knob") in steps
    if fit_skipped:
        assert list(res.model) == ["dial"]
        assert res.model["dial"]["d"] == pytest.approx(4.0, abs=0.3)
        assert steps.index(("reject", "knob")) < steps.index(("add", "dial"))
    else:
        assert res.model == {}
