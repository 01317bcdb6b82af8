"""Command-line commands of the engine model.

``pistonslap simulate``  one simulated operating point -> a recording (HDF5), optional plots
(the pressure commands live in :mod:`.pressure_cli`).
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

from ..config import ConfigError


def _parse_clearance(items, n_cyl: int) -> list[float] | None:
    if not items:
        return None
    factors = [1.0] * n_cyl
    for item in items:
        cyl, sep, fac = item.partition(":")
        try:
            c = int(cyl)
            f = float(fac)
        except ValueError:
            raise ConfigError("--clearance", item, "CYL:FACTOR, e.g. 1:3 (cylinder 1 at 3x normal clearance)") from None
        if not sep or not 1 <= c <= n_cyl:
            raise ConfigError("--clearance", item, f"CYL:FACTOR with CYL in 1..{n_cyl}")
        factors[c - 1] = f
    return factors


def _parse_sets(items) -> dict[str, str]:
    out = {}
    for item in items or ():
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise ConfigError("--set", item, "NAME=VALUE with a dotted engine field, e.g. contact.stiffness=2e10")
        out[name.strip()] = value.strip()
    return out


def build_engine(args):
    """Engine from ``--engine``, ``--set`` and ``--clearance`` (all validated)."""
    from .engine import load_engine
    eng = load_engine(args.engine)
    overrides = _parse_sets(args.set)
    if overrides:
        eng = eng.with_overrides(overrides)
    factors = _parse_clearance(args.clearance, eng.n_cylinders)
    if factors is not None:
        eng = eng.with_clearance_factors(factors)
    return eng


def _cmd_simulate(args) -> int:
    from ..config import check_positive
    from .simulate import simulate
    eng = build_engine(args)                 # every input is checked before any work
    check_positive("--speed", args.speed)
    check_positive("--load", args.load, allow_zero=True)
    if args.cycles < 1:
        raise ConfigError("--cycles", args.cycles, "a whole number >= 1")
    if args.warmup < 0:
        raise ConfigError("--warmup", args.warmup, "a whole number >= 0")
    misfire = tuple(args.misfire or ())
    for c in misfire:
        if not 1 <= c <= eng.n_cylinders:
            raise ConfigError("--misfire", c, f"a cylinder number 1..{eng.n_cylinders}")
    out = Path(args.out)
    if out.suffix.lower() not in (".h5", ".hdf5"):
        raise ConfigError("--out", str(out), "a file name ending in .h5")
    block = None
    if args.block is not None:
        from ..fe_block.block import FlexibleBlock
        from ..fe_block.config import load_block_config
        try:
            cfg = load_block_config(args.block)
        except (OSError, ValueError) as e:
            raise ConfigError("--block", args.block, f"a block YAML file or a bundled block name ({e})") from None
        block = FlexibleBlock.for_engine(cfg, eng)

    def progress(frac):
        if args.verbose:
            print(f"\r  {100 * frac:5.1f}%", end="", file=sys.stderr, flush=True)

    t0 = time.perf_counter()
    rec = simulate(eng, args.speed, args.load, cycles=args.cycles, warmup_cycles=args.warmup,
                   fs=args.fs, misfire=misfire, seed=args.seed, outputs=args.outputs, progress=progress,
                   block=block)
    elapsed = time.perf_counter() - t0
    if args.verbose:
        print(file=sys.stderr)
    path = rec.write(out)
    print(f"wrote {path} ({len(rec.channels)} channels, {args.cycles} cycles after {args.warmup} warm-up, "
          f"{elapsed:.1f} s)")
    if block is None:
        # a recording without vibration cannot be diagnosed or explained: say why, and how
        print("note: rigid bore, so no accelerometer channel; --block 3sfe_sweep (the main job's "
              "block) adds the flexible block and its accelerometer", file=sys.stderr)
    if args.plots:
        from .plots import plot_case
        for p in plot_case(rec, args.plots):
            print(f"wrote {p}")
    return 0


def register(subparsers) -> None:
    from .simulate import OUTPUTS
    p = subparsers.add_parser("simulate", help="simulate one operating point of the engine -> recording (.h5)",
                              description="Simulate the Exudyn engine model at one speed and load and write "
                                          "a recording (HDF5) with the truth of the case.")
    p.add_argument("--engine", default=None,
                   help="engine YAML file or bundled name (default: the seed's Toyota 3S-FE)")
    p.add_argument("--speed", type=float, required=True, help="crank speed, rpm")
    p.add_argument("--load", type=float, required=True, help="brake torque, N m")
    p.add_argument("--clearance", action="append", metavar="CYL:FACTOR",
                   help="clearance of a cylinder as a multiple of normal, e.g. 1:3 (repeatable)")
    p.add_argument("--misfire", type=int, action="append", metavar="CYL", help="a misfiring cylinder (repeatable)")
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="override a dotted engine field, e.g. contact.stiffness=2e10 (repeatable)")
    p.add_argument("--cycles", type=int, default=4, help="engine cycles kept (720 deg each; default 4)")
    p.add_argument("--warmup", type=int, default=1, help="start-up cycles discarded (default 1)")
    p.add_argument("--fs", type=float, default=25600.0, help="output sample rate, Hz (default 25600)")
    p.add_argument("--seed", type=int, default=0, help="seed of the cycle-to-cycle combustion variation")
    p.add_argument("--outputs", choices=OUTPUTS, default="standard",
                   help="standard: forces at the solver rate; compact: forces low-passed to fs; "
                        "minimal: tacho, crank angle, pressures, accelerations")
    p.add_argument("--block", metavar="BLOCK",
                   help="flexible block YAML or bundled name, e.g. 3sfe_sweep (the main job's): the "
                        "recording then has the block's accelerometer (accel); default: rigid bore, "
                        "no accelerometer")
    p.add_argument("--out", required=True, help="output recording, .h5")
    p.add_argument("--plots", metavar="DIR", help="also write PNG plots of the case into DIR")
    p.add_argument("-v", "--verbose", action="store_true", help="show progress")
    p.set_defaults(func=_cmd_simulate)
