"""The main job's features: envelope features per recording (cached) and training rows."""
from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .common import _atomic_bytes, _key, _say

if TYPE_CHECKING:
    from .config import RunConfig


def signal_settings(cfg: RunConfig) -> dict:
    from ..cases.study import load_study
    # fs_hz: recordings diagnosed later are resampled to the rate the training features had
    return {"band_hz": [float(cfg.band_hz[0]), float(cfg.band_hz[1])], "n_harmonics": int(cfg.n_harmonics),
            "fs_hz": float(load_study(cfg.study).simulation.fs)}


def case_features(path: Path, case_id: str, settings: dict, cache: Path) -> dict:
    """Envelope features of one recording, cached as ``cache/<case>-<settings>.npz``.

    Reads the recording with :meth:`Recording.read` (never ``/truth``).
    Returns a dict of arrays: amplitude, phase_deg, mean, crank_deg, and
    speed_rpm / load_Nm (nominal, from the file) / tacho_rpm.
    """
    out = cache / f"{case_id}-{_key(settings)}.npz"
    if out.is_file():
        try:
            with np.load(out, allow_pickle=False) as z:
                return {k: z[k] for k in z.files}
        except (OSError, ValueError):
            pass  # torn or foreign file: recompute
    from ..recording import Recording
    from ..signal import envelope_features
    rec = Recording.read(path)
    f = envelope_features(rec, **settings)
    d = {"amplitude": f.amplitude, "phase_deg": f.phase_deg, "mean": f.mean, "crank_deg": f.crank_deg,
         "speed_rpm": np.float64(rec.speed_rpm), "load_Nm": np.float64(rec.load_Nm),
         "tacho_rpm": np.float64(f.speed_rpm)}
    import io
    buf = io.BytesIO()
    np.savez(buf, **d)
    _atomic_bytes(out, buf.getvalue())
    return d


def store_features(store, cases, settings, cache: Path, label: str) -> list[dict]:
    """Features of every case (in ``cases`` order) with the case id and its index params."""
    entries = store.entries()
    rows = []
    t0 = time.perf_counter()
    for i, c in enumerate(cases):
        f = case_features(store.path_of(c.case_id), c.case_id, settings, cache)
        rows.append({"case_id": c.case_id, "file": str(store.path_of(c.case_id)),
                     "params": entries[c.case_id]["params"], **f})
    _say(f"{label}: features of {len(rows)} recordings ({time.perf_counter() - t0:.1f} s)")
    return rows


def crank_map_reference(rows):
    """Crank-window maps of the training recordings (``rows`` from :func:`store_features`), with
    which ``pistonslap diagnose`` tells the firing TDC of a recording without pressure or cam and
    gives a second opinion on the cylinder (:mod:`pistonslap.classifiers.crank_maps`)."""
    from ..classifiers.crank_maps import CrankMapReference
    from ..recording import Recording
    t0 = time.perf_counter()
    cyl = [int((r["params"].get("slap_cylinders") or [0])[0]) for r in rows]
    ref = CrankMapReference.from_recordings((Recording.read(r["file"]) for r in rows), cyl)
    _say(f"crank-window maps of {len(rows)} training recordings ({time.perf_counter() - t0:.1f} s)")
    return ref


def base_feature_set(rows):
    """One FeatureSet row per simulated training case; labels from the study index."""
    from ..classifiers import FeatureSet
    ratio, cyl = [], []
    for r in rows:
        p = r["params"]
        f = np.asarray(p["clearance_factors"], dtype=float)
        slap = list(p.get("slap_cylinders") or [])
        ratio.append(float(f.max()) if slap else 1.0)
        cyl.append(int(slap[0]) if slap else 0)
    return FeatureSet(np.vstack([r["amplitude"] for r in rows]), np.vstack([r["phase_deg"] for r in rows]),
                      [float(r["speed_rpm"]) for r in rows], [float(r["load_Nm"]) for r in rows],
                      ratio, cyl, np.arange(len(rows)))


def choose_phase_harmonics(phase_selection, n: int, n_cylinders: int = 4) -> tuple[int, ...]:
    """The ``n`` best-clustered harmonics, making sure at least one is odd.

    An even harmonic (k cycles per 720 deg) cannot tell apart cylinders that
    fire 360 deg apart (1/4 and 3/2: their phases differ by k x 180 deg; seed
    section 3.4: harmonic 2 separates 1/4 from 3/2 only); an odd one can.
    A second odd harmonic was tried (a choice by simulation-only CV): PNN CV
    error 0.145 -> 0.162 on the paper study, so one is kept.
    """
    rank = [int(h) for h in phase_selection.ranking]
    chosen = rank[:n]
    if not any(h % 2 for h in chosen):
        odd = [h for h in rank if h % 2]
        if odd:
            chosen = chosen[:-1] + [odd[0]]
    return tuple(chosen)
