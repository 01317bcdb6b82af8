"""The main job's designs: the cases it simulates, and running them into case stores.

The training study (restricted to the configured grid and fault states), the
virtual rig's test recordings and its calibration recordings (normal
clearance, own seeds: never a test recording).
"""
from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import TYPE_CHECKING

from ..config import ConfigError
from .common import KEEP_CHANNELS, RunError, _atomic_bytes, _say

if TYPE_CHECKING:
    from .config import RunConfig


def _filter_states(states, grid_points, names):
    """Fault states restricted to the grid points (and names); empty ones dropped."""
    pts = set(grid_points)
    out = []
    for fs in states:
        if names is not None and fs.name not in names:
            continue
        if fs.operating_points is None:
            out.append(fs)
            continue
        ops = tuple(op for op in fs.operating_points if (float(op[0]), float(op[1])) in pts)
        if ops:
            out.append(dataclasses.replace(fs, operating_points=ops))
    return tuple(out)


def _grid(grid, speeds, loads):
    from ..cases.study import OperatingGrid
    s = tuple(x for x in grid.speeds_rpm if speeds is None or float(x) in {float(v) for v in speeds})
    q = tuple(x for x in grid.loads_Nm if loads is None or float(x) in {float(v) for v in loads})
    if not s or not q:
        raise ConfigError("speeds_rpm/loads_Nm", [speeds, loads],
                          f"a subset of {list(grid.speeds_rpm)} rpm x {list(grid.loads_Nm)} N m")
    return OperatingGrid(s, q)


def _simulation(sim, cfg: RunConfig, cycles: int | None = None):
    return dataclasses.replace(sim, cycles=cycles or cfg.cycles, warmup_cycles=cfg.warmup_cycles,
                               outputs="minimal", channels=KEEP_CHANNELS)


def resolve_block(ref: str, work: Path) -> str:
    """A block YAML path for ``ref``: a path, a bundled name, or (for "default"
    when nothing is bundled) the built-in :class:`BlockConfig` defaults written
    to ``work/blocks/default.yaml``."""
    from ..fe_block.config import DATA_DIR, BlockConfig, block_config_mapping
    p = Path(ref)
    if p.suffix and p.is_file():
        return str(p.resolve())
    if (DATA_DIR / f"{ref}.yaml").is_file():
        return str(DATA_DIR / f"{ref}.yaml")
    if ref == "default":
        import yaml
        out = work / "blocks" / "default.yaml"
        text = ("# written by pistonslap run: the built-in BlockConfig defaults (no bundled block)\n"
                + yaml.safe_dump(block_config_mapping(BlockConfig(name="default")), sort_keys=False))
        if not out.is_file() or out.read_text() != text:
            _atomic_bytes(out, text.encode())
        return str(out)
    raise ConfigError("block", ref, "a block YAML path, a bundled block name, or 'default'")


def training_cases(cfg: RunConfig, block_path: str):
    """The training study's cases (restricted as ``cfg`` says)."""
    from ..cases.study import expand_study, load_study
    st = load_study(cfg.study)
    grid = _grid(st.operating_points, cfg.speeds_rpm, cfg.loads_Nm)
    states = _filter_states(st.fault_states, grid.points(), cfg.fault_states)
    if not states:
        raise ConfigError("fault_states", cfg.fault_states, "names of the study's fault states")
    st = dataclasses.replace(st, operating_points=grid, fault_states=states, block=block_path,
                             simulation=_simulation(st.simulation, cfg, cfg.training_cycles))
    if cfg.engine is not None:
        st = dataclasses.replace(st, engine=resolve_engine(cfg.engine))
    return st, expand_study(st)


def _resolve(ref: str, load, field: str, allowed: str, missing: str | None = None) -> str:
    """A YAML path for ``ref`` (a path or a bundled name), checked to load with ``load``.

    ``missing``: the field of the error ``load`` raises for a file that is not there, whose
    own "allowed" (e.g. the bundled names) is then said alone instead of nested."""
    p = Path(ref)
    ref = str(p.resolve()) if p.suffix else ref
    try:
        load(ref)
    except (OSError, ValueError) as e:
        if missing is not None and isinstance(e, ConfigError) and e.field == missing:
            raise ConfigError(field, ref, e.allowed) from None
        raise ConfigError(field, ref, f"{allowed} ({e})") from None
    return ref


def resolve_study(ref: str) -> str:
    """A study YAML path for ``ref`` (a path or a bundled study name), checked to load."""
    from ..cases.study import load_study
    return _resolve(ref, load_study, "--study", "a study YAML file or a bundled study name")


def resolve_engine(ref: str) -> str:
    """An engine YAML path for ``ref`` (a path or a bundled engine name), checked to load."""
    from ..engine_model import load_engine
    return _resolve(ref, load_engine, "engine", "an engine YAML file or a bundled engine name")


def resolve_rig(ref: str) -> str:
    """A rig YAML path for ``ref`` (a path or a bundled rig name), checked to load."""
    from ..cases.rig import load_rig
    return _resolve(ref, load_rig, "--rig", "a rig YAML file that loads", missing="rig")


def _rig(cfg: RunConfig, block_path: str):
    from ..cases.rig import load_rig
    rig = load_rig(cfg.rig)
    return dataclasses.replace(rig, block=block_path, simulation=_simulation(rig.simulation, cfg))


def rig_cases(cfg: RunConfig, block_path: str):
    """The rig's test cases (blind labels; truth only inside the files)."""
    from ..cases.rig import expand_rig
    rig = _rig(cfg, block_path)
    grid = _grid(rig.operating_points, cfg.speeds_rpm, cfg.loads_Nm)
    design = _filter_states(rig.design, grid.points(), cfg.rig_states)
    design = tuple(d if d.operating_points is not None
                   else dataclasses.replace(d, operating_points=tuple(grid.points())) for d in design)
    if not design:
        raise ConfigError("rig_states", cfg.rig_states, "names of the rig design's test cases")
    return expand_rig(dataclasses.replace(rig, design=design, operating_points=grid))


def calibration_cases(cfg: RunConfig, block_path: str):
    """Normal-clearance rig runs for measuring run-to-run variation.

    Same rig (physics, block, measurement chain) as the test recordings, but a
    fault state of its own name, so every run draws its own seed: none of
    these is a test recording.
    """
    from ..cases.rig import expand_rig
    from ..cases.study import FaultState, OperatingGrid
    rig = _rig(cfg, block_path)
    pts = tuple((float(s), float(q)) for s, q in cfg.calibration_points)
    grid = OperatingGrid(tuple(sorted({s for s, _ in pts})), tuple(sorted({q for _, q in pts})))
    state = FaultState(name="calibration_normal", operating_points=pts,
                       seeds=tuple(range(cfg.calibration_repeats)))
    return expand_rig(dataclasses.replace(rig, name=rig.name + "_calibration", design=(state,),
                                          operating_points=grid))


def prebuild_blocks(cases, label: str) -> None:
    """Build (or load) each distinct flexible block once, here, before the workers start.

    The reduced matrices land in the block cache on disk, so the workers
    load them instead of all building the same block at once.
    """
    from ..cases.runner import build_block
    from ..cases.study import canonical_json
    from ..engine_model import Engine
    seen = set()
    for c in cases:
        blk = c.content.get("block")
        if not blk:
            continue
        eng = Engine.from_dict(c.content["engine"])
        key = canonical_json([blk["config"], eng.bore, eng.cylinder_spacing, eng.n_cylinders])
        if key in seen:
            continue
        seen.add(key)
        t = time.perf_counter()
        b = build_block(blk, eng)
        b.reduced()
        src = getattr(b, "last_load", {}).get("source", "memory")
        _say(f"{label}: block '{blk['name']}' ready ({len(b.reduced().mode_hz)} modes, {src}, "
             f"{time.perf_counter() - t:.0f} s)")


def simulate_cases(cases, store_dir: Path, label: str, *, workers=None, scheduler=None,
                   backend="local", progress=True):
    """Run (or resume) ``cases`` into a CaseStore; refuse to go on if any failed."""
    from ..cases.runner import run_cases
    from ..cases.store import CaseStore
    store = CaseStore(store_dir)
    entries = store.entries()
    prebuild_blocks([c for c in cases if not store.is_done(c.case_id, entries)], label)
    s = run_cases(cases, store, backend=backend, workers=workers, scheduler=scheduler,
                  retry_failed=True, progress=progress, label=label)
    if s.failed:
        first = next(iter(s.failures.items()))
        raise RunError(f"{label}: {s.failed} of {s.total} cases failed (first {first[0]}: {first[1]}); "
                       f"see {store_dir}/index.jsonl; run again to retry them")
    return store, s
