"""Collect reduced cells into the study's CSV tables (observables, collapse, equilibrium).

Reads every sheared cell's observables.json (files, directories searched recursively, or
globs) and writes one row per cell with the keys of SPEC 8 as columns, the force network
model's lhs/rhs table (rhs recomputed for each xi estimator and both real-L forms), and,
with --equilibrium, one row per elastic equilibrium run.
"""

from __future__ import annotations

from granular.collect import (
    ESTIMATORS,
    collapse_table,
    equilibrium_table,
    observables_table,
    write_csv,
)
from granular.errors import UserError


def add_arguments(parser) -> None:
    parser.add_argument(
        "--cells",
        nargs="+",
        required=True,
        metavar="PATH",
        help="sheared cells: observables.json files, directories (searched recursively) or globs",
    )
    parser.add_argument(
        "--equilibrium",
        nargs="*",
        default=[],
        metavar="PATH",
        help="elastic equilibrium runs' observables.json (files, directories or globs)",
    )
    parser.add_argument(
        "--xi-estimator",
        choices=ESTIMATORS,
        default="chem",
        help="headline force-network size estimator, recorded in collapse.csv (default chem)",
    )
    parser.add_argument("--out-observables", required=True, metavar="CSV")
    parser.add_argument("--out-collapse", metavar="CSV")
    parser.add_argument("--out-equilibrium", metavar="CSV")


def main(args) -> int:
    obs = observables_table(args.cells)
    if obs.empty:
        raise UserError(f"no observables.json found under {' '.join(args.cells)}")
    write_csv(obs, args.out_observables)
    print(f"{args.out_observables}: {len(obs)} cells")
    if args.out_collapse:
        write_csv(collapse_table(obs, args.xi_estimator), args.out_collapse)
        print(f"{args.out_collapse}: {len(obs)} cells, headline estimator {args.xi_estimator}")
    if args.out_equilibrium:
        eq = equilibrium_table(args.equilibrium) if args.equilibrium else None
        if eq is None or eq.empty:
            raise UserError("--out-equilibrium needs --equilibrium files")
        write_csv(eq, args.out_equilibrium)
        print(f"{args.out_equilibrium}: {len(eq)} runs")
    return 0
