"""The fitting problem: a model (chosen candidates with values) -> residuals.

A *model* is an ordered mapping ``{candidate_name: {parameter: value}}``.
:class:`Problem` turns models into engines (model candidates), simulates
them at the operating points of the recordings (through a cached
:class:`~.simulator.Simulator`), applies the filter candidates to the
simulated recordings, aligns them (:func:`~.features.align`) and compares
them with the recordings (:func:`~.locate.compare_all`, shared gain
profiled out). The optimiser (:mod:`.selector`) only sees residual vectors.
"""
from __future__ import annotations

import json
from typing import Callable

import numpy as np

from ..config import PistonslapError
from ..signal.resample import resample_recording
from ..signal.tacho import firing_guessed
from .features import Aligned, FeatureSpec, align
from .library import Candidate
from .locate import CompareSettings, Comparison, compare_all
from .simulator import SimJob, Simulator, job_key

__all__ = ["Problem", "model_key", "MIN_RECORDED_CYCLES"]

#: complete 720-deg cycles a recording must hold (its scatter is the yardstick)
MIN_RECORDED_CYCLES = 2
#: chi-square lead (model as given, one stroke against the other) below which the stroke
#: is called uncertain: a likelihood ratio under e^5 ~ 150
STROKE_MIN_DCHI2 = 10.0


def model_key(model: dict) -> str:
    return json.dumps({k: {p: round(float(v), 12) for p, v in vals.items()} for k, vals in model.items()},
                      sort_keys=True)


def _op_label(r) -> str:
    return f"{r.speed_rpm:g} rpm {r.load_Nm:g} N m"


def _pooled(a: Aligned, b: Aligned) -> Aligned:
    """Features of ``a`` and ``b`` (the same operating point) as one recording's cycles."""
    from dataclasses import replace

    def cat(x, y):
        return None if x is None or y is None else np.concatenate([x, y])
    return replace(a, energy=np.concatenate([a.energy, b.energy], axis=1),
                   envelope_cycles=np.concatenate([a.envelope_cycles, b.envelope_cycles]),
                   pressure_peak_Pa=cat(a.pressure_peak_Pa, b.pressure_peak_Pa),
                   pressure_peak_deg=cat(a.pressure_peak_deg, b.pressure_peak_deg),
                   notes=list(a.notes) + list(b.notes[1:]))


def _common_spec(spec: FeatureSpec, recordings, sim_fs: float) -> FeatureSpec:
    """``spec`` with the bands every recording and the simulation can carry.

    Recording and simulation must be compared band for band; a band above
    0.45 fs of the slowest-sampled signal is clipped or dropped for all
    (a 12.8 kHz recording keeps 400-5760 Hz of a 25.6 kHz simulation's bank).
    """
    from dataclasses import replace
    chans = [r[spec.channel] for r in recordings if spec.channel in r]
    fs = min([float(c.fs) for c in chans] + [float(sim_fs)])
    bands = tuple(spec.bands_for(fs))
    lo, hi = spec.common_band_hz
    return replace(spec, bands_hz=bands, common_band_hz=(lo, min(hi, 0.45 * fs)))


class Problem:
    """Recordings + base engine + library + simulator.

    Parameters
    ----------
    engine : Engine
        The model as the user believes it.
    recordings : list of Recording
        One per operating point.
    library : list of Candidate
    simulator : Simulator
    spec : FeatureSpec
    settings : CompareSettings
    base_cycles : int
        Engine cycles per simulation (candidates may ask for more, e.g. scatter).
    """

    def __init__(self, engine, recordings, library: list[Candidate], simulator: Simulator,
                 spec: FeatureSpec | None = None, settings: CompareSettings | None = None,
                 base_cycles: int = 2, progress: Callable[[str], None] | None = None):
        self.engine = engine
        recordings = list(recordings)
        self.library = {c.name: c for c in library}
        self.simulator = simulator
        self.spec = _common_spec(spec or FeatureSpec(), recordings, simulator.settings.fs)
        # the filter bank at the simulation's rate for both (a digital band at another fs has
        # other skirts; see pistonslap.signal.resample)
        fs = float(simulator.settings.fs)
        self.recordings = [r if all(c.fs == fs for c in r.channels.values()) else resample_recording(r, fs)
                           for r in recordings]
        self.settings = settings or CompareSettings()
        self.base_cycles = int(base_cycles)
        self.progress = progress or (lambda m: None)
        feats = [align(r, self.spec) for r in self.recordings]
        for k, (r, f) in enumerate(zip(self.recordings, feats)):
            # the recording's cycle-to-cycle scatter is the noise floor: one cycle has none
            # (a 1.5-cycle null recording was read as two "unexplained" rings)
            if f.energy.shape[1] < MIN_RECORDED_CYCLES:
                raise PistonslapError(
                    f"recording {k + 1} ({_op_label(r)}): {f.energy.shape[1]} complete engine "
                    f"cycle(s) away from the file's ends; allowed: >= {MIN_RECORDED_CYCLES} "
                    f"(record at least {MIN_RECORDED_CYCLES} x 720 deg plus ~10 ms at each end)")
        #: what pooling did (duplicates dropped, repeats pooled), for the report
        self.pooling: list[str] = []
        #: per operating point, its recordings as (index given, Recording, Aligned)
        self._members: list[list[tuple]] = []
        self.recordings, self.rec_features = self._pool(self.recordings, feats)
        self.op_labels = [_op_label(r) for r in self.recordings]
        self._feat: dict = {}
        self.n_evaluations = 0
        #: per operating point, the empirical-null scale of the cell z's (1 = as computed);
        #: set once from the model as given by :meth:`calibrate` and then kept fixed, so no
        #: candidate can improve its fit by widening the yardstick
        self.z_scale = np.ones(len(self.recordings))
        self.calibration: list[dict] = []
        #: per operating point, a multi-cycle run of the model as given (:meth:`set_reference`)
        self.ref_features: list = [None] * len(self.recordings)
        self.model_var: list = [None] * len(self.recordings)
        self.reference_cycles = 0
        self._feat_next: dict = {}

    def _pool(self, recordings, feats):
        """One entry per operating point: repeats pooled, duplicates dropped.

        Each operating point is simulated once and every recording there is compared with
        that one simulation, so two recordings at one point compared apart would count the
        model's error there twice (the located mismatch's sums over operating points assume
        independent points: a null trial given twice read "unexplained"). Their cycles are
        pooled instead: one recording with more cycles. A file given twice (the same
        vibration samples) is used once: pooled, its copies would narrow the noise floor.
        Operating points match on the stated speed to 1 rpm and load to 0.1 N m.
        """
        import hashlib
        out_r, out_f, where, seen = [], [], {}, {}
        for k, (r, f) in enumerate(zip(recordings, feats)):
            digest = hashlib.sha256(np.ascontiguousarray(r[self.spec.channel].data).tobytes()).hexdigest()
            if digest in seen:
                self.pooling.append(f"recording {k + 1} holds the same vibration samples as recording "
                                    f"{seen[digest] + 1}: used once")
                continue
            seen[digest] = k
            key = (round(float(r.speed_rpm)), round(float(r.load_Nm), 1))
            if key in where:
                i = where[key]
                out_f[i] = _pooled(out_f[i], f)
                self._members[i].append((k, r, f))
                self.pooling.append(f"recording {k + 1} is at the operating point of an earlier one "
                                    f"({_op_label(r)}): their cycles are pooled "
                                    f"({out_f[i].n_cycles} in all)")
                continue
            where[key] = len(out_r)
            out_r.append(r)
            out_f.append(f)
            self._members.append([(k, r, f)])
        return out_r, out_f

    def choose_strokes(self) -> list[str]:
        """Start guessed cycles at the stroke the model as given matches; returns notes.

        A once-per-revolution tacho marks both of cylinder 1's TDCs. Without
        ``pressure_1`` (or a cam channel) the firing one is guessed from the
        vibration, and the guess fails often enough (11 of the virtual rig's 88
        recordings, mostly at 3000 rpm) that a recording 360 deg off the model
        would read as missing physics everywhere. Here each such recording is
        compared with the model's reference run (:meth:`set_reference`, which
        must come first) starting at either TDC, on as many cycles each, and the
        stroke with the lower chi-square is kept. Measured with pressure removed
        (session 16): the blinded benchmark's 200 recordings of four seeds, 197
        right where the vibration's guess had 170; the rig's 48 normal ones 46
        against 44 (its slap faults, a faulty engine against a healthy model,
        30 of 40 against 33). A lead under :data:`STROKE_MIN_DCHI2` is called
        uncertain in the note.
        """
        from dataclasses import replace
        from functools import reduce
        notes = []
        for o, members in enumerate(self._members):
            ref = self.ref_features[o]
            if ref is None or not any(firing_guessed(f.firing_method) for _, _, f in members):
                continue
            feats = []
            for k, rec, f in members:
                if not firing_guessed(f.firing_method):
                    feats.append(f)
                    continue
                try:
                    g = align(rec, self.spec, other_stroke=True)
                except PistonslapError:
                    g = None
                n = min(f.n_cycles, g.n_cycles) if g is not None else 0
                where = f"{self.op_labels[o]}, recording {k + 1}: no pressure_1 or cam channel"
                if n < MIN_RECORDED_CYCLES:
                    feats.append(f)
                    notes.append(f"{where}; the firing TDC is the vibration's guess ({f.notes[0]})")
                    continue
                # on as many cycles each: a shorter one has a wider noise floor and a lower chi2
                c_keep, c_other = (compare_all([x.cycles(slice(0, n))], [ref], self.settings,
                                               model_vars=[self.model_var[o]], sim_refs=[ref])[0].chi2
                                   for x in (f, g))
                pick, other = (g, c_keep) if c_other < c_keep else (f, c_other)
                lead = abs(c_keep - c_other)
                how = ("the vibration's guess" if pick is f else
                       "one revolution after the vibration's guess")
                sure = ("" if lead >= STROKE_MIN_DCHI2 else
                        f"; UNCERTAIN (lead under {STROKE_MIN_DCHI2:g}): were it wrong, the recording "
                        "would sit 360 deg off the model and its mismatch would read as missing physics")
                notes.append(f"{where}; firing TDC told by matching the model as given: {how}, "
                             f"chi2 {min(c_keep, c_other):.1f} against {other:.1f} one revolution "
                             f"off{sure}")
                feats.append(replace(pick, firing_method="model as given"))
            self.rec_features[o] = reduce(_pooled, feats)
        return notes

    def set_reference(self, ops: list[int], cycles: int = 3, label: str = "reference") -> None:
        """Simulate the model as given over ``cycles`` cycles at ``ops``: its own
        cycle-to-cycle scatter joins the yardstick (:func:`~.locate.model_spread`),
        fixed from here on for every candidate."""
        from .locate import model_spread
        jobs = [SimJob(self.engine, self.recordings[o].speed_rpm, self.recordings[o].load_Nm,
                       max(int(cycles), 2), self.simulator.settings.seed) for o in ops]
        recs = self.simulator.run(jobs, label=label)
        self.reference_cycles = max(int(cycles), 2)
        if jobs and self.cycles_for({}) < jobs[0].cycles:
            # the model as given over fewer cycles is the start of these runs: no simulation
            for j in jobs:
                self.simulator.derive_prefix(j, SimJob(j.engine, j.speed_rpm, j.load_Nm,
                                                       self.cycles_for({}), j.seed))
        for o, r in zip(ops, recs):
            f = align(r, self.spec)
            self.ref_features[o] = f
            self.model_var[o] = model_spread(f, self.settings.shrink_dof)

    def calibrate(self, comps: list[Comparison], ops: list[int], max_scale: float | None = None) -> list[dict]:
        """Set :attr:`z_scale` from the model as given (Efron's empirical null, central matching).

        Under "nothing missing" the cell z's of an operating point scatter
        around 0 with a spread set by what the yardstick does not know (a
        block that differs slightly, tacho jitter, the few-cycle scatter
        estimate). Their robust spread (1.4826 MAD, ignoring the tails where
        a localised effect lives) over the *active* cells (recording energy
        above 4x the band's additive noise: quiet cells agree trivially)
        estimates it; the z's are divided by it, never by less than 1 (the
        yardstick is never tightened) nor more than ``max_scale``
        (``settings.empirical_null_max``): a mismatch broad enough to widen
        the spread more is itself evidence (a real effect moves many cells),
        not noise. The caller recomputes its comparisons afterwards.
        """
        if max_scale is None:
            max_scale = self.settings.empirical_null_max
        out = []
        for c, o in zip(comps, ops):
            z_all = np.asarray(c.z, float) * self.z_scale[o]
            active = np.exp(c.f_rec) > 4.0 * np.asarray(c.noise)[:, None]
            z = z_all[active] if active.sum() >= 20 else z_all.ravel()
            med = float(np.median(z))
            mad = 1.4826 * float(np.median(np.abs(z - med)))
            s = float(min(max(mad, 1.0), max_scale))
            self.z_scale[o] = s
            out.append({"operating_point": self.op_labels[o], "median_z": med, "mad_z": mad,
                        "scale": s, "active_cells": int(z.size)})
        self.calibration = out
        return out

    # -- model -> engine / simulation --------------------------------------
    def engine_for(self, model: dict):
        eng = self.engine
        for name, vals in model.items():
            c = self.library[name]
            if c.kind == "model":
                eng = c.apply(eng, vals)
        return eng

    def cycles_for(self, model: dict) -> int:
        n = self.base_cycles
        for name, vals in model.items():
            c = self.library[name]
            # in the model at all (even at "absent"): simulated as the candidate needs, so
            # the points of its profile are comparable
            if c.kind == "model":
                n = max(n, c.min_cycles)
        return n

    def _filters(self, model: dict):
        return [(self.library[n], v) for n, v in model.items() if self.library[n].kind == "filter"]

    def features(self, models: list[dict], ops: list[int], label: str = "") -> list[list[Aligned]]:
        """Simulated features, ``out[i][j]`` for ``models[i]`` at operating point ``ops[j]``."""
        jobs = []
        for m in models:
            eng = self.engine_for(m)
            cyc = self.cycles_for(m)
            for o in ops:
                r = self.recordings[o]
                jobs.append(SimJob(eng, r.speed_rpm, r.load_Nm, cyc, self.simulator.settings.seed))
        keys = [job_key(j, self.simulator.settings) for j in jobs]
        # only simulate what has no aligned feature cached for its filter combination
        out_flat = []
        pending = []
        for i, m in enumerate(models):
            fkey = model_key({n: v for n, v in m.items() if self.library[n].kind == "filter"})
            for j, o in enumerate(ops):
                idx = i * len(ops) + j
                k = (keys[idx], fkey)
                out_flat.append(self._feat.get(k))
                if out_flat[-1] is None:
                    pending.append((idx, k, m))
        if pending:
            uniq = {}
            for idx, k, m in pending:
                uniq.setdefault(keys[idx], jobs[idx])
            ulist = list(uniq)
            rec_list = self.simulator.run([uniq[k] for k in ulist], label=label)
            by_key = dict(zip(ulist, rec_list))
            for idx, k, m in pending:
                rec = by_key[keys[idx]]
                for c, v in self._filters(m):
                    rec = c.transform(rec, v)
                f = align(rec, self.spec)
                self._feat[k] = f
                out_flat[idx] = f
        self.n_evaluations += len(models)
        return [out_flat[i * len(ops):(i + 1) * len(ops)] for i in range(len(models))]

    def compare(self, models: list[dict], ops: list[int], label: str = "") -> list[list[Comparison]]:
        feats = self.features(models, ops, label)
        return [self._compared(f, ops) for f in feats]

    def _compared(self, sims: list[Aligned], ops: list[int]) -> list[Comparison]:
        """The recordings at ``ops`` against ``sims`` (one per op), on the fixed yardstick."""
        return self._scaled(compare_all([self.rec_features[o] for o in ops], sims, self.settings,
                                        model_vars=[self.model_var[o] for o in ops],
                                        sim_refs=[self.ref_features[o] for o in ops]), ops)

    def _scaled(self, comps: list[Comparison], ops: list[int]) -> list[Comparison]:
        """Apply the fixed empirical-null scale of each operating point (:meth:`calibrate`)."""
        for c, o in zip(comps, ops):
            if self.z_scale[o] != 1.0:
                c.z = c.z / self.z_scale[o]
                c.sigma = c.sigma * self.z_scale[o]
        return comps

    def _next_job(self, model: dict, o: int):
        """(feature key, job, cycles n) of ``model``'s run at ``o`` for twice its cycles."""
        eng, n = self.engine_for(model), self.cycles_for(model)
        r = self.recordings[o]
        job = SimJob(eng, r.speed_rpm, r.load_Nm, 2 * n, self.simulator.settings.seed)
        fkey = model_key({k: v for k, v in model.items() if self.library[k].kind == "filter"})
        return (job_key(job, self.simulator.settings), fkey), job, n

    def compare_next(self, models: list[dict], ops: list[int], label: str = "") -> list[list[Comparison]]:
        """Like :meth:`compare`, on the *next* block of simulated cycles: each model run for
        twice its cycles and judged on the second half only (a replication: the slap model is
        chaotic, so one block of cycles can match a recording's local feature by chance).
        The model as given takes them from its reference run when that is long enough."""
        jobs, todo, keys = {}, [], []
        for m in models:
            keys.append([])
            for o in ops:
                k, job, n = self._next_job(m, o)
                keys[-1].append(k)
                if k in self._feat_next:
                    continue
                if self.reference_cycles > job.cycles:
                    self.simulator.derive_prefix(
                        SimJob(job.engine, job.speed_rpm, job.load_Nm, self.reference_cycles, job.seed), job)
                jobs.setdefault(k[0], job)
                todo.append((k, m, n))
        if todo:
            ulist = list(jobs)
            by_key = dict(zip(ulist, self.simulator.run([jobs[k] for k in ulist], label=label)))
            for k, m, n in todo:
                rec = by_key[k[0]]
                for c, v in self._filters(m):
                    rec = c.transform(rec, v)
                self._feat_next[k] = align(rec, self.spec).cycles(slice(n, 2 * n))
        return [self._compared([self._feat_next[k] for k in ks], ops) for ks in keys]

    @staticmethod
    def residual(comps: list[Comparison]) -> np.ndarray:
        return np.concatenate([c.residual_vector() for c in comps])

    @staticmethod
    def chi2(comps: list[Comparison]) -> float:
        return float(sum(c.chi2 for c in comps))
