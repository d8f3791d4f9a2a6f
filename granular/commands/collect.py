"""Collect reduced cells into the study's CSV tables (observables, collapse, equilibrium,
speed against error).

Reads every sheared cell's observables.json (files, directories searched recursively, or
globs) and writes one row per cell with its keys (docs/observables.md) as columns, the force
network model's lhs/rhs table (rhs for each xi estimator and both real-L forms), and, with
--equilibrium, one row per elastic equilibrium run. With --sweep RUN... --out-speed-vs-error
CSV it tabulates a speed-vs-error sweep instead or as well (see granular.study.speed_vs_error).
"""

from __future__ import annotations

from granular.contracts import ESTIMATORS, XI_HEADLINE
from granular.errors import UserError
from granular.study.collect import (
    collapse_stats,
    collapse_table,
    equilibrium_table,
    observables_table,
    size_table,
    write_csv,
)
from granular.study.speed_vs_error import speed_vs_error_table


def add_arguments(parser) -> None:
    parser.add_argument(
        "--cells",
        nargs="+",
        default=[],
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
        default=XI_HEADLINE,
        help="headline force-network size estimator, recorded in collapse.csv "
        f"(default {XI_HEADLINE})",
    )
    parser.add_argument("--out-observables", metavar="CSV", help="one row per sheared cell")
    parser.add_argument("--out-collapse", metavar="CSV", help="lhs/rhs of the network model")
    parser.add_argument("--out-equilibrium", metavar="CSV", help="one row per elastic run")
    parser.add_argument(
        "--out-collapse-stats",
        metavar="CSV",
        help="collapse statistics of each xi estimator (cells shown, within x2, decades)",
    )
    parser.add_argument(
        "--out-size",
        metavar="CSV",
        help="N-dependence of each xi estimator and lhs_p (--cells: an N series)",
    )
    parser.add_argument(
        "--sweep",
        nargs="+",
        default=[],
        metavar="RUN",
        help="speed-vs-error run directories (run.json + observables.json each)",
    )
    parser.add_argument("--out-speed-vs-error", metavar="CSV", help="the speed-vs-error table")
    # the converged study (issue 12): every run of every cell, base seed and extra seeds
    parser.add_argument(
        "--runs",
        nargs="+",
        default=[],
        metavar="RUN",
        help="run directories (run.json + observables.json) of every (e, nu, dt, seed): "
        "the dt -> 0 limit and the seed statistics (see granular.study.convergence); "
        "elastic equilibrium runs among them give chi and chi_virial at dt -> 0 (rows e = 1)",
    )
    parser.add_argument("--out-convergence", metavar="CSV", help="dt -> 0 limit per observable")
    parser.add_argument("--out-convergence-points", metavar="CSV", help="per (cell, dt) points")
    parser.add_argument("--out-seed-consistency", metavar="CSV", help="seed pairs beyond 2/3 sigma")
    parser.add_argument("--out-dt-bias", metavar="CSV", help="bias at each dt against dt -> 0")
    parser.add_argument(
        "--dt-bias-cells",
        nargs="+",
        default=None,
        metavar="E,NU",
        help="cells of the dt-bias table (nearest grid cell of each; default every cell)",
    )
    parser.add_argument("--out-collapse-limit", metavar="CSV", help="collapse statistics")


def main(args) -> int:
    if not (args.cells or args.sweep or args.runs):
        raise UserError("nothing to collect: give --cells, --sweep and/or --runs")
    if args.runs:
        from granular.study.convergence import write_convergence_tables

        write_convergence_tables(args)
    if args.sweep:
        if not args.out_speed_vs_error:
            raise UserError("--sweep needs --out-speed-vs-error CSV")
        sve = speed_vs_error_table(args.sweep)
        write_csv(sve, args.out_speed_vs_error)
        print(f"{args.out_speed_vs_error}: {len(sve)} runs")
    if not args.cells:
        return 0
    if not args.out_observables:
        raise UserError("--cells needs --out-observables CSV")
    obs = observables_table(args.cells)
    if obs.empty:
        raise UserError(f"no observables.json found under {' '.join(args.cells)}")
    write_csv(obs, args.out_observables)
    print(f"{args.out_observables}: {len(obs)} cells")
    if args.out_collapse or args.out_collapse_stats:
        col = collapse_table(obs, args.xi_estimator)
    if args.out_collapse:
        write_csv(col, args.out_collapse)
        print(f"{args.out_collapse}: {len(obs)} cells, headline estimator {args.xi_estimator}")
    if args.out_collapse_stats:  # issue 11: per estimator, docs/xi.md
        write_csv(collapse_stats(col, args.xi_estimator), args.out_collapse_stats)
        print(f"{args.out_collapse_stats}: collapse statistics of each estimator")
    if args.out_size:  # issue 11: the N-dependence of each estimator
        write_csv(size_table(obs), args.out_size)
        print(f"{args.out_size}: {len(obs)} cells of the N series")
    if args.out_equilibrium:
        eq = equilibrium_table(args.equilibrium) if args.equilibrium else None
        if eq is None or eq.empty:
            raise UserError("--out-equilibrium needs --equilibrium files")
        write_csv(eq, args.out_equilibrium)
        print(f"{args.out_equilibrium}: {len(eq)} runs")
    return 0
