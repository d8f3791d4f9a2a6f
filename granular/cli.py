"""Thin command line: ``granular <command> ...`` (outputs: docs/observables.md).

Each command lives in ``granular.commands.<module>`` and provides ``add_arguments(parser)``
and ``main(args) -> int``. Only the module of the command being run is imported (and
``granular --help`` imports none), so the parser never pulls in numba, pyarrow or pandas:
the commands import those inside ``main``. Exit statuses (``granular.errors``): 0 success,
2 bad input (:class:`granular.errors.UserError`, printed as one line on stderr, no
traceback), 3 a failed run, 130/143 stopped by SIGINT/SIGTERM.
"""

from __future__ import annotations

import argparse
import importlib
import os
import resource
import sys
import time

from granular import __version__
from granular.errors import EXIT_SIGNAL, EXIT_USER, UserError

# name -> (module, one-line help)
COMMANDS = {
    "simulate": ("granular.commands.simulate", "run one Contact Dynamics cell and export tables"),
    "reduce": ("granular.commands.reduce", "reduce cells' tables to observables.json"),
    "collect": ("granular.commands.collect", "collect observables of many cells into tables"),
    "plot": ("granular.commands.plot", "draw one of the study's figures"),
    "export": ("granular.commands.export", "export a cell's tables for other programs"),
    "tolerance-replay": (
        "granular.commands.tolerance_replay",
        "replay recorded steps at every solver tolerance against an exact solve",
    ),
}


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, like UserError
        self.exit(EXIT_USER, f"{self.prog}: error: {message}\n")


def _command_module(name: str):
    """The module of command ``name``, or None where it is not installed (e.g. export)."""
    modname = COMMANDS[name][0]
    try:
        return importlib.import_module(modname)
    except ModuleNotFoundError as exc:
        if exc.name != modname:  # a missing dependency is an error, not a missing command
            raise
        return None


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser; with ``only``, the options of that command alone are built (the other
    commands are listed, their modules not imported)."""
    parser = _Parser(prog="granular", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"granular {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name, (_, helptext) in COMMANDS.items():
        mod = _command_module(name) if name == only else None
        if name == only and mod is None:
            continue
        p = sub.add_parser(name, help=helptext, description=mod.__doc__ if mod else None)
        if mod is not None:
            mod.add_arguments(p)
            p.set_defaults(_main=mod.main)
    return parser


def usage_line(command: str, wall_s: float) -> str:
    """The last line a successful command prints on stderr: its wall time since the command
    started [s] and the CPU of this process since it started, interpreter and imports
    included, plus any children it waited for (user + system) [s]. The study's logs end with
    it, so that benchmarks/study_cpu.py counts each job's CPU exactly (Snakemake's benchmark
    files sample a job only every 0.5-30 s and miss what it spent after the last sample)."""
    ru = [resource.getrusage(w) for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)]
    cpu = sum(r.ru_utime + r.ru_stime for r in ru)
    return f"granular {command}: done in {wall_s:.2f} s wall, {cpu:.2f} s CPU"


# OpenBLAS starts a pool of threads when numpy is imported, and they spin: ~0.14 s of CPU per
# process on 2 cores (a tiny simulate, median 1.07 -> 0.93 s CPU over 5 alternations,
# 2026-12-22), i.e. about a CPU-minute over the study's ~450 jobs. No command does large
# dense linear algebra (the kernels call no BLAS; the fits are small), so one BLAS thread
# costs nothing. setdefault: an OPENBLAS_NUM_THREADS (or OMP_NUM_THREADS, which OpenBLAS
# also reads) set by the user wins.
BLAS_THREADS_DEFAULT = "1"


def _one_blas_thread() -> None:
    """Ask OpenBLAS for one thread unless the environment says otherwise (before numpy)."""
    if "OMP_NUM_THREADS" not in os.environ:
        os.environ.setdefault("OPENBLAS_NUM_THREADS", BLAS_THREADS_DEFAULT)


def main(argv: list[str] | None = None) -> int:
    _one_blas_thread()
    argv = list(sys.argv[1:] if argv is None else argv)
    only = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(only if only in COMMANDS else None)
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    try:
        rc = int(args._main(args) or 0)
        if rc == 0:
            print(usage_line(args.command, time.perf_counter() - t0), file=sys.stderr)
        return rc
    except UserError as exc:
        print(f"granular {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USER
    except KeyboardInterrupt:
        print(f"granular {args.command}: interrupted", file=sys.stderr)
        return EXIT_SIGNAL["SIGINT"]
