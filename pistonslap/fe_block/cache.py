"""On-disk cache of reduced blocks, keyed by geometry, mesh, material, reduction,
sensors and the engine's bore layout.

Location: ``$PISTONSLAP_CACHE/blocks`` or ``~/.cache/pistonslap/blocks``.
Files are ``.npz`` written to a temporary name and moved into place.
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

from ..atomic import atomic_path
from ..config import to_mapping
from .config import BlockConfig
from .reduction import ReducedModel

#: bump when the meaning of cached arrays changes
CACHE_VERSION = 4


def cache_dir() -> Path:
    root = os.environ.get("PISTONSLAP_CACHE")
    base = Path(root) if root else Path.home() / ".cache" / "pistonslap"
    return base / "blocks"


def cache_key(cfg: BlockConfig, layout: dict) -> str:
    """Hash of everything the reduced matrices depend on (damping excluded: applied later)."""
    m = to_mapping(cfg)
    payload = {k: m[k] for k in ("geometry", "mesh", "material", "reduction", "accelerometers")}
    if payload["reduction"].get("patch_ties") == "xyz":  # the original treatment: keys stay as before
        payload["reduction"] = {k: v for k, v in payload["reduction"].items() if k != "patch_ties"}
    if payload["reduction"].get("correction_vectors", True):  # the default: keys stay as before
        payload["reduction"] = {k: v for k, v in payload["reduction"].items() if k != "correction_vectors"}
    payload["layout"] = {k: [round(float(x), 12) for x in np.atleast_1d(v)] for k, v in sorted(layout.items())}
    payload["version"] = CACHE_VERSION
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:24]


def save_reduced(path: Path, rm: ReducedModel) -> None:
    with atomic_path(path, suffix=".tmp.npz") as tmp:   # numpy keeps a name ending in .npz
        np.savez(tmp, M=rm.M, K=rm.K, mode_hz=rm.mode_hz,
                 patch_keys=np.array([f"{c}:{p}" for c, p in rm.patch_keys]),
                 patch_positions=rm.patch_positions, sensor_names=np.array(rm.sensor_names, dtype=str),
                 sensor_rows=rm.sensor_rows, sensor_positions=rm.sensor_positions,
                 info=json.dumps(rm.info))


def load_reduced(path: Path) -> ReducedModel:
    with np.load(path, allow_pickle=False) as d:
        keys = [(int(s.split(":")[0]), s.split(":")[1]) for s in d["patch_keys"].tolist()]
        return ReducedModel(M=d["M"], K=d["K"], mode_hz=d["mode_hz"], patch_keys=keys,
                            patch_positions=d["patch_positions"],
                            sensor_names=[str(s) for s in d["sensor_names"].tolist()],
                            sensor_rows=d["sensor_rows"], sensor_positions=d["sensor_positions"],
                            info=json.loads(str(d["info"])))
