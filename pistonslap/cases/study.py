"""Studies: a YAML file that expands into simulation cases with content-derived ids.

A study names an engine, an operating-point grid, fault states (clearance
factor per cylinder, misfiring cylinders, extra physics), simulation
settings and seeds. :func:`expand_study` turns it into a list of
:class:`Case`; each case's id is a hash of everything that determines its
recording (the engine after overrides, operating point, misfire, simulation
settings, block, measurement chain, seed), so two studies that ask for the
same simulation share one case and a resumed study never repeats one.
Labels (study and fault-state names) are not part of the id.

Example (see ``pistonslap/data/studies/paper.yaml``)::

    name: tiny
    engine: toyota_3sfe            # bundled name or a path (relative to this file)
    block: null                    # block YAML name/path, or null for a rigid bore
    operating_points: {speeds_rpm: [2000], loads_Nm: [80]}
    simulation: {cycles: 1, warmup_cycles: 1, fs: 25600.0}
    seeds: [0]
    fault_states:
      - {name: healthy}
      - {name: slap_c1_x3, clearance_factors: [3, 1, 1, 1]}
"""
from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..config import (ConfigError, check_choice, check_positive, check_range, from_mapping,
                      load_yaml, to_mapping)

STUDY_DIR = Path(__file__).resolve().parents[1] / "data" / "studies"

#: bump when the meaning of a case's content changes (invalidates old ids on purpose)
CASE_SCHEMA = 1


@dataclass(frozen=True)
class OperatingGrid:
    """Full grid of operating points: every speed with every load."""
    speeds_rpm: tuple[float, ...]
    loads_Nm: tuple[float, ...]

    def __post_init__(self):
        if not self.speeds_rpm:
            raise ConfigError("speeds_rpm", [], "a non-empty list of speeds in rpm")
        if not self.loads_Nm:
            raise ConfigError("loads_Nm", [], "a non-empty list of loads in N m")
        for i, s in enumerate(self.speeds_rpm):
            check_range(f"speeds_rpm[{i}]", s, 100, 12000)
        for i, q in enumerate(self.loads_Nm):
            check_range(f"loads_Nm[{i}]", q, 0, 2000)

    def points(self) -> list[tuple[float, float]]:
        return [(float(s), float(q)) for s in self.speeds_rpm for q in self.loads_Nm]


@dataclass(frozen=True)
class Simulation:
    """Settings passed to :func:`pistonslap.engine_model.simulate` for every case."""
    cycles: int = 4                 #: engine cycles (720 deg each) recorded
    warmup_cycles: int = 1          #: cycles simulated first and discarded
    fs: float = 25600.0             #: Hz, sample rate of the recorded channels
    outputs: str = "standard"       #: which channels simulate produces
    channels: tuple[str, ...] | None = None  #: keep only these channels (None = all)
    step_s: float | None = None     #: s, solver step (None = simulate's default)

    def __post_init__(self):
        check_range("cycles", self.cycles, 1, 1000)
        check_range("warmup_cycles", self.warmup_cycles, 0, 100)
        check_range("fs", self.fs, 100, 1e7)
        if self.step_s is not None:
            check_range("step_s", self.step_s, 0, 1e-3, lo_open=True)
        if self.channels is not None and not self.channels:
            raise ConfigError("channels", [], "null (all channels) or a non-empty list of names")


@dataclass(frozen=True)
class FaultState:
    """One engine condition applied at (a subset of) the operating points."""
    name: str
    #: clearance as a multiple of the normal clearance, one per cylinder (None = all 1)
    clearance_factors: tuple[float, ...] | None = None
    misfire: tuple[int, ...] = ()   #: misfiring cylinders (1-based)
    #: only these [speed_rpm, load_Nm] points of the grid (None = the whole grid)
    operating_points: tuple[tuple[float, float], ...] | None = None
    physics: dict[str, Any] = field(default_factory=dict)  #: extra dotted engine overrides
    seeds: tuple[int, ...] | None = None  #: replaces the study's seeds for this state

    def __post_init__(self):
        if not self.name or not isinstance(self.name, str):
            raise ConfigError("name", self.name, "a non-empty string")
        if self.clearance_factors is not None:
            for i, f in enumerate(self.clearance_factors):
                check_range(f"clearance_factors[{i}]", f, 0, 50, lo_open=True)
        for i, c in enumerate(self.misfire):
            check_range(f"misfire[{i}]", c, 1, 16)
        if len(set(self.misfire)) != len(self.misfire):
            raise ConfigError("misfire", list(self.misfire), "distinct cylinder numbers")
        if self.seeds is not None and not self.seeds:
            raise ConfigError("seeds", [], "null or a non-empty list of integers")

    @property
    def slap_cylinders(self) -> tuple[int, ...]:
        """Cylinders (1-based) whose clearance is above normal."""
        if self.clearance_factors is None:
            return ()
        return tuple(i + 1 for i, f in enumerate(self.clearance_factors) if f > 1.0)


@dataclass(frozen=True)
class Study:
    """A set of simulations defined in one YAML file (see the module docstring)."""
    name: str
    operating_points: OperatingGrid
    fault_states: tuple[FaultState, ...]
    engine: str = "toyota_3sfe"     #: bundled engine name or a YAML path
    block: str | None = None        #: block YAML name or path (None = rigid bore)
    simulation: Simulation = field(default_factory=Simulation)
    seeds: tuple[int, ...] = (0,)
    physics: dict[str, Any] = field(default_factory=dict)  #: dotted engine overrides for all cases
    #: varied copies per case made later at the feature level (pistonslap.signal.vary)
    n_variations: int = 1
    description: str = ""
    base_dir: str = ""              #: folder relative paths are resolved against (set by load_study)

    def __post_init__(self):
        if not self.name:
            raise ConfigError("name", self.name, "a non-empty string")
        if not self.fault_states:
            raise ConfigError("fault_states", [], "a non-empty list of fault states")
        names = [f.name for f in self.fault_states]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ConfigError("fault_states", dup, "unique fault-state names")
        if not self.seeds:
            raise ConfigError("seeds", [], "a non-empty list of integers")
        check_range("n_variations", self.n_variations, 1, 1000)
        grid = set(self.operating_points.points())
        for i, fs in enumerate(self.fault_states):
            for j, op in enumerate(fs.operating_points or ()):
                if (float(op[0]), float(op[1])) not in grid:
                    raise ConfigError(f"fault_states[{i}].operating_points[{j}]", list(op),
                                      "a [speed_rpm, load_Nm] pair of the grid "
                                      f"{sorted(grid)}")

    def resolve(self, ref: str) -> str:
        """A relative file path in the study is relative to the study file."""
        p = Path(ref)
        if self.base_dir and not p.is_absolute() and (Path(self.base_dir) / p).exists():
            return str(Path(self.base_dir) / p)
        return ref


@dataclass(frozen=True)
class Case:
    """One simulation: everything needed to run it, plus labels.

    ``content`` is the plain-data description that the id hashes; ``labels``
    (study, fault state, slap cylinders, ...) are for the index only.
    """
    case_id: str
    content: dict
    labels: dict

    @property
    def speed_rpm(self) -> float:
        return self.content["speed_rpm"]

    @property
    def load_Nm(self) -> float:
        return self.content["load_Nm"]

    def summary(self) -> dict:
        """Flat parameters for the index (queryable with ``cases list``).

        A *blind* case (the virtual rig's) shows only what an experimenter
        would know: study, operating point and seed-free labels; its fault
        stays in the recording's ``/truth``.
        """
        c = self.content
        if self.labels.get("blind"):
            return {"study": self.labels.get("study", ""), "speed_rpm": c["speed_rpm"],
                    "load_Nm": c["load_Nm"], "blind": True}
        return {**self.labels, "speed_rpm": c["speed_rpm"], "load_Nm": c["load_Nm"],
                "clearance_factors": c["engine"]["clearance"]["factors"],
                "misfire": c["misfire"], "seed": c["seed"],
                "cycles": c["simulation"]["cycles"], "block": c["block"]["name"] if c["block"] else None}


# ------------------------------------------------------------------ loading ---

def study_file(name: str) -> Path:
    """Path of a bundled study (``"paper"`` -> ``pistonslap/data/studies/paper.yaml``)."""
    return STUDY_DIR / (name if name.endswith((".yaml", ".yml")) else name + ".yaml")


def load_study(path_or_name: str | Path) -> Study:
    """Load and validate a study YAML file (a path, or a bundled name such as ``"paper"``)."""
    p = Path(path_or_name)
    if not p.exists() and not p.parent.name and study_file(p.name).exists():
        p = study_file(p.name)
    data = load_yaml(p)
    data.setdefault("base_dir", str(p.resolve().parent))
    return from_mapping(Study, data, "study")


def study_from_mapping(data: dict, base_dir: str | Path = "") -> Study:
    data = dict(data)
    data.setdefault("base_dir", str(base_dir))
    return from_mapping(Study, data, "study")


# ------------------------------------------------------------------ hashing ---

def _canonical(obj) -> Any:
    """Plain JSON-able data with floats normalised (1 == 1.0, -0.0 == 0.0)."""
    if isinstance(obj, dict):
        return {str(k): _canonical(v) for k, v in sorted(obj.items(), key=lambda kv: str(kv[0]))}
    if isinstance(obj, (list, tuple)):
        return [_canonical(v) for v in obj]
    if isinstance(obj, bool) or obj is None or isinstance(obj, str):
        return obj
    if isinstance(obj, (int, float)) or hasattr(obj, "item"):
        v = float(obj.item() if hasattr(obj, "item") else obj)
        if not math.isfinite(v):
            raise ConfigError("case", v, "finite numbers only")
        return 0.0 if v == 0 else v
    return str(obj)


def canonical_json(obj) -> str:
    return json.dumps(_canonical(obj), sort_keys=True, separators=(",", ":"))


def content_key(obj) -> str:
    """16 hex digits of the sha256 of ``obj``'s canonical JSON: a cache key for plain data."""
    return hashlib.sha256(canonical_json(obj).encode()).hexdigest()[:16]


def case_id(content: dict) -> str:
    """Stable 16-hex-digit id of a case's content (sha256 of its canonical JSON)."""
    return hashlib.sha256(canonical_json({"schema": CASE_SCHEMA, **content}).encode()).hexdigest()[:16]


# ---------------------------------------------------------------- expansion ---

def block_content(ref: str | None, overrides: dict | None = None, base: Study | None = None) -> dict | None:
    """What identifies a block in a case: its name and its full validated configuration.

    The configuration goes into the id, so editing a block YAML gives new
    case ids; where the file lies does not.
    """
    if ref is None:
        return None
    path = base.resolve(ref) if base is not None else ref
    try:
        from ..fe_block.config import block_config_mapping, load_block_config
    except ImportError as e:  # pragma: no cover - fe_block is part of the package
        raise ConfigError("block", ref, f"a block loader (pistonslap.fe_block unavailable: {e})")
    cfg = load_block_config(path)
    if overrides:
        from ..config import replace_path
        for k, v in overrides.items():
            cfg = replace_path(cfg, k, v, "block.")
    # not the path: the same block found elsewhere (another checkout) is the same case
    return {"name": Path(str(ref)).stem, "config": block_config_mapping(cfg),
            "overrides": dict(overrides or {})}


def expand_study(study: Study, *, chain: dict | None = None,
                 extra_labels: dict | None = None) -> list[Case]:
    """All cases of ``study``, in a stable order (fault state, operating point, seed).

    Raises :class:`ConfigError` naming the fault state when an override is
    invalid for the engine (e.g. wrong number of clearance factors).
    ``chain`` (the virtual rig's measurement chain) is added to every case's
    content. Duplicate cases (same content) appear once.
    """
    from ..engine_model import load_engine
    base = load_engine(study.resolve(study.engine))
    try:
        if study.physics:
            base = base.with_overrides(dict(study.physics))
    except ConfigError as e:
        raise ConfigError(f"study.physics ({e.field})", e.value, e.allowed) from None
    block = block_content(study.block, base=study)
    sim = to_mapping(study.simulation)
    cases: list[Case] = []
    seen: set[str] = set()
    for i, fs in enumerate(study.fault_states):
        where = f"study.fault_states[{i}] ({fs.name})"
        over: dict[str, Any] = dict(fs.physics)
        if fs.clearance_factors is not None:
            over["clearance.factors"] = [float(f) for f in fs.clearance_factors]
        try:
            eng = base.with_overrides(over) if over else base
        except ConfigError as e:
            raise ConfigError(f"{where}: {e.field}", e.value, e.allowed) from None
        bad = [c for c in fs.misfire if c > eng.n_cylinders]
        if bad:
            raise ConfigError(f"{where}.misfire", bad, f"cylinders 1..{eng.n_cylinders}")
        eng_dict = eng.to_dict()
        ops = ([(float(a), float(b)) for a, b in fs.operating_points]
               if fs.operating_points is not None else study.operating_points.points())
        for speed, load in ops:
            for seed in (fs.seeds if fs.seeds is not None else study.seeds):
                content = {"engine": eng_dict, "speed_rpm": speed, "load_Nm": load,
                           "misfire": sorted(int(c) for c in fs.misfire), "seed": int(seed),
                           "simulation": sim, "block": block, "chain": chain}
                cid = case_id(content)
                if cid in seen:
                    continue
                seen.add(cid)
                labels = {"study": study.name, "fault_state": fs.name,
                          "slap_cylinders": list(fs.slap_cylinders),
                          # "normal" = normal clearance (misfiring or not), as the seed counts
                          "condition": "slap" if fs.slap_cylinders else "normal",
                          **(extra_labels or {})}
                cases.append(Case(cid, content, labels))
    return cases


def count_cases(cases: list[Case]) -> dict[str, int]:
    """Number of cases: ``total``, ``slap``, ``normal`` (normal clearance) and
    ``misfire`` (the normal-clearance cases with a misfiring cylinder)."""
    out = {"total": len(cases), "slap": 0, "normal": 0, "misfire": 0}
    for c in cases:
        out[c.labels["condition"]] += 1
        if c.labels["condition"] == "normal" and c.content["misfire"]:
            out["misfire"] += 1
    return out
