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
from pistonslap.explain.selector import Selector, SelectorSettings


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
