"""Step 3, name: screen, fit and choose candidates (the optimiser, apart from the library).

The loop (after the toy checks in the project notes):

1. **Screen** every candidate not yet in the model by its sensitivity
   signature at the *current* fit (recomputed after each refit): for model
   physics a finite-difference probe ``u +- h`` per parameter (one
   simulation per probe and operating point), scored by the chi-square
   drop the best step along that signature would give
   (``(r.s)^2 / s.s``, the correlation of signature and residual); for
   post-simulation filters a coarse grid evaluated exactly (no simulation).
2. **Fit** the shortlisted ones: bounded least squares
   (:func:`scipy.optimize.least_squares`, ``trf``) in unit coordinates over
   the fit operating points, warm-started from the current model's values,
   with several starts (the probes / grid points, and the step the
   signature predicts) of which the best is refined.
3. **Choose** by BIC (``chi2 + k ln n``; the shared gain counts as a
   parameter in every model): forward selection while the best addition
   lowers BIC by more than ``bic_margin`` *and* explains at least
   ``min_explained`` of the located excess chi-square; then backward
   pruning (drop a term when the refit without it is no worse by BIC).
4. **Confidence**: CI95 from the Jacobian at the optimum,
   ``cov = s^2 (J^T J)^-1`` with ``s^2 = max(1, chi2/(n-p))`` (so misfit
   widens them); features are correlated, so these are optimistic.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy.optimize import least_squares

from .problem import Problem

__all__ = ["SelectorSettings", "FitResult", "Selector"]


@dataclass(frozen=True)
class SelectorSettings:
    max_terms: int = 2
    shortlist: int = 2
    probe: float = 0.15          #: probe step in unit coordinates
    two_sided_probes: bool = False  #: probe both directions (twice the simulations)
    grid_starts: int = 5         #: extra starts spread over a one-parameter model candidate's range
    fd_step: float = 0.03        #: Jacobian step in unit coordinates (model physics)
    fd_step_filter: float = 0.005  #: the same for post-simulation filters (cheap, sharp)
    max_nfev_model: int = 4      #: least-squares evaluations when simulations are involved
    max_nfev_filter: int = 25
    bic_margin: float = 10.0     #: extra BIC drop needed to add a term (correlated features)
    min_explained: float = 0.6   #: share of the located excess chi2 a new term must remove
    filter_grid: int = 12        #: frequencies in a filter candidate's screening grid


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

    @property
    def bic(self) -> float:
        return self.chi2 + self.k * math.log(max(self.n, 2))


class Selector:
    """Forward selection by BIC with backward pruning over a :class:`Problem`."""

    def __init__(self, problem: Problem, fit_ops: list[int], settings: SelectorSettings | None = None,
                 progress: Callable[[str], None] | None = None, sig_mask=None):
        self.p = problem
        self.ops = list(fit_ops)
        self.st = settings or SelectorSettings()
        self.progress = progress or (lambda m: None)
        self.history: list[dict] = []
        self.screens: list[list[dict]] = []
        #: (n_ops, n_bands, n_windows) cells of the located mismatch (for min_explained)
        self.sig_mask = sig_mask
        self.fit_seconds = 0.0
        self.screen_seconds = 0.0

    # -- helpers ------------------------------------------------------------
    def _params(self, names):
        return [(n, p) for n in names for p in self.p.library[n].parameters]

    def _model_from_u(self, names, base_model, u):
        model = {n: dict(base_model.get(n, {})) for n in names}
        for (n, p), x in zip(self._params(names), u):
            model[n][p.name] = p.from_unit(x)
        return model

    def _u_from_model(self, names, model):
        return np.array([p.to_unit(model[n][p.name]) for n, p in self._params(names)])

    def _result(self, model, comps, jac=None, nfev=0) -> FitResult:
        r = self.p.residual(comps)
        k = sum(self.p.library[n].n_params for n in model) + 1
        return FitResult(model=model, chi2=float(r @ r), n=r.size, k=k, comparisons=comps,
                         jac=jac, nfev=nfev)

    def evaluate(self, model: dict, label="") -> FitResult:
        comps = self.p.compare([model], self.ops, label)[0]
        return self._result(model, comps)

    def excess_on_mask(self, comps) -> float:
        if self.sig_mask is None:
            return float(sum(c.chi2 for c in comps))
        z = np.stack([c.z for c in comps])
        sc = sum(float(np.sum(c.scatter_z ** 2)) for c in comps)
        m = self.sig_mask
        return float(np.sum(z[m] ** 2) - m.sum()) + sc

    # -- fitting ------------------------------------------------------------
    def fit(self, names: list[str], start_models: list[dict], label: str = "") -> FitResult:
        """Bounded least squares of the parameters of ``names`` from the best of ``start_models``."""
        import time
        t0 = time.perf_counter()
        names = list(names)
        if not names:
            return self.evaluate({}, label)
        starts = [self._u_from_model(names, m) for m in start_models]
        # multiple starts: evaluate them together, refine the best
        res0 = self.p.compare([self._model_from_u(names, start_models[0], u) for u in starts],
                              self.ops, label + " starts")
        chis = [float(np.sum(self.p.residual(c) ** 2)) for c in res0]
        i0 = int(np.argmin(chis))
        x0 = np.clip(starts[i0], 0.0, 1.0)
        template = start_models[i0]
        has_model = any(self.p.library[n].kind == "model" for n in names)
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
        self.fit_seconds += time.perf_counter() - t0
        return out

    def _ci95(self, names, u, res: FitResult) -> dict:
        if res.jac is None or res.jac.size == 0:
            return {}
        J = res.jac
        p = J.shape[1]
        s2 = max(1.0, res.chi2 / max(res.n - p - 1, 1))
        cov = np.linalg.pinv(J.T @ J) * s2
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
        fr = pars["frequency_hz"]
        bands = self.p.rec_features[0].bands_hz
        fmax = min(fr.hi, float(bands[-1][1]))
        fmin = max(fr.lo, float(bands[0][0]))
        freqs = np.geomspace(fmin, fmax, self.st.filter_grid)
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

    def screen(self, current: FitResult, exclude: set) -> list[dict]:
        """Score each candidate not in the model; best first."""
        import time
        t0 = time.perf_counter()
        try:
            return self._screen(current, exclude)
        finally:
            self.screen_seconds += time.perf_counter() - t0

    def _screen(self, current: FitResult, exclude: set) -> list[dict]:
        r0 = self.p.residual(current.comparisons)
        chi0 = float(r0 @ r0)
        rows = []
        probes_models, probe_meta = [], []
        for name, cand in self.p.library.items():
            if name in exclude or name in current.model:
                continue
            if cand.kind == "filter":
                grid = self._filter_grid(cand, current.model)
                models = [{**current.model, name: g} for g in grid]
                comps = self.p.compare(models, self.ops, f"screen {name}")
                chis = [float(np.sum(self.p.residual(c) ** 2)) for c in comps]
                i = int(np.argmin(chis))
                rows.append({"candidate": name, "score": chi0 - chis[i], "start": grid[i],
                             "starts": [grid[i]], "method": "grid"})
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
        if probes_models:
            comps = self.p.compare(probes_models, self.ops, "sensitivities")
            best: dict = {}
            for (name, par, base, u0, u1), c in zip(probe_meta, comps):
                r1 = self.p.residual(c)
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
        self.screens.append([{k: v for k, v in r.items() if k in ("candidate", "score", "method",
                                                                   "correlation")} for r in rows])
        return rows

    # -- selection ----------------------------------------------------------
    def select(self, base: FitResult | None = None) -> FitResult:
        st = self.st
        cur = base or self.evaluate({}, "base model")
        excess0 = self.excess_on_mask(cur.comparisons)
        self.history.append({"step": "start", "model": [], "chi2": cur.chi2, "bic": cur.bic})
        rejected: set = set()
        while len(cur.model) < st.max_terms:
            rows = self.screen(cur, rejected)
            logn = math.log(max(cur.n, 2))
            short = [r for r in rows
                     if r["score"] > self.p.library[r["candidate"]].n_params * logn + st.bic_margin]
            short = short[:st.shortlist]
            if not short:
                self.progress("  no candidate's signature matches the remaining residual")
                break
            fits = []
            for r in short:
                name = r["candidate"]
                self.progress(f"  fitting {' + '.join(list(cur.model) + [name])} "
                              f"(screen score {r['score']:.1f})")
                starts = [{**cur.model, name: s} for s in r["starts"]]
                cand = self.p.library[name]
                if cand.kind == "model" and cand.n_params == 1 and st.grid_starts > 1:
                    # multiple starts over the whole range: slap responses are not smooth
                    # in every parameter, and a local refit can stop at a side minimum
                    par = cand.parameters[0]
                    for u in np.linspace(0.0, 1.0, st.grid_starts + 2)[1:-1]:
                        starts.append({**cur.model, name: {par.name: par.from_unit(u)}})
                f = self.fit(list(cur.model) + [name], starts, label=f"fit {name}")
                fits.append((f, name))
                self.history.append({"step": "try", "model": list(f.model), "chi2": f.chi2,
                                     "bic": f.bic, "values": f.model})
            f, name = min(fits, key=lambda t: t[0].bic)
            explained = (self.excess_on_mask(cur.comparisons) - self.excess_on_mask(f.comparisons)) \
                / max(excess0, 1e-9)
            ok = f.bic < cur.bic - st.bic_margin and explained >= st.min_explained
            self.history.append({"step": "add" if ok else "reject", "model": list(f.model),
                                 "chi2": f.chi2, "bic": f.bic, "explained": explained,
                                 "candidate": name})
            if not ok:
                self.progress(f"  best addition {name} does not pass (dBIC {f.bic - cur.bic:.1f}, "
                              f"explains {explained:.0%} of the located excess)")
                break
            self.progress(f"  added {name}: BIC {cur.bic:.1f} -> {f.bic:.1f}")
            f.evidence_step = {"delta_bic": f.bic - cur.bic, "explained": explained,
                               "screen_score": next(r["score"] for r in short if r["candidate"] == name)}
            cur = f
            cur_evidence = getattr(self, "evidence", {})
            cur_evidence[name] = f.evidence_step
            self.evidence = cur_evidence
        # backward pruning with warm starts
        changed = True
        while changed and len(cur.model) > 1:
            changed = False
            for name in list(cur.model):
                rest = {n: v for n, v in cur.model.items() if n != name}
                f = self.fit(list(rest), [rest], label=f"prune {name}")
                self.history.append({"step": "prune-try", "model": list(rest), "chi2": f.chi2,
                                     "bic": f.bic})
                if f.bic <= cur.bic:
                    self.progress(f"  pruned {name}: BIC {cur.bic:.1f} -> {f.bic:.1f}")
                    self.history.append({"step": "prune", "candidate": name, "bic": f.bic})
                    getattr(self, "evidence", {}).pop(name, None)
                    cur = f
                    changed = True
                    break
        return cur
