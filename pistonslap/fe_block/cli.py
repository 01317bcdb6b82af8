"""Commands of the block area: ``block-build`` (mesh, FE, Craig-Bampton, cache)."""
from __future__ import annotations


def register(subparsers):
    p = subparsers.add_parser("block-build", help="build (or load from the cache) a reduced flexible block")
    p.add_argument("block", nargs="?", default="3sfe",
                   help="block YAML path or name in pistonslap/data/blocks (default 3sfe)")
    p.add_argument("--engine", default=None, help="engine YAML path or name (default: the package's engine)")
    p.add_argument("--no-cache", action="store_true", help="rebuild and do not write the cache")
    p.set_defaults(func=_build)


def _build(args) -> int:
    from ..engine_model.engine import load_engine
    from .block import FlexibleBlock

    engine = load_engine(args.engine)
    blk = FlexibleBlock.for_engine(args.block, engine, use_cache=not args.no_cache)
    rm = blk.reduced()
    nb = rm.n_boundary
    fixed = rm.mode_hz[: len(rm.mode_hz) - nb]
    print(f"block {blk.config.name}: {blk.last_load['source']} in {blk.last_load['seconds']:.2f} s")
    print(f"  {len(fixed)} fixed-interface modes {fixed.min():.0f}..{fixed.max():.0f} Hz, "
          f"{nb} patch coordinates, {nb} correction vectors; {rm.info.get('n_dof_full', '?')} full DOFs")
    f, _ = rm.eigen()
    print("  first clamped-block modes (Hz): " + ", ".join(f"{x:.0f}" for x in f[:8]))
    print(f"  sensors: {', '.join(rm.sensor_names)}; cache: {blk.cache_path}")
    return 0
