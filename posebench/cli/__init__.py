"""The ``posebench`` command line: a thin layer over the library API.

Each sub-command lives in its own module ``posebench.cli.<name>`` that defines

    def register(subparsers) -> argparse.ArgumentParser   # adds its parser, sets func=run
    def run(args) -> int                                  # does the work, returns an exit code

Command modules import only ``argparse`` at module level; heavy imports go inside ``run`` so
that ``posebench --help`` stays instant and the scoring path never imports torch.

Errors: a :class:`posebench.errors.PosebenchError` (bad input, bad arguments) is printed as one
line ``posebench: error: ...`` with exit code 2 and no traceback.
"""
from __future__ import annotations

import argparse
import importlib
import sys

# name -> module. Add a line here when adding a command module.
COMMANDS: dict[str, str] = {
    "demo": "posebench.cli.demo",
    "score": "posebench.cli.score",
    "validate": "posebench.cli.validate",
    "table": "posebench.cli.table",
    "leaderboard": "posebench.cli.leaderboard",
    "plot": "posebench.cli.plot",
    "synth": "posebench.cli.synth",
    "convert": "posebench.cli.convert",
    "baseline": "posebench.cli.baseline",
}


def build_parser() -> argparse.ArgumentParser:
    from posebench import __version__

    parser = argparse.ArgumentParser(
        prog="posebench",
        description="Benchmark and evaluation harness for category-level 6D object pose estimation.",
    )
    parser.add_argument("--version", action="version", version=f"posebench {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, modname in COMMANDS.items():
        importlib.import_module(modname).register(sub)
    return parser



def main(argv: list[str] | None = None) -> int:
    from posebench.errors import PosebenchError

    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except PosebenchError as err:
        print(f"posebench: error: {err}", file=sys.stderr)
        return err.exit_code
    except KeyboardInterrupt:
        print("posebench: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0
