"""Screening of the selector (step 3, name): each candidate's sensitivity signature.

:class:`ScreenSteps` scores every candidate not yet in the model at the
current fit (mixed into :class:`~.selector.Selector`; uses its ``p``, ``st``,
``ops``, ``screen_ops``, ``phi`` and the :class:`~.fits.FitSteps` methods): a
one-parameter candidate over an even grid of its bounds (the best ones again
on a finer grid; in later forward steps by superposition of the first grid),
a resonance filter over frequency x damping [x coupling] refined locally
around its best distinct points, other physics by a finite-difference probe.
"""
from __future__ import annotations

import math

import numpy as np

from .fits import FitResult

__all__ = ["ScreenSteps"]


def _resonance(cand) -> bool:
    """A post-simulation resonance (frequency x damping [x coupling]), screened on its own
    grid; other filters (e.g. ``tacho_offset``) are screened like one-parameter physics."""
    return any(p.name == "frequency_hz" for p in cand.parameters)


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


class ScreenSteps:
    """Screening candidates by their signature at the current fit (mixed into
    :class:`~.selector.Selector`)."""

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
        r0 = r0_all = self.wres(current.comparisons)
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
                chis = [float(np.sum(self.wres(c) ** 2)) for c in comps]
                # the starts are distinct on the coarse grid; refining moves each to the best
                # point of its own local grid (so they stay apart)
                seeds = _distinct_best(grid, chis, self.st.filter_starts)
                starts = [(chis[grid.index(b)], b) for b in seeds]
                if self.st.filter_refine:
                    local = [(k, g) for k, b in enumerate(seeds) for g in self._filter_local(cand, b)]
                    lcomps = self.p.compare([{**current.model, name: g} for _, g in local], self.ops,
                                            f"screen {name} (refined)")
                    for (k, g), c in zip(local, lcomps):
                        c2 = float(np.sum(self.wres(c) ** 2))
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
                r1 = self.wres(c)
                r0 = r0_all
                if self.p.cycles_for({name: base}) != self.p.cycles_for({}):
                    # a candidate simulated over more cycles is compared with the current
                    # model over as many (else averaging alone would look like a signature)
                    r0 = self.wres(self.absent(current, name).comparisons)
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
