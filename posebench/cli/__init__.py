"""The ``posebench`` command line: a thin layer over the library API.

Each sub-command lives in its own module ``posebench.cli.<name>`` that defines

    def register(subparsers) -> argparse.ArgumentParser   # adds its parser, sets func=run
    def run(args) -> int                                  # does the work, returns an exit code

Command modules import only ``argparse`` at module level; heavy imports go inside ``run`` so
that ``posebench --help`` stays instant and the scoring path never imports torch.

Errors: a :class:`posebench.errors.PosebenchError` (bad input, bad arguments) is printed as one
line ``posebench: error: ...`` with exit code 2 and no traceback; so are argparse's usage errors
(an unknown option or choice, a value that is not a number, a missing command). Any other
exception is a bug in posebench and keeps its traceback.

:func:`run_cli` is that shell, reusable by other command lines (``reponet``).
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
    "site": "posebench.cli.site",
    "annotate": "posebench.cli.annotate",
    "compare": "posebench.cli.compare",
}


class ArgumentParser(argparse.ArgumentParser):
    """argparse whose usage errors raise :class:`posebench.errors.PosebenchError` (printed as
    one line by :func:`run_cli`) instead of printing the usage block and exiting. Sub-parsers
    inherit the class. Help texts may name registry lists as ``%(datasets)s`` and the like
    (:mod:`posebench.cli.names`), filled when the help is printed."""

    def __init__(self, *args, **kwargs):
        if "formatter_class" not in kwargs:
            from posebench.cli.names import HelpFormatter

            kwargs["formatter_class"] = HelpFormatter
        super().__init__(*args, **kwargs)

    def error(self, message):
        from posebench.errors import PosebenchError

        raise PosebenchError(f"{message}; see `{self.prog} --help`")

    def parse_args(self, args=None, namespace=None):
        ns, extras = self.parse_known_args(args, namespace)
        if extras:  # as argparse, with a hint for `--name a b` (posebench.cli.name_option)
            from posebench.cli.name_option import extras_message

            self.error(extras_message(sys.argv[1:] if args is None else args, extras, ns))
        return ns


def build_parser() -> argparse.ArgumentParser:
    from posebench import __version__

    parser = ArgumentParser(
        prog="posebench",
        description="Benchmark and evaluation harness for category-level 6D object pose estimation.",
    )
    parser.add_argument("--version", action="version", version=f"posebench {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, modname in COMMANDS.items():
        importlib.import_module(modname).register(sub)
    return parser


def run_cli(parser: argparse.ArgumentParser, argv: list[str] | None, prog: str) -> int:
    """Parse ``argv`` and run the chosen command's ``func(args)``; returns the exit code.

    A :class:`posebench.errors.PosebenchError` (from parsing or from the command) becomes the
    single stderr line ``<prog>: error: <message>`` and its exit code (2); no command given
    prints the help on stdout and that line. ``KeyboardInterrupt`` exits 130, a broken stdout
    pipe 0. Anything else propagates with its traceback: it is a bug, not bad input.
    """
    from posebench.errors import PosebenchError

    try:
        args = parser.parse_args(argv)
        if not getattr(args, "func", None):
            parser.print_help()
            raise PosebenchError(f"missing COMMAND; see `{parser.prog} --help`")
        return int(args.func(args) or 0)
    except PosebenchError as err:
        print(f"{prog}: error: {err}", file=sys.stderr)
        return err.exit_code
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


def main(argv: list[str] | None = None) -> int:
    return run_cli(build_parser(), argv, "posebench")
