"""Solver tolerance on the same problems: record steps, replay them at every tol (issue 16.1).

For each cell (default: dilute (0.5, 0.3), dense (0.5, 0.7), near jamming (0, 0.79); N = 500,
dt = 1e-3, the study's tol = 1e-4 for the recording run), a run is advanced past a transient
of 5 strain, then ``--steps`` steps are recorded, one every ``--every`` steps (30 x 333 steps:
the 10 strain a default run averages). Each recorded step is replayed with the engine's own
solver at every tol and solved exactly (granular.study.tolerance_replay, whose docstring
defines every column). Writes, under ``--out-dir`` (or where ``--out-table``, ``--out-steps``,
``--out-figure`` say):

    tolerance_replay_steps.csv   one row per recorded step and tol
    tolerance_replay.csv         one row per cell and tol (the table beside the figure)
    tolerance_replay.png / .pdf  error against solve time, complementarity, table, advice

The one-run statistical error of p^s that decides "enough": the block-averaged relative
error of p^s of the recording run itself, as ``granular tolerance-replay`` without
``--error-table``, unless ``--stat-error e,nu=OBS.json`` names an observables.json to take
``p_s_err / p_s`` from (the workflow uses the study's seed-scaled errors instead).

The workflow runs the same replay, smaller, as ``granular tolerance-replay`` (rules
tolerance_replay and tolerance_replay_table in workflow/rules/speed_vs_error.smk), with the
study's seed-scaled errors; this script is the long version (30 steps per cell).

    nice -n 19 python benchmarks/tolerance_replay.py --out-dir results/tolerance_replay
    python benchmarks/tolerance_replay.py --out-dir results/tolerance_replay \
        --plot-only results/tolerance_replay/tolerance_replay.csv
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import pandas as pd

from granular.study import figures_replay
from granular.study import tolerance_replay as tr


def _cell(text):
    e, nu = (float(v) for v in text.split(","))
    return e, nu


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", nargs="+", type=_cell, default=list(tr.CELLS), metavar="E,NU")
    ap.add_argument("--tols", nargs="+", type=float, default=list(tr.TOLS))
    ap.add_argument("--steps", type=int, default=30, help="recorded steps per cell")
    ap.add_argument("--every", type=int, default=333, help="steps between recorded steps")
    ap.add_argument("--transient", type=float, default=5.0, help="strain before recording")
    ap.add_argument("--dt", type=float, default=1e-3)
    ap.add_argument("--n-grains", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--run-tol", type=float, default=1e-4, help="tol of the recording run")
    ap.add_argument("--batches", type=int, default=5, help="timing batches per solve")
    ap.add_argument("--batch-s", type=float, default=0.02, help="CPU seconds per batch")
    ap.add_argument(
        "--stat-error",
        nargs="*",
        default=[],
        metavar="E,NU=OBS.json",
        help="observables.json of a default run of the cell (p_s_err / p_s)",
    )
    ap.add_argument("--out-dir", default="results/tolerance_replay")
    ap.add_argument("--out-table", help="summary CSV (default OUT_DIR/tolerance_replay.csv)")
    ap.add_argument("--out-steps", help="per-step CSV (default OUT_DIR/tolerance_replay_steps.csv)")
    ap.add_argument(
        "--out-figure", help="PNG, 'none' to skip (default OUT_DIR/tolerance_replay.png)"
    )
    ap.add_argument("--plot-only", metavar="CSV", help="only draw the figure from this table")
    args = ap.parse_args(argv)
    out = Path(args.out_dir)
    out_table = Path(args.out_table or out / "tolerance_replay.csv")
    out_steps = Path(args.out_steps or out / "tolerance_replay_steps.csv")
    out_fig = (
        None if args.out_figure == "none" else Path(args.out_figure or out / "tolerance_replay.png")
    )
    for p in (out_table, out_steps, out_fig):
        if p is not None:
            p.parent.mkdir(parents=True, exist_ok=True)
    if args.plot_only:
        print(" ".join(map(str, figures_replay.make_figure(args.plot_only, out_fig))))
        return 0
    given = {}
    for item in args.stat_error:
        key, path = item.split("=", 1)
        obs = json.loads(Path(path).read_text())
        given[_cell(key)] = (obs["p_s_err"] / obs["p_s"], f"p_s_err/p_s of {path}")
    try:
        steps, own_err = tr.replay_cells(args.cells, tols=args.tols, steps=args.steps,
                                         every=args.every, transient=args.transient,
                                         dt=args.dt, n_grains=args.n_grains, seed=args.seed,
                                         run_tol=args.run_tol, batches=args.batches,
                                         batch_s=args.batch_s, log=sys.stdout)  # fmt: skip
    except ArithmeticError as exc:  # the replay at the run's tol differs from the run
        print(exc, file=sys.stderr)
        return 1
    steps.to_csv(out_steps, index=False)
    errs = {}
    for (e, nu), own in own_err.items():
        if (e, nu) in given:
            errs[(e, nu)] = given[(e, nu)]
        else:  # as `granular tolerance-replay` without --error-table
            errs[(e, nu)] = (own, "block error of p^s of the recording run")
    table = tr.summarise(steps, errs)
    table.to_csv(out_table, index=False)
    with pd.option_context("display.width", 200, "display.max_columns", 30):
        print(table.drop(columns=["err_source"]).to_string(index=False))
        print(tr.largest_enough_tol(table).to_string(index=False))
    if out_fig is not None:
        print(" ".join(map(str, figures_replay.make_figure(table, out_fig))))
    return 0


if __name__ == "__main__":
    sys.exit(main())
