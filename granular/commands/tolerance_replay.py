"""Solver tolerance on the same problems: record steps, replay each at every tol (issue 16).

granular tolerance-replay --out-steps CSV [--out-table CSV] [options]
granular tolerance-replay --from-steps CSV --out-table CSV [--error-table CSV]
                          [--dt-bias CSV --out-advice CSV]

For each cell a sheared run (N grains, time step dt, the recording tol) is advanced past a
transient, then --steps steps are recorded, one every --every steps. Each recorded contact
problem is solved again with the engine's own solver at every --tols value and once exactly
(a direct solve of its linear complementarity problem), so the only difference between two
answers is the tolerance. Per step and tol: the impulses' error, the step's static stress
error, the engine's complementarity residual, one solve's CPU time (definitions:
granular.study.tolerance_replay). The summary table (one row per cell and tol) says which
tol is "enough": stress errors below one default study run's statistical error of p^s and
s^s, taken from --error-table (the study's convergence_points.csv: block error times the
seeds' scale), else from the recording run's own block error. With --dt-bias and
--out-advice it also writes the advice table (granular.study.speed_vs_error.advice_table):
per regime the largest dt and tol whose bias is below that error.

--from-steps CSV skips the recording and replay and summarises a per-step table written
before (cheap: the workflow redoes only this when the study's errors change).

Every CSV is written through a temporary file renamed into place, after every input was
read; beside each, <name>.json holds the parameters, the library version, the numba thread
count and the CPU and wall time.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

from granular.errors import UserError, check_range

# the defaults of issue 16's three cells: dilute, dense, near jamming
DEFAULT_CELLS = ("0.5,0.3", "0.5,0.7", "0,0.79")
DEFAULT_TOLS = (1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8)


def add_arguments(parser) -> None:
    parser.add_argument(
        "--cells",
        nargs="+",
        default=list(DEFAULT_CELLS),
        metavar="E,NU",
        help="cells to record: restitution e in [0, 1], packing fraction nu in (0, 0.82] "
        f"(default {' '.join(DEFAULT_CELLS)})",
    )
    parser.add_argument(
        "--tols",
        nargs="+",
        type=float,
        default=list(DEFAULT_TOLS),
        metavar="TOL",
        help="solver tolerances replayed, each in (0, 1) (relative residual; default "
        "1e-2 ... 1e-8)",
    )
    parser.add_argument(
        "--steps", type=int, default=8, help="recorded steps per cell, >= 1 (default 8)"
    )
    parser.add_argument(
        "--every",
        type=int,
        default=250,
        help="time steps between two recorded steps, >= 1 (default 250)",
    )
    parser.add_argument(
        "--transient",
        type=float,
        default=5.0,
        help="strain run before the first recorded step [gamma_dot t], >= 0 (default 5)",
    )
    parser.add_argument(
        "--dt",
        type=float,
        default=1e-3,
        help="time step of the recording run [1/gamma_dot], in (0, 0.01] (default 1e-3)",
    )
    parser.add_argument(
        "--n-grains",
        type=int,
        default=500,
        help="disks of the recording run, in [10, 4000] (default 500; the exact reference "
        "solve is dense in the contacts)",
    )
    parser.add_argument("--seed", type=int, default=0, help="random seed, >= 0 (default 0)")
    parser.add_argument(
        "--run-tol",
        type=float,
        default=1e-4,
        help="solver tolerance of the recording run, in (0, 1) (default 1e-4, the study's)",
    )
    parser.add_argument(
        "--batches",
        type=int,
        default=5,
        help="timing batches per solve (their median is taken), >= 1 (default 5)",
    )
    parser.add_argument(
        "--batch-s",
        type=float,
        default=0.02,
        help="CPU seconds of one timing batch [s], in (0, 10] (default 0.02)",
    )
    parser.add_argument(
        "--error-table",
        metavar="CSV",
        help="the study's convergence_points.csv: one default run's seed-scaled error of "
        "p^s and s^s (default: the recording run's block error)",
    )
    parser.add_argument(
        "--from-steps",
        metavar="CSV",
        help="summarise this per-step table (written by --out-steps) instead of replaying",
    )
    parser.add_argument("--out-steps", metavar="CSV", help="per-step table (one row per step, tol)")
    parser.add_argument("--out-table", metavar="CSV", help="summary table (one row per cell, tol)")
    parser.add_argument(
        "--dt-bias", metavar="CSV", help="the study's dt_bias.csv (for --out-advice)"
    )
    parser.add_argument(
        "--out-advice", metavar="CSV", help="largest enough dt and tol per regime (needs --dt-bias)"
    )


def _cells(specs) -> list[tuple[float, float]]:
    from granular.contracts import NU_MAX
    from granular.study.tables_io import parse_cells

    out = []
    for e, nu in parse_cells(specs, "--cells"):
        s = f"{e:g},{nu:g}"
        check_range(f"--cells {s}: e", e, 0.0, 1.0)
        check_range(f"--cells {s}: nu", nu, 0.0, NU_MAX, lo_open=True)
        if (e, nu) not in out:
            out.append((e, nu))
    return out


def _check(args) -> list[tuple[float, float]]:
    """Every option's range and every file, before anything runs or is written."""
    cells = _cells(args.cells)
    for t in args.tols:
        check_range("--tols", t, 0.0, 1.0, lo_open=True, hi_open=True)
    check_range("--steps", args.steps, 1)
    check_range("--every", args.every, 1)
    check_range("--transient", args.transient, 0.0)
    check_range("--dt", args.dt, 0.0, 0.01, lo_open=True)
    check_range("--n-grains", args.n_grains, 10, 4000)
    check_range("--seed", args.seed, 0)
    check_range("--run-tol", args.run_tol, 0.0, 1.0, lo_open=True, hi_open=True)
    check_range("--batches", args.batches, 1)
    check_range("--batch-s", args.batch_s, 0.0, 10.0, lo_open=True)
    if args.from_steps is None and not args.out_steps:
        raise UserError("--out-steps CSV is needed (or --from-steps CSV to summarise one)")
    if args.from_steps is not None and not args.out_table:
        raise UserError("--from-steps needs --out-table CSV")
    if bool(args.dt_bias) != bool(args.out_advice):
        raise UserError("--out-advice and --dt-bias go together")
    for name in ("error_table", "from_steps", "dt_bias"):
        v = getattr(args, name)
        if v is not None and not Path(v).is_file():
            raise UserError(f"--{name.replace('_', '-')} {v!r} does not exist")
    outs = [p for p in (args.out_steps, args.out_table, args.out_advice) if p]
    if len({str(Path(p).resolve()) for p in outs}) < len(outs):
        raise UserError("--out-steps, --out-table and --out-advice must be different files")
    for p in outs:
        if Path(p).is_dir():
            raise UserError(f"output {p!r} is a directory")
        if not p.endswith(".csv"):
            raise UserError(f"output {p!r} must end in .csv (its metadata goes to .json)")
        d = Path(p).resolve().parent
        while not d.exists():
            d = d.parent
        if not os.access(d, os.W_OK):
            raise UserError(f"cannot write {p!r}: {str(d)!r} is not writable")
    return cells


def _read(path, what, columns):
    import pandas as pd

    try:
        df = pd.read_csv(path)
    except Exception as exc:  # pandas raises several types
        raise UserError(
            f"{what} {str(path)!r} is not a readable CSV ({type(exc).__name__})"
        ) from None
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise UserError(f"{what} {str(path)!r} lacks the columns {', '.join(missing)}")
    return df


def main(args) -> int:
    import sys
    import time

    import granular
    from granular.errors import EXIT_FAILED
    from granular.sim.params import default_threads
    from granular.study import tolerance_replay as tr
    from granular.study.speed_vs_error import advice_table

    cells = _check(args)
    threads = default_threads()
    points = bias = None
    if args.error_table:
        need = ["e", "nu", "observable", "dt", "value", "err_one_run", "error_scale"]
        points = _read(args.error_table, "--error-table", need)
    if args.dt_bias:
        bias = _read(args.dt_bias, "--dt-bias", ["e", "nu", "observable", "dt", "rel_err_one_run",
                                                  "enough"])  # fmt: skip
    params = {k: getattr(args, k) for k in ("tols", "steps", "every", "transient", "dt",
                                            "n_grains", "seed", "run_tol", "batches",
                                            "batch_s", "error_table", "from_steps",
                                            "dt_bias")}  # fmt: skip
    params["cells"] = [list(c) for c in cells]
    meta = {"command": "granular tolerance-replay", "argv": sys.argv[1:], "params": params,
            "version": granular.__version__, "threads": threads}  # fmt: skip
    t0, c0 = time.time(), time.process_time()
    own = {}
    if args.from_steps:
        steps = _read(args.from_steps, "--from-steps", tr.STEP_COLUMNS)
        side = Path(args.from_steps).with_suffix(".json")
        if side.is_file():
            import json

            own = {  # written as null where NaN (strict JSON)
                tuple(c[:2]): math.nan if c[2] is None else float(c[2])
                for c in json.loads(side.read_text()).get("own_error", [])
            }
        cells = [tuple(c) for c in steps[["e", "nu"]].drop_duplicates().to_numpy(float)]
    else:
        import numba

        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
        try:
            steps, own = tr.replay_cells(cells, tols=args.tols, steps=args.steps,
                                         every=args.every, transient=args.transient,
                                         dt=args.dt, n_grains=args.n_grains, seed=args.seed,
                                         run_tol=args.run_tol, batches=args.batches,
                                         batch_s=args.batch_s, log=sys.stdout)  # fmt: skip
        except ArithmeticError as exc:
            print(f"granular tolerance-replay: failed: {exc}", file=sys.stderr)
            return EXIT_FAILED
    errs = tr.study_errors(points, cells, float(steps["dt"].max())) if points is not None else {}
    if len(errs) < len(cells):  # the recording runs' block errors, seed-scaled if known
        scale = {"p_s": 1.0, "s_s": 1.0}
        if points is not None:
            for q in scale:
                sub = points.loc[points["observable"] == q, "error_scale"]
                scale[q] = float(sub.iloc[0]) if len(sub) else 1.0
        for c, v in tr.own_errors(own, scale["p_s"], scale["s_s"]).items():
            errs.setdefault(c, v)
    table = tr.summarise(steps, errs)
    advice = advice_table(bias, table) if bias is not None else None
    meta["cpu_s"] = time.process_time() - c0
    meta["wall_s"] = time.time() - t0
    meta["own_error"] = [[e, nu, v if math.isfinite(v) else None] for (e, nu), v in own.items()]
    out = []
    if args.out_steps and Path(args.out_steps) != Path(args.from_steps or ""):
        out.append((steps, args.out_steps, meta, "%.17g"))
    if args.out_table:
        out.append((table, args.out_table, meta, "%.10g"))
    if advice is not None:
        out.append((advice, args.out_advice, meta, "%.10g"))
    try:
        tr.write_tables(out)
    except OSError as exc:
        raise UserError(f"cannot write {exc.filename!r}: {exc.strerror}") from None
    show = ["e", "nu", "tol", "steps", "cpu_us_per_step", "p_s_err", "s_s_err",
            "rel_err_one_run", "enough"]  # fmt: skip
    print(table[show].to_string(index=False))
    if advice is not None:
        print(advice[["regime", "e", "nu", "dt_enough", "tol_enough"]].to_string(index=False))
    print(f"{len(steps)} replays, {meta['cpu_s']:.1f} CPU s, {meta['wall_s']:.1f} s")
    return 0
