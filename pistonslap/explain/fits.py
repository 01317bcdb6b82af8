"""Fits of the selector (step 3, name): one-parameter surrogate fits, least squares and CI95s.

:class:`FitSteps` holds how a model is evaluated and fitted for
:class:`~.selector.Selector` (it is mixed into it and uses its ``p``
(the :class:`~.problem.Problem`), ``st`` (settings), ``ops`` (fit points) and
``phi``). A one-parameter model candidate is fitted on a surrogate of its
residual vector (:meth:`FitSteps._fit_1d`), filters by bounded least squares
in unit coordinates (:meth:`FitSteps._fit_ls`); one-parameter filters already
in the model are refitted warm where a model candidate is evaluated
(:meth:`FitSteps.compare_profiled`). Confidence intervals: the profile
interval of a one-parameter fit, widened by the objective's roughness
(:meth:`FitSteps.widen_ci`), or ``s^2 phi (J^T J)^-1`` from the Jacobian.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy.optimize import least_squares

__all__ = ["FitResult", "FitSteps"]


@dataclass
class FitResult:
    """A model evaluated (or fitted) at the fit points: its terms' values, chi2 and the
    comparisons it came from, with what the report and the tests need."""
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


class FitSteps:
    """Evaluating and fitting models on the selector's problem (mixed into
    :class:`~.selector.Selector`; uses its ``p``, ``st``, ``ops``, ``phi``, ``cell_weight``,
    ``progress``)."""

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
        return self.wres(comps)

    def wres(self, comps) -> np.ndarray:
        """The full residual of ``comps`` as the selector weighs it: with
        ``inflation="cells"`` the crank-window x band cells (first in each comparison's
        vector, :func:`.locate._residual_vector`) times ``cell_weight``, the rest as they are."""
        w = self.cell_weight
        if w == 1.0:
            return self.p.residual(comps)
        parts = []
        for c in comps:
            r = np.array(c.residual_vector(), dtype=float)
            r[:np.size(c.z)] *= w
            parts.append(r)
        return np.concatenate(parts)

    def n_eff(self, comps, name: str | None = None):
        """Number of features of :meth:`res` (``name``'s), each counted by its squared weight."""
        if name is not None and self.features_of(name) == "scatter":
            return self.res(comps, name).size
        n = self.p.residual(comps).size
        if self.cell_weight == 1.0:
            return n
        cells = sum(np.size(c.z) for c in comps)
        return float(n - cells + cells * self.cell_weight ** 2)

    def phi_of(self, name: str | None) -> float:
        # the few scatter features (one per band) are treated as independent
        return 1.0 if name is not None and self.features_of(name) == "scatter" else self.phi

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
        r = self.wres(comps)
        k = sum(self.p.library[n].n_params for n in model) + 1
        return FitResult(model=model, chi2=float(r @ r), n=self.n_eff(comps), k=k, comparisons=comps,
                         jac=jac, nfev=nfev, phi=self.phi)

    def evaluate(self, model: dict, label="") -> FitResult:
        comps = self.p.compare([model], self.ops, label)[0]
        return self._result(model, comps)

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
            r = self.wres(c)
            f = self._fit_ls(names, self._u_from_model(names, m), m, False, f"{label} (filters refitted)")
            out.append((f.model, f.comparisons, f) if f.chi2 < float(r @ r) else (m, c, None))
        return out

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
        chis = [float(np.sum(self.wres(c) ** 2)) for c in res0]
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
                    cache[x.tobytes()] = self.wres(c)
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
            masked = FitResult(model=model, chi2=chi2, n=self.n_eff(comps, name), k=out.k, comparisons=comps,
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
