"""Shared pieces of the main job: its error, messages, keys and JSON output."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from ..config import PistonslapError

#: channels kept from every simulation (the rest is not needed downstream)
KEEP_CHANNELS = ("accel", "tacho", "pressure_1")


class RunError(PistonslapError):
    """The main job cannot go on (the message says why and what to do)."""


def _key(obj) -> str:
    from ..cases.study import content_key
    return content_key(obj)


def _say(msg: str) -> None:
    print(f"pistonslap run: {msg}", file=sys.stderr, flush=True)


from ..atomic import atomic_write_bytes as _atomic_bytes


def write_json(path, obj) -> Path:
    """JSON (numpy-safe), written atomically."""
    path = Path(path)
    _atomic_bytes(path, json.dumps(_plain(obj), indent=1, allow_nan=False).encode())
    return path


def _plain(v):
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, np.ndarray):
        return [_plain(x) for x in v.tolist()]
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not np.isfinite(v):
        return None  # strict JSON (browsers' JSON.parse refuses NaN)
    if isinstance(v, Path):
        return str(v)
    return v
