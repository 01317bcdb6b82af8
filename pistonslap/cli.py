"""The ``pistonslap`` command line.

Each subpackage that offers commands has a ``cli`` module with a function
``register(subparsers)`` that adds its sub-commands; each sub-command sets
``func(args) -> int``. User errors (:class:`pistonslap.config.PistonslapError`)
are printed as one line and exit with code 2, never as a traceback.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from .config import PistonslapError

# Order here is the order in ``pistonslap --help``.
COMMAND_MODULES = [
    "pistonslap.engine_model.cli",   # simulate
    "pistonslap.engine_model.pressure_cli",  # pressure, pressure-fit
    "pistonslap.fe_block.cli",       # block
    "pistonslap.fe_block.update_cli",  # update-block
    "pistonslap.signal.cli",         # features, kurtogram
    "pistonslap.cases.cli",          # sweep, cases, import, rig
    "pistonslap.classifiers.cli",    # train, diagnose
    "pistonslap.pipeline",           # run (the main job)
    "pistonslap.explain.cli",        # explain
]


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own usage errors also exit 2
        self.print_usage(sys.stderr)
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="pistonslap",
                     description="Piston-slap simulation, vibration features and diagnosis.")
    from . import __version__
    parser.add_argument("--version", action="version", version=f"pistonslap {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as e:
            if e.name == name:  # that subpackage has no commands (yet)
                continue
            raise
        module.register(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except PistonslapError as e:
        print(f"pistonslap {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"pistonslap {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
