"""Draw one of the study's figures (quantities defined in docs/observables.md) as PNG and PDF.

NAME is one of: stress_large_e, stress_small_e (normalised p and s against nu, C_v insets),
polar (C(theta), F_bc(theta) of one cell), anisotropy, network (z, Phi, Psi), collapse,
collapse_estimators, speed_vs_error (with the soft-contact peer, --peer),
tolerance_replay (solver tol on recorded steps, --tolerance-replay, --advice); and from
the convergence tables (granular collect --runs): collapse_limit, network_limit, dt_bias
(granular.study.figures_limit). --out names the PNG; the PDF gets the same stem.
"""

from __future__ import annotations

from granular.contracts import ESTIMATORS, FIGURES, XI_FIGURES, XI_HEADLINE
from granular.study.figures import make_figure


def add_arguments(parser) -> None:
    names = FIGURES + XI_FIGURES
    parser.add_argument("name", choices=names, metavar="NAME", help=", ".join(names))
    parser.add_argument("--observables", metavar="CSV", help="results/tables/observables.csv")
    parser.add_argument("--collapse", metavar="CSV", help="results/tables/collapse.csv")
    parser.add_argument("--equilibrium", metavar="CSV", help="results/tables/equilibrium.csv")
    parser.add_argument("--speed-vs-error", metavar="CSV", help="results/tables/speed_vs_error.csv")
    parser.add_argument(
        "--peer",
        metavar="CSV",
        help="the soft-contact peer's table (benchmarks/data/peer_lammps.csv; speed_vs_error: "
        "a missing file is said on its panel)",
    )
    parser.add_argument(
        "--tolerance-replay", metavar="CSV", help="results/tables/tolerance_replay.csv"
    )
    parser.add_argument(
        "--advice",
        metavar="CSV",
        help="results/tables/speed_advice.csv (tolerance_replay: the table beside it)",
    )
    parser.add_argument("--cell", metavar="DIR", help="a reduced cell directory (polar figure)")
    parser.add_argument(
        "--cells", nargs="+", metavar="DIR", help="reduced cell directories (deflection figure)"
    )
    parser.add_argument("--size", metavar="CSV", help="results/tables/xi_vs_n.csv (xi_vs_n)")
    parser.add_argument("--convergence", metavar="CSV", help="results/tables/convergence.csv")
    parser.add_argument(
        "--convergence-points", metavar="CSV", help="results/tables/convergence_points.csv"
    )
    parser.add_argument("--collapse-limit", metavar="CSV", help="results/tables/collapse_limit.csv")
    parser.add_argument("--dt-bias", metavar="CSV", help="results/tables/dt_bias.csv")
    parser.add_argument(
        "--e-values",
        nargs="+",
        type=float,
        metavar="E",
        help="restitution values of a stress figure (default: 0.92 0.75 0.5 or 0.25 0.1 0)",
    )
    parser.add_argument("--xi-estimator", choices=ESTIMATORS, default=XI_HEADLINE)
    parser.add_argument(
        "--xi-threshold",
        type=float,
        default=1.25,
        help="xi/xi_el above which stress points are filled (default 1.25)",
    )
    parser.add_argument("--out", required=True, metavar="PNG", help="output .png (and .pdf)")


def main(args) -> int:
    from granular.study.figures_limit import LIMIT_FIGURES, make_limit_figure

    if args.name in LIMIT_FIGURES:
        paths = make_limit_figure(
            args.name,
            args.out,
            convergence=args.convergence,
            points=args.convergence_points,
            collapse_limit=args.collapse_limit,
            dt_bias=args.dt_bias,
            xi_estimator=args.xi_estimator,
        )
    else:
        paths = _make_figure(args)
    print(" ".join(map(str, paths)))
    return 0


def _make_figure(args) -> list:
    """The figures of granular.study.figures (every one but the limit figures)."""
    return make_figure(
        args.name,
        args.out,
        observables=args.observables,
        collapse=args.collapse,
        equilibrium=args.equilibrium,
        cell=args.cell,
        speed_vs_error=args.speed_vs_error,
        peer=args.peer,
        tolerance_replay=args.tolerance_replay,
        advice=args.advice,
        e_values=args.e_values,
        xi_estimator=args.xi_estimator,
        xi_threshold=args.xi_threshold,
        cells=args.cells,
        size=args.size,
    )
