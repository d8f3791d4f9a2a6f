"""Thin command line: ``granular <command> ...`` (SPEC section 8).

Each command lives in ``granular.commands.<module>`` and provides ``add_arguments(parser)``
and ``main(args) -> int``. User errors (:class:`granular.errors.UserError`) are printed as one
line on stderr with exit status 2 and no traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from granular import __version__
from granular.errors import UserError

# name -> (module, one-line help)
COMMANDS = {
    "simulate": ("granular.commands.simulate", "run one Contact Dynamics cell and export tables"),
    "reduce": ("granular.commands.reduce", "reduce one cell's tables to observables.json"),
    "collect": ("granular.commands.collect", "collect observables of many cells into tables"),
    "plot": ("granular.commands.plot", "draw one of the study's figures"),
}


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, like UserError
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="granular", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"granular {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name, (modname, helptext) in COMMANDS.items():
        try:
            mod = importlib.import_module(modname)
        except ModuleNotFoundError as exc:
            if exc.name != modname:  # a missing dependency is an error, not a missing command
                raise
            continue
        p = sub.add_parser(name, help=helptext, description=mod.__doc__)
        mod.add_arguments(p)
        p.set_defaults(_main=mod.main)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._main(args) or 0)
    except UserError as exc:
        print(f"granular {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"granular {args.command}: interrupted", file=sys.stderr)
        return 130
