"""Feature selection (seed section 3.4).

Amplitude features: a genetic algorithm (pygad) searches subsets of exactly
``k`` features whose cross-validated score is best. The GA is run inside
the training part of every outer fold and the chosen subset is scored on
the held-out fold, so the reported score is honest (a GA scored on the data
it searched is optimistic). A final GA on all data gives the subset and its
ranking.

Phase features: harmonics whose phases cluster tightly (mean resultant
length close to 1) across operating points for a fault in one cylinder are
good localisation features. Harmonics that are multiples of the number of
cylinders are left out: a fault moved from one cylinder to the next shifts
harmonic k by ``k * 360 / n_cylinders`` deg, a whole turn for those.
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..atomic import atomic_write_text
from ..config import ConfigError
from ._checks import SignalError, check_int

__all__ = ["AmplitudeSelection", "PhaseSelection", "select_amplitude_features",
           "select_phase_features", "circular_resultant"]


def _atomic_write_json(path, obj) -> Path:
    return atomic_write_text(path, json.dumps(obj, indent=2))

def _plain(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return v


# ------------------------------------------------------------ amplitude GA ---

@dataclass(frozen=True)
class AmplitudeSelection:
    """Result of :func:`select_amplitude_features`.

    Attributes
    ----------
    selected : ndarray of int, shape (k,)
        Column indices (0-based) of the chosen features, most important first.
    names : list of str
        Their names (``feature_names`` or ``"A<harmonic>"`` = column + 1).
    importance : ndarray, shape (k,)
        Drop of the inner-CV score when that feature is left out of the
        final subset (larger = more important; sets the order).
    fitness : float
        Inner-CV score of the final subset on all data (optimistic).
    cv_scores : ndarray, shape (n_outer,)
        Honest scores: the GA ran on each outer training part, the subset
        was scored on the held-out part.
    fold_selected : ndarray of int, shape (n_outer, k)
    selection_frequency : ndarray, shape (n_features,)
        Fraction of outer folds whose subset contains each feature.
    scoring : str
    """

    selected: np.ndarray
    names: list
    importance: np.ndarray
    fitness: float
    cv_scores: np.ndarray
    fold_selected: np.ndarray
    selection_frequency: np.ndarray
    scoring: str
    params: dict = field(default_factory=dict)

    @property
    def cv_score(self) -> float:
        return float(np.mean(self.cv_scores))

    def format(self) -> str:
        lines = [f"GA amplitude selection: k={self.selected.size}, scoring={self.scoring}",
                 f"honest outer-CV score {self.cv_score:.4f} +- {np.std(self.cv_scores):.4f} "
                 f"(folds: {', '.join(f'{s:.3f}' for s in self.cv_scores)}); "
                 f"final inner-CV fitness {self.fitness:.4f}",
                 "rank  feature  importance  fold-frequency"]
        for r, (i, n, imp) in enumerate(zip(self.selected, self.names, self.importance), 1):
            lines.append(f"{r:4d}  {n:>7s}  {imp:10.4f}  {self.selection_frequency[i]:.2f}")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        d = _plain(asdict(self))
        d["cv_score"] = self.cv_score
        return d

    def save_json(self, path) -> Path:
        """Write the ranking as JSON (atomic)."""
        return _atomic_write_json(path, self.to_dict())


def _is_classification(y) -> bool:
    y = np.asarray(y)
    if y.dtype.kind in "OUSb":
        return True
    if y.dtype.kind in "iu":
        return True
    return bool(np.all(np.mod(y, 1) == 0) and np.unique(y).size <= max(10, y.size // 10))


def _splitter(cv, classification: bool, seed: int):
    from sklearn.model_selection import KFold, StratifiedKFold
    if isinstance(cv, (int, np.integer)) and not isinstance(cv, bool):
        n = check_int("cv", cv, 2)
        return (StratifiedKFold(n, shuffle=True, random_state=seed) if classification
                else KFold(n, shuffle=True, random_state=seed))
    if hasattr(cv, "split"):
        return cv
    raise ConfigError("cv", cv, "an integer >= 2 or a scikit-learn splitter")


class _RidgeProbe:
    """Standardised ridge classifier/regressor in plain numpy (the default fitness model).

    Fast enough to score thousands of subsets: the GA's fitness calls it
    inner_cv times per subset, and scikit-learn's per-call validation would
    dominate the run time.
    """

    def __init__(self, classification: bool, alpha: float = 1.0):
        self.classification = classification
        self.alpha = alpha

    def fit(self, X, y):
        self.mu_ = X.mean(axis=0)
        sd = X.std(axis=0)
        self.sd_ = np.where(sd > 0, sd, 1.0)
        Z = (X - self.mu_) / self.sd_
        if self.classification:
            self.classes_, yi = np.unique(y, return_inverse=True)
            T = np.eye(self.classes_.size)[yi] * 2.0 - 1.0
        else:
            T = np.asarray(y, dtype=float)[:, None]
        self.t0_ = T.mean(axis=0)
        A = Z.T @ Z + self.alpha * np.eye(Z.shape[1])
        self.w_ = np.linalg.solve(A, Z.T @ (T - self.t0_))
        return self

    def decision(self, X):
        return ((X - self.mu_) / self.sd_) @ self.w_ + self.t0_

    def score(self, X, y):
        d = self.decision(X)
        if self.classification:
            return float(np.mean(self.classes_[np.argmax(d, axis=1)] == y))
        y = np.asarray(y, dtype=float)
        ss = np.sum((y - y.mean()) ** 2)
        return float(1 - np.sum((y - d[:, 0]) ** 2) / ss) if ss > 0 else 0.0

    def __repr__(self):
        kind = "classifier" if self.classification else "regressor"
        return f"standardised ridge {kind} (numpy, alpha={self.alpha:g})"


def _make_fitter(estimator, scoring, classification):
    """(fit_score(Xtr, ytr, Xte, yte) -> float, description)."""
    if estimator is None:
        def fit_score(Xtr, ytr, Xte, yte):
            return _RidgeProbe(classification).fit(Xtr, ytr).score(Xte, yte)
        return fit_score, repr(_RidgeProbe(classification))
    from sklearn.base import clone
    from sklearn.metrics import check_scoring
    scorer = check_scoring(estimator, scoring=scoring)

    def fit_score(Xtr, ytr, Xte, yte):
        return float(scorer(clone(estimator).fit(Xtr, ytr), Xte, yte))
    return fit_score, repr(estimator)


def _ga_search(X, y, k, fit_score, splits, seed, generations, population):
    """Run pygad over subsets of exactly k columns; return (best subset, fitness, score function)."""
    import pygad

    cache: dict = {}

    def score(subset) -> float:
        key = tuple(sorted(int(i) for i in subset))
        if key not in cache:
            if len(set(key)) < len(key):
                cache[key] = -np.inf  # duplicates are not k features
            else:
                cols = list(key)
                cache[key] = float(np.mean([fit_score(X[tr][:, cols], y[tr], X[te][:, cols], y[te])
                                            for tr, te in splits]))
        return cache[key]

    n_features = X.shape[1]
    rng = np.random.default_rng(seed)
    init = np.array([rng.choice(n_features, size=k, replace=False) for _ in range(population)])
    ga = pygad.GA(num_generations=generations, num_parents_mating=max(2, population // 2),
                  fitness_func=lambda ga_, sol, idx: score(sol), initial_population=init,
                  gene_type=int, gene_space=list(range(n_features)), allow_duplicate_genes=False,
                  parent_selection_type="tournament", K_tournament=3, keep_elitism=2,
                  crossover_type="uniform", mutation_type="random", mutation_num_genes=1,
                  random_seed=int(seed), suppress_warnings=True)
    ga.run()
    # best seen over the whole run (the GA's last population may have lost it)
    best = max(cache.items(), key=lambda kv: kv[1])
    return np.array(best[0]), best[1], score


def select_amplitude_features(X, y, k: int = 10, *, cv=5, inner_cv=3, estimator=None, scoring=None,
                              seed: int = 0, generations: int = 30, population: int = 24,
                              feature_names=None) -> AmplitudeSelection:
    """Choose exactly ``k`` features by a GA with cross-validated fitness.

    Parameters
    ----------
    X : array_like, shape (n_samples, n_features)
        Candidate features, e.g. the 40 harmonic amplitudes per case.
    y : array_like, shape (n_samples,)
        Targets: class labels (detection) or values (severity).
    k : int
        Exactly this many features are chosen (seed: 10).
    cv : int or splitter
        Outer folds; the GA runs inside each training part.
    inner_cv : int
        Folds of the GA's fitness (cross-validated score) on a training part.
    estimator : scikit-learn estimator, optional
        Default: a standardised ridge classifier/regressor in numpy (fast;
        the GA scores thousands of subsets). Any scikit-learn estimator
        works, e.g. the project's MLP, at a much higher cost.
    scoring : str, optional
        scikit-learn scorer name; default accuracy or r2.
    seed : int
        Seeds the folds and the GA.
    generations, population : int
        GA budget.
    feature_names : list of str, optional
        Default ``A1..An`` (harmonic numbers).

    Returns
    -------
    AmplitudeSelection
    """
    X = np.asarray(X, dtype=float)
    y = np.asarray(y)
    if X.ndim != 2 or y.ndim != 1 or X.shape[0] != y.size:
        raise SignalError(f"X must be (n_samples, n_features) and y (n_samples,); got {X.shape} and {y.shape}")
    if not np.all(np.isfinite(X)):
        raise SignalError("X contains NaN or infinite values")
    n_features = X.shape[1]
    k = check_int("k", k, 1, n_features - 1) if n_features > 1 else check_int("k", k, 1, 1)
    generations = check_int("generations", generations, 1)
    population = check_int("population", population, 4)
    classification = _is_classification(y)
    default_scoring = "accuracy" if classification else "r2"
    if estimator is None and scoring not in (None, default_scoring):
        raise ConfigError("scoring", scoring, f"{default_scoring!r} with the default estimator "
                          "(pass an estimator for other scorers)")
    scoring = scoring or default_scoring
    outer = _splitter(cv, classification, seed)
    names = list(feature_names) if feature_names is not None else [f"A{i + 1}" for i in range(n_features)]
    if len(names) != n_features:
        raise ConfigError("feature_names", len(names), f"{n_features} names")

    fit_score, est_desc = _make_fitter(estimator, scoring, classification)
    cv_scores, fold_sel = [], []
    for f, (tr, te) in enumerate(outer.split(X, y)):
        inner = list(_splitter(inner_cv, classification, seed + 1 + f).split(X[tr], y[tr]))
        sub, _, _ = _ga_search(X[tr], y[tr], k, fit_score, inner, seed + 100 + f, generations, population)
        cv_scores.append(fit_score(X[tr][:, sub], y[tr], X[te][:, sub], y[te]))
        fold_sel.append(sub)
    inner = list(_splitter(inner_cv, classification, seed).split(X, y))
    best, fit, score = _ga_search(X, y, k, fit_score, inner, seed, generations, population)
    if k > 1:
        importance = np.array([fit - score(np.delete(best, i)) for i in range(k)])
    else:
        importance = np.array([fit])
    order = np.argsort(-importance, kind="stable")
    fold_sel = np.array(fold_sel, dtype=int)
    freq = np.array([(fold_sel == i).any(axis=1).mean() for i in range(n_features)])
    sel = best[order]
    return AmplitudeSelection(selected=sel, names=[names[i] for i in sel], importance=importance[order],
                              fitness=float(fit), cv_scores=np.array(cv_scores), fold_selected=fold_sel,
                              selection_frequency=freq, scoring=str(scoring),
                              params={"k": k, "inner_cv": inner_cv, "seed": seed,
                                      "generations": generations, "population": population,
                                      "estimator": est_desc})


# ---------------------------------------------------------------- phases ---

def circular_resultant(phases_deg, axis=-1):
    """Mean resultant length R (0..1) and mean direction (deg) of angles."""
    z = np.exp(1j * np.deg2rad(np.asarray(phases_deg, dtype=float)))
    m = z.mean(axis=axis)
    return np.abs(m), np.angle(m, deg=True)


@dataclass(frozen=True)
class PhaseSelection:
    """Result of :func:`select_phase_features`.

    Attributes
    ----------
    ranking : ndarray of int
        Candidate harmonic numbers (1-based), tightest clustering first.
    score : ndarray
        Mean within-label resultant length of each ranked harmonic (1 = all
        phases equal within each label).
    resultant : dict
        ``{label: R per ranked harmonic}``.
    mean_phase_deg : dict
        ``{label: mean phase (deg) per ranked harmonic}``.
    separation_deg : ndarray
        Smallest circular distance between label mean phases per ranked
        harmonic (NaN with one label): a localisation feature needs both
        tight clusters and separated labels.
    excluded : ndarray of int
        Harmonics left out (multiples of ``n_cylinders``).
    """

    ranking: np.ndarray
    score: np.ndarray
    resultant: dict
    mean_phase_deg: dict
    separation_deg: np.ndarray
    excluded: np.ndarray
    n_cylinders: int

    def top(self, n: int) -> np.ndarray:
        """The ``n`` best harmonic numbers."""
        return self.ranking[:n]

    def format(self) -> str:
        lines = [f"phase feature ranking (circular clustering; excluded multiples of {self.n_cylinders}: "
                 f"{', '.join(map(str, self.excluded)) or 'none'})",
                 "rank  harmonic  R(mean)  min-separation-deg"]
        for r, (h, s, d) in enumerate(zip(self.ranking, self.score, self.separation_deg), 1):
            lines.append(f"{r:4d}  {h:8d}  {s:7.3f}  {d:8.1f}")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return _plain(asdict(self))

    def save_json(self, path) -> Path:
        return _atomic_write_json(path, self.to_dict())


def select_phase_features(phases_deg, labels=None, *, n_cylinders: int = 4, max_harmonic: int = 10,
                          harmonics=None) -> PhaseSelection:
    """Rank harmonic phases by how tightly they cluster within each label.

    Parameters
    ----------
    phases_deg : array_like, shape (n_samples, n_harmonics)
        Phase of harmonic j+1 in column j (deg), one row per case (e.g. each
        operating point of a fault in some cylinder).
    labels : array_like, shape (n_samples,), optional
        Group of each row, normally the faulty cylinder; clustering is
        measured within each group (across its operating points). Default:
        one group.
    n_cylinders : int
        Harmonics that are multiples of this are excluded.
    max_harmonic : int
        Only harmonics 1..max_harmonic are candidates (the seed: 10; higher
        ones scatter n times more).
    harmonics : array_like of int, optional
        Harmonic number of each column (default 1..n_harmonics).

    Returns
    -------
    PhaseSelection
    """
    P = np.asarray(phases_deg, dtype=float)
    if P.ndim == 1:
        P = P[:, None]
    if P.ndim != 2 or P.shape[0] < 2:
        raise SignalError(f"phases_deg: expected (n_samples >= 2, n_harmonics), got {np.shape(phases_deg)}")
    if not np.all(np.isfinite(P)):
        raise SignalError("phases_deg contains NaN or infinite values")
    n_cylinders = check_int("n_cylinders", n_cylinders, 1)
    max_harmonic = check_int("max_harmonic", max_harmonic, 1)
    harm = np.arange(1, P.shape[1] + 1) if harmonics is None else np.asarray(harmonics, dtype=int)
    if harm.size != P.shape[1]:
        raise ConfigError("harmonics", harm.size, f"{P.shape[1]} harmonic numbers (one per column)")
    labels = np.zeros(P.shape[0], dtype=int) if labels is None else np.asarray(labels)
    if labels.shape != (P.shape[0],):
        raise SignalError(f"labels: expected shape ({P.shape[0]},), got {labels.shape}")
    in_range = harm <= max_harmonic
    excluded = harm[in_range & (harm % n_cylinders == 0)]
    cand = np.flatnonzero(in_range & (harm % n_cylinders != 0))
    if cand.size == 0:
        raise SignalError("no candidate harmonics left after excluding multiples of n_cylinders")
    groups = list(np.unique(labels))
    R, M, w = {}, {}, []
    for g in groups:
        r, m = circular_resultant(P[labels == g][:, cand], axis=0)
        R[g], M[g] = r, m
        w.append(np.count_nonzero(labels == g))
    w = np.asarray(w, dtype=float) / np.sum(w)
    score = np.sum([wi * R[g] for wi, g in zip(w, groups)], axis=0)
    if len(groups) > 1:
        mm = np.array([M[g] for g in groups])  # (n_groups, n_cand)
        d = np.abs((mm[:, None, :] - mm[None, :, :] + 180.0) % 360.0 - 180.0)
        iu = np.triu_indices(len(groups), 1)
        sep = d[iu].min(axis=0)
    else:
        sep = np.full(cand.size, np.nan)
    order = np.argsort(-score, kind="stable")
    key = (lambda g: g.item() if hasattr(g, "item") else g)
    return PhaseSelection(ranking=harm[cand][order], score=score[order],
                          resultant={key(g): R[g][order] for g in groups},
                          mean_phase_deg={key(g): M[g][order] for g in groups},
                          separation_deg=sep[order], excluded=excluded, n_cylinders=n_cylinders)
