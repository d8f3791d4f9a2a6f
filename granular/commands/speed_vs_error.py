"""Speed against error: tabulate a sweep of runs of chosen cells over dt and solver tol.

Reads each RUN directory's run.json (wall time, steps) and observables.json (p_s, s_s, z
with errors), takes each cell's finest (smallest dt, then smallest tol) run as the
reference and writes one row per run: the relative errors against the reference, their
statistical noise, and the wall time per unit strain.
"""

from __future__ import annotations

from granular.collect import write_csv
from granular.speed_vs_error import speed_vs_error_table


def add_arguments(parser) -> None:
    parser.add_argument("runs", nargs="+", metavar="RUN", help="sweep run directories")
    parser.add_argument("--out", required=True, metavar="CSV", help="the table to write")


def main(args) -> int:
    df = speed_vs_error_table(args.runs)
    write_csv(df, args.out)
    print(f"{args.out}: {len(df)} runs, {df.groupby(['e', 'nu']).ngroups} cells")
    return 0
